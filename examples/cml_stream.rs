//! Streaming CML: the bundled simulated tank sequence (`assets/sonar/sim_tank`) fed one
//! frame at a time through [`vigil::pipeline::cml::stream::CmlStream`], as a robot process
//! receiving sonar scans would. Each frame runs the front end (GPU if one opens, else the
//! CPU reference), then one step of the associator and the EKF map; the map is printed
//! after every frame and in full at the end.
//!
//! `cargo run --release --example cml_stream [SEQUENCE_DIR]`

use std::path::PathBuf;
use vigil::frontend::{FrontEnd, Readback};
use vigil::gpu::Exec;
use vigil::load_sequence_config;
use vigil::pipeline::cml::stream::CmlStream;
use vigil::pipeline::cml::CmlParams;
use vigil::sonar::SonarSequence;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::env::args_os().nth(1).map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/sonar/sim_tank"),
        PathBuf::from,
    );
    let seq = SonarSequence::open(&dir)?;
    let (settings, cfg) = load_sequence_config(&dir)?;
    let mut params = CmlParams::default();
    if let Some(s) = &settings {
        params.apply_settings(s)?;
    }
    params.apply_config(&cfg)?;

    let (exec, why_cpu) = Exec::auto()?;
    if let Some(why) = why_cpu {
        eprintln!("CPU reference: {why}");
    }
    println!(
        "{} frames from {} on {}",
        seq.len(),
        dir.display(),
        exec.describe()
    );
    let mut fe = FrontEnd::new(&exec);
    let template = seq.frames.first().ok_or("empty sequence")?.1.clone();
    let mut stream = CmlStream::new(params.clone(), template, seq.truth.clone())?;
    for i in 0..seq.len() {
        // A host would receive the image and its time here.
        let frame = seq.frame(i)?;
        let out = fe.run(&frame.image, &params.frontend, Readback::default())?;
        let rec = stream.step(&out, None, frame.meta.time, None)?;
        let (blobs, index) = (out.components.len(), rec.index);
        let map = stream.map().ok_or("no map after a step")?;
        let v = map.vehicle();
        println!(
            "frame {index:2} t={:5.1} s: {blobs:2} blobs -> map of {:2} targets, vehicle ({:+.2}, {:+.2}) m, heading {:+.1} deg",
            frame.meta.time,
            map.n_targets(),
            v[0],
            v[1],
            v[2].to_degrees()
        );
    }
    let result = stream.finish(Vec::new())?;
    let map = &result.map;
    println!(
        "map after {} frames ({} associator): {} targets",
        result.frames.len(),
        result.associator,
        map.n_targets()
    );
    for t in map.targets() {
        println!(
            "  target {:3}: ({:+7.3}, {:+7.3}) m  sigma ({:.3}, {:.3}) m",
            t.id,
            t.x[0],
            t.x[1],
            t.P[(0, 0)].sqrt(),
            t.P[(1, 1)].sqrt()
        );
    }
    if map.n_targets() == 0 {
        return Err("the stream built an empty map".into());
    }
    Ok(())
}
