//! `vigil stereo …`: disparity from a pair (optionally rectified from a calibration file),
//! and evaluation against ground truth.

use std::path::{Path, PathBuf};
use vigil::image::Gray8;
use vigil::stereo::{eval, io, reconstruct, Calibration, SadParams, StereoMatcher};

#[derive(clap::Subcommand, Debug)]
pub enum StereoCmd {
    /// SAD block matching of a stereo pair: disparity (PFM or 16-bit PNG) + preview PNG.
    Disparity(DisparityArgs),
    /// Compare a disparity map with ground truth: invalid fraction, bad-1, bad-2.
    Eval(EvalArgs),
    /// Log-polar fovea + min-cut segmentation: foveated images, region map, region CSV.
    Segment(super::segment::SegmentArgs),
}

#[derive(clap::Args, Debug)]
pub struct DisparityArgs {
    /// Left image (PNG, JPEG, PGM; colour is converted to gray).
    #[arg(long)]
    pub left: PathBuf,
    /// Right image.
    #[arg(long)]
    pub right: PathBuf,
    /// Calibration (.toml or OpenCV .yml): undistort + rectify first. Without it the pair
    /// must already be rectified.
    #[arg(long)]
    pub calib: Option<PathBuf>,
    /// Number of disparities D searched: min-disp ..= min-disp + D − 1 (1..=256).
    #[arg(long, default_value_t = 64)]
    pub max_disp: u32,
    /// Smallest disparity searched (may be negative).
    #[arg(long, default_value_t = 0, allow_hyphen_values = true)]
    pub min_disp: i32,
    /// Odd block size, 3..=31.
    #[arg(long, default_value_t = 9)]
    pub block: u32,
    /// Left/right check tolerance in pixels; negative disables the check.
    #[arg(long, default_value_t = 1, allow_hyphen_values = true)]
    pub lr_tol: i32,
    /// Largest accepted block SAD; 0 disables.
    #[arg(long, default_value_t = 0)]
    pub sad_max: u32,
    /// Uniqueness ratio in percent; 0 disables.
    #[arg(long, default_value_t = 15)]
    pub uniqueness: u32,
    /// Texture threshold (block sum of min(|x-Sobel|, cap)); 0 disables.
    #[arg(long, default_value_t = 0)]
    pub texture: u32,
    /// x-Sobel prefilter cap (1..=63); 0 matches raw intensities.
    #[arg(long, default_value_t = 31)]
    pub prefilter_cap: u32,
    /// Parabola sub-pixel fit (`--subpixel false` for integer disparities).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub subpixel: bool,
    /// Output disparity: .pfm (float, inf = invalid) or .png (16-bit, 16·d, 0 = invalid).
    #[arg(long)]
    pub out: PathBuf,
    /// Colourised preview PNG (default: <out stem>_preview.png).
    #[arg(long)]
    pub preview: Option<PathBuf>,
    /// Point cloud (ASCII PLY), needs --calib or --focal and --baseline.
    #[arg(long)]
    pub ply: Option<PathBuf>,
    /// Focal length in pixels (for --ply without --calib).
    #[arg(long)]
    pub focal: Option<f64>,
    /// Baseline in metres (for --ply without --calib).
    #[arg(long)]
    pub baseline: Option<f64>,
    /// Write the summary as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(clap::Args, Debug)]
pub struct EvalArgs {
    /// Disparity to evaluate (.pfm, or .png read as 16-bit /16 with 0 = invalid).
    #[arg(long)]
    pub disp: PathBuf,
    /// Ground truth (.pfm with inf = unknown, or .png divided by --gt-scale).
    #[arg(long)]
    pub gt: PathBuf,
    /// Divisor of PNG ground-truth values (Middlebury 8-bit GT: 1; vigil 16-bit: 16).
    #[arg(long, default_value_t = 1.0)]
    pub gt_scale: f32,
    /// PNG ground truth value 0 means "unknown".
    #[arg(long)]
    pub gt_zero_invalid: bool,
    /// Write the summary as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

pub fn run(cmd: StereoCmd) -> anyhow::Result<()> {
    match cmd {
        StereoCmd::Disparity(a) => disparity(a),
        StereoCmd::Eval(a) => evaluate(a),
        StereoCmd::Segment(a) => super::segment::run(a),
    }
}

/// The matcher parameters of the command line.
pub fn params(a: &DisparityArgs) -> SadParams {
    SadParams {
        min_disp: a.min_disp,
        num_disp: a.max_disp,
        block: a.block,
        lr_tol: (a.lr_tol >= 0).then_some(a.lr_tol as u32),
        sad_max: (a.sad_max > 0).then_some(a.sad_max),
        uniqueness: a.uniqueness,
        texture: a.texture,
        prefilter_cap: (a.prefilter_cap > 0).then_some(a.prefilter_cap),
        subpixel: a.subpixel,
        fill: None,
    }
}

fn preview_path(out: &Path) -> PathBuf {
    let stem = out
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("disparity");
    out.with_file_name(format!("{stem}_preview.png"))
}

fn disparity(a: DisparityArgs) -> anyhow::Result<()> {
    // Every output path is checked before any work: no output may be an input or another
    // output (`--json` naming the PFM, `--preview` naming the left image, …).
    let preview = a.preview.clone().unwrap_or_else(|| preview_path(&a.out));
    let mut plan = vigil::output::OutputPlan::new();
    plan.input_file(&a.left, "--left")
        .input_file(&a.right, "--right");
    if let Some(c) = &a.calib {
        plan.input_file(c, "--calib");
    }
    plan.file(&a.out, "--out")?;
    plan.file(&preview, "--preview")?;
    if let Some(p) = &a.ply {
        plan.file(p, "--ply")?;
    }
    if let Some(j) = &a.json {
        plan.file(j, "--json")?;
    }
    plan.create_dirs()?;
    let left = Gray8::load(&a.left)?;
    let right = Gray8::load(&a.right)?;
    let p = params(&a);
    let rect = match &a.calib {
        Some(c) => Some(Calibration::load(c)?.rectify()),
        None => None,
    };
    let geom = match (&rect, a.focal, a.baseline) {
        (Some(r), _, _) => Some(reconstruct::StereoGeometry::from_rectification(r)),
        (None, Some(f), Some(b)) => Some(reconstruct::StereoGeometry::new(
            f,
            (left.width as f64 - 1.0) / 2.0,
            (left.height as f64 - 1.0) / 2.0,
            b,
        )?),
        _ => None,
    };
    if a.ply.is_some() && geom.is_none() {
        anyhow::bail!("--ply needs --calib, or --focal and --baseline");
    }
    let exec = super::open_exec()?;
    let mut m = StereoMatcher::new(&exec).for_one_pair();
    m.set_rectification(rect);
    let t = std::time::Instant::now();
    let d = m.compute(&left, &right, &p)?;
    let ms = t.elapsed().as_secs_f64() * 1e3;
    io::save(&a.out, &d)?;
    let hi = (p.min_disp + p.num_disp as i32 - 1) as f32;
    io::save_preview(&preview, &d, Some((p.min_disp as f32, hi)))?;
    let mut s = super::Summary::new("stereo disparity")
        .field("width", d.width)
        .field("height", d.height)
        .field("min_disp", p.min_disp)
        .field("num_disp", p.num_disp)
        .field("block", p.block)
        .field("density", d.density())
        .field("ms", ms)
        .field("backend", m.backend())
        .field("out", a.out.display().to_string())
        .field("preview", preview.display().to_string());
    if let (Some(path), Some(g)) = (&a.ply, &geom) {
        let pts = reconstruct::points(&d, g, None);
        reconstruct::write_ply(path, &pts)?;
        s.push("points", pts.len());
        s.push("ply", path.display().to_string());
    }
    s.emit(a.json.as_deref())
}

fn evaluate(a: EvalArgs) -> anyhow::Result<()> {
    if let Some(j) = &a.json {
        let mut plan = vigil::output::OutputPlan::new();
        plan.input_file(&a.disp, "--disp").input_file(&a.gt, "--gt");
        plan.file(j, "--json")?;
    }
    let (w, h, d) = io::load_disparity(&a.disp)?;
    let (gw, gh, g) = io::load(&a.gt, a.gt_scale, a.gt_zero_invalid)?;
    if (w, h) != (gw, gh) {
        anyhow::bail!(
            "{}: ground truth is {gw}x{gh} but {} is {w}x{h}",
            a.gt.display(),
            a.disp.display()
        );
    }
    let e = eval::evaluate(&d, &g)?;
    super::Summary::new("stereo eval")
        .field("pixels", e.pixels)
        .field("invalid", e.invalid)
        .field("bad1", e.bad1)
        .field("bad2", e.bad2)
        .field("bad1_all", e.bad1_all)
        .field("bad2_all", e.bad2_all)
        .field("mae", e.mae)
        .emit(a.json.as_deref())
}

/// Demo step: disparity + preview of the bundled Aloe pair, evaluated against its GT.
pub fn demo(assets: &Path, out: &Path) -> anyhow::Result<String> {
    let dir = assets.join("stereo");
    let left = Gray8::load(dir.join("aloe_left.png"))?;
    let right = Gray8::load(dir.join("aloe_right.png"))?;
    let exec = super::open_exec()?;
    let mut m = StereoMatcher::new(&exec).for_one_pair();
    let p = SadParams::default();
    let d = m.compute(&left, &right, &p)?;
    io::save(&out.join("aloe_disparity.pfm"), &d)?;
    io::save(&out.join("aloe_disparity.png"), &d)?;
    io::save_preview(&out.join("aloe_preview.png"), &d, Some((0.0, 63.0)))?;
    let (_, _, gt) = io::load(&dir.join("aloe_gt16.png"), 16.0, true)?;
    let e = eval::evaluate(&d.data, &gt)?;
    Ok(format!(
        "Aloe {}x{}: invalid {:.3}, bad-2 {:.3} (valid), via {}",
        d.width,
        d.height,
        e.invalid,
        e.bad2,
        m.backend()
    ))
}
