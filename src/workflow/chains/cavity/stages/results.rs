//! The identification stages' results as types: what summary.json holds
//! under `identification` / `pilot_identification`, and what the markdown
//! and later stages read back (summary.json's keys are sorted, so these
//! serialize to the same text as the objects they replaced).

use super::forcing_design::ForcingSummary;
use super::open::LinearitySummary;
use crate::workflow::pipelines::fit::{Figures, PeakKept};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::BTreeMap;

/// `{key: v}` as a summary fragment.
pub(crate) fn keyed<T: Serialize>(key: &str, v: T) -> serde_json::Result<Value> {
    serde_json::to_value(BTreeMap::from([(key, v)]))
}

/// An empty summary fragment (a stage that did not run).
pub(crate) fn nothing() -> Value {
    Value::Object(serde_json::Map::new())
}

/// `v` as the stage files are written: through a `Value`, whose keys are
/// sorted (serde_json without `preserve_order`), so that the text does not
/// depend on the order of the fields and reads as summary.json does.
pub(crate) fn sorted_pretty<T: Serialize>(v: &T) -> serde_json::Result<String> {
    serde_json::to_string_pretty(&serde_json::to_value(v)?)
}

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

/// One observer order tried: its large model's figure against the judging
/// estimate, or why it gave no model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub(crate) enum OrderTried {
    Fitted {
        observer_order: usize,
        median_magnitude_error: f64,
        relative_residual: f64,
    },
    Failed {
        observer_order: usize,
        error: String,
    },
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
    pub(crate) observer_orders_tried: Vec<OrderTried>,
    pub(crate) n_markov: usize,
    pub(crate) relative_residual: f64,
    pub(crate) fit_vs_spectral: FitVsSpectral,
    /// The models against the held-out record's estimate.
    pub(crate) validation: Option<Figures>,
    pub(crate) design_model_poles: Vec<Pole>,
    /// The sensor's mean over the fitted record (the model's operating point).
    pub(crate) y_mean: f64,
}

/// An identification as summary.json holds it: with `refine`, stage 4's
/// (`pilot_identification`) adds the pilot regulator, and stage 5's
/// (`identification`) the pilot regulator's loop, the forcing design and
/// the linearity check in that loop.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct IdentificationEntry {
    #[serde(flatten)]
    pub(crate) id: Identification,
    #[serde(rename = "loop", skip_serializing_if = "Option::is_none")]
    pub(crate) loop_name: Option<&'static str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(crate) forcing_design: Option<ForcingSummary>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(crate) linearity: Option<LinearitySummary>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(crate) pilot_regulator: Option<PilotRegulator>,
}

impl From<Identification> for IdentificationEntry {
    fn from(id: Identification) -> Self {
        IdentificationEntry {
            id,
            loop_name: None,
            forcing_design: None,
            linearity: None,
            pilot_regulator: None,
        }
    }
}

/// The pilot regulator of stage 4 with `refine`.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct PilotRegulator {
    pub(crate) file: String,
    pub(crate) closed_loop_spectral_radius: f64,
}

#[cfg(test)]
mod tests {
    use super::super::open::{LinearitySummary, LinearityTry};
    use super::*;
    use crate::workflow::pipelines::fit::EstimateFigures;

    fn figures() -> Figures {
        Figures {
            estimate: EstimateFigures {
                band: [0.25, 1.2],
                resolution: 0.02,
                segment_samples: 128,
                segments: 7,
                n_frequencies: 40,
                median_coherence_y: 0.8,
                median_coherence_u: None,
                min_coherence: 0.5,
                fraction_coherent: 0.6,
                coherence_caveat: None,
            },
            models: BTreeMap::new(),
        }
    }

    fn identification() -> Identification {
        Identification {
            orders: [20, 12],
            method: "ocid".into(),
            hankel_singular_values: vec![1.0, 0.5],
            hinf_bound: BTreeMap::from([("12".to_string(), 0.5), ("20".to_string(), 0.3)]),
            record_t: 200.0,
            skip_t: 0.0,
            forcing_std: 0.016,
            forcing_band: Some([0.02, 1.0]),
            forcing_floor: 0.0,
            observer_order: 80,
            observer_orders_tried: vec![
                OrderTried::Failed {
                    observer_order: 40,
                    error: "ERA failed".into(),
                },
                OrderTried::Fitted {
                    observer_order: 80,
                    median_magnitude_error: 0.2,
                    relative_residual: 0.03,
                },
            ],
            n_markov: 200,
            relative_residual: 0.03,
            fit_vs_spectral: FitVsSpectral {
                figures: figures(),
                peaks: Vec::new(),
                band_limited: BandLimited {
                    figures: figures(),
                    peaks: Vec::new(),
                    band_st: [0.3, 1.1],
                    file: "model-12-band.h5".into(),
                    validation: None,
                },
            },
            validation: None,
            design_model_poles: vec![Pole {
                st: 0.67,
                growth_rate: 0.01,
            }],
            y_mean: 0.714,
        }
    }

    /// The entry is the identification's object, with the refined stage's
    /// keys added where they are given (as the object they replaced was
    /// extended key by key), and nothing else.
    #[test]
    fn an_entry_is_its_identification_plus_the_keys_given() {
        let id = identification();
        let plain = serde_json::to_value(&id).unwrap();
        assert_eq!(
            serde_json::to_value(IdentificationEntry::from(id.clone())).unwrap(),
            plain
        );
        let tried = vec![LinearityTry {
            forcing_std: 0.016,
            additivity_err: 0.07,
            homogeneity_err: 0.074,
        }];
        let lin = LinearitySummary {
            additivity_err: 0.07,
            homogeneity_err: 0.074,
            forcing_std: 0.016,
            scale: 2.0,
            tolerance: 0.1,
            record_t: 40.0,
            tried,
            loop_name: Some("pilot regulator"),
        };
        let entry = IdentificationEntry {
            loop_name: Some("pilot regulator"),
            linearity: Some(lin),
            pilot_regulator: Some(PilotRegulator {
                file: "pilot-lqg-12.h5".into(),
                closed_loop_spectral_radius: 0.97,
            }),
            ..IdentificationEntry::from(id)
        };
        let mut v = serde_json::to_value(&entry).unwrap();
        let o = v.as_object_mut().unwrap();
        assert_eq!(o.remove("loop").unwrap(), "pilot regulator");
        let lin = o.remove("linearity").unwrap();
        assert_eq!(lin["loop"], "pilot regulator", "{lin}");
        assert_eq!(lin["tried"][0]["homogeneity_err"], 0.074, "{lin}");
        let pilot = o.remove("pilot_regulator").unwrap();
        assert_eq!(pilot["file"], "pilot-lqg-12.h5", "{pilot}");
        assert_eq!(v, plain);
        // The tried orders: an error row has no figures, a fitted one no error.
        let tried = &plain["observer_orders_tried"];
        assert_eq!(
            tried[0],
            serde_json::json!({"observer_order": 40, "error": "ERA failed"})
        );
        assert!(tried[1].get("error").is_none(), "{tried}");
        assert_eq!(tried[1]["median_magnitude_error"], 0.2, "{tried}");
    }
}
