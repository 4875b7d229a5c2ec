//! Laminar compressible flat-plate boundary layer: the similarity solution,
//! integrated numerically (the inflow profile of the cavity DNS).
//!
//! Levy-Lees / Illingworth-Stewartson form with constant edge conditions
//! (White, *Viscous Fluid Flow*, Sec. 7-3): with xi = rho_e mu_e U_e x and
//! eta = U_e / sqrt(2 xi) * int_0^y rho dy,
//!
//! ```text
//! (C f'')' + f f'' = 0
//! (C g' / Pr)' + f g' + (gamma - 1) M^2 C f''^2 = 0
//! ```
//!
//! where f' = u/U_e, g = T/T_e and C = rho mu / (rho_e mu_e) = g^(n - 1) for
//! mu ~ T^n at constant pressure across the layer. Boundary conditions:
//! f(0) = f'(0) = 0, g(0) = T_w/T_e (isothermal) or g'(0) = 0 (adiabatic),
//! f'(inf) = 1, g(inf) = 1. Solved by Newton shooting on the two unknown wall
//! values (f''(0) and g'(0) or g(0)), classical RK4 with a fine fixed step.
//! The physical height is y = sqrt(2 nu_e x / U_e) * int_0^eta g d eta, and
//! v/U_e = sqrt(nu_e / (2 U_e x)) * (f' Y - g f), Y = int_0^eta g, which
//! satisfies d(rho u)/dx + d(rho v)/dy = 0 exactly.

use thiserror::Error;

#[derive(Debug, Error)]
pub enum BlasiusError {
    #[error("boundary-layer input {name} = {value}: expected {expected}")]
    BadInput {
        name: &'static str,
        value: f64,
        expected: &'static str,
    },
    #[error(
        "the boundary-layer shooting did not converge after {iterations} Newton iterations \
         (residual {residual:e}); M = {mach}, wall = {wall}"
    )]
    NoConvergence {
        iterations: usize,
        residual: f64,
        mach: f64,
        wall: String,
    },
}

/// Thermal condition at the plate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WallThermal {
    Adiabatic,
    Isothermal { t_wall_over_t_edge: f64 },
}

/// Outer edge of the similarity variable. In this (sqrt 2) scaling the layer's
/// 99% edge is near eta = 3.5 for incompressible flow; 12 leaves f' - 1 below
/// round-off even for a hot wall that thickens the layer.
const ETA_MAX: f64 = 12.0;
/// RK4 step in eta; the truncation error (~h^4) is far below the 1e-5 accuracy
/// the tests check.
const H: f64 = 2.0e-3;

/// State along eta: [f, f', s = C f'', g, q = C g'/Pr, Y = int g].
type State = [f64; 6];

#[derive(Debug, Clone)]
struct Params {
    gm1_m2: f64,
    prandtl: f64,
    visc_exponent: f64,
}

impl Params {
    fn chapman(&self, g: f64) -> f64 {
        g.powf(self.visc_exponent - 1.0)
    }
    fn rhs(&self, z: &State) -> State {
        let [f, p, s, g, q, _] = *z;
        let c = self.chapman(g);
        [
            p,
            s / c,
            -f * s / c,
            self.prandtl * q / c,
            -f * self.prandtl * q / c - self.gm1_m2 * s * s / c,
            g,
        ]
    }
}

/// The similarity solution tabulated on a uniform eta grid.
#[derive(Debug, Clone)]
pub struct BlasiusProfile {
    params: Params,
    /// states at eta_k = k H
    states: Vec<State>,
    derivs: Vec<State>,
    theta_ref: f64,
    delta_star_ref: f64,
}

/// Integrates from the wall; None if the state leaves the physical range
/// (non-positive temperature, non-finite values), which Newton treats as a
/// step too long.
fn integrate(p: &Params, z0: State, keep: bool) -> Option<(State, Vec<State>)> {
    let n = (ETA_MAX / H).round() as usize;
    let mut z = z0;
    let mut out = Vec::new();
    if keep {
        out.reserve(n + 1);
        out.push(z);
    }
    let add = |a: &State, b: &State, w: f64| -> State {
        let mut r = *a;
        for i in 0..6 {
            r[i] += w * b[i];
        }
        r
    };
    for _ in 0..n {
        let k1 = p.rhs(&z);
        let z2 = add(&z, &k1, 0.5 * H);
        if z2[3] <= 0.0 {
            return None;
        }
        let k2 = p.rhs(&z2);
        let z3 = add(&z, &k2, 0.5 * H);
        if z3[3] <= 0.0 {
            return None;
        }
        let k3 = p.rhs(&z3);
        let z4 = add(&z, &k3, H);
        if z4[3] <= 0.0 {
            return None;
        }
        let k4 = p.rhs(&z4);
        for i in 0..6 {
            z[i] += H / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        if !(z.iter().all(|v| v.is_finite()) && z[3] > 0.0) {
            return None;
        }
        if keep {
            out.push(z);
        }
    }
    Some((z, out))
}

/// Wall state from the two shooting unknowns.
fn wall_state(wall: WallThermal, a: f64, b: f64, p: &Params) -> State {
    match wall {
        // unknowns: s(0) = C_w f''(0), q(0) = C_w g'(0)/Pr
        WallThermal::Isothermal { t_wall_over_t_edge } => [0.0, 0.0, a, t_wall_over_t_edge, b, 0.0],
        // unknowns: s(0), g(0)
        WallThermal::Adiabatic => {
            let _ = p;
            [0.0, 0.0, a, b, 0.0, 0.0]
        }
    }
}

fn residual(wall: WallThermal, a: f64, b: f64, p: &Params) -> Option<[f64; 2]> {
    let (z, _) = integrate(p, wall_state(wall, a, b, p), false)?;
    Some([z[1] - 1.0, z[3] - 1.0])
}

/// Solves the compressible similarity equations for the given edge Mach
/// number, ratio of specific heats, Prandtl number, viscosity exponent n
/// (mu ~ T^n; 0 is constant viscosity) and wall condition.
pub fn compressible_blasius(
    mach_edge: f64,
    gamma: f64,
    prandtl: f64,
    visc_exponent: f64,
    wall: WallThermal,
) -> Result<BlasiusProfile, BlasiusError> {
    check_inputs(mach_edge, gamma, prandtl, visc_exponent, wall)?;
    let params = Params {
        gm1_m2: (gamma - 1.0) * mach_edge * mach_edge,
        prandtl,
        visc_exponent,
    };
    let (a, b) = shoot(wall, &params, mach_edge)?;
    Ok(profile(params, wall, a, b))
}

/// The inputs lie in the ranges the similarity solution is made for.
fn check_inputs(
    mach_edge: f64,
    gamma: f64,
    prandtl: f64,
    visc_exponent: f64,
    wall: WallThermal,
) -> Result<(), BlasiusError> {
    let bad = |name, value, expected| {
        Err(BlasiusError::BadInput {
            name,
            value,
            expected,
        })
    };
    if !(mach_edge.is_finite() && (0.0..=5.0).contains(&mach_edge)) {
        return bad("mach_edge", mach_edge, "a number in [0, 5]");
    }
    if !(gamma.is_finite() && gamma > 1.0 && gamma <= 5.0 / 3.0) {
        return bad("gamma", gamma, "a number in (1, 5/3]");
    }
    if !(prandtl.is_finite() && prandtl > 0.0 && prandtl <= 10.0) {
        return bad("prandtl", prandtl, "a number in (0, 10]");
    }
    if !(visc_exponent.is_finite() && (0.0..=2.0).contains(&visc_exponent)) {
        return bad("visc_exponent", visc_exponent, "a number in [0, 2]");
    }
    if let WallThermal::Isothermal { t_wall_over_t_edge } = wall
        && !(t_wall_over_t_edge.is_finite()
            && t_wall_over_t_edge > 0.05
            && t_wall_over_t_edge <= 20.0)
    {
        return bad(
            "t_wall_over_t_edge",
            t_wall_over_t_edge,
            "a number in (0.05, 20]",
        );
    }
    Ok(())
}

/// The starting values (a, b) of the two unknowns at the wall and their
/// residual: None when even the shrunk guesses leave the physical range.
fn start(wall: WallThermal, params: &Params) -> (f64, f64, Option<[f64; 2]>) {
    let prandtl = params.prandtl;
    // Starting guesses: the incompressible f''(0) (this scaling: 0.4696) times
    // the wall Chapman-Rubesin factor, and the recovery temperature.
    let t_rec = 1.0 + prandtl.sqrt() * 0.5 * params.gm1_m2;
    let (mut a, mut b) = match wall {
        WallThermal::Isothermal { t_wall_over_t_edge } => {
            let c = params.chapman(t_wall_over_t_edge);
            // heat flux from the Reynolds analogy: g'(0) ~ (T_rec - T_w) * 0.47 Pr^(1/3)
            let gp = (t_wall_over_t_edge - t_rec) * 0.47 * prandtl.powf(1.0 / 3.0)
                / t_wall_over_t_edge.max(0.1);
            (0.4696 * c.sqrt(), c * gp / prandtl)
        }
        WallThermal::Adiabatic => (0.4696 * params.chapman(t_rec).sqrt(), t_rec),
    };
    let mut r = residual(wall, a, b, params);
    // If the guess itself leaves the physical range, shrink the heat flux guess.
    let mut tries = 0;
    while r.is_none() && tries < 20 {
        b = match wall {
            WallThermal::Adiabatic => 1.0 + 0.5 * (b - 1.0),
            WallThermal::Isothermal { .. } => 0.5 * b,
        };
        a *= 0.9;
        r = residual(wall, a, b, params);
        tries += 1;
    }
    (a, b, r)
}

/// The unknowns at the wall (a, b) that meet the edge conditions: damped
/// Newton on the shooting residual from the starting guess.
fn shoot(wall: WallThermal, params: &Params, mach_edge: f64) -> Result<(f64, f64), BlasiusError> {
    let wall_name = format!("{wall:?}");
    let norm = |r: [f64; 2]| r[0].hypot(r[1]);
    let (mut a, mut b, r) = start(wall, params);
    let mut r = r.ok_or_else(|| BlasiusError::NoConvergence {
        iterations: 0,
        residual: f64::INFINITY,
        mach: mach_edge,
        wall: wall_name.clone(),
    })?;
    const MAX_IT: usize = 60;
    let mut it = 0;
    while norm(r) > 1e-12 {
        if it == MAX_IT {
            return Err(BlasiusError::NoConvergence {
                iterations: it,
                residual: norm(r),
                mach: mach_edge,
                wall: wall_name,
            });
        }
        it += 1;
        // Forward-difference Jacobian; the residuals are smooth in (a, b).
        let da = 1e-7 * a.abs().max(1e-3);
        let db = 1e-7 * b.abs().max(1e-3);
        let fail = || BlasiusError::NoConvergence {
            iterations: it,
            residual: norm(r),
            mach: mach_edge,
            wall: wall_name.clone(),
        };
        let ra = residual(wall, a + da, b, params).ok_or_else(fail)?;
        let rb = residual(wall, a, b + db, params).ok_or_else(fail)?;
        let j = [
            [(ra[0] - r[0]) / da, (rb[0] - r[0]) / db],
            [(ra[1] - r[1]) / da, (rb[1] - r[1]) / db],
        ];
        let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
        if det == 0.0 || !det.is_finite() {
            return Err(fail());
        }
        let sa = -(j[1][1] * r[0] - j[0][1] * r[1]) / det;
        let sb = -(-j[1][0] * r[0] + j[0][0] * r[1]) / det;
        // Damped step: halve until the residual decreases and stays physical.
        let mut lam = 1.0;
        loop {
            let (an, bn) = (a + lam * sa, b + lam * sb);
            if an > 0.0
                && let Some(rn) = residual(wall, an, bn, params)
                && norm(rn) < norm(r)
            {
                a = an;
                b = bn;
                r = rn;
                break;
            }
            lam *= 0.5;
            if lam < 1e-6 {
                // No decrease possible: at round-off level this is convergence.
                if norm(r) < 1e-9 {
                    break;
                }
                return Err(fail());
            }
        }
        if lam < 1e-6 {
            break;
        }
    }
    Ok((a, b))
}

/// The converged profile on the similarity grid, with its momentum and
/// displacement thicknesses.
fn profile(params: Params, wall: WallThermal, a: f64, b: f64) -> BlasiusProfile {
    let (_, states) = integrate(&params, wall_state(wall, a, b, &params), true)
        .expect("the converged shooting trajectory was integrated before");
    let derivs: Vec<State> = states.iter().map(|z| params.rhs(z)).collect();
    // Trapezoid on H = 2e-3 with smooth integrands: error ~1e-7, well below the
    // 0.1% used by the tests.
    let trap = |fun: &dyn Fn(&State) -> f64| -> f64 {
        let n = states.len();
        let mut s = 0.5 * (fun(&states[0]) + fun(&states[n - 1]));
        for z in &states[1..n - 1] {
            s += fun(z);
        }
        s * H
    };
    let theta_ref = std::f64::consts::SQRT_2 * trap(&|z| z[1] * (1.0 - z[1]));
    let delta_star_ref = std::f64::consts::SQRT_2 * trap(&|z| z[3] - z[1]);
    BlasiusProfile {
        params,
        states,
        derivs,
        theta_ref,
        delta_star_ref,
    }
}

impl BlasiusProfile {
    /// Momentum thickness divided by sqrt(nu_e x / U_e) (0.664 incompressible).
    pub fn theta_over_delta_ref(&self) -> f64 {
        self.theta_ref
    }

    /// Displacement thickness divided by sqrt(nu_e x / U_e) (1.7208 incompressible).
    pub fn delta_star_over_delta_ref(&self) -> f64 {
        self.delta_star_ref
    }

    /// Height where u = 0.99 U_e, divided by sqrt(nu_e x / U_e) (4.91 incompressible).
    pub fn delta99_over_delta_ref(&self) -> f64 {
        let k = self
            .states
            .iter()
            .position(|z| z[1] >= 0.99)
            .unwrap_or(self.states.len() - 1)
            .max(1);
        let (z0, z1) = (&self.states[k - 1], &self.states[k]);
        let w = (0.99 - z0[1]) / (z1[1] - z0[1]);
        std::f64::consts::SQRT_2 * (z0[5] + w * (z1[5] - z0[5]))
    }

    /// Skin friction in Blasius normalisation: (c_f / 2) sqrt(Re_x)
    /// = C_w f''(0) / sqrt 2 (0.33206 incompressible).
    pub fn wall_shear(&self) -> f64 {
        self.states[0][2] / std::f64::consts::SQRT_2
    }

    /// f''(0) in the classical Blasius variable eta_B = y sqrt(U/(nu x)),
    /// which for a compressible layer uses the density-weighted height.
    pub fn f_pp_wall_blasius(&self) -> f64 {
        let z = &self.states[0];
        z[2] / self.params.chapman(z[3]) / std::f64::consts::SQRT_2
    }

    /// Wall temperature over edge temperature.
    pub fn wall_temperature(&self) -> f64 {
        self.states[0][3]
    }

    /// Wall heat-flux parameter g'(0) = d(T/T_e)/d eta at the wall.
    pub fn wall_temperature_gradient(&self) -> f64 {
        let z = &self.states[0];
        z[4] * self.params.prandtl / self.params.chapman(z[3])
    }

    /// Distance from the virtual leading edge at which the momentum thickness
    /// is theta, for re_per_unit_length = U_e / nu_e.
    pub fn x_for_theta(&self, theta: f64, re_per_unit_length: f64) -> f64 {
        re_per_unit_length * (theta / self.theta_ref).powi(2)
    }

    /// State at similarity variable eta (cubic Hermite between table nodes,
    /// uniform free stream beyond the table).
    fn state_at(&self, eta: f64) -> State {
        let n = self.states.len() - 1;
        let eta_end = n as f64 * H;
        if eta >= eta_end {
            let mut z = self.states[n];
            let d = eta - eta_end;
            z[0] += d;
            z[5] += d;
            return z;
        }
        let eta = eta.max(0.0);
        let k = ((eta / H) as usize).min(n - 1);
        let t = (eta - k as f64 * H) / H;
        let (h00, h10, h01, h11) = (
            (1.0 + 2.0 * t) * (1.0 - t) * (1.0 - t),
            t * (1.0 - t) * (1.0 - t),
            t * t * (3.0 - 2.0 * t),
            t * t * (t - 1.0),
        );
        let (z0, z1, d0, d1) = (
            &self.states[k],
            &self.states[k + 1],
            &self.derivs[k],
            &self.derivs[k + 1],
        );
        std::array::from_fn(|i| h00 * z0[i] + h10 * H * d0[i] + h01 * z1[i] + h11 * H * d1[i])
    }

    /// eta at which int_0^eta g = ytilde (monotone: g > 0).
    fn eta_for_y(&self, ytilde: f64) -> f64 {
        let n = self.states.len() - 1;
        let y_end = self.states[n][5];
        if ytilde >= y_end {
            return n as f64 * H + (ytilde - y_end);
        }
        if ytilde <= 0.0 {
            return 0.0;
        }
        let k = self.states.partition_point(|z| z[5] <= ytilde).clamp(1, n) - 1;
        let (y0, y1) = (self.states[k][5], self.states[k + 1][5]);
        let mut eta = (k as f64 + (ytilde - y0) / (y1 - y0)) * H;
        // Newton on the Hermite interpolant: dY/d eta = g.
        for _ in 0..3 {
            let z = self.state_at(eta);
            eta -= (z[5] - ytilde) / z[3];
        }
        eta
    }

    /// (u/U_e, v/U_e, T/T_e) at distance x from the virtual leading edge and
    /// height y above the wall, for re_per_unit_length = U_e / nu_e. x must be
    /// positive (the inflow plane lies downstream of the virtual leading edge).
    pub fn sample(&self, x: f64, y: f64, re_per_unit_length: f64) -> (f64, f64, f64) {
        assert!(
            x > 0.0 && re_per_unit_length > 0.0,
            "Blasius sample needs x > 0 and Re > 0 (x = {x}, Re = {re_per_unit_length})"
        );
        let scale = (2.0 * x / re_per_unit_length).sqrt();
        let eta = self.eta_for_y(y / scale);
        let z = self.state_at(eta);
        let v = (1.0 / (2.0 * re_per_unit_length * x)).sqrt() * (z[1] * z[5] - z[3] * z[0]);
        (z[1], v, z[3])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn incompressible() -> BlasiusProfile {
        compressible_blasius(
            0.0,
            1.4,
            0.72,
            0.76,
            WallThermal::Isothermal {
                t_wall_over_t_edge: 1.0,
            },
        )
        .unwrap()
    }

    #[test]
    fn incompressible_limit_matches_blasius() {
        let b = incompressible();
        eprintln!(
            "incompressible: f''(0) = {:.6}, theta = {:.6}, delta* = {:.6}, delta99 = {:.4}",
            b.wall_shear(),
            b.theta_over_delta_ref(),
            b.delta_star_over_delta_ref(),
            b.delta99_over_delta_ref()
        );
        // Classical values: f''(0) = 0.332057, theta = 0.664115, delta* = 1.72079,
        // delta_99 = 4.91 (all times sqrt(nu x / U)).
        assert!(
            (b.wall_shear() - 0.332057).abs() < 1e-5,
            "{}",
            b.wall_shear()
        );
        assert!((b.f_pp_wall_blasius() - 0.332057).abs() < 1e-5);
        assert!(
            (b.theta_over_delta_ref() - 0.664115).abs() < 1e-5,
            "{}",
            b.theta_over_delta_ref()
        );
        assert!((b.delta_star_over_delta_ref() - 1.720788).abs() < 1e-5);
        assert!((b.delta99_over_delta_ref() - 4.91).abs() < 0.01);
        // isothermal at the edge temperature with M = 0: T = 1 everywhere
        assert!((b.wall_temperature_gradient()).abs() < 1e-9);
        let (u, v, t) = b.sample(1.0, 1e6, 1e4);
        assert!((u - 1.0).abs() < 1e-12 && (t - 1.0).abs() < 1e-12);
        // far-field v/U sqrt(Re_x) = 0.8604
        assert!((v * 1e2 - 0.8604).abs() < 1e-3, "{}", v * 1e2);
    }

    #[test]
    fn adiabatic_wall_reaches_recovery_temperature() {
        for &m in &[0.6, 2.0] {
            let b = compressible_blasius(m, 1.4, 0.72, 0.76, WallThermal::Adiabatic).unwrap();
            let approx = 1.0 + 0.72f64.sqrt() * 0.2 * m * m;
            // r = sqrt(Pr) = 0.8485 is the classical approximation; measured
            // similarity-solution values with n = 0.76: 0.8475 (M = 0.6) and
            // 0.8456 (M = 2), so 0.005 is a few times the measured gap.
            let r = (b.wall_temperature() - 1.0) / (0.2 * m * m);
            eprintln!(
                "adiabatic M = {m}: T_w/T_e = {:.6}, r = {r:.6}, theta = {:.6}, cf = {:.6}",
                b.wall_temperature(),
                b.theta_over_delta_ref(),
                b.wall_shear()
            );
            assert!((r - 0.72f64.sqrt()).abs() < 0.005, "M = {m}: r = {r}");
            assert!((b.wall_temperature() - approx).abs() / approx < 2e-3);
            assert!(b.wall_temperature_gradient().abs() < 1e-12);
        }
    }

    #[test]
    fn constant_rho_mu_keeps_incompressible_theta() {
        // n = 1: C = 1 so the momentum equation decouples; theta in the
        // transformed variable is exactly the incompressible one.
        let b = compressible_blasius(0.6, 1.4, 0.72, 1.0, WallThermal::Adiabatic).unwrap();
        assert!((b.wall_shear() - 0.332057).abs() < 1e-5);
        assert!((b.theta_over_delta_ref() - 0.664115).abs() < 1e-5);
        // compressibility thickens the layer in physical height
        assert!(b.delta_star_over_delta_ref() > 1.7208 + 0.05);
    }

    #[test]
    fn sampled_field_satisfies_continuity() {
        let b = compressible_blasius(0.6, 1.4, 0.72, 0.76, WallThermal::Adiabatic).unwrap();
        let re = 2000.0;
        let x0 = 1.5;
        let (hx, hy) = (1e-3, 1e-4);
        let mut max_res: f64 = 0.0;
        let mut scale: f64 = 0.0;
        // rho/rho_e = T_e/T at uniform pressure
        let mass = |x: f64, y: f64| {
            let (u, v, t) = b.sample(x, y, re);
            (u / t, v / t)
        };
        for j in 1..60 {
            let y = j as f64 * 0.002;
            let dux = (mass(x0 + hx, y).0 - mass(x0 - hx, y).0) / (2.0 * hx);
            let dvy = (mass(x0, y + hy).1 - mass(x0, y - hy).1) / (2.0 * hy);
            max_res = max_res.max((dux + dvy).abs());
            scale = scale.max(dux.abs());
        }
        eprintln!("continuity: max residual {max_res:e}, max d(rho u)/dx {scale:e}");
        // Measured: residual/scale = 1.2e-6 (FD truncation plus Hermite
        // interpolation); a wrong v (e.g. the incompressible one) gives ~1e-1.
        assert!(scale > 1e-2, "{scale}");
        assert!(max_res / scale < 1e-4, "residual {max_res:e} vs {scale:e}");
        // v is nonzero and positive at the edge
        assert!(b.sample(x0, 0.2, re).1 > 0.0);
        // no slip
        let (u, v, t) = b.sample(x0, 0.0, re);
        assert!(u.abs() < 1e-14 && v.abs() < 1e-14 && (t - b.wall_temperature()).abs() < 1e-14);
    }

    #[test]
    fn x_for_theta_round_trips() {
        let b = compressible_blasius(
            0.6,
            1.4,
            0.72,
            0.76,
            WallThermal::Isothermal {
                t_wall_over_t_edge: 1.0,
            },
        )
        .unwrap();
        let re = 56.8 / 0.0379; // Re per unit length with theta = 0.0379 D
        let x = b.x_for_theta(0.0379, re);
        // integrate theta from the sampled profile
        let (mut th, dy) = (0.0, 1e-4);
        for k in 0..4000 {
            let y = (k as f64 + 0.5) * dy;
            let (u, _, t) = b.sample(x, y, re);
            th += u / t * (1.0 - u) * dy;
        }
        eprintln!("x_for_theta = {x:.4}, theta from samples = {th:.7}");
        assert!((th - 0.0379).abs() / 0.0379 < 1e-4, "{th}");
    }

    #[test]
    fn bad_inputs_are_named() {
        let e = compressible_blasius(0.6, 0.9, 0.72, 0.76, WallThermal::Adiabatic)
            .unwrap_err()
            .to_string();
        assert!(e.contains("gamma"), "{e}");
    }
}
