//! One structured block: coordinates, metrics, edge types and the
//! structure-of-arrays fields (each nx * (ny + 2G) contiguous, rows along x,
//! G ghost rows below and above for interfaces).

use crate::ops::{self, Cols, End, G};

/// What a physical edge of a block is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EdgeKind {
    /// Solid wall (condition from the case's `flow.wall`).
    Wall,
    /// Far field: characteristic condition towards the target state.
    Far,
}

/// Physical edge kinds. `bottom`/`top` apply to the columns outside the
/// block's interface ranges.
#[derive(Debug, Clone, Copy)]
pub struct Edges {
    pub left: EdgeKind,
    pub right: EdgeKind,
    pub bottom: EdgeKind,
    pub top: EdgeKind,
}

/// A wall point: flat index and whether its wall is horizontal (normal in
/// y) and/or vertical (normal in x).
#[derive(Debug, Clone, Copy)]
pub struct WallPoint {
    pub idx: usize,
    pub horizontal: bool,
    pub vertical: bool,
}

/// A field with ghost rows.
pub type Field = Vec<f64>;

#[derive(Clone)]
pub struct Block {
    pub name: &'static str,
    pub nx: usize,
    pub ny: usize,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub inv_xxi: Vec<f64>,
    /// 1 / y_eta for boundary-closure columns and for interface columns.
    pub inv_yeta_b: Vec<f64>,
    pub inv_yeta_i: Vec<f64>,
    /// Columns [a, b) whose bottom / top edge is an interface.
    pub bot: Cols,
    pub top: Cols,
    pub edges: Edges,
    /// Whether row ny-1 is a copy of another block's row (not owned).
    pub top_row_shared: bool,
    pub walls: Vec<WallPoint>,
    // State and RK storage (rho, rho u, rho v, rho E).
    pub q: [Field; 4],
    pub q0: [Field; 4],
    pub acc: [Field; 4],
    pub k: [Field; 4],
    // The primitives, mu, the gradients and the fluxes of most rows live
    // in per-thread rings of rows (`rhs`), never as whole fields.
    /// The next RK stage's state (swapped with q after each stage).
    pub qn: [Field; 4],
    /// Total (inviscid minus viscous) y-fluxes; [0] stays empty (rho v is
    /// read from q): one field per point less.
    pub fy: [Field; 4],
    pub target: [Field; 4],
    pub sigma: Field,
    pub act: Field,
    /// Per owned row, the column runs [a, b) where sigma > 0: the sponge
    /// touches only those (most rows have a short run or none).
    pub sponge_runs: Vec<Vec<(usize, usize)>>,
    /// Per owned row, the column runs where the actuator profile exceeds
    /// 1e-14 (the threshold below which the body force is skipped).
    pub act_runs: Vec<Vec<(usize, usize)>>,
}

/// 1 / (dx/dxi) of each column: the x metric the derivatives divide by.
fn inv_x_metric(x: &[f64]) -> Vec<f64> {
    let nx = x.len();
    let ones = vec![1.0; nx];
    let mut inv_xxi = vec![0.0; nx];
    ops::dx_row(x, &ones, &mut inv_xxi);
    for v in inv_xxi.iter_mut() {
        *v = 1.0 / *v;
    }
    inv_xxi
}

/// 1 / (dy/deta) of each owned row, from the y coordinates `y_ext` of rows
/// -G..ny+G: with the boundary stencils at both ends, and with the
/// interface (ghost) stencils where the block has a neighbour (`bot`,
/// `top`).
fn inv_y_metrics(y_ext: &[f64], ny: usize, bot: Cols, top: Cols) -> (Vec<f64>, Vec<f64>) {
    let lo_i = if bot.is_some() {
        End::Ghost
    } else {
        End::Boundary
    };
    let hi_i = if top.is_some() {
        End::Ghost
    } else {
        End::Boundary
    };
    let yf = |m: isize| y_ext[(m + G as isize) as usize];
    let inv_yeta_b: Vec<f64> = (0..ny)
        .map(|j| 1.0 / ops::d1_at(yf, j, ny, End::Boundary, End::Boundary))
        .collect();
    let inv_yeta_i: Vec<f64> = (0..ny)
        .map(|j| 1.0 / ops::d1_at(yf, j, ny, lo_i, hi_i))
        .collect();
    (inv_yeta_b, inv_yeta_i)
}

/// The block's wall points: the rows and columns on wall edges, with the
/// mouth corners; none on a top row shared with the block above.
fn wall_points(
    nx: usize,
    ny: usize,
    bot: Cols,
    top: Cols,
    edges: Edges,
    top_row_shared: bool,
) -> Vec<WallPoint> {
    let in_range = |r: Cols, i: usize| r.is_some_and(|(a, b)| i >= a && i < b);
    let mut walls = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            // Interface columns' corner points (first and last column of
            // a range that meets a wall) stay walls: the mouth corners.
            let bot_wall = j == 0
                && edges.bottom == EdgeKind::Wall
                && (!in_range(bot, i)
                    || bot.is_some_and(|(a, b)| (i == a && a > 0) || (i + 1 == b && b < nx)));
            let top_wall = j == ny - 1 && edges.top == EdgeKind::Wall && !in_range(top, i);
            let horizontal = bot_wall || top_wall;
            let vertical = (i == 0 && edges.left == EdgeKind::Wall)
                || (i == nx - 1 && edges.right == EdgeKind::Wall);
            if (horizontal || vertical) && !(top_row_shared && j == ny - 1) {
                walls.push(WallPoint {
                    idx: (j + G) * nx + i,
                    horizontal,
                    vertical,
                });
            }
        }
    }
    walls
}

impl Block {
    /// `y_ext` holds the y coordinates of rows -G..ny+G (ghost coordinates
    /// from the neighbour at interfaces; anything monotone elsewhere).
    pub fn new(
        name: &'static str,
        x: Vec<f64>,
        y_ext: &[f64],
        bot: Cols,
        top: Cols,
        edges: Edges,
        top_row_shared: bool,
    ) -> Block {
        let nx = x.len();
        let ny = y_ext.len() - 2 * G;
        let y = y_ext[G..G + ny].to_vec();
        let inv_xxi = inv_x_metric(&x);
        let (inv_yeta_b, inv_yeta_i) = inv_y_metrics(y_ext, ny, bot, top);
        let n = nx * (ny + 2 * G);
        let z = || vec![0.0; n];
        let z4 = || [z(), z(), z(), z()];
        let walls = wall_points(nx, ny, bot, top, edges, top_row_shared);
        Block {
            name,
            nx,
            ny,
            x,
            y,
            inv_xxi,
            inv_yeta_b,
            inv_yeta_i,
            bot,
            top,
            edges,
            top_row_shared,
            walls,
            q: z4(),
            q0: z4(),
            acc: z4(),
            k: z4(),
            qn: z4(),
            fy: [Vec::new(), z(), z(), z()],
            target: z4(),
            sigma: z(),
            act: z(),
            sponge_runs: vec![Vec::new(); ny],
            act_runs: vec![Vec::new(); ny],
        }
    }

    /// Recomputes `sponge_runs` and `act_runs` from `sigma` and `act`
    /// (after either is set).
    pub fn set_runs(&mut self) {
        let nx = self.nx;
        let runs = |f: &Field, j: usize, keep: fn(f64) -> bool| {
            let row = &f[(j + G) * nx..(j + G + 1) * nx];
            let mut out = Vec::new();
            let mut i = 0;
            while i < nx {
                if keep(row[i]) {
                    let a = i;
                    while i < nx && keep(row[i]) {
                        i += 1;
                    }
                    out.push((a, i));
                } else {
                    i += 1;
                }
            }
            out
        };
        self.sponge_runs = (0..self.ny)
            .map(|j| runs(&self.sigma, j, |s| s > 0.0))
            .collect();
        self.act_runs = (0..self.ny)
            .map(|j| runs(&self.act, j, |g| g > 1e-14))
            .collect();
    }

    /// Flat index of owned point (i, j); j may be a ghost row (-G..ny+G).
    #[inline]
    pub fn idx(&self, i: usize, j: isize) -> usize {
        ((j + G as isize) as usize) * self.nx + i
    }

    /// Rows whose values this block owns (computes and reports).
    pub fn owned_rows(&self) -> usize {
        if self.top_row_shared {
            self.ny - 1
        } else {
            self.ny
        }
    }

    pub fn points(&self) -> usize {
        self.nx * self.owned_rows()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs of a row with a sponge at both ends and none in the middle,
    /// one covering the whole row, and none; ghost rows are ignored.
    #[test]
    fn runs_split_rows_where_the_profile_vanishes() {
        let far = Edges {
            left: EdgeKind::Far,
            right: EdgeKind::Far,
            bottom: EdgeKind::Wall,
            top: EdgeKind::Far,
        };
        let x: Vec<f64> = (0..16).map(|i| i as f64).collect();
        let y: Vec<f64> = (0..12 + 2 * G).map(|j| j as f64).collect();
        let mut b = Block::new("t", x, &y, None, None, far, false);
        let nx = b.nx;
        let row = |j: usize| (j + G) * nx;
        b.sigma.fill(1.0); // ghost rows too: they must not count
        b.sigma[row(0)..row(0) + nx].fill(0.0);
        for i in [0, 1, 2, 13, 15] {
            b.sigma[row(0) + i] = 0.5;
        }
        b.sigma[row(2)..row(12)].fill(0.0);
        b.act[row(1) + 7] = 1.0;
        b.act[row(1) + 8] = 1e-15;
        b.set_runs();
        let mut want = vec![vec![]; 12];
        want[0] = vec![(0, 3), (13, 14), (15, 16)];
        want[1] = vec![(0, 16)];
        assert_eq!(b.sponge_runs, want);
        let mut want = vec![vec![]; 12];
        want[1] = vec![(7, 8)];
        assert_eq!(b.act_runs, want);
    }
}
