//! The envelope stages' results as types: what `envelope_models.json` and
//! `envelope_family.json` hold (written and read back by the later stages
//! through serde, not by key), and the rows of the map and the DNS check.

use crate::workflow::pipelines::fit::Figures;
use anyhow::{Context, Result};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A file of DIR read as `T`; the error names the file and the stage that
/// writes it.
pub(crate) fn read_as<T: DeserializeOwned>(dir: &Path, name: &str) -> Result<T> {
    let p = dir.join(name);
    let text = std::fs::read_to_string(&p)
        .with_context(|| format!("cannot read {} (run the stage that writes it)", p.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}: not what was expected", p.display()))
}

/// `envelope_models.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct ModelsFile {
    pub(crate) machs: Vec<f64>,
    pub(crate) models: Vec<ModelRow>,
}

/// One grid Mach number of stage `envelope_models`: its holder, and its
/// model or why there is none.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct ModelRow {
    pub(crate) mach: f64,
    /// The regulator file that holds the flow (none: none does).
    pub(crate) held_by: Option<String>,
    pub(crate) hold_evidence: HoldEvidence,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(crate) error: Option<String>,
    #[serde(flatten)]
    pub(crate) fit: Option<MachFit>,
}

/// How each regulator tried did at a Mach number.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct HoldEvidence {
    pub(crate) loop_shaping: Held,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(crate) lqg: Option<Held>,
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub(crate) struct Held {
    pub(crate) stable: bool,
    pub(crate) final_rms_over_noise_std: f64,
}

/// The models identified at one Mach number and how they compare.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct MachFit {
    pub(crate) method: String,
    pub(crate) relative_residual: f64,
    pub(crate) held_out_relative_residual: f64,
    pub(crate) record_t: f64,
    pub(crate) skip_t: f64,
    pub(crate) forcing_std: f64,
    pub(crate) model_file: String,
    pub(crate) large_model_file: String,
    pub(crate) held_out_model_file: String,
    pub(crate) fig5: Fig5,
    pub(crate) unstable_modes: Vec<Mode>,
    pub(crate) dns_growth: Vec<ToneGrowth>,
    pub(crate) uncertainty_nu_gap: f64,
    pub(crate) uncertainty_winding_condition: bool,
}

/// The Fig. 5 figures of both models on both records.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct Fig5 {
    pub(crate) identification: FiguresOr,
    pub(crate) held_out: FiguresOr,
}

/// Figures, or why a record gave none.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(untagged)]
pub(crate) enum FiguresOr {
    Figures(Figures),
    Error { error: String },
}

impl FiguresOr {
    pub(crate) fn figures(&self) -> Option<&Figures> {
        match self {
            FiguresOr::Figures(f) => Some(f),
            FiguresOr::Error { .. } => None,
        }
    }
}

/// An unstable pole of a model: frequency (a_inf/D), St, growth rate.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub(crate) struct Mode {
    pub(crate) freq: f64,
    pub(crate) st: f64,
    pub(crate) growth_rate: f64,
}

/// An unstable mode's tone in the DNS against the model's pole.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct ToneGrowth {
    pub(crate) st: f64,
    pub(crate) freq: f64,
    pub(crate) model_growth_rate: f64,
    /// After the release where it has one, else from rest.
    pub(crate) dns_growth_rate: Option<f64>,
    pub(crate) after_release: Option<Rate>,
    pub(crate) from_rest: Option<Rate>,
}

/// A tone's fitted growth (`growth::tone_growth`), its span in the record.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct Rate {
    pub(crate) rate: f64,
    pub(crate) r2: f64,
    pub(crate) span: [f64; 2],
    pub(crate) saturated_amplitude: Option<f64>,
}

/// `envelope_family.json`'s regulators, as stage `envelope_dns` reads them.
#[derive(Debug, Clone, Deserialize)]
pub(crate) struct FamilyFile {
    pub(crate) regulators: Vec<FamilyRegulator>,
}

#[derive(Debug, Clone, Deserialize)]
pub(crate) struct FamilyRegulator {
    pub(crate) file: String,
    pub(crate) design_mach: f64,
    #[serde(default)]
    pub(crate) certified_machs: Vec<f64>,
    #[serde(default)]
    pub(crate) claims: Vec<f64>,
}

/// The measured uncertainty at one point (stage `envelope_map`).
#[derive(Debug, Clone, Serialize)]
pub(crate) struct Uncertainty {
    pub(crate) mach: f64,
    pub(crate) nu_gap: f64,
    pub(crate) weighted_nu_gap: f64,
    pub(crate) winding_condition: bool,
    pub(crate) weighted_winding_condition: bool,
    pub(crate) unstable_poles: usize,
}

/// A chain regulator's margin with every point's model (stage `envelope_map`).
#[derive(Debug, Clone, Serialize)]
pub(crate) struct ChainMargins {
    pub(crate) regulator: String,
    pub(crate) by_mach: Vec<MarginAt>,
}

#[derive(Debug, Clone, Serialize)]
pub(crate) struct MarginAt {
    pub(crate) mach: f64,
    pub(crate) b: f64,
    pub(crate) closed_loop_spectral_radius: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A row without a model (no holder, or a failed identification) and
    /// one with a model both read back as they were written: the flattened
    /// model is there exactly when it was.
    #[test]
    fn model_rows_read_back_with_and_without_a_model() {
        let ev = HoldEvidence {
            loop_shaping: Held {
                stable: false,
                final_rms_over_noise_std: 40.0,
            },
            lqg: None,
        };
        let none = ModelRow {
            mach: 0.8,
            held_by: None,
            hold_evidence: ev.clone(),
            error: Some("no regulator holds it".into()),
            fit: None,
        };
        let fit = MachFit {
            method: "ocid".into(),
            relative_residual: 0.05,
            held_out_relative_residual: 0.06,
            record_t: 300.0,
            skip_t: 20.0,
            forcing_std: 0.03,
            model_file: "m.h5".into(),
            large_model_file: "l.h5".into(),
            held_out_model_file: "h.h5".into(),
            fig5: Fig5 {
                identification: FiguresOr::Error {
                    error: "short".into(),
                },
                held_out: FiguresOr::Error {
                    error: "short".into(),
                },
            },
            unstable_modes: vec![Mode {
                freq: 0.2,
                st: 0.67,
                growth_rate: 0.01,
            }],
            dns_growth: Vec::new(),
            uncertainty_nu_gap: 0.1,
            uncertainty_winding_condition: true,
        };
        let some = ModelRow {
            mach: 0.6,
            held_by: Some("robust.h5".into()),
            hold_evidence: ev,
            error: None,
            fit: Some(fit),
        };
        let text = serde_json::to_string(&ModelsFile {
            machs: vec![0.6, 0.8],
            models: vec![some, none],
        })
        .unwrap();
        assert!(!text.contains("\"fit\""), "flattened: {text}");
        let back: ModelsFile = serde_json::from_str(&text).unwrap();
        let f = back.models[0]
            .fit
            .as_ref()
            .expect("the model row has its model");
        assert_eq!((f.model_file.as_str(), f.unstable_modes.len()), ("m.h5", 1));
        assert!(f.fig5.held_out.figures().is_none());
        assert!(back.models[1].fit.is_none(), "{text}");
        assert_eq!(
            back.models[1].error.as_deref(),
            Some("no regulator holds it")
        );
    }
}
