//! The sonar front end on the GPU: median → histogram → levels → threshold_init →
//! label_merge → label_compress (roots, seeds, component ids) → label_stats
//! (→ threshold_resolve), encoded in one command buffer with one read-back.
//!
//! One explicit bind-group layout serves every pass, so one bind group per frame size is made
//! once and reused; buffers grow only when a larger frame arrives.

use super::{median, with_common, HISTOGRAM_WGSL, LABEL_WGSL, THRESHOLD_WGSL};
use crate::error::GpuError;
use crate::gpu::params::{
    band_bins_at, pack_padded, stride_words, unpack_rows, FrameParams, COMP_HEADER, COMP_WORDS,
    HIST_BAND_LEVELS, HIST_WORDS, RUN_WORDS, SEG_ROWS, SEG_WORDS,
};
use crate::gpu::readback::{Reserved, Ticket};
use crate::gpu::{Gpu, ReadbackRing};
use crate::image::Gray8;
use crate::params::frontend::{
    band_layout, range_encoding, Component, Detection, FrontEndOutput, FrontEndParams, RangeAxis,
    Readback,
};
use std::sync::Arc;

/// Which passes to run (benchmarks time stages separately).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stages {
    /// The median filter alone.
    MedianOnly,
    /// The whole chain, median to component statistics.
    All,
}

/// One pass of the front end. [`Pass::CHAIN`] is the order they are encoded in;
/// `threshold_seed` runs only with range-normalised levels, `threshold_resolve` only when the
/// labels are read back.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Pass {
    /// Median filter (median.wgsl).
    Median,
    /// The median fused with the histogram (the median computed inside the histogram's
    /// tiles), in place of `Median` + `Histogram` when the whole chain runs.
    MedianHistogram,
    /// Global and per-band histograms.
    Histogram,
    /// Resolves the low/high levels from the histograms.
    Levels,
    /// Starts the union-find forest on pixels ≥ low (range mode: masks pixels below their band's
    /// low).
    ThresholdInit,
    /// Unions along the 8-neighbour edges between runs.
    LabelMerge,
    /// Range mode: seeds runs holding a pixel ≥ their band's high level.
    ThresholdSeed,
    /// One find per run; seeded runs (a pixel ≥ high) give their component a compact id.
    LabelCompress,
    /// Per-row runs of each component with their partial sums.
    LabelStats,
    /// Sums each component's runs into its exact moments.
    LabelReduce,
    /// Clears the labels of unseeded components (only when the labels are read back).
    ThresholdResolve,
}

/// The shader file a pass's entry point lives in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Shader {
    Median,
    MedianHistogram,
    Histogram,
    Threshold,
    Label,
}

impl Pass {
    /// Every pass, in the order they are encoded.
    pub(crate) const CHAIN: [Pass; 11] = [
        Pass::Median,
        Pass::MedianHistogram,
        Pass::Histogram,
        Pass::Levels,
        Pass::ThresholdInit,
        Pass::LabelMerge,
        Pass::ThresholdSeed,
        Pass::LabelCompress,
        Pass::LabelStats,
        Pass::LabelReduce,
        Pass::ThresholdResolve,
    ];

    /// The pass's name in timings.
    pub fn name(self) -> &'static str {
        match self {
            Pass::MedianHistogram => "median+histogram",
            p => p.entry(),
        }
    }

    /// The WGSL entry point.
    pub fn entry(self) -> &'static str {
        match self {
            Pass::Median => "median",
            Pass::Histogram | Pass::MedianHistogram => "histogram",
            Pass::Levels => "levels",
            Pass::ThresholdInit => "threshold_init",
            Pass::LabelMerge => "label_merge",
            Pass::ThresholdSeed => "threshold_seed",
            Pass::LabelCompress => "label_compress",
            Pass::LabelStats => "label_stats",
            Pass::LabelReduce => "label_reduce",
            Pass::ThresholdResolve => "threshold_resolve",
        }
    }

    fn shader(self) -> Shader {
        match self {
            Pass::Median => Shader::Median,
            Pass::MedianHistogram => Shader::MedianHistogram,
            Pass::Histogram | Pass::Levels => Shader::Histogram,
            Pass::ThresholdInit | Pass::ThresholdSeed | Pass::ThresholdResolve => Shader::Threshold,
            Pass::LabelMerge | Pass::LabelCompress | Pass::LabelStats | Pass::LabelReduce => {
                Shader::Label
            }
        }
    }

    /// Workgroups to dispatch for a frame of geometry `g`.
    fn workgroups(self, g: &Geometry) -> (u32, u32) {
        match self {
            // One word of 4 pixels in each of two rows per invocation (median.wgsl,
            // `MEDIAN_ROWS`).
            Pass::Median => (g.words_x, g.height.div_ceil(2)),
            // Rows axis: `band_chunks` workgroups of HIST_ROWS rows per band.
            Pass::Histogram | Pass::MedianHistogram if g.band_axis == 0 => {
                (g.words_x, g.bands * g.band_chunks)
            }
            Pass::Histogram | Pass::MedianHistogram => (g.words_x, g.height.div_ceil(HIST_ROWS)),
            // One invocation per band.
            Pass::Levels => (g.bands.div_ceil(WG), 1),
            // One invocation per component.
            Pass::LabelReduce => (g.max_components.div_ceil(WG), 1),
            // Labelling passes: one invocation per row segment of SEG_WORDS words.
            Pass::ThresholdInit
            | Pass::LabelMerge
            | Pass::ThresholdSeed
            | Pass::LabelCompress
            | Pass::LabelStats
            | Pass::ThresholdResolve => (g.segments.div_ceil(WG), 1),
        }
    }

    /// The passes of one frame, in encoding order.
    fn chain(stages: Stages, range: bool, labels: bool, fuse: bool) -> Vec<Pass> {
        Pass::CHAIN
            .into_iter()
            .filter(|&p| match p {
                Pass::Median => stages == Stages::MedianOnly || !fuse,
                _ if stages == Stages::MedianOnly => false,
                Pass::MedianHistogram => fuse,
                Pass::Histogram => !fuse,
                Pass::ThresholdSeed => range,
                Pass::ThresholdResolve => labels,
                _ => true,
            })
            .collect()
    }
}

/// What sets the dispatch sizes of one frame.
struct Geometry {
    /// Packed words per row, in workgroups of WG.
    words_x: u32,
    height: u32,
    bands: u32,
    band_axis: u32,
    band_chunks: u32,
    max_components: u32,
    /// Row segments of the labelling passes.
    segments: u32,
}

/// The read-back regions of one frame, in the order they are staged into a ring slot:
/// comps and hist (whole chain), the filtered words and the labels (when asked for), the
/// pass timestamps (when timing). Each `Option` is the region's index.
struct StagingLayout {
    comps: Option<usize>,
    hist: Option<usize>,
    hist_words: usize,
    filt: Option<usize>,
    labels: Option<usize>,
    timestamps: Option<usize>,
    lens: Vec<u64>,
}

impl StagingLayout {
    /// comps, hist, filtered words, labels, timestamps (`ts_bytes` > 0): only what was asked
    /// for.
    fn new(
        w: usize,
        h: usize,
        p: &FrontEndParams,
        bands: usize,
        rb: Readback,
        all: bool,
        ts_bytes: u64,
    ) -> Self {
        let comps_bytes = ((COMP_HEADER + COMP_WORDS * p.max_components as usize) * 4) as u64;
        // Band 0's bins and the levels always; the other bands' bins when there are several.
        let hist_words = if bands > 1 {
            band_bins_at(bands - 1) + 256
        } else {
            HIST_BAND_LEVELS + 2
        }
        .min(HIST_WORDS);
        let filt_bytes = (stride_words(w) * h * 4) as u64;
        let label_bytes = (w * h * 4) as u64;
        let mut lens = Vec::new();
        let mut place = |want: bool, bytes: u64| {
            want.then(|| {
                lens.push(bytes);
                lens.len() - 1
            })
        };
        let comps = place(all, comps_bytes);
        let hist = place(all, (hist_words * 4) as u64);
        let filt = place(rb.filtered || !all, filt_bytes);
        let labels = place(rb.labels && all, label_bytes);
        let timestamps = place(ts_bytes > 0, ts_bytes);
        Self {
            comps,
            hist,
            hist_words,
            filt,
            labels,
            timestamps,
            lens,
        }
    }
}

/// One region of a read-back as words (copied only if the bytes are not 4-aligned).
fn words_of(bytes: &[u8]) -> std::borrow::Cow<'_, [u32]> {
    match bytemuck::try_cast_slice(bytes) {
        Ok(w) => std::borrow::Cow::Borrowed(w),
        Err(_) => std::borrow::Cow::Owned(bytemuck::pod_collect_to_vec(bytes)),
    }
}

impl Pending {
    /// The frame it was submitted with (its copy moves out).
    pub(crate) fn take_image(&mut self) -> Gray8 {
        self.img.take().expect("submit keeps the frame")
    }
}

/// A frame submitted by [`GpuFrontEnd::submit`]: its read-back is staged in a ring slot.
/// Finish it with [`GpuFrontEnd::collect`] (frames may be collected in any order; each
/// holds its slot until then).
#[must_use = "a submitted frame holds its read-back slot until it is collected"]
pub struct Pending {
    ticket: Ticket,
    /// The frame (for the CPU-twin fallbacks of the collect step); `None` inside `run`,
    /// which still holds it.
    img: Option<Gray8>,
    params: FrontEndParams,
    rb: Readback,
    stages: Stages,
    passes: Vec<Pass>,
    bands: usize,
    st: StagingLayout,
}

struct Buffers {
    width: usize,
    height: usize,
    max_components: usize,
    params: wgpu::Buffer,
    src: wgpu::Buffer,
    filt: wgpu::Buffer,
    hist: wgpu::Buffer,
    _labels: wgpu::Buffer,
    _info: wgpu::Buffer,
    comps: wgpu::Buffer,
    roots: wgpu::Buffer,
    _runs: wgpu::Buffer,
    bind: wgpu::BindGroup,
}

/// GPU front end. Holds scratch only: pipelines (via the [`Gpu`] cache) and buffers.
pub struct GpuFrontEnd {
    gpu: Arc<Gpu>,
    layout: Arc<crate::gpu::context::KernelLayout>,
    bufs: Option<Buffers>,
    /// Staging slots of the frames in flight (one per frame submitted and not collected).
    ring: ReadbackRing,
    packed: Vec<u32>,
    timing: Option<Timing>,
    /// The pipelines of every pass for one median window, in [`Pass::CHAIN`] order.
    passes: Option<(u32, Vec<Arc<wgpu::ComputePipeline>>)>,
    /// GPU time of each pass of the last frame (ms), when timing is enabled.
    pub last_pass_ms: Vec<(&'static str, f64)>,
    /// Runs the median inside the histogram pass (`Pass::MedianHistogram`, the default);
    /// off: the two separate passes. Both give identical results (tests/gpu_vs_cpu.rs runs
    /// both). On since the histogram counts per invocation: GPU timestamps at 640×480 on
    /// lavapipe (quiet 2-core VM, 4 runs of `vigil bench`) gave 0.97–1.00 ms fused against
    /// 1.14–1.19 ms for the median and histogram passes; `benches/kernels.rs` has the A/B.
    pub fuse_median_histogram: bool,
}

/// Timestamp queries around every pass (adapters with `TIMESTAMP_QUERY`), read back with
/// the frame's results.
struct Timing {
    set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
}

const MAX_PASSES: u32 = 16;

const WG: u32 = 64;
/// Rows per histogram workgroup; mirrors HIST_ROWS in shaders/histogram.wgsl.
const HIST_ROWS: u32 = 256;

impl GpuFrontEnd {
    /// Builds the front-end kernels on `gpu` (buffers are made for the first frame size).
    pub fn new(gpu: Arc<Gpu>) -> Self {
        use wgpu::BufferBindingType as B;
        let (ro, rw) = (
            B::Storage { read_only: true },
            B::Storage { read_only: false },
        );
        // 0 params, 1 src, 2 filt, 3 hist, 4 labels, 5 info, 6 comps, 7 roots, 8 runs
        let layout = gpu.buffer_layout(
            "vigil.frontend.layout",
            &[B::Uniform, ro, rw, rw, rw, rw, rw, rw, rw],
        );
        Self {
            ring: ReadbackRing::new(gpu.clone(), "vigil.frontend"),
            gpu,
            layout,
            bufs: None,
            packed: Vec::new(),
            timing: None,
            passes: None,
            last_pass_ms: Vec::new(),
            fuse_median_histogram: true,
        }
    }

    /// Records the GPU time of every pass in [`Self::last_pass_ms`] (read back with the
    /// frame's results). Returns false when the adapter has no timestamp queries.
    pub(crate) fn enable_timing(&mut self) -> bool {
        if !self.gpu.info.timestamp_query {
            return false;
        }
        if self.timing.is_none() {
            let d = &self.gpu.device;
            let bytes = MAX_PASSES as u64 * 2 * 8;
            self.timing = Some(Timing {
                set: d.create_query_set(&wgpu::QuerySetDescriptor {
                    label: Some("vigil.frontend.timestamps"),
                    ty: wgpu::QueryType::Timestamp,
                    count: MAX_PASSES * 2,
                }),
                resolve: d.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("vigil.frontend.timestamps.resolve"),
                    size: bytes,
                    usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                    mapped_at_creation: false,
                }),
            });
        }
        true
    }

    fn pipeline(
        &self,
        key: &str,
        entry: &str,
        src: impl FnOnce() -> String,
    ) -> Arc<wgpu::ComputePipeline> {
        self.gpu
            .pipeline_with_layout(key, entry, Some(&self.layout.pipeline), src)
    }

    fn ensure_buffers(
        &mut self,
        width: usize,
        height: usize,
        max_components: usize,
    ) -> Result<(), GpuError> {
        if let Some(b) = &self.bufs {
            // A component buffer grown for an overflowing frame is kept for later frames.
            if b.width == width && b.height == height && b.max_components >= max_components {
                return Ok(());
            }
        }
        let words = (stride_words(width) * height) as u64 * 4;
        // Padded median input for the largest window (R = 7), plus the row the second row of
        // the last word pair reads when the height is odd (its result is not stored).
        let src_words =
            ((stride_words(width) + median::window_words(15) as usize) * (height + 15)) as u64 * 4;
        let pixels = (width * height) as u64 * 4;
        let comps = ((COMP_HEADER + COMP_WORDS * max_components) * 4) as u64;
        self.gpu.check_binding("per-pixel label buffer", pixels)?;
        self.gpu.check_binding("component buffer", comps)?;
        let g = &self.gpu;
        let mk = |label: &str, size: u64, usage: wgpu::BufferUsages| g.buffer(label, size, usage);
        use wgpu::BufferUsages as U;
        let st = U::STORAGE | U::COPY_DST | U::COPY_SRC;
        let params = mk(
            "vigil.frontend.params",
            std::mem::size_of::<FrameParams>() as u64,
            U::UNIFORM | U::COPY_DST,
        );
        let src = mk("vigil.frontend.src", src_words, st);
        let filt = mk("vigil.frontend.filt", words, st);
        let hist = mk("vigil.frontend.hist", (HIST_WORDS * 4) as u64, st);
        let labels = mk("vigil.frontend.labels", pixels, st);
        let roots = mk("vigil.frontend.roots", pixels, st);
        // At most ceil(w/2) runs per row; after them one word per labelling segment: the
        // mask of its words holding a pixel >= low (written by threshold_init, read by the
        // labelling passes; see `segmask_at` in frontend_common.wgsl).
        let run_bytes =
            ((width.div_ceil(2) * height * RUN_WORDS + segment_count(width, height)) * 4) as u64;
        self.gpu.check_binding("run list buffer", run_bytes)?;
        let runs = mk("vigil.frontend.runs", run_bytes, U::STORAGE);
        let info = mk("vigil.frontend.info", pixels, st);
        let comps_buf = mk("vigil.frontend.comps", comps, st);
        let bind = g.bind_buffers(
            "vigil.frontend.bind",
            &self.layout,
            &[
                &params, &src, &filt, &hist, &labels, &info, &comps_buf, &roots, &runs,
            ],
        );
        self.bufs = Some(Buffers {
            width,
            height,
            max_components,
            params,
            src,
            filt,
            hist,
            _labels: labels,
            _info: info,
            comps: comps_buf,
            roots,
            _runs: runs,
            bind,
        });
        Ok(())
    }

    /// The pipelines of every pass for median window `k`, in [`Pass::CHAIN`] order (built
    /// once per window through the [`Gpu`] cache).
    fn ensure_pipelines(&mut self, k: u32) {
        if self.passes.as_ref().map(|(pk, _)| *pk) == Some(k) {
            return;
        }
        let all = Pass::CHAIN
            .iter()
            .map(|&pass| {
                let e = pass.entry();
                match pass.shader() {
                    Shader::Median => {
                        self.pipeline(&format!("vigil.median.k{k}"), e, || median::source(k))
                    }
                    Shader::MedianHistogram => {
                        self.pipeline(&format!("vigil.median_histogram.k{k}"), e, || {
                            median::fused_source(k)
                        })
                    }
                    Shader::Histogram => {
                        self.pipeline("vigil.histogram", e, || with_common(HISTOGRAM_WGSL))
                    }
                    Shader::Threshold => {
                        self.pipeline("vigil.threshold", e, || with_common(THRESHOLD_WGSL))
                    }
                    Shader::Label => self.pipeline("vigil.label", e, || with_common(LABEL_WGSL)),
                }
            })
            .collect();
        self.passes = Some((k, all));
    }

    fn pipeline_of(&self, pass: Pass) -> &wgpu::ComputePipeline {
        // CHAIN lists the variants in declaration order.
        &self.passes.as_ref().expect("ensure_pipelines ran").1[pass as usize]
    }

    /// Packs and uploads the frame and its parameter block; returns the dispatch geometry.
    fn upload(&mut self, img: &Gray8, p: &FrontEndParams) -> Geometry {
        let (w, h) = (img.width, img.height);
        let k = p.median;
        let src_stride = pack_padded(
            w,
            h,
            &img.data,
            (k / 2) as usize,
            median::window_words(k) as usize,
            &mut self.packed,
        ) as u32;
        let (low_mode, low_value) = p.low.encode();
        let (high_mode, high_value) = p.high.encode();
        let (bands, band_size) = band_layout(&p.detection, w, h);
        let (detect_mode, band_axis, (noise_ppm, low_factor, high_factor, level_floor)) = match &p
            .detection
        {
            Detection::Global => (0, 0, (0, 0, 0, 1)),
            Detection::Range(r) => (1, (r.axis == RangeAxis::Columns) as u32, range_encoding(r)),
        };
        let band_chunks = if band_axis == 0 {
            (band_size as u32).div_ceil(HIST_ROWS)
        } else {
            1
        };
        let fp = FrameParams {
            width: w as u32,
            height: h as u32,
            stride: stride_words(w) as u32,
            median_k: k,
            low_mode,
            low_value,
            high_mode,
            high_value,
            max_components: p.max_components,
            src_stride,
            detect_mode,
            band_axis,
            bands: bands as u32,
            band_size: band_size as u32,
            band_chunks,
            noise_ppm,
            low_factor,
            high_factor,
            level_floor,
            pad: [0; 5],
        };
        let b = self.bufs.as_ref().expect("ensured");
        let q = &self.gpu.queue;
        q.write_buffer(&b.params, 0, bytemuck::bytes_of(&fp));
        q.write_buffer(&b.src, 0, bytemuck::cast_slice(&self.packed));
        Geometry {
            words_x: (stride_words(w) as u32).div_ceil(WG),
            height: h as u32,
            bands: bands as u32,
            band_axis,
            band_chunks,
            max_components: p.max_components,
            segments: segment_count(w, h) as u32,
        }
    }

    /// Records the clears, the passes (timestamped when timing is on) and the copies into
    /// the ring slot `out` (regions as `st` lays them out).
    fn encode(
        &self,
        passes: &[Pass],
        g: &Geometry,
        st: &StagingLayout,
        out: &Reserved,
    ) -> wgpu::CommandBuffer {
        let b = self.bufs.as_ref().expect("ensured");
        let mut enc = self
            .gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("vigil.frontend"),
            });
        let all = passes.len() > 1;
        if all {
            // `labels` and `info` are written by threshold_init for every foreground pixel
            // (the only entries read); component records are initialised by `seed`.
            enc.clear_buffer(&b.hist, 0, None);
            if st.labels.is_some() {
                enc.clear_buffer(&b.roots, 0, None);
            }
            enc.clear_buffer(&b.comps, 0, Some((COMP_HEADER * 4) as u64));
        }
        let copy = |enc: &mut wgpu::CommandEncoder, region: Option<usize>, src: &wgpu::Buffer| {
            if let Some(k) = region {
                enc.copy_buffer_to_buffer(src, 0, &out.buffer, out.offsets[k], st.lens[k]);
            }
        };
        // The filtered image is copied out before threshold_init (which masks it in the
        // range mode): after `levels`, or after `median` when only the median runs.
        let filt_after = if all { Pass::Levels } else { Pass::Median };
        for (i, &pass) in passes.iter().enumerate() {
            let tw = self
                .timing
                .as_ref()
                .map(|t| wgpu::ComputePassTimestampWrites {
                    query_set: &t.set,
                    beginning_of_pass_write_index: Some(2 * i as u32),
                    end_of_pass_write_index: Some(2 * i as u32 + 1),
                });
            let mut cp = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(pass.entry()),
                timestamp_writes: tw,
            });
            cp.set_pipeline(self.pipeline_of(pass));
            cp.set_bind_group(0, &b.bind, &[]);
            let (x, y) = pass.workgroups(g);
            cp.dispatch_workgroups(x, y, 1);
            drop(cp);
            if pass == filt_after {
                copy(&mut enc, st.filt, &b.filt);
            }
        }
        copy(&mut enc, st.comps, &b.comps);
        copy(&mut enc, st.hist, &b.hist);
        copy(&mut enc, st.labels, &b.roots);
        if let Some(t) = &self.timing {
            let n_ts = 2 * passes.len() as u32;
            enc.resolve_query_set(&t.set, 0..n_ts, &t.resolve, 0);
            copy(&mut enc, st.timestamps, &t.resolve);
        }
        enc.finish()
    }

    /// The pass timestamps of a collected frame into [`Self::last_pass_ms`].
    fn read_timing(&mut self, passes: &[Pass], bytes: &[u8]) {
        let ts: Vec<u64> = bytes
            .chunks_exact(8)
            .map(|c| u64::from_le_bytes(c.try_into().expect("8 bytes")))
            .collect();
        let period = self.gpu.queue.get_timestamp_period() as f64;
        self.last_pass_ms = passes
            .iter()
            .enumerate()
            .filter(|(i, _)| 2 * i + 1 < ts.len())
            .map(|(i, p)| {
                let ticks = ts[2 * i + 1].saturating_sub(ts[2 * i]);
                (p.name(), ticks as f64 * period * 1e-6)
            })
            .collect();
    }

    /// Runs one frame: [`Self::submit`] then [`Self::collect`]. Parameters must already be
    /// validated.
    pub fn run(
        &mut self,
        img: &Gray8,
        p: &FrontEndParams,
        rb: Readback,
        stages: Stages,
    ) -> Result<FrontEndOutput, GpuError> {
        let pending = self.start(img, p, rb, stages, false)?;
        self.finish(pending, img)
    }

    /// Starts one frame: uploads it, encodes its passes, submits them and stages the
    /// read-back into a free ring slot; returns without waiting for the GPU. Several frames
    /// may be in flight; collect each with [`Self::collect`]. The result is the same as
    /// [`Self::run`]'s, whatever runs in between. Parameters must already be validated.
    pub fn submit(
        &mut self,
        img: &Gray8,
        p: &FrontEndParams,
        rb: Readback,
        stages: Stages,
    ) -> Result<Pending, GpuError> {
        self.start(img, p, rb, stages, true)
    }

    /// Waits for a submitted frame (only its own submission) and decodes it; a frame the
    /// GPU cannot finish exactly (loop limit, component overflow) is completed here by the
    /// CPU twin or an uncapped re-run, as in [`Self::run`].
    pub fn collect(&mut self, mut pending: Pending) -> Result<FrontEndOutput, GpuError> {
        let img = pending.take_image();
        self.finish(pending, &img)
    }

    /// [`Self::collect`] with the frame given (taken from the pending frame before, with
    /// [`Pending::take_image`]).
    pub(crate) fn collect_with(
        &mut self,
        pending: Pending,
        img: &Gray8,
    ) -> Result<FrontEndOutput, GpuError> {
        self.finish(pending, img)
    }

    fn start(
        &mut self,
        img: &Gray8,
        p: &FrontEndParams,
        rb: Readback,
        stages: Stages,
        keep_image: bool,
    ) -> Result<Pending, GpuError> {
        let (w, h) = (img.width, img.height);
        self.ensure_buffers(w, h, p.max_components as usize)?;
        self.ensure_pipelines(p.median);
        let range = matches!(p.detection, Detection::Range(_));
        let passes = Pass::chain(stages, range, rb.labels, self.fuse_median_histogram);
        let g = self.upload(img, p);
        let all = stages == Stages::All;
        let ts_bytes = self.timing.as_ref().map_or(0, |_| passes.len() as u64 * 16);
        let st = StagingLayout::new(w, h, p, g.bands as usize, rb, all, ts_bytes);
        let out = self.ring.reserve(&st.lens)?;
        let cmd = self.encode(&passes, &g, &st, &out);
        let index = self.gpu.submit(cmd);
        self.ring.map(&out.ticket, index);
        Ok(Pending {
            ticket: out.ticket,
            img: keep_image.then(|| img.clone()),
            params: *p,
            rb,
            stages,
            passes,
            bands: g.bands as usize,
            st,
        })
    }

    /// Reads a submitted frame's regions and decodes them (`img`: the frame, for the
    /// fallbacks).
    fn finish(&mut self, pd: Pending, img: &Gray8) -> Result<FrontEndOutput, GpuError> {
        let (w, h) = (img.width, img.height);
        let (p, rb, st) = (&pd.params, pd.rb, &pd.st);
        let regions = self.ring.read(pd.ticket)?;
        if let Some(k) = st.timestamps {
            self.read_timing(&pd.passes, &regions[k]);
        }
        let filtered = match st.filt {
            Some(k) => {
                let packed = words_of(&regions[k]);
                let packed = &packed[..stride_words(w) * h];
                Some(Gray8::from_vec(w, h, unpack_rows(w, h, packed))?)
            }
            None => None,
        };
        let (Some(ci), Some(hi)) = (st.comps, st.hist) else {
            debug_assert!(pd.stages == Stages::MedianOnly);
            return Ok(FrontEndOutput {
                width: w,
                height: h,
                low: 0,
                high: 0,
                band_levels: Vec::new(),
                histogram: Vec::new(),
                components: Vec::new(),
                overflow: false,
                filtered,
                labels: None,
            });
        };
        let c = words_of(&regions[ci]);
        if c[3] != 0 {
            // A component's run list was longer than the driver's loop limit (label.wgsl):
            // this frame is recomputed by the CPU twin, which gives the identical result.
            return cpu_frame(img, p, rb);
        }
        if c[0] > p.max_components {
            return self.rerun_uncapped(img, p, rb, c[0]);
        }
        let components = read_components(&c);
        let hw = words_of(&regions[hi]);
        let (band_levels, histogram) = read_levels(&hw[..st.hist_words], pd.bands);
        let (low, high) = band_levels
            .iter()
            .fold((255u8, 255u8), |a, &(l, hi)| (a.0.min(l), a.1.min(hi)));
        // Stored as root + 1 (0 = background); returned as root (u32::MAX = background).
        let labels = st.labels.map(|k| {
            words_of(&regions[k])[..w * h]
                .iter()
                .map(|&l| l.wrapping_sub(1))
                .collect()
        });
        Ok(FrontEndOutput {
            width: w,
            height: h,
            low,
            high,
            band_levels,
            histogram,
            components,
            overflow: false,
            filtered,
            labels,
        })
    }

    /// More seeded components (`count`) than the cap: the first pass kept whichever won the
    /// atomics. Recount with room for all of them (the count is exact), then keep the
    /// smallest roots as the CPU twin does; where that buffer would exceed a device limit,
    /// the CPU twin computes the frame (identical result).
    fn rerun_uncapped(
        &mut self,
        img: &Gray8,
        p: &FrontEndParams,
        rb: Readback,
        count: u32,
    ) -> Result<FrontEndOutput, GpuError> {
        let mut all = *p;
        all.max_components = count;
        let need = ((COMP_HEADER + COMP_WORDS * count as usize) * 4) as u64;
        if self.gpu.check_binding("component buffer", need).is_err() {
            return cpu_frame(img, p, rb);
        }
        let mut out = self.run(img, &all, rb, Stages::All)?;
        out.overflow = crate::cpu::label::keep_smallest_roots(
            &mut out.components,
            out.labels.as_mut(),
            p.max_components as usize,
        );
        Ok(out)
    }
}

/// The CPU twin's result for a frame the GPU cannot finish exactly (identical output).
fn cpu_frame(img: &Gray8, p: &FrontEndParams, rb: Readback) -> Result<FrontEndOutput, GpuError> {
    crate::cpu::frontend::run(img, p, rb).map_err(|e| GpuError::Param {
        field: "front end parameters",
        reason: e.to_string(),
    })
}

/// The component records of the `comps` read-back (header first), sorted by root.
fn read_components(c: &[u32]) -> Vec<Component> {
    let u64_at = |r: &[u32], i: usize| r[i] as u64 | ((r[i + 1] as u64) << 32);
    let mut comps: Vec<Component> = (0..c[0] as usize)
        .map(|id| {
            let r = &c[COMP_HEADER + id * COMP_WORDS..COMP_HEADER + (id + 1) * COMP_WORDS];
            Component {
                root: r[0],
                area: r[1] as u64,
                sx: u64_at(r, 2),
                sy: u64_at(r, 4),
                sxx: u64_at(r, 6),
                syy: u64_at(r, 8),
                sxy: u64_at(r, 10),
                si: u64_at(r, 12),
                six: u64_at(r, 14),
                siy: u64_at(r, 16),
                sixx: u64_at(r, 18),
                siyy: u64_at(r, 20),
                sixy: u64_at(r, 22),
                min_x: r[24],
                min_y: r[25],
                max_x: r[26],
                max_y: r[27],
                max_i: r[28],
            }
        })
        .collect();
    comps.sort_by_key(|c| c.root);
    comps
}

/// Per-band (low, high) levels and the image histogram (sum of the band histograms) of the
/// `hist` read-back.
fn read_levels(hw: &[u32], bands: usize) -> (Vec<(u8, u8)>, Vec<u32>) {
    let band_levels = (0..bands)
        .map(|k| {
            (
                hw[HIST_BAND_LEVELS + 2 * k] as u8,
                hw[HIST_BAND_LEVELS + 2 * k + 1] as u8,
            )
        })
        .collect();
    let mut histogram = vec![0u32; 256];
    for k in 0..bands {
        let at = band_bins_at(k);
        for (t, &c) in histogram.iter_mut().zip(&hw[at..at + 256]) {
            *t += c;
        }
    }
    (band_levels, histogram)
}

/// Labelling segments dispatched for a `width`×`height` frame (SEG_WORDS words of one row
/// each, rows rounded up to whole segment bands), as `segment` in frontend_common.wgsl.
pub(crate) fn segment_count(width: usize, height: usize) -> usize {
    stride_words(width).div_ceil(SEG_WORDS) * height.next_multiple_of(SEG_ROWS)
}
