//! The observer order of OKID/OCID chosen by the record: each candidate
//! horizon P fits the observer (ARX) regression on the first part of the
//! record and predicts the held-out rest one step ahead; the order that
//! predicts it best is taken.
//!
//! Why one-step prediction on held-out data: the observer regression is the
//! one-step predictor of the output, and the order that predicts unseen data
//! best balances the two ways a horizon fails. Too short, the observer is
//! not yet deadbeat-equivalent to the Kalman predictor of the noisy plant
//! (its truncated tail biases every Markov parameter: an observer of 10 on a
//! record at 20 dB SNR gave Hankel singular values 3.5 times worse than a
//! long one); too long, the extra unknowns fit noise. An information
//! criterion (AIC) weighs the same trade-off from the fit residual alone,
//! but assumes the noise is white and the model class right; held-out data
//! assume neither. The criterion needs no ERA and no stable model, so it
//! serves open loop (y on u), the direct OCID route (y on u = uw - uf) and
//! the indirect one ([y; u] on uw) alike.

use crate::error::{ControlError, Result};
use crate::linalg;
use crate::okid::{demean, regressors};
use ndarray::{Array2, Axis, s};

/// The part of the record held out for the choice: the last quarter. A
/// quarter keeps three quarters for each candidate's fit (the variance of a
/// fit grows as 1 / samples, so the choice is made at nearly the final
/// fit's noise level) while the held-out error of ~N/4 samples resolves
/// differences of a few percent.
pub const HELD_OUT_FRACTION: f64 = 0.25;

/// Fewest fit rows per unknown of a candidate's regression: below about 5,
/// the least-squares variance swamps the comparison.
pub const ROWS_PER_UNKNOWN: usize = 5;

/// One candidate horizon and how well it predicted the held-out part.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Candidate {
    pub observer_order: usize,
    /// Held-out one-step prediction fit, NRMSE percent (100: exact), the
    /// worst over the outputs.
    pub fit_percent: f64,
    /// Held-out residual sum of squares, all outputs (each output scaled by
    /// its held-out RMS first, so that no output dominates by its units).
    pub scaled_sse: f64,
}

/// The choice: the candidates tried, in increasing order, and the one taken.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ObserverChoice {
    pub observer_order: usize,
    pub held_out_samples: usize,
    pub candidates: Vec<Candidate>,
}

/// The horizons tried for a model of about `order` states with `outputs`
/// outputs, up to `cap`: from the deadbeat minimum ceil(n / q) (at least 2)
/// by factors of about 1.4, with `cap` itself and `extra` (a horizon to
/// compare with, such as the Markov count) when they fit under it.
pub fn ladder(order: usize, outputs: usize, cap: usize, extra: Option<usize>) -> Vec<usize> {
    let first = order.div_ceil(outputs.max(1)).max(2).min(cap.max(1));
    let mut v = vec![first];
    let mut p = first as f64;
    loop {
        p *= 1.4;
        let next = p.round() as usize;
        if next > cap {
            break;
        }
        if next > *v.last().expect("non-empty") {
            v.push(next);
        }
    }
    v.push(cap.max(1));
    v.extend(extra.filter(|&e| e >= 1 && e <= cap));
    v.sort_unstable();
    v.dedup();
    v
}

/// The largest horizon a record of `samples` rows with `inputs` regressor
/// inputs and `outputs` outputs can compare: the fit part holds
/// [`ROWS_PER_UNKNOWN`] rows per unknown of the regression (inputs +
/// P (inputs + outputs) per output).
pub fn largest(samples: usize, inputs: usize, outputs: usize) -> usize {
    let fit = fit_rows(samples);
    let per = inputs + outputs;
    (fit / ROWS_PER_UNKNOWN).saturating_sub(inputs) / per.max(1)
}

fn fit_rows(samples: usize) -> usize {
    samples - held_out_rows(samples)
}

/// The rows of a record of `samples` held out for the choice.
pub fn held_out_rows(samples: usize) -> usize {
    (samples as f64 * HELD_OUT_FRACTION).round() as usize
}

/// Held-out one-step prediction of the observer regression of horizon
/// `big_p` of `y` on `u` (both with their means removed by the caller):
/// fit on the rows before the held-out part, predict the held-out rows.
pub fn held_out(u: &Array2<f64>, y: &Array2<f64>, big_p: usize) -> Result<Candidate> {
    let n = u.nrows();
    let start = fit_rows(n);
    if big_p == 0 || start <= big_p || start == n {
        return Err(ControlError::invalid(format!(
            "observer order {big_p}: a record of {n} samples leaves no rows to fit and hold out"
        )));
    }
    let phi = regressors(u, y, big_p, big_p..start);
    let theta = linalg::lstsq(&phi, &y.slice(s![big_p..start, ..]).to_owned())?;
    let test = y.slice(s![start.., ..]);
    let e = &test - &regressors(u, y, big_p, start..n).dot(&theta);
    let mut worst = f64::INFINITY;
    let mut sse = 0.0;
    for (ej, tj) in e.axis_iter(Axis(1)).zip(test.axis_iter(Axis(1))) {
        let mean = tj.mean().unwrap_or(0.0);
        let var: f64 = tj.iter().map(|v| (v - mean) * (v - mean)).sum();
        let err: f64 = ej.iter().map(|v| v * v).sum();
        let fit = if var > 0.0 {
            100.0 * (1.0 - (err / var).sqrt())
        } else {
            f64::NEG_INFINITY
        };
        worst = worst.min(fit);
        sse += if var > 0.0 { err / var } else { err };
    }
    if !sse.is_finite() {
        return Err(ControlError::Numerical(format!(
            "observer order {big_p}: the held-out prediction is not finite"
        )));
    }
    Ok(Candidate {
        observer_order: big_p,
        fit_percent: worst,
        scaled_sse: sse,
    })
}

/// Half the relative sampling spread of a held-out mean square,
/// sqrt(2 / samples): candidates within this band of the best are taken as
/// predicting equally well.
pub const BAND_STANDARD_ERRORS: f64 = 0.5;

/// The horizon of `candidates` chosen on the record (`y` on `u`): the
/// longest whose held-out residual is within [`BAND_STANDARD_ERRORS`]
/// standard errors of the least. Why the longest of the equals: a held-out
/// one-step error barely sees the far Markov parameters, where a truncated
/// observer's bias lands (the Kalman predictor of a lightly damped plant has
/// a long memory), while a longer horizon costs only variance, which the
/// held-out error does see. On 40 seeded systems (4 states, SNR 20 and 40
/// dB, a pole at |z| = 0.999, two outputs; K = 100, 5,000 samples) against
/// the better of modred's OKID and python-control's markov, both through
/// the same ERA, the median error ratios were 1.01 (Hankel singular values),
/// 1.00 (poles) and 1.01 (frequency response); the plain least held-out
/// error gave 1.16, 1.08 and 1.00, and the longest horizon (P = K) 1.02,
/// 1.04 and 1.02. Means are removed here, as OKID removes them.
pub fn choose(u: &Array2<f64>, y: &Array2<f64>, candidates: &[usize]) -> Result<ObserverChoice> {
    if candidates.is_empty() {
        return Err(ControlError::invalid(
            "no observer order fits this record: it is too short for the regression".to_string(),
        ));
    }
    let (u, y) = (demean(u), demean(y));
    let tried = candidates
        .iter()
        .map(|&p| held_out(&u, &y, p))
        .collect::<Result<Vec<_>>>()?;
    let least = tried
        .iter()
        .map(|c| c.scaled_sse)
        .fold(f64::INFINITY, f64::min);
    let held = held_out_rows(u.nrows());
    let band = least * (1.0 + BAND_STANDARD_ERRORS * (2.0 / (held * y.ncols()) as f64).sqrt());
    let chosen = tried
        .iter()
        .filter(|c| c.scaled_sse <= band)
        .map(|c| c.observer_order)
        .max()
        .expect("the least is within its band");
    Ok(ObserverChoice {
        observer_order: chosen,
        held_out_samples: held,
        candidates: tried,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lti::StateSpace;
    use crate::signals::white_noise;
    use ndarray::array;

    #[test]
    fn ladder_spans_deadbeat_to_cap() {
        assert_eq!(
            ladder(4, 1, 100, Some(100)),
            vec![4, 6, 8, 11, 15, 22, 30, 42, 59, 83, 100]
        );
        assert_eq!(ladder(4, 2, 10, Some(50)), vec![2, 3, 4, 5, 8, 10]);
        assert_eq!(ladder(40, 1, 3, None), vec![3]);
        assert_eq!(largest(4000, 1, 1), (3000 / 5 - 1) / 2);
    }

    /// A noise-free ARX(2) plant is predicted from horizon 2 on (to the
    /// 1e-4 the removed mean leaves: the means obey the ARX relation only
    /// on average), horizon 1 is far off; with sensor noise on a lightly
    /// damped plant, a long horizon predicts better than the deadbeat one.
    #[test]
    fn the_held_out_error_picks_the_horizon() {
        let sys = StateSpace::new(
            array![[1.5, -0.7], [1.0, 0.0]],
            array![[1.0], [0.0]],
            array![[0.5, 0.0]],
            array![[0.0]],
            1.0,
        )
        .unwrap();
        let n = 4000;
        let u = Array2::from_shape_vec((n, 1), white_noise(n, 1.0, None, 1.0, 3)).unwrap();
        let y = sys.simulate(&u, None).unwrap();
        let c = choose(&u, &y, &[1, 2, 4, 8]).unwrap();
        assert!(c.observer_order >= 2, "{c:?}");
        assert!(c.candidates[1].fit_percent > 99.9, "{c:?}");
        assert!(c.candidates[0].fit_percent < 90.0, "{c:?}");

        let slow = StateSpace::new(
            array![
                [0.99 * 0.3f64.cos(), -0.99 * 0.3f64.sin()],
                [0.99 * 0.3f64.sin(), 0.99 * 0.3f64.cos()]
            ],
            array![[1.0], [0.0]],
            array![[1.0, 0.5]],
            array![[0.0]],
            1.0,
        )
        .unwrap();
        let clean = slow.simulate(&u, None).unwrap();
        let sd = clean.std(0.0);
        let noise = Array2::from_shape_vec((n, 1), white_noise(n, 1.0, None, 1.0, 4)).unwrap();
        let y = &clean + &(noise * (0.1 * sd));
        let c = choose(&u, &y, &ladder(2, 1, 100, None)).unwrap();
        // Measured: the held-out fit rises from the deadbeat horizon 2 to
        // a horizon of tens of samples (the observer's memory must cover
        // the noise model's), then falls slowly as the unknowns grow.
        assert!(c.observer_order >= 15, "{c:?}");
        let first = &c.candidates[0];
        let best = c
            .candidates
            .iter()
            .find(|k| k.observer_order == c.observer_order)
            .unwrap();
        assert!(best.fit_percent > first.fit_percent + 5.0, "{c:?}");
    }
}
