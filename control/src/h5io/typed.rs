//! Typed attributes: numbers written as numbers (a scalar, or a 1-D array
//! for a list), and read back as numbers. A file from another tool (or an
//! older cavity) may hold one of them as text (`"0.7,0.71"`, `"[0, 2]"`):
//! that is parsed on reading, and a text that is not a number of the
//! expected kind is refused with the attribute named.

use hdf5::types::VarLenUnicode;

/// Writes a 1-D numeric attribute (a list of one stays a list: shape (1,)).
pub fn write_list_attr<T: hdf5::H5Type>(
    loc: &hdf5::Location,
    name: &str,
    values: &[T],
) -> hdf5::Result<()> {
    loc.new_attr::<T>()
        .shape(values.len())
        .create(name)?
        .write_raw(values)
}

/// The items of a list given as text: `a,b`, `[a, b]` or one value.
fn list_items(text: &str) -> Vec<&str> {
    let t = text.trim();
    let t = t
        .strip_prefix('[')
        .and_then(|t| t.strip_suffix(']'))
        .unwrap_or(t);
    t.split(',').map(str::trim).collect()
}

/// A numeric attribute as a list (a scalar is a list of one); None if
/// absent. `what` names the expected kind in the error ("integers").
pub fn read_list_attr<T>(
    loc: &hdf5::Location,
    name: &str,
    what: &str,
) -> Result<Option<Vec<T>>, String>
where
    T: hdf5::H5Type + std::str::FromStr,
{
    let Ok(a) = loc.attr(name) else {
        return Ok(None);
    };
    if let Ok(text) = a.read_scalar::<VarLenUnicode>() {
        let text = text.as_str();
        return list_items(text)
            .iter()
            .map(|s| s.parse::<T>())
            .collect::<Result<Vec<T>, _>>()
            .map(Some)
            .map_err(|_| format!("attribute {name} = {text:?}: expected {what}"));
    }
    a.read_raw::<T>()
        .map(Some)
        .map_err(|e| format!("attribute {name}: expected {what} ({e})"))
}

/// A numeric scalar attribute (or a list of one); None if absent.
pub fn read_number_attr<T>(
    loc: &hdf5::Location,
    name: &str,
    what: &str,
) -> Result<Option<T>, String>
where
    T: hdf5::H5Type + std::str::FromStr + Copy,
{
    match read_list_attr::<T>(loc, name, what)? {
        None => Ok(None),
        Some(v) if v.len() == 1 => Ok(Some(v[0])),
        Some(v) => Err(format!(
            "attribute {name}: {} values, expected one ({what})",
            v.len()
        )),
    }
}

/// A typed attribute's value, for writers that gather theirs first.
#[derive(Debug, Clone, PartialEq)]
pub enum AttrValue {
    Str(String),
    F64(f64),
    U64(u64),
    F64s(Vec<f64>),
    U64s(Vec<u64>),
}

impl AttrValue {
    /// The value as text; a number is refused with the attribute named.
    pub fn text(&self, name: &str) -> Result<&str, String> {
        match self {
            AttrValue::Str(s) => Ok(s),
            _ => Err(format!("attribute {name}: expected text, got a number")),
        }
    }

    /// The value as a list of numbers of type `T`: a list, one number (a
    /// list of one), or text holding them (as in an older file). `what`
    /// names the expected kind in the error, as [`read_list_attr`]'s.
    pub fn list<T: std::str::FromStr>(&self, name: &str, what: &str) -> Result<Vec<T>, String> {
        let refuse = || format!("attribute {name} = {self}: expected {what}");
        let items: Vec<String> = match self {
            AttrValue::Str(s) => list_items(s).iter().map(|s| s.to_string()).collect(),
            AttrValue::F64(x) => vec![x.to_string()],
            AttrValue::U64(x) => vec![x.to_string()],
            AttrValue::F64s(v) => v.iter().map(f64::to_string).collect(),
            AttrValue::U64s(v) => v.iter().map(u64::to_string).collect(),
        };
        items
            .iter()
            .map(|s| s.parse::<T>().map_err(|_| refuse()))
            .collect()
    }

    /// The value as one number of type `T` (a list of one counts).
    pub fn number<T: std::str::FromStr>(&self, name: &str, what: &str) -> Result<T, String> {
        let mut v = self.list::<T>(name, what)?;
        match v.len() {
            1 => Ok(v.remove(0)),
            n => Err(format!(
                "attribute {name}: {n} values, expected one ({what})"
            )),
        }
    }
}

impl std::fmt::Display for AttrValue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            AttrValue::Str(s) => write!(f, "{s:?}"),
            AttrValue::F64(x) => write!(f, "{x}"),
            AttrValue::U64(x) => write!(f, "{x}"),
            AttrValue::F64s(v) => write!(f, "{v:?}"),
            AttrValue::U64s(v) => write!(f, "{v:?}"),
        }
    }
}

/// Writes `attrs` in the order of their names (as the project's files
/// have had them, so a file written again has the same bytes).
pub fn write_sorted_attrs(
    loc: &hdf5::Location,
    attrs: std::collections::BTreeMap<String, AttrValue>,
) -> hdf5::Result<()> {
    for (name, v) in attrs {
        match v {
            AttrValue::Str(s) => super::write_str_attr(loc, &name, &s)?,
            AttrValue::F64(x) => super::write_scalar_attr(loc, &name, x)?,
            AttrValue::U64(x) => super::write_scalar_attr(loc, &name, x)?,
            AttrValue::F64s(v) => write_list_attr(loc, &name, &v)?,
            AttrValue::U64s(v) => write_list_attr(loc, &name, &v)?,
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::h5io::{write_scalar_attr, write_str_attr};

    #[test]
    fn numbers_round_trip_with_their_types_and_text_is_parsed_or_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("n.h5");
        {
            let f = hdf5::File::create(&p).unwrap();
            write_list_attr(&f, "y_mean", &[7.02629661002014e-1f64]).unwrap();
            write_list_attr(&f, "outputs", &[0u64, 2]).unwrap();
            write_scalar_attr(&f, "skip", 0.0f64).unwrap();
            // As an older file or another tool has them.
            write_str_attr(&f, "y_offset", "0.7, 0.71").unwrap();
            write_str_attr(&f, "old_outputs", "[0, 2]").unwrap();
            write_str_attr(&f, "bad", "soon").unwrap();
        }
        let f = hdf5::File::open(&p).unwrap();
        use hdf5::types::{FloatSize, IntSize, TypeDescriptor as T};
        let dtype = |n: &str| f.attr(n).unwrap().dtype().unwrap().to_descriptor().unwrap();
        assert_eq!(dtype("y_mean"), T::Float(FloatSize::U8));
        assert_eq!(f.attr("y_mean").unwrap().shape(), vec![1]);
        assert_eq!(dtype("outputs"), T::Unsigned(IntSize::U8));
        let y = read_list_attr::<f64>(&f, "y_mean", "numbers").unwrap();
        assert_eq!(y.unwrap()[0].to_bits(), 7.02629661002014e-1f64.to_bits());
        let one = read_number_attr::<f64>(&f, "y_mean", "a number").unwrap();
        assert_eq!(one, Some(7.02629661002014e-1));
        let o = read_list_attr::<u64>(&f, "outputs", "integers").unwrap();
        assert_eq!(o, Some(vec![0, 2]));
        let o = read_list_attr::<u64>(&f, "old_outputs", "integers").unwrap();
        assert_eq!(o, Some(vec![0, 2]));
        let y = read_list_attr::<f64>(&f, "y_offset", "numbers").unwrap();
        assert_eq!(y, Some(vec![0.7, 0.71]));
        assert_eq!(
            read_number_attr::<f64>(&f, "skip", "a time").unwrap(),
            Some(0.0)
        );
        assert_eq!(read_number_attr::<f64>(&f, "absent", "x").unwrap(), None);
        let e = read_number_attr::<f64>(&f, "bad", "a time").unwrap_err();
        assert_eq!(e, r#"attribute bad = "soon": expected a time"#);
        let e = read_number_attr::<u64>(&f, "outputs", "an integer").unwrap_err();
        assert!(e.contains("2 values, expected one"), "{e}");
    }
}
