//! CPU twin of shaders/rectify.wgsl: bilinear remap from the fixed-point tables of a
//! [`Rectification`], integer weights, taps outside the source are 0 — the same bytes.

use crate::error::ImageError;
use crate::geometry::Rectification;
use crate::image::Gray8;

fn tap(img: &Gray8, x: i32, y: i32) -> u32 {
    if x < 0 || y < 0 || x >= img.width as i32 || y >= img.height as i32 {
        return 0;
    }
    img.data[y as usize * img.width + x as usize] as u32
}

/// Remaps `img` with the tables `mx`, `my` (1/32 px per output pixel, same size as `img`).
pub fn remap(img: &Gray8, mx: &[i32], my: &[i32]) -> Gray8 {
    let mut out = img.clone();
    for (i, o) in out.data.iter_mut().enumerate() {
        let (x0, y0) = (mx[i] >> 5, my[i] >> 5);
        let (fx, fy) = ((mx[i] & 31) as u32, (my[i] & 31) as u32);
        let s = (32 - fx) * (32 - fy) * tap(img, x0, y0)
            + fx * (32 - fy) * tap(img, x0 + 1, y0)
            + (32 - fx) * fy * tap(img, x0, y0 + 1)
            + fx * fy * tap(img, x0 + 1, y0 + 1);
        *o = ((s + 512) >> 10) as u8;
    }
    out
}

/// Rectifies both views.
pub fn rectify_pair(
    r: &Rectification,
    left: &Gray8,
    right: &Gray8,
) -> Result<(Gray8, Gray8), ImageError> {
    left.same_size(right, "stereo pair")?;
    if (left.width, left.height) != (r.width, r.height) {
        return Err(ImageError::Mismatch {
            what: "image vs calibration".into(),
            a_w: left.width,
            a_h: left.height,
            b_w: r.width,
            b_h: r.height,
        });
    }
    Ok((
        remap(left, &r.maps[0], &r.maps[1]),
        remap(right, &r.maps[2], &r.maps[3]),
    ))
}
