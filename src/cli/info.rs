//! `vigil info`: adapter, backend, driver and limits, or "CPU reference".

pub fn run() -> anyhow::Result<()> {
    match vigil::gpu::Exec::auto()? {
        (vigil::gpu::Exec::Gpu(g), _) => {
            let i = &g.info;
            println!("adapter: {}", i.name);
            println!("backend: {} ({})", i.backend, i.device_type);
            println!("driver: {} {}", i.driver, i.driver_info);
            println!(
                "max_storage_buffer_binding_size: {}",
                i.max_storage_buffer_binding_size
            );
            println!("max_buffer_size: {}", i.max_buffer_size);
            println!(
                "max_compute_workgroup_storage_size: {}",
                i.max_compute_workgroup_storage_size
            );
            println!(
                "max_compute_invocations_per_workgroup: {}",
                i.max_compute_invocations_per_workgroup
            );
            println!(
                "max_compute_workgroups_per_dimension: {}",
                i.max_compute_workgroups_per_dimension
            );
            println!("timestamp_query: {}", i.timestamp_query);
        }
        (vigil::gpu::Exec::Cpu, why) => {
            println!("adapter: CPU reference");
            if let Some(w) = why {
                println!("reason: {w}");
            }
        }
    }
    Ok(())
}
