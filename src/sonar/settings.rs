//! The optional per-sequence settings file of a sonar sequence folder (`sequence.toml`, see
//! [`crate::sonar::frame`]): recommended front-end levels and noise model, which
//! `vigil cml run` and [`crate::pipeline::cml::CmlParams::apply_settings`] use unless flags
//! override. The simulator writes it ([`crate::sonar::sim`]'s `SequenceSettings::for_sim`).

use crate::sonar::frame::SonarError;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// File name of the optional per-sequence settings (not a frame sidecar).
pub const SEQUENCE_SETTINGS: &str = "sequence.toml";

/// Recommended pipeline settings stored with a sequence (`sequence.toml`): front-end levels
/// and the noise model; `vigil cml run` uses them unless flags override.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SequenceSettings {
    /// Scenario name.
    #[serde(default)]
    pub name: String,
    /// Median window side (px; odd).
    pub median: Option<u32>,
    /// Gray value or percentile ("97%").
    pub low: Option<String>,
    /// High hysteresis level: gray value or percentile ("99%").
    pub high: Option<String>,
    /// Detection levels: "global" or "range[:bands=…,noise=…,low=…,high=…,floor=…]"
    /// (see [`crate::frontend::Detection::parse`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detection: Option<String>,
    /// Smallest component kept (px).
    pub min_area: Option<u64>,
    /// Range σ (m) of the map's measurement noise.
    pub sigma_range: Option<f64>,
    /// Bearing σ (rad) of the map's measurement noise.
    pub sigma_bearing: Option<f64>,
    /// Isotropic floor σ (m) of the map's measurement noise.
    pub sigma_floor: Option<f64>,
    /// Blob size σ (m²) and φ1 σ of the map's measurement noise.
    pub sigma_size: Option<f64>,
    /// φ1 σ of the map's measurement noise.
    pub sigma_phi1: Option<f64>,
    /// White acceleration σ (m/s², m/s², rad/s²) of the motion model.
    pub sigma_acc: Option<[f64; 3]>,
    /// Probability of detection, (0, 1].
    pub p_d: Option<f64>,
    /// Expected clutter returns per frame.
    pub clutter_per_frame: Option<f64>,
    /// Initial vehicle state [x, y, ψ, ẋ, ẏ, ψ̇] (the pipeline takes the pose; velocities
    /// start at 0) and the 1σ of its prior.
    pub v0: Option<[f64; 6]>,
    /// 1σ of the initial state's prior.
    pub v0_sigma: Option<[f64; 6]>,
    /// 1σ (m/s) of the vehicle's sideways velocity, for a vehicle that moves along its
    /// heading (no sideslip). When set, every frame carries the pseudo-measurement "lateral
    /// velocity 0 ± σ", which ties the heading to the direction of motion (heading
    /// information while only one target is in view).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lateral_velocity_sigma: Option<f64>,
}

impl SequenceSettings {
    /// The `sequence.toml` text, with a header comment.
    pub fn to_toml(&self) -> String {
        format!(
            "# vigil sequence settings (written by vigil sim sonar): defaults for vigil cml run\n{}",
            toml::to_string(self).unwrap_or_default()
        )
    }

    /// Reads `dir/sequence.toml` when present.
    pub fn load(dir: &Path) -> Result<Option<Self>, SonarError> {
        let p = dir.join(SEQUENCE_SETTINGS);
        if !p.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&p).map_err(|source| SonarError::Io {
            path: p.clone(),
            source,
        })?;
        let s: Self = toml::from_str(&text).map_err(|e| SonarError::Parse {
            path: p.clone(),
            reason: crate::error::toml_error(&text, &e),
        })?;
        if let Some(d) = &s.detection {
            crate::params::frontend::Detection::parse(d).map_err(|reason| SonarError::Field {
                path: p.clone(),
                field: "detection",
                reason,
            })?;
        }
        Ok(Some(s))
    }
}
