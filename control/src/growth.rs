//! The growth rate of one tone of a record that starts from rest: the
//! DNS-side check of a model's unstable pole. The record is demodulated at
//! the tone's frequency and averaged over `periods` of it (a complex
//! envelope), and ln|envelope| is fitted by a straight line over the
//! exponential stretch: from where the envelope last leaves the start's
//! level (`lo` of the saturated amplitude) to where it first passes `hi` of
//! it, before the nonlinearity saturates it. A record that ends before the
//! tone saturates (a flow released from a regulator, run for a while) is
//! fitted whole when its ln|envelope| is a straight line that at least
//! doubles.

use crate::error::{ControlError, Result};
use std::f64::consts::PI;

/// The fitted growth of one tone.
#[derive(Debug, Clone, PartialEq)]
pub struct ToneGrowth {
    /// d ln(amplitude) / dt, per unit time of dt.
    pub rate: f64,
    /// Coefficient of determination of the line (1: exactly exponential).
    pub r2: f64,
    /// The fitted stretch [t0, t1] (time from the record's start).
    pub span: [f64; 2],
    /// Amplitude of the tone on the saturated part (median of the last
    /// third); None when the record ends before the tone saturates.
    pub saturated_amplitude: Option<f64>,
}

/// Options of [`tone_growth`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GrowthOptions {
    /// Averaging window, in periods of the tone, or in time units (set it
    /// from the spacing to the nearest other tone: 3 / spacing keeps it out).
    pub periods: f64,
    pub window: Option<f64>,
    /// The fitted stretch: envelope between lo and hi of the saturated one.
    pub lo: f64,
    pub hi: f64,
    /// The least r^2 of the line through a record that never saturates.
    pub min_r2: f64,
}

impl Default for GrowthOptions {
    fn default() -> Self {
        GrowthOptions {
            periods: 4.0,
            window: None,
            lo: 0.003,
            hi: 0.1,
            min_r2: 0.95,
        }
    }
}

/// The growth rate of the tone at `freq` (cycles per unit time) in `y`,
/// sampled at `dt`; None when the record has no exponential stretch of at
/// least one averaging window (a tone that never grows, or saturated from
/// the start).
pub fn tone_growth(
    y: &[f64],
    dt: f64,
    freq: f64,
    opt: &GrowthOptions,
) -> Result<Option<ToneGrowth>> {
    check_options(dt, freq, opt)?;
    let window = opt.window.unwrap_or(opt.periods / freq);
    let w = ((window / dt).round() as usize).max(2);
    if y.len() < 3 * w {
        return Ok(None);
    }
    let amp = demodulated_amplitude(y, dt, freq, w);
    let sat_part = &amp[2 * amp.len() / 3..];
    let mut sorted = sat_part.to_vec();
    sorted.sort_by(f64::total_cmp);
    let sat = sorted[sorted.len() / 2];
    if sat.is_nan() || sat <= 0.0 {
        return Ok(None);
    }
    let fitted = |range: std::ops::Range<usize>| -> (f64, f64, [f64; 2]) {
        let pts: Vec<(f64, f64)> = range
            .map(|k| ((k as f64 + 0.5 * w as f64) * dt, amp[k].ln()))
            .collect();
        let (rate, r2) = line_fit(&pts);
        (rate, r2, [pts[0].0, pts[pts.len() - 1].0])
    };
    if let Some(end) = amp.iter().position(|&a| a > opt.hi * sat) {
        let start = amp[..end]
            .iter()
            .rposition(|&a| a < opt.lo * sat)
            .map_or(0, |k| k + 1);
        if end >= start + w {
            let (rate, r2, span) = fitted(start..end);
            return Ok(Some(ToneGrowth {
                rate,
                r2,
                span,
                saturated_amplitude: Some(sat),
            }));
        }
    }
    // No stretch below saturation: a record that ends while the tone still
    // grows exponentially is fitted whole.
    let (rate, r2, span) = fitted(0..amp.len());
    let grew = amp[amp.len() - 1] / amp[0];
    Ok(
        (rate > 0.0 && r2 >= opt.min_r2 && grew >= 2.0).then_some(ToneGrowth {
            rate,
            r2,
            span,
            saturated_amplitude: None,
        }),
    )
}

/// The sampling, the frequency (below Nyquist) and the options make sense.
fn check_options(dt: f64, freq: f64, opt: &GrowthOptions) -> Result<()> {
    if !(dt > 0.0 && freq > 0.0 && freq < 0.5 / dt) {
        return Err(ControlError::invalid(format!(
            "tone growth: the frequency {freq} must be in (0, Nyquist {}) and dt {dt} > 0",
            0.5 / dt
        )));
    }
    if !(opt.periods > 0.0
        && 0.0 < opt.lo
        && opt.lo < opt.hi
        && opt.hi < 1.0
        && (0.0..=1.0).contains(&opt.min_r2))
    {
        return Err(ControlError::invalid(format!(
            "tone growth: need periods > 0, 0 < lo < hi < 1 and 0 <= min_r2 <= 1, got {opt:?}"
        )));
    }
    Ok(())
}

/// The amplitude of the tone at `freq` in `y` (sampled at `dt`), one value
/// per window of `w` samples starting at each sample.
fn demodulated_amplitude(y: &[f64], dt: f64, freq: f64, w: usize) -> Vec<f64> {
    // The mean of the saturated part: the DC level, not the tone's.
    let tail = &y[2 * y.len() / 3..];
    let mean = tail.iter().sum::<f64>() / tail.len() as f64;
    // Complex demodulation, Hann-weighted over w samples: its sidelobes
    // fall fast, so a neighbouring tone 1.5 / window away barely leaks in
    // (a boxcar let the stronger tone set the weaker one's envelope).
    let h: Vec<f64> = (0..w)
        .map(|j| 0.5 - 0.5 * (2.0 * PI * (j as f64 + 0.5) / w as f64).cos())
        .collect();
    let hsum: f64 = h.iter().sum();
    let z: Vec<(f64, f64)> = y
        .iter()
        .enumerate()
        .map(|(k, v)| {
            let ph = 2.0 * PI * freq * k as f64 * dt;
            ((v - mean) * ph.cos(), (v - mean) * ph.sin())
        })
        .collect();
    (0..=y.len() - w)
        .map(|k| {
            let (re, im) = h
                .iter()
                .zip(&z[k..k + w])
                .fold((0.0, 0.0), |(a, b), (hj, (c, d))| (a + hj * c, b + hj * d));
            2.0 * re.hypot(im) / hsum
        })
        .collect()
}

/// Least-squares slope of (t, v) and its coefficient of determination.
fn line_fit(pts: &[(f64, f64)]) -> (f64, f64) {
    let n = pts.len() as f64;
    let (mt, ml) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let stt: f64 = pts.iter().map(|p| (p.0 - mt).powi(2)).sum();
    let stl: f64 = pts.iter().map(|p| (p.0 - mt) * (p.1 - ml)).sum();
    let sll: f64 = pts.iter().map(|p| (p.1 - ml).powi(2)).sum();
    let r2 = if sll > 0.0 {
        stl * stl / (stt * sll)
    } else {
        1.0
    };
    (stl / stt, r2)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two tones from rest, each growing at its own rate and saturating
    /// (logistic amplitude), on a DC level, with seeded noise.
    fn record(dt: f64) -> Vec<f64> {
        let mut state = 12345u64;
        let mut noise = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2e-6
        };
        let logistic = |t: f64, a0: f64, s: f64, amax: f64| {
            let e = a0 * (s * t).exp();
            amax * e / (amax + e)
        };
        (0..20_000)
            .map(|k| {
                let t = k as f64 * dt;
                0.7 + logistic(t, 1e-5, 0.08, 1e-2) * (2.0 * PI * 0.12 * t).sin()
                    + logistic(t, 1e-5, 0.05, 4e-3) * (2.0 * PI * 0.21 * t + 0.3).cos()
                    + noise()
            })
            .collect()
    }

    #[test]
    fn recovers_the_growth_of_each_tone() {
        // Within 5%: the logistic bends away from exponential towards hi =
        // 0.1 of saturation (ln 1.11 of 3.5 e-folds fitted), which biases
        // the slope low; at hi = 0.3 it was 7% low.
        let dt = 0.2;
        let y = record(dt);
        // The window from the tones' spacing, 0.09: 3 / 0.09 time units.
        let opt = GrowthOptions {
            window: Some(3.0 / 0.09),
            ..GrowthOptions::default()
        };
        let a = tone_growth(&y, dt, 0.12, &opt).unwrap().unwrap();
        let b = tone_growth(&y, dt, 0.21, &opt).unwrap().unwrap();
        println!("{a:?}\n{b:?}");
        assert!((a.rate - 0.08).abs() < 0.08 * 0.05, "{a:?}");
        assert!((b.rate - 0.05).abs() < 0.05 * 0.05, "{b:?}");
        assert!(a.r2 > 0.99 && b.r2 > 0.99);
        assert!(
            (a.saturated_amplitude.unwrap() - 1e-2).abs() < 1e-3,
            "{a:?}"
        );
        assert!(a.span[1] > a.span[0]);
    }

    /// A flow released from a regulator: two tones growing from near the
    /// noise level for 100 time units, neither saturating.
    #[test]
    fn a_record_that_ends_before_saturation_is_fitted_whole() {
        let dt = 0.2;
        let mut state = 99u64;
        let mut noise = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2e-5
        };
        let y: Vec<f64> = (0..500)
            .map(|k| {
                let t = k as f64 * dt;
                0.7 + 3e-4 * (0.037 * t).exp() * (2.0 * PI * 0.215 * t).sin()
                    + 6e-4 * (0.02 * t).exp() * (2.0 * PI * 0.124 * t).cos()
                    + noise()
            })
            .collect();
        let opt = GrowthOptions {
            window: Some(3.0 / 0.091),
            ..GrowthOptions::default()
        };
        let a = tone_growth(&y, dt, 0.215, &opt).unwrap().unwrap();
        let b = tone_growth(&y, dt, 0.124, &opt).unwrap().unwrap();
        println!("{a:?}\n{b:?}");
        // Within 3% (measured: 0.05% and 0.2% off; the margin is for the
        // weaker tone's envelope, which carries the stronger one's Hann
        // sidelobe, and for the noise, 1/30 of the start).
        assert!((a.rate - 0.037).abs() < 0.037 * 0.03, "{a:?}");
        assert!((b.rate - 0.02).abs() < 0.02 * 0.03, "{b:?}");
        assert!(a.saturated_amplitude.is_none() && a.r2 > 0.99);
    }

    #[test]
    fn no_growth_no_rate() {
        // A steady tone: saturated from the start, nothing to fit.
        let dt = 0.2;
        let y: Vec<f64> = (0..5000)
            .map(|k| (2.0 * PI * 0.12 * k as f64 * dt).sin())
            .collect();
        assert!(
            tone_growth(&y, dt, 0.12, &GrowthOptions::default())
                .unwrap()
                .is_none()
        );
        assert!(tone_growth(&y, dt, 3.0, &GrowthOptions::default()).is_err());
        assert!(
            tone_growth(&y[..10], dt, 0.12, &GrowthOptions::default())
                .unwrap()
                .is_none()
        );
    }
}
