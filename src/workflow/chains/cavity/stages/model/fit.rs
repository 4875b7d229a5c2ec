//! Stage 4's fit: the forcing records and their held-out twins, OCID/OKID
//! and ERA at each observer order tried, the model files, the band-limited
//! truncation and the Fig. 5 figures.

use super::super::super::cases::Shape;
use super::super::super::runs::{Run, Start};
use super::super::super::{Chain, Pass, SmallModel};
use super::super::identification_md::identification_md;
use super::super::results::{
    BandLimited, FitVsSpectral, Identification, IdentificationEntry, OrderTried, Pole, keyed,
};
use crate::plot::{Curve, bars_log, bode};
use crate::workflow::chains::StageResult;
use crate::workflow::pipelines::fit::{Estimate, FitBand, estimate, figures, peaks_kept};
use crate::workflow::pipelines::identify::{self, Identified, IdentifySpec, identify};
use crate::workflow::pipelines::record::sensor_rows;
use crate::workflow::pipelines::response::{bode_curves, log_freqs, siso, unwrap_deg};
use anyhow::Result;
use cavity_control::controllers::ControlConfig;
use cavity_control::era::{EraResult, Order};
use cavity_control::reduce::band_limited_truncation;
use cavity_control::{StateSpace, TimeSeries};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The identification of one of the chain's records: the sensor (output
/// column 0) from `skip_t` on, observer order `p`, the chain's number of
/// Markov parameters and OCID route, ERA at `order` states with the case's
/// sample_dt.
pub(crate) fn id_spec(
    ch: &Chain,
    source: &str,
    skip_t: f64,
    p: usize,
    order: usize,
) -> IdentifySpec {
    IdentifySpec {
        observer_order: Some(p),
        n_markov: Some(ch.s.n_markov),
        closed_loop: ch.s.ocid.closed_loop(),
        skip: skip_t,
        outputs: Some(vec![0]),
        dt: Some(ch.sample_dt),
        ..IdentifySpec::new(Order::Fixed(order), source)
    }
}

/// The band, resolution and coherence threshold of the Fig. 5 figures.
fn fit_band(ch: &Chain) -> FitBand {
    FitBand {
        lo: ch.s.fit_st_band[0],
        hi: ch.s.fit_st_band[1],
        resolution: ch.s.fit_st_resolution,
        scale: ch.st(ch.design_mach),
        min_coherence: ch.s.fit_min_coherence,
    }
}

/// A forcing record at the design point in the loop `control`, forcing
/// std `std` and seed `seed` over `t`.
fn forcing_run(
    ch: &Chain,
    name: &str,
    control: &ControlConfig,
    (std, seed): (f64, u64),
    t: f64,
    start: Start,
    shape: Shape,
) -> Run {
    let control = ControlConfig {
        forcing: Some(ch.forcing(&[(std, seed)], t, shape)),
        ..control.clone()
    };
    Run {
        name: name.into(),
        case: ch.case_for(ch.design_mach, t, Some(control)),
        start,
    }
}

/// The fit at one observer order and both its ERA models.
struct Fit {
    id: Identified,
    models: BTreeMap<usize, EraResult>,
}

fn fit_order(ch: &Chain, rec: &Records, p: usize) -> Result<Fit> {
    let [big, small] = ch.s.orders;
    let id = identify(rec.record, &id_spec(ch, rec.source, rec.skip_t, p, big))?;
    let mut models = BTreeMap::new();
    models.insert(small, id.at_order(Order::Fixed(small))?);
    models.insert(big, id.model.clone());
    Ok(Fit { id, models })
}

fn labelled(f: &Fit) -> Vec<(String, &StateSpace)> {
    f.models
        .iter()
        .rev()
        .map(|(n, r)| (format!("{n}"), &r.sys))
        .collect()
}

/// A forcing record and its held-out twin: both `t` long in the loop
/// `control` at forcing std `std`, read from `skip_t` on.
pub(super) struct RecordPair<'a> {
    pub(super) control: &'a ControlConfig,
    pub(super) std: f64,
    pub(super) t: f64,
    pub(super) skip_t: f64,
    /// The runs' names: (identification record, held-out record).
    pub(super) names: (&'a str, &'a str),
    /// The linearity run the identification record continues.
    pub(super) first: PathBuf,
    /// The stabilized state the held-out record starts from (none: no
    /// held-out record; nor without a `validation_seed`).
    pub(super) held: Option<PathBuf>,
    pub(super) shape: Shape<'a>,
}

impl RecordPair<'_> {
    /// Runs both records and reads them: the first whole, and the sensor
    /// of each from `skip_t` on.
    pub(super) fn run(
        self,
        ch: &Chain,
        dir: &Path,
    ) -> Result<(TimeSeries, TimeSeries, Option<TimeSeries>)> {
        let (std, t, shape) = (self.std, self.t, self.shape);
        let mut runs = vec![forcing_run(
            ch,
            self.names.0,
            self.control,
            (std, 21),
            t,
            Start::Continue(self.first),
            shape,
        )];
        let held = self.held.filter(|_| ch.s.validation_seed != 0);
        if let Some(from) = &held {
            runs.push(forcing_run(
                ch,
                self.names.1,
                self.control,
                (std, ch.s.validation_seed),
                t,
                Start::Initial(from.clone()),
                shape,
            ));
        }
        ch.run_all(dir, runs)?;
        let skip = ch.samples(self.skip_t);
        let record = ch.record(dir, self.names.0)?;
        let fit = sensor_rows(&record, skip);
        let held = match held {
            Some(_) => Some(sensor_rows(&ch.record(dir, self.names.1)?, skip)),
            None => None,
        };
        Ok((record, fit, held))
    }
}

/// The records a model is identified from and judged on.
pub(crate) struct Records<'a> {
    /// The identification record whole (identify selects its part).
    pub(crate) record: &'a TimeSeries,
    /// Its sensor from `skip_t` on: the part identified, for the estimates.
    pub(crate) fit: &'a TimeSeries,
    pub(crate) held: Option<&'a TimeSeries>,
    pub(crate) source: &'a str,
    pub(crate) held_source: &'a str,
    pub(crate) record_t: f64,
    pub(crate) skip_t: f64,
    pub(crate) std: f64,
    pub(crate) loop_name: &'a str,
}

/// An identification's summary entry, markdown and files: a stage result
/// once it has its key.
pub(super) struct IdentifiedRecords {
    pub(super) entry: IdentificationEntry,
    pub(super) markdown: String,
    pub(super) files: Vec<String>,
}

impl IdentifiedRecords {
    /// The stage result with the entry under `key`.
    pub(super) fn into_result(self, key: &str) -> Result<StageResult> {
        Ok(StageResult {
            summary: keyed(key, self.entry)?,
            markdown: self.markdown,
            files: self.files,
        })
    }
}

/// OCID/OKID + ERA on `rec.fit` at each observer order (the one whose
/// large model best matches the held-out estimate kept), the model files
/// of the pass, Fig. 5 and the figures.
pub(super) fn identify_records(
    ch: &Chain,
    dir: &Path,
    rec: &Records,
    candidates: &[usize],
    pass: Pass,
) -> Result<IdentifiedRecords> {
    let band = fit_band(ch);
    let est_id = estimate(rec.fit, &band)?;
    let est_val = rec.held.map(|h| estimate(h, &band)).transpose()?;
    let (chosen, tried) = choose_order(ch, rec, candidates, est_val.as_ref().unwrap_or(&est_id))?;
    let [big, small] = ch.s.orders;
    let models = &chosen.models;
    let band_r = band_model(ch, &models[&big])?;
    // The design reads model-<small>.h5: ERA's, or with small_model = "band"
    // the band-limited one.
    let design_small = if ch.s.small_model == SmallModel::Band {
        &band_r
    } else {
        &models[&small]
    };
    let (mut files, hsv) = write_models(ch, dir, pass, &chosen, design_small, &band_r)?;
    let fitq = fit_vs_spectral(ch, pass, &chosen, &band_r, &est_id, est_val.as_ref())?;
    let validation = est_val
        .as_ref()
        .map(|e| figures(e, &labelled(&chosen)))
        .transpose()?;
    files.push(fig5(ch, dir, pass, &est_id, est_val.as_ref(), models)?);
    files.push(rec.source.into());
    if rec.held.is_some() {
        files.push(rec.held_source.into());
    }
    let id = &chosen.id;
    let identification = Identification {
        orders: [big, small],
        method: id.route.method().into(),
        hankel_singular_values: hsv,
        hinf_bound: [big, small]
            .iter()
            .map(|n| (format!("{n}"), models[n].hinf_bound))
            .collect(),
        record_t: rec.record_t,
        skip_t: rec.skip_t,
        forcing_std: rec.std,
        forcing_band: ch.s.forcing_band,
        forcing_floor: ch.s.forcing_floor,
        observer_order: id.observer_order,
        observer_orders_tried: tried,
        n_markov: ch.s.n_markov,
        relative_residual: id.relative_residual,
        fit_vs_spectral: fitq,
        validation,
        design_model_poles: design_poles(ch, design_small)?,
        // The operating point the fit removed (the sensor's mean).
        y_mean: id.meta.y_mean.as_ref().map_or(f64::NAN, |y| y[0]),
    };
    let md = format!(
        "{}\n\nFiles: {}",
        identification_md(ch, rec, &identification, models),
        files.join(", ")
    );
    Ok(IdentifiedRecords {
        entry: identification.into(),
        markdown: md,
        files,
    })
}

/// The models against the spectral estimates: ERA's (large and small) and
/// the band-limited one `band_r`, on the identification record `est_id`
/// (the band-limited one on the held-out `est_val` too).
fn fit_vs_spectral(
    ch: &Chain,
    pass: Pass,
    chosen: &Fit,
    band_r: &EraResult,
    est_id: &Estimate,
    est_val: Option<&Estimate>,
) -> Result<FitVsSpectral> {
    let [big, small] = ch.s.orders;
    let models = &chosen.models;
    let band = fit_band(ch);
    let band_label = [(format!("{small}-band"), &band_r.sys)];
    Ok(FitVsSpectral {
        figures: figures(est_id, &labelled(chosen))?,
        peaks: peaks_kept(&models[&big].sys, &models[&small].sys, &band, 3)?,
        band_limited: BandLimited {
            figures: figures(est_id, &band_label)?,
            peaks: peaks_kept(&models[&big].sys, &band_r.sys, &band, 3)?,
            band_st: ch.s.band_st,
            file: ch.files.band_model(pass),
            validation: est_val.map(|e| figures(e, &band_label)).transpose()?,
        },
    })
}

/// The observer order: of `candidates`, the one whose large model best
/// matches the estimate `judge` (the held-out record's, else the
/// identification record's); with every candidate tried, as reported.
fn choose_order(
    ch: &Chain,
    rec: &Records,
    candidates: &[usize],
    judge: &Estimate,
) -> Result<(Fit, Vec<OrderTried>)> {
    let [big, _] = ch.s.orders;
    let mut tried = Vec::new();
    let mut best: Option<(f64, Fit)> = None;
    for &p in candidates {
        // A candidate whose Markov recursion or ERA fails is passed over
        // (with more than one to try) and reported.
        let f = match fit_order(ch, rec, p) {
            Ok(f) => f,
            Err(e) if candidates.len() > 1 => {
                tried.push(OrderTried::Failed {
                    observer_order: p,
                    error: format!("{e:#}"),
                });
                continue;
            }
            Err(e) => return Err(e),
        };
        let err = figures(judge, &labelled(&f))?.magnitude_error(&format!("{big}"));
        tried.push(OrderTried::Fitted {
            observer_order: p,
            median_magnitude_error: err,
            relative_residual: f.id.relative_residual,
        });
        if best.as_ref().is_none_or(|(e, _)| err < *e) {
            best = Some((err, f));
        }
    }
    match best {
        Some((_, chosen)) => Ok((chosen, tried)),
        None => anyhow::bail!(
            "no observer order gave a model: {}",
            serde_json::to_string(&tried)?
        ),
    }
}

/// Beside ERA's small model: the large one `large` reduced to as many
/// states by balancing on the gramians of the band `band_st` only
/// (reduce::band_limited_truncation), which keeps the band's modes where
/// ERA's full-band balancing keeps the strongest anywhere. Reported; the
/// design uses it with `small_model = "band"`.
fn band_model(ch: &Chain, large: &EraResult) -> Result<EraResult> {
    let st = ch.st(ch.design_mach);
    let [_, small] = ch.s.orders;
    let (sys, sv) = band_limited_truncation(
        &large.sys,
        ch.s.band_st[0] / st,
        ch.s.band_st[1] / st,
        small,
    )?;
    Ok(EraResult {
        sys,
        hinf_bound: f64::NAN,
        rank: sv.iter().filter(|&&v| v > 1e-14 * sv[0]).count(),
        hankel_singular_values: sv,
    })
}

/// Writes the pass's model files (the large model, the design's small one
/// and the band-limited one) and the Hankel singular values' plot; the
/// files written, and the singular values shown.
fn write_models(
    ch: &Chain,
    dir: &Path,
    pass: Pass,
    chosen: &Fit,
    design_small: &EraResult,
    band_r: &EraResult,
) -> Result<(Vec<String>, Vec<f64>)> {
    let [big, small] = ch.s.orders;
    let models = &chosen.models;
    let write = |name: &str, r: &EraResult| -> Result<()> {
        chosen.id.file_of(r).write(dir.join(name))?;
        Ok(())
    };
    let mut files = Vec::new();
    for (n, r) in [(big, &models[&big]), (small, design_small)] {
        let name = ch.files.model(pass, n);
        write(&name, r)?;
        files.push(name);
    }
    // ERA's Hankel singular values: all of H(0)'s, the same at both orders.
    let hsv = models[&small].hankel_singular_values.to_vec();
    let shown = hsv.len().min(2 * big).min(300);
    let hsv_png = ch.files.pass_png(pass, "hankel_singular_values");
    bars_log(
        &dir.join(&hsv_png),
        &format!(
            "Hankel singular values; H-inf bound {:.2e} at {big}, {:.2e} at {small} states",
            models[&big].hinf_bound, models[&small].hinf_bound
        ),
        &hsv[..shown],
    )?;
    files.push(hsv_png);
    let band_name = ch.files.band_model(pass);
    write(&band_name, band_r)?;
    files.push(band_name);
    Ok((files, hsv[..shown].to_vec()))
}

/// The design model's poles as St and growth rate.
fn design_poles(ch: &Chain, design_small: &EraResult) -> Result<Vec<Pole>> {
    let st = ch.st(ch.design_mach);
    Ok(identify::continuous_poles(&design_small.sys, ch.sample_dt)?
        .into_iter()
        .map(|(f, g)| Pole {
            st: f * st,
            growth_rate: g,
        })
        .collect())
}

/// Fig. 5: the models against the spectral estimate of the identification
/// record (and the held-out one), at the figures' resolution, over the
/// plot band `fit_band`.
fn fig5(
    ch: &Chain,
    dir: &Path,
    pass: Pass,
    est_id: &Estimate,
    est_val: Option<&Estimate>,
    models: &BTreeMap<usize, EraResult>,
) -> Result<String> {
    let m = ch.design_mach;
    let st = ch.st(m);
    let [big, _] = ch.s.orders;
    let fine = log_freqs(ch.s.fit_band[0], ch.s.fit_band[1], 400);
    let fine_st: Vec<f64> = fine.iter().map(|f| f * st).collect();
    let mut mags = Vec::new();
    let mut phases = Vec::new();
    for (label, e) in [
        ("identification record", Some(est_id)),
        ("held-out record", est_val),
    ] {
        let Some(e) = e else { continue };
        let idx: Vec<usize> = (1..e.tf.freq.len())
            .filter(|&i| e.tf.freq[i] >= ch.s.fit_band[0] && e.tf.freq[i] <= ch.s.fit_band[1])
            .collect();
        let fst: Vec<f64> = idx.iter().map(|&i| e.tf.freq[i] * st).collect();
        let h: Vec<_> = idx.iter().map(|&i| e.tf.h[i]).collect();
        mags.push(Curve::new(
            format!("spectral estimate, {label}"),
            fst.clone(),
            h.iter().map(|v| 20.0 * v.norm().log10()).collect(),
        ));
        // The estimate's phase, noisy where the coherence is low, unwraps
        // onto other branches than the model's: put each point on the large
        // model's branch nearest to it (whole turns only).
        let model_ph = unwrap_deg(&siso(
            &models[&big].sys,
            &idx.iter().map(|&i| e.tf.freq[i]).collect::<Vec<_>>(),
        )?);
        let ph: Vec<f64> = h
            .iter()
            .zip(&model_ph)
            .map(|(v, g)| {
                let p = v.arg().to_degrees();
                p + ((g - p) / 360.0).round() * 360.0
            })
            .collect();
        phases.push(Curve::new(format!("spectral estimate, {label}"), fst, ph));
    }
    for (n, r) in models.iter().rev() {
        let (mc, pc) = bode_curves(format!("{n}-state model"), &fine_st, &siso(&r.sys, &fine)?);
        mags.push(mc);
        phases.push(pc);
    }
    let name = ch.files.pass_png(pass, "model_vs_spectral");
    bode(
        &dir.join(&name),
        &format!(
            "Fig. 5: models against the spectral estimate (u -> p, M = {m}, St resolution {})",
            ch.s.fit_st_resolution
        ),
        "St = f L / U",
        &mags,
        &phases,
    )?;
    Ok(name)
}
