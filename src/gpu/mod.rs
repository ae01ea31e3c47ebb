//! Everything that talks to wgpu: the [`Gpu`] context, the execution choice [`Exec`], and one
//! module per WGSL kernel under [`kernels`].

pub mod context;
pub mod kernels;
pub mod params;
pub(crate) mod readback;

pub use context::{Exec, Gpu, GpuCounters, GpuInfo};
pub use readback::{to_vec_of, PassTime, PassTimer, ReadbackRing, Reserved, Ticket};

/// Frames a GPU stage handed to its CPU twin because they exceed a device limit: counts
/// them and says so once, on stderr (the front end, the SAD matcher and the foveator share it).
#[derive(Debug, Default, Clone)]
pub(crate) struct CpuFallback {
    said: bool,
    frames: usize,
}

impl CpuFallback {
    /// If `e` is a device-limit error, notes one frame of `w × h` handed to the CPU (said
    /// the first time, naming `stage`) and returns true; any other error returns false.
    pub fn take(&mut self, e: &crate::error::GpuError, w: usize, h: usize, stage: &str) -> bool {
        let crate::error::GpuError::Limit {
            what,
            needed,
            limit_name,
            limit,
        } = e
        else {
            return false;
        };
        if !self.said {
            self.said = true;
            eprintln!(
                "vigil: {w}x{h} frame: {what} needs {needed} bytes > {limit_name} = {limit}; running {stage} on the CPU for such frames"
            );
        }
        self.frames += 1;
        true
    }

    /// Frames handed to the CPU so far.
    pub fn frames(&self) -> usize {
        self.frames
    }
}
