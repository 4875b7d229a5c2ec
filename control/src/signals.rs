//! Forcing signals for identification: impulse, seeded band-limited white
//! noise, linear and logarithmic chirps, multisines. Each returns n samples
//! at interval dt; random ones are deterministic given their seed (ChaCha8).
//!
//! The generators return plain vectors (the cross-helper contract). Callers
//! check their parameters first with [`check_signal`], which names what is
//! wrong; the generators themselves clamp frequencies to [0, Nyquist].

use crate::error::{ControlError, Result};
use num_complex::Complex64;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rustfft::FftPlanner;
use std::f64::consts::PI;

/// Checks a record length, a sampling interval and the frequencies (Hz) a
/// signal will use: n >= 1, dt > 0, every frequency finite in [0, Nyquist].
pub fn check_signal(n: usize, dt: f64, freqs: &[f64]) -> Result<()> {
    if n == 0 {
        return Err(ControlError::invalid("a signal needs at least one sample"));
    }
    if !(dt.is_finite() && dt > 0.0) {
        return Err(ControlError::invalid(format!(
            "dt = {dt}: it must be positive and finite"
        )));
    }
    let nyq = 0.5 / dt;
    if let Some(f) = freqs
        .iter()
        .find(|f| !(f.is_finite() && (0.0..=nyq * (1.0 + 1e-12)).contains(*f)))
    {
        return Err(ControlError::invalid(format!(
            "frequency {f}: it must lie in [0, Nyquist = {nyq}] for dt = {dt}"
        )));
    }
    Ok(())
}

/// amp at sample 0, zero after: its response is the Markov sequence (App. A).
pub fn impulse(n: usize, amp: f64) -> Vec<f64> {
    let mut u = vec![0.0; n];
    if n > 0 {
        u[0] = amp;
    }
    u
}

/// Gaussian white noise of standard deviation `std`. With `band = Some((lo, hi))`
/// (Hz) the noise is band-limited by zeroing the FFT bins outside the band (a
/// brick-wall filter, no phase distortion) and then rescaled so the sample
/// standard deviation is exactly `std`. A band that holds no FFT bin of the
/// record gives zeros.
pub fn white_noise(n: usize, std: f64, band: Option<(f64, f64)>, dt: f64, seed: u64) -> Vec<f64> {
    match band {
        Some((lo, hi)) => {
            weighted_noise(
                n,
                std,
                dt,
                seed,
                |f| {
                    if f < lo || f > hi { 0.0 } else { 1.0 }
                },
            )
        }
        None => rescaled(unit_normal(n, seed), std),
    }
}

/// n samples of unit Gaussian white noise from `seed`.
fn unit_normal(n: usize, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let normal = Normal::new(0.0, 1.0).expect("unit normal");
    (0..n).map(|_| normal.sample(&mut rng)).collect()
}

/// Unit white noise of `seed` with each FFT bin at frequency f (Hz)
/// multiplied by `weight(f)` (no phase distortion), rescaled to `std`.
fn weighted_noise(n: usize, std: f64, dt: f64, seed: u64, weight: impl Fn(f64) -> f64) -> Vec<f64> {
    let x = unit_normal(n, seed);
    if n == 0 {
        return x;
    }
    let mut planner = FftPlanner::<f64>::new();
    let mut buf: Vec<Complex64> = x.iter().map(|&v| Complex64::new(v, 0.0)).collect();
    planner.plan_fft_forward(n).process(&mut buf);
    let df = 1.0 / (n as f64 * dt);
    for (k, b) in buf.iter_mut().enumerate() {
        // Bin k and bin n-k hold the same |frequency|, so the result stays real.
        let w = weight(k.min(n - k) as f64 * df);
        *b = if w == 0.0 {
            Complex64::new(0.0, 0.0)
        } else {
            *b * w
        };
    }
    planner.plan_fft_inverse(n).process(&mut buf);
    rescaled(buf.iter().map(|c| c.re / n as f64).collect(), std)
}

/// `x` less its mean, scaled to standard deviation `std` (zeros if `x` is
/// constant).
fn rescaled(x: Vec<f64>, std: f64) -> Vec<f64> {
    let n = x.len();
    if n == 0 {
        return x;
    }
    let mean = x.iter().sum::<f64>() / n as f64;
    let sd = (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
    if sd == 0.0 {
        return vec![0.0; n];
    }
    x.iter().map(|v| (v - mean) * std / sd).collect()
}

/// Gaussian noise of standard deviation `std` whose amplitude spectrum
/// follows `shape`: breakpoints (f Hz, relative amplitude >= 0), f strictly
/// increasing, linearly interpolated between them and zero outside
/// [f_first, f_last]. The same seed and length give the same white noise as
/// [`white_noise`], weighted bin by bin in the FFT (no phase distortion),
/// then rescaled so the sample standard deviation is exactly `std`. So the
/// PSD is proportional to the shape squared: an input designed bin by bin,
/// e.g. strong where a plant's gain is low. A shape that weights no FFT bin
/// of the record gives zeros. Callers check `shape` with [`check_shape`].
pub fn shaped_noise(n: usize, std: f64, shape: &[(f64, f64)], dt: f64, seed: u64) -> Vec<f64> {
    weighted_noise(n, std, dt, seed, |f| shape_at(shape, f))
}

/// The relative amplitude of `shape` at f: linear between breakpoints, zero
/// outside them.
pub fn shape_at(shape: &[(f64, f64)], f: f64) -> f64 {
    let (Some(first), Some(last)) = (shape.first(), shape.last()) else {
        return 0.0;
    };
    if f < first.0 || f > last.0 {
        return 0.0;
    }
    let i = shape.partition_point(|p| p.0 <= f);
    if i == 0 || i >= shape.len() {
        // f is the first or the last breakpoint (or a one-point shape).
        return if i == 0 { first.1 } else { last.1 };
    }
    let (a, b) = (shape[i - 1], shape[i]);
    a.1 + (b.1 - a.1) * (f - a.0) / (b.0 - a.0)
}

/// Checks a shape for [`shaped_noise`]: at least two breakpoints, f strictly
/// increasing within [0, Nyquist], amplitudes finite and >= 0, one positive.
pub fn check_shape(n: usize, dt: f64, shape: &[(f64, f64)]) -> Result<()> {
    let freqs: Vec<f64> = shape.iter().map(|p| p.0).collect();
    check_signal(n, dt, &freqs)?;
    if shape.len() < 2 {
        return Err(ControlError::invalid(format!(
            "shape has {} breakpoint(s): it needs at least two [f, amplitude] pairs",
            shape.len()
        )));
    }
    if let Some(w) = shape.windows(2).find(|w| w[1].0 <= w[0].0) {
        return Err(ControlError::invalid(format!(
            "shape frequencies {} then {}: they must increase strictly",
            w[0].0, w[1].0
        )));
    }
    if let Some(p) = shape.iter().find(|p| !(p.1.is_finite() && p.1 >= 0.0)) {
        return Err(ControlError::invalid(format!(
            "shape amplitude {} at f = {}: it must be finite and >= 0",
            p.1, p.0
        )));
    }
    if shape.iter().all(|p| p.1 == 0.0) {
        return Err(ControlError::invalid(
            "shape amplitudes are all zero: at least one must be positive",
        ));
    }
    Ok(())
}

/// Linear chirp from f0 to f1 Hz over the record: phase 2 pi (f0 t + (f1-f0) t^2 / (2T)).
pub fn chirp_linear(n: usize, dt: f64, f0: f64, f1: f64, amp: f64) -> Vec<f64> {
    let (f0, f1) = (clamp_f(f0, dt), clamp_f(f1, dt));
    let t_end = (n.max(2) - 1) as f64 * dt;
    (0..n)
        .map(|k| {
            let t = k as f64 * dt;
            amp * (2.0 * PI * (f0 * t + 0.5 * (f1 - f0) * t * t / t_end)).sin()
        })
        .collect()
}

/// Logarithmic (exponential) chirp from f0 to f1 Hz: instantaneous frequency
/// f0 (f1/f0)^(t/T). A non-positive f0 is taken as 1/(n dt), the lowest
/// frequency the record resolves.
pub fn chirp_log(n: usize, dt: f64, f0: f64, f1: f64, amp: f64) -> Vec<f64> {
    let floor = 1.0 / (n.max(1) as f64 * dt);
    let (f0, f1) = (clamp_f(f0, dt).max(floor), clamp_f(f1, dt).max(floor));
    let t_end = (n.max(2) - 1) as f64 * dt;
    let r = (f1 / f0).ln();
    (0..n)
        .map(|k| {
            let t = k as f64 * dt;
            let phase = if r.abs() < 1e-12 {
                f0 * t
            } else {
                f0 * t_end / r * ((r * t / t_end).exp() - 1.0)
            };
            amp * (2.0 * PI * phase).sin()
        })
        .collect()
}

/// Sum of sines at `freqs` (Hz) with amplitudes `amps` (extra entries of the
/// longer list are ignored), with uniform random phases from the seed to keep
/// the crest factor down.
pub fn multisine(n: usize, dt: f64, freqs: &[f64], amps: &[f64], phases_seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(phases_seed);
    let lines: Vec<(f64, f64, f64)> = freqs
        .iter()
        .zip(amps)
        .map(|(&f, &a)| (clamp_f(f, dt), a, rng.random::<f64>() * 2.0 * PI))
        .collect();
    (0..n)
        .map(|k| {
            let t = k as f64 * dt;
            lines
                .iter()
                .map(|(f, a, p)| a * (2.0 * PI * f * t + p).sin())
                .sum()
        })
        .collect()
}

fn clamp_f(f: f64, dt: f64) -> f64 {
    if f.is_finite() {
        f.clamp(0.0, 0.5 / dt)
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spectral::{WelchOptions, find_peaks, psd};

    #[test]
    fn impulse_is_one_sample() {
        assert_eq!(impulse(4, 2.5), vec![2.5, 0.0, 0.0, 0.0]);
        assert!(impulse(0, 1.0).is_empty());
    }

    #[test]
    fn noise_is_seeded_and_band_limited() {
        let dt = 1e-3;
        let a = white_noise(1 << 15, 0.3, Some((50.0, 120.0)), dt, 9);
        let b = white_noise(1 << 15, 0.3, Some((50.0, 120.0)), dt, 9);
        let c = white_noise(1 << 15, 0.3, Some((50.0, 120.0)), dt, 10);
        assert_eq!(a, b);
        assert_ne!(a, c);
        let sd = (a.iter().map(|v| v * v).sum::<f64>() / a.len() as f64).sqrt();
        assert!((sd - 0.3).abs() < 1e-12, "{sd}");
        let s = psd(&a, dt, &WelchOptions::default()).unwrap();
        let (mut inb, mut outb) = (0.0, 0.0);
        for (f, v) in s.freq.iter().zip(&s.value) {
            if (60.0..110.0).contains(f) {
                inb += v;
            } else if !(40.0..130.0).contains(f) {
                outb += v;
            }
        }
        // Hann leakage from the brick wall: measured out-of-band share ~1e-5.
        assert!(outb < 1e-3 * inb, "in {inb} out {outb}");
        assert!(check_signal(100, dt, &[10.0, 600.0]).is_err());
        assert!(check_signal(100, dt, &[10.0, 500.0]).is_ok());
        assert!(check_signal(0, dt, &[]).is_err());
    }

    #[test]
    fn shaped_noise_has_the_shape_squared_as_its_psd() {
        let dt = 1e-3;
        let n = 1 << 16;
        // Amplitude 1 over 50-100 Hz, rising linearly to 3 at 200 Hz.
        let shape = [(50.0, 1.0), (100.0, 1.0), (200.0, 3.0)];
        check_shape(n, dt, &shape).unwrap();
        let a = shaped_noise(n, 0.2, &shape, dt, 5);
        assert_eq!(a, shaped_noise(n, 0.2, &shape, dt, 5));
        assert_ne!(a, shaped_noise(n, 0.2, &shape, dt, 6));
        let sd = (a.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt();
        assert!((sd - 0.2).abs() < 1e-12, "{sd}");
        let s = psd(&a, dt, &WelchOptions::default()).unwrap();
        let mean_in = |lo: f64, hi: f64| s.band_mean(lo, hi);
        // PSD ratios follow amplitude squared: 190-200 Hz (amplitude ~2.9)
        // over 60-90 Hz (1), 8.41. Measured 8.39; the 20% allows the Welch
        // scatter of 127 segments over 10 bins.
        let ratio = mean_in(190.0, 200.0) / mean_in(60.0, 90.0);
        let expect = 2.9f64.powi(2);
        assert!((ratio / expect - 1.0).abs() < 0.2, "{ratio} vs {expect}");
        let out = mean_in(250.0, 500.0) + mean_in(0.0, 40.0);
        assert!(out < 1e-3 * mean_in(60.0, 90.0), "out of band {out}");
        // shape_at: interpolation and edges.
        assert_eq!(shape_at(&shape, 150.0), 2.0);
        assert_eq!(shape_at(&shape, 50.0), 1.0);
        assert_eq!(shape_at(&shape, 200.0), 3.0);
        assert_eq!(shape_at(&shape, 49.0), 0.0);
        assert_eq!(shape_at(&shape, 201.0), 0.0);
        // A flat shape over a band is the band-limited white noise.
        let flat = shaped_noise(1 << 12, 0.3, &[(50.0, 2.0), (120.0, 2.0)], dt, 9);
        let band = white_noise(1 << 12, 0.3, Some((50.0, 120.0)), dt, 9);
        let diff = flat
            .iter()
            .zip(&band)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        assert!(diff < 1e-12, "{diff}");
    }

    #[test]
    fn bad_shapes_are_refused_with_the_reason() {
        let msg = |s: &[(f64, f64)]| check_shape(1000, 1e-3, s).unwrap_err().to_string();
        assert!(msg(&[(10.0, 1.0)]).contains("at least two"));
        assert!(msg(&[(10.0, 1.0), (10.0, 2.0)]).contains("increase strictly"));
        assert!(msg(&[(10.0, 1.0), (20.0, -1.0)]).contains(">= 0"));
        assert!(msg(&[(10.0, 0.0), (20.0, 0.0)]).contains("all zero"));
        assert!(msg(&[(10.0, 1.0), (600.0, 1.0)]).contains("Nyquist"));
        assert!(check_shape(1000, 1e-3, &[(10.0, 0.0), (20.0, 1.0)]).is_ok());
    }

    #[test]
    fn chirps_sweep_their_band() {
        let dt = 1e-3;
        let n = 20000;
        for x in [
            chirp_linear(n, dt, 20.0, 200.0, 1.0),
            chirp_log(n, dt, 20.0, 200.0, 1.0),
        ] {
            // Instantaneous frequency near the start and the end, from zero crossings.
            let rate = |s: &[f64]| {
                let zc = s.windows(2).filter(|w| w[0] <= 0.0 && w[1] > 0.0).count();
                zc as f64 / (s.len() as f64 * dt)
            };
            let f_start = rate(&x[..1000]);
            let f_end = rate(&x[n - 1000..]);
            assert!((f_start - 20.0).abs() < 12.0, "start {f_start}");
            assert!((f_end - 200.0).abs() < 15.0, "end {f_end}");
        }
        assert!(
            chirp_log(10, dt, 0.0, 10.0, 1.0)
                .iter()
                .all(|v| v.is_finite())
        );
    }

    #[test]
    fn multisine_has_its_lines() {
        let dt = 0.01;
        let x = multisine(8192, dt, &[3.0, 11.0], &[1.0, 0.5], 4);
        let s = psd(&x, dt, &WelchOptions::default()).unwrap();
        let p = find_peaks(&s.freq, &s.value, 2);
        assert!(
            (p[0].freq - 3.0).abs() < 0.1 && (p[1].freq - 11.0).abs() < 0.1,
            "{p:?}"
        );
        // Power ratio of the lines is the amplitude ratio squared.
        assert!((p[0].value / p[1].value - 4.0).abs() < 0.8);
        assert_eq!(x, multisine(8192, dt, &[3.0, 11.0], &[1.0, 0.5], 4));
    }
}
