//! Error types shared by the image and GPU layers.
//!
//! Each subsystem keeps its own `thiserror` enum (sonar, stereo, track, …); this file holds
//! the ones every subsystem touches: image I/O and the GPU context.

use std::path::PathBuf;

/// The CLI's one-line form of an error chain, as `vigil: error: …` prints it (and the Python
/// binding raises it): each cause is appended only when its text is not already part of the
/// line, so `cannot read X: No such file…` is not followed by the same cause again.
/// (Feature `cli`: the library without it has no `anyhow`.)
#[cfg(feature = "cli")]
pub fn error_line(e: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in e.chain() {
        let s = cause.to_string();
        if s.is_empty() || line.contains(&s) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&s);
    }
    line
}

/// Errors reading, writing or validating images.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ImageError {
    /// A file could not be read.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A file is not a readable image.
    #[error("{path}: not a readable image ({reason})")]
    Decode {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        reason: String,
    },
    /// An image could not be encoded or written.
    #[error("{path}: cannot write image ({reason})")]
    Encode {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        reason: String,
    },
    /// An image size is zero, too large or inconsistent with its data.
    #[error("{what}: image size {width}x{height} is invalid ({reason})")]
    Size {
        /// The image (file or role).
        what: String,
        /// Width (px).
        width: usize,
        /// Height (px).
        height: usize,
        /// What was wrong.
        reason: String,
    },
    /// Writing an output file failed.
    #[error(transparent)]
    Output(#[from] crate::output::OutputError),
    /// A chart could not be drawn.
    #[error("{what}: cannot draw the chart ({reason})")]
    Chart {
        /// The chart (its title).
        what: String,
        /// What plotters reported.
        reason: String,
    },
    /// Two images that must have the same size differ.
    #[error("{what}: sizes differ: {a_w}x{a_h} vs {b_w}x{b_h}")]
    Mismatch {
        /// The images compared.
        what: String,
        /// Width of the first (px).
        a_w: usize,
        /// Height of the first (px).
        a_h: usize,
        /// Width of the second (px).
        b_w: usize,
        /// Height of the second (px).
        b_h: usize,
    },
}

/// Errors from the GPU layer. wgpu's own errors are kept as sources (typed), not flattened
/// into strings.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GpuError {
    /// No adapter could be opened (the text says why, e.g. `VIGIL_FORCE_CPU`).
    #[error("no GPU adapter found{0}")]
    NoAdapter(String),
    /// The adapter refused the device request.
    #[error("requesting the device failed: {0}")]
    RequestDevice(#[source] wgpu::RequestDeviceError),
    /// A buffer read-back failed (the message says how).
    #[error("GPU buffer read-back failed: {0}")]
    Readback(String),
    /// Waiting for the device failed.
    #[error("GPU wait failed: {0}")]
    Poll(#[source] wgpu::PollError),
    /// Mapping a buffer for read-back failed.
    #[error("GPU buffer read-back failed: {0}")]
    Map(#[source] wgpu::BufferAsyncError),
    /// A mapped buffer's range could not be viewed.
    #[error("GPU buffer read-back failed: {0}")]
    MapRange(#[source] wgpu::MapRangeError),
    /// A read-back did not complete within the time-out.
    #[error("GPU wait timed out after {0:?}")]
    Timeout(std::time::Duration),
    /// A buffer would exceed a device limit.
    #[error("{what} needs {needed} bytes but the device limit {limit_name} is {limit}")]
    Limit {
        /// The buffer or binding.
        what: String,
        /// Bytes it needs.
        needed: u64,
        /// The wgpu limit (e.g. `max_storage_buffer_binding_size`).
        limit_name: &'static str,
        /// The device's value of it (bytes).
        limit: u64,
    },
    /// A kernel parameter is out of range.
    #[error("invalid kernel parameter {field}: {reason}")]
    Param {
        /// The field (key) at fault.
        field: &'static str,
        /// What was wrong.
        reason: String,
    },
    /// An image is invalid for the kernel.
    #[error(transparent)]
    Image(#[from] ImageError),
}

/// One line for a TOML error: `line N, key `k`: message` (the key whose value is wrong,
/// taken from the line the parser points at), instead of the parser's multi-line snippet.
pub(crate) fn toml_error(text: &str, e: &toml::de::Error) -> String {
    let msg = e.message().trim().to_string();
    let Some(span) = e.span() else {
        return msg;
    };
    let mut start = span.start.min(text.len());
    while !text.is_char_boundary(start) {
        start -= 1;
    }
    let line_no = text[..start].matches('\n').count() + 1;
    let line_start = text[..start].rfind('\n').map_or(0, |i| i + 1);
    let line = text[line_start..].lines().next().unwrap_or("");
    match line.split_once('=') {
        Some((k, _)) if !k.trim().is_empty() && !k.trim().starts_with('[') => {
            format!("line {line_no}, key `{}`: {msg}", k.trim())
        }
        _ => format!("line {line_no}: {msg}"),
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn toml_type_error_names_the_key() {
        #[derive(serde::Deserialize, Debug)]
        #[allow(dead_code)]
        struct S {
            a: f64,
            b: f64,
        }
        let text = "a = 1.0\nb = \"x\"\n";
        let e = toml::from_str::<S>(text).unwrap_err();
        let m = super::toml_error(text, &e);
        assert!(m.contains("line 2") && m.contains("`b`"), "{m}");
    }
}
