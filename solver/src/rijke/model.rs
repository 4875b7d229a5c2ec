//! The nonlinear Galerkin model, its RK4 integrator with the delay carried on
//! a history buffer, the loudspeaker, the microphone chain, and the Plant impl.

use super::RijkeError;
use super::case::RijkeCase;
use cavity_control::filters::{SosFilter, butter_bandpass};
use cavity_control::plant::Plant;
use cavity_control::{ControlError, Result as CResult};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::f64::consts::PI;

/// Ratio of specific heats of air.
pub const GAMMA: f64 = 1.4;
/// Mean (atmospheric) pressure, Pa.
pub const MEAN_PRESSURE_PA: f64 = 101_325.0;
const SQRT_THIRD: f64 = 0.577_350_269_189_625_8;

/// The per-mode coefficients, shared by the simulation and the linearization.
#[derive(Debug, Clone)]
pub struct Modal {
    /// Tube length, m.
    pub length_m: f64,
    /// Travel-time mean sound speed, m/s.
    pub sound_speed_m_s: f64,
    /// Mean rho c from that speed, Pa s/m.
    pub rho_c: f64,
    /// Angular frequency of each duct mode, rad/s.
    pub omega: Vec<f64>,
    /// Damping ratio of each mode.
    pub zeta: Vec<f64>,
    /// cos(k_j x_f): velocity shape at the flame.
    pub cos_flame: Vec<f64>,
    /// (2/L)(gamma - 1) sin(k_j x_f): heat release (W/m^2) into dp_j/dt (Pa/s).
    pub b_flame: Vec<f64>,
    /// (2/L) c G sin(k_j x_s): speaker volts into dp_j/dt (Pa/s).
    pub b_speaker: Vec<f64>,
    /// sin(k_j x_m): pressure shape at the microphone.
    pub sin_mic: Vec<f64>,
    /// 1 / (rho c U): modal velocity (in Pa, rho c u_j) to u/U.
    pub vel_scale: f64,
    /// King's-law heat-release gain, W/m^2.
    pub flame_gain: f64,
    /// Flame delay, s.
    pub delay_s: f64,
}

impl Modal {
    pub fn new(case: &RijkeCase) -> Self {
        let l = case.length_mm * 1e-3;
        let xf = case.flame_mm * 1e-3;
        let xs = case.speaker_mm * 1e-3;
        let xm = case.mic_mm * 1e-3;
        // The hot section above the flame enters through the travel time of
        // a wave along the tube: f_j = j c_eff / (2L), c_eff = L / sum(l_i / c_i).
        let c = l / (xf / case.cold_sound_speed_m_s + (l - xf) / case.hot_sound_speed_m_s);
        let rho_c = GAMMA * MEAN_PRESSURE_PA / c;
        let n = case.n_modes;
        let k: Vec<f64> = (1..=n).map(|j| j as f64 * PI / l).collect();
        Self {
            length_m: l,
            sound_speed_m_s: c,
            rho_c,
            omega: k.iter().map(|k| k * c).collect(),
            zeta: (1..=n)
                .map(|j| case.damping_c1 * j as f64 + case.damping_c2 / (j as f64).sqrt())
                .collect(),
            cos_flame: k.iter().map(|k| (k * xf).cos()).collect(),
            b_flame: k
                .iter()
                .map(|k| 2.0 / l * (GAMMA - 1.0) * (k * xf).sin())
                .collect(),
            b_speaker: k
                .iter()
                .map(|k| 2.0 / l * c * case.speaker_gain_pa_per_v * (k * xs).sin())
                .collect(),
            sin_mic: k.iter().map(|k| (k * xm).sin()).collect(),
            vel_scale: 1.0 / (rho_c * case.mean_velocity_m_s),
            flame_gain: case.flame_gain_w_m2,
            delay_s: case.delay_s,
        }
    }

    pub fn n_modes(&self) -> usize {
        self.omega.len()
    }

    /// King's-law heat release (W/m^2) for a normalized flame velocity u/U.
    pub fn heat_release(&self, u: f64) -> f64 {
        self.flame_gain * ((1.0 / 3.0 + u).abs().sqrt() - SQRT_THIRD)
    }
}

/// The simulated Rijke tube. State per mode j: w_j = rho c u_j (Pa, the
/// velocity amplitude in pressure units) and p_j (Pa), with
///   dw_j/dt = -omega_j p_j
///   dp_j/dt =  omega_j w_j - 2 zeta_j omega_j p_j + b_flame_j q'(t) + b_speaker_j V(t)
///   q'(t)   =  Q (sqrt(|1/3 + u_f(t - tau)/U|) - sqrt(1/3)) + combustion noise
///   u_f/U   =  vel_scale sum_j cos(k_j x_f) w_j,   p(x) = sum_j p_j sin(k_j x).
#[derive(Debug, Clone)]
pub struct RijkePlant {
    case: RijkeCase,
    modal: Modal,
    /// [w_1..w_N, p_1..p_N]
    x: Vec<f64>,
    /// Substep length, s.
    h: f64,
    /// Delay in substeps (not necessarily an integer).
    delay_steps: f64,
    /// Ring of (u_f/U, d(u_f/U)/dt) at substep nodes; node n lives at n % len.
    hist: Vec<(f64, f64)>,
    /// Substeps taken since t = 0.
    node: u64,
    samples: u64,
    filter: SosFilter,
    /// Filter output at the last substep, Pa.
    last_filtered: f64,
    /// RK4 stage scratch (5 state-sized blocks).
    work: Vec<f64>,
    /// Filtered microphone signal plus sensor noise at the current sample, Pa.
    y: f64,
    voltage: f64,
    noise_std_substep: f64,
    process_rng: ChaCha8Rng,
    sensor_rng: ChaCha8Rng,
}

impl RijkePlant {
    pub fn new(case: &RijkeCase) -> Result<Self, RijkeError> {
        case.validate("<case>")?;
        let modal = Modal::new(case);
        let n = modal.n_modes();
        let h = 1.0 / (case.sample_rate_hz() * case.substeps as f64);
        let delay_steps = case.delay_s / h;
        let hist_len = delay_steps.ceil() as usize + 3;
        let filter = butter_bandpass(
            case.filter_prototype_order,
            case.filter_low_hz,
            case.filter_high_hz,
            1.0 / h,
        )
        .map_err(|e| RijkeError::Numerical(format!("microphone filter: {e}")))?;
        let mut x = vec![0.0; 2 * n];
        x[n] = case.initial_pressure_pa;
        let mut plant = Self {
            case: case.clone(),
            modal,
            x,
            h,
            delay_steps,
            // Quiescent flame before t = 0.
            hist: vec![(0.0, 0.0); hist_len],
            node: 0,
            samples: 0,
            filter,
            last_filtered: 0.0,
            work: Vec::new(),
            y: 0.0,
            voltage: 0.0,
            // Held over a substep, std sigma sqrt(substeps) gives the sample-
            // interval average the std sigma, so the noise spectrum does not
            // depend on the substep count.
            noise_std_substep: case.combustion_noise_w_m2 * (case.substeps as f64).sqrt(),
            process_rng: ChaCha8Rng::seed_from_u64(case.process_seed),
            sensor_rng: ChaCha8Rng::seed_from_u64(case.sensor_seed),
        };
        plant.record_node();
        plant.last_filtered = plant.filter.process(plant.mic_pressure());
        plant.y = plant.last_filtered + plant.sensor_noise();
        Ok(plant)
    }

    pub fn case(&self) -> &RijkeCase {
        &self.case
    }

    pub fn modal(&self) -> &Modal {
        &self.modal
    }

    /// Modal state [w_1..w_N, p_1..p_N], Pa.
    pub fn modal_state(&self) -> &[f64] {
        &self.x
    }

    /// Acoustic pressure at the microphone, unfiltered and noise free, Pa.
    pub fn mic_pressure(&self) -> f64 {
        self.pressure_at(&self.x)
    }

    /// Acoustic pressure at a height x (mm) above the lower end, Pa.
    pub fn pressure_at_mm(&self, x_mm: f64) -> f64 {
        let n = self.modal.n_modes();
        let l = self.modal.length_m;
        (0..n)
            .map(|j| self.x[n + j] * ((j + 1) as f64 * PI * x_mm * 1e-3 / l).sin())
            .sum()
    }

    /// Normalized acoustic velocity at the flame, u_f / U.
    pub fn flame_velocity(&self) -> f64 {
        self.flame_u(&self.x)
    }

    /// The band-passed microphone pressure at the current sample without the
    /// sensor noise, Pa.
    pub fn filtered_mic(&self) -> f64 {
        self.last_filtered
    }

    /// Loudspeaker voltage applied over the last interval (after saturation), V.
    pub fn applied_voltage(&self) -> f64 {
        self.voltage
    }

    fn pressure_at(&self, x: &[f64]) -> f64 {
        let n = self.modal.n_modes();
        self.modal
            .sin_mic
            .iter()
            .zip(&x[n..])
            .map(|(s, p)| s * p)
            .sum()
    }

    fn flame_u(&self, x: &[f64]) -> f64 {
        let n = self.modal.n_modes();
        self.modal.vel_scale
            * self
                .modal
                .cos_flame
                .iter()
                .zip(&x[..n])
                .map(|(c, w)| c * w)
                .sum::<f64>()
    }

    /// d(u_f/U)/dt from the state: dw_j/dt = -omega_j p_j.
    fn flame_du(&self, x: &[f64]) -> f64 {
        let n = self.modal.n_modes();
        -self.modal.vel_scale
            * (0..n)
                .map(|j| self.modal.cos_flame[j] * self.modal.omega[j] * x[n + j])
                .sum::<f64>()
    }

    fn record_node(&mut self) {
        let len = self.hist.len() as u64;
        self.hist[(self.node % len) as usize] = (self.flame_u(&self.x), self.flame_du(&self.x));
    }

    /// u_f/U at (node + c) substeps minus the delay, by cubic Hermite
    /// interpolation between stored nodes (fourth order, like RK4).
    fn delayed_u(&self, c: f64) -> f64 {
        let pos = self.node as f64 + c - self.delay_steps;
        if pos <= -1.0 {
            return 0.0;
        }
        let n0 = pos.floor();
        let th = pos - n0;
        let len = self.hist.len() as i64;
        let get = |n: i64| {
            if n < 0 {
                (0.0, 0.0)
            } else {
                self.hist[(n % len) as usize]
            }
        };
        let (u0, d0) = get(n0 as i64);
        let (u1, d1) = get(n0 as i64 + 1);
        let (t2, t3) = (th * th, th * th * th);
        let h = self.h;
        (2.0 * t3 - 3.0 * t2 + 1.0) * u0
            + (t3 - 2.0 * t2 + th) * h * d0
            + (-2.0 * t3 + 3.0 * t2) * u1
            + (t3 - t2) * h * d1
    }

    fn rhs(m: &Modal, x: &[f64], q: f64, v: f64, dx: &mut [f64]) {
        let n = m.n_modes();
        for j in 0..n {
            let (w, p) = (x[j], x[n + j]);
            dx[j] = -m.omega[j] * p;
            dx[n + j] = m.omega[j] * w - 2.0 * m.zeta[j] * m.omega[j] * p
                + m.b_flame[j] * q
                + m.b_speaker[j] * v;
        }
    }

    fn substep(&mut self, v: f64) {
        let noise = if self.noise_std_substep > 0.0 {
            let z: f64 = StandardNormal.sample(&mut self.process_rng);
            z * self.noise_std_substep
        } else {
            0.0
        };
        let q0 = self.modal.heat_release(self.delayed_u(0.0)) + noise;
        let qh = self.modal.heat_release(self.delayed_u(0.5)) + noise;
        let q1 = self.modal.heat_release(self.delayed_u(1.0)) + noise;
        let nn = self.x.len();
        let h = self.h;
        // Scratch taken out of self so rhs can borrow the modal data.
        let mut work = std::mem::take(&mut self.work);
        work.resize(5 * nn, 0.0);
        let (k1, rest) = work.split_at_mut(nn);
        let (k2, rest) = rest.split_at_mut(nn);
        let (k3, rest) = rest.split_at_mut(nn);
        let (k4, tmp) = rest.split_at_mut(nn);
        let m = &self.modal;
        let x = &mut self.x;
        Self::rhs(m, x, q0, v, k1);
        for i in 0..nn {
            tmp[i] = x[i] + 0.5 * h * k1[i];
        }
        Self::rhs(m, tmp, qh, v, k2);
        for i in 0..nn {
            tmp[i] = x[i] + 0.5 * h * k2[i];
        }
        Self::rhs(m, tmp, qh, v, k3);
        for i in 0..nn {
            tmp[i] = x[i] + h * k3[i];
        }
        Self::rhs(m, tmp, q1, v, k4);
        for i in 0..nn {
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        self.work = work;
        self.node += 1;
        self.record_node();
        let p = self.mic_pressure();
        self.last_filtered = self.filter.process(p);
    }

    fn sensor_noise(&mut self) -> f64 {
        if self.case.sensor_noise_pa > 0.0 {
            let z: f64 = StandardNormal.sample(&mut self.sensor_rng);
            z * self.case.sensor_noise_pa
        } else {
            0.0
        }
    }

    /// Advances one sampling interval with `volts` held (clipped to the saturation).
    pub fn step_volts(&mut self, volts: f64) -> Result<(), RijkeError> {
        if !volts.is_finite() {
            return Err(RijkeError::Numerical(format!(
                "loudspeaker input {volts} V at t = {} s is not finite",
                self.time_s()
            )));
        }
        let sat = self.case.saturation_v;
        let v = volts.clamp(-sat, sat);
        self.voltage = v;
        for _ in 0..self.case.substeps {
            self.substep(v);
        }
        self.samples += 1;
        self.y = self.last_filtered + self.sensor_noise();
        if let Some(i) = self.x.iter().position(|v| !v.is_finite()) {
            let n = self.modal.n_modes();
            let (what, j) = if i < n { ("w", i) } else { ("p", i - n) };
            return Err(RijkeError::Numerical(format!(
                "mode {} {what} became {} at t = {} s",
                j + 1,
                self.x[i],
                self.time_s()
            )));
        }
        Ok(())
    }

    pub fn time_s(&self) -> f64 {
        self.samples as f64 / self.case.sample_rate_hz()
    }

    /// Runs open loop (0 V) for n samples, returning the measured signal at
    /// each sampling instant, the first being the current one.
    pub fn run_open_loop(&mut self, n: usize) -> Result<Vec<f64>, RijkeError> {
        let mut y = Vec::with_capacity(n);
        for _ in 0..n {
            y.push(self.y);
            self.step_volts(0.0)?;
        }
        Ok(y)
    }
}

impl Plant for RijkePlant {
    fn n_inputs(&self) -> usize {
        1
    }
    fn n_outputs(&self) -> usize {
        1
    }
    fn sample_dt(&self) -> f64 {
        1.0 / self.case.sample_rate_hz()
    }
    fn time(&self) -> f64 {
        self.time_s()
    }
    /// The band-passed microphone pressure (Pa) with the seeded sensor noise
    /// of the case (zero if `sensor_noise_pa` is 0), as the DAQ reads it.
    fn measure(&self) -> Vec<f64> {
        vec![self.y]
    }
    fn advance(&mut self, u: &[f64]) -> CResult<()> {
        if u.len() != 1 {
            return Err(ControlError::Dimension(format!(
                "the Rijke tube has one input (loudspeaker volts); got {}",
                u.len()
            )));
        }
        self.step_volts(u[0])
            .map_err(|e| ControlError::Numerical(e.to_string()))
    }
}
