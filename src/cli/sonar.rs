//! `vigil sonar …`: sonar frame tools. `segment` runs the front end (median → double
//! threshold → components) on frames or images and writes one blob CSV and one overlay PNG
//! per frame.

use super::{open_exec, progress, Summary};
use std::collections::HashSet;
use std::path::PathBuf;
use vigil::frontend::{
    Detection, FrameSource, FrontEnd, FrontEndError, FrontEndParams, Level, PendingFrame, Readback,
    SequenceFrontEnd,
};
use vigil::sonar::frame::{Frame, SonarError};
use vigil::sonar::segment::{expand_inputs, segment_file, segment_loaded, write_outputs};
use vigil::sonar::BlobOptions;

#[derive(clap::Subcommand, Debug)]
pub enum SonarCmd {
    /// Segment sonar frames into blobs: one CSV of blobs and one overlay PNG per frame.
    Segment(SegmentArgs),
}

#[derive(clap::Args, Debug)]
pub struct SegmentArgs {
    /// Frames: sidecars (*.toml), images with a sidecar beside them, bare images (pixel
    /// units), or folders of those.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Output folder (created).
    #[arg(long)]
    pub out: PathBuf,
    /// Median window (odd, 1 = off, 3..15).
    #[arg(long, default_value_t = 5)]
    pub median: u32,
    /// Low hysteresis level: a percentile like 97% or a gray value 0..255.
    #[arg(long, default_value = "97%", value_parser = Level::parse)]
    pub low: Level,
    /// High hysteresis level (seeds): a percentile like 99% or a gray value 0..255.
    #[arg(long, default_value = "99%", value_parser = Level::parse)]
    pub high: Level,
    /// Detection levels: `global` (the paper's histogram double threshold with --low/--high)
    /// or range-normalised `range[:bands=16,noise=50,low=2,high=3,floor=16]` (per range band:
    /// levels = factors × the band's noise percentile; --low/--high are then unused).
    #[arg(long, default_value = "global", value_parser = Detection::parse)]
    pub detection: Detection,
    /// Drop blobs smaller than this many pixels.
    #[arg(long, default_value_t = 1)]
    pub min_area: u64,
    /// Keep blobs touching the image border (dropped by default: their centre is biased).
    #[arg(long)]
    pub keep_border: bool,
    /// Write the run summary as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

pub fn run(cmd: SonarCmd) -> anyhow::Result<()> {
    match cmd {
        SonarCmd::Segment(a) => segment(a),
    }
}

fn segment(a: SegmentArgs) -> anyhow::Result<()> {
    let params = FrontEndParams {
        median: a.median,
        low: a.low,
        high: a.high,
        detection: a.detection,
        ..Default::default()
    };
    params
        .validate()
        .map_err(|e| anyhow::anyhow!("--median/--low/--high/--detection: {e}"))?;
    let inputs = expand_inputs(&a.inputs);
    if inputs.is_empty() {
        anyhow::bail!("no frames found in the inputs");
    }
    let names = plan_outputs(&a, &inputs)?;
    let exec = open_exec()?;
    let mut fe = FrontEnd::new(&exec);
    let opts = BlobOptions {
        drop_border: !a.keep_border,
        min_area: a.min_area,
    };
    let pb = progress(inputs.len() as u64, "frames");
    let rb = Readback {
        filtered: false,
        labels: true,
    };
    let (mut ok, mut blobs, mut bare) = (0usize, 0usize, 0usize);
    let mut failures: Vec<String> = Vec::new();
    let mut overflowed: Vec<String> = Vec::new();
    let t0 = std::time::Instant::now();
    let overlap = vigil::frontend::overlap_enabled();
    let mut src = SequenceFrontEnd {
        fe: &mut fe,
        params,
        rb,
        per_geometry: true,
    };
    let mut ahead = None;
    for (i, (p, stem)) in inputs.iter().zip(&names).enumerate() {
        // frame i + 1 is read and submitted before frame i's blobs, CSV and overlay are
        // made (VIGIL_OVERLAP=0: one after the other; identical outputs)
        let cur = match ahead.take() {
            Some(c) => c,
            None => submit_file(p, &mut src),
        };
        if overlap && i + 1 < inputs.len() {
            ahead = Some(submit_file(&inputs[i + 1], &mut src));
        }
        let r = cur
            .and_then(|(frame, bare, pending)| {
                let output = pending.and_then(|pd| src.collect(pd));
                segment_loaded(p, frame, bare, output, opts)
            })
            .and_then(|s| write_outputs(&s, &a.out, stem).map(|_| s));
        match r {
            Ok(s) => {
                ok += 1;
                blobs += s.blobs.len();
                bare += s.bare as usize;
                if s.output.overflow {
                    pb.suspend(|| {
                        eprintln!(
                            "vigil: warning: {}: more than {} components; kept the {} with the \
                             smallest roots (raise the levels or the median window)",
                            p.display(),
                            params.max_components,
                            params.max_components
                        )
                    });
                    overflowed.push(p.display().to_string());
                }
            }
            Err(e) => {
                pb.suspend(|| eprintln!("vigil: error: {e}"));
                failures.push(e.to_string());
            }
        }
        pb.inc(1);
    }
    pb.finish_and_clear();
    let secs = t0.elapsed().as_secs_f64();
    Summary::new("sonar segment")
        .field("frames", inputs.len())
        .field("ok", ok)
        .field("failed", failures.len())
        .field("blobs", blobs)
        .field("bare_images", bare)
        .field("overflow", !overflowed.is_empty())
        .field("overflow_frames", &overflowed)
        .field("max_components", params.max_components)
        .field("backend", if src.fe.on_gpu() { "gpu" } else { "cpu" })
        .field("ms_per_frame", 1000.0 * secs / inputs.len() as f64)
        .field("out", a.out.display().to_string())
        .field("errors", &failures)
        .emit(a.json.as_deref())?;
    if !failures.is_empty() {
        anyhow::bail!("{} of {} frame(s) failed", failures.len(), inputs.len());
    }
    Ok(())
}

/// Output names (deduplicated stems) and every path, checked (and the folders made) before
/// any frame is read.
fn plan_outputs(a: &SegmentArgs, inputs: &[PathBuf]) -> anyhow::Result<Vec<String>> {
    let mut plan = vigil::output::OutputPlan::new();
    for p in &a.inputs {
        if p.is_dir() {
            plan.input_dir(p, "input folder");
        }
    }
    for p in inputs {
        plan.input_file(p, "input frame");
    }
    plan.dir(&a.out, "--out")?;
    let mut stems = HashSet::new();
    let mut names = Vec::with_capacity(inputs.len());
    for p in inputs {
        let base = p
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("frame")
            .to_string();
        let mut stem = base.clone();
        let mut k = 2;
        while !stems.insert(stem.clone()) {
            stem = format!("{base}_{k}");
            k += 1;
        }
        plan.file_in(
            &a.out,
            &format!("{stem}.csv"),
            &format!("blob CSV of {}", p.display()),
        )?;
        plan.file_in(
            &a.out,
            &format!("{stem}_overlay.png"),
            &format!("overlay of {}", p.display()),
        )?;
        names.push(stem);
    }
    if let Some(j) = &a.json {
        plan.file(j, "--json")?;
    }
    plan.create_dirs()?;
    Ok(names)
}

/// Loads a frame (sidecar, image with sidecar, or bare image) and submits it to the front
/// end; a front end failure is kept for the collect step.
#[allow(clippy::type_complexity)]
fn submit_file(
    path: &std::path::Path,
    src: &mut SequenceFrontEnd<'_>,
) -> Result<(Frame, bool, Result<PendingFrame, FrontEndError>), SonarError> {
    let (frame, bare) = Frame::load_or_bare(path)?;
    let pending = src.submit(&frame.image, &frame.meta.geometry);
    Ok((frame, bare, pending))
}

/// Demo step: `sonar segment` on the bundled real side-scan crop.
pub fn demo(assets: &std::path::Path, out: &std::path::Path) -> anyhow::Result<String> {
    let frame = assets.join("sonar/b002_crop.toml");
    let params = FrontEndParams {
        median: 7,
        low: Level::Percentile(98.0),
        high: Level::Percentile(99.7),
        ..Default::default()
    };
    let exec = open_exec()?;
    let mut fe = FrontEnd::new(&exec);
    let opts = BlobOptions {
        drop_border: true,
        min_area: 6,
    };
    let rb = Readback {
        filtered: false,
        labels: true,
    };
    let s = segment_file(&frame, opts, |img, g| {
        fe.run(img, &params.for_geometry(g), rb)
    })?;
    let (csv, png) = write_outputs(&s, out, "b002_crop")?;
    Ok(format!(
        "{} blobs on the real B002 crop ({}): {} and {}",
        s.blobs.len(),
        if fe.on_gpu() { "gpu" } else { "cpu" },
        csv.display(),
        png.display()
    ))
}
