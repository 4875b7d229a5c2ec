//! The time loop of the DNS: blocks, interface exchange, classical RK4, the
//! filter, probes and the blow-up guard. Each step reads as the method:
//! for each RK stage, exchange halos -> fluxes -> exchange y-fluxes ->
//! divergence -> boundary conditions -> update; then filter and walls.
//!
//! The `Solver` and its accessors live here; its set-up, halo exchange,
//! integrator, filter, probes, monitor, `Plant` adapter and benchmark each
//! in a submodule of its own.

mod bench;
mod filter;
mod halo;
mod integrator;
mod monitor;
mod plant;
mod probes;
mod setup;

pub use bench::{BenchResult, DOUBLES_PER_POINT, STREAMED_PER_POINT_STAGE, bench, bench_rhs};
pub use integrator::{RkStage, StageRow};

use crate::block::Block;
use crate::case::{Case, CaseError};
use crate::gas::Gas;
use halo::Iface;
use probes::ProbeLoc;

#[derive(Debug, thiserror::Error)]
pub enum SolverError {
    #[error(transparent)]
    Case(#[from] CaseError),
    #[error("{origin}: inflow boundary layer: {msg}")]
    Inflow { origin: String, msg: String },
    #[error(
        "blow-up at t = {time:.6} (step {step}): {variable} = {value:e} in block {block} at point \
         (i = {i}, j = {j}), x = {x:.4}, y = {y:.4}"
    )]
    Blowup {
        time: f64,
        step: u64,
        block: &'static str,
        i: usize,
        j: usize,
        x: f64,
        y: f64,
        variable: &'static str,
        value: f64,
    },
}

#[derive(Clone)]
pub struct Solver {
    pub case: Case,
    gas: Gas,
    blocks: Vec<Block>,
    ifaces: Vec<Iface>,
    dt: f64,
    pub(crate) time: f64,
    pub(crate) step: u64,
    steps_per_sample: usize,
    a: f64,
    probes: Vec<ProbeLoc>,
    names: Vec<String>,
    /// Where each probe is, (x, y) in units of D.
    coords: Vec<[f64; 2]>,
    /// For tests: the owned rows per part of `rhs::fluxes_and_divergence`
    /// in uniform parts of this many rows (else `rhs::schedule`).
    pub(crate) part_rows: Option<usize>,
}

impl Solver {
    pub fn dt(&self) -> f64 {
        self.dt
    }
    pub fn time(&self) -> f64 {
        self.time
    }
    pub fn step_index(&self) -> u64 {
        self.step
    }
    pub fn steps_per_sample(&self) -> usize {
        self.steps_per_sample
    }
    /// The body-force amplitude a(t), held until changed.
    pub fn set_actuation(&mut self, a: f64) {
        self.a = a;
    }
    pub fn actuation(&self) -> f64 {
        self.a
    }
    /// Grid points (each shared point counted once).
    pub fn points(&self) -> usize {
        self.blocks.iter().map(|b| b.points()).sum()
    }
    /// The blocks (read access for output writers and tests).
    pub fn blocks(&self) -> &[Block] {
        &self.blocks
    }
    /// Mutable blocks, for tests that set states directly.
    pub fn blocks_mut(&mut self) -> &mut [Block] {
        &mut self.blocks
    }
}
