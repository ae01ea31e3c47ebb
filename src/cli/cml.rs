//! `vigil cml run`: the CML pipeline on a sonar sequence folder, or on observation CSVs
//! from another front end. Parses flags, calls `vigil::pipeline::cml`, prints a summary.

use super::{open_exec, progress, Summary};
use std::path::{Path, PathBuf};
use vigil::app::cml_io::{
    load_sequence_config, read_observations_csv, read_odometry_csv, write_outputs,
};
use vigil::frontend::{overlap_enabled, FrontEnd, Level, Readback, SequenceFrontEnd};
use vigil::params::cml::{AssociatorKind, CmlConfig, CmlParams, ScoreRule};
use vigil::params::cml_result::CmlResult;
use vigil::pipeline::cml::{run_observations, run_sequence_with};
use vigil::slam::health::HealthState;
use vigil::slam::FieldOfView;
use vigil::sonar::sim::SequenceSettings;
use vigil::sonar::{SonarSequence, SonarTruth};

#[derive(clap::Subcommand, Debug)]
pub enum CmlCmd {
    /// Run CML: map JSON, trajectory CSV, plots (map, X/Y error, innovation, mosaic).
    Run(Box<CmlRunArgs>),
}

#[derive(clap::Args, Debug)]
pub struct CmlRunArgs {
    /// Sequence folder (frames + optional truth.json, sequence.toml). Omit with --observations.
    pub sequence: Option<PathBuf>,
    /// Output folder (created).
    #[arg(long)]
    pub out: PathBuf,
    /// Observation CSV (time,x,y[,size,phi1,r_xx,r_xy,r_yy,r_size,r_phi1,target]) instead of frames.
    #[arg(long)]
    pub observations: Option<PathBuf>,
    /// Odometry CSV (time,dx,dy,dpsi[,q_xx,q_yy,q_psi]) for --observations runs.
    #[arg(long)]
    pub odometry: Option<PathBuf>,
    /// Ground truth (truth.json) for --observations runs.
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// Field of view of --observations runs: maximum range (m) and sector span (degrees);
    /// default: the [sensor] table, else 10 m and 90°. It only decides which targets were
    /// expected to be detected (misses, deletion), not which ones a sighting may match.
    #[arg(long)]
    pub fov_range: Option<f64>,
    #[arg(long)]
    pub fov_span: Option<f64>,
    /// Minimum range (m) of the --observations field of view (default 0).
    #[arg(long)]
    pub fov_min_range: Option<f64>,
    /// CML configuration TOML with [tracker], [sensor] and [health] tables (README); applied
    /// after the sequence's sequence.toml, before the flags.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Track management (override the config): probability of detection, expected clutter
    /// and new-target returns per frame, gate probability, M-of-N confirmation ("2/3"),
    /// deletion after this many consecutive in-view misses (0 = never). `--confirm` also
    /// takes the score rule: `score` or `score:alpha=0.001,beta=0.1,max_age=10`.
    #[arg(long)]
    pub p_d: Option<f64>,
    #[arg(long)]
    pub clutter: Option<f64>,
    #[arg(long)]
    pub new_targets: Option<f64>,
    #[arg(long)]
    pub gate_probability: Option<f64>,
    #[arg(long)]
    pub confirm: Option<String>,
    #[arg(long)]
    pub delete_misses: Option<usize>,
    /// Loop closure by map matching, and re-localisation after an odometry outlier (MHT
    /// and GNN; for landmark logs with long drift). Same as `loop_closure = true` in
    /// `[tracker]`.
    #[arg(long)]
    pub loop_closure: bool,
    /// Exit non-zero unless the health monitor says ok.
    #[arg(long)]
    pub strict: bool,
    /// Associator: mht (Reid) or gnn (global nearest neighbour).
    #[arg(long, default_value = "mht", value_parser = AssociatorKind::parse)]
    pub associator: AssociatorKind,
    /// Front end: median window, levels (percentile like 97% or gray value), min blob area.
    /// Default: the sequence's sequence.toml, else 5 / 97% / 99% / 3.
    #[arg(long)]
    pub median: Option<u32>,
    #[arg(long, value_parser = Level::parse)]
    pub low: Option<Level>,
    #[arg(long, value_parser = Level::parse)]
    pub high: Option<Level>,
    /// Detection levels: `global` (histogram double threshold with --low/--high) or
    /// range-normalised `range[:bands=16,noise=50,low=2,high=3,floor=16]`. Default: the
    /// sequence's `detection` key, else global.
    #[arg(long, value_parser = vigil::frontend::Detection::parse)]
    pub detection: Option<vigil::frontend::Detection>,
    #[arg(long)]
    pub min_area: Option<u64>,
    /// Position-only observations (ignore blob size and φ1).
    #[arg(long)]
    pub no_features: bool,
    /// Do not compensate the sweep skew of mechanically scanned heads.
    #[arg(long)]
    pub no_skew: bool,
    /// Measurement noise: range σ (m), bearing σ (degrees).
    #[arg(long)]
    pub sigma_range: Option<f64>,
    #[arg(long)]
    pub sigma_bearing: Option<f64>,
    /// Acceleration noise σ of the constant-velocity model: "ax,ay,apsi".
    #[arg(long)]
    pub sigma_acc: Option<String>,
    /// MHT N-scan window and hypotheses per cluster.
    #[arg(long)]
    pub n_scan: Option<usize>,
    #[arg(long)]
    pub max_hypotheses: Option<usize>,
    /// Map target whose innovation is plotted (default: the most updated one).
    #[arg(long)]
    pub target: Option<u64>,
    /// Write the run summary as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Robot log input / Foxglove output (README: MCAP).
    #[command(flatten)]
    pub mcap_in: super::mcap::CmlMcapArgs,
}

pub fn run(cmd: CmlCmd) -> anyhow::Result<()> {
    match cmd {
        CmlCmd::Run(a) => cml_run(*a),
    }
}

/// Parameters from, in order: defaults, the sequence settings, the sequence's config
/// tables, `--config FILE`, the flags.
pub fn params_from(
    a: &CmlRunArgs,
    settings: Option<(&SequenceSettings, &Path)>,
    seq_config: Option<(&CmlConfig, &Path)>,
) -> anyhow::Result<CmlParams> {
    let mut p = if a.observations.is_some() {
        CmlParams::default()
    } else {
        CmlParams::for_images()
    };
    if let Some((s, path)) = settings {
        p.apply_settings(s)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    }
    if let Some((c, path)) = seq_config {
        p.apply_config(c)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    }
    if let Some(path) = &a.config {
        let c = CmlConfig::load(path)?;
        p.apply_config(&c)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    }
    if let Some(m) = a.median {
        p.frontend.median = m;
    }
    if let Some(l) = a.low {
        p.frontend.low = l;
    }
    if let Some(h) = a.high {
        p.frontend.high = h;
    }
    if let Some(d) = a.detection {
        p.frontend.detection = d;
    }
    if let Some(m) = a.min_area {
        p.blobs.min_area = m;
    }
    p.frontend
        .validate()
        .map_err(|e| anyhow::anyhow!("--median/--low/--high/--detection: {e}"))?;
    p.associator = a.associator;
    if a.no_features {
        p.use_features = false;
    }
    p.skew = !a.no_skew;
    if let Some(v) = a.sigma_range {
        anyhow::ensure!(v.is_finite() && v > 0.0, "--sigma-range {v}: must be > 0");
        p.map.noise.sigma_range = v;
    }
    if let Some(v) = a.sigma_bearing {
        anyhow::ensure!(v.is_finite() && v > 0.0, "--sigma-bearing {v}: must be > 0");
        p.map.noise.sigma_bearing = v.to_radians();
    }
    if let Some(s) = &a.sigma_acc {
        let v: Vec<f64> = s
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| {
                anyhow::anyhow!("--sigma-acc: '{s}' is not three numbers like 0.01,0.01,0.005")
            })?;
        anyhow::ensure!(
            v.len() == 3 && v.iter().all(|x| x.is_finite() && *x >= 0.0),
            "--sigma-acc: need three values ≥ 0"
        );
        p.map.sigma_acc = [v[0], v[1], v[2]];
    }
    if let Some(v) = a.p_d {
        anyhow::ensure!(v > 0.0 && v <= 1.0, "--p-d {v}: must be in (0, 1]");
        p.tracker.p_d = v;
    }
    if let Some(v) = a.clutter {
        anyhow::ensure!(v.is_finite() && v > 0.0, "--clutter {v}: must be > 0");
        p.clutter_per_frame = Some(v);
    }
    if let Some(v) = a.new_targets {
        anyhow::ensure!(v.is_finite() && v > 0.0, "--new-targets {v}: must be > 0");
        p.new_targets_per_frame = Some(v);
    }
    if let Some(v) = a.gate_probability {
        anyhow::ensure!(
            v > 0.0 && v < 1.0,
            "--gate-probability {v}: must be in (0, 1)"
        );
        p.tracker.gate_probability = v;
    }
    if let Some(c) = &a.confirm {
        confirm_flag(&mut p, c)?;
    }
    if let Some(n) = a.delete_misses {
        p.tracker.delete_misses = n;
    }
    if a.loop_closure {
        p.loop_closure = Some(vigil::track::loop_closure::LoopClosureParams::default());
    }
    if let Some(n) = a.n_scan {
        p.tracker.n_scan = n;
    }
    if let Some(n) = a.max_hypotheses {
        anyhow::ensure!(n >= 1, "--max-hypotheses 0: must be ≥ 1");
        p.tracker.max_hypotheses = n;
    }
    p.innovation_target = a.target;
    p.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(p)
}

/// `--confirm`: `M/N` (M-of-N; turns a configured score rule off) or
/// `score[:alpha=A,beta=B,max_age=N]`.
fn confirm_flag(p: &mut CmlParams, c: &str) -> anyhow::Result<()> {
    if c.trim().starts_with("score") {
        let r = ScoreRule::parse(c).map_err(|e| anyhow::anyhow!("--confirm {e}"))?;
        p.score_confirmation = Some(r);
        return Ok(());
    }
    let mn: Vec<usize> = c
        .split('/')
        .map(|x| x.trim().parse::<usize>())
        .collect::<Result<_, _>>()
        .map_err(|_| anyhow::anyhow!("--confirm '{c}': expected M/N like 2/3"))?;
    anyhow::ensure!(
        mn.len() == 2 && mn[0] >= 1 && mn[0] <= mn[1],
        "--confirm '{c}': expected M/N with 1 ≤ M ≤ N"
    );
    p.tracker.confirm_m = mn[0];
    p.tracker.confirm_n = mn[1];
    p.score_confirmation = None;
    Ok(())
}

/// Checks every output path against the inputs and each other before any work, and
/// creates the output folder: `--out` equal to or inside the sequence folder, or `--json`
/// naming `map.json` (any of [`vigil::app::cml_io::OUTPUT_FILES`]) or an input, is refused.
fn plan_outputs(a: &CmlRunArgs) -> anyhow::Result<()> {
    let mut plan = vigil::output::OutputPlan::new();
    if let Some(d) = &a.sequence {
        plan.input_dir(d, "the sequence folder");
    }
    let m = &a.mcap_in;
    for (p, what) in [
        (&m.mcap, "--mcap"),
        (&m.sonar_sidecar, "--sonar-sidecar"),
        (&m.settings, "--settings"),
    ] {
        if let Some(p) = p {
            plan.input_file(p, what);
        }
    }
    if let Some(p) = &m.mcap_out {
        plan.file(p, "--mcap-out")?;
    }
    for (p, what) in [
        (&a.observations, "--observations"),
        (&a.odometry, "--odometry"),
        (&a.truth, "--truth"),
        (&a.config, "--config"),
    ] {
        if let Some(p) = p {
            plan.input_file(p, what);
        }
    }
    if let Some(obs) = &a.observations {
        let dir = obs
            .parent()
            .filter(|d| !d.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        plan.input_file(
            &dir.join(vigil::sonar::sim::SEQUENCE_SETTINGS),
            "sequence settings",
        );
    }
    plan.dir(&a.out, "--out")?;
    for name in vigil::app::cml_io::OUTPUT_FILES {
        plan.file_in(&a.out, name, name)?;
    }
    if let Some(j) = &a.json {
        plan.file(j, "--json")?;
    }
    plan.create_dirs()?;
    Ok(())
}

fn cml_run(a: CmlRunArgs) -> anyhow::Result<()> {
    match (&a.sequence, &a.observations) {
        (Some(_), Some(_)) => {
            anyhow::bail!("give either a sequence folder or --observations, not both")
        }
        (None, None) if a.mcap_in.mcap.is_some() => {}
        (None, None) => {
            anyhow::bail!("give a sequence folder, --observations FILE or --mcap FILE")
        }
        _ => {}
    }
    let log = match a.mcap_in.source(a.truth.clone()) {
        Some(src) => Some(vigil::mcap::sonar::open(&src)?),
        None => None,
    };
    plan_outputs(&a)?;
    let (r, p, backend) = match &a.observations {
        None => run_frames(&a, log.as_ref())?,
        Some(obs) => run_observation_file(&a, obs)?,
    };
    let files = write_outputs(&r, &a.out, &p)?;
    let mut summary = summary(&r, backend, &a.out, files.len());
    if let Some(l) = &log {
        summary.push("mcap", l.sequence.dir.display().to_string());
        summary.push("sidecar", l.sidecar_from.display().to_string());
        summary.push("undecodable_images", l.undecodable_images);
        if let Some(path) = &a.mcap_in.mcap_out {
            let c = super::mcap::write_cml(path, l, &r)?;
            summary.push("mcap_out", path.display().to_string());
            summary.push("mcap_out_messages", c);
        }
    }
    warn(&r);
    summary.emit(a.json.as_deref())?;
    fail_on(&a, &r)
}

/// A run over a sequence folder or a robot log's sonar frames: the front end on the GPU
/// (or the CPU twin), then the back end. Returns the run, its parameters and the backend.
fn run_frames(
    a: &CmlRunArgs,
    log: Option<&vigil::mcap::sonar::SonarLog>,
) -> anyhow::Result<(CmlResult, CmlParams, &'static str)> {
    anyhow::ensure!(a.odometry.is_none(), "--odometry needs --observations");
    let (seq, settings, cfg, sp) = match (log, &a.sequence) {
        (Some(l), _) => (
            l.sequence.clone(),
            l.settings.clone(),
            l.config.clone(),
            l.settings_path.clone().unwrap_or_default(),
        ),
        (None, Some(dir)) => {
            let (settings, cfg) = load_sequence_config(dir)?;
            let sp = dir.join(vigil::sonar::sim::SEQUENCE_SETTINGS);
            (SonarSequence::open(dir)?, settings, cfg, sp)
        }
        (None, None) => unreachable!("checked above"),
    };
    let p = params_from(
        a,
        settings.as_ref().map(|s| (s, sp.as_path())),
        Some((&cfg, sp.as_path())),
    )?;
    let exec = open_exec()?;
    let mut fe = FrontEnd::new(&exec);
    let backend = if fe.on_gpu() { "gpu" } else { "cpu" };
    let pb = progress(seq.len() as u64, "frames");
    // frame n + 1's front end runs on the GPU during frame n's CPU stages (VIGIL_OVERLAP=0:
    // one after the other; identical results)
    let mut src = SequenceFrontEnd {
        fe: &mut fe,
        params: p.frontend,
        rb: Readback::default(),
        per_geometry: false,
    };
    let r = run_sequence_with(&seq, &p, &mut src, overlap_enabled(), |_| pb.inc(1))?;
    pb.finish_and_clear();
    Ok((r, p, backend))
}

/// A run over an observation CSV (no images): the back end alone.
fn run_observation_file(
    a: &CmlRunArgs,
    obs: &Path,
) -> anyhow::Result<(CmlResult, CmlParams, &'static str)> {
    // sequence.toml beside the observation CSV, when there is one
    let dir = obs
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let (settings, cfg) = load_sequence_config(dir)?;
    let sp = dir.join(vigil::sonar::sim::SEQUENCE_SETTINGS);
    let mut p = params_from(
        a,
        settings.as_ref().map(|s| (s, sp.as_path())),
        Some((&cfg, sp.as_path())),
    )?;
    let mut fov = p
        .fov
        .unwrap_or(FieldOfView::sector(0.0, 10.0, 90f64.to_radians()));
    if let Some(v) = a.fov_range {
        fov.range_max = v;
    }
    if let Some(v) = a.fov_span {
        anyhow::ensure!(
            v > 0.0 && v <= 360.0,
            "--fov-span {v}: must be in (0, 360] degrees"
        );
        fov.half_span = 0.5 * v.to_radians();
    }
    if let Some(v) = a.fov_min_range {
        fov.range_min = v;
    }
    anyhow::ensure!(
        fov.range_min.is_finite()
            && fov.range_min >= 0.0
            && fov.range_max.is_finite()
            && fov.range_max > fov.range_min,
        "--fov-range/--fov-min-range: need 0 ≤ min < max (got {} .. {})",
        fov.range_min,
        fov.range_max
    );
    p.fov = Some(fov);
    let (mut frames, labels) = read_observations_csv(obs, p.use_features)?;
    if let Some(o) = &a.odometry {
        read_odometry_csv(o, &mut frames)?;
    }
    let truth = a.truth.as_deref().map(SonarTruth::load).transpose()?;
    let pb = progress(frames.len() as u64, "frames");
    let r = run_observations(&frames, &labels, truth, &p, |_| pb.inc(1))?;
    pb.finish_and_clear();
    Ok((r, p, "none"))
}

/// Prints the run's warnings on stderr: skipped frames, gate refusals, map health.
fn warn(r: &CmlResult) {
    for s in &r.skipped {
        eprintln!(
            "vigil: skipped frame {} ({}): {}",
            s.index,
            s.path.display(),
            s.reason
        );
    }
    for (f, j, id, nis) in r.rejected.iter().take(20) {
        eprintln!(
            "vigil: frame {f}: return {j} → target {id} refused by the gate on replay (NIS {nis:.1})"
        );
    }
    if !r.rejected.is_empty() {
        eprintln!(
            "vigil: {} labelled map update(s) refused by the gate (associations.csv: rejected)",
            r.rejected.len()
        );
    }
    let held = r.held_revisits();
    if held > 0 {
        eprintln!(
            "vigil: {held} return(s) of long-unseen targets held back without a second consistent return ([tracker] revisit_frames; labelled clutter)"
        );
    }
    let frames = |v: &[usize]| {
        let shown: Vec<String> = v.iter().take(10).map(|f| f.to_string()).collect();
        let more = if v.len() > 10 { ", …" } else { "" };
        format!("{}{more}", shown.join(", "))
    };
    if !r.odometry_outliers.is_empty() {
        eprintln!(
            "vigil: odometry turn replaced on {} frame(s) (an implausible yaw acceleration): frames {}",
            r.odometry_outliers.len(),
            frames(&r.odometry_outliers)
        );
    }
    if !r.relocalised.is_empty() {
        eprintln!(
            "vigil: vehicle pose re-localised on {} frame(s) (a jump the odometry did not make): frames {}",
            r.relocalised.len(),
            frames(&r.relocalised)
        );
    }
    if r.loop_closure_merges > 0 {
        eprintln!(
            "vigil: loop closure fused {} duplicate map target(s) into older ones",
            r.loop_closure_merges
        );
    }
    if r.health.map_corrections > 0 {
        eprintln!(
            "vigil: health: {} frame(s) whose pose a loop closure or re-localisation corrected were not judged by the pose-step check (largest step d² {:.1})",
            r.health.map_corrections, r.health.max_corrected_step_d2
        );
    }
    if let Some(b) = odometry_bias_estimate(r) {
        eprintln!(
            "vigil: odometry bias estimated: wheel scale error {:+.2} % ± {:.2} %, gyro bias {:+.3} ± {:.3} °/s",
            100.0 * b[0],
            100.0 * b[1],
            b[2].to_degrees(),
            b[3].to_degrees()
        );
    }
    if r.sighting_noise_scale != 1.0 {
        eprintln!(
            "vigil: sightings' 1σ scaled by {} ([sensor] sighting_noise_scale): NIS and health \
             are judged on the scaled noise",
            r.sighting_noise_scale
        );
    }
    eprintln!("vigil: {}", r.health.line());
}

/// The outcomes that fail the command: skipped frames, and `--strict` with a map that is
/// not healthy.
fn fail_on(a: &CmlRunArgs, r: &CmlResult) -> anyhow::Result<()> {
    if !r.skipped.is_empty() {
        anyhow::bail!(
            "{} frame(s) skipped (first: {}); everything else was written to {}",
            r.skipped.len(),
            r.skipped[0].path.display(),
            a.out.display()
        );
    }
    if a.strict && r.health.state != HealthState::Ok {
        anyhow::bail!("--strict: {}", r.health.line());
    }
    Ok(())
}

/// The final estimates of a run with `[tracker] odometry_bias = true`: wheel-scale error,
/// its 1σ, gyro bias (rad/s), its 1σ.
fn odometry_bias_estimate(r: &CmlResult) -> Option<[f64; 4]> {
    use vigil::slam::ekf::{GYRO_STATE, SCALE_STATE};
    r.map.params().odometry_bias?;
    let (x, p) = (r.map.vehicle(), r.map.P_vv());
    Some([
        x[SCALE_STATE],
        p[(SCALE_STATE, SCALE_STATE)].max(0.0).sqrt(),
        x[GYRO_STATE],
        p[(GYRO_STATE, GYRO_STATE)].max(0.0).sqrt(),
    ])
}

/// The summary line / JSON of a run (keys documented in the README).
pub fn summary(r: &CmlResult, backend: &str, out: &Path, files: usize) -> Summary {
    let n = r.frames.len().max(1) as f64;
    let mut s = Summary::new("cml run")
        .field("frames", r.frames.len())
        .field("associator", r.associator)
        .field("backend", backend)
        .field("targets", r.map.n_targets())
        .field("gaps", r.gaps.len())
        .field("empty_frames", r.empty_frames);
    if let Some((e, sig)) = r.final_position_error() {
        s.push("final_err_x", e[0]);
        s.push("final_err_y", e[1]);
        s.push("sigma_x", sig[0]);
        s.push("sigma_y", sig[1]);
    }
    s.push("health", r.health.state.name());
    if let Some(f) = r.health.frame {
        s.push("health_frame", f);
    }
    if let Some(why) = &r.health.reason {
        s.push("health_reason", why.clone());
    }
    if r.sighting_noise_scale != 1.0 {
        s.push("sighting_noise_scale", r.sighting_noise_scale);
    }
    if r.odometry_noise != [0.0, 0.0] {
        s.push("odometry_distance_noise", r.odometry_noise[0]);
        s.push("odometry_yaw_rate_noise", r.odometry_noise[1]);
    }
    if let Some(b) = odometry_bias_estimate(r) {
        s.push("odometry_scale_error", b[0]);
        s.push("odometry_scale_error_sigma", b[1]);
        s.push("gyro_bias", b[2]);
        s.push("gyro_bias_sigma", b[3]);
    }
    s.push("health_map_corrections", r.health.map_corrections);
    s.push(
        "health_max_corrected_step_d2",
        r.health.max_corrected_step_d2,
    );
    s.push("skipped_frames", r.skipped.len());
    if !r.skipped.is_empty() {
        s.push(
            "skipped",
            r.skipped
                .iter()
                .map(|k| format!("{}:{}", k.index, k.path.display()))
                .collect::<Vec<_>>(),
        );
    }
    s.push("rejected_updates", r.rejected.len());
    s.push("held_revisits", r.held_revisits());
    s.push("retrodicted_returns", r.retrodicted);
    s.push("truncated_detections", r.truncated);
    s.push("odometry_outliers", r.odometry_outliers.len());
    s.push("loop_closure_merges", r.loop_closure_merges);
    s.push("relocalisations", r.relocalised.len());
    if let Some(sc) = &r.score {
        s.push("assoc_accuracy", sc.accuracy);
        s.push("assoc_correct", sc.correct);
        s.push("true_returns", sc.true_returns);
        s.push("to_wrong_target", sc.to_wrong_target);
        s.push("clutter_rejected", sc.clutter_rejected);
        s.push("clutter_returns", sc.clutter_returns);
    }
    if let Some(ms) = &r.map_score {
        s.push("targets_seen5", ms.targets_seen5);
        s.push("mapped_within_0_5m", ms.mapped_within_0_5m);
        s.push("spurious_targets", ms.spurious);
        s.push("gospa", ms.gospa);
    }
    if let Some((nis, k)) = r.mean_nis() {
        s.push("mean_nis", nis);
        s.push("innovations", k);
    }
    if let Some((nees, dof)) = r.map_nees {
        s.push("map_nees", nees);
        s.push("map_nees_dof", dof);
    }
    if let Some(o) = r.ospa {
        s.push("ospa", o);
    }
    let t = &r.timing;
    s.push("ms_load", 1e3 * t.load);
    s.push("ms_frontend", 1e3 * t.frontend);
    s.push("ms_features", 1e3 * t.features);
    s.push("ms_track", 1e3 * t.track);
    s.push("ms_total", 1e3 * t.total);
    s.push("ms_per_frame", 1e3 * t.total / n);
    s.push("files", files);
    s.push("out", out.display().to_string());
    s
}

/// Demo step: CML on the bundled simulated tank sequence (assets/sonar/sim_tank), with the
/// image-run defaults `vigil cml run DIR` uses.
pub fn demo(assets: &Path, out: &Path) -> anyhow::Result<String> {
    let dir = assets.join("sonar/sim_tank");
    let seq = SonarSequence::open(&dir)?;
    let (settings, cfg) = load_sequence_config(&dir)?;
    let mut p = CmlParams::for_images();
    if let Some(s) = &settings {
        p.apply_settings(s)
            .map_err(|e| anyhow::anyhow!("sequence.toml: {e}"))?;
    }
    p.apply_config(&cfg)
        .map_err(|e| anyhow::anyhow!("sequence.toml: {e}"))?;
    let exec = open_exec()?;
    let mut fe = FrontEnd::new(&exec);
    let mut src = SequenceFrontEnd {
        fe: &mut fe,
        params: p.frontend,
        rb: Readback::default(),
        per_geometry: false,
    };
    let r = run_sequence_with(&seq, &p, &mut src, overlap_enabled(), |_| {})?;
    write_outputs(&r, out, &p)?;
    let (e, sig) = r
        .final_position_error()
        .unwrap_or(([f64::NAN; 2], [f64::NAN; 2]));
    Ok(format!(
        "{} frames, {} targets, final error ({:.3}, {:.3}) m vs 1σ ({:.3}, {:.3}), association {:.1} %, {}; map.png, mosaic.png in {}",
        r.frames.len(),
        r.map.n_targets(),
        e[0],
        e[1],
        sig[0],
        sig[1],
        100.0 * r.score.as_ref().map(|s| s.accuracy).unwrap_or(f64::NAN),
        r.health.line(),
        out.display()
    ))
}
