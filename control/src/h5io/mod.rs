//! The one place the project's HDF5 and file-writing conventions live.
//!
//! * [`attrs`]: string attributes (variable-length UTF-8 scalars) and
//!   numeric scalar attributes;
//! * [`typed`]: lists of numbers, and numbers older files hold as text;
//! * [`arrays`]: matrices, vectors and other f64 arrays as datasets;
//! * [`atomic`]: whole-file writes that never leave a half-written target;
//! * [`integrity`]: the CRC-32 in the userblock of every file written whole,
//!   checked before libhdf5 parses the file;
//! * [`reader`]: an opened file that names itself in every error;
//! * [`error`]: the error type carrying the file path.
//!
//! Conventions (the on-disk layout of every file the project writes): an
//! `Array2` of r rows and c columns is the dataset of shape (r, c), stored
//! row-major (C order), whatever the array's memory order: a transposed
//! view is written as the matrix it shows, never as its memory. A vector is
//! a 1-D dataset. Strings are scalar `VarLenUnicode` attributes, numbers numeric
//! ones (a scalar, or a 1-D array for a list: the typed metadata of
//! `model_io`, `controller_io` and `timeseries` say which), and every
//! dataset has a `units` string attribute.

pub mod arrays;
pub mod atomic;
pub mod attrs;
pub mod error;
pub mod integrity;
pub mod reader;
pub mod typed;

pub use arrays::{
    bounded_dataset, read_matrix, read_vector, write_array, write_matrix, write_vector,
};
pub use atomic::{tmp_path, write_atomic, write_bytes_atomic, write_h5_atomic, write_text_atomic};
pub use attrs::{
    dataset_units, datasets_without_units, float_text, read_scalar_attr, read_str_attr,
    read_str_attrs, replace_str_attr, write_dataset_units, write_scalar_attr, write_str_attr,
};
pub use error::FileError;
pub use integrity::{Integrity, open_unlocked, open_verified, verify};
pub use reader::{H5Reader, kind};
pub use typed::{AttrValue, read_list_attr, read_number_attr, write_list_attr, write_sorted_attrs};
