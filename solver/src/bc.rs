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

use crate::block::{Block, EdgeKind, WallPoint};
use crate::case::Wall;
use crate::ops::{self, G};
use crate::rhs::{Gas, ROWS};
use rayon::prelude::*;

#[allow(clippy::too_many_arguments)]
#[inline]
fn penalize(b: &mut Block, idx: usize, nxo: f64, nyo: f64, h: f64, gamma: f64) {
    let pen = 1.0 / (ops::H[0] * h);
    let rho = b.q[0][idx];
    let (u, v, p) = (b.u[idx], b.v[idx], b.p[idx]);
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
    b.k[0][idx] -= ddr;
    b.k[1][idx] -= u * ddr + rho * ddu;
    b.k[2][idx] -= v * ddr + rho * ddv;
    b.k[3][idx] -= ddp / (gamma - 1.0) + 0.5 * (u * u + v * v) * ddr + rho * (u * ddu + v * ddv);
}

/// Far-field penalties and sponge on `b.k`.
pub fn far_field_and_sponge(b: &mut Block, gas: &Gas) {
    let (nx, ny) = (b.nx, b.ny);
    let gamma = gas.gamma;
    let in_range = |r: crate::ops::Cols, i: usize| r.is_some_and(|(a, c)| i >= a && i < c);
    if b.edges.left == EdgeKind::Far {
        let h = 1.0 / b.inv_xxi[0];
        for j in 0..ny {
            penalize(b, b.idx(0, j as isize), -1.0, 0.0, h, gamma);
        }
    }
    if b.edges.right == EdgeKind::Far {
        let h = 1.0 / b.inv_xxi[nx - 1];
        for j in 0..ny {
            penalize(b, b.idx(nx - 1, j as isize), 1.0, 0.0, h, gamma);
        }
    }
    if b.edges.top == EdgeKind::Far {
        let h = 1.0 / b.inv_yeta_b[ny - 1];
        for i in 0..nx {
            if !in_range(b.top, i) {
                penalize(b, b.idx(i, ny as isize - 1), 0.0, 1.0, h, gamma);
            }
        }
    }
    if b.edges.bottom == EdgeKind::Far {
        let h = 1.0 / b.inv_yeta_b[0];
        for i in 0..nx {
            if !in_range(b.bot, i) {
                penalize(b, b.idx(i, 0), 0.0, -1.0, h, gamma);
            }
        }
    }
    if b.any_sponge {
        // In parallel tasks of rows (the sponges cover a quarter of the
        // paper grid's points), after the penalties as before.
        let own = G * nx..(G + ny) * nx;
        let (q, tg, sg) = (&b.q, &b.target, &b.sigma);
        let [k0, k1, k2, k3] = &mut b.k;
        k0[own.clone()]
            .par_chunks_mut(ROWS * nx)
            .zip(k1[own.clone()].par_chunks_mut(ROWS * nx))
            .zip(k2[own.clone()].par_chunks_mut(ROWS * nx))
            .zip(k3[own.clone()].par_chunks_mut(ROWS * nx))
            .enumerate()
            .for_each(|(task, (((k0, k1), k2), k3))| {
                let o = own.start + task * ROWS * nx;
                let m = k0.len();
                let s = &sg[o..o + m];
                for (c, k) in [k0, k1, k2, k3].into_iter().enumerate() {
                    let (q, t) = (&q[c][o..o + m], &tg[c][o..o + m]);
                    for i in 0..m {
                        if s[i] > 0.0 {
                            k[i] -= s[i] * (q[i] - t[i]);
                        }
                    }
                }
            });
    }
}

/// x velocity of a wall point: the sliding bottom wall's, or 0.
#[inline]
fn wall_u(b: &Block, w: &WallPoint, gas: &Gas) -> f64 {
    if w.horizontal && !w.vertical && w.idx < (G + 1) * b.nx {
        gas.wall_velocity
    } else {
        0.0
    }
}

/// Wall conditions on the right-hand side.
pub fn walls_rhs(b: &mut Block, gas: &Gas) {
    let e_factor = gas.cv() * gas.t_wall;
    for w in &b.walls {
        let i = w.idx;
        let uw = wall_u(b, w, gas);
        match gas.wall {
            Wall::Slip => {
                if w.horizontal {
                    b.k[2][i] = 0.0;
                }
                if w.vertical {
                    b.k[1][i] = 0.0;
                }
            }
            Wall::Adiabatic => {
                b.k[1][i] = b.k[0][i] * uw;
                b.k[2][i] = 0.0;
            }
            Wall::Isothermal => {
                b.k[1][i] = b.k[0][i] * uw;
                b.k[2][i] = 0.0;
                b.k[3][i] = b.k[0][i] * (e_factor + 0.5 * uw * uw);
            }
        }
    }
}

/// Wall conditions on the state (after the filter, which may disturb
/// them). Slip walls are left alone: their normal momentum is held by the
/// right-hand side.
pub fn walls_state(b: &mut Block, gas: &Gas) {
    let e_factor = gas.cv() * gas.t_wall;
    for w in &b.walls {
        let i = w.idx;
        let uw = wall_u(b, w, gas);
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
