//! Batch I/O of the CML pipeline (app layer): the output files of a run
//! ([`write_outputs`]: `map.json`, the CSV tables, the plots), the CSV readers of
//! observation and odometry logs (`cml_csv.rs`), and the glue from the sonar simulator's
//! observation-level frames ([`frames_from_sim`]), and the readers of the configuration
//! files (`CmlConfig::load` for `--config FILE`, [`load_sequence_config`] for a sequence's
//! `sequence.toml`; their decoding and validation are [`crate::params::cml`]'s).
//! [`crate::pipeline::cml`] holds the stage order only; everything here reads or writes
//! files, draws, or knows the simulator.

#![allow(non_snake_case)]

use crate::chart::{self, Figure, Mark, Panel};
use crate::draw::{self, palette, Canvas, BLACK, BLUE, GRAY, GREEN, RED};
use crate::error::ImageError;
use crate::image::Gray8;
use crate::params::cml::{parse_sequence_config, CmlConfig, CmlError, CmlParams};
use crate::params::cml_result::{CmlResult, FrameRecord, InnovationRecord, LabelledFrames};
use crate::pipeline::cml::observation;
use crate::slam::{FieldOfView, ObservationFrame, TargetId};
use crate::sonar::frame::{to_head, to_world, Geometry};
use crate::sonar::settings::SequenceSettings;
use crate::sonar::sim::SimReturn;
use serde::Serialize;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Observation frames of the simulator's observation-level mode, with truth labels.
pub fn frames_from_sim(
    frames: &[(f64, Vec<SimReturn>)],
    fov: FieldOfView,
    use_features: bool,
) -> LabelledFrames {
    let mut out = Vec::with_capacity(frames.len());
    let mut labels = Vec::with_capacity(frames.len());
    for (t, rets) in frames {
        let obs = rets
            .iter()
            .map(|r| observation(r.x, r.y, r.size, r.phi1, use_features))
            .collect();
        let mut f = ObservationFrame::new(*t, obs);
        f.fov = Some(fov);
        out.push(f);
        labels.push(rets.iter().map(|r| r.target).collect());
    }
    (out, labels)
}

// ------------------------------------------------------------------ configuration files

impl CmlConfig {
    /// Reads `--config FILE`; errors name the file (and, from [`CmlConfig::parse`], the
    /// line and the key).
    pub fn load(path: &Path) -> Result<Self, CmlError> {
        let text = std::fs::read_to_string(path).map_err(|e| CmlError::Input {
            path: path.into(),
            reason: format!("cannot read: {e}"),
        })?;
        Self::parse(&text, path)
    }
}

/// Reads `dir/sequence.toml` when present: the sequence settings and the `[tracker]`,
/// `[sensor]`, `[health]` tables; errors name the file and the key.
pub fn load_sequence_config(dir: &Path) -> Result<(Option<SequenceSettings>, CmlConfig), CmlError> {
    let p = dir.join(crate::sonar::settings::SEQUENCE_SETTINGS);
    if !p.exists() {
        return Ok((None, CmlConfig::default()));
    }
    let text = std::fs::read_to_string(&p).map_err(|e| CmlError::Input {
        path: p.clone(),
        reason: format!("cannot read: {e}"),
    })?;
    let (settings, config) = parse_sequence_config(&text, &p)?;
    Ok((Some(settings), config))
}

// ---------------------------------------------------------------------------- outputs

#[derive(Serialize)]
struct MapJsonTarget {
    id: TargetId,
    x: f64,
    y: f64,
    size: f64,
    phi1: f64,
    /// 4×4 covariance over (x, y, size, phi1), row-major.
    cov: [[f64; 4]; 4],
    truth: Option<usize>,
}

#[derive(Serialize)]
struct MapJson {
    associator: &'static str,
    frames: usize,
    time: f64,
    vehicle: [f64; 6],
    vehicle_cov: Vec<Vec<f64>>,
    targets: Vec<MapJsonTarget>,
}

/// Map as JSON (keys in the README): vehicle state + 6×6 covariance, targets with 4×4
/// covariances.
pub(crate) fn map_json(r: &CmlResult) -> String {
    let m = &r.map;
    let v = m.vehicle();
    let Pvv = m.P_vv();
    let id_truth: HashMap<TargetId, usize> = r
        .score
        .as_ref()
        .map(|s| s.id_to_truth.iter().copied().collect())
        .unwrap_or_default();
    let targets = m
        .targets()
        .map(|e| {
            let mut cov = [[0.0; 4]; 4];
            for (i, row) in cov.iter_mut().enumerate() {
                for (j, c) in row.iter_mut().enumerate() {
                    *c = e.P[(i, j)];
                }
            }
            MapJsonTarget {
                id: e.id,
                x: e.x[0],
                y: e.x[1],
                size: e.x[2],
                phi1: e.x[3],
                cov,
                truth: id_truth.get(&e.id).copied(),
            }
        })
        .collect();
    let j = MapJson {
        associator: r.associator,
        frames: r.frames.len(),
        time: r.frames.last().map(|f| f.t).unwrap_or(0.0),
        vehicle: [v[0], v[1], v[2], v[3], v[4], v[5]],
        vehicle_cov: (0..6)
            .map(|i| (0..6).map(|k| Pvv[(i, k)]).collect())
            .collect(),
        targets,
    };
    serde_json::to_string_pretty(&j).unwrap_or_default()
}

/// Writes `text` atomically ([`crate::output::write_bytes`]: temporary name, then rename;
/// no truncated file is left behind on a failed write).
fn write(path: &Path, text: &str) -> Result<(), CmlError> {
    crate::output::write_bytes(path, text.as_bytes()).map_err(|e| CmlError::Write {
        path: path.into(),
        reason: e.reason(),
    })
}

fn save(c: Result<Canvas, ImageError>, path: &Path) -> Result<(), CmlError> {
    c.and_then(|c| c.save_png(path))
        .map_err(|e| CmlError::Write {
            path: path.into(),
            reason: match e {
                crate::error::ImageError::Output(o) => o.reason(),
                other => other.to_string(),
            },
        })
}

/// Every file [`write_outputs`] may write into its folder (for output plans: a `--json`
/// naming one of them is refused before any work).
pub const OUTPUT_FILES: &[&str] = &[
    "map.json",
    "trajectory.csv",
    "innovations.csv",
    "associations.csv",
    "map.png",
    "error_xy.png",
    "innovation.png",
    "mosaic.png",
];

/// Writes `map.json`, `trajectory.csv`, `innovations.csv` and the plots `map.png`,
/// `error_xy.png` (with ground truth), `innovation.png`, `mosaic.png` (from frames) into
/// `dir`. Returns the paths written.
pub fn write_outputs(
    r: &CmlResult,
    dir: &Path,
    params: &CmlParams,
) -> Result<Vec<PathBuf>, CmlError> {
    std::fs::create_dir_all(dir).map_err(|e| CmlError::Write {
        path: dir.into(),
        reason: e.to_string(),
    })?;
    let mut out = Vec::new();
    let p = dir.join("map.json");
    write(&p, &map_json(r))?;
    out.push(p);
    let p = dir.join("trajectory.csv");
    write(&p, &trajectory_csv(r))?;
    out.push(p);
    let p = dir.join("innovations.csv");
    write(&p, &innovations_csv(r))?;
    out.push(p);
    let p = dir.join("associations.csv");
    write(&p, &associations_csv(r))?;
    out.push(p);
    let p = dir.join("map.png");
    save(plot_map(r), &p)?;
    out.push(p);
    if r.frames.iter().any(|f| f.truth_pose.is_some()) {
        let p = dir.join("error_xy.png");
        save(plot_errors(r), &p)?;
        out.push(p);
    }
    if let Some(c) = plot_innovation(r, params.innovation_target) {
        let p = dir.join("innovation.png");
        save(c, &p)?;
        out.push(p);
    }
    if !r.images.is_empty() {
        let p = dir.join("mosaic.png");
        save(plot_mosaic(r), &p)?;
        out.push(p);
    }
    Ok(out)
}

/// World-space bounds of the trajectory, the map and the last frame's footprint.
fn bounds(r: &CmlResult) -> (f64, f64, f64, f64) {
    let mut b = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    let mut add = |x: f64, y: f64| {
        if x.is_finite() && y.is_finite() {
            b.0 = b.0.min(x);
            b.1 = b.1.max(x);
            b.2 = b.2.min(y);
            b.3 = b.3.max(y);
        }
    };
    for f in &r.frames {
        add(f.state[0], f.state[1]);
    }
    for e in r.map.targets() {
        add(e.x[0], e.x[1]);
    }
    if let Some(t) = &r.truth {
        for tt in &t.targets {
            add(tt.x, tt.y);
        }
    }
    if let Some((_, g, _, pose)) = r.images.last() {
        for (px, py) in [
            (0.0, 0.0),
            (g.width() as f64, 0.0),
            (0.0, g.height() as f64),
            (g.width() as f64, g.height() as f64),
        ] {
            let z = g.pixel_to_head(px - 0.5, py - 0.5);
            let w = to_world(*pose, z);
            add(w[0], w[1]);
        }
    }
    if !b.0.is_finite() {
        return (-1.0, 1.0, -1.0, 1.0);
    }
    let m = 0.5;
    (b.0 - m, b.1 + m, b.2 - m, b.3 + m)
}

/// The gray value of frame `img` (geometry `g`, head pose `pose`) at world point
/// `(wx, wy)`, `None` outside its footprint.
fn frame_value(g: &Geometry, img: &Gray8, pose: [f64; 3], wx: f64, wy: f64) -> Option<u8> {
    let z = to_head(pose, [wx, wy]);
    g.head_to_pixel(z[0], z[1])
        .map(|[px, py]| img.get_clamped(px.round() as i64, py.round() as i64))
}

/// A 2σ ellipse of a 2×2 position covariance at `c`, as a polygon.
fn sigma2(c: (f64, f64), cov: [[f64; 2]; 2]) -> Vec<(f64, f64)> {
    let (sa, sb, ang) = draw::cov_axes(cov);
    chart::ellipse(c, 2.0 * sa, 2.0 * sb, ang)
}

/// Map plot (paper fig. 2/6): the last frame placed by the final pose, estimated (and true)
/// trajectory, numbered targets with 2σ ellipses, true targets as crosses.
pub(crate) fn plot_map(r: &CmlResult) -> Result<Canvas, ImageError> {
    let (a, b, c0, d) = bounds(r);
    let title = format!("CML map ({}): targets with 2σ, trajectory", r.associator);
    let mut p = Panel::new(&title, "x (m)", "y (m)", (a, b), (c0, d));
    p.equal = true;
    // dark plot area so the sonar frame reads as in the paper
    p.background = [20, 20, 30];
    if let Some((_, g, img, _)) = r.images.last() {
        let s = r.map.vehicle();
        let pose = [s[0], s[1], s[2]];
        p.raster = Some(Box::new(move |x, y| frame_value(g, img, pose, x, y)));
    }
    if r.frames.iter().any(|f| f.truth_pose.is_some()) {
        let tr = r.frames.iter().filter_map(|f| f.truth_pose);
        p.marks.push(Mark::line(
            tr.map(|t| (t[0], t[1])).collect(),
            GREEN,
            "true trajectory",
        ));
    }
    let est = r.frames.iter().map(|f| (f.state[0], f.state[1])).collect();
    p.marks
        .push(Mark::line(est, draw::YELLOW, "estimated trajectory"));
    if let Some(t) = &r.truth {
        p.marks.push(Mark::Crosses {
            points: t.targets.iter().map(|tt| (tt.x, tt.y)).collect(),
            color: GREEN,
            size: 4,
            label: Some("true targets".into()),
        });
    }
    for (k, e) in r.map.targets().enumerate() {
        let cov = [[e.P[(0, 0)], e.P[(0, 1)]], [e.P[(1, 0)], e.P[(1, 1)]]];
        let c = (e.x[0], e.x[1]);
        p.marks.push(Mark::Outline {
            points: sigma2(c, cov),
            color: palette(k),
        });
        p.marks.push(Mark::Dots {
            points: vec![c],
            color: palette(k),
            radius: 2,
            label: None,
        });
        p.marks.push(Mark::Text {
            at: c,
            text: e.id.to_string(),
            color: palette(k),
            size: 12,
            offset: (5, -14),
        });
    }
    if let Some(f) = r.frames.last() {
        let (x, y, psi) = (f.state[0], f.state[1], f.state[2]);
        let len = 0.04 * (b - a).max(d - c0);
        p.marks.push(Mark::Dots {
            points: vec![(x, y)],
            color: RED,
            radius: 3,
            label: Some("vehicle, 2σ".into()),
        });
        p.marks.push(Mark::Line {
            points: vec![(x, y), (x + len * psi.cos(), y + len * psi.sin())],
            color: RED,
            width: 2,
            label: None,
        });
        let cov = [
            [f.pose_cov[0][0], f.pose_cov[0][1]],
            [f.pose_cov[1][0], f.pose_cov[1][1]],
        ];
        p.marks.push(Mark::Outline {
            points: sigma2((x, y), cov),
            color: RED,
        });
    }
    Figure {
        width: 720,
        height: 640,
        panels: vec![p],
    }
    .to_canvas()
}

/// Plotted series: its legend name, the time axis, values and 1σ.
struct Series<'s> {
    name: &'s str,
    t: &'s [f64],
    v: &'s [f64],
    sig: &'s [f64],
}

/// A time series with its ±1σ band.
fn series_panel(title: &str, ylabel: &str, s: Series) -> Panel<'static> {
    let (t, v, sig) = (s.t, s.v, s.sig);
    let lim = v
        .iter()
        .zip(sig)
        .map(|(a, s)| a.abs().max(*s))
        .filter(|x| x.is_finite())
        .fold(1e-6, f64::max)
        * 1.15;
    let (t0, t1) = (
        t.first().copied().unwrap_or(0.0),
        t.last().copied().unwrap_or(1.0),
    );
    let mut p = Panel::new(title, "time (s)", ylabel, (t0, t1), (-lim, lim));
    let pts = |f: &dyn Fn(usize) -> f64| -> Vec<(f64, f64)> {
        t.iter().enumerate().map(|(i, &a)| (a, f(i))).collect()
    };
    p.marks.push(Mark::Line {
        points: vec![(t0, 0.0), (t1, 0.0)],
        color: GRAY,
        width: 1,
        label: None,
    });
    p.marks.push(Mark::line(pts(&|i| sig[i]), RED, "±1σ"));
    p.marks.push(Mark::Line {
        points: pts(&|i| -sig[i]),
        color: RED,
        width: 2,
        label: None,
    });
    let line = pts(&|i| v[i]);
    if line.len() <= 150 {
        p.marks.push(Mark::Dots {
            points: line.clone(),
            color: BLUE,
            radius: 2,
            label: None,
        });
    }
    p.marks.push(Mark::line(line, BLUE, s.name));
    p
}

/// X and Y error against ground truth with ±1σ bounds (paper fig. 3).
pub(crate) fn plot_errors(r: &CmlResult) -> Result<Canvas, ImageError> {
    let fs: Vec<&FrameRecord> = r.frames.iter().filter(|f| f.truth_pose.is_some()).collect();
    let t: Vec<f64> = fs.iter().map(|f| f.t).collect();
    let mk = |k: usize| -> (Vec<f64>, Vec<f64>) {
        (
            fs.iter()
                .map(|f| f.state[k] - f.truth_pose.map(|p| p[k]).unwrap_or(0.0))
                .collect(),
            fs.iter().map(|f| f.pose_cov[k][k].sqrt()).collect(),
        )
    };
    let (ex, sx) = mk(0);
    let (ey, sy) = mk(1);
    Figure {
        width: 720,
        height: 600,
        panels: vec![
            series_panel(
                "X error and ±1σ",
                "x error (m)",
                Series {
                    name: "error",
                    t: &t,
                    v: &ex,
                    sig: &sx,
                },
            ),
            series_panel(
                "Y error and ±1σ",
                "y error (m)",
                Series {
                    name: "error",
                    t: &t,
                    v: &ey,
                    sig: &sy,
                },
            ),
        ],
    }
    .to_canvas()
}

/// Innovation of one target with ±1σ (paper fig. 5); `None` when no target was updated.
pub(crate) fn plot_innovation(
    r: &CmlResult,
    target: Option<TargetId>,
) -> Option<Result<Canvas, ImageError>> {
    let id = target.or_else(|| {
        // default: the target with the most innovations
        let mut n: HashMap<TargetId, usize> = HashMap::new();
        for i in &r.innovations {
            *n.entry(i.target).or_default() += 1;
        }
        n.into_iter()
            .max_by_key(|&(id, k)| (k, std::cmp::Reverse(id)))
            .map(|(id, _)| id)
    })?;
    let is: Vec<&InnovationRecord> = r.innovations.iter().filter(|i| i.target == id).collect();
    if is.is_empty() {
        return None;
    }
    let t: Vec<f64> = is.iter().map(|i| i.t).collect();
    let comp = |k: usize| -> (Vec<f64>, Vec<f64>) {
        (
            is.iter().map(|i| i.nu[k]).collect(),
            is.iter().map(|i| i.sigma[k]).collect(),
        )
    };
    let ((nx, sx), (ny, sy)) = (comp(0), comp(1));
    Some(
        Figure {
            width: 720,
            height: 600,
            panels: vec![
                series_panel(
                    &format!("target {id}: innovation x and ±1σ"),
                    "innovation x (m)",
                    Series {
                        name: "innovation",
                        t: &t,
                        v: &nx,
                        sig: &sx,
                    },
                ),
                series_panel(
                    &format!("target {id}: innovation y and ±1σ"),
                    "innovation y (m)",
                    Series {
                        name: "innovation",
                        t: &t,
                        v: &ny,
                        sig: &sy,
                    },
                ),
            ],
        }
        .to_canvas(),
    )
}

/// Mosaic: the kept frames placed by the filter's pose at each frame (brightest wins), with
/// the estimated trajectory and the final map targets.
pub(crate) fn plot_mosaic(r: &CmlResult) -> Result<Canvas, ImageError> {
    let (mut a, mut b, mut c0, mut d) = bounds(r);
    for (_, g, _, pose) in &r.images {
        for (px, py) in [
            (0.0, 0.0),
            (g.width() as f64, g.height() as f64),
            (0.0, g.height() as f64),
            (g.width() as f64, 0.0),
        ] {
            let wpt = to_world(*pose, g.pixel_to_head(px - 0.5, py - 0.5));
            a = a.min(wpt[0]);
            b = b.max(wpt[0]);
            c0 = c0.min(wpt[1]);
            d = d.max(wpt[1]);
        }
    }
    let title = format!(
        "mosaic of {} frames placed by the estimated poses",
        r.images.len()
    );
    let mut p = Panel::new(&title, "x (m)", "y (m)", (a, b), (c0, d));
    p.equal = true;
    p.background = BLACK;
    let images = &r.images;
    p.raster = Some(Box::new(move |x, y| {
        images
            .iter()
            .filter_map(|(_, g, img, pose)| frame_value(g, img, *pose, x, y))
            .max()
    }));
    let est = r.frames.iter().map(|f| (f.state[0], f.state[1])).collect();
    p.marks
        .push(Mark::line(est, draw::YELLOW, "estimated trajectory"));
    for (k, e) in r.map.targets().enumerate() {
        p.marks.push(Mark::Rings {
            points: vec![(e.x[0], e.x[1])],
            color: palette(k),
            radius: 4,
        });
    }
    Figure {
        width: 720,
        height: 640,
        panels: vec![p],
    }
    .to_canvas()
}

/// The CSV readers and writers ([`read_observations_csv`], [`trajectory_csv`], …).
#[path = "cml_csv.rs"]
mod csv_io;
pub use csv_io::{
    associations_csv, innovations_csv, read_observations_csv, read_odometry_csv, trajectory_csv,
    AssociationRow, InnovationRow, OdometryStats, TrajectoryRow, ASSOCIATIONS_HEADER,
    TRAJECTORY_HEADER,
};

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::cml::{fov_of, run_observations};
    use crate::slam::{Observation, Odometry};
    use crate::sonar::sim::{observe, SonarSimConfig};
    use nalgebra::Matrix3;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("vigil-cml-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn csv_errors_name_file_line_and_column() {
        let d = tmp("csv");
        let p = d.join("obs.csv");
        std::fs::write(&p, "time,y\n0,1\n").unwrap();
        let e = read_observations_csv(&p, true).unwrap_err().to_string();
        assert!(e.contains("obs.csv") && e.contains("`x`"), "{e}");
        std::fs::write(&p, "time,x,y\n0,1,2\n0.5,NaN,2\n").unwrap();
        let e = read_observations_csv(&p, true).unwrap_err().to_string();
        assert!(
            e.contains("obs.csv:3") && e.contains("`x`") && e.contains("not finite"),
            "{e}"
        );
        std::fs::write(&p, "time,x,y\n1,1,2\n0.5,1,2\n").unwrap();
        let e = read_observations_csv(&p, true).unwrap_err().to_string();
        assert!(e.contains("obs.csv:3") && e.contains("time order"), "{e}");
        std::fs::write(&p, "time,x,y\n0,1,2\n0,3,4\n0.5,,\n1.0,1,2\n").unwrap();
        let (f, l) = read_observations_csv(&p, true).unwrap();
        assert_eq!(f.len(), 3);
        assert_eq!(f[0].observations.len(), 2);
        assert!(f[1].observations.is_empty(), "empty frame kept");
        assert_eq!(l[2], vec![None]);
        let o = d.join("odo.csv");
        std::fs::write(&o, "time,dx,dy\n0.5,1,2\n").unwrap();
        let mut f2 = f.clone();
        let e = read_odometry_csv(&o, &mut f2).unwrap_err().to_string();
        assert!(e.contains("odo.csv") && e.contains("dpsi"), "{e}");
        std::fs::write(&o, "time,dx,dy,dpsi\n0.5,0.1,0,0\n7,0,0,0\n").unwrap();
        let st = read_odometry_csv(&o, &mut f2).unwrap();
        assert_eq!(st.rows_after_last_frame, 1, "{st:?}");
        assert_eq!(
            st.frames_without_odometry, 1,
            "frame 0 precedes the odometry: {st:?}"
        );
    }

    #[test]
    fn landmark_csv_range_bearing_and_full_covariance() {
        let d = tmp("lmcsv");
        let p = d.join("obs.csv");
        std::fs::write(
            &p,
            "time,x,y,range,bearing,r_xx,r_xy,r_yy,r_rr,r_rb,r_bb,target\n\
             0,1,2,,,0.04,0.01,0.09,,,,3\n\
             0,,,10,0.5,,,,0.01,0.0,0.0004,-1\n\
             1,,,5,-0.2,,,,,,,\n",
        )
        .unwrap();
        let (f, l) = read_observations_csv(&p, false).unwrap();
        assert_eq!(f.len(), 2);
        assert_eq!(l[0], vec![Some(3), None]);
        let a = f[0].observations[0];
        let R = a.R.unwrap();
        assert_eq!((R[(0, 0)], R[(0, 1)], R[(1, 1)]), (0.04, 0.01, 0.09));
        let b = f[0].observations[1];
        assert!(
            (b.x - 10.0 * 0.5f64.cos()).abs() < 1e-12 && (b.y - 10.0 * 0.5f64.sin()).abs() < 1e-12
        );
        let R = b.R.unwrap();
        // J D Jᵀ: along-range variance 0.01, cross-range (10 m · 0.02 rad)² = 0.04
        let (s, c) = 0.5f64.sin_cos();
        let along = c * c * R[(0, 0)] + 2.0 * s * c * R[(0, 1)] + s * s * R[(1, 1)];
        let cross = s * s * R[(0, 0)] - 2.0 * s * c * R[(0, 1)] + c * c * R[(1, 1)];
        assert!(
            (along - 0.01).abs() < 1e-12 && (cross - 0.04).abs() < 1e-12,
            "{along} {cross}"
        );
        assert!(
            f[1].observations[0].R.is_none(),
            "no covariance: noise model"
        );
        // every bad value names file, line and column
        let cases: &[(&str, &str, &str)] = &[
            ("time,x,y\n0,NaN,1\n", ":2", "`x`"),
            ("time,x,y,target\n0,1,1,1.5\n", ":2", "`target`"),
            ("time,x,y,size\n0,1,1,-5\n", ":2", "`size`"),
            ("time,x,y,r_xx,r_yy\n0,1,1,-0.1,0.1\n", ":2", "`r_xx`"),
            (
                "time,x,y,r_xx,r_xy,r_yy\n0,1,1,0.1,0.5,0.1\n",
                ":2",
                "`r_xy`",
            ),
            ("time,x,y,r_xx,r_yy\n0,1,1,0.1,\n", ":2", "`r_yy`"),
            ("time,range,bearing\n0,-3,0.1\n", ":2", "`range`"),
            ("time,range,bearing\n0,3,45\n", ":2", "`bearing`"),
            (
                "time,range,bearing,r_rr,r_bb\n0,3,0.1,0.01,0\n",
                ":2",
                "`r_bb`",
            ),
            ("time,x,y,range,bearing\n0,1,1,3,0.1\n", ":2", "`range`"),
            (
                "time,x,y,r_xx,r_yy,r_rr,r_bb\n0,1,1,0.1,0.1,0.1,0.1\n",
                ":2",
                "`r_rr`",
            ),
            ("time,range\n0,3\n", "", "`bearing`"),
        ];
        for (text, line, col) in cases {
            std::fs::write(&p, text).unwrap();
            let e = read_observations_csv(&p, true).unwrap_err().to_string();
            assert!(
                e.contains(&format!("obs.csv{line}")) && e.contains(col),
                "{text:?}: {e}"
            );
        }
    }

    #[test]
    fn odometry_rows_are_composed_between_sightings_and_validated() {
        use crate::track::odometry::compose;
        let d = tmp("lmodo");
        let o = d.join("odo.csv");
        // frames at 0.3 and 0.6; odometry every 0.1 s with a full covariance
        let mut frames = vec![
            ObservationFrame::new(0.3, vec![Observation::xy(1.0, 0.0)]),
            ObservationFrame::new(0.6, vec![Observation::xy(1.0, 0.0)]),
        ];
        let mut text = String::from("time,dx,dy,dpsi,q_xx,q_xy,q_xpsi,q_yy,q_ypsi,q_psi\n");
        let mut steps = Vec::new();
        for k in 1..=6 {
            let m = Odometry {
                dx: 0.2 + 0.01 * k as f64,
                dy: 0.005,
                dpsi: 0.03,
                Q: Matrix3::new(1e-4, 1e-6, 2e-6, 1e-6, 4e-5, 1e-6, 2e-6, 1e-6, 1e-5),
            };
            text.push_str(&format!(
                "{:.1},{},{},{},1e-4,1e-6,2e-6,4e-5,1e-6,1e-5\n",
                0.1 * k as f64,
                m.dx,
                m.dy,
                m.dpsi
            ));
            steps.push(m);
        }
        std::fs::write(&o, &text).unwrap();
        let st = read_odometry_csv(&o, &mut frames).unwrap();
        assert_eq!((st.rows, st.frames_with_odometry, st.split_rows), (6, 2, 0));
        let c0 = compose(&compose(&steps[0], &steps[1]), &steps[2]);
        let c1 = compose(&compose(&steps[3], &steps[4]), &steps[5]);
        for (f, c) in frames.iter().zip([c0, c1]) {
            let g = f.odometry.unwrap();
            assert!((g.dx - c.dx).abs() < 1e-12 && (g.dy - c.dy).abs() < 1e-12);
            assert!((g.Q - c.Q).amax() < 1e-15, "covariance composed");
            assert!(g.Q[(0, 2)] != 0.0, "cross terms kept");
        }
        // a frame inside a row's interval splits it
        let mut fr = vec![
            ObservationFrame::new(0.0, vec![]),
            ObservationFrame::new(0.05, vec![]),
            ObservationFrame::new(0.1, vec![]),
        ];
        std::fs::write(&o, "time,dx,dy,dpsi\n0,0,0,0\n0.1,1.0,0,0.2\n").unwrap();
        let st = read_odometry_csv(&o, &mut fr).unwrap();
        assert_eq!(st.split_rows, 1, "{st:?}");
        let (a, b) = (fr[1].odometry.unwrap(), fr[2].odometry.unwrap());
        assert!((a.dpsi - 0.1).abs() < 1e-12 && (b.dpsi - 0.1).abs() < 1e-12);
        let c = compose(&a, &b);
        assert!((c.dx - 1.0).abs() < 1e-12 && c.dy.abs() < 1e-12);
        // validation: duplicate time, negative variance, non-PSD, NaN
        let cases: &[(&str, &str, &str)] = &[
            ("time,dx,dy,dpsi\n0.1,1,0,0\n0.1,1,0,0\n", ":3", "duplicate"),
            (
                "time,dx,dy,dpsi\n0.2,1,0,0\n0.1,1,0,0\n",
                ":3",
                "time order",
            ),
            ("time,dx,dy,dpsi,q_yy\n0.1,1,0,0,-1e-4\n", ":2", "`q_yy`"),
            (
                "time,dx,dy,dpsi,q_xx,q_xy,q_yy\n0.1,1,0,0,1e-4,1e-3,1e-4\n",
                ":2",
                "semi-definite",
            ),
            ("time,dx,dy,dpsi\n0.1,nan,0,0\n", ":2", "`dx`"),
            // finite rows whose composition overflowed (fuzz case crash-5eedf022-4169):
            // the per-row bound (10⁶ m) refuses the first one; the composition check stays
            // as a second guard
            (
                "time,dx,dy,dpsi\n-1,1e9,0,0\n0.1,1e300,0.01,0.02\n",
                ":2",
                "beyond",
            ),
            ("time,dx,dy,dpsi\n0.1,0,0,2e3\n", ":2", "`dpsi`"),
        ];
        for (text, line, what) in cases {
            std::fs::write(&o, text).unwrap();
            let mut f2 = frames.clone();
            let e = read_odometry_csv(&o, &mut f2).unwrap_err().to_string();
            assert!(
                e.contains(&format!("odo.csv{line}")) && e.contains(what),
                "{text:?}: {e}"
            );
        }
    }

    #[test]
    fn observation_level_tank_run_tracks_both_cylinders() {
        let cfg = SonarSimConfig::tank(11);
        let (frames, truth) = observe(&cfg).unwrap();
        let mut p = CmlParams::default();
        p.map.sigma_acc = cfg.sigma_acc;
        p.map.noise.sigma_range = cfg.sigma_range;
        p.map.noise.sigma_bearing = cfg.sigma_bearing;
        p.map.noise.sigma_floor = cfg.sigma_floor;
        p.map.noise.sigma_size = 0.004;
        p.map.noise.sigma_phi1 = 0.01;
        let fov = fov_of(&Geometry::Polar(cfg.polar));
        let (of, labels) = frames_from_sim(&frames, fov, true);
        let r = run_observations(&of, &labels, Some(truth), &p, |_| {}).unwrap();
        assert_eq!(r.map.n_targets(), 2);
        let s = r.score.as_ref().unwrap();
        assert!(s.accuracy > 0.95, "{s:?}");
        let (e, sig) = r.final_position_error().unwrap();
        assert!(
            e[0].abs() < 3.0 * sig[0] + 1e-3 && e[1].abs() < 3.0 * sig[1] + 1e-3,
            "{e:?} {sig:?}"
        );
        // Outputs render.
        let d = tmp("out");
        let files = write_outputs(&r, &d, &p).unwrap();
        assert!(files.iter().any(|f| f.ends_with("error_xy.png")));
        let js: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(d.join("map.json")).unwrap()).unwrap();
        assert_eq!(js["targets"].as_array().unwrap().len(), 2);
        assert_eq!(js["vehicle_cov"].as_array().unwrap().len(), 6);
    }
}
