//! The blow-up guard: a DNS state with a NaN, or a negative density or
//! pressure, is never kept as a checkpoint (the solver also checks every
//! `check_every` steps inside its step).

use crate::workflow::driver::{Ctx, Observer};
use cavity_solver::solver::Solver;

pub struct BlowUpGuard;

impl Observer<Solver> for BlowUpGuard {
    fn verify(&mut self, cx: &mut Ctx<Solver>) -> Result<(), String> {
        cx.plant.check().map_err(|e| e.to_string())
    }
}
