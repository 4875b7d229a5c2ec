//! The text of the identification stages (4 and 4b) in summary.md: the
//! record, OCID and ERA, the Fig. 5 figures of each model, the peaks the
//! small models keep, and the design model's poles.

use super::super::Chain;
use super::model::Records;
use cavity_control::era::EraResult;
use serde_json::Value;
use std::collections::BTreeMap;

#[allow(clippy::too_many_arguments)]
pub(super) fn identification_md(
    ch: &Chain,
    rec: &Records,
    p: usize,
    rel: f64,
    method: &str,
    models: &BTreeMap<usize, EraResult>,
    fitq: &Value,
    validation: &Value,
    poles: &[Value],
) -> String {
    let [big, small] = ch.s.orders;
    let f = |v: &Value| v.as_f64().map_or("-".to_string(), |x| format!("{x:.3}"));
    let row = |name: &str, q: &Value| -> String {
        let e = &q["estimate"];
        format!(
            "| {name} | {} | {} | {} | {} | {} / {} | {} / {} |\n",
            e["segments"],
            f(&e["median_coherence_y"]),
            f(&e["median_coherence_u"]),
            f(&e["fraction_coherent"]),
            f(&q[format!("{big}")]["median_magnitude_error"]),
            f(&q[format!("{big}")]["median_phase_error_deg"]),
            f(&q[format!("{small}")]["median_magnitude_error"]),
            f(&q[format!("{small}")]["median_phase_error_deg"]),
        )
    };
    let mut table = format!(
        "| record | segments | median coherence uw-y | uw-u | fraction >= {} | {big} states: \
         magnitude / phase (deg) error | {small} states |\n|---|---|---|---|---|---|---|\n",
        ch.s.fit_min_coherence
    );
    table.push_str(&row("identification", fitq));
    if !validation.is_null() {
        table.push_str(&row(
            &format!("held-out (seed {})", ch.s.validation_seed),
            validation,
        ));
    }
    // "St a (x dB) -> b (y dB); ...": each large-model peak and the small
    // model's nearest.
    let peaks_text = |p: &Value| -> String {
        p.as_array()
            .map(|v| {
                v.iter()
                    .map(|r| {
                        format!(
                            "St {} ({} dB) -> {} ({} dB)",
                            f(&r["large"]["at"]),
                            f(&r["large"]["db"]),
                            f(&r["small"]["at"]),
                            f(&r["small"]["db"])
                        )
                    })
                    .collect::<Vec<_>>()
                    .join("; ")
            })
            .unwrap_or_default()
    };
    let peaks = peaks_text(&fitq["peaks"]);
    let bl = &fitq["band_limited"];
    let band_line = if bl.is_null() {
        String::new()
    } else {
        let pk = peaks_text(&bl["peaks"]);
        let q = &bl[format!("{small}-band")];
        format!(
            "Band-limited balanced truncation of the {big}-state model to {small} states (gramians \
             over St {:?}; {}): magnitude / phase error {} / {} deg on the identification record; \
             peaks {pk}{}.\n\n",
            ch.s.band_st,
            if ch.s.small_model == "band" {
                "the design model"
            } else {
                "reported, not the design model"
            },
            f(&q["median_magnitude_error"]),
            f(&q["median_phase_error_deg"]),
            if bl["validation"].is_null() {
                String::new()
            } else {
                format!(
                    "; held-out {} / {} deg",
                    f(&bl["validation"][format!("{small}-band")]["median_magnitude_error"]),
                    f(&bl["validation"][format!("{small}-band")]["median_phase_error_deg"])
                )
            }
        )
    };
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
        poles
            .iter()
            .map(|p| format!(
                "{:.3} ({:+.4})",
                p["st"].as_f64().unwrap_or(0.0),
                p["growth_rate"].as_f64().unwrap_or(0.0)
            ))
            .collect::<Vec<_>>()
            .join(", "),
    )
}
