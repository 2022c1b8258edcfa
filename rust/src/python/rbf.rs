//! Binding of the compactly supported RBF evaluation used by expression synthesis.

use super::util::detached;
use crate::rbf::{eval_into, PixelBox};
use numpy::{PyArray3, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// `rbf_eval(centres (n, 2) f64 metric, coef (n, k) f64, radius, sx, sy, col0, row0, width, height)`
/// -> (height, width, k) float64.
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn rbf_eval<'py>(
    py: Python<'py>,
    centres: PyReadonlyArray2<'py, f64>,
    coef: PyReadonlyArray2<'py, f64>,
    radius: f64,
    sx: f64,
    sy: f64,
    col0: i64,
    row0: i64,
    width: usize,
    height: usize,
) -> PyResult<Bound<'py, PyArray3<f64>>> {
    if centres.shape()[1] != 2 || coef.shape()[0] != centres.shape()[0] {
        return Err(PyValueError::new_err(format!(
            "centres must be (n, 2) and coef (n, k), got {:?} and {:?}",
            centres.shape(),
            coef.shape()
        )));
    }
    let k = coef.shape()[1];
    let c = centres.as_slice()?.to_vec();
    let w = coef.as_slice()?.to_vec();
    let n = width
        .checked_mul(height)
        .and_then(|p| p.checked_mul(k))
        .filter(|&p| p <= crate::grid::MAX_SAMPLES * 4)
        .ok_or_else(|| PyValueError::new_err(format!("box {height} x {width} x {k} is too large")))?;
    let bx = PixelBox {
        col0,
        row0,
        width,
        height,
    };
    let out = detached(py, move || {
        let mut out = vec![0.0f64; n];
        eval_into(&c, &w, k, radius, (sx, sy), bx, &mut out)?;
        Ok(out)
    })?;
    let arr = numpy::PyArray1::from_vec(py, out);
    arr.reshape([height, width, k])
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(rbf_eval, m)?)
}
