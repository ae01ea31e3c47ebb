//! Segmentation outputs for one frame: blob list from a front-end result, the blob CSV and
//! the overlay PNG (blobs outlined and numbered). The front end itself (median → double
//! threshold → components) runs in [`crate::frontend`]; this module only turns its
//! [`FrontEndOutput`] into sonar features and pictures.

use crate::draw::{palette, Canvas, WHITE};
use crate::frontend::FrontEndOutput;
use crate::image::Gray8;
use crate::sonar::features::{blob_csv_row, blob_features, Blob, BlobOptions, BLOB_CSV_HEADER};
use crate::sonar::frame::{Frame, Geometry, SonarError};
use std::path::{Path, PathBuf};

/// One segmented frame.
#[derive(Clone, Debug)]
pub struct Segmented {
    /// The frame as loaded.
    pub frame: Frame,
    /// True when the input was an image without a sidecar (pixel-unit geometry).
    pub bare: bool,
    /// The front end's output.
    pub output: FrontEndOutput,
    /// The blobs with their features.
    pub blobs: Vec<Blob>,
}

/// Loads a frame (sidecar, image with sidecar, or bare image), runs the front end `fe` on
/// its image and extracts the blobs. `fe` is the caller's front end (GPU or CPU), given the
/// image and the frame geometry (for the range axis of range-normalised levels), e.g.
/// `|img, g| front_end.run(img, &params.for_geometry(g), readback)`.
pub fn segment_file<E: std::fmt::Display>(
    path: &Path,
    opts: BlobOptions,
    mut fe: impl FnMut(&Gray8, &Geometry) -> Result<FrontEndOutput, E>,
) -> Result<Segmented, SonarError> {
    let (frame, bare) = Frame::load_or_bare(path)?;
    let output = fe(&frame.image, &frame.meta.geometry);
    segment_loaded(path, frame, bare, output, opts)
}

/// The part of [`segment_file`] after the front end: a frame loaded from `path` (with
/// [`Frame::load_or_bare`]) and its front-end result (run by the caller, e.g. submitted
/// ahead while the frame before was written) to its blobs.
pub fn segment_loaded<E: std::fmt::Display>(
    path: &Path,
    frame: Frame,
    bare: bool,
    output: Result<FrontEndOutput, E>,
    opts: BlobOptions,
) -> Result<Segmented, SonarError> {
    let output = output.map_err(|e| SonarError::FrontEnd {
        path: path.into(),
        reason: e.to_string(),
    })?;
    let blobs = blobs(&output, &frame.meta.geometry, opts, path)?;
    Ok(Segmented {
        frame,
        bare,
        output,
        blobs,
    })
}

/// Writes `<dir>/<stem>.csv` and `<dir>/<stem>_overlay.png`; returns both paths.
pub fn write_outputs(
    s: &Segmented,
    dir: &Path,
    stem: &str,
) -> Result<(PathBuf, PathBuf), SonarError> {
    let csv = dir.join(format!("{stem}.csv"));
    write_csv(&csv, &s.blobs)?;
    let png = dir.join(format!("{stem}_overlay.png"));
    overlay(&s.frame.image, &s.output, &s.blobs).save_png(&png)?;
    Ok((csv, png))
}

/// Expands CLI inputs: a folder becomes its sidecars (`*.toml`, sorted) or, when it has
/// none, its images; files are passed through.
pub fn expand_inputs(inputs: &[PathBuf]) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for p in inputs {
        if p.is_dir() {
            let mut files: Vec<PathBuf> = std::fs::read_dir(p)
                .map(|rd| rd.filter_map(|e| e.ok().map(|e| e.path())).collect())
                .unwrap_or_default();
            files.sort();
            let sidecars: Vec<PathBuf> = files
                .iter()
                .filter(|f| crate::sonar::frame::is_sidecar_path(f))
                .cloned()
                .collect();
            if sidecars.is_empty() {
                out.extend(files.into_iter().filter(|f| {
                    matches!(
                        f.extension()
                            .and_then(|e| e.to_str())
                            .map(|e| e.to_ascii_lowercase())
                            .as_deref(),
                        Some("png" | "pgm" | "jpg" | "jpeg")
                    )
                }));
            } else {
                out.extend(sidecars);
            }
        } else {
            out.push(p.clone());
        }
    }
    out
}

/// Blobs of a front-end output on a frame of geometry `g`. Errors when the output's size
/// differs from the geometry's (which would misplace every blob).
pub fn blobs(
    out: &FrontEndOutput,
    g: &Geometry,
    opts: BlobOptions,
    path: &Path,
) -> Result<Vec<Blob>, SonarError> {
    if out.width != g.width() || out.height != g.height() {
        return Err(SonarError::SizeMismatch {
            path: path.into(),
            image: path.into(),
            field: "geometry",
            expected: g.width() * g.height(),
            width: out.width,
            height: out.height,
        });
    }
    Ok(blob_features(&out.components, g, opts))
}

/// Writes the blob CSV (header [`BLOB_CSV_HEADER`], one row per blob).
pub(crate) fn write_csv(path: &Path, blobs: &[Blob]) -> Result<(), SonarError> {
    let mut s = String::with_capacity(64 + blobs.len() * 160);
    s.push_str(BLOB_CSV_HEADER);
    s.push('\n');
    for b in blobs {
        s.push_str(&blob_csv_row(b));
        s.push('\n');
    }
    Ok(crate::output::write_bytes(path, s.as_bytes())?)
}

/// Overlay: the frame image in gray, each blob's outline (its boundary pixels when labels
/// were read back, else its bounding box) in a distinct colour, its number beside it and a
/// cross at the intensity-weighted centroid.
pub fn overlay(img: &Gray8, out: &FrontEndOutput, blobs: &[Blob]) -> Canvas {
    let (w, h) = (img.width, img.height);
    let mut c = Canvas::from_gray(w, h, &img.data);
    // Darken slightly so outlines stand out.
    for v in c.rgb.iter_mut() {
        *v = (*v as u16 * 3 / 4) as u8;
    }
    let scale = if w.max(h) >= 600 { 2 } else { 1 };
    let root_to_blob: std::collections::HashMap<u32, usize> =
        blobs.iter().enumerate().map(|(i, b)| (b.root, i)).collect();
    match out.labels.as_ref().filter(|l| l.len() == w * h) {
        Some(labels) => {
            for y in 0..h {
                for x in 0..w {
                    let l = labels[y * w + x];
                    let Some(&bi) = root_to_blob.get(&l) else {
                        continue;
                    };
                    let edge = [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)]
                        .iter()
                        .any(|&(dx, dy)| {
                            let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                            nx < 0
                                || ny < 0
                                || nx >= w as i64
                                || ny >= h as i64
                                || labels[ny as usize * w + nx as usize] != l
                        });
                    if edge {
                        c.put(x as i64, y as i64, palette(bi));
                    }
                }
            }
        }
        None => {
            for (i, b) in blobs.iter().enumerate() {
                let [x0, y0, x1, y1] = b.bbox.map(|v| v as f64);
                c.rect(x0 - 1.0, y0 - 1.0, x1 + 1.0, y1 + 1.0, palette(i));
            }
        }
    }
    for (i, b) in blobs.iter().enumerate() {
        let [cx, cy] = b.centroid_px;
        let col = palette(i);
        c.line(cx - 2.0, cy, cx + 2.0, cy, col);
        c.line(cx, cy - 2.0, cx, cy + 2.0, col);
        let label = b.id.to_string();
        let tx = b.bbox[2] as i64 + 3;
        let ty = b.bbox[1] as i64 - 2;
        let tw = Canvas::text_width(&label, scale);
        c.fill_rect(tx - 1, ty - 1, tx + tw, ty + 7 * scale, [0, 0, 0]);
        c.text(tx, ty, &label, scale, WHITE);
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frontend::{FrontEndParams, Level, Readback};

    #[test]
    fn segments_synthetic_frame_and_draws_overlay() {
        let mut img = Gray8::new(80, 60).unwrap();
        for y in 0..60 {
            for x in 0..80 {
                img.set(x, y, ((x * 7 + y * 13) % 40) as u8);
            }
        }
        for (cx, cy) in [(20usize, 20usize), (55, 40)] {
            for y in cy - 3..=cy + 3 {
                for x in cx - 3..=cx + 3 {
                    img.set(x, y, 230);
                }
            }
        }
        let p = FrontEndParams {
            median: 3,
            low: Level::Absolute(150),
            high: Level::Absolute(200),
            ..Default::default()
        };
        let out = crate::cpu::frontend::run(
            &img,
            &p,
            Readback {
                filtered: false,
                labels: true,
            },
        )
        .unwrap();
        let g = Geometry::pixels(80, 60);
        let bs = blobs(&out, &g, BlobOptions::default(), Path::new("t.png")).unwrap();
        assert_eq!(bs.len(), 2);
        assert!(
            (bs[0].centroid_px[0] - 20.0).abs() < 0.01
                && (bs[0].centroid_px[1] - 20.0).abs() < 0.01
        );
        let ov = overlay(&img, &out, &bs);
        // An outline pixel of blob 1 has its palette colour (the 3×3 median keeps corners
        // of a 7×7 square except the extreme corner pixel).
        assert_eq!(ov.get(20, 17), palette(0));
        assert_eq!(ov.get(55, 37), palette(1));
        let wrong = Geometry::pixels(81, 60);
        assert!(blobs(&out, &wrong, BlobOptions::default(), Path::new("t.png")).is_err());
    }
}
