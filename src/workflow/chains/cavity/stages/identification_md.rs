//! The text of the identification stages (4 and 4b) in summary.md: the
//! record, OCID and ERA, the Fig. 5 figures of each model, the peaks the
//! small models keep, and the design model's poles.

use super::super::{Chain, SmallModel};
use super::model::Records;
use super::results::Identification;
use crate::workflow::pipelines::fit::{Figures, PeakKept};
use cavity_control::era::EraResult;
use std::collections::BTreeMap;

/// A figure as the tables print it ("-" for none).
fn f(v: Option<f64>) -> String {
    v.map_or("-".to_string(), |x| format!("{x:.3}"))
}

/// "St a (x dB) -> b (y dB); ...": each large-model peak and the small
/// model's nearest.
fn peaks_text(peaks: &[PeakKept]) -> String {
    peaks
        .iter()
        .map(|r| {
            format!(
                "St {} ({} dB) -> {} ({} dB)",
                f(Some(r.large.at)),
                f(Some(r.large.db)),
                f(r.small.map(|p| p.at)),
                f(r.small.map(|p| p.db))
            )
        })
        .collect::<Vec<_>>()
        .join("; ")
}

/// The magnitude and phase errors of the model `label` ("-" for none).
fn errors_of(q: &Figures, label: &str) -> [String; 2] {
    let m = q.models.get(label);
    [
        f(m.and_then(|m| m.all.median_magnitude_error)),
        f(m.and_then(|m| m.all.median_phase_error_deg)),
    ]
}

/// The Fig. 5 table: a row per record.
fn figures_table(ch: &Chain, id: &Identification) -> String {
    let [big, small] = ch.s.orders;
    let row = |name: &str, q: &Figures| -> String {
        let e = &q.estimate;
        let [bm, bp] = errors_of(q, &format!("{big}"));
        let [sm, sp] = errors_of(q, &format!("{small}"));
        // A coherence from fewer than 4 segments is no figure of quality
        // (one segment gives exactly 1): its cells say so instead.
        let coh = |v: Option<f64>| match e.coherence_caveat {
            Some(_) => "n/a (< 4 segments)".to_string(),
            None => f(v),
        };
        format!(
            "| {name} | {} | {} | {} | {} | {bm} / {bp} | {sm} / {sp} |\n",
            e.segments,
            coh(Some(e.median_coherence_y)),
            coh(e.median_coherence_u),
            coh(Some(e.fraction_coherent)),
        )
    };
    let mut table = format!(
        "| record | segments | median coherence uw-y | uw-u | fraction >= {} | {big} states: \
         magnitude / phase (deg) error | {small} states |\n|---|---|---|---|---|---|---|\n",
        ch.s.fit_min_coherence
    );
    table.push_str(&row("identification", &id.fit_vs_spectral.figures));
    if let Some(v) = &id.validation {
        table.push_str(&row(
            &format!("held-out (seed {})", ch.s.validation_seed),
            v,
        ));
    }
    let caveat = std::iter::once(&id.fit_vs_spectral.figures)
        .chain(id.validation.as_ref())
        .find_map(|q| q.estimate.coherence_caveat.clone());
    if let Some(c) = caveat {
        table.push_str(&format!("\nCoherence: {c}.\n"));
    }
    table
}

/// The band-limited truncation's line.
fn band_line(ch: &Chain, id: &Identification) -> String {
    let [big, small] = ch.s.orders;
    let bl = &id.fit_vs_spectral.band_limited;
    let label = format!("{small}-band");
    let [m, p] = errors_of(&bl.figures, &label);
    format!(
        "Band-limited balanced truncation of the {big}-state model to {small} states (gramians \
         over St {:?}; {}): magnitude / phase error {m} / {p} deg on the identification record; \
         peaks {}{}.\n\n",
        ch.s.band_st,
        if ch.s.small_model == SmallModel::Band {
            "the design model"
        } else {
            "reported, not the design model"
        },
        peaks_text(&bl.peaks),
        match &bl.validation {
            None => String::new(),
            Some(v) => {
                let [m, p] = errors_of(v, &label);
                format!("; held-out {m} / {p} deg")
            }
        }
    )
}

/// The identification stages' text in summary.md.
pub(super) fn identification_md(
    ch: &Chain,
    rec: &Records,
    id: &Identification,
    models: &BTreeMap<usize, EraResult>,
) -> String {
    let [big, small] = ch.s.orders;
    let (p, rel, method) = (id.observer_order, id.relative_residual, &id.method);
    let table = figures_table(ch, id);
    let peaks = peaks_text(&id.fit_vs_spectral.peaks);
    let band_line = band_line(ch, id);
    format!(
        "{} time units of forcing (std {:e}, band {}, floor {} of it) of {} loop \
         at M = {}, the first {} left out; {} (observer order {p}, {} Markov parameters, \
         relative residual {rel:.3}), ERA at {big} and {small} states. H-infinity error bounds \
         (2 x the sum of the discarded Hankel singular values): {:.3e} ({big}), {:.3e} \
         ({small}).\n\nAgainst the spectral estimate S(uw, y) / S(uw, u) in St {:?} at a \
         resolution of St {} (Welch, Hann, half-overlapping segments; medians over the band):\n\n\
         {table}\nThe {small}-state model's peaks against the {big}-state model's: {peaks}.\n\n\
         {band_line}Design-model poles (St, growth rate per D/a_inf): {}.",
        rec.record_t,
        rec.std,
        ch.s.forcing_band
            .map_or("up to Nyquist".to_string(), |b| format!("{b:?} a_inf/D")),
        ch.s.forcing_floor,
        rec.loop_name,
        ch.design_mach,
        rec.skip_t,
        method.to_uppercase(),
        ch.s.n_markov,
        models[&big].hinf_bound,
        models[&small].hinf_bound,
        ch.s.fit_st_band,
        ch.s.fit_st_resolution,
        id.design_model_poles
            .iter()
            .map(|p| format!("{:.3} ({:+.4})", p.st, p.growth_rate))
            .collect::<Vec<_>>()
            .join(", "),
    )
}
