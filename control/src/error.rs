//! The one error type of the control crate. Variants say what kind of thing
//! went wrong; the message says which input, which key and what was expected.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// Input that is malformed or out of range (shapes, NaN, lengths, orders).
    #[error("{0}")]
    InvalidInput(String),
    /// Matrix dimensions that do not fit together.
    #[error("dimension mismatch: {0}")]
    Dimension(String),
    /// A numerical method that did not converge or met a singular matrix.
    #[error("numerical failure: {0}")]
    Numerical(String),
    /// A plant's own failure (e.g. the DNS's blow-up diagnostic), in its words.
    #[error("{0}")]
    Plant(String),
    /// A design problem with no stabilizing solution.
    #[error("not stabilizable: {0}")]
    NotStabilizable(String),
    /// A design problem whose estimator cannot be stable.
    #[error("not detectable: {0}")]
    NotDetectable(String),
    /// A file that cannot be read or does not follow the data contract.
    #[error("{path}: {msg}")]
    File { path: PathBuf, msg: String },
}

pub type Result<T> = std::result::Result<T, ControlError>;

impl ControlError {
    pub fn file(path: impl Into<PathBuf>, msg: impl Into<String>) -> Self {
        ControlError::File {
            path: path.into(),
            msg: msg.into(),
        }
    }
    pub fn invalid(msg: impl Into<String>) -> Self {
        ControlError::InvalidInput(msg.into())
    }
}

/// File errors of the HDF5 helpers keep their path and message.
impl From<crate::h5io::FileError> for ControlError {
    fn from(e: crate::h5io::FileError) -> Self {
        ControlError::File {
            path: e.path,
            msg: e.msg,
        }
    }
}
