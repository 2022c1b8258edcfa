//! Bindings of the scan file formats (`crate::formats`). Only conversions live here: paths and
//! arrays in, arrays / bytes / plain dicts out; every check is in the core codecs. The GIL is
//! released around file and codec work.

use super::util::detached;
use crate::formats::limits::Limits;
use crate::formats::{echo, exr, sgi};
use crate::grid::CylGrid;
use crate::scan::Scan;
use crate::Error;
use numpy::ndarray::{Array2, Array3};
use numpy::{IntoPyArray, PyArray2, PyArray3, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

type GridTuple = (usize, usize, f64, f64, f64, f64);
type Pairs = Vec<(String, String)>;

fn grid_of(t: GridTuple) -> crate::Result<CylGrid> {
    CylGrid::new(t.0, t.1, t.2, t.3, t.4, t.5)
}

fn grid_tuple(g: &CylGrid) -> GridTuple {
    (g.n_theta, g.n_height, g.dtheta, g.dy, g.theta0, g.y0)
}

fn header_info<'py>(py: Python<'py>, h: &echo::EchoHeader) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let (kind, layout) = match h.kind {
        echo::HeaderKind::Portable => ("portable", None),
        echo::HeaderKind::Binary(n) => ("binary", Some(n)),
    };
    d.set_item("kind", kind)?;
    d.set_item("layout", layout)?;
    d.set_item("title", &h.title)?;
    d.set_item("data_offset", h.data_offset)?;
    d.set_item("header", h.to_pairs())?;
    if let Some(b) = &h.binary {
        let bd = PyDict::new(py);
        bd.set_item("time", b.time)?;
        bd.set_item("camera", b.camera)?;
        bd.set_item("setup", b.setup)?;
        bd.set_item("saved", b.saved)?;
        bd.set_item("valid", b.valid)?;
        bd.set_item("flags", b.flags)?;
        bd.set_item("ltsize", b.ltsize)?;
        bd.set_item("lgsize", b.lgsize)?;
        bd.set_item("smoothed_count", b.smoothed_count)?;
        d.set_item("binary", bd)?;
    }
    Ok(d)
}

/// Read an Echo file: (info dict, range (H, W) float32 mm with NaN voids, grid tuple).
/// `max_samples` is the decoded-size budget (None: the default, docs/spec/decoded-size.md).
#[pyfunction]
#[pyo3(signature = (path, *, max_samples = None))]
fn echo_read<'py>(
    py: Python<'py>,
    path: std::path::PathBuf,
    max_samples: Option<usize>,
) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyArray2<f32>>, GridTuple)> {
    let limits = Limits::from_option(max_samples)?;
    let (h, scan) = detached(py, || echo::read_echo_scan_with(&path, &limits))?;
    let g = scan.grid;
    let arr = Array2::from_shape_vec((g.n_height, g.n_theta), scan.range)
        .map_err(|e| Error::invalid("range", e.to_string()))?;
    Ok((header_info(py, &h)?, arr.into_pyarray(py), grid_tuple(&g)))
}

/// Read an Echo file's raw samples: (info dict, raw (NLG, NLT) int16 in file order, VOID = -32768).
#[pyfunction]
#[pyo3(signature = (path, *, max_samples = None))]
fn echo_read_raw<'py>(
    py: Python<'py>,
    path: std::path::PathBuf,
    max_samples: Option<usize>,
) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyArray2<i16>>)> {
    let limits = Limits::from_option(max_samples)?;
    let f = detached(py, || echo::read_echo_with(&path, &limits))?;
    let (nlg, nlt) = (f.header.nlg as usize, f.header.nlt as usize);
    let arr = Array2::from_shape_vec((nlg, nlt), f.raw).map_err(|e| Error::invalid("raw", e.to_string()))?;
    Ok((header_info(py, &f.header)?, arr.into_pyarray(py)))
}

/// Encode a range image as Echo file bytes: (bytes, header pairs actually written). `color`
/// adds `COLOR=SGI` when the header has no COLOR key (a `.color` file will be written).
#[pyfunction]
#[pyo3(signature = (header, range, grid, color = false))]
fn echo_encode<'py>(
    py: Python<'py>,
    header: Option<Vec<(String, String)>>,
    range: PyReadonlyArray2<'py, f32>,
    grid: GridTuple,
    color: bool,
) -> PyResult<(Bound<'py, PyBytes>, Pairs)> {
    let r = range
        .as_slice()
        .map_err(|_| Error::invalid("range", "must be C-contiguous float32"))?;
    let shape = range.shape().to_vec();
    let (bytes, pairs) = detached(py, || {
        let g = grid_of(grid)?;
        if shape != [g.n_height, g.n_theta] {
            return Err(Error::invalid(
                "range",
                format!("has shape {shape:?}, grid needs ({}, {})", g.n_height, g.n_theta),
            ));
        }
        let base = match &header {
            Some(p) => Some(echo::EchoHeader::from_pairs(p).map_err(|e| match e {
                Error::Format { msg, .. } => Error::invalid("header", msg),
                other => other,
            })?),
            None => None,
        };
        let mut h = echo::EchoHeader::fit(base.as_ref(), &g, r)?;
        if color && h.color.is_none() {
            h.color = Some("SGI".into());
        }
        let raw = echo::encode_raw(&h, r)?;
        Ok((echo::encode_echo(&h, &raw)?, h.to_pairs()))
    })?;
    Ok((PyBytes::new(py, &bytes), pairs))
}

/// Read an SGI image: (h, w, channels) uint8, top-down, at most `max_samples` pixels.
#[pyfunction]
#[pyo3(signature = (path, *, max_samples = None))]
fn sgi_read<'py>(
    py: Python<'py>,
    path: std::path::PathBuf,
    max_samples: Option<usize>,
) -> PyResult<Bound<'py, PyArray3<u8>>> {
    let limits = Limits::from_option(max_samples)?;
    let img = detached(py, || sgi::read_sgi_with(&path, &limits))?;
    let arr = Array3::from_shape_vec((img.height, img.width, img.channels), img.data)
        .map_err(|e| Error::invalid("image", e.to_string()))?;
    Ok(arr.into_pyarray(py))
}

/// Encode an (h, w, channels) uint8 top-down image as RLE SGI bytes.
#[pyfunction]
#[pyo3(signature = (image, name = None))]
fn sgi_encode<'py>(
    py: Python<'py>,
    image: PyReadonlyArray3<'py, u8>,
    name: Option<String>,
) -> PyResult<Bound<'py, PyBytes>> {
    let name = name.unwrap_or_default();
    let s = image.shape().to_vec();
    let d = image
        .as_slice()
        .map_err(|_| Error::invalid("image", "must be C-contiguous uint8"))?;
    let bytes = detached(py, || sgi::encode_sgi(s[1], s[0], s[2], d, &name))?;
    Ok(PyBytes::new(py, &bytes))
}

/// Read a faceexpr EXR scan: (range float32 (H, W), texture uint8 (H, W, 3) or None, grid, meta pairs).
#[pyfunction]
#[pyo3(signature = (path, *, max_samples = None))]
#[allow(clippy::type_complexity)]
fn exr_read<'py>(
    py: Python<'py>,
    path: std::path::PathBuf,
    max_samples: Option<usize>,
) -> PyResult<(
    Bound<'py, PyArray2<f32>>,
    Option<Bound<'py, PyArray3<u8>>>,
    GridTuple,
    Vec<(String, String)>,
)> {
    let limits = Limits::from_option(max_samples)?;
    let (scan, meta) = detached(py, || exr::read_exr_with(&path, &limits))?;
    let g = scan.grid;
    let r = Array2::from_shape_vec((g.n_height, g.n_theta), scan.range)
        .map_err(|e| Error::invalid("range", e.to_string()))?;
    let t = match scan.texture {
        Some(t) => Some(
            Array3::from_shape_vec((g.n_height, g.n_theta, 3), t)
                .map_err(|e| Error::invalid("texture", e.to_string()))?
                .into_pyarray(py),
        ),
        None => None,
    };
    Ok((r.into_pyarray(py), t, grid_tuple(&g), meta))
}

/// Encode a scan as OpenEXR bytes (radius float32, texture as half RGB, grid + meta attributes).
#[pyfunction]
#[pyo3(signature = (range, texture, grid, meta))]
fn exr_encode<'py>(
    py: Python<'py>,
    range: PyReadonlyArray2<'py, f32>,
    texture: Option<PyReadonlyArray3<'py, u8>>,
    grid: GridTuple,
    meta: Vec<(String, String)>,
) -> PyResult<Bound<'py, PyBytes>> {
    let r = range
        .as_slice()
        .map_err(|_| Error::invalid("range", "must be C-contiguous float32"))?
        .to_vec();
    let t = match &texture {
        Some(t) => Some(
            t.as_slice()
                .map_err(|_| Error::invalid("texture", "must be C-contiguous uint8"))?
                .to_vec(),
        ),
        None => None,
    };
    let bytes = detached(py, || {
        let g = grid_of(grid)?;
        let scan = Scan::new(g, r, t)?;
        exr::encode_exr(&scan, &meta)
    })?;
    Ok(PyBytes::new(py, &bytes))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // the decoded-size policy's numbers, so the Python readers (PNG, meshes) use the same ones
    m.add("DEFAULT_MAX_SAMPLES", crate::formats::limits::DEFAULT_MAX_SAMPLES)?;
    m.add("MAX_SAMPLES", crate::grid::MAX_SAMPLES)?;
    m.add_function(wrap_pyfunction!(echo_read, m)?)?;
    m.add_function(wrap_pyfunction!(echo_read_raw, m)?)?;
    m.add_function(wrap_pyfunction!(echo_encode, m)?)?;
    m.add_function(wrap_pyfunction!(sgi_read, m)?)?;
    m.add_function(wrap_pyfunction!(sgi_encode, m)?)?;
    m.add_function(wrap_pyfunction!(exr_read, m)?)?;
    m.add_function(wrap_pyfunction!(exr_encode, m)?)?;
    Ok(())
}
