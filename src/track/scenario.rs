//! A small seeded observation-level scenario generator for the estimator tests and
//! benchmarks (not the sonar simulator, which renders images): a vehicle on the filter's
//! constant-velocity model, static point targets, Gaussian returns with the map's default
//! noise, missed detections and uniform clutter in the field of view. Returns are
//! position-only.
#![allow(non_snake_case)]

use crate::slam::{FieldOfView, MapParams, Observation, ObservationFrame, StochasticMap};
use nalgebra::{Matrix6, Vector2, Vector6};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

/// Scenario state (truth).
pub struct Sim {
    /// Seeded generator of all noise, detections and clutter.
    pub rng: rand_pcg::Pcg64,
    /// True vehicle state `[x, y, ψ, ẋ, ẏ, ψ̇]` (m, rad, m/s, rad/s).
    pub v: Vector6<f64>,
    /// True target positions (world, m).
    pub targets: Vec<[f64; 2]>,
    /// Map parameters: motion noise for the truth and observation noise for the returns.
    pub params: MapParams,
    /// Field of view (vehicle frame) of the returns and of the clutter.
    pub fov: FieldOfView,
    /// Probability of detection of a target in view (0–1).
    pub p_d: f64,
    /// Clutter returns per frame (uniform in range and bearing over the field of view).
    pub clutter: usize,
    /// Current time (s).
    pub t: f64,
}

impl Sim {
    /// Truth with targets `targets` (world) and vehicle state `v0`; P_D = 1, no clutter,
    /// a 90° sector from 0.3 to 10 m.
    pub fn new(seed: u64, targets: Vec<[f64; 2]>, v0: Vector6<f64>) -> Self {
        Sim {
            rng: rand_pcg::Pcg64::seed_from_u64(seed),
            v: v0,
            targets,
            params: MapParams::default(),
            fov: FieldOfView::sector(0.3, 10.0, std::f64::consts::FRAC_PI_2),
            p_d: 1.0,
            clutter: 0,
            t: 0.0,
        }
    }

    /// A map holding only the vehicle at its true initial state (tight covariance).
    pub fn map(&self) -> StochasticMap {
        let P0 = Matrix6::from_diagonal(&Vector6::new(1e-6, 1e-6, 1e-8, 1e-4, 1e-4, 1e-6));
        StochasticMap::new(self.params, self.v, P0).unwrap()
    }

    fn n(&mut self, s: f64) -> f64 {
        Normal::new(0.0, s).unwrap().sample(&mut self.rng)
    }

    /// Advance the truth by `dt` (piecewise-constant white acceleration, as the model).
    pub fn advance(&mut self, dt: f64) {
        for a in 0..3 {
            let acc = self.n(self.params.sigma_acc[a]);
            self.v[a] += self.v[a + 3] * dt + 0.5 * acc * dt * dt;
            self.v[a + 3] += acc * dt;
        }
        self.t += dt;
    }

    /// Returns of the current truth: the frame and, per observation, `Some(target)` or
    /// `None` for clutter.
    pub fn frame(&mut self) -> (ObservationFrame, Vec<Option<usize>>) {
        let (s, c) = self.v[2].sin_cos();
        let mut obs = Vec::new();
        let mut truth = Vec::new();
        for i in 0..self.targets.len() {
            let d = Vector2::new(
                self.targets[i][0] - self.v[0],
                self.targets[i][1] - self.v[1],
            );
            let z = Vector2::new(c * d[0] + s * d[1], -s * d[0] + c * d[1]);
            if !self.fov.contains(z[0], z[1]) || !self.rng.gen_bool(self.p_d) {
                continue;
            }
            let R = self.params.noise.R(z[0], z[1]);
            let L = R
                .fixed_view::<2, 2>(0, 0)
                .into_owned()
                .cholesky()
                .unwrap()
                .l();
            let e = L * Vector2::new(self.n(1.0), self.n(1.0));
            obs.push(Observation::xy(z[0] + e[0], z[1] + e[1]));
            truth.push(Some(i));
        }
        for _ in 0..self.clutter {
            let r = self.rng.gen_range(self.fov.range_min..self.fov.range_max);
            let b = self.rng.gen_range(-self.fov.half_span..self.fov.half_span);
            obs.push(Observation::xy(r * b.cos(), r * b.sin()));
            truth.push(None);
        }
        // shuffle so that order carries no information
        for i in (1..obs.len()).rev() {
            let j = self.rng.gen_range(0..=i);
            obs.swap(i, j);
            truth.swap(i, j);
        }
        let mut f = ObservationFrame::new(self.t, obs);
        f.fov = Some(self.fov);
        (f, truth)
    }
}

/// Benchmark fixture: a map of `n_map` targets of which `n_in_view` lie in the field of
/// view (the rest behind the vehicle), already augmented into the map at their true
/// positions, and `frames` frames of returns (P_D = 1) plus `clutter` false returns each.
/// The vehicle creeps forward at 0.05 m/s, frames are 0.2 s apart.
pub fn steady_state(
    seed: u64,
    n_map: usize,
    n_in_view: usize,
    clutter: usize,
    frames: usize,
) -> (StochasticMap, Vec<ObservationFrame>, FieldOfView) {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed ^ 0x5eed);
    let n_in_view = n_in_view.min(n_map);
    let mut targets: Vec<[f64; 2]> = Vec::with_capacity(n_map);
    // in view: a jittered polar grid in 2–9 m, ±38°, at least ~0.7 m apart
    let cols = 5usize;
    let rows = n_in_view.div_ceil(cols).max(1);
    for k in 0..n_in_view {
        let (i, j) = (k / cols, k % cols);
        let r = 2.0 + 7.0 * (i as f64 + 0.5) / rows as f64 + rng.gen_range(-0.1..0.1);
        let b =
            (-38.0 + 76.0 * (j as f64 + 0.5) / cols as f64 + rng.gen_range(-2.0..2.0)).to_radians();
        targets.push([r * b.cos(), r * b.sin()]);
    }
    // out of view: behind the vehicle on a grid, 1 m spacing
    let mut k = 0usize;
    while targets.len() < n_map {
        let side = 25usize;
        targets.push([-2.0 - (k / side) as f64, -12.0 + (k % side) as f64]);
        k += 1;
    }
    let v0 = Vector6::new(0.0, 0.0, 0.0, 0.05, 0.0, 0.0);
    let mut sim = Sim::new(seed, targets.clone(), v0);
    sim.clutter = clutter;
    let mut map = sim.map();
    let (s, c) = (0.0f64).sin_cos();
    for p in &targets {
        let z = Observation::xy(c * p[0] + s * p[1], -s * p[0] + c * p[1]);
        map.augment(&z).expect("augment");
    }
    let mut out = Vec::with_capacity(frames);
    for k in 0..frames {
        if k > 0 {
            sim.advance(0.2);
        }
        out.push(sim.frame().0);
    }
    (map, out, sim.fov)
}
