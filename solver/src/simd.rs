//! The kernels' instruction sets: which one runs (`isa`, from the CPU and
//! the `CAVITY_ISA` override), the dispatch of a kernel to it
//! (`simd_dispatch`), and one source for the scalar, SSE2, AVX2 and
//! AVX-512 code of the hand-vectorized kernels (`Lanes`).
//!
//! `Lanes` is a register of f64 lanes with the few operations they need,
//! for `f64` (one lane), `__m128d` (two, SSE2), `__m256d` (four, AVX2) and
//! `__m512d` (eight, AVX-512). A kernel written once over `L: Lanes` and
//! `#[inline(always)]`, called from thin wrappers compiled for each
//! instruction set, gives the same bits at every width: each operation is
//! the same IEEE operation (no FMA), in the same order.

/// Defines `fn $name(args)` running `$imp::<FMA>(args)` compiled for the
/// kernels' path (`isa`, checked at run time, so the binary still runs on
/// any x86_64): AVX-512 with FMA (`FMA` = true, the only path where it
/// is), AVX-512 or AVX2 without, or plain SSE2. Without FMA every path does
/// the same IEEE operations in the same order, so they give the same bits;
/// the wider sets only do 8 or 4 points per instruction instead of 2. With
/// FMA a kernel may also regroup its sums (see `madd`), so that path
/// differs in the last bits. `$imp` should be `#[inline(always)]`.
macro_rules! simd_dispatch {
    ($(#[$m:meta])* $vis:vis fn $name:ident = $imp:ident ($($a:ident : $t:ty),* $(,)?)) => {
        $(#[$m])*
        $vis fn $name($($a: $t),*) {
            #[cfg(target_arch = "x86_64")]
            {
                if crate::simd::use_fma() {
                    #[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2,fma")]
                    fn avx512_fma($($a: $t),*) {
                        $imp::<true>($($a),*)
                    }
                    // SAFETY: the CPU has these sets (`use_fma` checked).
                    return unsafe { avx512_fma($($a),*) };
                }
                if crate::simd::use_avx512() {
                    #[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2")]
                    fn avx512($($a: $t),*) {
                        $imp::<false>($($a),*)
                    }
                    // SAFETY: the CPU has these sets (`use_avx512` checked).
                    return unsafe { avx512($($a),*) };
                }
                if crate::simd::use_avx2() {
                    #[target_feature(enable = "avx2")]
                    fn avx2($($a: $t),*) {
                        $imp::<false>($($a),*)
                    }
                    // SAFETY: the CPU has AVX2 (`use_avx2` checked it).
                    return unsafe { avx2($($a),*) };
                }
            }
            $imp::<false>($($a),*)
        }
    };
}
pub(crate) use simd_dispatch;

/// The environment variable that selects the kernels' path: `sse2` or
/// `avx2` force that path on a CPU with a wider one, to check that every
/// path gives the same bits (tests/bit_for_bit.rs) or to time them;
/// `avx512`, or unset, takes the widest path without FMA the CPU has;
/// `avx512-fma` the fastest, whose last bits differ. The binary refuses
/// other values, and paths the CPU lacks (`check_isa_override`).
pub const ISA_ENV: &str = "CAVITY_ISA";

/// The kernels' paths, narrowest first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Isa {
    #[cfg_attr(target_arch = "x86_64", allow(dead_code))]
    Scalar,
    Sse2,
    Avx2,
    Avx512,
    /// AVX-512 with FMA and regrouped sums: last bits differ from the rest.
    Avx512Fma,
}

/// The widest path this CPU has (AVX-512 means F, DQ and VL: DQ holds the
/// packed logic and mask moves the kernels use).
fn cpu_isa() -> Isa {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::is_x86_feature_detected as has;
        let avx512 = has!("avx512f") && has!("avx512dq") && has!("avx512vl") && has!("avx2");
        if avx512 && has!("fma") {
            Isa::Avx512Fma
        } else if avx512 {
            Isa::Avx512
        } else if has!("avx2") {
            Isa::Avx2
        } else {
            Isa::Sse2
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    Isa::Scalar
}

/// The path taken: by default the CPU's widest without FMA, so that every
/// machine gives the reference bits; the FMA path, or a narrower one, when
/// `ISA_ENV` asks for it (read once per process; an unknown value is
/// refused by the binary through `check_isa_override` and ignored here).
/// FMA is not the default because round-off changes a run's realization of
/// the flow, and the chain's statistics with it (docs/performance.md).
fn isa() -> Isa {
    static ISA: std::sync::OnceLock<Isa> = std::sync::OnceLock::new();
    *ISA.get_or_init(|| {
        let cpu = cpu_isa();
        let asked = match std::env::var(ISA_ENV).as_deref() {
            Ok("sse2") => Isa::Sse2,
            Ok("avx2") => Isa::Avx2,
            Ok("avx512-fma") => Isa::Avx512Fma,
            _ => Isa::Avx512,
        };
        cpu.min(asked)
    })
}

/// Whether the dispatched kernels run their AVX-512 code with FMA.
pub fn use_fma() -> bool {
    isa() == Isa::Avx512Fma
}

/// Whether the dispatched kernels run their AVX-512 code without FMA.
pub fn use_avx512() -> bool {
    isa() == Isa::Avx512
}

/// Whether the dispatched kernels run their AVX2 code (not AVX-512).
pub fn use_avx2() -> bool {
    isa() == Isa::Avx2
}

/// The override in `ISA_ENV`, checked: `Err` names the variable, its value
/// and what was expected (an unknown path, or one this CPU lacks).
pub fn check_isa_override() -> Result<(), String> {
    let Ok(v) = std::env::var(ISA_ENV) else {
        return Ok(());
    };
    let cpu = cpu_isa();
    let want = match v.as_str() {
        "sse2" if cfg!(target_arch = "x86_64") => Isa::Sse2,
        "avx2" if cfg!(target_arch = "x86_64") => Isa::Avx2,
        "avx512" if cfg!(target_arch = "x86_64") => Isa::Avx512,
        "avx512-fma" if cfg!(target_arch = "x86_64") => Isa::Avx512Fma,
        _ => {
            return Err(format!(
                "{ISA_ENV}={v:?}: expected \"sse2\", \"avx2\", \"avx512\" or \"avx512-fma\" \
                 (x86_64), or unset"
            ));
        }
    };
    if want > cpu {
        return Err(format!(
            "{ISA_ENV}={v}, but this CPU has no {}",
            match want {
                Isa::Avx512Fma => "AVX-512 (F, DQ and VL) with FMA",
                Isa::Avx512 => "AVX-512 (F, DQ and VL)",
                _ => "AVX2",
            }
        ));
    }
    Ok(())
}

/// The instruction set the dispatched kernels run on: "avx512", "avx2",
/// "sse2" (x86-64 without AVX2, or forced by `ISA_ENV`) or "scalar"
/// (other targets).
pub fn kernel_isa() -> &'static str {
    match isa() {
        Isa::Avx512Fma => "avx512-fma",
        Isa::Avx512 => "avx512",
        Isa::Avx2 => "avx2",
        Isa::Sse2 => "sse2",
        Isa::Scalar => "scalar",
    }
}

/// a * b + c: fused, with one rounding, on the FMA path (`FMA` = true,
/// only instantiated inside an FMA `target_feature` function, where
/// `mul_add` is one instruction), else a product and a sum. With `FMA` =
/// false it gives exactly `a * b + c`, and as IEEE addition commutes, also
/// `c + a * b`: kernels written with it keep their reference bits.
#[inline(always)]
pub(crate) fn madd<const FMA: bool>(a: f64, b: f64, c: f64) -> f64 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

/// A register of `N` f64 lanes. Masks are lanes of all-ones or all-zero
/// bits. Integer operations act on each lane's 64 bits.
///
/// # Safety
///
/// Every method executes instructions of the lanes' instruction set: call
/// them only where the CPU has it (a `#[target_feature]` function of that
/// set; SSE2 is part of the x86_64 baseline, `f64` needs nothing).
pub(crate) trait Lanes: Copy {
    const N: usize;
    unsafe fn splat(v: f64) -> Self;
    /// Every lane's bits set to `v`.
    unsafe fn splat_bits(v: u64) -> Self;
    /// The first `N` values of `s`.
    unsafe fn load(s: &[f64]) -> Self;
    /// Into the first `N` values of `d`.
    unsafe fn store(self, d: &mut [f64]);
    unsafe fn add(self, o: Self) -> Self;
    unsafe fn sub(self, o: Self) -> Self;
    unsafe fn mul(self, o: Self) -> Self;
    unsafe fn div(self, o: Self) -> Self;
    /// self * b + c with one rounding. On x86_64 it needs FMA besides the
    /// lanes' set: call it only from an FMA `target_feature` function.
    unsafe fn mul_add(self, b: Self, c: Self) -> Self;
    unsafe fn and(self, o: Self) -> Self;
    unsafe fn or(self, o: Self) -> Self;
    /// !self & o.
    unsafe fn andnot(self, o: Self) -> Self;
    /// The mask of self > o (ordered: false where either is NaN).
    unsafe fn gt(self, o: Self) -> Self;
    /// Integer addition of the lanes' bits (wrapping).
    unsafe fn add_bits(self, o: Self) -> Self;
    /// Logical shift of the lanes' bits right by 52.
    unsafe fn shr52(self) -> Self;
    /// Shift of the lanes' bits left by 52.
    unsafe fn shl52(self) -> Self;

    /// `a` where `mask` is set, else `b`.
    #[inline(always)]
    unsafe fn select(mask: Self, a: Self, b: Self) -> Self {
        // SAFETY: the caller's (see the trait).
        unsafe { mask.and(a).or(mask.andnot(b)) }
    }
}

impl Lanes for f64 {
    const N: usize = 1;
    #[inline(always)]
    unsafe fn splat(v: f64) -> Self {
        v
    }
    #[inline(always)]
    unsafe fn splat_bits(v: u64) -> Self {
        f64::from_bits(v)
    }
    #[inline(always)]
    unsafe fn load(s: &[f64]) -> Self {
        s[0]
    }
    #[inline(always)]
    unsafe fn store(self, d: &mut [f64]) {
        d[0] = self;
    }
    #[inline(always)]
    unsafe fn add(self, o: Self) -> Self {
        self + o
    }
    #[inline(always)]
    unsafe fn sub(self, o: Self) -> Self {
        self - o
    }
    #[inline(always)]
    unsafe fn mul(self, o: Self) -> Self {
        self * o
    }
    #[inline(always)]
    unsafe fn div(self, o: Self) -> Self {
        self / o
    }
    #[inline(always)]
    unsafe fn mul_add(self, b: Self, c: Self) -> Self {
        f64::mul_add(self, b, c)
    }
    #[inline(always)]
    unsafe fn and(self, o: Self) -> Self {
        f64::from_bits(self.to_bits() & o.to_bits())
    }
    #[inline(always)]
    unsafe fn or(self, o: Self) -> Self {
        f64::from_bits(self.to_bits() | o.to_bits())
    }
    #[inline(always)]
    unsafe fn andnot(self, o: Self) -> Self {
        f64::from_bits(!self.to_bits() & o.to_bits())
    }
    #[inline(always)]
    unsafe fn gt(self, o: Self) -> Self {
        f64::from_bits(if self > o { u64::MAX } else { 0 })
    }
    #[inline(always)]
    unsafe fn add_bits(self, o: Self) -> Self {
        f64::from_bits(self.to_bits().wrapping_add(o.to_bits()))
    }
    #[inline(always)]
    unsafe fn shr52(self) -> Self {
        f64::from_bits(self.to_bits() >> 52)
    }
    #[inline(always)]
    unsafe fn shl52(self) -> Self {
        f64::from_bits(self.to_bits() << 52)
    }
}

/// Stamps the `Lanes` impl of one x86_64 vector type from its intrinsics
/// (the two sets differ only in names).
#[cfg(target_arch = "x86_64")]
macro_rules! x86_lanes {
    ($t:ty, $n:expr, $set1:ident, $set1i:ident, $loadu:ident, $storeu:ident, $add:ident,
     $sub:ident, $mul:ident, $div:ident, $fmadd:ident, $and:ident, $or:ident, $andnot:ident,
     $gt:expr, $addi:ident, $srli:ident, $slli:ident, $topd:ident, $tosi:ident) => {
        impl Lanes for $t {
            const N: usize = $n;
            #[inline(always)]
            unsafe fn splat(v: f64) -> Self {
                unsafe { $set1(v) }
            }
            #[inline(always)]
            unsafe fn splat_bits(v: u64) -> Self {
                unsafe { $topd($set1i(v as i64)) }
            }
            #[inline(always)]
            unsafe fn load(s: &[f64]) -> Self {
                let s = &s[..$n];
                // SAFETY: s holds N values (checked above); unaligned load.
                unsafe { $loadu(s.as_ptr()) }
            }
            #[inline(always)]
            unsafe fn store(self, d: &mut [f64]) {
                let d = &mut d[..$n];
                // SAFETY: d holds N values (checked above); unaligned store.
                unsafe { $storeu(d.as_mut_ptr(), self) }
            }
            #[inline(always)]
            unsafe fn add(self, o: Self) -> Self {
                unsafe { $add(self, o) }
            }
            #[inline(always)]
            unsafe fn sub(self, o: Self) -> Self {
                unsafe { $sub(self, o) }
            }
            #[inline(always)]
            unsafe fn mul(self, o: Self) -> Self {
                unsafe { $mul(self, o) }
            }
            #[inline(always)]
            unsafe fn div(self, o: Self) -> Self {
                unsafe { $div(self, o) }
            }
            #[inline(always)]
            unsafe fn mul_add(self, b: Self, c: Self) -> Self {
                unsafe { $fmadd(self, b, c) }
            }
            #[inline(always)]
            unsafe fn and(self, o: Self) -> Self {
                unsafe { $and(self, o) }
            }
            #[inline(always)]
            unsafe fn or(self, o: Self) -> Self {
                unsafe { $or(self, o) }
            }
            #[inline(always)]
            unsafe fn andnot(self, o: Self) -> Self {
                unsafe { $andnot(self, o) }
            }
            #[inline(always)]
            unsafe fn gt(self, o: Self) -> Self {
                unsafe { $gt(self, o) }
            }
            #[inline(always)]
            unsafe fn add_bits(self, o: Self) -> Self {
                unsafe { $topd($addi($tosi(self), $tosi(o))) }
            }
            #[inline(always)]
            unsafe fn shr52(self) -> Self {
                unsafe { $topd($srli::<52>($tosi(self))) }
            }
            #[inline(always)]
            unsafe fn shl52(self) -> Self {
                unsafe { $topd($slli::<52>($tosi(self))) }
            }
        }
    };
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::Lanes;
    use std::arch::x86_64::*;

    x86_lanes!(
        __m128d,
        2,
        _mm_set1_pd,
        _mm_set1_epi64x,
        _mm_loadu_pd,
        _mm_storeu_pd,
        _mm_add_pd,
        _mm_sub_pd,
        _mm_mul_pd,
        _mm_div_pd,
        _mm_fmadd_pd,
        _mm_and_pd,
        _mm_or_pd,
        _mm_andnot_pd,
        _mm_cmpgt_pd,
        _mm_add_epi64,
        _mm_srli_epi64,
        _mm_slli_epi64,
        _mm_castsi128_pd,
        _mm_castpd_si128
    );
    x86_lanes!(
        __m256d,
        4,
        _mm256_set1_pd,
        _mm256_set1_epi64x,
        _mm256_loadu_pd,
        _mm256_storeu_pd,
        _mm256_add_pd,
        _mm256_sub_pd,
        _mm256_mul_pd,
        _mm256_div_pd,
        _mm256_fmadd_pd,
        _mm256_and_pd,
        _mm256_or_pd,
        _mm256_andnot_pd,
        _mm256_cmp_pd::<_CMP_GT_OQ>,
        _mm256_add_epi64,
        _mm256_srli_epi64,
        _mm256_slli_epi64,
        _mm256_castsi256_pd,
        _mm256_castpd_si256
    );
    x86_lanes!(
        __m512d,
        8,
        _mm512_set1_pd,
        _mm512_set1_epi64,
        _mm512_loadu_pd,
        _mm512_storeu_pd,
        _mm512_add_pd,
        _mm512_sub_pd,
        _mm512_mul_pd,
        _mm512_div_pd,
        _mm512_fmadd_pd,
        _mm512_and_pd,
        _mm512_or_pd,
        _mm512_andnot_pd,
        gt512,
        _mm512_add_epi64,
        _mm512_srli_epi64,
        _mm512_slli_epi64,
        _mm512_castsi512_pd,
        _mm512_castpd_si512
    );

    /// AVX-512 compares into a mask register: widened to lanes of all-ones
    /// or all-zero bits, as `Lanes` masks are.
    #[inline(always)]
    unsafe fn gt512(a: __m512d, b: __m512d) -> __m512d {
        // SAFETY: the caller's (AVX-512 F and DQ).
        unsafe { _mm512_castsi512_pd(_mm512_movm_epi64(_mm512_cmp_pd_mask::<_CMP_GT_OQ>(a, b))) }
    }
}

/// Two registers of `L` side by side: each operation on both, in
/// interleaved order. The same bits as `L` on each half; it exposes two
/// independent dependency chains to the CPU where one kernel is a long
/// chain (the polynomials of `viscosity`, latency-bound on one register).
#[derive(Clone, Copy)]
pub(crate) struct Pair<L>(pub L, pub L);

/// Stamps `Pair`'s operations that act on each half alike.
macro_rules! pair_ops {
    ($($bin:ident),*; $($un:ident),*) => {
        $(
            #[inline(always)]
            unsafe fn $bin(self, o: Self) -> Self {
                unsafe { Pair(self.0.$bin(o.0), self.1.$bin(o.1)) }
            }
        )*
        $(
            #[inline(always)]
            unsafe fn $un(self) -> Self {
                unsafe { Pair(self.0.$un(), self.1.$un()) }
            }
        )*
    };
}

impl<L: Lanes> Lanes for Pair<L> {
    const N: usize = 2 * L::N;
    #[inline(always)]
    unsafe fn splat(v: f64) -> Self {
        unsafe { Pair(L::splat(v), L::splat(v)) }
    }
    #[inline(always)]
    unsafe fn splat_bits(v: u64) -> Self {
        unsafe { Pair(L::splat_bits(v), L::splat_bits(v)) }
    }
    #[inline(always)]
    unsafe fn load(s: &[f64]) -> Self {
        unsafe { Pair(L::load(s), L::load(&s[L::N..])) }
    }
    #[inline(always)]
    unsafe fn store(self, d: &mut [f64]) {
        unsafe {
            self.0.store(d);
            self.1.store(&mut d[L::N..]);
        }
    }
    pair_ops!(add, sub, mul, div, and, or, andnot, gt, add_bits; shr52, shl52);
    #[inline(always)]
    unsafe fn mul_add(self, b: Self, c: Self) -> Self {
        unsafe { Pair(self.0.mul_add(b.0, c.0), self.1.mul_add(b.1, c.1)) }
    }
}
