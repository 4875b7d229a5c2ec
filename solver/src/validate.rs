//! Reading a case: the TOML parsed into `Case` (unknown keys and wrong
//! types rejected by the parser), then every key's range checked, the grid
//! built and the sampling interval compared with the stable time step.

use std::path::Path;

use crate::case::{Case, CaseError, Kind, MIN_POINTS, Wall};
use crate::grid::{self, GridError};

impl Case {
    pub fn from_file(path: impl AsRef<Path>) -> Result<Case, CaseError> {
        let path = path.as_ref();
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| CaseError::Io {
            origin: origin.clone(),
            source,
        })?;
        Case::from_toml_str(&text, &origin)
    }

    /// Parses and validates a case given as TOML text; `origin` names it in
    /// error messages.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Case, CaseError> {
        let mut case: Case = toml::from_str(text).map_err(|e| CaseError::Parse {
            origin: origin.to_string(),
            message: e.to_string(),
        })?;
        case.origin = origin.to_string();
        case.validate()?;
        Ok(case)
    }

    /// Parses and validates a case from an already parsed TOML value (for
    /// command-line overrides applied to the table first).
    pub fn from_toml_value(value: toml::Value, origin: &str) -> Result<Case, CaseError> {
        let mut case: Case = value
            .try_into()
            .map_err(|e: toml::de::Error| CaseError::Parse {
                origin: origin.to_string(),
                message: e.to_string(),
            })?;
        case.origin = origin.to_string();
        case.validate()?;
        Ok(case)
    }

    /// Checks ranges and consistency; every error names the key.
    pub fn validate(&self) -> Result<(), CaseError> {
        let f = &self.flow;
        let pos = |key: &str, v: f64| -> Result<(), CaseError> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(self.invalid(key, v, "a positive finite number"))
            }
        };
        if !(f.mach > 0.0 && f.mach < 1.0) {
            return Err(self.invalid(
                "flow.mach",
                f.mach,
                "0 < M < 1 (subsonic: the inflow and outflow conditions assume it)",
            ));
        }
        pos("flow.re_theta", f.re_theta)?;
        pos("flow.l_over_theta", f.l_over_theta)?;
        pos("flow.prandtl", f.prandtl)?;
        if !(f.gamma > 1.0 && f.gamma.is_finite()) {
            return Err(self.invalid("flow.gamma", f.gamma, "gamma > 1"));
        }
        if !(f.viscosity_exponent >= 0.0 && f.viscosity_exponent <= 2.0) {
            return Err(self.invalid(
                "flow.viscosity_exponent",
                f.viscosity_exponent,
                "0 <= n <= 2",
            ));
        }
        let g = &self.geometry;
        if !(f.wall_velocity.is_finite() && f.wall_velocity.abs() < 1.0) {
            return Err(self.invalid(
                "flow.wall_velocity",
                f.wall_velocity,
                "|wall_velocity| < 1 (units of a_inf)",
            ));
        }
        if f.wall_velocity != 0.0
            && (!matches!(g.kind, Kind::Box | Kind::FlatPlate) || f.wall == Wall::Slip)
        {
            return Err(self.invalid(
                "flow.wall_velocity",
                f.wall_velocity,
                "0 unless geometry.kind is \"box\" or \"flat_plate\" with a no-slip wall",
            ));
        }
        pos("geometry.l_over_d", g.l_over_d)?;
        pos("geometry.y_top", g.y_top)?;
        if !(g.x_in < 0.0 && g.x_in.is_finite()) {
            return Err(self.invalid(
                "geometry.x_in",
                g.x_in,
                "x_in < 0 (upstream of the cavity leading edge)",
            ));
        }
        if !(g.x_out > g.l_over_d && g.x_out.is_finite()) {
            return Err(self.invalid(
                "geometry.x_out",
                g.x_out,
                format!("x_out > L = {} (downstream of the cavity)", g.l_over_d),
            ));
        }
        let gr = &self.grid;
        for (key, n) in [
            ("grid.nx_cavity", gr.nx_cavity),
            ("grid.ny_cavity", gr.ny_cavity),
            ("grid.ny_upper", gr.ny_upper),
        ] {
            if n < MIN_POINTS {
                return Err(self.invalid(
                    key,
                    n,
                    format!("at least {MIN_POINTS} points (the 6th-order stencil and its boundary closures)"),
                ));
            }
        }
        for (key, n) in [
            ("grid.nx_upstream", gr.nx_upstream),
            ("grid.nx_downstream", gr.nx_downstream),
        ] {
            if n < MIN_POINTS / 2 {
                return Err(self.invalid(key, n, format!("at least {} points", MIN_POINTS / 2)));
            }
        }
        pos("grid.dx_corner", gr.dx_corner)?;
        pos("grid.dy_wall", gr.dy_wall)?;
        let s = &self.sponge;
        if !(s.outflow_width >= 0.0 && s.top_width >= 0.0 && s.inflow_width >= 0.0) {
            return Err(self.invalid(
                "sponge.outflow_width",
                s.outflow_width,
                "non-negative widths",
            ));
        }
        let lx = g.x_out - g.x_in;
        if s.outflow_width + s.inflow_width >= lx || s.outflow_width >= g.x_out - g.l_over_d {
            return Err(self.invalid(
                "sponge.outflow_width",
                s.outflow_width,
                format!(
                    "a sponge narrower than the domain downstream of the cavity (x_out - L = {})",
                    g.x_out - g.l_over_d
                ),
            ));
        }
        if s.inflow_width >= -g.x_in {
            return Err(self.invalid(
                "sponge.inflow_width",
                s.inflow_width,
                format!(
                    "a sponge narrower than the upstream domain (-x_in = {})",
                    -g.x_in
                ),
            ));
        }
        if s.top_width >= g.y_top {
            return Err(self.invalid(
                "sponge.top_width",
                s.top_width,
                format!(
                    "a sponge narrower than the upper block (y_top = {})",
                    g.y_top
                ),
            ));
        }
        if !(s.strength >= 0.0 && s.strength.is_finite()) {
            return Err(self.invalid("sponge.strength", s.strength, "a non-negative rate"));
        }
        pos("sponge.exponent", s.exponent)?;
        let nm = &self.numerics;
        if !(nm.cfl > 0.0 && nm.cfl <= 2.0) {
            return Err(self.invalid("numerics.cfl", nm.cfl, "0 < cfl <= 2 (RK4 stability)"));
        }
        if !(nm.fourier > 0.0 && nm.fourier <= 1.0) {
            return Err(self.invalid("numerics.fourier", nm.fourier, "0 < fourier <= 1"));
        }
        if !(0.0..=1.0).contains(&nm.filter) {
            return Err(self.invalid("numerics.filter", nm.filter, "0 <= filter <= 1"));
        }
        pos("time.t_end", self.time.t_end)?;
        pos("time.sample_dt", self.time.sample_dt)?;
        pos("actuator.width", self.actuator.width)?;
        for (key, v) in [
            ("output.snapshot_dt", self.output.snapshot_dt),
            ("output.checkpoint_dt", self.output.checkpoint_dt),
        ] {
            if let Some(v) = v {
                pos(key, v)?;
            }
        }
        if self.output.check_every == 0 {
            return Err(self.invalid("output.check_every", 0, "at least 1 step"));
        }
        for (k, p) in self.probes.iter().enumerate() {
            if !self.contains_point(p.x, p.y) {
                return Err(self.invalid(
                    &format!("probes[{k}] ({})", p.name),
                    format!("({}, {})", p.x, p.y),
                    "a point inside the flow domain",
                ));
            }
        }
        // One input (the body force); one output per probe, the sensor first.
        // A controller file is checked when the run builds its loop.
        self.control
            .validate(self.time.sample_dt, 1, 1 + self.probes.len())
            .map_err(|e| CaseError::Parse {
                origin: self.origin.clone(),
                message: e.to_string(),
            })?;
        // The grid must build (stretching solvable) before dt can be derived.
        let grids = grid::build(self).map_err(|e| self.grid_error(e))?;
        let (dt_stable, _) = grids.stable_dt(self);
        if self.time.sample_dt < dt_stable * (1.0 - 1e-12) {
            return Err(self.invalid(
                "time.sample_dt",
                self.time.sample_dt,
                format!(
                    "a sampling interval no shorter than the stable time step dt = {dt_stable:.6e}"
                ),
            ));
        }
        Ok(())
    }

    pub(crate) fn grid_error(&self, e: GridError) -> CaseError {
        self.invalid(e.key, e.value, e.expected)
    }
}
