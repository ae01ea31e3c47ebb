//! The `vigil` Python extension (cargo feature `python`, built by maturin from
//! `pyproject.toml`; the Python side is `python/vigil/`).
//!
//! Every call goes through the code the CLI runs, so results are the CLI's bytes:
//!
//! - keyword arguments are turned into the CLI's flags (`p_d=0.9` → `--p-d 0.9`) and parsed
//!   by the CLI's own clap definitions, so a bad value gets the CLI's message;
//! - `cml_run`, `vista_run` and `segment_run` call the CLI commands themselves (the `cli`
//!   module is compiled into the library under this feature) with a [`crate::cli::Host`]
//!   installed: the commands use the caller's [`PyGpu`] and print nothing on stdout; the
//!   summary comes back through `--json` as a dict;
//! - the array functions call the library functions the CLI calls (`FrontEnd::run`,
//!   `StereoMatcher::compute`, `Foveator::foveate`, `blob_features`) with the parameters the
//!   CLI builds from the same flags.
//!
//! Errors: input and parameter errors raise `ValueError`, device failures (a
//! [`GpuError`] other than a kernel parameter) `RuntimeError`; the message is the CLI's
//! `vigil: error: …` line without its prefix. The GIL is released (`Python::detach`) while
//! vigil works.

use crate::app::cml_io::load_sequence_config;
use crate::app::cml_io::write_outputs;
use crate::error::{error_line, GpuError};
use crate::frontend::{FrontEnd, FrontEndError, FrontEndParams, Readback};
use crate::gpu::Exec;
use crate::image::{Gray8, GrayF32};
use crate::params::cml::CmlError;
use crate::pipeline::cml::stream::CmlStream;
use crate::slam::Odometry;
use crate::sonar::features::{Blob, BlobOptions, BLOB_CSV_HEADER};
use crate::sonar::frame::{Frame, FrameMeta, Geometry, Sensor, SonarTruth, Sweep};
use crate::stereo::{StereoError, StereoMatcher};
use crate::vista::fovea::{FoveaError, Foveator};
use clap::Parser;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyList, PyTuple};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

// ------------------------------------------------------------------------------- errors

/// A device failure somewhere in the chain (a kernel-parameter error is bad input).
fn is_device(e: &anyhow::Error) -> bool {
    let dev = |g: &GpuError| !matches!(g, GpuError::Param { .. });
    e.chain().any(|c| {
        if let Some(g) = c.downcast_ref::<GpuError>() {
            return dev(g);
        }
        if let Some(FrontEndError::Gpu(g)) = c.downcast_ref::<FrontEndError>() {
            return dev(g);
        }
        if let Some(StereoError::Gpu(g)) = c.downcast_ref::<StereoError>() {
            return dev(g);
        }
        if let Some(FoveaError::Gpu(g)) = c.downcast_ref::<FoveaError>() {
            return dev(g);
        }
        false
    })
}

fn py_err(e: anyhow::Error) -> PyErr {
    let msg = error_line(&e);
    if is_device(&e) {
        PyRuntimeError::new_err(msg)
    } else {
        PyValueError::new_err(msg)
    }
}

fn value_err(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}

// ------------------------------------------------------------------ flags (the CLI's parser)

/// `key=value` keyword arguments as CLI flags: `--key-with-dashes value`; `True` is the bare
/// flag, `False` and `None` are left out, lists and tuples are joined with commas.
fn flags_of(kw: Option<&Bound<'_, PyDict>>, refused: &[&str]) -> PyResult<Vec<String>> {
    let mut out = Vec::new();
    let Some(kw) = kw else { return Ok(out) };
    for (k, v) in kw.iter() {
        let k: String = k.extract()?;
        if refused.contains(&k.as_str()) {
            return Err(value_err(format!(
                "'{k}' is not accepted here (it is set by the call itself)"
            )));
        }
        let flag = format!("--{}", k.replace('_', "-"));
        if v.is_none() {
            continue;
        }
        if v.is_instance_of::<PyBool>() {
            if v.extract::<bool>()? {
                out.push(flag);
            }
            continue;
        }
        let text = if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
            let parts: Vec<String> = v
                .try_iter()?
                .map(|x| x.and_then(|x| Ok(x.str()?.to_string())))
                .collect::<PyResult<_>>()?;
            parts.join(",")
        } else {
            v.str()?.to_string()
        };
        out.push(flag);
        out.push(text);
    }
    Ok(out)
}

/// Parses `argv` with the CLI's clap definitions; a clap error becomes a `ValueError` with
/// clap's message (its first line, as the CLI prints it, without `error: `).
fn parse<T: Parser>(argv: &[String]) -> PyResult<T> {
    T::try_parse_from(argv).map_err(|e| {
        let text = e.render().to_string();
        let first = text.lines().next().unwrap_or("").trim();
        value_err(first.strip_prefix("error: ").unwrap_or(first).to_string())
    })
}

fn s(x: impl std::fmt::Display) -> String {
    x.to_string()
}

fn path_str(p: &Path) -> String {
    p.to_string_lossy().into_owned()
}

/// `json.loads(text)`.
fn json_to_py(py: Python<'_>, text: &str) -> PyResult<Py<PyAny>> {
    Ok(py.import("json")?.call_method1("loads", (text,))?.unbind())
}

// ----------------------------------------------------------------------------- the context

/// Reusable per-context work objects (GPU buffers are kept between calls).
struct Work {
    fe: FrontEnd,
    sad: StereoMatcher,
    fov: Foveator,
}

/// One vigil execution context: a GPU device (or the CPU reference kernels) plus its
/// pipelines and buffers, reused by every call that is given it (`gpu=`). Opening one
/// honours `VIGIL_FORCE_CPU=1` and `VIGIL_ADAPTER=<name>`; with `VIGIL_REQUIRE_GPU=1` a
/// missing adapter raises RuntimeError.
///
/// >>> import vigil
/// >>> g = vigil.Gpu()
/// >>> g.backend in ("gpu", "cpu"), g.info()["backend"] == g.backend
/// (True, True)
#[pyclass(name = "Gpu", module = "vigil", frozen)]
pub struct PyGpu {
    exec: Exec,
    why_cpu: Option<String>,
    work: Mutex<Work>,
}

impl PyGpu {
    fn open() -> Result<Self, GpuError> {
        let (exec, why_cpu) = Exec::auto()?;
        Ok(Self::with_exec(exec, why_cpu))
    }

    fn with_exec(exec: Exec, why_cpu: Option<String>) -> Self {
        let work = Work {
            fe: FrontEnd::new(&exec),
            sad: StereoMatcher::new(&exec),
            fov: Foveator::new(&exec),
        };
        Self {
            exec,
            why_cpu,
            work: Mutex::new(work),
        }
    }

    fn work(&self) -> std::sync::MutexGuard<'_, Work> {
        // A panic inside a call poisons the lock; the objects hold only scratch buffers.
        self.work.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn info_json(&self) -> serde_json::Value {
        let mut m = serde_json::Map::new();
        m.insert("version".into(), env!("CARGO_PKG_VERSION").into());
        match &self.exec {
            Exec::Gpu(g) => {
                m.insert("backend".into(), "gpu".into());
                if let Ok(serde_json::Value::Object(i)) = serde_json::to_value(&g.info) {
                    for (k, v) in i {
                        let k = if k == "name" {
                            "adapter".to_string()
                        } else {
                            k
                        };
                        let k = if k == "backend" { "api".to_string() } else { k };
                        m.insert(k, v);
                    }
                }
            }
            Exec::Cpu => {
                m.insert("backend".into(), "cpu".into());
                m.insert("adapter".into(), "CPU reference".into());
                if let Some(w) = &self.why_cpu {
                    m.insert("reason".into(), w.clone().into());
                }
            }
        }
        serde_json::Value::Object(m)
    }
}

#[pymethods]
impl PyGpu {
    /// Opens the GPU vigil would use (`VIGIL_ADAPTER` picks one by name), or the CPU
    /// reference kernels when there is none or `VIGIL_FORCE_CPU=1`.
    #[new]
    fn new(py: Python<'_>) -> PyResult<Self> {
        py.detach(Self::open)
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))
    }

    /// "gpu" or "cpu".
    #[getter]
    fn backend(&self) -> &'static str {
        match self.exec {
            Exec::Gpu(_) => "gpu",
            Exec::Cpu => "cpu",
        }
    }

    /// Adapter, backend, driver and limits (as `vigil info`).
    fn info(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        json_to_py(py, &self.info_json().to_string())
    }

    fn __repr__(&self) -> String {
        format!("vigil.Gpu({})", self.exec.describe())
    }
}

static DEFAULT_GPU: Mutex<Option<Py<PyGpu>>> = Mutex::new(None);

/// The context shared by calls that are not given one (opened on first use).
#[pyfunction]
fn default_gpu(py: Python<'_>) -> PyResult<Py<PyGpu>> {
    let mut d = DEFAULT_GPU.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(g) = d.as_ref() {
        return Ok(g.clone_ref(py));
    }
    let g = Py::new(py, PyGpu::new(py)?)?;
    *d = Some(g.clone_ref(py));
    Ok(g)
}

fn gpu_or_default(py: Python<'_>, gpu: Option<Py<PyGpu>>) -> PyResult<Py<PyGpu>> {
    match gpu {
        Some(g) => Ok(g),
        None => default_gpu(py),
    }
}

// --------------------------------------------------------------------------------- arrays

/// A 2-D uint8 array as an image (copied: the GIL is released during the work).
fn gray8(name: &str, a: &Bound<'_, PyAny>) -> PyResult<Gray8> {
    let arr: PyReadonlyArray2<'_, u8> = a.extract().map_err(|_| {
        let shape = a
            .getattr("shape")
            .and_then(|s| s.str().map(|s| s.to_string()))
            .unwrap_or_else(|_| "?".into());
        let dtype = a
            .getattr("dtype")
            .and_then(|s| s.str().map(|s| s.to_string()))
            .unwrap_or_else(|_| a.get_type().to_string());
        value_err(format!(
            "{name}: expected a 2-D uint8 array (H, W), got dtype {dtype} with shape {shape}"
        ))
    })?;
    let (h, w) = (arr.shape()[0], arr.shape()[1]);
    let data: Vec<u8> = arr.as_array().iter().copied().collect();
    Gray8::from_vec(w, h, data).map_err(|e| value_err(format!("{name}: {e}")))
}

fn grayf32(name: &str, a: &Bound<'_, PyAny>) -> PyResult<GrayF32> {
    let arr: PyReadonlyArray2<'_, f32> = a.extract().map_err(|_| {
        value_err(format!(
            "{name}: expected a 2-D float32 array (H, W) (inf or NaN = invalid)"
        ))
    })?;
    let (h, w) = (arr.shape()[0], arr.shape()[1]);
    let data: Vec<f32> = arr.as_array().iter().copied().collect();
    GrayF32::from_vec(w, h, data).map_err(|e| value_err(format!("{name}: {e}")))
}

fn to_2d<'py, T: numpy::Element>(
    py: Python<'py>,
    h: usize,
    w: usize,
    v: Vec<T>,
) -> PyResult<Bound<'py, PyAny>> {
    let a =
        Array2::from_shape_vec((h, w), v).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    Ok(a.into_pyarray(py).into_any())
}

// ------------------------------------------------------------------------------ functions

/// `v`, or the CLI default `x` (as text: it is parsed like a flag value).
fn or_default<'py>(
    py: Python<'py>,
    v: Option<Bound<'py, PyAny>>,
    x: &str,
) -> PyResult<Bound<'py, PyAny>> {
    match v {
        Some(v) if !v.is_none() => Ok(v),
        _ => Ok(s(x).into_pyobject(py)?.into_any()),
    }
}

/// `vigil.info()`: the default context's adapter, backend, driver and limits.
#[pyfunction]
fn info(py: Python<'_>) -> PyResult<Py<PyAny>> {
    let g = default_gpu(py)?;
    g.get().info(py)
}

/// Front-end flags parsed as `vigil sonar segment` parses them.
fn segment_args(
    median: &Bound<'_, PyAny>,
    low: &Bound<'_, PyAny>,
    high: &Bound<'_, PyAny>,
    min_area: &Bound<'_, PyAny>,
    kw: Option<&Bound<'_, PyDict>>,
) -> PyResult<crate::cli::sonar::SegmentArgs> {
    #[derive(Parser)]
    #[command(name = "vigil sonar")]
    struct W {
        #[command(subcommand)]
        cmd: crate::cli::sonar::SonarCmd,
    }
    let mut argv = vec![
        s("vigil sonar"),
        s("segment"),
        s("<array>"),
        s("--out"),
        s("<none>"),
        s("--median"),
        median.str()?.to_string(),
        s("--low"),
        low.str()?.to_string(),
        s("--high"),
        high.str()?.to_string(),
        s("--min-area"),
        min_area.str()?.to_string(),
    ];
    argv.extend(flags_of(kw, &["out", "json", "inputs"])?);
    let crate::cli::sonar::SonarCmd::Segment(a) = parse::<W>(&argv)?.cmd;
    Ok(a)
}

fn frontend_params(a: &crate::cli::sonar::SegmentArgs) -> PyResult<FrontEndParams> {
    let p = FrontEndParams {
        median: a.median,
        low: a.low,
        high: a.high,
        detection: a.detection,
        ..Default::default()
    };
    p.validate()
        .map_err(|e| value_err(format!("--median/--low/--high/--detection: {e}")))?;
    Ok(p)
}

/// `vigil.median(img, k=5)`: the front end's median filter (window k×k, odd, 1..15).
#[pyfunction]
#[pyo3(signature = (img, k = None, *, gpu = None))]
fn median<'py>(
    py: Python<'py>,
    img: &Bound<'py, PyAny>,
    k: Option<Bound<'py, PyAny>>,
    gpu: Option<Py<PyGpu>>,
) -> PyResult<Bound<'py, PyAny>> {
    let k = or_default(py, k, "5")?;
    let zero = or_default(py, None, "0")?;
    let one = or_default(py, None, "1")?;
    let a = segment_args(&k, &zero, &zero, &one, None)?;
    let p = frontend_params(&a)?;
    let img = gray8("img", img)?;
    let g = gpu_or_default(py, gpu)?;
    let gg = g.get();
    let (w, h) = (img.width, img.height);
    let out = py
        .detach(|| {
            gg.work().fe.run(
                &img,
                &p,
                Readback {
                    filtered: true,
                    labels: false,
                },
            )
        })
        .map_err(|e| py_err(e.into()))?;
    let f = out
        .filtered
        .ok_or_else(|| PyRuntimeError::new_err("the front end returned no filtered image"))?;
    to_2d(py, h, w, f.data)
}

/// The blob CSV's columns as numpy arrays (header order).
fn blob_columns<'py>(py: Python<'py>, blobs: &[Blob]) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let f = |g: &dyn Fn(&Blob) -> f64| -> Vec<f64> { blobs.iter().map(g).collect() };
    let u = |g: &dyn Fn(&Blob) -> u64| -> Vec<u64> { blobs.iter().map(g).collect() };
    for name in BLOB_CSV_HEADER.split(',') {
        let col: Bound<'py, PyAny> = match name {
            "id" => PyArray1::from_vec(py, u(&|b| b.id as u64)).into_any(),
            "x_m" => PyArray1::from_vec(py, f(&|b| b.pos[0])).into_any(),
            "y_m" => PyArray1::from_vec(py, f(&|b| b.pos[1])).into_any(),
            "x_bin_m" => PyArray1::from_vec(py, f(&|b| b.pos_bin[0])).into_any(),
            "y_bin_m" => PyArray1::from_vec(py, f(&|b| b.pos_bin[1])).into_any(),
            "range_m" => PyArray1::from_vec(py, f(&|b| b.range)).into_any(),
            "bearing_rad" => PyArray1::from_vec(py, f(&|b| b.bearing)).into_any(),
            "area_px" => PyArray1::from_vec(py, u(&|b| b.area_px)).into_any(),
            "area_m2" => PyArray1::from_vec(py, f(&|b| b.area_m2)).into_any(),
            "phi1" => PyArray1::from_vec(py, f(&|b| b.phi1)).into_any(),
            "phi1_px" => PyArray1::from_vec(py, f(&|b| b.phi1_px)).into_any(),
            "mean_intensity" => PyArray1::from_vec(py, f(&|b| b.mean_intensity)).into_any(),
            "max_intensity" => PyArray1::from_vec(py, u(&|b| b.max_intensity as u64)).into_any(),
            "col" => PyArray1::from_vec(py, f(&|b| b.centroid_px[0])).into_any(),
            "row" => PyArray1::from_vec(py, f(&|b| b.centroid_px[1])).into_any(),
            "col_bin" => PyArray1::from_vec(py, f(&|b| b.centroid_bin_px[0])).into_any(),
            "row_bin" => PyArray1::from_vec(py, f(&|b| b.centroid_bin_px[1])).into_any(),
            "bbox_x0" => PyArray1::from_vec(py, u(&|b| b.bbox[0] as u64)).into_any(),
            "bbox_y0" => PyArray1::from_vec(py, u(&|b| b.bbox[1] as u64)).into_any(),
            "bbox_x1" => PyArray1::from_vec(py, u(&|b| b.bbox[2] as u64)).into_any(),
            "bbox_y1" => PyArray1::from_vec(py, u(&|b| b.bbox[3] as u64)).into_any(),
            "root" => PyArray1::from_vec(py, u(&|b| b.root as u64)).into_any(),
            "truncated" => {
                PyArray1::from_vec(py, blobs.iter().map(|b| b.truncated).collect::<Vec<bool>>())
                    .into_any()
            }
            other => {
                return Err(PyRuntimeError::new_err(format!(
                    "blob CSV column '{other}' has no Python column (update src/python.rs)"
                )))
            }
        };
        d.set_item(name, col)?;
    }
    Ok(d)
}

/// `vigil.sonar_segment(img, median=5, low="97%", high="99%", min_area=1, **flags)`: the
/// blobs of `vigil sonar segment` on a bare image (pixel units), as numpy columns. With
/// `out=DIR` (and `name`) it also writes `DIR/<name>.csv` and `DIR/<name>_overlay.png` as
/// the CLI does.
#[pyfunction]
#[pyo3(signature = (img, median = None, low = None, high = None, min_area = None, *, out = None, name = "frame", gpu = None, **flags))]
#[allow(clippy::too_many_arguments)]
fn sonar_segment<'py>(
    py: Python<'py>,
    img: &Bound<'py, PyAny>,
    median: Option<Bound<'py, PyAny>>,
    low: Option<Bound<'py, PyAny>>,
    high: Option<Bound<'py, PyAny>>,
    min_area: Option<Bound<'py, PyAny>>,
    out: Option<PathBuf>,
    name: &str,
    gpu: Option<Py<PyGpu>>,
    flags: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    let d = |v, x| or_default(py, v, x);
    let a = segment_args(
        &d(median, "5")?,
        &d(low, "97%")?,
        &d(high, "99%")?,
        &d(min_area, "1")?,
        flags,
    )?;
    let params = frontend_params(&a)?;
    let image = gray8("img", img)?;
    let opts = BlobOptions {
        drop_border: !a.keep_border,
        min_area: a.min_area,
    };
    let g = gpu_or_default(py, gpu)?;
    let gg = g.get();
    let name = name.to_string();
    let blobs = py
        .detach(|| -> anyhow::Result<Vec<Blob>> {
            // as Frame::load_or_bare does for an image with no sidecar
            let meta = FrameMeta {
                time: 0.0,
                sensor: Sensor::SideScan,
                geometry: Geometry::pixels(image.width, image.height),
                image: None,
                scan_duration: 0.0,
                sweep: Sweep::default(),
            };
            let geom = meta.geometry;
            let rb = Readback {
                filtered: false,
                labels: true,
            };
            let output = gg.work().fe.run(&image, &params.for_geometry(&geom), rb)?;
            let blobs = crate::sonar::segment::blobs(&output, &geom, opts, Path::new("<array>"))?;
            if let Some(dir) = &out {
                let mut plan = crate::output::OutputPlan::new();
                plan.dir(dir, "out")?;
                plan.file_in(dir, &format!("{name}.csv"), "blob CSV")?;
                plan.file_in(dir, &format!("{name}_overlay.png"), "overlay")?;
                plan.create_dirs()?;
                let seg = crate::sonar::segment::Segmented {
                    frame: Frame {
                        meta,
                        image: image.clone(),
                        path: PathBuf::from("<array>"),
                        image_path: PathBuf::from("<array>"),
                    },
                    bare: true,
                    output,
                    blobs: blobs.clone(),
                };
                crate::sonar::segment::write_outputs(&seg, dir, &name)?;
            }
            Ok(blobs)
        })
        .map_err(py_err)?;
    blob_columns(py, &blobs)
}

/// `vigil.stereo_disparity(left, right, max_disp=64, block=9, lr_tol=1, uniqueness=15,
/// subpixel=True, **flags)`: SAD disparity of a rectified pair (float32, inf = invalid), as
/// `vigil stereo disparity` computes it (other flags: min_disp, sad_max, texture,
/// prefilter_cap).
#[pyfunction]
#[pyo3(signature = (left, right, max_disp = None, block = None, lr_tol = None, uniqueness = None, subpixel = true, *, gpu = None, **flags))]
#[allow(clippy::too_many_arguments)]
fn stereo_disparity<'py>(
    py: Python<'py>,
    left: &Bound<'py, PyAny>,
    right: &Bound<'py, PyAny>,
    max_disp: Option<Bound<'py, PyAny>>,
    block: Option<Bound<'py, PyAny>>,
    lr_tol: Option<Bound<'py, PyAny>>,
    uniqueness: Option<Bound<'py, PyAny>>,
    subpixel: bool,
    gpu: Option<Py<PyGpu>>,
    flags: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyAny>> {
    let max_disp = or_default(py, max_disp, "64")?;
    let block = or_default(py, block, "9")?;
    let lr_tol = or_default(py, lr_tol, "1")?;
    let uniqueness = or_default(py, uniqueness, "15")?;
    #[derive(Parser)]
    #[command(name = "vigil stereo")]
    struct W {
        #[command(subcommand)]
        cmd: crate::cli::stereo::StereoCmd,
    }
    let mut argv = vec![
        s("vigil stereo"),
        s("disparity"),
        s("--left"),
        s("<left>"),
        s("--right"),
        s("<right>"),
        s("--out"),
        s("<none>"),
        s("--max-disp"),
        max_disp.str()?.to_string(),
        s("--block"),
        block.str()?.to_string(),
        s("--lr-tol"),
        lr_tol.str()?.to_string(),
        s("--uniqueness"),
        uniqueness.str()?.to_string(),
        s("--subpixel"),
        s(subpixel),
    ];
    argv.extend(flags_of(
        flags,
        &["left", "right", "out", "json", "calib", "preview", "ply"],
    )?);
    let crate::cli::stereo::StereoCmd::Disparity(a) = parse::<W>(&argv)?.cmd else {
        return Err(PyRuntimeError::new_err("parsed the wrong command"));
    };
    let p = crate::cli::stereo::params(&a);
    let l = gray8("left", left)?;
    let r = gray8("right", right)?;
    let g = gpu_or_default(py, gpu)?;
    let gg = g.get();
    let d = py
        .detach(|| gg.work().sad.compute(&l, &r, &p))
        .map_err(|e| py_err(e.into()))?;
    to_2d(py, d.height, d.width, d.data)
}

/// `vigil._vigil._time_disparity(left, right, reps, max_disp=64)`: seconds of each of `reps`
/// `StereoMatcher::compute` calls made from Rust on the context's matcher (the same work as
/// `stereo_disparity` without the Python side), for measuring the binding's overhead.
#[pyfunction]
#[pyo3(signature = (left, right, reps, max_disp = 64, *, gpu = None))]
fn _time_disparity(
    py: Python<'_>,
    left: &Bound<'_, PyAny>,
    right: &Bound<'_, PyAny>,
    reps: usize,
    max_disp: u32,
    gpu: Option<Py<PyGpu>>,
) -> PyResult<Vec<f64>> {
    let l = gray8("left", left)?;
    let r = gray8("right", right)?;
    let p = crate::stereo::SadParams {
        num_disp: max_disp,
        ..Default::default()
    };
    let g = gpu_or_default(py, gpu)?;
    let gg = g.get();
    py.detach(|| -> Result<Vec<f64>, StereoError> {
        let mut w = gg.work();
        let mut out = Vec::with_capacity(reps);
        for _ in 0..reps {
            let t = std::time::Instant::now();
            let d = w.sad.compute(&l, &r, &p)?;
            out.push(t.elapsed().as_secs_f64());
            std::hint::black_box(d);
        }
        Ok(out)
    })
    .map_err(|e| py_err(e.into()))
}

/// `vigil.fovea(img, disp=None, rings=64, wedges=128, **flags)`: the log-polar fovea of
/// `vigil stereo segment` (flags: fovea, max_radius, stat).
#[pyfunction]
#[pyo3(signature = (img, disp = None, rings = None, wedges = None, *, gpu = None, **flags))]
fn fovea<'py>(
    py: Python<'py>,
    img: &Bound<'py, PyAny>,
    disp: Option<&Bound<'py, PyAny>>,
    rings: Option<&Bound<'py, PyAny>>,
    wedges: Option<&Bound<'py, PyAny>>,
    gpu: Option<Py<PyGpu>>,
    flags: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    #[derive(Parser)]
    #[command(name = "vigil stereo")]
    struct W {
        #[command(subcommand)]
        cmd: crate::cli::stereo::StereoCmd,
    }
    let mut argv = vec![
        s("vigil stereo"),
        s("segment"),
        s("--left"),
        s("<img>"),
        s("--disp"),
        s("<disp>"),
        s("--out"),
        s("<none>"),
    ];
    if let Some(r) = rings {
        argv.extend([s("--rings"), r.str()?.to_string()]);
    }
    if let Some(w) = wedges {
        argv.extend([s("--wedges"), w.str()?.to_string()]);
    }
    argv.extend(flags_of(
        flags,
        &["left", "right", "disp", "out", "json", "calib"],
    )?);
    let crate::cli::stereo::StereoCmd::Segment(a) = parse::<W>(&argv)?.cmd else {
        return Err(PyRuntimeError::new_err("parsed the wrong command"));
    };
    let p = crate::cli::segment::params(&a);
    let image = gray8("img", img)?;
    let disparity = match disp {
        Some(d) if !d.is_none() => grayf32("disp", d)?,
        _ => GrayF32::from_vec(
            image.width,
            image.height,
            vec![f32::INFINITY; image.width * image.height],
        )
        .map_err(|e| value_err(format!("img: {e}")))?,
    };
    if (disparity.width, disparity.height) != (image.width, image.height) {
        return Err(value_err(format!(
            "disp: {}x{} but img is {}x{}",
            disparity.width, disparity.height, image.width, image.height
        )));
    }
    let g = gpu_or_default(py, gpu)?;
    let gg = g.get();
    let (fv, tables) = py
        .detach(|| -> Result<_, FoveaError> {
            let mut w = gg.work();
            let mut fv = w.fov.foveate(&image, &disparity, &p.geometry, p.stat)?;
            let t = w.fov.tables(image.width, image.height, &p.geometry)?;
            // as Segmenter::segment: sectors off the image have no disparity of their own
            let (iw, ih) = (image.width as f64, image.height as f64);
            for (s, d) in fv.disparity.iter_mut().enumerate() {
                if fv.counts[s] == 0 {
                    let (x, y) = t.sector_centre(s);
                    if !(x >= 0.0 && y >= 0.0 && x <= iw && y <= ih) {
                        *d = f32::NAN;
                    }
                }
            }
            Ok((fv, t))
        })
        .map_err(|e| py_err(e.into()))?;
    let (r, w) = (fv.rings, fv.wedges);
    let out = PyDict::new(py);
    out.set_item("rings", r)?;
    out.set_item("wedges", w)?;
    out.set_item("intensity", to_2d(py, r, w, fv.intensity.clone())?)?;
    out.set_item("disparity", to_2d(py, r, w, fv.disparity.clone())?)?;
    out.set_item("counts", to_2d(py, r, w, fv.counts.clone())?)?;
    out.set_item("valid", to_2d(py, r, w, fv.valid.clone())?)?;
    let ii = fv.intensity_image(&tables);
    out.set_item("intensity_image", to_2d(py, ii.height, ii.width, ii.data)?)?;
    let di = fv.disparity_image(&tables, None);
    out.set_item("disparity_image", to_2d(py, di.height, di.width, di.data)?)?;
    let c = fv.cortical_image();
    out.set_item("cortical", to_2d(py, c.height, c.width, c.data)?)?;
    Ok(out)
}

// ------------------------------------------------------------------- whole CLI commands

/// Runs a CLI command with the context `g` installed, `--json` pointing at a temporary file
/// unless the caller gave one; returns the summary. On a command error after the summary
/// was written (e.g. skipped frames) the exception carries it as `.summary`.
fn run_command(
    py: Python<'_>,
    g: &PyGpu,
    mut argv: Vec<String>,
    user_json: Option<PathBuf>,
    run: fn(Vec<String>) -> anyhow::Result<()>,
) -> PyResult<Py<PyAny>> {
    static N: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let (json, tmp) = match user_json {
        Some(j) => (j, None),
        None => {
            let k = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let dir = std::env::temp_dir().join(format!("vigil-py-{}-{k}", std::process::id()));
            std::fs::create_dir_all(&dir)
                .map_err(|e| PyRuntimeError::new_err(format!("{}: {e}", dir.display())))?;
            (dir.join("summary.json"), Some(dir))
        }
    };
    argv.push(s("--json"));
    argv.push(path_str(&json));
    let exec = g.exec.clone();
    let r = py.detach(|| crate::cli::with_host(crate::cli::Host { exec }, || run(argv)));
    let text = std::fs::read_to_string(&json).ok();
    if let Some(d) = tmp {
        let _ = std::fs::remove_dir_all(d);
    }
    let summary = match &text {
        Some(t) => Some(json_to_py(py, t)?),
        None => None,
    };
    match r {
        Ok(()) => summary.ok_or_else(|| {
            PyRuntimeError::new_err(format!(
                "the command wrote no summary to {}",
                json.display()
            ))
        }),
        Err(e) => {
            let err = py_err(e);
            if let Some(sm) = summary {
                err.value(py).setattr("summary", sm)?;
            }
            Err(err)
        }
    }
}

fn user_json(flags: Option<&Bound<'_, PyDict>>) -> PyResult<Option<PathBuf>> {
    match flags.map(|f| f.get_item("json")).transpose()?.flatten() {
        Some(v) if !v.is_none() => Ok(Some(v.extract()?)),
        _ => Ok(None),
    }
}

fn without_json<'py>(flags: Option<&Bound<'py, PyDict>>) -> PyResult<Option<Bound<'py, PyDict>>> {
    let Some(f) = flags else { return Ok(None) };
    let c = f.copy()?;
    if c.contains("json")? {
        c.del_item("json")?;
    }
    Ok(Some(c))
}

/// `vigil.cml_run(seq_dir, out_dir, **config)`: `vigil cml run SEQ --out OUT` with the
/// keyword arguments as flags (`p_d=0.9`, `associator="gnn"`, `config="cml.toml"`, …);
/// returns the summary (the `--json` object). `seq_dir = None` with `observations=…`
/// (and `odometry=…`, `truth=…`) runs a landmark log, as the CLI without a sequence.
#[pyfunction]
#[pyo3(signature = (seq_dir, out_dir, *, gpu = None, **config))]
fn cml_run(
    py: Python<'_>,
    seq_dir: Option<PathBuf>,
    out_dir: PathBuf,
    gpu: Option<Py<PyGpu>>,
    config: Option<&Bound<'_, PyDict>>,
) -> PyResult<Py<PyAny>> {
    let (argv, uj) = run_argv("vigil cml", seq_dir.as_deref(), &out_dir, config)?;
    let g = gpu_or_default(py, gpu)?;
    run_command(py, g.get(), argv, uj, |argv| {
        #[derive(Parser)]
        #[command(name = "vigil cml")]
        struct W {
            #[command(subcommand)]
            cmd: crate::cli::cml::CmlCmd,
        }
        let w = W::try_parse_from(&argv).map_err(|e| anyhow::anyhow!(first_line(&e)))?;
        crate::cli::cml::run(w.cmd)
    })
}

/// `PROG run SEQ --out OUT` plus the keyword arguments as flags (`json` taken apart: the
/// caller's own `--json FILE`, if any), as `cml_run` and `vista_run` pass them to the CLI.
fn run_argv(
    prog: &str,
    seq_dir: Option<&Path>,
    out_dir: &Path,
    config: Option<&Bound<'_, PyDict>>,
) -> PyResult<(Vec<String>, Option<PathBuf>)> {
    let mut argv = vec![s(prog), s("run")];
    argv.extend(seq_dir.map(path_str));
    argv.extend([s("--out"), path_str(out_dir)]);
    argv.extend(flags_of(
        without_json(config)?.as_ref(),
        &["out", "sequence"],
    )?);
    Ok((argv, user_json(config)?))
}

fn first_line(e: &clap::Error) -> String {
    let text = e.render().to_string();
    let first = text.lines().next().unwrap_or("").trim().to_string();
    first.strip_prefix("error: ").unwrap_or(&first).to_string()
}

/// `vigil.vista_run(seq_dir, out_dir, **config)`: `vigil vista run SEQ --out OUT` with the
/// keyword arguments as flags (`k=6`, `disparities=48`, `panel_every=0`, …); returns the
/// summary.
#[pyfunction]
#[pyo3(signature = (seq_dir, out_dir, *, gpu = None, **config))]
fn vista_run(
    py: Python<'_>,
    seq_dir: PathBuf,
    out_dir: PathBuf,
    gpu: Option<Py<PyGpu>>,
    config: Option<&Bound<'_, PyDict>>,
) -> PyResult<Py<PyAny>> {
    let (argv, uj) = run_argv("vigil vista", Some(&seq_dir), &out_dir, config)?;
    let g = gpu_or_default(py, gpu)?;
    run_command(py, g.get(), argv, uj, |argv| {
        #[derive(Parser)]
        #[command(name = "vigil vista")]
        struct W {
            #[command(subcommand)]
            cmd: crate::cli::vista::VistaCmd,
        }
        let w = W::try_parse_from(&argv).map_err(|e| anyhow::anyhow!(first_line(&e)))?;
        crate::cli::vista::run(w.cmd)
    })
}

/// `vigil.segment_run(inputs, out_dir, **flags)`: `vigil sonar segment INPUTS… --out OUT`
/// (frames, sidecars or folders); returns the summary.
#[pyfunction]
#[pyo3(signature = (inputs, out_dir, *, gpu = None, **flags))]
fn segment_run(
    py: Python<'_>,
    inputs: &Bound<'_, PyAny>,
    out_dir: PathBuf,
    gpu: Option<Py<PyGpu>>,
    flags: Option<&Bound<'_, PyDict>>,
) -> PyResult<Py<PyAny>> {
    let inputs: Vec<PathBuf> = match inputs.extract::<PathBuf>() {
        Ok(p) => vec![p],
        Err(_) => inputs.extract()?,
    };
    let mut argv = vec![s("vigil sonar"), s("segment")];
    argv.extend(inputs.iter().map(|p| path_str(p)));
    argv.extend([s("--out"), path_str(&out_dir)]);
    let uj = user_json(flags)?;
    argv.extend(flags_of(without_json(flags)?.as_ref(), &["out", "inputs"])?);
    let g = gpu_or_default(py, gpu)?;
    run_command(py, g.get(), argv, uj, |argv| {
        #[derive(Parser)]
        #[command(name = "vigil sonar")]
        struct W {
            #[command(subcommand)]
            cmd: crate::cli::sonar::SonarCmd,
        }
        let w = W::try_parse_from(&argv).map_err(|e| anyhow::anyhow!(first_line(&e)))?;
        crate::cli::sonar::run(w.cmd)
    })
}

// ------------------------------------------------------------------------ streaming CML

/// The stream moved into `Python::detach`. SAFETY: `CmlStream` is not `Send` only because
/// its associator is a `Box<dyn Associator>` without a `Send` bound; every associator it
/// can hold (`Mht`, `Gnn`, `NearestNeighbour`) is `Send` (checked below at compile time),
/// and a `Cml` object is used by one thread at a time (pyo3's borrow flag).
struct SendStream(CmlStream);
unsafe impl Send for SendStream {}
impl SendStream {
    fn get(&mut self) -> &mut CmlStream {
        &mut self.0
    }
    fn into_inner(self) -> CmlStream {
        self.0
    }
}
const _: fn() = || {
    fn send<T: Send>() {}
    send::<crate::track::Mht>();
    send::<crate::track::Gnn>();
    send::<crate::track::NearestNeighbour>();
    send::<crate::slam::StochasticMap>();
};

/// Streaming CML: `vigil.Cml(config)`, then `.step(frame, time, odometry=None)` per sonar
/// frame, `.map()` at any time and `.finish(out_dir=None)` at the end (the final map,
/// trajectory and plots of `vigil cml run`, the same bytes for the same frames).
///
/// `config`: `sidecar` (a frame sidecar .toml: geometry, sweep, scan duration; required),
/// `sequence` (a folder whose sequence.toml and truth.json apply, optional), `truth`
/// (truth.json, optional), and any `vigil cml run` flag (`p_d`, `associator`, ...).
///
/// >>> import glob, vigil
/// >>> seq = "assets/sonar/sim_tank"
/// >>> c = vigil.Cml({"sidecar": f"{seq}/frame_0000.toml", "sequence": seq})  # doctest: +SKIP
/// >>> for k, img in enumerate(frames):                  # uint8 [100, 90] arrays  # doctest: +SKIP
/// ...     rec = c.step(img, time=0.5 * k)
/// >>> c.map()["targets"][0].keys()  # doctest: +SKIP
/// dict_keys(['cov', 'id', 'phi1', 'size', 'x', 'y'])
/// >>> c.finish("out/cml_stream")["frames"]  # doctest: +SKIP
/// 17
#[pyclass(name = "Cml", module = "vigil")]
pub struct PyCml {
    gpu: Py<PyGpu>,
    stream: Mutex<Option<SendStream>>,
    fe: FrontEndParams,
}

fn map_dict(
    py: Python<'_>,
    m: &crate::slam::StochasticMap,
    frames: usize,
    time: f64,
) -> PyResult<Py<PyAny>> {
    let v = m.vehicle();
    let p = m.P_vv();
    let targets: Vec<serde_json::Value> = m
        .targets()
        .map(|e| {
            let cov: Vec<Vec<f64>> = (0..4)
                .map(|i| (0..4).map(|j| e.P[(i, j)]).collect())
                .collect();
            serde_json::json!({
                "id": e.id, "x": e.x[0], "y": e.x[1], "size": e.x[2], "phi1": e.x[3], "cov": cov,
            })
        })
        .collect();
    let j = serde_json::json!({
        "frames": frames,
        "time": time,
        "vehicle": [v[0], v[1], v[2], v[3], v[4], v[5]],
        "vehicle_cov": (0..6).map(|i| (0..6).map(|k| p[(i, k)]).collect::<Vec<f64>>()).collect::<Vec<_>>(),
        "targets": targets,
    });
    json_to_py(py, &j.to_string())
}

/// A frame record as a dict (the trajectory CSV's quantities plus the observations).
fn record_json(r: &crate::params::cml_result::FrameRecord) -> serde_json::Value {
    use crate::track::Association;
    let labels: Vec<serde_json::Value> = r
        .labels
        .iter()
        .map(|a| match a {
            Association::Target(id) => serde_json::json!(id),
            Association::Tentative(_) => "tentative".into(),
            Association::NewTarget(_) => "new".into(),
            Association::FalseAlarm => "clutter".into(),
        })
        .collect();
    let c = &r.pose_cov;
    serde_json::json!({
        "frame": r.index,
        "time": r.t,
        "x": r.state[0], "y": r.state[1], "psi": r.state[2],
        "vx": r.state[3], "vy": r.state[4], "psi_rate": r.state[5],
        "sigma_x": c[0][0].sqrt(), "sigma_y": c[1][1].sqrt(), "sigma_psi": c[2][2].sqrt(),
        "pose_cov": c,
        "observations": r.obs.iter().map(|o| [o.x, o.y]).collect::<Vec<_>>(),
        "labels": labels,
        "targets": r.targets,
        "hypotheses": r.hypotheses,
        "in_view": r.in_view,
        "gap": r.gap,
        "truth_pose": r.truth_pose,
    })
}

fn odometry_of(o: &Bound<'_, PyAny>) -> PyResult<Odometry> {
    let v: Vec<f64> = o.extract().map_err(|_| {
        value_err("odometry: expected (dx, dy, dpsi) or (dx, dy, dpsi, q_xx, q_yy, q_psi)")
    })?;
    // defaults of the odometry CSV (read_odometry_csv): 1e-4 m², 1e-4 m², 1e-5 rad²
    let (qx, qy, qp) = match v.len() {
        3 => (1e-4, 1e-4, 1e-5),
        6 => (v[3], v[4], v[5]),
        n => {
            return Err(value_err(format!(
                "odometry: {n} values; expected (dx, dy, dpsi) or (dx, dy, dpsi, q_xx, q_yy, q_psi)"
            )))
        }
    };
    if [qx, qy, qp].iter().any(|q| !(q.is_finite() && *q >= 0.0)) {
        return Err(value_err("odometry: variances must be finite and ≥ 0"));
    }
    Ok(Odometry {
        dx: v[0],
        dy: v[1],
        dpsi: v[2],
        Q: nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(qx, qy, qp)),
    })
}

impl PyCml {
    /// The stream, or an error when another thread is using it (waiting here while holding
    /// the GIL could deadlock with that thread getting the GIL back).
    fn lock(&self) -> PyResult<std::sync::MutexGuard<'_, Option<SendStream>>> {
        match self.stream.try_lock() {
            Ok(g) => Ok(g),
            Err(std::sync::TryLockError::Poisoned(p)) => Ok(p.into_inner()),
            Err(std::sync::TryLockError::WouldBlock) => Err(PyRuntimeError::new_err(
                "vigil.Cml is in use by another thread (one call at a time per stream)",
            )),
        }
    }
}

#[pymethods]
impl PyCml {
    /// `config`: `sidecar` (a frame sidecar TOML: geometry, sweep, scan duration; required),
    /// optional `sequence` (a folder whose sequence.toml applies, and its truth.json),
    /// optional `truth` (truth.json), and any `vigil cml run` flag (`p_d`, `associator`,
    /// `median`, `config`, …).
    #[new]
    #[pyo3(signature = (config = None, *, gpu = None))]
    fn new(
        py: Python<'_>,
        config: Option<&Bound<'_, PyDict>>,
        gpu: Option<Py<PyGpu>>,
    ) -> PyResult<Self> {
        let c = match config {
            Some(c) => c.copy()?,
            None => PyDict::new(py),
        };
        let take = |k: &str| -> PyResult<Option<PathBuf>> {
            let v = c.get_item(k)?;
            c.del_item(k).ok();
            match v {
                Some(v) if !v.is_none() => Ok(Some(v.extract()?)),
                _ => Ok(None),
            }
        };
        let sidecar = take("sidecar")?.ok_or_else(|| {
            value_err(
                "Cml config: 'sidecar' (a frame sidecar .toml giving the geometry) is required",
            )
        })?;
        let seq_dir = take("sequence")?;
        let truth_path = take("truth")?;
        let mut argv = vec![s("vigil cml"), s("run"), s("--out"), s("<stream>")];
        argv.extend(flags_of(
            Some(&c),
            &[
                "out",
                "json",
                "observations",
                "odometry",
                "strict",
                "fov_range",
                "fov_span",
                "fov_min_range",
            ],
        )?);
        #[derive(Parser)]
        #[command(name = "vigil cml")]
        struct W {
            #[command(subcommand)]
            cmd: crate::cli::cml::CmlCmd,
        }
        let crate::cli::cml::CmlCmd::Run(a) = parse::<W>(&argv)?.cmd;
        let meta = FrameMeta::load(&sidecar).map_err(|e| py_err(e.into()))?;
        let (settings, cfg, sp) = match &seq_dir {
            Some(d) => {
                let (s, c) = load_sequence_config(d).map_err(|e| py_err(e.into()))?;
                (s, Some(c), d.join(crate::sonar::sim::SEQUENCE_SETTINGS))
            }
            None => (None, None, PathBuf::new()),
        };
        let p = crate::cli::cml::params_from(
            &a,
            settings.as_ref().map(|s| (s, sp.as_path())),
            cfg.as_ref().map(|c| (c, sp.as_path())),
        )
        .map_err(py_err)?;
        let truth = match (&truth_path, &seq_dir) {
            (Some(t), _) => Some(SonarTruth::load(t).map_err(|e| py_err(e.into()))?),
            (None, Some(d)) if d.join("truth.json").exists() => {
                Some(SonarTruth::load(&d.join("truth.json")).map_err(|e| py_err(e.into()))?)
            }
            _ => None,
        };
        // as `vigil cml run` calls the front end (run_sequence: the params as they are)
        let fe = p.frontend;
        let stream = CmlStream::new(p, meta, truth).map_err(|e| py_err(e.into()))?;
        Ok(Self {
            gpu: gpu_or_default(py, gpu)?,
            stream: Mutex::new(Some(SendStream(stream))),
            fe,
        })
    }

    /// One sonar frame (uint8 [H, W], the geometry's size) at `time` (s, increasing);
    /// `odometry` = (dx, dy, dpsi[, q_xx, q_yy, q_psi]) since the previous frame, vehicle
    /// frame. Returns the frame's record.
    #[pyo3(signature = (frame, time, odometry = None))]
    fn step(
        &self,
        py: Python<'_>,
        frame: &Bound<'_, PyAny>,
        time: f64,
        odometry: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Py<PyAny>> {
        let image = gray8("frame", frame)?;
        let odo = match odometry {
            Some(o) if !o.is_none() => Some(odometry_of(o)?),
            _ => None,
        };
        let fe = self.fe;
        let gg = self.gpu.get();
        let mut guard = self.lock()?;
        let Some(stream) = guard.as_mut() else {
            return Err(value_err("Cml: finish() was called; start a new Cml"));
        };
        let rec = py
            .detach(|| -> anyhow::Result<serde_json::Value> {
                let st = stream.get();
                let t = std::time::Instant::now();
                let out = gg.work().fe.run(&image, &fe, Readback::default())?;
                let fe_s = t.elapsed().as_secs_f64();
                st.add_frontend_time(0.0, fe_s);
                let r = st.step(&out, Some(image), time, odo)?;
                Ok(record_json(r))
            })
            .map_err(py_err)?;
        json_to_py(py, &rec.to_string())
    }

    /// The current map (vehicle state and covariance, targets with 4×4 covariances; the
    /// keys of map.json), or None before the first frame.
    fn map(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        let guard = self.lock()?;
        let Some(st) = guard.as_ref() else {
            return Err(value_err(
                "Cml: finish() was called; the final map is in its summary/out_dir",
            ));
        };
        let st = &st.0;
        match st.map() {
            Some(m) => map_dict(py, m, st.len(), st.last_time().unwrap_or(0.0)),
            None => Ok(py.None()),
        }
    }

    /// Frames stepped so far.
    fn __len__(&self) -> PyResult<usize> {
        Ok(self.lock()?.as_ref().map_or(0, |s| s.0.len()))
    }

    /// Ends the stream: flushes the associator (final decisions), writes the `vigil cml run`
    /// outputs into `out_dir` when given, and returns the run summary.
    #[pyo3(signature = (out_dir = None))]
    fn finish(&self, py: Python<'_>, out_dir: Option<PathBuf>) -> PyResult<Py<PyAny>> {
        let Some(stream) = self.lock()?.take() else {
            return Err(value_err("Cml: finish() was already called"));
        };
        let backend = self.gpu.get().backend();
        let sm = py
            .detach(move || -> anyhow::Result<serde_json::Value> {
                let st = stream.into_inner();
                let p = st.params().clone();
                let r = st.finish(Vec::new())?;
                let (files, out) = match &out_dir {
                    Some(d) => {
                        let mut plan = crate::output::OutputPlan::new();
                        plan.dir(d, "out_dir")?;
                        for name in crate::app::cml_io::OUTPUT_FILES {
                            plan.file_in(d, name, name)?;
                        }
                        plan.create_dirs()?;
                        (
                            write_outputs(&r, d, &p)
                                .map_err(|e: CmlError| anyhow::anyhow!(e))?
                                .len(),
                            d.clone(),
                        )
                    }
                    None => (0, PathBuf::new()),
                };
                Ok(crate::cli::cml::summary(&r, backend, &out, files).json())
            })
            .map_err(py_err)?;
        json_to_py(py, &sm.to_string())
    }
}

// -------------------------------------------------------------------------------- module

#[pymodule]
fn _vigil(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<PyGpu>()?;
    m.add_class::<PyCml>()?;
    m.add_function(wrap_pyfunction!(default_gpu, m)?)?;
    m.add_function(wrap_pyfunction!(info, m)?)?;
    m.add_function(wrap_pyfunction!(median, m)?)?;
    m.add_function(wrap_pyfunction!(sonar_segment, m)?)?;
    m.add_function(wrap_pyfunction!(stereo_disparity, m)?)?;
    m.add_function(wrap_pyfunction!(fovea, m)?)?;
    m.add_function(wrap_pyfunction!(cml_run, m)?)?;
    m.add_function(wrap_pyfunction!(vista_run, m)?)?;
    m.add_function(wrap_pyfunction!(segment_run, m)?)?;
    m.add_function(wrap_pyfunction!(_time_disparity, m)?)?;
    Ok(())
}
