//! Global nearest neighbour: the paper's planned comparison, behind the same
//! [`Associator`] interface as [`Mht`](super::Mht).
//!
//! Each frame, one assignment of all observations is chosen — the minimum of the same
//! cost matrix the MHT uses (`−ln P_D − ln N(ν; 0, S) + ln(1 − P_D)` inside the gates,
//! `−ln β_NT` / `−ln β_FT` for new targets / clutter), solved by the Hungarian algorithm —
//! except that a return assigned to no target always starts a tentative track (the usual
//! GNN track initiation; clutter tracks die in M-of-N confirmation) — and it is final at once: one hypothesis, no N-scan window, so the current and the
//! committed map are the same. M-of-N confirmation / deletion are the same as the MHT's.
//!
//! Tentative tracks differ from the MHT's in two ways, both because a GNN return that no
//! target explains has no clutter alternative (it feeds or starts a track):
//! * a track's covariance is the return's noise only (the MHT's also holds the vehicle's
//!   pose covariance at birth, which every prediction adds again): counted twice, the
//!   drift widened the track gates and the GNN confirmed clutter in proportion;
//! * with new-track exclusion, a return inside a confirmed target's exclusion region does
//!   not feed a tentative track either (it is that target's or clutter): otherwise a track
//!   born just outside the region took the landmark's next returns and was confirmed as
//!   its duplicate.
//!
//! On the landmark worlds' tuning seeds 1–20 (7,000 steps) the two took the GNN's strict
//! association from median 0.9728 to 0.9881 and its duplicate targets from 23–77 to 4–6
//! per seed (seeds 1, 3, 8, 16).

use super::mht::{Engine, Mode};
use super::{Associator, FrameOutcome, TrackError, TrackerParams};
use crate::slam::{ObservationFrame, StochasticMap};

/// Global-nearest-neighbour associator (`max_hypotheses = 1`, `n_scan = 0` forced).
#[derive(Debug, Clone)]
pub struct Gnn {
    engine: Engine,
}

impl Gnn {
    /// A GNN associator on `map`; `params.max_hypotheses` and `params.n_scan` are
    /// overridden (1 and 0). Errors on an out-of-range parameter.
    pub fn new(map: StochasticMap, params: TrackerParams) -> Result<Self, TrackError> {
        Ok(Gnn {
            engine: Engine::new(map, params, Mode::Gnn)?,
        })
    }

    /// Joint-compatibility check of each frame's landmark pairs (see
    /// [`Mht::with_jcbb`](super::Mht::with_jcbb)).
    pub fn with_jcbb(mut self, max_nodes: usize) -> Self {
        self.engine.set_jcbb(Some(max_nodes));
        self
    }

    /// No new tracks from returns near a confirmed target (see
    /// [`Mht::with_new_track_exclusion`](super::Mht::with_new_track_exclusion)).
    pub fn with_new_track_exclusion(mut self, probability: f64) -> Self {
        self.engine.set_new_track_exclusion(Some(probability));
        self
    }

    /// A tentative track confirmed on a confirmed target becomes that target (see
    /// [`Mht::with_duplicate_merge`](super::Mht::with_duplicate_merge)).
    pub fn with_duplicate_merge(mut self, probability: f64) -> Self {
        self.engine.set_duplicate_merge(Some(probability));
        self
    }

    /// Score-based confirmation (see
    /// [`Mht::with_score_confirmation`](super::Mht::with_score_confirmation)).
    pub fn with_score_confirmation(mut self, s: super::mht::ScoreConfirmation) -> Self {
        self.engine.set_score_confirmation(Some(s));
        self
    }

    /// Loop closure by map matching (see
    /// [`Mht::with_loop_closure`](super::Mht::with_loop_closure)).
    pub fn with_loop_closure(mut self, p: super::loop_closure::LoopClosureParams) -> Self {
        self.engine.set_loop_closure(Some(p));
        self
    }
}

impl Associator for Gnn {
    fn name(&self) -> &'static str {
        "gnn"
    }
    fn step(&mut self, frame: &ObservationFrame) -> Result<FrameOutcome, TrackError> {
        self.engine.step(frame)
    }
    fn flush(&mut self) -> Result<FrameOutcome, TrackError> {
        self.engine.flush()
    }
    fn map(&self) -> &StochasticMap {
        self.engine.map()
    }
    fn committed_map(&self) -> &StochasticMap {
        self.engine.committed_map()
    }
    fn params(&self) -> &TrackerParams {
        self.engine.params()
    }
}
