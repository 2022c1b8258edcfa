//! Typed errors of the core. Every fallible public function returns [`Result`]; nothing in the
//! core panics on bad input. The Python layer maps each variant to a specific exception
//! (see `python/errors.rs`).

use std::path::PathBuf;

/// Result alias used throughout the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in the core.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An argument has the wrong shape, size or value. `arg` names it.
    #[error("{arg}: {msg}")]
    InvalidArgument { arg: &'static str, msg: String },

    /// A file's content does not follow its format. `offset` is the byte offset where the
    /// problem was found, when known.
    #[error("{}{}: {msg}", path_prefix(.path), offset_suffix(*.offset))]
    Format {
        path: Option<PathBuf>,
        offset: Option<u64>,
        msg: String,
    },

    /// An operating-system I/O error, with the file it happened on.
    #[error("{}{source}", path_prefix(.path))]
    Io {
        path: Option<PathBuf>,
        #[source]
        source: std::io::Error,
    },
}

fn path_prefix(path: &Option<PathBuf>) -> String {
    match path {
        Some(p) => format!("{}: ", p.display()),
        None => String::new(),
    }
}

fn offset_suffix(offset: Option<u64>) -> String {
    match offset {
        Some(o) => format!("at byte offset {o}"),
        None => String::from("format error"),
    }
}

impl Error {
    /// Shorthand for [`Error::InvalidArgument`].
    pub fn invalid(arg: &'static str, msg: impl Into<String>) -> Self {
        Error::InvalidArgument { arg, msg: msg.into() }
    }

    /// Shorthand for a [`Error::Format`] without a path (the caller may add one with
    /// [`Error::with_path`]).
    pub fn format(offset: Option<u64>, msg: impl Into<String>) -> Self {
        Error::Format {
            path: None,
            offset,
            msg: msg.into(),
        }
    }

    /// Attach a file path to a format or I/O error that has none yet.
    pub fn with_path(self, p: impl Into<PathBuf>) -> Self {
        match self {
            Error::Format {
                path: None,
                offset,
                msg,
            } => Error::Format {
                path: Some(p.into()),
                offset,
                msg,
            },
            Error::Io { path: None, source } => Error::Io {
                path: Some(p.into()),
                source,
            },
            other => other,
        }
    }
}

impl From<std::io::Error> for Error {
    fn from(source: std::io::Error) -> Self {
        Error::Io { path: None, source }
    }
}
