//! Bindings of `crate::synth` (and the column-window field it starts from): conversions only.
//! `faceexpr/synthesis.py` passes C-ordered float32 / float64 / uint8 arrays.

use super::morph::{pairs, params, zeroed};
use super::util::detached;
use crate::error::{Error, Result};
use crate::morph::{self, AttributeBuffers};
use crate::rbf::Kernel;
use crate::synth::{self, BandField, Outputs, Source};
use numpy::{
    PyArray1, PyArray2, PyArray3, PyArrayDyn, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
    PyReadonlyArrayDyn, PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

fn contiguous<'a, T>(arg: &str, r: std::result::Result<&'a [T], numpy::NotContiguousError>) -> PyResult<&'a [T]> {
    r.map_err(|_| PyValueError::new_err(format!("{arg} must be C-contiguous")))
}

fn col_range(col0: usize, ncols: usize) -> Result<std::ops::Range<usize>> {
    let end = col0
        .checked_add(ncols)
        .ok_or_else(|| Error::invalid("cols", "range overflows"))?;
    Ok(col0..end)
}

/// Flat centres `n * 2`, coefficients `n * k`, and `k`.
type RbfData = (Vec<f64>, Vec<f64>, usize);

/// Centres `(n, 2)` and coefficients `(n, k)` as flat vectors, checked for shape.
fn rbf_arrays(centres: &PyReadonlyArray2<'_, f64>, coef: &PyReadonlyArray2<'_, f64>) -> PyResult<RbfData> {
    if centres.shape()[1] != 2 || coef.shape()[0] != centres.shape()[0] {
        return Err(PyValueError::new_err(format!(
            "centres must be (n, 2) and coef (n, k), got {:?} and {:?}",
            centres.shape(),
            coef.shape()
        )));
    }
    let c = contiguous("centres", centres.as_slice())?.to_vec();
    let w = contiguous("coef", coef.as_slice())?.to_vec();
    Ok((c, w, coef.shape()[1]))
}

type BandOut<'py> = (Bound<'py, PyArray3<f32>>, Bound<'py, PyArray3<f32>>);

/// The field `(H, ncols, 2)` and attribute values `(H, ncols, K)` on columns `col0 .. col0 + ncols`.
#[pyfunction]
#[pyo3(signature = (dst_lines, src_lines, attributes, *, height, width, col0, ncols, a, b, p, wrap_x, sx, sy))]
#[allow(clippy::too_many_arguments)]
fn synth_field<'py>(
    py: Python<'py>,
    dst_lines: PyReadonlyArray3<'py, f64>,
    src_lines: PyReadonlyArray3<'py, f64>,
    attributes: PyReadonlyArray3<'py, f32>,
    height: usize,
    width: usize,
    col0: usize,
    ncols: usize,
    a: f64,
    b: f64,
    p: f64,
    wrap_x: bool,
    sx: f64,
    sy: f64,
) -> PyResult<BandOut<'py>> {
    let (dst, src) = (dst_lines.as_array(), src_lines.as_array());
    let av = attributes.as_array();
    let prm = params(a, b, p, wrap_x, sx, sy);
    let k = av.shape()[2];
    let (f, v) = detached(py, || {
        let lp = pairs(dst, src)?;
        if av.shape()[0] != lp.len() || av.shape()[1] != 2 {
            return Err(Error::invalid(
                "attributes",
                format!("must have shape (N, 2, K) with N = {}, got {:?}", lp.len(), av.shape()),
            ));
        }
        let cols = col_range(col0, ncols)?;
        let values: Vec<f32> = av.iter().copied().collect();
        let mut out = zeroed::<f32>("shape", morph::checked_len("shape", &[height, ncols, 2])?)?;
        let mut vout = zeroed::<f32>("attributes", morph::checked_len("shape", &[height, ncols, k])?)?;
        let at = AttributeBuffers {
            values: &values,
            count: k,
            out: &mut vout,
        };
        morph::field_columns(height, width, cols, &lp, &prm, &mut out, Some(at))?;
        Ok((out, vout))
    })?;
    Ok((
        PyArray1::from_vec(py, f).reshape([height, ncols, 2])?,
        PyArray1::from_vec(py, v).reshape([height, ncols, k])?,
    ))
}

/// The band's inputs as the core wants them, with the correction kernel built from `rbf`.
struct BandArgs<'a> {
    cols: std::ops::Range<usize>,
    field: &'a [f32],
    radial: &'a [f32],
    weight: &'a [f64],
    rbf: Option<RbfData>,
    radius: f64,
    scale: (f64, f64),
}

impl<'a> BandArgs<'a> {
    #[allow(clippy::too_many_arguments)]
    fn new(
        col0: usize,
        field: &'a PyReadonlyArray3<'_, f32>,
        radial: &'a PyReadonlyArray2<'_, f32>,
        weight: &'a PyReadonlyArray1<'_, f64>,
        rbf: (&Option<PyReadonlyArray2<'_, f64>>, &Option<PyReadonlyArray2<'_, f64>>),
        radius: f64,
        scale: (f64, f64),
    ) -> PyResult<Self> {
        Ok(BandArgs {
            cols: col_range(col0, field.shape()[1])?,
            field: contiguous("field", field.as_slice())?,
            radial: contiguous("radial", radial.as_slice())?,
            weight: contiguous("weight", weight.as_slice())?,
            rbf: optional_rbf(rbf.0, rbf.1)?,
            radius,
            scale,
        })
    }

    fn with<T>(&self, f: impl FnOnce(BandField<'_>) -> Result<T>) -> Result<T> {
        let correction = match &self.rbf {
            Some((c, k, n)) => Some(Kernel::new(c, k, *n, self.radius, self.scale)?),
            None => None,
        };
        f(BandField {
            cols: &self.cols,
            field: self.field,
            radial: self.radial,
            weight: self.weight,
            correction,
        })
    }
}

fn optional_rbf(
    centres: &Option<PyReadonlyArray2<'_, f64>>,
    coef: &Option<PyReadonlyArray2<'_, f64>>,
) -> PyResult<Option<RbfData>> {
    match (centres, coef) {
        (Some(c), Some(k)) => Ok(Some(rbf_arrays(c, k)?)),
        (None, None) => Ok(None),
        _ => Err(PyValueError::new_err("centres and coef must be given together")),
    }
}

type ComposeOut<'py> = (Bound<'py, PyArray2<f32>>, Option<Bound<'py, PyArray3<u8>>>);

/// New range `(H, W)` and texture `(H, W, C)`: copies of the inputs with the band replaced
/// (`crate::synth::compose`).
#[pyfunction]
#[pyo3(signature = (range, texture, field, radial, weight, *, col0, wrap_x, centres, coef, radius, sx, sy))]
#[allow(clippy::too_many_arguments)]
fn synth_compose<'py>(
    py: Python<'py>,
    range: PyReadonlyArray2<'py, f32>,
    texture: Option<PyReadonlyArray3<'py, u8>>,
    field: PyReadonlyArray3<'py, f32>,
    radial: PyReadonlyArray2<'py, f32>,
    weight: PyReadonlyArray1<'py, f64>,
    col0: usize,
    wrap_x: bool,
    centres: Option<PyReadonlyArray2<'py, f64>>,
    coef: Option<PyReadonlyArray2<'py, f64>>,
    radius: f64,
    sx: f64,
    sy: f64,
) -> PyResult<ComposeOut<'py>> {
    let (h, w) = (range.shape()[0], range.shape()[1]);
    let args = BandArgs::new(col0, &field, &radial, &weight, (&centres, &coef), radius, (sx, sy))?;
    let rng = contiguous("range", range.as_slice())?;
    let tex = match &texture {
        Some(t) => Some((contiguous("texture", t.as_slice())?, t.shape()[2])),
        None => None,
    };
    let (out_r, out_t) = detached(py, || {
        let mut out_r = rng.to_vec();
        let mut out_t = tex.map(|(t, _)| t.to_vec());
        let src = Source {
            range: rng,
            texture: tex,
            height: h,
            width: w,
            wrap: wrap_x,
        };
        let outs = Outputs {
            range: &mut out_r,
            texture: out_t.as_deref_mut(),
        };
        args.with(|band| synth::compose(src, band, outs))?;
        Ok((out_r, out_t))
    })?;
    let r = PyArray1::from_vec(py, out_r).reshape([h, w])?;
    let t = match (out_t, &texture) {
        (Some(v), Some(tin)) => Some(PyArray1::from_vec(py, v).reshape([h, w, tin.shape()[2]])?),
        _ => None,
    };
    Ok((r, t))
}

/// The composed range at `pixels` (m, 2) int64 `(col, row)` before the touch-up
/// (`crate::synth::probe`) -> (m,) float32.
#[pyfunction]
#[pyo3(signature = (range, field, radial, weight, pixels, *, col0, wrap_x, centres, coef, radius, sx, sy))]
#[allow(clippy::too_many_arguments)]
fn synth_probe<'py>(
    py: Python<'py>,
    range: PyReadonlyArray2<'py, f32>,
    field: PyReadonlyArray3<'py, f32>,
    radial: PyReadonlyArray2<'py, f32>,
    weight: PyReadonlyArray1<'py, f64>,
    pixels: PyReadonlyArray2<'py, i64>,
    col0: usize,
    wrap_x: bool,
    centres: Option<PyReadonlyArray2<'py, f64>>,
    coef: Option<PyReadonlyArray2<'py, f64>>,
    radius: f64,
    sx: f64,
    sy: f64,
) -> PyResult<Bound<'py, PyArray1<f32>>> {
    let (h, w) = (range.shape()[0], range.shape()[1]);
    if pixels.shape()[1] != 2 {
        return Err(PyValueError::new_err(format!(
            "pixels must be (m, 2), got {:?}",
            pixels.shape()
        )));
    }
    let px = pixels
        .as_array()
        .rows()
        .into_iter()
        .enumerate()
        .map(|(i, r)| match (usize::try_from(r[0]), usize::try_from(r[1])) {
            (Ok(c), Ok(rw)) => Ok([c, rw]),
            _ => Err(PyValueError::new_err(format!(
                "pixels: pixel {i} = (col {}, row {}) is outside the ({h}, {w}) grid",
                r[0], r[1]
            ))),
        })
        .collect::<PyResult<Vec<[usize; 2]>>>()?;
    let args = BandArgs::new(col0, &field, &radial, &weight, (&centres, &coef), radius, (sx, sy))?;
    let rng = contiguous("range", range.as_slice())?;
    let out = detached(py, || {
        let src = Source {
            range: rng,
            texture: None,
            height: h,
            width: w,
            wrap: wrap_x,
        };
        let mut out = vec![0f32; px.len()];
        args.with(|band| synth::probe(src, band, &px, &mut out))?;
        Ok(out)
    })?;
    Ok(PyArray1::from_vec(py, out))
}

/// The Wendland C2 function `(1 - q)^4 (4 q + 1)` (zero for `q >= 1`) of `q (...) f64`, elementwise
/// (`crate::rbf::wendland_c2`): the kernel matrix of the paper method's correction.
#[pyfunction]
fn wendland_c2<'py>(py: Python<'py>, q: PyReadonlyArrayDyn<'py, f64>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let out = q.as_array().mapv(crate::rbf::wendland_c2);
    Ok(PyArrayDyn::from_owned_array(py, out))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(wendland_c2, m)?)?;
    m.add_function(wrap_pyfunction!(synth_field, m)?)?;
    m.add_function(wrap_pyfunction!(synth_compose, m)?)?;
    m.add_function(wrap_pyfunction!(synth_probe, m)?)
}
