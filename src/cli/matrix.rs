//! `vigil matrix sim`: the MATRIX closed loop (ADM / APP / ATG / ADP with a kinematic UAV).

use super::Summary;
use std::path::{Path, PathBuf};
use vigil::matrix::app::PlannerKind;
use vigil::matrix::sim::{self, Scenario, SimResult};

#[derive(clap::Subcommand, Debug)]
pub enum MatrixCmd {
    /// Closed-loop flight: pop-up obstacles, re-planning, ADP failure and re-tasking.
    Sim(SimArgs),
}

#[derive(clap::Args, Debug)]
pub struct SimArgs {
    /// `story` (the paper's flight test: pop-up threat, rudder lock, re-task) or `random`
    /// (point-to-point through seeded pop-up obstacles).
    #[arg(long, default_value = "story")]
    pub scenario: String,
    /// Seed of the random scene (and of the sensing noise).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Number of obstacles of the random scene (1–100).
    #[arg(long, default_value_t = 6)]
    pub obstacles: usize,
    /// Path planner: `rrt` (RRT-Connect + shortcut) or `voronoi`.
    #[arg(long, default_value = "rrt")]
    pub planner: PlannerKind,
    /// Obstacle source: `truth` (ground truth + noise, fast) or `vista` (render the stereo
    /// pair and run the VISTA pipeline every sensing step; slow).
    #[arg(long, default_value = "truth")]
    pub source: String,
    /// Camera width for `--source vista` (height = 3/4 of it).
    #[arg(long, default_value_t = 320)]
    pub vista_width: usize,
    /// Output folder: trajectory.csv, events.csv, top_view.png.
    #[arg(long, default_value = "out/matrix")]
    pub out: PathBuf,
    /// Also write the summary as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

pub fn run(cmd: MatrixCmd) -> anyhow::Result<()> {
    match cmd {
        MatrixCmd::Sim(a) => run_sim(&a),
    }
}

fn scenario(a: &SimArgs) -> anyhow::Result<Scenario> {
    match a.scenario.as_str() {
        "story" => {
            let mut s = sim::story_scenario(a.planner);
            s.config.seed = a.seed;
            Ok(s)
        }
        "random" => {
            if !(1..=100).contains(&a.obstacles) {
                anyhow::bail!("--obstacles {} must be in 1..=100", a.obstacles);
            }
            Ok(sim::random_scenario(a.seed, a.obstacles, a.planner))
        }
        s => anyhow::bail!("--scenario {s:?}: expected story or random"),
    }
}

fn summary(name: &str, scn: &Scenario, res: &SimResult, a: &SimArgs, out: &Path) -> Summary {
    let st = res.stats();
    Summary::new(name)
        .field("scenario", &scn.name)
        .field("planner", a.planner.name())
        .field("source", res.source)
        .field("outcome", st.outcome)
        .field("duration_s", st.duration_s)
        .field("flown_m", st.flown_m)
        .field("plans", st.plans)
        .field("replans", st.replans)
        .field("retasks", st.retasks)
        .field("adp_updates", st.adp_updates)
        .field("aborts", st.aborts)
        .field("popups", st.popups)
        .field("sensor_failures", st.sensor_failures)
        .field("min_margin_ratio", st.min_margin_ratio)
        .field("max_tracking_error_m", st.max_tracking_error_m)
        .field("latency_ms_max", st.latency_ms_max)
        .field("latency_ms_mean", st.latency_ms_mean)
        .field("limit_violations", st.limit_violations)
        .field("final_radius_m", st.final_radius_m)
        .field("out", out.display().to_string())
}

fn run_sim(a: &SimArgs) -> anyhow::Result<()> {
    let scn = scenario(a)?;
    // Every output path is checked before the (possibly long) flight.
    let mut plan = vigil::output::OutputPlan::new();
    plan.dir(&a.out, "--out")?;
    for (name, what) in [
        ("trajectory.csv", "trajectory CSV"),
        ("events.csv", "events CSV"),
        ("top_view.png", "top-view plot"),
    ] {
        plan.file_in(&a.out, name, what)?;
    }
    if let Some(j) = &a.json {
        plan.file(j, "--json")?;
    }
    plan.create_dirs()?;
    let mut sensor_note = None;
    let res = match a.source.as_str() {
        "truth" => sim::run_ground_truth(&scn)?,
        "vista" => {
            let exec = super::open_exec()?;
            let (w, h) = (a.vista_width, a.vista_width * 3 / 4);
            let mut src =
                vigil::matrix::vista_source::VistaSource::new(&scn.obstacles, &exec, w, h)
                    .map_err(|e| anyhow::anyhow!("--source vista: {e}"))?;
            let res = sim::run(&scn, &mut src)?;
            eprintln!(
                "VISTA: {} frames, {} failed, {:.1} ms per frame",
                src.frames, src.failures, src.mean_ms
            );
            if let Some(e) = &src.last_error {
                sensor_note = Some(e.clone());
            }
            res
        }
        s => anyhow::bail!("--source {s:?}: expected truth or vista"),
    };
    let files = sim::write_outputs(&scn, &res, &a.out)?;
    let st = res.stats();
    summary("matrix sim", &scn, &res, a, &a.out).emit(a.json.as_deref())?;
    eprintln!(
        "wrote {}, {}, {}",
        files.trajectory_csv.display(),
        files.events_csv.display(),
        files.plot_png.display()
    );
    if st.sensor_failures > 0 {
        anyhow::bail!(
            "{} sensing step(s) failed, so ADM aborted the mission (outcome {}); last failure: {}",
            st.sensor_failures,
            st.outcome,
            sensor_note.unwrap_or_default()
        );
    }
    Ok(())
}

/// Demo step: the flight-test story (pop-up obstacle, rudder lock, re-task) into `out`.
pub fn demo(_assets: &Path, out: &Path) -> anyhow::Result<String> {
    let scn = sim::story_scenario(PlannerKind::Rrt);
    let res = sim::run_ground_truth(&scn)?;
    sim::write_outputs(&scn, &res, out)?;
    let st = res.stats();
    if st.outcome != "completed" || st.retasks != 1 || st.min_margin_ratio <= 1.0 {
        anyhow::bail!("story did not run as expected: {st:?}");
    }
    Ok(format!(
        "{}: {} re-plans, ADP {} update(s), re-tasked to radius {:.0} m, min margin ratio {:.2}, max latency {:.1} ms",
        st.outcome, st.replans, st.adp_updates, st.final_radius_m, st.min_margin_ratio, st.latency_ms_max
    ))
}
