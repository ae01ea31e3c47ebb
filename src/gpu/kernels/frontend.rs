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
    HIST_BAND_LEVELS, HIST_WORDS, RUN_WORDS, SEG_WORDS,
};
use crate::gpu::Gpu;
use crate::image::Gray8;
use crate::params::frontend::{
    band_layout, range_encoding, Component, Detection, FrontEndOutput, FrontEndParams, RangeAxis,
    Readback,
};
use std::sync::Arc;

/// Which passes to run (benchmarks time stages separately).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stages {
    MedianOnly,
    All,
}

/// Pass names in chain order; `passes` caches the matching pipelines. `threshold_seed`
/// runs only with range-normalised levels.
const PASS_NAMES: [&str; 10] = [
    "median",
    "histogram",
    "levels",
    "threshold_init",
    "label_merge",
    "threshold_seed",
    "label_compress",
    "label_stats",
    "label_reduce",
    "threshold_resolve",
];

struct Buffers {
    width: usize,
    height: usize,
    max_components: usize,
    params: wgpu::Buffer,
    src: wgpu::Buffer,
    filt: wgpu::Buffer,
    hist: wgpu::Buffer,
    labels: wgpu::Buffer,
    info: wgpu::Buffer,
    comps: wgpu::Buffer,
    roots: wgpu::Buffer,
    _runs: wgpu::Buffer,
    staging: wgpu::Buffer,
    staging_len: u64,
    bind: wgpu::BindGroup,
}

/// GPU front end. Holds scratch only: pipelines (via the [`Gpu`] cache) and buffers.
pub struct GpuFrontEnd {
    gpu: Arc<Gpu>,
    layout: Arc<crate::gpu::context::KernelLayout>,
    bufs: Option<Buffers>,
    packed: Vec<u32>,
    timing: Option<Timing>,
    /// The pipelines of every pass for one median window, in `PASS_NAMES` order.
    passes: Option<(u32, Vec<Arc<wgpu::ComputePipeline>>)>,
    /// GPU time of each pass of the last frame (ms), when timing is enabled.
    pub last_pass_ms: Vec<(&'static str, f64)>,
}

/// Timestamp queries around every pass (adapters with `TIMESTAMP_QUERY`).
struct Timing {
    set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    read: wgpu::Buffer,
}

const MAX_PASSES: u32 = 16;

const WG: u32 = 64;
/// Rows per histogram workgroup; mirrors HIST_ROWS in shaders/histogram.wgsl.
const HIST_ROWS: u32 = 16;

impl GpuFrontEnd {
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
            gpu,
            layout,
            bufs: None,
            packed: Vec::new(),
            timing: None,
            passes: None,
            last_pass_ms: Vec::new(),
        }
    }

    /// Records the GPU time of every pass in [`Self::last_pass_ms`] (one extra read-back
    /// per frame). Returns false when the adapter has no timestamp queries.
    pub fn enable_timing(&mut self) -> bool {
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
                read: d.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("vigil.frontend.timestamps.read"),
                    size: bytes,
                    usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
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
        // Padded median input for the largest window (R = 7).
        let src_words =
            ((stride_words(width) + median::window_words(15) as usize) * (height + 14)) as u64 * 4;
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
        // At most ceil(w/2) runs per row.
        let run_bytes = (width.div_ceil(2) * height * RUN_WORDS * 4) as u64;
        self.gpu.check_binding("run list buffer", run_bytes)?;
        let runs = mk("vigil.frontend.runs", run_bytes, U::STORAGE);
        let info = mk("vigil.frontend.info", pixels, st);
        let comps_buf = mk("vigil.frontend.comps", comps, st);
        // Staging holds comps + hist + (optionally) filtered words + labels.
        let staging_len = comps + (HIST_WORDS * 4) as u64 + words + pixels;
        let staging = mk(
            "vigil.frontend.staging",
            staging_len,
            U::MAP_READ | U::COPY_DST,
        );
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
            labels,
            info,
            comps: comps_buf,
            roots,
            _runs: runs,
            staging,
            staging_len,
            bind,
        });
        Ok(())
    }

    /// Runs one frame. Parameters must already be validated.
    pub fn run(
        &mut self,
        img: &Gray8,
        p: &FrontEndParams,
        rb: Readback,
        stages: Stages,
    ) -> Result<FrontEndOutput, GpuError> {
        let (w, h) = (img.width, img.height);
        self.ensure_buffers(w, h, p.max_components as usize)?;
        let k = p.median;
        if self.passes.as_ref().map(|(pk, _)| *pk) != Some(k) {
            let hs = || with_common(HISTOGRAM_WGSL);
            let ts = || with_common(THRESHOLD_WGSL);
            let ls = || with_common(LABEL_WGSL);
            let all = vec![
                self.pipeline(&format!("vigil.median.k{k}"), "median", || {
                    median::source(k)
                }),
                self.pipeline("vigil.histogram", "histogram", hs),
                self.pipeline("vigil.histogram", "levels", hs),
                self.pipeline("vigil.threshold", "threshold_init", ts),
                self.pipeline("vigil.label", "label_merge", ls),
                self.pipeline("vigil.threshold", "threshold_seed", ts),
                self.pipeline("vigil.label", "label_compress", ls),
                self.pipeline("vigil.label", "label_stats", ls),
                self.pipeline("vigil.label", "label_reduce", ls),
                self.pipeline("vigil.threshold", "threshold_resolve", ts),
            ];
            self.passes = Some((k, all));
        }
        let n_passes = match stages {
            Stages::MedianOnly => 1,
            Stages::All if rb.labels => PASS_NAMES.len(),
            Stages::All => PASS_NAMES.len() - 1,
        };
        let range = matches!(p.detection, Detection::Range(_));
        let (passes, names): (Vec<&Arc<wgpu::ComputePipeline>>, Vec<&'static str>) = self
            .passes
            .as_ref()
            .expect("built above")
            .1
            .iter()
            .zip(PASS_NAMES)
            .take(n_passes)
            .filter(|(_, n)| range || *n != "threshold_seed")
            .unzip();
        let b = self.bufs.as_ref().expect("ensured");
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
        let q = &self.gpu.queue;
        q.write_buffer(&b.params, 0, bytemuck::bytes_of(&fp));
        q.write_buffer(&b.src, 0, bytemuck::cast_slice(&self.packed));

        let mut enc = self
            .gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("vigil.frontend"),
            });
        enc.clear_buffer(&b.hist, 0, None);
        enc.clear_buffer(&b.info, 0, None);
        enc.clear_buffer(&b.labels, 0, None);
        if rb.labels {
            enc.clear_buffer(&b.roots, 0, None);
        }
        enc.clear_buffer(&b.comps, 0, None);
        let gx = (stride_words(w) as u32).div_ceil(WG);
        let comps_bytes = ((COMP_HEADER + COMP_WORDS * p.max_components as usize) * 4) as u64;
        // Band 0's bins and the levels always; the other bands' bins when there are several.
        let hist_words = if bands > 1 {
            band_bins_at(bands - 1) + 256
        } else {
            HIST_BAND_LEVELS + 2
        };
        let hist_bytes = (hist_words.min(HIST_WORDS) * 4) as u64;
        let words_bytes = (stride_words(w) * h * 4) as u64;
        let label_bytes = (w * h * 4) as u64;
        // Staging layout: comps, hist, filtered words, labels (only what was asked for).
        let all = stages != Stages::MedianOnly;
        let (o_comps, o_hist) = (0u64, comps_bytes);
        let mut off = if all { comps_bytes + hist_bytes } else { 0 };
        let o_filt = (rb.filtered || !all).then(|| {
            let at = off;
            off += words_bytes;
            at
        });
        let o_labels = (rb.labels && all).then(|| {
            let at = off;
            off += label_bytes;
            at
        });
        debug_assert!(off <= b.staging_len);
        // The filtered image is copied out before threshold_init (which masks it in the
        // range mode): after `levels`, or after `median` when only the median runs.
        let filt_after = if all { "levels" } else { "median" };
        for (i, pl) in passes.iter().enumerate() {
            let tw = self
                .timing
                .as_ref()
                .map(|t| wgpu::ComputePassTimestampWrites {
                    query_set: &t.set,
                    beginning_of_pass_write_index: Some(2 * i as u32),
                    end_of_pass_write_index: Some(2 * i as u32 + 1),
                });
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(names[i]),
                timestamp_writes: tw,
            });
            pass.set_pipeline(pl);
            pass.set_bind_group(0, &b.bind, &[]);
            match names[i] {
                // One word of 4 pixels per invocation.
                "median" => pass.dispatch_workgroups(gx, h as u32, 1),
                "histogram" if band_axis == 0 => {
                    pass.dispatch_workgroups(gx, bands as u32 * band_chunks, 1)
                }
                "histogram" => pass.dispatch_workgroups(gx, (h as u32).div_ceil(HIST_ROWS), 1),
                // One invocation per band.
                "levels" => pass.dispatch_workgroups((bands as u32).div_ceil(WG), 1, 1),
                // One invocation per component.
                "label_reduce" => pass.dispatch_workgroups(p.max_components.div_ceil(WG), 1, 1),
                // Labelling passes: one invocation per row segment of SEG_WORDS words.
                _ => {
                    let segs = (stride_words(w).div_ceil(SEG_WORDS) * h) as u32;
                    pass.dispatch_workgroups(segs.div_ceil(WG), 1, 1);
                }
            }
            drop(pass);
            if names[i] == filt_after {
                if let Some(o) = o_filt {
                    enc.copy_buffer_to_buffer(&b.filt, 0, &b.staging, o, words_bytes);
                }
            }
        }
        if all {
            enc.copy_buffer_to_buffer(&b.comps, 0, &b.staging, o_comps, comps_bytes);
            enc.copy_buffer_to_buffer(&b.hist, 0, &b.staging, o_hist, hist_bytes);
        }
        if let Some(o) = o_labels {
            enc.copy_buffer_to_buffer(&b.roots, 0, &b.staging, o, label_bytes);
        }
        let n_ts = 2 * passes.len() as u32;
        if let Some(t) = &self.timing {
            enc.resolve_query_set(&t.set, 0..n_ts, &t.resolve, 0);
            enc.copy_buffer_to_buffer(&t.resolve, 0, &t.read, 0, n_ts as u64 * 8);
        }
        q.submit(Some(enc.finish()));
        let bytes = self.gpu.read_buffer(&b.staging, off.max(4))?;
        if let Some(t) = &self.timing {
            let ts = self.gpu.read_buffer(&t.read, n_ts as u64 * 8)?;
            let ts: &[u64] = bytemuck::cast_slice(&ts);
            let period = self.gpu.queue.get_timestamp_period() as f64;
            self.last_pass_ms = (0..passes.len())
                .map(|i| {
                    (
                        names[i],
                        ts[2 * i + 1].saturating_sub(ts[2 * i]) as f64 * period * 1e-6,
                    )
                })
                .collect();
        }
        let words: &[u32] = bytemuck::cast_slice(&bytes);
        let filtered = match o_filt {
            Some(o) => {
                let s = (o / 4) as usize;
                Some(Gray8::from_vec(
                    w,
                    h,
                    unpack_rows(w, h, &words[s..s + stride_words(w) * h]),
                )?)
            }
            None => None,
        };
        if stages == Stages::MedianOnly {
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
        }
        let c = &words[(o_comps / 4) as usize..];
        if c[3] != 0 {
            // A component's run list was longer than the driver's loop limit (label.wgsl):
            // this frame is recomputed by the CPU twin, which gives the identical result.
            return crate::cpu::frontend::run(img, p, rb).map_err(|e| GpuError::Param {
                field: "front end parameters",
                reason: e.to_string(),
            });
        }
        if c[0] > p.max_components {
            // More seeded components than the cap: the first pass kept whichever won the
            // atomics. Recount with room for all of them (the count is exact), then keep the
            // smallest roots as the CPU twin does; where that buffer would exceed a device
            // limit, the CPU twin computes the frame (identical result).
            let mut all = *p;
            all.max_components = c[0];
            let need = ((COMP_HEADER + COMP_WORDS * c[0] as usize) * 4) as u64;
            if self.gpu.check_binding("component buffer", need).is_err() {
                return crate::cpu::frontend::run(img, p, rb).map_err(|e| GpuError::Param {
                    field: "front end parameters",
                    reason: e.to_string(),
                });
            }
            let mut out = self.run(img, &all, rb, stages)?;
            out.overflow = crate::cpu::label::keep_smallest_roots(
                &mut out.components,
                out.labels.as_mut(),
                p.max_components as usize,
            );
            return Ok(out);
        }
        let count = c[0] as usize;
        let overflow = false;
        let mut comps = Vec::with_capacity(count);
        let u64_at = |r: &[u32], i: usize| r[i] as u64 | ((r[i + 1] as u64) << 32);
        for id in 0..count {
            let r = &c[COMP_HEADER + id * COMP_WORDS..COMP_HEADER + (id + 1) * COMP_WORDS];
            comps.push(Component {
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
            });
        }
        comps.sort_by_key(|c| c.root);
        let hw = &words[(o_hist / 4) as usize..(o_hist / 4) as usize + hist_words];
        let band_levels: Vec<(u8, u8)> = (0..bands)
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
        let (low, high) = band_levels
            .iter()
            .fold((255u8, 255u8), |a, &(l, hi)| (a.0.min(l), a.1.min(hi)));
        // Stored as root + 1 (0 = background); returned as root (u32::MAX = background).
        let labels = o_labels.map(|o| {
            words[(o / 4) as usize..(o / 4) as usize + w * h]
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
            components: comps,
            overflow,
            filtered,
            labels,
        })
    }
}
