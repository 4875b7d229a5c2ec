//! The viscosity law mu = mu_inf T^n along a row: `pow_pos`, written once
//! over `simd::Lanes` and run as scalar, SSE2 (two points), AVX2 (four)
//! or AVX-512 (eight) code with the same bits. LLVM leaves a scalar `pow_pos` loop
//! scalar, and it was the largest single cost of the flux pass.

use crate::simd::{Lanes, Pair};

const LN2_HI: f64 = 6.931_471_803_691_238e-1;
const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
/// 1.5 * 2^52: adding and subtracting it rounds to an integer, and the
/// sum's low mantissa bits hold that integer.
const MAGIC: f64 = 6_755_399_441_055_744.0;
/// 2^52 with the same use: exponent bits or-ed into its mantissa.
const TWO52: f64 = 4_503_599_627_370_496.0;
/// The exponent field (after the shift by 52), the mantissa field, and the
/// exponent bits of 1.0.
const EXP_FIELD: u64 = 0x7ff;
const MANT_FIELD: u64 = 0x000f_ffff_ffff_ffff;
const ONE_EXP: u64 = 0x3ff0_0000_0000_0000;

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

/// mu = mu_inf T^n along a row, eight points at a time with AVX-512 or
/// four with AVX2 where the CPU has them, else two with SSE2 (which every
/// x86_64 has).
#[inline(never)]
pub(crate) fn viscosity_row(t: &[f64], mu_inf: f64, n: f64, mu: &mut [f64]) {
    let mu = &mut mu[..t.len()];
    if n == 0.0 {
        mu.fill(mu_inf);
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if crate::simd::use_fma() {
        // SAFETY: the CPU has AVX-512 F and DQ and FMA (`use_fma` checked).
        unsafe { viscosity_row_avx512_fma(t, mu_inf, n, mu) }
    } else if crate::simd::use_avx512() {
        // SAFETY: the CPU has AVX-512 F and DQ (`use_avx512` checked it).
        unsafe { viscosity_row_avx512(t, mu_inf, n, mu) }
    } else if crate::simd::use_avx2() {
        // SAFETY: the CPU has AVX2 (`use_avx2` checked it).
        unsafe { viscosity_row_avx2(t, mu_inf, n, mu) }
    } else {
        // SAFETY: SSE2 is part of the x86_64 baseline.
        unsafe { viscosity_row_sse2(t, mu_inf, n, mu) }
    }
    #[cfg(not(target_arch = "x86_64"))]
    // SAFETY: f64 lanes need no instruction set.
    unsafe {
        viscosity_lanes::<f64, false>(t, mu_inf, n, mu)
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse2")]
fn viscosity_row_sse2(t: &[f64], mu_inf: f64, n: f64, mu: &mut [f64]) {
    // SAFETY: this function is compiled for, and only called with, SSE2.
    unsafe { viscosity_lanes::<std::arch::x86_64::__m128d, false>(t, mu_inf, n, mu) }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2,fma")]
fn viscosity_row_avx512_fma(t: &[f64], mu_inf: f64, n: f64, mu: &mut [f64]) {
    // SAFETY: this function is compiled for, and only called with,
    // AVX-512 and FMA.
    unsafe { viscosity_lanes::<std::arch::x86_64::__m512d, true>(t, mu_inf, n, mu) }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2")]
fn viscosity_row_avx512(t: &[f64], mu_inf: f64, n: f64, mu: &mut [f64]) {
    // SAFETY: this function is compiled for, and only called with, AVX-512.
    unsafe { viscosity_lanes::<std::arch::x86_64::__m512d, false>(t, mu_inf, n, mu) }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn viscosity_row_avx2(t: &[f64], mu_inf: f64, n: f64, mu: &mut [f64]) {
    // SAFETY: this function is compiled for, and only called with, AVX2.
    unsafe { viscosity_lanes::<std::arch::x86_64::__m256d, false>(t, mu_inf, n, mu) }
}

/// The row in groups of four registers of `L` (`Pair<Pair<L>>`), then
/// single registers, then the last points one at a time: the same bits
/// throughout. Four registers at once, because `pow_lanes` is two long
/// chains of dependent operations: on one register the CPU waits on their
/// latency, on four it overlaps them (measured on the paper grid, 2-core
/// EPYC: 22.4 -> 20.5 ns per point-stage; two registers gave 21.5).
///
/// # Safety
///
/// The CPU must have `L`'s instruction set (see `Lanes`).
#[inline(always)]
unsafe fn viscosity_lanes<L: Lanes, const FMA: bool>(
    t: &[f64],
    mu_inf: f64,
    n: f64,
    mu: &mut [f64],
) {
    // SAFETY: the caller's.
    unsafe {
        let (t, mu) = rows_in::<Pair<Pair<L>>, FMA>(t, mu_inf, n, mu);
        let (t, mu) = rows_in::<L, FMA>(t, mu_inf, n, mu);
        for (m, &t) in mu.iter_mut().zip(t) {
            *m = mu_inf * pow_lanes::<f64, FMA>(t, n);
        }
    }
}

/// mu on the longest prefix of whole registers of `L`; returns the rest.
///
/// # Safety
///
/// The CPU must have `L`'s instruction set (see `Lanes`).
#[inline(always)]
unsafe fn rows_in<'a, 'b, L: Lanes, const FMA: bool>(
    t: &'a [f64],
    mu_inf: f64,
    n: f64,
    mu: &'b mut [f64],
) -> (&'a [f64], &'b mut [f64]) {
    // SAFETY: the caller's.
    unsafe {
        let (mi, ni) = (L::splat(mu_inf), L::splat(n));
        let whole = t.len() / L::N * L::N;
        let (t, t_rest) = t.split_at(whole);
        let (mu, mu_rest) = mu.split_at_mut(whole);
        for (m, t) in mu.chunks_exact_mut(L::N).zip(t.chunks_exact(L::N)) {
            mi.mul(pow_lanes::<L, FMA>(L::load(t), ni)).store(m);
        }
        (t_rest, mu_rest)
    }
}

/// T^n for normal T > 0 (NaN for T <= 0), within 4 ulp of `powf` (see the
/// test): exp(n ln T) from polynomials, branch-free. Written by hand
/// because libm's pow, a call per point, was a fifth of the step's
/// instructions and no crate offers a vectorizable one.
#[inline(always)]
pub fn pow_pos(t: f64, n: f64) -> f64 {
    // SAFETY: f64 lanes need no instruction set.
    unsafe { pow_lanes::<f64, false>(t, n) }
}

/// `pow_pos` on each lane; with `FMA`, its polynomials and reduction in
/// fused operations (last bits differ).
///
/// # Safety
///
/// The CPU must have `L`'s instruction set (see `Lanes`).
#[inline(always)]
unsafe fn pow_lanes<L: Lanes, const FMA: bool>(t: L, n: L) -> L {
    // SAFETY: the caller's.
    unsafe {
        // a * b + c; without FMA the reference's product and sum.
        let ma = |a: L, b: L, c: L| {
            if FMA {
                a.mul_add(b, c)
            } else {
                a.mul(b).add(c)
            }
        };
        let c = |v: f64| L::splat(v);
        let ci = |v: u64| L::splat_bits(v);
        // t = m 2^e with m in [sqrt(1/2), sqrt(2)). Integers travel as f64
        // or through the bits, never by i64 <-> f64 conversions: SSE2 has
        // no packed form of those.
        let biased = t
            .shr52()
            .and(ci(EXP_FIELD))
            .or(ci(TWO52.to_bits()))
            .sub(c(TWO52));
        let m = t.and(ci(MANT_FIELD)).or(ci(ONE_EXP));
        let big = m.gt(c(std::f64::consts::SQRT_2));
        let m = L::select(big, c(0.5).mul(m), m);
        let ef = biased.sub(c(1023.0)).add(big.and(c(1.0)));
        // ln m = 2 atanh(s), s = (m - 1)/(m + 1), |s| < 0.172: 12 odd terms.
        let s = m.sub(c(1.0)).div(m.add(c(1.0)));
        let z = s.mul(s);
        let mut p = c(1.0 / 23.0);
        for k in (0..11).rev() {
            p = ma(p, z, c(1.0 / (2 * k + 1) as f64));
        }
        let y = n
            .mul(ef.mul(c(LN2_HI)))
            .add(n.mul(ef.mul(c(LN2_LO)).add(c(2.0).mul(s).mul(p))));
        // exp(y) = 2^k exp(r), |r| <= ln 2 / 2: Taylor series to r^14.
        let kt = y.mul(c(std::f64::consts::LOG2_E)).add(c(MAGIC));
        let kf = kt.sub(c(MAGIC));
        let r = y.sub(kf.mul(c(LN2_HI))).sub(kf.mul(c(LN2_LO)));
        let mut q = c(INV_FACT[14]);
        for &f in INV_FACT[..14].iter().rev() {
            q = ma(q, r, c(f));
        }
        // 2^k: the low 12 bits of k + 1023 shifted into the exponent field
        // (k's bits sit in kt's mantissa, above them bit 51 and the
        // exponent, which the shift drops).
        let scale = kt.add_bits(ci(1023)).shl52();
        L::select(t.gt(c(0.0)), q.mul(scale), c(f64::NAN))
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

    /// The FMA row (AVX-512 with fused polynomials, where the CPU has
    /// it) is not the reference's bits but as accurate: within 6 ulp of
    /// `powf` (measured worst: see the message), NaN where T <= 0.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn the_fma_row_matches_powf() {
        use std::arch::is_x86_feature_detected as has;
        if !(has!("avx512f") && has!("avx512dq") && has!("avx512vl") && has!("fma")) {
            eprintln!("this CPU has no AVX-512 with FMA");
            return;
        }
        let mut t: Vec<f64> = (0..100_003)
            .map(|i| 0.05 + 20.0 * i as f64 / 100_000.0)
            .collect();
        t.extend([0.0, -1.0]);
        let mut worst: f64 = 0.0;
        for n in [0.5, 0.76, 1.5, 2.0] {
            let mut mu = vec![0.0; t.len()];
            // SAFETY: the CPU has AVX-512 F, DQ, VL and FMA (checked above).
            unsafe { super::viscosity_row_avx512_fma(&t, 1.0, n, &mut mu) };
            for (&ti, &mi) in t.iter().zip(&mu) {
                if ti <= 0.0 {
                    assert!(mi.is_nan(), "T = {ti}: {mi}");
                    continue;
                }
                let want = ti.powf(n);
                worst = worst.max(((mi - want) / want).abs());
            }
        }
        eprintln!("worst relative error {worst:.2e}");
        assert!(worst < 6.0 * f64::EPSILON, "{worst:e}");
    }

    /// The SSE2 (two-lane), AVX2 (four-lane) and AVX-512 (eight-lane)
    /// versions, and the default row unless it is the FMA one, give the
    /// scalar `pow_pos` bit for bit, NaN included, on
    /// rows whose lengths take every path: groups of four registers, single
    /// registers and single points (the last points of the row, where the
    /// special values sit).
    #[test]
    fn viscosity_row_matches_scalar_bits() {
        let mut all: Vec<f64> = (0..20_001)
            .map(|i| 0.01 + 30.0 * i as f64 / 20_000.0)
            .collect();
        all.extend([1.0, 0.5, 2.0, f64::MIN_POSITIVE, 1e300, 0.0, -1.0]);
        type Row = fn(&[f64], f64, f64, &mut [f64]);
        let mut rows: Vec<Row> = Vec::new();
        if !crate::simd::use_fma() {
            rows.push(super::viscosity_row);
        }
        // SAFETY: SSE2 is part of the x86_64 baseline.
        #[cfg(target_arch = "x86_64")]
        rows.push(|t, mu_inf, n, mu| unsafe { super::viscosity_row_sse2(t, mu_inf, n, mu) });
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked on the line above).
            rows.push(|t, mu_inf, n, mu| unsafe { super::viscosity_row_avx2(t, mu_inf, n, mu) });
        }
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512dq")
            && std::arch::is_x86_feature_detected!("avx512vl")
        {
            // SAFETY: the CPU has AVX-512 F, DQ and VL (checked above).
            rows.push(|t, mu_inf, n, mu| unsafe { super::viscosity_row_avx512(t, mu_inf, n, mu) });
        }
        for len in [20_008, 20_007, 20_005, 20_001, 23, 15, 7, 3] {
            let t = &all[all.len() - len..];
            for (n, row) in [0.5, 0.76, 1.5]
                .into_iter()
                .flat_map(|n| rows.iter().map(move |r| (n, r)))
            {
                let mut mu = vec![0.0; t.len()];
                row(t, 1.7e-3, n, &mut mu);
                for (&ti, &mi) in t.iter().zip(&mu) {
                    let want = 1.7e-3 * super::pow_pos(ti, n);
                    assert!(
                        mi.to_bits() == want.to_bits() || (mi.is_nan() && want.is_nan()),
                        "len {len}, T = {ti:e}, n = {n}: {mi:e} vs {want:e}"
                    );
                }
            }
        }
    }
}
