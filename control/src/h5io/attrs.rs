//! Attributes: strings (scalar variable-length UTF-8, the type every file
//! of the project uses) and numeric scalars (whose HDF5 type is the Rust
//! type passed in: f64 stays f64, u64 stays u64). Lists of numbers and
//! numbers that older files hold as text: [`super::typed`].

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

/// Every string attribute of a location (numeric ones are their typed
/// readers': [`super::typed`]).
pub fn read_str_attrs(loc: &hdf5::Location) -> BTreeMap<String, String> {
    let mut attrs = BTreeMap::new();
    for name in loc.attr_names().unwrap_or_default() {
        if let Ok(v) = read_str_attr(loc, &name) {
            attrs.insert(name, v);
        }
    }
    attrs
}

/// A float as text, for reports and messages, that parses back to the same
/// bits: plain where that is short, exponent form otherwise; `nan`, `inf`,
/// `-inf` as the case files and error messages spell them.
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
