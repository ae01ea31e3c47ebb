//! Every shader vigil builds (plain files and generated variants) parses and validates with
//! naga, without an adapter; parameter structs match their WGSL mirrors in size.

use naga::valid::{Capabilities, ValidationFlags, Validator};

fn validate(name: &str, src: &str) -> naga::Module {
    let module = naga::front::wgsl::parse_str(src)
        .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(src)));
    Validator::new(ValidationFlags::all(), Capabilities::all())
        .validate(&module)
        .unwrap_or_else(|e| panic!("{name}: {e:?}"));
    module
}

#[test]
fn every_shader_validates() {
    let sources = vigil::gpu::kernels::all_sources();
    assert!(sources.len() >= 12);
    for (name, src) in &sources {
        validate(name, src);
    }
}

#[test]
fn every_wgsl_file_is_covered() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let names: Vec<String> = vigil::gpu::kernels::all_sources()
        .into_iter()
        .map(|(n, _)| n)
        .collect();
    for entry in std::fs::read_dir(dir).unwrap() {
        let f = entry.unwrap().file_name().into_string().unwrap();
        if f.ends_with("_common.wgsl") || f == "common.wgsl" {
            continue; // prepended to the others
        }
        assert!(
            names.iter().any(|n| n.starts_with(&f)),
            "{f} is not validated by all_sources()"
        );
    }
}

#[test]
fn frame_params_size_matches_wgsl() {
    let src = vigil::gpu::kernels::with_common(vigil::gpu::kernels::HISTOGRAM_WGSL);
    let module = validate("histogram", &src);
    let ty = module
        .types
        .iter()
        .find(|(_, t)| t.name.as_deref() == Some("FrameParams"))
        .map(|(h, _)| h)
        .expect("FrameParams in WGSL");
    let mut layouter = naga::proc::Layouter::default();
    layouter.update(module.to_ctx()).unwrap();
    assert_eq!(
        layouter[ty].size as usize,
        std::mem::size_of::<vigil::gpu::params::FrameParams>()
    );
}
