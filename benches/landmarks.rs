//! Landmark-log scale benchmark (issue 10 item 8, target: a 7,000-step, 150-landmark log
//! in ≤ 2 s): `vigil sim landmarks` world, seed 1, exactly 150 landmarks, 7,000 odometry
//! steps with a scan at every step (frames only where there are sightings, ~7,000 frames,
//! ~5–7 sightings each), settings `LandmarkRunParams::for_world` (MHT, N-scan 3, K 10,
//! local-submap EKF, loop closure on, JCBB off). Times association + map (the CSV reading
//! is timed separately) for the MHT, the GNN, the plain nearest-neighbour EKF and the EKF
//! with the true associations, wall and thread CPU time. Then the per-frame step of the
//! MHT and GNN with a 200-target map (`vigil::bench::cml_rows`, 20 targets
//! in view, 20 clutter returns; target ≤ 5 ms).
//!
//! `cargo bench --bench landmarks` (release). Prints the median of `VIGIL_BENCH_REPS`
//! (default 3) runs per estimator.

use std::time::Instant;
use vigil::app::cml_io::{read_observations_csv, read_odometry_csv};
use vigil::track::landmark_sim::{
    run_and_score, LandmarkEstimator, LandmarkRunParams, LandmarkSimConfig, LandmarkWorld,
};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn main() {
    let reps: usize = std::env::var("VIGIL_BENCH_REPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3)
        .max(1);
    let cfg = LandmarkSimConfig {
        seed: 1,
        landmarks: Some(150),
        ..LandmarkSimConfig::default()
    };
    let t = Instant::now();
    let w = LandmarkWorld::generate(&cfg).expect("world");
    let s = w.summary();
    println!(
        "world: {} steps, {} frames, {} sightings ({} clutter), {} landmarks, generated in {:.3} s",
        s.steps,
        s.frames,
        s.sightings,
        s.clutter_sightings,
        s.landmarks,
        t.elapsed().as_secs_f64()
    );
    let dir = std::env::temp_dir().join(format!("vigil-bench-lm-{}", std::process::id()));
    w.write(&dir).expect("write");
    let mut tr = Vec::new();
    for _ in 0..reps {
        let t = Instant::now();
        let (mut f, _) = read_observations_csv(&dir.join("observations.csv"), false).expect("obs");
        read_odometry_csv(&dir.join("odometry.csv"), &mut f).expect("odo");
        tr.push(t.elapsed().as_secs_f64());
    }
    println!("landmarks/read_csv: {:.3} s (median of {reps})", median(tr));
    let p = LandmarkRunParams::for_world(&cfg);
    for est in [
        LandmarkEstimator::Mht,
        LandmarkEstimator::Gnn,
        LandmarkEstimator::Nn,
        LandmarkEstimator::Known,
    ] {
        let mut ts = Vec::new();
        let mut cs = Vec::new();
        let mut last = None;
        for _ in 0..reps {
            let r = run_and_score(&w, est, &p).expect("run");
            ts.push(r.seconds);
            cs.push(r.cpu_seconds);
            last = Some(r);
        }
        let r = last.expect("one run");
        let m = median(ts);
        println!(
            "landmarks/{est:?}: {m:.3} s wall, {:.3} s CPU for {} frames ({:.3} ms/frame), association {:.4}, {} map targets, final error {:.2} m",
            median(cs),
            r.frames,
            1e3 * m / r.frames as f64,
            r.accuracy,
            r.map_targets,
            r.final_error
        );
    }
    for t in vigil::bench::cml_rows(30) {
        println!(
            "{}/{}: {:.3} ms per frame (median, {}), target ≤ 5 ms",
            t.stage, t.size, t.ms, t.params
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
