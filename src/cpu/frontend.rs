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
    let mut labels = vec![0u32; w * h];
    threshold::threshold_init(&filtered.data, low, &mut labels);
    label::label_merge(w, h, &mut labels);
    label::label_compress(&mut labels);
    let mut info = vec![0u32; w * h];
    threshold::threshold_seed(&filtered.data, high, &labels, &mut info);
    let (mut comps, overflow) =
        label::label_compact(&labels, &mut info, params.max_components as usize);
    label::label_stats(w, &filtered.data, &labels, &info, &mut comps);
    comps.sort_by_key(|c| c.root);
    let labels = if rb.labels {
        threshold::threshold_resolve(&mut labels, &info);
        Some(labels)
    } else {
        None
    };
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
