//! The gas, transport and wall constants of a run, read by the right-hand
//! side (`rhs`) and the boundary conditions (`bc`) alike.

use crate::case::Wall;

/// Gas and transport constants of a run.
#[derive(Debug, Clone, Copy)]
pub struct Gas {
    pub gamma: f64,
    pub prandtl: f64,
    pub mu_inf: f64,
    pub visc_exp: f64,
    pub wall: Wall,
    /// Wall temperature (isothermal walls).
    pub t_wall: f64,
    /// x velocity of the bottom wall (row 0, side-wall corners excluded).
    pub wall_velocity: f64,
}

impl Gas {
    pub fn cv(&self) -> f64 {
        1.0 / (self.gamma * (self.gamma - 1.0))
    }
}
