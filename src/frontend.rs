//! The sonar image front end: median → histogram levels → double threshold with 8-connected
//! hysteresis → connected components with per-component sums.
//!
//! One call = one frame: on the GPU it is one submit and one read-back (the component list);
//! on the CPU reference path the same stages run in the same order with the same integer
//! arithmetic, so both give identical [`FrontEndOutput`]s.
//!
//! Sequences can run ahead: [`FrontEnd::submit`] starts a frame on the GPU (its read-back
//! staged in a ring slot) and returns at once, [`FrontEnd::collect`] waits for that frame
//! and decodes it, so frame n + 1 runs on the GPU while the caller's CPU stages of frame n
//! run ([`FrameSource`] is the interface the sequence runners take; [`overlap_enabled`]
//! reads the `VIGIL_OVERLAP` switch). The output is the same either way.
//!
//! Hysteresis is computed through labelling: the 8-connected components of the "≥ low" mask
//! are found first; a component is kept iff it contains a seed pixel (≥ high). That is
//! exactly the set of pixels ≥ low connected to a seed, without an iteration count.

pub use crate::params::frontend::*;

use crate::image::Gray8;
use crate::sonar::frame::Geometry;

/// Errors of one front-end frame.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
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

    /// Starts one frame: on the GPU it is uploaded, encoded and submitted, and its
    /// read-back staged, without waiting; on the CPU (or for a frame beyond a device limit)
    /// it is computed here. Finish it with [`Self::collect`]; the output is [`Self::run`]'s.
    pub fn submit(
        &mut self,
        img: &Gray8,
        params: &FrontEndParams,
        rb: Readback,
    ) -> Result<PendingFrame, FrontEndError> {
        use crate::gpu::kernels::frontend::Stages;
        params.validate()?;
        let done = |o| Ok(PendingFrame(Pending::Done(o)));
        let Some(g) = &mut self.gpu else {
            return done(crate::cpu::frontend::run(img, params, rb)?);
        };
        match g.submit(img, params, rb, Stages::All) {
            Ok(p) => Ok(PendingFrame(Pending::Gpu(Box::new(p), *params, rb))),
            Err(e)
                if self
                    .fallback
                    .take(&e, img.width, img.height, "the front end") =>
            {
                done(crate::cpu::frontend::run(img, params, rb)?)
            }
            Err(e) => Err(e.into()),
        }
    }

    /// Waits for a frame started by [`Self::submit`] (only its own GPU work) and decodes
    /// it. The frames the GPU cannot finish exactly (loop limit, component overflow) are
    /// completed here as in [`Self::run`].
    pub fn collect(&mut self, frame: PendingFrame) -> Result<FrontEndOutput, FrontEndError> {
        let (mut p, params, rb) = match frame.0 {
            Pending::Done(o) => return Ok(o),
            Pending::Gpu(p, params, rb) => (*p, params, rb),
        };
        let img = p.take_image();
        let g = self
            .gpu
            .as_mut()
            .expect("a GPU frame comes from a GPU front end");
        match g.collect_with(p, &img) {
            Err(e)
                if self
                    .fallback
                    .take(&e, img.width, img.height, "the front end") =>
            {
                Ok(crate::cpu::frontend::run(&img, &params, rb)?)
            }
            r => Ok(r?),
        }
    }

    /// Frames that exceeded a device limit and ran on the CPU twin instead.
    pub fn cpu_fallback_frames(&self) -> usize {
        self.fallback.frames()
    }
}

/// A frame started by [`FrontEnd::submit`]; finish it with [`FrontEnd::collect`] on the
/// same front end.
#[must_use = "a submitted frame holds its read-back slot until it is collected"]
pub struct PendingFrame(Pending);

enum Pending {
    /// On the GPU, with the parameters for a CPU-twin fallback.
    Gpu(
        Box<crate::gpu::kernels::frontend::Pending>,
        FrontEndParams,
        Readback,
    ),
    /// Already computed (CPU, or a frame beyond a device limit).
    Done(FrontEndOutput),
}

/// `VIGIL_OVERLAP=0` turns the frame overlap of the sequence runners off (`vigil cml run`
/// on a frame folder, `vigil sonar segment`, the `sonar.frontend.seq` bench row): each
/// frame's front end then runs after the CPU stages of the one before. Any other value, or
/// none, keeps it on. The outputs are identical either way.
pub fn overlap_enabled() -> bool {
    std::env::var("VIGIL_OVERLAP").map_or(true, |v| v.trim() != "0")
}

/// A front end as the sequence runners drive it: [`submit`](Self::submit) frame n + 1,
/// then [`collect`](Self::collect) frame n and run its CPU stages, so the two overlap.
/// Frames are collected in the order they were submitted.
pub trait FrameSource {
    /// A submitted frame.
    type Pending;
    /// The front end's error.
    type Error: std::fmt::Display;
    /// Starts a frame of geometry `g`.
    fn submit(&mut self, img: &Gray8, g: &Geometry) -> Result<Self::Pending, Self::Error>;
    /// Finishes a submitted frame.
    fn collect(&mut self, p: Self::Pending) -> Result<FrontEndOutput, Self::Error>;
}

/// A [`FrontEnd`] with the parameters of a sequence: `per_geometry` takes each frame's
/// range axis from its geometry ([`FrontEndParams::for_geometry`], as `vigil sonar
/// segment` does); otherwise the parameters are used as they are (`vigil cml run`).
pub struct SequenceFrontEnd<'a> {
    /// The front end.
    pub fe: &'a mut FrontEnd,
    /// The parameters (validated at each submit).
    pub params: FrontEndParams,
    /// What to read back.
    pub rb: Readback,
    /// Adapt the parameters to each frame's geometry.
    pub per_geometry: bool,
}

impl FrameSource for SequenceFrontEnd<'_> {
    type Pending = PendingFrame;
    type Error = FrontEndError;
    fn submit(&mut self, img: &Gray8, g: &Geometry) -> Result<PendingFrame, FrontEndError> {
        let p = if self.per_geometry {
            self.params.for_geometry(g)
        } else {
            self.params
        };
        self.fe.submit(img, &p, self.rb)
    }
    fn collect(&mut self, p: PendingFrame) -> Result<FrontEndOutput, FrontEndError> {
        self.fe.collect(p)
    }
}

/// A front end given as a closure (`|img| ...`): runs the whole frame at submit.
pub struct Immediate<F>(pub F);

impl<F, E> FrameSource for Immediate<F>
where
    F: FnMut(&Gray8) -> Result<FrontEndOutput, E>,
    E: std::fmt::Display,
{
    type Pending = FrontEndOutput;
    type Error = E;
    fn submit(&mut self, img: &Gray8, _: &Geometry) -> Result<FrontEndOutput, E> {
        (self.0)(img)
    }
    fn collect(&mut self, p: FrontEndOutput) -> Result<FrontEndOutput, E> {
        Ok(p)
    }
}
