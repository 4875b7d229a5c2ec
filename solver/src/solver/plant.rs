//! The DNS as a `cavity_control::plant::Plant`: one input (the body-force
//! amplitude, which `hold` stores and the checkpoint keeps), the probes as
//! outputs, a sample every `steps_per_sample` steps.

use super::Solver;

impl cavity_control::plant::Plant for Solver {
    fn n_inputs(&self) -> usize {
        1
    }
    fn n_outputs(&self) -> usize {
        self.probes.len()
    }
    fn sample_dt(&self) -> f64 {
        self.dt * self.steps_per_sample as f64
    }
    fn time(&self) -> f64 {
        self.time
    }
    fn measure(&self) -> Vec<f64> {
        self.probe_values()
    }
    fn advance(&mut self, u: &[f64]) -> cavity_control::error::Result<()> {
        cavity_control::plant::Plant::hold(self, u);
        for _ in 0..self.steps_per_sample {
            cavity_control::plant::Plant::step(self, u)?;
        }
        Ok(())
    }
    fn steps_per_sample(&self) -> u64 {
        self.steps_per_sample as u64
    }
    fn hold(&mut self, u: &[f64]) {
        self.set_actuation(u.first().copied().unwrap_or(0.0));
    }
    /// One solver step with the body-force amplitude the last `hold` set
    /// (or a checkpoint restored), which `u` repeats.
    fn step(&mut self, u: &[f64]) -> cavity_control::error::Result<()> {
        debug_assert_eq!(
            u.first().copied().unwrap_or(0.0).to_bits(),
            self.a.to_bits()
        );
        self.advance_step()
            .map_err(|e| cavity_control::ControlError::Plant(e.to_string()))
    }
}
