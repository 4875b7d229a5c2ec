//! A record's root attributes ([`RecordMeta`]): the numbers as numbers,
//! the strings every reader looks at by name, each dataset's `units`, and
//! any other string attribute carried through as given.

use crate::error::{ControlError, Result};
use crate::h5io::{self, AttrValue, H5Reader};
use std::collections::BTreeMap;

/// The attribute name of a dataset's units.
const UNITS: &str = "units";

/// The root attributes of a record (`probes.h5`, a chain's record, a lab
/// file), each under its own name with its own type; all optional.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct RecordMeta {
    /// `units`: what time, y and u are.
    pub units: Option<String>,
    /// `case`: the TOML text of the case the record came from.
    pub case: Option<String>,
    /// `program`: "cavity <version>".
    pub program: Option<String>,
    /// `status`: "running", "complete", "interrupted at step N", "failed: ...".
    pub status: Option<String>,
    /// `measurement_noise_variance` (f64): the loop's sensor-noise variance.
    pub measurement_noise_variance: Option<f64>,
    /// `measurement_noise_seed` (u64): its seed.
    pub measurement_noise_seed: Option<u64>,
    /// `initial_time` (f64): the time of the state a branch started from.
    pub initial_time: Option<f64>,
    /// Each signal's (`time`, `y`, `u`, `uw`, `uf`) dataset `units`.
    pub dataset_units: BTreeMap<String, String>,
    /// Further string attributes, carried through as given.
    pub extra: BTreeMap<String, String>,
}

/// The attributes with a field of their own.
const KNOWN: [&str; 8] = [
    "kind",
    "units",
    "case",
    "program",
    "status",
    "measurement_noise_variance",
    "measurement_noise_seed",
    "initial_time",
];

impl RecordMeta {
    /// Writes the root attributes that are set (`kind` is the writer's;
    /// the datasets' units are written with the datasets).
    pub fn write(&self, loc: &hdf5::Location) -> hdf5::Result<()> {
        for (name, v) in [
            ("units", &self.units),
            ("case", &self.case),
            ("program", &self.program),
            ("status", &self.status),
        ] {
            if let Some(v) = v {
                h5io::write_str_attr(loc, name, v)?;
            }
        }
        for (name, v) in [
            (
                "measurement_noise_variance",
                self.measurement_noise_variance,
            ),
            ("initial_time", self.initial_time),
        ] {
            if let Some(v) = v {
                h5io::write_scalar_attr(loc, name, v)?;
            }
        }
        if let Some(s) = self.measurement_noise_seed {
            h5io::write_scalar_attr(loc, "measurement_noise_seed", s)?;
        }
        for (k, v) in &self.extra {
            if !KNOWN.contains(&k.as_str()) {
                h5io::write_str_attr(loc, k, v)?;
            }
        }
        Ok(())
    }

    /// Reads the root attributes (not the datasets' units); a number
    /// stored as text (an older file's) is parsed, one that is not a
    /// number is refused with the attribute named.
    pub fn read(r: &H5Reader) -> Result<Self> {
        let f = r.file();
        let err = |e: String| ControlError::file(r.path(), e);
        let mut extra = r.str_attrs();
        let mut take = |name: &str| extra.remove(name);
        let meta = RecordMeta {
            units: take("units"),
            case: take("case"),
            program: take("program"),
            status: take("status"),
            measurement_noise_variance: h5io::read_number_attr(
                f,
                "measurement_noise_variance",
                "a variance",
            )
            .map_err(err)?,
            measurement_noise_seed: h5io::read_number_attr(
                f,
                "measurement_noise_seed",
                "a seed (an integer >= 0)",
            )
            .map_err(err)?,
            initial_time: h5io::read_number_attr(f, "initial_time", "a time").map_err(err)?,
            dataset_units: BTreeMap::new(),
            extra: BTreeMap::new(),
        };
        extra.retain(|k, _| !KNOWN.contains(&k.as_str()));
        Ok(RecordMeta { extra, ..meta })
    }

    /// The attributes that are set, by name, each with the type the file
    /// stores it with, the extras, and each dataset's units as
    /// `NAME/units` (the attribute `units` of dataset NAME).
    pub fn to_attrs(&self) -> BTreeMap<String, AttrValue> {
        let mut attrs: BTreeMap<String, AttrValue> = self
            .extra
            .iter()
            .filter(|(k, _)| !KNOWN.contains(&k.as_str()))
            .map(|(k, v)| (k.clone(), AttrValue::Str(v.clone())))
            .collect();
        for (name, v) in [
            ("units", &self.units),
            ("case", &self.case),
            ("program", &self.program),
            ("status", &self.status),
        ] {
            if let Some(v) = v {
                attrs.insert(name.into(), AttrValue::Str(v.clone()));
            }
        }
        for (name, v) in [
            (
                "measurement_noise_variance",
                self.measurement_noise_variance,
            ),
            ("initial_time", self.initial_time),
        ] {
            if let Some(v) = v {
                attrs.insert(name.into(), AttrValue::F64(v));
            }
        }
        if let Some(s) = self.measurement_noise_seed {
            attrs.insert("measurement_noise_seed".into(), AttrValue::U64(s));
        }
        for (k, v) in &self.dataset_units {
            attrs.insert(format!("{k}/{UNITS}"), AttrValue::Str(v.clone()));
        }
        attrs
    }

    /// The metadata of `attrs` as [`RecordMeta::to_attrs`] names them: each
    /// named attribute with its type (a number given as text parsed as a
    /// file's is), `NAME/units` a dataset's units, any other attribute text
    /// kept as an extra (`kind` is the writer's).
    pub fn from_attrs(attrs: &BTreeMap<String, AttrValue>) -> std::result::Result<Self, String> {
        let text = |name: &str| {
            attrs
                .get(name)
                .map(|v| v.text(name).map(str::to_string))
                .transpose()
        };
        let number = |name: &str, what: &str| {
            attrs
                .get(name)
                .map(|v| v.number::<f64>(name, what))
                .transpose()
        };
        let mut meta = RecordMeta {
            units: text("units")?,
            case: text("case")?,
            program: text("program")?,
            status: text("status")?,
            measurement_noise_variance: number("measurement_noise_variance", "a variance")?,
            measurement_noise_seed: attrs
                .get("measurement_noise_seed")
                .map(|v| v.number::<u64>("measurement_noise_seed", "a seed (an integer >= 0)"))
                .transpose()?,
            initial_time: number("initial_time", "a time")?,
            ..RecordMeta::default()
        };
        for (k, v) in attrs {
            if KNOWN.contains(&k.as_str()) {
                continue;
            }
            let value = v.text(k)?.to_string();
            match k.strip_suffix(&format!("/{UNITS}")) {
                Some(dataset) => meta.dataset_units.insert(dataset.to_string(), value),
                None => meta.extra.insert(k.clone(), value),
            };
        }
        Ok(meta)
    }

    /// An extra string attribute, or a named one (`units`, `case`,
    /// `program`, `status`), by name.
    pub fn text(&self, name: &str) -> Option<&str> {
        match name {
            "units" => self.units.as_deref(),
            "case" => self.case.as_deref(),
            "program" => self.program.as_deref(),
            "status" => self.status.as_deref(),
            _ => self.extra.get(name).map(String::as_str),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn attrs_map_round_trips_with_dataset_units_and_extras() {
        let meta = RecordMeta {
            units: Some("Pa, V, s".into()),
            status: Some("complete".into()),
            measurement_noise_variance: Some(7.5e-9),
            measurement_noise_seed: Some(u64::MAX),
            initial_time: Some(100.0),
            dataset_units: [("y".to_string(), "Pa".to_string())].into(),
            extra: [("kernels".to_string(), "avx512".to_string())].into(),
            ..RecordMeta::default()
        };
        let attrs = meta.to_attrs();
        assert_eq!(attrs["y/units"], AttrValue::Str("Pa".into()));
        assert_eq!(attrs["measurement_noise_seed"], AttrValue::U64(u64::MAX));
        assert_eq!(attrs["initial_time"], AttrValue::F64(100.0));
        assert_eq!(RecordMeta::from_attrs(&attrs).unwrap(), meta);
        let mut bad = attrs.clone();
        bad.insert("measurement_noise_seed".into(), AttrValue::F64(-1.0));
        let e = RecordMeta::from_attrs(&bad).unwrap_err();
        assert!(
            e.contains("measurement_noise_seed") && e.contains("a seed"),
            "{e}"
        );
    }
}
