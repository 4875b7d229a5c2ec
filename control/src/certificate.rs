//! Where a regulator is guaranteed: the generalized stability margin of any
//! plant-regulator pair, the frequency-weighted nu-gap of shaped plants, the
//! certificate rule, and the smallest family of regulators whose certified
//! sets cover a grid of operating points.
//!
//! The loop-shaping regulator is K = W1 Ks (u = +K y): the plant is only
//! ever seen through the cycle P W1 Ks. The robust-stability theorem
//! (`shared/notes/loop-shaping-and-nu-gap.md`, section 5) applied to the
//! shaped pair says: if (P0 W1, Ks) is stable and
//! delta_nu(P0 W1, P1 W1) < b(P0 W1, Ks), then (P1 W1, Ks) is stable, i.e.
//! (P1, K) is. So the distance that decides whether K holds P1 is the nu-gap
//! of the shaped plants, measured with the design's own weight: where
//! |W1 P| is far below 1 (W1 rolls off) or far above it, the chordal
//! distance of the shaped plants is small whatever the unshaped plants do
//! there, and model errors in those bands stop counting. The plain nu-gap is
//! the special case W1 = I.

use crate::error::{ControlError, Result};
use crate::loop_shaping::stability_margin;
use crate::lti::StateSpace;
use crate::nugap::{NuGap, nu_gap};

/// b(P, K) of a regulator in this crate's convention (y -> uf, u = uw - uf):
/// 1 / ||[I; K'](I - P K')^-1 [I, P]||_inf with K' = -K if the loop is
/// stable, 0 if not. Any pair: the regulator need not have been designed on
/// this plant.
pub fn margin(plant: &StateSpace, regulator: &StateSpace) -> Result<f64> {
    stability_margin(plant, &regulator.scaled(-1.0))
}

/// The shaped plant P W1 (the signal passes W1, then P).
pub fn shaped(plant: &StateSpace, weight: &StateSpace) -> Result<StateSpace> {
    weight.series(plant)
}

/// delta_nu(P1 W1, P2 W1): the nu-gap that the loop-shaping theorem compares
/// with b(P W1, Ks) (see the module docs).
pub fn weighted_nu_gap(p1: &StateSpace, p2: &StateSpace, weight: &StateSpace) -> Result<NuGap> {
    nu_gap(&shaped(p1, weight)?, &shaped(p2, weight)?)
}

/// A loop-shaping regulator as the certificate needs it: the weight W1 and
/// the shaped controller Ks (u = +Ks y) besides the regulator itself.
#[derive(Debug, Clone)]
pub struct Shaped {
    /// y -> uf, u = uw - uf: -(W1 Ks).
    pub regulator: StateSpace,
    pub weight: StateSpace,
    pub shaped_controller: StateSpace,
}

impl Shaped {
    /// b(P W1, Ks): the margin the weighted nu-gap is compared with.
    pub fn shaped_margin(&self, plant: &StateSpace) -> Result<f64> {
        stability_margin(&shaped(plant, &self.weight)?, &self.shaped_controller)
    }
}

/// The certificate of one regulator at one operating point.
#[derive(Debug, Clone, PartialEq)]
pub struct Certificate {
    /// Spectral radius of the loop (the point's model, the regulator).
    pub spectral_radius: f64,
    pub stable: bool,
    /// b(P W1, Ks) with the point's model (0 if the loop is unstable).
    pub margin: f64,
    /// b(P, K) unshaped, for reference.
    pub margin_unshaped: f64,
    /// The measured model uncertainty at the point (a weighted nu-gap).
    pub uncertainty: f64,
    /// stable and margin > uncertainty.
    pub certified: bool,
}

/// Which points a regulator's certificates certify.
pub fn certified_set(certs: &[Certificate]) -> Vec<bool> {
    certs.iter().map(|c| c.certified).collect()
}

/// The least margin over uncertainty where the certificates certify,
/// within [0, 1] (0 if nowhere): how much a regulator has to spare.
pub fn least_spare(certs: &[Certificate]) -> f64 {
    certs
        .iter()
        .filter(|c| c.certified)
        .map(|c| c.margin - c.uncertainty)
        .fold(f64::INFINITY, f64::min)
        .clamp(0.0, 1.0)
}

/// The certificate rule: the loop with the point's model is stable and the
/// margin b(P W1, Ks) exceeds the measured uncertainty there (the weighted
/// nu-gap between the model and one identified from an independent record
/// of the same point). Then every plant as close to the model as that
/// record's model is held.
pub fn certify(model: &StateSpace, k: &Shaped, uncertainty: f64) -> Result<Certificate> {
    if !(0.0..=1.0).contains(&uncertainty) {
        return Err(ControlError::invalid(format!(
            "certificate: the uncertainty {uncertainty} must be a nu-gap in [0, 1]"
        )));
    }
    let rho = model.feedback(&k.regulator, -1.0)?.spectral_radius()?;
    let stable = rho < 1.0;
    let b = if stable { k.shaped_margin(model)? } else { 0.0 };
    let bu = if stable {
        margin(model, &k.regulator)?
    } else {
        0.0
    };
    Ok(Certificate {
        spectral_radius: rho,
        stable,
        margin: b,
        margin_unshaped: bu,
        uncertainty,
        certified: stable && b > uncertainty,
    })
}

/// The chosen family: indices of candidates, the points no candidate
/// covers, and whether the choice is provably the fewest.
#[derive(Debug, Clone, PartialEq)]
pub struct Cover {
    pub chosen: Vec<usize>,
    pub uncovered: Vec<usize>,
    pub exact: bool,
}

/// The fewest candidates whose sets (`sets[c][p]`: candidate c covers point
/// p) cover every coverable point. Exhaustive up to `max_exact` candidates
/// (among the fewest, the largest total `score` wins), greedy beyond (most
/// new points, then score). Points no candidate covers are `uncovered`.
pub fn cover(sets: &[Vec<bool>], score: &[f64], max_exact: usize) -> Result<Cover> {
    let n_points = sets.first().map_or(0, Vec::len);
    if sets.iter().any(|s| s.len() != n_points) || score.len() != sets.len() {
        return Err(ControlError::Dimension(
            "cover: every candidate needs one flag per point and one score".into(),
        ));
    }
    let coverable: Vec<bool> = (0..n_points).map(|p| sets.iter().any(|s| s[p])).collect();
    let uncovered: Vec<usize> = (0..n_points).filter(|&p| !coverable[p]).collect();
    let covers =
        |pick: &[usize]| (0..n_points).all(|p| !coverable[p] || pick.iter().any(|&c| sets[c][p]));
    if covers(&[]) {
        return Ok(Cover {
            chosen: Vec::new(),
            uncovered,
            exact: true,
        });
    }
    for k in 1..=max_exact.min(sets.len()) {
        let mut best: Option<(f64, Vec<usize>)> = None;
        for pick in combinations(sets.len(), k) {
            if covers(&pick) {
                let s: f64 = pick.iter().map(|&c| score[c]).sum();
                if best.as_ref().is_none_or(|(b, _)| s > *b) {
                    best = Some((s, pick));
                }
            }
        }
        if let Some((_, chosen)) = best {
            return Ok(Cover {
                chosen,
                uncovered,
                exact: true,
            });
        }
    }
    // Greedy: the candidate covering most points still open, then the best
    // score.
    let mut open = coverable.clone();
    let mut chosen = Vec::new();
    while open.iter().any(|&o| o) {
        let gain = |c: usize| (0..n_points).filter(|&p| open[p] && sets[c][p]).count();
        let c = (0..sets.len())
            .filter(|c| !chosen.contains(c))
            .max_by(|&a, &b| gain(a).cmp(&gain(b)).then(score[a].total_cmp(&score[b])))
            .expect("an open coverable point has a candidate");
        for p in 0..n_points {
            if sets[c][p] {
                open[p] = false;
            }
        }
        chosen.push(c);
    }
    chosen.sort_unstable();
    Ok(Cover {
        chosen,
        uncovered,
        exact: false,
    })
}

/// Every k-subset of 0..n in lexicographic order.
fn combinations(n: usize, k: usize) -> Vec<Vec<usize>> {
    let mut out = Vec::new();
    let mut idx: Vec<usize> = (0..k).collect();
    if k > n {
        return out;
    }
    loop {
        out.push(idx.clone());
        let Some(i) = (0..k).rev().find(|&i| idx[i] != i + n - k) else {
            return out;
        };
        idx[i] += 1;
        for j in i + 1..k {
            idx[j] = idx[j - 1] + 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::loop_shaping::{LoopShapingOptions, central_controller, design};
    use ndarray::{Array2, array};
    use num_complex::Complex64;
    use std::f64::consts::PI;

    /// b(z) / a(z) sampled at 1.
    fn tf(num: &[f64], den: &[f64]) -> StateSpace {
        crate::test_systems::tf(num, den, 1.0)
    }

    fn gain(k: f64) -> StateSpace {
        StateSpace::new(
            Array2::zeros((0, 0)),
            Array2::zeros((0, 1)),
            Array2::zeros((1, 0)),
            array![[k]],
            1.0,
        )
        .unwrap()
    }

    /// Pair d of the notes: the lightly damped unstable pair and its 3 %
    /// frequency shift.
    fn pair_d() -> (StateSpace, StateSpace) {
        let r: f64 = 1.015;
        let osc = |t: f64| tf(&[0.02, 0.01], &[1.0, -2.0 * r * t.cos(), r * r]);
        (osc(0.5), osc(0.515))
    }

    #[test]
    fn margin_of_any_pair_matches_the_notes_theorem_check() {
        // Notes [4.1]: K the central controller of P0 at 1.1 gamma_min
        // (gamma_min 2.014681); b(P0, K) = 0.4565, b(P1, K) = 0.4222 >= the
        // theorem's bound 0.0786 (4 printed decimals).
        let (p0, p1) = pair_d();
        let c = central_controller(&p0, 1.1).unwrap();
        assert!((c.gamma_min - 2.014681).abs() < 1e-6, "{}", c.gamma_min);
        let k = c.controller.scaled(-1.0); // this crate's convention
        let b0 = margin(&p0, &k).unwrap();
        let b1 = margin(&p1, &k).unwrap();
        assert!((b0 - 0.4565).abs() < 5e-5, "b(P0, K) = {b0}");
        assert!((b1 - 0.4222).abs() < 5e-5, "b(P1, K) = {b1}");
        let d = nu_gap(&p0, &p1).unwrap().value;
        let bound = (b0.asin() - d.asin()).sin();
        assert!((bound - 0.0786).abs() < 5e-5 && b1 >= bound, "{bound}");
        // Notes [4.2]: k P0 loses the loop above k = 9.14 and below 0.362.
        for (k_gain, held) in [(9.0, true), (9.3, false), (0.37, true), (0.355, false)] {
            let b = margin(&gain(k_gain).series(&p0).unwrap(), &k).unwrap();
            assert_eq!(b > 0.0, held, "gain {k_gain}: b = {b}");
        }
    }

    #[test]
    fn weighted_gap_has_the_closed_forms_of_a_scaled_pair() {
        // Pair b scaled: W P2 = 1.1 W P1 with |W P1| = |w| / |e^{iw} - 1.2|
        // in [|w| / 2.2, |w| / 0.2]. kappa(r) = 0.1 r / sqrt((1 + r^2)(1 +
        // 1.21 r^2)) peaks at r^2 = 1 / 1.1 with 0.05 / 1.05 when that r is
        // reached (w = 2, as the plain pair); at w = 0.2 |W P1| <= 0.5, so
        // the supremum is kappa(0.5) at w = 0.
        let p1 = tf(&[0.5], &[1.0, -1.2]);
        let p2 = tf(&[0.55], &[1.0, -1.2]);
        let plain = nu_gap(&p1, &p2).unwrap().value;
        let at1 = weighted_nu_gap(&p1, &p2, &gain(1.0)).unwrap().value;
        assert!((plain - at1).abs() < 1e-14);
        let g2 = weighted_nu_gap(&p1, &p2, &gain(2.0)).unwrap();
        assert!((g2.value - 0.05 / 1.05).abs() < 1e-12, "{g2:?}");
        let g02 = weighted_nu_gap(&p1, &p2, &gain(0.2)).unwrap();
        let r: f64 = 0.5;
        let truth = 0.1 * r / ((1.0 + r * r) * (1.0 + 1.21 * r * r)).sqrt();
        assert!(
            (g02.value - truth).abs() < 1e-12,
            "{} vs {truth}",
            g02.value
        );
        assert!(g02.at_hz.abs() < 1e-6, "peak at {}", g02.at_hz);
        // A weight cannot repair a failed winding condition (pair c: the
        // pole crosses the circle at small gain); a large enough gain makes
        // it pair c2-like (|W P(1)| > 1) and the condition holds.
        let c1 = tf(&[0.001], &[1.0, -0.99]);
        let c2 = tf(&[0.001], &[1.0, -1.01]);
        assert!(
            !weighted_nu_gap(&c1, &c2, &gain(3.0))
                .unwrap()
                .winding_condition
        );
        let big = weighted_nu_gap(&c1, &c2, &gain(50.0)).unwrap();
        assert!(big.winding_condition, "{big:?}");
        assert!((big.value - 10.0 / 26.0).abs() < 1e-12, "{big:?}"); // = pair c2
    }

    /// The plants of the band-limited check: the same resonance at w = 0.5,
    /// and a second, weak and lightly damped one at w = 2.5 that moves.
    fn band_pair() -> (StateSpace, StateSpace) {
        let (p0, _) = pair_d();
        let r2: f64 = 0.99;
        let hf = |t: f64| tf(&[0.004, 0.0], &[1.0, -2.0 * r2 * t.cos(), r2 * r2]);
        (
            p0.parallel(&hf(2.5)).unwrap(),
            p0.parallel(&hf(2.7)).unwrap(),
        )
    }

    #[test]
    fn a_low_pass_weight_discounts_out_of_band_model_errors() {
        // The plain gap sees the moving high-frequency mode; with a
        // low-pass weight (|W| = 1 at 0, 0.026 at w = 2.5) the shaped plants
        // differ only where |W P| << 1. The weighted gap is checked against
        // the SISO chordal formula evaluated independently on a dense grid.
        let (p1, p2) = band_pair();
        let w = tf(&[0.1], &[1.0, -0.9]);
        let plain = nu_gap(&p1, &p2).unwrap();
        let weighted = weighted_nu_gap(&p1, &p2, &w).unwrap();
        assert!(plain.value > 0.3, "{plain:?}");
        assert!(weighted.value < 0.05, "{weighted:?}");
        let (e1, e2, ew) = (
            p1.evaluator().unwrap(),
            p2.evaluator().unwrap(),
            w.evaluator().unwrap(),
        );
        let kappa = |t: f64| {
            let z = Complex64::from_polar(1.0, t);
            let wz = ew.eval_siso(z).unwrap();
            let (a, b) = (wz * e1.eval_siso(z).unwrap(), wz * e2.eval_siso(z).unwrap());
            (a - b).norm() / ((1.0 + a.norm_sqr()) * (1.0 + b.norm_sqr())).sqrt()
        };
        let dense = (0..=400_000)
            .map(|i| kappa(PI * i as f64 / 400_000.0))
            .fold(0.0, f64::max);
        assert!(weighted.winding_condition);
        assert!(
            (weighted.value - dense).abs() < 1e-6 && weighted.value >= dense - 1e-12,
            "{} vs dense {dense}",
            weighted.value
        );
    }

    fn shaped_design(p: &StateSpace, w: &StateSpace) -> Shaped {
        let ls = design(
            p,
            &LoopShapingOptions {
                weight: Some(w.clone()),
                gamma_factor: 1.1,
                actuator: None,
            },
        )
        .unwrap();
        Shaped {
            regulator: ls.controller,
            weight: ls.weight,
            shaped_controller: ls.shaped_controller,
        }
    }

    #[test]
    fn the_certificate_holds_where_the_theorem_does() {
        // Designed on the first band plant with the low-pass weight: the
        // second is within the weighted gap of it, not within the plain
        // one, and is held (the theorem on the shaped pair).
        let (p1, p2) = band_pair();
        let w = tf(&[0.1], &[1.0, -0.9]);
        let k = shaped_design(&p1, &w);
        let dw = weighted_nu_gap(&p1, &p2, &w).unwrap().value;
        let cert = certify(&p1, &k, dw).unwrap();
        assert!(cert.stable && cert.certified, "{cert:?}");
        // The plain gap alone would not certify it.
        let plain = nu_gap(&p1, &p2).unwrap().value;
        assert!(
            plain > cert.margin,
            "plain {plain} against b {}",
            cert.margin
        );
        let held = p2
            .feedback(&k.regulator, -1.0)
            .unwrap()
            .spectral_radius()
            .unwrap();
        assert!(held < 1.0, "the theorem's plant is held: {held}");
        // Its margin on P2 obeys the theorem's lower bound.
        let b2 = k.shaped_margin(&p2).unwrap();
        assert!(b2 >= (cert.margin.asin() - dw.asin()).sin() - 1e-9, "{b2}");
        // An uncertainty beyond the margin: not certified, still stable.
        let c = certify(&p1, &k, (cert.margin + 0.01).min(1.0)).unwrap();
        assert!(c.stable && !c.certified, "{c:?}");
        // A plant the regulator does not hold: unstable, margin 0.
        let far = gain(30.0).series(&p1).unwrap();
        let c = certify(&far, &k, 0.0).unwrap();
        assert!(!c.stable && !c.certified && c.margin == 0.0, "{c:?}");
        assert!(certify(&p1, &k, 1.5).is_err());
    }

    #[test]
    fn cover_is_exact_where_greedy_is_not() {
        // Greedy takes the 4-point set first and then needs two more; the
        // fewest is the two 3-point sets.
        let f = |v: &[usize]| (0..7).map(|p| v.contains(&p)).collect::<Vec<_>>();
        let sets = [f(&[0, 1, 2]), f(&[3, 4, 5]), f(&[1, 2, 4, 5])];
        let c = cover(&sets, &[0.0; 3], 3).unwrap();
        assert_eq!(c.chosen, vec![0, 1]);
        assert_eq!(c.uncovered, vec![6]);
        assert!(c.exact);
        let g = cover(&sets, &[0.0; 3], 0).unwrap();
        assert_eq!(g.chosen, vec![0, 1, 2]);
        assert!(!g.exact);
        // Ties among the fewest go to the larger score.
        let sets = [f(&[0, 1, 2, 3, 4, 5]), f(&[0, 1, 2, 3, 4, 5])];
        assert_eq!(cover(&sets, &[0.2, 0.3], 3).unwrap().chosen, vec![1]);
        // Nothing to cover.
        let none = cover(&[f(&[])], &[0.0], 3).unwrap();
        assert!(none.chosen.is_empty() && none.uncovered.len() == 7);
        assert!(cover(&[f(&[0])], &[], 3).is_err());
        assert_eq!(combinations(4, 2).len(), 6);
        assert_eq!(combinations(2, 3).len(), 0);
    }
}
