//! A tiny seeded scenario generator for the unit tests of this module (not the sonar
//! simulator): a vehicle on the constant-velocity model of the filter, static point
//! targets, Gaussian returns with the map's default noise, missed detections and uniform
//! clutter in the field of view.
#![allow(non_snake_case)]

use crate::slam::{FieldOfView, MapParams, Observation, ObservationFrame, StochasticMap};
use nalgebra::{Matrix6, Vector2, Vector6};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

pub struct Sim {
    pub rng: rand_pcg::Pcg64,
    pub v: Vector6<f64>,
    pub targets: Vec<[f64; 2]>,
    pub params: MapParams,
    pub fov: FieldOfView,
    pub p_d: f64,
    pub clutter: usize,
    pub t: f64,
}

impl Sim {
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
            let d = Vector2::new(self.targets[i][0] - self.v[0], self.targets[i][1] - self.v[1]);
            let z = Vector2::new(c * d[0] + s * d[1], -s * d[0] + c * d[1]);
            if !self.fov.contains(z[0], z[1]) || !self.rng.gen_bool(self.p_d) {
                continue;
            }
            let R = self.params.noise.R(z[0], z[1]);
            let L = R.fixed_view::<2, 2>(0, 0).into_owned().cholesky().unwrap().l();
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
