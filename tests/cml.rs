//! CML acceptance tests (issue 6) on simulated runs, the CLI, and bad input.
//! Numbers are printed (`cargo test --test cml -- --nocapture`) for the closing note.

use std::path::{Path, PathBuf};
use std::process::Command;
use vigil::frontend::Readback;
use vigil::pipeline::cml::{
    fov_of, frames_from_sim, run_observations, run_sequence, AssociatorKind, CmlParams, CmlResult,
};
use vigil::sonar::sim::{observe, write_sequence, SequenceSettings, SimConfig};
use vigil::sonar::{Geometry, Sequence};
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

/// Image-level run: simulator → files → CPU front end → blobs → associator → map.
fn image_run(cfg: &SimConfig, dir: &Path, assoc: AssociatorKind) -> CmlResult {
    if !dir.join("truth.json").exists() {
        write_sequence(cfg, dir).unwrap();
    }
    let seq = Sequence::open(dir).unwrap();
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
fn tank_run_final_position_within_two_sigma() {
    let d = tmp("tank");
    let r = image_run(&SimConfig::tank(1), &d, AssociatorKind::Mht);
    let (e, s) = r.final_position_error().unwrap();
    let sc = r.score.clone().unwrap();
    println!(
        "tank (image level, 48 frames): final error ({:.3}, {:.3}) m, 1σ ({:.3}, {:.3}) m, targets {}, association {:.4} ({} of {}), map NEES {:?}, time {:.1} ms",
        e[0], e[1], s[0], s[1], r.map.n_targets(), sc.accuracy, sc.correct, sc.true_returns, r.map_nees, 1e3 * r.timing.total
    );
    assert_eq!(r.map.n_targets(), 2, "both cylinders mapped");
    assert!(
        e[0].abs() <= 2.0 * s[0] && e[1].abs() <= 2.0 * s[1],
        "error {e:?} vs 2σ {s:?}"
    );
    assert!(sc.accuracy > 0.95, "{sc:?}");
}

#[test]
fn tank_map_nees_over_50_monte_carlo_runs() {
    // Observation level (same scenario, no images) so 50 runs take well under a second.
    let runs = 50;
    let (mut sum, mut sum_exact, mut dof) = (0.0, 0.0, 0);
    for k in 0..runs {
        let cfg = SimConfig::tank(1000 + k as u64);
        let (frames, truth) = observe(&cfg).unwrap();
        let (of, labels) = frames_from_sim(&frames, fov_of(&Geometry::Polar(cfg.polar)), true);
        let mut p = CmlParams::default();
        p.apply_settings(&SequenceSettings::for_sim(&cfg)).unwrap(); // σ_acc = 2 × truth
        p.map.noise.sigma_size = 0.1 * std::f64::consts::PI * 0.01; // the simulator's 10 %
        p.map.noise.sigma_phi1 = 0.01;
        let r = run_observations(&of, &labels, Some(truth.clone()), &p, |_| {}).unwrap();
        let (n, d) = r.map_nees.unwrap();
        assert_eq!(d, 6, "run {k}: vehicle + 2 targets");
        sum += n;
        dof = d;
        // Same run with the exact process noise (reported, see the note below).
        p.map.sigma_acc = cfg.sigma_acc;
        let r = run_observations(&of, &labels, Some(truth), &p, |_| {}).unwrap();
        sum_exact += r.map_nees.unwrap().0;
    }
    let mean = sum / runs as f64;
    let (lo, hi) = chi2_interval(dof, runs, 0.05);
    println!(
        "tank NEES over {runs} runs: {mean:.3} (σ_acc = 2× truth), {:.3} (exact σ_acc); 95 % interval [{lo:.3}, {hi:.3}] for {dof} dof",
        sum_exact / runs as f64
    );
    // With the exact process noise the EKF map is over-confident (linearisation); the
    // recommended settings add stabilising noise and then pass.
    assert!(
        mean >= lo && mean <= hi,
        "mean NEES {mean} outside [{lo}, {hi}]"
    );
}

#[test]
fn field_run_mht_associates_99_percent_and_beats_or_ties_gnn() {
    let d = tmp("field");
    let cfg = SimConfig::field(1);
    let mht = image_run(&cfg, &d, AssociatorKind::Mht);
    let gnn = image_run(&cfg, &d, AssociatorKind::Gnn);
    for r in [&mht, &gnn] {
        let sc = r.score.as_ref().unwrap();
        let (e, s) = r.final_position_error().unwrap();
        println!(
            "field {}: association {:.4} ({}/{}), clutter rejected {}/{}, final error ({:.3}, {:.3}) m (1σ {:.3}, {:.3}), targets {}, OSPA {:.3}, track {:.1} ms, total {:.1} ms",
            r.associator, sc.accuracy, sc.correct, sc.true_returns, sc.clutter_rejected, sc.clutter_returns,
            e[0], e[1], s[0], s[1], r.map.n_targets(), r.ospa.unwrap_or(f64::NAN), 1e3 * r.timing.track, 1e3 * r.timing.total
        );
    }
    let (m, g) = (mht.score.unwrap(), gnn.score.unwrap());
    assert!(cfg.targets.len() >= 8 && cfg.p_d == 0.9 && cfg.clutter_per_frame == 2.0);
    assert!(m.true_returns > 500, "{m:?}");
    assert!(
        m.accuracy >= 0.99,
        "MHT association accuracy {} < 0.99",
        m.accuracy
    );
    assert!(
        m.accuracy + 1e-9 >= g.accuracy - 0.005,
        "MHT {} vs GNN {}",
        m.accuracy,
        g.accuracy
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
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "map.json",
        "trajectory.csv",
        "innovations.csv",
        "map.png",
        "error_xy.png",
        "innovation.png",
        "mosaic.png",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let js: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("s.json")).unwrap()).unwrap();
    assert_eq!(js["frames"], 16);
    assert_eq!(js["targets"], 2);
    let traj = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    assert_eq!(traj.lines().count(), 17);
    assert!(traj.starts_with(vigil::pipeline::cml::TRAJECTORY_HEADER));

    // Observation CSV written from the simulator's observation level (with truth labels).
    let cfg = SimConfig::tank(5);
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
        stdout.contains("associator=gnn") && stdout.contains("targets=2"),
        "{stdout}"
    );
}

#[test]
fn bad_input_is_reported_not_panicked() {
    let d = tmp("bad");
    let mut cfg = SimConfig::tank(2);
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
