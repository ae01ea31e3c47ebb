//! CSV input and output of the CML pipeline: the landmark-log readers
//! ([`read_observations_csv`], [`read_odometry_csv`]) and the table writers
//! ([`trajectory_csv`], [`innovations_csv`], [`associations_csv`]).
//!
//! Rows are typed: each file has a serde row struct whose field names are its columns
//! (the `csv` crate does the tokenising, quoting and byte-order mark; the writers' header
//! lines come from the same structs, so header and rows cannot drift). Readers take the
//! header in any order and any case, skip blank lines and `#` comment lines, ignore
//! unknown columns, and treat a missing column or an empty field as absent. Every error
//! names the file, the line and the column.

use crate::output::{csv_text, Fixed};
use crate::params::cml::CmlError;
use crate::params::cml_result::{CmlResult, LabelledFrames};
use crate::slam::{Observation, ObservationFrame, Odometry};
use crate::sonar::frame::wrap_pi;
use crate::track::{Association, CommittedFrame};
use nalgebra::{Matrix2, Matrix3, Matrix4};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

// ------------------------------------------------------------------------------ reading

/// What [`read_odometry_csv`] did with the rows.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct OdometryStats {
    /// Data rows read.
    pub rows: usize,
    /// Frames that received odometry (composed from one or more rows).
    pub frames_with_odometry: usize,
    /// Rows whose interval contained a frame time and was split there.
    pub split_rows: usize,
    /// Rows after the last frame (their motion is not used).
    pub rows_after_last_frame: usize,
    /// Frames after the last odometry row (they use the constant-velocity model).
    pub frames_without_odometry: usize,
}

/// A CSV file read into records: the header (trimmed, lower case) and the data rows with
/// their 1-based line numbers in the file.
struct Table {
    path: PathBuf,
    header: csv::StringRecord,
    rows: Vec<(usize, csv::StringRecord)>,
}

/// One line as a CSV record (quoted fields allowed; a field does not span lines).
fn record(line: &str) -> Result<csv::StringRecord, csv::Error> {
    let mut r = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .buffer_capacity(line.len() + 16)
        .from_reader(line.as_bytes());
    let mut rec = csv::StringRecord::new();
    r.read_record(&mut rec)?;
    Ok(rec)
}

fn read_table(path: &Path) -> Result<Table, CmlError> {
    let text = std::fs::read_to_string(path).map_err(|e| CmlError::Input {
        path: path.into(),
        reason: format!("cannot read: {e}"),
    })?;
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'));
    let bad = |line: usize, e: csv::Error| CmlError::Csv {
        path: path.into(),
        line,
        column: "(row)".into(),
        reason: format!("not a CSV row: {e}"),
    };
    let (hl, h) = lines.next().ok_or_else(|| CmlError::Input {
        path: path.into(),
        reason: "file is empty (expected a header line)".into(),
    })?;
    let header: csv::StringRecord = record(h)
        .map_err(|e| bad(hl + 1, e))?
        .iter()
        .map(|s| s.to_ascii_lowercase())
        .collect();
    let mut rows = Vec::new();
    for (i, l) in lines {
        let mut rec = record(l).map_err(|e| bad(i + 1, e))?;
        // a short row reads as empty trailing fields; extra fields are ignored
        while rec.len() < header.len() {
            rec.push_field("");
        }
        rec.truncate(header.len());
        rows.push((i + 1, rec));
    }
    Ok(Table {
        path: path.into(),
        header,
        rows,
    })
}

impl Table {
    fn has(&self, name: &str) -> bool {
        self.header.iter().any(|h| h == name)
    }

    fn require(&self, name: &'static str) -> Result<(), CmlError> {
        if self.has(name) {
            Ok(())
        } else {
            Err(self.missing(name))
        }
    }

    fn missing(&self, name: &'static str) -> CmlError {
        CmlError::MissingColumn {
            path: self.path.clone(),
            column: name,
            header: self.header.iter().collect::<Vec<_>>().join(","),
        }
    }

    fn err(&self, line: usize, column: &str, reason: String) -> CmlError {
        CmlError::Csv {
            path: self.path.clone(),
            line,
            column: column.into(),
            reason,
        }
    }

    /// The rows as `T` (serde derive over the header); a field that does not parse is an
    /// error naming its line and column.
    fn typed<T: for<'de> Deserialize<'de>>(&self) -> Result<Vec<(usize, T)>, CmlError> {
        self.rows
            .iter()
            .map(|(line, rec)| {
                rec.deserialize::<T>(Some(&self.header))
                    .map(|t| (*line, t))
                    .map_err(|e| self.deserialize_error(*line, rec, &e))
            })
            .collect()
    }

    fn deserialize_error(&self, line: usize, rec: &csv::StringRecord, e: &csv::Error) -> CmlError {
        if let csv::ErrorKind::Deserialize { err, .. } = e.kind() {
            if let Some(i) = err.field().map(|i| i as usize) {
                let column = self.header.get(i).unwrap_or("(row)");
                let value = rec.get(i).unwrap_or("");
                return self.err(line, column, format!("'{value}' is not a number"));
            }
        }
        self.err(line, "(row)", e.to_string())
    }
}

/// A finite value (or absent): NaN and ±∞ in column `name` are errors.
fn finite(t: &Table, line: usize, v: Option<f64>, name: &str) -> Result<Option<f64>, CmlError> {
    match v {
        Some(x) if !x.is_finite() => Err(t.err(line, name, format!("{x} is not finite"))),
        v => Ok(v),
    }
}

/// One row of an observation log (every column optional at the row level).
#[derive(Deserialize, Default)]
#[serde(default)]
struct ObservationRow {
    time: Option<f64>,
    x: Option<f64>,
    y: Option<f64>,
    range: Option<f64>,
    bearing: Option<f64>,
    size: Option<f64>,
    phi1: Option<f64>,
    r_xx: Option<f64>,
    r_xy: Option<f64>,
    r_yy: Option<f64>,
    r_rr: Option<f64>,
    r_rb: Option<f64>,
    r_bb: Option<f64>,
    r_size: Option<f64>,
    r_phi1: Option<f64>,
    target: Option<f64>,
}

/// The checks of one observation row, with the table and line for its errors.
struct ObsCheck<'a> {
    t: &'a Table,
    line: usize,
}

impl ObsCheck<'_> {
    fn err(&self, column: &str, reason: String) -> CmlError {
        self.t.err(self.line, column, reason)
    }

    fn num(&self, v: Option<f64>, name: &str) -> Result<Option<f64>, CmlError> {
        finite(self.t, self.line, v, name)
    }

    /// Both of a pair of columns or neither.
    fn pair(
        &self,
        a: Option<f64>,
        b: Option<f64>,
        na: &str,
        nb: &str,
    ) -> Result<Option<(f64, f64)>, CmlError> {
        match (self.num(a, na)?, self.num(b, nb)?) {
            (None, None) => Ok(None),
            (Some(u), Some(v)) => Ok(Some((u, v))),
            (None, _) => Err(self.err(na, format!("empty while `{nb}` is set"))),
            (_, None) => Err(self.err(nb, format!("empty while `{na}` is set"))),
        }
    }

    /// The position `(x, y, Some((range, bearing)) if polar)`, or None for a frame
    /// without returns.
    #[allow(clippy::type_complexity)]
    fn position(
        &self,
        r: &ObservationRow,
    ) -> Result<Option<(f64, f64, Option<(f64, f64)>)>, CmlError> {
        let xy = self.pair(r.x, r.y, "x", "y")?;
        let rb = self.pair(r.range, r.bearing, "range", "bearing")?;
        match (xy, rb) {
            (None, None) => Ok(None),
            (Some(_), Some(_)) => Err(self.err(
                "range",
                "both x,y and range,bearing are set (give one)".into(),
            )),
            (Some((x, y)), None) => Ok(Some((x, y, None))),
            (None, Some((r, b))) => {
                if r < 0.0 {
                    return Err(self.err("range", format!("{r} is negative")));
                }
                if b.abs() > 2.0 * std::f64::consts::PI {
                    return Err(self.err(
                        "bearing",
                        format!("{b} is outside ±2π (bearing is in radians)"),
                    ));
                }
                Ok(Some((r * b.cos(), r * b.sin(), Some((r, b)))))
            }
        }
    }

    /// One covariance parametrisation: complete, with positive variances, PD.
    fn cov3(&self, v: [Option<f64>; 3], names: [&str; 3]) -> Result<Option<[f64; 3]>, CmlError> {
        let v = [
            self.num(v[0], names[0])?,
            self.num(v[1], names[1])?,
            self.num(v[2], names[2])?,
        ];
        if v.iter().all(|a| a.is_none()) {
            return Ok(None);
        }
        for k in [0, 2] {
            match v[k] {
                None => {
                    return Err(self.err(
                        names[k],
                        format!(
                            "empty while other covariance columns of the row are set ({})",
                            names.join(",")
                        ),
                    ))
                }
                Some(a) if a <= 0.0 => {
                    return Err(self.err(names[k], format!("variance {a} is not > 0")))
                }
                _ => {}
            }
        }
        let (a, b, d) = (
            v[0].unwrap_or(0.0),
            v[1].unwrap_or(0.0),
            v[2].unwrap_or(0.0),
        );
        if a * d - b * b <= 0.0 {
            return Err(self.err(
                names[1],
                format!("covariance [[{a}, {b}], [{b}, {d}]] is not positive definite"),
            ));
        }
        Ok(Some([a, b, d]))
    }

    /// The x–y position covariance of the row, from `r_xx..` or from `r_rr..` (`J D Jᵀ`).
    fn position_cov(
        &self,
        r: &ObservationRow,
        (x, y, polar): (f64, f64, Option<(f64, f64)>),
    ) -> Result<Option<Matrix2<f64>>, CmlError> {
        let cxy = self.cov3([r.r_xx, r.r_xy, r.r_yy], ["r_xx", "r_xy", "r_yy"])?;
        let crb = self.cov3([r.r_rr, r.r_rb, r.r_bb], ["r_rr", "r_rb", "r_bb"])?;
        match (cxy, crb) {
            (Some(_), Some(_)) => Err(self.err(
                "r_rr",
                "both r_xx.. and r_rr.. covariances are set (give one)".into(),
            )),
            (Some([a, b, d]), None) => Ok(Some(Matrix2::new(a, b, b, d))),
            (None, Some([a, b, d])) => {
                let D = Matrix2::new(a, b, b, d);
                let (r, th) = polar.unwrap_or((x.hypot(y), y.atan2(x)));
                let (_, _, R) = crate::track::odometry::polar_to_xy(r, th, &D);
                if R.cholesky().is_none() {
                    return Err(self.err(
                        "r_rr",
                        format!("range–bearing covariance is singular in x–y at range {r} m"),
                    ));
                }
                Ok(Some(R))
            }
            (None, None) => Ok(None),
        }
    }

    /// The observation of a row with a position.
    fn observation(
        &self,
        r: &ObservationRow,
        pos: (f64, f64, Option<(f64, f64)>),
        use_features: bool,
    ) -> Result<Observation, CmlError> {
        let mut o = Observation::xy(pos.0, pos.1);
        if use_features {
            let size = self.num(r.size, "size")?;
            let phi1 = self.num(r.phi1, "phi1")?;
            if let Some(s) = size.filter(|s| *s < 0.0) {
                return Err(self.err("size", format!("{s} is negative (blob area, m²)")));
            }
            if let Some(s) = phi1.filter(|s| *s < 0.0) {
                return Err(self.err("phi1", format!("{s} is negative")));
            }
            o = o.with_features(size, phi1);
        }
        let Some(Rxy) = self.position_cov(r, pos)? else {
            for (v, name) in [(r.r_size, "r_size"), (r.r_phi1, "r_phi1")] {
                if self.num(v, name)?.is_some() {
                    return Err(self.err(
                        name,
                        "feature variance given without a position covariance (r_xx.. or r_rr..)"
                            .into(),
                    ));
                }
            }
            return Ok(o);
        };
        let mut R = Matrix4::zeros();
        R.fixed_view_mut::<2, 2>(0, 0).copy_from(&Rxy);
        let var = |v, name: &str, default: f64| -> Result<f64, CmlError> {
            match self.num(v, name)? {
                Some(v) if v <= 0.0 => Err(self.err(name, format!("variance {v} is not > 0"))),
                Some(v) => Ok(v),
                None => Ok(default),
            }
        };
        R[(2, 2)] = var(r.r_size, "r_size", 0.05f64.powi(2))?;
        R[(3, 3)] = var(r.r_phi1, "r_phi1", 0.02f64.powi(2))?;
        Ok(o.with_R(R))
    }

    /// The true target of the row (None: clutter or unknown).
    fn target(&self, v: Option<f64>) -> Result<Option<usize>, CmlError> {
        match self.num(v, "target")? {
            None => Ok(None),
            Some(-1.0) => Ok(None),
            Some(v) if v >= 0.0 && v.fract() == 0.0 && v < 1e9 => Ok(Some(v as usize)),
            Some(v) => Err(self.err(
                "target",
                format!("{v} is not a target index (an integer ≥ 0, or -1 / empty for clutter)"),
            )),
        }
    }
}

/// Reads observation frames from CSV (format in the README, "Landmark logs"): one row per
/// sighting, rows with the same `time` form one frame (frames only where there are
/// sightings; a row with a time and no coordinates is a frame without returns).
///
/// Columns (header names, any order; `#` comments): `time` (s) required; the position as
/// `x,y` (m, vehicle frame, x forward, y left) or `range,bearing` (m, rad, bearing positive
/// to the left of forward), chosen per row (one pair set, the other empty); optional full
/// covariance per row, either `r_xx,r_xy,r_yy` (m²) or `r_rr,r_rb,r_bb` (m², m·rad, rad²;
/// mapped to x–y at the sighting by `J D Jᵀ`), whichever parametrisation the row's
/// position uses; without one the map's range/bearing noise model applies. Optional
/// `size` (m², ≥ 0), `phi1` (≥ 0), `r_size`, `r_phi1` (variances > 0), `target` (true
/// target index for scoring: a non-negative integer; empty or `-1` = clutter/unknown).
///
/// Errors name the file, line and column: non-numbers, NaN/∞, time going back, a pair
/// half set, both pairs set, a negative range, a bearing outside ±2π (degrees given?), a
/// negative size or φ1, a target that is not an integer ≥ −1, a negative or zero variance,
/// a covariance half given or not positive definite.
pub fn read_observations_csv(path: &Path, use_features: bool) -> Result<LabelledFrames, CmlError> {
    let t = read_table(path)?;
    t.require("time")?;
    for (a, b) in [("x", "y"), ("range", "bearing")] {
        if t.has(a) != t.has(b) {
            return Err(t.missing(if t.has(a) { b } else { a }));
        }
    }
    if !t.has("x") && !t.has("range") {
        return Err(t.missing("x (or range)"));
    }
    let mut frames: Vec<ObservationFrame> = Vec::new();
    let mut labels: Vec<Vec<Option<usize>>> = Vec::new();
    for (line, r) in t.typed::<ObservationRow>()? {
        let c = ObsCheck { t: &t, line };
        let time = c
            .num(r.time, "time")?
            .ok_or_else(|| c.err("time", "empty".into()))?;
        let new_frame = match frames.last() {
            None => true,
            Some(f) if time > f.t => true,
            Some(f) if time == f.t => false,
            Some(f) => {
                return Err(c.err(
                    "time",
                    format!(
                        "{time} s is before the previous frame's {} s (rows must be in time order)",
                        f.t
                    ),
                ))
            }
        };
        if new_frame {
            frames.push(ObservationFrame::new(time, Vec::new()));
            labels.push(Vec::new());
        }
        let Some(pos) = c.position(&r)? else {
            continue; // a frame without returns
        };
        let o = c.observation(&r, pos, use_features)?;
        let tl = c.target(r.target)?;
        let k = frames.len() - 1;
        frames[k].observations.push(o);
        labels[k].push(tl);
    }
    if frames.is_empty() {
        return Err(CmlError::Input {
            path: t.path,
            reason: "no observation rows".into(),
        });
    }
    Ok((frames, labels))
}

/// One row of an odometry log.
#[derive(Deserialize, Default)]
#[serde(default)]
struct OdometryRow {
    time: Option<f64>,
    dx: Option<f64>,
    dy: Option<f64>,
    dpsi: Option<f64>,
    q_xx: Option<f64>,
    q_xy: Option<f64>,
    q_xpsi: Option<f64>,
    q_yy: Option<f64>,
    q_ypsi: Option<f64>,
    q_psi: Option<f64>,
}

/// One odometry row checked: its time and motion.
fn odometry_row(
    t: &Table,
    line: usize,
    r: &OdometryRow,
    prev: Option<f64>,
) -> Result<(f64, Odometry), CmlError> {
    let err = |column: &str, reason: String| t.err(line, column, reason);
    let need = |v, name: &str| -> Result<f64, CmlError> {
        finite(t, line, v, name)?.ok_or_else(|| err(name, "empty".into()))
    };
    let time = need(r.time, "time")?;
    if let Some(tp) = prev.filter(|tp| time <= *tp) {
        return Err(err(
            "time",
            if time == tp {
                format!("duplicate time {time} s (each row is the motion up to its time)")
            } else {
                format!("{time} s is before the previous row's {tp} s (rows must be in time order)")
            },
        ));
    }
    let qv = [r.q_xx, r.q_xy, r.q_xpsi, r.q_yy, r.q_ypsi, r.q_psi];
    let qn = ["q_xx", "q_xy", "q_xpsi", "q_yy", "q_ypsi", "q_psi"];
    let qdef = [1e-4, 0.0, 0.0, 1e-4, 0.0, 1e-5];
    let mut v = [0.0; 6];
    for k in 0..6 {
        v[k] = finite(t, line, qv[k], qn[k])?.unwrap_or(qdef[k]);
        if [0, 3, 5].contains(&k) && v[k] < 0.0 {
            return Err(err(qn[k], format!("variance {} is negative", v[k])));
        }
    }
    let Q = Matrix3::new(v[0], v[1], v[2], v[1], v[3], v[4], v[2], v[4], v[5]);
    let ev = Q.symmetric_eigenvalues();
    let tol = 1e-12 * v[0].max(v[3]).max(v[5]).max(1e-300);
    if ev.iter().any(|e| *e < -tol) {
        return Err(err(
            "q_xy",
            format!(
                "covariance [[{}, {}, {}], [{}, {}, {}], [{}, {}, {}]] is not positive semi-definite (eigenvalue {:.3e})",
                v[0], v[1], v[2], v[1], v[3], v[4], v[2], v[4], v[5], ev.min()
            ),
        ));
    }
    // Bounds that keep every composition finite: one row is at most 10⁶ m and 10³ rad
    // of motion, and its variances at most 10¹² (a larger value is a unit or file
    // error, and composing it overflows to ∞).
    let bounded = |v, name: &str, max: f64| -> Result<f64, CmlError> {
        let x = need(v, name)?;
        if x.abs() > max {
            return Err(err(name, format!("{x} is beyond ±{max:e}")));
        }
        Ok(x)
    };
    for k in 0..6 {
        if v[k].abs() > 1e12 {
            return Err(err(qn[k], format!("{} is beyond ±1e12", v[k])));
        }
    }
    let odo = Odometry {
        dx: bounded(r.dx, "dx", 1e6)?,
        dy: bounded(r.dy, "dy", 1e6)?,
        dpsi: bounded(r.dpsi, "dpsi", 1e3)?,
        Q,
    };
    Ok((time, odo))
}

/// Reads odometry and attaches it to the observation frames.
///
/// Each row `time,dx,dy,dpsi` is the motion over the interval from the previous row's time
/// to `time`, in the vehicle frame at the start of the interval (m, rad). The first row's
/// interval starts at the latest frame time before it (so a file with one row per frame
/// reads as "motion since the previous frame"), or is a point if no frame precedes it.
/// Optional full 3×3 covariance per row: variances `q_xx,q_yy,q_psi` (defaults 1e-4 m²,
/// 1e-4 m², 1e-5 rad²) and covariances `q_xy,q_xpsi,q_ypsi` (default 0); it must be
/// symmetric positive semi-definite.
///
/// Frame `f` gets the composition (`⊕`, covariances propagated to first order, see
/// [`crate::track::odometry`]) of the motion between frame `f − 1` and frame `f`; rows at
/// or before the first frame go to the first frame. A row whose interval contains a frame
/// time is split there with a constant twist. Frames after the last row keep no odometry
/// (constant-velocity prediction) and are counted in the returned [`OdometryStats`].
///
/// Errors name the file, line and column: non-numbers, NaN/∞, a time that is not after the
/// previous row's (duplicate times included), a negative variance, a covariance that is
/// not positive semi-definite.
pub fn read_odometry_csv(
    path: &Path,
    frames: &mut [ObservationFrame],
) -> Result<OdometryStats, CmlError> {
    let t = read_table(path)?;
    for c in ["time", "dx", "dy", "dpsi"] {
        t.require(c)?;
    }
    let mut rows: Vec<(f64, Odometry, usize)> = Vec::with_capacity(t.rows.len());
    for (line, r) in t.typed::<OdometryRow>()? {
        let (time, odo) = odometry_row(&t, line, &r, rows.last().map(|r| r.0))?;
        rows.push((time, odo, line));
    }
    attach_odometry(&t.path, &rows, frames)
}

/// Composes the checked rows `(time, motion, line)` onto the frames (see
/// [`read_odometry_csv`]); a composition that overflows is an error naming its row.
fn attach_odometry(
    path: &Path,
    rows: &[(f64, Odometry, usize)],
    frames: &mut [ObservationFrame],
) -> Result<OdometryStats, CmlError> {
    use crate::track::odometry::{compose, identity, split};
    let mut st = OdometryStats {
        rows: rows.len(),
        ..Default::default()
    };
    if frames.is_empty() {
        return Ok(st);
    }
    let times: Vec<f64> = frames.iter().map(|f| f.t).collect();
    // accumulated motion per frame
    let mut acc: Vec<Option<Odometry>> = vec![None; frames.len()];
    // the line of the last row composed into each frame (named if the result overflows)
    let mut acc_line: Vec<usize> = vec![0; frames.len()];
    let mut add = |acc: &mut Vec<Option<Odometry>>, f: usize, m: &Odometry, line: usize| {
        acc[f] = Some(compose(&acc[f].unwrap_or_else(identity), m));
        acc_line[f] = line;
    };
    let mut prev_t: Option<f64> = None;
    let mut first_start = f64::NEG_INFINITY;
    for (t, m, line) in rows {
        let (t, line) = (*t, *line);
        // interval (t0, t]
        let t0 = prev_t.unwrap_or_else(|| {
            let k = times.partition_point(|&ft| ft < t);
            if k == 0 {
                t
            } else {
                times[k - 1]
            }
        });
        if prev_t.is_none() {
            first_start = t0;
        }
        prev_t = Some(t);
        if t > times[times.len() - 1] && t0 >= times[times.len() - 1] {
            st.rows_after_last_frame += 1;
            continue;
        }
        // frames with t0 < ft < t split the row
        let mut rest = *m;
        let mut start = t0;
        // first frame after the interval start (a point interval: at or after it)
        let mut k = if t0 == t {
            times.partition_point(|&ft| ft < t)
        } else {
            times.partition_point(|&ft| ft <= t0)
        };
        let mut split_here = false;
        while k < times.len() && times[k] < t {
            let alpha = (times[k] - start) / (t - start);
            let (a, b) = split(&rest, alpha);
            add(&mut acc, k, &a, line);
            rest = b;
            start = times[k];
            k += 1;
            split_here = true;
        }
        if split_here {
            st.split_rows += 1;
        }
        if k < times.len() {
            // the frame at or after t (rows before the first frame go to frame 0)
            add(&mut acc, k, &rest, line);
        } else {
            st.rows_after_last_frame += 1;
        }
    }
    // Finite rows can compose (or split) into an infinite motion or covariance
    // (1e300 m): an error naming the row, never an ∞ reaching the filter.
    for (f, a) in acc.iter().enumerate() {
        if let Some(a) = a {
            let finite = a.dx.is_finite()
                && a.dy.is_finite()
                && a.dpsi.is_finite()
                && a.Q.iter().all(|v| v.is_finite());
            if !finite {
                return Err(CmlError::Csv {
                    path: path.into(),
                    line: acc_line[f],
                    column: "dx".into(),
                    reason: format!(
                        "the motion composed for the frame at t = {} s is not finite (dx {}, dy {}, dpsi {}; values too large)",
                        times[f], a.dx, a.dy, a.dpsi
                    ),
                });
            }
        }
    }
    let last_row_t = rows.last().map(|r| r.0).unwrap_or(f64::NEG_INFINITY);
    for (f, a) in frames.iter_mut().zip(acc) {
        if let Some(a) = a {
            f.odometry = Some(a);
            st.frames_with_odometry += 1;
        } else if f.t > last_row_t || f.t <= first_start {
            st.frames_without_odometry += 1;
        } else {
            // covered by the odometry but no motion fell in its interval (t equal to the
            // previous frame's): identity motion
            f.odometry = Some(identity());
            st.frames_with_odometry += 1;
        }
    }
    Ok(st)
}

// ------------------------------------------------------------------------------ writing

/// One row of `trajectory.csv` (columns documented in the README); the truth columns are
/// empty without ground truth.
#[derive(Serialize, Default)]
pub struct TrajectoryRow {
    /// Frame index.
    pub frame: usize,
    /// Frame time (s).
    pub time: Fixed<4>,
    /// Estimated x (m).
    pub x: Fixed<5>,
    /// Estimated y (m).
    pub y: Fixed<5>,
    /// Estimated heading ψ (rad).
    pub psi: Fixed<6>,
    /// Estimated ẋ (m/s).
    pub vx: Fixed<5>,
    /// Estimated ẏ (m/s).
    pub vy: Fixed<5>,
    /// Estimated ψ̇ (rad/s).
    pub psi_rate: Fixed<6>,
    /// 1σ of x (m).
    pub sigma_x: Fixed<5>,
    /// 1σ of y (m).
    pub sigma_y: Fixed<5>,
    /// 1σ of ψ (rad).
    pub sigma_psi: Fixed<6>,
    /// Observations fed to the associator.
    pub observations: usize,
    /// Map targets after the frame.
    pub targets: usize,
    /// Hypotheses alive after the frame.
    pub hypotheses: usize,
    /// 1 when the frame follows a gap, else 0.
    pub gap: u8,
    /// True x (m).
    pub true_x: Option<Fixed<5>>,
    /// True y (m).
    pub true_y: Option<Fixed<5>>,
    /// True ψ (rad).
    pub true_psi: Option<Fixed<6>>,
    /// x − true x (m).
    pub err_x: Option<Fixed<5>>,
    /// y − true y (m).
    pub err_y: Option<Fixed<5>>,
    /// ψ − true ψ, wrapped to (−π, π] (rad).
    pub err_psi: Option<Fixed<6>>,
    /// Pose NEES (3 dof), with ground truth.
    pub pose_nees: Option<Fixed<4>>,
}

/// Trajectory CSV header (documented in the README; the field names of [`TrajectoryRow`]).
pub const TRAJECTORY_HEADER: &str = "frame,time,x,y,psi,vx,vy,psi_rate,sigma_x,sigma_y,sigma_psi,observations,targets,hypotheses,gap,true_x,true_y,true_psi,err_x,err_y,err_psi,pose_nees";

/// `trajectory.csv`: one row per frame.
pub fn trajectory_csv(r: &CmlResult) -> String {
    csv_text(r.frames.iter().map(|f| {
        let st = f.state;
        let truth = f.truth_pose;
        TrajectoryRow {
            frame: f.index,
            time: Fixed(f.t),
            x: Fixed(st[0]),
            y: Fixed(st[1]),
            psi: Fixed(st[2]),
            vx: Fixed(st[3]),
            vy: Fixed(st[4]),
            psi_rate: Fixed(st[5]),
            sigma_x: Fixed(f.pose_cov[0][0].sqrt()),
            sigma_y: Fixed(f.pose_cov[1][1].sqrt()),
            sigma_psi: Fixed(f.pose_cov[2][2].sqrt()),
            observations: f.obs.len(),
            targets: f.targets,
            hypotheses: f.hypotheses,
            gap: f.gap as u8,
            true_x: truth.map(|t| Fixed(t[0])),
            true_y: truth.map(|t| Fixed(t[1])),
            true_psi: truth.map(|t| Fixed(t[2])),
            err_x: truth.map(|t| Fixed(st[0] - t[0])),
            err_y: truth.map(|t| Fixed(st[1] - t[1])),
            err_psi: truth.map(|t| Fixed(wrap_pi(st[2] - t[2]))),
            pose_nees: truth.and(f.pose_nees).map(Fixed),
        }
    }))
}

/// One row of `innovations.csv`.
#[derive(Serialize, Default)]
pub struct InnovationRow {
    /// Frame index.
    pub frame: usize,
    /// Frame time (s).
    pub time: Fixed<4>,
    /// Map target id.
    pub target: u64,
    /// Innovation x (m).
    pub nu_x: Fixed<5>,
    /// Innovation y (m).
    pub nu_y: Fixed<5>,
    /// 1σ of the innovation x (m).
    pub sigma_x: Fixed<5>,
    /// 1σ of the innovation y (m).
    pub sigma_y: Fixed<5>,
    /// Normalised innovation squared.
    pub nis: Fixed<4>,
}

/// Innovation CSV (`frame,time,target,nu_x,nu_y,sigma_x,sigma_y,nis`).
pub fn innovations_csv(r: &CmlResult) -> String {
    csv_text(r.innovations.iter().map(|i| InnovationRow {
        frame: i.frame,
        time: Fixed(i.t),
        target: i.target,
        nu_x: Fixed(i.nu[0]),
        nu_y: Fixed(i.nu[1]),
        sigma_x: Fixed(i.sigma[0]),
        sigma_y: Fixed(i.sigma[1]),
        nis: Fixed(i.nis),
    }))
}

/// One row of `associations.csv`.
#[derive(Serialize, Default)]
pub struct AssociationRow {
    /// Frame index.
    pub frame: usize,
    /// Frame time (s).
    pub time: Fixed<4>,
    /// Index of the return within the frame (column `return`).
    #[serde(rename = "return")]
    pub return_: usize,
    /// Head-frame x of the return (m).
    pub x: Fixed<5>,
    /// Head-frame y of the return (m).
    pub y: Fixed<5>,
    /// The map target id it went to, or "tentative", "clutter" or "rejected" (refused by the gate).
    pub assigned: String,
    /// True target index of the return, with ground truth.
    pub truth: Option<usize>,
}

/// Per-return associations CSV header (README, "CML outputs"; the field names of
/// [`AssociationRow`]).
pub const ASSOCIATIONS_HEADER: &str = "frame,time,return,x,y,assigned,truth";

/// One row per return: frame, time, return index, head-frame position (after skew
/// compensation), the final assignment — a map target id, `clutter`, `tentative` (a track
/// that was never confirmed) or `rejected` (labelled with a target, refused by the gate) —
/// and the true target when known.
pub fn associations_csv(r: &CmlResult) -> String {
    let by_frame: HashMap<u64, &CommittedFrame> =
        r.committed.iter().map(|c| (c.frame, c)).collect();
    let mut rows = Vec::new();
    for f in &r.frames {
        let c = by_frame.get(&(f.index as u64));
        for (j, o) in f.obs.iter().enumerate() {
            let label = c
                .and_then(|c| c.labels.get(j).copied())
                .or_else(|| f.labels.get(j).copied());
            let rejected = c.is_some_and(|c| c.rejected.iter().any(|x| x.obs == j));
            let assigned = if rejected {
                "rejected".to_string()
            } else {
                match label {
                    Some(Association::Target(id)) => id.to_string(),
                    Some(Association::Tentative(k)) | Some(Association::NewTarget(k)) => r
                        .confirmed_keys
                        .get(&k)
                        .map(|id| id.to_string())
                        .unwrap_or_else(|| "tentative".into()),
                    _ => "clutter".into(),
                }
            };
            rows.push(AssociationRow {
                frame: f.index,
                time: Fixed(f.t),
                return_: j,
                x: Fixed(o.x),
                y: Fixed(o.y),
                assigned,
                truth: f.truth_labels.get(j).copied().flatten(),
            });
        }
    }
    csv_text(rows)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::csv_header;

    #[test]
    fn header_constants_are_the_row_types_fields() {
        assert_eq!(csv_header::<TrajectoryRow>(), TRAJECTORY_HEADER);
        assert_eq!(csv_header::<AssociationRow>(), ASSOCIATIONS_HEADER);
        assert_eq!(
            csv_header::<InnovationRow>(),
            "frame,time,target,nu_x,nu_y,sigma_x,sigma_y,nis"
        );
    }

    #[test]
    fn reader_takes_quotes_bom_case_and_comments_and_names_lines() {
        let d = std::env::temp_dir().join(format!("vigil-cml-csv-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let p = d.join("obs.csv");
        std::fs::write(
            &p,
            "\u{feff}# a log\nTime, X ,y,note\n\n  # indented comment\n0,\"1.5\",2,\"a, b\"\n0,3\n",
        )
        .unwrap();
        let e = read_observations_csv(&p, false).unwrap_err().to_string();
        // the short row's `y` is empty while `x` is set: line 6 of the file
        assert!(e.contains("obs.csv:6") && e.contains("`y`"), "{e}");
        std::fs::write(&p, "time,x,y\n# c\n\n0,abc,1\n").unwrap();
        let e = read_observations_csv(&p, false).unwrap_err().to_string();
        assert!(
            e.contains("obs.csv:4") && e.contains("`x`") && e.contains("'abc' is not a number"),
            "{e}"
        );
        std::fs::write(&p, "\u{feff}Time,X,Y\n0,\"1.5\",2\n").unwrap();
        let (f, _) = read_observations_csv(&p, false).unwrap();
        assert_eq!((f[0].observations[0].x, f[0].observations[0].y), (1.5, 2.0));
        let _ = std::fs::remove_dir_all(&d);
    }
}
