//! Difference operators on one block (no I/O, no physics).
//!
//! First derivative: the explicit 6th-order centred stencil in the interior
//! and at block interfaces (where ghost rows hold the neighbour's values),
//! and at physical boundaries the diagonal-norm summation-by-parts closure of
//! Mattsson & Nordstrom (2004, J. Comput. Phys. 199, 503-540; "SBP 3-6":
//! 3rd order in the 6 boundary rows, 6th in the interior, norm H below).
//! SBP gives a discrete integration by parts, which is what makes the closed
//! box conserve mass and energy to round-off and the closures stable.
//!
//! Filter: q <- q - eps/256 * H^-1 D4^T D4 q in each direction, D4 the 4th
//! undivided difference taken only where its 5 points exist. In the interior
//! this is the standard 8th-order filter with transfer 1 - eps sin^8(kh/2)
//! (eps = 1 removes the odd-even mode in one application); near boundaries
//! it degrades gracefully, stays symmetric positive semi-definite
//! (dissipative) in the H norm and conserves sum_i H_i q_i exactly.

use crate::simd::{madd, simd_dispatch};

/// Ghost rows above and below every block (the filter needs 4).
pub const G: usize = 4;

/// Interior 6th-order coefficients for offsets 1, 2, 3 (antisymmetric).
pub const C6: [f64; 3] = [0.75, -0.15, 1.0 / 60.0];

/// SBP 3-6 boundary rows: derivative at point r uses points 0..9.
pub const SBP: [[f64; 9]; 6] = [
    [
        -1.582_533_518_939_116_3,
        1.905_066_305_223_826,
        0.371_736_635_162_527_2,
        -1.220_272_547_439_372_7,
        0.617_737_563_191_442_6,
        -0.091_734_437_199_306_42,
        0.0,
        0.0,
        0.0,
    ],
    [
        -0.432_901_856_322_317_5,
        0.0,
        -0.004_314_770_110_158_439_6,
        0.841_962_873_553_650_2,
        -0.506_472_155_165_237_7,
        0.101_725_908_044_063_38,
        0.0,
        0.0,
        0.0,
    ],
    [
        -0.187_157_260_543_464_9,
        0.009_559_818_025_328_907,
        0.0,
        -0.685_786_302_717_324_4,
        1.269_119_636_050_657_8,
        -0.405_735_890_815_197_34,
        0.0,
        0.0,
        0.0,
    ],
    [
        0.310_794_924_426_198_94,
        -0.943_692_853_144_243_3,
        0.346_924_177_396_280_4,
        0.0,
        0.193_459_600_671_767_12,
        0.079_078_808_235_367_3,
        0.013_435_342_414_629_596,
        0.0,
        0.0,
    ],
    [
        -0.214_078_964_072_616_48,
        0.772_407_007_744_065,
        -0.873_577_080_952_985_5,
        -0.263_234_734_035_800_44,
        0.0,
        0.724_732_343_108_628_6,
        -0.164_529_643_265_202_5,
        0.018_281_071_473_911_39,
        0.0,
    ],
    [
        0.028_585_724_831_244_34,
        -0.139_498_337_176_472_4,
        0.251_124_403_552_430_3,
        -0.096_751_976_743_301_15,
        -0.651_665_106_580_519_5,
        0.0,
        0.739_709_139_060_752_1,
        -0.147_941_827_812_150_4,
        0.016_437_980_868_016_712,
    ],
];

/// Diagonal norm (quadrature weights) of the 6 boundary points; 1 inside.
pub const H: [f64; 6] = [
    13649.0 / 43200.0,
    12013.0 / 8640.0,
    2711.0 / 4320.0,
    5359.0 / 4320.0,
    7877.0 / 8640.0,
    43801.0 / 43200.0,
];

/// What lies beyond one end of a line of points.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum End {
    /// A physical boundary: SBP closure.
    Boundary,
    /// A block interface: ghost values exist, centred stencil.
    Ghost,
}

/// Norm weight of point k of n with the given ends.
pub fn norm_weight(k: usize, n: usize, lo: End, hi: End) -> f64 {
    if lo == End::Boundary && k < 6 {
        H[k]
    } else if hi == End::Boundary && n - 1 - k < 6 {
        H[n - 1 - k]
    } else {
        1.0
    }
}

/// Derivative in index space at point k of a line accessed by `f(index)`
/// (indices may be negative or >= n at ghost ends).
#[inline(always)]
pub fn d1_at(f: impl Fn(isize) -> f64, k: usize, n: usize, lo: End, hi: End) -> f64 {
    if lo == End::Boundary && k < 6 {
        let c = &SBP[k];
        let mut s = 0.0;
        for (m, cm) in c.iter().enumerate() {
            s += cm * f(m as isize);
        }
        s
    } else if hi == End::Boundary && n - 1 - k < 6 {
        let r = n - 1 - k;
        let c = &SBP[r];
        let mut s = 0.0;
        for (m, cm) in c.iter().enumerate() {
            s -= cm * f((n - 1 - m) as isize);
        }
        s
    } else {
        let k = k as isize;
        C6[0] * (f(k + 1) - f(k - 1))
            + C6[1] * (f(k + 2) - f(k - 2))
            + C6[2] * (f(k + 3) - f(k - 3))
    }
}

simd_dispatch! {
    /// d/dxi along a contiguous row with boundary closures at both ends,
    /// times the inverse metric: out[i] = inv[i] * (D f)_i.
    pub fn dx_row = dx_row_imp(f: &[f64], inv: &[f64], out: &mut [f64])
}

#[inline(always)]
fn dx_row_imp<const FMA: bool>(f: &[f64], inv: &[f64], out: &mut [f64]) {
    let n = f.len();
    let (inv, out) = (&inv[..n], &mut out[..n]);
    for k in 0..6 {
        out[k] = inv[k] * d1_at(|m| f[m as usize], k, n, End::Boundary, End::Boundary);
        let r = n - 1 - k;
        out[r] = inv[r] * d1_at(|m| f[m as usize], r, n, End::Boundary, End::Boundary);
    }
    // Interior on equal-length shifted slices, so the loop has no bounds
    // checks and vectorizes; same arithmetic order as `d1_at`.
    let (a, b, c) = (C6[0], C6[1], C6[2]);
    let m = n - 12;
    let (fm3, fm2, fm1) = (&f[3..3 + m], &f[4..4 + m], &f[5..5 + m]);
    let (fp1, fp2, fp3) = (&f[7..7 + m], &f[8..8 + m], &f[9..9 + m]);
    let (inv, out) = (&inv[6..6 + m], &mut out[6..6 + m]);
    for i in 0..m {
        let d = madd::<FMA>(b, fp2[i] - fm2[i], a * (fp1[i] - fm1[i]));
        out[i] = inv[i] * madd::<FMA>(c, fp3[i] - fm3[i], d);
    }
}

/// The centred y-derivative of one row from the rows at offsets -3..3
/// (`r[0..6]` = offsets -3, -2, -1, 1, 2, 3), times `inv`. Without FMA the
/// sum runs in the order of `dy_row`'s general path, so both give
/// identical bits; with it, as the antisymmetric differences of `dx_row`
/// (7 operations, not 12).
#[inline(always)]
fn dy_centred<const SUB: bool, const FMA: bool>(r: [&[f64]; 6], inv: f64, out: &mut [f64]) {
    let n = out.len();
    let [r0, r1, r2, r3, r4, r5] = r.map(|x| &x[..n]);
    let (a, b, c) = (C6[0], C6[1], C6[2]);
    for i in 0..n {
        let d = if FMA {
            let s = madd::<FMA>(b, r4[i] - r1[i], a * (r3[i] - r2[i]));
            madd::<FMA>(c, r5[i] - r0[i], s) * inv
        } else {
            (-c * r0[i] + -b * r1[i] + -a * r2[i] + a * r3[i] + b * r4[i] + c * r5[i]) * inv
        };
        out[i] = put::<SUB>(out[i], d);
    }
}

/// What a y-derivative row kernel leaves at a point: the derivative `d`,
/// or with `SUB`, -old - d (the divergence's update, fused so that the
/// derivative needs no row buffer and pass of its own).
#[inline(always)]
fn put<const SUB: bool>(old: f64, d: f64) -> f64 {
    if SUB { -old - d } else { d }
}

/// A column range [start, end) of a block edge that is an interface (ghost
/// rows beyond it); the other columns of that edge are physical boundaries.
pub type Cols = Option<(usize, usize)>;

/// Stencil (rows, coefficients) of the y-derivative at row j for columns of
/// the given end types. Rows are offsets from the array's first owned row.
#[inline]
fn y_stencil(
    j: usize,
    ny: usize,
    lo: End,
    hi: End,
    rows: &mut [isize; 9],
    coef: &mut [f64; 9],
) -> usize {
    if lo == End::Boundary && j < 6 {
        for m in 0..9 {
            rows[m] = m as isize;
            coef[m] = SBP[j][m];
        }
        9
    } else if hi == End::Boundary && ny - 1 - j < 6 {
        let r = ny - 1 - j;
        for m in 0..9 {
            rows[m] = (ny - 1 - m) as isize;
            coef[m] = -SBP[r][m];
        }
        9
    } else {
        let j = j as isize;
        let cs = [-C6[2], -C6[1], -C6[0], C6[0], C6[1], C6[2]];
        let os = [-3, -2, -1, 1, 2, 3];
        for m in 0..6 {
            rows[m] = j + os[m];
            coef[m] = cs[m];
        }
        6
    }
}

/// What the y-derivative reads of a block besides the field: `ny` rows of
/// `nx`, the interface column ranges `bot`/`top`, and per row the inverse
/// metrics of boundary-closure (`inv_b`) and interface (`inv_i`) columns.
#[derive(Debug, Clone, Copy)]
pub struct YGrid<'a> {
    pub nx: usize,
    pub ny: usize,
    pub bot: Cols,
    pub top: Cols,
    pub inv_b: &'a [f64],
    pub inv_i: &'a [f64],
}

/// The rows the y-stencils of owned row j can read, [lo, hi]: the centred
/// and interface stencil's j-3..j+3 (ghost rows below 0 or from ny), and
/// the closures' first or last 9 rows near a physical end.
pub fn y_rows(j: usize, ny: usize) -> (isize, isize) {
    let (j, n) = (j as isize, ny as isize);
    let mut lo = j - 3;
    let mut hi = j + 3;
    if j < 6 {
        lo = lo.min(0);
        hi = hi.max(8);
    }
    if n - 1 - j < 6 {
        lo = lo.min(n - 9);
        hi = hi.max(n - 1);
    }
    (lo, hi)
}

/// Most rows `y_rows` spans: 12 from ny = 12 on (j = 0: -3..8), ny + 6 below.
pub const Y_ROWS_MAX: usize = 20;

/// The rows `y_rows(j, ny)` of one field, wherever they are stored (a
/// whole field with its ghost rows, or a ring of computed rows): `rows[r -
/// lo]` is row r, each of nx values.
#[derive(Clone, Copy)]
pub struct YRows<'a> {
    pub lo: isize,
    pub rows: [&'a [f64]; Y_ROWS_MAX],
}

impl<'a> YRows<'a> {
    /// Row r (of `y_rows`' range) from `get`.
    pub fn gather(j: usize, ny: usize, get: impl Fn(isize) -> &'a [f64]) -> Self {
        let (lo, hi) = y_rows(j, ny);
        assert!(
            (hi - lo + 1) as usize <= Y_ROWS_MAX,
            "ny = {ny}: the y-stencils need more than {Y_ROWS_MAX} rows"
        );
        let mut rows: [&[f64]; Y_ROWS_MAX] = [&[]; Y_ROWS_MAX];
        for r in lo..=hi {
            rows[(r - lo) as usize] = get(r);
        }
        YRows { lo, rows }
    }

    /// The rows from a whole field (G ghost rows below and above, rows of
    /// length nx).
    pub fn of_field(field: &'a [f64], nx: usize, ny: usize, j: usize) -> Self {
        Self::gather(j, ny, |r| {
            let o = (r + G as isize) as usize * nx;
            &field[o..o + nx]
        })
    }

    #[inline]
    fn row(&self, r: isize) -> &'a [f64] {
        self.rows[(r - self.lo) as usize]
    }
}

simd_dispatch! {
    /// Owned row j of d/dy from the rows `f` (`YRows` of j). Columns inside
    /// `bot`/`top` use the ghost (interface) stencil near that edge, the
    /// others the boundary closure; each with its own inverse metric.
    pub fn dy_row = dy_row_imp(f: &YRows<'_>, y: &YGrid<'_>, j: usize, out: &mut [f64])
}

simd_dispatch! {
    /// `dy_row` fused with the divergence's update: out = -out - d/dy.
    pub fn dy_row_neg_sub = dy_row_neg_sub_imp(
        f: &YRows<'_>,
        y: &YGrid<'_>,
        j: usize,
        out: &mut [f64],
    )
}

#[inline(always)]
fn dy_row_imp<const FMA: bool>(f: &YRows<'_>, y: &YGrid<'_>, j: usize, out: &mut [f64]) {
    dy_row_gen::<false, FMA>(f, y, j, out)
}

#[inline(always)]
fn dy_row_neg_sub_imp<const FMA: bool>(f: &YRows<'_>, y: &YGrid<'_>, j: usize, out: &mut [f64]) {
    dy_row_gen::<true, FMA>(f, y, j, out)
}

// long: the y-derivative kernel of every RHS row, inlined into each SIMD
// instance: the stencil choice per column run and the sums it feeds stay
// in one body so that the run bounds stay visible to the vectorizer.
#[inline(always)]
fn dy_row_gen<const SUB: bool, const FMA: bool>(
    f: &YRows<'_>,
    y: &YGrid<'_>,
    j: usize,
    out: &mut [f64],
) {
    let YGrid {
        nx, ny, bot, top, ..
    } = *y;
    let (inv_b, inv_i) = (y.inv_b[j], y.inv_i[j]);
    let near_bot = j < 6;
    let near_top = ny - 1 - j < 6;
    let row = |r: isize| &f.row(r)[..nx];
    if !(near_bot || near_top) {
        let j = j as isize;
        let rows = [-3, -2, -1, 1, 2, 3].map(|o| row(j + o));
        dy_centred::<SUB, FMA>(rows, inv_b, &mut out[..nx]);
        return;
    }
    // Split the columns into runs with one stencil each.
    let mut runs: [(usize, usize, End, End); 3] = [(0, nx, End::Boundary, End::Boundary); 3];
    let mut nruns = 1;
    let range = if near_bot {
        bot
    } else if near_top {
        top
    } else {
        None
    };
    if near_bot || near_top {
        match range {
            Some((a, b)) => {
                let (lo_i, hi_i) = if near_bot {
                    (End::Ghost, End::Boundary)
                } else {
                    (End::Boundary, End::Ghost)
                };
                runs[0] = (0, a, End::Boundary, End::Boundary);
                runs[1] = (a, b, lo_i, hi_i);
                runs[2] = (b, nx, End::Boundary, End::Boundary);
                nruns = 3;
            }
            None => runs[0] = (0, nx, End::Boundary, End::Boundary),
        }
    } else {
        runs[0] = (0, nx, End::Ghost, End::Ghost);
    }
    let mut rows = [0isize; 9];
    let mut coef = [0.0; 9];
    for &(a, b, lo, hi) in &runs[..nruns] {
        if a >= b {
            continue;
        }
        let m = y_stencil(j, ny, lo, hi, &mut rows, &mut coef);
        let inv = if lo == End::Ghost || hi == End::Ghost {
            inv_i
        } else {
            inv_b
        };
        let inv = if !(near_bot || near_top) { inv_b } else { inv };
        // The nonzero terms, summed in stencil order.
        let mut cs = [0.0; 9];
        let mut rs: [&[f64]; 9] = [&[]; 9];
        let mut nz = 0;
        for t in 0..m {
            if coef[t] != 0.0 {
                cs[nz] = coef[t];
                rs[nz] = &row(rows[t])[a..b];
                nz += 1;
            }
        }
        let o = &mut out[a..b];
        match nz {
            5 => sum_rows::<5, SUB, FMA>(&cs, &rs, inv, o),
            6 => sum_rows::<6, SUB, FMA>(&cs, &rs, inv, o),
            7 => sum_rows::<7, SUB, FMA>(&cs, &rs, inv, o),
            8 => sum_rows::<8, SUB, FMA>(&cs, &rs, inv, o),
            9 => sum_rows::<9, SUB, FMA>(&cs, &rs, inv, o),
            _ => unreachable!("the SBP and centred stencils have 5 to 9 nonzero terms"),
        }
    }
}

/// `[f(0), .., f(M - 1)]`, always inlined: the kernels' loops vectorize only
/// where the slices' lengths are known, and `std::array::from_fn`'s inlining
/// into the `target_feature` functions depended on the codegen units (an
/// unrelated change in rhs.rs once left `filter_task` and `dy_row` calling
/// it, and the filter without AVX-512 code, 1.7 times slower).
#[inline(always)]
#[allow(clippy::needless_range_loop)]
pub fn slices<'a, const M: usize>(f: impl Fn(usize) -> &'a [f64]) -> [&'a [f64]; M] {
    let mut r: [&[f64]; M] = [&[]; M];
    for t in 0..M {
        r[t] = f(t);
    }
    r
}

/// out[i] = (sum_t c[t] r[t][i]) * inv over the first M terms, accumulated
/// from 0 in order (the same bits as adding the rows one by one into a
/// zeroed row), in one pass over the row.
#[inline(always)]
fn sum_rows<const M: usize, const SUB: bool, const FMA: bool>(
    c: &[f64; 9],
    r: &[&[f64]; 9],
    inv: f64,
    out: &mut [f64],
) {
    let n = out.len();
    let r: [&[f64]; M] = slices(|t| &r[t][..n]);
    for i in 0..n {
        let mut s = 0.0;
        for t in 0..M {
            s = madd::<FMA>(c[t], r[t][i], s);
        }
        out[i] = put::<SUB>(out[i], s * inv);
    }
}

/// Filter correction along a line (index space): returns
/// -(eps/256) H_k^-1 (D4^T D4 f)_k at point k. `lo_ok`/`hi_ok` give the
/// lowest and highest index where f exists (negative / >= n at ghosts).
#[inline]
pub fn filter_at(f: impl Fn(isize) -> f64, k: usize, n: usize, lo: End, hi: End, eps: f64) -> f64 {
    let kmin: isize = if lo == End::Boundary { 2 } else { -2 };
    let kmax: isize = if hi == End::Boundary {
        n as isize - 3
    } else {
        n as isize + 1
    };
    const C4: [f64; 5] = [1.0, -4.0, 6.0, -4.0, 1.0];
    let ki = k as isize;
    let mut s = 0.0;
    for (a, ca) in C4.iter().enumerate() {
        let p = ki + a as isize - 2;
        if p < kmin || p > kmax {
            continue;
        }
        let d4 = f(p - 2) - 4.0 * f(p - 1) + 6.0 * f(p) - 4.0 * f(p + 1) + f(p + 2);
        s += ca * d4;
    }
    -(eps / 256.0) * s / norm_weight(k, n, lo, hi)
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;

    /// The SBP property H D + (H D)^T = diag(-1, 0, ..., 0, 1) on a line of
    /// 20 points: checks the transcribed coefficients to round-off.
    #[test]
    fn sbp_property_and_accuracy() {
        let n = 20;
        let mut d = vec![vec![0.0; n]; n];
        for k in 0..n {
            for m in 0..n {
                d[k][m] = d1_at(
                    |i| if i as usize == m { 1.0 } else { 0.0 },
                    k,
                    n,
                    End::Boundary,
                    End::Boundary,
                );
            }
        }
        let mut worst: f64 = 0.0;
        for k in 0..n {
            for m in 0..n {
                let q = norm_weight(k, n, End::Boundary, End::Boundary) * d[k][m]
                    + norm_weight(m, n, End::Boundary, End::Boundary) * d[m][k];
                let b = if k == m && k == 0 {
                    -1.0
                } else if k == m && k == n - 1 {
                    1.0
                } else {
                    0.0
                };
                worst = worst.max((q - b).abs());
            }
        }
        eprintln!("SBP property residual {worst:e}");
        // The coefficients are given to 16-17 digits.
        assert!(worst < 1e-14, "{worst}");
        // Boundary rows exact to degree 3, interior to degree 6.
        for p in 0..=3 {
            for k in 0..n {
                let v = d1_at(|i| (i as f64).powi(p), k, n, End::Boundary, End::Boundary);
                let exact = if p == 0 {
                    0.0
                } else {
                    p as f64 * (k as f64).powi(p - 1)
                };
                assert!(
                    (v - exact).abs() < 1e-9 * (1.0 + exact.abs()),
                    "p={p} k={k} {v} {exact}"
                );
            }
        }
    }

    #[test]
    fn filter_conserves_and_damps_odd_even() {
        let n = 30;
        let f: Vec<f64> = (0..n)
            .map(|i| (0.3 * i as f64).sin() + if i % 2 == 0 { 0.1 } else { -0.1 })
            .collect();
        let corr: Vec<f64> = (0..n)
            .map(|k| filter_at(|i| f[i as usize], k, n, End::Boundary, End::Boundary, 1.0))
            .collect();
        let total: f64 = (0..n)
            .map(|k| norm_weight(k, n, End::Boundary, End::Boundary) * corr[k])
            .sum();
        assert!(total.abs() < 1e-13, "{total}");
        // Interior: eps = 1 removes the odd-even part almost fully.
        let g: Vec<f64> = (0..n).map(|k| f[k] + corr[k]).collect();
        // The smooth part is damped by sin^8(0.15) ~ 5e-8 only; the odd-even
        // part (0.1) is removed in the interior.
        for k in 8..n - 8 {
            assert!(
                (g[k] - (0.3 * k as f64).sin()).abs() < 1e-6,
                "{k}: {}",
                g[k]
            );
        }
    }
}
