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

fn rows_mut(f: &mut Field, nx: usize, ny: usize) -> rayon::slice::ChunksMut<'_, f64> {
    f[G * nx..(G + ny) * nx].par_chunks_mut(nx)
}

/// Phase 1. `inviscid` skips the viscous terms (for tests).
pub fn primitives_and_fluxes(b: &mut Block, gas: &Gas) {
    let nx = b.nx;
    let ny = b.ny;
    let gm1 = gas.gamma - 1.0;
    let gamma = gas.gamma;
    let (mu_inf, n) = (gas.mu_inf, gas.visc_exp);
    {
        let [r, ru, rv, re] = &b.q;
        b.u.par_chunks_mut(nx)
            .zip(b.v.par_chunks_mut(nx))
            .zip(b.t.par_chunks_mut(nx))
            .zip(b.p.par_chunks_mut(nx))
            .zip(b.mu.par_chunks_mut(nx))
            .enumerate()
            .for_each(|(row, ((((u, v), t), p), mu))| {
                let o = row * nx;
                for i in 0..nx {
                    let rho = r[o + i];
                    let inv = 1.0 / rho;
                    let uu = ru[o + i] * inv;
                    let vv = rv[o + i] * inv;
                    let pp = gm1 * (re[o + i] - 0.5 * rho * (uu * uu + vv * vv));
                    let tt = gamma * pp * inv;
                    u[i] = uu;
                    v[i] = vv;
                    p[i] = pp;
                    t[i] = tt;
                    mu[i] = if n == 0.0 {
                        mu_inf
                    } else {
                        mu_inf * tt.powf(n)
                    };
                }
            });
    }
    // Gradients on the block's rows.
    let (bot, top) = (b.bot, b.top);
    for (src, dx, dy) in [
        (&b.u, &mut b.ux, &mut b.uy),
        (&b.v, &mut b.vx, &mut b.vy),
        (&b.t, &mut b.tx, &mut b.ty),
    ] {
        let inv_x = &b.inv_xxi;
        rows_mut(dx, nx, ny).enumerate().for_each(|(j, out)| {
            let o = (j + G) * nx;
            ops::dx_row(&src[o..o + nx], inv_x, out);
        });
        let (ib, ii) = (&b.inv_yeta_b, &b.inv_yeta_i);
        rows_mut(dy, nx, ny).enumerate().for_each(|(j, out)| {
            ops::dy_row(src, nx, ny, j, bot, top, ib[j], ii[j], out);
        });
    }
    // Wall conditions on the viscous fluxes: zero normal heat flux at
    // adiabatic and slip walls, zero shear stress at slip walls.
    if gas.wall != Wall::Isothermal {
        for w in &b.walls {
            if w.horizontal {
                b.ty[w.idx] = 0.0;
            }
            if w.vertical {
                b.tx[w.idx] = 0.0;
            }
            if gas.wall == Wall::Slip {
                b.uy[w.idx] = 0.0;
                b.vx[w.idx] = 0.0;
            }
        }
    }
    let kappa_f = 1.0 / (gm1 * gas.prandtl);
    let [r, ru, rv, re] = &b.q;
    let (u, v, p, mu) = (&b.u, &b.v, &b.p, &b.mu);
    let (ux, uy, vx, vy, tx, ty) = (&b.ux, &b.uy, &b.vx, &b.vy, &b.tx, &b.ty);
    let [f0, f1, f2, f3] = &mut b.fx;
    let [g0, g1, g2, g3] = &mut b.fy;
    rows_mut(f0, nx, ny)
        .zip(rows_mut(f1, nx, ny))
        .zip(rows_mut(f2, nx, ny))
        .zip(rows_mut(f3, nx, ny))
        .zip(rows_mut(g0, nx, ny))
        .zip(rows_mut(g1, nx, ny))
        .zip(rows_mut(g2, nx, ny))
        .zip(rows_mut(g3, nx, ny))
        .enumerate()
        .for_each(|(j, (((((((f0, f1), f2), f3), g0), g1), g2), g3))| {
            let o = (j + G) * nx;
            for i in 0..nx {
                let k = o + i;
                let m = mu[k];
                let div = ux[k] + vy[k];
                let txx = m * (2.0 * ux[k] - (2.0 / 3.0) * div);
                let tyy = m * (2.0 * vy[k] - (2.0 / 3.0) * div);
                let txy = m * (uy[k] + vx[k]);
                let kap = m * kappa_f;
                let (uu, vv, pp) = (u[k], v[k], p[k]);
                let h = re[k] + pp;
                f0[i] = ru[k];
                f1[i] = ru[k] * uu + pp - txx;
                f2[i] = ru[k] * vv - txy;
                f3[i] = uu * h - uu * txx - vv * txy - kap * tx[k];
                g0[i] = rv[k];
                g1[i] = rv[k] * uu - txy;
                g2[i] = rv[k] * vv + pp - tyy;
                g3[i] = vv * h - uu * txy - vv * tyy - kap * ty[k];
                let _ = r;
            }
        });
}

/// Phase 2: the flux divergence and the actuator source into `b.k`.
pub fn divergence(b: &mut Block, a: f64) {
    let nx = b.nx;
    let ny = b.ny;
    let (bot, top) = (b.bot, b.top);
    let (ib, ii, ix) = (&b.inv_yeta_b, &b.inv_yeta_i, &b.inv_xxi);
    let (fx, fy) = (&b.fx, &b.fy);
    let (rho, v, act) = (&b.q[0], &b.v, &b.act);
    let [k0, k1, k2, k3] = &mut b.k;
    rows_mut(k0, nx, ny)
        .zip(rows_mut(k1, nx, ny))
        .zip(rows_mut(k2, nx, ny))
        .zip(rows_mut(k3, nx, ny))
        .zip(rows_mut(&mut b.scratch, nx, ny))
        .enumerate()
        .for_each(|(j, ((((k0, k1), k2), k3), tmp))| {
            let o = (j + G) * nx;
            for (c, out) in [k0, k1, k2, k3].into_iter().enumerate() {
                ops::dx_row(&fx[c][o..o + nx], ix, out);
                ops::dy_row(&fy[c], nx, ny, j, bot, top, ib[j], ii[j], tmp);
                for i in 0..nx {
                    out[i] = -out[i] - tmp[i];
                }
                if a != 0.0 && (c == 2 || c == 3) {
                    for i in 0..nx {
                        let g = act[o + i];
                        if g > 1e-14 {
                            let f = rho[o + i] * a * g;
                            out[i] += if c == 2 { f } else { f * v[o + i] };
                        }
                    }
                }
            }
        });
}
