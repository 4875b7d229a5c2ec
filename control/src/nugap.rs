//! Vinnicombe's nu-gap between two discrete plants of the same size, in the
//! graph form of `shared/notes/loop-shaping-and-nu-gap.md` (section 4):
//!
//!   delta_nu(P1, P2) = sup_w kappa(w) if the winding condition holds, else 1,
//!   kappa = sigma_max(N~2 M1 - M~2 N1)(e^{iw})
//!         = sigma_max((I + P2 P2*)^-1/2 (P2 - P1)(I + P1* P1)^-1/2),
//!
//! with [N_i; M_i] the normalized right graph symbol of P_i and [N~2 M~2]
//! the normalized left one (`coprime`). The winding condition holds iff
//! det(G2* G1)(e^{iw}) != 0 on the whole circle and its winding number about
//! 0 is zero, G_i = [N_i; M_i]. Both are stable, so no plant pole needs a
//! special case: poles on the unit circle (an integrator) and stable hidden
//! modes are fine, and the symbols are finite where the plants are not.
//!
//! The plant form wno det(I + P2~ P1) = eta(P1) - eta(P2) (counterclockwise,
//! eta the poles outside the circle of a minimal realization) is the same
//! condition where both apply; the tests check the two against each other
//! and against the notes' truth pairs.
//!
//! The supremum: a dense grid (uniform, logarithmic near 0, clustered at the
//! angle of every pole of the plants and their symbols, within the pole's
//! distance to the circle) refined by golden section around the six largest
//! local maxima. The winding: the phase of det(G2* G1) over [0, pi] (real
//! systems: the other half is the conjugate), bisecting every step that
//! turns by more than pi/8; safe because the symbols are stable, and
//! |det(G2* G1)| >= (1 - sup kappa^2)^{m/2} wherever sup kappa < 1.

use crate::coprime::{self, CoprimeFactors};
use crate::error::{ControlError, Result};
use crate::lti::{FreqEvaluator, StateSpace, sigma_max};
use ndarray::{Array2, Axis, concatenate, s};
use num_complex::Complex64;
use std::f64::consts::PI;

#[derive(Debug, Clone, PartialEq)]
pub struct NuGap {
    /// delta_nu in [0, 1].
    pub value: f64,
    /// sup_w kappa(w), whether or not the winding condition holds.
    pub max_chordal: f64,
    /// Frequency of that supremum (cycles per unit time of dt).
    pub at_hz: f64,
    pub winding_condition: bool,
    /// Counterclockwise winding number of det(G2* G1) about 0 (0 when the
    /// condition holds; meaningless when det(G2* G1) vanishes on the circle).
    pub winding_number: i64,
    /// Poles strictly outside the unit circle, of the realizations given.
    pub unstable_poles_p1: usize,
    pub unstable_poles_p2: usize,
    /// Poles within 1e-9 of the unit circle.
    pub circle_poles_p1: usize,
    pub circle_poles_p2: usize,
    /// Smallest |det(G2* G1)| on the grid (0: the condition fails there).
    pub min_det: f64,
}

impl NuGap {
    /// "holds" or "fails": the winding condition, for reports.
    pub fn winding(&self) -> &'static str {
        if self.winding_condition {
            "holds"
        } else {
            "fails"
        }
    }
}

/// Poles closer than this to the unit circle count as on it.
const ON_CIRCLE: f64 = 1e-9;

/// (outside, on) the unit circle.
fn count_poles(p: &StateSpace) -> Result<(usize, usize)> {
    let (mut out, mut on) = (0, 0);
    for z in p.poles()? {
        if (z.norm() - 1.0).abs() < ON_CIRCLE {
            on += 1;
        } else if z.norm() > 1.0 {
            out += 1;
        }
    }
    Ok((out, on))
}

fn check_pair(p1: &StateSpace, p2: &StateSpace) -> Result<()> {
    if p1.n_inputs() != p2.n_inputs() || p1.n_outputs() != p2.n_outputs() {
        return Err(ControlError::Dimension(format!(
            "nu-gap: P1 is {} x {} but P2 is {} x {} (outputs x inputs); they must match",
            p1.n_outputs(),
            p1.n_inputs(),
            p2.n_outputs(),
            p2.n_inputs()
        )));
    }
    if (p1.dt - p2.dt).abs() > 1e-9 * p1.dt.max(p2.dt) {
        return Err(ControlError::invalid(format!(
            "nu-gap: the plants have different sampling intervals ({} and {})",
            p1.dt, p2.dt
        )));
    }
    Ok(())
}

/// The pair's graph symbols, ready to evaluate.
struct Graphs {
    /// N~2 M1 - M~2 N1: its largest singular value is kappa.
    kappa: FreqEvaluator,
    g1: FreqEvaluator,
    g2: FreqEvaluator,
    /// Angles in [0, pi] where something resonates: every pole of the
    /// plants and symbols, with its distance to the circle.
    poles: Vec<Complex64>,
}

impl Graphs {
    fn new(p1: &StateSpace, p2: &StateSpace) -> Result<Self> {
        check_pair(p1, p2)?;
        let f1 = coprime::factors(p1).map_err(|e| named(e, "P1"))?;
        let f2 = coprime::factors(p2).map_err(|e| named(e, "P2"))?;
        let p = p1.n_outputs();
        // [M1; -N1] into [N~2 M~2]: N~2 M1 - M~2 N1.
        let r = &f1.right;
        let swapped = StateSpace::new(
            r.a.clone(),
            r.b.clone(),
            concatenate![Axis(0), r.c.slice(s![p.., ..]), -&r.c.slice(s![..p, ..])],
            concatenate![Axis(0), r.d.slice(s![p.., ..]), -&r.d.slice(s![..p, ..])],
            r.dt,
        )?;
        let h = swapped.series(&f2.left)?;
        let mut poles = p1.poles()?;
        poles.extend(p2.poles()?);
        for f in [&f1, &f2] {
            poles.extend(symbol_poles(f)?);
        }
        Ok(Graphs {
            kappa: h.evaluator()?,
            g1: f1.right.evaluator()?,
            g2: f2.right.evaluator()?,
            poles,
        })
    }

    fn kappa(&self, w: f64) -> Result<f64> {
        Ok(sigma_max(&self.kappa.eval(Complex64::from_polar(1.0, w))?))
    }

    /// det(G2(e^{iw})* G1(e^{iw})).
    fn det(&self, w: f64) -> Result<Complex64> {
        let z = Complex64::from_polar(1.0, w);
        let (a, b) = (self.g1.eval(z)?, self.g2.eval(z)?);
        Ok(det(&b.t().mapv(|v| v.conj()).dot(&a)))
    }

    /// The grid of the notes (section 4, "sup over the grid").
    fn grid(&self) -> Vec<f64> {
        let mut grid: Vec<f64> = (0..=3000).map(|i| PI * i as f64 / 3000.0).collect();
        grid.extend((0..120).map(|i| 10f64.powf(-8.0 + 7.0 * i as f64 / 119.0)));
        for p in &self.poles {
            let w0 = p.arg().abs();
            let d = (1.0 - p.norm()).abs().max(1e-9);
            for j in 0..81 {
                let u = -1.55 + 3.1 * j as f64 / 80.0;
                let w = w0 + d * u.tan();
                if (0.0..=PI).contains(&w) {
                    grid.push(w);
                }
            }
        }
        grid.sort_by(|a, b| a.partial_cmp(b).unwrap());
        grid.dedup();
        grid
    }
}

fn named(e: ControlError, who: &str) -> ControlError {
    ControlError::Numerical(format!("nu-gap: {who}: {e}"))
}

fn symbol_poles(f: &CoprimeFactors) -> Result<Vec<Complex64>> {
    let mut v = f.right.poles()?;
    v.extend(f.left.poles()?);
    Ok(v)
}

/// Determinant of a small complex matrix by LU with partial pivoting.
fn det(m: &Array2<Complex64>) -> Complex64 {
    let n = m.nrows();
    let mut a = m.clone();
    let mut d = Complex64::new(1.0, 0.0);
    for k in 0..n {
        let piv = (k..n)
            .max_by(|&i, &j| a[[i, k]].norm().partial_cmp(&a[[j, k]].norm()).unwrap())
            .unwrap();
        if a[[piv, k]].norm() == 0.0 {
            return Complex64::new(0.0, 0.0);
        }
        if piv != k {
            for j in 0..n {
                a.swap([k, j], [piv, j]);
            }
            d = -d;
        }
        d *= a[[k, k]];
        for i in k + 1..n {
            let f = a[[i, k]] / a[[k, k]];
            for j in k..n {
                let v = a[[k, j]];
                a[[i, j]] -= f * v;
            }
        }
    }
    d
}

/// The chordal distance kappa at each frequency (cycles per unit time of
/// dt): the curve whose supremum is the nu-gap when the winding condition
/// holds.
pub fn chordal_distance(p1: &StateSpace, p2: &StateSpace, freqs_hz: &[f64]) -> Result<Vec<f64>> {
    let g = Graphs::new(p1, p2)?;
    freqs_hz
        .iter()
        .map(|&f| g.kappa(2.0 * PI * f * p1.dt))
        .collect()
}

/// The nu-gap of two plants with the same inputs, outputs and dt.
pub fn nu_gap(p1: &StateSpace, p2: &StateSpace) -> Result<NuGap> {
    let g = Graphs::new(p1, p2)?;
    let (eta1, on1) = count_poles(p1)?;
    let (eta2, on2) = count_poles(p2)?;
    let grid = g.grid();
    let kappa = |w: f64| g.kappa(w);

    // Largest chordal distance: grid, then golden-section refinement.
    let kv: Vec<f64> = grid.iter().map(|&w| kappa(w)).collect::<Result<_>>()?;
    if kv.iter().any(|v| !v.is_finite()) {
        return Err(ControlError::Numerical(
            "nu-gap: the chordal distance is not finite on the grid".into(),
        ));
    }
    let mut cand: Vec<usize> = (0..grid.len())
        .filter(|&i| (i == 0 || kv[i] >= kv[i - 1]) && (i + 1 == grid.len() || kv[i] >= kv[i + 1]))
        .collect();
    cand.sort_by(|&a, &b| kv[b].partial_cmp(&kv[a]).unwrap());
    let (mut kmax, mut wmax) = (kv[cand[0]], grid[cand[0]]);
    for &i in cand.iter().take(6) {
        let lo = grid[i.saturating_sub(1)];
        let hi = grid[(i + 1).min(grid.len() - 1)];
        let (w, k) = golden_max(&kappa, lo, hi)?;
        if k > kmax {
            kmax = k;
            wmax = w;
        }
    }
    let kmax = kmax.min(1.0);

    // Phase change of det(G2* G1) over [0, pi].
    let mut total = 0.0;
    let mut zero = false;
    let dets: Vec<Complex64> = grid.iter().map(|&w| g.det(w)).collect::<Result<_>>()?;
    let min_det = dets.iter().map(|d| d.norm()).fold(f64::INFINITY, f64::min);
    let detf = |w: f64| g.det(w);
    for i in 0..grid.len() - 1 {
        total += arg_change(
            &detf,
            grid[i],
            dets[i],
            grid[i + 1],
            dets[i + 1],
            0,
            &mut zero,
        )?;
    }
    let wno = if total.is_finite() {
        (total / PI).round() as i64
    } else {
        0
    };
    let ok = !zero && total.is_finite() && wno == 0 && kmax < 1.0 - 1e-12;
    Ok(NuGap {
        value: if ok { kmax } else { 1.0 },
        max_chordal: kmax,
        at_hz: wmax / (2.0 * PI * p1.dt),
        winding_condition: ok,
        winding_number: wno,
        unstable_poles_p1: eta1,
        unstable_poles_p2: eta2,
        circle_poles_p1: on1,
        circle_poles_p2: on2,
        min_det,
    })
}

fn arg_change(
    g: &dyn Fn(f64) -> Result<Complex64>,
    w0: f64,
    g0: Complex64,
    w1: f64,
    g1: Complex64,
    depth: usize,
    zero: &mut bool,
) -> Result<f64> {
    if g0.norm() < 1e-300 || g1.norm() < 1e-300 {
        *zero = true;
        return Ok(0.0);
    }
    let d = (g1 / g0).arg();
    if d.abs() < PI / 8.0 {
        return Ok(d);
    }
    if depth > 50 || w1 - w0 <= 1e-15 * w1.abs().max(1e-300) {
        // The determinant turns by a large angle over an unresolvable
        // interval: it passes through (or within round-off of) zero.
        *zero = true;
        return Ok(d);
    }
    let wm = 0.5 * (w0 + w1);
    let gm = g(wm)?;
    Ok(arg_change(g, w0, g0, wm, gm, depth + 1, zero)?
        + arg_change(g, wm, gm, w1, g1, depth + 1, zero)?)
}

/// Golden-section maximum (shared with the H-infinity norm), plus the bracket
/// ends themselves: the chordal distance can peak at w = 0 or pi.
fn golden_max(f: &dyn Fn(f64) -> Result<f64>, lo: f64, hi: f64) -> Result<(f64, f64)> {
    let mut best = crate::lti::golden_max(f, lo, hi, 1e-15)?;
    for w in [lo, hi] {
        let v = f(w)?;
        if v > best.1 {
            best = (w, v);
        }
    }
    Ok(best)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lti::c2d_zoh;
    use ndarray::{Array2, array};

    fn gain(c: f64, delay: bool) -> StateSpace {
        if delay {
            // c / z
            StateSpace::new(
                array![[0.0]],
                array![[1.0]],
                array![[c]],
                array![[0.0]],
                1.0,
            )
            .unwrap()
        } else {
            StateSpace::new(
                Array2::zeros((0, 0)),
                Array2::zeros((0, 1)),
                Array2::zeros((1, 0)),
                array![[c]],
                1.0,
            )
            .unwrap()
        }
    }

    #[test]
    fn static_gains() {
        // |2 - 0.5| / sqrt(5 * 1.25) = 0.6 at every frequency.
        let r = nu_gap(&gain(2.0, false), &gain(0.5, false)).unwrap();
        assert!((r.value - 0.6).abs() < 1e-14 && r.winding_condition);
        let r = nu_gap(&gain(0.7, false), &gain(0.7, false)).unwrap();
        assert!(r.value < 1e-15);
    }

    #[test]
    fn gain_against_delayed_gain() {
        // c vs c/z: kappa = c |1 - e^{-iw}| / (1 + c^2), largest at w = pi:
        // 2c / (1 + c^2). For c = 0.5, g = 1 + c^2 e^{iw} does not wind: 0.8.
        let r = nu_gap(&gain(0.5, false), &gain(0.5, true)).unwrap();
        assert!((r.value - 0.8).abs() < 1e-12, "{r:?}");
        assert!(r.winding_condition && r.winding_number == 0);
        // For c = 2 the chordal maximum is again 0.8, but 1 + 4 e^{iw} winds
        // once with no unstable poles on either side: the condition fails.
        let r = nu_gap(&gain(2.0, false), &gain(2.0, true)).unwrap();
        assert!((r.max_chordal - 0.8).abs() < 1e-12);
        assert!(!r.winding_condition && r.winding_number != 0 && r.value == 1.0);
        assert_eq!(p_form_winding(&gain(2.0, false), &gain(2.0, true)), 1);
    }

    #[test]
    fn continuous_pair_discretized_finely() {
        // 1/(s - a) vs 1/(s + a), a = 0.001: continuous nu-gap 2a/(1 + a^2).
        let a = 0.001;
        let dt = 0.01;
        let one = array![[1.0]];
        let zero = array![[0.0]];
        let p1 = c2d_zoh(&array![[a]], &one, &one, &zero, dt).unwrap();
        let p2 = c2d_zoh(&array![[-a]], &one, &one, &zero, dt).unwrap();
        let r = nu_gap(&p1, &p2).unwrap();
        println!(
            "nu-gap 1/(s-a) vs 1/(s+a): {:.9} (continuous {:.9})",
            r.value,
            2.0 * a / (1.0 + a * a)
        );
        assert!(r.winding_condition, "{r:?}");
        assert_eq!(
            (r.unstable_poles_p1, r.unstable_poles_p2, r.winding_number),
            (1, 0, 0)
        );
        assert_eq!(p_form_winding(&p1, &p2), 1);
        // ZOH keeps the DC gains (-1/a and 1/a), where kappa peaks.
        assert!(
            (r.value - 2.0 * a / (1.0 + a * a)).abs() < 1e-9,
            "{}",
            r.value
        );
        assert!((nu_gap(&p2, &p1).unwrap().value - r.value).abs() < 1e-12);
    }

    #[test]
    fn small_gains_with_different_instability_are_far_apart() {
        // 0.01/(z - 1.5) vs 0.01/(z - 0.5): tiny chordal distance, but the
        // unstable pole counts differ and g does not make up for it.
        let p1 = StateSpace::new(
            array![[1.5]],
            array![[1.0]],
            array![[0.01]],
            array![[0.0]],
            1.0,
        )
        .unwrap();
        let p2 = StateSpace::new(
            array![[0.5]],
            array![[1.0]],
            array![[0.01]],
            array![[0.0]],
            1.0,
        )
        .unwrap();
        let r = nu_gap(&p1, &p2).unwrap();
        assert!(r.max_chordal < 0.05);
        assert!(!r.winding_condition && r.value == 1.0);
        // Same plant against itself: zero, winding condition satisfied.
        let r = nu_gap(&p1, &p1).unwrap();
        assert!(r.winding_condition && r.value < 1e-12);
    }

    use crate::test_systems::tf;

    /// Counterclockwise winding of 1 + P2~ P1 over the circle (SISO, no
    /// pole on the circle): the plant form, independent of the symbols.
    fn p_form_winding(p1: &StateSpace, p2: &StateSpace) -> i64 {
        let (e1, e2) = (p1.evaluator().unwrap(), p2.evaluator().unwrap());
        let g = |w: f64| {
            let z = Complex64::from_polar(1.0, w);
            1.0 + e2.eval_siso(z).unwrap().conj() * e1.eval_siso(z).unwrap()
        };
        let n = 200_000;
        let mut total = 0.0;
        let mut prev = g(0.0);
        for i in 1..=n {
            let v = g(PI * i as f64 / n as f64);
            total += (v / prev).arg();
            prev = v;
        }
        (total / PI).round() as i64
    }

    /// The third count of the notes: the pencil M - z N whose determinant is
    /// det(zI - A1) det(I - z A2') det(G2~ G1)(z); wno = (finite generalized
    /// eigenvalues inside the disk) - n1. Uses faer's QZ, nothing of the
    /// production path but the symbols.
    fn pencil_winding(p1: &StateSpace, p2: &StateSpace) -> i64 {
        let r1 = coprime::factors(p1).unwrap().right;
        let r2 = coprime::factors(p2).unwrap().right;
        let (n1, n2, m) = (r1.n_states(), r2.n_states(), r1.n_inputs());
        let n = n1 + n2 + m;
        let mut mm = Array2::<f64>::zeros((n, n));
        let mut nn = Array2::<f64>::zeros((n, n));
        mm.slice_mut(s![..n1, ..n1]).assign(&(-&r1.a));
        mm.slice_mut(s![..n1, n1 + n2..]).assign(&(-&r1.b));
        mm.slice_mut(s![n1..n1 + n2, n1..n1 + n2])
            .assign(&Array2::eye(n2));
        mm.slice_mut(s![n1 + n2.., ..n1])
            .assign(&r2.d.t().dot(&r1.c));
        mm.slice_mut(s![n1 + n2.., n1..n1 + n2]).assign(&r2.b.t());
        mm.slice_mut(s![n1 + n2.., n1 + n2..])
            .assign(&r2.d.t().dot(&r1.d));
        nn.slice_mut(s![..n1, ..n1])
            .assign(&(-Array2::<f64>::eye(n1)));
        nn.slice_mut(s![n1..n1 + n2, ..n1])
            .assign(&r2.c.t().dot(&r1.c));
        nn.slice_mut(s![n1..n1 + n2, n1..n1 + n2]).assign(&r2.a.t());
        nn.slice_mut(s![n1..n1 + n2, n1 + n2..])
            .assign(&r2.c.t().dot(&r1.d));
        let ge = crate::linalg::to_faer(&mm)
            .generalized_eigen(crate::linalg::to_faer(&nn))
            .unwrap();
        let (sa, sb) = (ge.S_a().column_vector(), ge.S_b().column_vector());
        let scale = crate::linalg::norm_fro(&mm) + crate::linalg::norm_fro(&nn);
        let inside = (0..n)
            .filter(|&i| sb[i].norm() > 1e-10 * scale && (sa[i] / sb[i]).norm() < 1.0)
            .count();
        inside as i64 - n1 as i64
    }

    struct Truth {
        id: &'static str,
        p1: StateSpace,
        p2: StateSpace,
        gap: f64,
        sup_kappa_at: f64,
        holds: bool,
    }

    /// The notes' truth pairs (section 4): nu-gaps printed to six decimals,
    /// from an independent scipy implementation checked four ways.
    fn truth_pairs() -> Vec<Truth> {
        let r: f64 = 1.015;
        let osc = |num: &[f64], t: f64| tf(num, &[1.0, -2.0 * r * t.cos(), r * r], 1.0);
        let e = |a22: f64, d11: f64| {
            let mut a = array![
                [0.9, 0.3, 0.0, 0.0],
                [-0.3, 0.9, 0.0, 0.0],
                [0.0, 0.0, 1.05, 0.0],
                [0.0, 0.0, 0.0, 0.5]
            ];
            a[[2, 2]] = a22;
            StateSpace::new(
                a,
                array![[0.1, 0.0], [0.0, 0.1], [0.1, 0.05], [0.0, 0.2]],
                array![[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 1.0]],
                array![[d11, 0.0], [0.0, 0.0]],
                1.0,
            )
            .unwrap()
        };
        let t = |id, p1, p2, gap, at, holds| Truth {
            id,
            p1,
            p2,
            gap,
            sup_kappa_at: at,
            holds,
        };
        vec![
            t(
                "a",
                tf(&[0.1, 0.05], &[1.0, -1.5, 0.54], 1.0),
                tf(&[0.11, 0.055], &[1.0, -1.51, 0.546], 1.0),
                0.053101,
                0.258727,
                true,
            ),
            t(
                "b",
                tf(&[0.5], &[1.0, -1.2], 1.0),
                tf(&[0.55], &[1.0, -1.2], 1.0),
                0.05 / 1.05,
                0.446223,
                true,
            ),
            t(
                "c",
                tf(&[0.001], &[1.0, -0.99], 1.0),
                tf(&[0.001], &[1.0, -1.01], 1.0),
                1.0,
                0.0,
                false,
            ),
            t(
                "c2",
                tf(&[0.05], &[1.0, -0.99], 1.0),
                tf(&[0.05], &[1.0, -1.01], 1.0),
                10.0 / 26.0,
                0.0,
                true,
            ),
            t(
                "d",
                osc(&[0.02, 0.01], 0.5),
                osc(&[0.02, 0.01], 0.515),
                0.385075,
                0.507346,
                true,
            ),
            t("e", e(1.05, 0.1), e(1.06, 0.12), 0.098871, 0.0, true),
            t(
                "f",
                tf(&[0.1], &[1.0, -1.0], 1.0),
                tf(&[0.1], &[1.0, -0.98], 1.0),
                1.0 / 26f64.sqrt(),
                0.0,
                true,
            ),
        ]
    }

    #[test]
    fn truth_pairs_of_the_notes() {
        for t in truth_pairs() {
            let r = nu_gap(&t.p1, &t.p2).unwrap();
            println!("pair {}: {r:?}", t.id);
            assert_eq!(r.winding_condition, t.holds, "pair {}", t.id);
            // Six printed decimals; the closed forms (b, c2, f) hold to
            // 1e-10 in the notes and here to 1e-12 (measured 1e-15).
            let tol = if ["b", "c2", "f"].contains(&t.id) {
                1e-12
            } else {
                6e-7
            };
            assert!(
                (r.value - t.gap).abs() < tol,
                "pair {}: {} vs {}",
                t.id,
                r.value,
                t.gap
            );
            let w = 2.0 * PI * r.at_hz * t.p1.dt;
            assert!(
                (w - t.sup_kappa_at).abs() < 1e-5,
                "pair {}: peak at {w}",
                t.id
            );
            // Symmetric, and the same winding verdict in the other order.
            let back = nu_gap(&t.p2, &t.p1).unwrap();
            assert!((back.value - r.value).abs() < 1e-9, "pair {}", t.id);
            assert_eq!(back.winding_condition, r.winding_condition);
            // Three winding counts agree: the phase, the QZ pencil and (SISO
            // without circle poles) the plant form against eta1 - eta2.
            assert_eq!(
                pencil_winding(&t.p1, &t.p2),
                r.winding_number,
                "pair {}",
                t.id
            );
            if t.p1.n_inputs() == 1 && r.circle_poles_p1 + r.circle_poles_p2 == 0 {
                let pf = p_form_winding(&t.p1, &t.p2);
                let eta = r.unstable_poles_p1 as i64 - r.unstable_poles_p2 as i64;
                assert_eq!(pf == eta, r.winding_condition, "pair {}", t.id);
            }
        }
        // Pair c's chordal supremum is 0.2 / 1.01 even though the gap is 1:
        // an implementation that skipped the winding test would report it.
        let c = &truth_pairs()[2];
        let r = nu_gap(&c.p1, &c.p2).unwrap();
        assert!(
            (r.max_chordal - 0.2 / 1.01).abs() < 1e-12,
            "{}",
            r.max_chordal
        );
        assert_eq!(r.winding_number, 1);
    }

    #[test]
    fn chordal_curve_peaks_where_the_gap_is() {
        let t = &truth_pairs()[4];
        let r = nu_gap(&t.p1, &t.p2).unwrap();
        let f: Vec<f64> = (0..=2000).map(|i| 0.5 * i as f64 / 2000.0).collect();
        let k = chordal_distance(&t.p1, &t.p2, &f).unwrap();
        let kmax = k.iter().cloned().fold(0.0, f64::max);
        assert!(kmax <= r.max_chordal + 1e-12 && kmax > 0.95 * r.max_chordal);
        let i = k.iter().position(|&v| v == kmax).unwrap();
        assert!((f[i] - r.at_hz).abs() < 1e-3, "{} vs {}", f[i], r.at_hz);
    }
}
