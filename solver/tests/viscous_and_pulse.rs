//! Issue 3, tests 4 and 6:
//! - Stokes' first problem (the bottom wall of a closed box set sliding at
//!   t = 0) against u/U_w = erfc(y / (2 sqrt(nu t))), at two resolutions;
//! - an acoustic pulse in the open box against a reference run on a much
//!   larger domain with the same spacing, until the reference's own edge
//!   reflection could be back in the compared region.

use cavity_solver::case::Case;
use cavity_solver::solver::Solver;

/// erfc by the Numerical Recipes Chebyshev fit (|relative error| < 1.2e-7,
/// far below the errors measured here); std has no erfc.
fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let r = t
        * (-z * z - 1.26551223
            + t * (1.00002368
                + t * (0.37409196
                    + t * (0.09678418
                        + t * (-0.18628806
                            + t * (0.27886807
                                + t * (-1.13520398
                                    + t * (1.48851587 + t * (-0.82215223 + t * 0.17087277)))))))))
            .exp();
    if x >= 0.0 { r } else { 2.0 - r }
}

/// Closed box, gas at rest, bottom wall sliding at M_w = 0.05. Constant
/// viscosity (n = 0) so that the only departure from the incompressible
/// problem is compressibility; re_theta = 2.2727 with theta = 2/52.8 gives
/// nu = mu_inf = 0.01 (units a_inf D), hence a layer 2 sqrt(nu t) = 0.2 D
/// thick at t = 1 under a lid at y = 1 (erfc(5) ~ 1e-12: the lid does not
/// matter). The side walls are 3 D from the sampled column x = 1.75: their
/// layers and the sound from the corners (speed 1) do not reach it by t = 1.
fn stokes_case_text(ny: usize, dy_wall: f64, filt: f64) -> String {
    format!(
        r#"
[flow]
mach = 0.6
re_theta = 2.272727272727
l_over_theta = 52.8
viscosity_exponent = 0.0
wall = "isothermal"
wall_velocity = 0.05
[geometry]
kind = "box"
l_over_d = 2.0
x_in = -8.0
x_out = 10.0
y_top = 1.0
[grid]
nx_cavity = 12
nx_upstream = 16
nx_downstream = 16
ny_cavity = 12
ny_upper = {ny}
dx_corner = 0.15
dy_wall = {dy_wall}
[sponge]
outflow_width = 0.0
top_width = 0.0
strength = 0.0
[time]
t_end = 1.0
sample_dt = 0.05
[numerics]
filter = {filt}
"#
    )
}

fn stokes_case(ny: usize, dy_wall: f64, filt: f64) -> Case {
    Case::from_toml_str(&stokes_case_text(ny, dy_wall, filt), "stokes").unwrap()
}

/// Max |u/U_w - erfc(y/(2 sqrt(nu t)))| over the column nearest x = 1.75 at
/// t = 1, and the wall spacing.
fn stokes_error(ny: usize, dy_wall: f64, filt: f64) -> f64 {
    let case = stokes_case(ny, dy_wall, filt);
    let nu = case.mu_inf();
    let uw = case.flow.wall_velocity;
    let mut s = Solver::new(&case).unwrap();
    s.set_state(|_, _| [1.0, 0.0, 0.0, 1.0 / 1.4]);
    let steps = (1.0 / s.dt()).round() as usize;
    for _ in 0..steps {
        s.step().unwrap();
    }
    let t = s.time();
    let b = &s.blocks()[0];
    let i = (0..b.nx)
        .min_by(|&a, &c| (b.x[a] - 1.75).abs().total_cmp(&(b.x[c] - 1.75).abs()))
        .unwrap();
    let mut worst: f64 = 0.0;
    for j in 0..b.owned_rows() {
        let k = b.idx(i, j as isize);
        let u = b.q[1][k] / b.q[0][k] / uw;
        let y = b.y[j];
        let e = (u - erfc(y / (2.0 * (nu * t).sqrt()))).abs();
        worst = worst.max(e);
    }
    eprintln!(
        "Stokes' first problem: ny {ny} dy_wall {dy_wall} filter {filt} nu {nu:.4} t {t:.4} ({steps} steps, dt {:.3e}): max |u/U_w - erfc| = {worst:.3e}",
        s.dt()
    );
    worst
}

/// The viscous operator, filter off: the error must fall under refinement.
/// Measured (M_w = 0.05): 1.11e-4 (ny 30) and 3.71e-5 (ny 60), ratio 3.0
/// (order 1.6 in dy: the impulsive start is singular at t = 0 and the wall
/// closure is 3rd order). Compressibility: the same fine run at M_w = 0.025
/// and 0.0125 gave 2.42e-5 and 2.09e-5, so at M_w = 0.05 it contributes
/// ~1.6e-5 of U_w (falling as M_w^2: dissipative heating and the density
/// change it brings); the rest is discretisation. With a box 6.5 D wide
/// (side walls 3.25 D away) the error was 2.8e-3 and did not converge: the
/// side walls' disturbance reached the column, hence the 18 D box.
/// Tolerances: 6e-5 (1.6x the measured 3.7e-5) and a ratio above 2, which a
/// wrong viscous term, a wrong nu or a wall that does not slide all break.
#[test]
fn stokes_first_problem_matches_erfc() {
    let coarse = stokes_error(30, 0.01, 0.0);
    let fine = stokes_error(60, 0.005, 0.0);
    eprintln!(
        "Stokes' first problem, filter off: error ratio {:.2}",
        coarse / fine
    );
    assert!(fine < 6e-5, "{fine}");
    assert!(coarse / fine > 2.0, "{coarse} {fine}");
    // The default filter (0.2 per step) adds a damping at the wall closure
    // that grows with the number of steps (viscous dt ~ dy^2): measured
    // 6.9e-5 on the fine grid (2.6e-5 on the coarse one). 1.5e-4 bounds it.
    let filtered = stokes_error(60, 0.005, 0.2);
    assert!(filtered < 1.5e-4, "{filtered}");
}

/// A sliding wall is refused outside box / flat-plate geometry, naming the key.
#[test]
fn wall_velocity_is_validated() {
    let text = stokes_case_text(30, 0.01, 0.0).replace("kind = \"box\"", "kind = \"cavity\"");
    let err =
        Case::from_toml_str(&text, "stokes").expect_err("a sliding cavity wall must be refused");
    assert!(err.to_string().contains("flow.wall_velocity"), "{err}");
    let text =
        stokes_case_text(30, 0.01, 0.0).replace("wall_velocity = 0.05", "wall_velocity = 1.5");
    let err = Case::from_toml_str(&text, "stokes").expect_err("|M_w| >= 1 must be refused");
    assert!(err.to_string().contains("flow.wall_velocity"), "{err}");
}
