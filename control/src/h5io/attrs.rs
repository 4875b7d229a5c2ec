//! Attributes: strings (scalar variable-length UTF-8, the type every file
//! of the project uses), numeric scalars (whose HDF5 type is the Rust type
//! passed in: f64 stays f64, u64 stays u64), and the text attributes that
//! are numbers (see [`numeric_key`]): the writers hand them over as text,
//! the file stores them as numbers, so h5py and MATLAB read a number.

use hdf5::types::VarLenUnicode;
use std::collections::BTreeMap;

/// Writes a string attribute on a file, group or dataset.
pub fn write_str_attr(loc: &hdf5::Location, name: &str, value: &str) -> hdf5::Result<()> {
    let v: VarLenUnicode = value
        .parse()
        .map_err(|e| hdf5::Error::from(format!("attribute {name}: {e:?}")))?;
    loc.new_attr::<VarLenUnicode>()
        .create(name)?
        .write_scalar(&v)
}

/// Writes a string attribute, replacing one of that name (HDF5 cannot
/// overwrite an attribute in place with another length).
pub fn replace_str_attr(loc: &hdf5::Location, name: &str, value: &str) -> hdf5::Result<()> {
    if loc.attr_names()?.iter().any(|a| a == name) {
        loc.delete_attr(name)?;
    }
    write_str_attr(loc, name, value)
}

/// Reads one string attribute.
pub fn read_str_attr(loc: &hdf5::Location, name: &str) -> hdf5::Result<String> {
    Ok(loc
        .attr(name)?
        .read_scalar::<VarLenUnicode>()?
        .as_str()
        .to_string())
}

/// Every text attribute of a location: the string attributes, and the
/// numbers stored for the keys of [`numeric_key`] (given back as text).
/// Other numeric attributes (`dt`, `qu`, ...) are the readers' own and are
/// skipped.
pub fn read_str_attrs(loc: &hdf5::Location) -> BTreeMap<String, String> {
    let mut attrs = BTreeMap::new();
    for name in loc.attr_names().unwrap_or_default() {
        if let Ok(v) = read_text_attr(loc, &name) {
            attrs.insert(name, v);
        }
    }
    attrs
}

/// How a text attribute of the project's files is stored when it is a
/// number: the key decides, so a file name or a case text that happens to
/// look like a number stays a string.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Numeric {
    /// A u64 scalar.
    UInt,
    /// An f64 scalar.
    Float,
    /// A 1-D u64 array (text `[0, 1]`).
    UInts,
    /// A 1-D f64 array, one value per sensor (text `0.7,0.71`).
    Floats,
}

/// The text attributes that are numbers, and how each is stored.
pub fn numeric_key(name: &str) -> Option<Numeric> {
    match name {
        "measurement_noise_seed" | "observer_order" | "record_len" => Some(Numeric::UInt),
        "initial_time"
        | "measurement_noise_variance"
        | "hinf_bound"
        | "skip"
        | "control_riccati_residual"
        | "filter_riccati_residual"
        | "riccati_residual"
        | "u_max" => Some(Numeric::Float),
        "outputs" => Some(Numeric::UInts),
        "y_mean" | "y_offset" => Some(Numeric::Floats),
        _ => None,
    }
}

/// The items of a list given as `a,b`, `[a, b]` or one value.
fn list_items(text: &str) -> Vec<&str> {
    let t = text.trim();
    let t = t
        .strip_prefix('[')
        .and_then(|t| t.strip_suffix(']'))
        .unwrap_or(t);
    t.split(',').map(str::trim).collect()
}

/// A float as text that parses back to the same bits: plain where that is
/// short, exponent form otherwise; `nan`, `inf`, `-inf` as the case files
/// and error messages spell them.
pub fn float_text(v: f64) -> String {
    if v.is_nan() {
        "nan".into()
    } else if v.is_infinite() {
        if v > 0.0 { "inf".into() } else { "-inf".into() }
    } else if v == 0.0 || (1e-4..1e15).contains(&v.abs()) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

/// Writes a text attribute: as the number [`numeric_key`] says when the key
/// is one of those and the text parses as that, else as a string (so a
/// malformed value is kept as given and refused by its reader with the text
/// in the message).
pub fn write_text_attr(loc: &hdf5::Location, name: &str, text: &str) -> hdf5::Result<()> {
    match numeric_key(name) {
        Some(Numeric::UInt) => {
            if let Ok(v) = text.trim().parse::<u64>() {
                return write_scalar_attr(loc, name, v);
            }
        }
        Some(Numeric::Float) => {
            if let Ok(v) = text.trim().parse::<f64>() {
                return write_scalar_attr(loc, name, v);
            }
        }
        Some(Numeric::UInts) => {
            if let Some(r) = write_text_list_attr::<u64>(loc, name, text) {
                return r;
            }
        }
        Some(Numeric::Floats) => {
            if let Some(r) = write_text_list_attr::<f64>(loc, name, text) {
                return r;
            }
        }
        None => {}
    }
    write_str_attr(loc, name, text)
}

/// Writes `text` as a 1-D numeric attribute if every item parses as `T`
/// (None: it does not, and nothing is written).
fn write_text_list_attr<T: hdf5::H5Type + std::str::FromStr>(
    loc: &hdf5::Location,
    name: &str,
    text: &str,
) -> Option<hdf5::Result<()>> {
    let v: Vec<T> = list_items(text)
        .iter()
        .map(|s| s.parse())
        .collect::<Result<_, _>>()
        .ok()?;
    Some(
        loc.new_attr::<T>()
            .shape(v.len())
            .create(name)
            .and_then(|a| a.write(&v)),
    )
}

/// Reads a text attribute: a string, or a number of a [`numeric_key`] key
/// as text (`record_len = 501`, `y_mean = 0.7,0.71`, `outputs = [0]`).
pub fn read_text_attr(loc: &hdf5::Location, name: &str) -> hdf5::Result<String> {
    if let Ok(s) = read_str_attr(loc, name) {
        return Ok(s);
    }
    let kind = numeric_key(name)
        .ok_or_else(|| hdf5::Error::from(format!("attribute {name}: not a string")))?;
    let a = loc.attr(name)?;
    // Scalars and 1-D arrays alike (h5py writes a list of one as shape (1,)).
    match kind {
        Numeric::UInt | Numeric::UInts => {
            let v: Vec<u64> = a.read_raw::<u64>()?;
            if kind == Numeric::UInt && v.len() == 1 {
                Ok(v[0].to_string())
            } else {
                Ok(format!("{v:?}"))
            }
        }
        Numeric::Float | Numeric::Floats => {
            let v: Vec<f64> = a.read_raw::<f64>()?;
            Ok(v.iter()
                .map(|x| float_text(*x))
                .collect::<Vec<_>>()
                .join(","))
        }
    }
}

/// Writes the root attribute `kind` (one of `h5io::kind`) and then the
/// text attributes `attrs` (numbers where [`numeric_key`] says), leaving out any `kind` among them (attributes
/// read from a file of another kind must not override it).
pub fn write_kind_and_str_attrs<K: AsRef<str>, V: AsRef<str>>(
    loc: &hdf5::Location,
    kind: &str,
    attrs: impl IntoIterator<Item = (K, V)>,
) -> hdf5::Result<()> {
    write_str_attr(loc, "kind", kind)?;
    for (k, v) in attrs {
        if k.as_ref() != "kind" {
            write_text_attr(loc, k.as_ref(), v.as_ref())?;
        }
    }
    Ok(())
}

/// Writes a numeric scalar attribute of the HDF5 type matching `T`.
pub fn write_scalar_attr<T: hdf5::H5Type>(
    loc: &hdf5::Location,
    name: &str,
    value: T,
) -> hdf5::Result<()> {
    loc.new_attr::<T>().create(name)?.write_scalar(&value)
}

/// Reads a numeric scalar attribute as `T` (HDF5 converts between numeric
/// types where it can).
pub fn read_scalar_attr<T: hdf5::H5Type>(loc: &hdf5::Location, name: &str) -> hdf5::Result<T> {
    loc.attr(name)?.read_scalar::<T>()
}

/// Writes the `units` string attribute of each named dataset of `loc`
/// (every dataset of the project's files has one, so h5py and MATLAB users
/// need not read the case text to know them).
pub fn write_dataset_units(loc: &hdf5::Group, units: &[(&str, &str)]) -> hdf5::Result<()> {
    for (name, u) in units {
        let ds = loc.dataset(name)?;
        write_str_attr(&ds, "units", u)?;
    }
    Ok(())
}

/// The `units` string attribute of a dataset, if it has one.
pub fn dataset_units(loc: &hdf5::Group, name: &str) -> Option<String> {
    let ds = loc.dataset(name).ok()?;
    read_str_attr(&ds, "units").ok()
}

/// The datasets of `loc` and its groups, at any depth, that have no `units`
/// attribute (for the writers' tests).
pub fn datasets_without_units(loc: &hdf5::Group) -> Vec<String> {
    let mut missing = Vec::new();
    for ds in loc.datasets().unwrap_or_default() {
        if read_str_attr(&ds, "units").is_err() {
            missing.push(ds.name());
        }
    }
    for g in loc.groups().unwrap_or_default() {
        missing.extend(datasets_without_units(&g));
    }
    missing
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn string_and_scalar_attributes_round_trip_with_their_types() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.h5");
        {
            let f = hdf5::File::create(&p).unwrap();
            write_str_attr(&f, "units", "rho_inf a_inf^2 ✓").unwrap();
            write_scalar_attr(&f, "dt", 0.25f64).unwrap();
            write_scalar_attr(&f, "step", 7u64).unwrap();
            replace_str_attr(&f, "status", "running").unwrap();
            replace_str_attr(&f, "status", "complete, after a longer run").unwrap();
        }
        let f = hdf5::File::open(&p).unwrap();
        assert_eq!(read_str_attr(&f, "units").unwrap(), "rho_inf a_inf^2 ✓");
        assert_eq!(read_scalar_attr::<f64>(&f, "dt").unwrap(), 0.25);
        assert_eq!(read_scalar_attr::<u64>(&f, "step").unwrap(), 7);
        // The on-disk types are the ones passed in.
        let dtype = |n: &str| f.attr(n).unwrap().dtype().unwrap().to_descriptor().unwrap();
        assert_eq!(
            dtype("dt"),
            hdf5::types::TypeDescriptor::Float(hdf5::types::FloatSize::U8)
        );
        assert_eq!(
            dtype("step"),
            hdf5::types::TypeDescriptor::Unsigned(hdf5::types::IntSize::U8)
        );
        assert_eq!(dtype("units"), hdf5::types::TypeDescriptor::VarLenUnicode);
        // Only the strings are collected; the replaced one appears once.
        let all = read_str_attrs(&f);
        assert_eq!(all.len(), 2);
        assert_eq!(all["status"], "complete, after a longer run");
        assert!(read_str_attr(&f, "dt").is_err());
        assert!(read_str_attr(&f, "absent").is_err());
    }

    #[test]
    fn numeric_text_attributes_are_stored_as_numbers_and_read_back_as_their_text() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("n.h5");
        let given = [
            ("observer_order", "100"),
            ("hinf_bound", "4.986342751628213e-1"),
            ("skip", "0"),
            ("y_mean", "7.02629661002014e-1"),
            ("y_offset", "0.7, 0.71"),
            ("outputs", "[0, 2]"),
            ("record_len", "501"),
            // Not numbers of their key's kind: kept as strings, as given.
            ("measurement_noise_seed", "-3"),
            ("initial_time", "soon"),
            // Not a numeric key: a string, though it looks like a number.
            ("source", "123"),
        ];
        {
            let f = hdf5::File::create(&p).unwrap();
            write_kind_and_str_attrs(&f, "cavity model", given).unwrap();
        }
        let f = hdf5::File::open(&p).unwrap();
        use hdf5::types::{FloatSize, IntSize, TypeDescriptor as T};
        let attr = |n: &str| f.attr(n).unwrap();
        let dtype = |n: &str| attr(n).dtype().unwrap().to_descriptor().unwrap();
        assert_eq!(dtype("observer_order"), T::Unsigned(IntSize::U8));
        assert_eq!(attr("observer_order").read_scalar::<u64>().unwrap(), 100);
        assert_eq!(dtype("hinf_bound"), T::Float(FloatSize::U8));
        assert_eq!(dtype("y_mean"), T::Float(FloatSize::U8));
        assert_eq!(attr("y_mean").shape(), vec![1]);
        assert_eq!(attr("y_offset").read_raw::<f64>().unwrap(), vec![0.7, 0.71]);
        assert_eq!(attr("outputs").read_raw::<u64>().unwrap(), vec![0, 2]);
        for n in ["measurement_noise_seed", "initial_time", "source"] {
            assert_eq!(dtype(n), T::VarLenUnicode, "{n}");
        }
        let all = read_str_attrs(&f);
        assert_eq!(all["observer_order"], "100");
        assert_eq!(all["skip"], "0");
        assert_eq!(all["y_offset"], "0.7,0.71");
        assert_eq!(all["outputs"], "[0, 2]");
        assert_eq!(all["record_len"], "501");
        assert_eq!(all["measurement_noise_seed"], "-3");
        assert_eq!(all["source"], "123");
        // Every float comes back to the same bits.
        let h: f64 = all["hinf_bound"].parse().unwrap();
        assert_eq!(h.to_bits(), 4.986342751628213e-1f64.to_bits());
        let y: f64 = all["y_mean"].parse().unwrap();
        assert_eq!(y.to_bits(), 7.02629661002014e-1f64.to_bits());
        assert_eq!(read_text_attr(&f, "record_len").unwrap(), "501");
    }

    #[test]
    fn float_text_round_trips_and_spells_the_non_finite_values() {
        for v in [
            0.0,
            1.0,
            0.7,
            7.5e-9,
            2.531722708464123e-16,
            1e300,
            -3.25,
            1e-4,
            123456.789,
        ] {
            let t = float_text(v);
            assert_eq!(
                t.parse::<f64>().unwrap().to_bits(),
                v.to_bits(),
                "{v} -> {t}"
            );
        }
        assert_eq!(float_text(0.7), "0.7");
        assert_eq!(float_text(7.5e-9), "7.5e-9");
        assert_eq!(float_text(f64::NAN), "nan");
        assert_eq!(float_text(f64::NEG_INFINITY), "-inf");
    }
}
