//! `vigil stereo segment`: stereo pair → disparity → log-polar fovea → affinity graph →
//! k-partition; writes the foveated images, the region map and the region CSV.

use std::path::{Path, PathBuf};
use vigil::image::{Gray8, GrayF32};
use vigil::stereo::{io, Calibration, SadParams, StereoMatcher};
use vigil::vista::fovea::{LogPolarGeometry, Stat};
use vigil::vista::partition::{PartitionMode, PartitionParams};
use vigil::vista::segment::{SegmentParams, Segmenter};

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModeArg {
    /// Recursive bipartition (real time).
    Fast,
    /// Gomory–Hu tree (Gusfield): optimal, n − 1 max-flows.
    Exact,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum StatArg {
    Median,
    Mean,
}

#[derive(clap::Args, Debug)]
pub struct SegmentArgs {
    /// Left image (PNG, JPEG, PGM; colour is converted to gray).
    #[arg(long)]
    pub left: PathBuf,
    /// Right image (not needed with --disp).
    #[arg(long, required_unless_present = "disp")]
    pub right: Option<PathBuf>,
    /// Calibration (.toml or OpenCV .yml): rectify the pair first.
    #[arg(long)]
    pub calib: Option<PathBuf>,
    /// Use this disparity map (.pfm, or 16-bit .png = 16·d with 0 invalid) instead of
    /// matching the pair; it must be the size of the (rectified) left image.
    #[arg(long)]
    pub disp: Option<PathBuf>,
    /// Number of disparities searched by the matcher.
    #[arg(long, default_value_t = 64)]
    pub max_disp: u32,
    /// Matcher block size (odd).
    #[arg(long, default_value_t = 9)]
    pub block: u32,
    /// Log-polar rings (ring 0 = the fovea disc).
    #[arg(long, default_value_t = 64)]
    pub rings: usize,
    /// Log-polar wedges.
    #[arg(long, default_value_t = 128)]
    pub wedges: usize,
    /// Fovea disc radius in pixels (default wedges / 2π).
    #[arg(long)]
    pub fovea: Option<f64>,
    /// Outer radius in pixels (default: distance from the centre to the nearest edge).
    #[arg(long)]
    pub max_radius: Option<f64>,
    /// Sector statistic.
    #[arg(long, value_enum, default_value_t = StatArg::Median)]
    pub stat: StatArg,
    /// Number of regions (0: stop by --max-cut only).
    #[arg(long, default_value_t = 8)]
    pub k: usize,
    /// Do not make a cut heavier than this.
    #[arg(long)]
    pub max_cut: Option<f64>,
    /// Minimum sectors per region.
    #[arg(long, default_value_t = 64)]
    pub min_region: usize,
    /// Partition algorithm.
    #[arg(long, value_enum, default_value_t = ModeArg::Fast)]
    pub mode: ModeArg,
    /// Affinity intensity scale σ_I (grey levels).
    #[arg(long, default_value_t = 10.0)]
    pub sigma_i: f64,
    /// Affinity disparity scale σ_d (px).
    #[arg(long, default_value_t = 1.0)]
    pub sigma_d: f64,
    /// Output folder (created).
    #[arg(long)]
    pub out: PathBuf,
    /// Write the summary as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// The library parameters of the command line.
pub fn params(a: &SegmentArgs) -> SegmentParams {
    let mut geometry = LogPolarGeometry::new(a.rings, a.wedges);
    if let Some(f) = a.fovea {
        geometry.fovea_radius = f;
    }
    geometry.max_radius = a.max_radius;
    let mut p = SegmentParams {
        geometry,
        stat: match a.stat {
            StatArg::Median => Stat::Median,
            StatArg::Mean => Stat::Mean,
        },
        partition: PartitionParams {
            k: (a.k > 0).then_some(a.k),
            max_cut: a.max_cut,
            min_region: a.min_region,
            mode: match a.mode {
                ModeArg::Fast => PartitionMode::Fast,
                ModeArg::Exact => PartitionMode::Exact,
            },
        },
        ..Default::default()
    };
    p.affinity.sigma_i = a.sigma_i;
    p.affinity.sigma_d = a.sigma_d;
    p
}

/// Most sectors `--mode exact` accepts: it runs n − 1 max-flows on the n-sector graph
/// (Gusfield), so its time grows as n²; the default 64 × 128 geometry is the limit.
pub const EXACT_MAX_SECTORS: usize = 64 * 128;

/// Files `write_outputs` writes into `--out`.
const OUTPUT_FILES: [&str; 5] = [
    "fovea_intensity.png",
    "fovea_disparity.png",
    "cortical.png",
    "regions.png",
    "regions.csv",
];

pub fn run(a: SegmentArgs) -> anyhow::Result<()> {
    let sectors = a.rings.saturating_mul(a.wedges);
    if a.mode == ModeArg::Exact && sectors > EXACT_MAX_SECTORS {
        anyhow::bail!(
            "--mode exact with --rings {} --wedges {} ({sectors} sectors) would run {} max-flows (minutes to hours); use at most {EXACT_MAX_SECTORS} sectors or --mode fast",
            a.rings,
            a.wedges,
            sectors - 1
        );
    }
    let mut plan = vigil::output::OutputPlan::new();
    plan.input_file(&a.left, "--left");
    for (p, what) in [
        (&a.right, "--right"),
        (&a.calib, "--calib"),
        (&a.disp, "--disp"),
    ] {
        if let Some(p) = p {
            plan.input_file(p, what);
        }
    }
    plan.dir(&a.out, "--out")?;
    for f in OUTPUT_FILES {
        plan.file_in(&a.out, f, f)?;
    }
    if let Some(j) = &a.json {
        plan.file(j, "--json")?;
    }
    plan.create_dirs()?;
    let left = Gray8::load(&a.left)?;
    let exec = super::open_exec()?;
    let rect = match &a.calib {
        Some(c) => Some(Calibration::load(c)?.rectify()),
        None => None,
    };
    let t = std::time::Instant::now();
    let (image, disparity, stereo) = match (&a.disp, &a.right) {
        (Some(d), _) => {
            let (w, h, data) = io::load_disparity(d)?;
            let image = match &rect {
                Some(r) => vigil::cpu::rectify::rectify_pair(r, &left, &left)?.0,
                None => left,
            };
            let disp = GrayF32::from_vec(w, h, data)
                .map_err(|e| anyhow::anyhow!("{}: {e}", d.display()))?;
            (image, disp, format!("file {}", d.display()))
        }
        (None, Some(rp)) => {
            let right = Gray8::load(rp)?;
            let mut m = StereoMatcher::new(&exec).for_one_pair();
            let p = SadParams {
                num_disp: a.max_disp,
                block: a.block,
                ..Default::default()
            };
            let image = match &rect {
                Some(r) => vigil::cpu::rectify::rectify_pair(r, &left, &right)?.0,
                None => left.clone(),
            };
            m.set_rectification(rect);
            let d = m.compute(&left, &right, &p)?;
            let backend = m.backend();
            (
                image,
                GrayF32::from_vec(d.width, d.height, d.data)?,
                format!("SAD via {backend}"),
            )
        }
        (None, None) => anyhow::bail!("give --right (to match the pair) or --disp"),
    };
    let stereo_ms = t.elapsed().as_secs_f64() * 1e3;
    let p = params(&a);
    let mut seg = Segmenter::new(&exec);
    let s = seg
        .segment(&image, &disparity, &p)
        .map_err(|e| anyhow::anyhow!("{}: {e}", a.left.display()))?;
    let files = s.write_outputs(&a.out)?;
    let sum = super::Summary::new("stereo segment")
        .field("width", image.width)
        .field("height", image.height)
        .field("rings", p.geometry.rings)
        .field("wedges", p.geometry.wedges)
        .field("regions", s.regions.len())
        .field("stop", format!("{:?}", s.partition.stop))
        .field("max_cut", s.partition.max_cut_value())
        .field("stereo_ms", stereo_ms)
        .field("fovea_ms", s.timing.fovea_ms)
        .field("graph_ms", s.timing.graph_ms)
        .field("partition_ms", s.timing.partition_ms)
        .field("disparity", stereo)
        .field("fovea_backend", seg.describe())
        .field("out", a.out.display().to_string());
    sum.emit(a.json.as_deref())?;
    for f in files {
        eprintln!("wrote {}", f.display());
    }
    Ok(())
}

/// `vigil demo` step: segments the bundled Aloe pair (SAD disparity) into 8 regions.
pub fn demo(assets: &Path, out: &Path) -> anyhow::Result<String> {
    let dir = assets.join("stereo");
    let left = Gray8::load(dir.join("aloe_left.png"))?;
    let right = Gray8::load(dir.join("aloe_right.png"))?;
    let exec = super::open_exec()?;
    let mut m = StereoMatcher::new(&exec).for_one_pair();
    let d = m.compute(&left, &right, &SadParams::default())?;
    let disparity = GrayF32::from_vec(d.width, d.height, d.data)?;
    let mut seg = Segmenter::new(&exec);
    let p = SegmentParams::default();
    let s = seg.segment(&left, &disparity, &p)?;
    s.write_outputs(out)?;
    Ok(format!(
        "Aloe {}x{} → {}×{} fovea ({:.2} ms, {}) → {} regions ({:.2} ms partition, {:?})",
        left.width,
        left.height,
        p.geometry.rings,
        p.geometry.wedges,
        s.timing.fovea_ms,
        seg.describe(),
        s.regions.len(),
        s.timing.partition_ms,
        s.partition.stop
    ))
}
