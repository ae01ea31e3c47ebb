//! Seeded sonar simulator (issue 6): a vehicle moving through a scene of static targets,
//! seen by a polar sector sonar (mechanically scanned or multibeam), rendered as vigil
//! sonar frames with ground truth.
//!
//! Truth motion follows the filter's constant-velocity model with piecewise-constant white
//! acceleration per frame interval (`σ_acc`), world-frame velocities. Per frame, for a
//! mechanically scanned head each column is rendered with the pose at its own acquisition
//! time (the sweep takes the whole frame interval, so frames are skewed).
//!
//! Image model, per pixel at range r: mean amplitude
//! `a = g(r)·max(b·shadow, e)` with background `b`, echo `e` of the targets and clutter
//! returns (1 inside a disc of the target's radius, a Gaussian fall-off of width
//! `w = max(½·r·beamwidth, Δr)` outside, times the target's strength), an acoustic shadow
//! behind each target, and a residual range gain `g(r) = (r/r_ref)^(−α)`. Speckle: the
//! diffuse background is multiplied by a unit-mean Rayleigh variate; strong echoes by
//! `0.7 + 0.3·Rayleigh` (a steady specular part, Rician-like). Each target is missed with probability
//! `1 − P_D` per frame; a Poisson number of clutter returns appears at random positions.
//!
//! [`observe`] gives the same scenario at the observation level (no images): true
//! head-frame positions plus polar Gaussian noise, for fast Monte-Carlo runs.

use crate::image::Gray8;
use crate::sonar::frame::{
    wrap_pi, Frame, FrameMeta, Geometry, Polar, Sensor, SonarError, SonarTruth, TruthPose,
    TruthTarget,
};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal, Poisson};
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, PI};
use std::path::Path;

/// A static target: a vertical cylinder (leg, pile, tank cylinder) seen as a disc.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimTarget {
    /// Centre east (m, world frame).
    pub x: f64,
    /// Centre north (m, world frame).
    pub y: f64,
    /// Radius (m).
    pub radius: f64,
    /// Echo amplitude (gray levels before gain and speckle).
    pub strength: f64,
}

/// Scenario and sensor parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
// serde keeps the old type name, so parse errors read as before the rename.
#[serde(rename = "SimConfig")]
pub struct SonarSimConfig {
    /// Scenario name ("tank", "field", …).
    pub name: String,
    /// Seed of every random draw (the run is deterministic given it).
    pub seed: u64,
    /// Sensor kind rendered.
    pub sensor: Sensor,
    /// Image geometry of every frame.
    pub polar: Polar,
    /// Number of frames.
    pub frames: usize,
    /// Interval between frames (s); a mechanical head sweeps the sector in this time.
    pub frame_dt: f64,
    /// Initial vehicle state [x, y, ψ, ẋ, ẏ, ψ̇] (world frame; m, rad, m/s, rad/s).
    pub v0: [f64; 6],
    /// White acceleration σ (m/s², m/s², rad/s²) of the truth motion.
    pub sigma_acc: [f64; 3],
    /// The static targets.
    pub targets: Vec<SimTarget>,
    /// Probability of detection of a target in view, (0, 1].
    pub p_d: f64,
    /// Mean number of clutter returns per frame (Poisson).
    pub clutter_per_frame: f64,
    /// Background mean amplitude (gray).
    pub background: f64,
    /// Residual range-gain exponent α.
    pub gain_exponent: f64,
    /// Two-way beam width (rad): bearing blur of echoes.
    pub beamwidth: f64,
    /// Multiply echoes by Rayleigh speckle.
    pub speckle: bool,
    /// Observation-level noise: range σ (m), bearing σ (rad), floor σ (m).
    pub sigma_range: f64,
    /// Bearing σ (rad) of observation-level returns.
    pub sigma_bearing: f64,
    /// Isotropic floor σ (m) of observation-level returns.
    pub sigma_floor: f64,
}

impl SonarSimConfig {
    /// The paper's tank: two cylinders, a mechanically scanned head (675 kHz, 5 m range,
    /// 0.05 m bins, 90° sector in 1° steps), one frame per 2 s, a slow vehicle (≈ 1.3 m
    /// over the run).
    pub fn tank(seed: u64) -> Self {
        Self {
            name: "tank".into(),
            seed,
            sensor: Sensor::Mechanical,
            polar: Polar::sector(0.0, 5.0, FRAC_PI_2, 90, 100),
            frames: 48,
            frame_dt: 2.0,
            v0: [0.0, 0.0, 0.0, 0.012, 0.002, 0.0015],
            sigma_acc: [0.0006, 0.0006, 0.0002],
            targets: vec![
                SimTarget {
                    x: 3.2,
                    y: 0.9,
                    radius: 0.1,
                    strength: 220.0,
                },
                SimTarget {
                    x: 3.6,
                    y: -0.8,
                    radius: 0.1,
                    strength: 220.0,
                },
            ],
            p_d: 0.95,
            clutter_per_frame: 0.5,
            background: 35.0,
            gain_exponent: 0.5,
            beamwidth: 1.5f64.to_radians(),
            speckle: true,
            sigma_range: 0.03,
            sigma_bearing: 0.6f64.to_radians(),
            sigma_floor: 0.01,
        }
    }

    /// The field run: two rows of pier legs, a multibeam (SeaBat 6012-like: 455 kHz, 60 beams
    /// over 90°, 10 m, 0.05 m bins) at 5 frames/s, the vehicle moving along the pier at
    /// 0.25 m/s, P_D = 0.9 and 2 clutter returns per frame.
    pub fn field(seed: u64) -> Self {
        let mut targets = Vec::new();
        for k in 0..6 {
            let x = 3.0 + 2.6 * k as f64;
            targets.push(SimTarget {
                x,
                y: 2.2,
                radius: 0.22,
                strength: 210.0,
            });
            targets.push(SimTarget {
                x: x + 1.3,
                y: -2.4,
                radius: 0.22,
                strength: 210.0,
            });
        }
        Self {
            name: "field".into(),
            seed,
            sensor: Sensor::Multibeam,
            polar: Polar::sector(0.0, 10.0, FRAC_PI_2, 60, 200),
            frames: 150,
            frame_dt: 0.2,
            v0: [0.0, 0.0, 0.0, 0.25, 0.0, 0.0],
            sigma_acc: [0.01, 0.01, 0.004],
            targets,
            p_d: 0.9,
            clutter_per_frame: 2.0,
            background: 35.0,
            gain_exponent: 0.5,
            beamwidth: 1.5f64.to_radians(),
            speckle: true,
            sigma_range: 0.05,
            sigma_bearing: 0.8f64.to_radians(),
            sigma_floor: 0.02,
        }
    }

    /// Scan duration written to the sidecars (the frame interval for a mechanical head).
    pub fn scan_duration(&self) -> f64 {
        if self.sensor == Sensor::Mechanical {
            self.frame_dt
        } else {
            0.0
        }
    }

    /// Checks the numbers (named field on error).
    pub fn validate(&self) -> Result<(), String> {
        let pos = |v: f64, n: &str| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("{n} = {v} must be a finite number > 0"))
            }
        };
        pos(self.frame_dt, "frame_dt")?;
        pos(self.polar.range_max - self.polar.range_min, "range span")?;
        if self.frames == 0 {
            return Err("frames must be ≥ 1".into());
        }
        if !(0.0..=1.0).contains(&self.p_d) {
            return Err(format!("p_d = {} must be in [0, 1]", self.p_d));
        }
        if !(self.clutter_per_frame.is_finite() && self.clutter_per_frame >= 0.0) {
            return Err(format!(
                "clutter_per_frame = {} must be ≥ 0",
                self.clutter_per_frame
            ));
        }
        if self.sensor == Sensor::SideScan {
            return Err("the simulator renders polar sensors only (mechanical, multibeam)".into());
        }
        Ok(())
    }

    /// Frame acquisition start times.
    pub(crate) fn frame_time(&self, k: usize) -> f64 {
        k as f64 * self.frame_dt
    }

    /// Reference time of frame `k`: the middle of the sweep for mechanical heads.
    pub(crate) fn reference_time(&self, k: usize) -> f64 {
        self.frame_time(k) + 0.5 * self.scan_duration()
    }
}

/// Truth vehicle states [x, y, ψ, ẋ, ẏ, ψ̇] at the frame start times 0..=frames (one
/// extra so a mechanical sweep's last columns can be interpolated).
pub fn trajectory(cfg: &SonarSimConfig, rng: &mut rand_pcg::Pcg64) -> Vec<[f64; 6]> {
    let mut v = cfg.v0;
    let mut out = vec![v];
    let dt = cfg.frame_dt;
    for _ in 0..cfg.frames {
        for a in 0..3 {
            let acc = if cfg.sigma_acc[a] > 0.0 {
                Normal::new(0.0, cfg.sigma_acc[a])
                    .map(|n| n.sample(rng))
                    .unwrap_or(0.0)
            } else {
                0.0
            };
            v[a] += v[a + 3] * dt + 0.5 * acc * dt * dt;
            v[a + 3] += acc * dt;
        }
        v[2] = wrap_pi(v[2]);
        out.push(v);
    }
    out
}

/// Pose (x, y, ψ) at time `t` on the truth trajectory (constant acceleration within an
/// interval is approximated by linear interpolation of position and heading).
fn pose_at(cfg: &SonarSimConfig, traj: &[[f64; 6]], t: f64) -> [f64; 3] {
    let u = (t / cfg.frame_dt).max(0.0);
    let k = (u.floor() as usize).min(traj.len() - 2);
    let f = (u - k as f64).clamp(0.0, 1.0);
    let (a, b) = (traj[k], traj[k + 1]);
    [
        a[0] + f * (b[0] - a[0]),
        a[1] + f * (b[1] - a[1]),
        wrap_pi(a[2] + f * wrap_pi(b[2] - a[2])),
    ]
}

pub use crate::sonar::frame::{to_head, to_world};

/// A return to render or observe, in the head frame.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Echo {
    x: f64,
    y: f64,
    radius: f64,
    strength: f64,
}

/// What one simulated frame contains.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameTruth {
    /// Index of targets rendered (detected) in this frame.
    pub detected: Vec<usize>,
    /// Clutter returns (head frame x, y, radius).
    pub clutter: Vec<[f64; 3]>,
}

fn unit_rayleigh(rng: &mut rand_pcg::Pcg64) -> f64 {
    // Rayleigh with mean 1: σ = 1/√(π/2).
    let u: f64 = rng.gen_range(f64::MIN_POSITIVE..1.0);
    (1.0 / (PI / 2.0).sqrt()) * (-2.0 * u.ln()).sqrt()
}

fn random_clutter(cfg: &SonarSimConfig, rng: &mut rand_pcg::Pcg64) -> Vec<Echo> {
    let n = if cfg.clutter_per_frame > 0.0 {
        Poisson::new(cfg.clutter_per_frame)
            .map(|p| p.sample(rng) as usize)
            .unwrap_or(0)
    } else {
        0
    };
    let p = cfg.polar;
    let (lo, hi) = (
        p.bearing_start.min(p.bearing_end),
        p.bearing_start.max(p.bearing_end),
    );
    let rmin = p.range_min.max(0.5);
    (0..n)
        .map(|_| {
            let r = rng.gen_range(rmin * rmin..p.range_max * p.range_max).sqrt();
            let b = rng.gen_range(lo..hi);
            Echo {
                x: r * b.cos(),
                y: r * b.sin(),
                radius: rng.gen_range(0.06..0.16),
                strength: rng.gen_range(170.0..230.0),
            }
        })
        .collect()
}

/// Renders frame `k` (its sidecar metadata, image and what it contains).
fn render(
    cfg: &SonarSimConfig,
    traj: &[[f64; 6]],
    k: usize,
    rng: &mut rand_pcg::Pcg64,
) -> (FrameMeta, Gray8, FrameTruth) {
    let p = cfg.polar;
    let g = Geometry::Polar(p);
    let meta = FrameMeta {
        time: cfg.frame_time(k),
        sensor: cfg.sensor,
        geometry: g,
        image: None,
        scan_duration: cfg.scan_duration(),
        sweep: crate::sonar::frame::Sweep::LeftToRight,
    };
    let detected: Vec<usize> = (0..cfg.targets.len())
        .filter(|_| rng.gen_bool(cfg.p_d))
        .collect();
    let clutter = random_clutter(cfg, rng);
    let (w, h) = (p.beams, p.range_bins);
    let mut img = Gray8::new(w, h).expect("simulator frame size");
    let r_ref = 0.5 * (p.range_min + p.range_max);
    let dr = p.dr();
    let mut echoes: Vec<Echo> = Vec::with_capacity(detected.len() + clutter.len());
    for i in 0..w {
        let pose = pose_at(cfg, traj, meta.column_time(i as f64));
        echoes.clear();
        for &t in &detected {
            let tg = cfg.targets[t];
            let [x, y] = to_head(pose, [tg.x, tg.y]);
            echoes.push(Echo {
                x,
                y,
                radius: tg.radius,
                strength: tg.strength,
            });
        }
        echoes.extend(clutter.iter().copied());
        // Shadows are cast by every target, detected or not (a miss is a weak echo).
        let shadows: Vec<(f64, f64, f64)> = cfg
            .targets
            .iter()
            .map(|tg| {
                let [x, y] = to_head(pose, [tg.x, tg.y]);
                let r = x.hypot(y);
                (r, y.atan2(x), (tg.radius / r.max(1e-3)).min(1.0))
            })
            .collect();
        let th = p.bearing_of_col(i as f64);
        let (sn, cs) = th.sin_cos();
        for j in 0..h {
            let r = p.range_of_row(j as f64);
            let (x, y) = (r * cs, r * sn);
            let gain = (r.max(0.2) / r_ref).powf(-cfg.gain_exponent);
            let mut bg = cfg.background;
            for &(tr, tb, half) in &shadows {
                if r > tr && wrap_pi(th - tb).abs() < half {
                    bg *= 0.3;
                }
            }
            let wblur = (0.5 * r * cfg.beamwidth).max(dr);
            let mut e: f64 = 0.0;
            for ec in &echoes {
                let d = (x - ec.x).hypot(y - ec.y);
                let s = if d <= ec.radius {
                    1.0
                } else {
                    let u = (d - ec.radius) / wblur;
                    if u > 4.0 {
                        0.0
                    } else {
                        (-0.5 * u * u).exp()
                    }
                };
                e = e.max(ec.strength * s);
            }
            // Diffuse background is fully developed speckle (Rayleigh); a strong specular
            // echo fluctuates much less (Rician-like: 70 % steady + 30 % Rayleigh).
            let a = match (cfg.speckle, e > bg) {
                (false, _) => gain * bg.max(e),
                (true, false) => gain * bg * unit_rayleigh(rng),
                (true, true) => gain * e * (0.7 + 0.3 * unit_rayleigh(rng)),
            };
            img.set(i, j, a.round().clamp(0.0, 255.0) as u8);
        }
    }
    let truth = FrameTruth {
        detected,
        clutter: clutter.iter().map(|c| [c.x, c.y, c.radius]).collect(),
    };
    (meta, img, truth)
}

/// Ground truth of a configuration: poses at the frame reference times (and one per frame
/// start when the head sweeps), targets with their footprint area and φ1 of a disc.
fn truth_of(cfg: &SonarSimConfig, traj: &[[f64; 6]]) -> SonarTruth {
    let mut times: Vec<f64> = (0..=cfg.frames).map(|k| cfg.frame_time(k)).collect();
    if cfg.scan_duration() > 0.0 {
        times.extend((0..cfg.frames).map(|k| cfg.reference_time(k)));
        times.sort_by(|a, b| a.total_cmp(b));
    }
    let poses = times
        .iter()
        .map(|&t| {
            let p = pose_at(cfg, traj, t);
            TruthPose {
                time: t,
                x: p[0],
                y: p[1],
                psi: p[2],
            }
        })
        .collect();
    let targets = cfg
        .targets
        .iter()
        .enumerate()
        .map(|(id, t)| TruthTarget {
            id,
            x: t.x,
            y: t.y,
            size: PI * t.radius * t.radius,
            phi1: 1.0 / (2.0 * PI),
            radius: t.radius,
        })
        .collect();
    SonarTruth { poses, targets }
}

/// A simulated sequence in memory.
#[derive(Clone, Debug)]
pub struct SimSequence {
    /// Per frame: the sidecar, the rendered image and the truth of its echoes.
    pub frames: Vec<(FrameMeta, Gray8, FrameTruth)>,
    /// Ground truth of the whole sequence.
    pub truth: SonarTruth,
}

/// Renders every frame of `cfg` (seeded, deterministic).
pub fn simulate(cfg: &SonarSimConfig) -> Result<SimSequence, String> {
    cfg.validate()?;
    let mut rng = rand_pcg::Pcg64::seed_from_u64(cfg.seed);
    let traj = trajectory(cfg, &mut rng);
    let frames = (0..cfg.frames)
        .map(|k| render(cfg, &traj, k, &mut rng))
        .collect();
    Ok(SimSequence {
        frames,
        truth: truth_of(cfg, &traj),
    })
}

/// Writes a simulated sequence to `dir` (`frame_0000.png/.toml`, …, `truth.json`,
/// `sequence.toml` with the scenario and recommended pipeline settings).
pub fn write_sequence(cfg: &SonarSimConfig, dir: &Path) -> Result<SimSequence, SonarError> {
    let seq = simulate(cfg).map_err(|reason| SonarError::Field {
        path: dir.into(),
        field: "simulator",
        reason,
    })?;
    std::fs::create_dir_all(dir).map_err(|source| SonarError::Io {
        path: dir.into(),
        source,
    })?;
    for (k, (meta, img, _)) in seq.frames.iter().enumerate() {
        Frame::save(meta, img, dir, &format!("frame_{k:04}"))?;
    }
    seq.truth.save(&dir.join("truth.json"))?;
    let settings = SequenceSettings::for_sim(cfg);
    let text = settings.to_toml();
    let p = dir.join(SEQUENCE_SETTINGS);
    crate::output::write_bytes(&p, text.as_bytes())?;
    Ok(seq)
}

pub use crate::sonar::settings::{SequenceSettings, SEQUENCE_SETTINGS};

impl SequenceSettings {
    /// The settings that suit a simulated sequence of `cfg` (levels and its noise model).
    pub fn for_sim(cfg: &SonarSimConfig) -> Self {
        Self {
            name: cfg.name.clone(),
            median: Some(if cfg.sensor == Sensor::Mechanical {
                5
            } else {
                3
            }),
            low: Some("100".into()),
            high: Some("140".into()),
            detection: None,
            min_area: Some(3),
            sigma_range: Some(cfg.sigma_range),
            sigma_bearing: Some(cfg.sigma_bearing),
            sigma_floor: Some(cfg.sigma_floor),
            // Rendered blobs are the disc widened by the beam blur; their size varies with
            // range by about half the disc area.
            sigma_size: Some(
                0.5 * cfg
                    .targets
                    .iter()
                    .map(|t| PI * t.radius * t.radius)
                    .fold(0.01, f64::max),
            ),
            sigma_phi1: Some(0.03),
            // The simulator's exact process noise: the map is consistent with it (exact-noise
            // NEES inside the 95 % interval since the prior is predicted to the first
            // frame's reference time; see the README).
            sigma_acc: Some(cfg.sigma_acc),
            p_d: Some(cfg.p_d),
            clutter_per_frame: Some(cfg.clutter_per_frame),
            v0: Some(cfg.v0),
            v0_sigma: Some([
                1e-3,
                1e-3,
                1e-4,
                (2.0 * cfg.v0[3].hypot(cfg.v0[4])).max(0.02),
                (2.0 * cfg.v0[3].hypot(cfg.v0[4])).max(0.02),
                (2.0 * cfg.v0[5].abs()).max(0.005),
            ]),
            // the simulator's vehicle accelerates in x and y independently (it slips)
            lateral_velocity_sigma: None,
        }
    }
}

/// Observation-level frames: `(reference time, returns)` per frame.
pub type SimFrames = Vec<(f64, Vec<SimReturn>)>;

/// One observation-level return (head frame at the frame's reference time).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimReturn {
    /// Head-frame x (m, forward).
    pub x: f64,
    /// Head-frame y (m, left).
    pub y: f64,
    /// Blob footprint area (m²).
    pub size: f64,
    /// First invariant moment φ1 of the blob.
    pub phi1: f64,
    /// True target index, `None` for clutter.
    pub target: Option<usize>,
}

/// Observation-level simulation of `cfg`: per frame, `(reference time, returns)`; plus the
/// truth. Targets inside the sector (shrunk by one beam width and 0.2 m of range) are
/// detected with `P_D`; positions get polar Gaussian noise (σ_r, σ_θ) plus an isotropic
/// floor; sizes and φ1 get 10 % and 0.01 noise.
pub fn observe(cfg: &SonarSimConfig) -> Result<(SimFrames, SonarTruth), String> {
    cfg.validate()?;
    let mut rng = rand_pcg::Pcg64::seed_from_u64(cfg.seed);
    let traj = trajectory(cfg, &mut rng);
    let p = cfg.polar;
    let mid = 0.5 * (p.bearing_start + p.bearing_end);
    let half = 0.5 * (p.bearing_end - p.bearing_start).abs() - cfg.beamwidth;
    let n01 = Normal::new(0.0, 1.0).expect("unit normal");
    let mut frames = Vec::with_capacity(cfg.frames);
    for k in 0..cfg.frames {
        let t = cfg.reference_time(k);
        let pose = pose_at(cfg, &traj, t);
        let mut rets = Vec::new();
        for (i, tg) in cfg.targets.iter().enumerate() {
            let [x, y] = to_head(pose, [tg.x, tg.y]);
            let (r, b) = (x.hypot(y), y.atan2(x));
            let inside =
                r > p.range_min + 0.2 && r < p.range_max - 0.2 && wrap_pi(b - mid).abs() < half;
            if !inside || !rng.gen_bool(cfg.p_d) {
                continue;
            }
            let rn = r + cfg.sigma_range * n01.sample(&mut rng);
            let bn = b + cfg.sigma_bearing * n01.sample(&mut rng);
            let size = PI * tg.radius * tg.radius;
            rets.push(SimReturn {
                x: rn * bn.cos() + cfg.sigma_floor * n01.sample(&mut rng),
                y: rn * bn.sin() + cfg.sigma_floor * n01.sample(&mut rng),
                size: size * (1.0 + 0.1 * n01.sample(&mut rng)),
                phi1: 1.0 / (2.0 * PI) + 0.01 * n01.sample(&mut rng),
                target: Some(i),
            });
        }
        for c in random_clutter(cfg, &mut rng) {
            rets.push(SimReturn {
                x: c.x,
                y: c.y,
                size: PI * c.radius * c.radius * rng.gen_range(0.5..2.0),
                phi1: 1.0 / (2.0 * PI) + rng.gen_range(0.0..0.1),
                target: None,
            });
        }
        // Shuffle so order carries no information.
        for a in (1..rets.len()).rev() {
            let b = rng.gen_range(0..=a);
            rets.swap(a, b);
        }
        frames.push((t, rets));
    }
    Ok((frames, truth_of(cfg, &traj)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small_tank() -> SonarSimConfig {
        let mut c = SonarSimConfig::tank(7);
        c.frames = 4;
        c
    }

    #[test]
    fn deterministic_and_seeded() {
        let a = simulate(&small_tank()).unwrap();
        let b = simulate(&small_tank()).unwrap();
        assert_eq!(a.frames[3].1, b.frames[3].1);
        let mut c = small_tank();
        c.seed = 8;
        let c = simulate(&c).unwrap();
        assert_ne!(a.frames[3].1, c.frames[3].1);
    }

    #[test]
    fn targets_are_bright_where_truth_puts_them() {
        let mut cfg = small_tank();
        cfg.p_d = 1.0;
        cfg.clutter_per_frame = 0.0;
        let s = simulate(&cfg).unwrap();
        let (meta, img, ft) = &s.frames[0];
        assert_eq!(ft.detected, vec![0, 1]);
        for tg in &cfg.targets {
            // Frame 0 column time ≈ pose near the start; the vehicle barely moved.
            let pose = [0.0, 0.0, 0.0];
            let [x, y] = to_head(pose, [tg.x, tg.y]);
            let [px, py] = meta.geometry.head_to_pixel(x, y).unwrap();
            let mut sum = 0.0;
            for dy in -1..=1i64 {
                for dx in -1..=1i64 {
                    sum += img.get_clamped(px.round() as i64 + dx, py.round() as i64 + dy) as f64;
                }
            }
            assert!(
                sum / 9.0 > 120.0,
                "target at ({px},{py}) mean {}",
                sum / 9.0
            );
        }
        // Background is dark on average.
        let mean = img.data.iter().map(|&v| v as f64).sum::<f64>() / img.data.len() as f64;
        assert!(mean < 60.0, "{mean}");
    }

    #[test]
    fn speckle_is_rayleigh_with_unit_mean() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
        let n = 20000;
        let v: Vec<f64> = (0..n).map(|_| unit_rayleigh(&mut rng)).collect();
        let mean = v.iter().sum::<f64>() / n as f64;
        let m2 = v.iter().map(|x| x * x).sum::<f64>() / n as f64;
        assert!((mean - 1.0).abs() < 0.02, "{mean}");
        // E[R²] = 2σ² = 4/π for a unit-mean Rayleigh.
        assert!((m2 - 4.0 / PI).abs() < 0.03, "{m2}");
    }

    #[test]
    fn writes_a_readable_sequence() {
        let d = std::env::temp_dir().join(format!("vigil-sim-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        write_sequence(&small_tank(), &d).unwrap();
        let seq = crate::sonar::frame::SonarSequence::open(&d).unwrap();
        assert_eq!(seq.len(), 4);
        assert_eq!(seq.frames[1].1.scan_duration, 2.0);
        let t = seq.truth.as_ref().unwrap();
        assert_eq!(t.targets.len(), 2);
        assert!(t.pose_at(seq.frames[3].1.time + 1.0).is_some());
        let s = SequenceSettings::load(&d).unwrap().unwrap();
        assert_eq!(s.median, Some(5));
    }

    #[test]
    fn observation_level_noise_matches_config() {
        let mut cfg = SonarSimConfig::field(3);
        cfg.frames = 60;
        cfg.clutter_per_frame = 0.0;
        cfg.p_d = 1.0;
        cfg.sigma_floor = 0.0;
        let (frames, truth) = observe(&cfg).unwrap();
        let mut rng = rand_pcg::Pcg64::seed_from_u64(cfg.seed);
        let traj = trajectory(&cfg, &mut rng);
        let (mut n, mut se_r) = (0usize, 0.0);
        for (t, rets) in &frames {
            let pose = pose_at(&cfg, &traj, *t);
            for r in rets {
                let tg = truth.targets[r.target.unwrap()];
                let [x, y] = to_head(pose, [tg.x, tg.y]);
                se_r += (r.x.hypot(r.y) - x.hypot(y)).powi(2);
                n += 1;
            }
        }
        assert!(n > 200, "{n}");
        let sr = (se_r / n as f64).sqrt();
        assert!(
            (sr - cfg.sigma_range).abs() < 0.15 * cfg.sigma_range,
            "{sr}"
        );
    }
}
