//! Health monitor of a CML run: says when the filter stopped being believable.
//!
//! A run is `ok`, `degraded` or `diverged`; the first frame and the reason of the worst state
//! are kept. Checks, per frame (see [`HealthParams`] for the thresholds):
//!
//! * **Windowed NIS.** The sum of the NIS of the map updates over the last `window` frames
//!   against the χ² quantile of their summed degrees of freedom: above the `nis_prob`
//!   quantile → degraded; a mean NIS per degree of freedom above `nis_diverged` → diverged.
//! * **Unexplained pose steps.** The committed pose of frame `k` against the prediction of
//!   frame `k − 1`'s committed pose and covariance by the motion model (constant velocity
//!   over `dt`, or the frame's odometry): a consistent update moves the pose by `W ν` with
//!   covariance `P⁻ − P⁺ ≤ P⁻`, so `d² = Δᵀ P⁻⁻¹ Δ` (3 dof) above the `jump_prob` quantile
//!   → degraded; above `jump_diverged`, or a heading step of more than `heading_diverged`
//!   rad → diverged.
//! * **Pose covariance growth.** The position 1σ above `max_sigma_xy` m or the heading 1σ
//!   above `max_sigma_psi` rad at any frame → degraded (the map no longer constrains the
//!   vehicle). The default heading limit, 6°, is where the filter's own probability of a
//!   heading error beyond 10° reaches 10 % (10° = 1.67σ): such a run cannot vouch for its
//!   map's orientation to 10°.
//! * **Drift budget.** At the last frame, the position 1σ (`√(P_xx + P_yy)`) above
//!   `max_drift_fraction` × the distance travelled (the length of the estimated path) and
//!   above `drift_floor` m → degraded. The default, 6.5 %, is where the filter's own
//!   probability of a final position error beyond 10 % of the path, `exp(−(0.10/0.065)²)`
//!   for a circular error, reaches 9 %.
//!
//!   These two checks use the filter's own covariance; they flag runs that *might* be
//!   wrong as well as those that are: a run that dead-reckoned for long with no target in
//!   view and ended 1σ off cannot be told from one that ended 0.3σ off — no return was
//!   seen that could tell them apart. A filter that is confidently wrong (small
//!   covariance, large error) is left to the NIS and pose-step checks. (The defaults were
//!   chosen on the mechanical tuning seeds 0–19 of tests/cml_acceptance.rs, where 5° and
//!   5 % flagged 6 of 18 good runs; 5.5°–7° with 6–8 % all flag the same 3, each with
//!   a final 1σ of 10–16 % of its path, and both divergences.)
//! * **Map lost.** A run of frames with returns and map targets predicted in view but not
//!   one map update, whose probability under the sensor model (`Π (1 − P_D)^{in view}`)
//!   falls below `lost_prob` → degraded (the vehicle no longer sees its map where it
//!   believes it is).
//! * **Refused map updates.** Labelled updates that the gate refused on replay, more than
//!   `max_rejected_fraction` of all updates (and at least 3) → degraded.
#![allow(non_snake_case)]

use super::{wrap_angle, MapParams, Odometry, StochasticMap};
use crate::track::gate::chi2_quantile;
use nalgebra::{Matrix3, Matrix6, Vector6};
use serde::{Deserialize, Serialize};

/// Overall state of a run (ordered: `Ok < Degraded < Diverged`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HealthState {
    /// No check fired: the filter is believable.
    Ok,
    /// A soft check fired (NIS or pose step above its bound, large covariance or drift,
    /// map lost, refused updates): the estimate is usable with care.
    Degraded,
    /// A hard check fired (windowed NIS, pose step or heading step far out): the estimate
    /// is not to be trusted.
    Diverged,
}

impl HealthState {
    /// Lower-case name, as serialised (`ok`, `degraded`, `diverged`).
    pub fn name(self) -> &'static str {
        match self {
            HealthState::Ok => "ok",
            HealthState::Degraded => "degraded",
            HealthState::Diverged => "diverged",
        }
    }
}

/// Thresholds of the monitor (the `[health]` table of a CML config).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HealthParams {
    /// Frames in the NIS window.
    pub window: usize,
    /// χ² probability of the windowed NIS bound over the whole run: each window is
    /// tested at `1 − (1 − nis_prob) / n`, n = the non-overlapping windows so far.
    pub nis_prob: f64,
    /// Mean NIS per degree of freedom over the window that counts as divergence.
    pub nis_diverged: f64,
    /// χ² (3 dof) probability of the pose-step bound.
    pub jump_prob: f64,
    /// Pose-step `d²` that counts as divergence.
    pub jump_diverged: f64,
    /// Heading step (rad) that counts as divergence when the model does not explain it.
    pub heading_diverged: f64,
    /// Position 1σ (m) and heading 1σ (rad) above which the run is degraded.
    pub max_sigma_xy: f64,
    /// Heading 1σ (rad) above which the run is degraded.
    pub max_sigma_psi: f64,
    /// Final position 1σ, as a fraction of the distance travelled, above which the run is
    /// degraded.
    pub max_drift_fraction: f64,
    /// Position 1σ (m) that never counts against the drift budget (short runs, where the
    /// initial uncertainty dominates).
    pub drift_floor: f64,
    /// Fraction of refused map updates above which the run is degraded.
    pub max_rejected_fraction: f64,
    /// Probability of a run of frames in which every in-view target was missed below
    /// which the map counts as lost (over the whole run: divided by the number of
    /// `window`-frame stretches so far, as `nis_prob`'s complement).
    pub lost_prob: f64,
}

impl Default for HealthParams {
    fn default() -> Self {
        HealthParams {
            window: 10,
            nis_prob: 0.999,
            nis_diverged: 10.0,
            jump_prob: 0.9999,
            jump_diverged: 400.0,
            heading_diverged: 0.5,
            max_sigma_xy: 2.0,
            max_sigma_psi: 6.0 * std::f64::consts::PI / 180.0,
            max_drift_fraction: 0.065,
            drift_floor: 0.1,
            max_rejected_fraction: 0.05,
            lost_prob: 1e-4,
        }
    }
}

impl HealthParams {
    /// Checks every value; the error names the key.
    pub fn validate(&self) -> Result<(), String> {
        let prob = |v: f64, k: &str| {
            if v > 0.0 && v < 1.0 {
                Ok(())
            } else {
                Err(format!("{k} = {v} must be in (0, 1)"))
            }
        };
        let pos = |v: f64, k: &str| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("{k} = {v} must be a finite number > 0"))
            }
        };
        if self.window == 0 {
            return Err("window = 0 must be ≥ 1".into());
        }

        prob(self.nis_prob, "nis_prob")?;
        prob(self.jump_prob, "jump_prob")?;
        prob(self.lost_prob, "lost_prob")?;
        pos(self.nis_diverged, "nis_diverged")?;
        pos(self.jump_diverged, "jump_diverged")?;
        pos(self.heading_diverged, "heading_diverged")?;
        pos(self.max_sigma_xy, "max_sigma_xy")?;
        pos(self.max_sigma_psi, "max_sigma_psi")?;
        pos(self.max_drift_fraction, "max_drift_fraction")?;
        if !(self.drift_floor.is_finite() && self.drift_floor >= 0.0) {
            return Err(format!("drift_floor = {} must be ≥ 0", self.drift_floor));
        }
        if !(self.max_rejected_fraction.is_finite() && self.max_rejected_fraction >= 0.0) {
            return Err(format!(
                "max_rejected_fraction = {} must be ≥ 0",
                self.max_rejected_fraction
            ));
        }
        Ok(())
    }
}

/// What the monitor sees of one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct HealthFrame {
    /// Frame index (0-based), used in the events.
    pub index: usize,
    /// Frame time (s).
    pub t: f64,
    /// Committed vehicle state and covariance after the frame.
    pub vehicle: [f64; 6],
    /// Vehicle covariance (6×6, same order as `vehicle`).
    pub P_vv: Matrix6<f64>,
    /// Odometry that predicted this frame (else constant velocity over the time step).
    pub odometry: Option<Odometry>,
    /// NIS and degrees of freedom of the map updates of this frame.
    pub nis: Vec<(f64, usize)>,
    /// Map updates of this frame, and how many of them the gate refused.
    pub updates: usize,
    /// Map updates of this frame that the gate refused.
    pub rejected: usize,
    /// Returns of the frame, map targets predicted in the field of view, and the
    /// probability that all of them are missed (`(1 − P_D)^{in_view}`).
    pub returns: usize,
    /// Map targets predicted in the field of view.
    pub in_view: usize,
    /// Probability (0–1) that every in-view target is missed.
    pub miss_all_prob: f64,
    /// The map corrected the pose at this frame (a loop closure fused targets, or a
    /// re-localisation moved the vehicle): a pose step here is the correction, not a
    /// jump, so the pose-step check does not judge it, and a frame without map updates
    /// here is not counted as blind by the map-lost check.
    pub map_corrected: bool,
}

/// One finding.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct HealthEvent {
    /// Frame index at which the check fired.
    pub frame: usize,
    /// State this finding implies.
    pub state: HealthState,
    /// Human-readable reason (check name and figures).
    pub reason: String,
}

/// Result of the monitor.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct HealthReport {
    /// Overall state: the worst of the events (`Ok` when none).
    pub state: HealthState,
    /// First frame at which the final state was reached, and why.
    pub frame: Option<usize>,
    /// Reason of that first event (`None` when `Ok`).
    pub reason: Option<String>,
    /// First event of each check (NIS, pose step, covariance, refused updates).
    pub events: Vec<HealthEvent>,
    /// Largest windowed mean NIS per dof and largest pose-step d² seen.
    pub max_window_nis: f64,
    /// Largest pose-step `d²` seen (3 dof).
    pub max_pose_step_d2: f64,
    /// Refused map updates over the run.
    pub rejected_updates: usize,
    /// Map updates over the run.
    pub updates: usize,
    /// Frames whose pose a loop closure or re-localisation corrected
    /// ([`HealthFrame::map_corrected`]): the pose-step check does not judge them, so they
    /// are counted here, with the largest such step, for the summary to show.
    pub map_corrections: usize,
    /// Largest pose-step `d²` of those frames (0 when none).
    pub max_corrected_step_d2: f64,
}

impl HealthReport {
    /// The stderr line.
    pub fn line(&self) -> String {
        match (&self.frame, &self.reason) {
            (Some(f), Some(r)) => format!("health: {} from frame {f}: {r}", self.state.name()),
            _ => format!("health: {}", self.state.name()),
        }
    }
}

/// Runs every check over the frames of a run (in order).
pub fn assess(frames: &[HealthFrame], map: &MapParams, p: &HealthParams) -> HealthReport {
    let mut m = Monitor::new(map, p);
    for (k, f) in frames.iter().enumerate() {
        let prev = k.checked_sub(1).map(|j| &frames[j]);
        if let Some(g) = prev {
            let step = (f.vehicle[0] - g.vehicle[0]).hypot(f.vehicle[1] - g.vehicle[1]);
            if step.is_finite() {
                m.travelled += step;
            }
        }
        m.map_lost(f, k);
        m.rejected += f.rejected;
        m.updates += f.updates;
        m.windowed_nis(frames, k);
        if let Some(g) = prev {
            if f.map_corrected {
                m.corrected_step(g, f);
            } else {
                m.pose_step(g, f);
            }
        }
        m.covariance(f, k + 1 == frames.len());
        m.refused(f);
    }
    m.report()
}

/// The running state of [`assess`]: the events found so far and the running sums.
struct Monitor<'a> {
    map: &'a MapParams,
    p: &'a HealthParams,
    events: Vec<HealthEvent>,
    max_nis: f64,
    max_d2: f64,
    rejected: usize,
    updates: usize,
    /// χ²₃ quantile of `jump_prob`.
    jump_deg: f64,
    /// Frames in the current run of "returns and targets in view but no update", and the
    /// log-probability of that run under the sensor model.
    blind: usize,
    blind_lp: f64,
    travelled: f64,
    /// Map-corrected frames, and their largest pose step.
    corrections: usize,
    max_corrected_d2: f64,
}

impl<'a> Monitor<'a> {
    fn new(map: &'a MapParams, p: &'a HealthParams) -> Self {
        Self {
            map,
            p,
            events: Vec::new(),
            max_nis: 0.0,
            max_d2: 0.0,
            rejected: 0,
            updates: 0,
            jump_deg: chi2_quantile(p.jump_prob, 3.0),
            blind: 0,
            blind_lp: 0.0,
            travelled: 0.0,
            corrections: 0,
            max_corrected_d2: 0.0,
        }
    }

    /// Keeps the first event of each kind, and the first divergence of each kind.
    fn note(&mut self, kind: usize, frame: usize, state: HealthState, reason: String) {
        let dup = self
            .events
            .iter()
            .any(|e| e.reason.starts_with(KINDS[kind]) && e.state >= state);
        if !dup {
            self.events.push(HealthEvent {
                frame,
                state,
                reason,
            });
        }
    }

    fn map_lost(&mut self, f: &HealthFrame, k: usize) {
        // A frame whose returns corrected the map (loop closure, re-localisation) is
        // not a blind frame: its sightings went into the correction.
        if f.returns > 0 && f.in_view > 0 && f.updates == 0 && !f.map_corrected {
            self.blind += 1;
            self.blind_lp += f.miss_all_prob.max(1e-300).ln();
        } else if f.updates > 0 {
            self.blind = 0;
            self.blind_lp = 0.0;
        }
        // Corrected like the windowed NIS, so a long run's chance of a false "map lost"
        // stays about `lost_prob`.
        if self.blind > 0 && self.blind_lp < (self.p.lost_prob / self.windows(k)).ln() {
            let reason = format!(
                "{}: {} frames with returns and {} targets in view but no map update (probability {:.1e})",
                KINDS[4], self.blind, f.in_view, self.blind_lp.exp()
            );
            self.note(4, f.index, HealthState::Degraded, reason);
        }
    }

    /// Non-overlapping `window`-frame stretches in frames 0..=k (at least 1): the
    /// Bonferroni divisor of the run-wide checks (at a fixed per-window 0.999 a consistent
    /// filter over 7,000 frames exceeds the bound somewhere almost surely).
    fn windows(&self, k: usize) -> f64 {
        ((k + 1) / self.p.window.max(1)).max(1) as f64
    }

    fn windowed_nis(&mut self, frames: &[HealthFrame], k: usize) {
        let p = self.p;
        let f = &frames[k];
        let w0 = (k + 1).saturating_sub(p.window);
        let (mut s, mut dof) = (0.0, 0usize);
        for g in &frames[w0..=k] {
            for &(v, d) in &g.nis {
                s += v;
                dof += d;
            }
        }
        if dof < 4 {
            return;
        }
        let mean = s / dof as f64;
        self.max_nis = self.max_nis.max(mean);
        // Corrected for the number of windows tested so far, so the run-wide chance of
        // a false flag stays about 1 − nis_prob however long the run.
        let windows = self.windows(k);
        let bound = chi2_quantile(1.0 - (1.0 - p.nis_prob) / windows, dof as f64);
        if mean > p.nis_diverged {
            let reason = format!(
                "{}: mean {mean:.2} per dof over frames {}..={} (limit {})",
                KINDS[0], frames[w0].index, f.index, p.nis_diverged
            );
            self.note(0, f.index, HealthState::Diverged, reason);
        } else if s > bound {
            let reason = format!(
                "{}: {s:.1} over {dof} dof in frames {}..={} (χ² bound {bound:.1}: {} over the run's {windows} windows so far)",
                KINDS[0], frames[w0].index, f.index, p.nis_prob
            );
            self.note(0, f.index, HealthState::Degraded, reason);
        }
    }

    /// A map-corrected frame: its pose step is the correction, recorded, not judged.
    fn corrected_step(&mut self, g: &HealthFrame, f: &HealthFrame) {
        self.corrections += 1;
        if let Some((d2, _)) = pose_step(g, f, self.map) {
            self.max_corrected_d2 = self.max_corrected_d2.max(d2);
        }
    }

    /// Pose step of `f` against the motion model's prediction from `g`.
    fn pose_step(&mut self, g: &HealthFrame, f: &HealthFrame) {
        let p = self.p;
        let Some((d2, dpsi)) = pose_step(g, f, self.map) else {
            return;
        };
        self.max_d2 = self.max_d2.max(d2);
        let big_turn = dpsi.abs() > p.heading_diverged;
        if d2 > p.jump_diverged || (big_turn && d2 > self.jump_deg) {
            let reason = format!(
                "{}: d² {d2:.1}, heading step {:.1}° that the motion model does not explain",
                KINDS[1],
                dpsi.to_degrees()
            );
            self.note(1, f.index, HealthState::Diverged, reason);
        } else if d2 > self.jump_deg {
            let reason = format!(
                "{}: d² {d2:.1} > χ²₃({}) = {:.1}, heading step {:.2}°",
                KINDS[1],
                p.jump_prob,
                self.jump_deg,
                dpsi.to_degrees()
            );
            self.note(1, f.index, HealthState::Degraded, reason);
        }
    }

    /// Covariance growth at every frame, and the drift budget at the last one.
    fn covariance(&mut self, f: &HealthFrame, last: bool) {
        let p = self.p;
        let sxy = (f.P_vv[(0, 0)] + f.P_vv[(1, 1)]).max(0.0).sqrt();
        let spsi = f.P_vv[(2, 2)].max(0.0).sqrt();
        if sxy > p.max_sigma_xy || spsi > p.max_sigma_psi || !sxy.is_finite() {
            let reason = format!(
                "{}: position 1σ {sxy:.3} m (limit {}), heading 1σ {:.2}° (limit {:.2}°)",
                KINDS[2],
                p.max_sigma_xy,
                spsi.to_degrees(),
                p.max_sigma_psi.to_degrees()
            );
            self.note(2, f.index, HealthState::Degraded, reason);
        }
        let travelled = self.travelled;
        if last && travelled > 0.0 && sxy > p.drift_floor && sxy > p.max_drift_fraction * travelled
        {
            let reason = format!(
                "{}: final position 1σ {sxy:.3} m is {:.1} % of the {travelled:.2} m travelled (limit {:.1} %)",
                KINDS[5],
                100.0 * sxy / travelled,
                100.0 * p.max_drift_fraction
            );
            self.note(5, f.index, HealthState::Degraded, reason);
        }
    }

    fn refused(&mut self, f: &HealthFrame) {
        let (rejected, updates) = (self.rejected, self.updates);
        if rejected >= 3 && rejected as f64 > self.p.max_rejected_fraction * updates.max(1) as f64 {
            let reason = format!(
                "{}: {rejected} of {} labelled map updates refused by the gate",
                KINDS[3],
                updates + rejected
            );
            self.note(3, f.index, HealthState::Degraded, reason);
        }
    }

    fn report(self) -> HealthReport {
        let state = self
            .events
            .iter()
            .map(|e| e.state)
            .max()
            .unwrap_or(HealthState::Ok);
        let first = self
            .events
            .iter()
            .filter(|e| e.state == state)
            .min_by_key(|e| e.frame);
        HealthReport {
            state,
            frame: first.map(|e| e.frame),
            reason: first.map(|e| e.reason.clone()),
            max_window_nis: self.max_nis,
            max_pose_step_d2: self.max_d2,
            rejected_updates: self.rejected,
            updates: self.updates,
            map_corrections: self.corrections,
            max_corrected_step_d2: self.max_corrected_d2,
            events: self.events,
        }
    }
}

const KINDS: [&str; 6] = [
    "windowed NIS",
    "pose step",
    "pose covariance",
    "refused updates",
    "map lost",
    "drift budget",
];

/// `d²` of frame `b`'s pose against the prediction from frame `a`, and the heading step.
fn pose_step(a: &HealthFrame, b: &HealthFrame, map: &MapParams) -> Option<(f64, f64)> {
    let x0 = Vector6::from_column_slice(&a.vehicle);
    let P0 = 0.5 * (a.P_vv + a.P_vv.transpose());
    let mut m = StochasticMap::new(*map, x0, P0).ok()?;
    match &b.odometry {
        Some(o) => m.predict_odometry_over(o, (b.t - a.t).max(0.0)).ok()?,
        None => m.predict((b.t - a.t).max(0.0)).ok()?,
    }
    let (xp, Pp) = m.pose();
    let d = nalgebra::Vector3::new(
        b.vehicle[0] - xp[0],
        b.vehicle[1] - xp[1],
        wrap_angle(b.vehicle[2] - xp[2]),
    );
    let P: Matrix3<f64> = 0.5 * (Pp + Pp.transpose());
    let c = P.cholesky()?;
    Some((d.dot(&c.solve(&d)), d[2]))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frames(n: usize, jump_at: Option<usize>) -> Vec<HealthFrame> {
        let P = Matrix6::from_diagonal(&Vector6::new(1e-4, 1e-4, 1e-5, 1e-4, 1e-4, 1e-6));
        (0..n)
            .map(|k| {
                let mut v = [0.1 * k as f64, 0.0, 0.0, 0.1, 0.0, 0.0];
                if jump_at.is_some_and(|j| k >= j) {
                    v[2] = 3.0; // heading flipped
                }
                HealthFrame {
                    index: k,
                    t: k as f64,
                    vehicle: v,
                    P_vv: P,
                    odometry: None,
                    nis: vec![(2.0, 2)],
                    updates: 1,
                    rejected: 0,
                    returns: 2,
                    in_view: 1,
                    miss_all_prob: 0.1,
                    map_corrected: false,
                }
            })
            .collect()
    }

    #[test]
    fn steady_run_is_ok_and_a_heading_flip_diverges() {
        let mp = MapParams::default();
        let hp = HealthParams::default();
        let r = assess(&frames(30, None), &mp, &hp);
        assert_eq!(r.state, HealthState::Ok, "{r:?}");
        let r = assess(&frames(30, Some(12)), &mp, &hp);
        assert_eq!(r.state, HealthState::Diverged, "{r:?}");
        assert_eq!(r.frame, Some(12));
        assert!(r.line().contains("diverged from frame 12"), "{}", r.line());
        // The same step made by a loop closure or a re-localisation is the map's
        // correction, not a jump.
        let mut f = frames(30, Some(12));
        f[12].map_corrected = true;
        let r = assess(&f, &mp, &hp);
        assert_eq!(r.state, HealthState::Ok, "{r:?}");
        // ... but the report says a correction was made, and how big.
        assert_eq!(r.map_corrections, 1);
        assert!(r.max_corrected_step_d2 > hp.jump_diverged, "{r:?}");
    }

    #[test]
    fn high_nis_window_is_flagged() {
        let mp = MapParams::default();
        let hp = HealthParams::default();
        let mut f = frames(30, None);
        for g in &mut f[20..] {
            g.nis = vec![(9.0, 2)];
        }
        let r = assess(&f, &mp, &hp);
        assert_eq!(r.state, HealthState::Degraded, "{r:?}");
        assert!(r.reason.as_ref().unwrap().contains("NIS"), "{r:?}");
        assert!(r.frame.unwrap() >= 20);
        for g in &mut f[20..] {
            g.nis = vec![(60.0, 2)];
        }
        assert_eq!(assess(&f, &mp, &hp).state, HealthState::Diverged);
        // returns and targets in view, but no update for 6 frames: map lost
        let mut f = frames(30, None);
        for g in &mut f[10..16] {
            g.nis.clear();
            g.updates = 0;
        }
        let r = assess(&f, &mp, &hp);
        assert_eq!(r.state, HealthState::Degraded, "{r:?}");
        // 0.1 per frame: below 1e-4 at the 5th blind frame
        assert_eq!(r.frame, Some(14));
        assert!(r.reason.unwrap().contains("map lost"));
    }

    /// A long consistent run (NIS drawn from χ²₂, 20 sightings a frame) is not flagged,
    /// although its 10-frame windows exceed the uncorrected per-window 0.999 bound many
    /// times (the false flag the run-wide correction removes); a filter over-confident by
    /// 30 % from frame 3,000 on is flagged there.
    #[test]
    fn windowed_nis_holds_its_false_alarm_rate_over_a_long_run() {
        use rand::SeedableRng;
        use rand_distr::{ChiSquared, Distribution};
        let mp = MapParams::default();
        let hp = HealthParams::default();
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        let chi = ChiSquared::new(2.0).unwrap();
        let mut f = frames(7000, None);
        for g in &mut f {
            g.nis = (0..20).map(|_| (chi.sample(&mut rng), 2)).collect();
        }
        // Per-window 0.999 without the correction: exceeded somewhere (the old false flag).
        let plain = chi2_quantile(hp.nis_prob, 400.0);
        let exceed = (9..f.len())
            .filter(|&k| {
                f[k - 9..=k]
                    .iter()
                    .flat_map(|g| &g.nis)
                    .map(|n| n.0)
                    .sum::<f64>()
                    > plain
            })
            .count();
        assert!(
            exceed > 0,
            "no window over the plain bound: the test shows nothing"
        );
        let r = assess(&f, &mp, &hp);
        assert!(
            !r.events.iter().any(|e| e.reason.contains("NIS")),
            "{exceed} windows over the plain bound; {r:?}"
        );
        for g in &mut f[3000..] {
            for n in &mut g.nis {
                n.0 *= 1.3;
            }
        }
        let r = assess(&f, &mp, &hp);
        let e = r.events.iter().find(|e| e.reason.contains("NIS"));
        assert!(e.is_some_and(|e| (3000..3100).contains(&e.frame)), "{r:?}");
    }

    #[test]
    fn heading_not_known_to_10_degrees_and_a_blown_drift_budget_are_flagged() {
        let mp = MapParams::default();
        let hp = HealthParams::default();
        // heading 1σ 6.5° at frames 10..15, then back to small: degraded from frame 10
        let mut f = frames(30, None);
        for g in &mut f[10..15] {
            g.P_vv[(2, 2)] = 6.5f64.to_radians().powi(2);
        }
        let r = assess(&f, &mp, &hp);
        assert_eq!(r.state, HealthState::Degraded, "{r:?}");
        assert_eq!(r.frame, Some(10));
        assert!(r.reason.unwrap().contains("pose covariance"));
        // 5.5° stays ok
        let mut f = frames(30, None);
        for g in &mut f[10..15] {
            g.P_vv[(2, 2)] = 5.5f64.to_radians().powi(2);
        }
        assert_eq!(assess(&f, &mp, &hp).state, HealthState::Ok);
        // final position 1σ 0.2 m after 2.9 m travelled (6.9 % > 6.5 %): degraded at the
        // last frame; 0.17 m (5.9 %) is ok; 0.09 m after 0.9 m travelled (10 %) is below
        // the 0.1 m floor
        for (s, n, want) in [
            (0.2, 30, HealthState::Degraded),
            (0.17, 30, HealthState::Ok),
            (0.09, 10, HealthState::Ok),
        ] {
            let mut f = frames(n, None);
            f[n - 1].P_vv[(0, 0)] = 0.5 * s * s;
            f[n - 1].P_vv[(1, 1)] = 0.5 * s * s;
            let r = assess(&f, &mp, &hp);
            assert_eq!(r.state, want, "{r:?}");
            if want == HealthState::Degraded {
                assert_eq!(r.frame, Some(n - 1));
                assert!(r.reason.unwrap().contains("drift budget"));
            }
        }
    }

    #[test]
    fn params_are_validated_by_key() {
        let p = HealthParams {
            nis_prob: 1.5,
            ..HealthParams::default()
        };
        assert!(p.validate().unwrap_err().contains("nis_prob"));
        let p = HealthParams {
            max_sigma_xy: f64::NAN,
            ..HealthParams::default()
        };
        assert!(p.validate().unwrap_err().contains("max_sigma_xy"));
        let p = HealthParams {
            max_drift_fraction: -0.1,
            ..HealthParams::default()
        };
        assert!(p.validate().unwrap_err().contains("max_drift_fraction"));
    }
}
