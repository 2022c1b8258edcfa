//! PyO3 bindings: the `faceexpr._core` extension module. Only conversions live here; every
//! algorithm is in the core modules. Arrays are normalised (dtype, C order) by the Python layer,
//! so these functions accept exactly the dtypes they document.

use pyo3::prelude::*;

mod adaptive;
mod config;
mod deform;
mod errors;
mod formats;
mod geometry;
mod morph;
mod render;
mod synth;
mod util;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    errors::register(m)?;
    adaptive::register(m)?;
    config::register(m)?;
    deform::register(m)?;
    formats::register(m)?;
    geometry::register(m)?;
    morph::register(m)?;
    render::register(m)?;
    synth::register(m)?;
    Ok(())
}
