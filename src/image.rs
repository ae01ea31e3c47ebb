//! 8-bit and float gray images, PNG / PGM / JPEG load and save with checked sizes.

use crate::error::ImageError;
use std::path::Path;

/// Largest side accepted by the loaders (pixels). Larger inputs are an error, not an OOM.
pub(crate) const MAX_SIDE: usize = 1 << 15;

/// Row-major gray image with pixel type `T`.
#[derive(Clone, Debug, PartialEq)]
pub struct Image<T> {
    /// Width (px).
    pub width: usize,
    /// Height (px).
    pub height: usize,
    /// Pixels, row-major, `width × height`.
    pub data: Vec<T>,
}

/// 8-bit gray image.
pub type Gray8 = Image<u8>;
/// 32-bit float gray image (disparity, depth, …).
pub type GrayF32 = Image<f32>;

impl<T: Copy + Default> Image<T> {
    /// A zero-filled image. Errors on a zero or oversized side.
    pub fn new(width: usize, height: usize) -> Result<Self, ImageError> {
        check_size("new image", width, height)?;
        Ok(Self {
            width,
            height,
            data: vec![T::default(); width * height],
        })
    }

    /// Wraps `data` (row-major, `width * height` long).
    pub fn from_vec(width: usize, height: usize, data: Vec<T>) -> Result<Self, ImageError> {
        check_size("image buffer", width, height)?;
        if data.len() != width * height {
            return Err(ImageError::Size {
                what: "image buffer".into(),
                width,
                height,
                reason: format!(
                    "buffer has {} elements, expected {}",
                    data.len(),
                    width * height
                ),
            });
        }
        Ok(Self {
            width,
            height,
            data,
        })
    }

    /// Pixel at column `x`, row `y` (panics outside the image).
    #[inline]
    pub fn get(&self, x: usize, y: usize) -> T {
        self.data[y * self.width + x]
    }

    /// Sets the pixel at column `x`, row `y` (panics outside the image).
    #[inline]
    pub fn set(&mut self, x: usize, y: usize, v: T) {
        self.data[y * self.width + x] = v;
    }

    /// Pixel with border replication (clamped coordinates).
    #[inline]
    pub(crate) fn get_clamped(&self, x: i64, y: i64) -> T {
        let xc = x.clamp(0, self.width as i64 - 1) as usize;
        let yc = y.clamp(0, self.height as i64 - 1) as usize;
        self.data[yc * self.width + xc]
    }

    /// Copy of the rectangle `[x0, x0+w) × [y0, y0+h)`.
    pub fn crop(&self, x0: usize, y0: usize, w: usize, h: usize) -> Result<Self, ImageError> {
        if x0 + w > self.width || y0 + h > self.height || w == 0 || h == 0 {
            return Err(ImageError::Size {
                what: "crop".into(),
                width: w,
                height: h,
                reason: format!(
                    "rectangle at ({x0},{y0}) does not fit in {}x{}",
                    self.width, self.height
                ),
            });
        }
        let mut data = Vec::with_capacity(w * h);
        for y in y0..y0 + h {
            data.extend_from_slice(&self.data[y * self.width + x0..y * self.width + x0 + w]);
        }
        Ok(Self {
            width: w,
            height: h,
            data,
        })
    }

    /// `ImageError::Mismatch` naming `what` unless `other` has the same size.
    pub(crate) fn same_size<U>(&self, other: &Image<U>, what: &str) -> Result<(), ImageError> {
        if self.width != other.width || self.height != other.height {
            return Err(ImageError::Mismatch {
                what: what.into(),
                a_w: self.width,
                a_h: self.height,
                b_w: other.width,
                b_h: other.height,
            });
        }
        Ok(())
    }
}

/// Errors on zero-sized or absurdly large images.
pub fn check_size(what: &str, width: usize, height: usize) -> Result<(), ImageError> {
    if width == 0 || height == 0 || width > MAX_SIDE || height > MAX_SIDE {
        return Err(ImageError::Size {
            what: what.into(),
            width,
            height,
            reason: format!("each side must be between 1 and {MAX_SIDE}"),
        });
    }
    Ok(())
}

impl Gray8 {
    /// Loads PNG, JPEG or PGM/PPM; colour is converted to gray (ITU-R 601 luma).
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ImageError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| ImageError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::decode(&bytes, path)
    }

    /// Decodes an in-memory encoded image; `path` is used in error messages only.
    pub(crate) fn decode(bytes: &[u8], path: &Path) -> Result<Self, ImageError> {
        if bytes.is_empty() {
            return Err(ImageError::Decode {
                path: path.into(),
                reason: "file is empty".into(),
            });
        }
        let img = image::load_from_memory(bytes).map_err(|e| ImageError::Decode {
            path: path.into(),
            reason: e.to_string(),
        })?;
        let (w, h) = (img.width() as usize, img.height() as usize);
        check_size(&path.display().to_string(), w, h)?;
        let g = img.into_luma8();
        Self::from_vec(w, h, g.into_raw())
    }

    /// Saves by extension: `.png` (default) or `.pgm`.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), ImageError> {
        let path = path.as_ref();
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or("png")
            .to_ascii_lowercase();
        let enc_err = |reason: String| ImageError::Encode {
            path: path.into(),
            reason,
        };
        if ext == "pgm" {
            let mut out = format!("P5\n{} {}\n255\n", self.width, self.height).into_bytes();
            out.extend_from_slice(&self.data);
            return Ok(crate::output::write_bytes(path, &out)?);
        }
        let buf =
            image::GrayImage::from_raw(self.width as u32, self.height as u32, self.data.clone())
                .ok_or_else(|| enc_err("buffer size".into()))?;
        write_png(path, |w| buf.write_to(w, image::ImageFormat::Png))
    }
}

/// Encodes a PNG in memory through `encode` and writes it atomically ([`crate::output`]).
fn write_png(
    path: &Path,
    encode: impl FnOnce(&mut std::io::Cursor<Vec<u8>>) -> image::ImageResult<()>,
) -> Result<(), ImageError> {
    let mut bytes = std::io::Cursor::new(Vec::new());
    encode(&mut bytes).map_err(|e| ImageError::Encode {
        path: path.into(),
        reason: e.to_string(),
    })?;
    Ok(crate::output::write_bytes(path, bytes.get_ref())?)
}

/// Saves an RGB8 buffer (`width*height*3`) as PNG.
pub(crate) fn save_rgb(
    path: &Path,
    width: usize,
    height: usize,
    rgb: &[u8],
) -> Result<(), ImageError> {
    let buf =
        image::RgbImage::from_raw(width as u32, height as u32, rgb.to_vec()).ok_or_else(|| {
            ImageError::Encode {
                path: path.into(),
                reason: "RGB buffer has the wrong length".into(),
            }
        })?;
    write_png(path, |w| buf.write_to(w, image::ImageFormat::Png))
}

/// Saves a 16-bit gray PNG.
pub fn save_gray16(
    path: &Path,
    width: usize,
    height: usize,
    data: &[u16],
) -> Result<(), ImageError> {
    let buf: image::ImageBuffer<image::Luma<u16>, Vec<u16>> =
        image::ImageBuffer::from_raw(width as u32, height as u32, data.to_vec()).ok_or_else(
            || ImageError::Encode {
                path: path.into(),
                reason: "16-bit buffer has the wrong length".into(),
            },
        )?;
    write_png(path, |w| buf.write_to(w, image::ImageFormat::Png))
}

/// Bits per channel of an image file (8, 16 or 32), read from its header.
pub(crate) fn png_bit_depth(path: &Path) -> Result<u32, ImageError> {
    let bytes = std::fs::read(path).map_err(|source| ImageError::Io {
        path: path.into(),
        source,
    })?;
    let dec = image::ImageReader::new(std::io::Cursor::new(&bytes))
        .with_guessed_format()
        .map_err(|e| ImageError::Decode {
            path: path.into(),
            reason: e.to_string(),
        })?
        .into_decoder()
        .map_err(|e| ImageError::Decode {
            path: path.into(),
            reason: e.to_string(),
        })?;
    use image::ImageDecoder;
    Ok(match dec.color_type() {
        image::ColorType::L16
        | image::ColorType::La16
        | image::ColorType::Rgb16
        | image::ColorType::Rgba16 => 16,
        image::ColorType::Rgb32F | image::ColorType::Rgba32F => 32,
        _ => 8,
    })
}

/// Loads any PNG as 16-bit gray (8-bit inputs are returned unscaled, 0..255).
pub(crate) fn load_gray16(path: &Path) -> Result<Image<u16>, ImageError> {
    let bytes = std::fs::read(path).map_err(|source| ImageError::Io {
        path: path.into(),
        source,
    })?;
    let img = image::load_from_memory(&bytes).map_err(|e| ImageError::Decode {
        path: path.into(),
        reason: e.to_string(),
    })?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    check_size(&path.display().to_string(), w, h)?;
    let data: Vec<u16> = match img {
        image::DynamicImage::ImageLuma16(b) => b.into_raw(),
        other => other
            .into_luma8()
            .into_raw()
            .into_iter()
            .map(u16::from)
            .collect(),
    };
    Image::from_vec(w, h, data)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_and_pgm_round_trip() {
        let dir = std::env::temp_dir().join(format!("vigil-img-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let img = Gray8::from_vec(3, 2, vec![0, 10, 20, 30, 40, 255]).unwrap();
        for name in ["a.png", "a.pgm"] {
            let p = dir.join(name);
            img.save(&p).unwrap();
            assert_eq!(Gray8::load(&p).unwrap(), img, "{name}");
        }
    }

    #[test]
    fn bad_inputs_are_errors() {
        assert!(Gray8::new(0, 5).is_err());
        assert!(Gray8::from_vec(2, 2, vec![0; 3]).is_err());
        let e = Gray8::decode(b"not an image", Path::new("x.png")).unwrap_err();
        assert!(e.to_string().contains("x.png"), "{e}");
        let e = Gray8::decode(b"", Path::new("empty.png")).unwrap_err();
        assert!(e.to_string().contains("empty"), "{e}");
    }

    #[test]
    fn clamped_access_replicates_border() {
        let img = Gray8::from_vec(2, 2, vec![1, 2, 3, 4]).unwrap();
        assert_eq!(img.get_clamped(-5, -5), 1);
        assert_eq!(img.get_clamped(9, 0), 2);
        assert_eq!(img.get_clamped(0, 9), 3);
    }
}
