//! The quality report of [`super::identify`]: the fit on data it did not
//! fit (the record's last quarter), and the warnings a user should see.

use super::{Identified, IdentifySpec, identify};
use anyhow::Result;
use cavity_control::TimeSeries;
use cavity_control::observer_order::{self, HELD_OUT_FRACTION};
use cavity_control::validation::predictive_fit;
use ndarray::{Array2, s};
use serde::Serialize;

/// How the identification does on the record's last quarter, held out.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Validation {
    pub held_out_fraction: f64,
    pub held_out_samples: usize,
    /// The observer regression of the order used, fitted on the rest,
    /// predicting the held-out part one step ahead: NRMSE fit in percent
    /// (100 exact), the worst output.
    pub observer_one_step_fit_percent: Option<f64>,
    /// The model of the same order, observer order and K identified from
    /// the rest alone, on the held-out part: its Kalman predictor's
    /// one-step fit (single-input single-output models; percent).
    pub model_one_step_fit_percent: Option<f64>,
    /// The same model's simulation from the held-out part's input (stable
    /// models only; percent).
    pub model_simulation_fit_percent: Option<f64>,
}

/// An observer shorter than a quarter of K on a record this noisy (the
/// regression's relative residual) gets a warning: its Markov parameters
/// beyond P come from the truncated observer's recursion.
const SHORT_OBSERVER_FRACTION: usize = 4;
const NOISY_RESIDUAL: f64 = 1e-3;

/// The held-out figures of `id`, the fit of `part` by `spec`.
pub fn validation(part: &TimeSeries, spec: &IdentifySpec, id: &Identified) -> Result<Validation> {
    let n = part.len();
    let held = observer_order::held_out_rows(n);
    let observer = match &id.observer_choice {
        Some(c) => c
            .candidates
            .iter()
            .find(|k| k.observer_order == id.observer_order)
            .map(|k| k.fit_percent),
        None => {
            let (u, y) = id.route.regression(part)?;
            observer_order::choose(&u, &y, &[id.observer_order])
                .ok()
                .map(|c| c.candidates[0].fit_percent)
        }
    };
    let (one, sim) = model_fits(part, spec, id, n - held).unwrap_or((None, None));
    Ok(Validation {
        held_out_fraction: HELD_OUT_FRACTION,
        held_out_samples: held,
        observer_one_step_fit_percent: observer,
        model_one_step_fit_percent: one,
        model_simulation_fit_percent: sim,
    })
}

/// The model from the first `start` rows, predicting the rest (SISO).
fn model_fits(
    part: &TimeSeries,
    spec: &IdentifySpec,
    id: &Identified,
    start: usize,
) -> Result<(Option<f64>, Option<f64>)> {
    if part.n_outputs() != 1 || part.n_inputs() != 1 {
        return Ok((None, None));
    }
    let head = TimeSeries {
        y: part.y.slice(s![..start, ..]).to_owned(),
        u: part.u.slice(s![..start, ..]).to_owned(),
        uw: part
            .uw
            .as_ref()
            .map(|a| a.slice(s![..start, ..]).to_owned()),
        uf: part
            .uf
            .as_ref()
            .map(|a| a.slice(s![..start, ..]).to_owned()),
        time: part.time.slice(s![..start]).to_owned(),
        meta: part.meta.clone(),
        dt: part.dt,
    };
    let fit = identify(
        &head,
        &IdentifySpec {
            observer_order: Some(id.observer_order),
            n_markov: Some(id.n_markov),
            order: cavity_control::era::Order::Fixed(id.model.sys.n_states()),
            skip: 0.0,
            outputs: None,
            budget: None,
            validate: false,
            ..spec.clone()
        },
    )?;
    // The fit removed the head's means; the held-out part is shifted by them.
    let (ym, um) = (mean(&head.y), mean(&head.u));
    let y: Vec<f64> = part
        .y
        .slice(s![start.., 0])
        .iter()
        .map(|v| v - ym)
        .collect();
    let u: Vec<f64> = part
        .u
        .slice(s![start.., 0])
        .iter()
        .map(|v| v - um)
        .collect();
    let f = predictive_fit(&fit.model.sys, &u, &y, 1)?;
    Ok((Some(f.one_step_fit), f.simulation_fit))
}

/// The warnings of a fit: a short observer on a noisy record.
pub fn warnings(spec: &IdentifySpec, id: &Identified) -> Vec<String> {
    let mut w = Vec::new();
    let (p, k) = (id.observer_order, id.n_markov);
    if spec.observer_order.is_some()
        && p * SHORT_OBSERVER_FRACTION < k
        && id.relative_residual > NOISY_RESIDUAL
    {
        w.push(format!(
            "observer order {p} is short against K = {k} on a noisy record (relative residual \
             {:.2e}): the Markov parameters beyond {p} come from a truncated observer and can \
             bias the model; leave --observer-order out to let the record choose it",
            id.relative_residual
        ));
    }
    w
}

fn mean(a: &Array2<f64>) -> f64 {
    a.column(0).mean().unwrap_or(0.0)
}
