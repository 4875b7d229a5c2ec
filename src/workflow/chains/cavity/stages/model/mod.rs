//! Stages 4-5: identification (OCID/OKID + ERA, Fig. 5) and the LQG
//! design with the actuator (Fig. 6).

mod fit;

pub(crate) use fit::{Records, id_spec};

use super::super::cases::Shape;
use super::super::{
    Chain, Pass, RefineForcing, forcing_std, lqg_options, run_names, stabilized_start,
};
use super::forcing_design::{SnrDesign, snr_shape};
use super::open::LinearitySummary;
use super::open::{LinForcing, LinearityCheck, linearity_runs};
use super::results::{PilotRegulator, keyed, nothing, sorted_pretty};
use crate::plot::bode;
use crate::workflow::chains::StageResult;
use crate::workflow::pipelines::design::{self as pdesign, bode_data, finite, stability_margin};
use crate::workflow::pipelines::response::{bode_curves, log_freqs};
use anyhow::Result;
use cavity_control::h5io::float_text;
use cavity_control::lqg::Lqg;
use cavity_control::model_io::ModelFile;
use fit::{IdentifiedRecords, RecordPair, identify_records};
use serde::Serialize;
use std::path::Path;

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

/// Fig. 6 (lqg_bode.png): the regulator C, the plant LP and the loop gain.
fn lqg_bode(ch: &Chain, dir: &Path, d: &Lqg) -> Result<()> {
    let n = ch.s.orders[1];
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
    Ok(())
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
    lqg_bode(ch, dir, d)?;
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
