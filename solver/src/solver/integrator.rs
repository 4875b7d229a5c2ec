//! The classical RK4 driver: each stage exchanges halos, computes the
//! primitives and fluxes, exchanges the y-fluxes, then takes the divergence,
//! boundary conditions and the stage's update; a step is four stages, then
//! the filter and the wall conditions on the state.

use rayon::prelude::*;

use super::{Solver, SolverError, filter, halo};
use crate::bc;
use crate::ops::G;
use crate::rhs;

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
    fn stage(&mut self, rk: Option<rhs::RkStage>) {
        self.exchange_q();
        let gas = self.gas;
        self.blocks.par_iter_mut().for_each(|b| {
            rhs::edge_fluxes(b, &gas, &halo::fy_source_rows(b));
        });
        self.exchange_fy();
        if rk.is_some_and(|rk| rk.stage == 0) {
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
        if let Some(rk) = rk {
            for b in &mut self.blocks {
                if rk.stage == 0 {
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

    /// One full RK4 step, then the filter; checks for blow-up every
    /// `output.check_every` steps.
    pub fn step(&mut self) -> Result<(), SolverError> {
        let dt = self.dt;
        for stage in 0..4 {
            let (w_acc, w_q) = match stage {
                0 => (1.0 / 6.0, 0.5 * dt),
                1 => (1.0 / 3.0, 0.5 * dt),
                2 => (1.0 / 3.0, dt),
                _ => (1.0 / 6.0, dt),
            };
            self.stage(Some(rhs::RkStage {
                stage,
                w_acc,
                w_q,
                dt,
            }));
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
