//! CML acceptance tests (issues 6, 10, 12) on simulated runs, the CLI, and bad input.
//! Numbers are printed (`cargo test --test cml -- --nocapture`) for the closing note.
//! `VIGIL_CML_FULL=1` runs the randomised suites with 20 seeds (default: a fixed subset).

use std::path::{Path, PathBuf};
use std::process::Command;
use vigil::app::cml_io::{frames_from_sim, ASSOCIATIONS_HEADER, OUTPUT_FILES, TRAJECTORY_HEADER};
use vigil::frontend::Readback;
use vigil::pipeline::cml::{
    fov_of, run_observations, run_sequence, AssociatorKind, CmlParams, CmlResult,
};
use vigil::slam::health::HealthState;
use vigil::sonar::sim::{observe, write_sequence, SequenceSettings, SonarSimConfig};
use vigil::sonar::{Geometry, SonarSequence};
use vigil::track::metrics::chi2_interval;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vigil-tests-cml-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn vigil(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_vigil"))
        .args(args)
        .output()
        .expect("run vigil")
}

fn full() -> bool {
    std::env::var_os("VIGIL_CML_FULL").is_some()
}

/// Median and the value at the worst 10 % (`worst_high`: large values are bad).
fn median_worst10(v: &[f64], worst_high: bool) -> (f64, f64) {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let med = s[s.len() / 2];
    let k = ((s.len() as f64) * 0.1).ceil() as usize;
    let w = if worst_high {
        s[s.len() - k.max(1)]
    } else {
        s[k.max(1) - 1]
    };
    (med, w)
}

/// Image-level run: simulator → files → CPU front end → blobs → associator → map.
fn image_run(cfg: &SonarSimConfig, dir: &Path, assoc: AssociatorKind) -> CmlResult {
    if !dir.join("truth.json").exists() {
        write_sequence(cfg, dir).unwrap();
    }
    let seq = SonarSequence::open(dir).unwrap();
    let mut p = CmlParams::default();
    p.apply_settings(&SequenceSettings::load(dir).unwrap().unwrap())
        .unwrap();
    p.associator = assoc;
    let fp = p.frontend;
    run_sequence(
        &seq,
        &p,
        |img| vigil::cpu::frontend::run(img, &fp, Readback::default()),
        |_| {},
    )
    .unwrap()
}

#[test]
fn tank_run_final_position_within_two_sigma_and_healthy() {
    let d = tmp("tank");
    let r = image_run(&SonarSimConfig::tank(1), &d, AssociatorKind::Mht);
    let (e, s) = r.final_position_error().unwrap();
    let sc = r.score.clone().unwrap();
    println!(
        "tank (image level, 48 frames): final error ({:.3}, {:.3}) m, 1σ ({:.3}, {:.3}) m, targets {}, strict association {:.4} ({} of {}), map NEES {:?}, health {}, truncated {}, refused {}, time {:.1} ms",
        e[0], e[1], s[0], s[1], r.map.n_targets(), sc.accuracy, sc.correct, sc.true_returns, r.map_nees,
        r.health.line(), r.truncated, r.rejected.len(), 1e3 * r.timing.total
    );
    assert_eq!(r.map.n_targets(), 2, "both cylinders mapped, nothing else");
    assert!(
        e[0].abs() <= 2.0 * s[0] && e[1].abs() <= 2.0 * s[1],
        "error {e:?} vs 2σ {s:?}"
    );
    assert!(sc.accuracy > 0.95, "{sc:?}");
    assert_eq!(r.health.state, HealthState::Ok, "{}", r.health.line());
}

/// Exact-noise NEES: the filter gets the simulator's own process and measurement noise
/// (σ_acc, σ_r, σ_θ, floor, size 10 %, φ1 0.01) and the prior at its true time (t = 0,
/// half a sweep before the first frame's reference time). Also reported: the
/// first-estimates Jacobian, and the old behaviour (prior taken at the first frame time).
#[test]
fn tank_map_nees_over_50_monte_carlo_runs_with_exact_simulator_noise() {
    let runs = 50;
    let (mut sum, mut sum_std, mut sum_late, mut dof) = (0.0, 0.0, 0.0, 0);
    for k in 0..runs {
        let cfg = SonarSimConfig::tank(1000 + k as u64);
        let (frames, truth) = observe(&cfg).unwrap();
        let (of, labels) = frames_from_sim(&frames, fov_of(&Geometry::Polar(cfg.polar)), true);
        let mut p = CmlParams::default();
        p.apply_settings(&SequenceSettings::for_sim(&cfg)).unwrap();
        p.map.sigma_acc = cfg.sigma_acc; // exact process noise
        p.map.noise.sigma_range = cfg.sigma_range;
        p.map.noise.sigma_bearing = cfg.sigma_bearing;
        p.map.noise.sigma_floor = cfg.sigma_floor;
        p.map.noise.sigma_size = 0.1 * std::f64::consts::PI * 0.01; // the simulator's 10 %
        p.map.noise.sigma_phi1 = 0.01;
        p.start_time = Some(0.0); // v0 is the state at t = 0, the first sweep ends at 2 s
        let r = run_observations(&of, &labels, Some(truth.clone()), &p, |_| {}).unwrap();
        let (n, d) = r.map_nees.unwrap();
        assert_eq!(d, 6, "run {k}: vehicle + 2 targets");
        sum += n;
        dof = d;
        p.map.first_estimates_jacobian = true;
        let r = run_observations(&of, &labels, Some(truth.clone()), &p, |_| {}).unwrap();
        sum_std += r.map_nees.unwrap().0;
        // and without the start time (the prior taken at the first reference time, half a
        // sweep late): the cause of the over-confidence reported in issue 10
        p.map.first_estimates_jacobian = false;
        p.start_time = None;
        let r = run_observations(&of, &labels, Some(truth), &p, |_| {}).unwrap();
        sum_late += r.map_nees.unwrap().0;
    }
    let mean = sum / runs as f64;
    let (lo, hi) = chi2_interval(dof, runs, 0.05);
    println!(
        "tank NEES over {runs} runs, exact noise: {mean:.3} (standard EKF), {:.3} (first-estimates Jacobian), {:.3} (prior not predicted to the first frame); 95 % interval [{lo:.3}, {hi:.3}] for {dof} dof",
        sum_std / runs as f64,
        sum_late / runs as f64
    );
    assert!(
        mean >= lo && mean <= hi,
        "mean NEES {mean} outside [{lo}, {hi}]"
    );
}

#[test]
fn field_run_mht_and_gnn_strict_association_at_least_95_percent() {
    let d = tmp("field");
    let cfg = SonarSimConfig::field(1);
    let mht = image_run(&cfg, &d, AssociatorKind::Mht);
    let gnn = image_run(&cfg, &d, AssociatorKind::Gnn);
    for r in [&mht, &gnn] {
        let sc = r.score.as_ref().unwrap();
        let ms = r.map_score.as_ref().unwrap();
        let (e, s) = r.final_position_error().unwrap();
        println!(
            "field {}: strict association {:.4} ({}/{}, {} to a wrong/duplicate target), clutter rejected {}/{}, final error ({:.3}, {:.3}) m (1σ {:.3}, {:.3}), targets {}, mapped {}/{} (≥5 returns, 0.5 m), spurious {}, GOSPA {:.3}, health {}, track {:.1} ms, total {:.1} ms",
            r.associator, sc.accuracy, sc.correct, sc.true_returns, sc.to_wrong_target, sc.clutter_rejected, sc.clutter_returns,
            e[0], e[1], s[0], s[1], r.map.n_targets(), ms.mapped_within_0_5m, ms.targets_seen5, ms.spurious, ms.gospa,
            r.health.line(), 1e3 * r.timing.track, 1e3 * r.timing.total
        );
    }
    let (m, g) = (mht.score.unwrap(), gnn.score.unwrap());
    assert!(m.true_returns > 500, "{m:?}");
    assert!(
        m.accuracy >= 0.95,
        "MHT strict association accuracy {} < 0.95",
        m.accuracy
    );
    assert!(
        g.accuracy >= 0.95,
        "GNN strict association accuracy {} < 0.95",
        g.accuracy
    );
}

/// Multibeam field scenario at observation level with what the filter assumes randomised:
/// P_D 0.7–0.95, clutter 0.5–5 per frame, the simulator's range/bearing noise 0.8–1.25 × the
/// filter's, target positions jittered by ±0.4 m. The filter is told P_D and the clutter
/// rate, nothing else. Distributions over seeds (20 with VIGIL_CML_FULL, else 6).
#[test]
fn randomised_multibeam_suite_strict_association_and_map() {
    use rand::{Rng, SeedableRng};
    let seeds: Vec<u64> = if full() {
        (0..20).collect()
    } else {
        (0..6).collect()
    };
    let (mut acc, mut mapped, mut spur, mut acc_gnn) = (vec![], vec![], vec![], vec![]);
    let mut diverged_silently = 0;
    for &seed in &seeds {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(9000 + seed);
        let mut cfg = SonarSimConfig::field(500 + seed);
        cfg.frames = 100;
        cfg.p_d = rng.gen_range(0.7..0.95);
        cfg.clutter_per_frame = rng.gen_range(0.5..5.0);
        let nominal = cfg.clone();
        let ks = rng.gen_range(0.8..1.25);
        cfg.sigma_range *= ks;
        cfg.sigma_bearing *= rng.gen_range(0.8..1.25);
        for t in &mut cfg.targets {
            t.x += rng.gen_range(-0.4..0.4);
            t.y += rng.gen_range(-0.4..0.4);
        }
        let (frames, truth) = observe(&cfg).unwrap();
        let (of, labels) = frames_from_sim(&frames, fov_of(&Geometry::Polar(cfg.polar)), true);
        let mut p = CmlParams::default();
        p.apply_settings(&SequenceSettings::for_sim(&nominal))
            .unwrap();
        p.map.sigma_acc = nominal.sigma_acc;
        p.map.noise.sigma_size = 0.1 * std::f64::consts::PI * 0.22 * 0.22;
        p.map.noise.sigma_phi1 = 0.01;
        p.start_time = Some(0.0);
        let r = run_observations(&of, &labels, Some(truth.clone()), &p, |_| {}).unwrap();
        let sc = r.score.as_ref().unwrap();
        let ms = r.map_score.as_ref().unwrap();
        let (e, _) = r.final_position_error().unwrap();
        let err = e[0].hypot(e[1]);
        if err > 0.5 && r.health.state == HealthState::Ok {
            diverged_silently += 1;
        }
        p.associator = AssociatorKind::Gnn;
        let g = run_observations(&of, &labels, Some(truth), &p, |_| {}).unwrap();
        println!(
            "multibeam seed {seed}: P_D {:.2} clutter {:.2} σ_r×{ks:.2}: MHT strict {:.4}, GNN {:.4}; mapped {}/{}, spurious {}, final error {err:.3} m, {}",
            cfg.p_d, cfg.clutter_per_frame, sc.accuracy, g.score.as_ref().unwrap().accuracy,
            ms.mapped_within_0_5m, ms.targets_seen5, ms.spurious, r.health.line()
        );
        acc.push(sc.accuracy);
        acc_gnn.push(g.score.as_ref().unwrap().accuracy);
        mapped.push(ms.mapped_within_0_5m as f64 / ms.targets_seen5.max(1) as f64);
        spur.push(ms.spurious as f64);
    }
    let (am, aw) = median_worst10(&acc, false);
    let (gm, gw) = median_worst10(&acc_gnn, false);
    let (mm, mw) = median_worst10(&mapped, false);
    let (sm, sw) = median_worst10(&spur, true);
    println!(
        "multibeam suite ({} seeds): strict association median {am:.4} worst-10% {aw:.4} (GNN {gm:.4} / {gw:.4}); mapped fraction median {mm:.3} worst-10% {mw:.3}; spurious median {sm} worst-10% {sw}; large errors with health ok: {diverged_silently}",
        seeds.len()
    );
    assert!(am >= 0.95, "median strict association {am}");
    assert!(mm >= 0.9, "median mapped fraction {mm}");
    assert!(sm <= 2.0, "median spurious {sm}");
    assert_eq!(diverged_silently, 0, "runs with > 0.5 m error reported ok");
}

/// A run driven by wild odometry (a heading step of 10° that did not happen, with a tight
/// covariance) is flagged; the clean run is `ok`.
#[test]
fn health_flags_wild_odometry_and_passes_the_clean_run() {
    let cfg = SonarSimConfig::tank(21);
    let (frames, truth) = observe(&cfg).unwrap();
    let (mut of, labels) = frames_from_sim(&frames, fov_of(&Geometry::Polar(cfg.polar)), true);
    let mut p = CmlParams::default();
    p.apply_settings(&SequenceSettings::for_sim(&cfg)).unwrap();
    p.map.sigma_acc = cfg.sigma_acc;
    p.start_time = Some(0.0);
    let good = run_observations(&of, &labels, Some(truth.clone()), &p, |_| {}).unwrap();
    println!("clean tank run: {}", good.health.line());
    assert_eq!(good.health.state, HealthState::Ok, "{}", good.health.line());
    // true odometry from the truth poses, except one frame with a 60° heading step
    let pose = |t: f64| {
        let p = truth.pose_at(t).unwrap();
        [p.x, p.y, p.psi]
    };
    for k in 1..of.len() {
        let (a, b) = (pose(of[k - 1].t), pose(of[k].t));
        let (s, c) = a[2].sin_cos();
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let mut dpsi = vigil::slam::wrap_angle(b[2] - a[2]);
        if k == 20 {
            dpsi += 10f64.to_radians();
        }
        of[k].odometry = Some(vigil::slam::Odometry {
            dx: c * dx + s * dy,
            dy: -s * dx + c * dy,
            dpsi,
            Q: nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(1e-6, 1e-6, 1e-8)),
        });
    }
    let bad = run_observations(&of, &labels, Some(truth), &p, |_| {}).unwrap();
    let (e, _) = bad.final_position_error().unwrap();
    println!(
        "wild odometry: final error ({:.3}, {:.3}) m, {}",
        e[0],
        e[1],
        bad.health.line()
    );
    assert_ne!(bad.health.state, HealthState::Ok, "{}", bad.health.line());
    assert!(bad.health.frame.unwrap() >= 20, "{}", bad.health.line());
}

/// `--n-scan 0` builds the map like GNN; `--n-scan` ≥ the frame count gives a summary, a
/// trajectory and a map.json that agree (targets and final pose).
#[test]
fn n_scan_zero_and_n_scan_beyond_the_run_agree_with_map_json() {
    let assets = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/sonar/sim_tank");
    let d = tmp("nscan");
    for n in ["0", "3", "40"] {
        let out = d.join(format!("n{n}"));
        let js = out.join("s.json");
        std::fs::create_dir_all(&out).unwrap();
        let o = vigil(&[
            "cml",
            "run",
            assets.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--n-scan",
            n,
            "--json",
            js.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&js).unwrap()).unwrap();
        let m: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("map.json")).unwrap()).unwrap();
        let traj = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
        let last: Vec<&str> = traj.lines().last().unwrap().split(',').collect();
        let col = |name: &str| {
            TRAJECTORY_HEADER
                .split(',')
                .position(|h| h == name)
                .unwrap()
        };
        println!(
            "n_scan {n}: targets summary {} map.json {} trajectory {}",
            s["targets"],
            m["targets"].as_array().unwrap().len(),
            last[col("targets")]
        );
        assert_eq!(s["targets"], 2, "n_scan {n}");
        assert_eq!(m["targets"].as_array().unwrap().len(), 2, "n_scan {n}");
        assert_eq!(last[col("targets")], "2", "n_scan {n}");
        let x: f64 = last[col("x")].parse().unwrap();
        assert!(
            (x - m["vehicle"][0].as_f64().unwrap()).abs() < 1e-4,
            "n_scan {n}"
        );
        let ex: f64 = last[col("err_x")].parse().unwrap();
        assert!((ex - s["final_err_x"].as_f64().unwrap()).abs() < 1e-4);
    }
}

/// `[tracker]` / `[sensor]` tables in sequence.toml and in `--config FILE`, in both input
/// modes; flags override; bad values are errors naming the file and the key.
#[test]
fn tracker_config_from_sequence_toml_and_config_file_with_validation() {
    let d = tmp("config");
    let mut cfg = SonarSimConfig::tank(3);
    cfg.frames = 12;
    let seq = d.join("seq");
    write_sequence(&cfg, &seq).unwrap();
    let st = seq.join("sequence.toml");
    let base = std::fs::read_to_string(&st).unwrap();
    // a confirmation rule that cannot be met in 12 frames: no targets
    std::fs::write(
        &st,
        format!("{base}\n[tracker]\nconfirm_m = 13\nconfirm_n = 13\n"),
    )
    .unwrap();
    let run = |extra: &[&str], out: &str| {
        let o = d.join(out);
        let mut a = vec![
            "cml",
            "run",
            seq.to_str().unwrap(),
            "--out",
            o.to_str().unwrap(),
        ];
        a.extend_from_slice(extra);
        vigil(&a)
    };
    let o = run(&[], "o1");
    let so = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success() && so.contains(" targets=0 "), "{so}");
    // --config overrides sequence.toml, the flag overrides --config
    let c = d.join("c.toml");
    std::fs::write(&c, "[tracker]\nconfirm_m = 2\nconfirm_n = 3\n").unwrap();
    let o = run(&["--config", c.to_str().unwrap()], "o2");
    let so = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success() && so.contains(" targets=2 "), "{so}");
    let o = run(
        &["--config", c.to_str().unwrap(), "--confirm", "12/12"],
        "o3",
    );
    let so = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success() && so.contains(" targets=0 "), "{so}");
    // validation: file and key named
    for (text, key) in [
        ("[tracker]\np_d = 2.0\n", "p_d"),
        ("[tracker]\np_d = nan\n", "p_d"),
        ("[tracker]\np_d_far = 0.0\n", "p_d_far"),
        ("[tracker]\np_d_far = nan\n", "p_d_far"),
        ("[tracker]\nview_probability = 1\n", "view_probability"),
        ("[tracker]\nrevisit_frames = -5\n", "revisit_frames"),
        (
            "[tracker]\nundetected_density = -0.1\n",
            "undetected_density",
        ),
        (
            "[tracker]\nundetected_density = inf\n",
            "undetected_density",
        ),
        (
            "[tracker]\nn_scan = 0\nrevisit_frames = 50\n",
            "revisit_frames",
        ),
        (
            "[tracker]\nn_scan = 0\nconfirm_early = true\n",
            "confirm_early",
        ),
        ("[tracker]\nclutter_per_frame = -1.0\n", "clutter_per_frame"),
        ("[tracker]\ngate_probability = 1.0\n", "gate_probability"),
        ("[tracker]\nconfirm_m = 4\nconfirm_n = 3\n", "confirm_m"),
        ("[tracker]\nbogus = 1\n", "bogus"),
        ("[sensor]\nspan_deg = 400.0\n", "span_deg"),
        ("[health]\nnis_prob = 0.0\n", "nis_prob"),
        ("[health]\nmax_drift_fraction = nan\n", "max_drift_fraction"),
        (
            "[tracker]\nnew_track_exclusion = 1.5\n",
            "new_track_exclusion",
        ),
        ("[sensor]\nextent_noise = -1.0\n", "extent_noise"),
    ] {
        std::fs::write(&c, text).unwrap();
        let o = run(&["--config", c.to_str().unwrap()], "o4");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains("c.toml") && err.contains(key),
            "{text}: {err}"
        );
    }
    // sequence.toml values are validated too
    for (text, key) in [
        ("sigma_range = nan\n", "sigma_range"),
        ("p_d = 2.0\n", "p_d"),
    ] {
        let t: String = base
            .lines()
            .filter(|l| !l.starts_with(key))
            .map(|l| format!("{l}\n"))
            .collect();
        std::fs::write(&st, format!("{text}{t}")).unwrap();
        let o = run(&[], "o5");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains("sequence.toml") && err.contains(key),
            "{text}: {err}"
        );
    }
    // --observations mode reads --config too (and the sequence.toml beside the CSV)
    let (frames, truth) = observe(&cfg).unwrap();
    let mut csv = String::from("time,x,y,size,phi1,target\n");
    for (t, rets) in &frames {
        for r in rets {
            csv.push_str(&format!(
                "{t},{},{},{},{},{}\n",
                r.x,
                r.y,
                r.size,
                r.phi1,
                r.target.map(|v| v as i64).unwrap_or(-1)
            ));
        }
    }
    let od = d.join("obs");
    std::fs::create_dir_all(&od).unwrap();
    let obs = od.join("obs.csv");
    std::fs::write(&obs, csv).unwrap();
    truth.save(&od.join("truth.json")).unwrap();
    std::fs::write(&c, "[tracker]\nconfirm_m = 13\nconfirm_n = 13\n").unwrap();
    let tj = od.join("truth.json");
    let oo = od.join("out");
    let orun = |extra: &[&str]| {
        let mut a = vec![
            "cml",
            "run",
            "--observations",
            obs.to_str().unwrap(),
            "--truth",
            tj.to_str().unwrap(),
            "--fov-range",
            "5",
            "--out",
            oo.to_str().unwrap(),
        ];
        a.extend_from_slice(extra);
        vigil(&a)
    };
    let o = orun(&["--config", c.to_str().unwrap()]);
    let so = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success() && so.contains(" targets=0 "), "{so}");
    std::fs::write(
        od.join("sequence.toml"),
        "[tracker]\nconfirm_m = 13\nconfirm_n = 13\n",
    )
    .unwrap();
    let o = orun(&[]);
    let so = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success() && so.contains(" targets=0 "), "{so}");
    let o = orun(&["--confirm", "2/3"]);
    let so = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success() && so.contains(" targets=2 "), "{so}");
}

/// `confirmation = "score"` (Reid's log-likelihood-ratio rule, `ScoreConfirmation`) in
/// `[tracker]` of sequence.toml and `--config`, overridden by `--confirm`; bad values name
/// the file and the key.
#[test]
fn score_confirmation_key_from_sequence_toml_config_and_flag() {
    use vigil::pipeline::cml::{CmlConfig, ScoreRule};
    // parsed and layered: a later table overrides single keys of the rule
    let c = |t: &str| CmlConfig::parse(t, Path::new("c.toml")).unwrap();
    let mut p = CmlParams::default();
    p.apply_config(&c(
        "[tracker]\nconfirmation = \"score\"\nscore_alpha = 0.01\n",
    ))
    .unwrap();
    assert_eq!(
        p.score_confirmation,
        Some(ScoreRule {
            alpha: 0.01,
            ..ScoreRule::default()
        })
    );
    p.apply_config(&c("[tracker]\nscore_max_age = 4\n"))
        .unwrap();
    let r = p.score_confirmation.unwrap();
    assert_eq!((r.alpha, r.beta, r.max_age), (0.01, 0.1, 4));
    let w = r.confirmation().unwrap();
    assert!((w.confirm_llr - (0.9f64 / 0.01).ln()).abs() < 1e-12);
    assert!((w.delete_llr - (0.1f64 / 0.99).ln()).abs() < 1e-12);
    p.apply_config(&c("[tracker]\nconfirmation = \"m-of-n\"\n"))
        .unwrap();
    assert_eq!(p.score_confirmation, None);
    assert_eq!(
        ScoreRule::parse("score:beta=0.2,max_age=7").unwrap(),
        ScoreRule {
            beta: 0.2,
            max_age: 7,
            ..ScoreRule::default()
        }
    );
    for bad in [
        "score:alpha=nan",
        "score:beta=-1",
        "score:max_age=0",
        "score:gamma=1",
        "scores",
    ] {
        assert!(ScoreRule::parse(bad).is_err(), "{bad}");
    }

    // the CLI: sequence.toml < --config < --confirm
    let d = tmp("score");
    let mut cfg = SonarSimConfig::tank(3);
    cfg.frames = 12;
    let seq = d.join("seq");
    write_sequence(&cfg, &seq).unwrap();
    let st = seq.join("sequence.toml");
    let base = std::fs::read_to_string(&st).unwrap();
    let run = |extra: &[&str], out: &str| {
        let o = d.join(out);
        let mut a = vec![
            "cml",
            "run",
            seq.to_str().unwrap(),
            "--out",
            o.to_str().unwrap(),
        ];
        a.extend_from_slice(extra);
        let o = vigil(&a);
        (
            o.status.success(),
            String::from_utf8_lossy(&o.stdout).to_string(),
            String::from_utf8_lossy(&o.stderr).to_string(),
        )
    };
    // a score rule whose confirmation threshold (ln(0.9/1e-200) ≈ 460) no 12-frame track
    // reaches: no targets, where 2-of-3 maps both cylinders
    std::fs::write(
        &st,
        format!("{base}\n[tracker]\nconfirmation = \"score\"\nscore_alpha = 1e-200\n"),
    )
    .unwrap();
    let (ok, so, se) = run(&[], "s1");
    assert!(ok && so.contains(" targets=0 "), "{so} {se}");
    let (ok, so, se) = run(&["--confirm", "2/3"], "s2");
    assert!(ok && so.contains(" targets=2 "), "{so} {se}");
    // --config with the default score rule (α 0.001, β 0.1) confirms both cylinders …
    let cf = d.join("c.toml");
    std::fs::write(&cf, "[tracker]\nscore_alpha = 0.001\n").unwrap();
    let (ok, so, se) = run(&["--config", cf.to_str().unwrap()], "s3");
    assert!(ok && so.contains(" targets=2 "), "{so} {se}");
    // … and the flag's rule overrides it again
    let (ok, so, se) = run(
        &[
            "--config",
            cf.to_str().unwrap(),
            "--confirm",
            "score:alpha=1e-200",
        ],
        "s4",
    );
    assert!(ok && so.contains(" targets=0 "), "{so} {se}");
    // validation: the file and the key are named
    std::fs::write(&st, &base).unwrap();
    for (text, key) in [
        (
            "[tracker]\nconfirmation = \"score\"\nscore_alpha = nan\n",
            "score_alpha",
        ),
        (
            "[tracker]\nconfirmation = \"score\"\nscore_alpha = 0.5\n",
            "score_alpha",
        ),
        (
            "[tracker]\nconfirmation = \"score\"\nscore_beta = -0.1\n",
            "score_beta",
        ),
        (
            "[tracker]\nconfirmation = \"score\"\nscore_max_age = 0\n",
            "score_max_age",
        ),
        (
            "[tracker]\nconfirmation = \"score\"\nscore_max_age = -3\n",
            "score_max_age",
        ),
        ("[tracker]\nconfirmation = \"sprt\"\n", "confirmation"),
        ("[tracker]\nscore_beta = 0.2\n", "score_beta"),
    ] {
        std::fs::write(&cf, text).unwrap();
        let (ok, _, err) = run(&["--config", cf.to_str().unwrap()], "s5");
        assert!(
            !ok && err.contains("c.toml") && err.contains(key),
            "{text}: {err}"
        );
        // the same table in sequence.toml names sequence.toml
        std::fs::write(&st, format!("{base}\n{text}")).unwrap();
        let (ok, _, err) = run(&[], "s6");
        assert!(
            !ok && err.contains("sequence.toml") && err.contains(key),
            "{text}: {err}"
        );
        std::fs::write(&st, &base).unwrap();
    }
    let (ok, _, err) = run(&["--confirm", "score:beta=0.9"], "s7");
    assert!(
        !ok && err.contains("--confirm") && err.contains("score_beta"),
        "{err}"
    );
    let (ok, _, err) = run(&["--confirm", "score", "--associator", "nn"], "s8");
    assert!(
        !ok && err.contains("confirmation") && err.contains("nn"),
        "{err}"
    );
}

#[test]
fn cli_runs_on_bundled_sequence_and_observation_csv() {
    let assets = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/sonar/sim_tank");
    let out = tmp("cli");
    let o = vigil(&[
        "cml",
        "run",
        assets.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
        out.join("s.json").to_str().unwrap(),
        "--strict",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("health: ok"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // every output file the app layer declares (with ground truth and frames: all of them)
    for f in OUTPUT_FILES {
        assert!(out.join(f).exists(), "{f} missing");
    }
    // --strict: a run the monitor calls degraded (here: an absurdly tight covariance limit)
    // exits 1 after writing everything
    let strict_cfg = out.join("strict.toml");
    std::fs::write(&strict_cfg, "[health]\nmax_sigma_xy = 0.0001\n").unwrap();
    let so = out.join("strict_out");
    let o = vigil(&[
        "cml",
        "run",
        assets.to_str().unwrap(),
        "--out",
        so.to_str().unwrap(),
        "--config",
        strict_cfg.to_str().unwrap(),
        "--strict",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("health: degraded") && err.contains("pose covariance"),
        "{err}"
    );
    assert!(so.join("map.json").exists());
    let js: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("s.json")).unwrap()).unwrap();
    assert_eq!(js["frames"], 16);
    assert_eq!(js["targets"], 2);
    assert_eq!(js["health"], "ok");
    let traj = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    assert_eq!(traj.lines().count(), 17);
    assert!(traj.starts_with(TRAJECTORY_HEADER));
    // associations.csv: one row per return; the strict accuracy recomputed from it agrees
    let assoc = std::fs::read_to_string(out.join("associations.csv")).unwrap();
    assert!(assoc.starts_with(ASSOCIATIONS_HEADER));
    let rows: Vec<Vec<String>> = assoc
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    let n_obs: usize = traj
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(11).unwrap().parse::<usize>().unwrap())
        .sum();
    assert_eq!(rows.len(), n_obs);
    let mut votes = std::collections::HashMap::new();
    for r in &rows {
        if !r[6].is_empty() && r[5].parse::<u64>().is_ok() {
            *votes.entry((r[5].clone(), r[6].clone())).or_insert(0usize) += 1;
        }
    }
    let true_returns = rows.iter().filter(|r| !r[6].is_empty()).count();
    assert_eq!(js["true_returns"], true_returns);
    // one-to-one (greedy by shared returns: exact for this two-target map): the strict
    // count recomputed from associations.csv equals the reported one
    let mut pairs: Vec<((String, String), usize)> = votes.into_iter().collect();
    pairs.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    let (mut used_id, mut used_t, mut correct) = (vec![], vec![], 0usize);
    for ((id, t), n) in pairs {
        if !used_id.contains(&id) && !used_t.contains(&t) {
            correct += n;
            used_id.push(id);
            used_t.push(t);
        }
    }
    assert_eq!(js["assoc_correct"].as_u64().unwrap() as usize, correct);

    // Observation CSV written from the simulator's observation level (with truth labels).
    let cfg = SonarSimConfig::tank(5);
    let (frames, truth) = observe(&cfg).unwrap();
    let mut csv = String::from("time,x,y,size,phi1,target\n");
    for (t, rets) in &frames {
        if rets.is_empty() {
            csv.push_str(&format!("{t},,,,,\n"));
        }
        for r in rets {
            csv.push_str(&format!(
                "{t},{},{},{},{},{}\n",
                r.x,
                r.y,
                r.size,
                r.phi1,
                r.target.map(|v| v as i64).unwrap_or(-1)
            ));
        }
    }
    let obs = out.join("obs.csv");
    std::fs::write(&obs, csv).unwrap();
    let tp = out.join("truth.json");
    truth.save(&tp).unwrap();
    let out2 = out.join("obs_run");
    let o = vigil(&[
        "cml",
        "run",
        "--observations",
        obs.to_str().unwrap(),
        "--truth",
        tp.to_str().unwrap(),
        "--fov-range",
        "5",
        "--out",
        out2.to_str().unwrap(),
        "--associator",
        "gnn",
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout} {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        stdout.contains("associator=gnn") && stdout.contains(" targets=2 "),
        "{stdout}"
    );
}

#[test]
fn bad_input_is_reported_not_panicked() {
    let d = tmp("bad");
    let mut cfg = SonarSimConfig::tank(2);
    cfg.frames = 8;
    let seq = d.join("seq");
    write_sequence(&cfg, &seq).unwrap();
    // A gap: drop frames 3, 4 and 5 (8 s instead of 2 s) → reported, the run completes.
    for k in [3, 4, 5] {
        std::fs::remove_file(seq.join(format!("frame_{k:04}.toml"))).unwrap();
    }
    let o = vigil(&[
        "cml",
        "run",
        seq.to_str().unwrap(),
        "--out",
        d.join("o1").to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success() && stdout.contains("gaps=1"),
        "{stdout} {}",
        String::from_utf8_lossy(&o.stderr)
    );
    // A frame with no returns (black image): still a frame, counted as empty.
    vigil::image::Gray8::new(90, 100)
        .unwrap()
        .save(seq.join("frame_0001.png"))
        .unwrap();
    let o = vigil(&[
        "cml",
        "run",
        seq.to_str().unwrap(),
        "--out",
        d.join("o2").to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success() && stdout.contains("empty_frames=1"),
        "{stdout}"
    );
    // A corrupt frame and a resized frame: skipped (predicted across), named in the summary
    // and the JSON, everything else written, exit 1.
    std::fs::write(seq.join("frame_0002.png"), b"not a png").unwrap();
    vigil::image::Gray8::new(45, 50)
        .unwrap()
        .save(seq.join("frame_0006.png"))
        .unwrap();
    let js = d.join("o2b.json");
    let o = vigil(&[
        "cml",
        "run",
        seq.to_str().unwrap(),
        "--out",
        d.join("o2b").to_str().unwrap(),
        "--json",
        js.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{stdout} {err}");
    assert!(
        err.contains("frame_0002") && err.contains("frame_0006") && err.contains("skipped"),
        "{err}"
    );
    assert!(stdout.contains("skipped_frames=2"), "{stdout}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&js).unwrap()).unwrap();
    assert_eq!(s["skipped_frames"], 2);
    assert_eq!(s["frames"], 3, "5 sidecars, 2 skipped");
    for f in ["map.json", "trajectory.csv", "associations.csv", "map.png"] {
        assert!(d.join("o2b").join(f).exists(), "{f} missing");
    }
    // A corrupt sidecar (a wrong-typed `time`): skipped and reported with the file and the
    // key, not an abort at Sequence::open; exit 1, everything else written.
    let p4 = seq.join("frame_0001.toml");
    let t4 = std::fs::read_to_string(&p4).unwrap();
    let bad = t4
        .lines()
        .map(|l| {
            if l.trim_start().starts_with("time") {
                "time = \"soon\"".to_string()
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    std::fs::write(&p4, bad).unwrap();
    let js = d.join("o2c.json");
    let o = vigil(&[
        "cml",
        "run",
        seq.to_str().unwrap(),
        "--out",
        d.join("o2c").to_str().unwrap(),
        "--json",
        js.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{stdout} {err}");
    assert!(
        err.contains("frame_0001.toml") && err.contains("time") && err.contains("skipped"),
        "{err}"
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&js).unwrap()).unwrap();
    assert_eq!(s["skipped_frames"], 3, "{s}");
    assert_eq!(s["frames"], 2, "{s}");
    assert!(d.join("o2c").join("trajectory.csv").exists());
    std::fs::write(&p4, t4).unwrap();
    // Out of time order: frame 7 claims an earlier time.
    let p7 = seq.join("frame_0007.toml");
    let t7 = std::fs::read_to_string(&p7)
        .unwrap()
        .replace("time = 14.0", "time = 1.0");
    std::fs::write(&p7, t7).unwrap();
    let o = vigil(&[
        "cml",
        "run",
        seq.to_str().unwrap(),
        "--out",
        d.join("o3").to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("frame_0007.toml") && err.contains("time order"),
        "{err}"
    );
    // Observation CSVs: missing column, NaN.
    for (name, text, needle) in [
        ("nocol.csv", "time,x\n0,1\n", "`y`"),
        ("nan.csv", "time,x,y\n0,1,2\n1,nan,2\n", "nan.csv:3"),
    ] {
        let p = d.join(name);
        std::fs::write(&p, text).unwrap();
        let o = vigil(&[
            "cml",
            "run",
            "--observations",
            p.to_str().unwrap(),
            "--out",
            d.join("o4").to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains(name) && err.contains(needle),
            "{err}"
        );
    }
}

/// `vigil cml run`'s overlap (frame n + 1's front end submitted on the GPU before frame n's
/// CPU stages) gives the run of one frame after the other, file for file, on the bundled
/// tank sequence with one frame corrupted (a skip read ahead must land in order); and the
/// `VIGIL_OVERLAP` switch of the CLI changes no output byte.
#[test]
fn overlapped_front_end_gives_identical_runs() {
    use vigil::app::cml_io::{load_sequence_config, write_outputs};
    use vigil::frontend::{FrontEnd, SequenceFrontEnd};
    use vigil::pipeline::cml::run_sequence_with;
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/sonar/sim_tank");
    let dir = tmp("overlap_seq");
    for e in std::fs::read_dir(&src).unwrap() {
        let e = e.unwrap().path();
        std::fs::copy(&e, dir.join(e.file_name().unwrap())).unwrap();
    }
    std::fs::write(dir.join("frame_0005.png"), b"not a png").unwrap();
    let seq = SonarSequence::open(&dir).unwrap();
    let (settings, cfg) = load_sequence_config(&dir).unwrap();
    let mut p = CmlParams::for_images();
    p.apply_settings(settings.as_ref().unwrap()).unwrap();
    p.apply_config(&cfg).unwrap();
    // VIGIL_REQUIRE_GPU=1: an error here without an adapter
    let (exec, why) = vigil::gpu::Exec::auto().unwrap();
    if exec.gpu().is_none() {
        eprintln!("overlap: no GPU ({why:?}): the CPU front end only");
    }
    let mut fe = FrontEnd::new(&exec);
    let fp = p.frontend;
    let want = run_sequence(
        &seq,
        &p,
        |img| fe.run(img, &fp, Readback::default()),
        |_| {},
    )
    .unwrap();
    assert_eq!(want.skipped.len(), 1);
    assert_eq!(want.skipped[0].index, 5);
    let want_dir = tmp("overlap_want");
    write_outputs(&want, &want_dir, &p).unwrap();
    for overlap in [true, false] {
        let mut fe = FrontEnd::new(&exec);
        let mut s = SequenceFrontEnd {
            fe: &mut fe,
            params: fp,
            rb: Readback::default(),
            per_geometry: false,
        };
        let mut seen = Vec::new();
        let got = run_sequence_with(&seq, &p, &mut s, overlap, |i| seen.push(i)).unwrap();
        assert_eq!(
            seen,
            (0..seq.len()).collect::<Vec<_>>(),
            "progress in order"
        );
        let got_dir = tmp(&format!("overlap_got_{overlap}"));
        write_outputs(&got, &got_dir, &p).unwrap();
        for f in OUTPUT_FILES {
            let a = std::fs::read(got_dir.join(f)).unwrap();
            assert!(
                a == std::fs::read(want_dir.join(f)).unwrap(),
                "{f}, overlap {overlap}"
            );
        }
        assert_eq!(got.skipped, want.skipped);
        assert_eq!(got.gaps, want.gaps);
        assert_eq!(got.score, want.score);
        assert_eq!(got.images.len(), want.images.len());
        for (a, b) in got.images.iter().zip(&want.images) {
            assert_eq!((a.0, &a.2, a.3), (b.0, &b.2, b.3));
        }
    }
    // the CLI, VIGIL_OVERLAP=0 against the default (on): every output file identical
    let run = |overlap: &str, out: &Path| {
        let o = Command::new(env!("CARGO_BIN_EXE_vigil"))
            .args(["cml", "run", src.to_str().unwrap(), "--out"])
            .arg(out)
            .env("VIGIL_OVERLAP", overlap)
            .env("VIGIL_PROGRESS", "0")
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    let (on, off) = (tmp("overlap_on"), tmp("overlap_off"));
    run("1", &on);
    run("0", &off);
    for f in OUTPUT_FILES {
        let a = std::fs::read(on.join(f)).unwrap();
        assert!(a == std::fs::read(off.join(f)).unwrap(), "{f}");
    }
}
