//! `vigil.sad`: SAD block matching on the GPU (shaders/sad.wgsl). Three passes — prefilter,
//! match (running sums in workgroup memory, no cost volume in device memory), left/right
//! check — in one command buffer with one read-back. Buffers are allocated once per frame
//! size and reused; pipelines are cached per (disparity count, tile width) variant.

use crate::error::GpuError;
use crate::gpu::params::{pack_rows, stride_words};
use crate::gpu::{Gpu, GpuInfo};
use bytemuck::{Pod, Zeroable};
use std::sync::Arc;

/// Mirrors `SadUniform` in shaders/sad.wgsl (20 × u32 = 80 bytes). The CPU twin
/// (`crate::cpu::sad`) runs on the same struct.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq, Eq)]
pub struct SadUniform {
    pub width: u32,
    pub height: u32,
    /// u32 words per packed row.
    pub stride: u32,
    /// Words per packed plane (`stride * height`).
    pub plane: u32,
    pub num_disp: u32,
    pub min_disp: i32,
    /// Block = 2 · radius + 1.
    pub radius: u32,
    /// Rows per workgroup strip.
    pub strip_h: u32,
    /// Left/right tolerance in pixels; negative = no check.
    pub lr_tol: i32,
    /// Largest accepted block SAD; 0 = off.
    pub sad_max: u32,
    /// Uniqueness ratio in percent; 0 = off.
    pub uniqueness: u32,
    /// Smallest accepted block sum of the texture plane; 0 = off.
    pub texture: u32,
    pub subpixel: u32,
    pub prefilter: u32,
    pub cap: u32,
    pub pad: [u32; 5],
}

/// f32 bits of +inf: the invalid disparity every output keeps.
pub const INVALID_BITS: u32 = 0x7f80_0000;
/// Largest block radius the shader's private column-sum array holds (block 31).
pub const RMAX: u32 = 15;
/// Workgroup memory the match kernel may use (bytes); lavapipe offers 32 KiB.
pub const WG_BUDGET: u32 = 32 * 1024;

/// Shader source of the match kernel for `nd1` invocations (disparities + 1) and tile `tw`.
pub fn source(nd1: u32, tw: u32) -> String {
    super::SAD_WGSL
        .replace(
            "const ND1: u32 = 33u; // @ND1",
            &format!("const ND1: u32 = {nd1}u; //"),
        )
        .replace(
            "const TW: u32 = 64u; // @TW",
            &format!("const TW: u32 = {tw}u; //"),
        )
}

/// Tile width for `num_disp` disparities on a device offering `wg_bytes` of workgroup
/// memory: the `cost` tile (tw × (num_disp + 1) u32) must fit.
pub fn tile_width(num_disp: u32, wg_bytes: u32) -> Result<u32, GpuError> {
    let nd1 = num_disp + 1;
    let fit = (wg_bytes.min(WG_BUDGET) / 4) / nd1;
    let tw = (fit / 8 * 8).min(64);
    if tw < 8 {
        return Err(GpuError::Limit {
            what: format!("SAD cost tile for {num_disp} disparities (8 columns)"),
            needed: 8 * nd1 as u64 * 4,
            limit_name: "max_compute_workgroup_storage_size",
            limit: wg_bytes as u64,
        });
    }
    Ok(tw)
}

/// Checks a frame against the device limits and returns the tile width.
pub fn plan(info: &GpuInfo, width: usize, height: usize, num_disp: u32) -> Result<u32, GpuError> {
    let tw = tile_width(num_disp, info.max_compute_workgroup_storage_size)?;
    if num_disp + 1 > info.max_compute_invocations_per_workgroup {
        return Err(GpuError::Limit {
            what: format!("SAD workgroup of {} invocations", num_disp + 1),
            needed: num_disp as u64 + 1,
            limit_name: "max_compute_invocations_per_workgroup",
            limit: info.max_compute_invocations_per_workgroup as u64,
        });
    }
    let px = (width * height) as u64 * 4;
    let planes = (stride_words(width) * height) as u64 * 4 * 3;
    for (what, bytes) in [("SAD per-pixel buffer", px), ("SAD image planes", planes)] {
        if bytes > info.max_storage_buffer_binding_size {
            return Err(GpuError::Limit {
                what: format!("{what} for a {width}x{height} frame"),
                needed: bytes,
                limit_name: "max_storage_buffer_binding_size",
                limit: info.max_storage_buffer_binding_size,
            });
        }
    }
    let gx = (width as u64).div_ceil(tw as u64);
    let gy = (height as u64).div_ceil(16);
    let lim = info.max_compute_workgroups_per_dimension as u64;
    if gx > lim || gy > lim || (width as u64).div_ceil(256) > lim {
        return Err(GpuError::Limit {
            what: format!("SAD dispatch for a {width}x{height} frame"),
            needed: gx.max(gy),
            limit_name: "max_compute_workgroups_per_dimension",
            limit: lim,
        });
    }
    Ok(tw)
}

#[allow(dead_code)] // `pre`, `dint`: device-only scratch kept alive by the bind group
struct Buffers {
    width: usize,
    height: usize,
    params: wgpu::Buffer,
    src: wgpu::Buffer,
    pre: wgpu::Buffer,
    disp: wgpu::Buffer,
    conf: wgpu::Buffer,
    dint: wgpu::Buffer,
    rbest: wgpu::Buffer,
    staging: wgpu::Buffer,
    bind: wgpu::BindGroup,
}

/// The GPU SAD matcher: scratch only (buffers, pipelines through the [`Gpu`] cache).
pub struct GpuSad {
    gpu: Arc<Gpu>,
    layout: Arc<crate::gpu::context::KernelLayout>,
    bufs: Option<Buffers>,
    packed: Vec<u32>,
}

/// What the matcher reads back: disparities (f32, +inf = invalid) and confidences.
pub struct SadOutput {
    pub disp: Vec<f32>,
    pub conf: Vec<f32>,
}

impl GpuSad {
    pub fn new(gpu: Arc<Gpu>) -> Self {
        let entry = |binding: u32, ty: wgpu::BufferBindingType| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        };
        use wgpu::BufferBindingType as B;
        let rw = B::Storage { read_only: false };
        let layout = gpu.layout(
            "vigil.sad.layout",
            &[
                entry(0, B::Uniform),
                entry(1, B::Storage { read_only: true }),
                entry(2, rw),
                entry(3, rw),
                entry(4, rw),
                entry(5, rw),
                entry(6, rw),
            ],
        );
        Self {
            gpu,
            layout,
            bufs: None,
            packed: Vec::new(),
        }
    }

    pub fn gpu(&self) -> &Arc<Gpu> {
        &self.gpu
    }

    /// The packed left/right input planes (rectification writes here).
    pub fn src_buffer(&mut self, width: usize, height: usize) -> Result<&wgpu::Buffer, GpuError> {
        self.ensure_buffers(width, height)?;
        Ok(&self.bufs.as_ref().expect("ensured").src)
    }

    fn ensure_buffers(&mut self, width: usize, height: usize) -> Result<(), GpuError> {
        if let Some(b) = &self.bufs {
            if b.width == width && b.height == height {
                return Ok(());
            }
        }
        let plane = (stride_words(width) * height) as u64 * 4;
        let px = (width * height) as u64 * 4;
        self.gpu.check_binding("SAD image planes", plane * 3)?;
        self.gpu.check_binding("SAD per-pixel buffer", px)?;
        let d = &self.gpu.device;
        let mk = |label: &str, size: u64, usage: wgpu::BufferUsages| {
            d.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: size.max(16),
                usage,
                mapped_at_creation: false,
            })
        };
        use wgpu::BufferUsages as U;
        let st = U::STORAGE | U::COPY_DST | U::COPY_SRC;
        let params = mk("vigil.sad.params", 80, U::UNIFORM | U::COPY_DST);
        let src = mk("vigil.sad.src", plane * 2, st);
        let pre = mk("vigil.sad.pre", plane * 3, st);
        let disp = mk("vigil.sad.disp", px, st);
        let conf = mk("vigil.sad.conf", px, st);
        let dint = mk("vigil.sad.dint", px, st);
        let rbest = mk("vigil.sad.rbest", px, st);
        let staging = mk("vigil.sad.staging", px * 2, U::MAP_READ | U::COPY_DST);
        let bufs = [&params, &src, &pre, &disp, &conf, &dint, &rbest];
        let entries: Vec<wgpu::BindGroupEntry> = bufs
            .iter()
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupEntry {
                binding: i as u32,
                resource: b.as_entire_binding(),
            })
            .collect();
        let bind = d.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("vigil.sad.bind"),
            layout: &self.layout.bind_group,
            entries: &entries,
        });
        self.bufs = Some(Buffers {
            width,
            height,
            params,
            src,
            pre,
            disp,
            conf,
            dint,
            rbest,
            staging,
            bind,
        });
        Ok(())
    }

    /// Uploads the pair (already checked: same size, valid parameters) and matches.
    pub fn run(
        &mut self,
        left: &crate::image::Gray8,
        right: &crate::image::Gray8,
        u: &SadUniform,
    ) -> Result<SadOutput, GpuError> {
        let (w, h) = (left.width, left.height);
        self.ensure_buffers(w, h)?;
        let plane = (stride_words(w) * h * 4) as u64;
        {
            let b = self.bufs.as_ref().expect("ensured");
            pack_rows(w, h, &left.data, &mut self.packed);
            self.gpu
                .queue
                .write_buffer(&b.src, 0, bytemuck::cast_slice(&self.packed));
            pack_rows(w, h, &right.data, &mut self.packed);
            self.gpu
                .queue
                .write_buffer(&b.src, plane, bytemuck::cast_slice(&self.packed));
        }
        self.run_with(w, h, u, |_enc| {})
    }

    /// Matches what is in the source planes after `record` has added its passes (e.g. the
    /// rectification) to the command encoder.
    pub fn run_with(
        &mut self,
        w: usize,
        h: usize,
        u: &SadUniform,
        record: impl FnOnce(&mut wgpu::CommandEncoder),
    ) -> Result<SadOutput, GpuError> {
        let tw = plan(&self.gpu.info, w, h, u.num_disp)?;
        self.ensure_buffers(w, h)?;
        let nd1 = u.num_disp + 1;
        let key = format!("vigil.sad.nd{nd1}.tw{tw}");
        let lay = Some(&self.layout.pipeline);
        let pre_p = self
            .gpu
            .pipeline_with_layout("vigil.sad", "sad_prefilter", lay, || source(33, 64));
        let chk_p = self
            .gpu
            .pipeline_with_layout("vigil.sad", "sad_check", lay, || source(33, 64));
        let mat_p = self
            .gpu
            .pipeline_with_layout(&key, "sad_match", lay, || source(nd1, tw));
        let b = self.bufs.as_ref().expect("ensured");
        let q = &self.gpu.queue;
        q.write_buffer(&b.params, 0, bytemuck::bytes_of(u));
        let mut enc = self
            .gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("vigil.sad"),
            });
        record(&mut enc);
        if u.lr_tol >= 0 {
            enc.clear_buffer(&b.rbest, 0, None);
        }
        let dispatch =
            |enc: &mut wgpu::CommandEncoder, p: &wgpu::ComputePipeline, gx: u32, gy: u32| {
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("vigil.sad.pass"),
                    timestamp_writes: None,
                });
                pass.set_pipeline(p);
                pass.set_bind_group(0, &b.bind, &[]);
                pass.dispatch_workgroups(gx, gy, 1);
            };
        dispatch(
            &mut enc,
            &pre_p,
            (stride_words(w) as u32).div_ceil(64),
            h as u32,
        );
        dispatch(
            &mut enc,
            &mat_p,
            (w as u32).div_ceil(tw),
            (h as u32).div_ceil(u.strip_h),
        );
        if u.lr_tol >= 0 {
            dispatch(&mut enc, &chk_p, (w as u32).div_ceil(64), h as u32);
        }
        let px = (w * h * 4) as u64;
        enc.copy_buffer_to_buffer(&b.disp, 0, &b.staging, 0, px);
        enc.copy_buffer_to_buffer(&b.conf, 0, &b.staging, px, px);
        q.submit(Some(enc.finish()));
        let bytes = self.gpu.read_buffer(&b.staging, px * 2)?;
        let mut disp: Vec<f32> = bytemuck::pod_collect_to_vec(&bytes[..px as usize]);
        disp.truncate(w * h);
        let conf: Vec<f32> = bytemuck::pod_collect_to_vec(&bytes[px as usize..]);
        Ok(SadOutput { disp, conf })
    }
}
