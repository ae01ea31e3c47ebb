//! The GPU context: instance → adapter → device/queue, or a host application's own
//! Device + Queue. Pipelines are built once per (kernel, variant) and cached here.

use crate::error::GpuError;
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// How long a read-back may wait before it is reported as a time-out.
pub(crate) const POLL_TIMEOUT: Duration = Duration::from_secs(60);

/// What is known about the adapter (also for a wrapped host device: wgpu keeps its adapter
/// description).
#[derive(Clone, Debug, serde::Serialize)]
pub struct GpuInfo {
    /// Adapter name (e.g. "llvmpipe (LLVM 17.0.6, 256 bits)").
    pub name: String,
    /// Graphics API as wgpu's `Debug` spells it (`Vulkan`, …).
    pub backend: String,
    /// The adapter's kind (lavapipe and llvmpipe report [`wgpu::DeviceType::Cpu`]); JSON
    /// and `Exec::describe` spell it as wgpu's `Debug` does (`Cpu`, `DiscreteGpu`, …).
    #[serde(serialize_with = "debug_string")]
    pub device_type: wgpu::DeviceType,
    /// Driver name.
    pub driver: String,
    /// Driver version and details.
    pub driver_info: String,
    /// Largest storage buffer binding (bytes).
    pub max_storage_buffer_binding_size: u64,
    /// Largest buffer (bytes).
    pub max_buffer_size: u64,
    /// Workgroup shared memory (bytes).
    pub max_compute_workgroup_storage_size: u32,
    /// Most invocations per workgroup.
    pub max_compute_invocations_per_workgroup: u32,
    /// Most workgroups per dispatch dimension.
    pub max_compute_workgroups_per_dimension: u32,
    /// Whether the device has timestamp queries (GPU pass timings).
    pub timestamp_query: bool,
}

fn debug_string<T: std::fmt::Debug, S: serde::Serializer>(v: &T, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(&format!("{v:?}"))
}

/// A wgpu device and queue plus vigil's pipeline cache.
pub struct Gpu {
    /// The device vigil's kernels run on.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// What is known about the adapter.
    pub info: GpuInfo,
    pipelines: Mutex<HashMap<String, Arc<wgpu::ComputePipeline>>>,
    layouts: Mutex<HashMap<String, Arc<KernelLayout>>>,
    submits: AtomicU64,
    readbacks: AtomicU64,
    disk: Option<DiskCache>,
}

/// The compiled pipelines kept on disk between runs (wgpu's `PipelineCache`, Vulkan):
/// read when the device is made, written back when it is dropped after new pipelines
/// were compiled. A cache file that does not check out (another adapter or driver, a
/// torn or corrupted write) is ignored, never fed to the driver.
struct DiskCache {
    cache: wgpu::PipelineCache,
    path: std::path::PathBuf,
    /// New pipelines since the file was read.
    dirty: std::sync::atomic::AtomicBool,
    /// Bytes read from the file (0: none, or it was ignored).
    loaded: usize,
}

/// Where the on-disk pipeline cache lives: `VIGIL_CACHE_DIR`, else
/// `$XDG_CACHE_HOME/vigil`, else `$HOME/.cache/vigil`; `None` when `VIGIL_PIPELINE_CACHE=0`
/// or no directory is known.
pub fn pipeline_cache_dir() -> Option<std::path::PathBuf> {
    if std::env::var("VIGIL_PIPELINE_CACHE").is_ok_and(|v| v == "0") {
        return None;
    }
    let env = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty());
    env("VIGIL_CACHE_DIR")
        .map(std::path::PathBuf::from)
        .or_else(|| env("XDG_CACHE_HOME").map(|d| std::path::PathBuf::from(d).join("vigil")))
        .or_else(|| env("HOME").map(|d| std::path::PathBuf::from(d).join(".cache/vigil")))
}

/// FNV-1a, 64 bits: the cache file's check of its payload.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Magic of vigil's pipeline cache files (then the payload's length and FNV-1a, LE u64s).
const CACHE_MAGIC: &[u8; 8] = b"vigilPC1";

/// The payload of a cache file, when its header and check agree.
fn read_cache_file(path: &std::path::Path) -> Option<Vec<u8>> {
    let bytes = std::fs::read(path).ok()?;
    let (head, payload) = bytes.split_at_checked(24)?;
    let word = |i: usize| u64::from_le_bytes(head[i..i + 8].try_into().expect("8 bytes"));
    (&head[..8] == CACHE_MAGIC && word(8) == payload.len() as u64 && word(16) == fnv1a(payload))
        .then(|| payload.to_vec())
}

/// Writes a cache file whole or not at all (a temporary file renamed over it).
fn write_cache_file(path: &std::path::Path, payload: &[u8]) -> std::io::Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let mut out = Vec::with_capacity(payload.len() + 24);
    out.extend_from_slice(CACHE_MAGIC);
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&fnv1a(payload).to_le_bytes());
    out.extend_from_slice(payload);
    static WRITES: AtomicU64 = AtomicU64::new(0);
    let n = WRITES.fetch_add(1, Ordering::Relaxed);
    let tmp = path.with_extension(format!("tmp{}.{n}", std::process::id()));
    std::fs::write(&tmp, &out)?;
    std::fs::rename(&tmp, path)
}

impl DiskCache {
    /// Opens the cache of `adapter` on `device` (which has `PIPELINE_CACHE`).
    fn open(
        device: &wgpu::Device,
        adapter: &wgpu::AdapterInfo,
        dir: std::path::PathBuf,
    ) -> Option<Self> {
        let path = dir.join(wgpu::util::pipeline_cache_key(adapter)?);
        let data = read_cache_file(&path);
        // SAFETY: `data` is only ever what `PipelineCache::get_data` returned on an adapter
        // with the same `pipeline_cache_key` (the file name), written whole by
        // `write_cache_file` and checked by its length and hash before use; wgpu checks its
        // own header (wgpu version, backend, adapter) and `fallback` makes a rejected blob
        // an empty cache, not an error.
        let cache = unsafe {
            device.create_pipeline_cache(&wgpu::PipelineCacheDescriptor {
                label: Some("vigil.pipeline_cache"),
                data: data.as_deref(),
                fallback: true,
            })
        };
        Some(Self {
            cache,
            path,
            dirty: std::sync::atomic::AtomicBool::new(false),
            loaded: data.map_or(0, |d| d.len()),
        })
    }

    /// Writes the cache back when new pipelines were compiled (errors: one stderr line; a
    /// cache is never worth failing a run for).
    fn save(&self) {
        if !self.dirty.swap(false, Ordering::Relaxed) {
            return;
        }
        if let Some(data) = self.cache.get_data() {
            if let Err(e) = write_cache_file(&self.path, &data) {
                eprintln!(
                    "vigil: pipeline cache not saved to {}: {e}",
                    self.path.display()
                );
            }
        }
    }
}

impl Drop for Gpu {
    fn drop(&mut self) {
        if let Some(d) = &self.disk {
            d.save();
        }
    }
}

/// How often vigil's own kernels submitted work and read results back through this context
/// ([`Gpu::submit`], `ReadbackRing::read`): the VISTA frame path
/// makes one of each per frame, and a test holds it to that.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct GpuCounters {
    /// Command buffers submitted.
    pub submits: u64,
    /// Buffers mapped and read back.
    pub readbacks: u64,
}

impl std::ops::Sub for GpuCounters {
    type Output = GpuCounters;
    fn sub(self, o: GpuCounters) -> GpuCounters {
        GpuCounters {
            submits: self.submits - o.submits,
            readbacks: self.readbacks - o.readbacks,
        }
    }
}

/// A bind-group layout and the pipeline layout made from it, shared by a kernel family.
pub struct KernelLayout {
    /// The bind-group layout.
    pub bind_group: wgpu::BindGroupLayout,
    /// The pipeline layout over it.
    pub pipeline: wgpu::PipelineLayout,
}

impl std::fmt::Debug for Gpu {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gpu").field("info", &self.info).finish()
    }
}

impl Gpu {
    /// Picks a Vulkan adapter (`VIGIL_ADAPTER=<substring>` chooses by name, case-insensitive)
    /// and creates a device with the adapter's own limits.
    pub fn new() -> Result<Self, GpuError> {
        let filter = std::env::var("VIGIL_ADAPTER")
            .ok()
            .filter(|s| !s.is_empty());
        Self::with_adapter_filter(filter.as_deref())
    }

    /// As [`Gpu::new`] with an explicit name filter.
    pub(crate) fn with_adapter_filter(filter: Option<&str>) -> Result<Self, GpuError> {
        Self::with_options(filter, pipeline_cache_dir())
    }

    /// As [`Gpu::new`] with an explicit name filter and pipeline cache folder (`None`: no
    /// on-disk cache).
    pub(crate) fn with_options(
        filter: Option<&str>,
        cache_dir: Option<std::path::PathBuf>,
    ) -> Result<Self, GpuError> {
        quiet_window_system();
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = wgpu::Backends::VULKAN;
        let instance = wgpu::Instance::new(desc);
        let adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::VULKAN));
        if adapters.is_empty() {
            return Err(GpuError::NoAdapter(
                " (no Vulkan driver; install lavapipe: apt-get install mesa-vulkan-drivers)".into(),
            ));
        }
        let adapter = match filter {
            Some(f) => {
                let f = f.to_ascii_lowercase();
                let names: Vec<String> = adapters.iter().map(|a| a.get_info().name).collect();
                adapters
                    .into_iter()
                    .find(|a| a.get_info().name.to_ascii_lowercase().contains(&f))
                    .ok_or_else(|| {
                        GpuError::NoAdapter(format!(
                            " matching VIGIL_ADAPTER='{f}' (available: {})",
                            names.join(", ")
                        ))
                    })?
            }
            None => {
                // Prefer a real GPU, then anything (lavapipe reports DeviceType::Cpu).
                let rank = |a: &wgpu::Adapter| match a.get_info().device_type {
                    wgpu::DeviceType::DiscreteGpu => 0,
                    wgpu::DeviceType::IntegratedGpu => 1,
                    wgpu::DeviceType::VirtualGpu => 2,
                    wgpu::DeviceType::Cpu => 3,
                    wgpu::DeviceType::Other => 4,
                };
                adapters.into_iter().min_by_key(rank).expect("non-empty")
            }
        };
        let alimits = adapter.limits();
        let wanted = if cache_dir.is_some() {
            wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::PIPELINE_CACHE
        } else {
            wgpu::Features::TIMESTAMP_QUERY
        };
        let features = adapter.features() & wanted;
        // Ask for exactly what the adapter offers (lavapipe: 128 MiB storage bindings).
        let limits = alimits;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("vigil"),
            required_features: features,
            required_limits: limits,
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(GpuError::RequestDevice)?;
        let ai = adapter.get_info();
        let disk = features
            .contains(wgpu::Features::PIPELINE_CACHE)
            .then(|| DiskCache::open(&device, &ai, cache_dir?))
            .flatten();
        let info = GpuInfo {
            name: ai.name,
            backend: format!("{:?}", ai.backend),
            device_type: ai.device_type,
            driver: ai.driver,
            driver_info: ai.driver_info,
            ..info_from_device(&device)
        };
        let mut gpu = Self::assemble(device, queue, info);
        gpu.disk = disk;
        Ok(gpu)
    }

    /// The on-disk pipeline cache: its file and the bytes read from it at start-up
    /// (`None`: no cache, e.g. a host device, `VIGIL_PIPELINE_CACHE=0` or an adapter
    /// without `PIPELINE_CACHE`).
    pub fn pipeline_cache(&self) -> Option<(&std::path::Path, usize)> {
        self.disk.as_ref().map(|d| (d.path.as_path(), d.loaded))
    }

    /// Writes the on-disk pipeline cache now if new pipelines were compiled (it is also
    /// written when the context is dropped).
    pub fn save_pipeline_cache(&self) {
        if let Some(d) = &self.disk {
            d.save();
        }
    }

    /// Wraps a Device + Queue created by a host application. vigil uses only the limits and
    /// features the device already has.
    pub fn from_device(device: wgpu::Device, queue: wgpu::Queue) -> Self {
        let info = info_from_device(&device);
        Self::assemble(device, queue, info)
    }

    fn assemble(device: wgpu::Device, queue: wgpu::Queue, info: GpuInfo) -> Self {
        Self {
            device,
            queue,
            info,
            pipelines: Mutex::new(HashMap::new()),
            layouts: Mutex::new(HashMap::new()),
            submits: AtomicU64::new(0),
            readbacks: AtomicU64::new(0),
            disk: None,
        }
    }

    /// Submits one command buffer (counted in [`Gpu::counters`]).
    pub fn submit(&self, cmd: wgpu::CommandBuffer) -> wgpu::SubmissionIndex {
        self.submits.fetch_add(1, Ordering::Relaxed);
        self.queue.submit(Some(cmd))
    }

    /// Counts one read-back ([`crate::gpu::ReadbackRing::read`]).
    pub(crate) fn note_readback(&self) {
        self.readbacks.fetch_add(1, Ordering::Relaxed);
    }

    /// Submits and read-backs so far.
    pub fn counters(&self) -> GpuCounters {
        GpuCounters {
            submits: self.submits.load(Ordering::Relaxed),
            readbacks: self.readbacks.load(Ordering::Relaxed),
        }
    }

    /// A command encoder on this device.
    pub fn encoder(&self, label: &str) -> wgpu::CommandEncoder {
        self.device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(label) })
    }

    /// A cached compute pipeline with an automatic layout: `key` names the kernel variant
    /// (e.g. `vigil.median.k5`); `make_source` is called only the first time.
    pub fn pipeline(
        &self,
        key: &str,
        entry: &str,
        make_source: impl FnOnce() -> String,
    ) -> Arc<wgpu::ComputePipeline> {
        self.pipeline_with_layout(key, entry, None, make_source)
    }

    /// As [`Gpu::pipeline`] with an explicit pipeline layout. The cache key must identify
    /// the layout too (one kernel family uses one layout).
    pub(crate) fn pipeline_with_layout(
        &self,
        key: &str,
        entry: &str,
        layout: Option<&wgpu::PipelineLayout>,
        make_source: impl FnOnce() -> String,
    ) -> Arc<wgpu::ComputePipeline> {
        let full_key = format!("{key}::{entry}");
        let mut cache = self.pipelines.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(p) = cache.get(&full_key) {
            return p.clone();
        }
        let module = self
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(key),
                source: wgpu::ShaderSource::Wgsl(make_source().into()),
            });
        let p = Arc::new(
            self.device
                .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(&full_key),
                    layout,
                    module: &module,
                    entry_point: Some(entry),
                    compilation_options: Default::default(),
                    cache: self.disk.as_ref().map(|d| &d.cache),
                }),
        );
        if let Some(d) = &self.disk {
            d.dirty.store(true, Ordering::Relaxed);
        }
        cache.insert(full_key, p.clone());
        p
    }

    /// A cached layout for a kernel family: one bind group (group 0) with `entries`.
    pub fn layout(&self, key: &str, entries: &[wgpu::BindGroupLayoutEntry]) -> Arc<KernelLayout> {
        let mut cache = self.layouts.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(l) = cache.get(key) {
            return l.clone();
        }
        let bind_group = self
            .device
            .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(key),
                entries,
            });
        let pipeline = self
            .device
            .create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(key),
                bind_group_layouts: &[Some(&bind_group)],
                immediate_size: 0,
            });
        let l = Arc::new(KernelLayout {
            bind_group,
            pipeline,
        });
        cache.insert(key.to_string(), l.clone());
        l
    }

    /// A cached layout whose group-0 entries are buffers bound at 0, 1, 2, … with the
    /// given binding types (uniform / read-only storage / read-write storage).
    pub(crate) fn buffer_layout(
        &self,
        key: &str,
        types: &[wgpu::BufferBindingType],
    ) -> Arc<KernelLayout> {
        let entries: Vec<wgpu::BindGroupLayoutEntry> = types
            .iter()
            .enumerate()
            .map(|(i, &ty)| wgpu::BindGroupLayoutEntry {
                binding: i as u32,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            })
            .collect();
        self.layout(key, &entries)
    }

    /// A buffer of at least 16 bytes (wgpu rejects empty bindings).
    pub fn buffer(&self, label: &str, size: u64, usage: wgpu::BufferUsages) -> wgpu::Buffer {
        self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: size.max(16),
            usage,
            mapped_at_creation: false,
        })
    }

    /// A bind group binding `buffers[i]` whole at binding `i`.
    pub(crate) fn bind_buffers(
        &self,
        label: &str,
        layout: &KernelLayout,
        buffers: &[&wgpu::Buffer],
    ) -> wgpu::BindGroup {
        let entries: Vec<wgpu::BindGroupEntry> = buffers
            .iter()
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupEntry {
                binding: i as u32,
                resource: b.as_entire_binding(),
            })
            .collect();
        self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(label),
            layout: &layout.bind_group,
            entries: &entries,
        })
    }

    /// Number of cached pipelines (tests check that repeated frames add none).
    pub fn cached_pipelines(&self) -> usize {
        self.pipelines.lock().map(|c| c.len()).unwrap_or(0)
    }

    /// Blocks until all submitted work is done (bounded by [`POLL_TIMEOUT`]).
    pub(crate) fn wait(&self) -> Result<(), GpuError> {
        self.wait_for(None)
    }

    /// Blocks until the submission `index` is done (all work when `None`), bounded by
    /// [`POLL_TIMEOUT`]; later submissions may still run.
    pub(crate) fn wait_for(&self, index: Option<wgpu::SubmissionIndex>) -> Result<(), GpuError> {
        self.device
            .poll(wgpu::PollType::Wait {
                submission_index: index,
                timeout: Some(POLL_TIMEOUT),
            })
            .map(|_| ())
            .map_err(|e| match e {
                wgpu::PollError::Timeout => GpuError::Timeout(POLL_TIMEOUT),
                other => GpuError::Poll(other),
            })
    }

    /// Checks that a storage binding of `bytes` fits the device.
    pub(crate) fn check_binding(&self, what: &str, bytes: u64) -> Result<(), GpuError> {
        if bytes > self.info.max_storage_buffer_binding_size {
            return Err(GpuError::Limit {
                what: what.into(),
                needed: bytes,
                limit_name: "max_storage_buffer_binding_size",
                limit: self.info.max_storage_buffer_binding_size,
            });
        }
        Ok(())
    }
}

/// vigil is headless, but Mesa's Vulkan device-select layer opens a Wayland connection
/// while the instance is created, and libwayland prints `error: XDG_RUNTIME_DIR is invalid
/// or not set in the environment.` (twice) when that variable is unset or not absolute.
/// When it is, point it at a private, empty folder (`$TMPDIR/vigil-xdg-$USER`, mode 0700):
/// the connection then fails quietly (no socket there) and nothing else changes. A valid
/// `XDG_RUNTIME_DIR` is left alone.
fn quiet_window_system() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let valid = std::env::var_os("XDG_RUNTIME_DIR")
            .map(|d| std::path::Path::new(&d).is_absolute())
            .unwrap_or(false);
        if valid {
            return;
        }
        // One folder per user, reused by every run (nothing is ever written into it).
        let user = std::env::var("USER").unwrap_or_else(|_| "user".into());
        let dir = std::env::temp_dir().join(format!("vigil-xdg-{user}"));
        if std::fs::create_dir_all(&dir).is_ok() {
            #[cfg(unix)]
            {
                use std::os::unix::fs::PermissionsExt;
                let _ = std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700));
            }
            std::env::set_var("XDG_RUNTIME_DIR", &dir);
        }
    });
}

/// Limits and features of `device`, plus the adapter description wgpu keeps for it (so a
/// wrapped host device on llvmpipe is still recognised by the loop-limit guards).
fn info_from_device(device: &wgpu::Device) -> GpuInfo {
    let l = device.limits();
    let ai = device.adapter_info();
    GpuInfo {
        name: ai.name,
        backend: format!("{:?}", ai.backend),
        device_type: ai.device_type,
        driver: ai.driver,
        driver_info: ai.driver_info,
        max_storage_buffer_binding_size: l.max_storage_buffer_binding_size,
        max_buffer_size: l.max_buffer_size,
        max_compute_workgroup_storage_size: l.max_compute_workgroup_storage_size,
        max_compute_invocations_per_workgroup: l.max_compute_invocations_per_workgroup,
        max_compute_workgroups_per_dimension: l.max_compute_workgroups_per_dimension,
        timestamp_query: device.features().contains(wgpu::Features::TIMESTAMP_QUERY),
    }
}

/// Where kernels run: on a GPU, or on the CPU reference kernels (same results).
#[derive(Clone, Debug)]
pub enum Exec {
    /// Kernels run on this GPU context.
    Gpu(Arc<Gpu>),
    /// The CPU reference kernels run instead (same results).
    Cpu,
}

impl Exec {
    /// A GPU when one can be opened, else the CPU reference (and the reason why).
    /// With `VIGIL_REQUIRE_GPU=1` a missing adapter is an error instead.
    pub fn auto() -> Result<(Self, Option<String>), GpuError> {
        if std::env::var("VIGIL_FORCE_CPU")
            .map(|v| v == "1")
            .unwrap_or(false)
        {
            return Ok((Exec::Cpu, Some("VIGIL_FORCE_CPU=1".into())));
        }
        match Gpu::new() {
            Ok(g) => Ok((Exec::Gpu(Arc::new(g)), None)),
            Err(e) if require_gpu() => Err(e),
            Err(e) => Ok((Exec::Cpu, Some(e.to_string()))),
        }
    }

    /// Wraps a host application's device.
    pub fn from_device(device: wgpu::Device, queue: wgpu::Queue) -> Self {
        Exec::Gpu(Arc::new(Gpu::from_device(device, queue)))
    }

    /// The GPU context, or `None` for the CPU reference.
    pub fn gpu(&self) -> Option<&Arc<Gpu>> {
        match self {
            Exec::Gpu(g) => Some(g),
            Exec::Cpu => None,
        }
    }

    /// "adapter name (backend)" or "CPU reference".
    pub fn describe(&self) -> String {
        match self {
            Exec::Gpu(g) => format!(
                "{} ({}, {:?})",
                g.info.name, g.info.backend, g.info.device_type
            ),
            Exec::Cpu => "CPU reference".into(),
        }
    }
}

/// True when `VIGIL_REQUIRE_GPU=1`: tests and `Exec::auto` then fail without an adapter.
pub fn require_gpu() -> bool {
    std::env::var("VIGIL_REQUIRE_GPU")
        .map(|v| v == "1")
        .unwrap_or(false)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("vigil_pc_{name}_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    /// A cache file is read back only whole and unchanged: a flipped payload byte, a
    /// truncation, another magic or a missing file give nothing.
    #[test]
    fn cache_file_is_used_only_when_it_checks_out() {
        let d = tmp("file");
        let p = d.join("key");
        let payload: Vec<u8> = (0..1000u32).map(|i| (i * 7 % 251) as u8).collect();
        write_cache_file(&p, &payload).unwrap();
        assert_eq!(read_cache_file(&p).as_deref(), Some(&payload[..]));
        let good = std::fs::read(&p).unwrap();
        let mut bad = good.clone();
        bad[500] ^= 1;
        std::fs::write(&p, &bad).unwrap();
        assert_eq!(read_cache_file(&p), None, "corrupted payload");
        std::fs::write(&p, &good[..good.len() - 1]).unwrap();
        assert_eq!(read_cache_file(&p), None, "truncated");
        let mut magic = good.clone();
        magic[0] = b'x';
        std::fs::write(&p, &magic).unwrap();
        assert_eq!(read_cache_file(&p), None, "magic");
        assert_eq!(read_cache_file(&d.join("none")), None, "missing");
        let _ = std::fs::remove_dir_all(&d);
    }

    /// On a device with `PIPELINE_CACHE` (every Vulkan adapter) a context that compiled a
    /// pipeline writes the cache when dropped, and the next context on that folder reads
    /// it; a context without a folder has no cache.
    #[test]
    fn pipeline_cache_is_written_and_read_by_the_next_context() {
        let d = tmp("gpu");
        let Ok(g) = Gpu::with_options(None, Some(d.clone())) else {
            assert!(
                std::env::var("VIGIL_REQUIRE_GPU").map_or(true, |v| v != "1"),
                "VIGIL_REQUIRE_GPU=1 and no adapter"
            );
            return;
        };
        let (path, loaded) = g.pipeline_cache().expect("Vulkan has PIPELINE_CACHE");
        let path = path.to_path_buf();
        assert_eq!(loaded, 0, "a new folder");
        g.pipeline("vigil.test.cache", "main", || {
            "@group(0) @binding(0) var<storage, read_write> a: array<u32>;\n\
             @compute @workgroup_size(1) fn main() { a[0] = 1u; }"
                .to_string()
        });
        drop(g);
        assert!(
            read_cache_file(&path).is_some(),
            "{} written",
            path.display()
        );
        let g = Gpu::with_options(None, Some(d.clone())).unwrap();
        let (_, loaded) = g.pipeline_cache().unwrap();
        assert!(loaded > 0, "the next context read {loaded} bytes");
        drop(g);
        assert!(Gpu::with_options(None, None)
            .unwrap()
            .pipeline_cache()
            .is_none());
        let _ = std::fs::remove_dir_all(&d);
    }
}
