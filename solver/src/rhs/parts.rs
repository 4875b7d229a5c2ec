//! How `fluxes_and_divergence` cuts the blocks' owned rows into parts, and
//! which thread takes which (`schedule`).

use std::ops::Range;

/// Fewest owned rows in a part of `fluxes_and_divergence` cut from a block
/// (a whole block may have fewer): each part computes the flux rows beyond
/// its ends again, 3 at each cut end.
pub const MIN_PART_ROWS: usize = 16;

/// Owned rows `rows` of block `block`: one part of `fluxes_and_divergence`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Part {
    pub block: usize,
    pub rows: Range<usize>,
}

/// The parts of `fluxes_and_divergence` in `threads` bins of about equal
/// points, one bin per thread; `sizes` are the blocks' (nx, ny). The blocks,
/// largest first, are laid end to end and cut where a bin's share ends, so a
/// bin may end one block and begin the next. Parts of one block per thread
/// left the thread that took the small cavity block with more than its
/// share: 11% more on the paper grid, 17% on the default one.
pub fn schedule(sizes: &[(usize, usize)], threads: usize) -> Vec<Vec<Part>> {
    let t = threads.max(1);
    let total: usize = sizes.iter().map(|&(nx, ny)| nx * ny).sum();
    let mut order: Vec<usize> = (0..sizes.len()).collect();
    order.sort_by_key(|&i| std::cmp::Reverse(sizes[i].0 * sizes[i].1));
    let mut bins = vec![Vec::new(); t];
    let (mut bin, mut done) = (0, 0);
    for block in order {
        let (nx, ny) = sizes[block];
        let mut j = 0;
        while j < ny {
            let last = bin + 1 == t;
            let share = total * (bin + 1) / t;
            let left = ny - j;
            let want = if last {
                left
            } else {
                (share.saturating_sub(done) + nx / 2) / nx
            };
            let mut rows = if last || want >= left {
                left
            } else if want >= MIN_PART_ROWS {
                want
            } else if bins[bin].is_empty() {
                MIN_PART_ROWS.min(left)
            } else {
                // Too little of this bin's share left to cut a part.
                bin += 1;
                continue;
            };
            if left - rows < MIN_PART_ROWS {
                // A remainder too small to be a part: this part takes it,
                // or leaves the least part, whichever is nearer the share.
                let short = left.saturating_sub(MIN_PART_ROWS);
                rows = if short >= MIN_PART_ROWS && rows - short < left - rows {
                    short
                } else {
                    left
                };
            }
            bins[bin].push(Part {
                block,
                rows: j..j + rows,
            });
            j += rows;
            done += rows * nx;
            if !last && (j < ny || done >= share) {
                bin += 1;
            }
        }
    }
    bins
}

/// How far the fullest bin of `bins` is over an equal share of the points
/// of blocks `sizes` (0.1: 10% over): the threads wait for that bin, so
/// the pass takes (1 + balance) times its ideal time.
pub fn balance(sizes: &[(usize, usize)], bins: &[Vec<Part>]) -> f64 {
    let total: usize = sizes.iter().map(|&(nx, ny)| nx * ny).sum();
    let worst = bins
        .iter()
        .map(|bin| {
            bin.iter()
                .map(|p| p.rows.len() * sizes[p.block].0)
                .sum::<usize>()
        })
        .max()
        .unwrap_or(0);
    worst as f64 * bins.len().max(1) as f64 / total.max(1) as f64 - 1.0
}

/// Every block in parts of `rows` owned rows (the last part of a block
/// fewer), each part a bin of its own: for tests, which compare the bits
/// of different cuts.
pub fn uniform_schedule(sizes: &[(usize, usize)], rows: usize) -> Vec<Vec<Part>> {
    let rows = rows.max(1);
    sizes
        .iter()
        .enumerate()
        .flat_map(|(block, &(_, ny))| {
            (0..ny).step_by(rows).map(move |j| {
                vec![Part {
                    block,
                    rows: j..(j + rows).min(ny),
                }]
            })
        })
        .collect()
}

/// The parts of block `block` (of `ny` owned rows) in `bins`, as (bin,
/// rows) in row order. Panics unless they tile the rows once, the pass's
/// precondition.
pub(super) fn block_cuts(
    bins: &[Vec<Part>],
    block: usize,
    ny: usize,
) -> Vec<(usize, Range<usize>)> {
    let mut cuts: Vec<(usize, Range<usize>)> = bins
        .iter()
        .enumerate()
        .flat_map(|(n, bin)| {
            bin.iter()
                .filter(move |p| p.block == block)
                .map(move |p| (n, p.rows.clone()))
        })
        .collect();
    cuts.sort_by_key(|(_, r)| r.start);
    let mut end = 0;
    for (_, r) in &cuts {
        assert!(
            r.start == end && r.end > r.start,
            "the parts of block {block} do not tile its {ny} rows: {cuts:?}"
        );
        end = r.end;
    }
    assert!(
        end == ny,
        "the parts of block {block} end at row {end} of {ny}"
    );
    cuts
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every block's rows tiled once (`block_cuts` panics otherwise), in
    /// parts of at least `min_rows` rows unless a part is its whole block;
    /// returns the bins' points.
    fn check(sizes: &[(usize, usize)], bins: &[Vec<Part>], min_rows: usize) -> Vec<usize> {
        for (block, &(_, ny)) in sizes.iter().enumerate() {
            for (_, r) in block_cuts(bins, block, ny) {
                assert!(r.len() >= min_rows.min(ny), "{sizes:?} {bins:?}");
            }
        }
        bins.iter()
            .map(|bin| bin.iter().map(|p| p.rows.len() * sizes[p.block].0).sum())
            .collect()
    }

    /// The cases' grids (upper block, cavity block: `cavity check`) and
    /// their thread counts: the largest bin within a few rows of the mean.
    #[test]
    fn bins_hold_equal_shares_of_the_points() {
        let grids = [
            [(200, 96), (80, 48)],    // default
            [(320, 144), (128, 64)],  // medium
            [(1008, 384), (240, 96)], // paper
        ];
        for sizes in grids {
            let total: usize = sizes.iter().map(|&(nx, ny)| nx * ny).sum();
            for t in 1..=4 {
                let bins = schedule(&sizes, t);
                assert_eq!(bins.len(), t);
                let points = check(&sizes, &bins, MIN_PART_ROWS);
                let worst = *points.iter().max().unwrap() as f64;
                let mean = total as f64 / t as f64;
                // Cuts fall on whole rows of at least MIN_PART_ROWS: measured
                // worst 1.6% over the mean (default grid, 3 threads), 0.7% on
                // 2. The default grid on 4 threads is 22% over: its 96-row
                // upper block cannot leave 10 rows to go with the cavity
                // block, which is never cut. (One part per block and thread,
                // as before, was 5.6% / 15% / 17% over on the paper / medium
                // / default grids on 2 threads.)
                let bound = if sizes[0].1 == 96 && t == 4 {
                    1.23
                } else {
                    1.02
                };
                assert!(worst <= mean * bound, "{sizes:?}, {t} threads: {points:?}");
            }
        }
        // The paper grid on 2 threads: the upper block cut at row 203, the
        // cavity block whole with the shorter half.
        let bins = schedule(&[(1008, 384), (240, 96)], 2);
        assert_eq!(
            bins,
            vec![
                vec![Part {
                    block: 0,
                    rows: 0..203
                }],
                vec![
                    Part {
                        block: 0,
                        rows: 203..384
                    },
                    Part {
                        block: 1,
                        rows: 0..96
                    }
                ],
            ]
        );
    }

    /// The balance of the schedule on many-core nodes, from the schedule
    /// alone (docs/performance.md's table): whole-row parts of at least
    /// MIN_PART_ROWS rows keep every thread within 5% of its share up to 3
    /// threads on the default grid, 4 on the medium and 10 on the paper
    /// grid; beyond, the parts run out (the paper's 384-row upper block
    /// makes at most 24 parts) and the fullest bin holds one part of 16
    /// rows. The bounds are the measured balances (rounded up to 0.1%), so
    /// the table cannot silently change.
    #[test]
    fn balance_on_many_threads() {
        // (grid, its two blocks' (rows, columns), the bound at each count).
        type Grid<'a> = (&'a str, [(usize, usize); 2], [f64; 6]);
        let grids: [Grid; 3] = [
            (
                "default",
                [(200, 96), (80, 48)],
                [0.223, 0.112, 1.223, 3.445, 7.889, 16.778],
            ),
            (
                "medium",
                [(320, 144), (128, 64)],
                [0.015, 0.209, 0.510, 2.020, 5.038, 11.076],
            ),
            (
                "paper",
                [(1008, 384), (240, 96)],
                [0.004, 0.004, 0.102, 0.259, 1.518, 4.035],
            ),
        ];
        for (name, sizes, bounds) in grids {
            let mut row = Vec::new();
            for (t, bound) in [4, 8, 16, 32, 64, 128].into_iter().zip(bounds) {
                let bins = schedule(&sizes, t);
                check(&sizes, &bins, MIN_PART_ROWS);
                let b = balance(&sizes, &bins);
                row.push(format!("{t}: {:+.1}%", 100.0 * b));
                assert!(b <= bound, "{name} grid, {t} threads: {b:.4} over {bound}");
                assert!(
                    b >= bound - 0.002,
                    "{name} grid, {t} threads: {b:.4}, better than {bound}: update the table"
                );
            }
            eprintln!("{name}: {}", row.join(", "));
        }
        let most_within = |sizes: &[(usize, usize)]| {
            (1..=128)
                .take_while(|&t| balance(sizes, &schedule(sizes, t)) <= 0.05)
                .last()
                .unwrap()
        };
        assert_eq!(most_within(&[(200, 96), (80, 48)]), 3);
        assert_eq!(most_within(&[(320, 144), (128, 64)]), 4);
        assert_eq!(most_within(&[(1008, 384), (240, 96)]), 10);
    }

    /// Odd shapes: tiny blocks, more threads than rows, a small block
    /// first, one block; one thread keeps every block whole.
    #[test]
    fn any_grid_is_tiled() {
        let grids: [&[(usize, usize)]; 5] = [
            &[(10, 3), (4, 2)],
            &[(8, 40), (300, 200)],
            &[(50, 1000)],
            &[(7, 33), (7, 33), (7, 65)],
            &[(1, 1)],
        ];
        for sizes in grids {
            for t in [1, 2, 3, 5, 16, 64] {
                check(sizes, &schedule(sizes, t), MIN_PART_ROWS);
            }
            let one = schedule(sizes, 1);
            assert_eq!(one.len(), 1);
            assert_eq!(one[0].len(), sizes.len());
            for rows in [1, 5, 1000] {
                check(sizes, &uniform_schedule(sizes, rows), 1)
                    .iter()
                    .for_each(|&p| assert!(p > 0));
            }
        }
    }
}
