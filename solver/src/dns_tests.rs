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
