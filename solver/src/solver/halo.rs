//! The halo exchange between blocks: each interface's rows of the state
//! (G deep) and of the y-fluxes (3 deep) are copied into the neighbour's
//! ghost rows, so that the centred stencils run across the interface.

use super::Solver;
use crate::block::Block;
use crate::ops::G;

/// The interface between the top of block `lower` and the bottom of block
/// `upper`: lower column c is upper column col0 + c; the lower block's top
/// row is the upper block's bottom row.
#[derive(Debug, Clone, Copy)]
pub(super) struct Iface {
    pub(super) lower: usize,
    pub(super) upper: usize,
    pub(super) col0: usize,
    pub(super) ncols: usize,
}

impl Solver {
    pub(super) fn exchange_q(&mut self) {
        for f in self.ifaces.clone() {
            let (lo, up) = pair(&mut self.blocks, f.lower, f.upper);
            for c in 0..4 {
                copy_to_upper(&lo.q[c], lo.nx, &mut up.q[c], up.nx, f, lo.ny, G);
                copy_to_lower(&up.q[c], up.nx, &mut lo.q[c], lo.nx, f, lo.ny, G);
            }
        }
    }

    pub(super) fn exchange_fy(&mut self) {
        for f in self.ifaces.clone() {
            let (lo, up) = pair(&mut self.blocks, f.lower, f.upper);
            // fy[0] is unused (the divergence reads rho v from q).
            for c in 1..4 {
                copy_to_upper(&lo.fy[c], lo.nx, &mut up.fy[c], up.nx, f, lo.ny, 3);
                copy_to_lower(&up.fy[c], up.nx, &mut lo.fy[c], lo.nx, f, lo.ny, 3);
            }
        }
    }
}

/// The owned rows of `b` whose y-fluxes `exchange_fy` copies into a
/// neighbour's ghost rows: rows 0..3 under a bottom interface, ny-4..ny-1
/// under a top one (the sources of `copy_to_lower` and `copy_to_upper` at
/// depth 3).
pub(super) fn fy_source_rows(b: &Block) -> Vec<usize> {
    let mut rows = Vec::new();
    if b.bot.is_some() {
        rows.extend(0..3);
    }
    if b.top.is_some() {
        rows.extend(b.ny - 4..b.ny - 1);
    }
    rows
}

fn pair(blocks: &mut [Block], lower: usize, upper: usize) -> (&mut Block, &mut Block) {
    if lower < upper {
        let (a, b) = blocks.split_at_mut(upper);
        (&mut a[lower], &mut b[0])
    } else {
        let (a, b) = blocks.split_at_mut(lower);
        (&mut b[0], &mut a[upper])
    }
}

/// Copies interface rows up: lower rows ny_l-1-m -> upper rows -m
/// (m = 1..=depth), the upper block's ghost rows under the interface.
fn copy_to_upper(
    src: &[f64],
    snx: usize,
    dst: &mut [f64],
    dnx: usize,
    f: Iface,
    ny_l: usize,
    depth: usize,
) {
    for m in 1..=depth {
        let sr = (G + ny_l - 1 - m) * snx;
        let dr = (G - m) * dnx + f.col0;
        dst[dr..dr + f.ncols].copy_from_slice(&src[sr..sr + f.ncols]);
    }
}

/// Copies interface rows down: upper rows m -> lower rows ny_l-1+m
/// (m = 0..depth), the lower block's shared top row and the ghost rows
/// above it.
fn copy_to_lower(
    src: &[f64],
    snx: usize,
    dst: &mut [f64],
    dnx: usize,
    f: Iface,
    ny_l: usize,
    depth: usize,
) {
    for m in 0..depth {
        let sr = (G + m) * snx + f.col0;
        let dr = (G + ny_l - 1 + m) * dnx;
        dst[dr..dr + f.ncols].copy_from_slice(&src[sr..sr + f.ncols]);
    }
}
