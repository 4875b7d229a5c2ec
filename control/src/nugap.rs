//! Vinnicombe's nu-gap between two SISO discrete plants.
//!
//! kappa(w) = |P1 - P2| / sqrt((1 + |P1|^2)(1 + |P2|^2)) at z = e^{iw};
//! delta_nu = max_w kappa(w) when the winding condition holds, else 1:
//!
//!   g(z) = 1 + P2~(z) P1(z) != 0 on the unit circle, and
//!   wno(g) + eta(P1) - eta(P2) - eta0(P2) = 0,
//!
//! with eta the number of poles outside the unit circle and eta0 those on
//! it. In discrete time the "unstable region" is outside the disk, so
//! wno(g) = (zeros - poles of g outside the disk) = minus the
//! counterclockwise winding number of g(e^{iw}) for w from 0 to 2 pi
//! (argument principle, and a rational function has as many zeros as poles).
//! Since the plants have real coefficients, g(e^{-iw}) = conj g(e^{iw}) and
//! the winding over the circle is twice the phase change over [0, pi] / 2 pi.
//!
//! Limitations: pole counts are those of the given realizations, so they
//! must be minimal; poles on the unit circle (which need an indented contour)
//! are rejected with an error.

use crate::error::{ControlError, Result};
use crate::lti::{FreqEvaluator, StateSpace};
use num_complex::Complex64;
use std::f64::consts::PI;

#[derive(Debug, Clone, PartialEq)]
pub struct NuGap {
    /// delta_nu in [0, 1].
    pub value: f64,
    /// max_w kappa(w), whether or not the winding condition holds.
    pub max_chordal: f64,
    /// Frequency of that maximum (cycles per unit time).
    pub at_hz: f64,
    pub winding_condition: bool,
    /// wno(1 + P2~ P1) as defined in the module docs.
    pub winding_number: i64,
    pub unstable_poles_p1: usize,
    pub unstable_poles_p2: usize,
}

/// Poles closer than this to the unit circle count as on it.
const ON_CIRCLE: f64 = 1e-9;

fn count_unstable(p: &StateSpace, name: &str) -> Result<usize> {
    let mut n = 0;
    for z in p.poles()? {
        if (z.norm() - 1.0).abs() < ON_CIRCLE {
            return Err(ControlError::invalid(format!(
                "nu-gap: {name} has a pole on the unit circle (z = {z:.6}); not supported"
            )));
        }
        if z.norm() > 1.0 {
            n += 1;
        }
    }
    Ok(n)
}

/// The nu-gap of two SISO plants with the same dt.
pub fn nu_gap(p1: &StateSpace, p2: &StateSpace) -> Result<NuGap> {
    for (p, name) in [(p1, "P1"), (p2, "P2")] {
        if p.n_inputs() != 1 || p.n_outputs() != 1 {
            return Err(ControlError::Dimension(format!(
                "nu-gap: {name} must be SISO, got {} x {}",
                p.n_outputs(),
                p.n_inputs()
            )));
        }
    }
    if (p1.dt - p2.dt).abs() > 1e-9 * p1.dt.max(p2.dt) {
        return Err(ControlError::invalid(format!(
            "nu-gap: the plants have different sampling intervals ({} and {})",
            p1.dt, p2.dt
        )));
    }
    let eta1 = count_unstable(p1, "P1")?;
    let eta2 = count_unstable(p2, "P2")?;
    let (e1, e2) = (p1.evaluator()?, p2.evaluator()?);
    let at = |ev: &FreqEvaluator, w: f64| ev.eval_siso(Complex64::from_polar(1.0, w));
    let kappa = |w: f64| -> Result<f64> {
        let (a, b) = (at(&e1, w)?, at(&e2, w)?);
        Ok((a - b).norm() / ((1.0 + a.norm_sqr()) * (1.0 + b.norm_sqr())).sqrt())
    };
    let g = |w: f64| -> Result<Complex64> { Ok(1.0 + at(&e2, w)?.conj() * at(&e1, w)?) };

    // Grid: uniform, logarithmic near 0, and dense around every pole angle.
    let mut grid: Vec<f64> = (0..=2000).map(|i| PI * i as f64 / 2000.0).collect();
    grid.extend((0..200).map(|i| PI * 10f64.powf(-9.0 + 6.0 * i as f64 / 200.0)));
    for p in p1.poles()?.into_iter().chain(p2.poles()?) {
        let w0 = p.arg().abs();
        let width = (1.0 - p.norm()).abs().max(1e-12);
        for j in -40..=40 {
            let w = w0 + width * j as f64 / 4.0;
            if (0.0..=PI).contains(&w) {
                grid.push(w);
            }
        }
    }
    grid.sort_by(|a, b| a.partial_cmp(b).unwrap());
    grid.dedup();

    // Largest chordal distance: grid, then golden-section refinement.
    let kv: Vec<f64> = grid.iter().map(|&w| kappa(w)).collect::<Result<_>>()?;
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

    // Phase change of g over [0, pi], subdividing until each step turns by
    // less than pi/8 so that no wrap is missed.
    let mut total = 0.0;
    let mut zero_on_circle = false;
    for i in 0..grid.len() - 1 {
        let (w0, w1) = (grid[i], grid[i + 1]);
        let (g0, g1) = (g(w0)?, g(w1)?);
        total += arg_change(&g, w0, g0, w1, g1, 0, &mut zero_on_circle)?;
    }
    let scale = g(0.0)?.norm().max(1.0);
    if zero_on_circle || kmax >= 1.0 - 1e-12 || !total.is_finite() || scale == 0.0 {
        return Ok(NuGap {
            value: 1.0,
            max_chordal: kmax.min(1.0),
            at_hz: wmax / (2.0 * PI * p1.dt),
            winding_condition: false,
            winding_number: 0,
            unstable_poles_p1: eta1,
            unstable_poles_p2: eta2,
        });
    }
    let ccw = (total / PI).round() as i64;
    let wno = -ccw;
    let ok = wno + eta1 as i64 - eta2 as i64 == 0;
    Ok(NuGap {
        value: if ok { kmax } else { 1.0 },
        max_chordal: kmax,
        at_hz: wmax / (2.0 * PI * p1.dt),
        winding_condition: ok,
        winding_number: wno,
        unstable_poles_p1: eta1,
        unstable_poles_p2: eta2,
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
        // g turns by a large angle over an unresolvable interval: it passes
        // through (or within round-off of) zero on the circle.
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
        // For c = 2 the chordal maximum is again 0.8, but g = 1 + 4 e^{iw}
        // winds once counterclockwise (wno = -1) with no unstable poles: 1.
        let r = nu_gap(&gain(2.0, false), &gain(2.0, true)).unwrap();
        assert!((r.max_chordal - 0.8).abs() < 1e-12);
        assert!(!r.winding_condition && r.winding_number == -1 && r.value == 1.0);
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
            (1, 0, -1)
        );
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
}
