//! The solver benchmark (`cavity bench solver`).

use super::{Solver, SolverError};
use crate::case::Case;

/// Doubles held per grid point by the solver's blocks: state, RK start copy,
/// accumulator, stage derivative, next stage's state and sponge target of the
/// 4 conserved variables (24); the y-fluxes of rho u, rho v and rho E (3; the
/// continuity flux rho v is read from the state; only the interface rows are
/// written); sponge rate and actuator profile (2), on every row including the
/// ghost rows. The primitives, mu, the gradients and the fluxes live in
/// per-thread rings of rows. An estimate
/// from the layout (`cavity check`'s memory estimate, `cavity bench`'s
/// traffic model), not a measurement.
pub const DOUBLES_PER_POINT: usize = 29;

/// Doubles per grid point that one RK stage must move between memory and
/// the cores, at the least: it reads the state q and writes the next
/// stage's qn and the accumulator (12), and stages 1-3 read the RK start
/// state q0 (4 more; stage 0 reads q in its place), 15 on average; the
/// once-per-step filter reads q and writes its result (8 per step, 2 per
/// stage). Everything else a stage touches
/// lives in per-thread rings or only on a few rows (the sponge target, the
/// actuator profile, the interface fluxes). The traffic model of `cavity
/// bench` (a lower bound: a read-modify-write of acc moves it twice).
pub const STREAMED_PER_POINT_STAGE: usize = 17;

/// One benchmark measurement (see `bench`).
#[derive(Debug, Clone, Copy)]
pub struct BenchResult {
    /// Grid points (each shared point counted once).
    pub points: usize,
    /// Steps timed (4 RK stages each).
    pub steps: usize,
    pub ns_per_point_stage: f64,
}

/// Nanoseconds per grid point per RK stage of full steps (RHS, boundaries,
/// exchange, update and the once-per-step filter) on `threads` threads:
/// one warm-up step, then whole steps until at least `min_seconds` have
/// passed (at least `min_steps`).
pub fn bench(
    case: &Case,
    threads: usize,
    min_steps: usize,
    min_seconds: f64,
) -> Result<BenchResult, SolverError> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build()
        .expect("thread pool");
    pool.install(|| {
        let mut s = Solver::new(case)?;
        s.advance_step()?;
        let t0 = std::time::Instant::now();
        let mut steps = 0;
        while steps < min_steps.max(1) || t0.elapsed().as_secs_f64() < min_seconds {
            s.advance_step()?;
            steps += 1;
        }
        let ns = t0.elapsed().as_nanos() as f64;
        Ok(BenchResult {
            points: s.points(),
            steps,
            ns_per_point_stage: ns / (steps as f64 * 4.0 * s.points() as f64),
        })
    })
}

/// `bench` timing `stages` stages (rounded up to whole steps).
pub fn bench_rhs(case: &Case, threads: usize, stages: usize) -> Result<f64, SolverError> {
    Ok(bench(case, threads, stages.div_ceil(4).max(1), 0.0)?.ns_per_point_stage)
}
