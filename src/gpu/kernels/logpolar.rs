//! `vigil.logpolar`: log-polar foveation on the GPU (shaders/logpolar.wgsl).
//!
//! The kernel knows nothing of geometry: it gets a sector → pixel table in CSR form
//! (`offsets`, `pixels`; built once per geometry by [`crate::vista::fovea`]) and, per frame,
//! an 8-bit image and an f32 disparity map. It returns one raw 4-word record per sector
//! (layout in the shader header and [`crate::cpu::logpolar`], its CPU twin, which returns
//! the same words).
//!
//! Buffers: the tables are uploaded once per geometry (`GpuLogPolar::set_tables`); the
//! frame buffers (image, disparity, output) are allocated once per image size and reused.
//! One submit and one read-back per frame ([`GpuLogPolar::run`]), or none of its own:
//! `GpuLogPolar::record_resident` records the passes into a caller's encoder over image
//! and disparity buffers already on the device (the matcher's), and the caller reads
//! [`GpuLogPolar::output`] back with its other results.

pub use crate::params::logpolar::{DISP_LIMIT, DISP_SCALE, MODE_MEAN, MODE_MEDIAN, RECORD_WORDS};

use crate::error::GpuError;
use crate::gpu::context::KernelLayout;
use crate::gpu::{Gpu, Ticket};
use bytemuck::{Pod, Zeroable};
use std::sync::Arc;
use std::time::Instant;

/// shaders/logpolar.wgsl as written (constants at `@consts` replaced by [`source`]).
pub(crate) const LOGPOLAR_WGSL: &str = include_str!("../../../shaders/logpolar.wgsl");

/// Invocations per workgroup (one sector each).
pub(crate) const WG: u32 = 64;
/// Table entries per invocation of the `gather` pass (fewer, fatter workgroups: lavapipe
/// pays per workgroup).
pub(crate) const GATHER_PER_INVOCATION: u32 = 32;
/// Largest sector on llvmpipe (see `GpuLogPolar::sector_limit`).
pub const LLVMPIPE_MAX_SECTOR: usize = 8192;

/// Mirrors `LogPolarParams` in shaders/logpolar.wgsl (8 × u32 = 32 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq, Eq)]
pub struct LogPolarParams {
    /// Number of fovea sectors.
    pub sectors: u32,
    /// [`MODE_MEDIAN`] or [`MODE_MEAN`].
    pub mode: u32,
    /// Table entries (length of `pixels`).
    pub entries: u32,
    /// Invocations of the `gather` dispatch (the stride between an invocation's entries).
    pub gather_stride: u32,
    /// Image width (pixels), used with `row_words`.
    pub width: u32,
    /// u32 words per image row; 0 = rows not padded.
    pub row_words: u32,
    /// Padding to the WGSL struct's size (zero).
    pub pad: [u32; 2],
}

/// WGSL source with the shared constants emitted from the Rust ones above.
pub fn source() -> String {
    let consts = format!(
        "const DISP_SCALE: f32 = {DISP_SCALE:.1};\nconst DISP_LIMIT_BITS: u32 = {:#x}u;\nconst WG: u32 = {WG}u;\nconst GATHER_PER_INVOCATION: u32 = {GATHER_PER_INVOCATION}u;\n",
        DISP_LIMIT.to_bits()
    );
    let start = LOGPOLAR_WGSL.find("// @consts\n").expect("@consts marker") + 11;
    let end = LOGPOLAR_WGSL.find("// @end\n").expect("@end marker");
    format!(
        "{}{}{}",
        &LOGPOLAR_WGSL[..start],
        consts,
        &LOGPOLAR_WGSL[end..]
    )
}

/// Wall-time split of one profiled frame (each phase submitted and waited for on its own).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct LogPolarTiming {
    /// Queue writes of image + disparity and their completion.
    pub upload_ms: f64,
    /// The compute passes (`gather_ms + select_ms`).
    pub kernel_ms: f64,
    /// The gather pass alone.
    pub gather_ms: f64,
    /// The per-sector select pass alone.
    pub select_ms: f64,
    /// Copy of the records to the staging buffer, map and copy out.
    pub readback_ms: f64,
}

struct TableBufs {
    id: u64,
    n_pixels: usize,
    sectors: usize,
    entries: usize,
    offsets: wgpu::Buffer,
    pixels: wgpu::Buffer,
    vals: wgpu::Buffer,
}

struct FrameBufs {
    n_pixels: usize,
    sectors: usize,
    params: wgpu::Buffer,
    image: wgpu::Buffer,
    disp: wgpu::Buffer,
    out: wgpu::Buffer,
    bind: wgpu::BindGroup,
    table_id: u64,
}

/// A bind group over a caller's image and disparity buffers (resident frames).
struct ExternalBind {
    table_id: u64,
    image: wgpu::Buffer,
    disp: wgpu::Buffer,
    bind: wgpu::BindGroup,
}

/// GPU log-polar kernel. Holds scratch only: pipeline (via the [`Gpu`] cache), buffers and
/// a read-back ring.
pub struct GpuLogPolar {
    gpu: Arc<Gpu>,
    layout: Arc<KernelLayout>,
    tables: Option<TableBufs>,
    frame: Option<FrameBufs>,
    external: Option<ExternalBind>,
    padded: Vec<u8>,
    ring: crate::gpu::ReadbackRing,
}

impl GpuLogPolar {
    /// Builds the foveation kernels on `gpu` (buffers are made on the first run).
    pub fn new(gpu: Arc<Gpu>) -> Self {
        use wgpu::BufferBindingType as B;
        let (ro, rw) = (
            B::Storage { read_only: true },
            B::Storage { read_only: false },
        );
        // 0 params, 1 offsets, 2 pixels, 3 image, 4 disp, 5 out, 6 vals
        let layout = gpu.buffer_layout(
            "vigil.logpolar.layout",
            &[B::Uniform, ro, ro, ro, ro, rw, rw],
        );
        Self {
            ring: crate::gpu::ReadbackRing::new(gpu.clone(), "vigil.logpolar"),
            gpu,
            layout,
            tables: None,
            frame: None,
            external: None,
            padded: Vec::new(),
        }
    }

    /// Largest sector (pixels) this adapter foveates exactly, or `None` for no limit.
    /// llvmpipe (lavapipe) ends every shader invocation's loops after 65535 iterations in
    /// total (its loop limiter); one sector costs up to `(1 + 6 passes) · n` iterations
    /// plus ~300 for the small loops, so sectors above [`LLVMPIPE_MAX_SECTOR`] pixels must
    /// run elsewhere (the [`crate::vista::fovea::Foveator`] uses the CPU twin for them).
    pub(crate) fn sector_limit(&self) -> Option<usize> {
        (self.gpu.info.device_type == wgpu::DeviceType::Cpu
            || self.gpu.info.name.contains("llvmpipe"))
        .then_some(LLVMPIPE_MAX_SECTOR)
    }

    /// The id of the tables currently on the GPU (as given to `Self::set_tables`).
    pub fn table_id(&self) -> Option<u64> {
        self.tables.as_ref().map(|t| t.id)
    }

    /// Uploads a sector → pixel table for images of `n_pixels` pixels. `offsets` has
    /// `sectors + 1` entries (non-decreasing, last = `pixels.len()`), every pixel index is
    /// `< n_pixels`. `id` names the table; uploading the same id again is a no-op.
    pub(crate) fn set_tables(
        &mut self,
        id: u64,
        n_pixels: usize,
        offsets: &[u32],
        pixels: &[u32],
    ) -> Result<(), GpuError> {
        if self.tables.as_ref().is_some_and(|t| t.id == id) {
            return Ok(());
        }
        let sectors = offsets.len().checked_sub(1).ok_or(GpuError::Param {
            field: "offsets",
            reason: "needs at least one entry".into(),
        })?;
        if offsets.last().copied() != Some(pixels.len() as u32) {
            return Err(GpuError::Param {
                field: "offsets",
                reason: format!(
                    "last offset {:?} != pixel table length {}",
                    offsets.last(),
                    pixels.len()
                ),
            });
        }
        let max_groups = self.gpu.info.max_compute_workgroups_per_dimension as u64;
        if sectors as u64 > max_groups * WG as u64
            || pixels.len() as u64 > max_groups * (WG * GATHER_PER_INVOCATION) as u64
        {
            return Err(GpuError::Param {
                field: "sectors",
                reason: format!(
                    "{sectors} sectors or {} table entries exceed a dispatch",
                    pixels.len()
                ),
            });
        }
        self.gpu
            .check_binding("log-polar pixel table", pixels.len() as u64 * 4)?;
        self.gpu
            .check_binding("log-polar disparity buffer", n_pixels as u64 * 4)?;
        let d = &self.gpu.device;
        use wgpu::BufferUsages as U;
        let mk = |label: &str, data: &[u32]| {
            let b = d.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: (data.len() as u64 * 4).max(16),
                usage: U::STORAGE | U::COPY_DST,
                mapped_at_creation: false,
            });
            if !data.is_empty() {
                self.gpu
                    .queue
                    .write_buffer(&b, 0, bytemuck::cast_slice(data));
            }
            b
        };
        let offsets_buf = mk("vigil.logpolar.offsets", offsets);
        let pixels_buf = mk("vigil.logpolar.pixels", pixels);
        let vals = d.create_buffer(&wgpu::BufferDescriptor {
            label: Some("vigil.logpolar.vals"),
            size: (pixels.len() as u64 * 4).max(16),
            usage: U::STORAGE,
            mapped_at_creation: false,
        });
        self.tables = Some(TableBufs {
            id,
            n_pixels,
            sectors,
            entries: pixels.len(),
            offsets: offsets_buf,
            pixels: pixels_buf,
            vals,
        });
        Ok(())
    }

    fn ensure_frame(&mut self) -> Result<(), GpuError> {
        let t = self.tables.as_ref().ok_or(GpuError::Param {
            field: "tables",
            reason: "set_tables was not called".into(),
        })?;
        if let Some(f) = &self.frame {
            if f.table_id == t.id && f.n_pixels == t.n_pixels && f.sectors == t.sectors {
                return Ok(());
            }
        }
        let g = &self.gpu;
        use wgpu::BufferUsages as U;
        let mk = |label: &str, size: u64, usage: wgpu::BufferUsages| g.buffer(label, size, usage);
        // Reuse same-sized frame buffers when only the tables changed.
        let (params, image, disp, out) = match self.frame.take() {
            Some(f) if f.n_pixels == t.n_pixels && f.sectors == t.sectors => {
                (f.params, f.image, f.disp, f.out)
            }
            _ => {
                let rec = (t.sectors * RECORD_WORDS * 4) as u64;
                (
                    mk("vigil.logpolar.params", 32, U::UNIFORM | U::COPY_DST),
                    mk(
                        "vigil.logpolar.image",
                        t.n_pixels.div_ceil(4) as u64 * 4,
                        U::STORAGE | U::COPY_DST,
                    ),
                    mk(
                        "vigil.logpolar.disp",
                        t.n_pixels as u64 * 4,
                        U::STORAGE | U::COPY_DST,
                    ),
                    mk("vigil.logpolar.out", rec, U::STORAGE | U::COPY_SRC),
                )
            }
        };
        let bind = g.bind_buffers(
            "vigil.logpolar.bind",
            &self.layout,
            &[&params, &t.offsets, &t.pixels, &image, &disp, &out, &t.vals],
        );
        self.frame = Some(FrameBufs {
            n_pixels: t.n_pixels,
            sectors: t.sectors,
            params,
            image,
            disp,
            out,
            bind,
            table_id: t.id,
        });
        Ok(())
    }

    fn upload(&mut self, image: &[u8], disparity: &[f32], mode: u32) -> Result<(), GpuError> {
        self.ensure_frame()?;
        let f = self.frame.as_ref().expect("ensured");
        if image.len() != f.n_pixels || disparity.len() != f.n_pixels {
            return Err(GpuError::Param {
                field: "image/disparity",
                reason: format!(
                    "{} intensities and {} disparities for a table over {} pixels",
                    image.len(),
                    disparity.len(),
                    f.n_pixels
                ),
            });
        }
        let p = self.params(mode, 0, 0);
        let q = &self.gpu.queue;
        q.write_buffer(&f.params, 0, bytemuck::bytes_of(&p));
        if image.len().is_multiple_of(4) {
            q.write_buffer(&f.image, 0, image);
        } else {
            self.padded.clear();
            self.padded.extend_from_slice(image);
            self.padded.resize(image.len().div_ceil(4) * 4, 0);
            q.write_buffer(&f.image, 0, &self.padded);
        }
        q.write_buffer(&f.disp, 0, bytemuck::cast_slice(disparity));
        Ok(())
    }

    /// The parameter block of a frame of the current tables.
    fn params(&self, mode: u32, width: u32, row_words: u32) -> LogPolarParams {
        let (sectors, entries) = self
            .tables
            .as_ref()
            .map_or((0, 0), |t| (t.sectors, t.entries));
        LogPolarParams {
            sectors: sectors as u32,
            mode,
            entries: entries as u32,
            gather_stride: self.gather_groups(entries) * WG,
            width,
            row_words,
            pad: [0; 2],
        }
    }

    /// Workgroups of the gather dispatch over `entries` table entries.
    fn gather_groups(&self, entries: usize) -> u32 {
        (entries as u64)
            .div_ceil((WG * GATHER_PER_INVOCATION) as u64)
            .max(1) as u32
    }

    fn encode_pass(&self, enc: &mut wgpu::CommandEncoder) {
        let f = self.frame.as_ref().expect("ensured");
        self.encode_passes(enc, &f.bind, true, true, None);
    }

    fn encode_passes(
        &self,
        enc: &mut wgpu::CommandEncoder,
        bind: &wgpu::BindGroup,
        do_gather: bool,
        do_select: bool,
        mut timer: Option<&mut crate::gpu::PassTimer>,
    ) {
        let f = self.frame.as_ref().expect("ensured");
        let entries = self.tables.as_ref().map_or(0, |t| t.entries);
        let pipe = |entry: &str| {
            self.gpu.pipeline_with_layout(
                "vigil.logpolar",
                entry,
                Some(&self.layout.pipeline),
                source,
            )
        };
        let (gather, select) = (pipe("gather"), pipe("logpolar"));
        let (gx, gy) = (self.gather_groups(entries), 1);
        let sectors_x = (f.sectors as u32).div_ceil(WG).max(1);
        for (name, pl, x, y, on) in [
            ("vigil.logpolar.gather", &gather, gx, gy, do_gather),
            ("vigil.logpolar.select", &select, sectors_x, 1, do_select),
        ] {
            if !on {
                continue;
            }
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(name),
                timestamp_writes: crate::gpu::readback::pass_writes(&mut timer, name),
            });
            pass.set_bind_group(0, bind, &[]);
            pass.set_pipeline(pl);
            pass.dispatch_workgroups(x, y, 1);
        }
    }

    /// Records both passes into `enc` over buffers already on the device: `image` holds the
    /// 8-bit image packed 4 pixels per word in rows of `row_words` words (`width` pixels
    /// wide; e.g. a [`crate::gpu::kernels::sad::SadFrame`]'s `src`, whose left plane comes
    /// first), `disp` one f32 per pixel, row-major (its `disp`). The records land in
    /// [`Self::output`]; nothing is read back here. The tables must be set and cover the
    /// image; the parameter block is queued with `queue.write_buffer`.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn record_resident(
        &mut self,
        enc: &mut wgpu::CommandEncoder,
        image: &wgpu::Buffer,
        width: usize,
        row_words: usize,
        disp: &wgpu::Buffer,
        mode: u32,
        timer: Option<&mut crate::gpu::PassTimer>,
    ) -> Result<(), GpuError> {
        self.ensure_frame()?;
        let t = self.tables.as_ref().expect("ensured");
        let height = t.n_pixels / width.max(1);
        if width == 0 || height * width != t.n_pixels || row_words * 4 < width {
            return Err(GpuError::Param {
                field: "width",
                reason: format!(
                    "{width}-pixel rows of {row_words} words for a table over {} pixels",
                    t.n_pixels
                ),
            });
        }
        let need = [
            ("image", image, (row_words * height * 4) as u64),
            ("disparity", disp, t.n_pixels as u64 * 4),
        ];
        for (what, b, bytes) in need {
            if b.size() < bytes {
                return Err(GpuError::Param {
                    field: "image/disparity",
                    reason: format!("{what} buffer of {} bytes, {bytes} needed", b.size()),
                });
            }
        }
        let stale = self
            .external
            .as_ref()
            .is_none_or(|e| e.table_id != t.id || &e.image != image || &e.disp != disp);
        if stale {
            let f = self.frame.as_ref().expect("ensured");
            let bind = self.gpu.bind_buffers(
                "vigil.logpolar.bind.resident",
                &self.layout,
                &[
                    &f.params, &t.offsets, &t.pixels, image, disp, &f.out, &t.vals,
                ],
            );
            self.external = Some(ExternalBind {
                table_id: t.id,
                image: image.clone(),
                disp: disp.clone(),
                bind,
            });
        }
        // Unpadded rows read as one run of bytes (the shader's fast path).
        let rw = if row_words * 4 == width { 0 } else { row_words };
        let p = self.params(mode, width as u32, rw as u32);
        let f = self.frame.as_ref().expect("ensured");
        self.gpu
            .queue
            .write_buffer(&f.params, 0, bytemuck::bytes_of(&p));
        let bind = &self.external.as_ref().expect("set").bind;
        self.encode_passes(enc, bind, true, true, timer);
        Ok(())
    }

    /// The record buffer and its length in bytes (`RECORD_WORDS` u32 per sector), after
    /// `Self::record_resident`.
    pub fn output(&self) -> Option<(&wgpu::Buffer, u64)> {
        self.frame
            .as_ref()
            .map(|f| (&f.out, (f.sectors * RECORD_WORDS * 4) as u64))
    }

    fn encode_copy(&mut self, enc: &mut wgpu::CommandEncoder) -> Result<Ticket, GpuError> {
        let f = self.frame.as_ref().expect("ensured");
        let len = (f.sectors * RECORD_WORDS * 4) as u64;
        self.ring.stage(enc, &[(&f.out, 0, len)])
    }

    fn submit_read(&mut self, enc: wgpu::CommandEncoder, t: Ticket) -> Result<Vec<u32>, GpuError> {
        let idx = self.gpu.submit(enc.finish());
        self.ring.map(&t, idx);
        let bytes = self.ring.read(t)?.pop().unwrap_or_default();
        Ok(bytemuck::pod_collect_to_vec(&bytes))
    }

    fn encoder(&self) -> wgpu::CommandEncoder {
        self.gpu.encoder("vigil.logpolar")
    }

    /// One frame: upload, one pass, one read-back. Returns `RECORD_WORDS` words per sector.
    /// `image` and `disparity` hold one value per pixel, in the pixel order of the table.
    pub fn run(
        &mut self,
        image: &[u8],
        disparity: &[f32],
        mode: u32,
    ) -> Result<Vec<u32>, GpuError> {
        self.upload(image, disparity, mode)?;
        let mut enc = self.encoder();
        self.encode_pass(&mut enc);
        let t = self.encode_copy(&mut enc)?;
        self.submit_read(enc, t)
    }

    /// As [`Self::run`], with each phase submitted and waited for separately and timed.
    pub(crate) fn run_profiled(
        &mut self,
        image: &[u8],
        disparity: &[f32],
        mode: u32,
    ) -> Result<(Vec<u32>, LogPolarTiming), GpuError> {
        let t0 = Instant::now();
        self.upload(image, disparity, mode)?;
        self.gpu.queue.submit(None);
        self.gpu.wait()?;
        let t1 = Instant::now();
        let mut tg = t1;
        let bind = self.frame.as_ref().expect("ensured").bind.clone();
        for (g, s) in [(true, false), (false, true)] {
            let mut enc = self.encoder();
            self.encode_passes(&mut enc, &bind, g, s, None);
            self.gpu.submit(enc.finish());
            self.gpu.wait()?;
            if g {
                tg = Instant::now();
            }
        }
        let t2 = Instant::now();
        let mut enc = self.encoder();
        let t = self.encode_copy(&mut enc)?;
        let words = self.submit_read(enc, t)?;
        let t3 = Instant::now();
        let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
        Ok((
            words,
            LogPolarTiming {
                upload_ms: ms(t0, t1),
                kernel_ms: ms(t1, t2),
                gather_ms: ms(t1, tg),
                select_ms: ms(tg, t2),
                readback_ms: ms(t2, t3),
            },
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constants_are_emitted() {
        let s = source();
        assert!(
            s.contains("const DISP_LIMIT_BITS: u32 = 0x47800000u;"),
            "{s}"
        );
        assert!(s.contains("const DISP_SCALE: f32 = 16.0;"));
        assert!(s.contains("@workgroup_size(WG, 1, 1)"));
        assert_eq!(std::mem::size_of::<LogPolarParams>(), 32);
    }
}
