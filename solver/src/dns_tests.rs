//! Verification tests of the DNS (small grids; measured numbers printed).

use crate::case::Case;
use crate::solver::Solver;

#[allow(clippy::too_many_arguments)]
/// A small case; `kind`, `wall` and grid sizes vary per test.
fn case_text(
    kind: &str,
    wall: &str,
    nxc: usize,
    nup: usize,
    ndn: usize,
    nyc: usize,
    nyu: usize,
    extra: &str,
) -> String {
    format!(
        r#"
[flow]
mach = 0.6
re_theta = 56.8
l_over_theta = 52.8
wall = "{wall}"
[geometry]
kind = "{kind}"
l_over_d = 2.0
x_in = -1.5
x_out = 5.0
y_top = 3.0
[grid]
nx_cavity = {nxc}
nx_upstream = {nup}
nx_downstream = {ndn}
ny_cavity = {nyc}
ny_upper = {nyu}
dx_corner = 0.03
dy_wall = 0.02
[sponge]
outflow_width = 1.5
top_width = 1.0
strength = 2.0
[time]
t_end = 1.0
sample_dt = 0.05
{extra}
"#
    )
}

fn small_cavity(wall: &str) -> Case {
    Case::from_toml_str(
        &case_text("cavity", wall, 40, 20, 30, 24, 40, ""),
        "test-cavity",
    )
    .unwrap()
}

#[test]
fn cavity_runs_and_probes() {
    let case = small_cavity("isothermal");
    let mut s = Solver::new(&case).unwrap();
    let p0 = s.probe_values();
    for _ in 0..50 {
        s.step().unwrap();
    }
    let p1 = s.probe_values();
    eprintln!(
        "dt {} steps/sample {} sensor p {} -> {} names {:?}",
        s.dt(),
        s.steps_per_sample(),
        p0[0],
        p1[0],
        s.probe_names()
    );
    assert!((p0[0] - 1.0 / 1.4).abs() < 1e-12);
    assert!(p1[0].is_finite() && (p1[0] - 1.0 / 1.4).abs() < 0.05);
}

/// Uniform flow through the whole stretched two-block cavity grid (slip
/// walls; the target state is the same uniform flow) stays uniform.
#[test]
fn free_stream_preservation_two_blocks() {
    let case = small_cavity("slip");
    let mut s = Solver::new(&case).unwrap();
    let m = case.flow.mach;
    s.set_state(|_, _| [1.0, m, 0.0, 1.0 / 1.4]);
    s.set_target_to_state();
    for _ in 0..20 {
        s.step().unwrap();
    }
    let mut worst: f64 = 0.0;
    for b in s.blocks() {
        for j in 0..b.owned_rows() {
            for i in 0..b.nx {
                let k = b.idx(i, j as isize);
                worst = worst
                    .max((b.q[0][k] - 1.0).abs())
                    .max((b.q[1][k] - m).abs())
                    .max(b.q[2][k].abs());
            }
        }
    }
    eprintln!("free-stream preservation: max deviation after 20 steps {worst:e}");
    assert!(worst < 1e-12, "{worst}");
}

fn max_pressure_dev(s: &Solver) -> f64 {
    let mut w: f64 = 0.0;
    for b in s.blocks() {
        for j in 0..b.owned_rows() {
            for i in 0..b.nx {
                let k = b.idx(i, j as isize);
                let p =
                    0.4 * (b.q[3][k] - 0.5 * (b.q[1][k].powi(2) + b.q[2][k].powi(2)) / b.q[0][k]);
                w = w.max((p - 1.0 / 1.4).abs());
            }
        }
    }
    w
}

/// A closed adiabatic box (uniform grid, so the index-space filter is
/// conservative in the same quadrature as the SBP operator) with an initial
/// pressure and shear disturbance: total mass and energy stay constant.
#[test]
fn closed_adiabatic_box_conserves_mass_and_energy() {
    // Uniform grid: dx_corner = L/(n-1) makes the sin^2 segment uniform and
    // the sinh segments uniform when n dx equals their length.
    let text = case_text("box", "adiabatic", 41, 30, 60, 12, 61, "")
        .replace("dx_corner = 0.03", "dx_corner = 0.05")
        .replace("dy_wall = 0.02", "dy_wall = 0.05");
    let case = Case::from_toml_str(&text, "box").unwrap();
    let mut s = Solver::new(&case).unwrap();
    s.set_state(|x, y| {
        let r2 = (x - 1.0).powi(2) + (y - 1.5).powi(2);
        let bump = (-r2 / 0.1).exp();
        [
            1.0 + 0.05 * bump,
            0.1 * (3.0 * y).sin() * bump,
            0.05 * bump,
            (1.0 + 0.1 * bump) / 1.4,
        ]
    });
    let t0 = s.totals();
    for _ in 0..100 {
        s.step().unwrap();
    }
    let t1 = s.totals();
    let dm = ((t1[0] - t0[0]) / t0[0]).abs();
    let de = ((t1[3] - t0[3]) / t0[3]).abs();
    eprintln!(
        "closed box, 100 steps: relative change of mass {dm:e}, energy {de:e}; pressure disturbance now {:e}",
        max_pressure_dev(&s)
    );
    // Round-off accumulated over 100 steps of ~1e4 points: measured ~1e-15.
    assert!(dm < 1e-13 && de < 1e-13, "{dm} {de}");
}

/// The same rectangle as one block and as two blocks split along a grid row
/// agree to round-off (the interface is a halo exchange, not an
/// approximation).
#[test]
fn single_block_equals_split_blocks() {
    let text = case_text("box", "isothermal", 30, 15, 25, 12, 40, "");
    let case = Case::from_toml_str(&text, "box").unwrap();
    let init = |x: f64, y: f64| {
        let r2 = (x - 0.5).powi(2) + (y - 1.0).powi(2);
        let bump = (-r2 / 0.2).exp();
        [
            1.0 + 0.05 * bump,
            0.1 * bump * y,
            -0.05 * bump * x,
            (1.0 + 0.1 * bump) / 1.4,
        ]
    };
    let mut one = Solver::new(&case).unwrap();
    let mut two = Solver::new_split(&case, 17).unwrap();
    one.set_state(init);
    two.set_state(init);
    for _ in 0..30 {
        one.step().unwrap();
        two.step().unwrap();
    }
    let a = &one.blocks()[0];
    let (hi, lo) = (&two.blocks()[0], &two.blocks()[1]);
    let mut worst: f64 = 0.0;
    for j in 0..a.ny {
        for i in 0..a.nx {
            let ka = a.idx(i, j as isize);
            let (b, kb) = if j >= 17 {
                (hi, hi.idx(i, j as isize - 17))
            } else {
                (lo, lo.idx(i, j as isize))
            };
            for c in 0..4 {
                worst = worst.max((a.q[c][ka] - b.q[c][kb]).abs());
            }
        }
    }
    eprintln!(
        "single vs split block after 30 steps: max difference {worst:e}, disturbance {:e}",
        max_pressure_dev(&one)
    );
    assert!(worst < 1e-13, "{worst}");
}

/// Paper grid (240 x 96 cavity, 1008 x 384 upper): ns per point per RK
/// stage with 1 and 2 threads. Run with --ignored (takes ~a minute).
#[test]
#[ignore]
fn bench_paper_grid() {
    let text = case_text("cavity", "isothermal", 240, 250, 518, 96, 384, "")
        .replace("x_in = -1.5", "x_in = -3.0")
        .replace("x_out = 5.0", "x_out = 10.0")
        .replace("y_top = 3.0", "y_top = 8.0")
        .replace("dx_corner = 0.03", "dx_corner = 0.004")
        .replace("dy_wall = 0.02", "dy_wall = 0.002")
        .replace("sample_dt = 0.05", "sample_dt = 0.01");
    let case = Case::from_toml_str(&text, "paper").unwrap();
    let t1 = crate::solver::bench_rhs(&case, 1, 40).unwrap();
    let t2 = crate::solver::bench_rhs(&case, 2, 40).unwrap();
    eprintln!(
        "paper grid: {t1:.1} ns/point/stage on 1 thread, {t2:.1} on 2 threads, speed-up {:.2}",
        t1 / t2
    );
}
