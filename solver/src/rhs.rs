//! The Navier-Stokes right-hand side of the blocks, in two passes with the
//! exchange of the interfaces' y-fluxes in between:
//!
//! 1. `edge_fluxes`: the y-fluxes of the rows the exchange sends.
//! 2. `fluxes_and_divergence`, in parallel over the parts of `schedule`
//!    (one bin of equal points per thread): per row u, v, T, p, mu, the
//!    velocity and temperature gradients, the total fluxes F = F_inv -
//!    F_visc and G = G_inv - G_visc and D_xi F, kept in per-thread rings of
//!    rows (so the stage reads the state and writes the RK fields, and
//!    nothing else goes to memory); then dq/dt =
//!    -(1/x_xi) D_xi F - (1/y_eta) D_eta G + the actuator body force
//!    rho a g (y-momentum) and its work rho v a g, the boundary conditions
//!    and, during a step, the stage's update that the integrator hands the
//!    pass (`solver::RkStage`: the scheme, its coefficients and which state
//!    each stage starts from live there), applied to each row as it is
//!    finished.
//!
//! `parts` cuts the blocks into the pass's parts (`schedule`); `rings` holds
//! the per-thread rings of rows the pass sweeps with.
//!
//! The row kernels run as AVX-512 or AVX2 code where the CPU has it and as
//! SSE2 code otherwise (`simd::simd_dispatch`), with the same bits every way.
//!
//! Nondimensional (see `case`): p = rho T / gamma, e = T / (gamma (gamma-1)),
//! mu = mu_inf T^n, heat conductivity mu / ((gamma - 1) Pr).

use std::cell::RefCell;

use rayon::prelude::*;

use crate::bc;
use crate::block::{Block, Field};
use crate::case::Wall;
use crate::gas::Gas;
use crate::ops::{self, G};
use crate::simd::{madd, simd_dispatch};
use crate::solver::{RkStage, StageRow};
use crate::viscosity::viscosity_row;

mod parts;
mod rings;
pub use parts::{MIN_PART_ROWS, Part, balance, schedule, uniform_schedule};
use rings::{FLUX_RING_SCRATCH, FluxRing, FluxRingG, PRIM_SCRATCH, PrimRing};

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

// long: a SIMD kernel's argument list: separate `&mut` outputs keep their
// no-alias guarantee, so the loop vectorizes without overlap checks.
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

/// What the flux rows read of a block (borrowed apart from the fields the
/// passes write).
struct FluxRows<'a> {
    nx: usize,
    ny: usize,
    yg: ops::YGrid<'a>,
    kappa_f: f64,
    mu_inf: f64,
    visc_exp: f64,
    wall: Wall,
    walls: &'a [crate::block::WallPoint],
    gamma: f64,
    q: &'a [Field; 4],
    inv_xxi: &'a [f64],
}

/// Values per point of `FluxRows::row`'s scratch: the six gradients, the
/// x-fluxes F_1..3 and mu.
const FLUX_SCRATCH: usize = 10;

impl<'a> FluxRows<'a> {
    fn of(b: &'a Block, gas: &Gas) -> Self {
        FluxRows {
            nx: b.nx,
            ny: b.ny,
            yg: ops::YGrid {
                nx: b.nx,
                ny: b.ny,
                bot: b.bot,
                top: b.top,
                inv_b: &b.inv_yeta_b,
                inv_i: &b.inv_yeta_i,
            },
            kappa_f: 1.0 / ((gas.gamma - 1.0) * gas.prandtl),
            mu_inf: gas.mu_inf,
            visc_exp: gas.visc_exp,
            wall: gas.wall,
            walls: &b.walls,
            gamma: gas.gamma,
            q: &b.q,
            inv_xxi: &b.inv_xxi,
        }
    }

    /// Owned row j's total y-fluxes G_1..3 into `g` and, with `dxf`, the
    /// x-derivatives of F_0..3 (F_0 = rho u) times 1/x_xi: the velocity and
    /// temperature gradients (in `buf`, `FLUX_SCRATCH` rows of nx), the
    /// wall conditions on them, mu and the fluxes F = F_inv - F_visc and
    /// G = G_inv - G_visc. The primitives come from `pr`, which must hold
    /// rows `y_rows(j)` (`PrimRing::ensure_for`).
    fn row(
        &self,
        j: usize,
        pr: &PrimRing<'_>,
        g: [&mut [f64]; 3],
        dxf: Option<[&mut [f64]; 4]>,
        buf: &mut [f64],
    ) {
        let nx = self.nx;
        let ji = j as isize;
        let o = (j + G) * nx;
        let (grads, fx) = buf.split_at_mut(6 * nx);
        let (fx, mu) = fx.split_at_mut(3 * nx);
        let mut gr = grads.chunks_exact_mut(nx);
        let [ux, uy, vx, vy, tx, ty] = std::array::from_fn(|_| gr.next().expect("6 rows"));
        let mut fr = fx.chunks_exact_mut(nx);
        let [f1, f2, f3] = std::array::from_fn(|_| fr.next().expect("3 rows"));
        for (c, dx, dy) in [
            (0, &mut *ux, &mut *uy),
            (1, &mut *vx, &mut *vy),
            (2, &mut *tx, &mut *ty),
        ] {
            ops::dx_row(pr.get(c, ji), self.inv_xxi, dx);
            let rows = ops::YRows::gather(j, self.ny, |r| pr.get(c, r));
            ops::dy_row(&rows, &self.yg, j, dy);
        }
        // Wall conditions on the viscous fluxes: zero normal heat flux at
        // adiabatic and slip walls, zero shear stress at slip walls
        // (`walls` is sorted by index).
        if self.wall != Wall::Isothermal {
            let w0 = self.walls.partition_point(|w| w.idx < o);
            for w in self.walls[w0..].iter().take_while(|w| w.idx < o + nx) {
                let i = w.idx - o;
                if w.horizontal {
                    ty[i] = 0.0;
                }
                if w.vertical {
                    tx[i] = 0.0;
                }
                if self.wall == Wall::Slip {
                    uy[i] = 0.0;
                    vx[i] = 0.0;
                }
            }
        }
        let [_, ru, rv, re] = self.q;
        let (ru, rv, re) = (&ru[o..o + nx], &rv[o..o + nx], &re[o..o + nx]);
        let [u, v, t, p] = std::array::from_fn(|c| pr.get(c, ji));
        viscosity_row(t, self.mu_inf, self.visc_exp, mu);
        let [g1, g2, g3] = g;
        flux_row(
            self.kappa_f,
            [ru, rv, re, u, v, p, mu, ux, uy, vx, vy, tx, ty],
            f1,
            f2,
            f3,
            g1,
            g2,
            g3,
        );
        if let Some([k0, k1, k2, k3]) = dxf {
            let ix = self.inv_xxi;
            // F_0 = rho u itself.
            ops::dx_row(ru, ix, k0);
            ops::dx_row(f1, ix, k1);
            ops::dx_row(f2, ix, k2);
            ops::dx_row(f3, ix, k3);
        }
    }
}

/// Phase 1: the y-fluxes G_1..3 of owned `rows` into `b.fy` (the rows an
/// interface exchange copies into the neighbour's ghost rows; every other
/// row's fluxes live only inside `fluxes_and_divergence`).
pub fn edge_fluxes(b: &mut Block, gas: &Gas, rows: &[usize]) {
    let nx = b.nx;
    let mut fy = std::mem::take(&mut b.fy);
    {
        let fr = FluxRows::of(b, gas);
        let [_, g1, g2, g3] = &mut fy;
        with_scratch((FLUX_SCRATCH + PRIM_SCRATCH) * nx, |buf| {
            let (fbuf, pbuf) = buf.split_at_mut(FLUX_SCRATCH * nx);
            let mut pr = PrimRing::new(nx, pbuf);
            for &j in rows {
                pr.ensure_for(fr.q, fr.gamma, j, fr.ny);
                let o = (j + G) * nx;
                let g = [&mut g1[o..o + nx], &mut g2[o..o + nx], &mut g3[o..o + nx]];
                fr.row(j, &pr, g, None, fbuf);
            }
        });
    }
    b.fy = fy;
}

/// What the divergence rows read of a block besides the rings.
struct DivRows<'a> {
    b: &'a Block,
    gas: &'a Gas,
    yg: ops::YGrid<'a>,
    view: bc::BcView<'a>,
    /// The body-force amplitude a(t).
    a: f64,
}

impl DivRows<'_> {
    /// G_c of row r, owned or ghost: ghost rows (and the interface columns
    /// of the shared top row, patched into the ring) hold the neighbour's
    /// values from the exchange.
    fn fy_row(&self, c: usize, r: isize) -> &[f64] {
        let nx = self.b.nx;
        let o = (r + G as isize) as usize * nx;
        &self.b.fy[c][o..o + nx]
    }

    /// Owned row j of dq/dt into `k`, which holds D_xi F (x-derivatives
    /// times 1/x_xi): k = -k - D_eta G / y_eta, plus the actuator source,
    /// then the boundary conditions. The primitives of row j from `pr`.
    fn row(&self, j: usize, k: [&mut [f64]; 4], g: &FluxRingG<'_>, pr: &PrimRing<'_>) {
        let (b, nx, ny) = (self.b, self.b.nx, self.b.ny);
        let mut k = k;
        for (c, kc) in k.iter_mut().enumerate() {
            // G_0 = rho v: the state's ghost rows hold the neighbour's
            // values as fy's would.
            let rows = if c == 0 {
                ops::YRows::of_field(&b.q[2], nx, ny, j)
            } else {
                ops::YRows::gather(j, ny, |r| {
                    if r < 0 || r >= ny as isize {
                        self.fy_row(c, r)
                    } else {
                        g.row(c, r as usize)
                    }
                })
            };
            ops::dy_row_neg_sub(&rows, &self.yg, j, kc);
        }
        let o = (j + G) * nx;
        let ji = j as isize;
        let a = self.a;
        if a != 0.0 {
            let (act, rho, v) = (&b.act[o..o + nx], &b.q[0][o..o + nx], pr.get(1, ji));
            let [_, _, k2, k3] = &mut k;
            // Only where the profile exceeds 1e-14 (`act_runs`).
            for &(c0, c1) in &b.act_runs[j] {
                for i in c0..c1 {
                    let f = rho[i] * a * act[i];
                    k2[i] += f;
                    k3[i] += f * v[i];
                }
            }
        }
        let uvp = [0, 1, 3].map(|c| pr.get(c, ji));
        bc::row_rhs(&self.view, self.gas, j, k, uvp);
    }
}

/// Phase 2, the rest of the stage in one parallel pass over parts of the
/// blocks' owned rows (`bins`, one per thread: `schedule`), each part swept
/// upwards with what the y-stencils need in per-thread rings of rows
/// (`PrimRing`, `FluxRing`), so that neither the primitives nor the fluxes
/// go to memory: per row, once the stencils come to need it, u, v, T, p and
/// the fluxes (`FluxRows::row`); then per row dq/dt (`DivRows::row`: the
/// divergence, the actuator, the boundary conditions) and, with `rk`, the
/// integrator's update of the row (`RkStage::update_row`, which reads q,
/// dq/dt and q0 and writes `b.acc` and `b.qn`); without, dq/dt into `b.k`.
/// q itself is only read. Each flux row
/// is computed from the same values however the rows are cut, so the
/// result depends on neither the parts nor the thread count. The parts of
/// each block must tile its owned rows.
pub fn fluxes_and_divergence(
    blocks: &mut [Block],
    a: f64,
    gas: &Gas,
    rk: Option<RkStage>,
    bins: &[Vec<Part>],
) {
    let mut outs: Vec<[[Field; 4]; 3]> = blocks
        .iter_mut()
        .map(|b| {
            [
                std::mem::take(&mut b.k),
                std::mem::take(&mut b.acc),
                std::mem::take(&mut b.qn),
            ]
        })
        .collect();
    {
        let passes: Vec<BlockPass> = blocks.iter().map(|b| BlockPass::of(b, gas, a)).collect();
        let mut jobs: Vec<Vec<PartJob>> = bins.iter().map(|_| Vec::new()).collect();
        for (block, out) in outs.iter_mut().enumerate() {
            let (nx, ny) = (blocks[block].nx, blocks[block].ny);
            let cuts = parts::block_cuts(bins, block, ny);
            let mut rest = out
                .each_mut()
                .map(|f| f.each_mut().map(|c| &mut c[G * nx..(G + ny) * nx]));
            for (n, rows) in cuts {
                let len = rows.len() * nx;
                let [rk_, racc, rqn] = rest;
                let ((k, tk), (acc, tacc), (qn, tqn)) =
                    (split4(rk_, len), split4(racc, len), split4(rqn, len));
                rest = [tk, tacc, tqn];
                jobs[n].push(PartJob {
                    block,
                    rows,
                    k,
                    acc,
                    qn,
                });
            }
        }
        jobs.into_par_iter().with_max_len(1).for_each(|bin| {
            for job in bin {
                passes[job.block].part(job, rk);
            }
        });
    }
    for (b, [k, acc, qn]) in blocks.iter_mut().zip(outs) {
        b.k = k;
        b.acc = acc;
        b.qn = qn;
    }
}

/// The four components' first `len` values and the rest.
#[allow(clippy::type_complexity)]
fn split4(f: [&mut [f64]; 4], len: usize) -> ([&mut [f64]; 4], [&mut [f64]; 4]) {
    let [a, b, c, d] = f.map(|x| x.split_at_mut(len));
    ([a.0, b.0, c.0, d.0], [a.1, b.1, c.1, d.1])
}

/// One part's owned rows of the fields the pass writes.
struct PartJob<'f> {
    block: usize,
    rows: std::ops::Range<usize>,
    k: [&'f mut [f64]; 4],
    acc: [&'f mut [f64]; 4],
    qn: [&'f mut [f64]; 4],
}

/// What the pass reads of one block.
struct BlockPass<'a> {
    b: &'a Block,
    gamma: f64,
    fr: FluxRows<'a>,
    div: DivRows<'a>,
    /// The interface columns of the top row, when shared with a neighbour.
    shared_top: Option<(usize, usize)>,
}

impl<'a> BlockPass<'a> {
    fn of(b: &'a Block, gas: &'a Gas, a: f64) -> Self {
        let (nx, ny) = (b.nx, b.ny);
        let fr = FluxRows::of(b, gas);
        let div = DivRows {
            b,
            gas,
            yg: fr.yg,
            view: bc::BcView {
                nx,
                ny,
                q: &b.q,
                target: &b.target,
                sigma: &b.sigma,
                inv_xxi: &b.inv_xxi,
                inv_yeta_b: &b.inv_yeta_b,
                edges: b.edges,
                bot: b.bot,
                top: b.top,
                walls: &b.walls,
                sponge_runs: &b.sponge_runs,
            },
            a,
        };
        BlockPass {
            b,
            gamma: gas.gamma,
            fr,
            div,
            shared_top: if b.top_row_shared { b.top } else { None },
        }
    }

    /// The pass over one part's rows, in this thread's rings.
    fn part(&self, job: PartJob<'_>, rk: Option<RkStage>) {
        let (b, fr, div) = (self.b, &self.fr, &self.div);
        let (nx, ny) = (b.nx, b.ny);
        let PartJob {
            rows,
            mut k,
            mut acc,
            mut qn,
            ..
        } = job;
        let (p0, p1) = (rows.start, rows.end);
        with_scratch(
            (FLUX_SCRATCH + FLUX_RING_SCRATCH + PRIM_SCRATCH) * nx,
            |buf| {
                let (fbuf, rest) = buf.split_at_mut(FLUX_SCRATCH * nx);
                let (rbuf, pbuf) = rest.split_at_mut(FLUX_RING_SCRATCH * nx);
                let mut ring = FluxRing::new(nx, rbuf);
                let mut pr = PrimRing::new(nx, pbuf);
                // The next flux row to compute.
                let mut next = ops::y_rows(p0, ny).0.max(0) as usize;
                for j in p0..p1 {
                    let hi = (ops::y_rows(j, ny).1 as usize).min(ny - 1);
                    for r in next..=hi {
                        pr.ensure_for(&b.q, self.gamma, r, ny);
                        // D_xi F only for the part's own rows.
                        let (mut g, d) = ring.slots(r, (p0..p1).contains(&r));
                        let [g1, g2, g3] = &mut g;
                        fr.row(r, &pr, [g1, g2, g3], d, fbuf);
                        if r == ny - 1
                            && let Some((c0, c1)) = self.shared_top
                        {
                            // The neighbour's values in the interface
                            // columns, as the exchange left them in fy.
                            for (c, gc) in g.iter_mut().enumerate() {
                                let src = div.fy_row(c + 1, r as isize);
                                gc[c0..c1].copy_from_slice(&src[c0..c1]);
                            }
                        }
                    }
                    next = next.max(hi + 1);
                    let (kr, g) = ring.dxf_and_g(j);
                    let [k0, k1, k2, k3] = kr;
                    div.row(j, [&mut *k0, &mut *k1, &mut *k2, &mut *k3], &g, &pr);
                    let o = (j + G) * nx;
                    let r = (j - p0) * nx..(j - p0 + 1) * nx;
                    for (c, kc) in [&*k0, &*k1, &*k2, &*k3].into_iter().enumerate() {
                        match rk {
                            Some(rk) => rk.update_row(StageRow {
                                q: &b.q[c][o..o + nx],
                                k: kc,
                                q0: &b.q0[c][o..o + nx],
                                acc: &mut acc[c][r.clone()],
                                qn: &mut qn[c][r.clone()],
                            }),
                            None => k[c][r.clone()].copy_from_slice(kc),
                        }
                    }
                }
            },
        )
    }
}
