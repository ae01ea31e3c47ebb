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

/// The exact list of shaders and generated variants vigil builds: a shader or variant
/// added without being validated here (or dropped) fails this test.
const EXPECTED: [&str; 29] = [
    "histogram.wgsl",
    "threshold.wgsl",
    "label.wgsl",
    "median.wgsl (as written)",
    "logpolar.wgsl",
    "rectify.wgsl",
    "sad.wgsl+sad_match.wgsl r=4 nd=32 texture=false lr=true",
    "sad.wgsl+sad_match.wgsl r=1 nd=1 texture=true lr=false",
    "sad.wgsl+sad_match.wgsl r=15 nd=64 texture=true lr=true",
    "sad.wgsl+sad_match.wgsl r=4 nd=32 texture=true lr=true shape=v1",
    "sad.wgsl+sad_match.wgsl r=4 nd=32 texture=true lr=true shape=pwumc",
    "sad.wgsl+sad_match.wgsl r=4 nd=31 texture=true lr=true shape=pwumc",
    "sad.wgsl+sad_match.wgsl r=2 nd=33 texture=true lr=true shape=pwmc",
    "median.wgsl k=1",
    "median.wgsl k=3",
    "median.wgsl k=5",
    "median.wgsl k=7",
    "median.wgsl k=9",
    "median.wgsl k=11",
    "median.wgsl k=13",
    "median.wgsl k=15",
    "median.wgsl+histogram.wgsl k=1",
    "median.wgsl+histogram.wgsl k=3",
    "median.wgsl+histogram.wgsl k=5",
    "median.wgsl+histogram.wgsl k=7",
    "median.wgsl+histogram.wgsl k=9",
    "median.wgsl+histogram.wgsl k=11",
    "median.wgsl+histogram.wgsl k=13",
    "median.wgsl+histogram.wgsl k=15",
];

#[test]
fn every_shader_validates() {
    let sources = vigil::gpu::kernels::all_sources();
    let names: Vec<&str> = sources.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, EXPECTED);
    for (name, src) in &sources {
        validate(name, src);
    }
}

/// Every entry point the front end dispatches exists, as a compute entry point, in the
/// validated module it is built from.
#[test]
fn front_end_entry_points_exist() {
    let sources = vigil::gpu::kernels::all_sources();
    let module = |file: &str| {
        let (n, src) = sources.iter().find(|(n, _)| n == file).expect(file);
        validate(n, src)
    };
    for (file, entries) in [
        ("histogram.wgsl", &["histogram", "levels"][..]),
        (
            "threshold.wgsl",
            &["threshold_init", "threshold_seed", "threshold_resolve"][..],
        ),
        (
            "median.wgsl+histogram.wgsl k=5",
            &["histogram", "levels", "median"][..],
        ),
        (
            "label.wgsl",
            &[
                "label_merge",
                "label_compress",
                "label_stats",
                "label_reduce",
            ][..],
        ),
    ] {
        let m = module(file);
        for e in entries {
            assert!(
                m.entry_points
                    .iter()
                    .any(|ep| ep.name == *e && ep.stage == naga::ShaderStage::Compute),
                "{file} has no compute entry point {e}"
            );
        }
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
        // A name lists the files it is built from: "a.wgsl+b.wgsl variant".
        let files = |n: &str| -> Vec<String> {
            let head = n.split(' ').next().unwrap_or("");
            head.split('+').map(str::to_string).collect()
        };
        assert!(
            names.iter().any(|n| files(n).contains(&f)),
            "{f} is not validated by all_sources()"
        );
    }
}

/// A generated variant fills every named hole of its templates (src/gpu/kernels/template.rs):
/// no `// @name` line is left in what the driver compiles.
#[test]
fn generated_variants_fill_every_named_hole() {
    use vigil::gpu::kernels::template::holes;
    let mut generated = 0;
    for (name, src) in vigil::gpu::kernels::all_sources() {
        if !name.contains('=') {
            continue; // a file as written keeps its holes (with their defaults)
        }
        generated += 1;
        assert!(
            holes(&src).is_empty(),
            "{name}: unfilled holes {:?}",
            holes(&src)
        );
    }
    assert!(generated >= 11, "only {generated} generated variants");
}

/// Every uniform block of every shader (plain files and generated variants) has the size of
/// the Rust struct the host uploads into it (naga's WGSL layout against `size_of`), and
/// every `var<uniform>` type is one vigil mirrors.
#[test]
fn every_uniform_block_matches_its_rust_struct() {
    let layouts = vigil::gpu::kernels::uniform_layouts();
    let mut checked = std::collections::BTreeSet::new();
    for (name, src) in vigil::gpu::kernels::all_sources() {
        let module = validate(&name, &src);
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(module.to_ctx()).unwrap();
        for (_, gv) in module.global_variables.iter() {
            if gv.space != naga::AddressSpace::Uniform {
                continue;
            }
            let ty = &module.types[gv.ty];
            let tname = ty.name.clone().unwrap_or_default();
            let Some(&(_, rust)) = layouts.iter().find(|(n, _)| *n == tname) else {
                panic!("{name}: uniform `{tname}` has no Rust mirror in uniform_layouts()");
            };
            assert_eq!(
                layouter[gv.ty].size as usize, rust,
                "{name}: WGSL {tname} is {} bytes, the Rust struct {rust}",
                layouter[gv.ty].size
            );
            checked.insert(tname);
        }
    }
    let listed: std::collections::BTreeSet<String> =
        layouts.iter().map(|(n, _)| n.to_string()).collect();
    assert_eq!(
        checked, listed,
        "every listed uniform is used by some shader"
    );
}
