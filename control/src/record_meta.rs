//! A record's root attributes ([`RecordMeta`]): the numbers as numbers,
//! the strings every reader looks at by name, each dataset's `units`, and
//! any other string attribute carried through as given.

use crate::error::{ControlError, Result};
use crate::h5io::{self, H5Reader};
use std::collections::BTreeMap;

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
