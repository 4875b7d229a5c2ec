//! Model HDF5 files: datasets A, B, C, D, `hankel_singular_values` and
//! `markov` ((K+1) x q x p from Y_0); attribute `dt`; the provenance
//! attributes of [`ModelMeta`] and any further string attributes.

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
    pub meta: ModelMeta,
}

/// How a model was identified and from what: the model file's root
/// attributes, each under its own name with its own type. Every field is
/// optional (a model from another tool may carry A..D only).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct ModelMeta {
    /// `method`: "okid" or "ocid".
    pub method: Option<String>,
    /// `route`: "okid", "ocid indirect" or "ocid direct".
    pub route: Option<String>,
    /// `source`: the record the model was identified from.
    pub source: Option<String>,
    /// `observer_order` (u64): the observer's horizon p.
    pub observer_order: Option<usize>,
    /// `n_markov` (u64): the number K of Markov parameters ERA saw.
    pub n_markov: Option<usize>,
    /// `hinf_bound` (f64): ERA's H-infinity error bound, 2 x the sum of the
    /// discarded Hankel singular values (NaN for a model not cut by ERA).
    pub hinf_bound: Option<f64>,
    /// `y_mean` (f64, one per output): the operating point removed before
    /// the fit; a controller designed on the model subtracts it.
    pub y_mean: Option<Vec<f64>>,
    /// `outputs` (u64 list): the record's output columns fitted.
    pub outputs: Option<Vec<usize>>,
    /// `skip` (f64): the record's first `skip` time units were left out.
    pub skip: Option<f64>,
    /// `units`: those of the model's y, u and dt (the record's).
    pub units: Option<String>,
    /// `program`: "cavity <version>".
    pub program: Option<String>,
    /// Further string attributes, carried through as given.
    pub extra: BTreeMap<String, String>,
}

/// The string attributes [`ModelMeta`] has fields for.
const META_STRINGS: [&str; 6] = ["method", "route", "source", "units", "program", "kind"];

impl ModelMeta {
    /// The attributes that are set and the extras, by name, each with
    /// the type the file stores it with.
    pub fn to_attrs(&self) -> BTreeMap<String, h5io::AttrValue> {
        use h5io::AttrValue as V;
        let mut attrs: BTreeMap<String, V> = self
            .extra
            .iter()
            .filter(|(k, _)| !META_STRINGS.contains(&k.as_str()))
            .filter(|(k, _)| !META_NUMBERS.contains(&k.as_str()))
            .map(|(k, v)| (k.clone(), V::Str(v.clone())))
            .collect();
        let strings = [
            ("method", &self.method),
            ("route", &self.route),
            ("source", &self.source),
            ("units", &self.units),
            ("program", &self.program),
        ];
        for (name, v) in strings {
            if let Some(v) = v {
                attrs.insert(name.into(), V::Str(v.clone()));
            }
        }
        for (name, v) in [
            ("observer_order", self.observer_order),
            ("n_markov", self.n_markov),
        ] {
            if let Some(v) = v {
                attrs.insert(name.into(), V::U64(v as u64));
            }
        }
        for (name, v) in [("hinf_bound", self.hinf_bound), ("skip", self.skip)] {
            if let Some(v) = v {
                attrs.insert(name.into(), V::F64(v));
            }
        }
        if let Some(y) = &self.y_mean {
            attrs.insert("y_mean".into(), V::F64s(y.clone()));
        }
        if let Some(o) = &self.outputs {
            let o = o.iter().map(|&c| c as u64).collect();
            attrs.insert("outputs".into(), V::U64s(o));
        }
        attrs
    }

    /// The metadata of `attrs` (as [`ModelMeta::to_attrs`] gives them, or
    /// as a caller builds them): each named attribute with its type, a
    /// number given as text parsed as a file's is; any other attribute
    /// must be text and is kept as an extra (`kind` is the writer's).
    pub fn from_attrs(
        attrs: &BTreeMap<String, h5io::AttrValue>,
    ) -> std::result::Result<Self, String> {
        let text = |name: &str| {
            attrs
                .get(name)
                .map(|v| v.text(name).map(str::to_string))
                .transpose()
        };
        let count = |name: &str| {
            attrs
                .get(name)
                .map(|v| v.number::<usize>(name, "a count (an integer >= 0)"))
                .transpose()
        };
        let number = |name: &str| {
            attrs
                .get(name)
                .map(|v| v.number::<f64>(name, "a number"))
                .transpose()
        };
        let mut extra = BTreeMap::new();
        for (k, v) in attrs {
            if !META_STRINGS.contains(&k.as_str()) && !META_NUMBERS.contains(&k.as_str()) {
                extra.insert(k.clone(), v.text(k)?.to_string());
            }
        }
        Ok(ModelMeta {
            method: text("method")?,
            route: text("route")?,
            source: text("source")?,
            units: text("units")?,
            program: text("program")?,
            observer_order: count("observer_order")?,
            n_markov: count("n_markov")?,
            hinf_bound: number("hinf_bound")?,
            skip: number("skip")?,
            y_mean: attrs
                .get("y_mean")
                .map(|v| v.list::<f64>("y_mean", "comma-separated numbers"))
                .transpose()?,
            outputs: attrs
                .get("outputs")
                .map(|v| v.list::<usize>("outputs", "column numbers"))
                .transpose()?,
            extra,
        })
    }

    /// Writes the attributes that are set and the extras, by name.
    fn write(&self, f: &hdf5::File) -> hdf5::Result<()> {
        h5io::write_sorted_attrs(f, self.to_attrs())
    }

    /// Reads the attributes; a number stored as text (an older file's, or
    /// another tool's) is parsed, and one that is not a number is refused.
    fn read(r: &H5Reader) -> Result<Self> {
        let f = r.file();
        let err = |e: String| ControlError::file(r.path(), e);
        let count = |name: &str| -> Result<Option<usize>> {
            Ok(
                h5io::read_number_attr::<u64>(f, name, "a count (an integer >= 0)")
                    .map_err(err)?
                    .map(|v| v as usize),
            )
        };
        let number = |name: &str| h5io::read_number_attr::<f64>(f, name, "a number").map_err(err);
        let mut extra = r.str_attrs();
        let mut take = |name: &str| extra.remove(name);
        let meta = ModelMeta {
            method: take("method"),
            route: take("route"),
            source: take("source"),
            units: take("units"),
            program: take("program"),
            observer_order: count("observer_order")?,
            n_markov: count("n_markov")?,
            hinf_bound: number("hinf_bound")?,
            skip: number("skip")?,
            y_mean: h5io::read_list_attr::<f64>(f, "y_mean", "comma-separated numbers")
                .map_err(err)?,
            outputs: h5io::read_list_attr::<u64>(f, "outputs", "column numbers")
                .map_err(err)?
                .map(|v| v.into_iter().map(|c| c as usize).collect()),
            extra: BTreeMap::new(),
        };
        for name in META_NUMBERS {
            extra.remove(name);
        }
        Ok(ModelMeta { extra, ..meta })
    }
}

/// The numeric attributes [`ModelMeta`] has fields for.
const META_NUMBERS: [&str; 6] = [
    "observer_order",
    "n_markov",
    "hinf_bound",
    "skip",
    "y_mean",
    "outputs",
];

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
            h5io::write_str_attr(f, "kind", h5io::kind::MODEL)?;
            self.meta.write(f)?;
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
        let meta = ModelMeta::read(&r)?;
        if let Some(y) = &meta.y_mean {
            check_operating_point(y, sys.n_outputs())
                .map_err(|e| ControlError::file(r.path(), format!("attribute y_mean: {e}")))?;
        }
        Ok(ModelFile {
            sys,
            hankel_singular_values,
            markov,
            meta,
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

/// An operating point (`y_mean` of a model, `y_offset` of a controller)
/// must hold `n` finite numbers, one per sensor.
pub fn check_operating_point(v: &[f64], n: usize) -> std::result::Result<(), String> {
    let text = v
        .iter()
        .map(|x| x.to_string())
        .collect::<Vec<_>>()
        .join(",");
    if v.iter().any(|x| !x.is_finite()) {
        return Err(format!("{text}: expected finite numbers"));
    }
    if v.len() != n {
        return Err(format!(
            "{text}: {} value(s), expected {n} (one per sensor)",
            v.len()
        ));
    }
    Ok(())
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
        let mut extra = BTreeMap::new();
        extra.insert("lab".to_string(), "a wind tunnel".to_string());
        let meta = ModelMeta {
            method: Some("ocid".into()),
            route: Some("ocid indirect".into()),
            source: Some("runs/a/probes.h5".into()),
            observer_order: Some(100),
            n_markov: Some(400),
            hinf_bound: Some(4.986342751628213e-1),
            y_mean: Some(vec![7.02629661002014e-1]),
            outputs: Some(vec![0]),
            skip: Some(20.0),
            units: Some("lengths by D".into()),
            program: Some("cavity test".into()),
            extra,
        };
        let m = ModelFile {
            sys,
            hankel_singular_values: array![2.0, 1.0],
            markov: Array3::from_shape_fn((3, 1, 1), |(k, _, _)| k as f64),
            meta,
        };
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("model.h5");
        m.write(&p).unwrap();
        let back = ModelFile::read(&p).unwrap();
        assert_eq!(back.sys, m.sys);
        assert_eq!(back.hankel_singular_values, m.hankel_singular_values);
        assert_eq!(back.markov, m.markov);
        assert_eq!(back.meta, m.meta);
        // Numbers are stored as numbers, with the types of the contract.
        {
            use hdf5::types::{FloatSize, IntSize, TypeDescriptor as T};
            let f = hdf5::File::open(&p).unwrap();
            let dtype = |n: &str| f.attr(n).unwrap().dtype().unwrap().to_descriptor().unwrap();
            for n in ["observer_order", "n_markov", "outputs"] {
                assert_eq!(dtype(n), T::Unsigned(IntSize::U8), "{n}");
            }
            for n in ["hinf_bound", "skip", "y_mean"] {
                assert_eq!(dtype(n), T::Float(FloatSize::U8), "{n}");
            }
            assert_eq!(f.attr("y_mean").unwrap().shape(), vec![1]);
            for n in [
                "method", "route", "source", "units", "program", "lab", "kind",
            ] {
                assert_eq!(dtype(n), T::VarLenUnicode, "{n}");
            }
        }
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
        assert_eq!(bare.meta, ModelMeta::default());
        assert_eq!(bare.markov.dim(), (0, 1, 1));
        let e = ModelFile::read(dir.path().join("none.h5"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("none.h5"), "{e}");
        // The attributes as a map give the same metadata back.
        assert_eq!(ModelMeta::from_attrs(&m.meta.to_attrs()).unwrap(), m.meta);
    }

    #[test]
    fn attrs_map_types_text_numbers_and_refusals() {
        use h5io::AttrValue as V;
        let attrs = |kv: &[(&str, V)]| -> BTreeMap<String, V> {
            kv.iter().map(|(k, v)| (k.to_string(), v.clone())).collect()
        };
        let m = ModelMeta::from_attrs(&attrs(&[
            ("observer_order", V::U64(12)),
            ("y_mean", V::F64s(vec![0.25, -1.5])),
            ("outputs", V::U64s(vec![0, 2])),
            ("hinf_bound", V::F64(f64::NAN)),
            // As an older file holds them.
            ("skip", V::Str("0.5".into())),
            ("n_markov", V::Str("40".into())),
            ("kind", V::Str("model".into())),
            ("lab", V::Str("rig 2".into())),
        ]))
        .unwrap();
        assert_eq!(m.observer_order, Some(12));
        assert_eq!(m.n_markov, Some(40));
        assert_eq!(m.y_mean, Some(vec![0.25, -1.5]));
        assert_eq!(m.outputs, Some(vec![0, 2]));
        assert_eq!(m.skip, Some(0.5));
        assert!(m.hinf_bound.is_some_and(f64::is_nan));
        assert_eq!(m.extra.keys().collect::<Vec<_>>(), ["lab"]);
        let refused = |kv: &[(&str, V)]| ModelMeta::from_attrs(&attrs(kv)).unwrap_err();
        let e = refused(&[("observer_order", V::F64(2.5))]);
        assert!(e.contains("observer_order") && e.contains("a count"), "{e}");
        let e = refused(&[("y_mean", V::Str("soon".into()))]);
        assert!(e.contains("y_mean") && e.contains("numbers"), "{e}");
        let e = refused(&[("hinf_bound", V::F64s(vec![1.0, 2.0]))]);
        assert!(e.contains("2 values, expected one"), "{e}");
        let e = refused(&[("method", V::F64(1.0))]);
        assert!(e.contains("method: expected text"), "{e}");
        let e = refused(&[("lab", V::U64(3))]);
        assert!(e.contains("lab: expected text"), "{e}");
    }
}
