//! `vigil cml run`: the CML pipeline on a sonar sequence folder, or on observation CSVs
//! from another front end. Parses flags, calls `vigil::pipeline::cml`, prints a summary.

use super::{open_exec, progress, Summary};
use std::path::{Path, PathBuf};
use vigil::frontend::{FrontEnd, Level, Readback};
use vigil::pipeline::cml::{
    fov_of, read_observations_csv, read_odometry_csv, run_observations, run_sequence,
    write_outputs, AssociatorKind, CmlParams, CmlResult,
};
use vigil::slam::FieldOfView;
use vigil::sonar::sim::SequenceSettings;
use vigil::sonar::{Sequence, Truth};

#[derive(clap::Subcommand, Debug)]
pub enum CmlCmd {
    /// Run CML: map JSON, trajectory CSV, plots (map, X/Y error, innovation, mosaic).
    Run(CmlRunArgs),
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
    /// Field of view of --observations runs: maximum range (m) and sector span (degrees).
    #[arg(long, default_value_t = 10.0)]
    pub fov_range: f64,
    #[arg(long, default_value_t = 90.0)]
    pub fov_span: f64,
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
}

pub fn run(cmd: CmlCmd) -> anyhow::Result<()> {
    match cmd {
        CmlCmd::Run(a) => cml_run(a),
    }
}

fn params_from(a: &CmlRunArgs, settings: Option<&SequenceSettings>) -> anyhow::Result<CmlParams> {
    let mut p = CmlParams::default();
    if let Some(s) = settings {
        p.apply_settings(s)
            .map_err(|e| anyhow::anyhow!("sequence.toml: {e}"))?;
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
    p.use_features = !a.no_features;
    p.skew = !a.no_skew;
    if let Some(v) = a.sigma_range {
        anyhow::ensure!(v.is_finite() && v > 0.0, "--sigma-range must be > 0");
        p.map.noise.sigma_range = v;
    }
    if let Some(v) = a.sigma_bearing {
        anyhow::ensure!(v.is_finite() && v > 0.0, "--sigma-bearing must be > 0");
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
    if let Some(n) = a.n_scan {
        p.tracker.n_scan = n;
    }
    if let Some(n) = a.max_hypotheses {
        p.tracker.max_hypotheses = n;
    }
    p.innovation_target = a.target;
    Ok(p)
}

fn cml_run(a: CmlRunArgs) -> anyhow::Result<()> {
    let (r, p, backend) = match (&a.sequence, &a.observations) {
        (Some(_), Some(_)) => {
            anyhow::bail!("give either a sequence folder or --observations, not both")
        }
        (None, None) => anyhow::bail!("give a sequence folder or --observations FILE"),
        (Some(dir), None) => {
            anyhow::ensure!(a.odometry.is_none(), "--odometry needs --observations");
            let seq = Sequence::open(dir)?;
            let settings = SequenceSettings::load(dir)?;
            let p = params_from(&a, settings.as_ref())?;
            let exec = open_exec()?;
            let mut fe = FrontEnd::new(&exec);
            let backend = if fe.on_gpu() { "gpu" } else { "cpu" };
            let pb = progress(seq.len() as u64, "frames");
            let fp = p.frontend;
            let r = run_sequence(
                &seq,
                &p,
                |img| fe.run(img, &fp, Readback::default()),
                |_| pb.inc(1),
            )?;
            pb.finish_and_clear();
            (r, p, backend)
        }
        (None, Some(obs)) => {
            let mut p = params_from(&a, None)?;
            anyhow::ensure!(
                a.fov_range > 0.0 && a.fov_span > 0.0 && a.fov_span <= 360.0,
                "--fov-range/--fov-span out of range"
            );
            p.fov = Some(FieldOfView::sector(
                0.0,
                a.fov_range,
                a.fov_span.to_radians(),
            ));
            let (mut frames, labels) = read_observations_csv(obs, p.use_features)?;
            if let Some(o) = &a.odometry {
                read_odometry_csv(o, &mut frames)?;
            }
            let truth = a.truth.as_deref().map(Truth::load).transpose()?;
            let pb = progress(frames.len() as u64, "frames");
            let r = run_observations(&frames, &labels, truth, &p, |_| pb.inc(1))?;
            pb.finish_and_clear();
            (r, p, "none")
        }
    };
    let files = write_outputs(&r, &a.out, &p)?;
    summary(&r, backend, &a.out, files.len()).emit(a.json.as_deref())
}

/// The summary line / JSON of a run (keys documented in the README).
fn summary(r: &CmlResult, backend: &str, out: &Path, files: usize) -> Summary {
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
    if let Some(sc) = &r.score {
        s.push("assoc_accuracy", sc.accuracy);
        s.push("true_returns", sc.true_returns);
        s.push("clutter_rejected", sc.clutter_rejected);
        s.push("clutter_returns", sc.clutter_returns);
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
    let _ = fov_of;
    s
}

/// Demo step: CML on the bundled simulated tank sequence (assets/sonar/sim_tank).
pub fn demo(assets: &Path, out: &Path) -> anyhow::Result<String> {
    let dir = assets.join("sonar/sim_tank");
    let seq = Sequence::open(&dir)?;
    let settings = SequenceSettings::load(&dir)?;
    let mut p = CmlParams::default();
    if let Some(s) = &settings {
        p.apply_settings(s)
            .map_err(|e| anyhow::anyhow!("sequence.toml: {e}"))?;
    }
    let exec = open_exec()?;
    let mut fe = FrontEnd::new(&exec);
    let fp = p.frontend;
    let r = run_sequence(
        &seq,
        &p,
        |img| fe.run(img, &fp, Readback::default()),
        |_| {},
    )?;
    write_outputs(&r, out, &p)?;
    let (e, sig) = r
        .final_position_error()
        .unwrap_or(([f64::NAN; 2], [f64::NAN; 2]));
    Ok(format!(
        "{} frames, {} targets, final error ({:.3}, {:.3}) m vs 1σ ({:.3}, {:.3}), association {:.1} %; map.png, mosaic.png in {}",
        r.frames.len(),
        r.map.n_targets(),
        e[0],
        e[1],
        sig[0],
        sig[1],
        100.0 * r.score.as_ref().map(|s| s.accuracy).unwrap_or(f64::NAN),
        out.display()
    ))
}
