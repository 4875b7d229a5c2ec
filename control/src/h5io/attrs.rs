//! Attributes: strings (scalar variable-length UTF-8, the type every file
//! of the project uses) and numeric scalars (whose HDF5 type is the Rust
//! type passed in: f64 stays f64, u64 stays u64).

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

/// Every string attribute of a location (attributes of other types are
/// skipped).
pub fn read_str_attrs(loc: &hdf5::Location) -> BTreeMap<String, String> {
    let mut attrs = BTreeMap::new();
    for name in loc.attr_names().unwrap_or_default() {
        if let Ok(v) = read_str_attr(loc, &name) {
            attrs.insert(name, v);
        }
    }
    attrs
}

/// Writes the root attribute `kind` (one of `h5io::kind`) and then the
/// string attributes `attrs`, leaving out any `kind` among them (attributes
/// read from a file of another kind must not override it).
pub fn write_kind_and_str_attrs<K: AsRef<str>, V: AsRef<str>>(
    loc: &hdf5::Location,
    kind: &str,
    attrs: impl IntoIterator<Item = (K, V)>,
) -> hdf5::Result<()> {
    write_str_attr(loc, "kind", kind)?;
    for (k, v) in attrs {
        if k.as_ref() != "kind" {
            write_str_attr(loc, k.as_ref(), v.as_ref())?;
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
}
