//! MATRIX acceptance tests (issue 7): random pop-up scenes, ADP limits on every fitted
//! trajectory, the flight-test story, bad input, the CLI.

use vigil::glam::DVec2;
use vigil::matrix::adm::Mission;
use vigil::matrix::adp::AdpLimits;
use vigil::matrix::app::{PlannerKind, Waypoint};
use vigil::matrix::atg::{fit, measure, AtgConfig};
use vigil::matrix::sim::{
    self, random_scenario, run, run_ground_truth, story_scenario, GroundTruthSource,
    ObstacleSource, Outcome, Pose, Scenario,
};
use vigil::matrix::{MatrixError, ObstacleConstraint};

/// Feasibility oracle independent of the planners: 4-connected flood fill on a 1 m grid
/// over the workspace, cells blocked by every band-overlapping obstacle grown by `grow`.
fn feasible(scn: &Scenario, grow: f64) -> bool {
    let b = scn.config.app.bounds;
    let Mission::GoTo { goal } = scn.mission else {
        return true;
    };
    let (z0, z1) = (scn.start.p[2].min(goal[2]), scn.start.p[2].max(goal[2]));
    let ells: Vec<_> = scn
        .obstacles
        .iter()
        .map(|o| o.safety_region(grow, 0.0))
        .filter(|s| s.overlaps_band(z0, z1))
        .map(|s| s.ellipse())
        .collect();
    let nx = (b.max.x - b.min.x) as usize + 1;
    let ny = (b.max.y - b.min.y) as usize + 1;
    let cell = |i: usize, j: usize| DVec2::new(b.min.x + i as f64, b.min.y + j as f64);
    let free: Vec<bool> = (0..nx * ny)
        .map(|k| {
            let p = cell(k % nx, k / nx);
            ells.iter().all(|e| !e.contains(p))
        })
        .collect();
    let idx = |p: [f64; 3]| {
        (
            (p[0] - b.min.x).round() as usize,
            (p[1] - b.min.y).round() as usize,
        )
    };
    let (si, sj) = idx(scn.start.p);
    let (gi, gj) = idx(goal);
    let mut seen = vec![false; nx * ny];
    let mut stack = vec![(si, sj)];
    while let Some((i, j)) = stack.pop() {
        let k = j * nx + i;
        if seen[k] || !free[k] {
            continue;
        }
        seen[k] = true;
        if (i, j) == (gi, gj) {
            return true;
        }
        if i > 0 {
            stack.push((i - 1, j));
        }
        if i + 1 < nx {
            stack.push((i + 1, j));
        }
        if j > 0 {
            stack.push((i, j - 1));
        }
        if j + 1 < ny {
            stack.push((i, j + 1));
        }
    }
    false
}

fn random_scenes(kind: PlannerKind, seeds: std::ops::Range<u64>, k_of: fn(u64) -> usize) {
    let mut n_feasible = 0;
    let mut n_done = 0;
    let mut n_plans = 0;
    let mut worst = f64::INFINITY;
    for seed in seeds.clone() {
        let k = k_of(seed);
        let scn = random_scenario(seed, k, kind);
        assert_eq!(scn.obstacles.len(), k);
        let res = run_ground_truth(&scn).unwrap();
        // the flown path never enters a true obstacle's safety margin
        let m = res.min_margin_ratio();
        assert!(
            m >= 1.0,
            "{kind:?} seed {seed}: flown path inside a margin (ratio {m:.3})"
        );
        worst = worst.min(m);
        // every fitted trajectory respects the ADP limits it was fitted under
        for p in &res.plans {
            measure(&p.traj, 0.05)
                .check(&p.traj.limits, 1e-3)
                .unwrap_or_else(|e| panic!("{kind:?} seed {seed}, plan at t = {:.1}: {e}", p.t));
        }
        n_plans += res.plans.len();
        let grow = scn.config.app.margin + scn.config.tracking_allowance + 0.6 + 1.0;
        if feasible(&scn, grow) {
            n_feasible += 1;
            assert_eq!(
                res.outcome,
                Outcome::Completed,
                "{kind:?} seed {seed} ({k} obstacles) is feasible but ended {:?}",
                res.outcome
            );
            n_done += 1;
        }
    }
    eprintln!(
        "{kind:?}: {n_done}/{n_feasible} feasible scenes completed ({} scenes), {n_plans} trajectories, worst margin ratio {worst:.3}",
        seeds.end - seeds.start
    );
    let n = (seeds.end - seeds.start) as usize;
    assert!(
        n_feasible * 10 >= n * 9,
        "too few feasible scenes: {n_feasible} of {n}"
    );
}

#[test]
fn random_scenes_rrt_are_safe_and_within_limits() {
    random_scenes(PlannerKind::Rrt, 0..100, |s| 1 + (s % 10) as usize);
}

#[test]
fn random_scenes_voronoi_are_safe_and_within_limits() {
    random_scenes(PlannerKind::Voronoi, 0..100, |s| 1 + (s % 10) as usize);
}

/// Denser scenes (10–30 obstacles): narrow gaps, sharp corners, long detours.
#[test]
fn dense_random_scenes_are_safe_and_within_limits() {
    random_scenes(PlannerKind::Rrt, 1000..1030, |s| 10 + (s % 21) as usize);
}

#[test]
fn flight_test_story_and_outputs() {
    let scn = story_scenario(PlannerKind::Voronoi);
    let res = run_ground_truth(&scn).unwrap();
    let kinds: Vec<&str> = res.events.iter().map(|e| e.kind).collect();
    let pos = |k: &str| {
        kinds
            .iter()
            .position(|x| *x == k)
            .unwrap_or_else(|| panic!("no {k}: {kinds:?}"))
    };
    // pop-up threat avoided (a re-plan after the pop-up), then failure → ADP → re-task → plan
    let first_replan = pos("replan");
    assert!(pos("popup") <= first_replan && first_replan < pos("failure"));
    assert!(pos("failure") < pos("adp") && pos("adp") < pos("retask"));
    assert!(kinds[pos("retask") + 1] == "replan");
    assert_eq!(res.outcome, Outcome::Completed);
    let st = res.stats();
    assert!(
        st.min_margin_ratio > 1.0 && st.limit_violations == 0,
        "{st:?}"
    );
    assert!(st.final_radius_m > 50.0);
    // the trajectory after the re-task is fitted under the lowered turn rate
    let last = res.plans.last().unwrap();
    assert!(last.traj.limits.turn_rate_max < 0.15);
    let dir = std::env::temp_dir().join(format!("vigil_matrix_story_{}", std::process::id()));
    let files = sim::write_outputs(&scn, &res, &dir).unwrap();
    let csv = std::fs::read_to_string(&files.trajectory_csv).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next().unwrap(), sim::TRAJECTORY_COLUMNS);
    assert_eq!(lines.count(), res.rows.len());
    let ev = std::fs::read_to_string(&files.events_csv).unwrap();
    assert!(ev.contains(",retask,") && ev.contains(",adp,"));
    let png = std::fs::read(&files.plot_png).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    std::fs::remove_dir_all(&dir).ok();
}

/// The rudder may lock at any point of the story, also in the middle of the avoidance
/// manoeuvre next to the pole: ADP, the re-task and the new plan must keep the margins.
#[test]
fn failure_at_any_time_is_survived() {
    for (i, t_fail) in [40.0, 55.0, 65.0, 70.0, 85.0, 110.0]
        .into_iter()
        .enumerate()
    {
        let mut scn = story_scenario(PlannerKind::Rrt);
        scn.config.seed = 100 + i as u64;
        scn.config.failure.as_mut().unwrap().t = t_fail;
        let st = run_ground_truth(&scn).unwrap().stats();
        assert_eq!(st.outcome, "completed", "failure at {t_fail} s: {st:?}");
        assert_eq!(
            (st.adp_updates, st.retasks, st.limit_violations),
            (1, 1, 0),
            "{t_fail} s: {st:?}"
        );
        assert!(st.min_margin_ratio >= 1.0, "failure at {t_fail} s: {st:?}");
    }
}

#[test]
fn start_inside_an_obstacle_aborts() {
    let mut scn = random_scenario(5, 3, PlannerKind::Rrt);
    scn.obstacles
        .push(ObstacleConstraint::new(99, scn.start.p, [4.0, 4.0, 30.0]));
    let res = run_ground_truth(&scn).unwrap();
    match &res.outcome {
        Outcome::Aborted(r) => assert!(r.contains("obstacle 99"), "{r}"),
        o => panic!("{o:?}"),
    }
    assert!(res.plans.is_empty());
}

#[test]
fn unreachable_goal_aborts_safely() {
    let mut scn = random_scenario(8, 1, PlannerKind::Rrt);
    scn.obstacles.clear();
    let Mission::GoTo { goal } = scn.mission else {
        unreachable!()
    };
    // a closed ring of poles around the goal
    for k in 0..14 {
        let a = k as f64 / 14.0 * std::f64::consts::TAU;
        scn.obstacles.push(ObstacleConstraint::new(
            k + 1,
            [
                goal[0] - 10.0 + 25.0 * a.cos(),
                goal[1] + 25.0 * a.sin(),
                20.0,
            ],
            [5.0, 5.0, 40.0],
        ));
    }
    let res = run_ground_truth(&scn).unwrap();
    assert!(
        matches!(res.outcome, Outcome::Aborted(_)),
        "{:?}",
        res.outcome
    );
    assert!(res.count("abort") >= 1);
    assert!(res.min_margin_ratio() >= 1.0, "{}", res.min_margin_ratio());
    // the last logged step is the one before the vehicle came to rest
    assert!(res.rows.last().unwrap().speed < 0.3, "brakes to a hover");
}

#[test]
fn bad_limits_and_waypoints_are_errors() {
    for (field, lim) in [
        (
            "turn_rate_max",
            AdpLimits {
                turn_rate_max: 0.0,
                ..Default::default()
            },
        ),
        (
            "a_max",
            AdpLimits {
                a_max: f64::NAN,
                ..Default::default()
            },
        ),
        (
            "v_max",
            AdpLimits {
                v_max: -3.0,
                ..Default::default()
            },
        ),
    ] {
        let mut scn = random_scenario(1, 2, PlannerKind::Rrt);
        scn.config.limits = lim;
        let e = run_ground_truth(&scn).unwrap_err();
        assert!(
            matches!(e, MatrixError::InvalidLimit { .. }) && e.to_string().contains(field),
            "{e}"
        );
    }
    let wp = |x: f64, y: f64| Waypoint {
        p: [x, y, 20.0],
        safe_radius: 10.0,
        route_index: None,
    };
    let e = fit(
        &[wp(0.0, 0.0), wp(10.0, 0.0), wp(10.0, 0.0), wp(20.0, 5.0)],
        &AdpLimits::default(),
        0.0,
        0.0,
        &[],
        &AtgConfig::default(),
    )
    .unwrap_err();
    assert!(
        matches!(e, MatrixError::DuplicateWaypoint { index: 1 }),
        "{e}"
    );
    // a NaN obstacle from the source is reported and ignored, not propagated
    struct Broken(GroundTruthSource);
    impl ObstacleSource for Broken {
        fn name(&self) -> &'static str {
            "broken"
        }
        fn sense(&mut self, pose: &Pose, t: f64) -> Result<Vec<ObstacleConstraint>, String> {
            let mut v = self.0.sense(pose, t)?;
            v.push(ObstacleConstraint::new(
                500,
                [f64::NAN, 0.0, 0.0],
                [1.0, 1.0, 1.0],
            ));
            Ok(v)
        }
    }
    let scn = random_scenario(2, 4, PlannerKind::Rrt);
    let mut src = Broken(GroundTruthSource::new(scn.obstacles.clone(), 60.0, 2));
    let res = run(&scn, &mut src).unwrap();
    assert!(res.count("bad-obstacle") > 0);
    assert_eq!(res.outcome, Outcome::Completed);
    assert!(res.known.iter().all(|o| o.id != 500));
}

#[test]
fn cli_matrix_sim_writes_outputs_and_json() {
    let dir = std::env::temp_dir().join(format!("vigil_matrix_cli_{}", std::process::id()));
    let json = dir.join("summary.json");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_vigil"))
        .args([
            "matrix",
            "sim",
            "--scenario",
            "random",
            "--seed",
            "3",
            "--obstacles",
            "6",
            "--out",
        ])
        .arg(&dir)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let line = String::from_utf8_lossy(&out.stdout);
    assert!(
        line.starts_with("matrix sim:") && line.contains("outcome=completed"),
        "{line}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for key in [
        "scenario",
        "planner",
        "outcome",
        "replans",
        "min_margin_ratio",
        "latency_ms_max",
        "limit_violations",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    assert!(v["min_margin_ratio"].as_f64().unwrap() >= 1.0);
    for f in ["trajectory.csv", "events.csv", "top_view.png"] {
        assert!(dir.join(f).exists(), "{f}");
    }
    let bad = std::process::Command::new(env!("CARGO_BIN_EXE_vigil"))
        .args([
            "matrix",
            "sim",
            "--scenario",
            "random",
            "--obstacles",
            "0",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--obstacles"));
    std::fs::remove_dir_all(&dir).ok();
}
