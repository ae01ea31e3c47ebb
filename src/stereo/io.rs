//! Disparity files: PFM (float, `inf` = invalid, rows bottom to top as Middlebury writes
//! them), 16-bit PNG (value = round(16·d), 0 = invalid) and a colourised preview PNG.

use super::{Disparity, StereoError};
use std::path::Path;

fn ext(path: &Path) -> String {
    path.extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase()
}

/// Writes a single-channel little-endian PFM (`Pf`, scale −1), bottom row first.
pub fn write_pfm(
    path: &Path,
    width: usize,
    height: usize,
    data: &[f32],
) -> Result<(), StereoError> {
    let mut out = format!("Pf\n{width} {height}\n-1.0\n").into_bytes();
    out.reserve(width * height * 4);
    for y in (0..height).rev() {
        for v in &data[y * width..(y + 1) * width] {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    Ok(crate::output::write_bytes(path, &out)?)
}

/// Reads a single-channel PFM (either byte order); returns (width, height, top-row-first data).
pub fn read_pfm(path: &Path) -> Result<(usize, usize, Vec<f32>), StereoError> {
    let bytes = std::fs::read(path).map_err(|source| StereoError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let bad = |reason: &str| StereoError::Format {
        path: path.to_path_buf(),
        reason: format!("not a PFM file: {reason}"),
    };
    // Header: three whitespace-separated tokens after the magic, then one whitespace byte.
    let mut pos = 0;
    let mut tokens = Vec::new();
    while tokens.len() < 4 {
        while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        let s = pos;
        while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        if s == pos {
            return Err(bad("truncated header"));
        }
        tokens.push(String::from_utf8_lossy(&bytes[s..pos]).to_string());
    }
    pos += 1;
    match tokens[0].as_str() {
        "Pf" => {}
        "PF" => return Err(bad("3-channel PF files are not disparity maps")),
        _ => return Err(bad("magic is not Pf")),
    }
    let w: usize = tokens[1].parse().map_err(|_| bad("bad width"))?;
    let h: usize = tokens[2].parse().map_err(|_| bad("bad height"))?;
    let scale: f32 = tokens[3].parse().map_err(|_| bad("bad scale"))?;
    if !(scale.is_finite() && scale != 0.0) {
        // The sign gives the byte order; 0 (or NaN) gives none.
        return Err(bad(&format!(
            "scale {} must be a non-zero number (negative = little-endian)",
            tokens[3]
        )));
    }
    crate::image::check_size(&path.display().to_string(), w, h)?;
    if bytes.len() < pos + w * h * 4 {
        return Err(bad(&format!(
            "expected {} data bytes, found {}",
            w * h * 4,
            bytes.len().saturating_sub(pos)
        )));
    }
    let little = scale < 0.0;
    let mut data = vec![0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let o = pos + ((h - 1 - y) * w + x) * 4;
            let b = [bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]];
            data[y * w + x] = if little {
                f32::from_le_bytes(b)
            } else {
                f32::from_be_bytes(b)
            };
        }
    }
    Ok((w, h, data))
}

/// Writes a 16-bit PNG: round(16·d) clamped to 1..=65535 for valid d, 0 for invalid.
/// Negative disparities cannot be stored (use PFM).
pub(crate) fn write_png16(path: &Path, d: &Disparity) -> Result<(), StereoError> {
    if let Some(v) = d.data.iter().find(|v| v.is_finite() && **v < 0.0) {
        return Err(StereoError::Format {
            path: path.to_path_buf(),
            reason: format!("16-bit PNG cannot hold the negative disparity {v}; write .pfm"),
        });
    }
    let data: Vec<u16> = d
        .data
        .iter()
        .map(|&v| {
            if v.is_finite() {
                (v * 16.0).round().clamp(1.0, 65535.0) as u16
            } else {
                0
            }
        })
        .collect();
    crate::image::save_gray16(path, d.width, d.height, &data)?;
    Ok(())
}

/// Writes by extension: `.pfm` or `.png` (16-bit).
pub fn save(path: &Path, d: &Disparity) -> Result<(), StereoError> {
    match ext(path).as_str() {
        "pfm" => write_pfm(path, d.width, d.height, &d.data),
        "png" => write_png16(path, d),
        other => Err(StereoError::Format {
            path: path.to_path_buf(),
            reason: format!("unknown disparity format `.{other}` (use .pfm or .png)"),
        }),
    }
}

/// Reads a disparity map: PFM (non-finite = invalid) or PNG divided by `png_scale`
/// (with `zero_invalid`, 0 = invalid). Returns (width, height, data with +inf = invalid).
pub fn load(
    path: &Path,
    png_scale: f32,
    zero_invalid: bool,
) -> Result<(usize, usize, Vec<f32>), StereoError> {
    match ext(path).as_str() {
        "pfm" => {
            let (w, h, mut v) = read_pfm(path)?;
            for x in v.iter_mut() {
                if !x.is_finite() {
                    *x = f32::INFINITY;
                }
            }
            Ok((w, h, v))
        }
        "png" => {
            if !(png_scale.is_finite() && png_scale > 0.0) {
                return Err(StereoError::Param {
                    field: "gt_scale",
                    reason: format!("must be positive, found {png_scale}"),
                });
            }
            let img = crate::image::load_gray16(path)?;
            let v = img
                .data
                .iter()
                .map(|&p| {
                    if zero_invalid && p == 0 {
                        f32::INFINITY
                    } else {
                        p as f32 / png_scale
                    }
                })
                .collect();
            Ok((img.width, img.height, v))
        }
        other => Err(StereoError::Format {
            path: path.to_path_buf(),
            reason: format!("unknown disparity format `.{other}` (use .pfm or .png)"),
        }),
    }
}

/// Colour of a value in [0, 1] (a blue → cyan → yellow → red ramp).
fn ramp(t: f32) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0);
    let stops = [
        [0.0, 0.0, 0.5],
        [0.0, 0.4, 1.0],
        [0.0, 0.9, 0.9],
        [1.0, 1.0, 0.0],
        [1.0, 0.4, 0.0],
        [0.6, 0.0, 0.0],
    ];
    let s = t * (stops.len() - 1) as f32;
    let i = (s.floor() as usize).min(stops.len() - 2);
    let f = s - i as f32;
    let mut c = [0u8; 3];
    for k in 0..3 {
        c[k] = ((stops[i][k] * (1.0 - f) + stops[i + 1][k] * f) * 255.0).round() as u8;
    }
    c
}

/// Reads a disparity map given as `--disp`: PFM (non-finite = invalid) or a 16-bit PNG
/// holding 16·d (0 = invalid). An 8-bit PNG is refused: it is an image, not vigil's
/// disparity format, and reading it as 16·d would silently divide it by 16.
pub fn load_disparity(path: &Path) -> Result<(usize, usize, Vec<f32>), StereoError> {
    if ext(path) == "png" {
        let depth = crate::image::png_bit_depth(path)?;
        if depth != 16 {
            return Err(StereoError::Format {
                path: path.to_path_buf(),
                reason: format!(
                    "a {depth}-bit PNG is not a disparity map (expected a 16-bit PNG of 16·d with 0 = invalid, or a .pfm)"
                ),
            });
        }
    }
    load(path, 16.0, true)
}

/// A colourised preview: near (large d) red, far blue, invalid black; the range is
/// `[lo, hi]`, or the valid values' range when `None`.
pub fn save_preview(
    path: &Path,
    d: &Disparity,
    range: Option<(f32, f32)>,
) -> Result<(), StereoError> {
    let (lo, hi) = range.unwrap_or_else(|| {
        d.data
            .iter()
            .filter(|v| v.is_finite())
            .fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)))
    });
    let span = (hi - lo).max(1e-6);
    let mut rgb = Vec::with_capacity(d.data.len() * 3);
    for &v in &d.data {
        if v.is_finite() {
            rgb.extend_from_slice(&ramp((v - lo) / span));
        } else {
            rgb.extend_from_slice(&[0, 0, 0]);
        }
    }
    crate::image::save_rgb(path, d.width, d.height, &rgb)?;
    Ok(())
}
