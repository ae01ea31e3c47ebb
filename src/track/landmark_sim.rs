//! Landmark world simulator (`vigil sim landmarks`): a vehicle drives loops through a park
//! of point landmarks (tree trunks) with wheel odometry and a range–bearing sensor, the
//! setting of outdoor landmark logs (ids removed).
//!
//! * Park: 150–200 landmarks (drawn per seed) scattered within 28 m of the route, at least
//!   2 m apart, each a trunk of radius 0.1–0.4 m.
//! * Route: a closed loop of 10 waypoints 50–110 m from the park centre, driven lap after
//!   lap with each lap's waypoints jittered (σ 8 m), at 2–3 m/s (slower in turns), pure
//!   pursuit steering, one odometry step per `dt` (default 0.1 s, 7,000 steps ≈ 1.7 km,
//!   three laps: sparse revisits after ~4 minutes of drift).
//! * Odometry (differs from the filter's white-noise assumption, drawn per seed): a wheel
//!   scale error of 1–3 %, a gyro bias of 0.1–0.3 °/s (random sign), Student-t (ν = 3)
//!   noise, and rare wheel slips (0.5 % of steps, 6× noise). The variances written to the
//!   CSV are the white part's, times a factor 0.9–1.6 (a user's datasheet guess): the bias
//!   is not in them. Dead reckoning drifts by 100 m or more over a full run.
//! * Sensor: a scan every `scan_every` steps, range ≤ 30 m over 180° ahead; detection
//!   probability falling linearly with range (0.90–0.98 near, 0.60–0.80 at 30 m, drawn per
//!   seed), trunks hidden behind nearer trunks (occlusion), range/bearing noise Student-t
//!   (ν = 4) with σ_r 0.05–0.2 m, σ_θ 0.5–1.5° (drawn per seed; the CSV states σ², not the
//!   heavy tails), and Poisson clutter 0.3–2 per scan uniform over the sector.
//! * Frames exist only where there are sightings; the odometry rows between them are
//!   composed by the reader ([`crate::app::cml_io::read_odometry_csv`]).
//!
//! Files ([`LandmarkWorld::write`]): `observations.csv`
//! (`time,range,bearing,r_rr,r_bb,target`), `odometry.csv`
//! (`time,dx,dy,dpsi,q_xx,q_yy,q_psi`), `truth.json` (poses at every step, landmarks), and
//! `landmark_sim.json` (configuration, the drawn noise model, distance, dead-reckoning
//! error).
#![allow(non_snake_case)]

use crate::slam::{wrap_angle, Observation, ObservationFrame, Odometry};
use crate::sonar::frame::{SonarTruth, TruthPose, TruthTarget};
use crate::track::odometry::{compose, identity};
use nalgebra::{Matrix2, Matrix3, Matrix4};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal, Poisson, StudentT};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Simulator settings (the noise model is drawn from the seed, see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LandmarkSimConfig {
    /// Seed of the world: landmarks, route and noise model are all drawn from it.
    pub seed: u64,
    /// Odometry steps.
    pub steps: usize,
    /// Odometry period (s).
    pub dt: f64,
    /// Number of landmarks (`None`: 150–200 drawn from the seed).
    pub landmarks: Option<usize>,
    /// Sensor range (m) and span (rad, centred ahead).
    pub range_max: f64,
    /// Sensor span (rad), centred on the vehicle heading.
    pub span: f64,
    /// A scan every this many odometry steps.
    pub scan_every: usize,
    /// Mean clutter sightings per scan (`None`: 0.3–2 drawn from the seed).
    pub clutter: Option<f64>,
}

impl Default for LandmarkSimConfig {
    fn default() -> Self {
        LandmarkSimConfig {
            seed: 1,
            steps: 7000,
            dt: 0.1,
            landmarks: None,
            range_max: 30.0,
            span: std::f64::consts::PI,
            scan_every: 1,
            clutter: None,
        }
    }
}

impl LandmarkSimConfig {
    /// Checks sizes and ranges up front; the error names the setting.
    pub fn validate(&self) -> Result<(), String> {
        if self.steps == 0 || self.steps > 2_000_000 {
            return Err(format!("steps = {} (expected 1..=2000000)", self.steps));
        }
        if !(self.dt.is_finite() && self.dt > 0.0 && self.dt <= 10.0) {
            return Err(format!("dt = {} (expected 0 < dt ≤ 10 s)", self.dt));
        }
        if let Some(n) = self.landmarks {
            if n == 0 || n > 20_000 {
                return Err(format!("landmarks = {n} (expected 1..=20000)"));
            }
        }
        if !(self.range_max.is_finite() && self.range_max > 1.0 && self.range_max <= 1000.0) {
            return Err(format!(
                "range_max = {} (expected 1 < r ≤ 1000 m)",
                self.range_max
            ));
        }
        if !(self.span.is_finite() && self.span > 0.0 && self.span <= 2.0 * std::f64::consts::PI) {
            return Err(format!("span = {} rad (expected 0 < span ≤ 2π)", self.span));
        }
        if self.scan_every == 0 {
            return Err("scan_every = 0 (expected ≥ 1)".into());
        }
        if let Some(c) = self.clutter {
            if !(c.is_finite() && (0.0..=100.0).contains(&c)) {
                return Err(format!("clutter = {c} (expected 0..=100 per scan)"));
            }
        }
        Ok(())
    }
}

/// The noise model drawn for one seed (written to `landmark_sim.json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LandmarkNoise {
    /// Wheel odometry scale (true distance × this is measured).
    pub odo_scale: f64,
    /// Gyro bias (rad/s) added to the measured turn.
    pub gyro_bias: f64,
    /// White odometry noise 1σ: per metre travelled (fraction), lateral (m/step), turn
    /// (rad/step); Student-t ν = 3 scaled to these σ.
    pub sigma_dist_rel: f64,
    /// Lateral odometry noise 1σ (m per step).
    pub sigma_lateral: f64,
    /// Turn odometry noise 1σ (rad per step).
    pub sigma_turn: f64,
    /// Probability of a slip step (6× noise).
    pub slip_prob: f64,
    /// Factor applied to the white σ² written to the CSV.
    pub reported_q_factor: f64,
    /// Range / bearing noise 1σ (m, rad), Student-t ν = 4.
    pub sigma_range: f64,
    /// Bearing noise 1σ (rad).
    pub sigma_bearing: f64,
    /// Detection probability at zero range and at `range_max`.
    pub p_d_near: f64,
    /// Detection probability at `range_max` (falls linearly from `p_d_near`).
    pub p_d_far: f64,
    /// Mean clutter sightings per scan.
    pub clutter: f64,
    /// Vehicle speed (m/s) on straights.
    pub speed: f64,
}

/// One sighting (sensor frame).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Sighting {
    /// Range from the sensor (m).
    pub range: f64,
    /// Bearing in the sensor frame (rad, 0 straight ahead, positive to the left).
    pub bearing: f64,
    /// True landmark index (`None`: clutter).
    pub target: Option<usize>,
}

/// A generated landmark world with its log.
#[derive(Debug, Clone)]
pub struct LandmarkWorld {
    /// The settings the world was generated with.
    pub config: LandmarkSimConfig,
    /// The noise model drawn for the seed.
    pub noise: LandmarkNoise,
    /// Landmark positions (world) and trunk radii.
    pub landmarks: Vec<[f64; 2]>,
    /// Trunk radius (m) of each landmark, same order as `landmarks`.
    pub radii: Vec<f64>,
    /// True pose at step k (time k·dt), k = 0..=steps.
    pub poses: Vec<[f64; 3]>,
    /// Measured odometry of step k (from time (k−1)·dt to k·dt), k = 1..=steps
    /// (index k − 1), with the covariance written to the CSV.
    pub odometry: Vec<Odometry>,
    /// Scans with at least one sighting: (step, sightings in random order).
    pub scans: Vec<(usize, Vec<Sighting>)>,
}

/// Summary figures of a world.
#[derive(Debug, Clone, Serialize)]
pub struct LandmarkSimSummary {
    /// Number of landmarks in the world.
    pub landmarks: usize,
    /// Landmarks with at least one sighting.
    pub landmarks_seen: usize,
    /// Odometry steps.
    pub steps: usize,
    /// Scans with at least one sighting (observation frames).
    pub frames: usize,
    /// All sightings, clutter included.
    pub sightings: usize,
    /// Clutter sightings.
    pub clutter_sightings: usize,
    /// Distance driven (m, sum of true pose steps).
    pub distance_m: f64,
    /// Dead reckoning (measured odometry composed from the true start) at the end.
    pub dead_reckoning_final_error_m: f64,
    /// Largest dead-reckoning error over the run.
    pub dead_reckoning_max_error_m: f64,
}

fn student(rng: &mut impl Rng, nu: f64) -> f64 {
    // unit-variance Student-t
    let t: f64 = StudentT::new(nu).expect("ν > 0").sample(rng);
    t * ((nu - 2.0) / nu).sqrt()
}

fn step_pose(p: [f64; 3], v: f64, w: f64, dt: f64) -> ([f64; 3], [f64; 3]) {
    // constant twist over dt: local motion (dx, dy, dψ)
    let th = w * dt;
    let (dx, dy) = if th.abs() < 1e-9 {
        (v * dt, 0.5 * v * dt * th)
    } else {
        (v / w * th.sin(), v / w * (1.0 - th.cos()))
    };
    let (s, c) = p[2].sin_cos();
    (
        [
            p[0] + c * dx - s * dy,
            p[1] + s * dx + c * dy,
            wrap_angle(p[2] + th),
        ],
        [dx, dy, th],
    )
}

type SimRng = rand_pcg::Pcg64;

/// The noise model of a seed (see the module docs).
fn draw_noise(cfg: &LandmarkSimConfig, rng: &mut SimRng) -> LandmarkNoise {
    let sign = |rng: &mut SimRng| if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
    LandmarkNoise {
        odo_scale: 1.0 + sign(rng) * rng.gen_range(0.01..0.03),
        gyro_bias: sign(rng) * rng.gen_range(0.1f64..0.3).to_radians(),
        sigma_dist_rel: rng.gen_range(0.01..0.03),
        sigma_lateral: rng.gen_range(0.002..0.005),
        sigma_turn: rng.gen_range(0.001..0.003),
        slip_prob: 0.005,
        reported_q_factor: rng.gen_range(0.9..1.6),
        sigma_range: rng.gen_range(0.05..0.2),
        sigma_bearing: rng.gen_range(0.5f64..1.5).to_radians(),
        p_d_near: rng.gen_range(0.90..0.98),
        p_d_far: rng.gen_range(0.60..0.80),
        clutter: cfg.clutter.unwrap_or_else(|| rng.gen_range(0.3..2.0)),
        speed: rng.gen_range(2.0..3.0),
    }
}

/// The route (a loop of 10 waypoints around the centre, jittered per lap) driven with
/// pure pursuit: the true poses (world frame) and the true local motion of every step.
fn drive(
    cfg: &LandmarkSimConfig,
    noise: &LandmarkNoise,
    rng: &mut SimRng,
) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let nw = 10;
    let base: Vec<[f64; 2]> = (0..nw)
        .map(|k| {
            let a = (k as f64 + rng.gen_range(-0.3..0.3)) / nw as f64 * std::f64::consts::TAU;
            let r = rng.gen_range(50.0..110.0);
            [r * a.cos(), r * a.sin()]
        })
        .collect();
    let jit = Normal::new(0.0, 8.0).expect("σ > 0");
    let r0 = [base[nw - 1][0], base[nw - 1][1]];
    let mut pose = [r0[0], r0[1], (base[0][1] - r0[1]).atan2(base[0][0] - r0[0])];
    let mut poses = Vec::with_capacity(cfg.steps + 1);
    let mut truth_steps = Vec::with_capacity(cfg.steps);
    poses.push(pose);
    let mut wp = 0usize;
    let mut lap_pts = base.clone();
    let w_max = 0.5;
    for _ in 0..cfg.steps {
        let target = lap_pts[wp];
        let (ex, ey) = (target[0] - pose[0], target[1] - pose[1]);
        if ex.hypot(ey) < 6.0 {
            wp += 1;
            if wp == nw {
                wp = 0;
                lap_pts = base
                    .iter()
                    .map(|p| [p[0] + jit.sample(rng), p[1] + jit.sample(rng)])
                    .collect();
            }
        }
        let target = lap_pts[wp];
        let err = wrap_angle((target[1] - pose[1]).atan2(target[0] - pose[0]) - pose[2]);
        let w = (1.2 * err).clamp(-w_max, w_max);
        let v = noise.speed * (1.0 - 0.6 * w.abs() / w_max);
        let (np, d) = step_pose(pose, v, w, cfg.dt);
        pose = np;
        poses.push(pose);
        truth_steps.push(d);
    }
    (poses, truth_steps)
}

/// Landmarks within 28 m of the route (and ≥ 3 m from it), ≥ 2 m apart, with radii.
fn place_landmarks(
    cfg: &LandmarkSimConfig,
    poses: &[[f64; 3]],
    rng: &mut SimRng,
) -> (Vec<[f64; 2]>, Vec<f64>) {
    let n_lm = cfg.landmarks.unwrap_or_else(|| rng.gen_range(150..=200));
    let route: Vec<[f64; 2]> = poses.iter().step_by(10).map(|p| [p[0], p[1]]).collect();
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in &route {
        x0 = x0.min(p[0]);
        x1 = x1.max(p[0]);
        y0 = y0.min(p[1]);
        y1 = y1.max(p[1]);
    }
    let pad = 30.0;
    let mut landmarks: Vec<[f64; 2]> = Vec::with_capacity(n_lm);
    let mut tries = 0usize;
    while landmarks.len() < n_lm && tries < 2_000_000 {
        tries += 1;
        let c = [
            rng.gen_range(x0 - pad..x1 + pad),
            rng.gen_range(y0 - pad..y1 + pad),
        ];
        let d = route
            .iter()
            .map(|p| (p[0] - c[0]).hypot(p[1] - c[1]))
            .fold(f64::MAX, f64::min);
        if !(3.0..=28.0).contains(&d) {
            continue;
        }
        if landmarks
            .iter()
            .any(|l| (l[0] - c[0]).hypot(l[1] - c[1]) < 2.0)
        {
            continue;
        }
        landmarks.push(c);
    }
    let radii: Vec<f64> = (0..landmarks.len())
        .map(|_| rng.gen_range(0.1..0.4))
        .collect();
    (landmarks, radii)
}

/// The measured odometry of every step (scale error, gyro bias, Student-t noise, slips)
/// with the covariance written to the CSV.
fn measure_odometry(
    cfg: &LandmarkSimConfig,
    noise: &LandmarkNoise,
    truth_steps: &[[f64; 3]],
    rng: &mut SimRng,
) -> Vec<Odometry> {
    let q = noise.reported_q_factor;
    let mut odometry = Vec::with_capacity(cfg.steps);
    for d in truth_steps {
        let dist = d[0].hypot(d[1]);
        let slip = if rng.gen_bool(noise.slip_prob) {
            6.0
        } else {
            1.0
        };
        let sd = noise.sigma_dist_rel * dist + 1e-4;
        let dx = d[0] * noise.odo_scale + slip * sd * student(rng, 3.0);
        let dy = d[1] * noise.odo_scale + slip * noise.sigma_lateral * student(rng, 3.0);
        let dpsi = d[2] + noise.gyro_bias * cfg.dt + slip * noise.sigma_turn * student(rng, 3.0);
        odometry.push(Odometry {
            dx,
            dy,
            dpsi,
            Q: Matrix3::from_diagonal(&nalgebra::Vector3::new(
                q * sd * sd,
                q * noise.sigma_lateral.powi(2),
                q * noise.sigma_turn.powi(2),
            )),
        });
    }
    odometry
}

/// One scan from pose `p`: visible, unoccluded, detected landmarks with noise, then
/// clutter, in random order.
#[allow(clippy::too_many_arguments)]
fn scan_once(
    cfg: &LandmarkSimConfig,
    noise: &LandmarkNoise,
    p: [f64; 3],
    landmarks: &[[f64; 2]],
    radii: &[f64],
    pois: Option<&Poisson<f64>>,
    vis: &mut Vec<(f64, f64, usize)>,
    rng: &mut SimRng,
) -> Vec<Sighting> {
    let half = 0.5 * cfg.span;
    let (s, c) = p[2].sin_cos();
    vis.clear();
    for (i, l) in landmarks.iter().enumerate() {
        let (dx, dy) = (l[0] - p[0], l[1] - p[1]);
        if dx.abs() > cfg.range_max + 1.0 || dy.abs() > cfg.range_max + 1.0 {
            continue;
        }
        let (hx, hy) = (c * dx + s * dy, -s * dx + c * dy);
        let r = hx.hypot(hy);
        let b = hy.atan2(hx);
        if r <= cfg.range_max && r > 0.5 && b.abs() <= half {
            vis.push((r, b, i));
        }
    }
    vis.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out = Vec::new();
    for (q_i, &(r, b, i)) in vis.iter().enumerate() {
        let hidden = vis[..q_i]
            .iter()
            .any(|&(rn, bn, n)| wrap_angle(b - bn).abs() < radii[n] / rn);
        if hidden {
            continue;
        }
        let pd = noise.p_d_near + (noise.p_d_far - noise.p_d_near) * (r / cfg.range_max);
        if !rng.gen_bool(pd.clamp(0.0, 1.0)) {
            continue;
        }
        out.push(Sighting {
            range: (r + noise.sigma_range * student(rng, 4.0)).max(0.0),
            bearing: wrap_angle(b + noise.sigma_bearing * student(rng, 4.0)),
            target: Some(i),
        });
    }
    let nc = pois.map_or(0, |p| p.sample(rng) as usize);
    for _ in 0..nc {
        let r = (1.0 + (cfg.range_max.powi(2) - 1.0) * rng.gen::<f64>()).sqrt();
        out.push(Sighting {
            range: r,
            bearing: rng.gen_range(-half..half),
            target: None,
        });
    }
    // ids removed: random order
    for a in (1..out.len()).rev() {
        out.swap(a, rng.gen_range(0..=a));
    }
    out
}

/// Every `scan_every`-th step's scan, kept where it has sightings.
#[allow(clippy::type_complexity)]
fn scan_all(
    cfg: &LandmarkSimConfig,
    noise: &LandmarkNoise,
    poses: &[[f64; 3]],
    landmarks: &[[f64; 2]],
    radii: &[f64],
    rng: &mut SimRng,
) -> Result<Vec<(usize, Vec<Sighting>)>, String> {
    let pois = if noise.clutter > 0.0 {
        Some(Poisson::new(noise.clutter).map_err(|e| e.to_string())?)
    } else {
        None
    };
    let mut scans = Vec::new();
    let mut vis: Vec<(f64, f64, usize)> = Vec::new();
    for k in (cfg.scan_every..=cfg.steps).step_by(cfg.scan_every) {
        let out = scan_once(
            cfg,
            noise,
            poses[k],
            landmarks,
            radii,
            pois.as_ref(),
            &mut vis,
            rng,
        );
        if !out.is_empty() {
            scans.push((k, out));
        }
    }
    Ok(scans)
}

impl LandmarkWorld {
    /// Generates the world and its log (deterministic in `cfg.seed`).
    pub fn generate(cfg: &LandmarkSimConfig) -> Result<Self, String> {
        cfg.validate()?;
        let mut rng = rand_pcg::Pcg64::seed_from_u64(
            0x1a2d_3a4c ^ cfg.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15),
        );
        let noise = draw_noise(cfg, &mut rng);
        let (mut poses, truth_steps) = drive(cfg, &noise, &mut rng);
        let (mut landmarks, radii) = place_landmarks(cfg, &poses, &mut rng);
        // the map frame is the start pose: the vehicle starts at (0, 0) heading 0, so the
        // default `v0` of `vigil cml run` is the true start
        let s0 = poses[0];
        let (ss, cs) = s0[2].sin_cos();
        let to_start = |x: f64, y: f64| {
            let (dx, dy) = (x - s0[0], y - s0[1]);
            [cs * dx + ss * dy, -ss * dx + cs * dy]
        };
        for p in poses.iter_mut() {
            let q = to_start(p[0], p[1]);
            *p = [q[0], q[1], wrap_angle(p[2] - s0[2])];
        }
        for l in landmarks.iter_mut() {
            *l = to_start(l[0], l[1]);
        }
        let odometry = measure_odometry(cfg, &noise, &truth_steps, &mut rng);
        let scans = scan_all(cfg, &noise, &poses, &landmarks, &radii, &mut rng)?;
        Ok(LandmarkWorld {
            config: cfg.clone(),
            noise,
            landmarks,
            radii,
            poses,
            odometry,
            scans,
        })
    }

    /// Time of odometry step / pose `k`.
    pub fn time(&self, k: usize) -> f64 {
        k as f64 * self.config.dt
    }

    /// The observation frames the CSV reader yields for this world (x–y from range–bearing
    /// with the stated covariance, odometry composed between frames), and the truth labels.
    pub fn frames(&self) -> crate::pipeline::cml::LabelledFrames {
        self.frames_inflated(0.0, 0.0)
    }

    /// [`frames`](Self::frames) with every odometry step's covariance inflated by
    /// `diag((σ_s d)², (σ_s d)², (σ_g Δt)²)` (`d` the step's length, `Δt` its duration)
    /// before composition: the filter's allowance for the unmodelled scale error and gyro
    /// bias (see [`LandmarkRunParams::odometry_inflation`]).
    pub fn frames_inflated(
        &self,
        sigma_s: f64,
        sigma_g: f64,
    ) -> crate::pipeline::cml::LabelledFrames {
        let D = Matrix2::new(
            self.noise.sigma_range.powi(2),
            0.0,
            0.0,
            self.noise.sigma_bearing.powi(2),
        );
        let mut frames = Vec::with_capacity(self.scans.len());
        let mut labels = Vec::with_capacity(self.scans.len());
        let mut last = 0usize;
        for (k, sights) in &self.scans {
            let mut acc = identity();
            for m in &self.odometry[last..*k] {
                let mut m = *m;
                let d2 = m.dx * m.dx + m.dy * m.dy;
                m.Q[(0, 0)] += sigma_s * sigma_s * d2;
                m.Q[(1, 1)] += sigma_s * sigma_s * d2;
                m.Q[(2, 2)] += (sigma_g * self.config.dt).powi(2);
                acc = compose(&acc, &m);
            }
            last = *k;
            let obs = sights
                .iter()
                .map(|s| {
                    let (x, y, R) = crate::track::odometry::polar_to_xy(s.range, s.bearing, &D);
                    let mut R4 = Matrix4::zeros();
                    R4.fixed_view_mut::<2, 2>(0, 0).copy_from(&R);
                    R4[(2, 2)] = 0.05f64.powi(2);
                    R4[(3, 3)] = 0.02f64.powi(2);
                    Observation::xy(x, y).with_R(R4)
                })
                .collect();
            let mut f = ObservationFrame::new(self.time(*k), obs);
            f.odometry = Some(acc);
            frames.push(f);
            labels.push(sights.iter().map(|s| s.target).collect());
        }
        (frames, labels)
    }

    /// Ground truth in the `truth.json` format (a pose per step, landmarks with radius).
    pub fn truth(&self) -> SonarTruth {
        SonarTruth {
            poses: self
                .poses
                .iter()
                .enumerate()
                .map(|(k, p)| TruthPose {
                    time: self.time(k),
                    x: p[0],
                    y: p[1],
                    psi: p[2],
                })
                .collect(),
            targets: self
                .landmarks
                .iter()
                .zip(&self.radii)
                .enumerate()
                .map(|(i, (l, r))| TruthTarget {
                    id: i,
                    x: l[0],
                    y: l[1],
                    size: 0.0,
                    phi1: 0.0,
                    radius: *r,
                })
                .collect(),
        }
    }

    /// Dead reckoning: the measured odometry composed from the true start pose, per step.
    pub fn dead_reckoning(&self) -> Vec<[f64; 3]> {
        let mut p = self.poses[0];
        let mut out = Vec::with_capacity(self.poses.len());
        out.push(p);
        for m in &self.odometry {
            let (s, c) = p[2].sin_cos();
            p = [
                p[0] + c * m.dx - s * m.dy,
                p[1] + s * m.dx + c * m.dy,
                wrap_angle(p[2] + m.dpsi),
            ];
            out.push(p);
        }
        out
    }

    /// Initial vehicle state `[x, y, ψ, 0, 0, 0]`: the true start, `[0, 0, 0, …]` (the world
    /// is expressed in the start frame).
    pub fn v0(&self) -> [f64; 6] {
        let p = self.poses[0];
        [p[0], p[1], p[2], 0.0, 0.0, 0.0]
    }

    /// Summary figures: counts of landmarks, frames and sightings, distance driven and the dead-reckoning errors.
    pub fn summary(&self) -> LandmarkSimSummary {
        let dr = self.dead_reckoning();
        let err = |k: usize| (dr[k][0] - self.poses[k][0]).hypot(dr[k][1] - self.poses[k][1]);
        let mut seen = vec![false; self.landmarks.len()];
        let mut sightings = 0;
        let mut clutter = 0;
        for (_, s) in &self.scans {
            for x in s {
                sightings += 1;
                match x.target {
                    Some(i) => seen[i] = true,
                    None => clutter += 1,
                }
            }
        }
        LandmarkSimSummary {
            landmarks: self.landmarks.len(),
            landmarks_seen: seen.iter().filter(|s| **s).count(),
            steps: self.config.steps,
            frames: self.scans.len(),
            sightings,
            clutter_sightings: clutter,
            distance_m: self
                .poses
                .windows(2)
                .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
                .sum(),
            dead_reckoning_final_error_m: err(self.poses.len() - 1),
            dead_reckoning_max_error_m: (0..self.poses.len()).map(err).fold(0.0, f64::max),
        }
    }

    /// Writes `observations.csv`, `odometry.csv`, `truth.json` and `landmark_sim.json` into
    /// `dir` (created). Returns the paths.
    pub fn write(&self, dir: &Path) -> Result<Vec<PathBuf>, String> {
        use std::fmt::Write as _;
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("{}: cannot create: {e}", dir.display()))?;
        let (r_rr, r_bb) = (
            self.noise.sigma_range.powi(2),
            self.noise.sigma_bearing.powi(2),
        );
        let mut obs = String::from(
            "# vigil sim landmarks: one row per sighting (range m, bearing rad, left positive); \
             target = true landmark (-1 clutter), for scoring only\ntime,range,bearing,r_rr,r_bb,target\n",
        );
        for (k, s) in &self.scans {
            let t = self.time(*k);
            for x in s {
                let _ = writeln!(
                    obs,
                    "{t:.3},{:.4},{:.6},{r_rr:.6e},{r_bb:.6e},{}",
                    x.range,
                    x.bearing,
                    x.target.map_or(-1, |i| i as i64)
                );
            }
        }
        let mut odo = String::from(
            "# motion over (previous row, time] in the vehicle frame at its start\ntime,dx,dy,dpsi,q_xx,q_yy,q_psi\n",
        );
        for (k, m) in self.odometry.iter().enumerate() {
            let _ = writeln!(
                odo,
                "{:.3},{:.6},{:.6},{:.7},{:.6e},{:.6e},{:.6e}",
                self.time(k + 1),
                m.dx,
                m.dy,
                m.dpsi,
                m.Q[(0, 0)],
                m.Q[(1, 1)],
                m.Q[(2, 2)]
            );
        }
        let truth = serde_json::to_string(&self.truth()).map_err(|e| e.to_string())?;
        #[derive(Serialize)]
        struct Meta<'a> {
            config: &'a LandmarkSimConfig,
            noise: &'a LandmarkNoise,
            summary: LandmarkSimSummary,
            v0: [f64; 6],
        }
        let meta = serde_json::to_string_pretty(&Meta {
            config: &self.config,
            noise: &self.noise,
            summary: self.summary(),
            v0: self.v0(),
        })
        .map_err(|e| e.to_string())?;
        let mut out = Vec::new();
        for (name, text) in [
            ("observations.csv", obs),
            ("odometry.csv", odo),
            ("truth.json", truth),
            ("landmark_sim.json", meta),
        ] {
            let p = dir.join(name);
            let tmp = dir.join(format!(".{name}.tmp"));
            std::fs::write(&tmp, text)
                .map_err(|e| format!("{}: cannot write: {e}", tmp.display()))?;
            std::fs::rename(&tmp, &p).map_err(|e| format!("{}: cannot write: {e}", p.display()))?;
            out.push(p);
        }
        Ok(out)
    }
}

// ------------------------------------------------------------------- scoring a run

/// Which estimator to score on a landmark world.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum LandmarkEstimator {
    /// Reid's Multiple Hypothesis Tracking ([`super::mht`]).
    Mht,
    /// Global nearest neighbour ([`super::gnn`]).
    Gnn,
    /// Plain nearest-neighbour EKF.
    Nn,
    /// The same EKF given the true associations.
    Known,
}

/// CPU time (s) of the calling thread (`/proc/thread-self/stat` utime + stime), `None`
/// where unavailable.
pub fn thread_cpu_seconds() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/stat").ok()?;
    // fields after the parenthesised command name: state is field 3, utime 14, stime 15
    let rest = &s[s.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ut: f64 = f.get(11)?.parse().ok()?;
    let st: f64 = f.get(12)?.parse().ok()?;
    Some((ut + st) / 100.0)
}

/// Settings of a scored run (a typed configuration: nothing here reads the environment;
/// the acceptance test maps its `VIGIL_LM_*` exploration knobs onto these fields).
#[derive(Debug, Clone, PartialEq)]
pub struct LandmarkRunParams {
    /// Tracker (association) settings.
    pub tracker: super::TrackerParams,
    /// Stochastic-map (EKF) settings.
    pub map: crate::slam::MapParams,
    /// JCBB node budget per frame for MHT / GNN (`None`: off).
    pub jcbb: Option<usize>,
    /// 1σ of the initial pose (the start pose defines the map frame).
    pub v0_sigma: [f64; 3],
    /// Returns inside this χ² probability region of a confirmed landmark never start a
    /// track in MHT / GNN (`None`: off); the plain NN uses the same gap.
    pub new_track_exclusion: Option<f64>,
    /// `(σ_s, σ_g)`: every odometry step's covariance is inflated by
    /// `diag((σ_s d)², (σ_s d)², (σ_g Δt)²)` for every estimator (the CSV variances leave
    /// out the scale error and the gyro bias); `(0, 0)`: the CSV's.
    pub odometry_inflation: (f64, f64),
    /// Loop closure by map matching for MHT / GNN (`None`: off). See
    /// [`super::loop_closure`].
    pub loop_closure: Option<super::loop_closure::LoopClosureParams>,
    /// Score-based (LLR) confirmation for MHT / GNN instead of M-of-N (`None`: M-of-N).
    pub score_confirmation: Option<super::mht::ScoreConfirmation>,
    /// Duplicate merge for MHT / GNN (`None`: off): a tentative track confirmed inside this
    /// χ² probability region of a confirmed landmark becomes that landmark. Off: at
    /// 0.999999 on tuning seeds 1–15 it lifted the GNN (seed 3 0.960 → 0.990; seed 7
    /// 0.770 → 0.711) above the MHT on 6 seeds, and left the MHT's median unchanged.
    pub duplicate_merge: Option<f64>,
    /// Odometry screening before every estimator, the known-association EKF included
    /// (`None`: off). See [`super::odometry::OdometryScreen`].
    pub odometry_screen: Option<super::odometry::OdometryScreen>,
}

impl LandmarkRunParams {
    /// The settings used for landmark logs (README "Landmark logs"): sensor sector as the
    /// field of view, P_D 0.8, 1 clutter and 0.05 new landmarks per scan over the sector,
    /// 2-of-3 confirmation, N-scan 3, no deletion (occluded trunks are "missed" often),
    /// position-only observations, gate 0.9999 (heavy-tailed sightings), no new tracks
    /// inside the 0.999999 region of a landmark, the local-submap EKF (updates touch the
    /// vehicle and the landmarks within sensor range + 5 m plus 7σ, 15 m hysteresis), JCBB
    /// off (it lowered the association on the tuning seeds), loop closure on (default
    /// [`LoopClosureParams`](super::loop_closure::LoopClosureParams)), odometry
    /// inflation σ_s = 2 % of the distance and σ_g = 0.004 rad/s (the CSV's variances
    /// leave out the wheel-scale error and gyro bias; on tuning seeds 1–20 this cut the
    /// median RMSE ratio from 1.36 to 1.06), and the odometry screen
    /// ([`OdometryScreen`](super::odometry::OdometryScreen)) on.
    pub fn for_world(cfg: &LandmarkSimConfig) -> Self {
        let fov = crate::slam::FieldOfView::sector(0.0, cfg.range_max, cfg.span);
        let tracker = super::TrackerParams {
            p_d: 0.8,
            fov: Some(fov),
            delete_misses: 0,
            use_features: false,
            n_scan: 3,
            max_hypotheses: 10,
            confirm_m: 2,
            confirm_n: 3,
            gate_probability: 0.9999,
            revisit_frames: 50,
            confirm_early: true,
            retro_frames: 20,
            ..super::TrackerParams::default()
        }
        .with_counts(1.0, 0.05, fov.area());
        LandmarkRunParams {
            tracker,
            map: crate::slam::MapParams {
                full_pd_check_max_dim: 0,
                local_submap: Some(crate::slam::ekf::LocalSubmap {
                    reach: cfg.range_max + 5.0,
                    margin: 15.0,
                }),
                ..Default::default()
            },
            jcbb: None,
            v0_sigma: [1e-3, 1e-3, 1e-4],
            odometry_inflation: (0.02, 0.004),
            new_track_exclusion: Some(0.999999),
            loop_closure: Some(super::loop_closure::LoopClosureParams::default()),
            score_confirmation: None,
            odometry_screen: Some(super::odometry::OdometryScreen::default()),
            duplicate_merge: None,
        }
    }
}

/// Strict scores of one run on a landmark world.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct LandmarkScore {
    /// Estimator name, lower case (`mht`, `gnn`, `nn`, …).
    pub estimator: String,
    /// Observation frames processed.
    pub frames: usize,
    /// Sightings of true landmarks, and how many went to the one map target that stands
    /// for their landmark (one-to-one: the map target with most of that landmark's returns,
    /// matched greedily so a map target stands for at most one landmark and must be in the
    /// final map). Duplicates, clutter labels and unconfirmed tracks count as wrong.
    pub true_returns: usize,
    /// Correct true returns (see above).
    pub correct: usize,
    /// `correct / true_returns` (0 when there are none).
    pub accuracy: f64,
    /// Clutter sightings among the scored returns.
    pub clutter_returns: usize,
    /// Clutter sightings not put on a map target.
    pub clutter_rejected: usize,
    /// Wrong true returns by kind: on another map target standing for no landmark or for
    /// another one (duplicates, mix-ups), or on none (clutter label, unconfirmed track).
    pub wrong_target: usize,
    /// Wrong true returns on no map target.
    pub wrong_none: usize,
    /// Of `wrong_none`: returns left unassigned before their landmark's map target first
    /// took a return (first sightings, tentative tracks that never confirmed).
    pub none_before_mapped: usize,
    /// Of `wrong_none`: returns left unassigned after their landmark's map target took
    /// its first return (missed re-acquisitions, held revisits, returns outside the gate).
    pub none_while_mapped: usize,
    /// Of `wrong_none`: returns on a target that is not in the final map (deleted or
    /// merged away).
    pub none_lost_target: usize,
    /// Final map targets, those standing for a landmark, and the others (spurious).
    pub map_targets: usize,
    /// Final map targets standing for a landmark.
    pub mapped_landmarks: usize,
    /// Final map targets standing for none (spurious).
    pub spurious: usize,
    /// Landmarks with at least one sighting.
    pub seen_landmarks: usize,
    /// RMS position error (m) of the mapped landmarks (their representative's estimate).
    pub landmark_rmse: f64,
    /// Final position error (m) at the last frame, and dead reckoning's at the same time.
    pub final_error: f64,
    /// Dead reckoning's position error (m) at the same time.
    pub dead_reckoning_error: f64,
    /// Largest position error over the frames.
    pub max_error: f64,
    /// Wall time of the association + map (s).
    pub seconds: f64,
    /// CPU time of the same (s, this thread, from `/proc/thread-self/stat` at 10 ms
    /// resolution; NaN where unavailable): independent of the machine's load.
    pub cpu_seconds: f64,
    /// Map targets removed by loop closure (fused into an older target): 0 when no loop
    /// was closed. A wrong closure distorts the map, so the count is reported.
    pub loop_closure_merges: usize,
    /// Frames whose vehicle pose a re-localisation moved (after an odometry outlier): a
    /// pose jump the motion model did not make, reported so it never passes unseen.
    pub relocalisations: usize,
    /// Frames whose odometry turn the screen replaced (an implausible yaw acceleration,
    /// [`super::odometry::OdometryScreen`]).
    pub odometry_outliers: usize,
    /// Of those, merges whose two targets stood for different landmarks (the majority
    /// landmark of the removed target's own returns differs from the kept target's).
    pub loop_closure_wrong_merges: usize,
    /// Pose `[x, y, ψ]` after every frame.
    #[serde(skip)]
    pub poses: Vec<[f64; 3]>,
    /// Per true landmark index: the map position of its representative (for RMSE
    /// comparisons over a common set).
    #[serde(skip)]
    pub landmark_estimates: Vec<Option<[f64; 2]>>,
}

/// What a run leaves for scoring: per frame the resolved map target of every observation
/// and the pose after the frame, the final map, and the timings.
struct RunTrace {
    final_ids: Vec<Vec<Option<crate::slam::TargetId>>>,
    poses: Vec<[f64; 3]>,
    map: crate::slam::StochasticMap,
    seconds: f64,
    cpu_seconds: f64,
    loop_closure_merges: usize,
    relocalisations: usize,
    /// Loop-closure merges `(removed, kept)` and the unresolved target of every
    /// observation (for judging the merges).
    merges: Vec<(crate::slam::TargetId, crate::slam::TargetId)>,
    raw_ids: Vec<Vec<Option<crate::slam::TargetId>>>,
}

/// The associator `est` (not `Known`) with the settings `p`.
fn make_associator(
    map: crate::slam::StochasticMap,
    est: LandmarkEstimator,
    p: &LandmarkRunParams,
) -> Result<Box<dyn super::Associator>, super::TrackError> {
    let opts = super::AssociatorOptions {
        jcbb: p.jcbb,
        new_track_exclusion: p.new_track_exclusion,
        duplicate_merge: p.duplicate_merge,
        score_confirmation: p.score_confirmation,
        loop_closure: p.loop_closure,
    };
    Ok(match est {
        LandmarkEstimator::Mht => Box::new(opts.mht(map, p.tracker)?),
        LandmarkEstimator::Gnn => Box::new(opts.gnn(map, p.tracker)?),
        _ => Box::new(
            super::NearestNeighbour::new(
                map,
                p.tracker,
                crate::pipeline::cml::NN_NEW_LANDMARK_PROBABILITY,
            )?
            .with_confirmation(p.tracker.confirm_m, p.tracker.confirm_n),
        ),
    })
}

/// What [`run_associator`] returns: per frame the final map target of every observation
/// (through confirmations and loop-closure merges) and the target it was first given
/// (`raw_ids`, before merges), the pose after every frame, the final map and the
/// loop-closure merges `(removed, kept)`.
struct AssocRun {
    final_ids: Vec<Vec<Option<crate::slam::TargetId>>>,
    raw_ids: Vec<Vec<Option<crate::slam::TargetId>>>,
    poses: Vec<[f64; 3]>,
    map: crate::slam::StochasticMap,
    merges: Vec<(crate::slam::TargetId, crate::slam::TargetId)>,
    /// Frames whose pose a re-localisation moved.
    relocalisations: usize,
}

/// Runs an associator over `frames` (see [`AssocRun`]).
fn run_associator(
    mut a: Box<dyn super::Associator>,
    frames: &[ObservationFrame],
) -> Result<AssocRun, super::TrackError> {
    use super::{Association, FrameOutcome, TrackKey};
    use crate::slam::TargetId;
    use std::collections::HashMap;
    let mut committed: HashMap<u64, Vec<Association>> = HashMap::new();
    let mut keys: HashMap<TrackKey, TargetId> = HashMap::new();
    let mut merges: Vec<(TargetId, TargetId)> = Vec::new();
    let mut relocalisations = 0;
    let mut poses = Vec::with_capacity(frames.len());
    let mut take = |out: FrameOutcome| {
        relocalisations += out.diagnostics.relocalised as usize;
        keys.extend(out.confirmed.iter().copied());
        merges.extend(out.merged.iter().copied());
        for c in out.committed {
            committed.insert(c.frame, c.labels);
        }
        for (f, j, id) in out.retro {
            if let Some(l) = committed.get_mut(&f).and_then(|l| l.get_mut(j)) {
                *l = Association::Target(id);
            }
        }
    };
    for f in frames {
        take(a.step(f)?);
        let (pp, _) = a.map().pose();
        poses.push([pp[0], pp[1], pp[2]]);
    }
    take(a.flush()?);
    let alias: HashMap<TargetId, TargetId> = merges.iter().copied().collect();
    let resolve = |id: TargetId| super::resolve_merged(&alias, id);
    let mut raw_ids = Vec::with_capacity(frames.len());
    for (k, f) in frames.iter().enumerate() {
        let l = committed.get(&(k as u64));
        raw_ids.push(
            (0..f.observations.len())
                .map(|j| match l.and_then(|l| l.get(j)) {
                    Some(Association::Target(id)) => Some(*id),
                    Some(Association::NewTarget(q)) | Some(Association::Tentative(q)) => {
                        keys.get(q).copied()
                    }
                    _ => None,
                })
                .collect::<Vec<_>>(),
        );
    }
    let final_ids = raw_ids
        .iter()
        .map(|v| v.iter().map(|id| id.map(resolve)).collect())
        .collect();
    Ok(AssocRun {
        final_ids,
        raw_ids,
        poses,
        map: a.map().clone(),
        merges,
        relocalisations,
    })
}

/// Loop-closure merges `(removed, kept)` whose targets stood for different landmarks: the
/// majority landmark of the removed target's returns (under its own id) differs from that
/// of the kept target's.
fn wrong_merges(
    merges: &[(crate::slam::TargetId, crate::slam::TargetId)],
    raw_ids: &[Vec<Option<crate::slam::TargetId>>],
    labels: &[Vec<Option<usize>>],
) -> usize {
    use std::collections::HashMap;
    let mut counts: HashMap<crate::slam::TargetId, HashMap<Option<usize>, usize>> = HashMap::new();
    for (ids, tl) in raw_ids.iter().zip(labels) {
        for (id, t) in ids.iter().zip(tl) {
            if let Some(id) = id {
                *counts.entry(*id).or_default().entry(*t).or_default() += 1;
            }
        }
    }
    let major = |id: &crate::slam::TargetId| {
        counts.get(id).and_then(|c| {
            c.iter()
                .max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(a.0)))
                .map(|(t, _)| *t)
        })
    };
    merges
        .iter()
        .filter(|(d, k)| {
            let (a, b) = (major(d), major(k));
            a.is_none() || a != b
        })
        .count()
}

/// Runs `est` on `world` with `p` (timed).
fn run_estimator(
    world: &LandmarkWorld,
    frames: &[ObservationFrame],
    labels: &[Vec<Option<usize>>],
    est: LandmarkEstimator,
    p: &LandmarkRunParams,
) -> Result<RunTrace, super::TrackError> {
    use crate::slam::StochasticMap;
    use nalgebra::{Matrix6, Vector6};
    let v0 = world.v0();
    let mut sig = [1e-3; 6];
    sig[..3].copy_from_slice(&p.v0_sigma);
    let P0 = Matrix6::from_diagonal(&Vector6::from_fn(|i, _| sig[i] * sig[i]));
    let map = StochasticMap::new(p.map, Vector6::from_column_slice(&v0), P0)?;
    let t0 = std::time::Instant::now();
    let c0 = thread_cpu_seconds();
    let run = if est == LandmarkEstimator::Known {
        let r = super::nn::run_known_associations(map, frames, labels)?;
        let ids = labels
            .iter()
            .map(|l| {
                l.iter()
                    .map(|t| t.and_then(|t| r.id_of.get(&t).copied()))
                    .collect()
            })
            .collect::<Vec<Vec<_>>>();
        AssocRun {
            raw_ids: ids.clone(),
            final_ids: ids,
            poses: r.poses,
            map: r.map,
            merges: Vec::new(),
            relocalisations: 0,
        }
    } else {
        run_associator(make_associator(map, est, p)?, frames)?
    };
    let seconds = t0.elapsed().as_secs_f64();
    let cpu_seconds = match (c0, thread_cpu_seconds()) {
        (Some(a), Some(b)) => b - a,
        _ => f64::NAN,
    };
    Ok(RunTrace {
        final_ids: run.final_ids,
        poses: run.poses,
        map: run.map,
        seconds,
        cpu_seconds,
        loop_closure_merges: run.merges.len(),
        relocalisations: run.relocalisations,
        merges: run.merges,
        raw_ids: run.raw_ids,
    })
}

/// One-to-one representatives: per true landmark the map target with most of its
/// returns, greedily, each map target standing for at most one landmark.
fn representatives(
    tr: &RunTrace,
    labels: &[Vec<Option<usize>>],
) -> std::collections::HashMap<usize, crate::slam::TargetId> {
    use crate::slam::TargetId;
    use std::collections::HashMap;
    let mut counts: HashMap<(TargetId, usize), usize> = HashMap::new();
    for (ids, tl) in tr.final_ids.iter().zip(labels) {
        for (id, t) in ids.iter().zip(tl) {
            if let (Some(t), Some(id)) = (t, id) {
                if tr.map.index_of(*id).is_some() {
                    *counts.entry((*id, *t)).or_default() += 1;
                }
            }
        }
    }
    let mut cv: Vec<((TargetId, usize), usize)> = counts.into_iter().collect();
    cv.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    let mut rep: HashMap<usize, TargetId> = HashMap::new();
    let mut taken: std::collections::HashSet<TargetId> = Default::default();
    for ((id, t), _) in cv {
        if !rep.contains_key(&t) && !taken.contains(&id) {
            rep.insert(t, id);
            taken.insert(id);
        }
    }
    rep
}

/// The association counts of `s` (true returns correct / wrong, clutter rejected).
fn score_returns(
    s: &mut LandmarkScore,
    tr: &RunTrace,
    labels: &[Vec<Option<usize>>],
    rep: &std::collections::HashMap<usize, crate::slam::TargetId>,
) {
    // The frame at which each map target took its first return.
    let mut first: std::collections::HashMap<crate::slam::TargetId, usize> = Default::default();
    for (f, ids) in tr.final_ids.iter().enumerate() {
        for id in ids.iter().flatten() {
            first.entry(*id).or_insert(f);
        }
    }
    for (f, (ids, tl)) in tr.final_ids.iter().zip(labels).enumerate() {
        for (id, t) in ids.iter().zip(tl) {
            match t {
                Some(t) => {
                    s.true_returns += 1;
                    if id.is_some() && rep.get(t) == id.as_ref() {
                        s.correct += 1;
                    } else if id.is_some_and(|id| tr.map.index_of(id).is_some()) {
                        s.wrong_target += 1;
                    } else {
                        s.wrong_none += 1;
                        if id.is_some() {
                            s.none_lost_target += 1;
                        } else if rep
                            .get(t)
                            .and_then(|r| first.get(r))
                            .is_some_and(|&f0| f0 < f)
                        {
                            s.none_while_mapped += 1;
                        } else {
                            s.none_before_mapped += 1;
                        }
                    }
                }
                None => {
                    s.clutter_returns += 1;
                    if id.is_none_or(|id| tr.map.index_of(id).is_none()) {
                        s.clutter_rejected += 1;
                    }
                }
            }
        }
    }
    s.accuracy = if s.true_returns > 0 {
        s.correct as f64 / s.true_returns as f64
    } else {
        1.0
    };
}

/// Runs `est` on `world` with `p` and scores it strictly against the truth.
pub fn run_and_score(
    world: &LandmarkWorld,
    est: LandmarkEstimator,
    p: &LandmarkRunParams,
) -> Result<LandmarkScore, super::TrackError> {
    run_and_score_thinned(world, est, p, None)
}

/// [`run_and_score`] with each true sighting dropped independently with probability
/// `thin.0` (seeded by `thin.1`) before the run: with [`LandmarkEstimator::Known`], how
/// far the reference EKF's own landmark RMSE moves when it loses a few returns — the
/// spread of the RMSE ratio that no associator can avoid.
pub fn run_and_score_thinned(
    world: &LandmarkWorld,
    est: LandmarkEstimator,
    p: &LandmarkRunParams,
    thin: Option<(f64, u64)>,
) -> Result<LandmarkScore, super::TrackError> {
    let (mut frames, mut labels) =
        world.frames_inflated(p.odometry_inflation.0, p.odometry_inflation.1);
    if let Some((q, seed)) = thin {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        for (f, l) in frames.iter_mut().zip(labels.iter_mut()) {
            let keep: Vec<bool> = l
                .iter()
                .map(|t| t.is_none() || rng.gen::<f64>() >= q)
                .collect();
            let mut k = keep.iter();
            f.observations.retain(|_| *k.next().unwrap());
            let mut k = keep.iter();
            l.retain(|_| *k.next().unwrap());
        }
    }
    let odometry_outliers = p
        .odometry_screen
        .map_or(0, |sc| sc.apply(&mut frames).len());
    let tr = run_estimator(world, &frames, &labels, est, p)?;
    let mut s = LandmarkScore {
        estimator: format!("{est:?}").to_lowercase(),
        frames: frames.len(),
        seconds: tr.seconds,
        cpu_seconds: tr.cpu_seconds,
        loop_closure_merges: tr.loop_closure_merges,
        relocalisations: tr.relocalisations,
        odometry_outliers,
        loop_closure_wrong_merges: wrong_merges(&tr.merges, &tr.raw_ids, &labels),
        poses: tr.poses.clone(),
        ..Default::default()
    };
    let rep = representatives(&tr, &labels);
    score_returns(&mut s, &tr, &labels, &rep);
    let mut seen = vec![false; world.landmarks.len()];
    for t in labels.iter().flatten().flatten() {
        seen[*t] = true;
    }
    s.seen_landmarks = seen.iter().filter(|x| **x).count();
    s.map_targets = tr.map.n_targets();
    s.mapped_landmarks = rep.len();
    s.spurious = s.map_targets - s.mapped_landmarks;
    s.landmark_estimates = (0..world.landmarks.len())
        .map(|t| {
            rep.get(&t)
                .and_then(|id| tr.map.target(*id))
                .map(|e| [e.x[0], e.x[1]])
        })
        .collect();
    let (mut se, mut n) = (0.0, 0usize);
    for (t, e) in s.landmark_estimates.iter().enumerate() {
        if let Some(e) = e {
            let l = world.landmarks[t];
            se += (e[0] - l[0]).powi(2) + (e[1] - l[1]).powi(2);
            n += 1;
        }
    }
    s.landmark_rmse = if n > 0 {
        (se / n as f64).sqrt()
    } else {
        f64::NAN
    };
    let dr = world.dead_reckoning();
    for (k, (step, _)) in world.scans.iter().enumerate() {
        let tp = world.poses[*step];
        let e = (tr.poses[k][0] - tp[0]).hypot(tr.poses[k][1] - tp[1]);
        s.max_error = s.max_error.max(e);
        if k + 1 == world.scans.len() {
            s.final_error = e;
            s.dead_reckoning_error = (dr[*step][0] - tp[0]).hypot(dr[*step][1] - tp[1]);
        }
    }
    Ok(s)
}

/// RMSE (m) of `a`'s landmark estimates over the landmarks that both `a` and `b` mapped,
/// and the size of that common set.
pub fn common_rmse(world: &LandmarkWorld, a: &LandmarkScore, b: &LandmarkScore) -> (f64, usize) {
    let (mut se, mut n) = (0.0, 0usize);
    for (t, (ea, eb)) in a
        .landmark_estimates
        .iter()
        .zip(&b.landmark_estimates)
        .enumerate()
    {
        if let (Some(e), Some(_)) = (ea, eb) {
            let l = world.landmarks[t];
            se += (e[0] - l[0]).powi(2) + (e[1] - l[1]).powi(2);
            n += 1;
        }
    }
    (
        if n > 0 {
            (se / n as f64).sqrt()
        } else {
            f64::NAN
        },
        n,
    )
}
