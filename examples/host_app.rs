//! A host wgpu application that embeds vigil's stereo matcher on its own device.
//!
//! It creates its own instance, adapter, device and queue; hands vigil a clone of the
//! device and queue; records vigil's passes (upload, SAD prefilter, match, left/right
//! check) into its *own* command encoder, followed by a compute pass of its own that
//! reduces vigil's disparity buffer on the device (valid pixels and the sum of their
//! integer disparities); submits once; reads both results back; and checks them against
//! vigil's CPU reference. Exits non-zero on any mismatch.
//!
//! Run: `cargo run --release --example host_app` (on lavapipe: `apt-get install
//! mesa-vulkan-drivers`).

use std::process::ExitCode;
use std::sync::Arc;
use vigil::gpu::{Exec, Gpu};
use vigil::image::Gray8;
use vigil::stereo::{SadParams, StereoMatcher};
use vigil::wgpu;

/// The host's own kernel: per-workgroup counts, then one atomic per workgroup.
const HOST_WGSL: &str = r#"
@group(0) @binding(0) var<storage, read> disp: array<u32>;
@group(0) @binding(1) var<storage, read_write> result: array<atomic<u32>, 2>;
var<workgroup> valid: atomic<u32>;
var<workgroup> total: atomic<u32>;

@compute @workgroup_size(64)
fn reduce(@builtin(global_invocation_id) gid: vec3<u32>,
          @builtin(local_invocation_index) lane: u32) {
    // 16 pixels per invocation keep the global atomics few.
    var n = 0u;
    var s = 0u;
    for (var k = 0u; k < 16u; k++) {
        let i = gid.x * 16u + k;
        if i < arrayLength(&disp) {
            let b = disp[i];
            if b != 0x7f800000u {
                n += 1u;
                s += u32(bitcast<f32>(b));
            }
        }
    }
    atomicAdd(&valid, n);
    atomicAdd(&total, s);
    workgroupBarrier();
    if lane == 0u {
        atomicAdd(&result[0], atomicLoad(&valid));
        atomicAdd(&result[1], atomicLoad(&total));
    }
}
"#;

/// A textured pair whose right view is the left shifted by 6 px (top half) and 14 px
/// (bottom half).
fn pair(w: usize, h: usize) -> (Gray8, Gray8) {
    let mut s = 0x2545_f491_u32;
    let mut noise = vec![0u8; (w + 32) * h];
    for v in noise.iter_mut() {
        s ^= s << 13;
        s ^= s >> 17;
        s ^= s << 5;
        *v = (s >> 24) as u8;
    }
    let mut l = Gray8::new(w, h).expect("size");
    let mut r = Gray8::new(w, h).expect("size");
    for y in 0..h {
        let d = if y < h / 2 { 6 } else { 14 };
        for x in 0..w {
            l.set(x, y, noise[y * (w + 32) + x + 16]);
            r.set(x, y, noise[y * (w + 32) + x + 16 + d]);
        }
    }
    (l, r)
}

fn host_device() -> Result<(wgpu::Device, wgpu::Queue, String), String> {
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle());
    let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
        power_preference: wgpu::PowerPreference::HighPerformance,
        ..Default::default()
    }))
    .map_err(|e| {
        format!("no adapter ({e}); install lavapipe: apt-get install mesa-vulkan-drivers")
    })?;
    let name = adapter.get_info().name;
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        label: Some("host"),
        required_limits: adapter.limits(),
        ..Default::default()
    }))
    .map_err(|e| format!("request_device: {e}"))?;
    Ok((device, queue, name))
}

fn buffer(d: &wgpu::Device, label: &str, size: u64, usage: wgpu::BufferUsages) -> wgpu::Buffer {
    d.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size,
        usage,
        mapped_at_creation: false,
    })
}

fn read(device: &wgpu::Device, buf: &wgpu::Buffer) -> Result<Vec<u8>, String> {
    let slice = buf.slice(..);
    let (tx, rx) = std::sync::mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    device
        .poll(wgpu::PollType::Wait {
            submission_index: None,
            timeout: Some(std::time::Duration::from_secs(60)),
        })
        .map_err(|e| format!("poll: {e}"))?;
    rx.recv()
        .map_err(|e| e.to_string())?
        .map_err(|e| e.to_string())?;
    let out = slice
        .get_mapped_range()
        .map_err(|e| format!("{e:?}"))?
        .to_vec();
    buf.unmap();
    Ok(out)
}

fn run() -> Result<(), String> {
    let (w, h) = (640usize, 480usize);
    let (device, queue, adapter) = host_device()?;
    println!("host_app: adapter {adapter}");
    // vigil shares the host's device and queue.
    let gpu = Arc::new(Gpu::from_device(device.clone(), queue.clone()));
    let mut matcher = StereoMatcher::new(&Exec::Gpu(gpu.clone()));
    let params = SadParams {
        num_disp: 32,
        ..SadParams::default()
    };
    let (left, right) = pair(w, h);

    // The host's own pipeline.
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("host.reduce"),
        source: wgpu::ShaderSource::Wgsl(HOST_WGSL.into()),
    });
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some("host.reduce"),
        layout: None,
        module: &module,
        entry_point: Some("reduce"),
        compilation_options: Default::default(),
        cache: None,
    });
    use wgpu::BufferUsages as U;
    let px = (w * h * 4) as u64;
    let result = buffer(
        &device,
        "host.result",
        8,
        U::STORAGE | U::COPY_SRC | U::COPY_DST,
    );
    let disp_staging = buffer(&device, "host.disp", px, U::MAP_READ | U::COPY_DST);
    let result_staging = buffer(&device, "host.result.staging", 8, U::MAP_READ | U::COPY_DST);

    // One encoder: vigil's passes, then the host's pass over vigil's output, then copies.
    let mut enc = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
        label: Some("host.frame"),
    });
    enc.clear_buffer(&result, 0, None);
    let frame = matcher
        .record(&mut enc, &left, &right, &params, None)
        .map_err(|e| format!("vigil: {e}"))?
        .ok_or("vigil ran this pair on the CPU: no GPU path to embed")?;
    let bind = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("host.reduce"),
        layout: &pipeline.get_bind_group_layout(0),
        entries: &[
            wgpu::BindGroupEntry {
                binding: 0,
                resource: frame.disp.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 1,
                resource: result.as_entire_binding(),
            },
        ],
    });
    {
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("host.reduce"),
            timestamp_writes: None,
        });
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &bind, &[]);
        pass.dispatch_workgroups(((w * h) as u32).div_ceil(64 * 16), 1, 1);
    }
    enc.copy_buffer_to_buffer(frame.disp, 0, &disp_staging, 0, px);
    enc.copy_buffer_to_buffer(&result, 0, &result_staging, 0, 8);
    queue.submit(Some(enc.finish()));
    let disp: Vec<u32> = bytemuck::pod_collect_to_vec(&read(&device, &disp_staging)?);
    let res: Vec<u32> = bytemuck::pod_collect_to_vec(&read(&device, &result_staging)?);

    // The CPU reference.
    let cpu = vigil::cpu::sad::sad(&left.data, &right.data, &params.uniform(w, h));
    let valid: Vec<u32> = cpu
        .disp
        .iter()
        .copied()
        .filter(|&b| b != f32::INFINITY.to_bits())
        .collect();
    let sum: u32 = valid.iter().map(|&b| f32::from_bits(b) as u32).sum();
    let differ = disp.iter().zip(&cpu.disp).filter(|(a, b)| a != b).count();
    println!(
        "host_app: {w}x{h}, {} disparities: {} of {} pixels valid, sum of integer disparities {}; host pass says {} and {}; {differ} pixels differ from the CPU reference",
        params.num_disp,
        valid.len(),
        w * h,
        sum,
        res[0],
        res[1]
    );
    if differ > 0 || disp.len() != cpu.disp.len() {
        return Err(format!(
            "vigil's GPU disparity differs from the CPU reference at {differ} pixels"
        ));
    }
    if res[0] as usize != valid.len() || res[1] != sum {
        return Err(format!(
            "the host pass over vigil's buffer gave ({}, {}), the CPU ({}, {sum})",
            res[0],
            res[1],
            valid.len()
        ));
    }
    if valid.len() < w * h / 2 {
        return Err(format!(
            "only {} valid pixels: the test pair did not match",
            valid.len()
        ));
    }
    println!("host_app: OK");
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("host_app: {e}");
            ExitCode::FAILURE
        }
    }
}
