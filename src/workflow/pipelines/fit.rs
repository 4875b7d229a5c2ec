//! How well models match a record's spectral estimate (the paper's Fig. 5),
//! measured at a stated frequency resolution in a stated band: the
//! coherences that say where the estimate can be trusted, each model's
//! magnitude and phase errors there, and the resonance peaks a small model
//! keeps of a large one's. The cavity chain reports it for the
//! identification record and for a held-out one.

use super::record::has_feedback;
use super::response::{log_freqs, siso};
use super::stats::median;
use anyhow::{Result, bail};
use cavity_control::spectral::{TfEstimate, WelchOptions, find_peaks, tf_closed_loop, tf_h1};
use cavity_control::{StateSpace, TimeSeries};
use num_complex::Complex64;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Where and how finely models are compared with the estimate. Frequencies
/// are in the record's units; `scale` turns them into the reported axis
/// (St = f L / U for the cavity, 1 for Hz).
#[derive(Debug, Clone, Copy)]
pub struct FitBand {
    /// The band on the reported axis.
    pub lo: f64,
    pub hi: f64,
    /// Bin spacing on the reported axis: the Welch segment is 1 / (bin
    /// spacing in record units) long.
    pub resolution: f64,
    pub scale: f64,
    /// Coherence from which a frequency counts as well measured.
    pub min_coherence: f64,
}

impl FitBand {
    /// Welch segment length in samples for this resolution.
    pub fn segment_len(&self, dt: f64) -> usize {
        (self.scale / (self.resolution * dt)).round() as usize
    }
}

/// The spectral estimate of a record in a band.
pub struct Estimate {
    pub tf: TfEstimate,
    /// Indices of `tf.freq` inside the band.
    pub band: Vec<usize>,
    pub segment_len: usize,
    pub fit: FitBand,
}

impl Estimate {
    /// Frequencies of the band (record units).
    pub fn freq(&self) -> Vec<f64> {
        self.band.iter().map(|&i| self.tf.freq[i]).collect()
    }

    /// The coherence that limits the estimate at bin i: for a closed-loop
    /// record the smaller of uw-y and uw-u.
    pub fn coherence_at(&self, i: usize) -> f64 {
        let c = self.tf.coherence[i];
        match &self.tf.input_coherence {
            Some(cu) => c.min(cu[i]),
            None => c,
        }
    }
}

/// The estimate S(uw, y) / S(uw, u) of a closed-loop record (H1 of an
/// open-loop one) at the band's resolution. Errors if the record cannot
/// give one segment at that resolution or the band holds no bin.
pub fn estimate(ts: &TimeSeries, fit: &FitBand) -> Result<Estimate> {
    let seg = fit.segment_len(ts.dt);
    let n = ts.y.nrows();
    if seg < 16 || seg > n {
        bail!(
            "a resolution of {} needs Welch segments of {seg} samples; the record has {n}",
            fit.resolution
        );
    }
    let opt = WelchOptions {
        segment_len: seg,
        ..WelchOptions::default()
    };
    let y = ts.y.column(0).to_vec();
    let u = ts.u.column(0).to_vec();
    let closed = ts.uw.as_ref().filter(|_| has_feedback(ts));
    let tf = match closed {
        Some(uw) => tf_closed_loop(&uw.column(0).to_vec(), &u, &y, ts.dt, &opt)?,
        None => tf_h1(&u, &y, ts.dt, &opt)?,
    };
    let band: Vec<usize> = (1..tf.freq.len())
        .filter(|&i| {
            let x = tf.freq[i] * fit.scale;
            x >= fit.lo && x <= fit.hi
        })
        .collect();
    if band.is_empty() {
        bail!(
            "no frequency bin in the band [{}, {}] at a resolution of {}",
            fit.lo,
            fit.hi,
            fit.resolution
        );
    }
    Ok(Estimate {
        tf,
        band,
        segment_len: seg,
        fit: *fit,
    })
}

/// Relative magnitude error ||G| - |H|| / |H|, phase error |arg(G / H)| in
/// degrees and relative complex error |G - H| / |H|.
fn errors(g: Complex64, h: Complex64) -> (f64, f64, f64) {
    (
        (g.norm() - h.norm()).abs() / h.norm(),
        (g / h).arg().to_degrees().abs(),
        (g - h).norm() / h.norm(),
    )
}

/// The estimate's own figures: where it was taken and how well measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EstimateFigures {
    pub band: [f64; 2],
    pub resolution: f64,
    pub segment_samples: usize,
    pub segments: usize,
    pub n_frequencies: usize,
    pub median_coherence_y: f64,
    /// uw-u's, for a closed-loop record.
    pub median_coherence_u: Option<f64>,
    pub min_coherence: f64,
    /// The fraction of bins at `min_coherence` or more.
    pub fraction_coherent: f64,
    /// Why the coherences mean little: fewer than 4 Welch segments
    /// ([`cavity_control::spectral::coherence_caveat`]); absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coherence_caveat: Option<String>,
}

/// Medians of a model's errors against the estimate over a set of bins
/// (none when the set is empty).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorMedians {
    pub median_magnitude_error: Option<f64>,
    pub median_phase_error_deg: Option<f64>,
    pub median_relative_error: Option<f64>,
    pub n_frequencies: usize,
}

/// One model's errors: over every bin of the band, and over the
/// well-measured bins.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelFigures {
    #[serde(flatten)]
    pub all: ErrorMedians,
    pub coherent: ErrorMedians,
}

/// The Fig. 5 figures of an estimate and the models compared with it;
/// in JSON, `estimate` and one object per model label.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Figures {
    pub estimate: EstimateFigures,
    #[serde(flatten)]
    pub models: BTreeMap<String, ModelFigures>,
}

impl Figures {
    /// The median magnitude error of the model `label` over the band
    /// (infinite when it has none).
    pub fn magnitude_error(&self, label: &str) -> f64 {
        self.models
            .get(label)
            .and_then(|m| m.all.median_magnitude_error)
            .unwrap_or(f64::INFINITY)
    }
}

/// The estimate's figures and each model's errors against it.
pub fn figures(est: &Estimate, models: &[(String, &StateSpace)]) -> Result<Figures> {
    let f = est.freq();
    let cy: Vec<f64> = est.band.iter().map(|&i| est.tf.coherence[i]).collect();
    let cu: Option<Vec<f64>> = est
        .tf
        .input_coherence
        .as_ref()
        .map(|c| est.band.iter().map(|&i| c[i]).collect());
    let good: Vec<usize> = (0..f.len())
        .filter(|&j| est.coherence_at(est.band[j]) >= est.fit.min_coherence)
        .collect();
    let estimate = EstimateFigures {
        band: [est.fit.lo, est.fit.hi],
        resolution: est.fit.resolution,
        segment_samples: est.segment_len,
        segments: est.tf.segments,
        n_frequencies: f.len(),
        median_coherence_y: median(&cy),
        median_coherence_u: cu.as_deref().map(median),
        min_coherence: est.fit.min_coherence,
        fraction_coherent: good.len() as f64 / f.len() as f64,
        coherence_caveat: cavity_control::spectral::coherence_caveat(est.tf.segments),
    };
    let all: Vec<usize> = (0..f.len()).collect();
    let mut out = BTreeMap::new();
    for (label, sys) in models {
        let g = siso(sys, &f)?;
        let e: Vec<[f64; 3]> = (0..f.len())
            .map(|j| {
                let (m, p, r) = errors(g[j], est.tf.h[est.band[j]]);
                [m, p, r]
            })
            .collect();
        let medians = |idx: &[usize]| {
            let med = |k: usize| {
                let v: Vec<f64> = idx.iter().map(|&j| e[j][k]).collect();
                (!v.is_empty()).then(|| median(&v))
            };
            ErrorMedians {
                median_magnitude_error: med(0),
                median_phase_error_deg: med(1),
                median_relative_error: med(2),
                n_frequencies: idx.len(),
            }
        };
        out.insert(
            label.clone(),
            ModelFigures {
                all: medians(&all),
                coherent: medians(&good),
            },
        );
    }
    Ok(Figures {
        estimate,
        models: out,
    })
}

/// The `n` strongest peaks of |G| in [lo, hi] (record units), on a fine
/// logarithmic grid, in rising frequency: (frequency, dB).
pub fn response_peaks(sys: &StateSpace, lo: f64, hi: f64, n: usize) -> Result<Vec<(f64, f64)>> {
    let f = log_freqs(lo, hi, 2000);
    let mag: Vec<f64> = siso(sys, &f)?.iter().map(|g| g.norm()).collect();
    let mut peaks: Vec<(f64, f64)> = find_peaks(&f, &mag, n)
        .into_iter()
        .map(|p| (p.freq, 20.0 * p.value.log10()))
        .collect();
    peaks.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(peaks)
}

/// A response peak on the reported axis: where, and its level in dB.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Peak {
    pub at: f64,
    pub db: f64,
}

/// One of the large model's peaks and the small model's nearest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PeakKept {
    pub large: Peak,
    /// None when the small model has no peak in the band.
    pub small: Option<Peak>,
    /// |f_small - f_large| / f_large.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub relative_shift: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub level_difference_db: Option<f64>,
}

/// How the small model keeps the large one's `n` strongest response peaks
/// in the band: for each, the small model's nearest peak, the relative
/// frequency difference and the level difference (dB). On the reported axis.
pub fn peaks_kept(
    large: &StateSpace,
    small: &StateSpace,
    fit: &FitBand,
    n: usize,
) -> Result<Vec<PeakKept>> {
    let (lo, hi) = (fit.lo / fit.scale, fit.hi / fit.scale);
    let big = response_peaks(large, lo, hi, n)?;
    let mine = response_peaks(small, lo, hi, 2 * n)?;
    Ok(big
        .iter()
        .map(|&(f, db)| {
            let near = mine
                .iter()
                .min_by(|a, b| (a.0 - f).abs().total_cmp(&(b.0 - f).abs()));
            PeakKept {
                large: Peak {
                    at: f * fit.scale,
                    db,
                },
                small: near.map(|&(fs, dbs)| Peak {
                    at: fs * fit.scale,
                    db: dbs,
                }),
                relative_shift: near.map(|&(fs, _)| (fs - f).abs() / f),
                level_difference_db: near.map(|&(_, dbs)| dbs - db),
            }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use cavity_control::lti::StateSpace;
    use ndarray::{Array2, array};

    /// A lightly damped second-order section at f0 (cycles per sample
    /// interval dt = 1), as a discrete state space.
    fn resonator(f0: f64, r: f64) -> StateSpace {
        let th = std::f64::consts::TAU * f0;
        let a = array![[2.0 * r * th.cos(), -r * r], [1.0, 0.0]];
        StateSpace::new(
            a,
            array![[1.0], [0.0]],
            array![[0.0, 1.0]],
            Array2::zeros((1, 1)),
            1.0,
        )
        .unwrap()
    }

    fn white(n: usize, seed: u64) -> Vec<f64> {
        cavity_control::signals::white_noise(n, 1.0, None, 1.0, seed)
    }

    /// A closed loop around a known plant with sensor noise: the estimate
    /// and the true model agree to the estimator's variance, a wrong model
    /// does not, and more noise lowers the coherence.
    #[test]
    fn figures_of_a_known_plant() {
        let p = resonator(0.1, 0.95);
        let n = 1 << 15;
        let run = |noise_std: f64| {
            let uw = white(n, 1);
            let nz = white(n, 2);
            let (mut x, mut y, mut u, mut uf) =
                (vec![0.0; 2], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
            for k in 0..n {
                let yk = x[1];
                y[k] = yk + noise_std * nz[k];
                // Loop gain below 1 (|P| peaks near 17): stable by small gain.
                uf[k] = 0.05 * y[k];
                u[k] = uw[k] - uf[k];
                let a = &p.a;
                x = vec![a[[0, 0]] * x[0] + a[[0, 1]] * x[1] + u[k], x[0]];
            }
            let col = |v: &[f64]| Array2::from_shape_vec((n, 1), v.to_vec()).unwrap();
            TimeSeries::closed_loop(1.0, col(&y), col(&uw), col(&uf)).unwrap()
        };
        let fit = FitBand {
            lo: 0.05,
            hi: 0.2,
            resolution: 1.0 / 256.0,
            scale: 1.0,
            min_coherence: 0.8,
        };
        let wrong = resonator(0.12, 0.95);
        let clean = figures(
            &estimate(&run(0.05), &fit).unwrap(),
            &[("true".into(), &p), ("wrong".into(), &wrong)],
        )
        .unwrap();
        let e = &clean.estimate;
        assert_eq!(e.segment_samples, 256);
        assert_eq!(e.segments, (n - 256) / 128 + 1);
        assert!(e.fraction_coherent > 0.9, "{e:?}");
        let t = clean.magnitude_error("true");
        let w = clean.magnitude_error("wrong");
        assert!(t < 0.05 && w > 0.3, "true {t}, wrong {w}");
        assert!(clean.models["true"].all.median_phase_error_deg.unwrap() < 3.0);
        // In JSON: `estimate` and one object per model, as summary.json
        // holds them, and back.
        let v = serde_json::to_value(&clean).unwrap();
        assert_eq!(v["estimate"]["segment_samples"], 256);
        assert_eq!(
            v["true"]["coherent"]["n_frequencies"],
            clean.models["true"].coherent.n_frequencies
        );
        assert_eq!(serde_json::from_value::<Figures>(v).unwrap(), clean);
        let noisy = figures(&estimate(&run(3.0), &fit).unwrap(), &[]).unwrap();
        let (c0, c1) = (e.median_coherence_y, noisy.estimate.median_coherence_y);
        assert!(c1 < c0 - 0.2, "coherence {c0} -> {c1}");
        // Too fine a resolution for the record is an error, not one segment.
        let fine = FitBand {
            resolution: 1.0 / (2.0 * n as f64),
            ..fit
        };
        assert!(estimate(&run(0.05), &fine).is_err());
    }

    #[test]
    fn a_model_keeps_its_own_peaks() {
        let p = resonator(0.1, 0.98);
        let fit = FitBand {
            lo: 0.02,
            hi: 0.4,
            resolution: 0.01,
            scale: 1.0,
            min_coherence: 0.8,
        };
        let v = peaks_kept(&p, &p, &fit, 1).unwrap();
        assert!(v[0].relative_shift.unwrap() < 1e-9);
        assert!((v[0].large.at - 0.1).abs() < 2e-3);
        let q = resonator(0.11, 0.98);
        let v = peaks_kept(&p, &q, &fit, 1).unwrap();
        let s = v[0].relative_shift.unwrap();
        assert!((s - 0.1).abs() < 0.02, "{s}");
    }
}
