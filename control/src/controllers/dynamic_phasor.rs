//! Dynamic-phasor feedback: our own design after Rowley & Juttijudata
//! (2005), whose equations are not at hand. The idea: near a limit cycle
//! the sensor is a slowly modulated sinusoid, y(t) ~ Re(A(t) e^{i theta(t)}),
//! with theta' = w. Estimate the slowly varying complex amplitude A (the
//! phasor) and actuate with a set gain and phase relative to it, so that
//! the actuation always arrives with the phase that damps the mode,
//! whatever the amplitude.
//!
//! Per mode, at each sampling instant k (dt the sampling interval):
//! 1. Demodulate: z[k] = 2 y[k] e^{-i theta[k]}. If y = Re(A e^{i theta})
//!    then z = A + conj(A) e^{-2 i theta}: the phasor plus a term at -2w.
//! 2. Low-pass: A[k] = H(z)[k], a 2nd-order Butterworth (bilinear transform,
//!    prewarped) with cut-off `cutoff_ratio` times the mode's nominal
//!    frequency, applied to the real and imaginary parts. Unit gain at DC, so
//!    a steady sinusoid at the demodulation frequency gives A exactly; the
//!    -2w term is attenuated by about (cutoff_ratio / 2)^2.
//! 3. Actuate: uf_mode[k] = gain * Re(e^{i phase} A[k] e^{i theta[k]})
//!    = gain |A| cos(theta + arg A + phase). With u = uw - uf, phase = 0
//!    and gain > 0 feed the mode's own oscillation back negatively; `phase`
//!    compensates the plant's (and the zero-order hold's) phase at w.
//! 4. Optionally track the frequency (a frequency-locked loop): if the true
//!    frequency is w + dw, A rotates at dw, so
//!    dw_est = arg(A[k] conj(A[k-1])) / dt and w <- w + rate * dw_est, with
//!    `rate` (per sample, 0 < rate << 1) setting how fast it locks, clamped
//!    to [f_min, f_max], and frozen while |A| < `min_amplitude` (once the
//!    oscillation is controlled down to the noise its phase is noise).
//!    The filter's group delay D = sqrt(2) / (2 pi fc dt) samples sits in
//!    this loop: keep rate below about 0.5 / D (rate = 1 / D was measured
//!    to make the estimate oscillate), and warm-start the controller
//!    (`SwitchOn::warm`) so it locks on the oscillation before acting.
//! 5. theta[k+1] = theta[k] + w dt, wrapped to [-pi, pi) so long runs keep
//!    full precision.
//!
//! Several modes (e.g. the first two Rossiter modes) each run steps 1-5 on
//! the same sensor signal and their uf add. The cut-off must be below the
//! spacing of the modes' frequencies so each filter rejects the others.
//!
//! Choosing gain and phase. For a mode x' = (sigma + i w) x + b e^{i beta} u,
//! y = Re x (beta: the plant's phase from u to the sensor at the mode,
//! zero-order hold included), the phasor follows x, and dropping the term
//! at -2w the loop u = -uf leaves the envelope with
//!   A' = (sigma - (g b / 2) e^{i (beta + phase)} H) A,
//! H the low-pass seen by the slow envelope. So phase = -beta damps it
//! (fastest), the gain must exceed 2 sigma / b, and the damping is
//! proportional to cos(beta + phase). The phase margin is narrower than
//! that +-90 degrees: the imaginary part of the loop term shifts the
//! closed-loop frequency, and H lags the envelope at that offset. On a
//! mode with sigma = 0.03, g b / 2 = 0.125, cut-off 0.2 w, sampled at 0.1
//! (the unit tests), +-30 degrees still damps and +-45 degrees does not.
//! On a plant whose b and beta are unknown (the DNS), beta is measured by
//! switching the phasor on with a moderate gain at a few phases and
//! comparing the mode's amplitude with an uncontrolled continuation from
//! the same state: the log amplitude ratio is c0 + c1 cos(phase + beta)
//! (examples/phasor_tune.rs).
//!
//! On the fast default DNS (M = 0.6) a scan on the limit cycle gives the
//! St 0.40 mode's phase (-8 deg at gain 5) but not the St 0.71 mode's: the
//! scan's -34 deg fed that mode once the St 0.40 mode was down, pulling its
//! frequency down (to f = 0.199 at gain 10, 0.208 at gain 4, from 0.2127).
//! That pull says Im and Re of the loop term: sin(beta + phase) > 0 and
//! cos(beta + phase) < 0, so the phase was moved by -116 deg, to -150 deg;
//! with gains 4 and 6 the sensor RMS then falls from 1.17e-2 to the noise
//! level (README, cases/default-phasor.toml).
//!
//! Frequencies are in cycles per plant time unit (Hz for SI plants); phases
//! in degrees in the configuration.

use super::{Controller, check_state_len};
use crate::error::{ControlError, Result};
use num_complex::Complex64;
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

/// Frequency tracking of one mode (case TOML table `tracking`).
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Tracking {
    /// Fraction of the measured frequency error corrected per sample.
    pub rate: f64,
    pub f_min: f64,
    pub f_max: f64,
    /// No tracking while |A| is below this (sensor units).
    #[serde(default)]
    pub min_amplitude: f64,
}

/// One mode of the dynamic phasor (case TOML `[[...modes]]`).
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PhasorMode {
    /// Oscillation frequency (cycles per time unit), the initial estimate
    /// when tracking.
    pub freq: f64,
    pub gain: f64,
    /// Actuation phase relative to the phasor, degrees.
    pub phase_deg: f64,
    /// Low-pass cut-off as a fraction of `freq` (default 0.2).
    #[serde(default = "default_cutoff_ratio")]
    pub cutoff_ratio: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tracking: Option<Tracking>,
}

fn default_cutoff_ratio() -> f64 {
    0.2
}

impl PhasorMode {
    pub fn new(freq: f64, gain: f64, phase_deg: f64) -> Self {
        PhasorMode {
            freq,
            gain,
            phase_deg,
            cutoff_ratio: default_cutoff_ratio(),
            tracking: None,
        }
    }

    fn validate(&self, i: usize, dt: f64) -> Result<()> {
        let nyq = 0.5 / dt;
        let bad = |msg: String| {
            Err(ControlError::invalid(format!(
                "dynamic phasor mode {i}: {msg}"
            )))
        };
        if !(self.freq.is_finite() && self.freq > 0.0 && self.freq < nyq) {
            return bad(format!(
                "freq = {}: it must lie in (0, {nyq}) (below the Nyquist frequency 1/(2 dt))",
                self.freq
            ));
        }
        if !self.gain.is_finite() || !self.phase_deg.is_finite() {
            return bad("gain and phase_deg must be finite".into());
        }
        let fc = self.cutoff_ratio * self.freq;
        if !(self.cutoff_ratio > 0.0 && fc < nyq) {
            return bad(format!(
                "cutoff_ratio = {}: it must be > 0 with the cut-off below Nyquist",
                self.cutoff_ratio
            ));
        }
        if let Some(t) = &self.tracking {
            if !(t.rate > 0.0 && t.rate < 1.0) {
                return bad(format!("tracking rate = {}: it must lie in (0, 1)", t.rate));
            }
            if !(t.f_min > 0.0 && t.f_min <= self.freq && self.freq <= t.f_max && t.f_max < nyq) {
                return bad(format!(
                    "tracking range [{}, {}] must hold freq = {} and lie in (0, {nyq})",
                    t.f_min, t.f_max, self.freq
                ));
            }
            if t.min_amplitude.is_nan() || t.min_amplitude < 0.0 {
                return bad(format!(
                    "tracking min_amplitude = {}: it must be >= 0",
                    t.min_amplitude
                ));
            }
        }
        Ok(())
    }
}

/// 2nd-order Butterworth low-pass, transposed direct form II.
#[derive(Debug, Clone, Copy)]
struct Biquad {
    b: [f64; 3],
    a: [f64; 2],
}

impl Biquad {
    fn butterworth(fc: f64, dt: f64) -> Self {
        // Prewarped bilinear transform: the -3 dB point lands exactly at fc.
        let k = (PI * fc * dt).tan();
        let norm = 1.0 / (1.0 + std::f64::consts::SQRT_2 * k + k * k);
        let b0 = k * k * norm;
        Biquad {
            b: [b0, 2.0 * b0, b0],
            a: [
                2.0 * (k * k - 1.0) * norm,
                (1.0 - std::f64::consts::SQRT_2 * k + k * k) * norm,
            ],
        }
    }
}

#[derive(Debug, Clone)]
struct ModeState {
    cfg: PhasorMode,
    filt: Biquad,
    theta: f64,
    omega: f64,
    s1: Complex64,
    s2: Complex64,
    a_prev: Complex64,
}

const STATE_PER_MODE: usize = 8;

impl ModeState {
    fn new(cfg: PhasorMode, dt: f64) -> Self {
        let filt = Biquad::butterworth(cfg.cutoff_ratio * cfg.freq, dt);
        let omega = TAU * cfg.freq;
        ModeState {
            cfg,
            filt,
            theta: 0.0,
            omega,
            s1: Complex64::new(0.0, 0.0),
            s2: Complex64::new(0.0, 0.0),
            a_prev: Complex64::new(0.0, 0.0),
        }
    }

    fn step(&mut self, y: f64, dt: f64) -> f64 {
        let z = Complex64::from_polar(2.0 * y, -self.theta);
        let f = self.filt;
        let a = z * f.b[0] + self.s1;
        self.s1 = z * f.b[1] - a * f.a[0] + self.s2;
        self.s2 = z * f.b[2] - a * f.a[1];
        let rot =
            Complex64::from_polar(self.cfg.gain, self.cfg.phase_deg.to_radians() + self.theta);
        let uf = (rot * a).re;
        if let Some(t) = &self.cfg.tracking {
            let thr = t.min_amplitude;
            if a.norm() > thr && self.a_prev.norm() > thr && self.a_prev.norm() > 0.0 {
                let dw = (a * self.a_prev.conj()).arg() / dt;
                self.omega = (self.omega + t.rate * dw).clamp(TAU * t.f_min, TAU * t.f_max);
            }
        }
        self.a_prev = a;
        self.theta = wrap(self.theta + self.omega * dt);
        uf
    }
}

fn wrap(x: f64) -> f64 {
    (x + PI).rem_euclid(TAU) - PI
}

/// Dynamic-phasor controller, SISO (sensor channel 0, one actuator).
#[derive(Debug, Clone)]
pub struct DynamicPhasor {
    dt: f64,
    modes: Vec<ModeState>,
}

impl DynamicPhasor {
    pub fn new(modes: Vec<PhasorMode>, dt: f64) -> Result<Self> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(ControlError::invalid(format!(
                "dynamic phasor: sampling interval = {dt}: it must be positive"
            )));
        }
        if modes.is_empty() {
            return Err(ControlError::invalid(
                "dynamic phasor: no modes given (expected one or more [[modes]])",
            ));
        }
        for (i, m) in modes.iter().enumerate() {
            m.validate(i, dt)?;
        }
        Ok(DynamicPhasor {
            dt,
            modes: modes.into_iter().map(|m| ModeState::new(m, dt)).collect(),
        })
    }

    /// The current (tracked) frequency of each mode, cycles per time unit.
    pub fn frequencies(&self) -> Vec<f64> {
        self.modes.iter().map(|m| m.omega / TAU).collect()
    }

    /// The current phasor (complex amplitude) estimate of each mode.
    pub fn phasors(&self) -> Vec<Complex64> {
        self.modes.iter().map(|m| m.a_prev).collect()
    }
}

impl Controller for DynamicPhasor {
    fn n_inputs(&self) -> usize {
        1
    }
    fn n_outputs(&self) -> usize {
        1
    }
    fn sample_dt(&self) -> Option<f64> {
        Some(self.dt)
    }
    fn output(&mut self, _t: f64, y: &[f64]) -> Vec<f64> {
        let dt = self.dt;
        vec![self.modes.iter_mut().map(|m| m.step(y[0], dt)).sum()]
    }
    fn reset(&mut self) {
        let dt = self.dt;
        for m in &mut self.modes {
            *m = ModeState::new(m.cfg.clone(), dt);
        }
    }
    fn state(&self) -> Vec<f64> {
        self.modes
            .iter()
            .flat_map(|m| {
                [
                    m.theta,
                    m.omega,
                    m.s1.re,
                    m.s1.im,
                    m.s2.re,
                    m.s2.im,
                    m.a_prev.re,
                    m.a_prev.im,
                ]
            })
            .collect()
    }
    fn set_state(&mut self, s: &[f64]) -> Result<()> {
        check_state_len("dynamic phasor", s, STATE_PER_MODE * self.modes.len())?;
        for (m, v) in self.modes.iter_mut().zip(s.chunks_exact(STATE_PER_MODE)) {
            m.theta = v[0];
            m.omega = v[1];
            m.s1 = Complex64::new(v[2], v[3]);
            m.s2 = Complex64::new(v[4], v[5]);
            m.a_prev = Complex64::new(v[6], v[7]);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_amplitude_and_phase_of_a_sinusoid() {
        // y = 0.7 cos(w t + 0.4); gain 1, phase 0 must reproduce y once the
        // filter has settled, and the phasor is 0.7 e^{0.4 i}.
        let dt = 0.05;
        let f = 1.0;
        let mut c = DynamicPhasor::new(vec![PhasorMode::new(f, 1.0, 0.0)], dt).unwrap();
        let mut err = 0.0f64;
        for k in 0..2000 {
            let t = k as f64 * dt;
            let y = 0.7 * (TAU * f * t + 0.4).cos();
            let u = c.output(t, &[y])[0];
            if k > 1000 {
                err = err.max((u - y).abs());
            }
        }
        let a = c.phasors()[0];
        eprintln!("phasor err {err:e}, A = {a}");
        // The -2w term leaks through the filter: |H(2w)| for cut-off 0.2 w
        // is about 1e-2 of 0.7; measured 6.5e-3.
        assert!(err < 8e-3, "{err}");
        assert!(
            (a.norm() - 0.7).abs() < 8e-3 && (a.arg() - 0.4).abs() < 1.2e-2,
            "{a}"
        );
    }

    #[test]
    fn phase_setting_shifts_the_actuation() {
        // phase_deg = 90: uf = Re(i A e^{i theta}) = -|A| sin(theta + arg A).
        let dt = 0.05;
        let mut c = DynamicPhasor::new(vec![PhasorMode::new(1.0, 2.0, 90.0)], dt).unwrap();
        let mut err = 0.0f64;
        for k in 0..2000 {
            let t = k as f64 * dt;
            let u = c.output(t, &[(TAU * t).cos()])[0];
            if k > 1000 {
                err = err.max((u + 2.0 * (TAU * t).sin()).abs());
            }
        }
        // Twice the leakage of the test above (gain 2); measured 1.85e-2.
        eprintln!("phase 90 err {err:e}");
        assert!(err < 2.4e-2, "{err}");
    }

    #[test]
    fn tracks_an_offset_frequency() {
        let dt = 0.05;
        let mut m = PhasorMode::new(1.0, 1.0, 0.0);
        m.tracking = Some(Tracking {
            rate: 0.02,
            f_min: 0.8,
            f_max: 1.2,
            min_amplitude: 0.1,
        });
        let mut c = DynamicPhasor::new(vec![m], dt).unwrap();
        let f_true = 1.07;
        for k in 0..3000 {
            let t = k as f64 * dt;
            c.output(t, &[(TAU * f_true * t).sin()]);
        }
        let f = c.frequencies()[0];
        eprintln!("tracked f {f}");
        // Locks to the true frequency; the -2w ripple leaking through the
        // filter jitters the estimate (measured |f - f_true| = 2.7e-4).
        assert!((f - f_true).abs() < 1e-3, "{f}");
    }

    #[test]
    fn two_modes_and_state_round_trip() {
        let dt = 0.02;
        let modes = vec![
            PhasorMode::new(0.8, 1.0, 0.0),
            PhasorMode::new(1.6, 0.5, 30.0),
        ];
        let mut a = DynamicPhasor::new(modes.clone(), dt).unwrap();
        let mut b = DynamicPhasor::new(modes, dt).unwrap();
        let y = |k: usize| (k as f64 * 0.3).sin() + 0.5 * (k as f64 * 0.2).cos();
        for k in 0..100 {
            a.output(0.0, &[y(k)]);
        }
        b.set_state(&a.state()).unwrap();
        for k in 100..200 {
            assert_eq!(a.output(0.0, &[y(k)]), b.output(0.0, &[y(k)]));
        }
        assert!(b.set_state(&[0.0; 3]).is_err());
        b.reset();
        assert!(b.state().iter().skip(2).take(6).all(|v| *v == 0.0));
    }

    /// One lightly unstable mode sampled with a zero-order hold:
    /// x' = (sigma + i w) x + b e^{i beta} u, y = Re x (a real 2-state
    /// system), advanced exactly over each sampling interval.
    struct Mode {
        x: Complex64,
        lam: Complex64,
        bin: Complex64,
    }

    impl Mode {
        fn new(f: f64, sigma: f64, b: f64, beta_deg: f64, x0: f64) -> Self {
            Mode {
                x: Complex64::new(x0, 0.0),
                lam: Complex64::new(sigma, TAU * f),
                bin: Complex64::from_polar(b, beta_deg.to_radians()),
            }
        }
        fn advance(&mut self, u: f64, dt: f64) {
            let e = (self.lam * dt).exp();
            self.x = e * self.x + (e - 1.0) / self.lam * self.bin * u;
        }
    }

    /// Runs the mode uncontrolled for `t_on`, with the phasor warm, then
    /// closed loop (u = -uf) until `t_end`; returns |x| at t_on and at the
    /// end and the RMS of y over the last 50 time units. `noise_sd` is added
    /// to the sensor (seeded).
    fn closed_loop(
        mode_freq: f64,
        cfg: PhasorMode,
        beta_deg: f64,
        noise_sd: f64,
        t_end: f64,
    ) -> (f64, f64, f64) {
        use rand::{Rng, SeedableRng};
        let dt = 0.1; // the fast default's sampling interval
        let (t_on, sigma, b) = (30.0, 0.03, 0.05);
        let mut p = Mode::new(mode_freq, sigma, b, beta_deg, 0.01);
        let mut c =
            super::super::SwitchOn::new(DynamicPhasor::new(vec![cfg], dt).unwrap(), t_on).warm();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let n = (t_end / dt).round() as usize;
        let (mut a_on, mut tail) = (0.0, vec![]);
        for k in 0..n {
            let t = k as f64 * dt;
            if k == (t_on / dt).round() as usize {
                a_on = p.x.norm();
            }
            let y = p.x.re;
            let ym = y + noise_sd * rng.sample::<f64, _>(rand_distr::StandardNormal);
            let uf = c.output(t, &[ym])[0];
            p.advance(-uf, dt);
            if t >= t_end - 50.0 {
                tail.push(p.x.re);
            }
        }
        let rms = (tail.iter().map(|v| v * v).sum::<f64>() / tail.len() as f64).sqrt();
        (a_on, p.x.norm(), rms)
    }

    #[test]
    fn stabilizes_an_unstable_mode_with_the_compensating_phase() {
        // The design rule of the module docs: phase_deg = -beta. The mode
        // grows at 0.03 per time unit; gain 5 gives the envelope a decay
        // rate of at most g b / 2 - sigma = 0.095 (the low-pass lag lowers it).
        let (f, beta) = (0.2127, 70.0);
        let (a_on, a_end, _) = closed_loop(f, PhasorMode::new(f, 5.0, -beta), beta, 0.0, 300.0);
        eprintln!("phase -beta: |x| {a_on:e} at switch-on, {a_end:e} at the end");
        // Measured 1.33e-7 of a_on after 270 time units (decay rate 0.059).
        assert!(a_end < 1e-6 * a_on, "{a_end} vs {a_on}");
        // The phase margin is narrow: the gain's imaginary part shifts the
        // closed-loop frequency, and the low-pass lags the phasor at that
        // offset. Measured |x| after 270 time units relative to switch-on:
        // +30 deg 8.6e-3, -30 deg 0.23, +-45 deg 8.4 and 107, +-60 deg 3.2e3
        // and 1.9e4, +-120 deg ~1.4e10, 180 deg 1.3e12.
        for off in [30.0, -30.0] {
            let (a_on, a_end, _) =
                closed_loop(f, PhasorMode::new(f, 5.0, -beta + off), beta, 0.0, 300.0);
            assert!(a_end < 0.5 * a_on, "{off}: {a_end} vs {a_on}");
        }
        for off in [60.0, -60.0, 120.0, -120.0, 180.0] {
            let (a_on, a_end, _) =
                closed_loop(f, PhasorMode::new(f, 5.0, -beta + off), beta, 0.0, 300.0);
            assert!(a_end > 100.0 * a_on, "{off}: {a_end} vs {a_on}");
        }
    }

    #[test]
    fn drives_a_detuned_mode_to_the_noise_level() {
        // The DNS demonstration in miniature: measurement noise of the
        // paper's variance, and a mode 4 % above the controller's frequency.
        let sd = 7.5e-7f64.sqrt();
        let (f, beta) = (0.2127, -30.0);
        let mut m = PhasorMode::new(f / 1.04, 5.0, -beta);
        let (a_on, _, rms) = closed_loop(f, m.clone(), beta, sd, 400.0);
        eprintln!("fixed frequency: |x| {a_on:e} at switch-on, tail rms {rms:e} (noise sd {sd:e})");
        // From 2.5e-2 to below the noise the controller sees: the detuning
        // costs some phase (the phasor rotates at the offset and the filter
        // lags it) but gain 5 still damps. Measured tail rms 0.15 sd.
        assert!(rms < 0.5 * sd, "{rms}");
        // Tracking locks on while the mode is large but, once the mode is
        // down, the frequency estimate wanders with the noise above
        // min_amplitude and the phase with it: measured tail rms 1.52 sd.
        // Why the DNS demonstration does not track.
        m.tracking = Some(Tracking {
            rate: 0.02,
            f_min: 0.15,
            f_max: 0.3,
            min_amplitude: 3.0 * sd,
        });
        let (_, _, rms_tracked) = closed_loop(f, m, beta, sd, 400.0);
        eprintln!("tracked: tail rms {rms_tracked:e}");
        assert!(rms_tracked < 2.0 * sd, "{rms_tracked}");
    }

    #[test]
    fn bad_configuration_is_named() {
        let e = DynamicPhasor::new(vec![PhasorMode::new(30.0, 1.0, 0.0)], 0.05)
            .unwrap_err()
            .to_string();
        assert!(e.contains("mode 0") && e.contains("Nyquist"), "{e}");
        assert!(DynamicPhasor::new(vec![], 0.05).is_err());
    }
}
