//! Discrete-time linear time-invariant systems in state-space form.
//!
//! x[k+1] = A x[k] + B u[k],  y[k] = C x[k] + D u[k],  sampled every `dt`.
//! p inputs, q outputs, n states (the paper's notation, Eq. 1).

use crate::error::{ControlError, Result};
use crate::linalg;
use faer::prelude::*;
use ndarray::{Array1, Array2, s};
use num_complex::Complex64;
use std::f64::consts::PI;

#[derive(Debug, Clone, PartialEq)]
pub struct StateSpace {
    pub a: Array2<f64>,
    pub b: Array2<f64>,
    pub c: Array2<f64>,
    pub d: Array2<f64>,
    /// Sampling interval; the model maps sampled u[k] to sampled y[k].
    pub dt: f64,
}

impl StateSpace {
    pub fn new(
        a: Array2<f64>,
        b: Array2<f64>,
        c: Array2<f64>,
        d: Array2<f64>,
        dt: f64,
    ) -> Result<Self> {
        let n = a.nrows();
        if a.ncols() != n {
            return Err(ControlError::Dimension(format!(
                "A is {:?}; it must be square",
                a.dim()
            )));
        }
        if b.nrows() != n {
            return Err(ControlError::Dimension(format!(
                "B has {} rows but A is {n} x {n}",
                b.nrows()
            )));
        }
        if c.ncols() != n {
            return Err(ControlError::Dimension(format!(
                "C has {} columns but A is {n} x {n}",
                c.ncols()
            )));
        }
        if d.dim() != (c.nrows(), b.ncols()) {
            return Err(ControlError::Dimension(format!(
                "D is {:?} but C and B make it {} x {}",
                d.dim(),
                c.nrows(),
                b.ncols()
            )));
        }
        // 1/dt must be finite too: dt = 5e-324 gave a sample rate of inf.
        if !(dt.is_finite() && dt > 0.0 && dt.recip().is_finite()) {
            return Err(ControlError::invalid(format!(
                "dt = {dt}: it must be positive, finite and not so small that 1/dt overflows"
            )));
        }
        if [&a, &b, &c, &d]
            .iter()
            .any(|m| m.iter().any(|v| !v.is_finite()))
        {
            return Err(ControlError::invalid(
                "state-space matrices hold NaN or Inf",
            ));
        }
        Ok(StateSpace { a, b, c, d, dt })
    }
    pub fn n_states(&self) -> usize {
        self.a.nrows()
    }
    pub fn n_inputs(&self) -> usize {
        self.b.ncols()
    }
    pub fn n_outputs(&self) -> usize {
        self.c.nrows()
    }

    /// Responds to the input record `u` (N x p) from state `x0` (zero if
    /// None). Returns y (N x q) with y[k] = C x[k] + D u[k].
    pub fn simulate(&self, u: &Array2<f64>, x0: Option<&Array1<f64>>) -> Result<Array2<f64>> {
        let (n, p, q) = (self.n_states(), self.n_inputs(), self.n_outputs());
        if u.ncols() != p {
            return Err(ControlError::Dimension(format!(
                "simulate: u has {} columns but the system has {p} inputs",
                u.ncols()
            )));
        }
        let mut x = match x0 {
            Some(x0) if x0.len() != n => {
                return Err(ControlError::Dimension(format!(
                    "simulate: x0 has {} entries but the system has {n} states",
                    x0.len()
                )));
            }
            Some(x0) => x0.clone(),
            None => Array1::zeros(n),
        };
        let mut y = Array2::zeros((u.nrows(), q));
        for (k, uk) in u.rows().into_iter().enumerate() {
            y.row_mut(k).assign(&(self.c.dot(&x) + self.d.dot(&uk)));
            x = self.a.dot(&x) + self.b.dot(&uk);
        }
        Ok(y)
    }

    /// Eigenvalues of A.
    pub fn poles(&self) -> Result<Vec<Complex64>> {
        linalg::eigvals(&self.a)
    }

    /// Largest pole modulus (0 for a static gain).
    pub fn spectral_radius(&self) -> Result<f64> {
        Ok(self.poles()?.iter().map(|p| p.norm()).fold(0.0, f64::max))
    }

    /// Asymptotically stable: every pole strictly inside the unit circle.
    pub fn is_stable(&self) -> Result<bool> {
        Ok(self.spectral_radius()? < 1.0)
    }

    fn same_dt(&self, other: &StateSpace, what: &str) -> Result<()> {
        // Relative tolerance: dt read back from files may differ in the last bit.
        if (self.dt - other.dt).abs() > 1e-9 * self.dt.max(other.dt) {
            return Err(ControlError::invalid(format!(
                "{what}: sampling intervals differ ({} and {})",
                self.dt, other.dt
            )));
        }
        Ok(())
    }

    /// Series connection: `self` first, then `other` (transfer other * self).
    pub fn series(&self, other: &StateSpace) -> Result<StateSpace> {
        self.same_dt(other, "series")?;
        if other.n_inputs() != self.n_outputs() {
            return Err(ControlError::Dimension(format!(
                "series: first system has {} outputs, second has {} inputs",
                self.n_outputs(),
                other.n_inputs()
            )));
        }
        let (n1, n2) = (self.n_states(), other.n_states());
        let mut a = Array2::zeros((n1 + n2, n1 + n2));
        a.slice_mut(s![..n1, ..n1]).assign(&self.a);
        a.slice_mut(s![n1.., ..n1]).assign(&other.b.dot(&self.c));
        a.slice_mut(s![n1.., n1..]).assign(&other.a);
        let mut b = Array2::zeros((n1 + n2, self.n_inputs()));
        b.slice_mut(s![..n1, ..]).assign(&self.b);
        b.slice_mut(s![n1.., ..]).assign(&other.b.dot(&self.d));
        let mut c = Array2::zeros((other.n_outputs(), n1 + n2));
        c.slice_mut(s![.., ..n1]).assign(&other.d.dot(&self.c));
        c.slice_mut(s![.., n1..]).assign(&other.c);
        let d = other.d.dot(&self.d);
        StateSpace::new(a, b, c, d, self.dt)
    }

    /// Parallel connection: same input, outputs added.
    pub fn parallel(&self, other: &StateSpace) -> Result<StateSpace> {
        self.same_dt(other, "parallel")?;
        if other.n_inputs() != self.n_inputs() || other.n_outputs() != self.n_outputs() {
            return Err(ControlError::Dimension(
                "parallel: the systems must have the same inputs and outputs".into(),
            ));
        }
        let (n1, n2) = (self.n_states(), other.n_states());
        let mut a = Array2::zeros((n1 + n2, n1 + n2));
        a.slice_mut(s![..n1, ..n1]).assign(&self.a);
        a.slice_mut(s![n1.., n1..]).assign(&other.a);
        let mut b = Array2::zeros((n1 + n2, self.n_inputs()));
        b.slice_mut(s![..n1, ..]).assign(&self.b);
        b.slice_mut(s![n1.., ..]).assign(&other.b);
        let mut c = Array2::zeros((self.n_outputs(), n1 + n2));
        c.slice_mut(s![.., ..n1]).assign(&self.c);
        c.slice_mut(s![.., n1..]).assign(&other.c);
        StateSpace::new(a, b, c, &self.d + &other.d, self.dt)
    }

    /// Feedback loop with `self` in the forward path and `k` in the return
    /// path: u_self = r + sign * k(y_self). sign = -1 is negative feedback.
    /// Input r, output y_self; states [x_self; x_k].
    pub fn feedback(&self, k: &StateSpace, sign: f64) -> Result<StateSpace> {
        self.same_dt(k, "feedback")?;
        let (p, q) = (self.n_inputs(), self.n_outputs());
        if k.n_inputs() != q || k.n_outputs() != p {
            return Err(ControlError::Dimension(format!(
                "feedback: forward path is {q} x {p}, return path must be {p} x {q}, got {} x {}",
                k.n_outputs(),
                k.n_inputs()
            )));
        }
        let (n1, n2) = (self.n_states(), k.n_states());
        // y = F (C1 x1 + s D1 C2 x2 + D1 r), F = (I - s D1 D2)^-1.
        let e = Array2::<f64>::eye(q) - self.d.dot(&k.d) * sign;
        let f = linalg::inv(&e).map_err(|_| {
            ControlError::Numerical(
                "feedback loop is algebraically ill-posed (I - s D1 D2 singular)".into(),
            )
        })?;
        let mut y_x = Array2::zeros((q, n1 + n2));
        y_x.slice_mut(s![.., ..n1]).assign(&f.dot(&self.c));
        y_x.slice_mut(s![.., n1..])
            .assign(&(f.dot(&self.d).dot(&k.c) * sign));
        let y_r = f.dot(&self.d);
        // u = r + s (C2 x2 + D2 y).
        let mut u_x = k.d.dot(&y_x) * sign;
        {
            let mut blk = u_x.slice_mut(s![.., n1..]);
            blk += &(&k.c * sign);
        }
        let u_r = Array2::<f64>::eye(p) + k.d.dot(&y_r) * sign;
        let mut a = Array2::zeros((n1 + n2, n1 + n2));
        a.slice_mut(s![..n1, ..n1]).assign(&self.a);
        a.slice_mut(s![n1.., n1..]).assign(&k.a);
        {
            let mut top = a.slice_mut(s![..n1, ..]);
            top += &self.b.dot(&u_x);
        }
        {
            let mut bot = a.slice_mut(s![n1.., ..]);
            bot += &k.b.dot(&y_x);
        }
        let mut b = Array2::zeros((n1 + n2, p));
        b.slice_mut(s![..n1, ..]).assign(&self.b.dot(&u_r));
        b.slice_mut(s![n1.., ..]).assign(&k.b.dot(&y_r));
        StateSpace::new(a, b, y_x, y_r, self.dt)
    }

    /// Multiplies the output by a scalar gain.
    pub fn scaled(&self, g: f64) -> StateSpace {
        StateSpace {
            a: self.a.clone(),
            b: self.b.clone(),
            c: &self.c * g,
            d: &self.d * g,
            dt: self.dt,
        }
    }

    /// A reusable evaluator of G(z) = C (zI - A)^-1 B + D.
    pub fn evaluator(&self) -> Result<FreqEvaluator> {
        FreqEvaluator::new(self)
    }

    /// Frequency response at the given frequencies (cycles per unit time,
    /// Hz if dt is in seconds), z = exp(i 2 pi f dt). One q x p matrix each.
    pub fn freqresp(&self, freqs_hz: &[f64]) -> Result<Vec<Array2<Complex64>>> {
        let ev = self.evaluator()?;
        freqs_hz
            .iter()
            .map(|&f| ev.eval(Complex64::from_polar(1.0, 2.0 * PI * f * self.dt)))
            .collect()
    }

    /// Peak gain over the unit circle (largest singular value) and the
    /// frequency (cycles per unit time) where it occurs. A dense grid
    /// (linear, logarithmic near 0, and around every pole angle) followed by
    /// golden-section refinement of the best local maxima. For a stable
    /// system this is the H-infinity norm; for an unstable one it is the
    /// L-infinity norm (the H-infinity norm would be infinite), so check
    /// `is_stable` first when it matters.
    pub fn hinf_norm(&self) -> Result<(f64, f64)> {
        let ev = self.evaluator()?;
        let gain =
            |w: f64| -> Result<f64> { Ok(sigma_max(&ev.eval(Complex64::from_polar(1.0, w))?)) };
        let mut grid: Vec<f64> = (0..=2000).map(|i| PI * i as f64 / 2000.0).collect();
        grid.extend((0..200).map(|i| PI * 10f64.powf(-6.0 + 3.0 * i as f64 / 200.0)));
        for p in self.poles()? {
            let w0 = p.arg().abs();
            // Resonance width ~ distance of the pole to the unit circle.
            let width = (1.0 - p.norm()).abs().max(1e-9);
            for k in -20..=20 {
                let w = w0 + width * k as f64 / 4.0;
                if (0.0..=PI).contains(&w) {
                    grid.push(w);
                }
            }
        }
        grid.sort_by(|a, b| a.partial_cmp(b).unwrap());
        grid.dedup();
        let vals: Vec<f64> = grid.iter().map(|&w| gain(w)).collect::<Result<_>>()?;
        // Local maxima of the grid, best first.
        let mut cand: Vec<usize> = (0..grid.len())
            .filter(|&i| {
                (i == 0 || vals[i] >= vals[i - 1])
                    && (i + 1 == grid.len() || vals[i] >= vals[i + 1])
            })
            .collect();
        cand.sort_by(|&a, &b| vals[b].partial_cmp(&vals[a]).unwrap());
        let (mut best, mut wbest) = (vals[cand[0]], grid[cand[0]]);
        for &i in cand.iter().take(8) {
            let lo = grid[i.saturating_sub(1)];
            let hi = grid[(i + 1).min(grid.len() - 1)];
            let (w, g) = golden_max(&gain, lo, hi, 1e-14)?;
            if g > best {
                best = g;
                wbest = w;
            }
        }
        Ok((best, wbest / (2.0 * PI * self.dt)))
    }
}

/// Golden-section search for a maximum of f on [lo, hi], to a relative
/// interval width `rel_tol`. Returns (argmax, max) of the last bracket.
pub(crate) fn golden_max(
    f: &dyn Fn(f64) -> Result<f64>,
    mut lo: f64,
    mut hi: f64,
    rel_tol: f64,
) -> Result<(f64, f64)> {
    let r = (5f64.sqrt() - 1.0) / 2.0;
    let mut x1 = hi - r * (hi - lo);
    let mut x2 = lo + r * (hi - lo);
    let (mut f1, mut f2) = (f(x1)?, f(x2)?);
    for _ in 0..100 {
        if hi - lo <= rel_tol * hi.abs().max(1e-300) {
            break;
        }
        if f1 > f2 {
            hi = x2;
            x2 = x1;
            f2 = f1;
            x1 = hi - r * (hi - lo);
            f1 = f(x1)?;
        } else {
            lo = x1;
            x1 = x2;
            f1 = f2;
            x2 = lo + r * (hi - lo);
            f2 = f(x2)?;
        }
    }
    Ok(if f1 > f2 { (x1, f1) } else { (x2, f2) })
}

/// Largest singular value of a complex matrix.
pub fn sigma_max(g: &Array2<Complex64>) -> f64 {
    let (q, p) = g.dim();
    if q == 1 || p == 1 {
        return g.iter().map(|v| v.norm_sqr()).sum::<f64>().sqrt();
    }
    // The real form [[Re, -Im], [Im, Re]] has the singular values of G, twice.
    let re = Array2::from_shape_fn((2 * q, 2 * p), |(i, j)| {
        let v = g[[i % q, j % p]];
        match (i < q, j < p) {
            (true, true) | (false, false) => v.re,
            (true, false) => -v.im,
            (false, true) => v.im,
        }
    });
    linalg::svd(&re).map(|(_, s, _)| s[0]).unwrap_or(f64::NAN)
}

/// Evaluates C (zI - A)^-1 B + D at many points z. Uses the modal form
/// C V (z - Lambda)^-1 V^-1 B when the eigenvectors are well conditioned
/// (checked against a direct solve), else a complex LU per point.
pub struct FreqEvaluator {
    d: Array2<Complex64>,
    modal: Option<(Array2<Complex64>, Vec<Complex64>, Array2<Complex64>)>,
    a: Mat<Complex64>,
    b: Mat<Complex64>,
    c: Array2<Complex64>,
}

impl FreqEvaluator {
    pub fn new(sys: &StateSpace) -> Result<Self> {
        let cx = |m: &Array2<f64>| m.mapv(|v| Complex64::new(v, 0.0));
        let n = sys.n_states();
        let mut me = FreqEvaluator {
            d: cx(&sys.d),
            modal: None,
            a: Mat::from_fn(n, n, |i, j| Complex64::new(sys.a[[i, j]], 0.0)),
            b: Mat::from_fn(n, sys.n_inputs(), |i, j| Complex64::new(sys.b[[i, j]], 0.0)),
            c: cx(&sys.c),
        };
        if n == 0 {
            return Ok(me);
        }
        let f = linalg::to_faer(&sys.a);
        if let Ok(eig) = f.eigen() {
            let v = eig.U().to_owned();
            let lam: Vec<Complex64> = (0..n).map(|i| eig.S().column_vector()[i]).collect();
            let lu = v.partial_piv_lu();
            let vib = lu.solve(&me.b);
            let cv = Array2::from_shape_fn((sys.n_outputs(), n), |(i, j)| {
                (0..n).map(|k| me.c[[i, k]] * v[(k, j)]).sum::<Complex64>()
            });
            let vib = Array2::from_shape_fn((n, sys.n_inputs()), |(i, j)| vib[(i, j)]);
            let modal = (cv, lam, vib);
            // Trust the modal form only where it agrees with direct solves.
            let ok = [0.1, 1.3, 2.9].iter().all(|&w| {
                let z = Complex64::from_polar(1.0, w);
                let (Ok(g1), Ok(g2)) = (me.eval_direct(z), Self::eval_modal(&modal, &me.d, z))
                else {
                    return false;
                };
                let scale = g1.iter().map(|v| v.norm()).fold(1e-300, f64::max);
                g1.iter()
                    .zip(g2.iter())
                    .all(|(a, b)| (a - b).norm() <= 1e-10 * scale)
            });
            if ok {
                me.modal = Some(modal);
            }
        }
        Ok(me)
    }

    fn eval_modal(
        m: &(Array2<Complex64>, Vec<Complex64>, Array2<Complex64>),
        d: &Array2<Complex64>,
        z: Complex64,
    ) -> Result<Array2<Complex64>> {
        let (cv, lam, vib) = m;
        let mut g = d.clone();
        for (k, &l) in lam.iter().enumerate() {
            let den = z - l;
            if den.norm() == 0.0 {
                return Err(ControlError::Numerical(format!(
                    "frequency response evaluated at a pole z = {z}"
                )));
            }
            let r = den.inv();
            for i in 0..g.nrows() {
                let ci = cv[[i, k]] * r;
                for j in 0..g.ncols() {
                    g[[i, j]] += ci * vib[[k, j]];
                }
            }
        }
        Ok(g)
    }

    fn eval_direct(&self, z: Complex64) -> Result<Array2<Complex64>> {
        let n = self.a.nrows();
        if n == 0 {
            return Ok(self.d.clone());
        }
        let m = Mat::from_fn(n, n, |i, j| {
            if i == j {
                z - self.a[(i, j)]
            } else {
                -self.a[(i, j)]
            }
        });
        let lu = m.partial_piv_lu();
        let umin = (0..n).fold(f64::INFINITY, |acc, i| acc.min(lu.U()[(i, i)].norm()));
        if umin == 0.0 {
            return Err(ControlError::Numerical(format!(
                "frequency response evaluated at a pole z = {z}"
            )));
        }
        let x = lu.solve(&self.b);
        let mut g = self.d.clone();
        for i in 0..g.nrows() {
            for j in 0..g.ncols() {
                g[[i, j]] += (0..n)
                    .map(|k| self.c[[i, k]] * x[(k, j)])
                    .sum::<Complex64>();
            }
        }
        Ok(g)
    }

    /// G(z), q x p.
    pub fn eval(&self, z: Complex64) -> Result<Array2<Complex64>> {
        match &self.modal {
            Some(m) => Self::eval_modal(m, &self.d, z),
            None => self.eval_direct(z),
        }
    }

    /// G(z) of a SISO system (entry (0, 0) otherwise).
    pub fn eval_siso(&self, z: Complex64) -> Result<Complex64> {
        Ok(self.eval(z)?[[0, 0]])
    }
}

/// Continuous-time state space dx/dt = A x + B u, y = C x + D u.
#[derive(Debug, Clone, PartialEq)]
pub struct ContinuousSS {
    pub a: Array2<f64>,
    pub b: Array2<f64>,
    pub c: Array2<f64>,
    pub d: Array2<f64>,
}

impl ContinuousSS {
    /// The paper's actuator L(s) = k wn^2 / (s^2 + 2 zeta wn s + wn^2)
    /// (Section 4.2), in companion form with states (y, dy/dt).
    pub fn second_order(wn: f64, zeta: f64, k: f64) -> Result<ContinuousSS> {
        let valid = wn.is_finite() && wn > 0.0 && zeta.is_finite() && zeta >= 0.0;
        if !(valid && k.is_finite() && k != 0.0) {
            return Err(ControlError::invalid(format!(
                "actuator wn = {wn}, zeta = {zeta}, k = {k}: need wn > 0, zeta >= 0, k finite and nonzero"
            )));
        }
        Ok(ContinuousSS {
            a: ndarray::array![[0.0, 1.0], [-wn * wn, -2.0 * zeta * wn]],
            b: ndarray::array![[0.0], [k * wn * wn]],
            c: ndarray::array![[1.0, 0.0]],
            d: ndarray::array![[0.0]],
        })
    }

    /// Zero-order-hold discretization with sampling interval dt.
    pub fn c2d_zoh(&self, dt: f64) -> Result<StateSpace> {
        c2d_zoh(&self.a, &self.b, &self.c, &self.d, dt)
    }
}

/// Zero-order-hold discretization: exp([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]].
pub fn c2d_zoh(
    a: &Array2<f64>,
    b: &Array2<f64>,
    c: &Array2<f64>,
    d: &Array2<f64>,
    dt: f64,
) -> Result<StateSpace> {
    let (n, p) = (a.nrows(), b.ncols());
    if a.ncols() != n || b.nrows() != n {
        return Err(ControlError::Dimension(format!(
            "c2d_zoh: A is {:?} and B is {:?}",
            a.dim(),
            b.dim()
        )));
    }
    if !(dt.is_finite() && dt > 0.0) {
        return Err(ControlError::invalid(format!(
            "c2d_zoh: dt = {dt} must be positive"
        )));
    }
    let mut m = Array2::zeros((n + p, n + p));
    m.slice_mut(s![..n, ..n]).assign(&(a * dt));
    m.slice_mut(s![..n, n..]).assign(&(b * dt));
    let e = linalg::expm(&m)?;
    StateSpace::new(
        e.slice(s![..n, ..n]).to_owned(),
        e.slice(s![..n, n..]).to_owned(),
        c.clone(),
        d.clone(),
        dt,
    )
}

impl StateSpace {
    /// The paper's actuator L(s) sampled by zero-order hold at `dt`.
    pub fn actuator(wn: f64, zeta: f64, k: f64, dt: f64) -> Result<StateSpace> {
        ContinuousSS::second_order(wn, zeta, k)?.c2d_zoh(dt)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    fn two_mode() -> StateSpace {
        // Two lightly damped modes (r = 0.98 at 0.3 rad, r = 0.9 at 1.2 rad).
        let blk = |r: f64, w: f64| array![[r * w.cos(), -r * w.sin()], [r * w.sin(), r * w.cos()]];
        let mut a = Array2::zeros((4, 4));
        a.slice_mut(s![..2, ..2]).assign(&blk(0.98, 0.3));
        a.slice_mut(s![2.., 2..]).assign(&blk(0.9, 1.2));
        StateSpace::new(
            a,
            array![[1.0], [0.0], [0.5], [1.0]],
            array![[1.0, 0.3, -0.7, 0.2]],
            array![[0.1]],
            0.01,
        )
        .unwrap()
    }

    #[test]
    fn simulate_impulse_gives_markov_parameters() {
        let sys = two_mode();
        let mut u = Array2::zeros((6, 1));
        u[[0, 0]] = 1.0;
        let y = sys.simulate(&u, None).unwrap();
        assert_eq!(y[[0, 0]], 0.1);
        let mut ak = Array2::<f64>::eye(4);
        for k in 1..6 {
            let m = sys.c.dot(&ak).dot(&sys.b)[[0, 0]];
            assert!((y[[k, 0]] - m).abs() < 1e-14);
            ak = ak.dot(&sys.a);
        }
        assert!(sys.simulate(&Array2::zeros((3, 2)), None).is_err());
    }

    #[test]
    fn connections_match_transfer_algebra() {
        let g1 = two_mode();
        let g2 = StateSpace::new(
            array![[0.5]],
            array![[1.0]],
            array![[0.4]],
            array![[0.2]],
            0.01,
        )
        .unwrap();
        let f = [0.0, 3.0, 7.7, 20.0, 49.0];
        let r1 = g1.freqresp(&f).unwrap();
        let r2 = g2.freqresp(&f).unwrap();
        let ser = g1.series(&g2).unwrap().freqresp(&f).unwrap();
        let par = g1.parallel(&g2).unwrap().freqresp(&f).unwrap();
        let neg = g1.feedback(&g2, -1.0).unwrap().freqresp(&f).unwrap();
        let pos = g1.feedback(&g2, 1.0).unwrap().freqresp(&f).unwrap();
        for i in 0..f.len() {
            let (a, b) = (r1[i][[0, 0]], r2[i][[0, 0]]);
            // Round-off level for gains of order 10: measured ~1e-15.
            assert!((ser[i][[0, 0]] - a * b).norm() < 1e-12);
            assert!((par[i][[0, 0]] - (a + b)).norm() < 1e-12);
            assert!((neg[i][[0, 0]] - a / (1.0 + a * b)).norm() < 1e-12);
            assert!((pos[i][[0, 0]] - a / (1.0 - a * b)).norm() < 1e-12);
        }
        let other_dt = StateSpace::new(
            array![[0.5]],
            array![[1.0]],
            array![[1.0]],
            array![[0.0]],
            0.02,
        )
        .unwrap();
        assert!(g1.series(&other_dt).is_err());
    }

    #[test]
    fn freqresp_direct_fallback_on_defective_matrix() {
        // A Jordan block has no eigenvector basis; the modal form must be rejected.
        let sys = StateSpace::new(
            array![[0.5, 1.0], [0.0, 0.5]],
            array![[0.0], [1.0]],
            array![[1.0, 0.0]],
            array![[0.0]],
            1.0,
        )
        .unwrap();
        let f = [0.0, 0.1, 0.37];
        let r = sys.freqresp(&f).unwrap();
        for (k, &fk) in f.iter().enumerate() {
            let z = Complex64::from_polar(1.0, 2.0 * PI * fk);
            let exact = 1.0 / ((z - 0.5) * (z - 0.5));
            assert!((r[k][[0, 0]] - exact).norm() < 1e-12 * exact.norm());
        }
    }

    #[test]
    fn hinf_norm_of_known_systems() {
        // (1 - a)/(z - a): peak 1 at f = 0.
        let a = 0.9;
        let s1 = StateSpace::new(
            array![[a]],
            array![[1.0 - a]],
            array![[1.0]],
            array![[0.0]],
            0.1,
        )
        .unwrap();
        let (g, f) = s1.hinf_norm().unwrap();
        assert!((g - 1.0).abs() < 1e-12 && f.abs() < 1e-9);
        // Lightly damped pair: compare with a brute-force scan of 2e6 points.
        let sys = two_mode();
        let (g, f) = sys.hinf_norm().unwrap();
        let ev = sys.evaluator().unwrap();
        let brute = (0..=200_000)
            .map(|i| {
                ev.eval_siso(Complex64::from_polar(1.0, PI * i as f64 / 2e5))
                    .unwrap()
                    .norm()
            })
            .fold(0.0, f64::max);
        // Refinement can only beat the brute-force grid, by at most its resolution.
        assert!(
            g >= brute - 1e-12 && g < brute * (1.0 + 1e-4),
            "{g} vs {brute}"
        );
        // The peak sits near the 0.3 rad resonance.
        assert!((2.0 * PI * f * sys.dt - 0.3).abs() < 0.02);
        // MIMO: diagonal system's norm is the larger channel's.
        let d = StateSpace::new(
            array![[0.5, 0.0], [0.0, -0.5]],
            Array2::eye(2),
            array![[1.0, 0.0], [0.0, 3.0]],
            Array2::zeros((2, 2)),
            1.0,
        )
        .unwrap();
        let (g, _) = d.hinf_norm().unwrap();
        // Channel 2: 3/(z + 0.5) peaks at z = -1 with 3/0.5 = 6.
        assert!((g - 6.0).abs() < 1e-10);
    }

    #[test]
    fn zoh_first_order_and_actuator() {
        let (alpha, dt) = (2.0, 0.05);
        let s = c2d_zoh(
            &array![[-alpha]],
            &array![[1.0]],
            &array![[1.0]],
            &array![[0.0]],
            dt,
        )
        .unwrap();
        assert!((s.a[[0, 0]] - (-alpha * dt).exp()).abs() < 1e-15);
        assert!((s.b[[0, 0]] - (1.0 - (-alpha * dt).exp()) / alpha).abs() < 1e-15);
        // Paper's actuator: DC gain k; poles exp(s_i dt).
        let act = StateSpace::actuator(6.0, 0.3, 1.7, 0.05).unwrap();
        let g0 = act.freqresp(&[0.0]).unwrap()[0][[0, 0]];
        assert!((g0.re - 1.7).abs() < 1e-12 && g0.im.abs() < 1e-12);
        let sc = Complex64::new(-0.3 * 6.0, 6.0 * (1.0f64 - 0.09).sqrt());
        let zp = (sc * 0.05).exp();
        let poles = act.poles().unwrap();
        assert!(poles.iter().any(|p| (p - zp).norm() < 1e-12));
        assert!(act.is_stable().unwrap());
        assert!(StateSpace::actuator(-1.0, 0.3, 1.0, 0.05).is_err());
    }
}
