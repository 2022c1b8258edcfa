//! Bindings of `crate::simd`: what the run-time dispatch chose, and a per-thread override for
//! tests and benchmarks. `faceexpr.show_config()` prints it.

use crate::simd::{self, Family, Level, Request};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

fn request_name(r: Request) -> &'static str {
    match r {
        Request::Auto => "auto",
        Request::Level(l) => l.name(),
    }
}

/// The SIMD dispatch as a dict: `detected` (best level of this CPU), `available` (levels it
/// runs), `requested` and `source` (environment), `override` (this thread's, or None), `note`
/// (why a request was not followed, or None), `kernels` ({family: level in use on this
/// thread}), `variants` ({family: what that level's variant is}), `threads` (rayon) and
/// `summary` (one line for results files).
#[pyfunction]
fn simd_config(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let c = simd::config();
    let d = PyDict::new(py);
    d.set_item("detected", c.detected.name())?;
    let avail: Vec<&str> = simd::available().into_iter().map(Level::name).collect();
    d.set_item("available", avail)?;
    d.set_item("requested", request_name(c.requested))?;
    d.set_item("source", &c.source)?;
    let ov = simd::set_override(None);
    simd::set_override(ov);
    d.set_item("override", ov.map(request_name))?;
    d.set_item("note", c.note.as_deref())?;
    let kernels = PyDict::new(py);
    let variants = PyDict::new(py);
    for f in Family::ALL {
        let l = simd::level_for(f);
        kernels.set_item(f.name(), l.name())?;
        variants.set_item(f.name(), f.variant(l))?;
    }
    d.set_item("kernels", kernels)?;
    d.set_item("variants", variants)?;
    d.set_item("threads", rayon::current_num_threads())?;
    d.set_item("summary", simd::summary())?;
    Ok(d)
}

/// Set this thread's SIMD request (`"portable"`, `"avx2"`, `"avx512"`, `"auto"`) for the
/// kernels it calls from now on, or clear it with None; returns the previous override. A level
/// the CPU lacks is capped to the best it has (see `simd_config()["kernels"]`).
#[pyfunction]
#[pyo3(signature = (level))]
fn simd_override(level: Option<&str>) -> PyResult<Option<&'static str>> {
    let r = match level {
        None => None,
        Some(s) if s.trim().eq_ignore_ascii_case("auto") => Some(Request::Auto),
        Some(s) => match Level::parse(s) {
            Some(l) => Some(Request::Level(l)),
            None => {
                return Err(PyValueError::new_err(format!(
                    "level must be one of 'portable', 'avx2', 'avx512', 'auto' or None, got {s:?}"
                )))
            }
        },
    };
    Ok(simd::set_override(r).map(request_name))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(simd_config, m)?)?;
    m.add_function(wrap_pyfunction!(simd_override, m)?)
}
