//! The one interface the sampled-data control loop sees: a plant that is
//! read at a sampling instant and then advanced one sampling interval with
//! its input held (zero-order hold). The DNS, the Rijke tube model and plain
//! LTI models all implement it, so one loop drives them all.
//!
//! A plant whose own time step is finer than the sampling interval (the DNS)
//! also exposes that step ([`Plant::steps_per_sample`], [`Plant::step`]), so
//! a driver can act between two solver steps (checkpoints, snapshots, stop
//! requests) while it owns the zero-order hold.

use crate::error::Result;

pub trait Plant {
    fn n_inputs(&self) -> usize;
    fn n_outputs(&self) -> usize;
    /// The control sampling interval (plant's own time units).
    fn sample_dt(&self) -> f64;
    /// Current time of the plant.
    fn time(&self) -> f64;
    /// The sensor reading at the current sampling instant. The loop adds its own
    /// measurement noise on top; a plant that models its sensor (the Rijke
    /// tube) may already include that sensor's noise.
    fn measure(&self) -> Vec<f64>;
    /// Advances one sampling interval with `u` held constant.
    fn advance(&mut self, u: &[f64]) -> Result<()>;
    /// Solver steps per sampling interval: `advance` is this many `step`s.
    /// 1 for plants that advance a whole interval at once.
    fn steps_per_sample(&self) -> u64 {
        1
    }
    /// Takes `u` as the input held from this sampling instant on, before any
    /// `step`; a driver calls it once per sample. A plant whose state
    /// includes its held input (the DNS keeps the body-force amplitude, and
    /// checkpoints it) stores it here; the default does nothing, since
    /// `step` receives the input anyway.
    fn hold(&mut self, _u: &[f64]) {}
    /// One solver step with `u`, the input of the last `hold` (a plant that
    /// stores its held input steps with that). A plant with one step per
    /// sampling interval advances the whole interval.
    fn step(&mut self, u: &[f64]) -> Result<()> {
        self.advance(u)
    }
}
