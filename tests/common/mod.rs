//! Helpers shared by the integration tests.
#![allow(dead_code)]

pub mod flight_indep;

use std::sync::{Arc, OnceLock};
use vigil::gpu::Gpu;

/// The test GPU, opened once per test binary. Without an adapter every caller gets `None`
/// and prints `<test>: SKIPPED (no GPU adapter …)` on stderr, unless `VIGIL_REQUIRE_GPU=1`,
/// which makes every caller (every GPU test) fail instead.
pub fn gpu() -> Option<Arc<Gpu>> {
    static G: OnceLock<Result<Arc<Gpu>, String>> = OnceLock::new();
    match G.get_or_init(|| Gpu::new().map(Arc::new).map_err(|e| e.to_string())) {
        Ok(g) => Some(g.clone()),
        Err(e) => {
            let test = std::thread::current()
                .name()
                .unwrap_or("a GPU test")
                .to_string();
            if vigil::gpu::context::require_gpu() {
                panic!("{test}: VIGIL_REQUIRE_GPU=1 but no GPU adapter: {e}");
            }
            eprintln!(
                "{test}: SKIPPED its GPU checks (no GPU adapter: {e}; set VIGIL_REQUIRE_GPU=1 to fail instead)"
            );
            None
        }
    }
}

/// Path of a bundled asset.
pub fn asset(rel: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("assets")
        .join(rel)
}
pub mod sonar_indep;
