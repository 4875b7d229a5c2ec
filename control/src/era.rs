//! Eigensystem Realization Algorithm (Section 2): a balanced realization of
//! order n from Markov parameters Y_0..Y_K ((K+1) x q x p).
//!
//! H(0) has blocks Y_(1+i+j), H(1) blocks Y_(2+i+j), i < a, j < b. With the
//! SVD H(0) = R S S^T truncated to n: A = S^-1/2 R^T H(1) S S^-1/2,
//! B = first p columns of S^1/2 S^T, C = first q rows of R S^1/2, D = Y_0.
//! Both Hankel factors then have gramians equal to Sigma_n (Eq. 7).

use crate::error::{ControlError, Result};
use crate::linalg;
use crate::lti::StateSpace;
use ndarray::{Array1, Array2, Array3, s};

/// How the model order is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Order {
    /// Exactly n states.
    Fixed(usize),
    /// The smallest n whose leading singular values hold this fraction (0, 1]
    /// of the sum of all of them.
    Energy(f64),
}

#[derive(Debug, Clone, PartialEq)]
pub struct EraOptions {
    /// Block rows a of the Hankel matrix (default: K/2).
    pub block_rows: Option<usize>,
    /// Block columns b (default: K - a).
    pub block_cols: Option<usize>,
    pub order: Order,
}

impl EraOptions {
    pub fn order(n: usize) -> Self {
        EraOptions {
            block_rows: None,
            block_cols: None,
            order: Order::Fixed(n),
        }
    }
}

#[derive(Debug, Clone)]
pub struct EraResult {
    pub sys: StateSpace,
    /// All singular values of H(0), descending (the Hankel singular values).
    pub hankel_singular_values: Array1<f64>,
    /// 2 x the sum of the discarded singular values (Eq. 8).
    pub hinf_bound: f64,
    /// Numerical rank of H(0).
    pub rank: usize,
}

/// Block Hankel matrix with blocks Y_(first+i+j), i < a, j < b: (a q) x (b p).
pub fn hankel(markov: &Array3<f64>, first: usize, a: usize, b: usize) -> Array2<f64> {
    let (_, q, p) = markov.dim();
    // Row by row into a flat buffer: a block copy per (i, j), or an index
    // division per element, costs more than the data for SISO 1 x 1 blocks.
    let flat = markov.as_standard_layout();
    let flat = flat.as_slice().expect("standard layout");
    let mut data = Vec::with_capacity(a * q * b * p);
    for i in 0..a {
        if q == 1 {
            // One output: block row i is Y_(first+i) .. Y_(first+i+b-1), contiguous.
            let o = (first + i) * p;
            data.extend_from_slice(&flat[o..o + b * p]);
            continue;
        }
        for r in 0..q {
            for j in 0..b {
                let o = (first + i + j) * q * p + r * p;
                data.extend_from_slice(&flat[o..o + p]);
            }
        }
    }
    Array2::from_shape_vec((a * q, b * p), data).expect("a q x b p elements")
}

/// The leading singular triplets of H(0) and all its singular values. A SISO
/// Hankel matrix with a = b is symmetric, and its symmetric EVD gives the SVD
/// (sigma = |lambda|, v = sign(lambda) u) at about a third of the cost, with
/// only the n kept vectors formed: the whole list of singular values (the
/// Hankel singular values, the order by energy, the H-inf bound) stays exact.
enum HankelFactors {
    Svd(Array2<f64>, Array1<f64>, Array2<f64>),
    Symmetric(linalg::SymmetricEigen, Array1<f64>),
}

impl HankelFactors {
    fn new(h0: &Array2<f64>, symmetric: bool) -> Result<Self> {
        if symmetric {
            let e = linalg::SymmetricEigen::new(h0)?;
            let sv = e.values().iter().map(|v| v.abs()).collect();
            Ok(HankelFactors::Symmetric(e, sv))
        } else {
            let (u, sv, v) = linalg::svd(h0)?;
            Ok(HankelFactors::Svd(u, sv, v))
        }
    }

    fn singular_values(&self) -> &Array1<f64> {
        match self {
            HankelFactors::Svd(_, sv, _) | HankelFactors::Symmetric(_, sv) => sv,
        }
    }

    /// (U_n, V_n): the first n left and right singular vectors.
    fn leading(&self, n: usize) -> (Array2<f64>, Array2<f64>) {
        match self {
            HankelFactors::Svd(u, _, v) => (
                u.slice(s![.., ..n]).to_owned(),
                v.slice(s![.., ..n]).to_owned(),
            ),
            HankelFactors::Symmetric(e, _) => {
                let u = e.leading_vectors(n);
                let mut v = u.clone();
                for (j, lam) in e.values()[..n].iter().enumerate() {
                    if *lam < 0.0 {
                        v.column_mut(j).mapv_inplace(|x| -x);
                    }
                }
                (u, v)
            }
        }
    }
}

pub fn era(markov: &Array3<f64>, dt: f64, opt: &EraOptions) -> Result<EraResult> {
    era_with(markov, dt, opt, true)
}

/// `symmetric_path`: whether a symmetric H(0) may go through the symmetric
/// EVD (false forces the SVD, for the test that compares the two).
fn era_with(
    markov: &Array3<f64>,
    dt: f64,
    opt: &EraOptions,
    symmetric_path: bool,
) -> Result<EraResult> {
    check_markov(markov)?;
    let (k1, q, p) = markov.dim();
    let k = k1 - 1;
    let a = opt.block_rows.unwrap_or(k / 2).max(1);
    let b = opt.block_cols.unwrap_or(k - a).max(1);
    if a + b > k {
        return Err(ControlError::invalid(format!(
            "Hankel blocks a = {a}, b = {b} need Y up to Y_{} but only Y_0..Y_{k} are given",
            a + b
        )));
    }
    let h0 = hankel(markov, 1, a, b);
    let factors = HankelFactors::new(&h0, symmetric_path && p == 1 && q == 1 && a == b)?;
    let sv = factors.singular_values().clone();
    let smax = sv.first().copied().unwrap_or(0.0);
    let tol = smax * (h0.nrows().max(h0.ncols()) as f64) * f64::EPSILON;
    let rank = sv.iter().filter(|&&x| x > tol).count();
    if rank == 0 {
        return Err(ControlError::invalid(
            "the Hankel matrix is zero: the Markov parameters show no response to the input",
        ));
    }
    let n = match opt.order {
        Order::Fixed(n) => n,
        Order::Energy(f) => energy_order(f, &sv)?.min(rank),
    };
    if n == 0 {
        return Err(ControlError::invalid(
            "model order 0: ask for at least one state",
        ));
    }
    if n > rank {
        return Err(ControlError::invalid(format!(
            "order {n} is above the numerical rank {rank} of the {} x {} Hankel matrix \
             (singular value {n} is {:.3e}, tolerance {tol:.3e}); choose --order <= {rank}",
            h0.nrows(),
            h0.ncols(),
            sv.get(n - 1).copied().unwrap_or(0.0)
        )));
    }
    let (un, vn) = factors.leading(n);
    drop(factors);
    let sq: Array1<f64> = sv.slice(s![..n]).mapv(f64::sqrt);
    let isq = sq.mapv(|x| 1.0 / x);
    // A = S^-1/2 U^T H1 V S^-1/2, H1 V first: the large product goes to faer.
    let h1 = hankel(markov, 2, a, b);
    let mut am = un.t().dot(&linalg::matmul(&h1, &vn));
    for i in 0..n {
        for j in 0..n {
            am[[i, j]] *= isq[i] * isq[j];
        }
    }
    let mut bm = Array2::zeros((n, p));
    let mut cm = Array2::zeros((q, n));
    for i in 0..n {
        for j in 0..p {
            bm[[i, j]] = sq[i] * vn[[j, i]];
        }
        for r in 0..q {
            cm[[r, i]] = un[[r, i]] * sq[i];
        }
    }
    let dm = markov.slice(s![0, .., ..]).to_owned();
    let sys = StateSpace::new(am, bm, cm, dm, dt)?;
    let hinf_bound = 2.0 * sv.slice(s![n..]).sum();
    Ok(EraResult {
        sys,
        hankel_singular_values: sv,
        hinf_bound,
        rank,
    })
}

/// Markov parameters ERA can use: Y_0, Y_1, Y_2 at least, one input and
/// output at least, all finite.
fn check_markov(markov: &Array3<f64>) -> Result<()> {
    let (k1, q, p) = markov.dim();
    if k1 < 3 || q == 0 || p == 0 {
        return Err(ControlError::invalid(format!(
            "ERA needs at least Y_0, Y_1, Y_2 and one input and output; got {k1} x {q} x {p}"
        )));
    }
    if markov.iter().any(|v| !v.is_finite()) {
        return Err(ControlError::invalid("Markov parameters hold NaN or Inf"));
    }
    Ok(())
}

/// The fewest leading singular values `sv` that hold the fraction `f` of
/// their sum (all of them when rounding keeps the sum short of it).
fn energy_order(f: f64, sv: &Array1<f64>) -> Result<usize> {
    if !(f > 0.0 && f <= 1.0) {
        return Err(ControlError::invalid(format!(
            "energy fraction {f}: it must lie in (0, 1]"
        )));
    }
    let total: f64 = sv.iter().sum();
    let mut acc = 0.0;
    for (i, x) in sv.iter().enumerate() {
        acc += x;
        if acc >= f * total * (1.0 - 1e-12) {
            return Ok(i + 1);
        }
    }
    Ok(sv.len())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lti::c2d_zoh;
    use crate::markov::of_system;
    use ndarray::array;
    use num_complex::Complex64;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Largest distance from each true pole to the nearest estimated one.
    fn pole_err(a: &[Complex64], b: &[Complex64]) -> f64 {
        assert_eq!(a.len(), b.len());
        a.iter()
            .map(|x| b.iter().map(|y| (x - y).norm()).fold(f64::MAX, f64::min))
            .fold(0.0, f64::max)
    }

    fn rot(r: f64, th: f64) -> Array2<f64> {
        array![[r * th.cos(), -r * th.sin()], [r * th.sin(), r * th.cos()]]
    }

    fn block_diag(blocks: &[Array2<f64>]) -> Array2<f64> {
        let n: usize = blocks.iter().map(|b| b.nrows()).sum();
        let mut a = Array2::zeros((n, n));
        let mut o = 0;
        for b in blocks {
            let m = b.nrows();
            a.slice_mut(s![o..o + m, o..o + m]).assign(b);
            o += m;
        }
        a
    }

    fn random_sys(rng: &mut ChaCha8Rng, modes: usize, p: usize, q: usize, rmax: f64) -> StateSpace {
        let blocks: Vec<Array2<f64>> = (0..modes)
            .map(|_| rot(rng.random_range(0.3..rmax), rng.random_range(0.1..3.0)))
            .collect();
        let a = block_diag(&blocks);
        let n = a.nrows();
        let b = Array2::from_shape_fn((n, p), |_| rng.random_range(-1.0..1.0));
        let c = Array2::from_shape_fn((q, n), |_| rng.random_range(-1.0..1.0));
        let d = Array2::from_shape_fn((q, p), |_| rng.random_range(-0.1..0.1));
        StateSpace::new(a, b, c, d, 0.1).unwrap()
    }

    fn recovers(sys: &StateSpace, k: usize) -> f64 {
        let m = of_system(sys, k);
        let r = era(&m, sys.dt, &EraOptions::order(sys.n_states())).unwrap();
        let e = pole_err(&sys.poles().unwrap(), &r.sys.poles().unwrap());
        // Same Markov parameters too, beyond the ones used.
        let m2 = of_system(&r.sys, k + 20);
        let mt = of_system(sys, k + 20);
        let me = (&m2 - &mt).iter().fold(0.0f64, |x, v| x.max(v.abs()));
        assert!(me < 1e-8, "Markov mismatch {me}");
        e
    }

    #[test]
    fn lightly_damped_two_mode_poles() {
        let a = block_diag(&[rot(0.995, 0.3), rot(0.99, 0.8)]);
        let sys = StateSpace::new(
            a,
            array![[1.0], [0.0], [1.0], [0.0]],
            array![[1.0, 0.5, 0.7, 0.0]],
            array![[0.0]],
            0.01,
        )
        .unwrap();
        let e = recovers(&sys, 40);
        // Measured ~1e-14; the contract asks 1e-8.
        assert!(e < 1e-8, "{e}");
    }

    #[test]
    fn two_mass_spring_damper_zoh() {
        // m1 = 1, m2 = 2, k1 = 4, k2 = 2, c1 = 0.1, c2 = 0.05; force on mass 1, position of mass 2.
        let (m1, m2, k1, k2, c1, c2) = (1.0, 2.0, 4.0, 2.0, 0.1, 0.05);
        let ac = array![
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [-(k1 + k2) / m1, k2 / m1, -(c1 + c2) / m1, c2 / m1],
            [k2 / m2, -k2 / m2, c2 / m2, -c2 / m2]
        ];
        let sys = c2d_zoh(
            &ac,
            &array![[0.0], [0.0], [1.0 / m1], [0.0]],
            &array![[0.0, 1.0, 0.0, 0.0]],
            &array![[0.0]],
            0.1,
        )
        .unwrap();
        let e = recovers(&sys, 60);
        assert!(e < 1e-8, "{e}");
    }

    #[test]
    fn mimo_3_in_2_out_8_states() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let sys = random_sys(&mut rng, 4, 3, 2, 0.95);
        let e = recovers(&sys, 30);
        assert!(e < 1e-8, "{e}");
    }

    #[test]
    fn gramians_of_the_realization_are_equal_and_diagonal() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let sys = random_sys(&mut rng, 5, 2, 2, 0.9);
        let (a, b, n) = (20, 20, 10);
        let opt = EraOptions {
            block_rows: Some(a),
            block_cols: Some(b),
            order: Order::Fixed(n),
        };
        let r = era(&of_system(&sys, a + b), 0.1, &opt).unwrap();
        let m = &r.sys;
        // Observability and controllability matrices of the realized model.
        let mut obs = Array2::zeros((a * 2, n));
        let mut ctr = Array2::zeros((n, b * 2));
        let mut ca = m.c.clone();
        let mut ab = m.b.clone();
        for i in 0..a {
            obs.slice_mut(s![i * 2..(i + 1) * 2, ..]).assign(&ca);
            ca = ca.dot(&m.a);
        }
        for j in 0..b {
            ctr.slice_mut(s![.., j * 2..(j + 1) * 2]).assign(&ab);
            ab = m.a.dot(&ab);
        }
        let wo = obs.t().dot(&obs);
        let wc = ctr.dot(&ctr.t());
        let sig = &r.hankel_singular_values;
        // Eq. 7: both gramians of the Hankel factors equal Sigma_n.
        for i in 0..n {
            for j in 0..n {
                let want = if i == j { sig[i] } else { 0.0 };
                assert!(
                    (wo[[i, j]] - want).abs() < 1e-9 * sig[0],
                    "Wo[{i},{j}] = {}",
                    wo[[i, j]]
                );
                assert!(
                    (wc[[i, j]] - want).abs() < 1e-9 * sig[0],
                    "Wc[{i},{j}] = {}",
                    wc[[i, j]]
                );
            }
        }
    }

    #[test]
    fn truncation_error_lies_between_sigma_and_twice_the_tail() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        for trial in 0..5 {
            let sys = random_sys(&mut rng, 6, 1, 1, 0.85);
            // 0.85^300 ~ 1e-21: the finite Hankel matrix holds the whole response.
            let m = of_system(&sys, 300);
            for n in [2, 4, 6] {
                let r = era(&m, sys.dt, &EraOptions::order(n)).unwrap();
                let err = sys
                    .parallel(&r.sys.scaled(-1.0))
                    .unwrap()
                    .hinf_norm()
                    .unwrap()
                    .0;
                let s = &r.hankel_singular_values;
                let lo = s[n];
                let hi = 2.0 * s.slice(s![n..12]).sum();
                assert!((r.hinf_bound - 2.0 * s.slice(s![n..]).sum()).abs() < 1e-12);
                assert!(
                    err >= lo * (1.0 - 1e-6) && err <= hi * (1.0 + 1e-6),
                    "trial {trial} n {n}: {lo} <= {err} <= {hi}"
                );
            }
        }
    }

    #[test]
    fn order_choice_and_errors() {
        let sys = StateSpace::new(
            block_diag(&[rot(0.9, 0.5), rot(0.5, 2.0)]),
            array![[1.0], [0.0], [0.1], [0.0]],
            array![[1.0, 0.0, 1.0, 0.0]],
            array![[0.0]],
            1.0,
        )
        .unwrap();
        let m = of_system(&sys, 40);
        let e = era(&m, 1.0, &EraOptions::order(6)).unwrap_err().to_string();
        assert!(e.contains("above the numerical rank 4"), "{e}");
        let r = era(
            &m,
            1.0,
            &EraOptions {
                block_rows: None,
                block_cols: None,
                order: Order::Energy(1.0),
            },
        )
        .unwrap();
        assert_eq!(r.sys.n_states(), 4);
        let r = era(
            &m,
            1.0,
            &EraOptions {
                block_rows: None,
                block_cols: None,
                order: Order::Energy(0.5),
            },
        )
        .unwrap();
        assert!(r.sys.n_states() < 4);
        assert!(
            era(
                &m,
                1.0,
                &EraOptions {
                    block_rows: Some(30),
                    block_cols: Some(30),
                    order: Order::Fixed(2)
                }
            )
            .is_err()
        );
        assert!(era(&Array3::zeros((10, 1, 1)), 1.0, &EraOptions::order(1)).is_err());
    }

    /// Noisy SISO Markov parameters: 12 lightly damped modes plus white
    /// noise, so the Hankel singular values have no gap (as from a record).
    fn noisy_siso(k: usize, seed: u64) -> Array3<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let sys = random_sys(&mut rng, 6, 1, 1, 0.99);
        let mut m = of_system(&sys, k);
        for v in m.iter_mut() {
            *v += 1e-3 * rng.random_range(-1.0..1.0);
        }
        m
    }

    #[test]
    fn symmetric_path_gives_the_svd_values_and_the_same_model() {
        // The SISO a = b Hankel matrix goes through the symmetric EVD; the
        // forced SVD path is the reference. Issue 16 asks the kept values to
        // 1e-8 relative. Measured: kept values within 1.5e-14 relative, all
        // within 3.7e-15 sigma_1, Markov parameters within 6.4e-15 of their
        // largest, though sigma_(n+1) / sigma_n is 0.997 (no gap at the cut).
        for (seed, n) in [(3u64, 12usize), (4, 40), (5, 90)] {
            let m = noisy_siso(400, seed);
            let opt = EraOptions::order(n);
            let fast = era_with(&m, 1.0, &opt, true).unwrap();
            let full = era_with(&m, 1.0, &opt, false).unwrap();
            let (sf, ss) = (&fast.hankel_singular_values, &full.hankel_singular_values);
            assert_eq!(sf.len(), ss.len());
            for i in 0..n {
                let rel = (sf[i] - ss[i]).abs() / ss[i];
                assert!(rel < 1e-8, "seed {seed}: sigma_{i} off by {rel:.2e}");
            }
            let worst = sf
                .iter()
                .zip(ss.iter())
                .fold(0.0f64, |w, (a, b)| w.max((a - b).abs()));
            assert!(worst < 1e-12 * ss[0], "seed {seed}: {worst:.2e}");
            assert!((fast.hinf_bound - full.hinf_bound).abs() < 1e-10 * full.hinf_bound);
            assert_eq!(fast.rank, full.rank);
            // The two realizations differ by the signs of their states only:
            // the same Markov parameters, the same poles.
            let (mf, ms) = (of_system(&fast.sys, 300), of_system(&full.sys, 300));
            let scale = ms.iter().fold(0.0f64, |w, v| w.max(v.abs()));
            let dm = (&mf - &ms).iter().fold(0.0f64, |w, v| w.max(v.abs()));
            assert!(
                dm < 1e-9 * scale,
                "seed {seed}, n {n}: Markov parameters differ by {dm:.2e}"
            );
            let pe = pole_err(&full.sys.poles().unwrap(), &fast.sys.poles().unwrap());
            assert!(pe < 1e-8, "seed {seed}, n {n}: poles differ by {pe:.2e}");
        }
    }

    #[test]
    fn symmetric_path_keeps_the_sign_of_negative_eigenvalues() {
        // y_k = (-0.8)^k has H(0) = rank one with a negative eigenvalue: the
        // model must still reproduce it (v = sign(lambda) u).
        let m = Array3::from_shape_fn((60, 1, 1), |(k, _, _)| {
            if k == 0 {
                0.0
            } else {
                (-0.8f64).powi(k as i32 - 1)
            }
        });
        let r = era(&m, 1.0, &EraOptions::order(1)).unwrap();
        assert!((r.sys.a[[0, 0]] + 0.8).abs() < 1e-12, "{}", r.sys.a[[0, 0]]);
        let y = of_system(&r.sys, 59);
        let d = (&y - &m).iter().fold(0.0f64, |w, v| w.max(v.abs()));
        assert!(d < 1e-12, "{d:.2e}");
    }
}
