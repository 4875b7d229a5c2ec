//! f64 arrays as datasets. Every array is written in row-major (C) order
//! as the array it shows: a transposed or otherwise strided view is copied
//! to standard layout first (hdf5 refuses other layouts), so an r x c
//! matrix is always the (r, c) dataset read back by [`read_matrix`].

use ndarray::{Array1, Array2, ArrayView, ArrayView1, Dimension};

/// Writes an array of any dimension as a dataset of the same shape.
pub fn write_array<D: Dimension>(
    g: &hdf5::Group,
    name: &str,
    a: ArrayView<f64, D>,
) -> hdf5::Result<()> {
    g.new_dataset_builder()
        .with_data(&a.as_standard_layout())
        .create(name)?;
    Ok(())
}

/// Writes a matrix as the 2-D dataset of its shape (rows, columns).
pub fn write_matrix(g: &hdf5::Group, name: &str, m: &Array2<f64>) -> hdf5::Result<()> {
    write_array(g, name, m.view())
}

/// Writes a vector (an `Array1`, a slice or a `Vec`) as a 1-D dataset.
pub fn write_vector<'a>(
    g: &hdf5::Group,
    name: &str,
    v: impl Into<ArrayView1<'a, f64>>,
) -> hdf5::Result<()> {
    write_array(g, name, v.into())
}

/// The dataset `name` of `g`, once its size is believable: a damaged
/// dataspace once asked for 1,125,899,906,850,624 bytes, and the
/// allocation aborted the process. A dataset may not hold more than 1024
/// times its file's bytes (compression rarely reaches that) or 256 MiB,
/// whichever is larger.
pub fn bounded_dataset(g: &hdf5::Group, name: &str) -> hdf5::Result<hdf5::Dataset> {
    let ds = g.dataset(name)?;
    let bytes = (ds.size() as u128) * (ds.dtype()?.size() as u128);
    let file_len = std::fs::metadata(ds.filename()).map_or(0, |m| m.len()) as u128;
    let cap = (1024 * file_len).max(256 << 20);
    if bytes > cap {
        return Err(hdf5::Error::from(format!(
            "its shape {:?} means {bytes} bytes, more than a {file_len}-byte file can \
             hold: the file is damaged",
            ds.shape()
        )));
    }
    Ok(ds)
}

/// Reads a 2-D dataset.
pub fn read_matrix(g: &hdf5::Group, name: &str) -> hdf5::Result<Array2<f64>> {
    bounded_dataset(g, name)?.read_2d::<f64>()
}

/// Reads a 1-D dataset.
pub fn read_vector(g: &hdf5::Group, name: &str) -> hdf5::Result<Array1<f64>> {
    bounded_dataset(g, name)?.read_1d::<f64>()
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::{Array3, array};

    #[test]
    fn arrays_round_trip_row_major_whatever_their_memory_order() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.h5");
        let m = array![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]];
        let mt = array![[1.0, 4.0], [2.0, 5.0], [3.0, 6.0]].reversed_axes();
        assert!(!mt.is_standard_layout());
        let cube = Array3::from_shape_fn((2, 3, 1), |(i, j, k)| (i * 10 + j + k) as f64);
        {
            let f = hdf5::File::create(&p).unwrap();
            write_matrix(&f, "m", &m).unwrap();
            write_matrix(&f, "mt", &mt).unwrap();
            write_vector(&f, "v", &array![0.5, 1.5]).unwrap();
            write_vector(&f, "s", [7.0, 8.0, 9.0].as_slice()).unwrap();
            write_vector(&f, "strided", m.column(1)).unwrap();
            write_array(&f, "cube", cube.view()).unwrap();
        }
        let f = hdf5::File::open(&p).unwrap();
        for name in ["m", "mt"] {
            assert_eq!(f.dataset(name).unwrap().shape(), vec![2, 3]);
            // Raw storage is the rows one after the other.
            let raw: Vec<f64> = f.dataset(name).unwrap().read_raw().unwrap();
            assert_eq!(raw, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
            assert_eq!(read_matrix(&f, name).unwrap(), m);
        }
        assert_eq!(read_vector(&f, "v").unwrap(), array![0.5, 1.5]);
        assert_eq!(read_vector(&f, "s").unwrap(), array![7.0, 8.0, 9.0]);
        assert_eq!(read_vector(&f, "strided").unwrap(), array![2.0, 5.0]);
        let back: Array3<f64> = f.dataset("cube").unwrap().read().unwrap();
        assert_eq!(back, cube);
        assert!(read_matrix(&f, "v").is_err());
        assert!(read_vector(&f, "absent").is_err());
    }

    #[test]
    fn a_dataset_larger_than_its_file_can_hold_is_refused_before_allocating() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("big.h5");
        {
            let f = hdf5::File::create(&p).unwrap();
            // Chunked and never written: 2^40 values of fill, a few KB on disk.
            f.new_dataset::<f64>()
                .chunk(1024)
                .shape(1usize << 40)
                .create("y")
                .unwrap();
            write_vector(&f, "ok", &array![1.0, 2.0]).unwrap();
        }
        let f = hdf5::File::open(&p).unwrap();
        let e = read_vector(&f, "y").unwrap_err().to_string();
        assert!(
            e.contains("8796093022208 bytes") && e.contains("damaged"),
            "{e}"
        );
        assert_eq!(read_vector(&f, "ok").unwrap(), array![1.0, 2.0]);
    }
}
