//! Record -> model: OKID (open loop) or OCID (closed loop, the indirect or
//! the direct route) for the plant's Markov parameters, ERA for a balanced
//! model with its Hankel singular values and H-infinity error bound, and
//! the model file. `cavity identify` and both chains call these.

use anyhow::{Context, Result};
use cavity_control::era::{EraOptions, EraResult, Order, era};
use cavity_control::model_io::ModelFile;
use cavity_control::okid::{OkidOptions, ocid, ocid_indirect, okid};
use cavity_control::{StateSpace, TimeSeries};
use ndarray::Array3;
use std::collections::BTreeMap;
use std::path::Path;

/// How the plant's Markov parameters come out of a record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Route {
    /// Open loop: y on u.
    Okid,
    /// Closed loop, identified from the forcing uw and deconvolved
    /// (robust with a high-gain stabilizer).
    OcidIndirect,
    /// Closed loop, y regressed on the measured u.
    OcidDirect,
}

impl Route {
    /// "okid" or "ocid" (the model file's `method`).
    pub fn method(self) -> &'static str {
        match self {
            Route::Okid => "okid",
            _ => "ocid",
        }
    }

    /// The closed-loop route by its name ("direct"; anything else: indirect).
    pub fn ocid(name: &str) -> Route {
        if name == "direct" {
            Route::OcidDirect
        } else {
            Route::OcidIndirect
        }
    }
}

/// The options of the Markov-parameter step (the mean is always removed).
#[derive(Debug, Clone, Copy)]
pub struct IdentifyOptions {
    /// Observer order p (horizon of the observer Markov parameters).
    pub observer_order: usize,
    /// Number of Markov parameters K.
    pub n_markov: usize,
    pub route: Route,
}

/// The plant's Markov parameters from a record.
#[derive(Debug, Clone)]
pub struct Markov {
    pub markov: Array3<f64>,
    pub relative_residual: f64,
    /// "okid" or "ocid".
    pub method: &'static str,
    /// The controller's Markov parameters (OCID only).
    pub controller_markov: Option<Array3<f64>>,
}

/// Largest |value| the regressions take: they square the data, and beyond
/// 1e150 the squares overflow (a diverged loop's record reached 1e294 and
/// OCID failed with "SVD did not converge").
const LARGEST_SAMPLE: f64 = 1e150;

/// OKID or OCID on the record, as `opt.route` says.
pub fn markov(ts: &TimeSeries, opt: &IdentifyOptions) -> Result<Markov> {
    let mut chans = vec![("y", &ts.y), ("u", &ts.u)];
    chans.extend(ts.uw.as_ref().map(|a| ("uw", a)));
    chans.extend(ts.uf.as_ref().map(|a| ("uf", a)));
    for (name, a) in chans {
        if let Some((row, v)) = a
            .rows()
            .into_iter()
            .enumerate()
            .find_map(|(i, r)| r.iter().find(|v| v.abs() > LARGEST_SAMPLE).map(|v| (i, *v)))
        {
            anyhow::bail!(
                "{name} reaches {v:.3e} at row {row}: the recorded loop diverged (or the units are \
                 wrong); identification needs |values| below {LARGEST_SAMPLE:e}"
            );
        }
    }
    let o = OkidOptions {
        observer_order: opt.observer_order,
        n_markov: opt.n_markov,
        remove_mean: true,
    };
    if opt.route == Route::Okid {
        let r = okid(&ts.u, &ts.y, &o)?;
        return Ok(Markov {
            markov: r.markov,
            relative_residual: r.relative_residual,
            method: "okid",
            controller_markov: None,
        });
    }
    let uw = ts.uw.as_ref().context("closed-loop record without uw")?;
    let uf = ts.uf.as_ref().context("closed-loop record without uf")?;
    let r = if opt.route == Route::OcidDirect {
        ocid(&ts.y, uw, uf, &o)?
    } else {
        ocid_indirect(&ts.y, uw, uf, &o)?
    };
    Ok(Markov {
        markov: r.plant.markov,
        relative_residual: r.plant.relative_residual,
        method: "ocid",
        controller_markov: Some(r.controller_markov),
    })
}

/// A model's poles z with Im z >= 0 as continuous-time eigenvalues
/// s = ln(z) / dt: (frequency in cycles per time unit, growth rate per
/// time unit).
pub fn continuous_poles(sys: &StateSpace, dt: f64) -> Result<Vec<(f64, f64)>> {
    Ok(sys
        .poles()?
        .iter()
        .filter(|z| z.im >= 0.0)
        .map(|z| {
            let s = z.ln() / dt;
            (s.im / std::f64::consts::TAU, s.re)
        })
        .collect())
}

/// ERA on the Markov parameters: the balanced model of the given order,
/// its Hankel singular values and H-infinity error bound.
pub fn model(markov: &Array3<f64>, dt: f64, order: Order) -> Result<EraResult> {
    Ok(era(
        markov,
        dt,
        &EraOptions {
            block_rows: None,
            block_cols: None,
            order,
        },
    )?)
}

/// The attributes every model file has: how it was identified and from what.
pub fn model_attrs(
    method: &str,
    source: &str,
    observer_order: usize,
    r: &EraResult,
) -> BTreeMap<String, String> {
    let mut attrs = BTreeMap::new();
    attrs.insert("method".to_string(), method.to_string());
    attrs.insert("source".to_string(), source.to_string());
    attrs.insert("observer_order".to_string(), observer_order.to_string());
    attrs.insert("hinf_bound".to_string(), format!("{:e}", r.hinf_bound));
    attrs
}

/// Writes the model file: the ERA model, its Hankel singular values, the
/// Markov parameters it came from and `attrs`.
pub fn write_model(
    path: &Path,
    r: &EraResult,
    markov: &Array3<f64>,
    attrs: BTreeMap<String, String>,
) -> Result<()> {
    ModelFile {
        sys: r.sys.clone(),
        hankel_singular_values: r.hankel_singular_values.clone(),
        markov: markov.clone(),
        attrs,
    }
    .write(path)?;
    Ok(())
}
