//! Watching a run: the blow-up check (NaN, Inf, non-positive density or
//! pressure) and the conserved totals.

use super::{Solver, SolverError};
use crate::ops::{self, End};

impl Solver {
    /// NaN / Inf / non-positive density or pressure anywhere owned.
    pub fn check(&self) -> Result<(), SolverError> {
        let gm1 = self.gas.gamma - 1.0;
        for b in &self.blocks {
            for j in 0..b.owned_rows() {
                for i in 0..b.nx {
                    let k = b.idx(i, j as isize);
                    let r = b.q[0][k];
                    let (ru, rv, re) = (b.q[1][k], b.q[2][k], b.q[3][k]);
                    let p = gm1 * (re - 0.5 * (ru * ru + rv * rv) / r);
                    let bad = |variable: &'static str, value: f64| SolverError::Blowup {
                        time: self.time,
                        step: self.step,
                        block: b.name,
                        i,
                        j,
                        x: b.x[i],
                        y: b.y[j],
                        variable,
                        value,
                    };
                    if !r.is_finite() || r <= 0.0 {
                        return Err(bad("density", r));
                    }
                    if !ru.is_finite() {
                        return Err(bad("x-momentum", ru));
                    }
                    if !rv.is_finite() {
                        return Err(bad("y-momentum", rv));
                    }
                    if !p.is_finite() || p <= 0.0 {
                        return Err(bad("pressure", p));
                    }
                }
            }
        }
        Ok(())
    }

    /// Sum over all blocks of H-weighted (quadrature) integrals of the four
    /// conserved variables (tests: conservation).
    pub fn totals(&self) -> [f64; 4] {
        let mut t = [0.0; 4];
        for b in &self.blocks {
            let lo = if b.bot.is_some() {
                End::Ghost
            } else {
                End::Boundary
            };
            let hi = if b.top.is_some() {
                End::Ghost
            } else {
                End::Boundary
            };
            for j in 0..b.owned_rows() {
                let wy = ops::norm_weight(j, b.ny, lo, hi) / b.inv_yeta_b[j];
                for i in 0..b.nx {
                    let w =
                        wy * ops::norm_weight(i, b.nx, End::Boundary, End::Boundary) / b.inv_xxi[i];
                    let k = b.idx(i, j as isize);
                    for (c, tc) in t.iter_mut().enumerate() {
                        *tc += w * b.q[c][k];
                    }
                }
            }
        }
        t
    }
}
