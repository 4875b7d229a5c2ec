//! The balanced (symmetric) disk margin of a SISO discrete loop (Seiler,
//! Packard & Gahinet, "An introduction to disk margins", IEEE Control
//! Systems 2020).
//!
//! The loop L is perturbed by a multiplicative factor f = (1 + d/2) /
//! (1 - d/2), |d| < alpha: simultaneous gain and phase changes, not one at
//! a time as the classic margins take them. The closed loop stays stable
//! for every such f while alpha < alpha_max = 1 / sup_w |S - 1/2| =
//! 2 / sup_w |(1 - L) / (1 + L)|, with S = 1 / (1 + L). The disk then
//! guarantees the gain range [(2 - a) / (2 + a), (2 + a) / (2 - a)] (the
//! upper gain unbounded once a >= 2) and phase changes of +-2 atan(a / 2).
//! Both are at most the classic margins: a loop can lose to the disk's
//! combination of gain and phase before it loses to either alone.

use crate::error::Result;
use crate::lti::StateSpace;
use num_complex::Complex64;
use std::f64::consts::PI;

#[derive(Debug, Clone, PartialEq)]
pub struct DiskMargin {
    /// alpha_max: the largest disk radius the loop tolerates.
    pub alpha: f64,
    /// Gain range the disk guarantees (dB): lower <= 0 <= upper; upper is
    /// +inf when alpha >= 2.
    pub lower_gain_db: f64,
    pub upper_gain_db: f64,
    /// Phase change the disk guarantees, either sign (degrees).
    pub phase_deg: f64,
    /// Where |S - 1/2| peaks (cycles per unit time).
    pub critical_hz: f64,
}

/// The gain and phase ranges of a disk of radius `alpha` (skew 0).
pub fn ranges(alpha: f64) -> (f64, f64, f64) {
    let lower = 20.0 * ((2.0 - alpha) / (2.0 + alpha)).max(0.0).log10();
    let upper = if alpha >= 2.0 {
        f64::INFINITY
    } else {
        20.0 * ((2.0 + alpha) / (2.0 - alpha)).log10()
    };
    let phase = (2.0 * (alpha / 2.0).atan()).to_degrees();
    (lower, upper, phase)
}

/// The balanced disk margin of the loop gain `l` (SISO, closed loop stable
/// with unity negative feedback: the caller checks that first).
pub fn disk_margin(l: &StateSpace) -> Result<DiskMargin> {
    let ev = l.evaluator()?;
    // |(1 - L) / (1 + L)|, infinite on a closed-loop pole.
    let g = |w: f64| -> Result<f64> {
        let v = ev.eval_siso(Complex64::from_polar(1.0, w))?;
        Ok(((1.0 - v) / (1.0 + v)).norm())
    };
    // The peak sits near a lightly damped closed-loop pole: a uniform grid
    // plus points packed around every closed-loop pole angle.
    let mut grid: Vec<f64> = (0..=4000).map(|i| PI * i as f64 / 4000.0).collect();
    for p in closed_loop_poles(l)? {
        let w0 = p.arg().abs();
        let width = (1.0 - p.norm()).abs().max(1e-9);
        grid.extend(
            (-40..=40)
                .map(|j| w0 + width * j as f64 / 8.0)
                .filter(|w| (0.0..=PI).contains(w)),
        );
    }
    grid.sort_by(f64::total_cmp);
    grid.dedup();
    let vals: Vec<f64> = grid.iter().map(|&w| g(w)).collect::<Result<_>>()?;
    let best = (0..grid.len())
        .max_by(|&i, &j| vals[i].total_cmp(&vals[j]))
        .expect("a non-empty grid");
    // Golden-section refinement between the best point's neighbours.
    let (mut a, mut b) = (
        grid[best.saturating_sub(1)],
        grid[(best + 1).min(grid.len() - 1)],
    );
    let r = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..80 {
        let (c, d) = (b - r * (b - a), a + r * (b - a));
        if g(c)? > g(d)? {
            b = d;
        } else {
            a = c;
        }
    }
    let w_ref = 0.5 * (a + b);
    let (peak, w) = if g(w_ref)? > vals[best] {
        (g(w_ref)?, w_ref)
    } else {
        (vals[best], grid[best])
    };
    let alpha = 2.0 / peak;
    let (lower_gain_db, upper_gain_db, phase_deg) = ranges(alpha);
    Ok(DiskMargin {
        alpha,
        lower_gain_db,
        upper_gain_db,
        phase_deg,
        critical_hz: w / (2.0 * PI * l.dt),
    })
}

/// Poles of the loop closed with unity negative feedback.
fn closed_loop_poles(l: &StateSpace) -> Result<Vec<Complex64>> {
    let den = 1.0 + l.d[[0, 0]];
    if den.abs() < 1e-14 {
        return Ok(Vec::new());
    }
    let acl = &l.a - &(l.b.dot(&l.c) * (1.0 / den));
    crate::linalg::eigvals(&acl)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    /// By hand: L = 0.5 / z. (1 - L) / (1 + L) peaks at w = pi (L = -0.5)
    /// at 1.5 / 0.5 = 3, so alpha = 2/3; the gains (2 -+ 2/3) / (2 +- 2/3)
    /// = 0.5 and 2 (-+6.02 dB); the phase 2 atan(1/3) = 36.87 deg. The
    /// classic upper margin is also 2 (the worst point is real); the
    /// classic lower one is -inf and the classic phase margin infinite
    /// (|L| < 1): the disk is the tighter, honest figure.
    #[test]
    fn a_delay_loop_by_hand() {
        let l = StateSpace::new(
            array![[0.0]],
            array![[1.0]],
            array![[0.5]],
            array![[0.0]],
            0.5,
        )
        .unwrap();
        let d = disk_margin(&l).unwrap();
        assert!((d.alpha - 2.0 / 3.0).abs() < 1e-12, "{}", d.alpha);
        assert!((d.upper_gain_db - 20.0 * 2f64.log10()).abs() < 1e-9);
        assert!((d.lower_gain_db + 20.0 * 2f64.log10()).abs() < 1e-9);
        assert!((d.phase_deg - 2.0 * (1.0f64 / 3.0).atan().to_degrees()).abs() < 1e-9);
        assert!((d.phase_deg - 36.8699).abs() < 1e-4);
        // Nyquist of dt = 0.5.
        assert!((d.critical_hz - 1.0).abs() < 1e-9);
    }

    /// By hand: L = 1 / (z - 1.5), closed-loop pole 0.5. 1 - L and 1 + L are
    /// (z - 2.5) / (z - 1.5) and (z - 0.5) / (z - 1.5), so the peak of
    /// |z - 2.5| / |z - 0.5| on the circle is at z = 1: 1.5 / 0.5 = 3 again.
    #[test]
    fn an_unstable_plant_by_hand() {
        let l = StateSpace::new(
            array![[1.5]],
            array![[1.0]],
            array![[1.0]],
            array![[0.0]],
            0.5,
        )
        .unwrap();
        let d = disk_margin(&l).unwrap();
        assert!((d.alpha - 2.0 / 3.0).abs() < 1e-9, "{}", d.alpha);
        assert!(d.critical_hz.abs() < 1e-6);
        // The classic margins of this loop are -6.02 / +7.96 dB: the disk's
        // symmetric range lies inside them.
        let m = crate::margins::loop_margins(&l).unwrap();
        assert!(m.lower_gain_margin_db <= d.lower_gain_db + 1e-9);
        assert!(m.upper_gain_margin_db >= d.upper_gain_db - 1e-9);
    }

    #[test]
    fn ranges_of_a_wide_disk() {
        let (lo, up, ph) = ranges(2.0);
        assert!(lo.is_infinite() && lo < 0.0 && up.is_infinite());
        assert!((ph - 90.0).abs() < 1e-12);
    }
}
