//! The sonar image front end: median → histogram levels → double threshold with 8-connected
//! hysteresis → connected components with per-component sums.
//!
//! One call = one frame: on the GPU it is one submit and one read-back (the component list);
//! on the CPU reference path the same stages run in the same order with the same integer
//! arithmetic, so both give identical [`FrontEndOutput`]s.
//!
//! Hysteresis is computed through labelling: the 8-connected components of the "≥ low" mask
//! are found first; a component is kept iff it contains a seed pixel (≥ high). That is
//! exactly the set of pixels ≥ low connected to a seed, without an iteration count.

pub use crate::params::frontend::*;

use crate::image::Gray8;

/// Errors of one front-end frame.
#[derive(Debug, thiserror::Error)]
pub enum FrontEndError {
    /// The parameters are invalid.
    #[error(transparent)]
    Param(#[from] ParamError),
    /// A GPU pass or the read-back failed.
    #[error(transparent)]
    Gpu(#[from] crate::error::GpuError),
}

/// The front end on whichever [`Exec`](crate::gpu::Exec) was chosen. Reuse one per stream
/// of frames: GPU buffers are allocated once per frame size.
pub struct FrontEnd {
    gpu: Option<crate::gpu::kernels::frontend::GpuFrontEnd>,
    fallback: crate::gpu::CpuFallback,
}

impl FrontEnd {
    /// A front end on `exec` (GPU kernels built on first use).
    pub fn new(exec: &crate::gpu::Exec) -> Self {
        Self {
            gpu: exec
                .gpu()
                .map(|g| crate::gpu::kernels::frontend::GpuFrontEnd::new(g.clone())),
            fallback: Default::default(),
        }
    }

    /// True when frames run on the GPU.
    pub fn on_gpu(&self) -> bool {
        self.gpu.is_some()
    }

    /// One frame: validated parameters, one submit + one read-back on the GPU.
    pub fn run(
        &mut self,
        img: &Gray8,
        params: &FrontEndParams,
        rb: Readback,
    ) -> Result<FrontEndOutput, FrontEndError> {
        params.validate()?;
        match &mut self.gpu {
            Some(g) => match g.run(img, params, rb, crate::gpu::kernels::frontend::Stages::All) {
                // A frame beyond a device limit runs on the CPU twin (identical result);
                // said once per front end, on stderr.
                Err(e)
                    if self
                        .fallback
                        .take(&e, img.width, img.height, "the front end") =>
                {
                    Ok(crate::cpu::frontend::run(img, params, rb)?)
                }
                r => Ok(r?),
            },
            None => Ok(crate::cpu::frontend::run(img, params, rb)?),
        }
    }

    /// Frames that exceeded a device limit and ran on the CPU twin instead.
    pub fn cpu_fallback_frames(&self) -> usize {
        self.fallback.frames()
    }
}
