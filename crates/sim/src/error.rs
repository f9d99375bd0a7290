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

/// Why the simulator could not set up or finish an episode.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// A setting of the simulator, a suite or a world generator is refused.
    #[error(transparent)]
    Setting(#[from] lflh_core::InvalidSetting),
    /// A world's static map is too large for the global planner's grid.
    #[error("{0}")]
    MapTooLarge(String),
    /// The global planner finds no path from the start to the goal on the static map.
    #[error(
        "no global path from ({:.2}, {:.2}) to ({:.2}, {:.2}) on the static map",
        from.x,
        from.y,
        to.x,
        to.y
    )]
    NoGlobalPath {
        /// The start.
        from: lflh_core::Vec2,
        /// The goal.
        to: lflh_core::Vec2,
    },
    /// An observer of the episode (a recorder, a log) failed; its message.
    #[error("{0}")]
    Observer(String),
}
