//! Columns and slices of an input-output record (`TimeSeries`).

use anyhow::{Result, bail};
use cavity_control::TimeSeries;

/// Whether a feedback acted on the record: `uf` present and not all zero
/// (a closed-loop layout with the controller off is open loop).
pub fn has_feedback(ts: &TimeSeries) -> bool {
    ts.uf
        .as_ref()
        .is_some_and(|uf| uf.iter().any(|v| *v != 0.0))
}

/// The first row at or after time T of `--skip T` (None: 0) of a record
/// of `n` rows at `dt`; T must be a finite time >= 0. "At" to round-off: a
/// T that is a whole number of samples (20 at dt = 0.1, where 20 / dt
/// may come out a hair above 200) skips that many.
pub fn first_row(skip: Option<f64>, dt: f64, n: usize) -> Result<usize> {
    Ok(match skip {
        None => 0,
        Some(t) if !(t >= 0.0 && t.is_finite()) => bail!("--skip {t}: expected a time >= 0"),
        Some(t) => {
            let k = (t / dt - 1e-6).ceil().max(0.0);
            if k >= n as f64 {
                bail!(
                    "--skip {t}: the record is {} long ({n} samples at dt = {}); nothing \
                     would be left",
                    cavity_control::sampling::round_sig(n as f64 * dt, 9),
                    cavity_control::sampling::round_sig(dt, 9)
                );
            }
            k as usize
        }
    })
}

/// Column 0 of `y`, `u`, `uw` or `uf` ("uf" for any other name; an absent
/// `uw`/`uf` gives an empty vector).
pub fn col(ts: &TimeSeries, name: &str) -> Vec<f64> {
    match name {
        "y" => ts.y.column(0).to_vec(),
        "u" => ts.u.column(0).to_vec(),
        "uw" => ts
            .uw
            .as_ref()
            .map(|a| a.column(0).to_vec())
            .unwrap_or_default(),
        _ => ts
            .uf
            .as_ref()
            .map(|a| a.column(0).to_vec())
            .unwrap_or_default(),
    }
}

/// The rows from `first` on and the output columns `cols` of a record (the
/// part `cavity identify` fits), with the record's attributes.
pub fn slice(ts: &TimeSeries, first: usize, cols: &[usize]) -> TimeSeries {
    use ndarray::{Axis, s};
    let rows = |a: &ndarray::Array2<f64>| a.slice(s![first.., ..]).to_owned();
    // Contiguous columns as a range: the copy [`sensor_rows`] makes.
    let contiguous = cols.windows(2).all(|w| w[1] == w[0] + 1);
    let y = match (contiguous, cols.first()) {
        (true, Some(&c0)) => ts.y.slice(s![first.., c0..c0 + cols.len()]).to_owned(),
        _ => rows(&ts.y).select(Axis(1), cols),
    };
    TimeSeries {
        dt: ts.dt,
        time: ts.time.slice(s![first..]).to_owned(),
        y,
        u: rows(&ts.u),
        uw: ts.uw.as_ref().map(rows),
        uf: ts.uf.as_ref().map(rows),
        meta: ts.meta.clone(),
    }
}

/// The rows from `first` on with the sensor (output column 0) alone and no
/// attributes: the part a chain's identification fits. (A column range, not
/// [`slice`]'s selection: the copy's layout is the one the chains' models
/// were identified from, bit for bit.)
pub fn sensor_rows(ts: &TimeSeries, first: usize) -> TimeSeries {
    use ndarray::s;
    let rows = |a: &ndarray::Array2<f64>| a.slice(s![first.., ..]).to_owned();
    TimeSeries {
        dt: ts.dt,
        time: ts.time.slice(s![first..]).to_owned(),
        y: ts.y.slice(s![first.., 0..1]).to_owned(),
        u: rows(&ts.u),
        uw: ts.uw.as_ref().map(rows),
        uf: ts.uf.as_ref().map(rows),
        meta: Default::default(),
    }
}

/// A number from the record's embedded case TOML, e.g. ("flow", "mach").
pub fn case_number(ts: &TimeSeries, table: &str, key: &str) -> Option<f64> {
    let text = ts.meta.case.as_ref()?;
    // The text may start with an override comment; TOML ignores it.
    let t: toml::Table = text.parse().ok()?;
    let v = t.get(table)?.get(key)?;
    v.as_float().or_else(|| v.as_integer().map(|i| i as f64))
}

#[cfg(test)]
mod tests {
    use super::first_row;

    #[test]
    fn skip_past_the_end_is_its_own_error() {
        assert_eq!(first_row(None, 0.1, 10).unwrap(), 0);
        assert_eq!(first_row(Some(0.35), 0.1, 10).unwrap(), 4);
        assert_eq!(first_row(Some(0.0), 0.1, 10).unwrap(), 0);
        // A whole number of samples skips that many, to round-off.
        assert_eq!(first_row(Some(0.3), 0.1, 10).unwrap(), 3);
        assert_eq!(first_row(Some(20.0), 0.1, 300).unwrap(), 200);
        assert_eq!(first_row(Some(0.3), 0.1 - 1e-15, 10).unwrap(), 3);
        // Issue 14: this gave "input channel u0 is zero".
        let e = first_row(Some(5.0), 0.1, 10).unwrap_err().to_string();
        assert_eq!(
            e,
            "--skip 5: the record is 1 long (10 samples at dt = 0.1); nothing would be left"
        );
        assert!(first_row(Some(-1.0), 0.1, 10).is_err());
    }
}
