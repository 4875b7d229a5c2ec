//! Gain and phase margins of a SISO discrete negative-feedback loop.
//!
//! The loop gain is L(z) = C(z) P(z); the closed loop is stable when the
//! roots of 1 + L(z) lie inside the unit circle. The margins say how far L
//! can be perturbed before that changes, and they are computed so that they
//! stay honest for open-loop unstable plants (the cavity's case), where the
//! classical "1/|L| at the phase crossover" can point the wrong way:
//!
//! * **Gain margins.** The closed loop with k L(z) can only change stability
//!   at a gain k = 1/|L(e^{iw})| where L(e^{iw}) is real and negative (a
//!   phase crossover, including w = 0 and w = pi). Between those candidates
//!   stability is tested directly from the closed-loop poles, giving the
//!   interval (k_lo, k_hi) around k = 1 on which the loop stays stable.
//!   `upper_gain_margin_db` = 20 log10 k_hi (+inf if none), and
//!   `lower_gain_margin_db` = 20 log10 k_lo (-inf if the gain can go to
//!   zero, which only happens for a stable open loop). `gain_margin_db` is
//!   the smaller distance: min(upper, -lower).
//! * **Phase margin.** At each gain crossover (|L| = 1) the phase rotation
//!   that would put L on -1 is |arg(-L)|; `phase_margin_deg` is the smallest
//!   over the crossovers (+inf if |L| never crosses 1). This is the same in
//!   either rotation direction and needs no open-loop stability.
//!
//! * **Disk margin** ([`crate::disk_margin`]): the balanced disk margin
//!   and the gain and phase ranges it guarantees together.
//!
//! If the nominal loop is unstable, `closed_loop_stable` is false and the
//! margins are reported as 0 dB / 0 degrees.

use crate::disk_margin::{DiskMargin, disk_margin};
use crate::error::{ControlError, Result};
use crate::lti::{FreqEvaluator, StateSpace};
use num_complex::Complex64;
use std::f64::consts::PI;

#[derive(Debug, Clone, PartialEq)]
pub struct Margins {
    pub closed_loop_stable: bool,
    pub gain_margin_db: f64,
    pub upper_gain_margin_db: f64,
    pub lower_gain_margin_db: f64,
    /// Frequencies (cycles per unit time) of the phase crossovers.
    pub phase_crossover_hz: Vec<f64>,
    pub phase_margin_deg: f64,
    /// Frequencies of the gain crossovers, |L| = 1.
    pub gain_crossover_hz: Vec<f64>,
    /// The gain crossover that sets the phase margin.
    pub phase_margin_hz: Option<f64>,
    /// The balanced disk margin: gain and phase changes at once (None when
    /// the nominal loop is unstable).
    pub disk: Option<DiskMargin>,
}

/// Margins of the loop C(z) P(z) (plant first, then controller).
pub fn margins(controller: &StateSpace, plant: &StateSpace) -> Result<Margins> {
    loop_margins(&plant.series(controller)?)
}

/// Spectral radius of the closed loop of k L with unity negative feedback.
fn closed_loop_radius(l: &StateSpace, k: f64) -> Result<f64> {
    let den = 1.0 + k * l.d[[0, 0]];
    if den.abs() < 1e-14 {
        return Ok(f64::INFINITY);
    }
    // u = r - k y, y = C x + D u  =>  u = (r - k C x) / (1 + k D).
    let acl = &l.a - &(l.b.dot(&l.c) * (k / den));
    Ok(crate::linalg::eigvals(&acl)?
        .iter()
        .map(|p| p.norm())
        .fold(0.0, f64::max))
}

/// Margins of a SISO loop gain L(z). See the module docs for the convention.
pub fn loop_margins(l: &StateSpace) -> Result<Margins> {
    if l.n_inputs() != 1 || l.n_outputs() != 1 {
        return Err(ControlError::Dimension(format!(
            "margins need a SISO loop gain, got {} outputs x {} inputs",
            l.n_outputs(),
            l.n_inputs()
        )));
    }
    let hz = |w: f64| w / (2.0 * PI * l.dt);
    let sweep = Sweep::new(l)?;
    let pc = sweep.phase_crossovers()?;
    let gc = sweep.gain_crossovers()?;

    let nominal = closed_loop_radius(l, 1.0)? < 1.0;
    let phase_crossover_hz = pc.iter().map(|x| hz(x.0)).collect();
    let gain_crossover_hz = gc.iter().map(|x| hz(x.0)).collect();
    if !nominal {
        return Ok(Margins {
            closed_loop_stable: false,
            gain_margin_db: 0.0,
            upper_gain_margin_db: 0.0,
            lower_gain_margin_db: 0.0,
            phase_crossover_hz,
            phase_margin_deg: 0.0,
            gain_crossover_hz,
            phase_margin_hz: None,
            disk: None,
        });
    }

    let (k_lo, k_hi) = stable_gain_interval(l, &pc)?;
    let upper = 20.0 * k_hi.log10();
    let lower = if k_lo > 0.0 {
        20.0 * k_lo.log10()
    } else {
        f64::NEG_INFINITY
    };

    let mut pm = f64::INFINITY;
    let mut pm_w = None;
    for &(w, v) in &gc {
        let d = (-v).arg().abs().to_degrees();
        if d < pm {
            pm = d;
            pm_w = Some(hz(w));
        }
    }
    Ok(Margins {
        closed_loop_stable: true,
        gain_margin_db: upper.min(-lower),
        upper_gain_margin_db: upper,
        lower_gain_margin_db: lower,
        phase_crossover_hz,
        phase_margin_deg: pm,
        gain_crossover_hz,
        phase_margin_hz: pm_w,
        disk: Some(disk_margin(l)?),
    })
}

/// The interval (k_lo, k_hi) around k = 1 of gains k for which k L stays
/// stable, from the phase crossovers `pc` (w, k = 1/|L|): k_hi is +inf and
/// k_lo 0 when no candidate ends the interval.
fn stable_gain_interval(l: &StateSpace, pc: &[(f64, f64)]) -> Result<(f64, f64)> {
    let stable_at = |k: f64| -> Result<bool> { Ok(closed_loop_radius(l, k)? < 1.0) };
    // Walk outward from k = 1 over the candidate gains, testing stability
    // inside each interval (a candidate where poles only touch the circle
    // does not end the stable interval).
    let mut ks: Vec<f64> = pc
        .iter()
        .map(|x| x.1)
        .filter(|k| k.is_finite() && *k > 0.0)
        .collect();
    ks.sort_by(|a, b| a.partial_cmp(b).unwrap());
    ks.dedup_by(|a, b| (*a - *b).abs() <= 1e-12 * b.abs());
    let above: Vec<f64> = ks.iter().copied().filter(|&k| k > 1.0).collect();
    let below: Vec<f64> = ks.iter().rev().copied().filter(|&k| k < 1.0).collect();
    let mut k_hi = f64::INFINITY;
    for (j, &k) in above.iter().enumerate() {
        let next = above.get(j + 1).copied().unwrap_or(k * 4.0);
        if !stable_at((k * next).sqrt())? {
            k_hi = k;
            break;
        }
    }
    let mut k_lo = 0.0;
    for (j, &k) in below.iter().enumerate() {
        let next = below.get(j + 1).copied().unwrap_or(k / 4.0);
        if !stable_at((k * next).sqrt())? {
            k_lo = k;
            break;
        }
    }
    Ok((k_lo, k_hi))
}

/// L(e^{iw}) on a grid of w in [0, pi], where crossings are bracketed
/// before bisection pins them.
struct Sweep {
    ev: FreqEvaluator,
    grid: Vec<f64>,
    vals: Vec<Complex64>,
}

impl Sweep {
    fn new(l: &StateSpace) -> Result<Self> {
        let ev = l.evaluator()?;
        // Grid: uniform, logarithmic near 0, and dense around every pole angle.
        let mut grid: Vec<f64> = (0..=4000).map(|i| PI * i as f64 / 4000.0).collect();
        grid.extend((0..100).map(|i| PI * 10f64.powf(-6.0 + 3.5 * i as f64 / 100.0)));
        for p in l.poles()? {
            let w0 = p.arg().abs();
            let width = (1.0 - p.norm()).abs().max(1e-9);
            for j in -20..=20 {
                let w = w0 + width * j as f64 / 4.0;
                if (0.0..=PI).contains(&w) {
                    grid.push(w);
                }
            }
        }
        grid.sort_by(|a, b| a.partial_cmp(b).unwrap());
        grid.dedup();
        let mut sweep = Sweep {
            ev,
            grid,
            vals: Vec::new(),
        };
        sweep.vals = sweep
            .grid
            .iter()
            .map(|&w| sweep.eval(w))
            .collect::<Result<_>>()?;
        Ok(sweep)
    }

    fn eval(&self, w: f64) -> Result<Complex64> {
        self.ev.eval_siso(Complex64::from_polar(1.0, w))
    }

    /// Bisection on a sign change of f between grid points.
    fn bisect(&self, f: &dyn Fn(Complex64) -> f64, mut lo: f64, mut hi: f64) -> Result<f64> {
        let mut flo = f(self.eval(lo)?);
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if mid <= lo || mid >= hi {
                break;
            }
            let fm = f(self.eval(mid)?);
            if (fm > 0.0) == (flo > 0.0) {
                lo = mid;
                flo = fm;
            } else {
                hi = mid;
            }
        }
        Ok(0.5 * (lo + hi))
    }

    /// Phase crossovers: Im L = 0 with Re L < 0 (w = 0 and pi are real), as
    /// (w, k = 1/|L|) in increasing w.
    fn phase_crossovers(&self) -> Result<Vec<(f64, f64)>> {
        let (grid, vals) = (&self.grid, &self.vals);
        let mut pc: Vec<(f64, f64)> = Vec::new();
        for &w in &[0.0, PI] {
            let v = self.eval(w)?;
            if v.re < 0.0 {
                pc.push((w, 1.0 / v.norm()));
            }
        }
        let im = |v: Complex64| v.im;
        for i in 0..grid.len() - 1 {
            let (a, b) = (vals[i].im, vals[i + 1].im);
            if a != 0.0 && b != 0.0 && (a > 0.0) != (b > 0.0) {
                let w = self.bisect(&im, grid[i], grid[i + 1])?;
                let v = self.eval(w)?;
                // A sign change through a pole (|L| -> inf) is not a crossing.
                if v.re < 0.0 && v.im.abs() <= 1e-6 * v.norm() && v.norm().is_finite() {
                    pc.push((w, 1.0 / v.norm()));
                }
            } else if a == 0.0 && i > 0 && vals[i].re < 0.0 {
                pc.push((grid[i], 1.0 / vals[i].norm()));
            }
        }
        pc.sort_by(|x, y| x.0.partial_cmp(&y.0).unwrap());
        Ok(pc)
    }

    /// Gain crossovers, |L| = 1, as (w, L(e^{iw})).
    fn gain_crossovers(&self) -> Result<Vec<(f64, Complex64)>> {
        let (grid, vals) = (&self.grid, &self.vals);
        let mag = |v: Complex64| v.norm() - 1.0;
        let mut gc: Vec<(f64, Complex64)> = Vec::new();
        for i in 0..grid.len() - 1 {
            let (a, b) = (mag(vals[i]), mag(vals[i + 1]));
            if (a > 0.0) != (b > 0.0) {
                let w = self.bisect(&mag, grid[i], grid[i + 1])?;
                gc.push((w, self.eval(w)?));
            }
        }
        Ok(gc)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    fn first_order(g: f64, a: f64) -> StateSpace {
        // L(z) = g / (z - a).
        StateSpace::new(array![[a]], array![[1.0]], array![[g]], array![[0.0]], 0.5).unwrap()
    }

    #[test]
    fn stable_delay_loop() {
        // L = 0.5 / z: the closed-loop pole -0.5 k leaves at k = 2 (+6.02 dB);
        // |L| < 1 everywhere, so no gain crossover.
        let m = loop_margins(&first_order(0.5, 0.0)).unwrap();
        assert!(m.closed_loop_stable);
        assert!((m.upper_gain_margin_db - 20.0 * 2f64.log10()).abs() < 1e-9);
        assert_eq!(m.lower_gain_margin_db, f64::NEG_INFINITY);
        assert!((m.gain_margin_db - 6.0206).abs() < 1e-4);
        assert!(m.phase_margin_deg.is_infinite());
        // The crossover sits at Nyquist, 1/(2 dt) = 1.
        assert!((m.phase_crossover_hz[0] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn unstable_open_loop_has_lower_and_upper_margins() {
        // L = 1 / (z - 1.5): closed-loop pole 1.5 - k, stable for 0.5 < k < 2.5.
        let m = loop_margins(&first_order(1.0, 1.5)).unwrap();
        assert!(m.closed_loop_stable);
        assert!((m.lower_gain_margin_db - 20.0 * 0.5f64.log10()).abs() < 1e-9);
        assert!((m.upper_gain_margin_db - 20.0 * 2.5f64.log10()).abs() < 1e-9);
        assert!((m.gain_margin_db - 6.0206).abs() < 1e-4);
        // |e^{iw} - 1.5| = 1 at cos w = 0.75, where arg(-L) = w: PM = acos(0.75).
        let pm = 0.75f64.acos().to_degrees();
        assert!(
            (m.phase_margin_deg - pm).abs() < 1e-8,
            "{} vs {pm}",
            m.phase_margin_deg
        );
        assert!((m.phase_margin_hz.unwrap() - 0.75f64.acos() / (2.0 * PI * 0.5)).abs() < 1e-9);
    }

    #[test]
    fn unstable_loop_is_reported() {
        // L = 3 / (z - 1.5): pole at -1.5, unstable.
        let m = loop_margins(&first_order(3.0, 1.5)).unwrap();
        assert!(!m.closed_loop_stable);
        assert_eq!(m.gain_margin_db, 0.0);
    }

    #[test]
    fn margins_from_controller_and_plant() {
        // C = 0.5 (static), P = 1/z: same loop as the delay case.
        let c = StateSpace::new(
            ndarray::Array2::zeros((0, 0)),
            ndarray::Array2::zeros((0, 1)),
            ndarray::Array2::zeros((1, 0)),
            array![[0.5]],
            0.5,
        )
        .unwrap();
        let m = margins(&c, &first_order(1.0, 0.0)).unwrap();
        assert!((m.upper_gain_margin_db - 6.0206).abs() < 1e-4);
    }

    #[test]
    fn lqg_loop_margins_bracket_the_stable_gain_interval() {
        // An LQG loop on an open-loop unstable plant: check the reported gain
        // margins against closed-loop poles just inside and just outside.
        let blk = |r: f64, w: f64| array![[r * w.cos(), -r * w.sin()], [r * w.sin(), r * w.cos()]];
        let mut a = ndarray::Array2::zeros((4, 4));
        a.slice_mut(ndarray::s![..2, ..2]).assign(&blk(1.02, 0.4));
        a.slice_mut(ndarray::s![2.., 2..]).assign(&blk(0.95, 1.1));
        let plant = StateSpace::new(
            a,
            array![[1.0], [0.2], [0.5], [-0.3]],
            array![[0.3, 1.0, 0.4, 0.1]],
            array![[0.0]],
            0.1,
        )
        .unwrap();
        let lqg = crate::lqg::design(&plant, &crate::lqg::LqgOptions::new(0.1, 0.01)).unwrap();
        let l = plant.series(&lqg.controller).unwrap();
        let m = loop_margins(&l).unwrap();
        println!(
            "LQG loop: GM {:.3} dB (lower {:.3}, upper {:.3}), PM {:.3} deg",
            m.gain_margin_db, m.lower_gain_margin_db, m.upper_gain_margin_db, m.phase_margin_deg
        );
        assert!(m.closed_loop_stable);
        let k_hi = 10f64.powf(m.upper_gain_margin_db / 20.0);
        let k_lo = 10f64.powf(m.lower_gain_margin_db / 20.0);
        assert!(k_lo > 0.0 && k_lo < 1.0 && k_hi > 1.0 && k_hi.is_finite());
        // Bisection puts the crossings to ~1e-12 in frequency; 1e-6 in gain
        // is far outside that and far inside the pole motion.
        assert!(closed_loop_radius(&l, k_hi * (1.0 - 1e-6)).unwrap() < 1.0);
        assert!(closed_loop_radius(&l, k_hi * (1.0 + 1e-6)).unwrap() > 1.0);
        assert!(closed_loop_radius(&l, k_lo * (1.0 + 1e-6)).unwrap() < 1.0);
        assert!(closed_loop_radius(&l, k_lo * (1.0 - 1e-6)).unwrap() > 1.0);
        assert!(m.phase_margin_deg > 0.0 && m.phase_margin_deg < 180.0);
    }
}
