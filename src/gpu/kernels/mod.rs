//! One module per WGSL kernel. Each builds its shader source (with generated parts where a
//! table is shared with the CPU twin) and knows its entry points.

pub mod frontend;
pub mod logpolar;
pub(crate) mod median; // a part of the front end's kernels
pub(crate) mod rectify; // driven by `stereo::disparity`
pub mod sad;
pub mod template;

/// shaders/frontend_common.wgsl: bindings and helpers shared by the front-end kernels.
pub(crate) const FRONTEND_COMMON: &str = include_str!("../../../shaders/frontend_common.wgsl");
/// shaders/median.wgsl: the median filter (a template; see `median::fused_source`).
pub(crate) const MEDIAN_WGSL: &str = include_str!("../../../shaders/median.wgsl");
/// shaders/histogram.wgsl: the global and per-band histograms and levels.
pub const HISTOGRAM_WGSL: &str = include_str!("../../../shaders/histogram.wgsl");
/// shaders/threshold.wgsl: the double threshold.
pub(crate) const THRESHOLD_WGSL: &str = include_str!("../../../shaders/threshold.wgsl");
/// shaders/label.wgsl: hysteresis labelling and component statistics.
pub(crate) const LABEL_WGSL: &str = include_str!("../../../shaders/label.wgsl");
/// shaders/sad.wgsl: SAD block matching (a template; see `sad`).
pub(crate) const SAD_WGSL: &str = include_str!("../../../shaders/sad.wgsl");
/// shaders/rectify.wgsl: stereo rectification by remap tables.
pub(crate) const RECTIFY_WGSL: &str = include_str!("../../../shaders/rectify.wgsl");

/// The full source of a front-end kernel file (common part prepended).
pub fn with_common(body: &str) -> String {
    format!("{FRONTEND_COMMON}\n{body}")
}

/// Every uniform block the host uploads: `(WGSL struct name, size_of the Rust struct that
/// mirrors it)`. tests/shader_validation.rs checks each against naga's layout of every
/// shader that declares it, and that every `var<uniform>` of every shader is listed.
pub fn uniform_layouts() -> Vec<(&'static str, usize)> {
    vec![
        (
            "FrameParams",
            std::mem::size_of::<crate::params::shader::FrameParams>(),
        ),
        (
            "SadUniform",
            std::mem::size_of::<crate::params::sad::SadUniform>(),
        ),
        (
            "LogPolarParams",
            std::mem::size_of::<logpolar::LogPolarParams>(),
        ),
        ("RectUniform", std::mem::size_of::<rectify::RectUniform>()),
    ]
}

/// Every shader vigil builds, with the name it is validated under: the plain files and every
/// generated variant. Used by tests/shader_validation.rs.
pub fn all_sources() -> Vec<(String, String)> {
    let mut v = vec![
        ("histogram.wgsl".to_string(), with_common(HISTOGRAM_WGSL)),
        ("threshold.wgsl".to_string(), with_common(THRESHOLD_WGSL)),
        ("label.wgsl".to_string(), with_common(LABEL_WGSL)),
        (
            "median.wgsl (as written)".to_string(),
            with_common(MEDIAN_WGSL),
        ),
    ];
    v.push(("logpolar.wgsl".to_string(), logpolar::source()));
    v.push(("rectify.wgsl".to_string(), rectify::source()));
    for (r, nd, t, lr) in [
        (4, 32, false, true),
        (1, 1, true, false),
        (15, 64, true, true),
    ] {
        let name = format!("sad.wgsl+sad_match.wgsl r={r} nd={nd} texture={t} lr={lr}");
        v.push((name, sad::source(r, nd, t, lr)));
    }
    // The other match-kernel shapes (`VIGIL_SAD_KERNEL`): the first kernel, unrolled
    // loops with and without SWAR pairs, an odd disparity count for SWAR's last pair.
    for (r, nd, shape) in [
        (4, 32, "v1"),
        (4, 32, "pwumc"),
        (4, 31, "pwumc"),
        (2, 33, "pwmc"),
    ] {
        let m = sad::MatchVariant::parse(shape).expect("shape name");
        let name =
            format!("sad.wgsl+sad_match.wgsl r={r} nd={nd} texture=true lr=true shape={shape}");
        v.push((name, sad::source_variant(r, nd, true, true, m)));
    }
    for k in (1..=15).step_by(2) {
        v.push((format!("median.wgsl k={k}"), median::source(k)));
    }
    for k in (1..=15).step_by(2) {
        let name = format!("median.wgsl+histogram.wgsl k={k}");
        v.push((name, median::fused_source(k)));
    }
    v
}
