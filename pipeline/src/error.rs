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
    /// Writing `path` failed with a writer's error `e` (vtkio's, which
    /// wraps the I/O error two or three levels down). An I/O error inside
    /// it is named as such, "cannot write `path`: No space left on device
    /// (os error 28)", never as the writer's nested dump.
    pub fn writing(path: &Path, e: &(dyn std::error::Error + 'static)) -> Error {
        match io_cause(e) {
            Some(source) => Error::io("cannot write", path, source),
            None => Error::internal(format!("cannot write `{}`: {e}", path.display())),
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

/// The I/O error that caused `e`, if one did: found in its chain of
/// sources, or, for a writer that does not chain it, by the operating
/// system's error code in its debug form (`Os { code: 28, … }`).
fn io_cause(e: &(dyn std::error::Error + 'static)) -> Option<std::io::Error> {
    let mut cur: Option<&(dyn std::error::Error + 'static)> = Some(e);
    while let Some(err) = cur {
        if let Some(io) = err.downcast_ref::<std::io::Error>() {
            return Some(match io.raw_os_error() {
                Some(code) => std::io::Error::from_raw_os_error(code),
                None => std::io::Error::new(io.kind(), io.to_string()),
            });
        }
        cur = err.source();
    }
    let debug = format!("{e:?}");
    let at = debug.find("Os { code: ")?;
    let code: i32 = debug[at + 11..]
        .split(|c: char| !c.is_ascii_digit())
        .next()?
        .parse()
        .ok()?;
    Some(std::io::Error::from_raw_os_error(code))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug)]
    struct Nested(String);
    impl std::fmt::Display for Nested {
        fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            write!(f, "XML error: {}", self.0)
        }
    }
    impl std::error::Error for Nested {}

    /// A full device under a writer's nested error reads as the device's
    /// error, with the file; exit status 1.
    #[test]
    fn a_writers_io_error_is_named_with_the_file() {
        let p = Path::new("case/bundle/mesh.vtu");
        // chained through source()
        let e = vtkio::Error::IO(std::io::Error::from_raw_os_error(28));
        let msg = Error::writing(p, &e).to_string();
        assert!(
            msg.starts_with("cannot write `case/bundle/mesh.vtu`: No space left on device"),
            "{msg}"
        );
        // only in the debug dump, as vtkio's XML writer nests it
        let e = Nested("Deserialization error: Xml(Io(Os { code: 28, kind: StorageFull, message: \"No space left on device\" }))".into());
        let err = Error::writing(p, &e);
        let msg = err.to_string();
        assert!(
            msg.contains("No space left on device (os error 28)"),
            "{msg}"
        );
        assert!(
            !msg.contains("Deserialization") && !msg.contains("Os {"),
            "{msg}"
        );
        assert_eq!(err.exit_code(), 1);
        // no I/O cause: the writer's own words
        let e = Nested("bad element".into());
        assert_eq!(
            Error::writing(p, &e).to_string(),
            "cannot write `case/bundle/mesh.vtu`: XML error: bad element"
        );
    }
}
