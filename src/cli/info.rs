//! `vigil info`: adapter, backend, driver and limits, or "CPU reference".

pub fn run() -> anyhow::Result<()> {
    match vigil::gpu::Exec::auto()? {
        (vigil::gpu::Exec::Gpu(g), _) => {
            let i = &g.info;
            sayln!("adapter: {}", i.name);
            sayln!("backend: {} ({:?})", i.backend, i.device_type);
            sayln!("driver: {} {}", i.driver, i.driver_info);
            sayln!(
                "max_storage_buffer_binding_size: {}",
                i.max_storage_buffer_binding_size
            );
            sayln!("max_buffer_size: {}", i.max_buffer_size);
            sayln!(
                "max_compute_workgroup_storage_size: {}",
                i.max_compute_workgroup_storage_size
            );
            sayln!(
                "max_compute_invocations_per_workgroup: {}",
                i.max_compute_invocations_per_workgroup
            );
            sayln!(
                "max_compute_workgroups_per_dimension: {}",
                i.max_compute_workgroups_per_dimension
            );
            sayln!("timestamp_query: {}", i.timestamp_query);
            match g.pipeline_cache() {
                Some((p, n)) => sayln!("pipeline_cache: {} ({n} bytes read)", p.display()),
                None => sayln!("pipeline_cache: none"),
            }
        }
        (vigil::gpu::Exec::Cpu, why) => {
            sayln!("adapter: CPU reference");
            if let Some(w) = why {
                sayln!("reason: {w}");
            }
        }
    }
    Ok(())
}
