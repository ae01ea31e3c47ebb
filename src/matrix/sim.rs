//! The closed loop: obstacle source → ADM/APP/ATG/ADP → tracking controller → kinematic UAV.
//!
//! **Vehicle.** A kinematic UAV: horizontal unicycle (position, heading ψ, speed v) plus
//! altitude, driven by tangential acceleration, turn rate and climb rate commands, each
//! saturated at the vehicle's *true* limits. A [`Failure`] lowers the true turn rate at a
//! given time (the paper's rudder locked in place); the ADP layer is not told, it detects
//! the saturation from commanded vs achieved turn rate.
//!
//! **Controller.** Trajectory tracking after Kanayama et al. (1990): with the errors in the
//! body frame (e_x along, e_y across, e_ψ heading),
//! `v_d = v_r cos e_ψ + k_x e_x` (capped so that `v_d·κ_r` stays within the turn-rate
//! limit), `ω = v κ_r + v_r (k_y e_y + k_ψ sin e_ψ)` (curvature feedforward at the vehicle's
//! own speed),
//! `a = a_r + k_v (v_d − v)`, `ż = ż_r + k_z (z_r − z)`; commands are clamped to the ADP
//! limits (what the vehicle believes it can do).
//!
//! **Obstacles.** Through [`ObstacleSource`]. The fast shortcut [`GroundTruthSource`]
//! feeds the true obstacles with noise: an obstacle "pops up" when its nearest horizontal
//! extent is within `range` of the vehicle and its bearing within ±`fov_half` of the
//! heading; its reported centre carries Gaussian noise of σ(r) = σ₀ + σ₁ (r / range)²
//! (stereo-like growth with range), truncated at 3σ, and the covariance σ²·I. MATRIX keeps
//! the latest report of every obstacle it has seen (by id).
//!
//! Planning is instantaneous in simulated time; its wall-clock latency is measured and
//! reported.

use super::adm::{Adm, AdmConfig, Decision, Mission};
use super::adp::{Adp, AdpLimits};
use super::app::{AppConfig, PlannerKind, Workspace};
use super::atg::{AtgConfig, Trajectory};
use super::{wrap_angle, xy, MatrixError, ObstacleConstraint, SafetyRegion};
use crate::draw;
use crate::output::{csv_text, csv_text_verbatim, Fixed, Quoted};
use glam::DVec2;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

pub use super::Pose;

/// Where collision obstacle hypotheses come from (ground truth + noise, or VISTA).
pub trait ObstacleSource {
    /// Short name of the source, reported as [`SimResult::source`].
    fn name(&self) -> &'static str;
    /// Obstacles sensed from `pose` at time `t` (s), or why the sensor failed this step.
    ///
    /// A failure is never "no obstacles": [`run`] counts it (`sensor_failures`), logs a
    /// `sensor-failure` event and ADM aborts the mission (brake to hover), since flying on
    /// without obstacle information is unsafe.
    fn sense(&mut self, pose: &Pose, t: f64) -> Result<Vec<ObstacleConstraint>, String>;
}

/// The documented shortcut: true obstacles with range-dependent noise (module docs).
#[derive(Clone, Debug)]
pub struct GroundTruthSource {
    /// The true obstacles.
    pub truth: Vec<ObstacleConstraint>,
    /// Sensing range (m) from the vehicle to an obstacle's nearest horizontal extent.
    pub range: f64,
    /// Half field of view about the heading (rad); obstacles within 20 % of `range` are seen at any
    /// bearing.
    pub fov_half: f64,
    /// Centre noise σ at zero range (m).
    pub sigma0: f64,
    /// Centre noise σ added at full range (m; grows with (r / range)²).
    pub sigma1: f64,
    rng: Pcg64,
}

impl GroundTruthSource {
    /// A source over `truth` with range `range` (m), a ±100° field of view, σ = 0.2 m + 1.0 m·(r /
    /// range)², seeded by `seed`.
    pub fn new(truth: Vec<ObstacleConstraint>, range: f64, seed: u64) -> Self {
        Self {
            truth,
            range,
            fov_half: 100f64.to_radians(),
            sigma0: 0.2,
            sigma1: 1.0,
            rng: Pcg64::seed_from_u64(seed ^ 0x0B57_AC1E),
        }
    }
}

impl ObstacleSource for GroundTruthSource {
    fn name(&self) -> &'static str {
        "ground-truth+noise"
    }

    fn sense(&mut self, pose: &Pose, _t: f64) -> Result<Vec<ObstacleConstraint>, String> {
        let mut out = Vec::new();
        for o in &self.truth {
            let d = xy(o.centre) - xy(pose.p);
            let r = (d.length() - o.axes[0].max(o.axes[1])).max(0.0);
            let bearing = wrap_angle(d.y.atan2(d.x) - pose.heading).abs();
            if r > self.range || (bearing > self.fov_half && r > 0.2 * self.range) {
                continue;
            }
            let sigma = self.sigma0 + self.sigma1 * (r / self.range).powi(2);
            let mut n: [f64; 3] = [0.0; 3];
            for x in n.iter_mut() {
                *x = StandardNormal.sample(&mut self.rng);
            }
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            let k = if len > 3.0 { 3.0 / len } else { 1.0 };
            let var = sigma * sigma;
            out.push(ObstacleConstraint {
                centre: [
                    o.centre[0] + sigma * n[0] * k,
                    o.centre[1] + sigma * n[1] * k,
                    o.centre[2] + sigma * n[2] * k,
                ],
                covariance: Some([[var, 0.0, 0.0], [0.0, var, 0.0], [0.0, 0.0, var]]),
                ..*o
            });
        }
        Ok(out)
    }
}

/// An injected failure: from time `t` the true turn rate limit is `turn_rate` (rad/s).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Failure {
    /// Time the failure starts (s).
    pub t: f64,
    /// The true turn rate limit from then on (rad/s).
    pub turn_rate: f64,
}

/// Closed-loop settings.
#[derive(Clone, Debug)]
pub struct MatrixSimConfig {
    /// Control step (s), in (0, `MAX_DT`].
    pub dt: f64,
    /// Simulated time after which the run ends as a timeout (s).
    pub t_max: f64,
    /// Obstacle sensing period (s); VISTA runs at 3–5 Hz.
    pub sense_period: f64,
    /// Sensing range of the ground-truth source (m).
    pub sensing_range: f64,
    /// Extra inflation for tracking error, added to the margin when planning (m).
    pub tracking_allowance: f64,
    /// Path planning (APP) settings.
    pub app: AppConfig,
    /// Trajectory generation (ATG) settings.
    pub atg: AtgConfig,
    /// Decision (ADM) settings.
    pub adm: AdmConfig,
    /// Nominal (true and initially believed) limits.
    pub limits: AdpLimits,
    /// An injected loss of turn rate, if any.
    pub failure: Option<Failure>,
    /// Seed of the planners and the obstacle noise.
    pub seed: u64,
}

/// A scene: truth obstacles, start pose, mission.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// Scenario name (used in the output and the plots).
    pub name: String,
    /// The true obstacles.
    pub obstacles: Vec<ObstacleConstraint>,
    /// The vehicle's start pose.
    pub start: Pose,
    /// What the vehicle is asked to do.
    pub mission: Mission,
    /// Loop settings.
    pub config: MatrixSimConfig,
}

/// One logged control step (the trajectory CSV row).
#[derive(Clone, Copy, Debug)]
pub struct SimRow {
    /// Time (s).
    pub t: f64,
    /// Vehicle position (x, y, z) in m.
    pub p: [f64; 3],
    /// Heading (rad, from +x, CCW).
    pub heading: f64,
    /// Horizontal speed (m/s).
    pub speed: f64,
    /// Achieved turn rate (rad/s).
    pub turn_rate: f64,
    /// Achieved climb rate (m/s).
    pub climb_rate: f64,
    /// Reference point of the trajectory being tracked (m).
    pub reference: [f64; 3],
    /// Horizontal distance from the vehicle to the reference (m).
    pub tracking_error: f64,
    /// Turn rate limit ADP believes in (rad/s).
    pub adp_turn_rate_max: f64,
    /// The vehicle's true turn rate limit (rad/s).
    pub true_turn_rate_max: f64,
    /// Index of the plan in force in [`SimResult::plans`].
    pub plan_id: usize,
    /// Smallest scaled radius to any true obstacle's margin region (< 1: inside).
    pub margin_ratio: f64,
}

/// An event of the loop.
#[derive(Clone, Debug)]
pub struct Event {
    /// Time of the event (s).
    pub t: f64,
    /// Event kind: "plan", "replan", "retask", "adp", "abort", "popup", "sensor-failure", …
    pub kind: &'static str,
    /// Human-readable detail.
    pub detail: String,
    /// APP + ATG wall time (ms) for planning events.
    pub latency_ms: Option<f64>,
    /// Vehicle position when it happened (m).
    pub p: [f64; 3],
}

/// A fitted trajectory with the time it was put in force.
#[derive(Clone, Debug)]
pub struct PlanRecord {
    /// Time the plan was put in force (s).
    pub t: f64,
    /// Why it was planned (the ADM decision).
    pub reason: String,
    /// The fitted trajectory.
    pub traj: Trajectory,
    /// Whether it is a braking (stop to hover) trajectory rather than a plan.
    pub braking: bool,
}

/// How the run ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    /// Every mission goal was reached.
    Completed,
    /// ADM aborted the mission (the reason).
    Aborted(String),
    /// `t_max` passed first.
    Timeout,
}

impl Outcome {
    /// "completed", "aborted" or "timeout".
    pub fn label(&self) -> &'static str {
        match self {
            Outcome::Completed => "completed",
            Outcome::Aborted(_) => "aborted",
            Outcome::Timeout => "timeout",
        }
    }
}

/// Everything a run produces.
#[derive(Clone, Debug)]
pub struct SimResult {
    /// One row per control step.
    pub rows: Vec<SimRow>,
    /// Loop events in time order.
    pub events: Vec<Event>,
    /// Every trajectory put in force, in order.
    pub plans: Vec<PlanRecord>,
    /// How the run ended.
    pub outcome: Outcome,
    /// Name of the obstacle source.
    pub source: &'static str,
    /// Obstacles as last known to MATRIX.
    pub known: Vec<ObstacleConstraint>,
    /// The mission at the end (after any re-tasking).
    pub final_mission: Mission,
}

impl SimResult {
    /// Smallest [`SimRow::margin_ratio`] over the run (< 1: a margin was entered).
    pub fn min_margin_ratio(&self) -> f64 {
        self.rows
            .iter()
            .map(|r| r.margin_ratio)
            .fold(f64::INFINITY, f64::min)
    }
    /// Wall-clock planning latencies (ms), one per planning event.
    pub(crate) fn latencies_ms(&self) -> Vec<f64> {
        self.events.iter().filter_map(|e| e.latency_ms).collect()
    }
    /// Number of events of `kind`.
    pub fn count(&self, kind: &str) -> usize {
        self.events.iter().filter(|e| e.kind == kind).count()
    }
    /// Horizontal length flown (m).
    pub(crate) fn flown_length(&self) -> f64 {
        self.rows
            .windows(2)
            .map(|w| xy(w[0].p).distance(xy(w[1].p)))
            .sum()
    }
    /// Simulated duration (s).
    pub fn duration(&self) -> f64 {
        self.rows.last().map_or(0.0, |r| r.t)
    }
}

/// Headline numbers of a run (the CLI summary / JSON keys).
#[derive(Clone, Debug, PartialEq)]
pub struct SimStats {
    /// [`Outcome::label`] of the run.
    pub outcome: &'static str,
    /// Simulated duration (s).
    pub duration_s: f64,
    /// Horizontal length flown (m).
    pub flown_m: f64,
    /// Trajectories planned (braking ones excluded).
    pub plans: usize,
    /// Re-plan events.
    pub replans: usize,
    /// Re-task events.
    pub retasks: usize,
    /// ADP limit updates.
    pub adp_updates: usize,
    /// Abort events.
    pub aborts: usize,
    /// Pop-up obstacle events.
    pub popups: usize,
    /// Sensing steps whose obstacle source failed (each makes ADM abort).
    pub sensor_failures: usize,
    /// See [`SimResult::min_margin_ratio`].
    pub min_margin_ratio: f64,
    /// Largest tracking error (m).
    pub max_tracking_error_m: f64,
    /// Largest planning latency (ms).
    pub latency_ms_max: f64,
    /// Mean planning latency (ms; 0 without planning events).
    pub latency_ms_mean: f64,
    /// Fitted trajectories whose sampled rates exceed the limits they were fitted under.
    pub limit_violations: usize,
    /// Loiter radius at the end (0 for point-to-point missions).
    pub final_radius_m: f64,
}

impl SimResult {
    /// The headline numbers of the run.
    pub fn stats(&self) -> SimStats {
        let lat = self.latencies_ms();
        SimStats {
            outcome: self.outcome.label(),
            duration_s: self.duration(),
            flown_m: self.flown_length(),
            plans: self.plans.iter().filter(|p| !p.braking).count(),
            replans: self.count("replan"),
            retasks: self.count("retask"),
            adp_updates: self.count("adp"),
            aborts: self.count("abort"),
            popups: self.count("popup"),
            sensor_failures: self.count("sensor-failure"),
            min_margin_ratio: self.min_margin_ratio(),
            max_tracking_error_m: self
                .rows
                .iter()
                .map(|r| r.tracking_error)
                .fold(0.0, f64::max),
            latency_ms_max: lat.iter().copied().fold(0.0, f64::max),
            latency_ms_mean: if lat.is_empty() {
                0.0
            } else {
                lat.iter().sum::<f64>() / lat.len() as f64
            },
            limit_violations: self
                .plans
                .iter()
                .filter(|p| {
                    super::atg::measure(&p.traj, 0.05)
                        .check(&p.traj.limits, 1e-3)
                        .is_err()
                })
                .count(),
            final_radius_m: match self.final_mission {
                Mission::Loiter { radius, .. } => radius,
                Mission::GoTo { .. } => 0.0,
            },
        }
    }
}

/// Largest simulation step (s).
pub(crate) const MAX_DT: f64 = 1.0;

/// Most simulation steps one run may take (t_max / dt): ~3 h of flight at dt = 1 ms.
pub(crate) const MAX_STEPS: usize = 10_000_000;

/// Tracking gains (see the module docs).
const K_X: f64 = 0.6;
const K_Y: f64 = 0.012;
const K_PSI: f64 = 0.25;
const K_V: f64 = 1.5;
const K_Z: f64 = 1.0;

impl MatrixSimConfig {
    /// Checks every field (`InvalidConfig` names it as its config key, e.g. `sim.dt`).
    pub fn validate(&self) -> Result<(), MatrixError> {
        for (f, v) in [
            ("sim.dt", self.dt),
            ("sim.t_max", self.t_max),
            ("sim.sense_period", self.sense_period),
            ("sim.sensing_range", self.sensing_range),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(MatrixError::InvalidConfig {
                    field: f,
                    reason: format!("{v} must be > 0"),
                });
            }
        }
        if self.dt > MAX_DT {
            // One step integrates the vehicle over dt: beyond a second the kinematics (and
            // with dt = 1e300 the positions) are meaningless.
            return Err(MatrixError::InvalidConfig {
                field: "sim.dt",
                reason: format!("{} s is above the largest step {MAX_DT} s", self.dt),
            });
        }
        let steps = self.t_max / self.dt;
        if steps > MAX_STEPS as f64 {
            return Err(MatrixError::InvalidConfig {
                field: "sim.t_max",
                reason: format!(
                    "t_max / dt = {} / {} = {steps:.3e} steps: at most {MAX_STEPS}",
                    self.t_max, self.dt
                ),
            });
        }
        if !(self.tracking_allowance.is_finite() && self.tracking_allowance >= 0.0) {
            return Err(MatrixError::InvalidConfig {
                field: "sim.tracking_allowance",
                reason: format!("{} must be ≥ 0", self.tracking_allowance),
            });
        }
        if let Some(f) = self.failure {
            if !(f.t.is_finite() && f.turn_rate.is_finite() && f.turn_rate > 0.0) {
                return Err(MatrixError::InvalidConfig {
                    field: "sim.failure",
                    reason: format!("{f:?}: time and turn rate must be finite, turn rate > 0"),
                });
            }
        }
        self.app.validate()?;
        self.limits.validate()
    }
}

/// Runs the closed loop on `scn` with obstacles from `source`.
pub fn run(scn: &Scenario, source: &mut dyn ObstacleSource) -> Result<SimResult, MatrixError> {
    let mut l = Loop::new(scn)?;
    let cfg = &scn.config;
    let steps = (cfg.t_max / cfg.dt).ceil() as usize;
    let mut outcome = Outcome::Timeout;
    for k in 0..=steps {
        let t = k as f64 * cfg.dt;
        l.inject_failure(t);
        if t + 1e-9 >= l.next_sense {
            l.next_sense += cfg.sense_period;
            l.sense(t, source);
        }
        l.observe_adp(t);
        let limits = *l.adp.limits();
        if let Some(o) = l.supervise(t, &limits) {
            outcome = o;
            break;
        }
        l.step_vehicle(t, &limits);
    }
    if outcome == Outcome::Timeout {
        if let Some(r) = l.aborted.take() {
            outcome = Outcome::Aborted(r);
        }
    }
    Ok(SimResult {
        rows: l.rows,
        events: l.events,
        plans: l.plans,
        outcome,
        source: source.name(),
        known: l.known.into_values().collect(),
        final_mission: l.adm.mission,
    })
}

/// The closed loop's state between steps of [`run`].
struct Loop<'a> {
    cfg: &'a MatrixSimConfig,
    adp: Adp,
    adm: Adm,
    /// The APP settings with the tracking allowance added to the margin.
    app_cfg: AppConfig,
    /// True obstacles grown by the margin (for the margin ratio).
    truth_margin: Vec<SafetyRegion>,
    /// What the vehicle can really do (lowered by an injected failure).
    true_limits: AdpLimits,
    pose: Pose,
    vz: f64,
    known: BTreeMap<u32, ObstacleConstraint>,
    /// The trajectory in force and its start time.
    traj: Option<(Trajectory, f64)>,
    rows: Vec<SimRow>,
    events: Vec<Event>,
    plans: Vec<PlanRecord>,
    next_sense: f64,
    last_cmd: [f64; 2],
    last_ach: [f64; 2],
    limits_changed: bool,
    aborted: Option<String>,
    sensor_abort: Option<String>,
    failed: bool,
    plan_seed: u64,
    regions: Vec<SafetyRegion>,
}

impl<'a> Loop<'a> {
    fn new(scn: &'a Scenario) -> Result<Self, MatrixError> {
        let cfg = &scn.config;
        cfg.validate()?;
        for (i, o) in scn.obstacles.iter().enumerate() {
            o.validate(i)?;
        }
        if !(scn.start.p.iter().all(|v| v.is_finite())
            && scn.start.heading.is_finite()
            && scn.start.speed.is_finite())
        {
            return Err(MatrixError::InvalidConfig {
                field: "start",
                reason: format!("{:?} is not finite", scn.start),
            });
        }
        Ok(Self {
            cfg,
            adp: Adp::new(cfg.limits)?,
            adm: Adm::new(scn.mission, cfg.adm, &scn.start)?,
            app_cfg: AppConfig {
                margin: cfg.app.margin + cfg.tracking_allowance,
                ..cfg.app
            },
            truth_margin: scn
                .obstacles
                .iter()
                .map(|o| o.safety_region(cfg.app.margin, 0.0))
                .collect(),
            true_limits: cfg.limits,
            pose: scn.start,
            vz: 0.0,
            known: BTreeMap::new(),
            traj: None,
            rows: Vec::new(),
            events: Vec::new(),
            plans: Vec::new(),
            next_sense: 0.0,
            last_cmd: [0.0; 2],
            last_ach: [0.0; 2],
            limits_changed: false,
            aborted: None,
            sensor_abort: None,
            failed: false,
            plan_seed: cfg.seed,
            regions: Vec::new(),
        })
    }

    fn event(&mut self, t: f64, kind: &'static str, detail: String, latency_ms: Option<f64>) {
        self.events.push(Event {
            t,
            kind,
            detail,
            latency_ms,
            p: self.pose.p,
        });
    }

    /// The injected failure (the vehicle's truth; ADP must find out).
    fn inject_failure(&mut self, t: f64) {
        if let Some(f) = self.cfg.failure {
            if !self.failed && t >= f.t {
                self.failed = true;
                self.true_limits.turn_rate_max = f.turn_rate.min(self.true_limits.turn_rate_max);
                let detail = format!(
                    "rudder locked: true turn rate limit {:.3} rad/s",
                    self.true_limits.turn_rate_max
                );
                self.event(t, "failure", detail, None);
            }
        }
    }

    /// One sensing step: new and updated obstacles, their safety regions.
    fn sense(&mut self, t: f64, source: &mut dyn ObstacleSource) {
        let mut changed = false;
        let sensed = match source.sense(&self.pose, t) {
            Ok(v) => v,
            Err(e) => {
                self.event(
                    t,
                    "sensor-failure",
                    format!("{} failed: {e}", source.name()),
                    None,
                );
                if self.aborted.is_none() && self.sensor_abort.is_none() {
                    self.sensor_abort = Some(format!(
                        "sensor failure ({}): {e}; no obstacle information",
                        source.name()
                    ));
                }
                Vec::new()
            }
        };
        for (i, o) in sensed.into_iter().enumerate() {
            if let Err(e) = o.validate(i) {
                self.event(t, "bad-obstacle", e.to_string(), None);
                continue;
            }
            if !self.known.contains_key(&o.id) {
                let detail = format!(
                    "obstacle {} sensed at ({:.1}, {:.1}), semi-axes ({:.1}, {:.1}, {:.1})",
                    o.id, o.centre[0], o.centre[1], o.axes[0], o.axes[1], o.axes[2]
                );
                self.event(t, "popup", detail, None);
            }
            self.known.insert(o.id, o);
            changed = true;
        }
        if changed {
            self.regions = self
                .known
                .values()
                .map(|o| o.safety_region(self.app_cfg.margin, self.app_cfg.n_sigma))
                .collect();
        }
    }

    /// ADP: lowered limits from commanded vs achieved rates.
    fn observe_adp(&mut self, t: f64) {
        for u in self.adp.observe(self.last_cmd, self.last_ach) {
            self.limits_changed = true;
            let detail = format!("{} lowered {:.3} -> {:.3}", u.channel.field(), u.old, u.new);
            self.event(t, "adp", detail, None);
        }
    }

    /// ADM: progress, completion, decisions, planning and the abort; `Some` ends the run.
    fn supervise(&mut self, t: f64, limits: &AdpLimits) -> Option<Outcome> {
        if self.aborted.is_some() {
            let stopped = self.pose.speed < 0.05
                && self
                    .traj
                    .as_ref()
                    .is_none_or(|(tr, t0)| t - t0 >= tr.duration());
            return stopped.then(|| Outcome::Aborted(self.aborted.clone().unwrap_or_default()));
        }
        if let Some((tr, t0)) = &self.traj {
            self.adm.update_progress(tr, t - t0);
        }
        if let Some(r) = self.sensor_abort.take() {
            self.aborted = Some(r);
        } else if self.adm.route_done() {
            let done = self
                .traj
                .as_ref()
                .is_some_and(|(tr, t0)| t - t0 >= tr.duration() && self.pose.speed < 0.2);
            if done {
                self.event(t, "complete", "mission completed".into(), None);
                return Some(Outcome::Completed);
            }
        } else {
            self.decide(t, limits);
        }
        if let Some(r) = self.aborted.clone() {
            self.event(t, "abort", r, None);
            self.brake(t, limits);
        }
        None
    }

    /// One ADM decision and the (re-)plan it asks for.
    fn decide(&mut self, t: f64, limits: &AdpLimits) {
        let pose = self.pose;
        let off_track = self
            .traj
            .as_ref()
            .map_or(0.0, |(tr, t0)| xy(tr.sample(t - t0).p).distance(xy(pose.p)));
        let dec = self.adm.decide(
            self.traj.as_ref().map(|(tr, t0)| (tr, t - t0)),
            &self.regions,
            limits,
            self.limits_changed,
            off_track,
        );
        self.limits_changed = false;
        let reason = match dec {
            Decision::Continue => None,
            Decision::Replan(r) => Some(("replan", r)),
            Decision::Retask { radius, reason: r } => {
                let old = match self.adm.mission {
                    Mission::Loiter { radius, .. } => radius,
                    _ => 0.0,
                };
                self.adm.retask(radius, &pose);
                let detail = format!("{r}: circle radius {old:.0} -> {radius:.0} m");
                self.event(t, "retask", detail, None);
                Some(("replan", format!("re-tasked to radius {radius:.0} m")))
            }
            Decision::Abort(r) => {
                self.aborted = Some(r);
                None
            }
        };
        if let Some((kind, why)) = reason {
            self.plan(t, kind, why, limits);
        }
    }

    /// APP + ATG from the current pose; the plan goes in force (or the mission aborts).
    fn plan(&mut self, t: f64, kind: &'static str, why: String, limits: &AdpLimits) {
        let obstacles: Vec<ObstacleConstraint> = self.known.values().copied().collect();
        self.plan_seed = self.plan_seed.wrapping_add(1);
        let clock = Instant::now();
        let res = self.adm.plan(
            &self.pose,
            &obstacles,
            limits,
            &self.app_cfg,
            &self.cfg.atg,
            self.plan_seed,
        );
        let ms = clock.elapsed().as_secs_f64() * 1e3;
        match res {
            Ok((plan, tr)) => {
                let kind = if self.traj.is_none() { "plan" } else { kind };
                let detail = format!(
                    "{why}; {} waypoints, {} detour(s) ({}), {:.0} m, {:.1} s",
                    plan.waypoints.len(),
                    plan.detours,
                    plan.planner,
                    tr.length(),
                    tr.duration()
                );
                self.event(t, kind, detail, Some(ms));
                self.plans.push(PlanRecord {
                    t,
                    reason: why,
                    traj: tr.clone(),
                    braking: false,
                });
                self.traj = Some((tr, t));
            }
            Err(e) => self.aborted = Some(format!("{why}: no feasible plan: {e}")),
        }
    }

    /// After an abort: brake to hover along the trajectory in force.
    fn brake(&mut self, t: f64, limits: &AdpLimits) {
        let Some(braking) = self
            .traj
            .as_ref()
            .map(|(tr, t0)| tr.braking_from(t - t0, limits, &self.cfg.atg))
        else {
            return;
        };
        match braking {
            Ok(br) => {
                if let Some((id, s)) = br.first_conflict(0.0, &self.regions) {
                    let detail = format!("braking path meets obstacle {id} at s = {s:.1} m");
                    self.event(t, "warning", detail, None);
                }
                self.plans.push(PlanRecord {
                    t,
                    reason: "abort: brake to hover".into(),
                    traj: br.clone(),
                    braking: true,
                });
                self.traj = Some((br, t));
            }
            Err(e) => {
                let detail = format!("braking trajectory failed: {e}");
                self.event(t, "abort", detail, None);
            }
        }
    }

    /// Control (track the reference; hover in place without one), the row, and the
    /// integration over one step (exact for constant commands over dt).
    fn step_vehicle(&mut self, t: f64, limits: &AdpLimits) {
        let (pose, tl, dt) = (self.pose, self.true_limits, self.cfg.dt);
        let (cmd, reference) = match &self.traj {
            Some((tr, t0)) => {
                let r = tr.sample(t - t0);
                (track(&pose, &r, limits), r.p)
            }
            None => ([-pose.speed / dt, 0.0, 0.0], pose.p),
        };
        let a = cmd[0]
            .clamp(-limits.a_max, limits.a_max)
            .clamp(-tl.a_max, tl.a_max);
        let om_cmd = cmd[1].clamp(-limits.turn_rate_max, limits.turn_rate_max);
        let vz_cmd = cmd[2].clamp(-limits.climb_rate_max, limits.climb_rate_max);
        let om = om_cmd.clamp(-tl.turn_rate_max, tl.turn_rate_max);
        let vz_new = vz_cmd.clamp(-tl.climb_rate_max, tl.climb_rate_max);
        self.last_cmd = [om_cmd, vz_cmd];
        self.last_ach = [om, vz_new];
        let margin_ratio = self
            .truth_margin
            .iter()
            .map(|r| r.scaled_radius(pose.p))
            .fold(f64::INFINITY, f64::min);
        self.rows.push(SimRow {
            t,
            p: pose.p,
            heading: pose.heading,
            speed: pose.speed,
            turn_rate: om,
            climb_rate: self.vz,
            reference,
            tracking_error: xy(pose.p).distance(xy(reference)),
            adp_turn_rate_max: limits.turn_rate_max,
            true_turn_rate_max: tl.turn_rate_max,
            plan_id: self.plans.len(),
            margin_ratio,
        });
        let v0 = pose.speed;
        let v1 = (v0 + a * dt).clamp(0.0, tl.v_max);
        let vm = 0.5 * (v0 + v1);
        let h_mid = pose.heading + 0.5 * om * dt;
        let chord = if (om * dt).abs() > 1e-9 {
            vm * dt * ((0.5 * om * dt).sin() / (0.5 * om * dt))
        } else {
            vm * dt
        };
        let p = &mut self.pose;
        p.p[0] += chord * h_mid.cos();
        p.p[1] += chord * h_mid.sin();
        p.p[2] += 0.5 * (self.vz + vz_new) * dt;
        self.vz = vz_new;
        p.heading = wrap_angle(p.heading + om * dt);
        p.speed = v1;
    }
}

/// Kanayama tracking law; returns [tangential accel, turn rate, climb rate].
fn track(pose: &Pose, r: &super::atg::TrajState, lim: &AdpLimits) -> [f64; 3] {
    let dx = r.p[0] - pose.p[0];
    let dy = r.p[1] - pose.p[1];
    let (s, c) = pose.heading.sin_cos();
    let ex = c * dx + s * dy;
    let ey = -s * dx + c * dy;
    let epsi = wrap_angle(r.heading - pose.heading);
    let vr = r.speed;
    let mut vd = (vr * epsi.cos() + K_X * ex).clamp(0.0, lim.v_max);
    // never catch up faster than the path's curvature allows at the turn-rate limit
    if r.kappa.abs() > 1e-9 {
        vd = vd.min((0.95 * lim.turn_rate_max / r.kappa.abs()).max(vr));
    }
    let vg = vr.max(1.0);
    // feedforward on the vehicle's own speed (path following), feedback as Kanayama
    let om = pose.speed * r.kappa + vg * (K_Y * ey + K_PSI * epsi.sin());
    let a = r.accel + K_V * (vd - pose.speed);
    let vz = r.climb_rate + K_Z * (r.p[2] - pose.p[2]);
    [a, om, vz]
}

/// Default loop settings for a workspace.
pub(crate) fn default_config(
    bounds: Workspace,
    planner: PlannerKind,
    seed: u64,
) -> MatrixSimConfig {
    MatrixSimConfig {
        dt: 0.1,
        t_max: 150.0,
        sense_period: 0.25,
        sensing_range: 60.0,
        tracking_allowance: 0.5,
        app: AppConfig {
            margin: 2.0,
            buffer: 3.0,
            n_sigma: 3.0,
            planner,
            bounds,
        },
        atg: AtgConfig::default(),
        adm: AdmConfig::default(),
        limits: AdpLimits::default(),
        failure: None,
        seed,
    }
}

/// The paper's flight-test story: a loiter circle with a pop-up obstacle on it, then a
/// rudder lock that lowers the turn rate, ADP detection, re-task to a larger circle.
pub fn story_scenario(planner: PlannerKind) -> Scenario {
    let bounds = Workspace {
        min: DVec2::splat(-200.0),
        max: DVec2::splat(200.0),
    };
    let mut config = default_config(bounds, planner, 2004);
    config.dt = 0.05;
    config.t_max = 400.0;
    config.failure = Some(Failure {
        t: 90.0,
        turn_rate: 0.15,
    });
    let radius = 50.0;
    Scenario {
        name: "story".into(),
        // a pole on the circle's north side, a tree inside, a building off the circle
        obstacles: vec![
            ObstacleConstraint {
                yaw: 0.3,
                ..ObstacleConstraint::new(1, [-8.0, 51.0, 15.0], [5.0, 4.0, 30.0])
            },
            ObstacleConstraint::new(2, [10.0, -5.0, 10.0], [6.0, 6.0, 25.0]),
            ObstacleConstraint {
                yaw: -0.4,
                ..ObstacleConstraint::new(3, [120.0, -110.0, 15.0], [15.0, 8.0, 30.0])
            },
        ],
        start: Pose {
            p: [-160.0, -60.0, 30.0],
            heading: 0.0,
            speed: 0.0,
        },
        mission: Mission::Loiter {
            centre: [0.0, 0.0, 30.0],
            radius,
            laps: 2.0,
            speed: 8.0,
        },
        config,
    }
}

/// A seeded random point-to-point scene with `k` obstacles (pop-up, unknown in advance).
pub fn random_scenario(seed: u64, k: usize, planner: PlannerKind) -> Scenario {
    let mut rng = Pcg64::seed_from_u64(seed);
    let bounds = Workspace {
        min: DVec2::splat(-150.0),
        max: DVec2::splat(150.0),
    };
    let mut config = default_config(bounds, planner, seed);
    config.t_max = 150.0;
    let start: [f64; 3] = [-130.0, rng.gen_range(-60.0..60.0), 20.0];
    let goal: [f64; 3] = [130.0, rng.gen_range(-60.0..60.0), rng.gen_range(20.0..40.0)];
    let heading = (goal[1] - start[1]).atan2(goal[0] - start[0]);
    let mut obstacles = Vec::with_capacity(k);
    let mut tries = 0;
    while obstacles.len() < k && tries < 1000 {
        tries += 1;
        let tall = rng.gen_bool(0.85);
        let (cz, az) = if tall {
            (rng.gen_range(10.0..25.0), rng.gen_range(25.0..40.0))
        } else {
            (rng.gen_range(0.0..4.0), rng.gen_range(3.0..8.0))
        };
        // most obstacles near the straight line, so they matter
        let f = rng.gen_range(0.15..0.85);
        let off = rng.gen_range(-40.0..40.0);
        let cx = start[0] + f * (goal[0] - start[0]);
        let cy = start[1] + f * (goal[1] - start[1]) + off;
        let o = ObstacleConstraint {
            id: obstacles.len() as u32 + 1,
            centre: [cx, cy, cz],
            axes: [rng.gen_range(3.0..14.0), rng.gen_range(3.0..14.0), az],
            yaw: rng.gen_range(-1.5..1.5),
            covariance: None,
        };
        let e = o.safety_region(config.app.margin + 12.0, 0.0).ellipse();
        if e.contains(xy(start)) || e.contains(xy(goal)) {
            continue;
        }
        obstacles.push(o);
    }
    Scenario {
        name: format!("random-{seed}"),
        obstacles,
        start: Pose {
            p: start,
            heading,
            speed: 0.0,
        },
        mission: Mission::GoTo { goal },
        config,
    }
}

/// Runs `scn` with the ground-truth shortcut source.
pub fn run_ground_truth(scn: &Scenario) -> Result<SimResult, MatrixError> {
    let mut src = GroundTruthSource::new(
        scn.obstacles.clone(),
        scn.config.sensing_range,
        scn.config.seed,
    );
    run(scn, &mut src)
}

/// Trajectory CSV columns (see README "MATRIX planning").
pub const TRAJECTORY_COLUMNS: &str = "t,x,y,z,heading,speed,turn_rate,climb_rate,ref_x,ref_y,ref_z,tracking_error,adp_turn_rate_max,true_turn_rate_max,plan_id,margin_ratio";

/// Writes `trajectory.csv` (one row per control step) atomically.
pub(crate) fn write_trajectory_csv(path: &Path, rows: &[SimRow]) -> Result<(), MatrixError> {
    Ok(crate::output::write_bytes(
        path,
        trajectory_text(rows).as_bytes(),
    )?)
}

/// One row of the MATRIX `trajectory.csv` (columns [`TRAJECTORY_COLUMNS`]).
#[derive(serde::Serialize, Default)]
struct TrajectoryCsvRow {
    t: Fixed<3>,
    x: Fixed<3>,
    y: Fixed<3>,
    z: Fixed<3>,
    heading: Fixed<5>,
    speed: Fixed<4>,
    turn_rate: Fixed<5>,
    climb_rate: Fixed<4>,
    ref_x: Fixed<3>,
    ref_y: Fixed<3>,
    ref_z: Fixed<3>,
    tracking_error: Fixed<4>,
    adp_turn_rate_max: Fixed<5>,
    true_turn_rate_max: Fixed<5>,
    plan_id: usize,
    /// Capped at 999 (far from every obstacle).
    margin_ratio: Fixed<4>,
}

/// The trajectory table (`csv` crate, header from [`TrajectoryCsvRow`]).
fn trajectory_text(rows: &[SimRow]) -> String {
    csv_text(rows.iter().map(|r| TrajectoryCsvRow {
        t: Fixed(r.t),
        x: Fixed(r.p[0]),
        y: Fixed(r.p[1]),
        z: Fixed(r.p[2]),
        heading: Fixed(r.heading),
        speed: Fixed(r.speed),
        turn_rate: Fixed(r.turn_rate),
        climb_rate: Fixed(r.climb_rate),
        ref_x: Fixed(r.reference[0]),
        ref_y: Fixed(r.reference[1]),
        ref_z: Fixed(r.reference[2]),
        tracking_error: Fixed(r.tracking_error),
        adp_turn_rate_max: Fixed(r.adp_turn_rate_max),
        true_turn_rate_max: Fixed(r.true_turn_rate_max),
        plan_id: r.plan_id,
        margin_ratio: Fixed(r.margin_ratio.min(999.0)),
    }))
}

/// Writes `events.csv` (`t,kind,x,y,latency_ms,detail`) atomically.
pub(crate) fn write_events_csv(path: &Path, events: &[Event]) -> Result<(), MatrixError> {
    Ok(crate::output::write_bytes(
        path,
        events_text(events).as_bytes(),
    )?)
}

/// One row of the MATRIX `events.csv`; `detail` is always quoted (`"` in it become `'`).
#[derive(serde::Serialize, Default)]
struct EventCsvRow {
    t: Fixed<2>,
    kind: &'static str,
    x: Fixed<2>,
    y: Fixed<2>,
    latency_ms: Option<Fixed<3>>,
    detail: Quoted,
}

/// The events table (`csv` crate, header from [`EventCsvRow`]; fields written verbatim).
fn events_text(events: &[Event]) -> String {
    csv_text_verbatim(events.iter().map(|ev| EventCsvRow {
        t: Fixed(ev.t),
        kind: ev.kind,
        x: Fixed(ev.p[0]),
        y: Fixed(ev.p[1]),
        latency_ms: ev.latency_ms.map(Fixed),
        detail: Quoted(ev.detail.clone()),
    }))
}

/// Top view: true obstacles (black) with margins (grey), obstacles as last sensed (orange),
/// every fitted plan (thin, palette colours), the flown path (thick blue), planning events
/// (red rings, numbered), ADP/failure events (magenta squares).
fn plot_top_view(scn: &Scenario, res: &SimResult, path: &Path) -> Result<(), MatrixError> {
    use crate::chart::{ellipse, Figure, Mark, Panel};
    let b = scn.config.app.bounds;
    let title = format!(
        "MATRIX {}: {} ({} plans)",
        scn.name,
        res.outcome.label(),
        res.plans.len()
    );
    let mut p = Panel::new(
        &title,
        "x east (m)",
        "y north (m)",
        (b.min.x, b.max.x),
        (b.min.y, b.max.y),
    );
    p.equal = true;
    let ell = |r: &SafetyRegion| ellipse((r.centre[0], r.centre[1]), r.axes[0], r.axes[1], r.yaw);
    for o in &scn.obstacles {
        let r = o.safety_region(0.0, 0.0);
        p.marks.push(Mark::Outline {
            points: ell(&r),
            color: draw::BLACK,
        });
        p.marks.push(Mark::Outline {
            points: ell(&r.grown(scn.config.app.margin)),
            color: draw::GRAY,
        });
    }
    for o in &res.known {
        let r = o.safety_region(
            scn.config.app.margin + scn.config.tracking_allowance,
            scn.config.app.n_sigma,
        );
        p.marks.push(Mark::Outline {
            points: ell(&r),
            color: draw::ORANGE,
        });
    }
    for (i, pr) in res.plans.iter().enumerate() {
        let col = if pr.braking {
            draw::RED
        } else {
            draw::palette(i + 2)
        };
        let pts = pr.traj.polyline(1.0).iter().map(|q| (q[0], q[1])).collect();
        p.marks.push(Mark::Line {
            points: pts,
            color: col,
            width: 1,
            label: (i == 0).then(|| "plans".to_string()),
        });
        p.marks.push(Mark::Dots {
            points: pr.traj.waypoints.iter().map(|w| (w.p[0], w.p[1])).collect(),
            color: col,
            radius: 1,
            label: None,
        });
    }
    p.marks.push(Mark::Line {
        points: res.rows.iter().map(|r| (r.p[0], r.p[1])).collect(),
        color: draw::BLUE,
        width: 3,
        label: Some("flown".into()),
    });
    let mut n = 0;
    let (mut rings, mut squares) = (Vec::new(), Vec::new());
    for ev in &res.events {
        match ev.kind {
            "plan" | "replan" | "abort" => {
                n += 1;
                rings.push((ev.p[0], ev.p[1]));
                p.marks.push(Mark::Text {
                    at: (ev.p[0], ev.p[1]),
                    text: n.to_string(),
                    color: draw::RED,
                    size: 12,
                    offset: (7, -16),
                });
            }
            "retask" | "adp" | "failure" => squares.push((ev.p[0], ev.p[1])),
            _ => {}
        }
    }
    p.marks.push(Mark::Rings {
        points: rings,
        color: draw::RED,
        radius: 6,
    });
    p.marks.push(Mark::Squares {
        points: squares,
        color: draw::MAGENTA,
        size: 5,
    });
    let mut ends = vec![(scn.start.p[0], scn.start.p[1])];
    if let Mission::GoTo { goal } = scn.mission {
        ends.push((goal[0], goal[1]));
    }
    p.marks.push(Mark::Dots {
        points: ends,
        color: draw::GREEN,
        radius: 4,
        label: Some("start / goal".into()),
    });
    p.legend = crate::chart::LegendPosition::UpperLeft;
    let c = Figure {
        width: 900,
        height: 900,
        panels: vec![p],
    }
    .to_canvas()?;
    c.save_png(path)?;
    Ok(())
}

/// Paths written by [`write_outputs`].
#[derive(Clone, Debug)]
pub struct OutputFiles {
    /// `trajectory.csv`.
    pub trajectory_csv: PathBuf,
    /// `events.csv`.
    pub events_csv: PathBuf,
    /// `top_view.png`.
    pub plot_png: PathBuf,
}

/// Writes `trajectory.csv`, `events.csv` and `top_view.png` into `dir`.
pub fn write_outputs(
    scn: &Scenario,
    res: &SimResult,
    dir: &Path,
) -> Result<OutputFiles, MatrixError> {
    std::fs::create_dir_all(dir).map_err(|e| crate::output::OutputError::Write {
        path: dir.to_path_buf(),
        reason: e.to_string(),
    })?;
    let out = OutputFiles {
        trajectory_csv: dir.join("trajectory.csv"),
        events_csv: dir.join("events.csv"),
        plot_png: dir.join("top_view.png"),
    };
    write_trajectory_csv(&out.trajectory_csv, &res.rows)?;
    write_events_csv(&out.events_csv, &res.events)?;
    plot_top_view(scn, res, &out.plot_png)?;
    Ok(out)
}

/// The re-planning benchmark fixture: a random 10-obstacle scene (all obstacles known,
/// centre σ = 0.3 m), the vehicle at the start at full speed heading to the goal, at least
/// one leg needing a detour.
#[derive(Clone, Debug)]
pub struct ReplanCase {
    /// The decision layer, with the mission to the goal.
    pub adm: Adm,
    /// Vehicle pose at the start, at full speed towards the goal.
    pub pose: Pose,
    /// The obstacles, all known, centre σ = 0.3 m.
    pub obstacles: Vec<ObstacleConstraint>,
    /// Vehicle limits.
    pub limits: AdpLimits,
    /// Planning settings.
    pub app: AppConfig,
    /// Trajectory settings.
    pub atg: AtgConfig,
}

impl ReplanCase {
    /// The case for the first seed from 40 whose random scene (`k` obstacles) needs a detour.
    pub fn new(k: usize, planner: PlannerKind) -> Self {
        let mut seed = 40;
        loop {
            let scn = random_scenario(seed, k, planner);
            let var = 0.09;
            let obstacles: Vec<ObstacleConstraint> = scn
                .obstacles
                .iter()
                .map(|o| ObstacleConstraint {
                    covariance: Some([[var, 0.0, 0.0], [0.0, var, 0.0], [0.0, 0.0, var]]),
                    ..*o
                })
                .collect();
            let pose = Pose {
                speed: scn.config.limits.v_max,
                ..scn.start
            };
            let app = AppConfig {
                margin: scn.config.app.margin + scn.config.tracking_allowance,
                ..scn.config.app
            };
            let case = Self {
                adm: Adm::new(scn.mission, scn.config.adm, &pose).expect("valid mission"),
                pose,
                obstacles,
                limits: scn.config.limits,
                app,
                atg: scn.config.atg,
            };
            if case.obstacles.len() == k {
                if let Ok((plan, _)) = case.replan() {
                    if plan.detours > 0 {
                        return case;
                    }
                }
            }
            seed += 1;
        }
    }

    /// APP + ATG with ADM's conflict resolution (what a re-plan costs in the loop).
    pub fn replan(&self) -> Result<(super::app::Plan, Trajectory), MatrixError> {
        self.adm.plan(
            &self.pose,
            &self.obstacles,
            &self.limits,
            &self.app,
            &self.atg,
            7,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::matrix::atg::measure;

    #[test]
    fn trajectory_header_is_the_row_types_fields() {
        assert_eq!(
            crate::output::csv_header::<TrajectoryCsvRow>(),
            TRAJECTORY_COLUMNS
        );
        assert_eq!(trajectory_text(&[]), format!("{TRAJECTORY_COLUMNS}\n"));
    }

    #[test]
    fn story_runs_end_to_end() {
        let scn = story_scenario(PlannerKind::Rrt);
        let res = run_ground_truth(&scn).unwrap();
        let kinds: Vec<&str> = res.events.iter().map(|e| e.kind).collect();
        for e in &res.events {
            eprintln!("{:7.2} {:8} {}", e.t, e.kind, e.detail);
        }
        assert_eq!(res.outcome, Outcome::Completed, "{kinds:?}");
        assert!(
            res.count("popup") >= 1 && res.count("replan") >= 2,
            "{kinds:?}"
        );
        assert_eq!(res.count("adp"), 1, "{kinds:?}");
        assert_eq!(res.count("retask"), 1, "{kinds:?}");
        let i_fail = kinds.iter().position(|k| *k == "failure").unwrap();
        let i_adp = kinds.iter().position(|k| *k == "adp").unwrap();
        let i_retask = kinds.iter().position(|k| *k == "retask").unwrap();
        assert!(i_fail < i_adp && i_adp < i_retask);
        match res.final_mission {
            Mission::Loiter { radius, .. } => assert!(radius > 50.0),
            m => panic!("{m:?}"),
        }
        assert!(res.min_margin_ratio() > 1.0, "{}", res.min_margin_ratio());
        for p in &res.plans {
            measure(&p.traj, 0.05).check(&p.traj.limits, 1e-3).unwrap();
        }
    }
}
