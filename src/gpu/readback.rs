//! Asynchronous read-back and GPU pass timestamps.
//!
//! [`ReadbackRing`]: staging buffers reused round-robin. A frame records the copies of its
//! results into one free slot ([`ReadbackRing::stage`]), submits, starts the map
//! ([`ReadbackRing::map`]) and later collects the bytes ([`ReadbackRing::read`]), which
//! waits for that submission only (not for the whole device) — or polls without blocking
//! ([`ReadbackRing::ready`]). Several frames may be in flight at once; a slot is reused once
//! it has been read.
//!
//! [`PassTimer`]: timestamp queries around compute passes (where the device has
//! `TIMESTAMP_QUERY`), resolved into a buffer that is read back with the frame's results,
//! so timing a frame costs no extra submit or read-back.

use crate::error::GpuError;
use crate::gpu::Gpu;
use std::sync::atomic::{AtomicBool, Ordering as AtomicOrdering};
use std::sync::mpsc::{channel, Receiver};
use std::sync::Arc;

/// Copies start at multiples of this within a staging slot.
const ALIGN: u64 = 8;

type MapResult = Result<(), wgpu::BufferAsyncError>;

struct Slot {
    buf: wgpu::Buffer,
    size: u64,
    /// Regions (offset, length) staged into the slot, while it is in use.
    regions: Option<Vec<(u64, u64)>>,
    index: Option<wgpu::SubmissionIndex>,
    rx: Option<Receiver<MapResult>>,
    /// The map result, once seen by [`ReadbackRing::ready`].
    done: Option<MapResult>,
    /// Bytes mapped (from 0).
    mapped: u64,
    /// Set when the slot's [`Ticket`] is dropped unread: the slot is reclaimed once the GPU
    /// is done with it.
    abandoned: Arc<AtomicBool>,
}

/// A staged read-back: which slot holds it. Read it with [`ReadbackRing::read`]. A ticket
/// dropped unread gives its slot back to the ring once the GPU is done with it (the next
/// [`ReadbackRing::stage`] or [`ReadbackRing::reserve`] reclaims it), so a host that
/// abandons a frame does not grow the ring.
#[derive(Debug)]
#[must_use = "a staged read-back keeps its slot until it is read or dropped"]
pub struct Ticket {
    slot: usize,
    abandoned: Arc<AtomicBool>,
    /// False once [`ReadbackRing::read`] consumed it.
    live: bool,
}

impl PartialEq for Ticket {
    fn eq(&self, other: &Self) -> bool {
        self.slot == other.slot
    }
}

impl Eq for Ticket {}

impl Drop for Ticket {
    fn drop(&mut self) {
        if self.live {
            self.abandoned.store(true, AtomicOrdering::Release);
        }
    }
}

/// A slot taken by [`ReadbackRing::reserve`]: copy region `i` into `buffer` at
/// `offsets[i]`.
#[must_use = "a reserved read-back keeps its slot until it is read"]
pub struct Reserved {
    /// Read it with [`ReadbackRing::read`] (after [`ReadbackRing::map`]).
    pub ticket: Ticket,
    /// The slot's staging buffer.
    pub buffer: wgpu::Buffer,
    /// Byte offset of each region in `buffer`.
    pub offsets: Vec<u64>,
}

/// Staging buffers for read-backs, reused round-robin (see the module docs).
pub struct ReadbackRing {
    gpu: Arc<Gpu>,
    label: String,
    slots: Vec<Slot>,
}

impl ReadbackRing {
    /// An empty ring; slots are made on demand (one per read-back in flight).
    pub fn new(gpu: Arc<Gpu>, label: &str) -> Self {
        Self {
            gpu,
            label: label.to_string(),
            slots: Vec::new(),
        }
    }

    /// Staging slots made so far (the most read-backs that were in flight at once).
    pub fn slots(&self) -> usize {
        self.slots.len()
    }

    /// Records into `enc` the copies of `regions` (buffer, byte offset, byte length; offsets
    /// and lengths multiples of 4) into a free slot, back to back.
    pub fn stage(
        &mut self,
        enc: &mut wgpu::CommandEncoder,
        regions: &[(&wgpu::Buffer, u64, u64)],
    ) -> Result<Ticket, GpuError> {
        for &(_, off, len) in regions {
            if off % 4 != 0 || len % 4 != 0 {
                return Err(GpuError::Param {
                    field: "read-back region",
                    reason: format!("offset {off} and length {len} must be multiples of 4"),
                });
            }
        }
        let lens: Vec<u64> = regions.iter().map(|r| r.2).collect();
        let slot = self.reserve(&lens)?;
        for (&(src, off, len), &dst) in regions.iter().zip(&slot.offsets) {
            if len > 0 {
                enc.copy_buffer_to_buffer(src, off, &slot.buffer, dst, len);
            }
        }
        Ok(slot.ticket)
    }

    /// Takes a free slot with room for regions of `lens` bytes (multiples of 4), back to
    /// back, for a caller that records its own copies into it (e.g. one region copied
    /// between two passes): [`Reserved::buffer`] at [`Reserved::offsets`]. Then
    /// [`Self::map`] after the submit and [`Self::read`], as for [`Self::stage`].
    pub fn reserve(&mut self, lens: &[u64]) -> Result<Reserved, GpuError> {
        let mut layout = Vec::with_capacity(lens.len());
        let mut total = 0u64;
        for &len in lens {
            if len % 4 != 0 {
                return Err(GpuError::Param {
                    field: "read-back region",
                    reason: format!("length {len} must be a multiple of 4"),
                });
            }
            layout.push((total, len));
            total += len.div_ceil(ALIGN) * ALIGN;
        }
        let total = total.max(ALIGN);
        self.reclaim();
        let slot = match self.slots.iter().position(|s| s.regions.is_none()) {
            Some(i) => i,
            None => {
                self.slots.push(self.make_slot(total));
                self.slots.len() - 1
            }
        };
        if self.slots[slot].size < total {
            self.slots[slot] = self.make_slot(total);
        }
        let s = &mut self.slots[slot];
        let offsets = layout.iter().map(|&(o, _)| o).collect();
        s.regions = Some(layout);
        s.index = None;
        s.rx = None;
        s.done = None;
        s.abandoned = Arc::new(AtomicBool::new(false));
        Ok(Reserved {
            ticket: Ticket {
                slot,
                abandoned: s.abandoned.clone(),
                live: true,
            },
            buffer: s.buf.clone(),
            offsets,
        })
    }

    fn make_slot(&self, size: u64) -> Slot {
        let buf = self.gpu.buffer(
            &format!("{}.staging", self.label),
            size,
            wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        );
        Slot {
            buf,
            size: size.max(16),
            regions: None,
            index: None,
            rx: None,
            done: None,
            mapped: 0,
            abandoned: Arc::new(AtomicBool::new(false)),
        }
    }

    /// Frees the slots whose tickets were dropped unread and that the GPU is done with:
    /// never mapped (a later submission orders after their copies), or mapped and the map
    /// complete (then unmapped). A map still in flight keeps its slot until a later call.
    fn reclaim(&mut self) {
        if !self
            .slots
            .iter()
            .any(|s| s.regions.is_some() && s.abandoned.load(AtomicOrdering::Acquire))
        {
            return;
        }
        let _ = self.gpu.device.poll(wgpu::PollType::Poll);
        for s in &mut self.slots {
            if s.regions.is_none() || !s.abandoned.load(AtomicOrdering::Acquire) {
                continue;
            }
            if s.rx.is_none() {
                // Never mapped: nothing of the GPU's holds it.
                s.regions = None;
                s.index = None;
                continue;
            }
            if s.done.is_none() {
                s.done = s.rx.as_ref().and_then(|rx| rx.try_recv().ok());
            }
            if let Some(r) = &s.done {
                // Unmap only what was mapped (a failed map left the buffer unmapped).
                if r.is_ok() {
                    s.buf.unmap();
                }
                s.regions = None;
                s.index = None;
                s.rx = None;
                s.done = None;
            }
        }
    }

    /// Starts mapping the slot of `t` once `index` (the submission holding its copies) is
    /// done. Call it right after the submit.
    pub fn map(&mut self, t: &Ticket, index: wgpu::SubmissionIndex) {
        let s = &mut self.slots[t.slot];
        let len = s.regions.as_ref().map_or(0, |r| {
            r.last()
                .map_or(0, |&(o, l)| (o + l).div_ceil(ALIGN) * ALIGN)
        });
        let (tx, rx) = channel();
        s.mapped = len.max(ALIGN);
        s.buf
            .slice(..s.mapped)
            .map_async(wgpu::MapMode::Read, move |r| {
                let _ = tx.send(r);
            });
        s.index = Some(index);
        s.rx = Some(rx);
    }

    /// True when the read-back of `t` is complete (polls the device without blocking).
    pub fn ready(&mut self, t: &Ticket) -> bool {
        let _ = self.gpu.device.poll(wgpu::PollType::Poll);
        let s = &mut self.slots[t.slot];
        if s.done.is_none() {
            if let Some(r) = s.rx.as_ref().and_then(|rx| rx.try_recv().ok()) {
                s.done = Some(r);
            }
        }
        s.done.is_some()
    }

    /// Waits for the submission of `t` (only that one) and copies out its regions, in the
    /// order they were staged; the slot is free again afterwards.
    pub fn read(&mut self, t: Ticket) -> Result<Vec<Vec<u8>>, GpuError> {
        self.read_with(t, |regions| regions.iter().map(|r| r.to_vec()).collect())
    }

    /// As [`Self::read`], but hands the mapped regions (in the order they were staged) to
    /// `f` instead of copying them out, so a caller that decodes them (e.g. into typed
    /// vectors with [`to_vec_of`]) copies each byte once.
    pub fn read_with<R>(
        &mut self,
        mut t: Ticket,
        f: impl FnOnce(&[&[u8]]) -> R,
    ) -> Result<R, GpuError> {
        t.live = false;
        let s = &mut self.slots[t.slot];
        let (Some(rx), Some(index)) = (s.rx.take(), s.index.take()) else {
            s.regions = None;
            return Err(GpuError::Readback(
                "read-back read before it was mapped (call ReadbackRing::map after the submit)"
                    .into(),
            ));
        };
        let regions = s.regions.take().unwrap_or_default();
        let got = match s.done.take().map_or_else(|| rx.try_recv().ok(), Some) {
            Some(r) => r,
            None => {
                self.gpu.wait_for(Some(index))?;
                rx.recv().map_err(|e| GpuError::Readback(e.to_string()))?
            }
        };
        got.map_err(GpuError::Map)?;
        let out = {
            let view = s
                .buf
                .slice(..s.mapped)
                .get_mapped_range()
                .map_err(GpuError::MapRange);
            let view = match view {
                Ok(v) => v,
                Err(e) => {
                    s.buf.unmap();
                    return Err(e);
                }
            };
            let parts: Vec<&[u8]> = regions
                .iter()
                .map(|&(o, l)| &view[o as usize..(o + l) as usize])
                .collect();
            f(&parts)
        };
        s.buf.unmap();
        self.gpu.note_readback();
        Ok(out)
    }
}

/// Timestamp queries around compute passes (see the module docs). `None` from
/// [`PassTimer::new`] when the device has no `TIMESTAMP_QUERY`.
pub struct PassTimer {
    set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    capacity: u32,
    labels: Vec<&'static str>,
    period_ns: f64,
}

/// One timed pass: its label and GPU time (ms).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PassTime {
    /// The pass's label.
    pub pass: &'static str,
    /// GPU time (ms) from the timestamps around it.
    pub ms: f64,
}

impl PassTimer {
    /// Room for `passes` timed passes per frame.
    pub fn new(gpu: &Gpu, passes: u32) -> Option<Self> {
        if !gpu
            .device
            .features()
            .contains(wgpu::Features::TIMESTAMP_QUERY)
        {
            return None;
        }
        let capacity = passes.max(1);
        let set = gpu.device.create_query_set(&wgpu::QuerySetDescriptor {
            label: Some("vigil.timer"),
            ty: wgpu::QueryType::Timestamp,
            count: 2 * capacity,
        });
        let resolve = gpu.buffer(
            "vigil.timer.resolve",
            16 * capacity as u64,
            wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
        );
        Some(Self {
            set,
            resolve,
            capacity,
            labels: Vec::new(),
            period_ns: gpu.queue.get_timestamp_period() as f64,
        })
    }

    /// Starts a new frame (forgets the passes of the last one).
    pub(crate) fn reset(&mut self) {
        self.labels.clear();
    }

    /// The timestamp writes of the next pass, labelled `pass` (`None` once full).
    pub fn writes(&mut self, pass: &'static str) -> Option<wgpu::ComputePassTimestampWrites<'_>> {
        let i = self.labels.len() as u32;
        if i >= self.capacity {
            return None;
        }
        self.labels.push(pass);
        Some(wgpu::ComputePassTimestampWrites {
            query_set: &self.set,
            beginning_of_pass_write_index: Some(2 * i),
            end_of_pass_write_index: Some(2 * i + 1),
        })
    }

    /// Records the resolve of this frame's queries; returns the region to read back
    /// (buffer, offset, length) for [`ReadbackRing::stage`].
    pub(crate) fn resolve(&self, enc: &mut wgpu::CommandEncoder) -> (&wgpu::Buffer, u64, u64) {
        let n = self.labels.len() as u32;
        if n > 0 {
            enc.resolve_query_set(&self.set, 0..2 * n, &self.resolve, 0);
        }
        (&self.resolve, 0, 16 * n as u64)
    }

    /// The pass times from the read-back bytes of [`Self::resolve`].
    pub(crate) fn decode(&self, bytes: &[u8]) -> Vec<PassTime> {
        let ticks: Vec<u64> = bytes
            .chunks_exact(8)
            .map(|c| u64::from_le_bytes(c.try_into().expect("8 bytes")))
            .collect();
        self.labels
            .iter()
            .zip(ticks.chunks_exact(2))
            .map(|(&pass, t)| PassTime {
                pass,
                ms: t[1].saturating_sub(t[0]) as f64 * self.period_ns * 1e-6,
            })
            .collect()
    }
}

/// The timestamp writes of the next pass, if a timer is given and has room.
pub(crate) fn pass_writes<'a>(
    timer: &'a mut Option<&mut PassTimer>,
    pass: &'static str,
) -> Option<wgpu::ComputePassTimestampWrites<'a>> {
    timer.as_deref_mut().and_then(|t| t.writes(pass))
}

/// `bytes` as a vector of `T`: one copy when `bytes` is aligned for `T` (a mapped read-back
/// region is), else the element-wise copy. A trailing partial element is dropped.
pub fn to_vec_of<T: bytemuck::Pod>(bytes: &[u8]) -> Vec<T> {
    let n = bytes.len() / std::mem::size_of::<T>() * std::mem::size_of::<T>();
    match bytemuck::try_cast_slice::<u8, T>(&bytes[..n]) {
        Ok(v) => v.to_vec(),
        Err(_) => bytemuck::pod_collect_to_vec(&bytes[..n]),
    }
}

#[cfg(test)]
mod tests {
    use super::to_vec_of;

    #[test]
    fn to_vec_of_decodes_aligned_and_unaligned_bytes_alike() {
        let words: Vec<u32> = (0..257u32).map(|v| v.wrapping_mul(0x9e37_79b9)).collect();
        let bytes: Vec<u8> = bytemuck::cast_slice(&words).to_vec();
        assert_eq!(to_vec_of::<u32>(&bytes), words);
        // The same bytes one byte off alignment (the element-wise path), with a trailing
        // partial element that is dropped.
        let mut shifted = vec![0u8];
        shifted.extend_from_slice(&bytes);
        shifted.push(7);
        assert_eq!(to_vec_of::<u32>(&shifted[1..]), words);
        let f: Vec<f32> = to_vec_of(&bytes[..8]);
        assert_eq!(f.len(), 2);
        assert_eq!(f[0].to_bits(), words[0]);
    }
}
