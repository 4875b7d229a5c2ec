//! The one interface the sampled-data control loop sees: a plant that is
//! read at a sampling instant and then advanced one sampling interval with
//! its input held (zero-order hold). The DNS, the Rijke tube model and plain
//! LTI models all implement it, so one loop drives them all.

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
}
