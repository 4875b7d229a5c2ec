//! The time integrator, which owns the scheme: the classical RK4 method in
//! the low-storage form the fused pass applies (`RK4`, `RkStage`), the
//! update of one row each stage makes (`RkStage::update_row`, handed to
//! `rhs::fluxes_and_divergence`, which applies it to each row of dq/dt as
//! it finishes it, as PyFR's steppers hand their fused kernels to the
//! right-hand side), and which state each stage starts from: stage 0 from
//! q, the others from q0, the step's start state, which stage 0 makes of q
//! by a swap of buffers (`stage`).
//!
//! Each stage exchanges halos, computes the primitives and fluxes,
//! exchanges the y-fluxes, then takes the divergence, boundary conditions
//! and the stage's update; a step is four stages, then the filter and the
//! wall conditions on the state.

use rayon::prelude::*;

use super::{Solver, SolverError, filter, halo};
use crate::bc;
use crate::ops::G;
use crate::rhs;
use crate::simd::{madd, simd_dispatch};

/// The classical RK4 tableau, per stage s: b_s, the weight of its dq/dt in
/// the step's increment, and c_{s+1}, the fraction of dt from q0 to the
/// next stage's state (for the last stage, 1: the step's end).
const RK4: [(f64, f64); 4] = [
    (1.0 / 6.0, 0.5),
    (1.0 / 3.0, 0.5),
    (1.0 / 3.0, 1.0),
    (1.0 / 6.0, 1.0),
];

/// Which update a stage makes: the first starts the increment from q (the
/// step's start state before it becomes q0), the middle ones add to it,
/// the last ends the step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    First,
    Middle,
    Last,
}

/// One RK4 stage's update, which the fused pass applies to each finished
/// row (`update_row`).
#[derive(Debug, Clone, Copy)]
pub struct RkStage {
    phase: Phase,
    /// b_s: weight of this stage's k in the accumulated increment.
    w_acc: f64,
    /// c_{s+1} dt: step from q0 to the next stage's state.
    w_q: f64,
}

impl RkStage {
    /// Stage `s` (0..4) of a step of `dt`.
    fn of(s: usize, dt: f64) -> Self {
        let (b, c) = RK4[s];
        RkStage {
            phase: match s {
                0 => Phase::First,
                3 => Phase::Last,
                _ => Phase::Middle,
            },
            w_acc: b,
            // 1.0 * dt is dt exactly.
            w_q: c * dt,
        }
    }

    /// This stage's update of one row of one component (`StageRow`).
    pub fn update_row(&self, row: StageRow<'_>) {
        rk_row(*self, row)
    }
}

/// One row of one component for `RkStage::update_row`: the stage's state
/// q, its dq/dt k, the step's start state q0; the accumulated increment
/// and the next stage's state, written.
pub struct StageRow<'a> {
    pub q: &'a [f64],
    pub k: &'a [f64],
    pub q0: &'a [f64],
    pub acc: &'a mut [f64],
    pub qn: &'a mut [f64],
}

simd_dispatch! {
    /// One RK4 stage on one row of one component: the first stage starts
    /// from q, the others from q0.
    fn rk_row = rk_row_imp(rk: RkStage, row: StageRow<'_>)
}

#[inline(always)]
fn rk_row_imp<const FMA: bool>(rk: RkStage, row: StageRow<'_>) {
    let StageRow { q, k, q0, acc, qn } = row;
    let m = q.len();
    let (k, q0, acc, qn) = (&k[..m], &q0[..m], &mut acc[..m], &mut qn[..m]);
    let RkStage { phase, w_acc, w_q } = rk;
    match phase {
        Phase::First => {
            for i in 0..m {
                acc[i] = w_acc * k[i];
                qn[i] = madd::<FMA>(w_q, k[i], q[i]);
            }
        }
        Phase::Middle => {
            for i in 0..m {
                acc[i] = madd::<FMA>(w_acc, k[i], acc[i]);
                qn[i] = madd::<FMA>(w_q, k[i], q0[i]);
            }
        }
        Phase::Last => {
            for i in 0..m {
                qn[i] = madd::<FMA>(w_q, madd::<FMA>(w_acc, k[i], acc[i]), q0[i]);
            }
        }
    }
}

impl Solver {
    /// Evaluates the right-hand side of the current state into each block's
    /// `k` (public for the manufactured-solution test and the benchmark).
    pub fn eval_rhs(&mut self) {
        self.stage(None);
    }

    /// The right-hand side into `k` and, with `rk`, that RK stage's update
    /// (the new state replaces q). Each phase runs both blocks in one
    /// parallel region: every region's fork and join costs the second
    /// thread a wake-up, which on the default grid was a tenth of a stage.
    fn stage(&mut self, rk: Option<RkStage>) {
        self.exchange_q();
        let gas = self.gas;
        self.blocks.par_iter_mut().for_each(|b| {
            rhs::edge_fluxes(b, &gas, &halo::fy_source_rows(b));
        });
        self.exchange_fy();
        let first = rk.is_some_and(|rk| rk.phase == Phase::First);
        if first {
            for b in &mut self.blocks {
                // q's ghost rows into the other two state buffers, which
                // take turns as q (next stages, filter).
                let own = G * b.nx..(G + b.ny) * b.nx;
                for c in 0..4 {
                    let q = &b.q[c];
                    for d in [&mut b.q0[c], &mut b.qn[c]] {
                        d[..own.start].copy_from_slice(&q[..own.start]);
                        d[own.end..].copy_from_slice(&q[own.end..]);
                    }
                }
            }
        }
        let bins = self.bins();
        rhs::fluxes_and_divergence(&mut self.blocks, self.a, &gas, rk, &bins);
        if rk.is_some() {
            for b in &mut self.blocks {
                if first {
                    // The step's start state is q itself (stage 0 reads q
                    // where the others read q0): it becomes q0 without a
                    // copy, and q0's old buffer the spare.
                    std::mem::swap(&mut b.q0, &mut b.q);
                }
                std::mem::swap(&mut b.q, &mut b.qn);
            }
        }
    }

    /// The fused pass's parts for the current thread pool (`rhs::schedule`),
    /// or uniform ones with the tests' `part_rows`.
    fn bins(&self) -> Vec<Vec<rhs::Part>> {
        let sizes: Vec<(usize, usize)> = self.blocks.iter().map(|b| (b.nx, b.ny)).collect();
        match self.part_rows {
            Some(rows) => rhs::uniform_schedule(&sizes, rows),
            None => rhs::schedule(&sizes, rayon::current_num_threads()),
        }
    }

    /// One solver step: the four RK4 stages, then the filter; checks for
    /// blow-up every `output.check_every` steps.
    pub fn advance_step(&mut self) -> Result<(), SolverError> {
        let dt = self.dt;
        for s in 0..RK4.len() {
            self.stage(Some(RkStage::of(s, dt)));
        }
        let eps = self.case.numerics.filter;
        if eps > 0.0 {
            self.exchange_q();
            let gas = self.gas;
            self.blocks.par_iter_mut().for_each(|b| {
                filter::filter_block(b, eps);
                bc::walls_state(b, &gas);
            });
        }
        self.exchange_q();
        self.time += dt;
        self.step += 1;
        if self
            .step
            .is_multiple_of(self.case.output.check_every as u64)
        {
            self.check()?;
        }
        Ok(())
    }
}
