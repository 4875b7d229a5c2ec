//! Boundary conditions, applied to a block's right-hand side `k` after the
//! divergence:
//!
//! - far field (inflow, outflow, top): a characteristic penalty (SBP-SAT)
//!   on the incoming waves only, towards the target state: with outward
//!   normal n and differences d = q - q_target in primitive form, the waves
//!   dp - c^2 drho (speed u_n), du_t (u_n), dp + rho c du_n (u_n + c) and
//!   dp - rho c du_n (u_n - c) that enter (speed < 0) are driven to zero at
//!   the rate |speed| / (H_0 h); outgoing waves leave untouched. At the
//!   inflow this imposes the Blasius profile, at the outflow and top it lets
//!   acoustic waves out;
//! - sponge: dq/dt -= sigma (q - q_target) in the zones set in the case;
//! - walls: no slip (momentum held at zero), isothermal (rho E follows rho
//!   at T = T_wall) or adiabatic (zero heat flux, set in the fluxes), or
//!   slip (normal momentum held). The bottom wall (row 0, corners with side
//!   walls excluded) may slide in x at `Gas::wall_velocity` (box and flat
//!   plate only, checked by the case); every other wall is at rest.

use crate::block::{Block, EdgeKind, Edges, Field, WallPoint};
use crate::case::Wall;
use crate::gas::Gas;
use crate::ops::{self, Cols, G};

/// What the row-wise boundary conditions read of a block (shared borrows,
/// taken beside the mutable row chunks of `k`).
pub(crate) struct BcView<'a> {
    pub nx: usize,
    pub ny: usize,
    pub q: &'a [Field; 4],
    pub target: &'a [Field; 4],
    pub sigma: &'a Field,
    pub inv_xxi: &'a [f64],
    pub inv_yeta_b: &'a [f64],
    pub edges: Edges,
    pub bot: Cols,
    pub top: Cols,
    pub walls: &'a [WallPoint],
    pub sponge_runs: &'a [Vec<(usize, usize)>],
}

/// The far-field penalty at flat index `idx`, where the primitives are
/// `(u, v, p)` (outward normal (nxo, nyo), spacing h): what to subtract
/// from k there.
#[inline]
fn penalty(
    b: &BcView,
    idx: usize,
    (u, v, p): (f64, f64, f64),
    (nxo, nyo): (f64, f64),
    h: f64,
    gamma: f64,
) -> [f64; 4] {
    let pen = 1.0 / (ops::H[0] * h);
    let rho = b.q[0][idx];
    let tr = b.target[0][idx];
    let tu = b.target[1][idx] / tr;
    let tv = b.target[2][idx] / tr;
    let tp = (gamma - 1.0) * (b.target[3][idx] - 0.5 * tr * (tu * tu + tv * tv));
    let c = (gamma * p / rho).sqrt();
    let un = u * nxo + v * nyo;
    let (dr, dp) = (rho - tr, p - tp);
    let (du, dv) = (u - tu, v - tv);
    let dun = du * nxo + dv * nyo;
    let dut = -du * nyo + dv * nxo;
    let speeds = [un, un, un + c, un - c];
    let w = [dp - c * c * dr, dut, dp + rho * c * dun, dp - rho * c * dun];
    let mut cw = [0.0; 4];
    for m in 0..4 {
        if speeds[m] < 0.0 {
            cw[m] = pen * (-speeds[m]) * w[m];
        }
    }
    let ddp = 0.5 * (cw[2] + cw[3]);
    let ddun = (cw[2] - cw[3]) / (2.0 * rho * c);
    let ddr = (ddp - cw[0]) / (c * c);
    let ddut = cw[1];
    let ddu = ddun * nxo - ddut * nyo;
    let ddv = ddun * nyo + ddut * nxo;
    [
        ddr,
        u * ddr + rho * ddu,
        v * ddr + rho * ddv,
        ddp / (gamma - 1.0) + 0.5 * (u * u + v * v) * ddr + rho * (u * ddu + v * ddv),
    ]
}

/// Far-field penalties, sponge and wall conditions on owned row j of the
/// right-hand side (`k`: that row of the four components), in this order
/// at each point: left, right, top and bottom penalties, sponge, walls.
/// Row-wise so that the divergence pass applies them while the row is in
/// cache, in parallel. `uvp`: the row's u, v and p.
pub(crate) fn row_rhs(b: &BcView, gas: &Gas, j: usize, k: [&mut [f64]; 4], uvp: [&[f64]; 3]) {
    let (nx, ny) = (b.nx, b.ny);
    let [u, v, p] = uvp;
    let at = |i: usize| (u[i], v[i], p[i]);
    let gamma = gas.gamma;
    let o = (j + G) * nx;
    let [k0, k1, k2, k3] = k.map(|r| &mut r[..nx]);
    let mut sub = |i: usize, d: [f64; 4]| {
        k0[i] -= d[0];
        k1[i] -= d[1];
        k2[i] -= d[2];
        k3[i] -= d[3];
    };
    if b.edges.left == EdgeKind::Far {
        let h = 1.0 / b.inv_xxi[0];
        sub(0, penalty(b, o, at(0), (-1.0, 0.0), h, gamma));
    }
    if b.edges.right == EdgeKind::Far {
        let h = 1.0 / b.inv_xxi[nx - 1];
        sub(
            nx - 1,
            penalty(b, o + nx - 1, at(nx - 1), (1.0, 0.0), h, gamma),
        );
    }
    let in_range = |r: Cols, i: usize| r.is_some_and(|(a, c)| i >= a && i < c);
    if b.edges.top == EdgeKind::Far && j == ny - 1 {
        let h = 1.0 / b.inv_yeta_b[ny - 1];
        for i in 0..nx {
            if !in_range(b.top, i) {
                sub(i, penalty(b, o + i, at(i), (0.0, 1.0), h, gamma));
            }
        }
    }
    if b.edges.bottom == EdgeKind::Far && j == 0 {
        let h = 1.0 / b.inv_yeta_b[0];
        for i in 0..nx {
            if !in_range(b.bot, i) {
                sub(i, penalty(b, o + i, at(i), (0.0, -1.0), h, gamma));
            }
        }
    }
    for &(a, e) in &b.sponge_runs[j] {
        let s = &b.sigma[o + a..o + e];
        for (c, k) in [&mut *k0, &mut *k1, &mut *k2, &mut *k3]
            .into_iter()
            .enumerate()
        {
            sponge_row(
                s,
                &b.q[c][o + a..o + e],
                &b.target[c][o + a..o + e],
                &mut k[a..e],
            );
        }
    }
    row_walls(b, gas, o, [k0, k1, k2, k3]);
}

/// The wall conditions on the row at offset `o` of the right-hand side
/// (`k`: that row of the four components): the last word on the wall
/// points' momentum and, isothermal, energy.
fn row_walls(b: &BcView, gas: &Gas, o: usize, k: [&mut [f64]; 4]) {
    let nx = b.nx;
    let [k0, k1, k2, k3] = k;
    // Walls sorted by index: this row's are one run.
    let e_factor = gas.cv() * gas.t_wall;
    let w0 = b.walls.partition_point(|w| w.idx < o);
    for w in b.walls[w0..].iter().take_while(|w| w.idx < o + nx) {
        let i = w.idx - o;
        let uw = wall_u(nx, w, gas);
        match gas.wall {
            Wall::Slip => {
                if w.horizontal {
                    k2[i] = 0.0;
                }
                if w.vertical {
                    k1[i] = 0.0;
                }
            }
            Wall::Adiabatic => {
                k1[i] = k0[i] * uw;
                k2[i] = 0.0;
            }
            Wall::Isothermal => {
                k1[i] = k0[i] * uw;
                k2[i] = 0.0;
                k3[i] = k0[i] * (e_factor + 0.5 * uw * uw);
            }
        }
    }
}

crate::simd::simd_dispatch! {
    /// k -= sigma (q - q_target) where sigma > 0.
    fn sponge_row = sponge_row_imp(s: &[f64], q: &[f64], t: &[f64], k: &mut [f64])
}

#[inline(always)]
fn sponge_row_imp<const FMA: bool>(s: &[f64], q: &[f64], t: &[f64], k: &mut [f64]) {
    let n = k.len();
    let (s, q, t) = (&s[..n], &q[..n], &t[..n]);
    // A select rather than a branch, so that the loop vectorizes.
    for i in 0..n {
        let d = k[i] - s[i] * (q[i] - t[i]);
        k[i] = if s[i] > 0.0 { d } else { k[i] };
    }
}

/// x velocity of a wall point: the sliding bottom wall's, or 0.
#[inline]
fn wall_u(nx: usize, w: &WallPoint, gas: &Gas) -> f64 {
    if w.horizontal && !w.vertical && w.idx < (G + 1) * nx {
        gas.wall_velocity
    } else {
        0.0
    }
}

/// Wall conditions on the state (after the filter, which may disturb
/// them). Slip walls are left alone: their normal momentum is held by the
/// right-hand side.
pub fn walls_state(b: &mut Block, gas: &Gas) {
    let e_factor = gas.cv() * gas.t_wall;
    for w in &b.walls {
        let i = w.idx;
        let uw = wall_u(b.nx, w, gas);
        match gas.wall {
            Wall::Slip => {}
            Wall::Adiabatic => {
                b.q[1][i] = b.q[0][i] * uw;
                b.q[2][i] = 0.0;
            }
            Wall::Isothermal => {
                b.q[1][i] = b.q[0][i] * uw;
                b.q[2][i] = 0.0;
                b.q[3][i] = b.q[0][i] * (e_factor + 0.5 * uw * uw);
            }
        }
    }
}
