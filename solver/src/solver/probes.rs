//! The pressure probes (the sensor first): where each lies in the grid and
//! its bilinearly interpolated value.

use super::Solver;

#[derive(Debug, Clone, Copy)]
pub(super) struct ProbeLoc {
    block: usize,
    i: usize,
    j: usize,
    wx: f64,
    wy: f64,
}

impl Solver {
    pub(super) fn locate(&self, x: f64, y: f64) -> ProbeLoc {
        // Below the upper block's first row lies the second block (the
        // cavity, or the lower half of a split box).
        let block = if self.blocks.len() > 1 && y < self.blocks[0].y[0] {
            1
        } else {
            0
        };
        let b = &self.blocks[block];
        let find = |v: &[f64], z: f64| {
            let n = v.len();
            let mut i = v.partition_point(|&c| c <= z).saturating_sub(1);
            i = i.min(n - 2);
            let w = ((z - v[i]) / (v[i + 1] - v[i])).clamp(0.0, 1.0);
            (i, w)
        };
        let (i, wx) = find(&b.x, x);
        let (j, wy) = find(&b.y, y);
        ProbeLoc {
            block,
            i,
            j,
            wx,
            wy,
        }
    }

    /// Pressure at each probe (the sensor first), bilinear in the grid.
    pub fn probe_values(&self) -> Vec<f64> {
        let gm1 = self.gas.gamma - 1.0;
        self.probes
            .iter()
            .map(|pl| {
                let b = &self.blocks[pl.block];
                let p = |i: usize, j: usize| {
                    let k = b.idx(i, j as isize);
                    let (r, ru, rv, re) = (b.q[0][k], b.q[1][k], b.q[2][k], b.q[3][k]);
                    gm1 * (re - 0.5 * (ru * ru + rv * rv) / r)
                };
                let (i, j, wx, wy) = (pl.i, pl.j, pl.wx, pl.wy);
                (1.0 - wy) * ((1.0 - wx) * p(i, j) + wx * p(i + 1, j))
                    + wy * ((1.0 - wx) * p(i, j + 1) + wx * p(i + 1, j + 1))
            })
            .collect()
    }

    pub fn probe_names(&self) -> Vec<String> {
        self.names.clone()
    }

    /// Each probe's (x, y), units of D (the sensor first).
    pub fn probe_coords(&self) -> Vec<[f64; 2]> {
        self.coords.clone()
    }
}
