//! The quantities that follow from a case (time step, Reynolds numbers,
//! grid size), for the solver and `cavity check`.

use serde::Serialize;

use crate::case::{Case, CaseError, MAX_STEPS};
use crate::grid;

/// Quantities that follow from a case.
#[derive(Debug, Clone, Serialize)]
pub struct Derived {
    /// Momentum thickness at the cavity leading edge (units of D).
    pub theta: f64,
    /// Reynolds number on the depth, Re_D = U D / nu_inf.
    pub re_d: f64,
    /// Reynolds number on the sound speed, a_inf D / nu_inf = Re_D / M; the
    /// nondimensional viscosity is mu_inf = 1 / re_a.
    pub re_a: f64,
    /// Cavity length L (units of D).
    pub length: f64,
    /// x of the inflow plane (units of D).
    pub x_in: f64,
    /// Time step after rounding to a whole number of steps per sample.
    pub dt: f64,
    /// The largest stable step before rounding.
    pub dt_stable: f64,
    /// Solver steps per control sample.
    pub steps_per_sample: usize,
    /// Total solver steps to t_end.
    pub steps_total: u64,
    /// Grid points per theta normal to the wall at the leading edge.
    pub points_per_theta: f64,
    /// Grid points (all blocks).
    pub points: usize,
    /// Smallest spacings (units of D).
    pub dx_min: f64,
    pub dy_min: f64,
}

impl Case {
    pub fn derived(&self) -> Result<Derived, CaseError> {
        let grids = grid::build(self).map_err(|e| self.grid_error(e))?;
        let (dt_stable, _) = grids.stable_dt(self);
        let (steps_per_sample, dt, steps_total) = self.step_counts(dt_stable)?;
        let theta = self.theta();
        let yu = &grids.upper.y;
        // Grid intervals across theta at the leading edge (fractional).
        let j = yu
            .iter()
            .rposition(|&y| y <= theta)
            .unwrap_or(0)
            .min(yu.len() - 2);
        let points_per_theta = j as f64 + (theta - yu[j]) / (yu[j + 1] - yu[j]);
        Ok(Derived {
            theta,
            re_d: self.re_d(),
            re_a: self.re_d() / self.flow.mach,
            length: self.geometry.l_over_d,
            x_in: self.geometry.x_in,
            dt,
            dt_stable,
            steps_per_sample,
            steps_total,
            points_per_theta,
            points: grids.points(),
            dx_min: grids.dx_min(),
            dy_min: grids.dy_min(),
        })
    }
}

impl Case {
    /// Steps per sample, the step dt (the sampling interval over a whole
    /// number of steps no longer than `dt_stable`) and the steps to t_end;
    /// refused when a count would not fit (at most `MAX_STEPS`).
    pub(crate) fn step_counts(&self, dt_stable: f64) -> Result<(usize, f64, u64), CaseError> {
        let t = &self.time;
        let per_sample = (t.sample_dt / dt_stable * (1.0 - 1e-12)).ceil().max(1.0);
        if !(per_sample.is_finite() && per_sample <= MAX_STEPS as f64) {
            return Err(self.invalid(
                "time.sample_dt",
                t.sample_dt,
                format!(
                    "at most {MAX_STEPS} solver steps per sample (sample_dt / dt_stable = {:e})",
                    t.sample_dt / dt_stable
                ),
            ));
        }
        let steps_per_sample = per_sample as usize;
        let dt = t.sample_dt / steps_per_sample as f64;
        let total = (t.t_end / dt).round();
        if !(total.is_finite() && total <= MAX_STEPS as f64) {
            return Err(self.invalid(
                "time.t_end",
                t.t_end,
                format!("at most {MAX_STEPS} solver steps in all (t_end / dt = {total:e})"),
            ));
        }
        Ok((steps_per_sample, dt, total as u64))
    }
}
