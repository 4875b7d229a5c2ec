//! The sampled-data control loop (the paper's Fig. 1), plant-independent.
//!
//! At each sampling instant t_k:
//! 1. y = plant.measure() (the clean sensor reading);
//! 2. ym = y + n, n ~ N(0, variance) per channel, seeded: what the
//!    controller sees;
//! 3. uw = forcing(k), uf = controller(t_k, ym) (0 without feedback);
//! 4. u = uw - uf, held over the interval: the plant gets u, or with a
//!    sample-rate actuator the actuator's output a[k] (see
//!    `controllers::actuator`), and advances one sampling interval.
//!
//! The record holds t, y (clean), ym, uw, uf, u and the plant input; as a
//! `TimeSeries` it is the closed-loop layout (y = ym, uw, uf, u = uw - uf)
//! that `cavity identify` reads. The file's y is the measured sensor (what
//! the controller saw and what a rig records), so OCID's controller fit
//! uf <- ym is exact rather than disturbed by the noise it never saw.
//!
//! The measurement noise of sample k comes from its own ChaCha stream
//! (seed, k), so the random state is the sample index: the loop's whole
//! state is (k, controller state, actuator state), exported by
//! [`Loop::state`] and restored by [`Loop::set_state`] bit for bit.

use crate::controllers::{Controller, DiscreteActuator, Forcing};
use crate::error::{ControlError, Result};
use crate::plant::Plant;
use crate::timeseries::TimeSeries;
use ndarray::Array2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// Gaussian measurement noise added to the sensor before the controller
/// sees it. The paper used variance 7.5e-7.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct MeasurementNoise {
    pub variance: f64,
    pub seed: u64,
}

impl MeasurementNoise {
    pub fn none() -> Self {
        MeasurementNoise {
            variance: 0.0,
            seed: 0,
        }
    }

    /// Noise of sample k, channel by channel: a pure function of (seed, k).
    pub fn sample(&self, k: u64, n_channels: usize) -> Vec<f64> {
        if self.variance == 0.0 {
            return vec![0.0; n_channels];
        }
        // The constant keeps these streams apart from other users of the
        // same seed (plant process noise).
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ 0x6d65_6173_7572_6521);
        rng.set_stream(k);
        let sd = self.variance.sqrt();
        (0..n_channels)
            .map(|_| sd * rng.sample::<f64, _>(StandardNormal))
            .collect()
    }

    fn validate(&self) -> Result<()> {
        if !(self.variance.is_finite() && self.variance >= 0.0) {
            return Err(ControlError::invalid(format!(
                "measurement noise variance = {}: it must be finite and >= 0",
                self.variance
            )));
        }
        Ok(())
    }
}

/// What happened at one sampling instant.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    pub k: u64,
    pub t: f64,
    /// Clean sensor reading.
    pub y: Vec<f64>,
    /// The reading with measurement noise, as the controller saw it.
    pub y_measured: Vec<f64>,
    pub uw: Vec<f64>,
    pub uf: Vec<f64>,
    /// uw - uf.
    pub u: Vec<f64>,
    /// What the plant is driven with over the interval (u, or the
    /// actuator output).
    pub plant_input: Vec<f64>,
}

/// The loop's record, one row per sampling instant.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Record {
    pub samples: Vec<Sample>,
}

impl Record {
    pub fn len(&self) -> usize {
        self.samples.len()
    }
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// The closed-loop time series (y measured, i.e. with the measurement
    /// noise; uw, uf, u = uw - uf), with the recorded times and the noise
    /// settings in its attributes.
    pub fn to_timeseries(&self, dt: f64, noise: &MeasurementNoise) -> Result<TimeSeries> {
        let n = self.samples.len();
        if n == 0 {
            return Err(ControlError::invalid("the loop record has no samples"));
        }
        let q = self.samples[0].y.len();
        let p = self.samples[0].u.len();
        let y = Array2::from_shape_fn((n, q), |(k, j)| self.samples[k].y_measured[j]);
        let uw = Array2::from_shape_fn((n, p), |(k, j)| self.samples[k].uw[j]);
        let uf = Array2::from_shape_fn((n, p), |(k, j)| self.samples[k].uf[j]);
        let mut ts = TimeSeries::closed_loop(dt, y, uw, uf)?;
        for (k, s) in self.samples.iter().enumerate() {
            ts.time[k] = s.t;
        }
        ts.meta.extra.insert(
            "y".into(),
            "measured sensor output: the plant output plus the measurement noise, as the controller saw it".into(),
        );
        ts.meta.measurement_noise_variance = Some(noise.variance);
        ts.meta.measurement_noise_seed = Some(noise.seed);
        ts.validate()?;
        Ok(ts)
    }
}

/// The loop's full state between samples (for checkpoints). The f64 vectors
/// serialize as their bit patterns, so JSON round trips are exact.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoopState {
    /// Index of the next sampling instant.
    pub sample: u64,
    #[serde(with = "f64_bits")]
    pub controller: Vec<f64>,
    #[serde(with = "f64_bits")]
    pub actuator: Vec<f64>,
}

mod f64_bits {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};
    pub fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
        v.iter()
            .map(|x| x.to_bits())
            .collect::<Vec<u64>>()
            .serialize(s)
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        Ok(Vec::<u64>::deserialize(d)?
            .into_iter()
            .map(f64::from_bits)
            .collect())
    }
}

/// Checks the pieces fit the plant; messages say which and by how much.
pub fn check_fit(
    plant: &dyn Plant,
    forcing: &Forcing,
    feedback: Option<&dyn Controller>,
    noise: &MeasurementNoise,
    actuator: Option<&DiscreteActuator>,
) -> Result<()> {
    noise.validate()?;
    let (p, q, dt) = (plant.n_inputs(), plant.n_outputs(), plant.sample_dt());
    if forcing.n_channels() != p {
        return Err(ControlError::Dimension(format!(
            "the forcing has {} channel(s) but the plant has {p} input(s)",
            forcing.n_channels()
        )));
    }
    if let Some(c) = feedback {
        if c.n_outputs() != p {
            return Err(ControlError::Dimension(format!(
                "the controller drives {} actuator(s) but the plant has {p} input(s)",
                c.n_outputs()
            )));
        }
        if c.n_inputs() > q {
            return Err(ControlError::Dimension(format!(
                "the controller reads {} sensor(s) but the plant has {q} output(s)",
                c.n_inputs()
            )));
        }
        if let Some(cdt) = c.sample_dt()
            && (cdt - dt).abs() > 1e-9 * dt.abs()
        {
            return Err(ControlError::invalid(format!(
                "the controller's sampling interval is {cdt} but the plant is sampled every {dt}"
            )));
        }
    }
    if let Some(a) = actuator {
        if p != 1 {
            return Err(ControlError::Dimension(format!(
                "the actuator model is single-input but the plant has {p} inputs"
            )));
        }
        let adt = a.state_space().dt;
        if (adt - dt).abs() > 1e-9 * dt.abs() {
            return Err(ControlError::invalid(format!(
                "the actuator was discretized at {adt} but the plant is sampled every {dt}"
            )));
        }
    }
    Ok(())
}

/// Steps 2-4 of the module doc for sample k, given y. Advances the
/// controller and the actuator; the plant is the caller's.
fn compute<'c>(
    k: u64,
    t: f64,
    y: Vec<f64>,
    forcing: &Forcing,
    feedback: Option<&mut (dyn Controller + 'c)>,
    noise: &MeasurementNoise,
    actuator: Option<&mut DiscreteActuator>,
) -> Sample {
    let y_measured: Vec<f64> = y
        .iter()
        .zip(noise.sample(k, y.len()))
        .map(|(a, b)| a + b)
        .collect();
    let uw = forcing.value(k);
    let uf = match feedback {
        Some(c) => c.output(t, &y_measured[..c.n_inputs()]),
        None => vec![0.0; uw.len()],
    };
    let u: Vec<f64> = uw.iter().zip(&uf).map(|(w, f)| w - f).collect();
    let plant_input = match actuator {
        Some(a) => {
            let out = vec![a.output()];
            a.advance(u[0]);
            out
        }
        None => u.clone(),
    };
    Sample {
        k,
        t,
        y,
        y_measured,
        uw,
        uf,
        u,
        plant_input,
    }
}

/// Runs `n_samples` sampling intervals from the plant's current state and
/// returns the closed-loop record.
pub fn run_loop(
    plant: &mut dyn Plant,
    forcing: &Forcing,
    mut feedback: Option<&mut dyn Controller>,
    noise: MeasurementNoise,
    mut actuator: Option<&mut DiscreteActuator>,
    n_samples: usize,
) -> Result<TimeSeries> {
    check_fit(
        plant,
        forcing,
        feedback.as_deref(),
        &noise,
        actuator.as_deref(),
    )?;
    let mut rec = Record::default();
    for k in 0..n_samples as u64 {
        let s = compute(
            k,
            plant.time(),
            plant.measure(),
            forcing,
            feedback.as_deref_mut(),
            &noise,
            actuator.as_deref_mut(),
        );
        plant.advance(&s.plant_input)?;
        rec.samples.push(s);
    }
    rec.to_timeseries(plant.sample_dt(), &noise)
}

/// The loop stepped one sample at a time, owning its controller, forcing
/// and actuator (not the plant, so the caller can checkpoint the plant
/// between samples).
pub struct Loop {
    forcing: Forcing,
    feedback: Option<Box<dyn Controller>>,
    noise: MeasurementNoise,
    actuator: Option<DiscreteActuator>,
    k: u64,
    record: Record,
}

impl Loop {
    pub fn new(
        forcing: Forcing,
        feedback: Option<Box<dyn Controller>>,
        noise: MeasurementNoise,
        actuator: Option<DiscreteActuator>,
    ) -> Result<Self> {
        noise.validate()?;
        Ok(Loop {
            forcing,
            feedback,
            noise,
            actuator,
            k: 0,
            record: Record::default(),
        })
    }

    /// Checks the loop fits a plant (call before the first step).
    pub fn check(&self, plant: &dyn Plant) -> Result<()> {
        check_fit(
            plant,
            &self.forcing,
            self.feedback.as_deref(),
            &self.noise,
            self.actuator.as_ref(),
        )
    }

    /// Index of the next sampling instant.
    pub fn sample_index(&self) -> u64 {
        self.k
    }

    pub fn noise(&self) -> &MeasurementNoise {
        &self.noise
    }

    /// One sampling instant given the sensor reading at time t: returns the
    /// sample (with `plant_input`, to be held over the next interval) and
    /// records it. For plants the caller advances itself (the driver, which
    /// steps a DNS solver step by solver step between samples).
    pub fn compute(&mut self, t: f64, y: Vec<f64>) -> &Sample {
        let s = compute(
            self.k,
            t,
            y,
            &self.forcing,
            self.feedback.as_deref_mut(),
            &self.noise,
            self.actuator.as_mut(),
        );
        self.k += 1;
        self.record.samples.push(s);
        self.record.samples.last().expect("just pushed")
    }

    /// Measure, compute and advance the plant one sampling interval.
    pub fn step(&mut self, plant: &mut dyn Plant) -> Result<&Sample> {
        let (t, y) = (plant.time(), plant.measure());
        let input = self.compute(t, y).plant_input.clone();
        plant.advance(&input)?;
        Ok(self.record.samples.last().expect("just pushed"))
    }

    pub fn record(&self) -> &Record {
        &self.record
    }

    /// Hands over the record so far and starts an empty one (for writing
    /// the record in chunks).
    pub fn take_record(&mut self) -> Record {
        std::mem::take(&mut self.record)
    }

    pub fn state(&self) -> LoopState {
        LoopState {
            sample: self.k,
            controller: self
                .feedback
                .as_ref()
                .map(|c| c.state())
                .unwrap_or_default(),
            actuator: self
                .actuator
                .as_ref()
                .map(|a| a.state())
                .unwrap_or_default(),
        }
    }

    /// Restores a state from [`Loop::state`] of a loop built with the same
    /// configuration.
    pub fn set_state(&mut self, s: &LoopState) -> Result<()> {
        match &mut self.feedback {
            Some(c) => c.set_state(&s.controller)?,
            None if !s.controller.is_empty() => {
                return Err(ControlError::invalid(
                    "saved loop state holds a controller state but this loop has no controller",
                ));
            }
            None => {}
        }
        match &mut self.actuator {
            Some(a) => a.set_state(&s.actuator)?,
            None if !s.actuator.is_empty() => {
                return Err(ControlError::invalid(
                    "saved loop state holds an actuator state but this loop has no actuator",
                ));
            }
            None => {}
        }
        self.k = s.sample;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controllers::forcing::ForcingSpec;
    use crate::controllers::{
        ActuatorParams, DynamicPhasor, ForcingComponent, LtiController, PhaseShift, PhasorMode,
        SwitchOn,
    };
    use crate::linalg;
    use crate::lqg::{self, LqgOptions};
    use crate::lti::StateSpace;
    use crate::lti_plant::LtiPlant;
    use ndarray::{Array1, array, s};
    use std::f64::consts::TAU;

    /// r R(theta): a discrete oscillatory mode with poles r e^{+-i theta}.
    fn oscillator(r: f64, theta: f64) -> Array2<f64> {
        let (c, s) = (theta.cos(), theta.sin());
        array![[r * c, -r * s], [r * s, r * c]]
    }

    /// Ackermann: the gain K with eig(A - B K) = roots of z^2 + a1 z + a0
    /// (2 states, single input).
    fn ackermann(a: &Array2<f64>, b: &Array2<f64>, a1: f64, a0: f64) -> Array2<f64> {
        let ab = a.dot(b);
        let wc = array![[b[[0, 0]], ab[[0, 0]]], [b[[1, 0]], ab[[1, 0]]]];
        let phi = a.dot(a) + a * a1 + Array2::<f64>::eye(2) * a0;
        array![[0.0, 1.0]].dot(&linalg::inv(&wc).unwrap()).dot(&phi)
    }

    fn unstable_plant() -> StateSpace {
        StateSpace::new(
            oscillator(1.05, 0.3),
            array![[0.0], [1.0]],
            array![[1.0, 0.0]],
            array![[0.0]],
            0.1,
        )
        .unwrap()
    }

    /// Observer-based state feedback: xh+ = (A - B K - L C) xh + L y,
    /// uf = K xh (so u = -K xh without forcing).
    fn observer_controller(p: &StateSpace) -> StateSpace {
        let (a, b, c) = (&p.a, &p.b, &p.c);
        // A - B K poles 0.5 +- 0.2i; A - L C poles 0.4 +- 0.1i.
        let k = ackermann(a, b, -1.0, 0.29);
        let l = ackermann(&a.t().to_owned(), &c.t().to_owned(), -0.8, 0.17)
            .t()
            .to_owned();
        let ac = a - &b.dot(&k) - &l.dot(c);
        StateSpace::new(ac, l, k, array![[0.0]], p.dt).unwrap()
    }

    fn impulse_forcing(amp: f64, n_ch: usize, dt: f64) -> Forcing {
        let spec = ForcingSpec {
            amplitude: 1.0,
            channel: 0,
            components: vec![ForcingComponent::Impulse {
                amplitude: amp,
                t_start: 0.0,
            }],
        };
        Forcing::new(&spec, dt, n_ch).unwrap()
    }

    fn noise_forcing(std: f64, seed: u64, duration: f64, dt: f64) -> Forcing {
        let spec = ForcingSpec {
            amplitude: 1.0,
            channel: 0,
            components: vec![ForcingComponent::WhiteNoise {
                std,
                band: None,
                seed,
                t_start: 0.0,
                duration,
            }],
        };
        Forcing::new(&spec, dt, 1).unwrap()
    }

    #[test]
    fn lti_controller_stabilizes_an_unstable_plant() {
        let sys = unstable_plant();
        let poles = linalg::eigvals(&sys.a).unwrap();
        assert!(
            poles.iter().all(|p| p.norm() > 1.04),
            "open loop is unstable"
        );
        let mut ctrl = LtiController::new(observer_controller(&sys));
        let x0 = array![1.0, 0.5];
        let mut plant = LtiPlant::new(sys.clone())
            .unwrap()
            .with_state(x0.clone())
            .unwrap();
        let n = 300;
        let forcing = impulse_forcing(0.5, 1, sys.dt);
        let ts = run_loop(
            &mut plant,
            &forcing,
            Some(&mut ctrl),
            MeasurementNoise::none(),
            None,
            n,
        )
        .unwrap();
        assert!(ts.is_closed_loop());
        let (uw, uf) = (ts.uw.as_ref().unwrap(), ts.uf.as_ref().unwrap());
        // The recorded u is uw - uf exactly, and uw is the impulse.
        for k in 0..n {
            assert_eq!(ts.u[[k, 0]], uw[[k, 0]] - uf[[k, 0]]);
            assert_eq!(uw[[k, 0]], if k == 0 { 0.5 } else { 0.0 });
            assert!((ts.time[k] - k as f64 * sys.dt).abs() < 1e-12);
        }
        // The plant saw u held: re-simulating it with the recorded u gives
        // the recorded y (same arithmetic, so exactly).
        let mut x = x0;
        for k in 0..n {
            assert_eq!(ts.y[[k, 0]], sys.c.dot(&x)[0]);
            x = sys.a.dot(&x) + &sys.b.column(0) * ts.u[[k, 0]];
        }
        let peak = ts.y.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let tail =
            ts.y.slice(s![n - 20.., ..])
                .iter()
                .fold(0.0f64, |m, v| m.max(v.abs()));
        // Closed-loop poles have |z| <= 0.54, so 280 samples decay by
        // 0.54^280 ~ 1e-75: only round-off is left (measured peak 1.6, tail 3.8e-74).
        eprintln!("peak {peak:e} tail {tail:e}");
        assert!(tail < 1e-30 * peak, "peak {peak}, tail {tail}");
        // Open loop the same start grows like 1.05^k.
        let mut open = LtiPlant::new(sys.clone())
            .unwrap()
            .with_state(array![1.0, 0.5])
            .unwrap();
        let ts_open = run_loop(
            &mut open,
            &Forcing::none(1),
            None,
            MeasurementNoise::none(),
            None,
            n,
        )
        .unwrap();
        assert!(ts_open.y.iter().fold(0.0f64, |m, v| m.max(v.abs())) > 1e5);
    }

    #[test]
    fn loop_with_actuator_runs_the_lqg_design_closed_loop() {
        // A1's LQG designed with the actuator, run in this loop with the
        // sample-rate actuator, must be exactly the design's closed loop
        // uw -> y (same model, same sign convention, same discretization).
        let sys = unstable_plant();
        let act = ActuatorParams::paper();
        let mut opt = LqgOptions::new(2.5e-3, 1e-4);
        opt.actuator = Some(lqg::Actuator {
            wn: act.omega,
            zeta: act.zeta,
            k: act.gain,
        });
        let design = lqg::design(&sys, &opt).unwrap();
        let cl = design.closed_loop().unwrap();
        assert!(cl.is_stable().unwrap());
        let n = 400;
        let forcing = impulse_forcing(1.0, 1, sys.dt);
        let mut uw = Array2::zeros((n, 1));
        uw[[0, 0]] = 1.0;
        let y_design = cl.simulate(&uw, None).unwrap();
        let mut plant = LtiPlant::new(sys.clone()).unwrap();
        let mut ctrl = LtiController::new(design.controller.clone());
        let mut actuator = DiscreteActuator::new(act, sys.dt).unwrap();
        let ts = run_loop(
            &mut plant,
            &forcing,
            Some(&mut ctrl),
            MeasurementNoise::none(),
            Some(&mut actuator),
            n,
        )
        .unwrap();
        let peak = y_design.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let err = (&ts.y - &y_design)
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()));
        eprintln!("LQG loop vs design: peak {peak:e}, max diff {err:e}");
        // Same arithmetic up to the order of additions (measured 6.1e-15).
        assert!(err <= 1e-12 * peak, "{err} vs peak {peak}");
        assert!(ts.y[[n - 1, 0]].abs() < 1e-6 * peak, "decays");
    }

    fn noisy_run(noise_seed: u64, forcing_seed: u64) -> TimeSeries {
        let sys = unstable_plant();
        let mut ctrl = LtiController::new(observer_controller(&sys));
        let mut plant = LtiPlant::new(sys.clone()).unwrap();
        let forcing = noise_forcing(0.1, forcing_seed, 20.0, sys.dt);
        let noise = MeasurementNoise {
            variance: 1e-4,
            seed: noise_seed,
        };
        run_loop(&mut plant, &forcing, Some(&mut ctrl), noise, None, 300).unwrap()
    }

    #[test]
    fn same_seeds_same_record() {
        let a = noisy_run(1, 2);
        assert_eq!(a, noisy_run(1, 2));
        let b = noisy_run(3, 2);
        let c = noisy_run(1, 4);
        assert!(a.y != b.y && a.uw == b.uw, "measurement noise seed");
        assert!(a.uw != c.uw, "forcing seed");
        assert!(a.y.iter().all(|v| v.is_finite()));
        assert_eq!(a.meta.measurement_noise_variance, Some(1e-4));
        assert!(
            a.meta.extra["y"].starts_with("measured"),
            "{}",
            a.meta.extra["y"]
        );
    }

    #[test]
    fn recorded_y_is_what_the_controller_saw() {
        // The recorded y is the measured sensor: the controller re-run on
        // it reproduces the recorded uf (what OCID's controller fit needs).
        let sys = unstable_plant();
        let ctrl_sys = observer_controller(&sys);
        let ts = noisy_run(1, 2);
        let uf = ctrl_sys.simulate(&ts.y, None).unwrap();
        let rec_uf = ts.uf.as_ref().unwrap();
        let err = (&uf - rec_uf).iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let peak = rec_uf.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        // Same arithmetic up to the order of additions (measured 0).
        assert!(err <= 1e-12 * peak, "{err} vs peak {peak}");
        // And it differs from the clean output by exactly the seeded noise.
        let mut l = Loop::new(
            noise_forcing(0.1, 2, 20.0, sys.dt),
            Some(Box::new(LtiController::new(ctrl_sys))),
            MeasurementNoise {
                variance: 1e-4,
                seed: 1,
            },
            None,
        )
        .unwrap();
        let mut plant = LtiPlant::new(sys.clone()).unwrap();
        for _ in 0..300 {
            l.step(&mut plant).unwrap();
        }
        let noise = *l.noise();
        let ts2 = l.record().to_timeseries(sys.dt, &noise).unwrap();
        assert_eq!(ts2, ts);
        for (k, smp) in l.record().samples.iter().enumerate() {
            assert_eq!(ts.y[[k, 0]], smp.y[0] + noise.sample(k as u64, 1)[0]);
        }
    }

    #[test]
    fn noise_has_the_set_variance() {
        let nz = MeasurementNoise {
            variance: 7.5e-7,
            seed: 5,
        };
        let n = 20000;
        let v: Vec<f64> = (0..n).map(|k| nz.sample(k, 1)[0]).collect();
        let var = v.iter().map(|x| x * x).sum::<f64>() / n as f64;
        // Sample variance of N(0, s^2) from 2e4 draws: relative std
        // sqrt(2/2e4) = 1%; 4% is four sigma.
        assert!((var / 7.5e-7 - 1.0).abs() < 0.04, "{var}");
        let lag1 = v.windows(2).map(|w| w[0] * w[1]).sum::<f64>() / n as f64 / var;
        assert!(lag1.abs() < 0.03, "white: lag-1 correlation {lag1}");
    }

    /// A loop with every kind of state: a switched-on phase-shift
    /// controller, a sample-rate actuator, measurement noise and forcing.
    fn stateful_loop(sys: &StateSpace) -> Loop {
        let ctrl = SwitchOn::new(PhaseShift::new(0.3, 2.5).unwrap(), 1.0).warm();
        let act = DiscreteActuator::new(ActuatorParams::paper(), sys.dt).unwrap();
        let noise = MeasurementNoise {
            variance: 1e-6,
            seed: 9,
        };
        Loop::new(
            noise_forcing(0.05, 3, 30.0, sys.dt),
            Some(Box::new(ctrl)),
            noise,
            Some(act),
        )
        .unwrap()
    }

    #[test]
    fn two_halves_with_checkpoint_equal_one_run() {
        let sys = StateSpace::new(
            oscillator(0.99, 0.5),
            array![[0.0], [1.0]],
            array![[1.0, 0.0]],
            array![[0.0]],
            0.1,
        )
        .unwrap();
        let mk_plant = || {
            LtiPlant::new(sys.clone())
                .unwrap()
                .with_process_noise(array![[0.0], [1.0]], 1e-3, 21)
                .unwrap()
        };
        let n = 400;
        let mut whole = stateful_loop(&sys);
        let mut p = mk_plant();
        whole.check(&p).unwrap();
        for _ in 0..n {
            whole.step(&mut p).unwrap();
        }

        let mut first = stateful_loop(&sys);
        let mut p1 = mk_plant();
        for _ in 0..n / 2 {
            first.step(&mut p1).unwrap();
        }
        // Checkpoint through JSON, as a driver would write it.
        let json = serde_json::to_string(&first.state()).unwrap();
        let plant_state = p1.state();
        let mut rec = first.take_record();
        drop(first);

        let mut second = stateful_loop(&sys);
        second
            .set_state(&serde_json::from_str::<LoopState>(&json).unwrap())
            .unwrap();
        let mut p2 = mk_plant();
        p2.set_state(&plant_state).unwrap();
        for _ in n / 2..n {
            second.step(&mut p2).unwrap();
        }
        rec.samples.extend(second.take_record().samples);
        assert_eq!(&rec, whole.record());
        // The pieces did act: the controller switched on at t = 1 and the
        // actuator output differs from u.
        let r = whole.record();
        assert!(r.samples[..10].iter().all(|s| s.uf[0] == 0.0));
        assert!(r.samples[20].uf[0] != 0.0);
        assert!(r.samples[50].plant_input != r.samples[50].u);
        let ts = r.to_timeseries(sys.dt, whole.noise()).unwrap();
        assert_eq!(ts.len(), n);
    }

    #[test]
    fn mismatches_are_refused_before_running() {
        let sys = unstable_plant();
        let mut plant = LtiPlant::new(sys.clone()).unwrap();
        let mut other_dt = sys.clone();
        other_dt.dt = 0.2;
        let mut c = LtiController::new(observer_controller(&other_dt));
        let e = run_loop(
            &mut plant,
            &Forcing::none(1),
            Some(&mut c),
            MeasurementNoise::none(),
            None,
            10,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("sampling interval is 0.2"), "{e}");
        let two_in = StateSpace::new(
            array![[0.5]],
            array![[1.0, 1.0]],
            array![[1.0]],
            array![[0.0, 0.0]],
            0.1,
        )
        .unwrap();
        let mut c2 = LtiController::new(two_in);
        let e = run_loop(
            &mut plant,
            &Forcing::none(1),
            Some(&mut c2),
            MeasurementNoise::none(),
            None,
            10,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("reads 2 sensor(s)"), "{e}");
        assert_eq!(plant.time(), 0.0, "nothing ran");
    }

    /// Phasor test plant: blocks of r R(2 pi f dt), B = [0, 1] and C = [1, 0]
    /// per block, so each block's residue at its pole r e^{i theta} is i/2
    /// and the phase that pulls the pole straight inward is theta - 90 deg.
    fn modal_plant(modes: &[(f64, f64)], dt: f64) -> StateSpace {
        let n = 2 * modes.len();
        let mut a = Array2::zeros((n, n));
        let mut b = Array2::zeros((n, 1));
        let mut c = Array2::zeros((1, n));
        for (i, (r, f)) in modes.iter().enumerate() {
            a.slice_mut(s![2 * i..2 * i + 2, 2 * i..2 * i + 2])
                .assign(&oscillator(*r, TAU * f * dt));
            b[[2 * i + 1, 0]] = 1.0;
            c[[0, 2 * i]] = 1.0;
        }
        StateSpace::new(a, b, c, Array2::zeros((1, 1)), dt).unwrap()
    }

    fn rms(v: &[f64]) -> f64 {
        (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
    }

    /// Runs the phasor loop from x0 and returns y.
    fn phasor_run(sys: &StateSpace, modes: Vec<PhasorMode>, x0: Array1<f64>, n: usize) -> Vec<f64> {
        let mut plant = LtiPlant::new(sys.clone())
            .unwrap()
            .with_state(x0)
            .unwrap()
            .with_process_noise(sys.b.clone(), 1e-4, 17)
            .unwrap();
        let mut ctrl = DynamicPhasor::new(modes, sys.dt).unwrap();
        let noise = MeasurementNoise {
            variance: 1e-8,
            seed: 18,
        };
        let ts = run_loop(
            &mut plant,
            &Forcing::none(1),
            Some(&mut ctrl),
            noise,
            None,
            n,
        )
        .unwrap();
        ts.y.column(0).to_vec()
    }

    #[test]
    fn dynamic_phasor_stabilizes_with_the_right_phase_only() {
        let (dt, f, r) = (0.05, 1.0, 1.003);
        let sys = modal_plant(&[(r, f)], dt);
        let theta_deg = (TAU * f * dt).to_degrees();
        let mode = |phase: f64| vec![PhasorMode::new(f, 0.03, phase)];
        let n = 1500;
        let start = array![1.0, 0.0];
        // The noise level: the same loop started at rest.
        let floor = rms(&phasor_run(&sys, mode(theta_deg - 90.0), Array1::zeros(2), n)[n - 500..]);
        let good = phasor_run(&sys, mode(theta_deg - 90.0), start.clone(), n);
        let bad = phasor_run(&sys, mode(theta_deg + 90.0), start, n);
        let (g, b) = (rms(&good[n - 500..]), rms(&bad[n - 500..]));
        eprintln!("floor {floor:e} good {g:e} bad {b:e}");
        // Right phase: from amplitude 1 down to the noise level
        // (measured on the recorded, i.e. measured, y: floor 4.77e-4,
        // good 4.77e-4, ratio 1.000).
        assert!(floor < 2e-3 && g < 1.2 * floor, "floor {floor}, good {g}");
        // Opposite phase: the pole moves out to ~1.018 and y grows
        // (measured 1.9e8).
        assert!(b > 1e6, "bad {b}");
    }

    #[test]
    fn dynamic_phasor_tracks_a_mistuned_frequency() {
        // Told 0.95 for a mode at 1.0. Warm-started, the frequency-locked
        // loop locks onto the growing oscillation before switch-on at
        // t = 50 (sample 1000); then the loop reaches the noise level.
        let (dt, f, r) = (0.05, 1.0, 1.003);
        let sys = modal_plant(&[(r, f)], dt);
        let mut m = PhasorMode::new(0.95, 0.03, (TAU * f * dt).to_degrees() - 90.0);
        m.tracking = Some(crate::controllers::Tracking {
            rate: 0.01,
            f_min: 0.8,
            f_max: 1.2,
            min_amplitude: 0.05,
        });
        let mut plant = LtiPlant::new(sys.clone())
            .unwrap()
            .with_state(array![0.1, 0.0])
            .unwrap()
            .with_process_noise(sys.b.clone(), 1e-4, 17)
            .unwrap();
        let mut ctrl = SwitchOn::new(DynamicPhasor::new(vec![m], dt).unwrap(), 50.0).warm();
        let noise = MeasurementNoise {
            variance: 1e-8,
            seed: 18,
        };
        let n = 2500;
        let ts = run_loop(
            &mut plant,
            &Forcing::none(1),
            Some(&mut ctrl),
            noise,
            None,
            n,
        )
        .unwrap();
        let y = ts.y.column(0).to_vec();
        let f_est = ctrl.inner.frequencies()[0];
        let (at_on, tail) = (rms(&y[900..1000]), rms(&y[n - 500..]));
        eprintln!("tracked {f_est}, rms before switch-on {at_on:e}, tail {tail:e}");
        // Locked within 1% of the true frequency, where it froze when |A|
        // fell below min_amplitude (measured 1.0071 from 0.95); from rms 1.2
        // at switch-on down to about the noise level of the tuned test
        // (4.8e-4 there; measured 7.5e-4 here).
        assert!((f_est - f).abs() < 1e-2, "{f_est}");
        assert!(at_on > 0.5 && tail < 1e-3, "{at_on} {tail}");
    }

    #[test]
    fn dynamic_phasor_two_modes() {
        let dt = 0.05;
        let (f1, f2) = (0.8, 1.6);
        let sys = modal_plant(&[(1.003, f1), (1.002, f2)], dt);
        let ph = |f: f64| (TAU * f * dt).to_degrees() - 90.0;
        let n = 2000;
        let x0 = array![1.0, 0.0, 1.0, 0.0];
        let both = vec![
            PhasorMode::new(f1, 0.03, ph(f1)),
            PhasorMode::new(f2, 0.03, ph(f2)),
        ];
        let y = phasor_run(&sys, both, x0.clone(), n);
        let only_first = phasor_run(&sys, vec![PhasorMode::new(f1, 0.03, ph(f1))], x0, n);
        let (yb, y1) = (rms(&y[n - 500..]), rms(&only_first[n - 500..]));
        eprintln!("both {yb:e} first only {y1:e}");
        // Both modes controlled: noise level (measured 7.2e-4); one mode
        // left alone grows like 1.002^k (measured 68).
        assert!(yb < 3e-3, "{yb}");
        assert!(y1 > 10.0, "{y1}");
    }
}
