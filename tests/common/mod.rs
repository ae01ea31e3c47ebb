//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::sync::{Arc, OnceLock};
use vigil::gpu::Gpu;

/// The test GPU, opened once per test binary. `None` (with a note on stderr) when no adapter
/// exists, unless `VIGIL_REQUIRE_GPU=1`, which turns a missing adapter into a failure.
pub fn gpu() -> Option<Arc<Gpu>> {
    static G: OnceLock<Option<Arc<Gpu>>> = OnceLock::new();
    G.get_or_init(|| match Gpu::new() {
        Ok(g) => Some(Arc::new(g)),
        Err(e) => {
            if vigil::gpu::context::require_gpu() {
                panic!("VIGIL_REQUIRE_GPU=1 but no adapter: {e}");
            }
            eprintln!("skipping GPU checks: {e} (set VIGIL_REQUIRE_GPU=1 to fail instead)");
            None
        }
    })
    .clone()
}

/// Path of a bundled asset.
pub fn asset(rel: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("assets")
        .join(rel)
}
pub mod sonar_indep;
