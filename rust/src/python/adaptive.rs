//! Binding of `crate::morph::field_adaptive` (the `tolerance=` mode of `faceexpr.morph.field`).

use super::morph::{pairs, params, zeroed};
use super::util::detached;
use crate::morph::{self, AdaptiveStats};
use numpy::{PyArray1, PyArray3, PyArrayMethods, PyReadonlyArray3};
use pyo3::prelude::*;

type AdaptiveOut<'py> = (Bound<'py, PyArray3<f32>>, usize, f64, f64);

/// The adaptive field `(H, W, 2)` float32, the coarse spacing, the refined fraction of row
/// blocks and the marked fraction of tiles.
#[pyfunction]
#[pyo3(signature = (height, width, dst_lines, src_lines, *, a, b, p, wrap_x, sx, sy, tolerance))]
#[allow(clippy::too_many_arguments)]
fn morph_field_adaptive<'py>(
    py: Python<'py>,
    height: usize,
    width: usize,
    dst_lines: PyReadonlyArray3<'py, f64>,
    src_lines: PyReadonlyArray3<'py, f64>,
    a: f64,
    b: f64,
    p: f64,
    wrap_x: bool,
    sx: f64,
    sy: f64,
    tolerance: f64,
) -> PyResult<AdaptiveOut<'py>> {
    let (dst, src) = (dst_lines.as_array(), src_lines.as_array());
    let prm = params(a, b, p, wrap_x, sx, sy);
    let (f, st) = detached(py, || {
        let lp = pairs(dst, src)?;
        prm.validate()?;
        if height == 0 || width == 0 {
            return Err(crate::Error::invalid(
                "shape",
                format!("must be non-empty, got ({height}, {width})"),
            ));
        }
        let mut out = zeroed::<f32>("shape", morph::checked_len("shape", &[height, width, 2])?)?;
        let st: AdaptiveStats = morph::field_adaptive(height, width, &lp, &prm, tolerance, &mut out)?;
        Ok((out, st))
    })?;
    Ok((
        PyArray1::from_vec(py, f).reshape([height, width, 2])?,
        st.spacing,
        st.refined,
        st.marked,
    ))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(morph_field_adaptive, m)?)
}
