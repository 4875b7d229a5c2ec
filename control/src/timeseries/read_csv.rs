//! Reading a record from CSV.

use super::TimeSeries;
use crate::columns::{Col, Columns};
use crate::daq;
use crate::error::{ControlError, Result};
use crate::record_meta::RecordMeta;
use crate::sampling::{self, Sampling};
use ndarray::Array2;
use std::collections::BTreeMap;
use std::path::Path;

/// Signal name -> the indices of its columns.
type Picked = BTreeMap<&'static str, Vec<usize>>;

impl TimeSeries {
    /// A CSV record: lines starting with `#` are comments; the first other
    /// line is the header (with `--columns` it may be missing: a first line
    /// of numbers is data, and columns are chosen by index). Without
    /// `--columns` every column must be one of the project's (`time`, `y`,
    /// `u`, `uw`, `uf`, with channel numbers); with it, the other columns
    /// are left out.
    pub(super) fn read_csv_with(
        path: &Path,
        cols: Option<&Columns>,
        smp: &Sampling,
    ) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).map_err(|e| ControlError::file(path, e.to_string()))?;
        // Excel writes a byte-order mark before the header.
        let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
            .peekable();
        let (_, header) = *lines
            .peek()
            .ok_or_else(|| ControlError::file(path, "empty CSV file: expected a header row"))?;
        let fields: Vec<String> = header.split(',').map(|s| s.trim().to_string()).collect();
        let numeric = fields.iter().all(|f| f.parse::<f64>().is_ok());
        if !(numeric && cols.is_some()) {
            lines.next();
        }
        let names: Vec<String> = if numeric && cols.is_some() {
            (0..fields.len()).map(|i| i.to_string()).collect()
        } else {
            fields
        };
        let (time_col, picked) = match cols {
            Some(c) => chosen_columns(path, c, &names, smp)?,
            None => header_columns(path, &names)?,
        };
        let table = Table::parse(path, lines, names.len())?;
        let n = table.rows.len();
        let y = picked
            .get("y")
            .map(|c| table.gather(c))
            .ok_or_else(|| ControlError::file(path, "bad CSV header: no 'y' column"))?;
        let uw = picked.get("uw").map(|c| table.gather(c));
        let uf = picked.get("uf").map(|c| table.gather(c));
        let u = table.loop_input(path, &picked, uw.as_ref(), uf.as_ref())?;
        let time = match time_col {
            Some(i) => Some((0..n).map(|k| table.rows[k][i]).collect::<Vec<f64>>()),
            None if smp.dt.is_some() => None,
            None => {
                return Err(ControlError::file(path, "bad CSV header: no 'time' column"));
            }
        };
        let resolution = time_col.map_or(0.0, |i| {
            (0..n).map(|k| 0.5 * table.quanta[k][i]).fold(0.0, f64::max)
        });
        let axis = sampling::resolve_axis(time, None, n, smp, resolution, None)
            .map_err(|e| ControlError::file(path, e))?;
        TimeSeries::on_axis(path, axis, y, u, uw, uf, RecordMeta::default())
    }
}

/// The time column and the signals' columns that `--columns` chose among
/// the header's `names`, none used twice.
fn chosen_columns(
    path: &Path,
    c: &Columns,
    names: &[String],
    smp: &Sampling,
) -> Result<(Option<usize>, Picked)> {
    let idx = |col: &Col| -> Result<usize> {
        Columns::index(col, names).map_err(|e| ControlError::file(path, e))
    };
    let time_col = match &c.time {
        Some(t) => Some(idx(t)?),
        None if smp.dt.is_some() => None,
        None => {
            return Err(ControlError::file(
                path,
                "--columns: a CSV record needs time= (it has no dt attribute), or \
                 the sampling interval as --dt (or --fs)",
            ));
        }
    };
    let mut picked = Picked::new();
    for (sig, list) in [("y", &c.y), ("u", &c.u), ("uw", &c.uw), ("uf", &c.uf)] {
        if !list.is_empty() {
            picked.insert(sig, list.iter().map(&idx).collect::<Result<_>>()?);
        }
    }
    let used: Vec<(&str, Col)> = time_col
        .map(|i| ("time", i))
        .into_iter()
        .chain(picked.iter().flat_map(|(s, l)| l.iter().map(|&i| (*s, i))))
        .map(|(s, i)| (s, Col::Name(names[i].clone())))
        .collect();
    daq::distinct_columns(&used).map_err(|e| ControlError::file(path, e))?;
    Ok((time_col, picked))
}

/// The time column and the signals' columns of a header of the project's
/// own names (`time` or `t`, `y`, `u`, `uw`, `uf`, with channel numbers).
fn header_columns(path: &Path, names: &[String]) -> Result<(Option<usize>, Picked)> {
    let mut time_col = None;
    let mut picked = Picked::new();
    for (i, name) in names.iter().map(|n| n.to_ascii_lowercase()).enumerate() {
        if name == "time" || name == "t" {
            time_col = Some(i);
            continue;
        }
        let base = name.trim_end_matches(|c: char| c.is_ascii_digit());
        let sig = match base {
            "y" => "y",
            "u" => "u",
            "uw" => "uw",
            "uf" => "uf",
            _ => {
                return Err(ControlError::file(
                    path,
                    format!(
                        "bad CSV header: column {} is '{name}'; expected time, u (or \
                         uw, uf), y, with channel numbers for several channels (y0, \
                         y1, u0, ...), or map the columns with --columns",
                        i + 1
                    ),
                ));
            }
        };
        picked.entry(sig).or_default().push(i);
    }
    Ok((time_col, picked))
}

/// The CSV's data rows, and each value's printed quantum: the rounding the
/// checks allow for.
struct Table {
    rows: Vec<Vec<f64>>,
    quanta: Vec<Vec<f64>>,
}

impl Table {
    /// The numbered data `lines`, `width` values each, at least two.
    fn parse<'a>(
        path: &Path,
        lines: impl Iterator<Item = (usize, &'a str)>,
        width: usize,
    ) -> Result<Self> {
        let mut rows: Vec<Vec<f64>> = Vec::new();
        let mut quanta: Vec<Vec<f64>> = Vec::new();
        for (ln, line) in lines {
            quanta.push(line.split(',').map(sampling::printed_quantum).collect());
            let vals: std::result::Result<Vec<f64>, _> =
                line.split(',').map(|s| s.trim().parse::<f64>()).collect();
            let vals = vals.map_err(|e| {
                ControlError::file(path, format!("line {}: {e}: expected numbers", ln + 1))
            })?;
            if vals.len() != width {
                return Err(ControlError::file(
                    path,
                    format!(
                        "line {}: {} values but the header names {} columns",
                        ln + 1,
                        vals.len(),
                        width
                    ),
                ));
            }
            rows.push(vals);
        }
        if rows.len() < 2 {
            return Err(ControlError::file(
                path,
                "the CSV holds fewer than two samples",
            ));
        }
        Ok(Table { rows, quanta })
    }

    /// The columns `idx` side by side.
    fn gather(&self, idx: &[usize]) -> Array2<f64> {
        Array2::from_shape_fn((self.rows.len(), idx.len()), |(k, j)| self.rows[k][idx[j]])
    }

    /// The plant input: the u columns (settled against uw - uf to the
    /// printed rounding when those are given too), else uw - uf.
    fn loop_input(
        &self,
        path: &Path,
        picked: &Picked,
        uw: Option<&Array2<f64>>,
        uf: Option<&Array2<f64>>,
    ) -> Result<Array2<f64>> {
        match (picked.get("u"), uw, uf) {
            (Some(c), _, _) => {
                // Each printed value is off by up to half its quantum.
                let (iu, iw, jf) = (c, picked.get("uw"), picked.get("uf"));
                let slack = |k: usize, j: usize| {
                    let q = |cols: Option<&Vec<usize>>| cols.map_or(0.0, |c| self.quanta[k][c[j]]);
                    0.5 * (q(Some(iu)) + q(iw) + q(jf)) * (1.0 + 1e-9) + f64::MIN_POSITIVE
                };
                daq::settle_loop_input(self.gather(c), uw, uf, &slack)
                    .map_err(|e| ControlError::file(path, e))
            }
            (None, Some(uw), Some(uf)) if uw.dim() == uf.dim() => Ok(uw - uf),
            _ => Err(ControlError::file(
                path,
                "bad CSV header: no 'u' column (or 'uw' and 'uf' columns)",
            )),
        }
    }
}
