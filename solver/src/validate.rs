//! Reading a case: the TOML parsed into `Case` (unknown keys and wrong
//! types rejected by the parser), then every key's range checked, the grid
//! built and the sampling interval compared with the stable time step.

use std::path::Path;

use crate::blasius::{BlasiusError, WallThermal, compressible_blasius};
use crate::case::{Case, CaseError, Kind, MAX_POINTS, MAX_POINTS_PER_LINE, MIN_POINTS, Wall};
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
        if let Some(bad) = bad_number_in_text(text) {
            return Err(bad_number_error(origin, bad));
        }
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
        if let Some(bad) = bad_number_in_value(&value) {
            return Err(bad_number_error(origin, bad));
        }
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

    /// Checks ranges and consistency; every error names the key. The
    /// tables in order, the first error found returned; then the derived
    /// flow scales and the time step, which need every key in range.
    pub fn validate(&self) -> Result<(), CaseError> {
        self.check_flow()?;
        self.check_geometry()?;
        self.check_grid()?;
        self.check_sponge()?;
        self.check_numerics_time_output()?;
        self.check_probes_and_control()?;
        self.check_flow_scales()?;
        self.check_time_step()
    }

    /// `Ok` if `v` is positive and finite, else the error naming `key`.
    fn positive(&self, key: &str, v: f64) -> Result<(), CaseError> {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(self.invalid(key, v, "a positive finite number"))
        }
    }

    /// `[flow]`: the ranges of its keys, and a moving wall only where the
    /// geometry has one.
    fn check_flow(&self) -> Result<(), CaseError> {
        let f = &self.flow;
        if !(f.mach > 0.0 && f.mach < 1.0) {
            return Err(self.invalid(
                "flow.mach",
                f.mach,
                "0 < M < 1 (subsonic: the inflow and outflow conditions assume it)",
            ));
        }
        self.positive("flow.re_theta", f.re_theta)?;
        self.positive("flow.l_over_theta", f.l_over_theta)?;
        self.positive("flow.prandtl", f.prandtl)?;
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
        if !(f.wall_velocity.is_finite() && f.wall_velocity.abs() < 1.0) {
            return Err(self.invalid(
                "flow.wall_velocity",
                f.wall_velocity,
                "|wall_velocity| < 1 (units of a_inf)",
            ));
        }
        if f.wall_velocity != 0.0
            && (!matches!(self.geometry.kind, Kind::Box | Kind::FlatPlate) || f.wall == Wall::Slip)
        {
            return Err(self.invalid(
                "flow.wall_velocity",
                f.wall_velocity,
                "0 unless geometry.kind is \"box\" or \"flat_plate\" with a no-slip wall",
            ));
        }
        Ok(())
    }

    /// `[geometry]`: positive lengths, the inflow upstream of the cavity and
    /// the outflow downstream of it.
    fn check_geometry(&self) -> Result<(), CaseError> {
        let g = &self.geometry;
        self.positive("geometry.l_over_d", g.l_over_d)?;
        self.positive("geometry.y_top", g.y_top)?;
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
        Ok(())
    }

    /// `[grid]`: points per line enough for the stencils and few enough to
    /// allocate, in all too; positive spacings.
    fn check_grid(&self) -> Result<(), CaseError> {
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
        for (key, n) in [
            ("grid.nx_cavity", gr.nx_cavity),
            ("grid.nx_upstream", gr.nx_upstream),
            ("grid.nx_downstream", gr.nx_downstream),
            ("grid.ny_cavity", gr.ny_cavity),
            ("grid.ny_upper", gr.ny_upper),
        ] {
            if n > MAX_POINTS_PER_LINE {
                return Err(self.invalid(key, n, format!("at most {MAX_POINTS_PER_LINE} points")));
            }
        }
        // Counted before the grid is built (and allocated).
        let nx = (gr.nx_upstream + gr.nx_cavity + gr.nx_downstream) as u128;
        let points = nx * gr.ny_upper as u128 + (gr.nx_cavity * gr.ny_cavity) as u128;
        if points > MAX_POINTS as u128 {
            return Err(self.invalid(
                "grid.ny_upper",
                gr.ny_upper,
                format!("at most {MAX_POINTS} grid points in all (these counts give {points})"),
            ));
        }
        self.positive("grid.dx_corner", gr.dx_corner)?;
        self.positive("grid.dy_wall", gr.dy_wall)?;
        Ok(())
    }

    /// `[sponge]`: non-negative widths, each narrower than the domain it
    /// lies in; a non-negative strength, a positive exponent.
    fn check_sponge(&self) -> Result<(), CaseError> {
        let (s, g) = (&self.sponge, &self.geometry);
        for (key, w) in [
            ("sponge.outflow_width", s.outflow_width),
            ("sponge.top_width", s.top_width),
            ("sponge.inflow_width", s.inflow_width),
        ] {
            if !(w >= 0.0 && w.is_finite()) {
                return Err(self.invalid(key, w, "non-negative widths"));
            }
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
        self.positive("sponge.exponent", s.exponent)?;
        Ok(())
    }

    /// `[numerics]`, `[time]`, `[actuator]` and `[output]`: their ranges.
    fn check_numerics_time_output(&self) -> Result<(), CaseError> {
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
        self.positive("time.t_end", self.time.t_end)?;
        self.positive("time.sample_dt", self.time.sample_dt)?;
        self.positive("actuator.width", self.actuator.width)?;
        for (key, v) in [
            ("output.snapshot_dt", self.output.snapshot_dt),
            ("output.checkpoint_dt", self.output.checkpoint_dt),
        ] {
            if let Some(v) = v {
                self.positive(key, v)?;
            }
        }
        if self.output.check_every == 0 {
            return Err(self.invalid("output.check_every", 0, "at least 1 step"));
        }
        Ok(())
    }

    /// `[[probes]]` inside the domain, and `[control]` for this plant.
    fn check_probes_and_control(&self) -> Result<(), CaseError> {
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
        Ok(())
    }

    /// The grid builds, its stable time step is positive and finite, and
    /// the sampling interval is no shorter than it.
    fn check_time_step(&self) -> Result<(), CaseError> {
        // The grid must build (stretching solvable) before dt can be derived.
        let grids = grid::build(self).map_err(|e| self.grid_error(e))?;
        let (dt_stable, _) = grids.stable_dt(self);
        if !(dt_stable.is_finite() && dt_stable > 0.0) {
            return Err(self.invalid(
                "numerics.cfl",
                self.numerics.cfl,
                format!(
                    "a stable time step (from cfl, fourier, the grid and the flow) that is positive and finite, not {dt_stable:e}"
                ),
            ));
        }
        if self.time.sample_dt < dt_stable * (1.0 - 1e-12) {
            return Err(self.invalid(
                "time.sample_dt",
                self.time.sample_dt,
                format!(
                    "a sampling interval no shorter than the stable time step dt = {dt_stable:.6e}"
                ),
            ));
        }
        self.step_counts(dt_stable)?;
        Ok(())
    }

    /// theta, Re_D, mu_inf and the Blasius origin, derived from the flow
    /// keys: each finite and positive (huge or tiny keys overflow them).
    fn check_flow_scales(&self) -> Result<(), CaseError> {
        let f = &self.flow;
        let theta = self.theta();
        if !(theta.is_normal() && theta > 0.0) {
            return Err(self.invalid(
                "flow.l_over_theta",
                f.l_over_theta,
                format!(
                    "a momentum thickness theta = L / (L/theta) that is a positive normal number, not {theta:e}"
                ),
            ));
        }
        let re_d = self.re_d();
        if !(re_d.is_finite() && re_d > 0.0) {
            return Err(self.invalid(
                "flow.re_theta",
                f.re_theta,
                format!("a finite Re_D = Re_theta / theta, not {re_d:e}"),
            ));
        }
        let mu = self.mu_inf();
        if !(mu.is_normal() && (re_d / f.mach).is_finite()) {
            return Err(self.invalid(
                "flow.mach",
                f.mach,
                format!(
                    "a viscosity mu_inf = M / Re_D that is a positive normal number, not {mu:e}"
                ),
            ));
        }
        if !matches!(self.geometry.kind, Kind::Cavity | Kind::FlatPlate) {
            return Ok(());
        }
        // The inflow profile's virtual leading edge, as the solver sets it up.
        let wall = match f.wall {
            Wall::Adiabatic => WallThermal::Adiabatic,
            Wall::Isothermal | Wall::Slip => WallThermal::Isothermal {
                t_wall_over_t_edge: 1.0,
            },
        };
        let bl = compressible_blasius(f.mach, f.gamma, f.prandtl, f.viscosity_exponent, wall)
            .map_err(|e| match e {
                BlasiusError::BadInput {
                    name,
                    value,
                    expected,
                } => self.invalid(
                    match name {
                        "gamma" => "flow.gamma",
                        "prandtl" => "flow.prandtl",
                        "visc_exponent" => "flow.viscosity_exponent",
                        _ => "flow.mach",
                    },
                    value,
                    format!("{expected} (the inflow boundary layer)"),
                ),
                e => self.invalid(
                    "flow.mach",
                    f.mach,
                    format!("a solvable inflow boundary layer ({e})"),
                ),
            })?;
        let x_le = bl.x_for_theta(theta, re_d);
        if !(x_le.is_finite() && x_le > 0.0) {
            return Err(self.invalid(
                "flow.re_theta",
                f.re_theta,
                format!(
                    "a Blasius origin x_le = Re_D (theta / theta_ref)^2 upstream of x = 0 that is positive and finite, not {x_le:e}"
                ),
            ));
        }
        Ok(())
    }

    pub(crate) fn grid_error(&self, e: GridError) -> CaseError {
        self.invalid(e.key, e.value, e.expected)
    }
}

fn bad_number_error(origin: &str, (key, value, expected): BadNumber) -> CaseError {
    CaseError::Invalid {
        origin: origin.to_string(),
        key,
        value,
        expected: expected.to_string(),
    }
}

/// Integers beyond this are outside TOML's range (a signed 64-bit integer);
/// the parser still hands values up to u64::MAX (and beyond, as i128) to
/// serde, where a u64 or f64 field would take them.
const TOML_INT_RANGE: &str =
    "an integer within the TOML range -9223372036854775808 to 9223372036854775807";

/// The numbers of a TOML document, read before the typed parse so that an
/// out-of-range integer or a nan / inf float is refused with its key.
enum Raw {
    Int(i128),
    Float(f64),
    Table(Vec<(String, Raw)>),
    Array(Vec<Raw>),
    Other,
}

impl<'de> serde::Deserialize<'de> for Raw {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Raw, D::Error> {
        d.deserialize_any(RawVisitor)
    }
}

struct RawVisitor;

impl<'de> serde::de::Visitor<'de> for RawVisitor {
    type Value = Raw;
    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("any TOML value")
    }
    fn visit_bool<E>(self, _: bool) -> Result<Raw, E> {
        Ok(Raw::Other)
    }
    fn visit_i64<E>(self, v: i64) -> Result<Raw, E> {
        Ok(Raw::Int(v.into()))
    }
    fn visit_u64<E>(self, v: u64) -> Result<Raw, E> {
        Ok(Raw::Int(v.into()))
    }
    fn visit_i128<E>(self, v: i128) -> Result<Raw, E> {
        Ok(Raw::Int(v))
    }
    fn visit_u128<E>(self, v: u128) -> Result<Raw, E> {
        Ok(Raw::Int(i128::try_from(v).unwrap_or(i128::MAX)))
    }
    fn visit_f64<E>(self, v: f64) -> Result<Raw, E> {
        Ok(Raw::Float(v))
    }
    fn visit_str<E>(self, _: &str) -> Result<Raw, E> {
        Ok(Raw::Other)
    }
    fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<Raw, A::Error> {
        let mut v = Vec::new();
        while let Some(x) = seq.next_element()? {
            v.push(x);
        }
        Ok(Raw::Array(v))
    }
    fn visit_map<A: serde::de::MapAccess<'de>>(self, mut map: A) -> Result<Raw, A::Error> {
        let mut v = Vec::new();
        while let Some(kv) = map.next_entry::<String, Raw>()? {
            v.push(kv);
        }
        Ok(Raw::Table(v))
    }
}

/// A number no case may hold: (dotted key, value, what was expected).
pub type BadNumber = (String, String, &'static str);

fn first_bad(raw: &Raw, key: &str) -> Option<BadNumber> {
    match raw {
        Raw::Int(i) if i64::try_from(*i).is_err() => {
            Some((key.to_string(), i.to_string(), TOML_INT_RANGE))
        }
        Raw::Float(x) if !x.is_finite() => {
            Some((key.to_string(), x.to_string(), "a finite number"))
        }
        Raw::Table(kv) => kv.iter().find_map(|(k, v)| {
            let sub = if key.is_empty() {
                k.clone()
            } else {
                format!("{key}.{k}")
            };
            first_bad(v, &sub)
        }),
        Raw::Array(v) => v
            .iter()
            .enumerate()
            .find_map(|(n, x)| first_bad(x, &format!("{key}[{n}]"))),
        _ => None,
    }
}

/// The first integer outside the TOML range or non-finite float in a case's
/// TOML text. Text that does not parse yields none: the typed parse then
/// reports the syntax error.
pub fn bad_number_in_text(text: &str) -> Option<BadNumber> {
    toml::from_str::<Raw>(text)
        .ok()
        .and_then(|r| first_bad(&r, ""))
}

/// The same for an already parsed TOML value (a case with `--set` overrides).
pub fn bad_number_in_value(value: &toml::Value) -> Option<BadNumber> {
    value
        .clone()
        .try_into::<Raw>()
        .ok()
        .and_then(|r| first_bad(&r, ""))
}

#[cfg(test)]
mod tests {
    use super::*;

    const TINY: &str = include_str!("../../cases/tiny.toml");

    fn err(replace: &str, by: &str) -> String {
        assert!(TINY.contains(replace), "{replace}");
        Case::from_toml_str(&TINY.replace(replace, by), "t.toml")
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn numbers_beyond_toml_or_not_finite_are_refused_with_their_key() {
        let range =
            "expected an integer within the TOML range -9223372036854775808 to 9223372036854775807";
        assert_eq!(
            err("y_top = 3.0", "y_top = 9223372036854775808"),
            format!("t.toml: geometry.y_top = 9223372036854775808: {range}")
        );
        assert_eq!(
            err("check_every = 10", "check_every = 18446744073709551615"),
            format!("t.toml: output.check_every = 18446744073709551615: {range}")
        );
        assert_eq!(
            err("x_out = 5.0", "x_out = -inf"),
            "t.toml: geometry.x_out = -inf: expected a finite number"
        );
        // Arrays of tables are walked too.
        assert_eq!(
            err(
                "[output]",
                "[[probes]]\nname = \"p\"\nx = 1.0\ny = nan\n\n[output]"
            ),
            "t.toml: probes[0].y = NaN: expected a finite number"
        );
    }

    #[test]
    fn derived_quantities_out_of_range_are_refused() {
        let e = err("l_over_theta = 52.8", "l_over_theta = 1e308");
        assert!(e.ends_with("expected a momentum thickness theta = L / (L/theta) that is a positive normal number, not 2e-308"), "{e}");
        let e = err("re_theta = 56.8", "re_theta = 1e308");
        assert!(
            e.ends_with("expected a finite Re_D = Re_theta / theta, not inf"),
            "{e}"
        );
        let e = err("mach = 0.6", "mach = 5e-324");
        assert!(e.starts_with("t.toml: flow.mach = 0.000"), "{e}");
        assert!(
            e.ends_with(
                "expected a viscosity mu_inf = M / Re_D that is a positive normal number, not 0e0"
            ),
            "{e}"
        );
        let e = err("sample_dt = 0.05", "sample_dt = 1e308");
        assert!(e.ends_with("expected at most 9007199254740992 solver steps per sample (sample_dt / dt_stable = inf)"), "{e}");
        let e = err("t_end = 2.0", "t_end = 1e300");
        assert!(
            e.ends_with(
                "expected at most 9007199254740992 solver steps in all (t_end / dt = 1e302)"
            ),
            "{e}"
        );
        assert_eq!(
            err("nx_cavity = 24", "nx_cavity = 2000000"),
            "t.toml: grid.nx_cavity = 2000000: expected at most 1000000 points"
        );
        let text = TINY
            .replace("ny_upper = 20", "ny_upper = 900000")
            .replace("nx_downstream = 16", "nx_downstream = 900000");
        let e = Case::from_toml_str(&text, "t.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("grid.ny_upper = 900000: expected at most 1000000000 grid points in all"),
            "{e}"
        );
        assert_eq!(
            err("top_width = 1.0", "top_width = -1.0"),
            "t.toml: sponge.top_width = -1: expected non-negative widths"
        );
    }

    #[test]
    fn set_values_go_through_the_same_checks() {
        let mut v: toml::Value = toml::from_str(TINY).unwrap();
        v["sponge"]["strength"] = toml::Value::Float(f64::INFINITY);
        let e = Case::from_toml_value(v, "t.toml").unwrap_err().to_string();
        assert_eq!(e, "t.toml: sponge.strength = inf: expected a finite number");
    }
}
