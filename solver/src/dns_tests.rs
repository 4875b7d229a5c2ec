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
        s.advance_step().unwrap();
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
        s.advance_step().unwrap();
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
        s.advance_step().unwrap();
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
        one.advance_step().unwrap();
        two.advance_step().unwrap();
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

/// The fused flux and divergence pass gives the same bits however the
/// owned rows are split into parts (each part computes the flux rows
/// beyond its ends again): parts of 1, 5 and 13 rows against one part per
/// block, over 5 steps of a disturbed cavity flow with the actuator on,
/// so that the rows at both walls, both interface sides and the part ends
/// all take part.
#[test]
fn flux_parts_do_not_change_the_bits() {
    let case = small_cavity("adiabatic");
    let run = |part: Option<usize>| {
        let mut s = Solver::new(&case).unwrap();
        s.part_rows = part;
        s.set_actuation(0.05);
        for _ in 0..5 {
            s.advance_step().unwrap();
        }
        s.blocks()
            .iter()
            .flat_map(|b| b.q.iter().flat_map(|f| f.iter().map(|x| x.to_bits())))
            .collect::<Vec<u64>>()
    };
    let one = run(Some(usize::MAX));
    for part in [1, 5, 13] {
        assert!(run(Some(part)) == one, "parts of {part} rows");
    }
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

/// Value and gradient, for exact derivatives of the fluxes (forward-mode
/// differentiation to first order of expressions built from exact jets).
#[derive(Clone, Copy)]
struct J(f64, f64, f64);
impl std::ops::Add for J {
    type Output = J;
    fn add(self, o: J) -> J {
        J(self.0 + o.0, self.1 + o.1, self.2 + o.2)
    }
}
impl std::ops::Sub for J {
    type Output = J;
    fn sub(self, o: J) -> J {
        J(self.0 - o.0, self.1 - o.1, self.2 - o.2)
    }
}
impl std::ops::Mul for J {
    type Output = J;
    fn mul(self, o: J) -> J {
        J(
            self.0 * o.0,
            self.1 * o.0 + self.0 * o.1,
            self.2 * o.0 + self.0 * o.2,
        )
    }
}
impl std::ops::Div for J {
    type Output = J;
    fn div(self, o: J) -> J {
        let q = self.0 / o.0;
        J(q, (self.1 - q * o.1) / o.0, (self.2 - q * o.2) / o.0)
    }
}
impl J {
    fn c(v: f64) -> J {
        J(v, 0.0, 0.0)
    }
    fn s(self, k: f64) -> J {
        J(self.0 * k, self.1 * k, self.2 * k)
    }
    fn powf(self, n: f64) -> J {
        let v = self.0.powf(n);
        let d = n * self.0.powf(n - 1.0);
        J(v, d * self.1, d * self.2)
    }
}

/// c + A X(kx x + a) Y(ky y + b), X and Y sin or cos: the field's jet and
/// the jets of its x and y derivatives.
struct Mf {
    c: f64,
    amp: f64,
    kx: f64,
    a: f64,
    xsin: bool,
    ky: f64,
    b: f64,
    ysin: bool,
}
fn trig(sin: bool, z: f64) -> (f64, f64, f64) {
    if sin {
        (z.sin(), z.cos(), -z.sin())
    } else {
        (z.cos(), -z.sin(), -z.cos())
    }
}
impl Mf {
    fn eval(&self, x: f64, y: f64) -> (J, J, J) {
        let (x0, x1, x2) = trig(self.xsin, self.kx * x + self.a);
        let (y0, y1, y2) = trig(self.ysin, self.ky * y + self.b);
        let (kx, ky, a) = (self.kx, self.ky, self.amp);
        let f = J(self.c + a * x0 * y0, a * kx * x1 * y0, a * ky * x0 * y1);
        let fx = J(
            a * kx * x1 * y0,
            a * kx * kx * x2 * y0,
            a * kx * ky * x1 * y1,
        );
        let fy = J(
            a * ky * x0 * y1,
            a * kx * ky * x1 * y1,
            a * ky * ky * x0 * y2,
        );
        (f, fx, fy)
    }
}

const MMS: [Mf; 4] = [
    Mf {
        c: 1.0,
        amp: 0.1,
        kx: 1.3,
        a: 0.4,
        xsin: true,
        ky: 0.9,
        b: 0.2,
        ysin: false,
    },
    Mf {
        c: 0.3,
        amp: 0.1,
        kx: 1.1,
        a: 0.0,
        xsin: false,
        ky: 1.2,
        b: 0.5,
        ysin: true,
    },
    Mf {
        c: 0.0,
        amp: 0.05,
        kx: 0.8,
        a: 0.3,
        xsin: true,
        ky: 1.4,
        b: 0.0,
        ysin: true,
    },
    Mf {
        c: 1.0 / 1.4,
        amp: 0.07,
        kx: 0.7,
        a: 0.1,
        xsin: false,
        ky: 1.1,
        b: 0.0,
        ysin: false,
    },
];

/// Exact dq/dt of the Navier-Stokes operator for the manufactured fields.
fn exact_rhs(x: f64, y: f64, gamma: f64, pr: f64, mu_inf: f64, n: f64) -> [f64; 4] {
    let (r, rx, ry) = MMS[0].eval(x, y);
    let (u, ux, uy) = MMS[1].eval(x, y);
    let (v, vx, vy) = MMS[2].eval(x, y);
    let (p, px, py) = MMS[3].eval(x, y);
    let g = J::c(gamma);
    let t = g * p / r;
    let tx = g * (px / r - p * rx / (r * r));
    let ty = g * (py / r - p * ry / (r * r));
    let mu = t.powf(n).s(mu_inf);
    let div = ux + vy;
    let txx = mu * (ux.s(2.0) - div.s(2.0 / 3.0));
    let tyy = mu * (vy.s(2.0) - div.s(2.0 / 3.0));
    let txy = mu * (uy + vx);
    let kap = mu.s(1.0 / ((gamma - 1.0) * pr));
    let re = p.s(1.0 / (gamma - 1.0)) + (r * (u * u + v * v)).s(0.5);
    let h = re + p;
    let f = [
        r * u,
        r * u * u + p - txx,
        r * u * v - txy,
        u * h - u * txx - v * txy - kap * tx,
    ];
    let gg = [
        r * v,
        r * u * v - txy,
        r * v * v + p - tyy,
        v * h - u * txy - v * tyy - kap * ty,
    ];
    [
        -(f[0].1 + gg[0].2),
        -(f[1].1 + gg[1].2),
        -(f[2].1 + gg[2].2),
        -(f[3].1 + gg[3].2),
    ]
}

/// Manufactured solution for the whole viscous operator (inviscid fluxes,
/// viscous stresses, heat conduction, mu ~ T^0.76) on a stretched grid
/// refined three times with the same mapping: the discrete right-hand side
/// against the exact one. Far-field penalties vanish (target = exact state)
/// and the sponge is off, so the operator alone is measured.
#[test]
fn manufactured_solution_orders() {
    let mut errs = Vec::new();
    for lvl in 0..3 {
        let f = 1usize << lvl;
        let text = case_text(
            "open_box",
            "isothermal",
            20 * f + 1,
            10 * f,
            20 * f,
            12,
            20 * f + 1,
            "",
        )
        .replace("re_theta = 56.8", "re_theta = 1.0")
        .replace(
            "dx_corner = 0.03",
            &format!("dx_corner = {}", 0.06 / f as f64),
        )
        .replace("dy_wall = 0.02", &format!("dy_wall = {}", 0.08 / f as f64))
        .replace("strength = 2.0", "strength = 0.0")
        .replace("sample_dt = 0.05", "sample_dt = 0.5");
        let case = Case::from_toml_str(&text, "mms").unwrap();
        let (gamma, pr, n) = (
            case.flow.gamma,
            case.flow.prandtl,
            case.flow.viscosity_exponent,
        );
        let mu_inf = case.mu_inf();
        let mut s = Solver::new(&case).unwrap();
        s.set_state(|x, y| {
            [
                MMS[0].eval(x, y).0.0,
                MMS[1].eval(x, y).0.0,
                MMS[2].eval(x, y).0.0,
                MMS[3].eval(x, y).0.0,
            ]
        });
        s.set_target_to_state();
        s.eval_rhs();
        let b = &s.blocks()[0];
        let (mut linf, mut l2, mut cnt, mut l2i, mut cnti) = (0.0_f64, 0.0, 0.0, 0.0, 0.0);
        for j in 0..b.ny {
            for i in 0..b.nx {
                let ex = exact_rhs(b.x[i], b.y[j], gamma, pr, mu_inf, n);
                let k = b.idx(i, j as isize);
                let e = (0..4)
                    .map(|c| (b.k[c][k] - ex[c]).abs())
                    .fold(0.0, f64::max);
                linf = linf.max(e);
                l2 += e * e;
                cnt += 1.0;
                // Interior: away from the 6 boundary-closure rows/columns.
                if i >= 6 && i + 6 < b.nx && j >= 6 && j + 6 < b.ny {
                    l2i += e * e;
                    cnti += 1.0;
                }
            }
        }
        errs.push((linf, (l2 / cnt).sqrt(), (l2i / cnti).sqrt(), b.nx, b.ny));
    }
    for w in errs.windows(2) {
        let o = |a: f64, b: f64| (a / b).log2();
        eprintln!(
            "MMS {}x{} -> {}x{}: Linf {:.3e}->{:.3e} (order {:.2}), L2 {:.3e}->{:.3e} (order {:.2}), interior L2 order {:.2}",
            w[0].3,
            w[0].4,
            w[1].3,
            w[1].4,
            w[0].0,
            w[1].0,
            o(w[0].0, w[1].0),
            w[0].1,
            w[1].1,
            o(w[0].1, w[1].1),
            o(w[0].2, w[1].2)
        );
    }
    let last = (errs[1].2 / errs[2].2).log2();
    assert!(last >= 3.5, "interior L2 order {last}");
}

/// Section 3.1's checks on the small cavity over a short horizon: the
/// sensor response to small forcing (baseline removed) is additive and
/// homogeneous.
#[test]
fn small_forcing_is_linear() {
    // A probe just downstream of the actuator: within 60 steps the forcing
    // has not yet reached the wall sensor.
    let extra = "[[probes]]\nname = \"shear\"\nx = 0.4\ny = 0.05\n";
    let case = Case::from_toml_str(
        &case_text("cavity", "isothermal", 40, 20, 30, 24, 40, extra),
        "lin",
    )
    .unwrap();
    let n = 60;
    let u1: Vec<f64> = (0..n).map(|k| 1e-3 * (0.3 * k as f64).sin()).collect();
    let u2: Vec<f64> = (0..n).map(|k| if k < 10 { 1e-3 } else { 0.0 }).collect();
    let run = |u: &dyn Fn(usize) -> f64| {
        let mut s = Solver::new(&case).unwrap();
        let mut y = Vec::with_capacity(n);
        for k in 0..n {
            s.set_actuation(u(k));
            s.advance_step().unwrap();
            y.push(s.probe_values()[1]);
        }
        y
    };
    let y0 = run(&|_| 0.0);
    let ya = run(&|k| u1[k]);
    let yb = run(&|k| u2[k]);
    let yab = run(&|k| u1[k] + u2[k]);
    let y2a = run(&|k| 2.0 * u1[k]);
    let d = |y: &[f64]| y.iter().zip(&y0).map(|(a, b)| a - b).collect::<Vec<f64>>();
    let (da, db, dab, d2a) = (d(&ya), d(&yb), d(&yab), d(&y2a));
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let add_err = norm(
        &dab.iter()
            .zip(da.iter().zip(&db))
            .map(|(s, (a, b))| s - a - b)
            .collect::<Vec<_>>(),
    ) / norm(&dab);
    let hom_err = norm(
        &d2a.iter()
            .zip(&da)
            .map(|(s, a)| s - 2.0 * a)
            .collect::<Vec<_>>(),
    ) / norm(&d2a);
    eprintln!(
        "linearity: additivity error {add_err:e}, homogeneity error {hom_err:e}, response norm {:e}",
        norm(&dab)
    );
    assert!(norm(&dab) > 0.0);
    // Measured 1.5e-5 and 1.2e-5 (nonlinear terms, relative size ~ the
    // forcing amplitude times the short horizon); 1e-3 leaves margin.
    assert!(add_err < 1e-3 && hom_err < 1e-3, "{add_err} {hom_err}");
}

/// An acoustic pulse in gas at rest in an open box (characteristic edges
/// and sponges on all sides): the pressure disturbance left once the pulse
/// has left, relative to its initial peak.
#[test]
fn acoustic_pulse_leaves_the_open_box() {
    let text = case_text("open_box", "isothermal", 41, 30, 60, 12, 61, "")
        .replace("dx_corner = 0.03", "dx_corner = 0.05")
        .replace("dy_wall = 0.02", "dy_wall = 0.05")
        .replace("outflow_width = 1.5", "outflow_width = 1.0")
        .replace("top_width = 1.0", "top_width = 0.8")
        .replace("inflow_width = 0.0", "")
        .replace("[sponge]", "[sponge]\ninflow_width = 0.8");
    let case = Case::from_toml_str(&text, "pulse").unwrap();
    let mut s = Solver::new(&case).unwrap();
    let amp = 1e-3;
    s.set_state(|x, y| {
        let b = amp * (-((x - 1.5).powi(2) + (y - 1.5).powi(2)) / 0.08).exp();
        [1.0 + b, 0.0, 0.0, (1.0 + 1.4 * b) / 1.4]
    });
    let p0 = max_pressure_dev(&s);
    // Sound crosses the 6.5 x 3 box in about 6.5 D/a; run to t = 10.
    let steps = (10.0 / s.dt()).ceil() as usize;
    for _ in 0..steps {
        s.advance_step().unwrap();
    }
    let left = max_pressure_dev(&s) / p0;
    eprintln!(
        "acoustic pulse: peak {p0:e}; max disturbance left at t = {:.2}: {:.3e} of the peak",
        s.time(),
        left
    );
    // Measured 6.1e-4 of the peak (aim: under 1%); 3e-3 leaves margin for
    // platform round-off while still catching a reflecting edge (~1e-1).
    assert!(left < 3e-3, "{left}");
}
