//! A discrete state-space model from frequency-response data: the
//! frequency-domain subspace method of McKelvey, Akcay & Ljung ("Subspace-
//! based multivariable system identification from frequency response
//! data", IEEE TAC 41(7), 1996), then ERA on the fit's Markov parameters
//! for the balanced realization the time-domain route gives.
//!
//! Why this method and not the Loewner framework: it needs no pairing of
//! the frequencies into left and right sets, it takes arbitrary (not only
//! uniform) frequencies, the real-valued stacking keeps the model real, and
//! its order is read off singular values as ERA's is, so one order rule
//! (a fixed order or an energy fraction) serves both routes. Written by
//! hand: no Rust crate implements frequency-domain subspace identification.
//!
//! The method. At z_k = exp(i w_k dt), G(z_k) = D + C (z_k I - A)^-1 B
//! gives, for r block rows, W_r(z_k) G(z_k) = O_r X(z_k) + Gamma W_r(z_k)
//! with W_r(z) = [1, z, ..., z^(r-1)]^T (x) I and O_r the extended
//! observability matrix. Stacking the frequencies' columns (real and
//! imaginary parts side by side: the conjugate frequencies) and removing
//! the input part by an LQ projection leaves O_r's column space, from
//! which C is the first block row and A solves the shift equation. B and D
//! then make a linear least-squares problem in the data.

use crate::era::{EraOptions, Order, era};
use crate::error::{ControlError, Result};
use crate::linalg::{self, from_faer, lstsq, to_faer};
use crate::lti::StateSpace;
use crate::markov;
use ndarray::{Array1, Array2, s};
use num_complex::Complex64;
use std::f64::consts::PI;

/// Frequency-response samples of a q x m system.
#[derive(Debug, Clone)]
pub struct FrfData {
    /// Frequencies (cycles per unit time), each in (0, 1 / (2 dt)].
    pub freqs_hz: Vec<f64>,
    /// G(exp(i 2 pi f dt)) at each frequency, q x m.
    pub response: Vec<Array2<Complex64>>,
    /// Optional weight per frequency (e.g. the coherence): the fit's
    /// residual at that frequency counts with this factor.
    pub weights: Option<Vec<f64>>,
    /// Sampling interval of the discrete model to fit.
    pub dt: f64,
}

/// How the order is chosen and how many block rows the subspace step uses.
#[derive(Debug, Clone, PartialEq)]
pub struct FrfOptions {
    pub order: Order,
    /// Block rows r (default: 2 n + 2 for a fixed order n, else 30; at most
    /// what the data allow, 2 M m / (m + q) - 1 for M frequencies).
    pub block_rows: Option<usize>,
}

#[derive(Debug, Clone)]
pub struct FrfFit {
    /// The balanced model (ERA on the fit's Markov parameters).
    pub sys: StateSpace,
    /// Singular values of the projected data, descending: their drop marks
    /// the order, as the Hankel singular values do in ERA.
    pub subspace_singular_values: Vec<f64>,
    /// Hankel singular values of the balanced model.
    pub hankel_singular_values: Array1<f64>,
    /// Block rows used.
    pub block_rows: usize,
    /// Weighted relative error of the fit over the data,
    /// sqrt(sum_k w_k^2 |G_k - G(z_k)|_F^2 / sum_k w_k^2 |G_k|_F^2).
    pub relative_error: f64,
}

impl FrfData {
    fn check(&self) -> Result<(usize, usize)> {
        let bad = |m: String| Err(ControlError::InvalidInput(m));
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return bad(format!("frf: dt {} must be positive and finite", self.dt));
        }
        let n = self.freqs_hz.len();
        if n != self.response.len() {
            return bad(format!(
                "frf: {} frequencies but {} responses",
                n,
                self.response.len()
            ));
        }
        let Some(first) = self.response.first() else {
            return bad("frf: no frequency-response data".into());
        };
        let (q, m) = first.dim();
        if q == 0 || m == 0 {
            return bad("frf: an empty response matrix".into());
        }
        let nyq = 0.5 / self.dt;
        for (k, (&f, g)) in self.freqs_hz.iter().zip(&self.response).enumerate() {
            if !(f.is_finite() && f > 0.0 && f <= nyq * (1.0 + 1e-12)) {
                return bad(format!(
                    "frf: frequency {k} is {f:.6e}; expected 0 < f <= the Nyquist frequency {nyq:.6e} (1 / (2 dt))"
                ));
            }
            if g.dim() != (q, m) {
                return bad(format!(
                    "frf: response {k} is {:?}, the first is {q} x {m}",
                    g.dim()
                ));
            }
            if g.iter().any(|v| !v.re.is_finite() || !v.im.is_finite()) {
                return bad(format!("frf: response {k} is not finite"));
            }
        }
        if let Some(w) = &self.weights {
            if w.len() != n {
                return bad(format!("frf: {} weights for {n} frequencies", w.len()));
            }
            if let Some(k) = w.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
                return bad(format!("frf: weight {k} is {}; expected >= 0", w[k]));
            }
            if w.iter().all(|v| *v == 0.0) {
                return bad("frf: every weight is zero".into());
            }
        }
        let mut f = self.freqs_hz.clone();
        f.sort_by(f64::total_cmp);
        if let Some(w) = f.windows(2).find(|w| w[1] - w[0] <= 1e-12 * w[1]) {
            return bad(format!("frf: frequency {:.6e} appears twice", w[0]));
        }
        Ok((q, m))
    }

    fn weight(&self, k: usize) -> f64 {
        self.weights.as_ref().map_or(1.0, |w| w[k])
    }

    fn z(&self, k: usize) -> Complex64 {
        Complex64::from_polar(1.0, 2.0 * PI * self.freqs_hz[k] * self.dt)
    }
}

/// Fits a balanced discrete model to frequency-response data.
pub fn fit(data: &FrfData, opt: &FrfOptions) -> Result<FrfFit> {
    let (q, m) = data.check()?;
    let big_m = data.freqs_hz.len();
    let r_max = (2 * big_m * m / (m + q)).saturating_sub(1);
    let r = match (opt.block_rows, &opt.order) {
        (Some(r), _) => r,
        (None, Order::Fixed(n)) => (2 * n + 2).min(r_max),
        (None, _) => 30.min(r_max),
    };
    if r < 2 || r > r_max {
        return Err(ControlError::InvalidInput(format!(
            "frf: {r} block rows; {big_m} frequencies of a {q} x {m} system allow 2..={r_max} \
             (2 M m / (m + q) - 1): give more frequencies or fewer block rows"
        )));
    }
    let (basis, sv) = observability_basis(data, r, q, m)?;
    let n = choose_order(&opt.order, &sv, r * q)?;
    let (a, c) = shift_solution(&basis, n, q, r)?;
    let (b, d) = input_matrices(data, &a, &c, q, m)?;
    let raw = StateSpace::new(a, b, c, d, data.dt)?;
    let (sys, hsv) = balanced(&raw, n)?;
    let relative_error = fit_error(data, &sys)?;
    Ok(FrfFit {
        sys,
        subspace_singular_values: sv,
        hankel_singular_values: hsv,
        block_rows: r,
        relative_error,
    })
}

/// The left singular vectors and singular values of the data's output
/// part with the input part projected out (the LQ factor L22).
fn observability_basis(
    data: &FrfData,
    r: usize,
    q: usize,
    m: usize,
) -> Result<(Array2<f64>, Vec<f64>)> {
    let big_m = data.freqs_hz.len();
    // Rows: [U; Y] (r m + r q); columns: 2 M m (real, then imaginary parts).
    let (ru, ry) = (r * m, r * q);
    let mut h = Array2::<f64>::zeros((ru + ry, 2 * big_m * m));
    for k in 0..big_m {
        let (z, w, g) = (data.z(k), data.weight(k), &data.response[k]);
        let mut zi = Complex64::new(w, 0.0);
        for i in 0..r {
            for j in 0..m {
                let (cr, ci) = (k * m + j, (big_m + k) * m + j);
                h[[i * m + j, cr]] = zi.re;
                h[[i * m + j, ci]] = zi.im;
                for l in 0..q {
                    let v = zi * g[[l, j]];
                    h[[ru + i * q + l, cr]] = v.re;
                    h[[ru + i * q + l, ci]] = v.im;
                }
            }
            zi *= z;
        }
    }
    // LQ of h through the QR of its transpose: h^T = Q R, L = R^T.
    let ht = to_faer(&h.t().to_owned());
    let qr = ht.qr();
    let rr = from_faer(qr.thin_R());
    let l22 = rr.slice(s![ru..ru + ry, ru..ru + ry]).t().to_owned();
    let (u, sv, _) = linalg::svd(&l22)?;
    Ok((u, sv.to_vec()))
}

fn choose_order(order: &Order, sv: &[f64], most: usize) -> Result<usize> {
    let n = match order {
        Order::Fixed(n) => *n,
        Order::Energy(frac) => {
            let total: f64 = sv.iter().sum();
            let mut acc = 0.0;
            sv.iter()
                .position(|s| {
                    acc += s;
                    acc >= frac * total
                })
                .map_or(sv.len(), |i| i + 1)
        }
    };
    if n == 0 || n >= most {
        return Err(ControlError::InvalidInput(format!(
            "frf: order {n}; the block rows allow 1..{} (fewer than r q = {most}): give more block rows",
            most.saturating_sub(1)
        )));
    }
    Ok(n)
}

/// C from the first block row of the observability basis, A from its
/// shift equation O_up A = O_down (least squares).
fn shift_solution(
    basis: &Array2<f64>,
    n: usize,
    q: usize,
    r: usize,
) -> Result<(Array2<f64>, Array2<f64>)> {
    let o = basis.slice(s![.., ..n]);
    let c = o.slice(s![..q, ..]).to_owned();
    let up = o.slice(s![..(r - 1) * q, ..]).to_owned();
    let down = o.slice(s![q.., ..]).to_owned();
    Ok((lstsq(&up, &down)?, c))
}

/// B and D by weighted least squares on G_k = D + C (z_k I - A)^-1 B, one
/// input column at a time (real and imaginary parts stacked).
fn input_matrices(
    data: &FrfData,
    a: &Array2<f64>,
    c: &Array2<f64>,
    q: usize,
    m: usize,
) -> Result<(Array2<f64>, Array2<f64>)> {
    let n = a.nrows();
    let big_m = data.freqs_hz.len();
    let mut lhs = Array2::<f64>::zeros((2 * big_m * q, n + q));
    let mut rhs = Array2::<f64>::zeros((2 * big_m * q, m));
    for k in 0..big_m {
        let (z, w) = (data.z(k), data.weight(k));
        // C (z I - A)^-1, from the transposed solve (z I - A)^T X = C^T.
        let resolvent = c_resolvent(a, c, z)?;
        for l in 0..q {
            let (re, im) = (2 * (k * q + l), 2 * (k * q + l) + 1);
            for i in 0..n {
                lhs[[re, i]] = w * resolvent[[l, i]].re;
                lhs[[im, i]] = w * resolvent[[l, i]].im;
            }
            lhs[[re, n + l]] = w;
            for j in 0..m {
                rhs[[re, j]] = w * data.response[k][[l, j]].re;
                rhs[[im, j]] = w * data.response[k][[l, j]].im;
            }
        }
    }
    let x = lstsq(&lhs, &rhs)?;
    Ok((
        x.slice(s![..n, ..]).to_owned(),
        x.slice(s![n.., ..]).to_owned(),
    ))
}

/// C (z I - A)^-1 for a complex z, through a real 2n x 2n solve of the
/// transposed system.
fn c_resolvent(a: &Array2<f64>, c: &Array2<f64>, z: Complex64) -> Result<Array2<Complex64>> {
    let n = a.nrows();
    // (z I - A)^T X = C^T with X = Xr + i Xi: [[Re, -Im], [Im, Re]] blocks.
    let mut big = Array2::<f64>::zeros((2 * n, 2 * n));
    for i in 0..n {
        for j in 0..n {
            let v = if i == j { z.re } else { 0.0 } - a[[j, i]];
            big[[i, j]] = v;
            big[[n + i, n + j]] = v;
        }
        big[[i, n + i]] = -z.im;
        big[[n + i, i]] = z.im;
    }
    let q = c.nrows();
    let mut rhs = Array2::<f64>::zeros((2 * n, q));
    rhs.slice_mut(s![..n, ..]).assign(&c.t());
    let x = linalg::solve(&big, &rhs)?;
    Ok(Array2::from_shape_fn((q, n), |(l, i)| {
        Complex64::new(x[[i, l]], x[[n + i, l]])
    }))
}

/// The balanced realization of ERA on the model's own Markov parameters
/// (exact, of rank n): the realization `cavity identify` writes.
fn balanced(raw: &StateSpace, n: usize) -> Result<(StateSpace, Array1<f64>)> {
    let k = (20 * n).max(200);
    let mk = markov::of_system(raw, k);
    if mk.iter().any(|v| !v.is_finite()) {
        return Err(ControlError::Numerical(format!(
            "frf: the fitted model's Markov parameters overflow within {k} steps (spectral radius {:.4}); \
             the data do not describe a model of order {n}",
            raw.spectral_radius()?
        )));
    }
    let e = era(&mk, raw.dt, &EraOptions::order(n))?;
    Ok((e.sys, e.hankel_singular_values.slice(s![..n]).to_owned()))
}

fn fit_error(data: &FrfData, sys: &StateSpace) -> Result<f64> {
    let ev = sys.evaluator()?;
    let (mut num, mut den) = (0.0, 0.0);
    for k in 0..data.freqs_hz.len() {
        let w2 = data.weight(k).powi(2);
        let g = ev.eval(data.z(k))?;
        num += w2
            * (&g - &data.response[k])
                .iter()
                .map(|v| v.norm_sqr())
                .sum::<f64>();
        den += w2 * data.response[k].iter().map(|v| v.norm_sqr()).sum::<f64>();
    }
    Ok((num / den.max(f64::MIN_POSITIVE)).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::okid::{OkidOptions, okid};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    fn gauss(rng: &mut ChaCha8Rng) -> f64 {
        StandardNormal.sample(rng)
    }

    /// A 6-state SISO system: three modes at |z| 0.999, 0.98, 0.9.
    fn six_state() -> StateSpace {
        let modes: [(f64, f64); 3] = [(0.999, 0.3), (0.98, 0.9), (0.9, 2.0)];
        let mut a = Array2::zeros((6, 6));
        for (i, &(r, th)) in modes.iter().enumerate() {
            let (sn, cs) = th.sin_cos();
            a[[2 * i, 2 * i]] = r * cs;
            a[[2 * i, 2 * i + 1]] = -r * sn;
            a[[2 * i + 1, 2 * i]] = r * sn;
            a[[2 * i + 1, 2 * i + 1]] = r * cs;
        }
        let b = Array2::from_shape_vec((6, 1), vec![1.0, 0.0, 0.5, 0.2, 0.3, 0.0]).unwrap();
        let c = Array2::from_shape_vec((1, 6), vec![0.2, 1.0, 0.0, 0.7, 0.4, 0.1]).unwrap();
        let d = Array2::from_elem((1, 1), 0.05);
        StateSpace::new(a, b, c, d, 0.01).unwrap()
    }

    fn frf_of(sys: &StateSpace, freqs: &[f64]) -> FrfData {
        let ev = sys.evaluator().unwrap();
        let response = freqs
            .iter()
            .map(|f| {
                ev.eval(Complex64::from_polar(1.0, 2.0 * PI * f * sys.dt))
                    .unwrap()
            })
            .collect();
        FrfData {
            freqs_hz: freqs.to_vec(),
            response,
            weights: None,
            dt: sys.dt,
        }
    }

    fn fit6(data: &FrfData) -> FrfFit {
        let opt = FrfOptions {
            order: Order::Fixed(6),
            block_rows: None,
        };
        fit(data, &opt).unwrap()
    }

    fn sorted_poles(sys: &StateSpace) -> Vec<Complex64> {
        let mut p = sys.poles().unwrap();
        p.sort_by(|x, y| (x.im, x.re).partial_cmp(&(y.im, y.re)).unwrap());
        p
    }

    fn max_pole_error(a: &StateSpace, b: &StateSpace) -> f64 {
        let (pa, pb) = (sorted_poles(a), sorted_poles(b));
        assert_eq!(pa.len(), pb.len());
        pa.iter()
            .zip(&pb)
            .map(|(x, y)| (x - y).norm())
            .fold(0.0, f64::max)
    }

    #[test]
    fn noise_free_frf_gives_the_poles_to_1e_6() {
        let truth = six_state();
        // 200 log-spaced frequencies from 0.1 Hz to Nyquist (50 Hz).
        let freqs: Vec<f64> = (0..200)
            .map(|i| 0.1 * (500f64).powf(i as f64 / 199.0))
            .collect();
        let data = frf_of(&truth, &freqs);
        let fit = fit6(&data);
        let err = max_pole_error(&fit.sys, &truth);
        // Measured: 2.2e-15 (fit error 2.2e-13, seventh singular value
        // 1.5e-13 of the sixth); the target is 1e-6.
        assert!(err < 1e-6, "pole error {err:.3e}");
        assert!(
            fit.relative_error < 1e-8,
            "fit error {:.3e}",
            fit.relative_error
        );
        // The subspace singular values drop after the sixth.
        let sv = &fit.subspace_singular_values;
        assert!(sv[6] < 1e-8 * sv[5], "{:?}", &sv[..8]);
        // The energy rule finds the order from the same drop.
        let e = fit_energy(&data);
        assert_eq!(e.sys.n_states(), 6);
    }

    fn fit_energy(data: &FrfData) -> FrfFit {
        fit(
            data,
            &FrfOptions {
                order: Order::Energy(0.999999),
                block_rows: None,
            },
        )
        .unwrap()
    }

    #[test]
    fn uniform_and_arbitrary_frequencies_and_two_outputs() {
        let mut truth = six_state();
        truth.c = Array2::from_shape_vec(
            (2, 6),
            vec![0.2, 1.0, 0.0, 0.7, 0.4, 0.1, 0.0, 0.3, 1.0, 0.0, 0.0, 0.5],
        )
        .unwrap();
        truth.d = Array2::from_shape_vec((2, 1), vec![0.05, 0.0]).unwrap();
        // Frequencies in no order, unevenly spaced.
        let freqs: Vec<f64> = (1..=150)
            .map(|i| 50.0 * ((i * 37) % 151) as f64 / 151.0)
            .collect();
        let data = frf_of(&truth, &freqs);
        let fit = fit6(&data);
        assert!(max_pole_error(&fit.sys, &truth) < 1e-6);
        assert_eq!(fit.sys.n_outputs(), 2);
    }

    #[test]
    fn an_unstable_plant_is_fitted_too() {
        // The cavity's plants are unstable: the FRF of an unstable model
        // (as a closed-loop measurement deconvolves it) fits the same way.
        let mut truth = six_state();
        let g = 1.01 / 0.999;
        for i in 0..2 {
            for j in 0..2 {
                truth.a[[i, j]] *= g;
            }
        }
        let freqs: Vec<f64> = (1..=300).map(|i| 50.0 * i as f64 / 300.0).collect();
        let fit = fit6(&frf_of(&truth, &freqs));
        assert!(max_pole_error(&fit.sys, &truth) < 1e-6);
        assert!(fit.sys.spectral_radius().unwrap() > 1.0);
    }

    #[test]
    fn noisy_frf_against_the_truth_and_the_time_domain_route() {
        // The Fig. 5 figures (median magnitude and phase errors over the
        // band) of a fit to a noisy FRF (1% complex noise relative to |G|
        // at each of 400 frequencies), against the truth and against OKID +
        // ERA on a noisy record of the same system (8,000 samples of white
        // input, output noise at 40 dB SNR).
        let truth = six_state();
        let freqs: Vec<f64> = (1..=400).map(|i| 50.0 * i as f64 / 400.0).collect();
        let mut data = frf_of(&truth, &freqs);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for g in &mut data.response {
            for v in g.iter_mut() {
                let e = Complex64::new(gauss(&mut rng), gauss(&mut rng)) * (0.01 / 2f64.sqrt());
                *v *= Complex64::new(1.0, 0.0) + e;
            }
        }
        let f = fit6(&data);
        let band: Vec<f64> = (1..=100).map(|i| 20.0 * i as f64 / 100.0).collect();
        let (mag, phase) = fig5(&f.sys, &truth, &band);
        let n = 8000;
        let u = Array2::from_shape_fn((n, 1), |_| gauss(&mut rng));
        let mut y = truth.simulate(&u, None).unwrap();
        let std = y.std(0.0);
        y.mapv_inplace(|v| v + 0.01 * std * gauss(&mut rng));
        let opt = OkidOptions {
            observer_order: 60,
            n_markov: 120,
            remove_mean: true,
        };
        let t = era(
            &okid(&u, &y, &opt).unwrap().markov,
            truth.dt,
            &EraOptions::order(6),
        )
        .unwrap();
        let (tmag, tphase) = fig5(&t.sys, &truth, &band);
        let (xmag, xphase) = fig5(&f.sys, &t.sys, &band);
        // Measured (seed 5): FRF route 0.0028 / 0.16 deg against the truth,
        // the time route 0.00048 / 0.032 deg, the two models 0.0039 / 0.17
        // deg apart, the FRF route's poles within 3.7e-4. The unweighted
        // subspace step carries part of the FRF noise into A, with no
        // iterative refinement after it; the bounds are 2x the measures.
        assert!(
            mag < 0.006 && phase < 0.35,
            "FRF route {mag:.4} / {phase:.2} deg"
        );
        assert!(
            tmag < 0.001 && tphase < 0.07,
            "time route {tmag:.4} / {tphase:.3} deg"
        );
        assert!(
            xmag < 0.008 && xphase < 0.35,
            "FRF vs time {xmag:.4} / {xphase:.2} deg"
        );
        assert!(max_pole_error(&f.sys, &truth) < 7.5e-4);
    }

    /// Median over the band of ||G| - |H|| / |H| and |arg(G / H)| (degrees).
    fn fig5(g: &StateSpace, h: &StateSpace, band: &[f64]) -> (f64, f64) {
        let (gg, hh) = (g.freqresp(band).unwrap(), h.freqresp(band).unwrap());
        let median = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let pairs: Vec<(Complex64, Complex64)> = gg
            .iter()
            .zip(&hh)
            .map(|(x, y)| (x[[0, 0]], y[[0, 0]]))
            .collect();
        (
            median(
                pairs
                    .iter()
                    .map(|(x, y)| (x.norm() - y.norm()).abs() / y.norm())
                    .collect(),
            ),
            median(
                pairs
                    .iter()
                    .map(|(x, y)| (x / y).arg().abs().to_degrees())
                    .collect(),
            ),
        )
    }

    #[test]
    fn bad_data_are_refused_with_the_reason() {
        let truth = six_state();
        let mut d = frf_of(&truth, &[1.0, 2.0, 3.0]);
        let o = FrfOptions {
            order: Order::Fixed(6),
            block_rows: None,
        };
        let e = fit(&d, &o).unwrap_err().to_string();
        assert!(e.contains("block rows"), "{e}");
        d.freqs_hz[1] = 60.0;
        let e = fit(&d, &o).unwrap_err().to_string();
        assert!(e.contains("Nyquist"), "{e}");
        d.freqs_hz[1] = 1.0;
        let e = fit(&d, &o).unwrap_err().to_string();
        assert!(e.contains("twice"), "{e}");
        d.freqs_hz[1] = 2.0;
        d.response[2][[0, 0]] = Complex64::new(f64::NAN, 0.0);
        assert!(fit(&d, &o).unwrap_err().to_string().contains("not finite"));
    }
}
