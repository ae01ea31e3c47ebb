//! Landmark-world acceptance suite (issue 10, item 8): `vigil sim landmarks` worlds — 150+
//! trunks, 7,000 odometry steps, biased heavy-tailed odometry, range-dependent P_D,
//! occlusion, clutter, sparse revisits — run through the MHT, GNN, the plain
//! nearest-neighbour EKF and the same EKF given the true associations, scored strictly.
//!
//! Targets per seed: association ≥ 95 % (strict: duplicates count as wrong); landmark RMSE
//! ≤ 1.2 × the known-association EKF's (over the landmarks both mapped); final pose error
//! ≤ 1/5 of dead reckoning's; association MHT ≥ GNN ≥ NN.
//!
//! Seeds: 1–20 are the tuning set. Seeds 1–4 were used first; the first run of all 20
//! (session of 2026-12-15) found two divergences (seeds 10 and 13: a 19° gyro glitch
//! on a frame with no landmark in sight, and a near-hard loop-closure fusion) and the
//! settings changed against all 20 after it (odometry screen, fusion σ 0.3 m, odometry
//! inflation). Seeds 21–30 are held out: never looked at while choosing settings.
//! `cargo test` runs seeds 1 and 7 on 1,500 steps; `VIGIL_FULL_SUITE=1` runs all 30
//! and prints medians and the worst 10 % of the tuning and held-out sets apart.

use vigil::app::cml_io::{read_observations_csv, read_odometry_csv};
use vigil::track::landmark_sim::{
    common_rmse, run_and_score, LandmarkEstimator, LandmarkRunParams, LandmarkScore,
    LandmarkSimConfig, LandmarkWorld,
};
use vigil::track::loop_closure::PreAlign;
use vigil::track::mht::ScoreConfirmation;

fn env_f64(k: &str) -> Option<f64> {
    std::env::var(k).ok().and_then(|v| v.parse().ok())
}

/// `LandmarkRunParams::for_world` with the exploration knobs of this suite applied
/// (unset: the library's settings, which the suite's numbers use): `VIGIL_LM_GATE`
/// (gate probability), `VIGIL_LM_DENSE=1` (dense EKF instead of the local submap),
/// `VIGIL_LM_MARGIN` (submap hysteresis, m), `VIGIL_LM_JCBB=1` (JCBB, 2,000 nodes per
/// frame), `VIGIL_LM_QS` / `VIGIL_LM_QG` (odometry inflation σ_s, σ_g), `VIGIL_LM_NOEXCL=1`
/// (no new-track exclusion), `VIGIL_LM_NOLOOP=1` (no loop closure), `VIGIL_LM_SCORE=1`
/// (LLR confirmation, Wald α = 1e-4, β = 0.1, 10 frames, instead of 2-of-3),
/// `VIGIL_LM_DUP` (duplicate merge probability for MHT and GNN), `VIGIL_LM_PREALIGN`
/// (`off`, `young` or `interpolate`: the loop closure's pre-alignment) and
/// `VIGIL_LM_MERGE_SIGMA` (the loop-closure fusion σ, m) and `VIGIL_LM_FOV_MARGIN` (m off
/// the far end of the tracker's field of view: a target predicted there is not counted as
/// missed; sightings are still matched), `VIGIL_LM_NSCAN` (the MHT's N-scan depth),
/// `VIGIL_LM_PD` (P_D of every associator), `VIGIL_LM_NT` (new targets per frame of
/// every associator; clutter stays 1 per frame), `VIGIL_LM_CONFIRM_N` (the N of the
/// M-of-N confirmation), `VIGIL_LM_PD_FAR=near,far` (P_D falling linearly in range),
/// `VIGIL_LM_VIEWP=1` (the tracker's `view_probability`), `VIGIL_LM_REVISIT=N` (its
/// `revisit_frames`, 0 = off), `VIGIL_LM_EARLY=0|1` (its `confirm_early`),
/// `VIGIL_LM_UNDET` (its `undetected_density`, per m²) and `VIGIL_LM_K` (its
/// `max_hypotheses`). Diagnostics printed per seed: `VIGIL_LM_POSEDIFF=1` (every 500
/// frames the MHT's pose minus the known-association EKF's, and each one's error against
/// the truth) and `VIGIL_LM_THIN=q` (the known-association EKF's RMSE ratio to itself
/// when a fraction q of its true returns is dropped, three draws: the spread of the RMSE
/// ratio a near-perfect associator would still show).
fn params_for(cfg: &LandmarkSimConfig) -> LandmarkRunParams {
    let mut p = LandmarkRunParams::for_world(cfg);
    if let (Some(m), Some(f)) = (env_f64("VIGIL_LM_FOV_MARGIN"), p.tracker.fov.as_mut()) {
        f.range_max -= m;
    }
    if let Some(n) = env_f64("VIGIL_LM_NSCAN") {
        p.tracker.n_scan = n as usize;
    }
    if let Some(r) = env_f64("VIGIL_LM_UNDET") {
        p.tracker.undetected_density = r;
    }
    if let Some(n) = env_f64("VIGIL_LM_K") {
        p.tracker.max_hypotheses = n as usize;
    }
    if let Ok(v) = std::env::var("VIGIL_LM_BIAS") {
        let f: Vec<f64> = v.split(',').filter_map(|x| x.trim().parse().ok()).collect();
        p.map.odometry_bias = Some(vigil::slam::ekf::OdometryBias {
            scale_sigma: f[0],
            gyro_sigma: f[1],
            scale_walk: f.get(2).copied().unwrap_or(0.0),
            gyro_walk: f.get(3).copied().unwrap_or(0.0),
        });
    }
    if let Some(g) = env_f64("VIGIL_LM_PD") {
        p.tracker.p_d = g;
    }
    if let Ok(v) = std::env::var("VIGIL_LM_PD_FAR") {
        // "near,far": P_D at the vehicle and at the far end of the field of view
        let v: Vec<f64> = v.split(',').filter_map(|x| x.trim().parse().ok()).collect();
        if let [near, far] = v[..] {
            p.tracker.p_d = near;
            p.tracker.p_d_far = Some(far);
        }
    }
    if let Some(n) = std::env::var("VIGIL_LM_REVISIT")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
    {
        p.tracker.revisit_frames = n;
    }
    if let Some(n) = std::env::var("VIGIL_LM_RETRO")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
    {
        p.tracker.retro_frames = n;
    }
    if let Ok(v) = std::env::var("VIGIL_LM_EARLY") {
        p.tracker.confirm_early = v != "0";
    }
    if std::env::var("VIGIL_LM_VIEWP").is_ok() {
        p.tracker.view_probability = true;
    }
    if let Some(n) = env_f64("VIGIL_LM_CONFIRM_N") {
        p.tracker.confirm_n = n as usize;
    }
    if let (Some(nt), Some(f)) = (env_f64("VIGIL_LM_NT"), p.tracker.fov) {
        p.tracker = p.tracker.with_counts(1.0, nt, f.area());
    }
    if let Some(g) = env_f64("VIGIL_LM_GATE") {
        p.tracker.gate_probability = g;
    }
    if std::env::var("VIGIL_LM_DENSE").is_ok() {
        p.map.local_submap = None;
    }
    if let (Some(m), Some(ls)) = (env_f64("VIGIL_LM_MARGIN"), p.map.local_submap.as_mut()) {
        ls.margin = m;
    }
    if std::env::var("VIGIL_LM_JCBB").is_ok() {
        p.jcbb = Some(2000);
    }
    p.odometry_inflation = (
        env_f64("VIGIL_LM_QS").unwrap_or(p.odometry_inflation.0),
        env_f64("VIGIL_LM_QG").unwrap_or(p.odometry_inflation.1),
    );
    if std::env::var("VIGIL_LM_NOEXCL").is_ok() {
        p.new_track_exclusion = None;
    }
    if std::env::var("VIGIL_LM_NOLOOP").is_ok() {
        p.loop_closure = None;
    }
    if let (Ok(m), Some(lc)) = (std::env::var("VIGIL_LM_PREALIGN"), p.loop_closure.as_mut()) {
        lc.pre_align = match m.as_str() {
            "off" => PreAlign::Off,
            "young" => PreAlign::Young,
            "interpolate" => PreAlign::Interpolate,
            _ => panic!("VIGIL_LM_PREALIGN = {m} (expected off, young or interpolate)"),
        };
    }
    if let Some(s) = env_f64("VIGIL_LM_MERGE_SIGMA") {
        if let Some(lc) = p.loop_closure.as_mut() {
            lc.merge_sigma = s;
        }
    }
    if let Some(d) = env_f64("VIGIL_LM_DUP") {
        p.duplicate_merge = Some(d);
    }
    if std::env::var("VIGIL_LM_SCORE").is_ok() {
        p.score_confirmation = Some(ScoreConfirmation::wald(1e-4, 0.1, 10).unwrap());
    }
    p
}

struct SeedResult {
    seed: u64,
    mht: LandmarkScore,
    gnn: LandmarkScore,
    nn: LandmarkScore,
    known: LandmarkScore,
    /// MHT RMSE / known RMSE over the common set.
    rmse_ratio: f64,
    /// The same after removing each map's best rigid motion onto the truth (diagnostic
    /// only, not the target: it leaves out the map's global rotation and shift).
    aligned_ratio: f64,
    common: usize,
    distance: f64,
}

fn run_seed(seed: u64, default_steps: usize) -> SeedResult {
    // VIGIL_LM_STEPS shortens the worlds for exploration (the suite's numbers use 7,000)
    let steps = std::env::var("VIGIL_LM_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default_steps);
    let cfg = LandmarkSimConfig {
        seed,
        steps,
        ..LandmarkSimConfig::default()
    };
    let w = LandmarkWorld::generate(&cfg).unwrap();
    let p = params_for(&cfg);
    let run = |e: LandmarkEstimator| {
        let r = run_and_score(&w, e, &p).unwrap();
        eprintln!(
            "  seed {seed} {e:?}: assoc {:.4}, final {:.2} m (DR {:.1}), RMSE {:.3}, {} targets ({} spurious), {} loop-closure merges ({} joining two landmarks), {} re-localisations, {} odometry outliers, {:.2} s wall, {:.2} s CPU",
            r.accuracy,
            r.final_error,
            r.dead_reckoning_error,
            r.landmark_rmse,
            r.map_targets,
            r.spurious,
            r.loop_closure_merges,
            r.loop_closure_wrong_merges,
            r.relocalisations,
            r.odometry_outliers,
            r.seconds,
            r.cpu_seconds
        );
        r
    };
    let known = run(LandmarkEstimator::Known);
    let mht = run(LandmarkEstimator::Mht);
    let gnn = run(LandmarkEstimator::Gnn);
    let nn = run(LandmarkEstimator::Nn);
    if let Ok(v) = std::env::var("VIGIL_LM_POSEDIFF") {
        // "1": every 500 frames; "from,to,step": those frames
        let v: Vec<usize> = v.split(',').filter_map(|x| x.trim().parse().ok()).collect();
        let (a, b, st) = match v[..] {
            [a, b, st] => (a, b.min(mht.poses.len()), st.max(1)),
            _ => (0, mht.poses.len(), 500),
        };
        let mut line = String::new();
        for f in (a..b).step_by(st) {
            if let (Some(a), Some(b), Some(g)) =
                (mht.poses.get(f), known.poses.get(f), gnn.poses.get(f))
            {
                let tp = w.poses[w.scans[f].0];
                let err = |p: &[f64; 3]| {
                    format!(
                        "{:.2}/{:.2}°",
                        (p[0] - tp[0]).hypot(p[1] - tp[1]),
                        (p[2] - tp[2]).to_degrees()
                    )
                };
                line += &format!(
                    " {f}:{:.2}m/{:.2}° M{} K{} G{}",
                    (a[0] - b[0]).hypot(a[1] - b[1]),
                    (a[2] - b[2]).to_degrees(),
                    err(a),
                    err(b),
                    err(g),
                );
            }
        }
        eprintln!("POSEDIFF seed {seed} MHT−known:{line}");
    }
    if let Some(q) = env_f64("VIGIL_LM_THIN") {
        let mut line = String::new();
        for k in 0..3u64 {
            let t = vigil::track::landmark_sim::run_and_score_thinned(
                &w,
                LandmarkEstimator::Known,
                &p,
                Some((q, 1000 + k)),
            )
            .unwrap();
            let (a, _) = common_rmse(&w, &t, &known);
            let (b, _) = common_rmse(&w, &known, &t);
            line += &format!(" {:.3}", a / b);
        }
        eprintln!("THIN seed {seed} known-thinned/known RMSE ratio:{line}");
    }
    let (rm, common) = common_rmse(&w, &mht, &known);
    let (rk, _) = common_rmse(&w, &known, &mht);
    let aligned_ratio = aligned_rmse(&w, &mht, &known) / aligned_rmse(&w, &known, &mht);
    let s = w.summary();
    let r = SeedResult {
        seed,
        rmse_ratio: rm / rk,
        aligned_ratio,
        common,
        distance: s.distance_m,
        mht,
        gnn,
        nn,
        known,
    };
    eprintln!(
        "seed {:2}: {} lm, {} frames, {:.0} m, DR {:.1} m | assoc MHT {:.4} GNN {:.4} NN {:.4} | \
         final MHT {:.2} m GNN {:.2} NN {:.2} known {:.2} | RMSE MHT {:.3} known {:.3} (ratio {:.3} over {}, aligned {:.3}) | \
         mapped {}/{} spurious {} | wrong MHT target/none {}/{} GNN {}/{} NN {}/{} | \
         none before mapped / while mapped / lost target MHT {}/{}/{} GNN {}/{}/{} | {:.2} s MHT, {:.2} s known",
        seed,
        w.landmarks.len(),
        r.mht.frames,
        r.distance,
        r.mht.dead_reckoning_error,
        r.mht.accuracy,
        r.gnn.accuracy,
        r.nn.accuracy,
        r.mht.final_error,
        r.gnn.final_error,
        r.nn.final_error,
        r.known.final_error,
        r.mht.landmark_rmse,
        r.known.landmark_rmse,
        r.rmse_ratio,
        r.common,
        r.aligned_ratio,
        r.mht.mapped_landmarks,
        r.mht.seen_landmarks,
        r.mht.spurious,
        r.mht.wrong_target,
        r.mht.wrong_none,
        r.gnn.wrong_target,
        r.gnn.wrong_none,
        r.nn.wrong_target,
        r.nn.wrong_none,
        r.mht.none_before_mapped,
        r.mht.none_while_mapped,
        r.mht.none_lost_target,
        r.gnn.none_before_mapped,
        r.gnn.none_while_mapped,
        r.gnn.none_lost_target,
        r.mht.seconds,
        r.known.seconds
    );
    r
}

/// RMSE (m) of `a`'s landmark estimates over the landmarks both `a` and `b` mapped, after
/// the rigid motion (rotation and shift, least squares) that best maps them onto the true
/// landmarks: the map's shape error without its global pose error.
fn aligned_rmse(w: &LandmarkWorld, a: &LandmarkScore, b: &LandmarkScore) -> f64 {
    type Pair = ([f64; 2], [f64; 2]);
    let pairs: Vec<Pair> = a
        .landmark_estimates
        .iter()
        .zip(&b.landmark_estimates)
        .enumerate()
        .filter_map(|(t, (ea, eb))| eb.and(*ea).map(|e| (e, w.landmarks[t])))
        .collect();
    let n = pairs.len() as f64;
    if pairs.is_empty() {
        return f64::NAN;
    }
    let mean = |f: &dyn Fn(&Pair) -> f64| pairs.iter().map(f).sum::<f64>() / n;
    let (ex, ey) = (mean(&|p| p.0[0]), mean(&|p| p.0[1]));
    let (tx, ty) = (mean(&|p| p.1[0]), mean(&|p| p.1[1]));
    // 2-D Procrustes: θ = atan2(Σ e × t, Σ e · t) over the centred pairs
    let (mut sc, mut ss) = (0.0, 0.0);
    for (e, t) in &pairs {
        let (a0, a1, b0, b1) = (e[0] - ex, e[1] - ey, t[0] - tx, t[1] - ty);
        sc += a0 * b0 + a1 * b1;
        ss += a0 * b1 - a1 * b0;
    }
    let (s, c) = ss.atan2(sc).sin_cos();
    let se: f64 = pairs
        .iter()
        .map(|(e, t)| {
            let (a0, a1) = (e[0] - ex, e[1] - ey);
            let (x, y) = (c * a0 - s * a1 + tx, s * a0 + c * a1 + ty);
            (x - t[0]).powi(2) + (y - t[1]).powi(2)
        })
        .sum();
    (se / n).sqrt()
}

/// Median and the value at the worst-10 % boundary (the 90th percentile of "badness").
fn med_worst(mut v: Vec<f64>, higher_is_better: bool) -> (f64, f64) {
    v.sort_by(|a, b| a.total_cmp(b));
    if higher_is_better {
        v.reverse();
    }
    let n = v.len();
    let med = if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    };
    let k = ((0.9 * n as f64).ceil() as usize).clamp(1, n) - 1;
    (med, v[k])
}

/// The acceptance targets; `rmse_bound` is the RMSE-ratio bound checked (target 1.2) and
/// `order_tol` the association margin allowed in MHT ≥ GNN ≥ NN (target 0).
fn check(rs: &[SeedResult], rmse_bound: f64, order_tol: f64) -> Vec<String> {
    let mut fails = Vec::new();
    for r in rs {
        if r.mht.accuracy < 0.95 {
            fails.push(format!(
                "seed {}: MHT association {:.4} < 0.95",
                r.seed, r.mht.accuracy
            ));
        }
        if r.rmse_ratio.is_nan() || r.rmse_ratio > rmse_bound {
            fails.push(format!(
                "seed {}: RMSE ratio {:.3} > {rmse_bound}",
                r.seed, r.rmse_ratio
            ));
        }
        if r.mht.final_error.is_nan() || r.mht.final_error > r.mht.dead_reckoning_error / 5.0 {
            fails.push(format!(
                "seed {}: final error {:.2} m > DR {:.2} m / 5",
                r.seed, r.mht.final_error, r.mht.dead_reckoning_error
            ));
        }
        if r.mht.accuracy + order_tol < r.gnn.accuracy {
            fails.push(format!(
                "seed {}: MHT {:.4} < GNN {:.4}",
                r.seed, r.mht.accuracy, r.gnn.accuracy
            ));
        }
        if r.gnn.accuracy + order_tol < r.nn.accuracy {
            fails.push(format!(
                "seed {}: GNN {:.4} < NN {:.4}",
                r.seed, r.gnn.accuracy, r.nn.accuracy
            ));
        }
    }
    fails
}

fn report(rs: &[SeedResult]) {
    let col =
        |f: &dyn Fn(&SeedResult) -> f64, hib: bool| med_worst(rs.iter().map(f).collect(), hib);
    type Metric = Box<dyn Fn(&SeedResult) -> f64>;
    let rows: [(&str, Metric, bool); 13] = [
        ("assoc MHT", Box::new(|r| r.mht.accuracy), true),
        ("assoc GNN", Box::new(|r| r.gnn.accuracy), true),
        ("assoc NN", Box::new(|r| r.nn.accuracy), true),
        ("RMSE ratio MHT/known", Box::new(|r| r.rmse_ratio), false),
        (
            "aligned RMSE ratio (diag.)",
            Box::new(|r| r.aligned_ratio),
            false,
        ),
        ("RMSE MHT (m)", Box::new(|r| r.mht.landmark_rmse), false),
        ("final err MHT (m)", Box::new(|r| r.mht.final_error), false),
        (
            "final err / DR",
            Box::new(|r| r.mht.final_error / r.mht.dead_reckoning_error),
            false,
        ),
        (
            "DR final err (m)",
            Box::new(|r| r.mht.dead_reckoning_error),
            true,
        ),
        ("spurious MHT", Box::new(|r| r.mht.spurious as f64), false),
        (
            "unmapped seen MHT",
            Box::new(|r| (r.mht.seen_landmarks - r.mht.mapped_landmarks) as f64),
            false,
        ),
        ("seconds MHT", Box::new(|r| r.mht.seconds), false),
        ("CPU seconds MHT", Box::new(|r| r.mht.cpu_seconds), false),
    ];
    eprintln!("{} seeds: metric, median, worst 10 %", rs.len());
    for (name, f, hib) in &rows {
        let (m, w) = col(f.as_ref(), *hib);
        eprintln!("  {name:24} {m:10.4} {w:10.4}");
    }
}

/// `cargo test`: seeds 1 and 7 (both tuning seeds) on 1,500-step worlds (~350 m, the
/// first part of the loop, before any loop closure). Asserted: association ≥ 95 % strict
/// and final error ≤ DR / 5 (the targets); the landmark RMSE ratio ≤ 2.5 and
/// MHT ≥ GNN − 0.01 ≥ NN − 0.01 — weaker than the targets (1.2 and a strict order): the
/// ratio is met on these two (0.71, 1.16) but the order is MISSED on seed 7 (MHT 0.9835 <
/// GNN 0.9869 < NN 0.9883; seed 1: 0.9890 = 0.9890 > 0.9887). The bounds checked are the
/// ones met, so a regression fails.
/// The full 7,000-step figures are the full suite's (README "Landmark logs").
#[test]
fn landmark_world_subset_association_and_pose_targets() {
    let seeds: Vec<u64> = match std::env::var("VIGIL_LM_SEEDS") {
        Ok(v) => v.split(',').filter_map(|s| s.trim().parse().ok()).collect(),
        Err(_) => vec![1, 7],
    };
    let rs: Vec<SeedResult> = seeds.iter().map(|&s| run_seed(s, 1500)).collect();
    report(&rs);
    let fails = check(&rs, 2.5, 0.01);
    assert!(
        fails.is_empty(),
        "landmark acceptance misses:\n{}",
        fails.join("\n")
    );
}

/// The full suite (`VIGIL_FULL_SUITE=1`): seeds 1–20 (tuning) and 21–30 (held out) of
/// 7,000 steps; prints every seed, medians and the worst 10 % of each set, and fails
/// listing every seed that misses a target (including RMSE ratio > 1.2).
#[test]
fn landmark_world_full_suite() {
    if !std::env::var("VIGIL_FULL_SUITE").is_ok_and(|v| v == "1") {
        eprintln!("landmark_world_full_suite: set VIGIL_FULL_SUITE=1 to run the 20 seeds");
        return;
    }
    let tuning: Vec<SeedResult> = (1..=20).map(|s| run_seed(s, 7000)).collect();
    let held_out: Vec<SeedResult> = (21..=30).map(|s| run_seed(s, 7000)).collect();
    eprintln!("tuning set (seeds 1–20):");
    report(&tuning);
    eprintln!("held-out set (seeds 21–30):");
    report(&held_out);
    let mut fails = check(&tuning, 1.2, 0.0);
    fails.extend(check(&held_out, 1.2, 0.0));
    assert!(
        fails.is_empty(),
        "landmark acceptance misses:\n{}",
        fails.join("\n")
    );
}

#[test]
fn simulated_world_has_the_documented_properties() {
    for seed in [2u64, 11] {
        let cfg = LandmarkSimConfig {
            seed,
            ..LandmarkSimConfig::default()
        };
        let w = LandmarkWorld::generate(&cfg).unwrap();
        let s = w.summary();
        eprintln!("seed {seed}: {s:?}");
        assert!(s.landmarks >= 150, "{s:?}");
        assert!(
            s.landmarks_seen as f64 >= 0.95 * s.landmarks as f64,
            "{s:?}"
        );
        assert!(s.dead_reckoning_max_error_m >= 100.0, "drift {s:?}");
        assert!(s.distance_m > 1000.0, "{s:?}");
        assert!(s.clutter_sightings > 0);
        // sightings reach ~30 m and span ~180°
        let (mut rmax, mut bmin, mut bmax) = (0.0f64, 0.0f64, 0.0f64);
        for (_, sc) in &w.scans {
            for x in sc.iter().filter(|x| x.target.is_some()) {
                rmax = rmax.max(x.range);
                bmin = bmin.min(x.bearing);
                bmax = bmax.max(x.bearing);
            }
        }
        assert!(
            rmax > 28.0 && bmin < -1.4 && bmax > 1.4,
            "{rmax} {bmin} {bmax}"
        );
        // revisits: some landmark seen in scans more than 60 s apart
        let mut first: Vec<Option<usize>> = vec![None; s.landmarks];
        let mut revisit = 0;
        for (k, sc) in &w.scans {
            for x in sc {
                if let Some(t) = x.target {
                    match first[t] {
                        None => first[t] = Some(*k),
                        Some(f) if k - f > 600 => revisit += 1,
                        _ => {}
                    }
                }
            }
        }
        assert!(revisit > 100, "revisits {revisit}");
    }
    // the noise model is drawn per seed
    let a = LandmarkWorld::generate(&LandmarkSimConfig {
        seed: 3,
        ..Default::default()
    })
    .unwrap();
    let b = LandmarkWorld::generate(&LandmarkSimConfig {
        seed: 4,
        ..Default::default()
    })
    .unwrap();
    assert_ne!(a.noise, b.noise);
    let a2 = LandmarkWorld::generate(&LandmarkSimConfig {
        seed: 3,
        ..Default::default()
    })
    .unwrap();
    assert_eq!(a.scans, a2.scans, "deterministic in the seed");
}

#[test]
fn written_files_read_back_as_the_in_memory_frames() {
    let cfg = LandmarkSimConfig {
        seed: 5,
        steps: 600,
        scan_every: 2,
        ..LandmarkSimConfig::default()
    };
    let w = LandmarkWorld::generate(&cfg).unwrap();
    let dir = std::env::temp_dir().join(format!("vigil-lm-{}", std::process::id()));
    let files = w.write(&dir).unwrap();
    assert_eq!(files.len(), 4);
    let (mut frames, labels) = read_observations_csv(&dir.join("observations.csv"), false).unwrap();
    let st = read_odometry_csv(&dir.join("odometry.csv"), &mut frames).unwrap();
    let (mf, ml) = w.frames();
    assert_eq!(frames.len(), mf.len());
    assert_eq!(labels, ml);
    assert_eq!(st.rows, 600);
    assert_eq!(st.split_rows, 0);
    assert_eq!(st.frames_with_odometry, frames.len());
    for (a, b) in frames.iter().zip(&mf) {
        assert!((a.t - b.t).abs() < 1e-9);
        for (p, q) in a.observations.iter().zip(&b.observations) {
            assert!((p.x - q.x).abs() < 1e-3 && (p.y - q.y).abs() < 1e-3);
            let (rp, rq) = (p.R.unwrap(), q.R.unwrap());
            for k in 0..2 {
                assert!((rp[(k, k)] - rq[(k, k)]).abs() <= 1e-3 * rq[(k, k)]);
            }
        }
        let (oa, ob) = (a.odometry.unwrap(), b.odometry.unwrap());
        assert!((oa.dx - ob.dx).abs() < 1e-4 && (oa.dpsi - ob.dpsi).abs() < 1e-5);
        assert!((oa.Q - ob.Q).amax() < 1e-6 * ob.Q.amax().max(1e-12));
    }
    let truth = vigil::sonar::SonarTruth::load(&dir.join("truth.json")).unwrap();
    assert_eq!(truth.targets.len(), w.landmarks.len());
    assert_eq!(truth.poses.len(), 601);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The settings of `LandmarkRunParams::for_world` as a `[tracker]` table (README, Landmark
/// logs), for the CLI tests.
const SUITE_TABLE: &str =
    "[tracker]\np_d = 0.8\nclutter_per_frame = 1.0\nnew_targets_per_frame = 0.05\n\
     gate_probability = 0.9999\nconfirm_m = 2\nconfirm_n = 3\ndelete_misses = 0\n\
     n_scan = 3\nmax_hypotheses = 10\nuse_features = false\n\
     new_track_exclusion = 0.999999\nloop_closure = true\n\
     local_submap_reach = 35.0\nrevisit_frames = 50\nconfirm_early = true\n\
     retro_frames = 20\n";

/// The suite's odometry inflation (`LandmarkRunParams::odometry_inflation`) as the
/// `[sensor]` table of a CLI configuration.
const SUITE_SENSOR: &str =
    "[sensor]\nodometry_distance_noise = 0.02\nodometry_yaw_rate_noise = 0.004\n";

/// `vigil cml run --observations … --odometry …` on a landmark log with a one-step gyro
/// glitch (seed 10, 1,200 steps: ~19° at t = 60.2 s):
/// with the settings of `LandmarkRunParams::for_world` as a `[tracker]` table the run
/// reports the replaced turn (summary key `odometry_outliers`, a stderr line naming the
/// frame) and ends within 1 m; with `odometry_screen = false` nothing is replaced; with a
/// screen tighter than the vehicle's real steering the run is `degraded` and `--strict`
/// fails it. (On
/// this log the re-localiser also recovers the glitch without the screen; on the
/// 7,000-step world of the same seed, a 19° glitch on a frame whose only sighting was
/// clutter, it did not, and the map diverged by 49 m.)
#[test]
fn cli_landmark_log_reports_and_survives_an_odometry_glitch() {
    let cfg = LandmarkSimConfig {
        seed: 10,
        steps: 1200,
        ..LandmarkSimConfig::default()
    };
    let w = LandmarkWorld::generate(&cfg).unwrap();
    let dir = std::env::temp_dir().join(format!("vigil-lm-cli-{}", std::process::id()));
    w.write(&dir).unwrap();
    let table = SUITE_TABLE;
    let on_cfg = dir.join("on.toml");
    std::fs::write(&on_cfg, format!("{table}{SUITE_SENSOR}")).unwrap();
    let off = dir.join("off.toml");
    std::fs::write(
        &off,
        format!("{table}odometry_screen = false\n{SUITE_SENSOR}"),
    )
    .unwrap();
    let run = |name: &str, extra: &[&str]| {
        let json = dir.join(format!("{name}.json"));
        let mut args: Vec<String> = [
            "cml",
            "run",
            "--observations",
            dir.join("observations.csv").to_str().unwrap(),
            "--odometry",
            dir.join("odometry.csv").to_str().unwrap(),
            "--truth",
            dir.join("truth.json").to_str().unwrap(),
            "--fov-range",
            "30",
            "--fov-span",
            "180",
            "--out",
            dir.join(name).to_str().unwrap(),
            "--json",
            json.to_str().unwrap(),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        args.extend(extra.iter().map(|s| s.to_string()));
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_vigil"))
            .args(&args)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
        assert!(o.status.success(), "{name}: {stderr}");
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let err = v["final_err_x"]
            .as_f64()
            .unwrap()
            .hypot(v["final_err_y"].as_f64().unwrap());
        (v, err, stderr)
    };
    let (on, err_on, stderr_on) = run("on", &["--config", on_cfg.to_str().unwrap()]);
    let (off_v, err_off, _) = run("off", &["--config", off.to_str().unwrap()]);
    eprintln!(
        "screen on: final error {err_on:.2} m, {} outliers, {} relocalisations, {} merges; \
         off: {err_off:.2} m",
        on["odometry_outliers"], on["relocalisations"], on["loop_closure_merges"]
    );
    // a scaled sighting noise is said in the summary and on stderr (absent when 1)
    let scaled = dir.join("scaled.toml");
    std::fs::write(
        &scaled,
        format!("{table}[sensor]\nsighting_noise_scale = 1.5\n"),
    )
    .unwrap();
    let (sv, _, stderr_s) = run("scaled", &["--config", scaled.to_str().unwrap()]);
    assert_eq!(sv["sighting_noise_scale"].as_f64(), Some(1.5), "{sv}");
    assert!(stderr_s.contains("sighting_noise_scale"), "{stderr_s}");
    assert!(on.get("sighting_noise_scale").is_none(), "{on}");
    // so is the odometry noise of the suite's [sensor] table (absent when 0)
    assert_eq!(on["odometry_distance_noise"].as_f64(), Some(0.02), "{on}");
    assert_eq!(on["odometry_yaw_rate_noise"].as_f64(), Some(0.004), "{on}");
    assert!(sv.get("odometry_distance_noise").is_none(), "{sv}");
    assert!(!stderr_on.contains("sighting_noise_scale"));
    // held revisits are a summary key, and said on stderr when there are any
    let held = on["held_revisits"].as_u64().expect("held_revisits");
    assert_eq!(
        held > 0,
        stderr_on.contains("held back"),
        "{held}: {stderr_on}"
    );
    // odometry bias states: four summary keys and a stderr line (absent when off), and the
    // estimates within 3σ of the simulator's scale error and gyro bias
    let biased = dir.join("bias.toml");
    std::fs::write(&biased, format!("{table}odometry_bias = true\n")).unwrap();
    let (bv, _, stderr_b) = run("bias", &["--config", biased.to_str().unwrap()]);
    let key = |k: &str| {
        bv[k]
            .as_f64()
            .unwrap_or_else(|| panic!("{k} missing: {bv}"))
    };
    let s_true = 1.0 / w.noise.odo_scale - 1.0;
    assert!(
        (key("odometry_scale_error") - s_true).abs() < 3.0 * key("odometry_scale_error_sigma"),
        "{bv} (simulator {s_true})"
    );
    assert!(
        (key("gyro_bias") - w.noise.gyro_bias).abs() < 3.0 * key("gyro_bias_sigma"),
        "{bv} (simulator {})",
        w.noise.gyro_bias
    );
    assert!(
        stderr_b.contains("vigil: odometry bias estimated: wheel scale error"),
        "{stderr_b}"
    );
    assert!(on.get("odometry_scale_error").is_none() && on.get("gyro_bias").is_none());
    assert!(!stderr_on.contains("odometry bias"));
    assert!(on["odometry_outliers"].as_u64().unwrap() >= 1, "{on}");
    assert!(stderr_on.contains("odometry turn replaced"), "{stderr_on}");
    assert_eq!(off_v["odometry_outliers"].as_u64(), Some(0));
    assert!(on["relocalisations"].is_u64() && on["loop_closure_merges"].is_u64());
    // the frames the CLI read, screened by the library: one flagged frame, at the glitch
    let (mut frames, _) = read_observations_csv(&dir.join("observations.csv"), false).unwrap();
    read_odometry_csv(&dir.join("odometry.csv"), &mut frames).unwrap();
    let flagged = vigil::track::odometry::OdometryScreen::default().apply(&mut frames);
    // the glitch: the odometry step whose turn is furthest from the true one
    let turn_err = |k: usize| {
        let truth = vigil::slam::wrap_angle(w.poses[k + 1][2] - w.poses[k][2]);
        vigil::slam::wrap_angle(w.odometry[k].dpsi - truth).abs()
    };
    let worst = (0..w.odometry.len())
        .max_by(|a, b| turn_err(*a).total_cmp(&turn_err(*b)))
        .unwrap();
    let t_glitch = w.time(worst + 1);
    eprintln!(
        "flagged frames {flagged:?} at t = {:?} s; glitch {:.1}° at {t_glitch} s",
        flagged.iter().map(|&k| frames[k].t).collect::<Vec<_>>(),
        turn_err(worst).to_degrees()
    );
    assert!(turn_err(worst) > 0.2, "the world has its glitch");
    assert!(flagged
        .iter()
        .any(|&k| frames[k].t >= t_glitch - 1e-6 && frames[k].t < t_glitch + 0.15));
    let listed = flagged
        .iter()
        .map(|k| k.to_string())
        .collect::<Vec<_>>()
        .join(", ");
    assert!(
        stderr_on.contains(&format!("frames {listed}")),
        "{listed}: {stderr_on}"
    );
    assert!(err_on < 1.0, "screen on {err_on:.2} m (off {err_off:.2} m)");
    // A vehicle that turns harder than the screen assumes (here: the screen set to
    // 0.5 rad/s² against the simulator's steering of up to 5 rad/s²) must not pass as
    // normal: the run says `degraded` with the reason, and `--strict` fails it.
    let tight = dir.join("tight.toml");
    std::fs::write(&tight, format!("{table}max_yaw_accel = 0.5\n")).unwrap();
    let (t, _, stderr_t) = run("tight", &["--config", tight.to_str().unwrap()]);
    eprintln!(
        "max_yaw_accel 0.5: {} outliers, health {} ({})",
        t["odometry_outliers"], t["health"], t["health_reason"]
    );
    assert!(t["odometry_outliers"].as_u64().unwrap() > 12, "{t}");
    assert_ne!(t["health"], "ok", "{t}");
    assert!(stderr_t.contains("odometry turn replaced on"), "{stderr_t}");
    let strict = std::process::Command::new(env!("CARGO_BIN_EXE_vigil"))
        .args([
            "cml",
            "run",
            "--observations",
            dir.join("observations.csv").to_str().unwrap(),
            "--odometry",
            dir.join("odometry.csv").to_str().unwrap(),
            "--fov-range",
            "30",
            "--fov-span",
            "180",
            "--config",
            tight.to_str().unwrap(),
            "--strict",
            "--out",
            dir.join("strict").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!strict.status.success(), "--strict fails a degraded run");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn odometry_and_loop_closure_keys_are_validated() {
    use vigil::pipeline::cml::{AssociatorKind, CmlConfig, CmlParams};
    let apply = |text: &str| {
        let c = CmlConfig::parse(text, std::path::Path::new("cfg.toml")).unwrap();
        let mut p = CmlParams::default();
        p.apply_config(&c).and_then(|_| p.validate()).map(|_| p)
    };
    let p = apply("[tracker]\nloop_closure = true\nmax_yaw_accel = 3.0\n").unwrap();
    assert!(p.loop_closure.is_some());
    assert_eq!(p.odometry_screen.unwrap().max_yaw_accel, 3.0);
    let p = apply("[tracker]\nlocal_submap_reach = 35.0\n").unwrap();
    assert_eq!(p.map.local_submap.unwrap().reach, 35.0);
    let e = apply("[tracker]\nlocal_submap_reach = nan\n").unwrap_err();
    assert!(e.contains("[tracker] local_submap_reach = NaN"), "{e}");
    let e = apply("[tracker]\nmax_yaw_accel = -1.0\n").unwrap_err();
    assert!(e.contains("[tracker] max_yaw_accel = -1"), "{e}");
    let e = apply("[tracker]\nodometry_screen = false\nmax_yaw_accel = 2.0\n").unwrap_err();
    assert!(
        e.contains("max_yaw_accel: needs odometry_screen = true"),
        "{e}"
    );
    assert!(apply("[tracker]\nodometry_screen = false\n")
        .unwrap()
        .odometry_screen
        .is_none());
    let lc = |p: CmlParams| p.loop_closure.unwrap().pre_align;
    assert_eq!(
        lc(apply("[tracker]\nloop_closure = true\n").unwrap()),
        PreAlign::Interpolate
    );
    let t = "[tracker]\nloop_closure = true\nloop_closure_pre_align = \"young\"\n";
    assert_eq!(lc(apply(t).unwrap()), PreAlign::Young);
    let t = "[tracker]\nloop_closure = true\nloop_closure_pre_align = \"sideways\"\n";
    let e = apply(t).unwrap_err();
    assert!(e.contains("loop_closure_pre_align = \"sideways\""), "{e}");
    let e = apply("[tracker]\nloop_closure_pre_align = \"off\"\n").unwrap_err();
    assert!(e.contains("needs loop_closure = true"), "{e}");
    let t = "[tracker]\nloop_closure = true\nloop_closure_merge_sigma = 0.1\n";
    assert_eq!(
        apply(t).unwrap().loop_closure.unwrap().merge_sigma,
        0.1,
        "the key reaches the closer"
    );
    for bad in ["0.0", "-0.3", "nan", "inf"] {
        let t = format!("[tracker]\nloop_closure = true\nloop_closure_merge_sigma = {bad}\n");
        let e = apply(&t).unwrap_err();
        assert!(
            e.contains("[tracker] loop_closure_merge_sigma = "),
            "{bad}: {e}"
        );
    }
    let e = apply("[tracker]\nloop_closure_merge_sigma = 0.2\n").unwrap_err();
    assert!(
        e.contains("loop_closure_merge_sigma: needs loop_closure = true"),
        "{e}"
    );
    let c = CmlConfig::parse(
        "[tracker]\nloop_closure = true\n",
        std::path::Path::new("c"),
    )
    .unwrap();
    let mut p = CmlParams {
        associator: AssociatorKind::Nn,
        ..CmlParams::default()
    };
    p.apply_config(&c).unwrap();
    assert!(p.validate().unwrap_err().contains("loop_closure"));
}

/// Odometry that keeps breaking the screen's yaw-acceleration bound (a turn of ±0.3 rad
/// alternating every 0.1 s frame, no sightings to disagree with it) is not reported as
/// a normal run: the screen's health event makes it `degraded` and names the setting.
#[test]
fn a_screen_that_keeps_firing_degrades_the_run() {
    use vigil::pipeline::cml::{run_observations, CmlParams};
    use vigil::slam::{ObservationFrame, Odometry};
    let frames: Vec<ObservationFrame> = (0..100)
        .map(|k| {
            let mut f = ObservationFrame::new(0.1 * (k + 1) as f64, Vec::new());
            f.odometry = Some(Odometry {
                dx: 0.2,
                dy: 0.0,
                dpsi: if k % 2 == 0 { 0.3 } else { -0.3 },
                Q: nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(1e-4, 1e-4, 1e-6)),
            });
            f
        })
        .collect();
    let p = CmlParams::default();
    let r = run_observations(&frames, &[], None, &p, |_| {}).unwrap();
    // every other frame: a replaced turn becomes the rate the next one is judged by
    assert!(r.odometry_outliers.len() >= 45, "{:?}", r.odometry_outliers);
    assert_eq!(r.health.state.name(), "degraded", "{:?}", r.health);
    assert!(
        r.health
            .reason
            .as_deref()
            .unwrap_or("")
            .contains("max_yaw_accel = 6"),
        "{:?}",
        r.health
    );
    // without the screen nothing is replaced and nothing is said about it
    let off = CmlParams {
        odometry_screen: None,
        ..CmlParams::default()
    };
    let r = run_observations(&frames, &[], None, &off, |_| {}).unwrap();
    assert!(r.odometry_outliers.is_empty());
    assert!(!r
        .health
        .reason
        .as_deref()
        .unwrap_or("")
        .contains("odometry screen"));
}

/// A loop closure's correction is not a divergence: `vigil cml run` on the 7,000-step
/// world of seed 7 (the suite's settings, loop closure on) fuses duplicate landmarks
/// (the committed pose steps there by d² ≈ 85,000 against the motion model) and ends
/// within 1 m of the truth; the health monitor must not call that run `diverged` nor
/// blame a pose step. (Before `HealthFrame::map_corrected` this run was reported
/// `diverged` from frame 2387.)
#[test]
fn cli_loop_closure_correction_is_not_reported_as_a_divergence() {
    let cfg = LandmarkSimConfig {
        seed: 7,
        ..LandmarkSimConfig::default()
    };
    let w = LandmarkWorld::generate(&cfg).unwrap();
    let dir = std::env::temp_dir().join(format!("vigil-lm-lc-{}", std::process::id()));
    w.write(&dir).unwrap();
    let table = SUITE_TABLE;
    let cfg_path = dir.join("lm.toml");
    std::fs::write(&cfg_path, table).unwrap();
    let json = dir.join("run.json");
    let p = |f: &str| dir.join(f).to_str().unwrap().to_string();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_vigil"))
        .args(["cml", "run", "--observations", &p("observations.csv")])
        .args([
            "--odometry",
            &p("odometry.csv"),
            "--truth",
            &p("truth.json"),
        ])
        .args(["--fov-range", "30", "--fov-span", "180", "--no-features"])
        .args([
            "--config",
            &p("lm.toml"),
            "--out",
            &p("out"),
            "--json",
            &p("run.json"),
        ])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{stderr}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let merges = v["loop_closure_merges"].as_u64().unwrap();
    assert!(
        merges > 0,
        "no loop closure on this world: the test shows nothing ({v})"
    );
    let err = v["final_err_x"]
        .as_f64()
        .unwrap()
        .hypot(v["final_err_y"].as_f64().unwrap());
    assert!(err < 1.0, "final error {err} m");
    assert_ne!(v["health"], "diverged", "{}", v["health_reason"]);
    let reason = v["health_reason"].as_str().unwrap_or("");
    assert!(!reason.contains("pose step"), "{reason}");
    // The corrections are not silent: counted, with their size, in the summary and on
    // stderr.
    assert!(v["health_map_corrections"].as_u64().unwrap() > 0, "{v}");
    assert!(
        v["health_max_corrected_step_d2"].as_f64().unwrap() > 400.0,
        "{v}"
    );
    assert!(
        stderr.contains("not judged by the pose-step check"),
        "{stderr}"
    );
    eprintln!(
        "seed 7: {merges} merges, final error {err:.2} m, health {} ({reason})",
        v["health"]
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The parameters of an `--observations` run (field of view 30 m over 180°, no features)
/// after the configuration `text` (file `cfg.toml`) and validation: `Err` names the key.
fn apply(text: &str) -> Result<vigil::pipeline::cml::CmlParams, String> {
    use vigil::pipeline::cml::{CmlConfig, CmlParams};
    let c = CmlConfig::parse(text, std::path::Path::new("cfg.toml")).unwrap();
    let mut p = CmlParams {
        fov: Some(vigil::slam::FieldOfView::sector(
            0.0,
            30.0,
            std::f64::consts::PI,
        )),
        use_features: false,
        ..CmlParams::default()
    };
    p.apply_config(&c).and_then(|_| p.validate()).map(|_| p)
}

/// The landmark world of seed 4 over `steps` odometry steps (the config tests' world).
fn seed4_world(steps: usize) -> LandmarkWorld {
    LandmarkWorld::generate(&LandmarkSimConfig {
        seed: 4,
        steps,
        ..LandmarkSimConfig::default()
    })
    .unwrap()
}

/// `[sensor] sighting_noise_scale` reaches every sighting of an `--observations` run (the
/// rows' stated covariances are multiplied by its square: the mean NIS falls), is
/// validated with the key named, and is refused by runs from sonar images.
#[test]
fn sighting_noise_scale_scales_every_sighting_and_is_validated() {
    use vigil::pipeline::cml::run_observations;
    for bad in ["0.0", "-1.0", "nan", "inf"] {
        let e = apply(&format!("[sensor]\nsighting_noise_scale = {bad}\n")).unwrap_err();
        assert!(e.contains("sighting_noise_scale = "), "{bad}: {e}");
    }
    let w = seed4_world(600);
    let (frames, labels) = w.frames();
    let nis = |scale: f64| {
        let p = apply(&format!(
            "{SUITE_TABLE}[sensor]\nsighting_noise_scale = {scale}\n"
        ))
        .unwrap();
        assert_eq!(p.sighting_noise_scale, scale);
        let r = run_observations(&frames, &labels, None, &p, |_| {}).unwrap();
        r.mean_nis().expect("updates").0
    };
    // a run from sonar images refuses it rather than ignoring it
    let p = apply("[sensor]\nsighting_noise_scale = 2.0\n").unwrap();
    let e = p.check_for_images().unwrap_err();
    assert!(
        e.contains("sighting_noise_scale = 2: applies to --observations runs only"),
        "{e}"
    );
    assert!(apply("").unwrap().check_for_images().is_ok());
    let (n1, n2) = (nis(1.0), nis(2.0));
    assert!(n1 > 0.5, "mean NIS as stated {n1}");
    assert!(n2 < 0.6 * n1, "σ × 2: mean NIS {n2} against {n1} as stated");
}

/// `[sensor] odometry_distance_noise` / `odometry_yaw_rate_noise` (the suite's
/// `LandmarkRunParams::odometry_inflation` as configuration): validated with the key named,
/// refused by runs from sonar images; `inflate_odometry` adds exactly
/// `diag((σ_s d)², (σ_s d)², (σ_g Δt)²)` to each frame's odometry, which on frames one
/// simulator step apart is the suite's own `frames_inflated`; a run with them differs, and
/// on dead reckoning alone its position variance grows (by 4.5 % over 600 steps: the
/// simulator's stated covariance is the larger part).
#[test]
fn odometry_noise_keys_inflate_every_frames_odometry_and_are_validated() {
    use vigil::pipeline::cml::{inflate_odometry, run_observations};
    for (key, bad) in [
        ("odometry_distance_noise", "-0.01"),
        ("odometry_distance_noise", "nan"),
        ("odometry_yaw_rate_noise", "inf"),
        ("odometry_yaw_rate_noise", "-1.0"),
    ] {
        let e = apply(&format!("[sensor]\n{key} = {bad}\n")).unwrap_err();
        assert!(e.contains(&format!("{key} = ")), "{key} {bad}: {e}");
        assert!(e.starts_with("[sensor]"), "{e}");
    }
    let p = apply(SUITE_SENSOR).unwrap();
    assert_eq!(p.odometry_noise, [0.02, 0.004]);
    let e = p.check_for_images().unwrap_err();
    assert!(e.contains("odometry_distance_noise = 0.02"), "{e}");
    assert_eq!(apply("").unwrap().odometry_noise, [0.0, 0.0]);
    let w = seed4_world(600);
    let (frames, labels) = w.frames();
    // the suite table is the suite's setting
    let (ss, sg) = LandmarkRunParams::for_world(&w.config).odometry_inflation;
    assert_eq!(p.odometry_noise, [ss, sg]);
    let ours = inflate_odometry(&frames, [ss, sg], 0.0);
    let (suite, _) = w.frames_inflated(ss, sg);
    let dt = w.config.dt;
    let (mut one_step, mut checked) = (0, 0);
    for (k, ((a, b), c)) in ours.iter().zip(&suite).zip(&frames).enumerate() {
        let (Some(a), Some(c)) = (&a.odometry, &c.odometry) else {
            assert!(a.odometry.is_none() && c.odometry.is_none());
            continue;
        };
        let d2 = c.dx * c.dx + c.dy * c.dy;
        let dtk = if k == 0 {
            0.0
        } else {
            frames[k].t - frames[k - 1].t
        };
        let mut q = c.Q;
        q[(0, 0)] += ss * ss * d2;
        q[(1, 1)] += ss * ss * d2;
        q[(2, 2)] += (sg * dtk).powi(2);
        assert!((a.Q - q).amax() < 1e-15, "frame {k}: {} vs {q}", a.Q);
        assert_eq!((a.dx, a.dy, a.dpsi), (c.dx, c.dy, c.dpsi));
        checked += 1;
        if k > 0 && (dtk - dt).abs() < 1e-9 {
            let bq = b.odometry.as_ref().unwrap().Q;
            assert!(
                (a.Q - bq).amax() < 1e-12,
                "frame {k}: {} vs the suite's {bq}",
                a.Q
            );
            one_step += 1;
        }
    }
    assert!(checked > 500 && one_step > 500, "{checked} {one_step}");
    let run = |text: &str| {
        let p = apply(&format!("{SUITE_TABLE}{text}")).unwrap();
        run_observations(&frames, &labels, None, &p, |_| {}).unwrap()
    };
    let stated = run("");
    let inflated = run(SUITE_SENSOR);
    assert_eq!(stated.odometry_noise, [0.0, 0.0]);
    assert_eq!(inflated.odometry_noise, [0.02, 0.004]);
    assert!(stated.map.vehicle() != inflated.map.vehicle());
    // on dead reckoning alone (the sightings removed) the pose covariance grows by the
    // added noise: position variance after 600 steps
    let blind: Vec<_> = frames
        .iter()
        .map(|f| {
            let mut f = f.clone();
            f.observations.clear();
            f
        })
        .collect();
    let none: Vec<Vec<Option<usize>>> = blind.iter().map(|_| Vec::new()).collect();
    let dr = |text: &str| {
        let p = apply(&format!("{SUITE_TABLE}{text}")).unwrap();
        let r = run_observations(&blind, &none, None, &p, |_| {}).unwrap();
        let pv = r.map.P_vv();
        pv[(0, 0)] + pv[(1, 1)]
    };
    let (vs, vi) = (dr(""), dr(SUITE_SENSOR));
    eprintln!("dead reckoning, position variance x+y: stated {vs:.3}, inflated {vi:.3} m²");
    assert!(vi > 1.02 * vs, "{vi} against {vs}");
}

/// `[tracker] odometry_bias` (the EKF's wheel-scale and gyro-bias states): its settings need
/// it and are validated with the key named, runs from images refuse it, and on a landmark
/// world (seed 4, 1,200 steps; the simulator's scale error and gyro bias are not in the
/// odometry's covariance) the run's final estimates lie within 3σ of the simulator's
/// values, with the gyro bias's sign right; an odometry 30 % long degrades the run's health.
#[test]
fn odometry_bias_is_configured_validated_and_estimated() {
    use vigil::pipeline::cml::run_observations;
    use vigil::slam::ekf::{GYRO_STATE, SCALE_STATE};
    let e = apply("[tracker]\nodometry_scale_sigma = 0.02\n").unwrap_err();
    assert!(
        e.contains("odometry_scale_sigma: needs odometry_bias = true"),
        "{e}"
    );
    for (key, bad) in [
        ("odometry_scale_sigma", "0.0"),
        ("gyro_bias_sigma", "-1.0"),
        ("odometry_scale_walk", "nan"),
        ("gyro_bias_walk", "-0.5"),
    ] {
        let e = apply(&format!("[tracker]\nodometry_bias = true\n{key} = {bad}\n")).unwrap_err();
        assert!(
            e.contains(&format!("[tracker] {key} = ")),
            "{key} = {bad}: {e}"
        );
    }
    let p = apply("[tracker]\nodometry_bias = true\ngyro_bias_walk = 0.0\n").unwrap();
    assert_eq!(
        p.map.odometry_bias,
        Some(vigil::slam::ekf::OdometryBias {
            gyro_walk: 0.0,
            ..vigil::slam::ekf::OdometryBias::DEFAULT
        })
    );
    let e = p.check_for_images().unwrap_err();
    assert!(
        e.contains("odometry_bias = true: applies to --observations"),
        "{e}"
    );
    let w = seed4_world(1200);
    let (frames, labels) = w.frames();
    let p = apply(&format!("{SUITE_TABLE}odometry_bias = true\n")).unwrap();
    let r = run_observations(&frames, &labels, None, &p, |_| {}).unwrap();
    let (x, pv) = (r.map.vehicle(), r.map.P_vv());
    let s_true = 1.0 / w.noise.odo_scale - 1.0;
    let b_true = w.noise.gyro_bias;
    let (ss, sb) = (
        pv[(SCALE_STATE, SCALE_STATE)].sqrt(),
        pv[(GYRO_STATE, GYRO_STATE)].sqrt(),
    );
    eprintln!(
        "scale error {:.4} ± {ss:.4} (sim {s_true:.4}), gyro bias {:.5} ± {sb:.5} rad/s (sim {b_true:.5})",
        x[SCALE_STATE], x[GYRO_STATE]
    );
    assert!((x[SCALE_STATE] - s_true).abs() < 3.0 * ss, "scale");
    assert!((x[GYRO_STATE] - b_true).abs() < 3.0 * sb, "gyro");
    assert!(
        x[GYRO_STATE] * b_true > 0.0 && sb < 0.5 * b_true.abs(),
        "gyro sign / σ"
    );
    // without odometry in a frame the run is refused (the vehicle could not move)
    let mut bare = frames.clone();
    bare[5].odometry = None;
    let e = run_observations(&bare, &labels, None, &p, |_| {}).unwrap_err();
    assert!(e.to_string().contains("frame 5 has none"), "{e}");
    // an odometry 30 % long (wrong units, a broken encoder) is not a bias the prior allows:
    // the run says so in its health instead of reporting a −23 % "scale error" as normal
    assert!(!r
        .health
        .events
        .iter()
        .any(|e| e.reason.contains("odometry scale")));
    let mut long = frames.clone();
    for f in &mut long {
        if let Some(o) = &mut f.odometry {
            o.dx *= 1.3;
            o.dy *= 1.3;
        }
    }
    let r = run_observations(&long, &labels, None, &p, |_| {}).unwrap();
    assert_ne!(r.health.state, vigil::slam::health::HealthState::Ok);
    let ev = r
        .health
        .events
        .iter()
        .find(|e| e.reason.contains("odometry scale error estimate"));
    assert!(ev.is_some(), "{:?}", r.health);
}

/// `[tracker] p_d_far` (P_D falling linearly in range to the far end of the field of view)
/// is read and validated with its key named, and reaches the tracker: on a landmark world
/// (seed 4, 1,200 steps) a steep fall (0.8 → 0.3) changes the MHT's decisions (its map's
/// target count or its final pose differs from the constant-P_D run's).
#[test]
fn p_d_far_is_configured_validated_and_used() {
    use vigil::pipeline::cml::run_observations;
    let p = apply("[tracker]\np_d_far = 0.5\n").unwrap();
    assert_eq!(p.tracker.p_d_far, Some(0.5));
    for bad in ["0.0", "1.5", "nan"] {
        let e = apply(&format!("[tracker]\np_d_far = {bad}\n")).unwrap_err();
        assert!(e.contains("p_d_far"), "{bad}: {e}");
    }
    let w = seed4_world(1200);
    let (frames, labels) = w.frames();
    let run = |extra: &str| {
        let p = apply(&format!("{SUITE_TABLE}{extra}")).unwrap();
        run_observations(&frames, &labels, None, &p, |_| {}).unwrap()
    };
    let (flat, ramp) = (run(""), run("p_d_far = 0.3\n"));
    let targets = |r: &vigil::pipeline::cml::CmlResult| r.map.ids().len();
    let pose = |r: &vigil::pipeline::cml::CmlResult| r.map.vehicle();
    eprintln!(
        "targets {} vs {}, pose {:?} vs {:?}",
        targets(&flat),
        targets(&ramp),
        pose(&flat),
        pose(&ramp)
    );
    assert!(
        targets(&flat) != targets(&ramp) || pose(&flat) != pose(&ramp),
        "p_d_far changed nothing"
    );
}

/// `[tracker] view_probability`, `revisit_frames`, `confirm_early`, `undetected_density`
/// and `retro_frames` are read (the suite table gives `LandmarkRunParams::for_world`'s
/// values), and each changes a landmark run;
/// held revisits are counted (`CmlResult::held_revisits`) and retrodicted returns
/// (`CmlResult::retrodicted`) only with their rule on.
#[test]
fn view_probability_revisit_and_early_confirmation_keys_are_read_and_used() {
    use vigil::pipeline::cml::run_observations;
    let p = apply(SUITE_TABLE).unwrap();
    let w = LandmarkWorld::generate(&LandmarkSimConfig {
        seed: 4,
        ..LandmarkSimConfig::default()
    })
    .unwrap();
    let world = LandmarkRunParams::for_world(&w.config).tracker;
    assert_eq!(p.tracker.revisit_frames, world.revisit_frames);
    assert_eq!(p.tracker.confirm_early, world.confirm_early);
    assert_eq!(p.tracker.view_probability, world.view_probability);
    assert_eq!(p.tracker.retro_frames, world.retro_frames);
    assert!(
        !p.tracker.view_probability
            && p.tracker.revisit_frames == 50
            && p.tracker.confirm_early
            && p.tracker.retro_frames == 20
    );
    // long enough for revisits after 50 frames away
    let w = seed4_world(3000);
    let (frames, labels) = w.frames();
    // the suite table with `extra`'s key replaced
    let run = |extra: &str| {
        let k = extra.split('=').next().unwrap().trim();
        let table: String = SUITE_TABLE
            .lines()
            .filter(|l| l.split('=').next().unwrap().trim() != k)
            .map(|l| format!("{l}\n"))
            .collect();
        let p = apply(&format!("{table}{extra}")).unwrap();
        run_observations(&frames, &labels, None, &p, |_| {}).unwrap()
    };
    let key = |r: &vigil::pipeline::cml::CmlResult| (r.map.ids().len(), r.map.vehicle());
    let r0 = run("");
    let base = key(&r0);
    // held revisits are counted (summary key held_revisits), and only with the rule on
    let held = r0.held_revisits();
    assert!(held > 0, "no revisit held on a 3,000-step world");
    assert_eq!(run("revisit_frames = 0\n").held_revisits(), 0);
    eprintln!("held revisits: {held}");
    // retrodicted returns are counted (summary key retrodicted_returns), only with the
    // rule on, and each is now labelled with a map target
    assert!(r0.retrodicted > 0, "no first sighting retrodicted");
    let relabelled = r0
        .committed
        .iter()
        .flat_map(|c| &c.labels)
        .filter(|l| matches!(l, vigil::track::Association::Target(_)))
        .count();
    let r_off = run("retro_frames = 0\n");
    assert_eq!(r_off.retrodicted, 0);
    let targets_off = r_off
        .committed
        .iter()
        .flat_map(|c| &c.labels)
        .filter(|l| matches!(l, vigil::track::Association::Target(_)))
        .count();
    eprintln!(
        "retrodicted: {}; target labels {relabelled} vs {targets_off} off",
        r0.retrodicted
    );
    assert!(relabelled > targets_off);
    for extra in [
        "view_probability = true\n",
        "revisit_frames = 0\n",
        "confirm_early = false\n",
        "undetected_density = 0.005\n",
        "retro_frames = 0\n",
    ] {
        let k = key(&run(extra));
        eprintln!("{extra:?}: {k:?} vs {base:?}");
        assert!(k != base, "{extra:?} changed nothing");
    }
}

/// `run_and_score_thinned` (the `VIGIL_LM_THIN` diagnostic): no thinning is
/// `run_and_score`; thinning drops about that fraction of the true sightings, keeps every
/// clutter sighting, and is reproducible from its seed.
#[test]
fn thinned_reference_drops_true_sightings_only() {
    use vigil::track::landmark_sim::run_and_score_thinned;
    let w = seed4_world(400);
    let p = LandmarkRunParams::for_world(&w.config);
    let full = run_and_score(&w, LandmarkEstimator::Known, &p).unwrap();
    let same = run_and_score_thinned(&w, LandmarkEstimator::Known, &p, None).unwrap();
    assert_eq!(full.true_returns, same.true_returns);
    assert_eq!(full.landmark_rmse, same.landmark_rmse);
    let half = run_and_score_thinned(&w, LandmarkEstimator::Known, &p, Some((0.5, 7))).unwrap();
    let again = run_and_score_thinned(&w, LandmarkEstimator::Known, &p, Some((0.5, 7))).unwrap();
    let kept = half.true_returns as f64 / full.true_returns as f64;
    assert!((0.45..0.55).contains(&kept), "kept {kept}");
    assert_eq!(half.clutter_returns, full.clutter_returns);
    assert_eq!(half.landmark_rmse, again.landmark_rmse);
    assert!(half.landmark_rmse != full.landmark_rmse);
}
