//! Model HDF5 files: datasets A, B, C, D, `hankel_singular_values` and
//! `markov` ((K+1) x q x p from Y_0); attribute `dt`; any string attributes.

use crate::error::{ControlError, Result};
use crate::h5io::{self, H5Reader};
use crate::lti::StateSpace;
use ndarray::{Array1, Array3};
use std::collections::BTreeMap;
use std::path::Path;

/// The `units` attribute of each dataset of a model file: in the units of
/// the record's y and u (the root attribute `units` says which those are),
/// over one sample of `dt`.
const DATASET_UNITS: [(&str, &str); 6] = [
    ("A", "1: state one sample (dt) later per state"),
    ("B", "state per unit of u"),
    ("C", "units of y per unit of state"),
    ("D", "units of y per unit of u"),
    (
        "hankel_singular_values",
        "units of y per unit of u (the Hankel operator's gains)",
    ),
    (
        "markov",
        "units of y per unit of u: Y_k, the response k samples after a unit pulse in u",
    ),
];

#[derive(Debug, Clone)]
pub struct ModelFile {
    pub sys: StateSpace,
    pub hankel_singular_values: Array1<f64>,
    /// Markov parameters Y_0 .. Y_K, shaped (K+1) x q x p.
    pub markov: Array3<f64>,
    pub attrs: BTreeMap<String, String>,
}

impl ModelFile {
    pub fn write(&self, path: impl AsRef<Path>) -> Result<()> {
        h5io::write_h5_atomic(path.as_ref(), |f| {
            h5io::write_scalar_attr(f, "dt", self.sys.dt)?;
            for (name, m) in [
                ("A", &self.sys.a),
                ("B", &self.sys.b),
                ("C", &self.sys.c),
                ("D", &self.sys.d),
            ] {
                h5io::write_matrix(f, name, m)?;
            }
            h5io::write_vector(f, "hankel_singular_values", &self.hankel_singular_values)?;
            h5io::write_array(f, "markov", self.markov.view())?;
            h5io::write_dataset_units(f, &DATASET_UNITS)?;
            h5io::write_kind_and_str_attrs(f, h5io::kind::MODEL, &self.attrs)?;
            Ok(())
        })?;
        Ok(())
    }

    pub fn read(path: impl AsRef<Path>) -> Result<Self> {
        let r = H5Reader::open(path.as_ref())?;
        r.expect_kind(h5io::kind::MODEL)?;
        let sys = read_state_space(&r)?;
        // Both are optional: files from other tools may carry only A..D.
        let hankel_singular_values = h5io::read_vector(r.file(), "hankel_singular_values")
            .unwrap_or_else(|_| Array1::zeros(0));
        let markov = h5io::bounded_dataset(r.file(), "markov")
            .and_then(|d| d.read::<f64, ndarray::Ix3>())
            .unwrap_or_else(|_| Array3::zeros((0, sys.n_outputs(), sys.n_inputs())));
        let attrs = r.str_attrs();
        if let Some(y) = attrs.get("y_mean") {
            parse_operating_point(y, sys.n_outputs())
                .map_err(|e| ControlError::file(r.path(), format!("attribute y_mean: {e}")))?;
        }
        Ok(ModelFile {
            sys,
            hankel_singular_values,
            markov,
            attrs,
        })
    }
}

/// The system every model and controller file holds: datasets A, B, C, D
/// and the root attribute `dt`; at least one state, input and output.
pub(crate) fn read_state_space(r: &H5Reader) -> Result<StateSpace> {
    let dt = r.f64_attr("dt")?;
    let sys = StateSpace::new(
        r.matrix("A")?,
        r.matrix("B")?,
        r.matrix("C")?,
        r.matrix("D")?,
        dt,
    )
    .map_err(|e| ControlError::file(r.path(), e.to_string()))?;
    let (n, p, q) = (sys.n_states(), sys.n_inputs(), sys.n_outputs());
    if n == 0 || p == 0 || q == 0 {
        return Err(ControlError::file(
            r.path(),
            format!(
                "the system has {n} state(s), {p} input(s) and {q} output(s); expected at least \
                 one of each"
            ),
        ));
    }
    Ok(sys)
}

/// An operating point stored as text (`y_mean` of a model, `y_offset` of a
/// controller): `n` comma-separated finite numbers.
pub fn parse_operating_point(text: &str, n: usize) -> std::result::Result<Vec<f64>, String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|s| s.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| format!("{text:?}: expected comma-separated numbers"))?;
    if v.iter().any(|x| !x.is_finite()) {
        return Err(format!("{text:?}: expected finite numbers"));
    }
    if v.len() != n {
        return Err(format!(
            "{text:?}: {} value(s), expected {n} (one per sensor)",
            v.len()
        ));
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    #[test]
    fn round_trip_keeps_the_system_and_the_extras() {
        let sys = StateSpace::new(
            array![[0.9, 0.1], [-0.1, 0.8]],
            array![[1.0], [0.0]],
            array![[0.5, 0.25]],
            array![[0.0]],
            0.01,
        )
        .unwrap();
        let mut attrs = BTreeMap::new();
        attrs.insert("program".to_string(), "cavity test".to_string());
        let m = ModelFile {
            sys,
            hankel_singular_values: array![2.0, 1.0],
            markov: Array3::from_shape_fn((3, 1, 1), |(k, _, _)| k as f64),
            attrs,
        };
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("model.h5");
        m.write(&p).unwrap();
        let back = ModelFile::read(&p).unwrap();
        assert_eq!(back.sys, m.sys);
        assert_eq!(back.hankel_singular_values, m.hankel_singular_values);
        assert_eq!(back.markov, m.markov);
        assert_eq!(back.attrs, m.attrs);
        // A file with the system only reads, with empty extras.
        let q = dir.path().join("bare.h5");
        h5io::write_h5_atomic(&q, |f| {
            h5io::write_scalar_attr(f, "dt", 0.01f64)?;
            for (n, a) in [
                ("A", &m.sys.a),
                ("B", &m.sys.b),
                ("C", &m.sys.c),
                ("D", &m.sys.d),
            ] {
                h5io::write_matrix(f, n, a)?;
            }
            Ok(())
        })
        .unwrap();
        let bare = ModelFile::read(&q).unwrap();
        assert_eq!(bare.sys, m.sys);
        assert_eq!(bare.markov.dim(), (0, 1, 1));
        let e = ModelFile::read(dir.path().join("none.h5"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("none.h5"), "{e}");
    }
}
