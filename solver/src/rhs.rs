//! The Navier-Stokes right-hand side on one block, in two phases so the
//! driver can exchange the y-fluxes across interfaces in between:
//!
//! 1. `primitives_and_fluxes`: u, v, T, p on all rows (ghosts included),
//!    then per row mu, the velocity and temperature gradients, the total
//!    fluxes F = F_inv - F_visc and G = G_inv - G_visc, and D_xi F.
//! 2. `divergence`: dq/dt = -(1/x_xi) D_xi F - (1/y_eta) D_eta G + the
//!    actuator body force rho a g (y-momentum) and its work rho v a g, then
//!    per row the boundary conditions and (during a step) the RK update.
//!
//! The row kernels run as AVX2 code where the CPU has it and as SSE2 code
//! otherwise (`ops::avx2_dispatch`), with the same bits either way.
//!
//! Nondimensional (see `case`): p = rho T / gamma, e = T / (gamma (gamma-1)),
//! mu = mu_inf T^n, heat conductivity mu / ((gamma - 1) Pr).

use std::cell::RefCell;

use rayon::prelude::*;

use crate::bc;
use crate::block::{Block, Field};
use crate::case::Wall;
use crate::gas::Gas;
use crate::ops::{self, G, avx2_dispatch};

/// Rows per parallel task: enough work per task (4 rows of the paper's
/// upper block are ~4000 points) and consecutive rows in one task, so the
/// y-stencils' neighbouring rows are still in cache.
pub const ROWS: usize = 4;

thread_local! {
    /// Per-thread row buffers of the fused loops (allocated once per thread,
    /// so a step allocates nothing).
    static SCRATCH: RefCell<Vec<f64>> = const { RefCell::new(Vec::new()) };
}

/// Runs `f` on a per-thread scratch slice of `len` values.
fn with_scratch<R>(len: usize, f: impl FnOnce(&mut [f64]) -> R) -> R {
    SCRATCH.with(|s| {
        let mut s = s.borrow_mut();
        if s.len() < len {
            s.resize(len, 0.0);
        }
        f(&mut s[..len])
    })
}

/// The owned rows of a field in tasks of `ROWS` rows.
fn row_tasks(f: &mut Field, nx: usize, ny: usize) -> rayon::slice::ChunksMut<'_, f64> {
    f[G * nx..(G + ny) * nx].par_chunks_mut(ROWS * nx)
}

/// mu = mu_inf T^n along a row, two points at a time on x86_64 (SSE2,
/// which every x86_64 has): LLVM leaves the scalar `pow_pos` loop scalar,
/// and it was the largest single cost of the flux pass.
#[inline(never)]
fn viscosity_row(t: &[f64], mu_inf: f64, n: f64, mu: &mut [f64]) {
    let mu = &mut mu[..t.len()];
    if n == 0.0 {
        mu.fill(mu_inf);
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above).
        unsafe { viscosity_row_avx2(t, mu_inf, n, mu) }
    } else {
        // SAFETY: SSE2 is part of the x86_64 baseline.
        unsafe { viscosity_row_sse2(t, mu_inf, n, mu) }
    }
    #[cfg(not(target_arch = "x86_64"))]
    for (m, &t) in mu.iter_mut().zip(t) {
        *m = mu_inf * pow_pos(t, n);
    }
}

/// 1/k! for k = 0..=14.
const INV_FACT: [f64; 15] = {
    let mut a = [1.0; 15];
    let mut k = 1;
    while k < 15 {
        a[k] = a[k - 1] / k as f64;
        k += 1;
    }
    a
};

/// T^n for normal T > 0 (NaN for T <= 0), within 4 ulp of `powf` (see the
/// test): exp(n ln T) from polynomials, branch-free. Written by hand
/// because libm's pow, a call per point, was a fifth of the step's
/// instructions and no crate offers a vectorizable one; `pow_pos_x2` and
/// `pow_pos_x4` are the same operations on 2 and 4 lanes.
#[inline(always)]
pub fn pow_pos(t: f64, n: f64) -> f64 {
    const LN2_HI: f64 = 6.931_471_803_691_238e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    // 1.5 * 2^52: adding and subtracting it rounds to an integer, and the
    // sum's low mantissa bits hold that integer.
    const MAGIC: f64 = 6_755_399_441_055_744.0;
    // 2^52 with the same use: exponent bits or-ed into its mantissa.
    const TWO52: f64 = 4_503_599_627_370_496.0;
    let bits = t.to_bits();
    // t = m 2^e with m in [sqrt(1/2), sqrt(2)). Integers travel as f64 or
    // through the bits, never by i64 <-> f64 casts: SSE2 has no packed form
    // of those, and one scalar cast keeps the whole loop scalar.
    let biased = f64::from_bits(((bits >> 52) & 0x7ff) | TWO52.to_bits()) - TWO52;
    let mut m = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000);
    let big = m > std::f64::consts::SQRT_2;
    m = if big { 0.5 * m } else { m };
    let ef = (biased - 1023.0) + if big { 1.0 } else { 0.0 };
    // ln m = 2 atanh(s), s = (m - 1)/(m + 1), |s| < 0.172: 12 odd terms.
    let s = (m - 1.0) / (m + 1.0);
    let z = s * s;
    let mut p = 1.0 / 23.0;
    for k in (0..11).rev() {
        p = p * z + 1.0 / (2 * k + 1) as f64;
    }
    let y = n * (ef * LN2_HI) + n * (ef * LN2_LO + 2.0 * s * p);
    // exp(y) = 2^k exp(r), |r| <= ln 2 / 2: Taylor series to r^14.
    let kt = y * std::f64::consts::LOG2_E + MAGIC;
    let kf = kt - MAGIC;
    let r = (y - kf * LN2_HI) - kf * LN2_LO;
    let mut q = INV_FACT[14];
    for c in INV_FACT[..14].iter().rev() {
        q = q * r + c;
    }
    // 2^k: the low 12 bits of k + 1023 shifted into the exponent field (k's
    // bits sit in kt's mantissa, above them bit 51 and the exponent, which
    // the shift drops).
    let scale = f64::from_bits(kt.to_bits().wrapping_add(1023) << 52);
    if t > 0.0 { q * scale } else { f64::NAN }
}

avx2_dispatch! {
    /// The total fluxes of one row but the mass fluxes (rho u, rho v: read
    /// from the state directly). In: rho u, rho v, rho E, u, v, p, mu and
    /// the gradients u_x, u_y, v_x, v_y, T_x, T_y; out: F_1..3, G_1..3. A
    /// function of its own, so that the `&mut` outputs keep their no-alias
    /// guarantee and the loop vectorizes without run-time overlap checks.
    #[allow(clippy::too_many_arguments)]
    fn flux_row = flux_row_imp(
        kappa_f: f64,
        ins: [&[f64]; 13],
        f1: &mut [f64],
        f2: &mut [f64],
        f3: &mut [f64],
        g1: &mut [f64],
        g2: &mut [f64],
        g3: &mut [f64],
    )
}

#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn flux_row_imp(
    kappa_f: f64,
    ins: [&[f64]; 13],
    f1: &mut [f64],
    f2: &mut [f64],
    f3: &mut [f64],
    g1: &mut [f64],
    g2: &mut [f64],
    g3: &mut [f64],
) {
    let n = f1.len();
    let [ru, rv, re, u, v, p, mu, ux, uy, vx, vy, tx, ty] = ins.map(|x| &x[..n]);
    let (f2, f3, g1, g2, g3) = (
        &mut f2[..n],
        &mut f3[..n],
        &mut g1[..n],
        &mut g2[..n],
        &mut g3[..n],
    );
    for i in 0..n {
        let m = mu[i];
        let div = ux[i] + vy[i];
        let txx = m * (2.0 * ux[i] - (2.0 / 3.0) * div);
        let tyy = m * (2.0 * vy[i] - (2.0 / 3.0) * div);
        let txy = m * (uy[i] + vx[i]);
        let kap = m * kappa_f;
        let (uu, vv, pp) = (u[i], v[i], p[i]);
        let h = re[i] + pp;
        f1[i] = ru[i] * uu + pp - txx;
        f2[i] = ru[i] * vv - txy;
        f3[i] = uu * h - uu * txx - vv * txy - kap * tx[i];
        g1[i] = rv[i] * uu - txy;
        g2[i] = rv[i] * vv + pp - tyy;
        g3[i] = vv * h - uu * txy - vv * tyy - kap * ty[i];
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse2")]
fn viscosity_row_sse2(t: &[f64], mu_inf: f64, n: f64, mu: &mut [f64]) {
    use std::arch::x86_64::*;
    let (mi, ni) = (_mm_set1_pd(mu_inf), _mm_set1_pd(n));
    let mut mc = mu.chunks_exact_mut(2);
    let mut tc = t.chunks_exact(2);
    for (m, t) in (&mut mc).zip(&mut tc) {
        let r = _mm_mul_pd(mi, pow_pos_x2(_mm_set_pd(t[1], t[0]), ni));
        m[0] = _mm_cvtsd_f64(r);
        m[1] = _mm_cvtsd_f64(_mm_unpackhi_pd(r, r));
    }
    for (m, &t) in mc.into_remainder().iter_mut().zip(tc.remainder()) {
        *m = mu_inf * pow_pos(t, n);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn viscosity_row_avx2(t: &[f64], mu_inf: f64, n: f64, mu: &mut [f64]) {
    use std::arch::x86_64::*;
    let (mi, ni) = (_mm256_set1_pd(mu_inf), _mm256_set1_pd(n));
    let mut mc = mu.chunks_exact_mut(4);
    let mut tc = t.chunks_exact(4);
    for (m, t) in (&mut mc).zip(&mut tc) {
        let r = _mm256_mul_pd(mi, pow_pos_x4(_mm256_set_pd(t[3], t[2], t[1], t[0]), ni));
        let (lo, hi) = (_mm256_castpd256_pd128(r), _mm256_extractf128_pd::<1>(r));
        m[0] = _mm_cvtsd_f64(lo);
        m[1] = _mm_cvtsd_f64(_mm_unpackhi_pd(lo, lo));
        m[2] = _mm_cvtsd_f64(hi);
        m[3] = _mm_cvtsd_f64(_mm_unpackhi_pd(hi, hi));
    }
    for (m, &t) in mc.into_remainder().iter_mut().zip(tc.remainder()) {
        *m = mu_inf * pow_pos(t, n);
    }
}

/// `pow_pos_x2` on four lanes (AVX2).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
fn pow_pos_x4(
    t: std::arch::x86_64::__m256d,
    n: std::arch::x86_64::__m256d,
) -> std::arch::x86_64::__m256d {
    use std::arch::x86_64::*;
    const LN2_HI: f64 = 6.931_471_803_691_238e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    const MAGIC: f64 = 6_755_399_441_055_744.0;
    const TWO52: f64 = 4_503_599_627_370_496.0;
    let c = _mm256_set1_pd;
    let ci = |v: u64| _mm256_set1_epi64x(v as i64);
    let sel = |mask: __m256d, a: __m256d, b: __m256d| {
        _mm256_or_pd(_mm256_and_pd(mask, a), _mm256_andnot_pd(mask, b))
    };
    let bits = _mm256_castpd_si256(t);
    let biased = _mm256_sub_pd(
        _mm256_castsi256_pd(_mm256_or_si256(
            _mm256_and_si256(_mm256_srli_epi64::<52>(bits), ci(0x7ff)),
            ci(TWO52.to_bits()),
        )),
        c(TWO52),
    );
    let m = _mm256_castsi256_pd(_mm256_or_si256(
        _mm256_and_si256(bits, ci(0x000f_ffff_ffff_ffff)),
        ci(0x3ff0_0000_0000_0000),
    ));
    let big = _mm256_cmp_pd::<_CMP_GT_OQ>(m, c(std::f64::consts::SQRT_2));
    let m = sel(big, _mm256_mul_pd(c(0.5), m), m);
    let ef = _mm256_add_pd(_mm256_sub_pd(biased, c(1023.0)), _mm256_and_pd(big, c(1.0)));
    let s = _mm256_div_pd(_mm256_sub_pd(m, c(1.0)), _mm256_add_pd(m, c(1.0)));
    let z = _mm256_mul_pd(s, s);
    let mut p = c(1.0 / 23.0);
    for k in (0..11).rev() {
        p = _mm256_add_pd(_mm256_mul_pd(p, z), c(1.0 / (2 * k + 1) as f64));
    }
    let y = _mm256_add_pd(
        _mm256_mul_pd(n, _mm256_mul_pd(ef, c(LN2_HI))),
        _mm256_mul_pd(
            n,
            _mm256_add_pd(
                _mm256_mul_pd(ef, c(LN2_LO)),
                _mm256_mul_pd(_mm256_mul_pd(c(2.0), s), p),
            ),
        ),
    );
    let kt = _mm256_add_pd(_mm256_mul_pd(y, c(std::f64::consts::LOG2_E)), c(MAGIC));
    let kf = _mm256_sub_pd(kt, c(MAGIC));
    let r = _mm256_sub_pd(
        _mm256_sub_pd(y, _mm256_mul_pd(kf, c(LN2_HI))),
        _mm256_mul_pd(kf, c(LN2_LO)),
    );
    let mut q = c(INV_FACT[14]);
    for &f in INV_FACT[..14].iter().rev() {
        q = _mm256_add_pd(_mm256_mul_pd(q, r), c(f));
    }
    let scale = _mm256_castsi256_pd(_mm256_slli_epi64::<52>(_mm256_add_epi64(
        _mm256_castpd_si256(kt),
        ci(1023),
    )));
    sel(
        _mm256_cmp_pd::<_CMP_GT_OQ>(t, _mm256_setzero_pd()),
        _mm256_mul_pd(q, scale),
        c(f64::NAN),
    )
}

/// `pow_pos` on two lanes with SSE2, operation for operation (so bit for
/// bit) the scalar version.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse2")]
#[inline]
fn pow_pos_x2(
    t: std::arch::x86_64::__m128d,
    n: std::arch::x86_64::__m128d,
) -> std::arch::x86_64::__m128d {
    use std::arch::x86_64::*;
    const LN2_HI: f64 = 6.931_471_803_691_238e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    const MAGIC: f64 = 6_755_399_441_055_744.0;
    const TWO52: f64 = 4_503_599_627_370_496.0;
    let c = _mm_set1_pd;
    let ci = |v: u64| _mm_set1_epi64x(v as i64);
    let sel = |mask: __m128d, a: __m128d, b: __m128d| {
        _mm_or_pd(_mm_and_pd(mask, a), _mm_andnot_pd(mask, b))
    };
    let bits = _mm_castpd_si128(t);
    let biased = _mm_sub_pd(
        _mm_castsi128_pd(_mm_or_si128(
            _mm_and_si128(_mm_srli_epi64::<52>(bits), ci(0x7ff)),
            ci(TWO52.to_bits()),
        )),
        c(TWO52),
    );
    let m = _mm_castsi128_pd(_mm_or_si128(
        _mm_and_si128(bits, ci(0x000f_ffff_ffff_ffff)),
        ci(0x3ff0_0000_0000_0000),
    ));
    let big = _mm_cmpgt_pd(m, c(std::f64::consts::SQRT_2));
    let m = sel(big, _mm_mul_pd(c(0.5), m), m);
    let ef = _mm_add_pd(_mm_sub_pd(biased, c(1023.0)), _mm_and_pd(big, c(1.0)));
    let s = _mm_div_pd(_mm_sub_pd(m, c(1.0)), _mm_add_pd(m, c(1.0)));
    let z = _mm_mul_pd(s, s);
    let mut p = c(1.0 / 23.0);
    for k in (0..11).rev() {
        p = _mm_add_pd(_mm_mul_pd(p, z), c(1.0 / (2 * k + 1) as f64));
    }
    let y = _mm_add_pd(
        _mm_mul_pd(n, _mm_mul_pd(ef, c(LN2_HI))),
        _mm_mul_pd(
            n,
            _mm_add_pd(
                _mm_mul_pd(ef, c(LN2_LO)),
                _mm_mul_pd(_mm_mul_pd(c(2.0), s), p),
            ),
        ),
    );
    let kt = _mm_add_pd(_mm_mul_pd(y, c(std::f64::consts::LOG2_E)), c(MAGIC));
    let kf = _mm_sub_pd(kt, c(MAGIC));
    let r = _mm_sub_pd(
        _mm_sub_pd(y, _mm_mul_pd(kf, c(LN2_HI))),
        _mm_mul_pd(kf, c(LN2_LO)),
    );
    let mut q = c(INV_FACT[14]);
    for &f in INV_FACT[..14].iter().rev() {
        q = _mm_add_pd(_mm_mul_pd(q, r), c(f));
    }
    let scale = _mm_castsi128_pd(_mm_slli_epi64::<52>(_mm_add_epi64(
        _mm_castpd_si128(kt),
        ci(1023),
    )));
    sel(
        _mm_cmpgt_pd(t, _mm_setzero_pd()),
        _mm_mul_pd(q, scale),
        c(f64::NAN),
    )
}

avx2_dispatch! {
    /// u, v, T, p from the conserved variables (rho, rho u, rho v, rho E).
    fn primitives_rows = primitives_rows_imp(
        gamma: f64,
        q: [&[f64]; 4],
        u: &mut [f64],
        v: &mut [f64],
        t: &mut [f64],
        p: &mut [f64],
    )
}

#[inline(always)]
fn primitives_rows_imp(
    gamma: f64,
    q: [&[f64]; 4],
    u: &mut [f64],
    v: &mut [f64],
    t: &mut [f64],
    p: &mut [f64],
) {
    let gm1 = gamma - 1.0;
    let m = u.len();
    let [r, ru, rv, re] = q.map(|x| &x[..m]);
    let (v, t, p) = (&mut v[..m], &mut t[..m], &mut p[..m]);
    for i in 0..m {
        let rho = r[i];
        let inv = 1.0 / rho;
        let uu = ru[i] * inv;
        let vv = rv[i] * inv;
        let pp = gm1 * (re[i] - 0.5 * rho * (uu * uu + vv * vv));
        u[i] = uu;
        v[i] = vv;
        p[i] = pp;
        t[i] = gamma * pp * inv;
    }
}

/// Phase 1: primitives u, v, T, p (rows -3..ny+3, what the centred
/// y-stencils at interfaces read), then in one fused pass per row the
/// velocity and temperature gradients (in per-thread row buffers), the wall
/// conditions on them, the total fluxes, G = G_inv - G_visc into `b.fy`
/// and the x-derivative of F = F_inv - F_visc into `b.k` (its y-derivative
/// and sign are added by `divergence`, after the y-flux exchange).
pub fn primitives_and_fluxes(b: &mut Block, gas: &Gas) {
    let nx = b.nx;
    let ny = b.ny;
    let gm1 = gas.gamma - 1.0;
    let gamma = gas.gamma;
    let (mu_inf, n) = (gas.mu_inf, gas.visc_exp);
    {
        let [r, ru, rv, re] = &b.q;
        let lo = (G - 3) * nx;
        let hi = (G + ny + 3) * nx;
        b.u[lo..hi]
            .par_chunks_mut(ROWS * nx)
            .zip(b.v[lo..hi].par_chunks_mut(ROWS * nx))
            .zip(b.t[lo..hi].par_chunks_mut(ROWS * nx))
            .zip(b.p[lo..hi].par_chunks_mut(ROWS * nx))
            .enumerate()
            .for_each(|(task, (((u, v), t), p))| {
                let o = lo + task * ROWS * nx;
                let m = u.len();
                let (r, ru, rv, re) = (&r[o..o + m], &ru[o..o + m], &rv[o..o + m], &re[o..o + m]);
                primitives_rows(gamma, [r, ru, rv, re], u, v, t, p);
            });
    }
    let (bot, top) = (b.bot, b.top);
    let kappa_f = 1.0 / (gm1 * gas.prandtl);
    let wall = gas.wall;
    let walls = &b.walls;
    let [_, ru, rv, re] = &b.q;
    let (u, v, t, p) = (&b.u, &b.v, &b.t, &b.p);
    let (ix, ib, ii) = (&b.inv_xxi, &b.inv_yeta_b, &b.inv_yeta_i);
    // fy[0] = rho v is not stored: `divergence` reads q[2].
    let [_, g1, g2, g3] = &mut b.fy;
    let [k0, k1, k2, k3] = &mut b.k;
    row_tasks(g1, nx, ny)
        .zip(row_tasks(g2, nx, ny))
        .zip(row_tasks(g3, nx, ny))
        .zip(row_tasks(k0, nx, ny))
        .zip(row_tasks(k1, nx, ny))
        .zip(row_tasks(k2, nx, ny))
        .zip(row_tasks(k3, nx, ny))
        .enumerate()
        .for_each(|(task, ((((((g1, g2), g3), k0), k1), k2), k3))| {
            with_scratch(10 * nx, |buf| {
                let (grads, fx) = buf.split_at_mut(6 * nx);
                let (fx, mu) = fx.split_at_mut(3 * nx);
                let mut gr = grads.chunks_exact_mut(nx);
                let [ux, uy, vx, vy, tx, ty] = std::array::from_fn(|_| gr.next().expect("6 rows"));
                let mut fr = fx.chunks_exact_mut(nx);
                let [f1, f2, f3] = std::array::from_fn(|_| fr.next().expect("3 rows"));
                for (jl, o_loc) in (0..g1.len() / nx).map(|jl| (jl, jl * nx)) {
                    let j = task * ROWS + jl;
                    let o = (j + G) * nx;
                    for (src, dx, dy) in [
                        (u, &mut *ux, &mut *uy),
                        (v, &mut *vx, &mut *vy),
                        (t, &mut *tx, &mut *ty),
                    ] {
                        ops::dx_row(&src[o..o + nx], ix, dx);
                        ops::dy_row(src, nx, ny, j, bot, top, ib[j], ii[j], dy);
                    }
                    // Wall conditions on the viscous fluxes: zero normal heat
                    // flux at adiabatic and slip walls, zero shear stress at
                    // slip walls (`walls` is sorted by index).
                    if wall != Wall::Isothermal {
                        let w0 = walls.partition_point(|w| w.idx < o);
                        for w in walls[w0..].iter().take_while(|w| w.idx < o + nx) {
                            let i = w.idx - o;
                            if w.horizontal {
                                ty[i] = 0.0;
                            }
                            if w.vertical {
                                tx[i] = 0.0;
                            }
                            if wall == Wall::Slip {
                                uy[i] = 0.0;
                                vx[i] = 0.0;
                            }
                        }
                    }
                    let (ru, rv, re) = (&ru[o..o + nx], &rv[o..o + nx], &re[o..o + nx]);
                    let (u, v, t, p) = (&u[o..o + nx], &v[o..o + nx], &t[o..o + nx], &p[o..o + nx]);
                    let r = o_loc..o_loc + nx;
                    let (g1, g2, g3) = (&mut g1[r.clone()], &mut g2[r.clone()], &mut g3[r.clone()]);
                    let (ux, uy, vx, vy, tx, ty) = (
                        &ux[..nx],
                        &uy[..nx],
                        &vx[..nx],
                        &vy[..nx],
                        &tx[..nx],
                        &ty[..nx],
                    );
                    let (f1, f2, f3) = (&mut f1[..nx], &mut f2[..nx], &mut f3[..nx]);
                    viscosity_row(t, mu_inf, n, mu);
                    let mu = &mu[..nx];
                    flux_row(
                        kappa_f,
                        [ru, rv, re, u, v, p, mu, ux, uy, vx, vy, tx, ty],
                        f1,
                        f2,
                        f3,
                        g1,
                        g2,
                        g3,
                    );
                    let r = o_loc..o_loc + nx;
                    // F_0 = rho u itself.
                    ops::dx_row(ru, ix, &mut k0[r.clone()]);
                    ops::dx_row(f1, ix, &mut k1[r.clone()]);
                    ops::dx_row(f2, ix, &mut k2[r.clone()]);
                    ops::dx_row(f3, ix, &mut k3[r]);
                }
            })
        });
}

avx2_dispatch! {
    /// out = -out - d.
    fn neg_sub = neg_sub_imp(out: &mut [f64], d: &[f64])
}

#[inline(always)]
fn neg_sub_imp(out: &mut [f64], d: &[f64]) {
    for (oi, di) in out.iter_mut().zip(d) {
        *oi = -*oi - di;
    }
}

/// One RK4 stage's update, applied row by row by `divergence`.
#[derive(Debug, Clone, Copy)]
pub struct RkStage {
    pub stage: usize,
    /// Weight of this stage's k in the accumulated increment.
    pub w_acc: f64,
    /// Step from q0 to the next stage's state.
    pub w_q: f64,
    pub dt: f64,
}

/// The four components of a field in parallel tasks of `ROWS` owned rows.
fn tasks4(
    f: &mut [Field; 4],
    nx: usize,
    ny: usize,
) -> impl IndexedParallelIterator<Item = [&mut [f64]; 4]> {
    let [a, b, c, d] = f;
    row_tasks(a, nx, ny)
        .zip(row_tasks(b, nx, ny))
        .zip(row_tasks(c, nx, ny))
        .zip(row_tasks(d, nx, ny))
        .map(|(((a, b), c), d)| [a, b, c, d])
}

/// Phase 2, row by row in one parallel pass: dq/dt = -(x-derivative of F,
/// left in `b.k` by phase 1) - the y-derivative of G, plus the actuator
/// source, then the far-field penalties, sponge and wall conditions
/// (`bc::row_rhs`), into `b.k`; with `rk`, also that RK stage's update of
/// the row into `b.qn` (stage 0 first saves the row in q0). q itself is
/// only read, as the y-stencils of rho v need neighbouring rows of it.
pub fn divergence(b: &mut Block, a: f64, gas: &Gas, rk: Option<RkStage>) {
    let nx = b.nx;
    let ny = b.ny;
    let (bot, top) = (b.bot, b.top);
    let (ib, ii) = (&b.inv_yeta_b, &b.inv_yeta_i);
    let fy = &b.fy;
    let (rho, rv, v, act) = (&b.q[0], &b.q[2], &b.v, &b.act);
    let view = bc::BcView {
        nx,
        ny,
        q: &b.q,
        u: &b.u,
        v: &b.v,
        p: &b.p,
        target: &b.target,
        sigma: &b.sigma,
        inv_xxi: &b.inv_xxi,
        inv_yeta_b: &b.inv_yeta_b,
        edges: b.edges,
        bot,
        top,
        walls: &b.walls,
        any_sponge: b.any_sponge,
    };
    let q = &b.q;
    tasks4(&mut b.k, nx, ny)
        .zip(tasks4(&mut b.q0, nx, ny))
        .zip(tasks4(&mut b.acc, nx, ny))
        .zip(tasks4(&mut b.qn, nx, ny))
        .enumerate()
        .for_each(|(task, (((mut ks, mut q0s), mut accs), mut qns))| {
            with_scratch(nx, |tmp| {
                for jl in 0..ks[0].len() / nx {
                    let j = task * ROWS + jl;
                    let o = (j + G) * nx;
                    let r = jl * nx..(jl + 1) * nx;
                    for (c, kc) in ks.iter_mut().enumerate() {
                        // G_0 = rho v: the state's ghost rows hold the
                        // neighbour's values as fy's would.
                        let g = if c == 0 { rv } else { &fy[c] };
                        ops::dy_row(g, nx, ny, j, bot, top, ib[j], ii[j], tmp);
                        neg_sub(&mut kc[r.clone()], tmp);
                    }
                    if a != 0.0 {
                        let (act, rho, v) = (&act[o..o + nx], &rho[o..o + nx], &v[o..o + nx]);
                        let [_, _, k2, k3] = &mut ks;
                        let (k2, k3) = (&mut k2[r.clone()], &mut k3[r.clone()]);
                        for i in 0..nx {
                            let g = act[i];
                            if g > 1e-14 {
                                let f = rho[i] * a * g;
                                k2[i] += f;
                                k3[i] += f * v[i];
                            }
                        }
                    }
                    let [k0, k1, k2, k3] = &mut ks;
                    bc::row_rhs(
                        &view,
                        gas,
                        j,
                        [
                            &mut k0[r.clone()],
                            &mut k1[r.clone()],
                            &mut k2[r.clone()],
                            &mut k3[r.clone()],
                        ],
                    );
                    if let Some(rk) = rk {
                        for c in 0..4 {
                            rk_row(
                                rk,
                                &q[c][o..o + nx],
                                &ks[c][r.clone()],
                                &mut q0s[c][r.clone()],
                                &mut accs[c][r.clone()],
                                &mut qns[c][r.clone()],
                            );
                        }
                    }
                }
            })
        });
}

avx2_dispatch! {
    /// One RK4 stage on one row of one component: stage 0 saves q in q0.
    fn rk_row = rk_row_imp(
        rk: RkStage,
        q: &[f64],
        k: &[f64],
        q0: &mut [f64],
        acc: &mut [f64],
        qn: &mut [f64],
    )
}

#[inline(always)]
fn rk_row_imp(rk: RkStage, q: &[f64], k: &[f64], q0: &mut [f64], acc: &mut [f64], qn: &mut [f64]) {
    let m = q.len();
    let (k, q0, acc, qn) = (&k[..m], &mut q0[..m], &mut acc[..m], &mut qn[..m]);
    let RkStage {
        stage,
        w_acc,
        w_q,
        dt,
    } = rk;
    match stage {
        0 => {
            for i in 0..m {
                q0[i] = q[i];
                acc[i] = w_acc * k[i];
                qn[i] = q0[i] + w_q * k[i];
            }
        }
        1 | 2 => {
            for i in 0..m {
                acc[i] += w_acc * k[i];
                qn[i] = q0[i] + w_q * k[i];
            }
        }
        _ => {
            for i in 0..m {
                qn[i] = q0[i] + dt * (acc[i] + w_acc * k[i]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    /// Measured worst error 3.9 ulp (8.6e-16 relative) over T in
    /// [0.05, 20], n in {0.5, 0.76, 1.5, 2}; bound 6 ulp.
    #[test]
    fn pow_pos_matches_powf() {
        let mut worst: f64 = 0.0;
        for n in [0.5, 0.76, 1.5, 2.0] {
            for i in 0..100_000 {
                let t = 0.05 + 20.0 * i as f64 / 100_000.0;
                let (a, b) = (t.powf(n), super::pow_pos(t, n));
                worst = worst.max(((a - b) / a).abs());
            }
        }
        assert!(worst < 6.0 * f64::EPSILON, "{worst:e}");
        assert!(super::pow_pos(-1.0, 0.76).is_nan() && super::pow_pos(0.0, 0.76).is_nan());
        assert_eq!(super::pow_pos(1.0, 0.76), 1.0);
    }

    /// The SSE2 (two-lane) and, where the CPU has it, AVX2 (four-lane) row
    /// versions give the scalar `pow_pos` bit for bit (length 20_008: the
    /// last points take the scalar path), NaN included.
    #[test]
    fn viscosity_row_matches_scalar_bits() {
        let mut t: Vec<f64> = (0..20_001)
            .map(|i| 0.01 + 30.0 * i as f64 / 20_000.0)
            .collect();
        t.extend([1.0, 0.5, 2.0, f64::MIN_POSITIVE, 1e300, 0.0, -1.0]);
        type Row = fn(&[f64], f64, f64, &mut [f64]);
        let mut rows: Vec<Row> = vec![super::viscosity_row];
        // SAFETY: SSE2 is part of the x86_64 baseline.
        #[cfg(target_arch = "x86_64")]
        rows.push(|t, mu_inf, n, mu| unsafe { super::viscosity_row_sse2(t, mu_inf, n, mu) });
        for (n, row) in [0.5, 0.76, 1.5]
            .into_iter()
            .flat_map(|n| rows.iter().map(move |r| (n, r)))
        {
            let mut mu = vec![0.0; t.len()];
            row(&t, 1.7e-3, n, &mut mu);
            for (&ti, &mi) in t.iter().zip(&mu) {
                let want = 1.7e-3 * super::pow_pos(ti, n);
                assert!(
                    mi.to_bits() == want.to_bits() || (mi.is_nan() && want.is_nan()),
                    "T = {ti:e}, n = {n}: {mi:e} vs {want:e}"
                );
            }
        }
    }
}
