//! Errors of the pipeline, split by whose fault they are: bad input (exit
//! status 2) or a failure of ours, of the file system or of an external
//! program (exit status 1).

use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The user's file, parameters or command line cannot be used.
    #[error("{0}")]
    Input(String),
    /// Something failed that the user did not cause.
    #[error("{0}")]
    Internal(String),
    /// Standard output was closed by its reader (`| head`): stop quietly.
    #[error("standard output closed")]
    OutputClosed,
    /// An I/O operation on a named path failed.
    #[error("{what} `{path}`: {source}")]
    Io {
        what: &'static str,
        path: String,
        source: std::io::Error,
    },
}

impl Error {
    pub fn input(msg: impl Into<String>) -> Error {
        Error::Input(msg.into())
    }
    pub fn internal(msg: impl Into<String>) -> Error {
        Error::Internal(msg.into())
    }
    pub fn io(what: &'static str, path: &Path, source: std::io::Error) -> Error {
        Error::Io {
            what,
            path: path.display().to_string(),
            source,
        }
    }
    /// Process exit status for this error.
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Input(_) => 2,
            Error::Internal(_) | Error::Io { .. } => 1,
            Error::OutputClosed => 0,
        }
    }
}

pub type Result<T> = std::result::Result<T, Error>;
