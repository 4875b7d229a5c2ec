//! OKID and OCID (Appendix B; Juang, Applied System Identification, ch. 8).
//!
//! Observer form: y(k) = D u(k) + sum_{i=1..P} [U_i R_i] [u(k-i); y(k-i)],
//! with U_i = C Abar^(i-1) (B + G D) and R_i = -C Abar^(i-1) G (raw blocks).
//! Least squares gives them; the plant's Markov parameters follow from
//! Y_0 = D, Y_k = U_k + sum_{i=1..min(k,P)} R_i Y_(k-i) (note the plus sign
//! with the raw R_i; U_k = 0 for k > P). The observer makes Abar stable, so
//! this works for closed-loop data from an open-loop unstable plant, with the
//! measured plant input u = uw - uf.

use crate::error::{ControlError, Result};
use crate::linalg;
use crate::markov::check_record;
use ndarray::{Array2, Array3, Axis, s};

#[derive(Debug, Clone, PartialEq)]
pub struct OkidOptions {
    /// Observer order P (horizon of the observer Markov parameters). Keep it
    /// several times the model order.
    pub observer_order: usize,
    /// Number K of plant Markov parameters to return beyond Y_0.
    pub n_markov: usize,
    /// Remove the operating-point mean of every channel first.
    pub remove_mean: bool,
}

#[derive(Debug, Clone)]
pub struct OkidResult {
    /// Plant Markov parameters Y_0..Y_K, (K+1) x q x p.
    pub markov: Array3<f64>,
    /// Observer-gain Markov parameters C Abar^(k-1) G ... as C A^(k-1) G,
    /// k = 1..K, K x q x q (index 0 holds k = 1).
    pub observer_markov: Array3<f64>,
    /// RMS of the regression residual relative to the RMS of y.
    pub relative_residual: f64,
}

#[derive(Debug, Clone)]
pub struct OcidResult {
    /// The open-loop plant from u = uw - uf to y.
    pub plant: OkidResult,
    /// The controller from y to uf: Yc_0 = Dc, Yc_k = Cc Ac^(k-1) Bc,
    /// (K+1) x p x q.
    pub controller_markov: Array3<f64>,
}

/// `a` with each column's mean removed (OKID's operating point).
pub fn demean(a: &Array2<f64>) -> Array2<f64> {
    let m = a.mean_axis(Axis(0)).expect("non-empty");
    a - &m
}

/// Observer Markov parameters by least squares. Returns D (q x p) and the
/// blocks U_i (q x p), R_i (q x q), i = 1..P.
#[allow(clippy::type_complexity)]
fn observer_fit(
    u: &Array2<f64>,
    y: &Array2<f64>,
    big_p: usize,
) -> Result<(Array2<f64>, Vec<Array2<f64>>, Vec<Array2<f64>>, f64)> {
    let (n, p, q) = (u.nrows(), u.ncols(), y.ncols());
    if big_p == 0 {
        return Err(ControlError::invalid("observer order must be at least 1"));
    }
    let m = p + q;
    let cols = p + big_p * m;
    let rows = n.saturating_sub(big_p);
    if rows < cols {
        return Err(ControlError::invalid(format!(
            "record too short for the requested horizon: observer order {big_p} with {p} \
             input(s) and {q} output(s) needs {cols} unknowns per output, so more than {} \
             samples (about 10 times that for a good fit); the record has {n}",
            cols + big_p
        )));
    }
    let phi = regressors(u, y, big_p, big_p..n);
    let rhs = y.slice(s![big_p.., ..]).to_owned();
    let theta = linalg::lstsq(&phi, &rhs)?; // cols x q
    let res = &rhs - &phi.dot(&theta);
    let rms =
        |a: &Array2<f64>| (a.iter().map(|v| v * v).sum::<f64>() / a.len().max(1) as f64).sqrt();
    let ry = rms(&rhs);
    let rel = if ry > 0.0 { rms(&res) / ry } else { 0.0 };
    let t = theta.t(); // q x cols
    let d = t.slice(s![.., ..p]).to_owned();
    let mut ub = Vec::with_capacity(big_p);
    let mut rb = Vec::with_capacity(big_p);
    for i in 1..=big_p {
        let o = p + (i - 1) * m;
        ub.push(t.slice(s![.., o..o + p]).to_owned());
        rb.push(t.slice(s![.., o + p..o + m]).to_owned());
    }
    Ok((d, ub, rb, rel))
}

/// The observer regression's rows for samples `rows` (each k >= `big_p`):
/// [u(k), u(k-1), y(k-1), ..., u(k-P), y(k-P)].
pub(crate) fn regressors(
    u: &Array2<f64>,
    y: &Array2<f64>,
    big_p: usize,
    rows: std::ops::Range<usize>,
) -> Array2<f64> {
    let (p, m) = (u.ncols(), u.ncols() + y.ncols());
    let mut phi = Array2::zeros((rows.len(), p + big_p * m));
    for (r, k) in rows.enumerate() {
        let mut row = phi.row_mut(r);
        row.slice_mut(s![..p]).assign(&u.row(k));
        for i in 1..=big_p {
            let o = p + (i - 1) * m;
            row.slice_mut(s![o..o + p]).assign(&u.row(k - i));
            row.slice_mut(s![o + p..o + m]).assign(&y.row(k - i));
        }
    }
    phi
}

/// OKID: plant Markov parameters from one input-output record (u: N x p,
/// y: N x q), open or closed loop (with u the measured plant input).
pub fn okid(u: &Array2<f64>, y: &Array2<f64>, opt: &OkidOptions) -> Result<OkidResult> {
    check_record(u, y, "the record")?;
    let (u, y) = if opt.remove_mean {
        (demean(u), demean(y))
    } else {
        (u.clone(), y.clone())
    };
    let big_p = opt.observer_order;
    let (d, ub, rb, rel) = observer_fit(&u, &y, big_p)?;
    let (q, p) = d.dim();
    let kk = opt.n_markov;
    let mut markov = Array3::zeros((kk + 1, q, p));
    markov.slice_mut(s![0, .., ..]).assign(&d);
    for k in 1..=kk {
        let mut yk = if k <= big_p {
            ub[k - 1].clone()
        } else {
            Array2::zeros((q, p))
        };
        for i in 1..=k.min(big_p) {
            yk = yk + rb[i - 1].dot(&markov.slice(s![k - i, .., ..]));
        }
        markov.slice_mut(s![k, .., ..]).assign(&yk);
    }
    // Observer-gain sequence: Yo_1 = -R_1, Yo_k = -R_k + sum_{i<k} R_i Yo_(k-i).
    let mut obs = Array3::zeros((kk, q, q));
    for k in 1..=kk {
        let mut yo = if k <= big_p {
            -&rb[k - 1]
        } else {
            Array2::zeros((q, q))
        };
        for i in 1..k.min(big_p + 1) {
            yo = yo + rb[i - 1].dot(&obs.slice(s![k - i - 1, .., ..]));
        }
        obs.slice_mut(s![k - 1, .., ..]).assign(&yo);
    }
    if markov.iter().any(|v| !v.is_finite()) {
        return Err(ControlError::Numerical(
            "the Markov recursion overflowed; lower the number of Markov parameters".into(),
        ));
    }
    Ok(OkidResult {
        markov,
        observer_markov: obs,
        relative_residual: rel,
    })
}

/// The shapes a closed-loop record must have (uw and uf alike, y as long).
fn check_closed_loop(y: &Array2<f64>, uw: &Array2<f64>, uf: &Array2<f64>) -> Result<()> {
    if uw.dim() != uf.dim() {
        return Err(ControlError::invalid(format!(
            "uw is {:?} but uf is {:?}: they must have the same shape",
            uw.dim(),
            uf.dim()
        )));
    }
    check_record(uw, y, "the closed-loop record (uw)")
}

/// The controller's Markov parameters y -> uf (both OCID routes). uf may be
/// zero before a controller switches on, but a controller that never acts
/// has nothing to identify: zeros then.
fn controller_markov(y: &Array2<f64>, uf: &Array2<f64>, opt: &OkidOptions) -> Result<Array3<f64>> {
    if uf.iter().all(|&v| v == uf[[0, 0]]) {
        Ok(Array3::zeros((opt.n_markov + 1, uf.ncols(), y.ncols())))
    } else {
        Ok(okid(y, uf, opt)?.markov)
    }
}

/// OCID for a closed-loop record with u = uw - uf: the open-loop plant from
/// u to y (OKID on the measured u, y), and the controller from y to uf.
/// The controller's sequence comes from the same observer regression with y
/// as its input and uf as its output: uf is a deterministic function of the
/// recorded y (the measurement the controller saw), so this fit is exact for
/// any LTI controller and needs no deconvolution through the plant.
pub fn ocid(
    y: &Array2<f64>,
    uw: &Array2<f64>,
    uf: &Array2<f64>,
    opt: &OkidOptions,
) -> Result<OcidResult> {
    check_closed_loop(y, uw, uf)?;
    let u = uw - uf;
    let plant = okid(&u, y, opt)?;
    let ctrl = controller_markov(y, uf, opt)?;
    Ok(OcidResult {
        plant,
        controller_markov: ctrl,
    })
}

/// OCID through the closed loop (the indirect route): OKID from the
/// external forcing uw to the stacked [y; u] gives the closed-loop Markov
/// parameters Gy_k (uw -> y) and Gu_k (uw -> u), and the plant is
/// P = Gy Gu^-1, by deconvolution:
/// Y_k = (Gy_k - sum_{i<k} Y_i Gu_(k-i)) Gu_0^-1.
///
/// Why a second route: [`ocid`] regresses y on the measured u = uw - uf.
/// When the stabilizer's output uf is a noise-free function of past y and
/// much larger than uw (a high-gain dynamic phasor on the cavity: uf std
/// 0.14 against uw std 0.01), the part of u that past y does not explain is
/// only uw, the regressor is nearly collinear (condition number 1e15 at
/// horizon 30) and the recovered Markov parameters overflow. Here the
/// regressor is the exogenous uw and past [y; u]: well posed, since uw is
/// independent of the measurement noise. The closed loop is stable, so a
/// short horizon suffices; the deconvolution restores the unstable plant.
/// The controller part is [`ocid`]'s (y -> uf).
pub fn ocid_indirect(
    y: &Array2<f64>,
    uw: &Array2<f64>,
    uf: &Array2<f64>,
    opt: &OkidOptions,
) -> Result<OcidResult> {
    check_closed_loop(y, uw, uf)?;
    let (q, p) = (y.ncols(), uw.ncols());
    let u = uw - uf;
    let stacked = ndarray::concatenate(Axis(1), &[y.view(), u.view()])
        .map_err(|e| ControlError::invalid(e.to_string()))?;
    let cl = okid(uw, &stacked, opt)?;
    let kk = opt.n_markov;
    let gu0 = cl.markov.slice(s![0, q.., ..]).to_owned();
    let gu0_inv = linalg::inv(&gu0)?;
    let mut markov = Array3::zeros((kk + 1, q, p));
    for k in 0..=kk {
        let mut acc = cl.markov.slice(s![k, ..q, ..]).to_owned();
        for i in 0..k {
            acc = acc
                - markov
                    .slice(s![i, .., ..])
                    .dot(&cl.markov.slice(s![k - i, q.., ..]));
        }
        markov.slice_mut(s![k, .., ..]).assign(&acc.dot(&gu0_inv));
    }
    if markov.iter().any(|v| !v.is_finite()) {
        return Err(ControlError::Numerical(
            "the deconvolution of the closed-loop Markov parameters overflowed; lower the \
             number of Markov parameters"
                .into(),
        ));
    }
    let ctrl = controller_markov(y, uf, opt)?;
    Ok(OcidResult {
        plant: OkidResult {
            markov,
            observer_markov: Array3::zeros((kk, q, q)),
            relative_residual: cl.relative_residual,
        },
        controller_markov: ctrl,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::era::{EraOptions, era};
    use crate::linalg::eigvals;
    use crate::lti::StateSpace;
    use crate::markov::of_system;
    use crate::signals::white_noise;
    use ndarray::array;
    use num_complex::Complex64;

    fn pole_rel_err(truth: &[Complex64], est: &[Complex64]) -> f64 {
        truth
            .iter()
            .map(|x| {
                est.iter()
                    .map(|y| (x - y).norm() / x.norm())
                    .fold(f64::MAX, f64::min)
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn okid_open_loop_recovers_markov_parameters() {
        let sys = StateSpace::new(
            array![[0.8, 0.3], [-0.3, 0.8]],
            array![[1.0], [0.5]],
            array![[1.0, 0.0]],
            array![[0.2]],
            1.0,
        )
        .unwrap();
        let n = 4000;
        let u = Array2::from_shape_vec((n, 1), white_noise(n, 1.0, None, 1.0, 1)).unwrap();
        let y = sys.simulate(&u, None).unwrap();
        let r = okid(
            &u,
            &y,
            &OkidOptions {
                observer_order: 10,
                n_markov: 40,
                remove_mean: false,
            },
        )
        .unwrap();
        let e = (&r.markov - &of_system(&sys, 40))
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()));
        // Noise-free and a 2-state plant: the observer fit is exact (Abar is deadbeat-able).
        assert!(e < 1e-8, "{e}");
        assert!(r.relative_residual < 1e-8);
    }

    /// An open-loop unstable plant (pole 1.1) stabilized by a known
    /// first-order controller uf = Cc xc, xc+ = Ac xc + Bc ym, with sensor
    /// noise on ym and white forcing uw.
    #[test]
    fn ocid_recovers_unstable_plant_and_controller() {
        let a = array![
            [1.1, 0.0, 0.0],
            [0.0, 0.8 * 1.2f64.cos(), -0.8 * 1.2f64.sin()],
            [0.0, 0.8 * 1.2f64.sin(), 0.8 * 1.2f64.cos()]
        ];
        let plant = StateSpace::new(
            a,
            array![[1.0], [1.0], [0.0]],
            array![[1.0, 0.3, 0.2]],
            array![[0.0]],
            1.0,
        )
        .unwrap();
        let (ac, bc, cc) = (0.3, 1.0, 0.4);
        // Closed-loop state matrix [[A, -B Cc], [Bc C, Ac]] must be stable.
        let mut acl = Array2::zeros((4, 4));
        acl.slice_mut(s![..3, ..3]).assign(&plant.a);
        for i in 0..3 {
            acl[[i, 3]] = -plant.b[[i, 0]] * cc;
            acl[[3, i]] = bc * plant.c[[0, i]];
        }
        acl[[3, 3]] = ac;
        let rho = eigvals(&acl)
            .unwrap()
            .iter()
            .map(|z| z.norm())
            .fold(0.0, f64::max);
        assert!(
            rho < 0.99,
            "test setup: closed loop must be stable, rho = {rho}"
        );
        let n = 20000;
        let uw = white_noise(n, 1.0, None, 1.0, 31);
        let nz = white_noise(n, 0.02, None, 1.0, 32);
        let (mut x, mut xc) = (ndarray::Array1::<f64>::zeros(3), 0.0);
        let (mut ym, mut ufv) = (Array2::zeros((n, 1)), Array2::zeros((n, 1)));
        for k in 0..n {
            let yk = plant.c.row(0).dot(&x) + nz[k];
            let uf = cc * xc;
            let u = uw[k] - uf;
            ym[[k, 0]] = yk;
            ufv[[k, 0]] = uf;
            xc = ac * xc + bc * yk;
            x = plant.a.dot(&x) + &(plant.b.column(0).to_owned() * u);
        }
        let uwm = Array2::from_shape_vec((n, 1), uw).unwrap();
        let opt = OkidOptions {
            observer_order: 60,
            n_markov: 80,
            remove_mean: true,
        };
        // The indirect route on the same record.
        let ri = ocid_indirect(&ym, &uwm, &ufv, &opt).unwrap();
        let mi = era(&ri.plant.markov, 1.0, &EraOptions::order(3)).unwrap();
        let ei = pole_rel_err(&plant.poles().unwrap(), &mi.sys.poles().unwrap());
        eprintln!("indirect OCID plant pole rel err {ei:.2e}");
        // Measured 1.4e-4 (seed 31/32), as the direct route; its 1% bound.
        assert!(ei < 0.01, "{ei}");
        let r = ocid(&ym, &uwm, &ufv, &opt).unwrap();
        let model = era(&r.plant.markov, 1.0, &EraOptions::order(3)).unwrap();
        let e = pole_rel_err(&plant.poles().unwrap(), &model.sys.poles().unwrap());
        eprintln!(
            "OCID plant pole rel err {e:.2e}, poles {:?}",
            model.sys.poles().unwrap()
        );
        // Measured (seed 31/32): see the report; the contract asks 1%.
        assert!(e < 0.01, "{e}");
        let truth: Vec<f64> = (0..=20)
            .map(|k| {
                if k == 0 {
                    0.0
                } else {
                    cc * bc * ac.powi(k - 1)
                }
            })
            .collect();
        let ce = truth
            .iter()
            .enumerate()
            .map(|(k, t)| (r.controller_markov[[k, 0, 0]] - t).abs())
            .fold(0.0, f64::max);
        eprintln!("controller Markov max abs err {ce:.2e}");
        assert!(ce < 1e-6, "{ce}");
    }

    #[test]
    fn short_records_are_rejected() {
        let u = Array2::from_shape_fn((50, 1), |(k, _)| (k as f64).sin());
        let y = u.clone();
        let e = okid(
            &u,
            &y,
            &OkidOptions {
                observer_order: 30,
                n_markov: 10,
                remove_mean: true,
            },
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("too short"), "{e}");
    }
}
