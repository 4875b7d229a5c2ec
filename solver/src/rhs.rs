//! The Navier-Stokes right-hand side on one block, in two phases so the
//! driver can exchange the y-fluxes across interfaces in between:
//!
//! 1. `primitives_and_fluxes`: u, v, T, p, mu on all rows (ghosts included),
//!    velocity and temperature gradients on the block's rows, then the total
//!    fluxes F = F_inv - F_visc and G = G_inv - G_visc.
//! 2. `divergence`: dq/dt = -(1/x_xi) D_xi F - (1/y_eta) D_eta G + the
//!    actuator body force rho a g (y-momentum) and its work rho v a g.
//!
//! Nondimensional (see `case`): p = rho T / gamma, e = T / (gamma (gamma-1)),
//! mu = mu_inf T^n, heat conductivity mu / ((gamma - 1) Pr).

use std::cell::RefCell;

use rayon::prelude::*;

use crate::block::{Block, Field};
use crate::case::Wall;
use crate::ops::{self, G};

/// Gas and transport constants of a run.
#[derive(Debug, Clone, Copy)]
pub struct Gas {
    pub gamma: f64,
    pub prandtl: f64,
    pub mu_inf: f64,
    pub visc_exp: f64,
    pub wall: Wall,
    /// Wall temperature (isothermal walls).
    pub t_wall: f64,
    /// x velocity of the bottom wall (row 0, side-wall corners excluded).
    pub wall_velocity: f64,
}

impl Gas {
    pub fn cv(&self) -> f64 {
        1.0 / (self.gamma * (self.gamma - 1.0))
    }
}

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

/// mu = mu_inf T^n.
#[inline(always)]
fn viscosity(t: f64, mu_inf: f64, n: f64) -> f64 {
    if n == 0.0 {
        mu_inf
    } else {
        mu_inf * pow_pos(t, n)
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
/// test): exp(n ln T) from polynomials, branch-free so the flux loop
/// vectorizes. Written by hand because libm's pow, a call per point, was a
/// fifth of the step's instructions and no crate offers a vectorizable one.
#[inline(always)]
pub fn pow_pos(t: f64, n: f64) -> f64 {
    const LN2_HI: f64 = 6.931_471_803_691_238e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    // 1.5 * 2^52: adding and subtracting it rounds to an integer.
    const MAGIC: f64 = 6_755_399_441_055_744.0;
    let bits = t.to_bits();
    // t = m 2^e with m in [sqrt(1/2), sqrt(2)).
    let mut e = ((bits >> 52) & 0x7ff) as i64 - 1023;
    let mut m = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000);
    let big = m > std::f64::consts::SQRT_2;
    m = if big { 0.5 * m } else { m };
    e += big as i64;
    // ln m = 2 atanh(s), s = (m - 1)/(m + 1), |s| < 0.172: 12 odd terms.
    let s = (m - 1.0) / (m + 1.0);
    let z = s * s;
    let mut p = 1.0 / 23.0;
    for k in (0..11).rev() {
        p = p * z + 1.0 / (2 * k + 1) as f64;
    }
    let ef = e as f64;
    let y = n * (ef * LN2_HI) + n * (ef * LN2_LO + 2.0 * s * p);
    // exp(y) = 2^k exp(r), |r| <= ln 2 / 2: Taylor series to r^14.
    let kf = (y * std::f64::consts::LOG2_E + MAGIC) - MAGIC;
    let r = (y - kf * LN2_HI) - kf * LN2_LO;
    let mut q = INV_FACT[14];
    for c in INV_FACT[..14].iter().rev() {
        q = q * r + c;
    }
    let scale = f64::from_bits(((kf as i64 + 1023) as u64) << 52);
    if t > 0.0 { q * scale } else { f64::NAN }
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
            });
    }
    let (bot, top) = (b.bot, b.top);
    let kappa_f = 1.0 / (gm1 * gas.prandtl);
    let wall = gas.wall;
    let walls = &b.walls;
    let [_, ru, rv, re] = &b.q;
    let (u, v, t, p) = (&b.u, &b.v, &b.t, &b.p);
    let (ix, ib, ii) = (&b.inv_xxi, &b.inv_yeta_b, &b.inv_yeta_i);
    let [g0, g1, g2, g3] = &mut b.fy;
    let [k0, k1, k2, k3] = &mut b.k;
    row_tasks(g0, nx, ny)
        .zip(row_tasks(g1, nx, ny))
        .zip(row_tasks(g2, nx, ny))
        .zip(row_tasks(g3, nx, ny))
        .zip(row_tasks(k0, nx, ny))
        .zip(row_tasks(k1, nx, ny))
        .zip(row_tasks(k2, nx, ny))
        .zip(row_tasks(k3, nx, ny))
        .zip(row_tasks(&mut b.mu, nx, ny))
        .enumerate()
        .for_each(
            |(task, ((((((((g0, g1), g2), g3), k0), k1), k2), k3), mu))| {
                with_scratch(10 * nx, |buf| {
                    let (grads, fx) = buf.split_at_mut(6 * nx);
                    let mut gr = grads.chunks_exact_mut(nx);
                    let [ux, uy, vx, vy, tx, ty] =
                        std::array::from_fn(|_| gr.next().expect("6 rows"));
                    let mut fr = fx.chunks_exact_mut(nx);
                    let [f0, f1, f2, f3] = std::array::from_fn(|_| fr.next().expect("4 rows"));
                    for (jl, o_loc) in (0..g0.len() / nx).map(|jl| (jl, jl * nx)) {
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
                        let (u, v, t, p) =
                            (&u[o..o + nx], &v[o..o + nx], &t[o..o + nx], &p[o..o + nx]);
                        let r = o_loc..o_loc + nx;
                        let (g0, g1, g2, g3) = (
                            &mut g0[r.clone()],
                            &mut g1[r.clone()],
                            &mut g2[r.clone()],
                            &mut g3[r.clone()],
                        );
                        let mu = &mut mu[r];
                        let (ux, uy, vx, vy, tx, ty) = (
                            &ux[..nx],
                            &uy[..nx],
                            &vx[..nx],
                            &vy[..nx],
                            &tx[..nx],
                            &ty[..nx],
                        );
                        let (f0, f1, f2, f3) =
                            (&mut f0[..nx], &mut f1[..nx], &mut f2[..nx], &mut f3[..nx]);
                        for i in 0..nx {
                            let m = viscosity(t[i], mu_inf, n);
                            mu[i] = m;
                            let div = ux[i] + vy[i];
                            let txx = m * (2.0 * ux[i] - (2.0 / 3.0) * div);
                            let tyy = m * (2.0 * vy[i] - (2.0 / 3.0) * div);
                            let txy = m * (uy[i] + vx[i]);
                            let kap = m * kappa_f;
                            let (uu, vv, pp) = (u[i], v[i], p[i]);
                            let h = re[i] + pp;
                            f0[i] = ru[i];
                            f1[i] = ru[i] * uu + pp - txx;
                            f2[i] = ru[i] * vv - txy;
                            f3[i] = uu * h - uu * txx - vv * txy - kap * tx[i];
                            g0[i] = rv[i];
                            g1[i] = rv[i] * uu - txy;
                            g2[i] = rv[i] * vv + pp - tyy;
                            g3[i] = vv * h - uu * txy - vv * tyy - kap * ty[i];
                        }
                        let r = o_loc..o_loc + nx;
                        ops::dx_row(f0, ix, &mut k0[r.clone()]);
                        ops::dx_row(f1, ix, &mut k1[r.clone()]);
                        ops::dx_row(f2, ix, &mut k2[r.clone()]);
                        ops::dx_row(f3, ix, &mut k3[r]);
                    }
                })
            },
        );
}

/// Phase 2: dq/dt = -(x-derivative of F, left in `b.k` by phase 1) - the
/// y-derivative of G, plus the actuator source, into `b.k`.
pub fn divergence(b: &mut Block, a: f64) {
    let nx = b.nx;
    let ny = b.ny;
    let (bot, top) = (b.bot, b.top);
    let (ib, ii) = (&b.inv_yeta_b, &b.inv_yeta_i);
    let fy = &b.fy;
    let (rho, v, act) = (&b.q[0], &b.v, &b.act);
    let [k0, k1, k2, k3] = &mut b.k;
    row_tasks(k0, nx, ny)
        .zip(row_tasks(k1, nx, ny))
        .zip(row_tasks(k2, nx, ny))
        .zip(row_tasks(k3, nx, ny))
        .enumerate()
        .for_each(|(task, (((k0, k1), k2), k3))| {
            with_scratch(nx, |tmp| {
                let mut ks = [k0, k1, k2, k3];
                for jl in 0..ks[0].len() / nx {
                    let j = task * ROWS + jl;
                    let o = (j + G) * nx;
                    let r = jl * nx..(jl + 1) * nx;
                    for (c, kc) in ks.iter_mut().enumerate() {
                        ops::dy_row(&fy[c], nx, ny, j, bot, top, ib[j], ii[j], tmp);
                        let out = &mut kc[r.clone()];
                        for (oi, ti) in out.iter_mut().zip(tmp.iter()) {
                            *oi = -*oi - ti;
                        }
                    }
                    if a != 0.0 {
                        let (act, rho, v) = (&act[o..o + nx], &rho[o..o + nx], &v[o..o + nx]);
                        let [_, _, k2, k3] = &mut ks;
                        let (k2, k3) = (&mut k2[r.clone()], &mut k3[r]);
                        for i in 0..nx {
                            let g = act[i];
                            if g > 1e-14 {
                                let f = rho[i] * a * g;
                                k2[i] += f;
                                k3[i] += f * v[i];
                            }
                        }
                    }
                }
            })
        });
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
}
