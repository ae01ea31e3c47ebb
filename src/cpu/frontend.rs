//! The whole front end on the CPU, stage by stage as the GPU runs it.

use super::{histogram, label, median, threshold};
use crate::frontend::{FrontEndOutput, FrontEndParams, ParamError, Readback};
use crate::image::Gray8;

/// Runs median → histogram → levels → threshold/label → stats on the CPU.
pub fn run(
    img: &Gray8,
    params: &FrontEndParams,
    rb: Readback,
) -> Result<FrontEndOutput, ParamError> {
    params.validate()?;
    let (w, h) = (img.width, img.height);
    let filtered = median::median(img, params.median);
    let hist = histogram::histogram(&filtered);
    let (low, high) = histogram::levels(&hist, (w * h) as u32, params.low, params.high);
    let f = &filtered.data;
    let mut labels = vec![0u32; w * h];
    threshold::threshold_init(w, f, low, &mut labels);
    label::label_merge(w, h, f, low, &mut labels);
    let mut roots = vec![0u32; w * h];
    let mut info = vec![0u32; w * h];
    // Every seeded component gets an id here; the cap is applied at the end by
    // `keep_smallest_roots`, exactly as after the GPU front end.
    let label::Compressed { mut comps, .. } =
        label::label_compress(w, f, low, high, &labels, &mut roots, &mut info, usize::MAX);
    let mut heads = vec![0u32; comps.len()];
    let runs = label::label_stats(w, f, low, &roots, &info, &mut heads);
    label::label_reduce(&runs, &heads, &mut comps);
    comps.sort_by_key(|c| c.root);
    // Stored as root + 1 (0 = background); returned as root (u32::MAX = background).
    let mut labels: Option<Vec<u32>> = if rb.labels {
        threshold::threshold_resolve(f, low, &mut roots, &info);
        Some(roots.iter().map(|&l| l.wrapping_sub(1)).collect())
    } else {
        None
    };
    let overflow =
        label::keep_smallest_roots(&mut comps, labels.as_mut(), params.max_components as usize);
    Ok(FrontEndOutput {
        width: w,
        height: h,
        low,
        high,
        histogram: hist,
        components: comps,
        overflow,
        filtered: rb.filtered.then_some(filtered),
        labels,
    })
}
