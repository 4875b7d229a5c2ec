//! Issue 3, test 7: over a flat plate (no cavity) the momentum thickness
//! grows as the Blasius layer does. The run starts from a *parallel* layer
//! (the inflow profile copied along the whole plate, v = 0), so the growth
//! theta ~ sqrt(x) has to be produced by the solver, not inherited from the
//! initial state.

use cavity_solver::blasius::{WallThermal, compressible_blasius};
use cavity_solver::case::Case;
use cavity_solver::solver::Solver;

/// M = 0.3 (small), theta = 1/26.4 = 2/52.8 at x = 0 with Re_theta = 56.8
/// (the paper's inflow layer); 2.5 D of plate.
const PLATE: &str = r#"
[flow]
mach = 0.3
re_theta = 56.8
l_over_theta = 26.4
wall = "isothermal"

[geometry]
kind = "flat_plate"
l_over_d = 1.0
x_in = -0.75
x_out = 1.75
y_top = 1.2

[grid]
nx_cavity = 24
nx_upstream = 18
nx_downstream = 18
ny_cavity = 12
ny_upper = 40
dx_corner = 0.04
dy_wall = 0.005

[sponge]
outflow_width = 0.0
top_width = 0.3
strength = 2.0

[time]
t_end = 1.0
sample_dt = 0.1
"#;

/// Momentum thickness of the column nearest x, with the edge state taken at
/// y_edge (below the top sponge): trapezoid over the stretched rows.
fn theta_at(s: &Solver, x: f64, y_edge: f64) -> (f64, f64) {
    let b = &s.blocks()[0];
    let i = (0..b.nx)
        .min_by(|&a, &c| (b.x[a] - x).abs().total_cmp(&(b.x[c] - x).abs()))
        .unwrap();
    let je = b.y.partition_point(|&y| y <= y_edge) - 1;
    let rho = |j: usize| b.q[0][b.idx(i, j as isize)];
    let u = |j: usize| b.q[1][b.idx(i, j as isize)] / rho(j);
    let (re, ue) = (rho(je), u(je));
    let f = |j: usize| rho(j) * u(j) / (re * ue) * (1.0 - u(j) / ue);
    let th = (0..je)
        .map(|j| 0.5 * (f(j) + f(j + 1)) * (b.y[j + 1] - b.y[j]))
        .sum();
    (b.x[i], th)
}

#[test]
fn momentum_thickness_grows_as_blasius() {
    let case = Case::from_toml_str(PLATE, "plate.toml").unwrap();
    let mut s = Solver::new(&case).unwrap();
    let m = case.flow.mach;
    let bl = compressible_blasius(
        m,
        1.4,
        0.72,
        0.76,
        WallThermal::Isothermal {
            t_wall_over_t_edge: 1.0,
        },
    )
    .unwrap();
    let re = case.re_d();
    let x_le = bl.x_for_theta(case.theta(), re);
    let x_in = case.geometry.x_in;
    // Parallel layer: the inflow profile everywhere.
    s.set_state(|_x, y| {
        let (u, _, t) = bl.sample(x_le + x_in, y.max(0.0), re);
        [1.0 / t, m * u, 0.0, 1.0 / 1.4]
    });
    let stations = [-0.25, 0.25, 0.75, 1.25];
    let blasius = |x: f64| bl.theta_over_delta_ref() * ((x + x_le) / re).sqrt();
    // The parallel start is far from Blasius downstream (theta constant
    // instead of ~ sqrt(x): -18% at x = 1.25), so the check below can fail.
    let (xs, th0) = theta_at(&s, 1.25, 0.8);
    assert!(th0 / blasius(xs) - 1.0 < -0.15, "{}", th0 / blasius(xs));
    // 12 time units = 1.4 flow-through times of the 2.5 D plate at U = 0.3.
    // Measured (2400 points): errors below 0.5% from t = 10, below 0.15%
    // at t = 12.8 and after, to t = 16.
    let t_run = 12.0;
    let n = (t_run / s.dt()).round() as u64;
    let started = std::time::Instant::now();
    for k in 1..=n {
        s.advance_step().unwrap();
        if k % (n / 10).max(1) == 0 || k == n {
            let errs: Vec<String> = stations
                .iter()
                .map(|&x| {
                    let (xs, th) = theta_at(&s, x, 0.8);
                    format!("{xs:.3}:{:+.4}", th / blasius(xs) - 1.0)
                })
                .collect();
            eprintln!(
                "t = {:.2}: theta/theta_Blasius - 1 at {}",
                s.time(),
                errs.join(" ")
            );
        }
    }
    eprintln!(
        "{n} steps, {} points, {:.1} s",
        s.points(),
        started.elapsed().as_secs_f64()
    );
    for &x in &stations {
        let (xs, th) = theta_at(&s, x, 0.8);
        let err = th / blasius(xs) - 1.0;
        // The issue's criterion: within 3% of Blasius.
        assert!(
            err.abs() < 0.03,
            "x = {xs}: theta = {th:.5}, Blasius {:.5} ({err:+.4})",
            blasius(xs)
        );
    }
}
