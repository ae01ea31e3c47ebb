//! `vigil vista run` (the VISTA pipeline over a stereo sequence) and `vigil sim stereo`
//! (the stereo flight simulator). Parsing and printing only; the work is in
//! `vigil::pipeline::vista`, `vigil::app::vista_io` and `vigil::vista::sim`.

use super::Summary;
use std::path::{Path, PathBuf};
use vigil::app::vista_io::{
    run_opened, run_opened_with as run_with, run_sequence, RunOptions, RunResult,
};
use vigil::pipeline::vista::{disparities_for, VistaParams, DEFAULT_MIN_RANGE};
use vigil::vista::sim::sequence::{write_flight, OpenOptions, Sequence};
use vigil::vista::sim::{Flight, FlightParams, ObstacleKind};

#[derive(clap::Subcommand, Debug)]
pub enum VistaCmd {
    /// Run the VISTA pipeline over a stereo sequence folder (as `vigil sim stereo` writes).
    Run(Box<VistaRunArgs>),
}

#[derive(clap::Args, Debug)]
pub struct VistaRunArgs {
    /// Sequence folder: calib.toml, left/, right/, poses.csv [, truth.json]. Omit with --mcap.
    #[arg(required_unless_present = "mcap")]
    pub sequence: Option<PathBuf>,
    /// Output folder (created).
    #[arg(long)]
    pub out: PathBuf,
    /// Regions per frame (k of the k-partition).
    #[arg(long)]
    pub k: Option<usize>,
    /// Disparities searched; default max(32, ⌈b·f / r_min⌉ + 4) from the calibration
    /// (r_min: --min-range).
    #[arg(long)]
    pub disparities: Option<u32>,
    /// Calibration file (stereo TOML or OpenCV YAML); default SEQUENCE/calib.toml.
    #[arg(long)]
    pub calib: Option<PathBuf>,
    /// Generic ground-truth file to score against (README: VISTA inputs); default
    /// SEQUENCE/truth_obstacles.csv, else the simulator's SEQUENCE/truth.json.
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// Collision volume: how far ahead (m).
    #[arg(long)]
    pub collision_range: Option<f64>,
    /// Nearest range the matcher must still measure, r_min (m, default 8): the default
    /// disparities are max(32, ⌈b·f / r_min⌉ + 4).
    #[arg(long)]
    pub min_range: Option<f64>,
    /// Collision volume: lateral half-width (m).
    #[arg(long)]
    pub collision_half_width: Option<f64>,
    /// Collision volume: vertical half-height around the flight altitude (m).
    #[arg(long)]
    pub collision_half_height: Option<f64>,
    /// Tracking volume: how far ahead (m).
    #[arg(long)]
    pub tracking_range: Option<f64>,
    /// Where the fovea looks: `recentre` (the velocity point, re-centred on a collision
    /// track off it; the default), `extra` (the velocity point, plus an extra fovea at
    /// that track), `velocity` (the velocity point only) or `centre` (the image centre).
    #[arg(long, value_enum, default_value_t = FocusMode::Recentre)]
    pub focus: FocusMode,
    /// Write a figure-7 panel every N frames (0 = none).
    #[arg(long, default_value_t = 1)]
    pub panel_every: usize,
    /// Process at most this many frames.
    #[arg(long)]
    pub frames: Option<usize>,
    /// Write the run summary as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Robot log input / Foxglove output (README: MCAP).
    #[command(flatten)]
    pub mcap: super::mcap::VistaMcapArgs,
}

/// `vista run --focus`: where the fovea looks ([`vigil::pipeline::vista::FocusParams`]).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum FocusMode {
    /// The velocity point, re-centred on a collision track off it.
    Recentre,
    /// The velocity point, and an extra fovea at a collision track off it.
    Extra,
    /// As `recentre`, and until a collision track exists an extra fovea at the nearest
    /// candidate obstacle of the previous frame's disparity (`vigil::vista::attention`).
    Attend,
    /// The velocity point only.
    Velocity,
    /// The image centre.
    Centre,
}

impl FocusMode {
    /// Sets `p` for this mode (the other focus values are left as they are).
    pub fn apply(self, p: &mut vigil::pipeline::vista::FocusParams) {
        let (vel, tracks, extra) = match self {
            FocusMode::Recentre | FocusMode::Attend => (true, true, false),
            FocusMode::Extra => (true, true, true),
            FocusMode::Velocity => (true, false, false),
            FocusMode::Centre => (false, false, false),
        };
        p.follow_velocity = vel;
        p.recentre_on_tracks = tracks;
        p.extra_fovea = extra;
        p.attend = self == FocusMode::Attend;
    }
}

pub fn run(cmd: VistaCmd) -> anyhow::Result<()> {
    match cmd {
        VistaCmd::Run(a) => vista_run(*a),
    }
}

fn params_for(seq_dir: &Path, k: Option<usize>, nd: Option<u32>) -> anyhow::Result<VistaParams> {
    let seq = Sequence::open(seq_dir)?;
    Ok(params_with(&seq, k, nd, [None; 5])?.0)
}

/// Parameters for a sequence; `vol` = collision range, half-width, half-height, tracking
/// range, collision near end (each optional). Also says where the disparity count came
/// from.
fn params_with(
    seq: &Sequence,
    k: Option<usize>,
    nd: Option<u32>,
    vol: [Option<f64>; 5],
) -> anyhow::Result<(VistaParams, &'static str)> {
    let mut p = VistaParams::for_width(seq.calib.width);
    if let Some(k) = k {
        anyhow::ensure!(k >= 1, "--k: must be at least 1");
        p.partition.k = Some(k);
    }
    let (c, t) = (&mut p.obstacles.collision, &mut p.obstacles.tracking);
    if let Some(r) = vol[0] {
        c.s_max = r;
    }
    if let Some(w) = vol[1] {
        c.half_width = w;
    }
    if let Some(h) = vol[2] {
        c.h_min = -h;
        c.h_max = h;
    }
    if let Some(r) = vol[3] {
        t.s_max = r;
    }
    let r_min = vol[4].unwrap_or(DEFAULT_MIN_RANGE);
    anyhow::ensure!(
        r_min.is_finite() && r_min > 0.0,
        "--min-range: must be a positive number of metres, got {r_min}"
    );
    p.obstacles
        .validate()
        .map_err(|e| anyhow::anyhow!("--collision-*/--tracking-range: {e}"))?;
    let from = if let Some(nd) = nd {
        anyhow::ensure!(
            (1..=256).contains(&nd) && (nd as usize) < seq.calib.width,
            "--disparities: {nd} must be between 1 and 256 and below the image width {}",
            seq.calib.width
        );
        p.sad.num_disp = nd;
        "flag"
    } else {
        p.sad.num_disp = disparities_for(seq.calib.bf(), r_min, seq.calib.width);
        "calibration"
    };
    Ok((p, from))
}

/// Adds the run's fields to a summary.
fn summarise(mut s: Summary, r: &RunResult) -> Summary {
    s.push("frames", r.frames);
    s.push("backend", r.backend.as_str());
    s.push("mean_k", r.mean_k);
    s.push("alarm_frames", r.alarm_frames);
    s.push("disparities", r.disparities);
    s.push("skipped_frames", r.skipped.len());
    s.push(
        "skipped",
        r.skipped.iter().map(|f| f.frame).collect::<Vec<usize>>(),
    );
    if let Some(p) = &r.truth_path {
        s.push("truth", p.display().to_string());
    }
    if let Some(sc) = &r.score {
        s.push("first_detection", sc.first_detection);
        s.push("first_detection_range_m", sc.first_detection_range);
        s.push("wrong_nearest", sc.wrong_nearest);
        s.push("after_first", sc.after_first);
        s.push("nearest_correct", sc.nearest_correct);
        s.push("within_bound", sc.within_bound);
        s.push("within_fraction", sc.within_fraction());
        s.push("false_alarms", sc.false_alarms);
        s.push("range_50ft_m", sc.range_50ft);
        s.push("error_50ft_m", sc.error_50ft);
        s.push("bound_50ft_m", sc.bound_50ft);
    }
    let t = &r.timing;
    s.push("stereo_ms", t.stereo);
    s.push("fovea_ms", t.fovea);
    s.push("graph_ms", t.graph);
    s.push("partition_ms", t.partition);
    s.push("obstacles_ms", t.obstacles);
    s.push("tracking_ms", t.tracking);
    s.push("ground_ms", t.ground);
    s.push("extra_fovea_frames", r.extra_fovea_frames);
    s.push("candidate_measurements", r.candidate_measurements);
    s.push("seen_through_tracks", r.seen_through_tracks);
    s.push("nearest_withheld_frames", r.nearest_withheld_frames);
    s.push("nearest_by_extent_frames", r.nearest_by_extent_frames);
    s.push("extra_ms", t.extra);
    s.push("total_ms", t.total);
    s.push("hz", 1e3 / t.total.max(1e-9));
    s
}

/// Every output path of `vista run`, checked before any frame is processed: `--out` equal
/// to or inside the sequence folder, or `--json` naming `obstacles.csv`, a panel or an
/// input, is refused.
fn plan_outputs(a: &VistaRunArgs, seq: &Sequence, opts: &RunOptions) -> anyhow::Result<()> {
    let mut plan = vigil::output::OutputPlan::new();
    match &a.sequence {
        Some(d) => plan.input_dir(d, "the sequence folder"),
        None => plan.input_file(&seq.dir, "--mcap"),
    };
    plan.input_file(&seq.calib_path, "the calibration");
    if let Some(t) = &a.truth {
        plan.input_file(t, "--truth");
    }
    plan.dir(&a.out, "--out")?;
    for name in ["obstacles.csv", "frames.csv", "eval.csv", "eval.png"] {
        plan.file_in(&a.out, name, name)?;
    }
    let n = opts.max_frames.map_or(seq.len(), |m| m.min(seq.len()));
    if opts.panel_every > 0 {
        for k in (0..n).filter(|k| k % opts.panel_every == 0 || k + 1 == n) {
            let name = format!("fig7_{k:06}.png");
            plan.file_in(&a.out, &name, &name)?;
        }
    }
    if let Some(j) = &a.json {
        plan.file(j, "--json")?;
    }
    if let Some(m) = &a.mcap.mcap_out {
        plan.file(m, "--mcap-out")?;
    }
    plan.create_dirs()?;
    Ok(())
}

fn vista_run(a: VistaRunArgs) -> anyhow::Result<()> {
    let log = match a.mcap.source(a.calib.clone(), a.truth.clone()) {
        Some(src) => Some(vigil::mcap::vista::open(&src)?),
        None => None,
    };
    let seq = match (&log, &a.sequence) {
        (Some(l), _) => l.sequence.clone(),
        (None, Some(dir)) => Sequence::open_with(
            dir,
            &OpenOptions {
                calib: a.calib.clone(),
                truth: a.truth.clone(),
            },
        )?,
        (None, None) => anyhow::bail!("give a sequence folder or --mcap FILE"),
    };
    let (mut params, d_from) = params_with(
        &seq,
        a.k,
        a.disparities,
        [
            a.collision_range,
            a.collision_half_width,
            a.collision_half_height,
            a.tracking_range,
            a.min_range,
        ],
    )?;
    a.focus.apply(&mut params.focus);
    let opts = RunOptions {
        panel_every: a.panel_every,
        max_frames: a.frames,
    };
    plan_outputs(&a, &seq, &opts)?;
    let exec = super::open_exec()?;
    let pb = std::cell::RefCell::new(None::<indicatif::ProgressBar>);
    let progress = |k: usize, n: usize| {
        let mut b = pb.borrow_mut();
        let bar = b.get_or_insert_with(|| super::progress(n as u64, "frames"));
        bar.set_position(k as u64 + 1);
    };
    let mut fox_counts = None;
    let r = match (&a.mcap.mcap_out, &log) {
        (Some(path), Some(log)) => {
            let mut out = super::mcap::FoxOut::create(path)?;
            let mut w = out.writer()?;
            let werr = |e: ::mcap::McapError| vigil::app::vista_io::VistaRunError::Io {
                path: path.clone(),
                reason: format!("cannot write MCAP: {e}"),
            };
            let r = run_with(&exec, &seq, &a.out, &params, &opts, progress, |k, fo| {
                super::mcap::vista_frame(&mut w, log, k, fo).map_err(werr)
            })?;
            super::mcap::vista_trajectory(&mut w, log, r.frames).map_err(werr)?;
            fox_counts = Some(w.finish().map_err(werr)?);
            out.commit()?;
            r
        }
        (Some(_), None) => anyhow::bail!("--mcap-out needs --mcap (a robot log input)"),
        _ => run_opened(&exec, &seq, &a.out, &params, &opts, progress)?,
    };
    if let Some(b) = pb.borrow().as_ref() {
        b.finish_and_clear();
    }
    let mut s = summarise(Summary::new("vista run"), &r);
    s.push("disparities_from", d_from);
    let focus = clap::ValueEnum::to_possible_value(&a.focus).map(|v| v.get_name().to_string());
    s.push("focus", focus.unwrap_or_default());
    s.push("calib", seq.calib_path.display().to_string());
    s.push("poses", format!("{:?}", seq.pose_convention));
    if let Some(l) = &log {
        super::mcap::vista_summary(&mut s, l);
        super::mcap::vista_warn(l, a.mcap.stamp_tolerance);
    }
    if let (Some(p), Some(c)) = (&a.mcap.mcap_out, &fox_counts) {
        s.push("mcap_out", p.display().to_string());
        s.push("mcap_out_messages", c);
    }
    s.push(
        "skipped_reasons",
        r.skipped
            .iter()
            .map(|f| format!("frame {}: {}", f.frame, f.reason))
            .collect::<Vec<String>>(),
    );
    s.emit(a.json.as_deref())?;
    for f in &r.skipped {
        eprintln!("vigil: skipped frame {}: {}", f.frame, f.reason);
    }
    anyhow::ensure!(
        r.skipped.is_empty(),
        "{} of {} frames skipped (listed in the summary); everything else was written",
        r.skipped.len(),
        r.frames
    );
    Ok(())
}

#[derive(clap::Args, Debug)]
pub struct SimStereoArgs {
    /// Output folder (created).
    #[arg(long)]
    pub out: PathBuf,
    /// Obstacle in the flight path: sign, pole or none.
    #[arg(long, default_value = "sign")]
    pub obstacle: ObstacleKind,
    /// Compass heading (degrees).
    #[arg(long, default_value_t = 0.0)]
    pub heading: f64,
    /// Ground speed (m/s).
    #[arg(long, default_value_t = 4.0)]
    pub speed: f64,
    /// Frame rate (Hz).
    #[arg(long, default_value_t = 5.0)]
    pub fps: f64,
    /// Camera altitude (m); default: the obstacle's centre height (6.02 m).
    #[arg(long)]
    pub altitude: Option<f64>,
    /// Distance to the obstacle at the first frame (m).
    #[arg(long, default_value_t = 60.0)]
    pub start_range: f64,
    /// Distance at the last frame (m); 15.24 = 50 ft.
    #[arg(long, default_value_t = 15.24)]
    pub end_range: f64,
    /// Number of frames (overrides --end-range).
    #[arg(long)]
    pub frames: Option<usize>,
    /// Seed for layout, lighting and textures.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Scene brightness factor.
    #[arg(long, default_value_t = 1.0)]
    pub brightness: f64,
    /// Image noise σ (gray levels).
    #[arg(long, default_value_t = 1.0)]
    pub noise: f64,
    /// Baseline (m); default 0.20 at 640 px, scaled with the width to keep b·f.
    #[arg(long)]
    pub baseline: Option<f64>,
    /// Focal length (px); default 635 at 640 px, scaled with the width.
    #[arg(long)]
    pub focal: Option<f64>,
    #[arg(long, default_value_t = 640)]
    pub width: usize,
    #[arg(long, default_value_t = 480)]
    pub height: usize,
    /// Clutter objects beside the corridor.
    #[arg(long, default_value_t = 24)]
    pub clutter: usize,
    /// Supersampling per axis (1..=4).
    #[arg(long, default_value_t = 1)]
    pub supersample: usize,
    /// Write the run summary as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// The flight parameters of the command line.
pub fn flight_params(a: &SimStereoArgs) -> FlightParams {
    let mut p = FlightParams {
        obstacle: a.obstacle,
        heading_deg: a.heading,
        speed: a.speed,
        fps: a.fps,
        start_range: a.start_range,
        end_range: a.end_range,
        frames: a.frames,
        seed: a.seed,
        brightness: a.brightness,
        noise: a.noise,
        clutter: a.clutter,
        supersample: a.supersample,
        ..FlightParams::default()
    }
    .scaled(a.width, a.height);
    if let Some(h) = a.altitude {
        p.altitude = h;
    }
    if let Some(b) = a.baseline {
        p.baseline = b;
    }
    if let Some(f) = a.focal {
        p.focal = f;
    }
    p
}

pub fn sim_stereo(a: SimStereoArgs) -> anyhow::Result<()> {
    let p = flight_params(&a);
    let flight = Flight::new(p.clone())?;
    let n = flight.len();
    // Every output path, checked before rendering: `--json` naming `poses.csv`, a frame or
    // another output is refused.
    let mut plan = vigil::output::OutputPlan::new();
    plan.dir(&a.out, "--out")?;
    for name in ["calib.toml", "poses.csv", "truth.json", "truth.csv"] {
        plan.file_in(&a.out, name, name)?;
    }
    for side in ["left", "right"] {
        plan.dir(&a.out.join(side), side)?;
        for k in 0..n {
            let name = format!("{side}/{k:06}.png");
            plan.file_in(&a.out, &name, &name)?;
        }
    }
    if let Some(j) = &a.json {
        plan.file(j, "--json")?;
    }
    plan.create_dirs()?;
    let pb = super::progress(n as u64, "frames");
    let w = write_flight(&flight, &a.out, |k| pb.set_position(k as u64 + 1))?;
    pb.finish_and_clear();
    let r0 = flight.truth(0).target.map(|t| t.range);
    Summary::new("sim stereo")
        .field("out", a.out.display().to_string())
        .field("obstacle", p.obstacle.name())
        .field("frames", n)
        .field("width", p.width)
        .field("height", p.height)
        .field("f_px", p.focal)
        .field("baseline_m", p.baseline)
        .field("bf", p.bf())
        .field("delta_r_50ft_m", p.delta_r(15.24))
        .field("start_range_m", r0)
        .field("objects", flight.objects.len())
        .field("render_ms", w.render_ms)
        .field("bytes", w.bytes)
        .emit(a.json.as_deref())
}

/// `vigil demo` step: runs the pipeline over the bundled simulated flight.
pub fn demo(assets: &Path, out: &Path) -> anyhow::Result<String> {
    let seq = assets.join("vista").join("flight_sign");
    let exec = super::open_exec()?;
    let params = params_for(&seq, None, None)?;
    let r = run_sequence(&exec, &seq, out, &params, &RunOptions::default(), |_, _| {})?;
    let sc = r.score.clone().unwrap_or_default();
    Ok(format!(
        "{} frames, first detection {:?}, {}/{} frames within 2·Δr, {} false alarms, {:.0} ms/frame ({})",
        r.frames,
        sc.first_detection,
        sc.within_bound,
        sc.after_first,
        sc.false_alarms,
        r.timing.total,
        r.backend
    ))
}
