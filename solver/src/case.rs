//! The case file: everything a run needs, as read from TOML. Reading and
//! validating it is in `validate`, the quantities derived from it in
//! `derived`.
//!
//! Units (nondimensional throughout): lengths by the cavity depth D,
//! velocities by the ambient (free-stream) sound speed a_inf, density by the
//! ambient density rho_inf, temperature by T_inf, pressure by
//! rho_inf a_inf^2 (so the ambient pressure is 1/gamma), time by D/a_inf.
//! The free-stream velocity is therefore U = M.

/// The units of every cavity output file (its `units` attribute).
pub const UNITS: &str = "nondimensional: lengths by D, velocities by ambient sound speed a_inf, \
                         density by ambient density rho_inf, pressure by rho_inf a_inf^2, \
                         temperature by T_inf, time by D/a_inf";

use serde::{Deserialize, Serialize};

use cavity_control::controllers::ControlConfig;

/// Everything that can be wrong with a case. The message names the origin
/// (file name), the key and what was expected.
#[derive(Debug, thiserror::Error)]
pub enum CaseError {
    #[error("{origin}: cannot read the case file: {source}")]
    Io {
        origin: String,
        source: std::io::Error,
    },
    /// Syntax errors, unknown keys and wrong types (the TOML parser names the
    /// key and shows the line).
    #[error("{origin}: {message}")]
    Parse { origin: String, message: String },
    #[error("{origin}: {key} = {value}: expected {expected}")]
    Invalid {
        origin: String,
        key: String,
        value: String,
        expected: String,
    },
}

/// What is simulated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    /// The open cavity: cavity block under the upper block, joined at the
    /// mouth y = 0, 0 <= x <= L.
    #[default]
    Cavity,
    /// The upper block only, with the wall along its whole bottom (the
    /// boundary-layer test; the "cavity" region 0 <= x <= L is plate).
    FlatPlate,
    /// A closed rectangle x_in <= x <= x_out, 0 <= y <= y_top with walls on
    /// all four sides, gas at rest, no sponge (tests).
    Box,
    /// The same rectangle with far-field (characteristic and sponge)
    /// conditions on all four sides, gas at rest; the bottom sponge has the
    /// top's width (tests: acoustic pulse).
    OpenBox,
}

/// Thermal (and slip) condition at solid walls.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Wall {
    /// No slip, T = T_inf.
    #[default]
    Isothermal,
    /// No slip, zero normal heat flux.
    Adiabatic,
    /// Slip (inviscid) wall: zero normal velocity, zero shear stress and
    /// heat flux. For tests.
    Slip,
}

/// `[flow]`
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Flow {
    /// Free-stream Mach number M = U/a_inf (dimensionless, 0 < M < 1).
    pub mach: f64,
    /// Reynolds number on the momentum thickness at the cavity leading edge,
    /// Re_theta = U theta / nu_inf (dimensionless).
    pub re_theta: f64,
    /// Cavity length over the momentum thickness at its leading edge,
    /// L/theta (dimensionless). Sets theta = L / (L/theta) in units of D.
    pub l_over_theta: f64,
    /// Prandtl number (dimensionless).
    #[serde(default = "default_prandtl")]
    pub prandtl: f64,
    /// Ratio of specific heats (dimensionless).
    #[serde(default = "default_gamma")]
    pub gamma: f64,
    /// Exponent n of the viscosity law mu/mu_inf = (T/T_inf)^n; 0 gives
    /// constant viscosity.
    #[serde(default = "default_visc_exp")]
    pub viscosity_exponent: f64,
    /// "isothermal" (T = T_inf, no slip), "adiabatic" (no slip) or "slip".
    #[serde(default)]
    pub wall: Wall,
    /// Tangential (x) velocity of the bottom wall y = 0, in units of a_inf
    /// (so a Mach number); only for geometry "box" or "flat_plate", whose
    /// bottom wall is one straight plate; its corners with the side walls
    /// stay at rest. Default 0 (tests: Stokes' first problem).
    #[serde(default)]
    pub wall_velocity: f64,
}

fn default_prandtl() -> f64 {
    0.72
}
fn default_gamma() -> f64 {
    1.4
}
fn default_visc_exp() -> f64 {
    0.76
}

/// `[geometry]`
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Geometry {
    /// "cavity" (default), "flat_plate" or "box".
    #[serde(default)]
    pub kind: Kind,
    /// Cavity length over depth L/D (the cavity spans 0 <= x <= L, -1 <= y <= 0).
    pub l_over_d: f64,
    /// x of the inflow plane (units of D; negative, upstream of the cavity
    /// leading edge at x = 0).
    pub x_in: f64,
    /// x of the outflow plane (units of D; > L).
    pub x_out: f64,
    /// Height of the upper block (units of D).
    pub y_top: f64,
}

/// `[grid]`: point counts and stretching. The x grid is one smooth mapping:
/// over 0 <= x <= L the spacing is smallest (dx_corner) at both corners and
/// grows towards the middle (cosine-squared in the index); upstream and
/// downstream it grows geometrically-smoothly from dx_corner (sinh mapping).
/// In y the spacing is dy_wall at y = 0 (both blocks) and at the cavity floor,
/// growing away from them in the same way. The cavity block's columns are the
/// upper block's columns over 0 <= x <= L, point for point.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct GridSpec {
    /// Points over 0 <= x <= L, both corners included (shared by both blocks).
    pub nx_cavity: usize,
    /// Points with x < 0 (inflow plane included).
    pub nx_upstream: usize,
    /// Points with x > L (outflow plane included).
    pub nx_downstream: usize,
    /// Points over -1 <= y <= 0 in the cavity block (mouth row included).
    pub ny_cavity: usize,
    /// Points over 0 <= y <= y_top in the upper block.
    pub ny_upper: usize,
    /// x spacing at the two cavity corners (units of D).
    pub dx_corner: f64,
    /// y spacing at y = 0 and at the cavity floor (units of D).
    pub dy_wall: f64,
}

/// `[sponge]`: zones where the solution is relaxed towards the target state
/// (the initial Blasius flow), d q/dt = ... - sigma(x, y) (q - q_target),
/// sigma = strength * (distance into the zone / width)^exponent.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Sponge {
    /// Width of the outflow sponge, ending at x_out (units of D).
    pub outflow_width: f64,
    /// Width of the top sponge, ending at y_top (units of D).
    pub top_width: f64,
    /// Width of the inflow sponge, starting at x_in (units of D; 0 = none).
    #[serde(default)]
    pub inflow_width: f64,
    /// Peak relaxation rate (units of a_inf/D).
    pub strength: f64,
    /// Exponent of the ramp.
    #[serde(default = "default_sponge_exp")]
    pub exponent: f64,
}
fn default_sponge_exp() -> f64 {
    3.0
}

/// `[numerics]`
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Numerics {
    /// Acoustic CFL number: dt <= cfl / max((|u|+c)/dx + (|v|+c)/dy).
    /// Classical RK4 with the 6th-order centred stencil is stable to about
    /// 1.7 on a uniform grid; 1.0 leaves margin for the boundary closures.
    #[serde(default = "default_cfl")]
    pub cfl: f64,
    /// Viscous limit: dt <= fourier * min(dx^2, dy^2) / max(nu_eff).
    #[serde(default = "default_fourier")]
    pub fourier: f64,
    /// Strength epsilon of the 8th-order low-pass filter applied after every
    /// step (0 = off, 1 = removes the odd-even mode in one step). Its
    /// transfer function in each direction is 1 - epsilon sin^8(k h / 2).
    #[serde(default = "default_filter")]
    pub filter: f64,
}
fn default_cfl() -> f64 {
    1.0
}
fn default_fourier() -> f64 {
    0.4
}
fn default_filter() -> f64 {
    0.2
}

/// `[time]` (the Rijke case has the same table, in s).
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Time {
    /// End time of the run (units of D/a_inf).
    pub t_end: f64,
    /// Control sampling interval (units of D/a_inf). The time step is reduced
    /// so that it is a whole number of steps.
    pub sample_dt: f64,
}

/// `[actuator]`: body force rho a(t) g(x, y) in y-momentum, with
/// g = exp(-((x - L/20)^2 + y^2) / (2 width^2)) (peak 1 at x = L/20, y = 0).
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Actuator {
    /// Standard deviation of the Gaussian (units of D).
    pub width: f64,
}

impl Default for Actuator {
    fn default() -> Self {
        Actuator { width: 0.05 }
    }
}

/// `[[probes]]`: extra pressure probes (the sensor at x = L, y = -1/2 is
/// always the first probe).
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Probe {
    pub name: String,
    /// Units of D.
    pub x: f64,
    /// Units of D.
    pub y: f64,
}

/// `[output]`: cadences of the writers (all optional).
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Output {
    /// Interval between field snapshots (units of D/a_inf; none if absent).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub snapshot_dt: Option<f64>,
    /// Interval between checkpoints (units of D/a_inf). Default t_end / 20;
    /// a checkpoint is also written at the end of a run and on SIGINT or
    /// SIGTERM.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub checkpoint_dt: Option<f64>,
    /// Solver steps between NaN / negative density or pressure checks.
    #[serde(default = "default_check_every")]
    pub check_every: usize,
}
fn default_check_every() -> usize {
    10
}

impl Output {
    /// The checkpoint interval (units of D/a_inf) of a run to `t_end`.
    pub fn checkpoint_interval(&self, t_end: f64) -> f64 {
        self.checkpoint_dt.unwrap_or(t_end / 20.0)
    }
}

impl Default for Output {
    fn default() -> Self {
        Output {
            snapshot_dt: None,
            checkpoint_dt: None,
            check_every: default_check_every(),
        }
    }
}

/// A whole case file.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Case {
    pub flow: Flow,
    pub geometry: Geometry,
    pub grid: GridSpec,
    pub sponge: Sponge,
    #[serde(default = "default_numerics")]
    pub numerics: Numerics,
    pub time: Time,
    #[serde(default)]
    pub actuator: Actuator,
    #[serde(default)]
    pub probes: Vec<Probe>,
    #[serde(default)]
    pub output: Output,
    /// `[control]`: measurement noise, actuator dynamics, forcing and
    /// feedback in the sampled-data loop (all optional; none = open loop,
    /// u = 0). Units: times (t_on, t_start, duration) in D/a_inf,
    /// frequencies in cycles per D/a_inf, actuator omega in rad per D/a_inf,
    /// noise variance in (rho_inf a_inf^2)^2 (the probes' pressure units),
    /// u in the body-force amplitude a(t) of `[actuator]`. The schema is
    /// `cavity_control::controllers::ControlConfig`. Serialized when not
    /// empty, so that a case built in code (`cavity reproduce`'s runs) is
    /// written whole.
    #[serde(default, skip_serializing_if = "ControlConfig::is_empty")]
    pub control: ControlConfig,
    /// `[reproduce]`: the settings of `cavity reproduce` (its stage chain;
    /// see src/workflow/chains/cavity/settings.rs). The solver ignores them.
    #[serde(default, skip_serializing)]
    pub reproduce: Option<toml::Table>,
    /// Where the case came from (file name), for error messages.
    #[serde(skip)]
    pub origin: String,
}

fn default_numerics() -> Numerics {
    Numerics {
        cfl: default_cfl(),
        fourier: default_fourier(),
        filter: default_filter(),
    }
}

/// Interior stencil half-width plus closure rows: the smallest block the
/// operators can be applied to in any direction.
pub const MIN_POINTS: usize = 12;

/// The most points along one grid line of a block (grid counts above it are
/// refused before anything is allocated).
pub const MAX_POINTS_PER_LINE: usize = 1_000_000;

/// The most grid points of a case, all blocks (about 100 GiB of fields).
pub const MAX_POINTS: usize = 1_000_000_000;

/// The most solver steps of a run, per sample or in all: 2^53, below which
/// every step count is exact in an f64 (times are step counts times dt).
pub const MAX_STEPS: u64 = 1 << 53;

impl Case {
    pub(crate) fn invalid(
        &self,
        key: &str,
        value: impl ToString,
        expected: impl Into<String>,
    ) -> CaseError {
        CaseError::Invalid {
            origin: self.origin.clone(),
            key: key.to_string(),
            value: value.to_string(),
            expected: expected.into(),
        }
    }

    /// True if (x, y) lies in the fluid domain of this case.
    pub fn contains_point(&self, x: f64, y: f64) -> bool {
        let g = &self.geometry;
        let upper = x >= g.x_in && x <= g.x_out && y >= 0.0 && y <= g.y_top;
        let cavity = self.geometry.kind == Kind::Cavity
            && (0.0..=g.l_over_d).contains(&x)
            && (-1.0..=0.0).contains(&y);
        upper || cavity
    }

    /// Momentum thickness at the cavity leading edge (units of D).
    pub fn theta(&self) -> f64 {
        self.geometry.l_over_d / self.flow.l_over_theta
    }

    /// Re_D = U D / nu_inf.
    pub fn re_d(&self) -> f64 {
        self.flow.re_theta / self.theta()
    }

    /// Nondimensional free-stream viscosity mu_inf / (rho_inf a_inf D) = M / Re_D.
    pub fn mu_inf(&self) -> f64 {
        self.flow.mach / self.re_d()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small valid cavity case (the schema as a user writes it).
    pub const SMALL: &str = r#"
[flow]
mach = 0.6
re_theta = 56.8
l_over_theta = 52.8
wall = "isothermal"

[geometry]
l_over_d = 2.0
x_in = -2.0
x_out = 6.0
y_top = 4.0

[grid]
nx_cavity = 40
nx_upstream = 20
nx_downstream = 30
ny_cavity = 24
ny_upper = 40
dx_corner = 0.02
dy_wall = 0.01

[sponge]
outflow_width = 2.0
top_width = 1.5
strength = 2.0

[time]
t_end = 10.0
sample_dt = 0.05

[[probes]]
name = "floor"
x = 1.0
y = -1.0
"#;

    fn with(replace: &str, by: &str) -> String {
        assert!(SMALL.contains(replace), "{replace}");
        SMALL.replace(replace, by)
    }

    #[test]
    fn small_case_parses_and_derives() {
        let c = Case::from_toml_str(SMALL, "small.toml").unwrap();
        let d = c.derived().unwrap();
        // theta = L / (L/theta) = 2 / 52.8; Re_D = Re_theta / theta.
        assert!((d.theta - 2.0 / 52.8).abs() < 1e-15);
        assert!((d.re_d - 56.8 * 52.8 / 2.0).abs() < 1e-9);
        assert!((d.dt * d.steps_per_sample as f64 - 0.05).abs() < 1e-15);
        assert!(d.dt <= d.dt_stable);
        assert_eq!(d.points, 90 * 40 + 40 * 23);
        eprintln!("derived: {d:?}");
    }

    fn expect_err(text: &str, needles: &[&str]) {
        let e = Case::from_toml_str(text, "bad.toml")
            .unwrap_err()
            .to_string();
        for n in needles {
            assert!(e.contains(n), "message {e:?} lacks {n:?}");
        }
        assert!(e.contains("bad.toml"), "{e}");
    }

    #[test]
    fn bad_cases_name_the_key() {
        expect_err(
            &with("mach = 0.6", "mach = 1.2"),
            &["flow.mach", "0 < M < 1"],
        );
        expect_err(
            &with("re_theta = 56.8", "re_theta = -5.0"),
            &["flow.re_theta", "positive"],
        );
        expect_err(
            &with("nx_cavity = 40", "nx_cavity = 5"),
            &["grid.nx_cavity", "at least"],
        );
        expect_err(
            &with("outflow_width = 2.0", "outflow_width = 9.0"),
            &["sponge.outflow_width"],
        );
        expect_err(
            &with("top_width = 1.5", "top_width = 4.5"),
            &["sponge.top_width"],
        );
        expect_err(
            &with("sample_dt = 0.05", "sample_dt = 1e-6"),
            &["time.sample_dt", "stable time step"],
        );
        expect_err(
            &with("[time]", "[time]\nbogus = 3"),
            &["unknown field", "bogus"],
        );
        expect_err(
            &with("ny_upper = 40", "ny_upper = \"forty\""),
            &["ny_upper"],
        );
        expect_err(&with("x = 1.0", "x = 10.0"), &["probes[0]", "inside"]);
    }
}
