//! The whole front end on the CPU, stage by stage as the GPU runs it.

use super::{histogram, label, median, threshold};
use crate::image::Gray8;
use crate::params::frontend::{
    band_layout, Detection, FrontEndOutput, FrontEndParams, ParamError, Readback,
};

/// Runs median → histogram → levels → threshold/label → stats on the CPU.
pub fn run(
    img: &Gray8,
    params: &FrontEndParams,
    rb: Readback,
) -> Result<FrontEndOutput, ParamError> {
    params.validate()?;
    let (w, h) = (img.width, img.height);
    let filtered = median::median(img, params.median);
    let d = &params.detection;
    let band_hists = histogram::band_histograms(&filtered, d);
    let band_levels = histogram::band_levels(&band_hists, d, params.low, params.high);
    let mut hist = vec![0u32; 256];
    for bh in &band_hists {
        for (t, &c) in hist.iter_mut().zip(bh) {
            *t += c;
        }
    }
    let range = matches!(d, Detection::Range(_));
    // Range mode: the labelling passes see the masked image with low = 1; seeds come from
    // threshold_seed, and label_compress gets an image with no pixel ≥ its high (as the
    // shader's high = 256).
    let (low, high) = if range { (1, 255) } else { band_levels[0] };
    let (out_low, out_high) = band_levels
        .iter()
        .fold((255u8, 255u8), |a, &(l, hi)| (a.0.min(l), a.1.min(hi)));
    let mut masked = filtered.data.clone();
    let bands = threshold::Bands {
        axis: histogram::axis_of(d),
        size: band_layout(d, w, h).1,
        levels: &band_levels,
    };
    if range {
        threshold::threshold_mask(w, &mut masked, bands);
    }
    let f = &masked;
    let mut labels = vec![0u32; w * h];
    threshold::threshold_init(w, f, low, &mut labels);
    label::label_merge(w, h, f, low, &mut labels);
    let mut roots = vec![0u32; w * h];
    let mut info = vec![0u32; w * h];
    // Every seeded component gets an id here; the cap is applied at the end by
    // `keep_smallest_roots`, exactly as after the GPU front end.
    let label::Compressed { mut comps, .. } = if range {
        let seeded = threshold::threshold_seed(w, f, bands, &labels, &mut info, usize::MAX);
        let unseedable: Vec<u8> = f.iter().map(|&v| v.min(254)).collect();
        let none = label::label_compress(
            w,
            &unseedable,
            low,
            high,
            &labels,
            &mut roots,
            &mut info,
            usize::MAX,
        );
        debug_assert!(none.comps.is_empty());
        seeded
    } else {
        label::label_compress(w, f, low, high, &labels, &mut roots, &mut info, usize::MAX)
    };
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
        low: out_low,
        high: out_high,
        band_levels,
        histogram: hist,
        components: comps,
        overflow,
        filtered: rb.filtered.then_some(filtered),
        labels,
    })
}
