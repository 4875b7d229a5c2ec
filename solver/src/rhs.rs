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
//! The row kernels run as AVX-512 or AVX2 code where the CPU has it and as
//! SSE2 code otherwise (`ops::simd_dispatch`), with the same bits every way.
//!
//! Nondimensional (see `case`): p = rho T / gamma, e = T / (gamma (gamma-1)),
//! mu = mu_inf T^n, heat conductivity mu / ((gamma - 1) Pr).

use std::cell::RefCell;

use rayon::prelude::*;

use crate::bc;
use crate::block::{Block, Field};
use crate::case::Wall;
use crate::gas::Gas;
use crate::ops::{self, G, madd, simd_dispatch};
use crate::viscosity::viscosity_row;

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

simd_dispatch! {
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
fn flux_row_imp<const FMA: bool>(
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
        // `madd` with a negated factor is the reference's subtraction
        // exactly (negation is exact, and a + -b is a - b).
        f1[i] = madd::<FMA>(ru[i], uu, pp) - txx;
        f2[i] = madd::<FMA>(ru[i], vv, -txy);
        let f3i = madd::<FMA>(-vv, txy, madd::<FMA>(-uu, txx, uu * h));
        f3[i] = madd::<FMA>(-kap, tx[i], f3i);
        g1[i] = madd::<FMA>(rv[i], uu, -txy);
        g2[i] = madd::<FMA>(rv[i], vv, pp) - tyy;
        let g3i = madd::<FMA>(-vv, tyy, madd::<FMA>(-uu, txy, vv * h));
        g3[i] = madd::<FMA>(-kap, ty[i], g3i);
    }
}

simd_dispatch! {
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
fn primitives_rows_imp<const FMA: bool>(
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
        let pp = gm1 * (re[i] - 0.5 * rho * madd::<FMA>(uu, uu, vv * vv));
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
    // From the fields, not a method on `b`: fy and k are written below.
    let yg = ops::YGrid {
        nx,
        ny,
        bot: b.bot,
        top: b.top,
        inv_b: &b.inv_yeta_b,
        inv_i: &b.inv_yeta_i,
    };
    let kappa_f = 1.0 / (gm1 * gas.prandtl);
    let wall = gas.wall;
    let walls = &b.walls;
    let [_, ru, rv, re] = &b.q;
    let (u, v, t, p) = (&b.u, &b.v, &b.t, &b.p);
    let ix = &b.inv_xxi;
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
                        ops::dy_row(src, &yg, j, dy);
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
    // From the fields, not a method on `b`: k, q0, acc and qn are written
    // below.
    let yg = ops::YGrid {
        nx,
        ny,
        bot,
        top,
        inv_b: &b.inv_yeta_b,
        inv_i: &b.inv_yeta_i,
    };
    let fy = &b.fy;
    let (rho, rv, v, act) = (&b.q[0], &b.q[2], &b.v, &b.act);
    let act_runs = &b.act_runs;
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
        sponge_runs: &b.sponge_runs,
    };
    let q = &b.q;
    tasks4(&mut b.k, nx, ny)
        .zip(tasks4(&mut b.q0, nx, ny))
        .zip(tasks4(&mut b.acc, nx, ny))
        .zip(tasks4(&mut b.qn, nx, ny))
        .enumerate()
        .for_each(|(task, (((mut ks, q0s), accs), qns))| {
            for jl in 0..ks[0].len() / nx {
                let j = task * ROWS + jl;
                let o = (j + G) * nx;
                let r = jl * nx..(jl + 1) * nx;
                for (c, kc) in ks.iter_mut().enumerate() {
                    // G_0 = rho v: the state's ghost rows hold the
                    // neighbour's values as fy's would.
                    let g = if c == 0 { rv } else { &fy[c] };
                    ops::dy_row_neg_sub(g, &yg, j, &mut kc[r.clone()]);
                }
                if a != 0.0 {
                    let (act, rho, v) = (&act[o..o + nx], &rho[o..o + nx], &v[o..o + nx]);
                    let [_, _, k2, k3] = &mut ks;
                    let (k2, k3) = (&mut k2[r.clone()], &mut k3[r.clone()]);
                    // Only where the profile exceeds 1e-14 (`act_runs`).
                    for &(c0, c1) in &act_runs[j] {
                        for i in c0..c1 {
                            let f = rho[i] * a * act[i];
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
        });
}

simd_dispatch! {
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
fn rk_row_imp<const FMA: bool>(
    rk: RkStage,
    q: &[f64],
    k: &[f64],
    q0: &mut [f64],
    acc: &mut [f64],
    qn: &mut [f64],
) {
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
                qn[i] = madd::<FMA>(w_q, k[i], q0[i]);
            }
        }
        1 | 2 => {
            for i in 0..m {
                acc[i] = madd::<FMA>(w_acc, k[i], acc[i]);
                qn[i] = madd::<FMA>(w_q, k[i], q0[i]);
            }
        }
        _ => {
            for i in 0..m {
                qn[i] = madd::<FMA>(dt, madd::<FMA>(w_acc, k[i], acc[i]), q0[i]);
            }
        }
    }
}
