//! The envelope stages: where the regulators hold across the Mach range. Models
//! identified at every Mach number of a grid in the loop of a regulator that
//! holds it (`models`), the nu-gap map and the margins of every regulator
//! with every model (`map`), a certified family of loop-shaping regulators
//! designed from the models alone (`family`), and each family regulator run
//! in the DNS at every grid Mach number it claims (`check`).
//!
//! The models are actuator + flow (identified in the actuated loop, as
//! stage `nu_gap`'s): the plant every regulator of the chain was designed for, so
//! the family's designs take no actuator of their own.

mod check;
mod family;
mod map;
mod models;
mod results;

pub(crate) use check::envelope_dns;
pub(crate) use family::envelope_family;
pub(crate) use map::envelope_map;
pub(crate) use models::envelope_models;

use super::super::Chain;
use anyhow::{Context, Result, bail};
use serde_json::Value;
use std::path::Path;

/// What stage `models` hands to the later stages (in DIR).
pub(crate) const MODELS_JSON: &str = "envelope_models.json";
/// What stage `family` hands to `check` (in DIR).
pub(crate) const FAMILY_JSON: &str = "envelope_family.json";

/// The grid, sorted, without repeats (to 1e-9).
pub(crate) fn grid(ch: &Chain) -> Vec<f64> {
    let mut g = ch.s.envelope_machs.clone();
    g.sort_by(f64::total_cmp);
    g.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
    g
}

/// The default grid: 0.40 to 0.80 in steps of 0.05 (as (40 + 5 i) / 100, so
/// that the labels read M0.45, not M0.45000000000000007).
pub(crate) fn default_grid() -> Vec<f64> {
    (0..=8).map(|i| (40.0 + 5.0 * i as f64) / 100.0).collect()
}

/// The settings the envelope adds, checked before any run.
pub(crate) fn check_settings(s: &super::super::Settings, origin: &str) -> Result<()> {
    let bad: Vec<&str> = [
        (
            "envelope_machs",
            s.envelope
                && (s.envelope_machs.is_empty()
                    || s.envelope_machs
                        .iter()
                        .any(|m| !(m.is_finite() && *m > 0.0 && *m < 1.0))),
        ),
        (
            "envelope_t",
            s.envelope_t
                .is_some_and(|t| !(t.is_finite() && t > s.envelope_skip.unwrap_or(0.0))),
        ),
        (
            "envelope_skip",
            s.envelope_skip
                .is_some_and(|t| !(t.is_finite() && t >= 0.0)),
        ),
        ("envelope_order", s.envelope_order == Some(0)),
        (
            "envelope_gains",
            s.envelope
                && (s.envelope_gains.is_empty()
                    || s.envelope_gains
                        .iter()
                        .any(|g| !(g.is_finite() && *g > 0.0))),
        ),
        ("envelope_max_regulators", s.envelope_max_regulators == 0),
        (
            "envelope_release_t",
            s.envelope_release_t
                .is_some_and(|t| !(t.is_finite() && t > 0.0)),
        ),
    ]
    .iter()
    .filter(|(_, b)| *b)
    .map(|(k, _)| *k)
    .collect();
    if !bad.is_empty() {
        bail!(
            "{origin}: [reproduce]: bad value of {} (envelope_machs a non-empty list of Mach \
             numbers in (0, 1), envelope_t > envelope_skip >= 0, envelope_order >= 1, \
             envelope_gains a non-empty list of positive numbers, envelope_max_regulators >= 1, \
             envelope_release_t > 0)",
            bad.join(", ")
        );
    }
    Ok(())
}

/// The record length and the part left out of the fit: the final
/// identification's (stage `reidentification` with refine, else stage `identification`) unless set.
pub(crate) fn record_t(ch: &Chain) -> (f64, f64) {
    let (t, skip) = if ch.s.refine {
        (ch.s.refine_t, ch.s.refine_skip)
    } else {
        (ch.s.id_t, ch.s.id_skip)
    };
    (
        ch.s.envelope_t.unwrap_or(t),
        ch.s.envelope_skip.unwrap_or(skip),
    )
}

/// How long the flow released from its holding regulator runs.
pub(crate) fn release_t(ch: &Chain) -> f64 {
    ch.s.envelope_release_t.unwrap_or(ch.s.open_t)
}

/// The small model's order: `envelope_order`, else stage `nu_gap`'s.
pub(crate) fn order(ch: &Chain) -> usize {
    ch.s.envelope_order.unwrap_or(ch.s.nugap_order)
}

pub(crate) fn write_json_file(dir: &Path, name: &str, v: &Value) -> Result<()> {
    cavity_control::h5io::write_text_atomic(&dir.join(name), &serde_json::to_string_pretty(v)?)?;
    Ok(())
}

/// The stage `robust` weight at its chosen gain (summary.json's robust.design),
/// as text and as a system at the chain's dt.
pub(crate) fn stage10_weight(ch: &Chain, dir: &Path) -> Result<(f64, String)> {
    #[derive(serde::Deserialize)]
    struct Summary {
        robust: Robust,
    }
    #[derive(serde::Deserialize)]
    struct Robust {
        design: Design,
    }
    #[derive(serde::Deserialize)]
    struct Design {
        weight_gain: f64,
    }
    let s: Summary = results::read_as(dir, "summary.json").context(
        "summary.json has no robust.design.weight_gain (stage `robust` with robust = true)",
    )?;
    Ok((
        s.robust.design.weight_gain,
        ch.s.robust_weight.as_str().to_string(),
    ))
}

/// A short "not run" result when `envelope = false`.
pub(crate) fn not_run() -> crate::workflow::chains::StageResult {
    crate::workflow::chains::StageResult {
        summary: super::results::nothing(),
        markdown: "Not run: `envelope = false` in `[reproduce]`.".into(),
        files: Vec::new(),
    }
}
