//! An HDF5 file opened for reading that names itself in every error, so
//! readers of the project's files say which file and which item is wrong.

use super::arrays::{read_matrix, read_vector};
use super::attrs::{read_scalar_attr, read_str_attr, read_str_attrs};
use super::error::FileError;
use super::integrity::open_verified;
use ndarray::{Array1, Array2};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub struct H5Reader {
    path: PathBuf,
    file: hdf5::File,
}

impl H5Reader {
    /// Opens `path` after checking its checksum, if it has one
    /// ([`super::integrity::verify`]).
    pub fn open(path: &Path) -> Result<Self, FileError> {
        let file = open_verified(path)?;
        Ok(H5Reader {
            path: path.to_path_buf(),
            file,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The open file, for reads this type does not cover.
    pub fn file(&self) -> &hdf5::File {
        &self.file
    }

    /// An error about this file.
    pub fn error(&self, msg: impl ToString) -> FileError {
        FileError::new(&self.path, msg)
    }

    /// Whether the root has a link (dataset or group) of that name.
    pub fn has(&self, name: &str) -> bool {
        self.file.link_exists(name)
    }

    /// A root f64 attribute that must be there.
    pub fn f64_attr(&self, name: &str) -> Result<f64, FileError> {
        read_scalar_attr::<f64>(&self.file, name).map_err(|_| {
            match read_str_attr(&self.file, name) {
                Ok(text) => self.error(format!(
                    "root attribute '{name}' must be a number, but it is the string {text:?}"
                )),
                Err(_) if self.file.attr(name).is_ok() => self.error(format!(
                    "root attribute '{name}' must be a number (a scalar f64)"
                )),
                Err(_) => self.error(format!("missing root attribute '{name}' (f64)")),
            }
        })
    }

    /// A root f64 attribute that may be absent.
    pub fn opt_f64_attr(&self, name: &str) -> Option<f64> {
        read_scalar_attr::<f64>(&self.file, name).ok()
    }

    /// A root 2-D dataset that must be there.
    pub fn matrix(&self, name: &str) -> Result<Array2<f64>, FileError> {
        read_matrix(&self.file, name)
            .map_err(|_| self.error(format!("missing or malformed dataset '{name}' (2-D f64)")))
    }

    /// A root 1-D dataset that must be there.
    pub fn vector(&self, name: &str) -> Result<Array1<f64>, FileError> {
        read_vector(&self.file, name).map_err(|e| self.error(format!("dataset '{name}': {e}")))
    }

    /// Every string attribute of the root but `kind` (checked by
    /// [`H5Reader::expect_kind`]; a writer sets its own).
    pub fn str_attrs(&self) -> BTreeMap<String, String> {
        let mut attrs = read_str_attrs(&self.file);
        attrs.remove("kind");
        attrs
    }

    /// Refuses a file of another kind than `expected` (one of [`kind`]):
    /// by its root attribute `kind`, or, in a file without one (another
    /// program's, or an older cavity's), by the datasets only that other
    /// kind has. `design` used to take a controller file as a model.
    pub fn expect_kind(&self, expected: &str) -> Result<(), FileError> {
        let found = match read_str_attr(&self.file, "kind") {
            Ok(k) => Some((k, "its root attribute kind")),
            Err(_) => self
                .kind_by_datasets()
                .map(|k| (k.to_string(), "its datasets")),
        };
        match found {
            Some((k, _)) if k == expected => Ok(()),
            Some((k, by)) => {
                Err(self.error(format!("is a {k} file (by {by}), not a {expected} file")))
            }
            None => Ok(()),
        }
    }

    fn kind_by_datasets(&self) -> Option<&'static str> {
        let has = |n: &str| self.file.link_exists(n);
        if has("K") && has("L") && has("A") {
            Some(kind::CONTROLLER)
        } else if has("upper") && has("cavity") {
            Some(kind::CHECKPOINT)
        } else if has("A") && has("B") && has("C") {
            Some(kind::MODEL)
        } else if has("y") && (has("u") || has("uw")) {
            Some(kind::RECORD)
        } else {
            None
        }
    }
}

/// The root attribute `kind` of each kind of file cavity writes.
pub mod kind {
    pub const MODEL: &str = "cavity model";
    pub const CONTROLLER: &str = "cavity controller";
    pub const RECORD: &str = "cavity record";
    pub const CHECKPOINT: &str = "cavity checkpoint";
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::h5io::{write_h5_atomic, write_matrix, write_scalar_attr, write_str_attr};
    use ndarray::array;

    #[test]
    fn errors_name_the_file_and_the_item() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("r.h5");
        write_h5_atomic(&p, |f| {
            write_scalar_attr(f, "dt", 0.5f64)?;
            write_str_attr(f, "note", "n")?;
            write_matrix(f, "A", &array![[1.0, 2.0]])?;
            Ok(())
        })
        .unwrap();
        let r = H5Reader::open(&p).unwrap();
        assert_eq!(r.f64_attr("dt").unwrap(), 0.5);
        assert_eq!(r.opt_f64_attr("qu"), None);
        assert_eq!(r.matrix("A").unwrap(), array![[1.0, 2.0]]);
        assert!(r.has("A") && !r.has("B"));
        assert_eq!(r.str_attrs().len(), 1);
        let e = r.f64_attr("qu").unwrap_err().to_string();
        assert!(e.contains("r.h5") && e.contains("'qu'"), "{e}");
        let e = r.matrix("B").unwrap_err().to_string();
        assert!(e.contains("r.h5") && e.contains("'B'"), "{e}");
        let e = r.vector("B").unwrap_err().to_string();
        assert!(e.contains("dataset 'B'"), "{e}");
        let e = H5Reader::open(&dir.path().join("missing.h5"))
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("missing.h5"), "{e}");
    }
}
