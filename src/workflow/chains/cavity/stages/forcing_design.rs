//! Stage 4b's forcing with `refine_forcing = "snr"`: designed from the
//! pilot's large model G and the pilot regulator K so that, in the
//! regulator's loop, the output and the input clear the sensor noise alike
//! at every frequency of `forcing_band` (`cavity_control::input_design`).
//!
//! Why (measured on the chain of 2026-12-22, docs/reproduce-section4.md): at
//! the linearity limit, the bands forcing left 42% of the Fig. 5 bins well
//! measured, while the same record's noise-free sensor (y_clean) had 73%:
//! the sensor noise, not the flow, set the coherence where the plant's gain
//! is low (St 0.46-0.64, 1.08-1.2) and where the regulator's gain is high.

use super::super::{Chain, Pass};
use crate::workflow::pipelines::response::siso;
use crate::workflow::pipelines::stats::median;
use anyhow::{Context, Result};
use cavity_control::controller_io::ControllerFile;
use cavity_control::input_design::{predicted_coherence, snr_psd_shape};
use cavity_control::model_io::ModelFile;
use serde::Serialize;
use std::path::Path;

/// The designed forcing: its amplitude table and what it predicts.
pub(crate) struct SnrDesign {
    /// (f in a_inf/D, relative amplitude): the `shaped_noise` table.
    pub(crate) shape: Vec<(f64, f64)>,
    g_mag: Vec<f64>,
    k_mag: Vec<f64>,
    psd: Vec<f64>,
    model: String,
    regulator: String,
}

/// Designs the forcing from `pilot-model-{large}.h5` and the regulator
/// `regulator` (both in DIR) on a grid of half the Fig. 5 resolution over
/// `forcing_band`.
pub(crate) fn snr_shape(ch: &Chain, dir: &Path, regulator: &str) -> Result<SnrDesign> {
    let [lo, hi] =
        ch.s.forcing_band
            .context("refine_forcing = \"snr\" needs forcing_band")?;
    let model = ch.files.large_model(Pass::Pilot);
    let g = ModelFile::read(dir.join(&model))
        .with_context(|| format!("the pilot model {model}"))?
        .sys;
    let k = ControllerFile::read(dir.join(regulator))
        .with_context(|| format!("the pilot regulator {regulator}"))?
        .controller;
    let df = ch.s.fit_st_resolution / ch.st(ch.design_mach) / 2.0;
    let n = ((hi - lo) / df).ceil() as usize + 1;
    let freqs: Vec<f64> = (0..n)
        .map(|i| lo + (hi - lo) * i as f64 / (n - 1) as f64)
        .collect();
    let mag = |sys: &cavity_control::StateSpace| -> Result<Vec<f64>> {
        Ok(siso(sys, &freqs)?.iter().map(|g| g.norm()).collect())
    };
    let (g_mag, k_mag) = (mag(&g)?, mag(&k)?);
    let mut psd = snr_psd_shape(&g_mag, &k_mag, ch.s.refine_shape_range_db)?;
    if ch.s.refine_shape_in_fit_band {
        least_outside(&mut psd, &freqs, ch.st(ch.design_mach), ch.s.fit_st_band);
    }
    let shape = freqs
        .iter()
        .zip(&psd)
        .map(|(f, p)| (*f, p.sqrt()))
        .collect();
    Ok(SnrDesign {
        shape,
        g_mag,
        k_mag,
        psd,
        model,
        regulator: regulator.to_string(),
    })
}

/// Sets the PSD at frequencies whose St (f x `scale`) lies outside `band` to
/// the least value of the whole table. Measured on the fast default's design
/// of 2026-12-22: 41% of its variance lay outside St 0.25-1.2.
fn least_outside(psd: &mut [f64], freqs: &[f64], scale: f64, band: [f64; 2]) {
    let least = psd.iter().cloned().fold(f64::INFINITY, f64::min);
    for (p, f) in psd.iter_mut().zip(freqs) {
        if !in_st_band(*f, scale, band) {
            *p = least;
        }
    }
}

/// Whether frequency `f` (St = f x `scale`) lies in the St band [lo, hi].
fn in_st_band(f: f64, scale: f64, [lo, hi]: [f64; 2]) -> bool {
    (lo..=hi).contains(&(f * scale))
}

/// refine_forcing.json (`refine_forcing = "snr"`).
#[derive(Debug, Clone, Serialize)]
pub(crate) struct ForcingFile {
    rule: &'static str,
    model: String,
    regulator: String,
    range_db: f64,
    in_fit_band: bool,
    units: &'static str,
    f: Vec<f64>,
    amplitude: Vec<f64>,
    g_db: Vec<f64>,
    k_db: Vec<f64>,
    predicted: Predicted,
}

/// summary.json's `identification.forcing_design`.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct ForcingSummary {
    method: &'static str,
    range_db: f64,
    std: f64,
    points: usize,
    predicted: Predicted,
}

/// The coherences the design predicts against the sensor noise alone.
#[derive(Debug, Clone, Serialize)]
struct Predicted {
    note: &'static str,
    well_measured_fraction: f64,
    median_coherence_uw_y: f64,
    median_coherence_uw_u: f64,
}

impl SnrDesign {
    /// The forcing PSD (one-sided, per a_inf/D) of the shaped component at
    /// std `std` plus the white floor, at the design's frequencies.
    fn s_uw(&self, ch: &Chain, std: f64) -> Vec<f64> {
        // Trapezoid of the PSD table: the shaped component's variance.
        let integral: f64 = self
            .shape
            .windows(2)
            .zip(self.psd.windows(2))
            .map(|(f, p)| 0.5 * (p[0] + p[1]) * (f[1].0 - f[0].0))
            .sum();
        let floor = 2.0 * (ch.s.forcing_floor * std).powi(2) * ch.sample_dt;
        self.psd
            .iter()
            .map(|p| std * std * p / integral + floor)
            .collect()
    }

    /// The coherences the design predicts at std `std` against the sensor
    /// noise alone, in the Fig. 5 band: (fraction of its frequencies with
    /// both at least `fit_min_coherence`, median uw-y, median uw-u).
    fn predicted(&self, ch: &Chain, std: f64) -> (f64, f64, f64) {
        let noise = 2.0 * ch.s.noise_var * ch.sample_dt;
        let c = predicted_coherence(&self.g_mag, &self.k_mag, &self.s_uw(ch, std), noise);
        let scale = ch.st(ch.design_mach);
        let inband: Vec<(f64, f64)> = self
            .shape
            .iter()
            .zip(&c)
            .filter(|((f, _), _)| in_st_band(*f, scale, ch.s.fit_st_band))
            .map(|(_, c)| *c)
            .collect();
        let min = ch.s.fit_min_coherence;
        let frac = inband
            .iter()
            .filter(|(y, u)| *y >= min && *u >= min)
            .count() as f64
            / inband.len().max(1) as f64;
        let ys: Vec<f64> = inband.iter().map(|c| c.0).collect();
        let us: Vec<f64> = inband.iter().map(|c| c.1).collect();
        (frac, median(&ys), median(&us))
    }

    /// refine_forcing.json: the table, |G|, |K| and the prediction at `std`.
    pub(crate) fn file(&self, ch: &Chain, std: f64) -> ForcingFile {
        let db = |v: &[f64]| v.iter().map(|x| 20.0 * x.log10()).collect::<Vec<_>>();
        ForcingFile {
            rule: "forcing PSD proportional to max(1/|G|^2, |K|^2), clipped range_db above its least value",
            model: self.model.clone(),
            regulator: self.regulator.clone(),
            range_db: ch.s.refine_shape_range_db,
            in_fit_band: ch.s.refine_shape_in_fit_band,
            units: "f in a_inf/D; amplitude relative (the PSD is its square); gains in dB",
            f: self.shape.iter().map(|p| p.0).collect(),
            amplitude: self.shape.iter().map(|p| p.1).collect(),
            g_db: db(&self.g_mag),
            k_db: db(&self.k_mag),
            predicted: self.prediction(ch, std),
        }
    }

    /// The summary's `identification.forcing_design`.
    pub(crate) fn summary(&self, ch: &Chain, std: f64) -> ForcingSummary {
        ForcingSummary {
            method: "snr",
            range_db: ch.s.refine_shape_range_db,
            std,
            points: self.shape.len(),
            predicted: self.prediction(ch, std),
        }
    }

    /// What the design predicts at `std`, as both JSON outputs give it.
    fn prediction(&self, ch: &Chain, std: f64) -> Predicted {
        let (frac, cy, cu) = self.predicted(ch, std);
        Predicted {
            note: "against the sensor noise alone: an upper bound where the flow's own disturbances add",
            well_measured_fraction: frac,
            median_coherence_uw_y: cy,
            median_coherence_uw_u: cu,
        }
    }

    pub(crate) fn markdown(&self, ch: &Chain, std: f64) -> String {
        let (frac, cy, cu) = self.predicted(ch, std);
        format!(
            "Forcing designed from {} and {} (refine_forcing = \"snr\"): PSD proportional to \
             max(1/|G|^2, |K|^2) over forcing_band, clipped {} dB above its least value, {} \
             points ({}). Against the sensor noise alone it predicts {:.0}% \
             of the Fig. 5 bins well measured (median coherence uw-y {:.2}, uw-u {:.2}).",
            self.model,
            self.regulator,
            ch.s.refine_shape_range_db,
            self.shape.len(),
            ch.files.forcing_design(),
            100.0 * frac,
            cy,
            cu
        )
    }
}

#[cfg(test)]
mod tests {
    use super::least_outside;

    #[test]
    fn outside_the_band_the_psd_takes_its_least_value() {
        let mut psd = vec![1.0, 0.5, 0.1, 0.8, 1.0];
        let f = [0.1, 0.2, 0.3, 0.4, 0.5];
        // St = 10 f: the band St 2-4 keeps f 0.2-0.4.
        least_outside(&mut psd, &f, 10.0, [2.0, 4.0]);
        assert_eq!(psd, vec![0.1, 0.5, 0.1, 0.8, 0.1]);
    }
}
