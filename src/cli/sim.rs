//! `vigil sim …`: simulators that write sequences with ground truth. `sonar` renders a
//! seeded sonar sequence (tank or field scenario) in vigil's sonar frame format.

use super::Summary;
use std::path::PathBuf;
use vigil::sonar::sim::{write_sequence, SonarSimConfig};

#[derive(clap::Subcommand, Debug)]
pub enum SimCmd {
    /// Sonar sequence: frames (PNG + TOML sidecar), truth.json, sequence.toml.
    Sonar(SimSonarArgs),
    /// Stereo flight (VISTA): left/ right/ PNG pairs, calib.toml, poses.csv, truth.json.
    Stereo(super::vista::SimStereoArgs),
    /// Landmark log: a vehicle driving loops through a park of point landmarks;
    /// observations.csv (range–bearing), odometry.csv, truth.json, landmark_sim.json.
    Landmarks(SimLandmarksArgs),
}

#[derive(clap::Args, Debug)]
pub struct SimLandmarksArgs {
    /// Output folder (created).
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Odometry steps (0.1 s each).
    #[arg(long, default_value_t = 7000)]
    pub steps: usize,
    /// Number of landmarks (default: 150–200 drawn from the seed).
    #[arg(long)]
    pub landmarks: Option<usize>,
    /// Mean clutter sightings per scan (default: 0.3–2 drawn from the seed).
    #[arg(long)]
    pub clutter: Option<f64>,
    /// Sensor range (m) and span (degrees).
    #[arg(long, default_value_t = 30.0)]
    pub range: f64,
    #[arg(long, default_value_t = 180.0)]
    pub span: f64,
    /// A scan every this many odometry steps.
    #[arg(long, default_value_t = 1)]
    pub scan_every: usize,
    /// Write the run summary as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(clap::Args, Debug)]
pub struct SimSonarArgs {
    /// Scenario: `tank` (two cylinders, mechanical head, 5 m, a frame per 2 s) or `field`
    /// (pier legs, multibeam 60 beams / 90°, 10 m, 5 frames/s).
    #[arg(long, default_value = "tank")]
    pub scenario: String,
    /// Output folder (created).
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Number of frames (default: the scenario's, 48 tank / 150 field).
    #[arg(long)]
    pub frames: Option<usize>,
    /// Probability of detection per target and frame.
    #[arg(long)]
    pub p_d: Option<f64>,
    /// Mean clutter returns per frame.
    #[arg(long)]
    pub clutter: Option<f64>,
    /// Disable speckle.
    #[arg(long)]
    pub no_speckle: bool,
    /// Write the run summary as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

pub fn run(cmd: SimCmd) -> anyhow::Result<()> {
    match cmd {
        SimCmd::Sonar(a) => sonar(a),
        SimCmd::Stereo(a) => {
            // Checked here so a zero size is not reported as the baseline it scales.
            vigil::image::check_size("sim stereo --width/--height", a.width, a.height)?;
            super::vista::sim_stereo(a)
        }
        SimCmd::Landmarks(a) => landmarks(a),
    }
}

fn landmarks(a: SimLandmarksArgs) -> anyhow::Result<()> {
    use vigil::track::landmark_sim::{LandmarkSimConfig, LandmarkWorld};
    anyhow::ensure!(
        a.span.is_finite() && a.span > 0.0 && a.span <= 360.0,
        "--span: {} degrees (expected 0 < span ≤ 360)",
        a.span
    );
    let cfg = LandmarkSimConfig {
        seed: a.seed,
        steps: a.steps,
        landmarks: a.landmarks,
        clutter: a.clutter,
        range_max: a.range,
        span: a.span.to_radians(),
        scan_every: a.scan_every,
        ..LandmarkSimConfig::default()
    };
    cfg.validate()
        .map_err(|e| anyhow::anyhow!("sim landmarks: {e}"))?;
    let t = std::time::Instant::now();
    let w = LandmarkWorld::generate(&cfg).map_err(|e| anyhow::anyhow!("sim landmarks: {e}"))?;
    w.write(&a.out).map_err(|e| anyhow::anyhow!("{e}"))?;
    let s = w.summary();
    Summary::new("sim landmarks")
        .field("seed", cfg.seed)
        .field("steps", s.steps)
        .field("frames", s.frames)
        .field("landmarks", s.landmarks)
        .field("landmarks_seen", s.landmarks_seen)
        .field("sightings", s.sightings)
        .field("clutter_sightings", s.clutter_sightings)
        .field("distance_m", s.distance_m)
        .field(
            "dead_reckoning_final_error_m",
            s.dead_reckoning_final_error_m,
        )
        .field("dead_reckoning_max_error_m", s.dead_reckoning_max_error_m)
        .field("v0", format!("{:?}", &w.v0()[..3]))
        .field("seconds", t.elapsed().as_secs_f64())
        .field("out", a.out.display().to_string())
        .emit(a.json.as_deref())
}

/// The scenario named on the command line.
pub fn scenario(name: &str, seed: u64) -> anyhow::Result<SonarSimConfig> {
    match name {
        "tank" => Ok(SonarSimConfig::tank(seed)),
        "field" => Ok(SonarSimConfig::field(seed)),
        other => anyhow::bail!("--scenario: unknown scenario '{other}' (expected tank or field)"),
    }
}

fn sonar(a: SimSonarArgs) -> anyhow::Result<()> {
    let mut cfg = scenario(&a.scenario, a.seed)?;
    if let Some(n) = a.frames {
        cfg.frames = n;
    }
    if let Some(p) = a.p_d {
        cfg.p_d = p;
    }
    if let Some(c) = a.clutter {
        cfg.clutter_per_frame = c;
    }
    cfg.speckle = !a.no_speckle;
    cfg.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
    check_sim_bounds(&cfg)?;
    let mut plan = vigil::output::OutputPlan::new();
    plan.dir(&a.out, "--out")?;
    plan.file_in(&a.out, "truth.json", "truth.json")?;
    plan.file_in(&a.out, "sequence.toml", "sequence.toml")?;
    if let Some(j) = &a.json {
        plan.file(j, "--json")?;
    }
    let t = std::time::Instant::now();
    let seq = write_sequence(&cfg, &a.out)?;
    let clutter: usize = seq.frames.iter().map(|f| f.2.clutter.len()).sum();
    let returns: usize = seq.frames.iter().map(|f| f.2.detected.len()).sum();
    Summary::new("sim sonar")
        .field("scenario", cfg.name.as_str())
        .field("seed", cfg.seed)
        .field("frames", cfg.frames)
        .field("targets", cfg.targets.len())
        .field("target_echoes", returns)
        .field("clutter_echoes", clutter)
        .field("seconds", t.elapsed().as_secs_f64())
        .field("out", a.out.display().to_string())
        .emit(a.json.as_deref())
}

/// Most clutter returns per frame `sim sonar` renders (each is a blob in every frame).
pub const MAX_CLUTTER_PER_FRAME: f64 = 10_000.0;
/// Most frames of one simulated sequence.
pub const MAX_SIM_FRAMES: usize = 100_000;
/// Most memory the simulated frames may take (they are held until written).
pub const MAX_SIM_BYTES: u64 = 4 << 30;

/// Rejects runs that cannot finish (an allocation abort, hours of rendering) before they
/// start, with the estimate that was too large.
fn check_sim_bounds(cfg: &SonarSimConfig) -> anyhow::Result<()> {
    if cfg.clutter_per_frame > MAX_CLUTTER_PER_FRAME {
        anyhow::bail!(
            "--clutter {}: at most {MAX_CLUTTER_PER_FRAME} clutter returns per frame",
            cfg.clutter_per_frame
        );
    }
    if cfg.frames > MAX_SIM_FRAMES {
        anyhow::bail!(
            "--frames {}: at most {MAX_SIM_FRAMES} frames per sequence (split longer runs)",
            cfg.frames
        );
    }
    let px = cfg.polar.beams as u64 * cfg.polar.range_bins as u64;
    let bytes = px.saturating_mul(cfg.frames as u64);
    if bytes > MAX_SIM_BYTES {
        anyhow::bail!(
            "--frames {}: the sequence would hold {:.1} GiB of {}x{} frames in memory (limit {} GiB)",
            cfg.frames,
            bytes as f64 / (1u64 << 30) as f64,
            cfg.polar.beams,
            cfg.polar.range_bins,
            MAX_SIM_BYTES >> 30
        );
    }
    Ok(())
}
