//! The per-thread rings of rows that `fluxes_and_divergence` sweeps with:
//! the primitives of the rows the y-stencils read (`PrimRing`) and the
//! y-fluxes and x-flux derivatives of the part's rows (`FluxRing`), so
//! that neither goes to memory as a whole field.

use super::primitives_rows;
use crate::block::Field;
use crate::ops::{self, G};

/// Slots of the per-thread ring of primitive rows: the rows live at once
/// span at most 17 (j = 0 of a block with ny = 12..14 holds rows -3..13
/// for its flux rows 0..8), so a row is computed once per pass.
const PRIM_RING: usize = 18;

/// Values per point of a `PrimRing`'s buffer.
pub(super) const PRIM_SCRATCH: usize = 4 * PRIM_RING;

/// A ring of rows of the primitives u, v, T, p (rows -3..ny+2: the
/// centred y-stencils at interfaces read 3 ghost rows), each computed from
/// q when first asked for. They never go to memory as whole fields.
pub(super) struct PrimRing<'s> {
    nx: usize,
    buf: &'s mut [f64],
    held: [isize; PRIM_RING],
}

impl<'s> PrimRing<'s> {
    pub(super) fn new(nx: usize, buf: &'s mut [f64]) -> Self {
        PrimRing {
            nx,
            buf: &mut buf[..PRIM_SCRATCH * nx],
            held: [isize::MIN; PRIM_RING],
        }
    }

    fn slot(r: isize) -> usize {
        (r + 3) as usize % PRIM_RING
    }

    /// Row r's primitives, computed unless held.
    fn ensure(&mut self, q: &[Field; 4], gamma: f64, r: isize) {
        let s = Self::slot(r);
        if self.held[s] == r {
            return;
        }
        let nx = self.nx;
        let o = (r + G as isize) as usize * nx;
        let mut rows = self.buf[4 * s * nx..4 * (s + 1) * nx].chunks_exact_mut(nx);
        let [u, v, t, p] = std::array::from_fn(|_| rows.next().expect("4 rows"));
        primitives_rows(gamma, q.each_ref().map(|f| &f[o..o + nx]), u, v, t, p);
        self.held[s] = r;
    }

    /// The primitives that flux row j reads: rows `y_rows(j)`.
    pub(super) fn ensure_for(&mut self, q: &[Field; 4], gamma: f64, j: usize, ny: usize) {
        let (lo, hi) = ops::y_rows(j, ny);
        for r in lo..=hi {
            self.ensure(q, gamma, r);
        }
    }

    /// Component c (u, v, T, p) of row r, which must be held.
    pub(super) fn get(&self, c: usize, r: isize) -> &[f64] {
        let s = Self::slot(r);
        assert_eq!(self.held[s], r, "primitive ring: row {r} not held");
        let o = (4 * s + c) * self.nx;
        &self.buf[o..o + self.nx]
    }
}

/// Slots of the per-thread rings of flux rows in `fluxes_and_divergence`:
/// at most `y_rows`' span of computed rows is live at once (9 rows from
/// ny = 12 on, ny below), and the x-flux derivatives of a row wait at most
/// as long.
const RING: usize = 12;

/// A per-thread ring of flux rows: per slot the y-fluxes G_1..3 and the
/// x-flux derivatives D_xi F_0..3 of one owned row.
pub(super) struct FluxRing<'s> {
    nx: usize,
    g: &'s mut [f64],
    d: &'s mut [f64],
    held: [usize; RING],
}

/// Values per point of a `FluxRing`'s buffer.
pub(super) const FLUX_RING_SCRATCH: usize = 7 * RING;

impl<'s> FluxRing<'s> {
    pub(super) fn new(nx: usize, buf: &'s mut [f64]) -> Self {
        let (g, d) = buf[..FLUX_RING_SCRATCH * nx].split_at_mut(3 * RING * nx);
        FluxRing {
            nx,
            g,
            d,
            held: [usize::MAX; RING],
        }
    }

    /// `N` consecutive rows of `buf` from row `first`.
    fn rows<const N: usize>(buf: &mut [f64], nx: usize, first: usize) -> [&mut [f64]; N] {
        let mut it = buf[first * nx..(first + N) * nx].chunks_exact_mut(nx);
        std::array::from_fn(|_| it.next().expect("ring slot"))
    }

    /// Row r's slots, to compute it into: G_1..3 and, with `dxf`, the
    /// x-flux derivatives. Marks r held.
    #[allow(clippy::type_complexity)]
    pub(super) fn slots(
        &mut self,
        r: usize,
        dxf: bool,
    ) -> ([&mut [f64]; 3], Option<[&mut [f64]; 4]>) {
        let s = r % RING;
        self.held[s] = r;
        let g = Self::rows::<3>(self.g, self.nx, 3 * s);
        let d = dxf.then(|| Self::rows::<4>(self.d, self.nx, 4 * s));
        (g, d)
    }

    /// Row j's x-flux derivatives (to finish into dq/dt in place) and the
    /// ring's y-fluxes to read.
    pub(super) fn dxf_and_g(&mut self, j: usize) -> ([&mut [f64]; 4], FluxRingG<'_>) {
        assert_eq!(self.held[j % RING], j, "flux ring: row {j} not held");
        let d = Self::rows::<4>(self.d, self.nx, 4 * (j % RING));
        let g = FluxRingG {
            nx: self.nx,
            g: self.g,
            held: &self.held,
        };
        (d, g)
    }
}

/// The y-fluxes held in a `FluxRing`.
pub(super) struct FluxRingG<'a> {
    nx: usize,
    g: &'a [f64],
    held: &'a [usize; RING],
}

impl<'a> FluxRingG<'a> {
    /// G_c (c = 1..3) of owned row r, which must be held.
    pub(super) fn row(&self, c: usize, r: usize) -> &'a [f64] {
        let s = r % RING;
        assert_eq!(self.held[s], r, "flux ring: row {r} not held");
        let o = (3 * s + c - 1) * self.nx;
        &self.g[o..o + self.nx]
    }
}
