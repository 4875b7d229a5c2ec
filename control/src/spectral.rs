//! Spectral estimates: Welch PSD/CSD (Hann window, overlap, mean removal),
//! transfer-function estimates for open- and closed-loop records, coherence,
//! peak finding and peak reduction in dB.
//!
//! Conventions: spectra are one-sided densities per unit frequency, so the
//! integral of a PSD over 0..1/(2 dt) equals the variance. The cross spectrum
//! is S_xy = E[conj(X) Y] (scipy's convention), so that the transfer function
//! from x to y is S_xy / S_xx.

use crate::error::{ControlError, Result};
use num_complex::Complex64;
use rustfft::FftPlanner;

/// Welch averaging parameters. The window is always Hann.
#[derive(Debug, Clone, PartialEq)]
pub struct WelchOptions {
    /// Samples per segment; clamped to the record length if the record is shorter.
    pub segment_len: usize,
    /// Fraction of a segment shared with the next one, in [0, 1).
    pub overlap: f64,
    /// Subtract each segment's mean before windowing.
    pub remove_mean: bool,
}

impl Default for WelchOptions {
    fn default() -> Self {
        WelchOptions {
            segment_len: 1024,
            overlap: 0.5,
            remove_mean: true,
        }
    }
}

/// A one-sided real spectrum: `value[i]` at `freq[i]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Spectrum {
    pub freq: Vec<f64>,
    pub value: Vec<f64>,
}

impl Spectrum {
    /// The mean value over the frequencies in [lo, hi) (NaN if none).
    pub fn band_mean(&self, lo: f64, hi: f64) -> f64 {
        let (sum, n) = self
            .freq
            .iter()
            .zip(&self.value)
            .filter(|(f, _)| (lo..hi).contains(*f))
            .fold((0.0, 0usize), |(s, n), (_, v)| (s + v, n + 1));
        sum / n as f64
    }
}

/// A transfer-function estimate with the coherence that says where to trust it.
#[derive(Debug, Clone, PartialEq)]
pub struct TfEstimate {
    pub freq: Vec<f64>,
    pub h: Vec<Complex64>,
    /// Magnitude-squared coherence in [0, 1] (see the estimator for which pair).
    pub coherence: Vec<f64>,
    /// Closed-loop estimates: the coherence of the forcing uw with the plant
    /// input u (the estimate needs both this and `coherence`); None for H1.
    pub input_coherence: Option<Vec<f64>>,
    /// Welch segments averaged: a coherence from few segments is biased up
    /// (one segment gives exactly 1).
    pub segments: usize,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    pub index: usize,
    pub freq: f64,
    pub value: f64,
}

/// Peak reduction between an open-loop and a closed-loop record.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeakReduction {
    /// Frequency of the strongest open-loop peak.
    pub freq: f64,
    /// Open-loop PSD there, dB relative to unity.
    pub open_db: f64,
    /// Closed-loop PSD at the same frequency, dB relative to unity.
    pub closed_db: f64,
    /// open_db - closed_db.
    pub reduction_db: f64,
}

/// Fewer Welch segments than this make a coherence that is no measure of
/// quality: its bias for uncorrelated signals is about 1 / segments (one
/// segment gives exactly 1; four, 0.25), so a figure from fewer is reported
/// with a caveat, never alone.
pub const MIN_COHERENCE_SEGMENTS: usize = 4;

/// The caveat a coherence from `segments` Welch segments needs, if any.
pub fn coherence_caveat(segments: usize) -> Option<String> {
    (segments < MIN_COHERENCE_SEGMENTS).then(|| {
        format!(
            "the coherence is averaged over {segments} Welch segment(s), fewer than \
             {MIN_COHERENCE_SEGMENTS}: it is biased towards 1 (one segment gives exactly 1) and \
             says nothing of the model's quality; give a longer record or a shorter segment"
        )
    })
}

/// 10 log10(power): dB relative to unity (the paper's Figs. 9 and 15).
pub fn to_db(power: f64) -> f64 {
    10.0 * power.log10()
}

/// Welch estimate of the one-sided power spectral density of `x`.
pub fn psd(x: &[f64], dt: f64, opt: &WelchOptions) -> Result<Spectrum> {
    let w = Welch::new(&[x], dt, opt)?;
    let (freq, s) = w.cross(0, 0);
    Ok(Spectrum {
        freq,
        value: s.iter().map(|c| c.re).collect(),
    })
}

/// Welch estimate of the one-sided cross spectral density S_xy = E[conj(X) Y].
pub fn csd(
    x: &[f64],
    y: &[f64],
    dt: f64,
    opt: &WelchOptions,
) -> Result<(Vec<f64>, Vec<Complex64>)> {
    let w = Welch::new(&[x, y], dt, opt)?;
    Ok(w.cross(0, 1))
}

/// Magnitude-squared coherence |S_xy|^2 / (S_xx S_yy).
pub fn coherence(x: &[f64], y: &[f64], dt: f64, opt: &WelchOptions) -> Result<Spectrum> {
    let w = Welch::new(&[x, y], dt, opt)?;
    let (freq, sxy) = w.cross(0, 1);
    let (_, sxx) = w.cross(0, 0);
    let (_, syy) = w.cross(1, 1);
    Ok(Spectrum {
        freq,
        value: coh(&sxy, &sxx, &syy),
    })
}

/// Open-loop estimate H1 = S_uy / S_uu, with the u-y coherence.
/// Biased when y's noise reaches u (closed loop): use [`tf_closed_loop`] then.
pub fn tf_h1(u: &[f64], y: &[f64], dt: f64, opt: &WelchOptions) -> Result<TfEstimate> {
    check_constant("u", u)?;
    let w = Welch::new(&[u, y], dt, opt)?;
    let (freq, suy) = w.cross(0, 1);
    let (_, suu) = w.cross(0, 0);
    let (_, syy) = w.cross(1, 1);
    let h = suy.iter().zip(&suu).map(|(a, b)| a / b.re).collect();
    Ok(TfEstimate {
        freq,
        h,
        coherence: coh(&suy, &suu, &syy),
        input_coherence: None,
        segments: w.segments(),
    })
}

/// Closed-loop (indirect) estimate of the plant from u to y through the
/// external forcing: P = S(uw, y) / S(uw, u). Noise on y that is fed back
/// into u is uncorrelated with uw, so it averages out of both spectra.
/// The coherence returned is that of y with uw.
pub fn tf_closed_loop(
    uw: &[f64],
    u: &[f64],
    y: &[f64],
    dt: f64,
    opt: &WelchOptions,
) -> Result<TfEstimate> {
    check_constant("uw", uw)?;
    let w = Welch::new(&[uw, u, y], dt, opt)?;
    let (freq, swy) = w.cross(0, 2);
    let (_, swu) = w.cross(0, 1);
    let (_, sww) = w.cross(0, 0);
    let (_, syy) = w.cross(2, 2);
    let (_, suu) = w.cross(1, 1);
    let h = swy.iter().zip(&swu).map(|(a, b)| a / b).collect();
    Ok(TfEstimate {
        freq,
        h,
        coherence: coh(&swy, &sww, &syy),
        input_coherence: Some(coh(&swu, &sww, &suu)),
        segments: w.segments(),
    })
}

/// Local maxima of `value` (strongest first, at most `max_peaks`), ignoring
/// f = 0 and the end points, which have only one neighbour.
pub fn find_peaks(freq: &[f64], value: &[f64], max_peaks: usize) -> Vec<Peak> {
    let n = freq.len().min(value.len());
    let mut peaks: Vec<Peak> = (1..n.saturating_sub(1))
        .filter(|&i| freq[i] != 0.0 && value[i] > value[i - 1] && value[i] >= value[i + 1])
        .map(|i| Peak {
            index: i,
            freq: freq[i],
            value: value[i],
        })
        .collect();
    peaks.sort_by(|a, b| b.value.total_cmp(&a.value));
    peaks.truncate(max_peaks);
    peaks
}

/// The dip, in dB, that noise alone can put between two bins of one smooth
/// lobe of a Welch PSD with `dof` degrees of freedom: the top bin at the
/// upper end and the dip bin at the lower end of their 99% intervals
/// (chi-square quantiles 0.995 and 0.005, [`chi2_quantile`]). 6.6 dB at 25
/// degrees of freedom (13 half-overlapping segments), 15 dB at 5.8 (3
/// segments), over 30 dB at 2 (one segment): the fewer the averages, the
/// deeper a dip must be to part two resonances.
pub fn noise_dip_db(dof: f64) -> f64 {
    let lo = chi2_quantile(dof, 0.005).max(1e-300);
    to_db(chi2_quantile(dof, 0.995) / lo).min(60.0)
}

/// One peak per resonance: the local maxima of `value` whose prominence,
/// their level above the higher of the lowest levels between them and a
/// stronger maximum on either side (a side without one does not count; the
/// strongest maximum has none), is at least `dip_db`, and that stand at least `min_height_db` above the
/// background, the median of the spectrum over +-1/16 of its bins (at
/// least 16) outside the peak's own lobe. A noisy Welch estimate puts several maxima on one
/// resonance's lobe, separated by dips of its own scatter ([`noise_dip_db`]
/// of the estimate's [`welch_dof`] is the dip to ask for), and scatters
/// maxima over its skirts and floor; a resonance is separated from a
/// stronger one by a deeper dip and stands above the floor. Strongest first,
/// at most `max_peaks`.
pub fn prominent_peaks(
    freq: &[f64],
    value: &[f64],
    dip_db: f64,
    min_height_db: f64,
    max_peaks: usize,
) -> Vec<Peak> {
    let n = freq.len().min(value.len());
    let db: Vec<f64> = value[..n].iter().map(|&v| to_db(v.max(1e-300))).collect();
    let w = (n / 16).max(16);
    let mut peaks: Vec<Peak> = find_peaks(freq, value, usize::MAX)
        .into_iter()
        .filter(|p| {
            let i = p.index;
            // Only a side with a stronger maximum parts this one from it.
            let base = [lobe_base(&db, i, true), lobe_base(&db, i, false)]
                .into_iter()
                .flatten()
                .fold(f64::NEG_INFINITY, f64::max);
            db[i] - base >= dip_db && db[i] - background(&db, i, w) >= min_height_db
        })
        .collect();
    peaks.truncate(max_peaks);
    peaks
}

/// The median of `db` over bins `i - w ..= i + w` outside the lobe that
/// `i` tops (down to the first rise on either side), so that a short
/// spectrum's own lobe is not its background; -inf when nothing is left.
fn background(db: &[f64], i: usize, w: usize) -> f64 {
    let (mut lo, mut hi) = (i, i);
    while lo > 0 && db[lo - 1] < db[lo] {
        lo -= 1;
    }
    while hi + 1 < db.len() && db[hi + 1] < db[hi] {
        hi += 1;
    }
    let mut near: Vec<f64> = (i.saturating_sub(w)..(i + w + 1).min(db.len()))
        .filter(|j| !(lo..=hi).contains(j))
        .map(|j| db[j])
        .collect();
    if near.is_empty() {
        return f64::NEG_INFINITY;
    }
    near.sort_by(f64::total_cmp);
    near[near.len() / 2]
}

/// The lowest level of `db` from bin `i` towards lower (`left`) or higher
/// bins, up to the first bin above `db[i]`: the dip between `i` and the
/// next stronger maximum on that side; None when there is none (the end
/// comes first).
fn lobe_base(db: &[f64], i: usize, left: bool) -> Option<f64> {
    let side: Box<dyn Iterator<Item = &f64>> = if left {
        Box::new(db[..i].iter().rev())
    } else {
        Box::new(db[i + 1..].iter())
    };
    let mut lo = db[i];
    for &v in side {
        if v > db[i] {
            return Some(lo);
        }
        lo = lo.min(v);
    }
    None
}

/// Peak reduction in dB: the open-loop PSD at its strongest peak against the
/// closed-loop PSD at the same frequency (same Welch options for both).
pub fn peak_reduction_db(
    open: &[f64],
    closed: &[f64],
    dt: f64,
    opt: &WelchOptions,
) -> Result<PeakReduction> {
    // Both records use the same segment length so the frequency grids agree.
    let seg = opt.segment_len.min(open.len()).min(closed.len());
    let o = WelchOptions {
        segment_len: seg,
        ..opt.clone()
    };
    let so = psd(open, dt, &o)?;
    let sc = psd(closed, dt, &o)?;
    let p = find_peaks(&so.freq, &so.value, 1)
        .into_iter()
        .next()
        .ok_or_else(|| ControlError::invalid("the open-loop spectrum has no peak"))?;
    let open_db = to_db(so.value[p.index]);
    let closed_db = to_db(sc.value[p.index]);
    Ok(PeakReduction {
        freq: p.freq,
        open_db,
        closed_db,
        reduction_db: open_db - closed_db,
    })
}

fn coh(sxy: &[Complex64], sxx: &[Complex64], syy: &[Complex64]) -> Vec<f64> {
    sxy.iter()
        .zip(sxx.iter().zip(syy))
        .map(|(xy, (xx, yy))| {
            let d = xx.re * yy.re;
            if d > 0.0 {
                (xy.norm_sqr() / d).min(1.0)
            } else {
                0.0
            }
        })
        .collect()
}

fn check_constant(name: &str, x: &[f64]) -> Result<()> {
    let first = x.first().copied().unwrap_or(0.0);
    if x.iter().all(|&v| v == first) {
        return Err(ControlError::invalid(format!(
            "{name} is constant: a transfer-function estimate needs an input that varies"
        )));
    }
    Ok(())
}

/// Windowed, scaled segment FFTs of several equally long signals.
struct Welch {
    /// ffts[channel][segment][bin], one-sided bins 0..=nseg/2.
    ffts: Vec<Vec<Vec<Complex64>>>,
    nseg: usize,
    dt: f64,
    /// dt / sum(w^2): turns |X|^2 into a two-sided density.
    scale: f64,
}

/// Periodic Hann window (as scipy's default), the usual choice for Welch.
fn hann(nseg: usize) -> Vec<f64> {
    (0..nseg)
        .map(|k| 0.5 - 0.5 * (2.0 * std::f64::consts::PI * k as f64 / nseg as f64).cos())
        .collect()
}

/// Samples between the starts of consecutive Welch segments.
fn segment_step(nseg: usize, overlap: f64) -> usize {
    (((1.0 - overlap) * nseg as f64).round() as usize).max(1)
}

impl Welch {
    fn new(signals: &[&[f64]], dt: f64, opt: &WelchOptions) -> Result<Self> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(ControlError::invalid(format!(
                "dt = {dt}: it must be positive and finite"
            )));
        }
        if !(0.0..1.0).contains(&opt.overlap) {
            return Err(ControlError::invalid(format!(
                "overlap = {}: it must be a fraction in [0, 1)",
                opt.overlap
            )));
        }
        let n = signals[0].len();
        for (i, s) in signals.iter().enumerate() {
            if s.len() != n {
                return Err(ControlError::invalid(format!(
                    "mismatched lengths: signal {i} has {} samples but signal 0 has {n}",
                    s.len()
                )));
            }
            if let Some(k) = s.iter().position(|v| !v.is_finite()) {
                return Err(ControlError::invalid(format!(
                    "signal {i} sample {k} is {}: spectra need finite data",
                    s[k]
                )));
            }
        }
        let nseg = opt.segment_len.min(n);
        if nseg < 4 {
            return Err(ControlError::invalid(format!(
                "a spectrum needs segments of at least 4 samples; got {nseg} \
                 (record length {n}, segment_len {})",
                opt.segment_len
            )));
        }
        let step = segment_step(nseg, opt.overlap);
        let win = hann(nseg);
        let wss: f64 = win.iter().map(|w| w * w).sum();
        let fft = FftPlanner::<f64>::new().plan_fft_forward(nseg);
        let nbin = nseg / 2 + 1;
        let mut ffts = Vec::with_capacity(signals.len());
        for s in signals {
            let mut segs = Vec::new();
            let mut start = 0;
            while start + nseg <= n {
                let seg = &s[start..start + nseg];
                let mean = if opt.remove_mean {
                    seg.iter().sum::<f64>() / nseg as f64
                } else {
                    0.0
                };
                let mut buf: Vec<Complex64> = seg
                    .iter()
                    .zip(&win)
                    .map(|(v, w)| Complex64::new((v - mean) * w, 0.0))
                    .collect();
                fft.process(&mut buf);
                buf.truncate(nbin);
                segs.push(buf);
                start += step;
            }
            ffts.push(segs);
        }
        Ok(Welch {
            ffts,
            nseg,
            dt,
            scale: dt / wss,
        })
    }

    /// Segments averaged.
    fn segments(&self) -> usize {
        self.ffts[0].len()
    }

    /// One-sided averaged cross spectrum of channels i and j: E[conj(X_i) X_j].
    fn cross(&self, i: usize, j: usize) -> (Vec<f64>, Vec<Complex64>) {
        let nbin = self.nseg / 2 + 1;
        let nsegs = self.ffts[i].len() as f64;
        let df = 1.0 / (self.nseg as f64 * self.dt);
        let freq = (0..nbin).map(|k| k as f64 * df).collect();
        let mut s = vec![Complex64::new(0.0, 0.0); nbin];
        for (a, b) in self.ffts[i].iter().zip(&self.ffts[j]) {
            for k in 0..nbin {
                s[k] += a[k].conj() * b[k];
            }
        }
        for (k, v) in s.iter_mut().enumerate() {
            // Fold negative frequencies onto positive ones, except DC and Nyquist.
            let fold = if k == 0 || (self.nseg.is_multiple_of(2) && k == nbin - 1) {
                1.0
            } else {
                2.0
            };
            *v *= fold * self.scale / nsegs;
        }
        (freq, s)
    }
}

/// Equivalent degrees of freedom of a Welch PSD estimate of `n` samples
/// with `opt` (Hann window, overlap): nu = 2K / (1 + 2 sum_{m=1}^{K-1}
/// (1 - m/K) rho(m)^2), rho(m) the window's correlation with itself shifted
/// by m segment steps (Percival & Walden, Spectral Analysis for Physical
/// Applications, 1993, eq. 292b). A bin of a noise-like signal's estimate
/// is then S nu-chi-square / nu distributed: 2 for one segment, about 1.9 K
/// for K half-overlapping Hann segments. None when no segment fits.
pub fn welch_dof(n: usize, opt: &WelchOptions) -> Option<f64> {
    let nseg = opt.segment_len.min(n);
    if nseg < 4 {
        return None;
    }
    let step = segment_step(nseg, opt.overlap);
    let k = (n - nseg) / step + 1;
    let win = hann(nseg);
    let wss: f64 = win.iter().map(|w| w * w).sum();
    let mut denom = 1.0;
    for m in 1..k {
        let shift = m * step;
        if shift >= nseg {
            break;
        }
        let rho: f64 = (0..nseg - shift)
            .map(|t| win[t] * win[t + shift])
            .sum::<f64>()
            / wss;
        denom += 2.0 * (1.0 - m as f64 / k as f64) * rho * rho;
    }
    Some(2.0 * k as f64 / denom)
}

/// The p-quantile of the chi-square distribution with nu degrees of
/// freedom, by the Wilson-Hilferty cube (within 3% of the exact quantile
/// for nu >= 2 at p = 0.025 and 0.975: 1.206 against 1.237 at nu = 6;
/// written here because no maintained small crate has it without a full
/// statistics dependency).
pub fn chi2_quantile(nu: f64, p: f64) -> f64 {
    let z = normal_quantile(p);
    let c = 2.0 / (9.0 * nu);
    (nu * (1.0 - c + z * c.sqrt()).powi(3)).max(0.0)
}

/// The standard normal p-quantile (Acklam's rational approximation,
/// relative error below 1.2e-9).
fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.38357751867269e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < 0.02425 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// The 95% confidence interval, in dB relative to the estimate, of one
/// bin of a noise-like Welch PSD with `dof` degrees of freedom: the true
/// PSD lies in [estimate + lo, estimate + hi] (lo < 0 < hi).
pub fn psd_interval_db(dof: f64) -> (f64, f64) {
    (
        to_db(dof / chi2_quantile(dof, 0.975)),
        to_db(dof / chi2_quantile(dof, 0.025)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Three resonances (46, 126, 269 Hz, zeta 0.01 / 0.02 / 0.02, as a
    /// lab cavity's) in seeded noise at 3 kHz: a Welch estimate of 13
    /// segments of 8,192 has many local maxima on each lobe and its skirts;
    /// the prominent ones are the three modes, on each of four seeds.
    #[test]
    fn one_peak_per_resonance() {
        for seed in [7, 8, 9, 10] {
            three_resonances(seed);
        }
    }

    fn three_resonances(seed: u64) {
        let (fs, n) = (3000.0, 60_000);
        let dt = 1.0 / fs;
        let e = crate::signals::white_noise(n, 1.0, None, dt, seed);
        let mut x = vec![0.0; n];
        for (f, zeta, amp) in [(46.0, 0.01, 1.0), (126.0, 0.02, 0.5), (269.0, 0.02, 0.4)] {
            let w = std::f64::consts::TAU * f;
            let r = (-zeta * w * dt).exp();
            let th = w * (1.0f64 - zeta * zeta).sqrt() * dt;
            let (mut y1, mut y2) = (0.0, 0.0);
            for k in 0..n {
                let y = 2.0 * r * th.cos() * y1 - r * r * y2 + amp * e[k];
                x[k] += y;
                (y2, y1) = (y1, y);
            }
        }
        let opt = WelchOptions {
            segment_len: 8192,
            ..WelchOptions::default()
        };
        let s = psd(&x, dt, &opt).unwrap();
        let raw = find_peaks(&s.freq, &s.value, usize::MAX);
        assert!(raw.len() > 100, "{} local maxima", raw.len());
        let dip = noise_dip_db(welch_dof(n, &opt).unwrap());
        let p = prominent_peaks(&s.freq, &s.value, dip, 10.0, 10);
        let mut f: Vec<f64> = p.iter().map(|p| p.freq).collect();
        f.sort_by(f64::total_cmp);
        eprintln!(
            "seed {seed}: peaks {f:?} Hz, dip {dip:.2} dB, {} local maxima",
            raw.len()
        );
        assert_eq!(f.len(), 3, "{f:?} (dip {dip} dB)");
        // Each within its mode's half-power half-width zeta f (0.46, 2.5
        // and 5.4 Hz): a noisy estimate's top bin may sit anywhere on the
        // lobe's flat top.
        for (got, (want, zeta)) in f.iter().zip([(46.0, 0.01), (126.0, 0.02), (269.0, 0.02)]) {
            assert!((got - want).abs() < zeta * want, "{got} vs {want}");
        }
    }

    /// Prominence on a hand-made spectrum: a lobe with a 2 dB notch on its
    /// top is one peak; a second lobe behind an 8 dB dip is a peak of its
    /// own at a 6 dB threshold, and not at 10 dB.
    #[test]
    fn prominence_is_against_the_lobes_surrounding_minima() {
        let db = [
            0.0, 0.0, 0.0, 20.0, 30.0, 28.0, 29.0, 20.0, 14.0, 22.0, 15.0, 0.0, 0.0, 0.0, 0.0, 0.0,
            0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
            0.0,
        ];
        let v: Vec<f64> = db.iter().map(|d: &f64| 10f64.powf(d / 10.0)).collect();
        let f: Vec<f64> = (0..v.len()).map(|k| k as f64).collect();
        let at = |dip: f64| -> Vec<usize> {
            let mut i: Vec<usize> = prominent_peaks(&f, &v, dip, 10.0, 10)
                .iter()
                .map(|p| p.index)
                .collect();
            i.sort();
            i
        };
        assert_eq!(at(6.0), vec![4, 9]);
        assert_eq!(at(10.0), vec![4]);
        // Every local maximum at no dip at all.
        assert_eq!(at(0.0), vec![4, 6, 9]);
        assert!((noise_dip_db(1.9 * 13.0) - 6.6).abs() < 0.3);
    }
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    fn noise(n: usize, std: f64, seed: u64) -> Vec<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let d = Normal::new(0.0, std).unwrap();
        (0..n).map(|_| d.sample(&mut rng)).collect()
    }

    #[test]
    fn white_noise_psd_is_flat_at_two_var_dt() {
        let (std, dt) = (0.7, 2e-3);
        let x = noise(1 << 18, std, 1);
        let s = psd(&x, dt, &WelchOptions::default()).unwrap();
        let level = 2.0 * std * std * dt;
        // Skip DC (mean removal empties it) and Nyquist (not folded).
        let inner = &s.value[1..s.value.len() - 1];
        let mean = inner.iter().sum::<f64>() / inner.len() as f64;
        let worst = inner
            .iter()
            .map(|v| (v / level - 1.0).abs())
            .fold(0.0, f64::max);
        // 511 segments at 50% overlap: each bin's relative std is about
        // 1/sqrt(511 * ~0.9) = 4.6%; the worst of 511 bins measured 15%.
        assert!((mean / level - 1.0).abs() < 0.01, "mean {mean} vs {level}");
        assert!(worst < 0.25, "worst bin off by {worst}");
        // Parseval: the integral of the PSD is the variance.
        let df = s.freq[1];
        let integral: f64 = s.value.iter().sum::<f64>() * df;
        assert!((integral / (std * std) - 1.0).abs() < 0.01, "{integral}");
    }

    #[test]
    fn sine_peak_is_at_its_frequency() {
        let dt = 1e-3;
        let f0 = 123.0;
        let x: Vec<f64> = (0..20000)
            .map(|k| 2.0 * (2.0 * std::f64::consts::PI * f0 * k as f64 * dt).sin())
            .zip(noise(20000, 0.1, 2))
            .map(|(a, b)| a + b)
            .collect();
        let opt = WelchOptions {
            segment_len: 2000,
            ..Default::default()
        };
        let s = psd(&x, dt, &opt).unwrap();
        let p = find_peaks(&s.freq, &s.value, 3);
        assert_eq!(p.len(), 3);
        // Bin spacing is 0.5 Hz; 123 Hz is on a bin.
        assert!((p[0].freq - f0).abs() < 0.5 + 1e-9, "{:?}", p[0]);
        assert!(p[0].value > 1000.0 * p[1].value);
        // Power of the sine (amplitude^2 / 2 = 2) is recovered by the integral.
        let df = s.freq[1];
        let power: f64 = s.value[p[0].index - 3..=p[0].index + 3].iter().sum::<f64>() * df;
        assert!((power - 2.0).abs() < 0.05, "{power}");
    }

    /// Plant y[k+1] = a y[k] + b u[k] + sensor noise n on y; controller
    /// uf = g (y + n); u = uw - uf. H1 drifts toward -1/g where the noise
    /// dominates; the closed-loop estimator does not.
    #[test]
    fn closed_loop_estimator_removes_h1_bias() {
        let (a, b, g, dt) = (0.9, 0.5, 1.2, 1.0);
        let n = 1 << 17;
        let uw = noise(n, 1.0, 3);
        let nz = noise(n, 0.5, 4);
        let (mut x, mut u, mut ym) = (0.0, vec![0.0; n], vec![0.0; n]);
        let mut yv = vec![0.0; n];
        for k in 0..n {
            yv[k] = x;
            ym[k] = x + nz[k];
            u[k] = uw[k] - g * ym[k];
            x = a * x + b * u[k];
        }
        let opt = WelchOptions {
            segment_len: 256,
            ..Default::default()
        };
        // Measured output is the noisy one, as a DAQ would record it.
        let h1 = tf_h1(&u, &ym, dt, &opt).unwrap();
        let cl = tf_closed_loop(&uw, &u, &ym, dt, &opt).unwrap();
        let truth = |f: f64| {
            let z = Complex64::from_polar(1.0, 2.0 * std::f64::consts::PI * f * dt);
            b / (z - a)
        };
        let rel = |e: &TfEstimate| {
            e.freq
                .iter()
                .zip(&e.h)
                .skip(1)
                .map(|(&f, h)| ((h - truth(f)) / truth(f)).norm())
                .fold(0.0, f64::max)
        };
        let (e1, ec) = (rel(&h1), rel(&cl));
        eprintln!("H1 max rel err {e1:.3}, closed-loop {ec:.3}");
        // Measured: H1 off by 0.60 at worst (it drifts to -1/g where the noise
        // dominates), the closed-loop estimate by 0.08 (variance at coherence ~0.1).
        assert!(e1 > 0.4, "H1 should be visibly biased, max rel err {e1}");
        assert!(ec < 0.12, "closed-loop estimate max rel err {ec}");
        assert!(cl.coherence.iter().all(|c| (0.0..=1.0).contains(c)));
        // u = S (uw - g n) whatever S is, so the uw-u coherence is
        // 1 / (1 + g^2 var(n) / var(uw)) = 1 / 1.36 = 0.735 at every frequency.
        let cu = cl
            .input_coherence
            .as_ref()
            .expect("closed-loop input coherence");
        let mut sorted = cu[1..].to_vec();
        sorted.sort_by(f64::total_cmp);
        let med = sorted[sorted.len() / 2];
        assert!(
            (med - 1.0 / 1.36).abs() < 0.02,
            "median uw-u coherence {med}"
        );
        // Half-overlapping segments of 256 in 2^17 samples.
        assert_eq!(cl.segments, (n - 256) / 128 + 1);
        assert!(h1.input_coherence.is_none());
    }

    #[test]
    fn h1_open_loop_and_coherence() {
        let n = 1 << 16;
        let u = noise(n, 1.0, 5);
        let mut y = vec![0.0; n];
        for k in 1..n {
            y[k] = 0.5 * y[k - 1] + u[k - 1];
        }
        let est = tf_h1(&u, &y, 1.0, &WelchOptions::default()).unwrap();
        for (f, h) in est.freq.iter().zip(&est.h).skip(1) {
            let z = Complex64::from_polar(1.0, 2.0 * std::f64::consts::PI * f);
            let t = 1.0 / (z - 0.5);
            // Noise-free: only window leakage bias, measured below 1%.
            assert!(((h - t) / t).norm() < 0.02, "f {f}: {h} vs {t}");
        }
        assert!(est.coherence[1..].iter().all(|&c| c > 0.99));
        let c = coherence(&u, &noise(n, 1.0, 6), 1.0, &WelchOptions::default()).unwrap();
        let mean = c.value.iter().sum::<f64>() / c.value.len() as f64;
        // Independent signals: expected coherence ~ 1/segments = 1/127.
        assert!(mean < 0.03, "{mean}");
    }

    #[test]
    fn peak_reduction_of_a_scaled_sine() {
        let dt = 0.01;
        let mk = |amp: f64, seed| -> Vec<f64> {
            (0..16384)
                .map(|k| amp * (2.0 * std::f64::consts::PI * 5.0 * k as f64 * dt).sin())
                .zip(noise(16384, 1e-3, seed))
                .map(|(a, b)| a + b)
                .collect()
        };
        let r = peak_reduction_db(&mk(1.0, 7), &mk(0.01, 8), dt, &WelchOptions::default()).unwrap();
        // Amplitude ratio 100 is 40 dB; the noise floor adds under 0.1 dB.
        assert!((r.reduction_db - 40.0).abs() < 0.2, "{r:?}");
        assert!((r.freq - 5.0).abs() < 0.1);
        assert!((to_db(100.0) - 20.0).abs() < 1e-12);
    }

    #[test]
    fn bad_input_is_named() {
        let o = WelchOptions::default();
        let e = psd(&[1.0, f64::NAN, 0.0, 1.0, 2.0], 1.0, &o)
            .unwrap_err()
            .to_string();
        assert!(e.contains("NaN"), "{e}");
        let e = csd(&[1.0; 10], &[1.0; 9], 1.0, &o).unwrap_err().to_string();
        assert!(e.contains("mismatched lengths"), "{e}");
        let e = tf_h1(&[1.0; 100], &[0.0; 100], 1.0, &o)
            .unwrap_err()
            .to_string();
        assert!(e.contains("constant"), "{e}");
        assert!(psd(&[1.0, 2.0], 1.0, &o).is_err());
    }

    #[test]
    fn welch_dof_matches_the_scatter_of_a_white_noise_estimate() {
        // The variance of one bin over many records is 2 S^2 / nu.
        let opt = WelchOptions {
            segment_len: 64,
            ..Default::default()
        };
        let n = 64 * 3; // 5 half-overlapping segments
        let nu = welch_dof(n, &opt).unwrap();
        // rho(1) = 1/6 for a Hann window at 50% overlap: nu = 10 / (1 + 1.6 / 36).
        assert!((nu - 9.5745).abs() < 1e-3, "nu = {nu}");
        assert_eq!(welch_dof(64, &opt), Some(2.0));
        assert_eq!(welch_dof(3, &opt), None);
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let mut gauss = || {
            // Box-Muller on a seeded xorshift.
            let mut u = || {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            let (a, b) = (u(), u());
            (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
        };
        let (mut sum, mut sum2, mut m) = (0.0, 0.0, 0.0);
        for _ in 0..4000 {
            let x: Vec<f64> = (0..n).map(|_| gauss()).collect();
            let s = psd(&x, 1.0, &opt).unwrap();
            // Bins away from DC and Nyquist, each an independent draw.
            for &v in &s.value[4..28] {
                sum += v;
                sum2 += v * v;
                m += 1.0;
            }
        }
        let mean = sum / m;
        let var = sum2 / m - mean * mean;
        let nu_measured = 2.0 * mean * mean / var;
        // 96,000 draws: the measured nu is good to about 1%.
        assert!(
            (nu_measured / nu - 1.0).abs() < 0.03,
            "measured {nu_measured}, formula {nu}"
        );
    }

    #[test]
    fn chi_square_quantiles_and_the_interval() {
        // Exact quantiles (scipy.stats.chi2.ppf) against Wilson-Hilferty.
        for (nu, p, exact) in [
            (6.0, 0.025, 1.2373),
            (6.0, 0.975, 14.4494),
            (2.0, 0.975, 7.3778),
            (20.0, 0.025, 9.5908),
            (20.0, 0.975, 34.1696),
        ] {
            let q = chi2_quantile(nu, p);
            assert!(
                (q / exact - 1.0).abs() < 0.03,
                "nu {nu} p {p}: {q} vs {exact}"
            );
        }
        assert!((normal_quantile(0.975) - 1.959964).abs() < 1e-6);
        assert!((normal_quantile(0.001) + 3.090232).abs() < 1e-6);
        let (lo, hi) = psd_interval_db(6.0);
        assert!(lo < -3.5 && lo > -4.0 && hi > 6.5 && hi < 7.1, "{lo} {hi}");
    }
}
