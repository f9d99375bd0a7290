//! The one error type of the crate: every error names the file, and the line or the message
//! where the problem is, so a user can go and look.

use std::path::Path;

/// An error reading, importing or writing a recording.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The operating system refused (missing file, permissions, full disk, …).
    #[error("{path}: {err}")]
    Io {
        /// The file.
        path: String,
        /// What the system said.
        err: std::io::Error,
    },
    /// A text file is wrong at a given line.
    #[error("{path}:{line}: {msg}")]
    Line {
        /// The file.
        path: String,
        /// Line number, from 1.
        line: usize,
        /// What is wrong.
        msg: String,
    },
    /// The file's content is wrong or unusable.
    #[error("{path}: {msg}")]
    Invalid {
        /// The file.
        path: String,
        /// What is wrong.
        msg: String,
    },
}

/// Shorthand for results of this crate.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    pub(crate) fn io(path: &Path, err: std::io::Error) -> Self {
        Error::Io {
            path: path.display().to_string(),
            err,
        }
    }

    pub(crate) fn line(path: &Path, line: usize, msg: impl Into<String>) -> Self {
        Error::Line {
            path: path.display().to_string(),
            line,
            msg: msg.into(),
        }
    }

    pub(crate) fn invalid(path: &Path, msg: impl Into<String>) -> Self {
        Error::Invalid {
            path: path.display().to_string(),
            msg: msg.into(),
        }
    }
}
