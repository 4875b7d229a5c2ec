//! Time-domain model quality, in the System Identification Toolbox's terms:
//! the fit of predicted to measured output as an NRMSE percentage
//! (`compare`), the whiteness of the residuals (`resid`) and a pole table
//! (`damp`).
//!
//! ERA models carry no noise model, and the cavity's and the Rijke tube's
//! are unstable, so a pure simulation (`compare` with an infinite horizon)
//! diverges from any record. The predictions here come from the model's
//! steady-state Kalman predictor with the process noise at the input,
//! W = rho sigma^2 B B^T, and sensor noise V = sigma^2 I: the innovations
//! model of the identified (A, B, C, D). The one ratio rho is fitted to the
//! record by least one-step prediction error (a scalar prediction-error
//! fit; sigma^2 drops out of the gain). k-step predictions run the model k
//! samples ahead from the predictor's state, without the measurements in
//! between; for a stable model the simulation from zero state is reported
//! too.

use crate::error::{ControlError, Result};
use crate::lqg::kalman_predictor;
use crate::lti::StateSpace;
use ndarray::{Array1, Array2};
use num_complex::Complex64;

/// One pole of a discrete model with its continuous equivalent s = ln(z)/dt.
#[derive(Debug, Clone, PartialEq)]
pub struct PoleRow {
    pub z: Complex64,
    /// |z|.
    pub magnitude: f64,
    /// Im(s) / 2 pi, cycles per time unit of dt (>= 0: one row per pair).
    pub freq: f64,
    /// -Re(s) / |s| (negative: growing).
    pub damping: f64,
    /// Re(s), per time unit (positive: growing).
    pub growth_rate: f64,
}

/// The poles with Im(z) >= 0 (a complex pair once), slowest-decaying first.
pub fn pole_table(sys: &StateSpace) -> Result<Vec<PoleRow>> {
    let dt = sys.dt;
    let mut rows: Vec<PoleRow> = sys
        .poles()?
        .into_iter()
        .filter(|z| z.im >= -1e-12 * z.norm().max(1e-300))
        .map(|z| {
            let s = if z.norm() == 0.0 {
                // A pole at the origin: infinitely fast; report it as such.
                Complex64::new(f64::NEG_INFINITY, 0.0)
            } else {
                z.ln() / dt
            };
            let wn = s.norm();
            PoleRow {
                z,
                magnitude: z.norm(),
                freq: s.im.abs() / std::f64::consts::TAU,
                damping: if wn > 0.0 && wn.is_finite() {
                    -s.re / wn
                } else {
                    1.0
                },
                growth_rate: s.re,
            }
        })
        .collect();
    rows.sort_by(|a, b| b.growth_rate.total_cmp(&a.growth_rate));
    Ok(rows)
}

/// NRMSE fit in percent, 100 (1 - ||y - yhat|| / ||y - mean(y)||).
pub fn nrmse_fit(y: &[f64], yhat: &[f64]) -> f64 {
    let n = y.len().min(yhat.len());
    let mean = y[..n].iter().sum::<f64>() / n as f64;
    let num: f64 = (0..n).map(|k| (y[k] - yhat[k]).powi(2)).sum::<f64>().sqrt();
    let den: f64 = y[..n]
        .iter()
        .map(|v| (v - mean).powi(2))
        .sum::<f64>()
        .sqrt();
    if den == 0.0 {
        return f64::NAN;
    }
    100.0 * (1.0 - num / den)
}

/// The correlation test of `resid`: normalized auto-correlation of the
/// residuals at lags 1..=lags and their cross-correlation with the input at
/// lags -lags..=lags, each lag against the 99% bound 2.58 / sqrt(N) of white
/// noise, and as a whole by portmanteau statistics (Ljung-Box for the
/// auto-correlation, N sum r^2 for the cross-correlation) against their
/// chi-square 99% quantiles: with 25 lags one lag outside its bound by
/// chance is common (22%), so the verdict is the portmanteau's.
#[derive(Debug, Clone, PartialEq)]
pub struct Whiteness {
    pub lags: usize,
    pub bound: f64,
    /// r_ee(tau) / r_ee(0), tau = 1..=lags.
    pub autocorrelation: Vec<f64>,
    /// r_eu(tau) / sqrt(r_ee(0) r_uu(0)), tau = -lags..=lags.
    pub cross_correlation: Vec<f64>,
    pub auto_outside: usize,
    pub cross_outside: usize,
    /// Ljung-Box Q of the auto-correlation and its chi-square(lags) 99%
    /// quantile.
    pub auto_q: f64,
    pub auto_q_limit: f64,
    /// N sum r_eu^2 and its chi-square(2 lags + 1) 99% quantile.
    pub cross_q: f64,
    pub cross_q_limit: f64,
}

impl Whiteness {
    /// White, and uncorrelated with the input, at the 99% level.
    pub fn passes(&self) -> bool {
        self.auto_white() && self.cross_q <= self.cross_q_limit
    }
    /// White at the 99% level (whatever the input correlation: in closed
    /// loop the residuals correlate with later inputs through the feedback).
    pub fn auto_white(&self) -> bool {
        self.auto_q <= self.auto_q_limit
    }
}

/// The 99% quantile of chi-square with nu degrees of freedom
/// (Wilson-Hilferty; within 0.5% for nu >= 10).
fn chi2_99(nu: usize) -> f64 {
    let v = nu as f64;
    let z = 2.326_347_874;
    v * (1.0 - 2.0 / (9.0 * v) + z * (2.0 / (9.0 * v)).sqrt()).powi(3)
}

pub fn whiteness(e: &[f64], u: &[f64], lags: usize) -> Result<Whiteness> {
    let n = e.len().min(u.len());
    if n < 4 * lags.max(1) {
        return Err(ControlError::invalid(format!(
            "whiteness test: {n} residuals are too few for {lags} lags (need {})",
            4 * lags.max(1)
        )));
    }
    let me = e[..n].iter().sum::<f64>() / n as f64;
    let mu = u[..n].iter().sum::<f64>() / n as f64;
    let ec: Vec<f64> = e[..n].iter().map(|v| v - me).collect();
    let uc: Vec<f64> = u[..n].iter().map(|v| v - mu).collect();
    let corr = |a: &[f64], b: &[f64], tau: i64| -> f64 {
        // sum_k a(k + tau) b(k) / n
        let mut s = 0.0;
        for k in 0..n as i64 {
            let j = k + tau;
            if j >= 0 && (j as usize) < n {
                s += a[j as usize] * b[k as usize];
            }
        }
        s / n as f64
    };
    let ree0 = corr(&ec, &ec, 0);
    let ruu0 = corr(&uc, &uc, 0);
    if ree0 <= 0.0 {
        return Err(ControlError::invalid(
            "whiteness test: the residuals are zero (a perfect fit or a constant record)",
        ));
    }
    let bound = 2.58 / (n as f64).sqrt();
    let autocorrelation: Vec<f64> = (1..=lags as i64)
        .map(|t| corr(&ec, &ec, t) / ree0)
        .collect();
    let cross_correlation: Vec<f64> = if ruu0 > 0.0 {
        (-(lags as i64)..=lags as i64)
            .map(|t| corr(&ec, &uc, t) / (ree0 * ruu0).sqrt())
            .collect()
    } else {
        Vec::new()
    };
    let outside = |v: &[f64]| v.iter().filter(|r| r.abs() > bound).count();
    let nf = n as f64;
    let auto_q = nf
        * (nf + 2.0)
        * autocorrelation
            .iter()
            .enumerate()
            .map(|(i, r)| r * r / (nf - (i + 1) as f64))
            .sum::<f64>();
    let cross_q = nf * cross_correlation.iter().map(|r| r * r).sum::<f64>();
    Ok(Whiteness {
        lags,
        bound,
        auto_q,
        auto_q_limit: chi2_99(lags),
        cross_q,
        cross_q_limit: chi2_99(cross_correlation.len().max(1)),
        auto_outside: outside(&autocorrelation),
        cross_outside: outside(&cross_correlation),
        autocorrelation,
        cross_correlation,
    })
}

/// What `predictive_fit` found.
#[derive(Debug, Clone)]
pub struct PredictiveFit {
    /// The fitted process-to-sensor noise ratio rho.
    pub ratio: f64,
    /// NRMSE % of the one-step predictions.
    pub one_step_fit: f64,
    /// (horizon in samples, NRMSE %) of the k-step predictions.
    pub horizon_fit: (usize, f64),
    /// NRMSE % of the simulation from zero state (None: unstable model).
    pub simulation_fit: Option<f64>,
    /// The one-step residuals (innovations), for `whiteness`.
    pub residuals: Vec<f64>,
    /// The k-step predictions.
    pub predicted: Vec<f64>,
}

/// One-step innovations and k-step predictions of the Kalman predictor of
/// ratio rho, SISO (u, y).
fn predict(
    sys: &StateSpace,
    rho: f64,
    u: &[f64],
    y: &[f64],
    k: usize,
) -> Result<(Vec<f64>, Vec<f64>)> {
    let (a, b, c, d) = (&sys.a, &sys.b, &sys.c, &sys.d);
    let w = b.dot(&b.t()) * rho;
    let v = Array2::<f64>::eye(1);
    let (l, _) = kalman_predictor(a, c, &w, &v)?;
    let n = u.len();
    let nx = sys.n_states();
    let mut x = Array1::<f64>::zeros(nx);
    let mut e = vec![0.0; n];
    let mut states = Vec::with_capacity(if k > 1 { n } else { 0 });
    for i in 0..n {
        if k > 1 {
            states.push(x.clone());
        }
        let yp = c.row(0).dot(&x) + d[[0, 0]] * u[i];
        e[i] = y[i] - yp;
        x = a.dot(&x) + &(&b.column(0) * u[i]) + &(&l.column(0) * e[i]);
    }
    let mut pred = vec![f64::NAN; n];
    if k <= 1 {
        for i in 0..n {
            pred[i] = y[i] - e[i];
        }
    } else {
        // yhat(i | i - k): from x(i - k + 1 | i - k), k - 1 model steps.
        for (i, p) in pred.iter_mut().enumerate().skip(k - 1) {
            let j = i + 1 - k;
            let mut xs = states[j].clone();
            for &um in &u[j..i] {
                xs = a.dot(&xs) + &(&b.column(0) * um);
            }
            *p = c.row(0).dot(&xs) + d[[0, 0]] * u[i];
        }
    }
    Ok((e, pred))
}

/// The log10 noise ratio that minimizes `cost`: a coarse grid over
/// rho = 1e-8 .. 1e8, then golden section around the best.
fn best_log_ratio(cost: impl Fn(f64) -> f64) -> Result<f64> {
    let grid: Vec<f64> = (0..=32).map(|i| -8.0 + 0.5 * i as f64).collect();
    let costs: Vec<f64> = grid.iter().map(|&g| cost(g)).collect();
    let (ib, cb) = costs
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .map(|(i, c)| (i, *c))
        .unwrap();
    if !cb.is_finite() {
        return Err(ControlError::Numerical(
            "predictive fit: no noise ratio gave a Kalman predictor for this model".into(),
        ));
    }
    let (mut lo, mut hi) = (
        grid[ib.saturating_sub(1)],
        grid[(ib + 1).min(grid.len() - 1)],
    );
    // Golden section in log10(rho) to 1e-3 (0.2% in rho): 20 steps.
    let r = (5f64.sqrt() - 1.0) / 2.0;
    let (mut x1, mut x2) = (hi - r * (hi - lo), lo + r * (hi - lo));
    let (mut f1, mut f2) = (cost(x1), cost(x2));
    while hi - lo > 1e-3 {
        if f1 < f2 {
            hi = x2;
            (x2, f2) = (x1, f1);
            x1 = hi - r * (hi - lo);
            f1 = cost(x1);
        } else {
            lo = x1;
            (x1, f1) = (x2, f2);
            x2 = lo + r * (hi - lo);
            f2 = cost(x2);
        }
    }
    Ok(0.5 * (lo + hi))
}

/// The model's Kalman-predictor fit to a SISO record (see the module
/// docs); `horizon` samples ahead for the k-step figure.
pub fn predictive_fit(
    sys: &StateSpace,
    u: &[f64],
    y: &[f64],
    horizon: usize,
) -> Result<PredictiveFit> {
    if sys.n_inputs() != 1 || sys.n_outputs() != 1 {
        return Err(ControlError::Dimension(
            "predictive fit: single-input single-output models only".into(),
        ));
    }
    let n = u.len().min(y.len());
    if n < 20 || horizon == 0 || horizon >= n / 2 {
        return Err(ControlError::invalid(format!(
            "predictive fit: {n} samples and a horizon of {horizon}: expected at least 20 \
             samples and 1 <= horizon < half the record"
        )));
    }
    let (u, y) = (&u[..n], &y[..n]);
    // The first samples are the predictor's transient from zero state.
    let skip = (n / 20).max(horizon);
    let cost = |lr: f64| -> f64 {
        match predict(sys, 10f64.powf(lr), u, y, 1) {
            Ok((e, _)) => e[skip..].iter().map(|v| v * v).sum::<f64>(),
            Err(_) => f64::INFINITY,
        }
    };
    let ratio = 10f64.powf(best_log_ratio(cost)?);
    let (e, one) = predict(sys, ratio, u, y, 1)?;
    let (_, kp) = predict(sys, ratio, u, y, horizon)?;
    let simulation_fit = if sys.is_stable()? {
        let um = Array2::from_shape_vec((n, 1), u.to_vec()).expect("n x 1");
        let ys = sys.simulate(&um, None)?;
        Some(nrmse_fit(&y[skip..], &ys.column(0).to_vec()[skip..]))
    } else {
        None
    };
    Ok(PredictiveFit {
        ratio,
        one_step_fit: nrmse_fit(&y[skip..], &one[skip..]),
        horizon_fit: (horizon, nrmse_fit(&y[skip..], &kp[skip..])),
        simulation_fit,
        residuals: e[skip..].to_vec(),
        predicted: kp,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    /// y(k) = 1.5 y(k-1) - 0.7 y(k-2) + 0.5 u(k-1) + white sensor noise.
    fn second_order() -> StateSpace {
        StateSpace::new(
            array![[1.5, -0.7], [1.0, 0.0]],
            array![[1.0], [0.0]],
            array![[0.5, 0.0]],
            array![[0.0]],
            0.1,
        )
        .unwrap()
    }

    fn noise(n: usize, seed: u64) -> Vec<f64> {
        // A seeded uniform sequence scaled to unit variance.
        let mut s = seed;
        (0..n)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 12f64.sqrt()
            })
            .collect()
    }

    #[test]
    fn a_true_model_predicts_and_leaves_white_residuals() {
        let sys = second_order();
        let n = 4000;
        let u = noise(n, 1);
        let um = Array2::from_shape_vec((n, 1), u.clone()).unwrap();
        let clean = sys.simulate(&um, None).unwrap().column(0).to_vec();
        let v = noise(n, 2);
        let y: Vec<f64> = clean.iter().zip(&v).map(|(a, b)| a + 0.05 * b).collect();
        let f = predictive_fit(&sys, &u, &y, 5).unwrap();
        // Output noise only: the predictor should trust the model (tiny rho),
        // and the simulation fit is 100 (1 - 0.05 / std(y)).
        let sd = (y.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt();
        let want = 100.0 * (1.0 - 0.05 / sd);
        let sim = f.simulation_fit.unwrap();
        assert!((sim - want).abs() < 1.0, "simulation fit {sim} vs {want}");
        assert!(f.one_step_fit >= sim - 0.5, "{} {sim}", f.one_step_fit);
        assert!(f.ratio < 1e-2, "rho {}", f.ratio);
        let w = whiteness(&f.residuals, &u[n - f.residuals.len()..], 25).unwrap();
        assert!(w.passes(), "{w:?}");
        // A wrong model (gain halved) leaves residuals correlated with u.
        let wrong = StateSpace::new(
            sys.a.clone(),
            sys.b.clone(),
            &sys.c * 0.5,
            sys.d.clone(),
            0.1,
        )
        .unwrap();
        let fw = predictive_fit(&wrong, &u, &y, 5).unwrap();
        let ww = whiteness(&fw.residuals, &u[n - fw.residuals.len()..], 25).unwrap();
        assert!(!ww.passes() && ww.cross_q > ww.cross_q_limit, "{ww:?}");
        // chi-square(25) 99% quantile is 44.314.
        assert!((chi2_99(25) - 44.314).abs() < 0.1, "{}", chi2_99(25));
        assert!(fw.simulation_fit.unwrap() < sim - 20.0);
    }

    #[test]
    fn an_unstable_model_is_fitted_through_its_predictor() {
        // An unstable plant (|z| = 1.019) held by feedback u = uw + 0.3 y
        // (closed-loop radius 0.972): the record is bounded, the model's
        // simulation is not.
        let a = array![[1.02 * 0.95, -1.02 * 0.31], [1.02 * 0.31, 1.02 * 0.95]];
        let sys = StateSpace::new(
            a,
            array![[1.0], [0.0]],
            array![[0.0, 1.0]],
            array![[0.0]],
            0.1,
        )
        .unwrap();
        let n = 3000;
        let uw = noise(n, 3);
        let v = noise(n, 4);
        let (mut x, mut u, mut y) = (Array1::<f64>::zeros(2), vec![0.0; n], vec![0.0; n]);
        for k in 0..n {
            y[k] = sys.c.row(0).dot(&x) + 0.01 * v[k];
            u[k] = uw[k] + 0.3 * y[k];
            x = sys.a.dot(&x) + &(&sys.b.column(0) * u[k]);
        }
        assert!(y.iter().all(|v| v.abs() < 100.0), "the loop is unstable");
        let f = predictive_fit(&sys, &u, &y, 10).unwrap();
        assert!(f.simulation_fit.is_none());
        // Measured 99.9 / 99.9: the record is the model's own.
        assert!(f.one_step_fit > 99.0 && f.horizon_fit.1 > 99.0, "{f:?}");
        let poles = pole_table(&sys).unwrap();
        assert_eq!(poles.len(), 1);
        assert!(poles[0].growth_rate > 0.0 && poles[0].damping < 0.0);
        let want = (0.31f64).atan2(0.95) / (std::f64::consts::TAU * 0.1);
        assert!((poles[0].freq - want).abs() < 1e-12);
    }
}
