//! `vigil.rectify`: undistort + rectify both views on the GPU (shaders/rectify.wgsl) from
//! the remap tables of a [`Rectification`], uploaded once. The pass is recorded into the
//! matcher's command encoder and writes the matcher's input planes, so the rectified pair
//! never leaves the GPU.

use crate::error::GpuError;
use crate::geometry::Rectification;
use crate::gpu::params::{pack_rows, stride_words};
use crate::gpu::readback::{pass_writes, PassTimer};
use crate::gpu::Gpu;
use crate::image::Gray8;
use bytemuck::{Pod, Zeroable};
use std::sync::Arc;

/// Mirrors `RectUniform` in shaders/rectify.wgsl (8 × u32 = 32 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq, Eq)]
pub(crate) struct RectUniform {
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// u32 words per packed output row.
    pub stride: u32,
    /// u32 words per packed plane (the right image starts this many words after the left).
    pub plane: u32,
    /// Padding to the WGSL struct's size (zero).
    pub pad: [u32; 4],
}

/// The WGSL source of the rectify kernel.
pub fn source() -> String {
    super::RECTIFY_WGSL.to_string()
}

/// GPU rectifier for one calibration: remap tables and the raw-input buffer.
pub(crate) struct GpuRectify {
    gpu: Arc<Gpu>,
    layout: Arc<crate::gpu::context::KernelLayout>,
    width: usize,
    height: usize,
    params: wgpu::Buffer,
    raw: wgpu::Buffer,
    maps: wgpu::Buffer,
    bind: Option<(wgpu::Buffer, wgpu::BindGroup)>,
    packed: Vec<u32>,
}

impl GpuRectify {
    /// Uploads the tables of `r` (once).
    pub fn new(gpu: Arc<Gpu>, r: &Rectification) -> Result<Self, GpuError> {
        use wgpu::BufferBindingType as B;
        let ro = B::Storage { read_only: true };
        let layout = gpu.buffer_layout(
            "vigil.rectify.layout",
            &[B::Uniform, ro, ro, B::Storage { read_only: false }],
        );
        let (w, h) = (r.width, r.height);
        let map_bytes = (w * h * 4 * 4) as u64;
        let plane = (stride_words(w) * h * 4) as u64;
        gpu.check_binding("rectification tables", map_bytes)?;
        gpu.check_binding("rectification input planes", plane * 2)?;
        use wgpu::BufferUsages as U;
        let mk = |label: &str, size: u64, usage: wgpu::BufferUsages| gpu.buffer(label, size, usage);
        let params = mk("vigil.rectify.params", 32, U::UNIFORM | U::COPY_DST);
        let raw = mk("vigil.rectify.raw", plane * 2, U::STORAGE | U::COPY_DST);
        let maps = mk("vigil.rectify.maps", map_bytes, U::STORAGE | U::COPY_DST);
        for (k, m) in r.maps.iter().enumerate() {
            gpu.queue
                .write_buffer(&maps, (k * w * h * 4) as u64, bytemuck::cast_slice(m));
        }
        let ru = RectUniform {
            width: w as u32,
            height: h as u32,
            stride: stride_words(w) as u32,
            plane: (stride_words(w) * h) as u32,
            pad: [0; 4],
        };
        gpu.queue.write_buffer(&params, 0, bytemuck::bytes_of(&ru));
        Ok(Self {
            gpu,
            layout,
            width: w,
            height: h,
            params,
            raw,
            maps,
            bind: None,
            packed: Vec::new(),
        })
    }

    /// Queues the raw pair for upload (sizes already checked against the calibration).
    pub fn upload(&mut self, left: &Gray8, right: &Gray8) -> Result<(), GpuError> {
        let (w, h) = (self.width, self.height);
        let plane = (stride_words(w) * h * 4) as u64;
        pack_rows(w, h, &left.data, &mut self.packed);
        self.gpu
            .queue
            .write_buffer(&self.raw, 0, bytemuck::cast_slice(&self.packed));
        pack_rows(w, h, &right.data, &mut self.packed);
        self.gpu
            .queue
            .write_buffer(&self.raw, plane, bytemuck::cast_slice(&self.packed));
        Ok(())
    }

    /// Records the rectify pass writing both packed planes of `dst` (timed with `timer`).
    pub fn record(
        &mut self,
        enc: &mut wgpu::CommandEncoder,
        dst: &wgpu::Buffer,
        mut timer: Option<&mut PassTimer>,
    ) {
        let stale = match &self.bind {
            Some((b, _)) => b != dst,
            None => true,
        };
        if stale {
            let bind = self.gpu.bind_buffers(
                "vigil.rectify.bind",
                &self.layout,
                &[&self.params, &self.raw, &self.maps, dst],
            );
            self.bind = Some((dst.clone(), bind));
        }
        let pl = self.gpu.pipeline_with_layout(
            "vigil.rectify",
            "rectify",
            Some(&self.layout.pipeline),
            source,
        );
        let (_, bind) = self.bind.as_ref().expect("set");
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("vigil.rectify.pass"),
            timestamp_writes: pass_writes(&mut timer, "vigil.rectify"),
        });
        pass.set_pipeline(&pl);
        pass.set_bind_group(0, bind, &[]);
        pass.dispatch_workgroups(
            (stride_words(self.width) as u32).div_ceil(64),
            self.height as u32,
            2,
        );
    }
}
