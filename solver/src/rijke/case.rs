//! The Rijke tube case file: the rig's keys at the top level with
//! `plant = "rijke"`, and the cavity case's `[time]` and `[control]` tables.
//!
//! Every rig key and `[time]` are required (the case files in `cases/` spell
//! out every number); units are SI except lengths along the tube, which are
//! in mm as on the rig. `[time]` is `t_end` and `sample_dt` in s; the optional
//! `[control]` table is the cavity case's (noise, actuator, forcing,
//! feedback; times in s, frequencies in Hz): `cavity run` puts the tube in
//! the same sampled-data loop as the DNS.

use super::RijkeError;
use crate::case::Time;
use cavity_control::controllers::ControlConfig;
use serde::Deserialize;
use std::path::Path;

/// The longest flame delay, in RK4 substeps (its history buffer's length).
const MAX_DELAY_SUBSTEPS: f64 = 1e7;

/// The most samples of a run: 2^53, below which a sample count is exact in
/// an f64 (and fits a usize).
const MAX_SAMPLES: f64 = 9_007_199_254_740_992.0;

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RijkeCase {
    /// Must be "rijke": tells a Rijke case from a cavity case.
    pub plant: String,
    /// Tube length, mm (the rig: 750 to 1030).
    pub length_mm: f64,
    /// Flame (grid) height above the lower end, mm (the rig: 210).
    pub flame_mm: f64,
    /// Microphone tapping height above the lower end, mm (the rig: 410).
    pub mic_mm: f64,
    /// Loudspeaker height above the lower end, mm ("close to the lower end").
    pub speaker_mm: f64,
    /// Number of Galerkin acoustic modes, 1..=64.
    pub n_modes: usize,
    /// Sound speed of the cold gas below the flame, m/s.
    pub cold_sound_speed_m_s: f64,
    /// Sound speed of the hot gas above the flame, m/s.
    pub hot_sound_speed_m_s: f64,
    /// Damping ratio of mode j is damping_c1 * j + damping_c2 / sqrt(j)
    /// (dimensionless): c1 grows with frequency like end radiation, c2 like
    /// the wall boundary layers.
    pub damping_c1: f64,
    /// See `damping_c1` (dimensionless).
    pub damping_c2: f64,
    /// Mean flow velocity at the flame, m/s; the King's-law velocity scale.
    pub mean_velocity_m_s: f64,
    /// Heat-release gain, W/m^2 of tube cross-section: the heat release
    /// fluctuation is gain * (sqrt(|1/3 + u_f/U|) - sqrt(1/3)).
    pub flame_gain_w_m2: f64,
    /// Flame time delay between the velocity and the heat release, s.
    pub delay_s: f64,
    /// Combustion noise: standard deviation of the heat-release noise
    /// averaged over one sampling interval, W/m^2 (white, seeded).
    pub combustion_noise_w_m2: f64,
    /// Sensor noise added to each filtered microphone sample, Pa (white, seeded).
    pub sensor_noise_pa: f64,
    /// Seed of the combustion noise.
    pub process_seed: u64,
    /// Seed of the sensor noise.
    pub sensor_seed: u64,
    /// Loudspeaker strength, Pa/V: one volt injects a volume velocity whose
    /// plane waves in an endless tube would total this pressure (half each way).
    pub speaker_gain_pa_per_v: f64,
    /// Loudspeaker voltage saturation, V (the rig: 4.5); inputs are clipped to +/- this.
    pub saturation_v: f64,
    /// RK4 substeps per sampling interval (the microphone filter also runs at
    /// this rate, as the analogue filter it stands for).
    pub substeps: usize,
    /// Microphone band-pass lower edge, Hz (the rig: 50).
    pub filter_low_hz: f64,
    /// Microphone band-pass upper edge, Hz (the rig: 2000).
    pub filter_high_hz: f64,
    /// Butterworth prototype order of the band-pass (4 gives the rig's 8th-order filter).
    pub filter_prototype_order: usize,
    /// Initial amplitude of the first mode's pressure, Pa (seeds the growth).
    pub initial_pressure_pa: f64,
    /// `[time]`: `t_end` (s), the length of a run, and `sample_dt` (s), the
    /// control sampling interval (the rig: 2e-4, i.e. 5 kHz); the cavity
    /// case's `[time]` in the tube's units.
    pub time: Time,
    /// `[control]`: the sampled-data loop around the tube (see
    /// `cavity_control::controllers::config`); none: the open loop, u = 0.
    #[serde(default)]
    pub control: ControlConfig,
}

impl RijkeCase {
    /// The calibrated rig at a given length (see the module docs for the
    /// numbers and the calibration table). The case files hold the same values.
    pub fn calibrated(length_mm: f64) -> Self {
        Self {
            plant: "rijke".into(),
            length_mm,
            flame_mm: 210.0,
            mic_mm: 410.0,
            speaker_mm: 50.0,
            n_modes: 10,
            cold_sound_speed_m_s: 347.2,
            hot_sound_speed_m_s: 425.7,
            damping_c1: 0.004,
            damping_c2: 0.006,
            mean_velocity_m_s: 0.5,
            flame_gain_w_m2: 32000.0,
            delay_s: 1.1e-3,
            combustion_noise_w_m2: 200.0,
            sensor_noise_pa: 0.02,
            process_seed: 1,
            sensor_seed: 2,
            speaker_gain_pa_per_v: 30.0,
            saturation_v: 4.5,
            substeps: 8,
            filter_low_hz: 50.0,
            filter_high_hz: 2000.0,
            filter_prototype_order: 4,
            initial_pressure_pa: 1.0,
            time: Time {
                t_end: 1.0,
                sample_dt: 2e-4,
            },
            control: ControlConfig::default(),
        }
    }

    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, RijkeError> {
        if let Some((key, value, expected)) = crate::validate::bad_number_in_text(text) {
            return Err(RijkeError::Parse {
                origin: origin.to_string(),
                msg: format!("{key} = {value}: expected {expected}"),
            });
        }
        let case: RijkeCase = toml::from_str(text).map_err(|e| RijkeError::Parse {
            origin: origin.to_string(),
            msg: e.to_string(),
        })?;
        case.validate(origin)?;
        Ok(case)
    }

    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, RijkeError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| RijkeError::Io {
            path: path.display().to_string(),
            msg: e.to_string(),
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Checks every key; the error names `origin` (file), the key and what
    /// was expected. The groups in order, the first error found returned.
    pub fn validate(&self, origin: &str) -> Result<(), RijkeError> {
        let c = KeyCheck { origin };
        self.check_tube(&c)?;
        self.check_physics(&c)?;
        let h = self.check_time_stepping(&c)?;
        self.check_filter(&c, h)?;
        self.check_run(&c)
    }

    /// `plant`, the tube's length, the positions along it and the modes.
    fn check_tube(&self, c: &KeyCheck) -> Result<(), RijkeError> {
        if self.plant != "rijke" {
            return Err(c.bad("plant", format!("\"{}\": expected \"rijke\"", self.plant)));
        }
        c.positive("length_mm", self.length_mm)?;
        for (key, v) in [
            ("flame_mm", self.flame_mm),
            ("mic_mm", self.mic_mm),
            ("speaker_mm", self.speaker_mm),
        ] {
            if !(v.is_finite() && v > 0.0 && v < self.length_mm) {
                return Err(c.bad(
                    key,
                    format!(
                        "{v} mm: expected a position strictly inside the tube (0, {} mm)",
                        self.length_mm
                    ),
                ));
            }
        }
        if !(1..=64).contains(&self.n_modes) {
            return Err(c.bad("n_modes", format!("{}: expected 1 to 64", self.n_modes)));
        }
        Ok(())
    }

    /// The sound speeds, damping, mean flow, flame, noise and speaker.
    fn check_physics(&self, c: &KeyCheck) -> Result<(), RijkeError> {
        c.within(
            "cold_sound_speed_m_s",
            self.cold_sound_speed_m_s,
            10.0,
            1e4,
            " m/s",
        )?;
        c.within(
            "hot_sound_speed_m_s",
            self.hot_sound_speed_m_s,
            10.0,
            1e4,
            " m/s",
        )?;
        c.within("damping_c1", self.damping_c1, 0.0, 1.0, "")?;
        c.within("damping_c2", self.damping_c2, 0.0, 1.0, "")?;
        // A low-Mach model: the mean flow well below the sound speed.
        c.within(
            "mean_velocity_m_s",
            self.mean_velocity_m_s,
            1e-6,
            0.3 * self.cold_sound_speed_m_s,
            " m/s",
        )?;
        c.within("flame_gain_w_m2", self.flame_gain_w_m2, 0.0, 1e9, " W/m^2")?;
        c.within(
            "combustion_noise_w_m2",
            self.combustion_noise_w_m2,
            0.0,
            1e9,
            " W/m^2",
        )?;
        c.within("sensor_noise_pa", self.sensor_noise_pa, 0.0, 1e6, " Pa")?;
        c.within(
            "speaker_gain_pa_per_v",
            self.speaker_gain_pa_per_v,
            0.0,
            1e6,
            " Pa/V",
        )?;
        c.within("saturation_v", self.saturation_v, 1e-9, 1e6, " V")?;
        Ok(())
    }

    /// The sampling interval and the RK4 substeps: a normal substep h, the
    /// flame delay at least one substep and within the history buffer, the
    /// highest mode resolved. Returns h (s).
    fn check_time_stepping(&self, c: &KeyCheck) -> Result<f64, RijkeError> {
        c.positive("time.sample_dt", self.time.sample_dt)?;
        if !(1..=1000).contains(&self.substeps) {
            return Err(c.bad("substeps", format!("{}: expected 1 to 1000", self.substeps)));
        }
        let h = 1.0 / (self.sample_rate_hz() * self.substeps as f64);
        if !h.is_normal() {
            return Err(c.bad(
                "time.sample_dt",
                format!(
                    "{} s: expected a substep sample_dt / substeps that is a positive normal number, not {h:e} s",
                    self.time.sample_dt
                ),
            ));
        }
        // The delayed velocity must already be on the history buffer at every
        // RK4 stage, which reaches one substep ahead.
        if !(self.delay_s.is_finite() && self.delay_s >= h) {
            return Err(c.bad(
                "delay_s",
                format!(
                    "{} s: expected at least one RK4 substep ({} s)",
                    num(self.delay_s),
                    num(h)
                ),
            ));
        }
        // The delay's history buffer holds one value per substep.
        if !(self.delay_s / h).is_finite() || self.delay_s / h > MAX_DELAY_SUBSTEPS {
            return Err(c.bad(
                "delay_s",
                format!(
                    "{} s: expected at most {MAX_DELAY_SUBSTEPS:e} RK4 substeps ({:e} s)",
                    num(self.delay_s),
                    MAX_DELAY_SUBSTEPS * h
                ),
            ));
        }
        // Explicit RK4 is stable for |omega h| < 2.8; keep the highest mode
        // well inside, so its phase error stays small too.
        let c_max = self.cold_sound_speed_m_s.max(self.hot_sound_speed_m_s);
        let w_max = self.n_modes as f64 * std::f64::consts::PI * c_max / (self.length_mm * 1e-3);
        if w_max * h > 1.0 {
            return Err(c.bad(
                "substeps",
                format!(
                    "{}: the highest mode has omega h = {:.2}; expected below 1, use at least {} substeps",
                    self.substeps,
                    w_max * h,
                    (w_max / self.sample_rate_hz()).ceil()
                ),
            ));
        }
        Ok(h)
    }

    /// The microphone filter: its order, and a band below the Nyquist
    /// frequency of the substep `h`.
    fn check_filter(&self, c: &KeyCheck, h: f64) -> Result<(), RijkeError> {
        if !(1..=16).contains(&self.filter_prototype_order) {
            return Err(c.bad(
                "filter_prototype_order",
                format!("{}: expected 1 to 16", self.filter_prototype_order),
            ));
        }
        let nyq = 0.5 / h;
        if !(self.filter_low_hz.is_finite()
            && self.filter_low_hz > 0.0
            && self.filter_low_hz < self.filter_high_hz)
        {
            return Err(c.bad(
                "filter_low_hz",
                format!(
                    "{} Hz: expected a positive frequency below filter_high_hz ({} Hz)",
                    self.filter_low_hz, self.filter_high_hz
                ),
            ));
        }
        if !(self.filter_high_hz.is_finite() && self.filter_high_hz < nyq) {
            return Err(c.bad(
                "filter_high_hz",
                format!(
                    "{} Hz: expected below the filter's Nyquist frequency {nyq} Hz",
                    self.filter_high_hz
                ),
            ));
        }
        Ok(())
    }

    /// The initial pressure and the run's length.
    fn check_run(&self, c: &KeyCheck) -> Result<(), RijkeError> {
        if !self.initial_pressure_pa.is_finite() {
            return Err(c.bad("initial_pressure_pa", "expected a finite number".into()));
        }
        c.positive("time.t_end", self.time.t_end)?;
        let samples = (self.time.t_end * self.sample_rate_hz()).round();
        if !(1.0..=MAX_SAMPLES).contains(&samples) {
            return Err(c.bad(
                "time.t_end",
                format!(
                    "{} s: expected 1 to {MAX_SAMPLES:e} samples (t_end / sample_dt = {:e})",
                    self.time.t_end,
                    self.time.t_end * self.sample_rate_hz()
                ),
            ));
        }
        Ok(())
    }

    /// Sampling intervals in a run to `time.t_end`.
    pub fn n_samples(&self) -> usize {
        (self.time.t_end * self.sample_rate_hz()).round() as usize
    }

    /// The control sampling rate, Hz: 1 / `time.sample_dt`.
    pub fn sample_rate_hz(&self) -> f64 {
        1.0 / self.time.sample_dt
    }
}

/// One case file's key checks: errors name the file, the key and what was
/// expected.
struct KeyCheck<'a> {
    origin: &'a str,
}

impl KeyCheck<'_> {
    fn bad(&self, key: &'static str, msg: String) -> RijkeError {
        RijkeError::Case {
            origin: self.origin.to_string(),
            key,
            msg,
        }
    }

    /// `v` in lo..=hi (non-negative even where lo is 0). Ranges a tube model
    /// can mean: past them (a sound speed of 1e-300 m/s, a flame gain of
    /// 1e308) the linear modes' Newton iteration found no eigenvalue, and
    /// the message named no key.
    fn within(
        &self,
        key: &'static str,
        v: f64,
        lo: f64,
        hi: f64,
        unit: &str,
    ) -> Result<(), RijkeError> {
        if v.is_finite() && v >= lo && v <= hi && (lo > 0.0 || v >= 0.0) {
            Ok(())
        } else {
            Err(self.bad(
                key,
                format!(
                    "{}{unit}: expected {} to {}{unit}",
                    num(v),
                    num(lo),
                    num(hi)
                ),
            ))
        }
    }

    fn positive(&self, key: &'static str, v: f64) -> Result<(), RijkeError> {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(self.bad(
                key,
                format!("{}: expected a positive finite number", num(v)),
            ))
        }
    }
}

/// The top-level `plant` key of a case file's text, if there is one
/// ("rijke" for these cases); lets the binary pick the parser to use.
pub fn plant_of(text: &str) -> Option<String> {
    let table: toml::Table = text.parse().ok()?;
    table.get("plant")?.as_str().map(str::to_string)
}

/// A number for a message: plain in 1e-4..1e7, else in exponent form (1e308
/// printed in full is 309 digits).
fn num(v: f64) -> String {
    if v == 0.0 || !v.is_finite() || (1e-4..1e7).contains(&v.abs()) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}
