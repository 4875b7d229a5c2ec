//! Stages 4-5: identification (OCID/OKID + ERA, Fig. 5) and the LQG
//! design with the actuator (Fig. 6).

use super::super::cases::Shape;
use super::super::runs::{Run, Start};
use super::super::{
    Chain, Pass, RefineForcing, SmallModel, forcing_std, lqg_options, run_names, stabilized_start,
};
use super::forcing_design::{SnrDesign, snr_shape};
use super::identification_md::identification_md;
use super::open::{LinForcing, LinearityCheck, linearity_runs};
use super::open::LinearitySummary;
use super::results::{
    BandLimited, FitVsSpectral, Identification, IdentificationEntry, OrderTried, PilotRegulator,
    Pole, keyed, nothing, sorted_pretty,
};
use crate::plot::{Curve, bars_log, bode};
use crate::workflow::chains::StageResult;
use crate::workflow::pipelines::design::{self as pdesign, bode_data, stability_margin};
use crate::workflow::pipelines::fit::{Estimate, FitBand, estimate, figures, peaks_kept};
use crate::workflow::pipelines::identify::{self, Identified, IdentifySpec, identify};
use crate::workflow::pipelines::record::sensor_rows;
use crate::workflow::pipelines::response::{bode_curves, log_freqs, siso, unwrap_deg};
use anyhow::Result;
use cavity_control::controllers::ControlConfig;
use cavity_control::era::{EraResult, Order};
use cavity_control::h5io::float_text;
use cavity_control::model_io::ModelFile;
use cavity_control::reduce::band_limited_truncation;
use cavity_control::{StateSpace, TimeSeries};
use serde::Serialize;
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
struct RecordPair<'a> {
    control: &'a ControlConfig,
    std: f64,
    t: f64,
    skip_t: f64,
    /// The runs' names: (identification record, held-out record).
    names: (&'a str, &'a str),
    /// The linearity run the identification record continues.
    first: PathBuf,
    /// The stabilized state the held-out record starts from (none: no
    /// held-out record; nor without a `validation_seed`).
    held: Option<PathBuf>,
    shape: Shape<'a>,
}

impl RecordPair<'_> {
    /// Runs both records and reads them: the first whole, and the sensor
    /// of each from `skip_t` on.
    fn run(self, ch: &Chain, dir: &Path) -> Result<(TimeSeries, TimeSeries, Option<TimeSeries>)> {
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

/// Designs the LQG on `model` (in DIR) with the chain's options and writes
/// it to `out`: stage 5's regulator and the pilot.
fn design_file(
    ch: &Chain,
    dir: &Path,
    model: &str,
    out: &str,
) -> Result<(ModelFile, pdesign::Designed)> {
    let file = ModelFile::read(dir.join(model))?;
    let opt = lqg_options(ch);
    let designed = pdesign::design(&file.sys, &opt, || format!("LQG on {model}"))?;
    pdesign::controller_file(&designed.lqg, &opt, model.to_string(), &file).write(dir.join(out))?;
    Ok((file, designed))
}

/// Stage 4: identification in the stabilizer's loop. With `refine` its
/// models are the pilot's (`pilot-model-*.h5`, summary key
/// `pilot_identification`), and the pilot regulator is designed on the
/// small one for stage 5.
pub(crate) fn identification(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let std = forcing_std(ch, dir)?;
    let control = ch.forcing_control(dir)?;
    let first = run_names::linearity("lin", std, "u1");
    let held_from = if ch.s.refine {
        None
    } else {
        Some(stabilized_start(ch, dir)?)
    };
    let (record, fit, held) = RecordPair {
        control: &control,
        std,
        t: ch.s.id_t,
        skip_t: ch.s.id_skip,
        names: ("identification", "validation"),
        first: ch.checkpoint(dir, &first)?,
        held: held_from,
        shape: Shape::Bands,
    }
    .run(ch, dir)?;
    let records = Records {
        record: &record,
        fit: &fit,
        held: held.as_ref(),
        source: "runs/identification/probes.h5",
        held_source: "runs/validation/probes.h5",
        record_t: ch.s.id_t,
        skip_t: ch.s.id_skip,
        std,
        loop_name: "the stabilizer's",
    };
    if !ch.s.refine {
        return identify_records(ch, dir, &records, &observer_orders(ch), Pass::Final)?
            .into_result("identification");
    }
    let mut r = identify_records(ch, dir, &records, &[ch.s.observer_order], Pass::Pilot)?;
    // The pilot regulator, designed as stage 5 designs the final one.
    let pilot_model = ch.files.design_model(Pass::Pilot);
    let (_, designed) = design_file(ch, dir, &pilot_model, &ch.files.lqg(Pass::Pilot))?;
    r.entry.pilot_regulator = Some(PilotRegulator {
        file: ch.files.lqg(Pass::Pilot),
        closed_loop_spectral_radius: designed.radius,
    });
    r.markdown.push_str(&format!(
        "\n\nThe pilot regulator {} (LQG on {pilot_model}, the options of stage \
         `design`; closed-loop spectral radius {:.6}) holds the loop of stage `reidentification`.",
        ch.files.lqg(Pass::Pilot),
        designed.radius
    ));
    r.files.push(ch.files.lqg(Pass::Pilot));
    r.into_result("pilot_identification")
}

/// The observer orders to try.
fn observer_orders(ch: &Chain) -> Vec<usize> {
    if ch.s.observer_orders.is_empty() {
        vec![ch.s.observer_order]
    } else {
        ch.s.observer_orders.clone()
    }
}

/// Stage 5 (refine = true): the identification again, in the loop of the
/// pilot regulator: a linearity check there, then the record (the first
/// linearity run continued to `refine_t`) and a held-out one.
pub(crate) fn reidentification(ch: &Chain, dir: &Path) -> Result<StageResult> {
    if !ch.s.refine {
        return Ok(StageResult {
            summary: nothing(),
            markdown: "Not asked for (refine = false): the models of stage `identification` are the final ones."
                .into(),
            files: Vec::new(),
        });
    }
    let control = ch.regulator_control(dir, &ch.files.lqg(Pass::Pilot))?;
    let from = stabilized_start(ch, dir)?;
    let design = match ch.s.refine_forcing {
        RefineForcing::Snr => Some(snr_shape(ch, dir, &ch.files.lqg(Pass::Pilot))?),
        RefineForcing::Bands => None,
    };
    let shape = design
        .as_ref()
        .map_or(Shape::Bands, |d| Shape::Table(&d.shape));
    let start_std = ch.s.refine_forcing_std.unwrap_or(ch.s.forcing_std);
    let lc = linearity_runs(
        ch,
        dir,
        &control,
        &from,
        "rlin",
        true,
        LinForcing {
            start_std,
            shape,
            window: ch.s.refine_t,
        },
    )?;
    let std = lc.std;
    // Written before the records, so a record that fails to identify still
    // leaves its forcing's design to look at.
    if let Some(d) = &design {
        std::fs::write(
            dir.join(ch.files.forcing_design()),
            sorted_pretty(&d.file(ch, std))?,
        )?;
    }
    let (record, fit, held) = RecordPair {
        control: &control,
        std,
        t: ch.s.refine_t,
        skip_t: ch.s.refine_skip,
        names: ("reidentification", "revalidation"),
        first: ch.checkpoint(dir, &run_names::linearity("rlin", std, "u1"))?,
        held: Some(from),
        shape,
    }
    .run(ch, dir)?;
    let records = Records {
        record: &record,
        fit: &fit,
        held: held.as_ref(),
        source: "runs/reidentification/probes.h5",
        held_source: "runs/revalidation/probes.h5",
        record_t: ch.s.refine_t,
        skip_t: ch.s.refine_skip,
        std,
        loop_name: "the pilot regulator's",
    };
    let r = identify_records(ch, dir, &records, &observer_orders(ch), Pass::Final)?;
    refined(ch, r, design.as_ref(), &lc).into_result("identification")
}

/// Stage 5's result: the identification's, with the pilot regulator's
/// loop, the forcing design and the linearity check added.
fn refined(
    ch: &Chain,
    mut r: IdentifiedRecords,
    design: Option<&SnrDesign>,
    lc: &LinearityCheck,
) -> IdentifiedRecords {
    let std = lc.std;
    let pilot = Some("pilot regulator");
    r.entry.loop_name = pilot;
    if let Some(d) = design {
        r.entry.forcing_design = Some(d.summary(ch, std));
        r.files.push(ch.files.forcing_design());
    }
    r.entry.linearity = Some(LinearitySummary {
        loop_name: pilot,
        ..lc.summary(ch)
    });
    r.markdown = format!(
        "In the loop of the pilot regulator {} (no actuator model, on from the stabilized \
         state): {}linearity over {} time units at forcing std {:e}, additivity error {:.2e}, \
         homogeneity error {:.2e} (tolerance {}).\n\n{}",
        ch.files.lqg(Pass::Pilot),
        design.map_or(String::new(), |d| format!("{} ", d.markdown(ch, std))),
        ch.s.lin_t,
        std,
        lc.lin.additivity_err,
        lc.lin.homogeneity_err,
        ch.s.lin_tol,
        r.markdown
    );
    r
}

/// The records a model is identified from and judged on.
pub(super) struct Records<'a> {
    /// The identification record whole (identify selects its part).
    pub(super) record: &'a TimeSeries,
    /// Its sensor from `skip_t` on: the part identified, for the estimates.
    pub(super) fit: &'a TimeSeries,
    pub(super) held: Option<&'a TimeSeries>,
    pub(super) source: &'a str,
    pub(super) held_source: &'a str,
    pub(super) record_t: f64,
    pub(super) skip_t: f64,
    pub(super) std: f64,
    pub(super) loop_name: &'a str,
}

/// An identification's summary entry, markdown and files: a stage result
/// once it has its key.
struct IdentifiedRecords {
    entry: IdentificationEntry,
    markdown: String,
    files: Vec<String>,
}

impl IdentifiedRecords {
    /// The stage result with the entry under `key`.
    fn into_result(self, key: &str) -> Result<StageResult> {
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
fn identify_records(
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

/// A model's operating point as the summary prints it ("0" for none).
fn operating_point_text(y_mean: Option<&[f64]>) -> String {
    y_mean.map_or("0".into(), |y| {
        y.iter()
            .map(|v| float_text(*v))
            .collect::<Vec<_>>()
            .join(",")
    })
}

/// summary.json's `design`: the LQG's margins, options and file. A margin
/// is null where it is infinite (nothing to cross): JSON has no infinity.
#[derive(Debug, Clone, Serialize)]
struct DesignSummary {
    gain_margin_db: Option<f64>,
    upper_gain_margin_db: Option<f64>,
    lower_gain_margin_db: Option<f64>,
    phase_margin_deg: Option<f64>,
    phase_margin_st: Option<f64>,
    closed_loop_spectral_radius: f64,
    stability_margin_b: f64,
    qu: f64,
    noise_var: f64,
    process_var: f64,
    actuator: ActuatorSummary,
    controller_states: usize,
    controller_file: String,
}

/// The actuator L(s) of the design plant.
#[derive(Debug, Clone, Serialize)]
struct ActuatorSummary {
    omega: f64,
    zeta: f64,
    gain: f64,
}

/// `x` where it is finite (a margin with nothing to cross is infinite).
fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

pub(crate) fn design(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let n = ch.s.orders[1];
    let opt = lqg_options(ch);
    let (model, designed) = design_file(
        ch,
        dir,
        &ch.files.design_model(Pass::Final),
        &ch.files.lqg(Pass::Final),
    )?;
    let radius = designed.radius;
    let mg = designed.siso_margins()?;
    let d = &designed.lqg;
    let b = stability_margin(&d.plant, &d.controller)?;
    let st = ch.st(ch.design_mach);
    let f = log_freqs(0.01, 0.5 / ch.sample_dt * 0.999, 600);
    let fst: Vec<f64> = f.iter().map(|v| v * st).collect();
    let mut mags = Vec::new();
    let mut phases = Vec::new();
    for (label, g) in [
        "C (regulator)",
        "LP (actuator and plant model)",
        "CLP (loop gain)",
    ]
    .into_iter()
    .zip(bode_data(d, &f)?)
    {
        let (m, p) = bode_curves(label, &fst, &g);
        mags.push(m);
        phases.push(p);
    }
    bode(
        &dir.join("lqg_bode.png"),
        &format!("Fig. 6: LQG regulator C, plant LP and loop gain CLP ({n} states)"),
        "St = f L / U",
        &mags,
        &phases,
    )?;
    let [wn, zeta, k] = ch.s.actuator;
    let summary = DesignSummary {
        gain_margin_db: finite(mg.gain_margin_db),
        upper_gain_margin_db: finite(mg.upper_gain_margin_db),
        lower_gain_margin_db: finite(mg.lower_gain_margin_db),
        phase_margin_deg: finite(mg.phase_margin_deg),
        phase_margin_st: mg.phase_margin_hz.map(|f| f * st),
        closed_loop_spectral_radius: radius,
        stability_margin_b: b,
        qu: opt.qu,
        noise_var: opt.noise_var,
        process_var: opt.process_var,
        actuator: ActuatorSummary {
            omega: wn,
            zeta,
            gain: k,
        },
        controller_states: d.controller.n_states(),
        controller_file: ch.files.lqg(Pass::Final),
    };
    Ok(StageResult {
        summary: keyed("design", summary)?,
        markdown: format!(
            "{n}-state model with the actuator L(s) (omega {wn}, zeta {zeta}, gain {k}): LQG \
             with Qx = C^T C, qu = {:e}, sensor noise variance {:e}, input process noise \
             variance {:e}: a {}-state regulator; closed-loop spectral radius {radius:.6}; gain \
             margin {:.2} dB (down {:.2} dB, up {:.2} dB), phase margin {:.1} deg{}; generalized \
             stability margin b = {b:.3}. The regulator subtracts the identified operating point \
             (sensor mean {}) from the sensor.\n\nFiles: {}, lqg_bode.png",
            opt.qu,
            opt.noise_var,
            opt.process_var,
            d.controller.n_states(),
            mg.gain_margin_db,
            mg.lower_gain_margin_db,
            mg.upper_gain_margin_db,
            mg.phase_margin_deg,
            mg.phase_margin_hz
                .map_or(String::new(), |f| format!(" at St {:.3}", f * st)),
            operating_point_text(model.meta.y_mean.as_deref()),
            ch.files.lqg(Pass::Final),
        ),
        files: vec![ch.files.lqg(Pass::Final), "lqg_bode.png".into()],
    })
}
