//! The forcing uw of the loop (not feedback): a sum of impulses, seeded
//! band-limited white noise, chirps and multisines, times an overall
//! amplitude, on one plant input channel.
//!
//! Each component lives on its own window [t_start, t_start + duration) of
//! sampling instants, and is generated once over that window by the
//! generators in `crate::signals`, so sample k is a pure function of the
//! configuration: a restarted or extended run reproduces it exactly, and the
//! forcing has no state to checkpoint. Outside every window uw = 0.

use crate::error::{ControlError, Result};
use crate::signals;
use serde::{Deserialize, Serialize};

/// One forcing component (case TOML: `kind = "white_noise"`, ...). Times are
/// in plant time units, frequencies in cycles per time unit.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ForcingComponent {
    /// `amplitude` at the sampling instant nearest `t_start`.
    Impulse {
        amplitude: f64,
        #[serde(default)]
        t_start: f64,
    },
    /// Gaussian noise of standard deviation `std`, band-limited to
    /// `band = [f_lo, f_hi]` if given.
    WhiteNoise {
        std: f64,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        band: Option<(f64, f64)>,
        seed: u64,
        #[serde(default)]
        t_start: f64,
        duration: f64,
    },
    /// Gaussian noise of standard deviation `std` whose amplitude spectrum
    /// follows `shape = [[f, amplitude], ...]` (f increasing; linear between
    /// the breakpoints, zero outside them): `signals::shaped_noise`.
    ShapedNoise {
        std: f64,
        shape: Vec<(f64, f64)>,
        seed: u64,
        #[serde(default)]
        t_start: f64,
        duration: f64,
    },
    /// Linear sweep from f0 to f1 over the window.
    ChirpLinear {
        amplitude: f64,
        f0: f64,
        f1: f64,
        #[serde(default)]
        t_start: f64,
        duration: f64,
    },
    /// Exponential sweep from f0 to f1 over the window.
    ChirpLog {
        amplitude: f64,
        f0: f64,
        f1: f64,
        #[serde(default)]
        t_start: f64,
        duration: f64,
    },
    /// Sines at `freqs` with amplitudes `amps`, phases from `phases_seed`.
    Multisine {
        freqs: Vec<f64>,
        amps: Vec<f64>,
        phases_seed: u64,
        #[serde(default)]
        t_start: f64,
        duration: f64,
    },
}

/// The forcing configuration (case TOML table).
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ForcingSpec {
    /// Overall scale of the sum (default 1): the knob of the linearity check.
    #[serde(default = "one")]
    pub amplitude: f64,
    /// Plant input channel the forcing drives (default 0).
    #[serde(default)]
    pub channel: usize,
    #[serde(default)]
    pub components: Vec<ForcingComponent>,
}

fn one() -> f64 {
    1.0
}

/// The forcing evaluated at sampling instants.
#[derive(Debug, Clone, PartialEq)]
pub struct Forcing {
    n_channels: usize,
    channel: usize,
    /// uw on `channel` at samples 0..values.len().
    values: Vec<f64>,
}

impl Forcing {
    /// No forcing.
    pub fn none(n_channels: usize) -> Self {
        Forcing {
            n_channels,
            channel: 0,
            values: Vec::new(),
        }
    }

    /// Generates the forcing at sampling interval `dt` for a plant with
    /// `n_channels` inputs.
    pub fn new(spec: &ForcingSpec, dt: f64, n_channels: usize) -> Result<Self> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(ControlError::invalid(format!(
                "forcing: sampling interval = {dt}: it must be positive"
            )));
        }
        if spec.channel >= n_channels {
            return Err(ControlError::invalid(format!(
                "forcing channel = {} but the plant has {n_channels} input(s)",
                spec.channel
            )));
        }
        if !spec.amplitude.is_finite() {
            return Err(ControlError::invalid(format!(
                "forcing amplitude = {}: it must be finite",
                spec.amplitude
            )));
        }
        let mut values: Vec<f64> = Vec::new();
        for (i, c) in spec.components.iter().enumerate() {
            let (start, sig) = generate(c, dt).map_err(|e| {
                ControlError::invalid(format!("forcing component {i} ({}): {e}", c.kind()))
            })?;
            if values.len() < start + sig.len() {
                values.resize(start + sig.len(), 0.0);
            }
            for (v, s) in values[start..].iter_mut().zip(sig) {
                *v += spec.amplitude * s;
            }
        }
        Ok(Forcing {
            n_channels,
            channel: spec.channel,
            values,
        })
    }

    pub fn n_channels(&self) -> usize {
        self.n_channels
    }

    /// uw at sample k (all channels).
    pub fn value(&self, k: u64) -> Vec<f64> {
        let mut uw = vec![0.0; self.n_channels];
        if let Some(v) = usize::try_from(k).ok().and_then(|k| self.values.get(k)) {
            uw[self.channel] = *v;
        }
        uw
    }

    /// The number of samples after which uw is zero for good.
    pub fn len(&self) -> usize {
        self.values.len()
    }
    pub fn is_empty(&self) -> bool {
        self.values.iter().all(|v| *v == 0.0)
    }
}

impl ForcingComponent {
    fn kind(&self) -> &'static str {
        match self {
            ForcingComponent::Impulse { .. } => "impulse",
            ForcingComponent::WhiteNoise { .. } => "white_noise",
            ForcingComponent::ShapedNoise { .. } => "shaped_noise",
            ForcingComponent::ChirpLinear { .. } => "chirp_linear",
            ForcingComponent::ChirpLog { .. } => "chirp_log",
            ForcingComponent::Multisine { .. } => "multisine",
        }
    }
}

/// Sample index of a window start, and a window's sample count.
fn window(t_start: f64, duration: f64, dt: f64) -> Result<(usize, usize)> {
    if !(t_start.is_finite() && t_start >= 0.0) {
        return Err(ControlError::invalid(format!(
            "t_start = {t_start}: it must be >= 0"
        )));
    }
    if !(duration.is_finite() && duration > 0.0) {
        return Err(ControlError::invalid(format!(
            "duration = {duration}: it must be positive"
        )));
    }
    let n = (duration / dt).round() as usize;
    if n == 0 {
        return Err(ControlError::invalid(format!(
            "duration = {duration} is shorter than one sampling interval {dt}"
        )));
    }
    Ok(((t_start / dt).round() as usize, n))
}

fn check_std(std: f64) -> Result<()> {
    if std.is_finite() && std >= 0.0 {
        Ok(())
    } else {
        Err(ControlError::invalid(format!(
            "std = {std}: it must be >= 0"
        )))
    }
}

fn finite(name: &str, v: f64) -> Result<()> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ControlError::invalid(format!(
            "{name} = {v}: it must be finite"
        )))
    }
}

/// A noise band [lo, hi]: both frequencies resolvable in `n` samples of
/// `dt`, lo below hi.
fn check_band(n: usize, dt: f64, (lo, hi): (f64, f64)) -> Result<()> {
    signals::check_signal(n, dt, &[lo, hi])?;
    if lo >= hi {
        return Err(ControlError::invalid(format!(
            "band = [{lo}, {hi}]: f_lo must be below f_hi"
        )));
    }
    Ok(())
}

/// A multisine's frequencies and amplitudes: equally many, at least one,
/// the amplitudes finite.
fn check_multisine(freqs: &[f64], amps: &[f64]) -> Result<()> {
    if freqs.len() != amps.len() || freqs.is_empty() {
        return Err(ControlError::invalid(format!(
            "{} freqs and {} amps: they must be equally many, at least one",
            freqs.len(),
            amps.len()
        )));
    }
    for a in amps {
        finite("amps", *a)?;
    }
    Ok(())
}

fn generate(c: &ForcingComponent, dt: f64) -> Result<(usize, Vec<f64>)> {
    use ForcingComponent::*;
    match c {
        Impulse { amplitude, t_start } => {
            finite("amplitude", *amplitude)?;
            let (start, _) = window(*t_start, dt, dt)?;
            Ok((start, signals::impulse(1, *amplitude)))
        }
        WhiteNoise {
            std,
            band,
            seed,
            t_start,
            duration,
        } => {
            check_std(*std)?;
            let (start, n) = window(*t_start, *duration, dt)?;
            if let Some(band) = band {
                check_band(n, dt, *band)?;
            }
            Ok((start, signals::white_noise(n, *std, *band, dt, *seed)))
        }
        ShapedNoise {
            std,
            shape,
            seed,
            t_start,
            duration,
        } => {
            check_std(*std)?;
            let (start, n) = window(*t_start, *duration, dt)?;
            signals::check_shape(n, dt, shape)?;
            Ok((start, signals::shaped_noise(n, *std, shape, dt, *seed)))
        }
        ChirpLinear {
            amplitude,
            f0,
            f1,
            t_start,
            duration,
        }
        | ChirpLog {
            amplitude,
            f0,
            f1,
            t_start,
            duration,
        } => {
            finite("amplitude", *amplitude)?;
            let (start, n) = window(*t_start, *duration, dt)?;
            signals::check_signal(n, dt, &[*f0, *f1])?;
            let sig = if matches!(c, ChirpLinear { .. }) {
                signals::chirp_linear(n, dt, *f0, *f1, *amplitude)
            } else {
                signals::chirp_log(n, dt, *f0, *f1, *amplitude)
            };
            Ok((start, sig))
        }
        Multisine {
            freqs,
            amps,
            phases_seed,
            t_start,
            duration,
        } => {
            check_multisine(freqs, amps)?;
            let (start, n) = window(*t_start, *duration, dt)?;
            signals::check_signal(n, dt, freqs)?;
            Ok((start, signals::multisine(n, dt, freqs, amps, *phases_seed)))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(json: &str) -> ForcingSpec {
        serde_json::from_str(json).unwrap()
    }

    #[test]
    fn sum_of_components_with_windows() {
        let s = spec(
            r#"{"amplitude": 2.0, "components": [
                {"kind": "impulse", "amplitude": 1.0, "t_start": 0.3},
                {"kind": "multisine", "freqs": [1.0], "amps": [0.5], "phases_seed": 3,
                 "t_start": 1.0, "duration": 1.0}]}"#,
        );
        let dt = 0.1;
        let f = Forcing::new(&s, dt, 2).unwrap();
        assert_eq!(f.len(), 20);
        assert_eq!(f.value(3), vec![2.0, 0.0]);
        assert_eq!(f.value(2), vec![0.0, 0.0]);
        let ms = signals::multisine(10, dt, &[1.0], &[0.5], 3);
        for (k, m) in ms.iter().enumerate() {
            assert_eq!(f.value(10 + k as u64)[0], 2.0 * m);
        }
        assert_eq!(f.value(20), vec![0.0, 0.0]);
        assert_eq!(f.value(u64::MAX), vec![0.0, 0.0]);
    }

    #[test]
    fn noise_is_deterministic_and_scales_with_amplitude() {
        let mk = |amp: f64| {
            let s = ForcingSpec {
                amplitude: amp,
                channel: 0,
                components: vec![ForcingComponent::WhiteNoise {
                    std: 1.0,
                    band: Some((0.5, 3.0)),
                    seed: 11,
                    t_start: 0.0,
                    duration: 50.0,
                }],
            };
            Forcing::new(&s, 0.05, 1).unwrap()
        };
        let (a, b, c) = (mk(1.0), mk(1.0), mk(0.5));
        assert_eq!(a, b);
        for k in 0..1000 {
            assert_eq!(c.value(k)[0], 0.5 * a.value(k)[0]);
        }
        let var: f64 = (0..1000).map(|k| a.value(k)[0].powi(2)).sum::<f64>() / 1000.0;
        // The generator rescales to the requested std exactly.
        assert!((var - 1.0).abs() < 1e-9, "{var}");
    }

    #[test]
    fn bad_components_are_named() {
        let s = spec(
            r#"{"components": [{"kind": "chirp_linear", "amplitude": 1.0, "f0": 0.1,
                "f1": 50.0, "duration": 10.0}]}"#,
        );
        let e = Forcing::new(&s, 0.1, 1).unwrap_err().to_string();
        assert!(
            e.contains("component 0") && e.contains("chirp_linear") && e.contains("50"),
            "{e}"
        );
        let e = serde_json::from_str::<ForcingSpec>(
            r#"{"components": [{"kind": "impulse", "amplitude": 1.0, "oops": 2}]}"#,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("oops"), "{e}");
        let s = spec(r#"{"channel": 1}"#);
        assert!(Forcing::new(&s, 0.1, 1).is_err());
    }

    #[test]
    fn shaped_noise_reads_from_the_case_and_names_a_bad_shape() {
        let s = spec(
            r#"{"components": [{"kind": "shaped_noise", "std": 0.01, "seed": 4,
                "shape": [[0.5, 1.0], [2.0, 3.0]], "duration": 40.0}]}"#,
        );
        let f = Forcing::new(&s, 0.05, 1).unwrap();
        let want = signals::shaped_noise(800, 0.01, &[(0.5, 1.0), (2.0, 3.0)], 0.05, 4);
        for (k, w) in want.iter().enumerate() {
            assert_eq!(f.value(k as u64)[0], *w);
        }
        let s = spec(
            r#"{"components": [{"kind": "shaped_noise", "std": 0.01, "seed": 4,
                "shape": [[2.0, 1.0], [0.5, 3.0]], "duration": 40.0}]}"#,
        );
        let e = Forcing::new(&s, 0.05, 1).unwrap_err().to_string();
        assert!(
            e.contains("component 0") && e.contains("shaped_noise") && e.contains("increase"),
            "{e}"
        );
    }
}
