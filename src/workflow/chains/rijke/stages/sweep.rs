//! Stages 8-9: the length sweep (LQG against phase shift) and the nu-gap
//! from each length's identified model to the design model.

use super::super::outcome::{Outcome, outcome};
use super::super::{Chain, controller_of, forcing_std, id_spec, three_lengths};
use crate::plot::{Curve, lines};
use crate::workflow::chains::StageResult;
use crate::workflow::pipelines::design::stability_margin;
use crate::workflow::pipelines::identify::{IdentifySpec, identify};
use crate::workflow::pipelines::response::max_chordal_in_band;
use anyhow::Result;
use cavity_control::StateSpace;
use cavity_control::controllers::{Forcing, LtiController, PhaseShift};
use cavity_control::model_io::ModelFile;
use cavity_control::nugap;
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// One sweep length: LQG (design order), LQG (small order), phase shift, long-delay phase shift.
type SweepPoint = (f64, Outcome, Outcome, Outcome, Outcome);

/// Stage 8.
pub(crate) fn length_sweep(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let k8 = controller_of(dir, ch.s.orders[1])?;
    let k2 = controller_of(dir, ch.s.small_order)?;
    let points: Vec<SweepPoint> =
        ch.s.sweep_mm
            .par_iter()
            .map(|&l| sweep_point(ch, &k8, &k2, l))
            .collect::<Vec<Result<SweepPoint>>>()
            .into_iter()
            .collect::<Result<_>>()?;
    let rows: Vec<SweepRow> = points.iter().map(sweep_row).collect();
    let md = sweep_markdown(ch, &points);
    sweep_plot(ch, dir, &points)?;
    Ok(StageResult {
        summary: serde_json::to_value(SweepSummary { length_sweep: rows })?,
        markdown: md,
        files: vec!["length_sweep.png".into()],
    })
}

/// The four regulators switched on at the limit cycle of the tube at `l` mm.
fn sweep_point(ch: &Chain, k8: &StateSpace, k2: &StateSpace, l: f64) -> Result<SweepPoint> {
    let p0 = ch.settled(l)?;
    let o8 = outcome(
        ch,
        &ch.switch_on(&mut p0.clone(), LtiController::new(k8.clone()))?,
    );
    let o2 = outcome(
        ch,
        &ch.switch_on(&mut p0.clone(), LtiController::new(k2.clone()))?,
    );
    let ops = outcome(ch, &ch.switch_on(&mut p0.clone(), ch.phase_shift()?)?);
    let long = PhaseShift::new(ch.s.ps_gain_v_per_pa, ch.s.ps_long_delay_samples)?;
    let olong = outcome(ch, &ch.switch_on(&mut p0.clone(), long)?);
    Ok((l, o8, o2, ops, olong))
}

/// Stage 8's summary (stage 9 adds a `nu_gap` column to `length_sweep`).
#[derive(Serialize)]
struct SweepSummary {
    length_sweep: Vec<SweepRow>,
}

/// The four regulators at one sweep length.
#[derive(Serialize)]
struct SweepRow {
    length_mm: f64,
    lqg_stable: bool,
    phase_shift_stable: bool,
    lqg_small_order_stable: bool,
    lqg_rms_reduction_db: f64,
    lqg_small_order_rms_reduction_db: f64,
    phase_shift_rms_reduction_db: f64,
    phase_shift_long_delay_stable: bool,
    phase_shift_long_delay_rms_reduction_db: f64,
    lqg_time_to_noise: Option<f64>,
}

fn sweep_row((l, o8, o2, ops, olong): &SweepPoint) -> SweepRow {
    SweepRow {
        length_mm: *l,
        lqg_stable: o8.stable,
        phase_shift_stable: ops.stable,
        lqg_small_order_stable: o2.stable,
        lqg_rms_reduction_db: o8.rms_reduction_db,
        lqg_small_order_rms_reduction_db: o2.rms_reduction_db,
        phase_shift_rms_reduction_db: ops.rms_reduction_db,
        phase_shift_long_delay_stable: olong.stable,
        phase_shift_long_delay_rms_reduction_db: olong.rms_reduction_db,
        lqg_time_to_noise: o8.time_to_noise,
    }
}

/// The sweep's table and, per regulator, the lengths it stabilizes.
fn sweep_markdown(ch: &Chain, points: &[SweepPoint]) -> String {
    let mut md = format!(
        "| length (mm) | LQG ({}) stable | reduction (dB) | LQG ({}) stable | reduction (dB) | phase shift ({} samples) stable | reduction (dB) | phase shift ({} samples) stable | reduction (dB) |\n|---|---|---|---|---|---|---|---|---|\n",
        ch.s.orders[1], ch.s.small_order, ch.s.ps_delay_samples, ch.s.ps_long_delay_samples
    );
    for (l, o8, o2, ops, olong) in points {
        md.push_str(&format!(
            "| {l:.0} | {} | {:.1} | {} | {:.1} | {} | {:.1} | {} | {:.1} |\n",
            o8.stable,
            o8.rms_reduction_db,
            o2.stable,
            o2.rms_reduction_db,
            ops.stable,
            ops.rms_reduction_db,
            olong.stable,
            olong.rms_reduction_db
        ));
    }
    // The lengths at which the regulator `of` a point is stable.
    let range = |of: fn(&SweepPoint) -> &Outcome| -> String {
        let st: Vec<String> = points
            .iter()
            .filter(|p| of(p).stable)
            .map(|p| format!("{:.0}", p.0))
            .collect();
        if st.is_empty() {
            "none".into()
        } else {
            st.join(", ")
        }
    };
    md.push_str(&format!(
        "\nStable (rms at least 20 dB below the limit cycle and the last 0.1 s at most 2x the 0.1 s before): LQG {} states at {} mm; \
         LQG {} states at {} mm; phase shift ({} samples) at {} mm; phase shift ({} samples) at {} mm.\n\nFiles: length_sweep.png",
        ch.s.orders[1], range(|p| &p.1), ch.s.small_order, range(|p| &p.2), ch.s.ps_delay_samples, range(|p| &p.3),
        ch.s.ps_long_delay_samples, range(|p| &p.4)
    ));
    md
}

fn sweep_plot(ch: &Chain, dir: &Path, points: &[SweepPoint]) -> Result<()> {
    let ls: Vec<f64> = ch.s.sweep_mm.clone();
    let reduction = |of: fn(&SweepPoint) -> &Outcome| -> Vec<f64> {
        points.iter().map(|p| of(p).rms_reduction_db).collect()
    };
    lines(
        &dir.join("length_sweep.png"),
        &format!(
            "Length sweep: rms reduction from the limit cycle (design at {} mm)",
            ch.design_mm()
        ),
        "tube length (mm)",
        "rms reduction (dB)",
        false,
        false,
        &[
            Curve::new(
                format!("LQG {} states", ch.s.orders[1]),
                ls.clone(),
                reduction(|p| &p.1),
            ),
            Curve::new(
                format!("LQG {} states", ch.s.small_order),
                ls.clone(),
                reduction(|p| &p.2),
            ),
            Curve::new(
                format!("phase shift, delay {} samples", ch.s.ps_delay_samples),
                ls.clone(),
                reduction(|p| &p.3),
            ),
            Curve::new(
                format!("phase shift, delay {} samples", ch.s.ps_long_delay_samples),
                ls.clone(),
                reduction(|p| &p.4),
            ),
            Curve::new(
                "20 dB (stable threshold)",
                vec![ls[0], ls[ls.len() - 1]],
                vec![20.0, 20.0],
            ),
        ],
    )?;
    Ok(())
}

/// The model of the tube at `l` mm identified in the loop of the regulator
/// `k`: on for 0.5 s from the limit cycle, then white forcing of `std` V
/// (seed `seed`) for `nugap_id_s`; OCID + ERA at the design order.
pub(crate) fn identify_at(
    ch: &Chain,
    k: &StateSpace,
    std: f64,
    l: f64,
    seed: u64,
) -> Result<StateSpace> {
    let mut p = ch.settled(l)?;
    let mut c = LtiController::new(k.clone());
    ch.record(&mut p, Some(&mut c), &Forcing::none(1), ch.samples(0.5))?;
    let f = ch.white(std, seed, ch.s.nugap_id_s)?;
    let ts = ch.record(&mut p, Some(&mut c), &f, ch.samples(ch.s.nugap_id_s))?;
    let spec = IdentifySpec {
        n_markov: Some(4 * ch.s.nugap_observer_order),
        ..id_spec(
            ch,
            &format!("{l} mm"),
            ch.s.nugap_observer_order,
            ch.s.orders[1],
        )
    };
    let mut model = identify(&ts, &spec)?.model.sys;
    // The tube has no feedthrough (the voltage held from t_k first shows at
    // t_k+1); OCID's D is noise, and out of band, where both models are
    // small, it alone would set the chordal distance.
    model.d.fill(0.0);
    Ok(model)
}

/// Stage 9's summary: a `nu_gap` column for the tables of stages 6-8, and
/// the per-length detail.
#[derive(Serialize)]
struct NuGapSummary {
    closed_loop: Vec<GapCell>,
    length_sweep: Vec<GapCell>,
    nu_gap: NuGapEntry,
}

/// A length's nu-gap to the reference (None: not identified).
#[derive(Serialize)]
struct GapCell {
    length_mm: f64,
    nu_gap: Option<f64>,
}

#[derive(Serialize)]
struct NuGapEntry {
    stability_margin_b: Option<f64>,
    by_length_mm: BTreeMap<String, LengthGap>,
}

/// Stage 9.
pub(crate) fn nu_gap(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let n = ch.s.orders[1];
    let mut design_model = ModelFile::read(dir.join(format!("model-{n}.h5")))?.sys;
    design_model.d.fill(0.0);
    let k = controller_of(dir, n)?;
    let b = Some(stability_margin(&design_model, &k)?);
    let std = forcing_std(dir)?;
    let results: Vec<Result<(f64, StateSpace)>> =
        ch.s.nugap_mm
            .par_iter()
            .map(|&l| Ok((l, identify_at(ch, &k, std, l, 31)?)))
            .collect();
    let mut models = Vec::new();
    for r in results {
        models.push(r?);
    }
    // The reference for the table: the design length identified the same
    // way (same loop, record and order), so the gap measures the change of
    // the plant and not the change of the identification procedure.
    let same_way = models
        .iter()
        .find(|(l, _)| *l == ch.design_mm())
        .map(|(_, m)| m.clone());
    let reference = same_way.clone().unwrap_or_else(|| design_model.clone());
    let (gaps, detail) = gap_detail(ch, &models, &reference, &design_model)?;
    let gap_at = |l: f64| gaps.get(&format!("{l:.0}")).copied();
    let column = |ls: &[f64]| -> Vec<GapCell> {
        ls.iter()
            .map(|&l| GapCell {
                length_mm: l,
                nu_gap: gap_at(l),
            })
            .collect()
    };
    let (closed, sweep) = (column(&three_lengths(ch)), column(&ch.s.sweep_mm));
    let md = nugap_markdown(ch, std, same_way.is_some(), b, &gaps, &detail);
    let xs: Vec<f64> = ch.s.nugap_mm.clone();
    let ys: Vec<f64> = xs.iter().map(|&l| gap_at(l).unwrap_or(f64::NAN)).collect();
    let mut curves = vec![Curve::new("nu-gap to the design model", xs.clone(), ys)];
    if let Some(b) = b {
        curves.push(Curve::new(
            "stability margin b of the design",
            vec![xs[0], xs[xs.len() - 1]],
            vec![b, b],
        ));
    }
    lines(
        &dir.join("nu_gap.png"),
        "nu-gap from each length's model to the design model",
        "tube length (mm)",
        "nu-gap",
        false,
        false,
        &curves,
    )?;
    Ok(StageResult {
        summary: serde_json::to_value(NuGapSummary {
            closed_loop: closed,
            length_sweep: sweep,
            nu_gap: NuGapEntry {
                stability_margin_b: b,
                by_length_mm: detail,
            },
        })?,
        markdown: md,
        files: vec!["nu_gap.png".into()],
    })
}

/// Per length (key `{l:.0}`): the nu-gap of its model to `reference`, and
/// its detail: also the nu-gap to the design model, and where the chordal
/// distance peaks.
type GapDetail = (BTreeMap<String, f64>, BTreeMap<String, LengthGap>);

/// One length's model against the reference and the design model.
#[derive(Debug, Clone, Copy, Serialize)]
struct LengthGap {
    nu_gap: f64,
    max_chordal: f64,
    at_hz: f64,
    winding_condition: bool,
    unstable_poles: usize,
    nu_gap_to_design_model: f64,
    max_chordal_in_band: f64,
    max_chordal_to_design_model: f64,
}

fn gap_detail(
    ch: &Chain,
    models: &[(f64, StateSpace)],
    reference: &StateSpace,
    design_model: &StateSpace,
) -> Result<GapDetail> {
    let mut gaps = BTreeMap::new();
    let mut detail = BTreeMap::new();
    for (l, m) in models {
        let g = nugap::nu_gap(m, reference)?;
        let gd = nugap::nu_gap(m, design_model)?;
        let inband =
            max_chordal_in_band(m, reference, ch.case.filter_low_hz, ch.case.filter_high_hz)?;
        gaps.insert(format!("{l:.0}"), g.value);
        detail.insert(
            format!("{l:.0}"),
            LengthGap {
                nu_gap: g.value,
                max_chordal: g.max_chordal,
                at_hz: g.at_hz,
                winding_condition: g.winding_condition,
                unstable_poles: g.unstable_poles_p1,
                nu_gap_to_design_model: gd.value,
                max_chordal_in_band: inband,
                max_chordal_to_design_model: gd.max_chordal,
            },
        );
    }
    Ok((gaps, detail))
}

/// How the models were identified, and the table of `detail` in the order
/// of the chain's nu-gap lengths.
fn nugap_markdown(
    ch: &Chain,
    std: f64,
    same_way: bool,
    b: Option<f64>,
    gaps: &BTreeMap<String, f64>,
    detail: &BTreeMap<String, LengthGap>,
) -> String {
    let n = ch.s.orders[1];
    let mut md = format!(
        "Each length identified in closed loop with the {}-mm LQG regulator as the stabilizer \
         ({} s of forcing, std {std} V, observer order {}), ERA at {n} states; nu-gap to the \
         {} mm model identified the same way{}; also to the design model (identified with the \
         phase-shift loop). The design's generalized stability margin b = {}: a plant within \
         nu-gap b of the model is guaranteed stabilized.\n\n| length (mm) | nu-gap | max chordal distance (at Hz) | winding condition | unstable poles | nu-gap to the design model | max chordal distance in the pass band |\n|---|---|---|---|---|---|---|\n",
        ch.design_mm(),
        ch.s.nugap_id_s,
        ch.s.nugap_observer_order,
        ch.design_mm(),
        if same_way {
            ""
        } else {
            " (not in the list: the design model is used)"
        },
        b.map_or("-".into(), |b| format!("{b:.3}"))
    );
    for l in &ch.s.nugap_mm {
        let g = gaps.get(&format!("{l:.0}")).copied().unwrap_or(f64::NAN);
        let d = &detail[&format!("{l:.0}")];
        md.push_str(&format!(
            "| {l:.0} | {g:.3} | {:.3} ({:.0}) | {} | {} | {:.3} | {:.3} |\n",
            d.max_chordal,
            d.at_hz,
            d.winding_condition,
            d.unstable_poles,
            d.nu_gap_to_design_model,
            d.max_chordal_in_band
        ));
    }
    md.push_str("\nFiles: nu_gap.png");
    md
}
