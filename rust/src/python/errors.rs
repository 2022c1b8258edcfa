//! Mapping of core errors to Python exceptions.
//!
//! * [`Error::InvalidArgument`] -> `ValueError` (message names the argument);
//! * [`Error::Format`] -> `faceexpr.FormatError` (a `ValueError` subclass) with file and offset;
//! * [`Error::Io`] -> `FileNotFoundError` / `PermissionError` / `OSError` with `filename` set;
//!   `MemoryError` for an allocation refused by the system (`ErrorKind::OutOfMemory`, from
//!   `formats::limits::zeroed`), so a size inside the budget the machine cannot give is still
//!   an exception, not an abort.

use crate::error::Error;
use pyo3::exceptions::{PyFileNotFoundError, PyMemoryError, PyOSError, PyPermissionError, PyValueError};
use pyo3::prelude::*;

pyo3::create_exception!(
    faceexpr,
    FormatError,
    PyValueError,
    "A file does not follow its format. The message names the file and the byte offset or key."
);

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("FormatError", m.py().get_type::<FormatError>())?;
    Ok(())
}

impl From<Error> for PyErr {
    fn from(e: Error) -> PyErr {
        let msg = e.to_string();
        match e {
            Error::InvalidArgument { .. } => PyValueError::new_err(msg),
            Error::Format { .. } => FormatError::new_err(msg),
            Error::Io { source, .. } if source.kind() == std::io::ErrorKind::OutOfMemory => PyMemoryError::new_err(msg),
            Error::Io { path, source } => {
                let fname = path.map(|p| p.display().to_string());
                let errno = source.raw_os_error().unwrap_or(0);
                let args = (errno, source.to_string(), fname);
                match source.kind() {
                    std::io::ErrorKind::NotFound => PyFileNotFoundError::new_err(args),
                    std::io::ErrorKind::PermissionDenied => PyPermissionError::new_err(args),
                    _ => PyOSError::new_err(args),
                }
            }
        }
    }
}
