//! Welch spectra of a sensor signal, their peaks (refined between bins) and
//! the limit-cycle time: what `cavity spectrum`, `cavity sweep`'s summary
//! and the chains share.

use anyhow::Result;
use cavity_control::spectral::{
    Peak, Spectrum, TfEstimate, WelchOptions, find_peaks, noise_dip_db, prominent_peaks, psd,
    tf_closed_loop, tf_h1, to_db, welch_dof,
};

/// Where a spectrum's analysed part of a record starts.
#[derive(Debug, Clone, Copy)]
pub enum Skip {
    /// A time after the record's first sample.
    Time(f64),
    /// From the limit-cycle time ([`limit_cycle_time`]).
    Auto,
}

/// End time of the first moving-RMS window whose RMS reaches 90% of the
/// last window's: when the oscillation has saturated. None if the record is
/// shorter than two windows.
pub fn limit_cycle_time(time: &[f64], x: &[f64], window: usize) -> Option<f64> {
    let n = x.len();
    if window < 2 || n < 2 * window {
        return None;
    }
    let rms = |a: &[f64]| {
        let m = a.iter().sum::<f64>() / a.len() as f64;
        (a.iter().map(|v| (v - m).powi(2)).sum::<f64>() / a.len() as f64).sqrt()
    };
    let last = rms(&x[n - window..]);
    // Step by a tenth of a window: the date is only as sharp as the window.
    let stride = (window / 10).max(1);
    (0..=n - window)
        .step_by(stride)
        .find(|&k| rms(&x[k..k + window]) >= 0.9 * last)
        .map(|k| time[k + window - 1])
}

/// Peak frequency refined by a parabola through the dB levels of the peak
/// bin and its neighbours (for a Hann window the error is a small fraction of
/// a bin, against up to half a bin for the bin centre).
pub fn refined_freq(freq: &[f64], value: &[f64], i: usize) -> f64 {
    if i == 0 || i + 1 >= value.len() {
        return freq[i];
    }
    let (a, b, c) = (to_db(value[i - 1]), to_db(value[i]), to_db(value[i + 1]));
    let den = a - 2.0 * b + c;
    if !(den.is_finite() && den < 0.0) {
        return freq[i];
    }
    let d = (0.5 * (a - c) / den).clamp(-0.5, 0.5);
    freq[i] + d * (freq[i + 1] - freq[i])
}

/// Largest power of two with at least 3 half-overlapping segments
/// (n >= 2 seg): a limit cycle is nearly periodic, so frequency resolution
/// matters more than many averages.
pub fn default_segment(n: usize) -> usize {
    let mut seg = 8192usize;
    while seg > 16 && 2 * seg > n {
        seg /= 2;
    }
    seg
}

/// Largest power of two (64 to 16,384) with at least 8 half-overlapping
/// segments (n >= 4.5 seg): a lab record's resonances are driven by
/// broadband noise, and with 3 segments each bin scatters by several dB,
/// enough to split one resonance into several maxima; 8 or more segments,
/// with each resonance's lobe merged ([`resonances`]), keep one peak per
/// mode.
pub fn lab_segment(n: usize) -> usize {
    let mut seg = 16384usize;
    while seg > 64 && 9 * seg > 2 * n {
        seg /= 2;
    }
    seg
}

/// How far above the background a resonance stands by default (dB):
/// `cavity spectrum --prominence` and the sweep's summary. The scatter of
/// a noise bin over its mean is under +4 dB at 99.9% from 24 degrees of
/// freedom; a resonance stands far above both.
pub const PROMINENCE_DB: f64 = 10.0;

/// Segments shorter than this resolve so few bins that neighbouring modes
/// merge and a lobe fills the spectrum.
pub const MIN_RESOLVING_SEGMENT: usize = 64;

/// Welch PSD of `x` and its `n` strongest resonances: peaks separated from
/// any stronger one by more than the estimate's own scatter can dip
/// ([`noise_dip_db`] of its degrees of freedom), and `height_db` above
/// the background ([`prominent_peaks`]); the local maxima of a spectrum
/// of segments under [`MIN_RESOLVING_SEGMENT`] samples.
pub fn resonances(
    x: &[f64],
    dt: f64,
    opt: &WelchOptions,
    n: usize,
    height_db: f64,
) -> Result<Peaks> {
    let spectrum = psd(x, dt, opt)?;
    // Under 64 samples a segment has too few bins to tell a lobe from its
    // floor: its local maxima are the peaks (`spectrum` warns of such a
    // record).
    let peaks = if opt.segment_len.min(x.len()) < MIN_RESOLVING_SEGMENT {
        find_peaks(&spectrum.freq, &spectrum.value, n)
    } else {
        let dip = welch_dof(x.len(), opt).map_or(0.0, noise_dip_db);
        prominent_peaks(&spectrum.freq, &spectrum.value, dip, height_db, n)
    };
    let freq = peaks
        .iter()
        .map(|p| refined_freq(&spectrum.freq, &spectrum.value, p.index))
        .collect();
    Ok(Peaks {
        spectrum,
        peaks,
        freq,
    })
}

/// The samples of `x` at times from `t0` on (a tolerance of 1e-9 dt).
pub fn from_time(time: &[f64], x: &[f64], t0: f64, dt: f64) -> Vec<f64> {
    time.iter()
        .zip(x)
        .filter(|(t, _)| **t >= t0 - 1e-9 * dt)
        .map(|(_, v)| *v)
        .collect()
}

/// A Welch spectrum and its strongest peaks.
#[derive(Debug, Clone)]
pub struct Peaks {
    pub spectrum: Spectrum,
    /// Strongest first (at most the number asked for).
    pub peaks: Vec<Peak>,
    /// Each peak's frequency refined between bins ([`refined_freq`]).
    pub freq: Vec<f64>,
}

impl Peaks {
    /// Each peak's level, dB re 1.
    pub fn levels_db(&self) -> Vec<f64> {
        self.peaks.iter().map(|p| to_db(p.value)).collect()
    }
}

/// Welch PSD of `x` and its `n` strongest peaks.
pub fn peaks(x: &[f64], dt: f64, opt: &WelchOptions, n: usize) -> Result<Peaks> {
    let spectrum = psd(x, dt, opt)?;
    let peaks = find_peaks(&spectrum.freq, &spectrum.value, n);
    let freq = peaks
        .iter()
        .map(|p| refined_freq(&spectrum.freq, &spectrum.value, p.index))
        .collect();
    Ok(Peaks {
        spectrum,
        peaks,
        freq,
    })
}

/// Welch options with this segment length (the rest default).
pub fn welch(segment_len: usize) -> WelchOptions {
    WelchOptions {
        segment_len,
        ..WelchOptions::default()
    }
}

/// The spectral estimate of the plant's frequency response from a record:
/// S(y,uw)/S(u,uw) when the loop was closed and forced by `uw`, else H1
/// S(u,y)/S(u,u); with the estimator's name.
pub fn tf_estimate(
    u: &[f64],
    y: &[f64],
    uw: Option<&[f64]>,
    dt: f64,
    opt: &WelchOptions,
) -> Result<(TfEstimate, &'static str)> {
    Ok(match uw {
        Some(uw) => (
            tf_closed_loop(uw, u, y, dt, opt)?,
            "closed-loop S(y,uw)/S(u,uw)",
        ),
        None => (tf_h1(u, y, dt, opt)?, "H1 S(u,y)/S(u,u)"),
    })
}
