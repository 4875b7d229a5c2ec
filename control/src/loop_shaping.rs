//! Glover-McFarlane H-infinity loop shaping in discrete time, as checked in
//! `shared/notes/loop-shaping-and-nu-gap.md` (sections 2, 3 and 6).
//!
//! 1. Shape: Gs = G W1 (the signal passes W1, then G, the actuator L(s)
//!    in G when given).
//! 2. Ks = the central controller of Gs at gamma = factor gamma_min(Gs)
//!    (route A of the notes: the direct discrete formulas of SLICOT SB10ZD,
//!    which need only the two DAREs of `coprime`).
//! 3. K = W1 Ks, y -> Ks -> W1 -> u.
//!
//! Sign: the notes' formulas give a positive-feedback controller, u = +K y.
//! This crate's controllers map y to uf with u = uw - uf (the paper's
//! Fig. 1), so the controller returned is Kneg = -K; the closed loop is the
//! same. The central controller has a feedthrough D_K != 0 in general (u(k)
//! needs y(k)), which `LtiController` applies.
//!
//! The robustness measure is b(G, K) = 1 / ||[I; K](I - G K)^-1 [I, G]||_inf
//! for a stable loop (0 otherwise): Vinnicombe's generalized stability
//! margin. Any plant within nu-gap b of the design plant is stabilized by K
//! (section 5 of the notes). The loop (G, K) is the same cycle of blocks as
//! (Gs, Ks), so the theorem applies to the shaped plants: it holds for a
//! plant G1 when delta_nu(G W1, G1 W1) < b(Gs, Ks).

use crate::coprime;
use crate::error::{ControlError, Result};
use crate::linalg;
use crate::lqg::Actuator;
use crate::lti::StateSpace;
use ndarray::{Array2, Axis, concatenate, s};
use num_complex::Complex64;

/// Design inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopShapingOptions {
    /// Pre-compensator W1 (inputs x inputs, the model's dt); None: W1 = I.
    pub weight: Option<StateSpace>,
    /// gamma = factor * gamma_min; above 1 (the notes advise 1.05-1.2).
    pub gamma_factor: f64,
    /// Optional actuator in series before the plant (ZOH).
    pub actuator: Option<Actuator>,
}

/// A loop-shaping design and its figures.
#[derive(Debug, Clone)]
pub struct LoopShaping {
    /// The design plant G: the model, with the actuator in front if given.
    pub plant: StateSpace,
    /// The shaped plant Gs = G W1.
    pub shaped: StateSpace,
    /// W1 (a static identity if none was given).
    pub weight: StateSpace,
    /// The central controller of Gs, positive feedback (u = +Ks y).
    pub shaped_controller: StateSpace,
    /// The regulator y -> uf for u = uw - uf: -(W1 Ks).
    pub controller: StateSpace,
    /// 1 / b_max: the best achievable 4-block norm of Gs.
    pub gamma_min: f64,
    /// The gamma the controller was built for.
    pub gamma: f64,
    /// b(Gs, Ks), the margin the nu-gap theorem uses (<= 1 / gamma_min).
    pub b: f64,
    /// b(G, K) of the unshaped loop (not b(Gs, Ks) in general).
    pub b_unshaped: f64,
    /// Largest relative residual of the DAREs.
    pub riccati_residual: f64,
}

impl LoopShaping {
    pub fn b_max(&self) -> f64 {
        1.0 / self.gamma_min
    }
    /// The closed loop of the design plant and the regulator (u = uw - uf):
    /// input uw, output y.
    pub fn closed_loop(&self) -> Result<StateSpace> {
        self.plant.feedback(&self.controller, -1.0)
    }
}

/// A static identity of size m (the default weight).
fn identity(m: usize, dt: f64) -> Result<StateSpace> {
    StateSpace::new(
        Array2::zeros((0, 0)),
        Array2::zeros((0, m)),
        Array2::zeros((m, 0)),
        Array2::eye(m),
        dt,
    )
}

/// The loop-shaping regulator for `model` (see the module docs).
pub fn design(model: &StateSpace, opt: &LoopShapingOptions) -> Result<LoopShaping> {
    if !(opt.gamma_factor.is_finite() && opt.gamma_factor > 1.0) {
        return Err(ControlError::invalid(format!(
            "loop shaping: gamma factor {} must be a finite number above 1 (1.05-1.2 is usual)",
            opt.gamma_factor
        )));
    }
    let plant = match opt.actuator {
        Some(act) => StateSpace::actuator(act.wn, act.zeta, act.k, model.dt)?.series(model)?,
        None => model.clone(),
    };
    let m = plant.n_inputs();
    let weight = match &opt.weight {
        Some(w) => {
            if w.n_inputs() != m || w.n_outputs() != m {
                return Err(ControlError::Dimension(format!(
                    "loop shaping: the weight is {} x {} but the plant has {m} input(s); it must be {m} x {m}",
                    w.n_outputs(),
                    w.n_inputs()
                )));
            }
            if (w.dt - plant.dt).abs() > 1e-9 * plant.dt {
                return Err(ControlError::invalid(format!(
                    "loop shaping: the weight's dt = {} differs from the model's {}",
                    w.dt, plant.dt
                )));
            }
            w.clone()
        }
        None => identity(m, plant.dt)?,
    };
    let shaped = weight.series(&plant)?;
    let central = central_controller(&shaped, opt.gamma_factor)?;
    let k_pos = central.controller.series(&weight)?;
    let b = stability_margin(&shaped, &central.controller)?;
    if b <= 0.0 {
        return Err(ControlError::Numerical(format!(
            "loop shaping: the central controller does not stabilize the shaped plant \
             (gamma_min {:.4}, gamma {:.4}); the design problem is ill-conditioned",
            central.gamma_min, central.gamma
        )));
    }
    let b_unshaped = stability_margin(&plant, &k_pos)?;
    let controller = k_pos.scaled(-1.0);
    Ok(LoopShaping {
        plant,
        shaped,
        weight,
        shaped_controller: central.controller,
        controller,
        gamma_min: central.gamma_min,
        gamma: central.gamma,
        b,
        b_unshaped,
        riccati_residual: central.residual,
    })
}

/// The central H-infinity loop-shaping controller of one plant.
#[derive(Debug, Clone)]
pub struct Central {
    /// u = +K y.
    pub controller: StateSpace,
    pub gamma_min: f64,
    pub gamma: f64,
    pub residual: f64,
}

/// Route A of the notes (SLICOT SB10ZD's formulas), u = +K y, at gamma =
/// factor * gamma_min. The invertibility checks are SB10ZD's INFO 4-7.
pub fn central_controller(g: &StateSpace, factor: f64) -> Result<Central> {
    let cf = coprime::factors(g)?;
    let gamma_min = cf.gamma_min()?;
    let gamma = factor * gamma_min;
    let (a, b, c, d) = (&g.a, &g.b, &g.c, &g.d);
    let (n, m, p) = (g.n_states(), g.n_inputs(), g.n_outputs());
    let (pm, qm) = (&cf.x, &cf.z);
    let g2 = gamma * gamma;
    let step = |what: &str, e: ControlError| {
        ControlError::Numerical(format!("loop shaping: {what} is singular ({e})"))
    };

    let r1 = Array2::<f64>::eye(p) + d.dot(&d.t());
    let r2 = Array2::<f64>::eye(m) + d.t().dot(d);
    let h1 = &r1 + &c.dot(qm).dot(&c.t());
    // H = -(A Q C' + B D') H1^-1 (the left factors' L).
    let h = -linalg::solve(&h1, &(a.dot(qm).dot(&c.t()) + b.dot(&d.t())).t().to_owned())?
        .t()
        .to_owned();
    let z2i = linalg::sym_sqrt(&h1, "loop shaping: H1^1/2")?;
    let r1mh = linalg::sym_inv_sqrt(&r1, "loop shaping: R1^-1/2")?;
    let r2mh = linalg::sym_inv_sqrt(&r2, "loop shaping: R2^-1/2")?;

    let mut rx = Array2::<f64>::zeros((p + m, p + m));
    rx.slice_mut(s![..p, ..p])
        .assign(&(&h1 - &(Array2::<f64>::eye(p) * g2)));
    let off = z2i.dot(&r1mh).dot(d);
    rx.slice_mut(s![..p, p..]).assign(&off);
    rx.slice_mut(s![p.., ..p]).assign(&off.t());
    rx.slice_mut(s![p.., p..]).assign(&Array2::<f64>::eye(m));
    let bx = concatenate![Axis(1), -h.dot(&z2i), b.dot(&r2mh)];
    let sx = concatenate![Axis(1), c.t().dot(&z2i), c.t().dot(&r1mh).dot(d)];
    // Xinf = g^2 ((g^2 - 1) I - P Q)^-1 P.
    let xinf = if n == 0 {
        Array2::zeros((0, 0))
    } else {
        let core = Array2::<f64>::eye(n) * (g2 - 1.0) - pm.dot(qm);
        linalg::solve(&core, pm).map_err(|e| step("(gamma^2 - 1) I - X Z", e))? * g2
    };
    // [F1; F2] = -(Rx + Bx' Xinf Bx)^-1 (Sx' + Bx' Xinf A): indefinite, LU.
    let lhs = &rx + &bx.t().dot(&xinf).dot(&bx);
    let f12 = -linalg::solve(&lhs, &(sx.t().to_owned() + bx.t().dot(&xinf).dot(a)))
        .map_err(|e| step("Rx + Bx' Xinf Bx", e))?;
    let (f1, f2) = (
        f12.slice(s![..p, ..]).to_owned(),
        f12.slice(s![p.., ..]).to_owned(),
    );
    let dh = -linalg::solve(
        &(&r2 + &b.t().dot(&xinf).dot(b)),
        &(d.t().to_owned() - b.t().dot(&xinf).dot(&h)),
    )
    .map_err(|e| step("R2 + B' Xinf B", e))?;
    let bh = -&h + &b.dot(&dh);
    let ch = r2mh.dot(&f2) - dh.dot(&(c + &z2i.dot(&f1)));
    let ah = a + &h.dot(c) + b.dot(&ch);
    let e_m = Array2::<f64>::eye(m) + dh.dot(d);
    let e_p = Array2::<f64>::eye(p) + d.dot(&dh);
    let dk = linalg::solve(&e_m, &dh).map_err(|e| step("I + Dh D", e))?;
    let ck = linalg::solve(&e_m, &ch).map_err(|e| step("I + Dh D", e))?;
    let ak = &ah - &bh.dot(d).dot(&ck);
    let bk = linalg::solve(&e_p.t().to_owned(), &bh.t().to_owned())
        .map_err(|e| step("I + D Dh", e))?
        .t()
        .to_owned();
    Ok(Central {
        controller: StateSpace::new(ak, bk, ck, dk, g.dt)?,
        gamma_min,
        gamma,
        residual: cf.residual,
    })
}

/// The 4-block [I; K](I - G K)^-1 [I, G] of the positive-feedback loop
/// u = K y: inputs (v1 at the plant output, p; v2 at the plant input, m),
/// outputs (e = y + v1, p; K e, m). States [x_G; x_K].
pub fn four_block(g: &StateSpace, k: &StateSpace) -> Result<StateSpace> {
    let (p, m) = (g.n_outputs(), g.n_inputs());
    if k.n_inputs() != p || k.n_outputs() != m {
        return Err(ControlError::Dimension(format!(
            "four-block: the plant is {p} x {m}, so the controller must be {m} x {p}, not {} x {}",
            k.n_outputs(),
            k.n_inputs()
        )));
    }
    if (g.dt - k.dt).abs() > 1e-9 * g.dt {
        return Err(ControlError::invalid(format!(
            "four-block: sampling intervals differ ({} and {})",
            g.dt, k.dt
        )));
    }
    let (ng, nk) = (g.n_states(), k.n_states());
    // e = E (C x_g + D Ck x_k + v1 + D v2), E = (I - D Dk)^-1.
    let e = linalg::inv(&(Array2::<f64>::eye(p) - g.d.dot(&k.d))).map_err(|_| {
        ControlError::Numerical("four-block: the loop is ill-posed (I - D Dk singular)".into())
    })?;
    let mut e_x = Array2::zeros((p, ng + nk));
    e_x.slice_mut(s![.., ..ng]).assign(&e.dot(&g.c));
    e_x.slice_mut(s![.., ng..]).assign(&e.dot(&g.d).dot(&k.c));
    let e_v = concatenate![Axis(1), e.clone(), e.dot(&g.d)];
    // K e = Ck x_k + Dk e; u_p = v2 + K e.
    let mut ke_x = k.d.dot(&e_x);
    {
        let mut blk = ke_x.slice_mut(s![.., ng..]);
        blk += &k.c;
    }
    let ke_v = k.d.dot(&e_v);
    let mut up_v = ke_v.clone();
    {
        let mut blk = up_v.slice_mut(s![.., p..]);
        blk += &Array2::<f64>::eye(m);
    }
    let mut a = Array2::zeros((ng + nk, ng + nk));
    a.slice_mut(s![..ng, ..ng]).assign(&g.a);
    a.slice_mut(s![ng.., ng..]).assign(&k.a);
    {
        let mut top = a.slice_mut(s![..ng, ..]);
        top += &g.b.dot(&ke_x);
    }
    {
        let mut bot = a.slice_mut(s![ng.., ..]);
        bot += &k.b.dot(&e_x);
    }
    let bmat = concatenate![Axis(0), g.b.dot(&up_v), k.b.dot(&e_v)];
    let cmat = concatenate![Axis(0), e_x, ke_x];
    let dmat = concatenate![Axis(0), e_v, ke_v];
    StateSpace::new(a, bmat, cmat, dmat, g.dt)
}

/// b(G, K) of the positive-feedback loop u = +K y: 1 / ||4-block||_inf if
/// the loop is stable, else 0. For a controller in this crate's convention
/// (y -> uf, u = uw - uf) pass `k.scaled(-1.0)`.
pub fn stability_margin(g: &StateSpace, k: &StateSpace) -> Result<f64> {
    let t = four_block(g, k)?;
    if t.n_states() > 0 && t.spectral_radius()? >= 1.0 {
        return Ok(0.0);
    }
    let (norm, _) = t.hinf_norm()?;
    Ok(1.0 / norm)
}

/// A weight given by continuous zeros, poles (rad per time unit; complex
/// ones in conjugate pairs) and a gain: W(s) = k prod(s - z) / prod(s - p),
/// proper, mapped to discrete time by the bilinear (Tustin) transform at
/// `dt`, which keeps an integrator (s = 0) at z = 1 and the frequency
/// response at the warped frequencies.
pub fn weight_zpk(
    zeros: &[Complex64],
    poles: &[Complex64],
    gain: f64,
    dt: f64,
) -> Result<StateSpace> {
    if zeros.len() > poles.len() {
        return Err(ControlError::invalid(format!(
            "weight: {} zero(s) but {} pole(s); the weight must be proper",
            zeros.len(),
            poles.len()
        )));
    }
    if !(gain.is_finite() && gain != 0.0) {
        return Err(ControlError::invalid(format!(
            "weight: gain {gain} must be finite and non-zero"
        )));
    }
    let num = real_poly(zeros, "zeros")?;
    let den = real_poly(poles, "poles")?;
    let n = den.len() - 1;
    if n == 0 {
        return StateSpace::new(
            Array2::zeros((0, 0)),
            Array2::zeros((0, 1)),
            Array2::zeros((1, 0)),
            Array2::from_elem((1, 1), gain),
            dt,
        );
    }
    // Numerator padded to degree n: b0 s^n + ... ; D = b0, strictly proper
    // rest b - b0 a in the controllable canonical form.
    let mut b = vec![0.0; n + 1];
    for (i, v) in num.iter().enumerate() {
        b[n + 1 - num.len() + i] = gain * v;
    }
    let d0 = b[0];
    let mut ac = Array2::zeros((n, n));
    for j in 0..n {
        ac[[0, j]] = -den[j + 1];
    }
    for i in 1..n {
        ac[[i, i - 1]] = 1.0;
    }
    let mut bc = Array2::zeros((n, 1));
    bc[[0, 0]] = 1.0;
    let mut cc = Array2::zeros((1, n));
    for j in 0..n {
        cc[[0, j]] = b[j + 1] - d0 * den[j + 1];
    }
    tustin(&ac, &bc, &cc, &Array2::from_elem((1, 1), d0), dt)
}

/// Parses a weight "gain=K; zeros=Z1,Z2,...; poles=P1,..." (each part
/// optional but gain; roots in rad per time unit of dt, a complex root
/// written a+bi standing for the pair a+-bi) into `weight_zpk`.
/// "1" (or "gain=1") is the identity weight.
pub fn parse_weight(text: &str, dt: f64) -> Result<StateSpace> {
    let bad = |why: String| {
        ControlError::invalid(format!(
            "weight {text:?}: {why}; expected \"gain=K; zeros=Z1,Z2; poles=P1,P2\" with \
             roots in rad per time unit (a+bi for a complex pair)"
        ))
    };
    let (mut gain, mut zeros, mut poles) = (None, Vec::new(), Vec::new());
    if let Ok(k) = text.trim().parse::<f64>() {
        gain = Some(k);
    } else {
        for part in text.split(';').map(str::trim).filter(|p| !p.is_empty()) {
            let (key, val) = part
                .split_once('=')
                .ok_or_else(|| bad(format!("{part:?} has no '='")))?;
            let roots = || -> Result<Vec<Complex64>> {
                let mut v = Vec::new();
                for r in val.split(',').map(str::trim).filter(|r| !r.is_empty()) {
                    let c =
                        parse_complex(r).ok_or_else(|| bad(format!("{r:?} is not a number")))?;
                    v.push(c);
                    if c.im != 0.0 {
                        v.push(c.conj());
                    }
                }
                Ok(v)
            };
            match key.trim() {
                "gain" | "k" => {
                    gain = Some(
                        val.trim()
                            .parse::<f64>()
                            .map_err(|_| bad(format!("gain {:?} is not a number", val.trim())))?,
                    )
                }
                "zeros" | "z" => zeros = roots()?,
                "poles" | "p" => poles = roots()?,
                other => return Err(bad(format!("unknown key {other:?}"))),
            }
        }
    }
    let gain = gain.ok_or_else(|| bad("no gain".into()))?;
    weight_zpk(&zeros, &poles, gain, dt).map_err(|e| bad(e.to_string()))
}

/// "a", "bi", "a+bi", "a-bi" (j for i allowed).
fn parse_complex(t: &str) -> Option<Complex64> {
    let t = t.replace(' ', "");
    if let Ok(v) = t.parse::<f64>() {
        return Some(Complex64::new(v, 0.0));
    }
    let body = t.strip_suffix('i').or_else(|| t.strip_suffix('j'))?;
    // The sign that splits re and im: the last + or - not at the start and
    // not after an exponent's e.
    let bytes = body.as_bytes();
    let split = (1..bytes.len())
        .rev()
        .find(|&i| (bytes[i] == b'+' || bytes[i] == b'-') && !matches!(bytes[i - 1], b'e' | b'E'));
    let (re, im) = match split {
        Some(i) => (body[..i].parse::<f64>().ok()?, &body[i..]),
        None => (0.0, body),
    };
    let im = match im {
        "" | "+" => 1.0,
        "-" => -1.0,
        s => s.parse::<f64>().ok()?,
    };
    Some(Complex64::new(re, im)).filter(|c| c.re.is_finite() && c.im.is_finite())
}

/// The bilinear map s = (2/dt)(z - 1)/(z + 1) of a continuous realization,
/// in the power-balanced form of the notes (section 2, route B).
pub fn tustin(
    a: &Array2<f64>,
    b: &Array2<f64>,
    c: &Array2<f64>,
    d: &Array2<f64>,
    dt: f64,
) -> Result<StateSpace> {
    let n = a.nrows();
    let alpha = 2.0 / dt;
    let m = Array2::<f64>::eye(n) * alpha - a;
    let mi = linalg::inv(&m).map_err(|_| {
        ControlError::Numerical(format!(
            "Tustin: a pole at s = 2/dt = {alpha} has no discrete image"
        ))
    })?;
    let ad = (Array2::<f64>::eye(n) * alpha + a).dot(&mi);
    let k = (2.0 * alpha).sqrt();
    StateSpace::new(
        ad,
        mi.dot(b) * k,
        c.dot(&mi) * k,
        d + &c.dot(&mi).dot(b),
        dt,
    )
}

/// Coefficients (highest power first, monic) of prod(s - r), refusing
/// roots that are not closed under conjugation.
fn real_poly(roots: &[Complex64], what: &str) -> Result<Vec<f64>> {
    for r in roots {
        if !(r.re.is_finite() && r.im.is_finite()) {
            return Err(ControlError::invalid(format!(
                "weight: {what}: {r} is not finite"
            )));
        }
        if r.im != 0.0 {
            let partners = roots
                .iter()
                .filter(|q| (*q - r.conj()).norm() <= 1e-12 * r.norm())
                .count();
            let selves = roots
                .iter()
                .filter(|q| (*q - r).norm() <= 1e-12 * r.norm())
                .count();
            if partners != selves {
                return Err(ControlError::invalid(format!(
                    "weight: {what}: {r} needs its conjugate {} as well",
                    r.conj()
                )));
            }
        }
    }
    let mut c = vec![Complex64::new(1.0, 0.0)];
    for r in roots {
        let mut next = vec![Complex64::new(0.0, 0.0); c.len() + 1];
        for (i, v) in c.iter().enumerate() {
            next[i] += v;
            next[i + 1] -= v * r;
        }
        c = next;
    }
    Ok(c.iter().map(|v| v.re).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coprime::tests::{demo_mimo, demo_siso};
    use ndarray::array;

    /// The notes' demo weight W1 = 0.5 (z - 0.9)/(z - 1): integral action,
    /// a pole on the circle.
    fn demo_weight() -> StateSpace {
        // 0.5 + 0.05 / (z - 1).
        StateSpace::new(
            array![[1.0]],
            array![[1.0]],
            array![[0.05]],
            array![[0.5]],
            0.1,
        )
        .unwrap()
    }

    /// ||4-block|| of (G, K), u = +K y (the loop must be stable).
    fn four_block_norm(g: &StateSpace, k: &StateSpace) -> f64 {
        let t = four_block(g, k).unwrap();
        assert!(t.spectral_radius().unwrap() < 1.0);
        t.hinf_norm().unwrap().0
    }

    #[test]
    fn siso_demo_matches_the_notes() {
        let g = demo_siso();
        let gs = demo_weight().series(&g).unwrap();
        let c = central_controller(&gs, 1.1).unwrap();
        // Notes [2.2]: gamma_min 1.916077, gamma 2.107685, route A achieves
        // 2.083013 (b = 0.480074); six printed decimals.
        assert!((c.gamma_min - 1.916077).abs() < 6e-7, "{}", c.gamma_min);
        assert!((c.gamma - 2.107685).abs() < 6e-7, "{}", c.gamma);
        let norm = four_block_norm(&gs, &c.controller);
        assert!((norm - 2.083013).abs() < 2e-6, "{norm}");
        // The opposite sign destabilizes.
        let t = four_block(&gs, &c.controller.scaled(-1.0)).unwrap();
        assert!(t.spectral_radius().unwrap() > 1.0);
    }

    #[test]
    fn mimo_demo_with_feedthrough_matches_the_notes() {
        let g = demo_mimo();
        let c = central_controller(&g, 1.1).unwrap();
        assert!((c.gamma_min - 1.822814).abs() < 6e-7, "{}", c.gamma_min);
        // Notes [2.6]: b = 0.513262 by route A.
        let b = stability_margin(&g, &c.controller).unwrap();
        assert!((b - 0.513262).abs() < 2e-6, "{b}");
        assert!(four_block_norm(&g, &c.controller) <= c.gamma);
    }

    fn sb10_example() -> (Array2<f64>, Array2<f64>, Array2<f64>) {
        let b = array![
            [-1.0, -2.0],
            [1.0, 3.0],
            [-3.0, -4.0],
            [1.0, -2.0],
            [0.0, 1.0],
            [1.0, 5.0]
        ];
        let c = array![
            [1.0, -1.0, 2.0, -2.0, 0.0, -3.0],
            [-3.0, 0.0, 1.0, -1.0, 1.0, -1.0],
            [2.0, 4.0, -3.0, 0.0, 5.0, 1.0]
        ];
        let d = array![[10.0, -6.0], [-7.0, 8.0], [2.0, -4.0]];
        (b, c, d)
    }

    fn max_err(a: &Array2<f64>, b: &Array2<f64>) -> f64 {
        assert_eq!(a.dim(), b.dim());
        (a - b).iter().fold(0.0f64, |m, v| m.max(v.abs()))
    }

    #[test]
    fn slicot_sb10zd_example() {
        // SLICOT SB10ZD's documented example (n = 6, m = 2, p = 3, D != 0,
        // FACTOR = 1.1), results printed to 4 decimals (notes [2.1a]).
        let a = array![
            [0.2, 0.0, 3.0, 0.0, -0.3, -0.1],
            [-3.0, 0.2, -0.4, -0.3, 0.0, 0.0],
            [-0.1, 0.1, -1.0, 0.0, 0.0, -3.0],
            [1.0, 0.0, 0.0, -1.0, -1.0, 0.0],
            [0.0, 0.3, 0.6, 2.0, 0.1, -0.4],
            [0.2, -4.0, 0.0, 0.0, 0.2, -2.0]
        ];
        let (b, c, d) = sb10_example();
        let k = central_controller(&StateSpace::new(a, b, c, d, 1.0).unwrap(), 1.1)
            .unwrap()
            .controller;
        let ak = array![
            [1.0128, 0.5101, -0.1546, 1.1300, 3.3759, 0.4911],
            [-2.1257, -1.4517, -0.4486, 0.3493, -1.5506, -1.4296],
            [-1.0930, -0.6026, -0.1344, 0.2253, -1.5625, -0.6762],
            [0.3207, 0.1698, 0.2376, -1.1781, -0.8705, 0.2896],
            [0.5017, 0.9006, 0.0668, 2.3613, 0.2049, 0.3703],
            [1.0787, 0.6703, 0.2783, -0.7213, 0.4918, 0.7435]
        ];
        let bk = array![
            [0.4132, 0.3112, -0.8077],
            [0.2140, 0.4253, 0.1811],
            [-0.0710, 0.0807, 0.3558],
            [-0.0121, -0.2019, 0.0249],
            [0.1047, 0.1399, -0.0457],
            [-0.2542, -0.3472, 0.0523]
        ];
        let ck = array![
            [-0.0372, -0.0456, -0.0040, 0.0962, -0.2059, -0.0571],
            [0.1999, 0.2994, 0.1335, -0.0251, -0.3108, 0.2048]
        ];
        let dk = array![[0.0629, -0.0022, 0.0363], [-0.0228, 0.0195, 0.0600]];
        let e = [
            max_err(&k.a, &ak),
            max_err(&k.b, &bk),
            max_err(&k.c, &ck),
            max_err(&k.d, &dk),
        ];
        // Half a unit of the 4th printed decimal, plus round-off.
        assert!(e.iter().all(|&v| v < 5.1e-5), "{e:?}");
    }

    #[test]
    fn slicot_sb10kd_example() {
        // SB10KD's example (D = 0, two outputs), notes [2.1b] and [2.1c].
        let a = array![
            [0.2, 0.0, 0.3, 0.0, -0.3, -0.1],
            [-0.3, 0.2, -0.4, -0.3, 0.0, 0.0],
            [-0.1, 0.1, -0.1, 0.0, 0.0, -0.3],
            [0.1, 0.0, 0.0, -0.1, -0.1, 0.0],
            [0.0, 0.3, 0.6, 0.2, 0.1, -0.4],
            [0.2, -0.4, 0.0, 0.0, 0.2, -0.2]
        ];
        let (b, c, _) = sb10_example();
        let g = StateSpace::new(
            a,
            b,
            c.slice(s![..2, ..]).to_owned(),
            Array2::zeros((2, 2)),
            1.0,
        )
        .unwrap();
        let k = central_controller(&g, 1.1).unwrap();
        let dk = array![[-0.0857, -0.0246], [0.0460, 0.0074]];
        let bk = array![
            [0.0931, -0.0269],
            [-0.0872, 0.1599],
            [0.0956, -0.1469],
            [-0.1728, 0.0129],
            [0.2022, -0.1154],
            [0.2419, -0.1737]
        ];
        let ck = array![
            [-0.3677, 0.2188, 0.0403, -0.0854, 0.3564, -0.3535],
            [0.1624, -0.0708, 0.0058, 0.0606, -0.2163, 0.1802]
        ];
        let e = [
            max_err(&k.controller.b, &bk),
            max_err(&k.controller.c, &ck),
            max_err(&k.controller.d, &dk),
        ];
        assert!(e.iter().all(|&v| v < 5.1e-5), "{e:?}");
        // ||4-block|| <= gamma only with u = +K y (27.59 against 68.52 for
        // u = -K y in the notes, gamma = 30.35).
        let pos = four_block_norm(&g, &k.controller);
        let neg = four_block(&g, &k.controller.scaled(-1.0))
            .unwrap()
            .hinf_norm()
            .unwrap()
            .0;
        assert!(pos <= k.gamma && neg > k.gamma, "{pos} {neg} {}", k.gamma);
    }

    /// Route B of the notes (Tustin to continuous time, McFarlane-Glover's
    /// continuous central controller, Tustin back): an independent oracle.
    fn route_b(g: &StateSpace, factor: f64) -> (StateSpace, f64) {
        let n = g.n_states();
        let alpha = 2.0 / g.dt;
        let ia = linalg::inv(&(Array2::<f64>::eye(n) + &g.a)).unwrap();
        let k2 = (2.0 * alpha).sqrt();
        let ac = ia.dot(&(&g.a - &Array2::<f64>::eye(n))) * alpha;
        let bc = ia.dot(&g.b) * k2;
        let cc = g.c.dot(&ia) * k2;
        let dc = &g.d - &g.c.dot(&ia).dot(&g.b);
        let cf = coprime::factors(g).unwrap();
        let gm = cf.gamma_min().unwrap();
        let gamma = factor * gm;
        let (x, z) = (&cf.x, &cf.z);
        let m = g.n_inputs();
        let s = Array2::<f64>::eye(m) + dc.t().dot(&dc);
        let f = -linalg::solve(&s, &(dc.t().dot(&cc) + bc.t().dot(x))).unwrap();
        let l = Array2::<f64>::eye(n) * (1.0 - gamma * gamma) + x.dot(z);
        let lt_inv = linalg::inv(&l.t().to_owned()).unwrap();
        let akc = &ac
            + &bc.dot(&f)
            + &(lt_inv.dot(z).dot(&cc.t()).dot(&(&cc + &dc.dot(&f))) * (gamma * gamma));
        let bkc = lt_inv.dot(z).dot(&cc.t()) * (gamma * gamma);
        let ckc = bc.t().dot(x);
        let dkc = -dc.t().to_owned();
        (tustin(&akc, &bkc, &ckc, &dkc, g.dt).unwrap(), gm)
    }

    #[test]
    fn route_b_agrees_on_gamma_min_and_bound() {
        let g = demo_siso();
        let gs = demo_weight().series(&g).unwrap();
        let (kb, gm) = route_b(&gs, 1.1);
        let ka = central_controller(&gs, 1.1).unwrap();
        assert!((gm - ka.gamma_min).abs() < 1e-12);
        // Notes [2.2]: route B achieves 2.089146, route A 2.083013; both <= gamma.
        let nb = four_block_norm(&gs, &kb);
        assert!((nb - 2.089146).abs() < 2e-6, "{nb}");
        assert!(nb <= ka.gamma && four_block_norm(&gs, &ka.controller) <= ka.gamma);
    }

    #[test]
    fn achieved_margin_tends_to_b_max() {
        // Notes [2.7]: as the factor tends to 1 the achieved b tends to
        // 1 / gamma_min (within 8e-5 relative at 1.0001).
        let g = demo_mimo();
        let c = central_controller(&g, 1.0001).unwrap();
        let b = stability_margin(&g, &c.controller).unwrap();
        assert!((b * c.gamma_min - 1.0).abs() < 1e-4, "{}", b * c.gamma_min);
    }

    #[test]
    fn design_returns_the_negative_feedback_regulator() {
        let opt = LoopShapingOptions {
            weight: Some(demo_weight()),
            gamma_factor: 1.1,
            actuator: None,
        };
        let d = design(&demo_siso(), &opt).unwrap();
        // The crate's loop u = uw - uf with uf = controller(y) is stable.
        assert!(d.closed_loop().unwrap().spectral_radius().unwrap() < 1.0);
        assert!((d.b - 1.0 / 2.083013).abs() < 1e-5, "{}", d.b);
        // Notes section 3: b(G, K) = 0.2828 against b(Gs, Ks) = 0.4801.
        assert!((d.b_unshaped - 0.2828).abs() < 1e-4, "{}", d.b_unshaped);
        assert!(d.b <= d.b_max() + 1e-12);
        // With the actuator in the plant the regulator gains its two states.
        let with_act = design(
            &demo_siso(),
            &LoopShapingOptions {
                actuator: Some(Actuator {
                    wn: 6.0,
                    zeta: 0.3,
                    k: 1.0,
                }),
                ..opt.clone()
            },
        )
        .unwrap();
        assert_eq!(with_act.controller.n_states(), d.controller.n_states() + 2);
        assert!(with_act.closed_loop().unwrap().spectral_radius().unwrap() < 1.0);
        for bad in [1.0, 0.9, f64::NAN] {
            let e = design(
                &demo_siso(),
                &LoopShapingOptions {
                    gamma_factor: bad,
                    ..opt.clone()
                },
            );
            assert!(e.is_err());
        }
    }

    #[test]
    fn zpk_weight_through_tustin() {
        // W(s) = 2 (s + 1) / s: an integrator at z = 1 and |W| -> 2 at high
        // frequency; at w = 0.5 rad/s (well below Nyquist 31.4) it is close
        // to the continuous value.
        let dt = 0.1;
        let w = weight_zpk(
            &[Complex64::new(-1.0, 0.0)],
            &[Complex64::new(0.0, 0.0)],
            2.0,
            dt,
        )
        .unwrap();
        let poles = w.poles().unwrap();
        assert!((poles[0] - 1.0).norm() < 1e-14);
        let ev = w.evaluator().unwrap();
        // Tustin: W_d(e^{i theta}) = W(i (2/dt) tan(theta/2)).
        let theta: f64 = 0.05;
        let s = Complex64::new(0.0, 2.0 / dt * (theta / 2.0).tan());
        let want = 2.0 * (s + 1.0) / s;
        let got = ev.eval_siso(Complex64::from_polar(1.0, theta)).unwrap();
        assert!((got - want).norm() < 1e-12 * want.norm(), "{got} vs {want}");
        // A complex pair and its conjugate; a lone complex pole is refused.
        let pair = [Complex64::new(-0.2, 3.0), Complex64::new(-0.2, -3.0)];
        let w = weight_zpk(&[], &pair, 9.0, dt).unwrap();
        assert_eq!(w.n_states(), 2);
        assert!(weight_zpk(&[], &pair[..1], 9.0, dt).is_err());
        assert!(weight_zpk(&pair, &[Complex64::new(-1.0, 0.0)], 1.0, dt).is_err());
    }

    #[test]
    fn weight_text() {
        let w = parse_weight("gain=2; zeros=-1; poles=0", 0.1).unwrap();
        let v = weight_zpk(
            &[Complex64::new(-1.0, 0.0)],
            &[Complex64::new(0.0, 0.0)],
            2.0,
            0.1,
        )
        .unwrap();
        assert_eq!(w, v);
        let w = parse_weight("k=9; p=-0.2+3i", 0.1).unwrap();
        assert_eq!(w.n_states(), 2);
        assert_eq!(parse_weight("1", 0.1).unwrap().d[[0, 0]], 1.0);
        assert_eq!(
            parse_complex("-2.5e-1-3e2j"),
            Some(Complex64::new(-0.25, -300.0))
        );
        assert_eq!(parse_complex("4i"), Some(Complex64::new(0.0, 4.0)));
        for bad in [
            "",
            "gain=x",
            "zeros=-1",
            "gain=1; poles=a",
            "gain=1; zeros=1,2; poles=0",
            "gain=1; w=3",
            "gain=0",
        ] {
            let e = parse_weight(bad, 0.1).unwrap_err().to_string();
            assert!(e.contains("expected \"gain=K"), "{bad}: {e}");
        }
    }
}
