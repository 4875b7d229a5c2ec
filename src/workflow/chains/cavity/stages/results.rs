//! The identification stages' results as types: what summary.json holds
//! under `identification` / `pilot_identification`, and what the markdown
//! and later stages read back (summary.json's keys are sorted, so these
//! serialize to the same text as the objects they replaced).

use crate::workflow::pipelines::fit::{Figures, PeakKept};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::BTreeMap;

/// A continuous-time pole of a model: St and growth rate per D/a_inf.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub(crate) struct Pole {
    pub(crate) st: f64,
    pub(crate) growth_rate: f64,
}

/// The band-limited balanced truncation of the large model, against the
/// identification record (and the held-out one).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct BandLimited {
    #[serde(flatten)]
    pub(crate) figures: Figures,
    pub(crate) peaks: Vec<PeakKept>,
    pub(crate) band_st: [f64; 2],
    pub(crate) file: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(crate) validation: Option<Figures>,
}

/// The models against the identification record's estimate (Fig. 5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct FitVsSpectral {
    #[serde(flatten)]
    pub(crate) figures: Figures,
    /// The small model's peaks against the large model's.
    pub(crate) peaks: Vec<PeakKept>,
    pub(crate) band_limited: BandLimited,
}

/// One identification: the record, the Markov step, ERA and the figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct Identification {
    /// [large, design].
    pub(crate) orders: [usize; 2],
    /// "okid" or "ocid".
    pub(crate) method: String,
    pub(crate) hankel_singular_values: Vec<f64>,
    /// The H-infinity error bound per order ("140": ...).
    pub(crate) hinf_bound: BTreeMap<String, f64>,
    pub(crate) record_t: f64,
    pub(crate) skip_t: f64,
    pub(crate) forcing_std: f64,
    pub(crate) forcing_band: Option<[f64; 2]>,
    pub(crate) forcing_floor: f64,
    pub(crate) observer_order: usize,
    /// Each candidate's figure or error.
    pub(crate) observer_orders_tried: Vec<Value>,
    pub(crate) n_markov: usize,
    pub(crate) relative_residual: f64,
    pub(crate) fit_vs_spectral: FitVsSpectral,
    /// The models against the held-out record's estimate.
    pub(crate) validation: Option<Figures>,
    pub(crate) design_model_poles: Vec<Pole>,
    /// The sensor's mean over the fitted record (the model's operating point).
    pub(crate) y_mean: f64,
}
