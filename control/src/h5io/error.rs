//! The error of file readers and writers: what went wrong, and in which file.

use std::path::{Path, PathBuf};

/// An error about one file; displayed as `<path>: <message>`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}: {msg}", path.display())]
pub struct FileError {
    pub path: PathBuf,
    pub msg: String,
}

impl FileError {
    pub fn new(path: &Path, msg: impl ToString) -> Self {
        FileError {
            path: path.to_path_buf(),
            msg: msg.to_string(),
        }
    }
}
