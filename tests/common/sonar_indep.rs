//! An independent sector-sonar image simulator (test support, issue 10). It shares neither
//! code nor image model with `src/sonar/sim.rs`; what differs:
//!
//! - **Gain law.** A "k·log r" TVG against spreading loss: point targets lose 40·log r,
//!   the seabed (an area scatterer) 30·log r, both a residual absorption; the image keeps
//!   `(r/r_ref)^((k − 40)/20)` on targets and `(r/r_ref)^((k − 30)/20)` on the seabed, with k
//!   drawn per sequence (vigil's simulator uses one `r^−α` for everything).
//! - **Speckle.** Every pixel is the modulus of a complex sum: a Rayleigh seabed (circular
//!   Gaussian) plus, on targets, a Rician echo (specular part + diffuse part, K-factor drawn
//!   per sequence).
//! - **Seabed texture** fixed in the world (a sum of random plane waves), so it moves through
//!   the image with the vehicle.
//! - **Acoustic shadows** behind every cylinder and wall (deeper than vigil's).
//! - **Cylinders echo from their near face**: the echo sits on the arc where the beam meets
//!   the cylinder (range `r_c·cos δ − √(a² − r_c² sin² δ)`), brightest at normal incidence;
//!   its blob centre is biased towards the sonar by about the radius.
//! - **Mechanical heads** whose sweep direction alternates frame by frame (stated in the
//!   sidecars with `sweep = "right_to_left"`), each beam rendered with the pose at its own
//!   acquisition time; or a multibeam (all beams at once).
//! - **Motion** is smooth (sinusoidal speed and yaw rate), not the filter's white-noise
//!   acceleration model.
//! - Optional **walls** (line segments with a specular echo and a shadow), clutter spots
//!   (Poisson per frame), misses (a missed cylinder still casts its shadow and gives a weak
//!   echo) and cylinders placed at the sector border.
//!
//! [`write`] stores a sequence in vigil's frame format (PNG + sidecar TOML per frame,
//! `truth.json`, `sequence.toml` with what a user would know about the sensor and vehicle).

use rand::Rng;
use rand_distr::{Distribution, Normal, Poisson};
use std::f64::consts::{PI, TAU};
use std::path::Path;
use vigil::image::Gray8;
use vigil::sonar::frame::{
    Frame, FrameMeta, Geometry, Polar, Sensor, SonarTruth, Sweep, TruthPose, TruthTarget,
};

/// A vertical cylinder.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cylinder {
    pub x: f64,
    pub y: f64,
    pub radius: f64,
    /// Echo amplitude (gray) at the reference range, before fluctuation.
    pub strength: f64,
}

/// A wall: a segment in the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Wall {
    pub a: [f64; 2],
    pub b: [f64; 2],
    pub strength: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Head {
    /// Mechanically scanned: one sweep per frame interval, direction alternating.
    Mechanical,
    Multibeam,
}

/// Scene, sensor and motion. Build one with [`IndepConfig::mechanical`] or
/// [`IndepConfig::multibeam`] (both randomised by the seed) and adjust.
#[derive(Clone, Debug)]
pub struct IndepConfig {
    pub seed: u64,
    pub head: Head,
    pub frames: usize,
    pub frame_dt: f64,
    pub range_min: f64,
    pub range_max: f64,
    pub span: f64,
    pub beams: usize,
    pub bins: usize,
    /// One-way −3 dB beam width (rad).
    pub beamwidth: f64,
    /// Pulse length in range bins (range blur of echoes).
    pub pulse_bins: f64,
    /// TVG "k·log r" (dB per decade).
    pub tvg_k: f64,
    /// Residual two-way absorption (dB/m) not compensated by the TVG.
    pub absorption: f64,
    /// Seabed mean amplitude (gray) at the reference range.
    pub seabed: f64,
    /// Texture contrast (0..1) and wavelength (m).
    pub texture: f64,
    pub texture_scale: f64,
    /// Rician K-factor (specular / diffuse power) of target echoes.
    pub rician_k: f64,
    /// Seabed amplitude factor inside shadows.
    pub shadow: f64,
    pub p_d: f64,
    pub clutter_per_frame: f64,
    pub cylinders: Vec<Cylinder>,
    pub walls: Vec<Wall>,
    /// Motion: mean forward speed (m/s), its relative modulation, yaw-rate amplitude (rad/s)
    /// and period (s) of both, initial heading.
    pub speed: f64,
    pub speed_mod: f64,
    pub yaw_rate: f64,
    pub period: f64,
    pub psi0: f64,
}

fn rng_of(seed: u64, stream: u64) -> rand_pcg::Pcg64 {
    rand_pcg::Pcg64::new(
        (0xcafe_f00d_d15e_a5e5 ^ seed.wrapping_mul(0x9e37_79b9_7f4a_7c15)) as u128,
        (0xa02b_dbf7_bb3c_0a7a ^ stream) as u128 | 1,
    )
}

impl IndepConfig {
    /// A tank: mechanical head (6 m, 90° in 90 beams, 120 bins, 2 s per sweep), 2–4
    /// cylinders (one near the sector border), no walls, a slow vehicle (≈ 0.03–0.05 m/s).
    pub fn mechanical(seed: u64) -> Self {
        let mut r = rng_of(seed, 1);
        let n = r.gen_range(2..=4);
        let mut cylinders = Vec::new();
        // One cylinder near the sector border (bearing 36°–43° of the 45° half span).
        let edge = r.gen_range(36f64..43.0).to_radians() * if r.gen_bool(0.5) { 1.0 } else { -1.0 };
        let re = r.gen_range(3.0..4.5);
        cylinders.push(Cylinder {
            x: re * edge.cos() + 0.6,
            y: re * edge.sin(),
            radius: r.gen_range(0.08..0.2),
            strength: r.gen_range(170.0..250.0),
        });
        while cylinders.len() < n {
            let b = r.gen_range(-0.6f64..0.6);
            let rr = r.gen_range(2.2..5.0);
            let c = Cylinder {
                x: rr * b.cos() + 0.6,
                y: rr * b.sin(),
                radius: r.gen_range(0.06..0.25),
                strength: r.gen_range(160.0..250.0),
            };
            if cylinders
                .iter()
                .all(|o: &Cylinder| (o.x - c.x).hypot(o.y - c.y) > 0.8)
            {
                cylinders.push(c);
            }
        }
        Self {
            seed,
            head: Head::Mechanical,
            frames: 48,
            frame_dt: 2.0,
            range_min: 0.2,
            range_max: 6.0,
            span: PI / 2.0,
            beams: 90,
            bins: 120,
            beamwidth: r.gen_range(1.2f64..2.5).to_radians(),
            pulse_bins: r.gen_range(2.0..4.0),
            tvg_k: r.gen_range(15.0..35.0),
            absorption: r.gen_range(0.0..0.4),
            seabed: r.gen_range(18.0..30.0),
            texture: r.gen_range(0.2..0.5),
            texture_scale: r.gen_range(0.8..2.5),
            rician_k: r.gen_range(2.0..10.0),
            shadow: r.gen_range(0.05..0.2),
            p_d: r.gen_range(0.85..0.97),
            clutter_per_frame: r.gen_range(0.3..1.0),
            cylinders,
            walls: Vec::new(),
            speed: r.gen_range(0.02..0.04),
            speed_mod: r.gen_range(0.0..0.3),
            yaw_rate: r.gen_range(0.0..0.004),
            period: r.gen_range(60.0..150.0),
            psi0: r.gen_range(-0.2..0.2),
        }
    }

    /// A pier: multibeam (10 m, 90° in 60 beams, 200 bins, 5 frames/s), 14–16 legs in two
    /// rows, the vehicle along the pier at ≈ 0.25 m/s, P_D 0.9, 0.6 clutter spots per frame,
    /// 100 frames.
    pub fn multibeam(seed: u64) -> Self {
        let mut r = rng_of(seed, 2);
        let n = r.gen_range(14..=16);
        let mut cylinders = Vec::new();
        for k in 0..n {
            let side = if k % 2 == 0 { 1.0 } else { -1.0 };
            let x = 2.5 + 1.45 * k as f64 + r.gen_range(-0.3..0.3);
            cylinders.push(Cylinder {
                x,
                y: side * r.gen_range(1.8..3.0),
                radius: r.gen_range(0.12..0.3),
                strength: r.gen_range(160.0..250.0),
            });
        }
        Self {
            seed,
            head: Head::Multibeam,
            frames: 100,
            frame_dt: 0.2,
            range_min: 0.2,
            range_max: 10.0,
            span: PI / 2.0,
            beams: 60,
            bins: 200,
            beamwidth: r.gen_range(1.5f64..2.5).to_radians(),
            pulse_bins: r.gen_range(2.0..3.5),
            tvg_k: r.gen_range(15.0..35.0),
            absorption: r.gen_range(0.0..0.3),
            seabed: r.gen_range(18.0..30.0),
            texture: r.gen_range(0.2..0.5),
            texture_scale: r.gen_range(1.0..3.0),
            rician_k: r.gen_range(2.0..10.0),
            shadow: r.gen_range(0.05..0.2),
            p_d: 0.9,
            clutter_per_frame: 0.6,
            cylinders,
            walls: Vec::new(),
            speed: r.gen_range(0.22..0.3),
            speed_mod: r.gen_range(0.0..0.2),
            yaw_rate: r.gen_range(0.0..0.01),
            period: r.gen_range(15.0..40.0),
            psi0: r.gen_range(-0.05..0.05),
        }
    }

    pub fn polar(&self) -> Polar {
        Polar::sector(
            self.range_min,
            self.range_max,
            self.span,
            self.beams,
            self.bins,
        )
    }

    fn r_ref(&self) -> f64 {
        0.5 * (self.range_min + self.range_max)
    }

    /// Amplitude factor of point targets at range r (TVG k·log r against 40·log r).
    pub fn target_gain(&self, r: f64) -> f64 {
        let r = r.max(0.2);
        (r / self.r_ref()).powf((self.tvg_k - 40.0) / 20.0)
            * 10f64.powf(-self.absorption * (r - self.r_ref()) / 20.0)
    }

    /// Amplitude factor of the seabed at range r (TVG against 30·log r).
    pub fn seabed_gain(&self, r: f64) -> f64 {
        let r = r.max(0.2);
        (r / self.r_ref()).powf((self.tvg_k - 30.0) / 20.0)
            * 10f64.powf(-self.absorption * (r - self.r_ref()) / 20.0)
    }
}

/// Smooth motion, integrated finely: the pose (x, y, ψ) at any time.
pub struct Motion {
    dt: f64,
    poses: Vec<[f64; 3]>,
}

impl Motion {
    pub fn new(c: &IndepConfig) -> Self {
        let dt = 0.01;
        let t_end = c.frames as f64 * c.frame_dt + 1.0;
        let mut p = [0.0, 0.0, c.psi0];
        let mut poses = vec![p];
        let mut t = 0.0;
        let w = TAU / c.period;
        while t < t_end {
            let tm = t + 0.5 * dt;
            let v = c.speed * (1.0 + c.speed_mod * (w * tm).sin());
            let psi_rate = c.yaw_rate * (0.7 * w * tm + 1.0).cos();
            let psi_mid = p[2] + 0.5 * dt * psi_rate;
            p[0] += v * dt * psi_mid.cos();
            p[1] += v * dt * psi_mid.sin();
            p[2] += dt * psi_rate;
            poses.push(p);
            t += dt;
        }
        Self { dt, poses }
    }

    pub fn at(&self, t: f64) -> [f64; 3] {
        let u = (t / self.dt).max(0.0);
        let k = (u.floor() as usize).min(self.poses.len() - 2);
        let f = (u - k as f64).clamp(0.0, 1.0);
        let (a, b) = (self.poses[k], self.poses[k + 1]);
        [
            a[0] + f * (b[0] - a[0]),
            a[1] + f * (b[1] - a[1]),
            a[2] + f * (b[2] - a[2]),
        ]
    }

    /// Path length between two times (m).
    pub fn distance(&self, t0: f64, t1: f64) -> f64 {
        let n = 200;
        (0..n)
            .map(|i| {
                let a = self.at(t0 + (t1 - t0) * i as f64 / n as f64);
                let b = self.at(t0 + (t1 - t0) * (i + 1) as f64 / n as f64);
                (b[0] - a[0]).hypot(b[1] - a[1])
            })
            .sum()
    }
}

fn to_head(pose: [f64; 3], p: [f64; 2]) -> [f64; 2] {
    let (s, c) = pose[2].sin_cos();
    let (dx, dy) = (p[0] - pose[0], p[1] - pose[1]);
    [c * dx + s * dy, -s * dx + c * dy]
}

fn to_world(pose: [f64; 3], z: [f64; 2]) -> [f64; 2] {
    let (s, c) = pose[2].sin_cos();
    [pose[0] + c * z[0] - s * z[1], pose[1] + s * z[0] + c * z[1]]
}

fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(TAU) - PI
}

/// World-fixed seabed texture in [−1, 1]: a sum of plane waves.
struct Texture {
    waves: Vec<([f64; 2], f64)>,
}

impl Texture {
    fn new(c: &IndepConfig) -> Self {
        let mut r = rng_of(c.seed, 3);
        let waves = (0..5)
            .map(|_| {
                let a: f64 = r.gen_range(0.0..TAU);
                let k = TAU / (c.texture_scale * r.gen_range(0.6..1.6));
                ([k * a.cos(), k * a.sin()], r.gen_range(0.0..TAU))
            })
            .collect();
        Self { waves }
    }
    fn at(&self, p: [f64; 2]) -> f64 {
        let n = self.waves.len() as f64;
        self.waves
            .iter()
            .map(|(k, ph)| (k[0] * p[0] + k[1] * p[1] + ph).sin())
            .sum::<f64>()
            / n.sqrt()
            / 1.5
    }
}

/// What one rendered frame holds.
#[derive(Clone, Debug, Default)]
pub struct FrameInfo {
    /// Cylinders rendered with their full echo (the others gave a weak one).
    pub detected: Vec<usize>,
    /// Clutter spots (head frame x, y).
    pub clutter: Vec<[f64; 2]>,
    pub sweep: Option<Sweep>,
}

/// A rendered sequence.
pub struct IndepSequence {
    pub frames: Vec<(FrameMeta, Gray8, FrameInfo)>,
    pub truth: SonarTruth,
    /// Distance travelled between the first and the last frame's reference times (m).
    pub travelled: f64,
}

fn circ(rng: &mut rand_pcg::Pcg64, sigma: f64) -> (f64, f64) {
    let n = Normal::new(0.0, sigma.max(1e-12)).expect("σ > 0");
    (n.sample(rng), n.sample(rng))
}

/// Renders every frame (seeded, deterministic).
pub fn simulate(c: &IndepConfig) -> IndepSequence {
    let motion = Motion::new(c);
    let tex = Texture::new(c);
    let mut rng = rng_of(c.seed, 4);
    let p = c.polar();
    let g = Geometry::Polar(p);
    let (w, h) = (c.beams, c.bins);
    let dr = p.dr();
    let sig_b = c.beamwidth / 2.355;
    let sig_r = 0.5 * c.pulse_bins * dr;
    let scan = if c.head == Head::Mechanical {
        c.frame_dt
    } else {
        0.0
    };
    let mut frames = Vec::with_capacity(c.frames);
    for k in 0..c.frames {
        let sweep = match (c.head, k % 2) {
            (Head::Multibeam, _) => Sweep::LeftToRight,
            (Head::Mechanical, 0) => Sweep::LeftToRight,
            (Head::Mechanical, _) => Sweep::RightToLeft,
        };
        let meta = FrameMeta {
            time: k as f64 * c.frame_dt,
            sensor: if c.head == Head::Mechanical {
                Sensor::Mechanical
            } else {
                Sensor::Multibeam
            },
            geometry: g,
            image: None,
            scan_duration: scan,
            sweep,
        };
        let detected: Vec<usize> = (0..c.cylinders.len())
            .filter(|_| rng.gen_bool(c.p_d))
            .collect();
        let n_clutter = if c.clutter_per_frame > 0.0 {
            Poisson::new(c.clutter_per_frame)
                .map(|d| d.sample(&mut rng) as usize)
                .unwrap_or(0)
        } else {
            0
        };
        // Clutter spots (fish, debris) in the head frame: (x, y, size, amplitude).
        let clutter: Vec<[f64; 4]> = (0..n_clutter)
            .map(|_| {
                let r = rng.gen_range(1.0f64..c.range_max * 0.95);
                let b = rng.gen_range(-0.5 * c.span..0.5 * c.span);
                [
                    r * b.cos(),
                    r * b.sin(),
                    rng.gen_range(0.04..0.12),
                    rng.gen_range(100.0..220.0),
                ]
            })
            .collect();
        let mut img = Gray8::new(w, h).expect("frame size");
        for i in 0..w {
            let t = meta.column_time(i as f64);
            let pose = motion.at(t);
            let th = p.bearing_of_col(i as f64);
            let (sn, cs) = th.sin_cos();
            // Per beam: echoes (range, amplitude, range σ) and shadow start ranges.
            let mut echoes: Vec<(f64, f64, f64)> = Vec::new();
            let mut shadow_from = f64::INFINITY;
            for (ci, cy) in c.cylinders.iter().enumerate() {
                let [hx, hy] = to_head(pose, [cy.x, cy.y]);
                let rc = hx.hypot(hy);
                if rc <= cy.radius + 0.05 {
                    continue;
                }
                let bc = hy.atan2(hx);
                let d = wrap(th - bc);
                let half = (cy.radius / rc).min(1.0).asin();
                let perp = rc * d.sin();
                // Near-face range where this beam's axis meets the cylinder (tangent range
                // outside its angular extent).
                let inside = perp.abs() < cy.radius && d.abs() < FRAC_PI_2_F;
                let r_hit = if inside {
                    rc * d.cos() - (cy.radius * cy.radius - perp * perp).max(0.0).sqrt()
                } else {
                    rc * half.cos()
                };
                // Specular: strongest at normal incidence, 35 % at the rim, seen through
                // the beam pattern (Gaussian in the angle to the cylinder's axis), so a
                // small cylinder spreads over the beam width and a large one over its
                // angular extent.
                let beam = (-0.5 * (d / sig_b).powi(2)).exp();
                let spec = if inside {
                    let inc = (1.0 - (perp / cy.radius).powi(2)).max(0.0).sqrt();
                    0.35 + 0.65 * inc
                } else {
                    0.0
                };
                let shape = spec.max(beam);
                let r_hit = if inside { r_hit } else { rc - cy.radius };
                let amp = if detected.contains(&ci) {
                    cy.strength
                } else {
                    0.12 * cy.strength
                };
                if shape > 1e-3 {
                    echoes.push((r_hit, amp * shape * c.target_gain(r_hit), sig_r));
                }
                if inside {
                    shadow_from = shadow_from.min(r_hit + 2.0 * sig_r + cy.radius);
                }
            }
            for wl in &c.walls {
                let a = to_head(pose, wl.a);
                let b = to_head(pose, wl.b);
                // Ray (cs, sn)·s against segment a + u (b − a).
                let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
                let den = cs * ey - sn * ex;
                if den.abs() < 1e-9 {
                    continue;
                }
                let s = (a[0] * ey - a[1] * ex) / den;
                let u = (a[0] * sn - a[1] * cs) / den;
                if s > 0.0 && (0.0..=1.0).contains(&u) {
                    let len = ex.hypot(ey);
                    let cos_inc = ((cs * ey - sn * ex) / len).abs();
                    echoes.push((
                        s,
                        wl.strength * cos_inc.sqrt() * c.target_gain(s),
                        sig_r * (1.0 + 2.0 * (1.0 - cos_inc)),
                    ));
                    shadow_from = shadow_from.min(s + 2.0 * sig_r);
                }
            }
            for cl in &clutter {
                let rc = cl[0].hypot(cl[1]);
                let d = wrap(th - cl[1].atan2(cl[0]));
                let half = (cl[2] / rc).min(1.0).asin();
                let off = (d.abs() - half).max(0.0);
                let beam = (-0.5 * (off / sig_b).powi(2)).exp();
                if beam > 1e-3 {
                    echoes.push((rc, cl[3] * beam * c.target_gain(rc), sig_r.max(cl[2])));
                }
            }
            for j in 0..h {
                let r = p.range_of_row(j as f64);
                let wp = to_world(pose, [r * cs, r * sn]);
                let mut bg = c.seabed * (1.0 + c.texture * tex.at(wp)).max(0.05) * c.seabed_gain(r);
                if r > shadow_from {
                    bg *= c.shadow;
                }
                // Rayleigh seabed: circular Gaussian with E|z| = bg.
                let (mut zr, mut zi) = circ(&mut rng, bg / (PI / 2.0).sqrt());
                for &(re, amp, sr) in &echoes {
                    let u = (r - re) / sr;
                    if u.abs() > 4.0 {
                        continue;
                    }
                    let a = amp * (-0.5 * u * u).exp();
                    // Rician: specular part a, diffuse power a² / K.
                    let (dr_, di) = circ(&mut rng, a / (2.0 * c.rician_k).sqrt());
                    let ph: f64 = rng.gen_range(0.0..TAU);
                    zr += a * ph.cos() + dr_;
                    zi += a * ph.sin() + di;
                }
                let v = zr.hypot(zi);
                img.set(i, j, v.round().clamp(0.0, 255.0) as u8);
            }
        }
        let info = FrameInfo {
            detected,
            clutter: clutter.iter().map(|c| [c[0], c[1]]).collect(),
            sweep: (c.head == Head::Mechanical).then_some(sweep),
        };
        frames.push((meta, img, info));
    }
    let t_end = c.frames as f64 * c.frame_dt;
    let n_poses = (t_end / 0.1).ceil() as usize;
    let poses = (0..=n_poses)
        .map(|k| {
            let t = k as f64 * 0.1;
            let q = motion.at(t);
            TruthPose {
                time: t,
                x: q[0],
                y: q[1],
                psi: wrap(q[2]),
            }
        })
        .collect();
    let targets = c
        .cylinders
        .iter()
        .enumerate()
        .map(|(id, cy)| TruthTarget {
            id,
            x: cy.x,
            y: cy.y,
            size: PI * cy.radius * cy.radius,
            phi1: 1.0 / TAU,
            radius: cy.radius,
        })
        .collect();
    let t_first = 0.5 * scan;
    let t_last = (c.frames - 1) as f64 * c.frame_dt + 0.5 * scan;
    IndepSequence {
        frames,
        truth: SonarTruth { poses, targets },
        travelled: motion.distance(t_first, t_last),
    }
}

const FRAC_PI_2_F: f64 = PI / 2.0;

/// Writes the sequence to `dir`: frames, `truth.json` and a `sequence.toml` with what a user
/// would state about this sensor and vehicle (noise from the sensor resolution, the
/// vehicle's acceleration bound, the initial pose, that it does not slip sideways), plus `extra` lines (e.g. a detection
/// mode). Returns the rendered sequence.
pub fn write(c: &IndepConfig, dir: &Path, extra: &str) -> IndepSequence {
    let seq = simulate(c);
    std::fs::create_dir_all(dir).expect("create sequence folder");
    for (k, (meta, img, _)) in seq.frames.iter().enumerate() {
        Frame::save(meta, img, dir, &format!("frame_{k:04}")).expect("save frame");
    }
    seq.truth.save(&dir.join("truth.json")).expect("save truth");
    let p = c.polar();
    // A user's numbers: range σ ≈ half a pulse, bearing σ ≈ half the beam width, the
    // acceleration the vehicle can make (from its speed modulation and turn rate).
    let w = TAU / c.period;
    let acc_lin = (c.speed * c.speed_mod * w).max(0.002);
    let acc_yaw = (c.yaw_rate * 0.7 * w).max(0.0005);
    let m0 = Motion::new(c).at(0.5
        * if c.head == Head::Mechanical {
            c.frame_dt
        } else {
            0.0
        });
    let v0 = c.speed;
    let text = format!(
        "name = \"indep-{seed}\"\nmedian = {median}\nmin_area = 3\n\
         sigma_range = {sr}\nsigma_bearing = {sb}\nsigma_floor = 0.02\n\
         sigma_acc = [{a}, {a}, {ay}]\np_d = {pd}\nclutter_per_frame = {cl}\n\
         v0 = [{x0}, {y0}, {psi0}, 0.0, 0.0, 0.0]\n\
         v0_sigma = [0.001, 0.001, 0.0001, {vs}, {vs}, {ys}]\n\
         lateral_velocity_sigma = {lat}\n{extra}\n",
        seed = c.seed,
        median = 3,
        sr = (0.5 * c.pulse_bins * p.dr()).max(p.dr()),
        sb = 0.5 * c.beamwidth,
        a = acc_lin,
        ay = acc_yaw,
        pd = c.p_d,
        cl = c.clutter_per_frame.max(0.05),
        x0 = m0[0],
        y0 = m0[1],
        psi0 = m0[2],
        vs = 2.0 * v0,
        ys = (2.0 * c.yaw_rate).max(0.005),
        // the vehicle moves along its heading: sideways velocity within 20 % of its speed
        lat = 0.2 * c.speed,
    );
    std::fs::write(dir.join("sequence.toml"), text).expect("write sequence.toml");
    seq
}
