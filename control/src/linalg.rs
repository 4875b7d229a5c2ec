//! ndarray <-> faer glue: the dense factorizations the rest of the crate uses.
//!
//! ndarray holds the data everywhere in the crate (it is what HDF5 reads and
//! writes); faer does the factorizations. Each function copies in and out,
//! which costs O(n^2) next to the O(n^3) factorization.

use crate::error::{ControlError, Result};
use faer::prelude::*;
use ndarray::{Array1, Array2};
use num_complex::Complex64;

/// Copies an ndarray matrix into a faer matrix.
pub fn to_faer(a: &Array2<f64>) -> Mat<f64> {
    match a.as_slice() {
        // Row-major data: faer's blocked transposing copy, not element indexing
        // (which costs as much as a small factorization for a 1000 x 1000 Hankel).
        Some(data) => MatRef::from_row_major_slice(data, a.nrows(), a.ncols()).to_owned(),
        None => Mat::from_fn(a.nrows(), a.ncols(), |i, j| a[[i, j]]),
    }
}

/// Copies a faer matrix (view) into a row-major ndarray matrix.
pub fn from_faer(m: MatRef<'_, f64>) -> Array2<f64> {
    let (r, c) = (m.nrows(), m.ncols());
    // The transpose's columns are the rows, contiguous after one blocked copy.
    let t = m.transpose().to_owned();
    let mut data = Vec::with_capacity(r * c);
    for i in 0..r {
        data.extend_from_slice(t.col_as_slice(i));
    }
    Array2::from_shape_vec((r, c), data).expect("r x c elements")
}

fn check_finite(a: &Array2<f64>, what: &str) -> Result<()> {
    if a.iter().any(|v| !v.is_finite()) {
        return Err(ControlError::invalid(format!(
            "{what}: matrix holds NaN or Inf"
        )));
    }
    Ok(())
}

/// Thin SVD a = U diag(s) V^T with s descending. Returns (U, s, V), V not V^T.
pub fn svd(a: &Array2<f64>) -> Result<(Array2<f64>, Array1<f64>, Array2<f64>)> {
    check_finite(a, "svd")?;
    let (m, n) = a.dim();
    let k = m.min(n);
    if k == 0 {
        return Ok((
            Array2::zeros((m, 0)),
            Array1::zeros(0),
            Array2::zeros((n, 0)),
        ));
    }
    let f = to_faer(a);
    let s = f
        .thin_svd()
        .map_err(|e| ControlError::Numerical(format!("SVD did not converge: {e:?}")))?;
    let sv = s.S().column_vector();
    let sing = Array1::from_shape_fn(k, |i| sv[i]);
    Ok((from_faer(s.U()), sing, from_faer(s.V())))
}

/// The eigendecomposition of a symmetric matrix, kept factored so that only the
/// eigenvectors asked for are formed: A = Q T Q^T (Householder
/// tridiagonalization), T = Z diag(lambda) Z^T (divide and conquer). Forming a
/// vector of A costs the back-transformation of one column of Z, so k of n
/// vectors cost k/n of it. Written against faer's building blocks because
/// neither faer nor another crate offers a partial symmetric EVD.
pub struct SymmetricEigen {
    /// Householder vectors of Q below the subdiagonal (faer's layout).
    trid: Mat<f64>,
    /// Block Householder factors of Q.
    householder: Mat<f64>,
    /// Eigenvectors of T, in the order of `values`.
    z: Mat<f64>,
    /// Eigenvalues, ordered by decreasing absolute value.
    values: Vec<f64>,
}

impl SymmetricEigen {
    /// Factors a symmetric matrix (only its lower triangle is read).
    pub fn new(a: &Array2<f64>) -> Result<Self> {
        use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
        use faer::linalg::evd::{self, tridiag};
        square(a, "symmetric eigen")?;
        check_finite(a, "symmetric eigen")?;
        let n = a.nrows();
        if n == 0 {
            return Ok(SymmetricEigen {
                trid: Mat::zeros(0, 0),
                householder: Mat::zeros(0, 0),
                z: Mat::zeros(0, 0),
                values: Vec::new(),
            });
        }
        let par = faer::get_global_parallelism();
        let mut trid = to_faer(a);
        let bs = faer::linalg::qr::no_pivoting::factor::recommended_block_size::<f64>(n, n);
        let mut householder = Mat::<f64>::zeros(bs, n - 1);
        let req = StackReq::any_of(&[
            tridiag::tridiag_in_place_scratch::<f64>(n, par, Default::default()),
            evd::self_adjoint_evd_scratch::<f64>(
                n,
                evd::ComputeEigenvectors::Yes,
                par,
                Default::default(),
            ),
        ]);
        let mut buf = MemBuffer::new(req);
        let stack = MemStack::new(&mut buf);
        tridiag::tridiag_in_place(
            trid.as_mut(),
            householder.as_mut(),
            par,
            stack,
            Default::default(),
        );
        let diag = Col::<f64>::from_fn(n, |i| trid[(i, i)]);
        let sub = Col::<f64>::from_fn(n, |i| if i + 1 < n { trid[(i + 1, i)] } else { 0.0 });
        let mut lam = faer::diag::Diag::<f64>::zeros(n);
        let mut zt = Mat::<f64>::zeros(n, n);
        evd::tridiagonal_self_adjoint_evd(
            diag.as_diagonal(),
            sub.as_diagonal(),
            lam.as_mut(),
            Some(zt.as_mut()),
            par,
            stack,
            Default::default(),
        )
        .map_err(|e| ControlError::Numerical(format!("symmetric EVD did not converge: {e:?}")))?;
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&i, &j| lam[j].abs().total_cmp(&lam[i].abs()));
        let values = order.iter().map(|&i| lam[i]).collect();
        let z = Mat::from_fn(n, n, |i, j| zt[(i, order[j])]);
        Ok(SymmetricEigen {
            trid,
            householder,
            z,
            values,
        })
    }

    /// All eigenvalues, by decreasing absolute value.
    pub fn values(&self) -> &[f64] {
        &self.values
    }

    /// The eigenvectors of the k eigenvalues of largest absolute value (n x k,
    /// orthonormal columns, in the order of `values`).
    pub fn leading_vectors(&self, k: usize) -> Array2<f64> {
        use faer::dyn_stack::{MemBuffer, MemStack};
        use faer::linalg::householder;
        let n = self.values.len();
        let k = k.min(n);
        let mut q = self.z.as_ref().subcols(0, k).to_owned();
        if n > 1 && k > 0 {
            let par = faer::get_global_parallelism();
            let bs = self.householder.nrows();
            let mut buf = MemBuffer::new(
                householder::apply_block_householder_sequence_on_the_left_in_place_scratch::<f64>(
                    n - 1,
                    bs,
                    k,
                ),
            );
            householder::apply_block_householder_sequence_on_the_left_in_place_with_conj(
                self.trid.as_ref().submatrix(1, 0, n - 1, n - 1),
                self.householder.as_ref(),
                faer::Conj::No,
                q.as_mut().subrows_mut(1, n - 1),
                par,
                MemStack::new(&mut buf),
            );
        }
        from_faer(q.as_ref())
    }
}

/// C = A B through faer (blocked and parallel, where ndarray's `dot` is
/// single-threaded): for the O(n^3) products of the large Hankel matrices.
pub fn matmul(a: &Array2<f64>, b: &Array2<f64>) -> Array2<f64> {
    assert_eq!(a.ncols(), b.nrows(), "matmul: inner dimensions differ");
    let c = to_faer(a) * to_faer(b);
    from_faer(c.as_ref())
}

/// Eigenvalues of a symmetric matrix (its lower triangle), ascending: a
/// fraction of the cost of `eigvals` on the same matrix.
pub fn sym_eigvals(a: &Array2<f64>) -> Result<Vec<f64>> {
    square(a, "sym_eigvals")?;
    check_finite(a, "sym_eigvals")?;
    if a.nrows() == 0 {
        return Ok(Vec::new());
    }
    to_faer(a)
        .self_adjoint_eigenvalues(faer::Side::Lower)
        .map_err(|e| {
            ControlError::Numerical(format!("symmetric eigenvalues did not converge: {e:?}"))
        })
}

/// Below this dimension the dense factorizations run on one thread: for the
/// 150-state DARE of `cavity bench control`, faer's two threads took 0.065-0.069
/// s against 0.054-0.058 s on one (20 runs each, 2026-12-22), the split
/// costing more than it saves at that size.
const PARALLEL_MIN_DIM: usize = 400;

/// faer's parallelism for an n x n factorization.
fn par_for(n: usize) -> faer::Par {
    if n < PARALLEL_MIN_DIM {
        faer::Par::Seq
    } else {
        faer::get_global_parallelism()
    }
}

/// Eigenvalues of a square matrix (complex, in faer's order).
pub fn eigvals(a: &Array2<f64>) -> Result<Vec<Complex64>> {
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::linalg::evd;
    square(a, "eigvals")?;
    check_finite(a, "eigvals")?;
    let n = a.nrows();
    if n == 0 {
        return Ok(Vec::new());
    }
    let par = par_for(n);
    let f = to_faer(a);
    let mut re = faer::diag::Diag::<f64>::zeros(n);
    let mut im = faer::diag::Diag::<f64>::zeros(n);
    let mut buf = MemBuffer::new(evd::evd_scratch::<f64>(
        n,
        evd::ComputeEigenvectors::No,
        evd::ComputeEigenvectors::No,
        par,
        Default::default(),
    ));
    evd::evd_real(
        f.as_ref(),
        re.as_mut(),
        im.as_mut(),
        None,
        None,
        par,
        MemStack::new(&mut buf),
        Default::default(),
    )
    .map_err(|e| ControlError::Numerical(format!("eigenvalues did not converge: {e:?}")))?;
    Ok((0..n).map(|i| Complex64::new(re[i], im[i])).collect())
}

fn square(a: &Array2<f64>, what: &str) -> Result<()> {
    if a.nrows() != a.ncols() {
        return Err(ControlError::Dimension(format!(
            "{what}: matrix is {:?}; it must be square",
            a.dim()
        )));
    }
    Ok(())
}

/// Solves a x = b by LU with partial pivoting. A singular (to working
/// precision) or non-square `a` is an error, not a vector of Infs.
pub fn solve(a: &Array2<f64>, b: &Array2<f64>) -> Result<Array2<f64>> {
    square(a, "solve")?;
    if b.nrows() != a.nrows() {
        return Err(ControlError::Dimension(format!(
            "solve: A is {:?} but b has {} rows",
            a.dim(),
            b.nrows()
        )));
    }
    check_finite(a, "solve")?;
    check_finite(b, "solve")?;
    let n = a.nrows();
    if n == 0 {
        return Ok(Array2::zeros((0, b.ncols())));
    }
    use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
    use faer::linalg::lu::partial_pivoting::{factor, solve as lu_solve};
    let par = par_for(n);
    // L (unit lower) and U share the factored matrix, as in LAPACK's getrf.
    let mut lu = to_faer(a);
    let mut fwd = vec![0usize; n];
    let mut bwd = vec![0usize; n];
    let mut buf = MemBuffer::new(StackReq::any_of(&[
        factor::lu_in_place_scratch::<usize, f64>(n, n, par, Default::default()),
        lu_solve::solve_in_place_scratch::<usize, f64>(n, b.ncols(), par),
    ]));
    let stack = MemStack::new(&mut buf);
    let (_, perm) = factor::lu_in_place(
        lu.as_mut(),
        &mut fwd,
        &mut bwd,
        par,
        stack,
        Default::default(),
    );
    // Partial pivoting keeps |L| <= 1, so a tiny pivot relative to the largest
    // entry of A means A is singular to working precision.
    let amax = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let umin = (0..n).fold(f64::INFINITY, |m, i| m.min(lu[(i, i)].abs()));
    if amax == 0.0 || umin <= amax * (n as f64) * f64::EPSILON {
        return Err(ControlError::Numerical(format!(
            "solve: the {n} x {n} matrix is singular to working precision \
             (smallest pivot {umin:.3e}, largest entry {amax:.3e})"
        )));
    }
    let mut x = to_faer(b);
    lu_solve::solve_in_place_with_conj(
        lu.as_ref(),
        lu.as_ref(),
        perm,
        faer::Conj::No,
        x.as_mut(),
        par,
        stack,
    );
    let x = from_faer(x.as_ref());
    check_finite(&x, "solve result")?;
    Ok(x)
}

/// f(A) of a symmetric matrix through its eigendecomposition U diag(l) U^T:
/// U diag(f(l)) U^T. The normalizers of the coprime factors need the
/// symmetric square roots (S + B^T X B)^{-1/2}, which a Cholesky factor is
/// not. `a` is symmetrized first; an eigenvalue that f maps to a non-finite
/// value (a negative one under a square root) is an error.
pub fn sym_fn(a: &Array2<f64>, f: impl Fn(f64) -> f64, what: &str) -> Result<Array2<f64>> {
    square(a, what)?;
    check_finite(a, what)?;
    let n = a.nrows();
    if n == 0 {
        return Ok(Array2::zeros((0, 0)));
    }
    let s = (a + &a.t()) * 0.5;
    let e = to_faer(&s)
        .self_adjoint_eigen(faer::Side::Lower)
        .map_err(|e| {
            ControlError::Numerical(format!("{what}: eigendecomposition failed: {e:?}"))
        })?;
    let u = from_faer(e.U());
    let l = e.S().column_vector();
    let mut fu = u.clone();
    for j in 0..n {
        let v = f(l[j]);
        if !v.is_finite() {
            return Err(ControlError::Numerical(format!(
                "{what}: eigenvalue {:.3e} has no finite image",
                l[j]
            )));
        }
        fu.column_mut(j).mapv_inplace(|x| x * v);
    }
    Ok(fu.dot(&u.t()))
}

/// (A)^{-1/2} of a symmetric positive definite matrix.
pub fn sym_inv_sqrt(a: &Array2<f64>, what: &str) -> Result<Array2<f64>> {
    sym_fn(a, |l| if l > 0.0 { 1.0 / l.sqrt() } else { f64::NAN }, what)
}

/// (A)^{1/2} of a symmetric positive semidefinite matrix.
pub fn sym_sqrt(a: &Array2<f64>, what: &str) -> Result<Array2<f64>> {
    // Round-off can leave a zero eigenvalue at -1e-17.
    let tol = 1e-14 * norm_fro(a);
    sym_fn(
        a,
        |l| {
            if l >= -tol {
                l.max(0.0).sqrt()
            } else {
                f64::NAN
            }
        },
        what,
    )
}

/// Inverse of a square nonsingular matrix.
pub fn inv(a: &Array2<f64>) -> Result<Array2<f64>> {
    solve(a, &Array2::eye(a.nrows()))
}

/// Minimal-norm least-squares solution of a x ~ b via the SVD: singular
/// values below max(m, n) eps s_max are treated as zero, so rank-deficient
/// regressions give the minimal-norm solution instead of noise.
pub fn lstsq(a: &Array2<f64>, b: &Array2<f64>) -> Result<Array2<f64>> {
    if b.nrows() != a.nrows() {
        return Err(ControlError::Dimension(format!(
            "lstsq: A is {:?} but b has {} rows",
            a.dim(),
            b.nrows()
        )));
    }
    check_finite(b, "lstsq")?;
    let (u, s, v) = svd(a)?;
    let (m, n) = a.dim();
    let tol = s.first().copied().unwrap_or(0.0) * (m.max(n) as f64) * f64::EPSILON;
    let utb = u.t().dot(b);
    let mut scaled = utb;
    for (i, mut row) in scaled.rows_mut().into_iter().enumerate() {
        let si = s[i];
        let inv = if si > tol { 1.0 / si } else { 0.0 };
        row.mapv_inplace(|x| x * inv);
    }
    Ok(v.dot(&scaled))
}

/// Matrix 1-norm (largest column sum).
pub fn norm1(a: &Array2<f64>) -> f64 {
    a.columns()
        .into_iter()
        .map(|c| c.iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

/// Frobenius norm.
pub fn norm_fro(a: &Array2<f64>) -> f64 {
    a.iter().map(|v| v * v).sum::<f64>().sqrt()
}

/// Matrix exponential by scaling and squaring with the degree-13 Pade
/// approximant (Higham 2005, theta_13 = 5.37).
pub fn expm(a: &Array2<f64>) -> Result<Array2<f64>> {
    square(a, "expm")?;
    check_finite(a, "expm")?;
    let n = a.nrows();
    const B: [f64; 14] = [
        64764752532480000.0,
        32382376266240000.0,
        7771770303897600.0,
        1187353796428800.0,
        129060195264000.0,
        10559470521600.0,
        670442572800.0,
        33522128640.0,
        1323241920.0,
        40840800.0,
        960960.0,
        16380.0,
        182.0,
        1.0,
    ];
    let nrm = norm1(a);
    let s = if nrm > 5.37 {
        (nrm / 5.37).log2().ceil() as i32
    } else {
        0
    };
    let a = a * 2f64.powi(-s);
    let id = Array2::<f64>::eye(n);
    let a2 = a.dot(&a);
    let a4 = a2.dot(&a2);
    let a6 = a4.dot(&a2);
    let inner_u = &a6 * B[13] + &a4 * B[11] + &a2 * B[9];
    let u = a.dot(&(a6.dot(&inner_u) + &a6 * B[7] + &a4 * B[5] + &a2 * B[3] + &id * B[1]));
    let inner_v = &a6 * B[12] + &a4 * B[10] + &a2 * B[8];
    let v = a6.dot(&inner_v) + &a6 * B[6] + &a4 * B[4] + &a2 * B[2] + &id * B[0];
    let mut r = solve(&(&v - &u), &(&v + &u))?;
    for _ in 0..s {
        r = r.dot(&r);
    }
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    fn max_abs_diff(a: &Array2<f64>, b: &Array2<f64>) -> f64 {
        (a - b).iter().fold(0.0f64, |m, v| m.max(v.abs()))
    }

    #[test]
    fn faer_round_trip() {
        let a = array![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]];
        let f = to_faer(&a);
        assert_eq!(f.nrows(), 2);
        assert_eq!(f[(1, 2)], 6.0);
        assert_eq!(from_faer(f.as_ref()), a);
    }

    #[test]
    fn symmetric_eigen_matches_faer_and_forms_only_the_leading_vectors() {
        let n = 300;
        let mut seed = 7u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let g = Array2::from_shape_fn((n, n), |_| rnd());
        let a = &g + &g.t(); // symmetric, indefinite
        let e = SymmetricEigen::new(&a).unwrap();
        let mut want = to_faer(&a)
            .self_adjoint_eigenvalues(faer::Side::Lower)
            .unwrap();
        let ascending = sym_eigvals(&a).unwrap();
        for (x, w) in ascending.iter().zip(&want) {
            assert!(
                (x - w).abs() < 1e-12 * w.abs().max(1.0),
                "sym_eigvals: {x} vs {w}"
            );
        }
        want.sort_by(|x, y| y.abs().total_cmp(&x.abs()));
        let scale = want[0].abs();
        for (x, w) in e.values().iter().zip(&want) {
            assert!((x - w).abs() < 1e-12 * scale, "{x} vs {w}");
        }
        let k = 40;
        let q = e.leading_vectors(k);
        assert_eq!(q.dim(), (n, k));
        let qtq = q.t().dot(&q);
        let aq = a.dot(&q);
        for j in 0..k {
            for i in 0..k {
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((qtq[[i, j]] - want).abs() < 1e-12, "Q^T Q [{i},{j}]");
            }
            let lam = e.values()[j];
            let res = (0..n).fold(0.0f64, |w, i| w.max((aq[[i, j]] - lam * q[[i, j]]).abs()));
            assert!(res < 1e-12 * scale, "residual of vector {j}: {res:.2e}");
        }
    }

    #[test]
    fn layout_copies_round_trip() {
        let a = Array2::from_shape_fn((7, 5), |(i, j)| (i * 10 + j) as f64);
        let f = to_faer(&a);
        assert_eq!(f[(3, 4)], 34.0);
        assert_eq!(from_faer(f.as_ref()), a);
        let t = a.t().to_owned(); // standard layout again
        assert_eq!(from_faer(to_faer(&t).as_ref()), t);
        let strided = a.slice(ndarray::s![..;2, ..]).to_owned();
        assert_eq!(from_faer(to_faer(&strided).as_ref()), strided);
        let fortran = a.t().as_standard_layout().t().to_owned();
        assert_eq!(from_faer(to_faer(&fortran).as_ref()), a);
    }

    #[test]
    fn svd_reconstructs_and_sorts() {
        let a = array![[3.0, 1.0], [1.0, 3.0], [0.0, 2.0]];
        let (u, s, v) = svd(&a).unwrap();
        assert_eq!(u.dim(), (3, 2));
        assert_eq!(v.dim(), (2, 2));
        assert!(s[0] >= s[1]);
        let rec = u.dot(&Array2::from_diag(&s)).dot(&v.t());
        // Backward-stable SVD: reconstruction error ~ a few eps * ||A||.
        assert!(max_abs_diff(&rec, &a) < 1e-13);
        // Diagonal matrix: singular values are the absolute values.
        let (_, s2, _) = svd(&array![[0.0, 0.0], [0.0, -5.0]]).unwrap();
        assert!((s2[0] - 5.0).abs() < 1e-14 && s2[1].abs() < 1e-14);
    }

    #[test]
    fn eigvals_of_rotation_and_triangular() {
        let (c, s) = (0.3f64.cos(), 0.3f64.sin());
        let mut ev = eigvals(&array![[0.9 * c, -0.9 * s], [0.9 * s, 0.9 * c]]).unwrap();
        ev.sort_by(|a, b| a.im.partial_cmp(&b.im).unwrap());
        assert!((ev[1] - Complex64::from_polar(0.9, 0.3)).norm() < 1e-14);
        assert!((ev[0] - Complex64::from_polar(0.9, -0.3)).norm() < 1e-14);
        let mut ev = eigvals(&array![[2.0, 1.0, 0.0], [0.0, -1.0, 5.0], [0.0, 0.0, 0.5]]).unwrap();
        ev.sort_by(|a, b| a.re.partial_cmp(&b.re).unwrap());
        for (e, t) in ev.iter().zip([-1.0, 0.5, 2.0]) {
            assert!((e.re - t).abs() < 1e-13 && e.im.abs() < 1e-13);
        }
    }

    #[test]
    fn solve_inv_and_singular() {
        let a = array![[4.0, 1.0], [2.0, 3.0]];
        let b = array![[1.0], [2.0]];
        let x = solve(&a, &b).unwrap();
        assert!(max_abs_diff(&a.dot(&x), &b) < 1e-14);
        let ai = inv(&a).unwrap();
        assert!(max_abs_diff(&a.dot(&ai), &Array2::eye(2)) < 1e-14);
        let sing = array![[1.0, 2.0], [2.0, 4.0]];
        assert!(matches!(solve(&sing, &b), Err(ControlError::Numerical(_))));
        assert!(matches!(
            solve(&array![[1.0, 2.0]], &b),
            Err(ControlError::Dimension(_))
        ));
    }

    #[test]
    fn lstsq_overdetermined_and_rank_deficient() {
        // Fit y = 1 + 2 t exactly.
        let t = [0.0, 1.0, 2.0, 3.0];
        let a = Array2::from_shape_fn((4, 2), |(i, j)| if j == 0 { 1.0 } else { t[i] });
        let b = Array2::from_shape_fn((4, 1), |(i, _)| 1.0 + 2.0 * t[i]);
        let x = lstsq(&a, &b).unwrap();
        assert!((x[[0, 0]] - 1.0).abs() < 1e-13 && (x[[1, 0]] - 2.0).abs() < 1e-13);
        // Two identical columns: the minimal-norm solution splits the weight.
        let a = array![[1.0, 1.0], [2.0, 2.0]];
        let b = array![[2.0], [4.0]];
        let x = lstsq(&a, &b).unwrap();
        assert!((x[[0, 0]] - 1.0).abs() < 1e-13 && (x[[1, 0]] - 1.0).abs() < 1e-13);
    }

    #[test]
    fn expm_known_cases() {
        // Rotation generator: exp([[0, -w], [w, 0]] t) is a rotation.
        let w = 7.0;
        let e = expm(&array![[0.0, -w], [w, 0.0]]).unwrap();
        let exact = array![[w.cos(), -w.sin()], [w.sin(), w.cos()]];
        // Norm 7 forces one squaring; measured error ~1e-15.
        assert!(max_abs_diff(&e, &exact) < 1e-13);
        // Nilpotent Jordan block: exp(N) = I + N + N^2/2.
        let e = expm(&array![[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]).unwrap();
        let exact = array![[1.0, 1.0, 0.5], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]];
        assert!(max_abs_diff(&e, &exact) < 1e-14);
        // Large diagonal: many squarings, relative accuracy must hold.
        let e = expm(&array![[-30.0, 0.0], [0.0, 10.0]]).unwrap();
        assert!(((e[[0, 0]] - (-30f64).exp()) / (-30f64).exp()).abs() < 1e-12);
        assert!(((e[[1, 1]] - 10f64.exp()) / 10f64.exp()).abs() < 1e-12);
        assert!(e[[0, 1]].abs() < 1e-12);
    }
}
