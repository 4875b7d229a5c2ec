//! The 8th-order filter of `ops` applied to a block's state after each step.

use rayon::prelude::*;

use crate::block::{Block, Field};
use crate::ops::{self, End, G};
use crate::rhs;
use crate::simd::{self, madd};

/// Rows `own` of a field in parallel tasks of `rhs::ROWS` rows.
fn row_tasks(
    f: &mut Field,
    own: std::ops::Range<usize>,
    nx: usize,
) -> rayon::slice::ChunksMut<'_, f64> {
    f[own].par_chunks_mut(rhs::ROWS * nx)
}

/// The filter of `ops` in x and y (from the same state) of the owned rows
/// of q, into q0 (then swapped into q). One pass over rows does all four
/// variables; rows and columns away from physical ends take the plain
/// 9-point stencil (vectorized), the others `ops::filter_at`.
pub(super) fn filter_block(b: &mut Block, eps: f64) {
    let (nx, ny) = (b.nx, b.ny);
    let (bot, top) = (b.bot, b.top);
    let own = G * nx..(G + ny) * nx;
    let [o0, o1, o2, o3] = &mut b.q0;
    let q = &b.q;
    let tasks = |f| row_tasks(f, own.clone(), nx);
    tasks(o0)
        .zip(tasks(o1))
        .zip(tasks(o2))
        .zip(tasks(o3))
        .enumerate()
        .for_each(|(task, (((o0, o1), o2), o3))| {
            filter_task(q, [o0, o1, o2, o3], task, nx, ny, bot, top, eps)
        });
    // q0 now holds the filtered owned rows and (from stage 0) q's ghost
    // rows; it becomes the state and q the next step's scratch.
    std::mem::swap(&mut b.q, &mut b.q0);
}

/// The 8th undivided difference sum_t C8[t] w(t) of 9 points. Without FMA
/// term by term from 0 (the reference bits); with it, the symmetric pairs
/// first (4 sums, 4 fused products and one product, not 9 and 9).
#[inline(always)]
fn d8<const FMA: bool>(w: impl Fn(usize) -> f64) -> f64 {
    if FMA {
        let s = madd::<FMA>(-56.0, w(3) + w(5), 70.0 * w(4));
        let s = madd::<FMA>(28.0, w(2) + w(6), s);
        let s = madd::<FMA>(-8.0, w(1) + w(7), s);
        (w(0) + w(8)) + s
    } else {
        let mut s = 0.0;
        for (t, ct) in C8.iter().enumerate() {
            s += ct * w(t);
        }
        s
    }
}

const C8: [f64; 9] = [1.0, -8.0, 28.0, -56.0, 70.0, -56.0, 28.0, -8.0, 1.0];

simd::simd_dispatch! {
    /// The filter of one task's rows (`rhs::ROWS` from row task * ROWS)
    /// of the four components of q into `outs`.
    #[allow(clippy::too_many_arguments)]
    fn filter_task = filter_task_imp(
        q: &[Field; 4],
        outs: [&mut [f64]; 4],
        task: usize,
        nx: usize,
        ny: usize,
        bot: ops::Cols,
        top: ops::Cols,
        eps: f64,
    )
}

// long: the filter kernel, inlined into each SIMD instance of
// `filter_task`: the arguments are what the dispatch passes through, and
// the per-row loops over the four components are its hot inner loops.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn filter_task_imp<const FMA: bool>(
    q: &[Field; 4],
    mut outs: [&mut [f64]; 4],
    task: usize,
    nx: usize,
    ny: usize,
    bot: ops::Cols,
    top: ops::Cols,
    eps: f64,
) {
    let in_range = |r: ops::Cols, i: usize| r.is_some_and(|(a, c)| i >= a && i < c);
    let s8 = -eps / 256.0;
    {
        {
            for jl in 0..outs[0].len() / nx {
                let j = task * rhs::ROWS + jl;
                let row = |r: isize| (r + G as isize) as usize * nx;
                let rj = row(j as isize);
                // Rows far from both ends in y for every column.
                let y_plain = j >= 6 && j + 7 <= ny;
                for (c, out) in outs.iter_mut().enumerate() {
                    let q = &q[c];
                    let o = &mut out[jl * nx..(jl + 1) * nx];
                    let qr = &q[rj..rj + nx];
                    for i in (0..6).chain(nx - 6..nx) {
                        o[i] = qr[i]
                            + ops::filter_at(
                                |m| qr[m as usize],
                                i,
                                nx,
                                End::Boundary,
                                End::Boundary,
                                eps,
                            );
                    }
                    {
                        let m = nx - 12;
                        let w: [&[f64]; 9] = ops::slices(|t| &qr[2 + t..2 + t + m]);
                        let (oi, qi) = (&mut o[6..6 + m], &qr[6..6 + m]);
                        for i in 0..m {
                            let s = d8::<FMA>(|t| w[t][i]);
                            oi[i] = madd::<FMA>(s8, s, qi[i]);
                        }
                    }
                    let j_i = j as isize;
                    if y_plain {
                        let w: [&[f64]; 9] = ops::slices(|t| {
                            let r = row(j_i + t as isize - 4);
                            &q[r..r + nx]
                        });
                        for i in 0..nx {
                            let s = d8::<FMA>(|t| w[t][i]);
                            o[i] = madd::<FMA>(s8, s, o[i]);
                        }
                        continue;
                    }
                    for i in 0..nx {
                        let lo = if in_range(bot, i) {
                            End::Ghost
                        } else {
                            End::Boundary
                        };
                        let hi = if in_range(top, i) {
                            End::Ghost
                        } else {
                            End::Boundary
                        };
                        if (lo == End::Ghost || j >= 6) && (hi == End::Ghost || j + 7 <= ny) {
                            let mut s = 0.0;
                            for (t, ct) in C8.iter().enumerate() {
                                s += ct * q[row(j_i + t as isize - 4) + i];
                            }
                            o[i] += s8 * s;
                        } else {
                            o[i] += ops::filter_at(|m| q[row(m) + i], j, ny, lo, hi, eps);
                        }
                    }
                }
            }
        }
    }
}
