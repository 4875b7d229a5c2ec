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
        s.advance_step().unwrap();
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

/// The open box of the pulse test: uniform spacing 0.05, characteristic
/// edges and sponges SPONGE_W wide on all four sides around the compared
/// interior -0.7 <= x <= 4, SPONGE_W <= y <= SPONGE_W + 1.4; widened by `w`
/// on every side with the same spacing (w a multiple of 0.05), so its points
/// over the small box coincide with the small box's, shifted by w in y (the
/// box starts at y = 0).
/// Sponge width (D) of the pulse test: the cavity cases use 2.5-3 D with
/// the same strength 2 and cubic ramp. Measured reflection (max |p - p_ref|
/// over the interior, relative to the pulse amplitude; 2.6 D larger
/// reference): 1.87e-2 with 0.8 D, 5.2e-3 with 1.6 D, 2.94e-3 with 2.0 D,
/// 1.73e-3 with 2.5 D. Stronger sponges reflect more at their own onset
/// (0.8 D wide: 1.77e-2 with strength 0, 2.1e-2 with 6, 3.5e-2 with 20,
/// quadratic ramp): the pulse's wavelength (~1 D) needs a ramp wider than
/// itself.
const SPONGE_W: f64 = 2.0;

fn open_box(w: f64) -> Case {
    let n = (w / 0.05).round() as usize;
    let text = format!(
        r#"
[flow]
mach = 0.6
re_theta = 56.8
l_over_theta = 52.8
wall = "isothermal"
[geometry]
kind = "open_box"
l_over_d = 2.0
x_in = {x_in}
x_out = {x_out}
y_top = {y_top}
[grid]
nx_cavity = 41
nx_upstream = {nup}
nx_downstream = {ndn}
ny_cavity = 12
ny_upper = {nyu}
dx_corner = 0.05
dy_wall = 0.05
[sponge]
inflow_width = {sw}
outflow_width = {sw}
top_width = {sw}
strength = 2.0
[time]
t_end = 1.0
sample_dt = 0.05
"#,
        sw = SPONGE_W,
        x_in = -0.7 - SPONGE_W - w,
        x_out = 4.0 + SPONGE_W + w,
        y_top = 1.4 + 2.0 * SPONGE_W + 2.0 * w,
        nup = ((0.7 + SPONGE_W) / 0.05).round() as usize + n,
        ndn = ((2.0 + SPONGE_W) / 0.05).round() as usize + n,
        nyu = ((1.4 + 2.0 * SPONGE_W) / 0.05).round() as usize + 1 + 2 * n,
    );
    Case::from_toml_str(&text, "pulse").unwrap()
}

fn pressure(b: &cavity_solver::block::Block, i: usize, j: usize) -> f64 {
    let k = b.idx(i, j as isize);
    let q = |c: usize| b.q[c][k];
    0.4 * (q(3) - 0.5 * (q(1) * q(1) + q(2) * q(2)) / q(0))
}

/// The pulse in the open box against the same pulse in a box 2.6 D larger
/// on every side, compared at every step over the small box's unsponged
/// interior -0.7 <= x <= 4, W <= y <= W + 1.4 (W = SPONGE_W), up to t = 5.
/// Any difference there is what the small box's edges and sponges send
/// back. The large box's own reflection cannot be back by then: the pulse
/// (half-width 0.74 D, where exp(-r^2/0.08) < 1e-3) starts 0.7 D from the
/// compared region's bottom and top; its front reaches the large box's
/// sponges (2.6 D beyond the region) after 0.7 + 2.6 - 0.74 and needs 2.6
/// more to come back to the compared region: t ~ 5.16 > 5.
#[test]
fn acoustic_pulse_matches_larger_domain() {
    let w = 2.6;
    let mut small = Solver::new(&open_box(0.0)).unwrap();
    let mut big = Solver::new(&open_box(w)).unwrap();
    assert_eq!(small.dt(), big.dt(), "same spacing must give the same dt");
    let amp = 1e-3;
    let pulse = |x: f64, y: f64| {
        let b = amp * (-((x - 1.5).powi(2) + (y - 0.7 - SPONGE_W).powi(2)) / 0.08).exp();
        [1.0 + b, 0.0, 0.0, (1.0 + 1.4 * b) / 1.4]
    };
    small.set_state(pulse);
    big.set_state(|x, y| pulse(x, y - w));
    let n = (w / 0.05).round() as usize;
    let (bs, bb) = (&small.blocks()[0], &big.blocks()[0]);
    let cols: Vec<usize> = (0..bs.nx)
        .filter(|&i| bs.x[i] >= -0.7 - 1e-9 && bs.x[i] <= 4.0 + 1e-9)
        .collect();
    let rows: Vec<usize> = (0..bs.ny)
        .filter(|&j| bs.y[j] >= SPONGE_W - 1e-9 && bs.y[j] <= SPONGE_W + 1.4 + 1e-9)
        .collect();
    for &i in &cols {
        assert!(
            (bs.x[i] - bb.x[i + n]).abs() < 1e-12,
            "x grids differ at {i}"
        );
    }
    for &j in &rows {
        assert!(
            (bs.y[j] + w - bb.y[j + n]).abs() < 1e-12,
            "y grids differ at {j}"
        );
    }
    let p_amp = amp;
    let steps = (5.0 / small.dt()).floor() as usize;
    let (mut worst, mut t_worst): (f64, f64) = (0.0, 0.0);
    for _ in 0..steps {
        small.advance_step().unwrap();
        big.advance_step().unwrap();
        let (bs, bb) = (&small.blocks()[0], &big.blocks()[0]);
        for &j in &rows {
            for &i in &cols {
                let d = (pressure(bs, i, j) - pressure(bb, i + n, j + n)).abs();
                if d > worst {
                    worst = d;
                    t_worst = small.time();
                }
            }
        }
    }
    let rel = worst / p_amp;
    eprintln!(
        "acoustic pulse vs {w} D larger domain up to t = {:.2} ({steps} steps): max |p - p_ref| in the interior = {rel:.3e} of the pulse amplitude (at t = {t_worst:.2})",
        small.time()
    );
    // Measured 2.94e-3 of the amplitude with 2 D sponges (max at the end,
    // t = 5, as the pulse's 2D tail drains through the edges); 2.51e-3 with
    // the sponge strength at 0: at 2.7 D from the pulse the characteristic
    // edge condition alone sends back a quarter of a percent, and the
    // sponge (there for the vortices leaving the cavity cases) neither helps
    // nor harms the acoustics. Closed by walls instead (kind = "box"):
    // 7.2e-2. The aim is under 1%; 5e-3 (1.7x the measurement) fails for a
    // reflecting edge.
    assert!(rel < 5e-3, "{rel}");
}
