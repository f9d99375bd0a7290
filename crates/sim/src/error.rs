//! Errors that name the file (and line) they come from.

use std::fmt;
use std::path::{Path, PathBuf};

/// A problem with an input file: which file, where in it, and what is wrong.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadError {
    /// The file.
    pub path: PathBuf,
    /// 1-based line, when the problem has one.
    pub line: Option<usize>,
    /// What is wrong, in words a user can act on.
    pub message: String,
}

impl LoadError {
    /// An error about `path` as a whole.
    pub fn new(path: &Path, message: impl Into<String>) -> Self {
        LoadError {
            path: path.to_path_buf(),
            line: None,
            message: message.into(),
        }
    }

    /// An error at a line of `path`.
    pub fn at(path: &Path, line: usize, message: impl Into<String>) -> Self {
        LoadError {
            path: path.to_path_buf(),
            line: Some(line),
            message: message.into(),
        }
    }
}

impl fmt::Display for LoadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(l) => write!(f, "{}:{}: {}", self.path.display(), l, self.message),
            None => write!(f, "{}: {}", self.path.display(), self.message),
        }
    }
}

impl std::error::Error for LoadError {}

/// Reads a whole text file, turning I/O failures into a [`LoadError`] that names it.
pub fn read_text(path: &Path) -> Result<String, LoadError> {
    let bytes =
        std::fs::read(path).map_err(|e| LoadError::new(path, format!("cannot read: {e}")))?;
    String::from_utf8(bytes).map_err(|e| LoadError::new(path, format!("not UTF-8 text ({e})")))
}
