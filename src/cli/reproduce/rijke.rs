//! The paper's Section 5 on the simulated Rijke tube (issue 6), as nine
//! stages of the runner in `mod.rs`. SI units throughout: time in s,
//! y = band-passed microphone pressure in Pa, u = loudspeaker voltage in V,
//! lengths in mm.
//!
//! Choices (the measured reasons are in the README text and summary.md):
//! - Every run that "starts from the limit cycle" first runs the tube open
//!   loop for `settle_s` from the case's initial state; records then start
//!   at that instant (record time 0), and control switches on 0.25 s later.
//! - The loop adds no measurement noise of its own: the plant models its
//!   microphone, sensor noise included, so the recorded y is what the DAQ
//!   and the controller see.
//! - Each length is its own plant: the case with `length_mm` replaced, same
//!   seeds. The regulator is always the one designed at the case's length.
//! - Off-design models (stage 9) are identified in closed loop with that
//!   LQG regulator as the stabilizer: OCID needs only some stabilizing
//!   controller, and the phase-shift controller does not stabilize the
//!   whole range.

use super::{Stage, StageResult};
use anyhow::{Context, Result, bail};
use cavity::plot::{Curve, bars_log, bode, lines};
use cavity_control::closed_loop::{MeasurementNoise, run_loop};
use cavity_control::controller_io::ControllerFile;
use cavity_control::controllers::{
    Controller, Forcing, ForcingComponent, ForcingSpec, LtiController, PhaseShift, SwitchOn,
};
use cavity_control::era::{EraOptions, era};
use cavity_control::linearity;
use cavity_control::lqg::{self, LqgOptions};
use cavity_control::margins;
use cavity_control::model_io::ModelFile;
use cavity_control::nugap::nu_gap;
use cavity_control::okid::{OkidOptions, ocid};
use cavity_control::spectral::{self, WelchOptions};
use cavity_control::{StateSpace, TimeSeries};
use cavity_solver::rijke::{RijkeCase, RijkePlant, linear_modes};
use rayon::prelude::*;
use serde::Serialize;
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::path::Path;

/// The chain's settings (not case keys: they say how the paper's procedure
/// is run, not what the rig is). `--quick` shortens records and the sweep.
#[derive(Debug, Clone, Serialize)]
pub struct Settings {
    pub quick: bool,
    /// Open-loop run from the case's initial state to the limit cycle, s.
    pub settle_s: f64,
    /// Open-loop limit-cycle record (stage 1, and the open-loop spectra), s.
    pub open_s: f64,
    /// Switch-on time within a closed-loop record, s (the paper: 0.25).
    pub t_on_s: f64,
    /// Closed-loop record after switch-on, s.
    pub closed_s: f64,
    /// Hand-tuned phase-shift controller: uf = gain y(t - delay), V/Pa.
    pub ps_gain_v_per_pa: f64,
    /// Its delay, samples (0.2 ms each).
    pub ps_delay_samples: f64,
    /// A second phase-shift controller for the sweep: the same gain and the
    /// same phase at the design frequency, but a delay longer by whole
    /// periods, so its phase changes fast with frequency (length).
    pub ps_long_delay_samples: f64,
    /// Linearity check: first forcing std, V (halved until the check holds).
    pub lin_std_v: f64,
    /// Linearity check record, s.
    pub lin_s: f64,
    /// Both relative errors must be below this for the check to hold.
    pub lin_tol: f64,
    /// Identification record, s.
    pub id_s: f64,
    /// OCID observer order and number of Markov parameters.
    pub observer_order: usize,
    pub n_markov: usize,
    /// ERA orders: the validation model and the design model (the paper: 150, 8).
    pub orders: [usize; 2],
    /// Order of the second, minimal design (Section 5.4: 2 states).
    pub small_order: usize,
    /// LQG weights: J = sum pc^2 + qu Vc^2 (Qx = C^T C).
    pub qu: f64,
    /// Kalman filter: sensor noise variance (Pa^2) and input process noise variance (V^2).
    pub noise_var: f64,
    pub process_var: f64,
    /// Off-design lengths of stages 6-7 (the paper: 750 and 1030 mm).
    pub off_design_mm: Vec<f64>,
    /// Length sweep (stage 8).
    pub sweep_mm: Vec<f64>,
    /// Lengths identified for the nu-gap (stage 9).
    pub nugap_mm: Vec<f64>,
    /// Identification record per nu-gap length, s, and its observer order.
    pub nugap_id_s: f64,
    pub nugap_observer_order: usize,
    /// Welch segment for all spectra, samples.
    pub segment: usize,
}

impl Settings {
    pub fn new(quick: bool) -> Self {
        let sweep: Vec<f64> = if quick {
            vec![750.0, 820.0, 890.0, 960.0, 1030.0]
        } else {
            (0..=28).map(|i| 750.0 + 10.0 * i as f64).collect()
        };
        Settings {
            quick,
            settle_s: 1.0,
            open_s: if quick { 0.6 } else { 1.0 },
            t_on_s: 0.25,
            closed_s: if quick { 0.6 } else { 1.0 },
            // Hand-tuned on a grid (gain 0.01-0.1 V/Pa, delay 0-21 samples):
            // only 0.02 V/Pa with 2-3 samples quenches 890 mm; higher gains
            // lose to the saturation or other modes.
            ps_gain_v_per_pa: 0.02,
            ps_delay_samples: 2.0,
            // Same phase at 227 Hz, two periods (2 x 22 samples) later.
            ps_long_delay_samples: 46.0,
            lin_std_v: 0.5,
            lin_s: if quick { 0.5 } else { 1.0 },
            lin_tol: 0.05,
            id_s: if quick { 3.0 } else { 10.0 },
            // ERA at 150 states needs an observer of at least that order.
            observer_order: if quick { 155 } else { 160 },
            n_markov: 400,
            orders: [150, 8],
            small_order: 2,
            // The paper's qu = 5e5 is, with this plant's Pa/V scaling, in the
            // expensive-control limit: the regulator only mirrors the unstable
            // pole (closed-loop radius 0.99584 = exp(-20.6 dt)), so the tube
            // decays at the open-loop growth rate, 0.35 s to the noise at 890
            // mm and 0.79 s at 1030 mm (peak reduction there 18.7 dB over our
            // window). 1e4 is the largest of 5e5, 5e4, 1e4, 2e3 that gives
            // >= 40 dB at 750, 890 and 1030 mm (`--qu 5e5` reruns the paper's).
            qu: 1.0e4,
            noise_var: 4e-4,
            process_var: 1.0,
            off_design_mm: vec![750.0, 1030.0],
            nugap_mm: if quick {
                vec![750.0, 890.0, 1030.0]
            } else {
                sweep.clone()
            },
            sweep_mm: sweep,
            nugap_id_s: if quick { 2.0 } else { 4.0 },
            nugap_observer_order: 40,
            segment: 1024,
        }
    }
}

pub struct Chain {
    pub case: RijkeCase,
    /// The effective case text (after --set).
    pub case_text: String,
    pub s: Settings,
}

impl Chain {
    pub fn load(path: &Path, text: &str, sets: &[String], quick: bool) -> Result<Self> {
        let origin = path.display().to_string();
        let text = if sets.is_empty() {
            text.to_string()
        } else {
            let mut table: toml::Table = text
                .parse()
                .map_err(|e: toml::de::Error| anyhow::anyhow!("{origin}: {e}"))?;
            for s in sets {
                cavity::workflow::case::apply_set(&mut table, s)?;
            }
            format!(
                "# {origin} with --set {}\n{}",
                sets.join(" --set "),
                toml::to_string(&table)?
            )
        };
        let case = RijkeCase::from_toml_str(&text, &origin)?;
        Ok(Chain {
            case,
            case_text: text,
            s: Settings::new(quick),
        })
    }

    pub fn settings_json(&self) -> Value {
        serde_json::to_value(&self.s).expect("settings serialize")
    }

    fn fs(&self) -> f64 {
        self.case.sample_rate_hz
    }
    fn dt(&self) -> f64 {
        1.0 / self.case.sample_rate_hz
    }
    fn samples(&self, secs: f64) -> usize {
        (secs * self.fs()).round() as usize
    }
    fn design_mm(&self) -> f64 {
        self.case.length_mm
    }

    /// The tube at another length (same rig otherwise, same seeds).
    fn case_at(&self, length_mm: f64) -> Result<RijkeCase> {
        let mut c = self.case.clone();
        c.length_mm = length_mm;
        c.validate(&format!("the case at length_mm = {length_mm}"))?;
        Ok(c)
    }

    /// The tube at `length_mm` run open loop for `settle_s`: on its limit cycle.
    fn settled(&self, length_mm: f64) -> Result<RijkePlant> {
        let mut p = RijkePlant::new(&self.case_at(length_mm)?)?;
        for _ in 0..self.samples(self.s.settle_s) {
            p.step_volts(0.0)?;
        }
        Ok(p)
    }

    fn phase_shift(&self) -> Result<PhaseShift> {
        Ok(PhaseShift::new(
            self.s.ps_gain_v_per_pa,
            self.s.ps_delay_samples,
        )?)
    }

    fn welch(&self) -> WelchOptions {
        WelchOptions {
            segment_len: self.s.segment,
            ..WelchOptions::default()
        }
    }

    /// Runs the loop for n samples from the plant's state; record time 0 is
    /// the first sample.
    fn record(
        &self,
        plant: &mut RijkePlant,
        ctrl: Option<&mut dyn Controller>,
        forcing: &Forcing,
        n: usize,
    ) -> Result<TimeSeries> {
        let t0 = plant.time_s();
        let mut ts = run_loop(plant, forcing, ctrl, MeasurementNoise::none(), None, n)?;
        ts.time.mapv_inplace(|t| t - t0);
        Ok(ts)
    }

    /// Limit cycle for t_on_s, then `ctrl` switched on, for closed_s more.
    fn switch_on<C: Controller>(&self, plant: &mut RijkePlant, ctrl: C) -> Result<TimeSeries> {
        let t_on = plant.time_s() + self.s.t_on_s;
        // Warm start: an observer-based regulator has tracked the limit
        // cycle before it acts, as a DSP running from power-up would.
        let mut sw = SwitchOn::new(ctrl, t_on).warm();
        let n = self.samples(self.s.t_on_s + self.s.closed_s);
        self.record(plant, Some(&mut sw), &Forcing::none(1), n)
    }

    fn white(&self, std: f64, seed: u64, secs: f64) -> Result<Forcing> {
        let spec = ForcingSpec {
            amplitude: 1.0,
            channel: 0,
            components: vec![ForcingComponent::WhiteNoise {
                std,
                band: None,
                seed,
                t_start: 0.0,
                duration: secs,
            }],
        };
        Ok(Forcing::new(&spec, self.dt(), 1)?)
    }

    fn write_ts(&self, ts: &mut TimeSeries, path: &Path, what: &str) -> Result<()> {
        ts.attrs.insert(
            "units".into(),
            "SI: time in s (0 = start of the record), y = measured band-passed microphone \
             pressure in Pa, u = uw - uf = loudspeaker voltage in V"
                .into(),
        );
        ts.attrs.insert("record".into(), what.into());
        ts.attrs.insert("case".into(), self.case_text.clone());
        ts.attrs.insert(
            "program".into(),
            format!("cavity {}", env!("CARGO_PKG_VERSION")),
        );
        ts.write_h5(path)
            .with_context(|| format!("cannot write {}", path.display()))
    }
}

/// The nine stages of issue 6.
pub fn stages() -> Vec<Stage<Chain>> {
    vec![
        Stage {
            name: "limit_cycle",
            title: "1. Limit cycle (open loop)",
            run: limit_cycle,
        },
        Stage {
            name: "phase_shift",
            title: "2. Stabilization by the hand-tuned phase-shift controller",
            run: phase_shift,
        },
        Stage {
            name: "linearity",
            title: "3. Closed-loop broadband forcing: linearity check",
            run: linearity_stage,
        },
        Stage {
            name: "identification",
            title: "4. OCID + ERA, validated against the spectral estimate (Fig. 11)",
            run: identification,
        },
        Stage {
            name: "design",
            title: "5. LQG design (Fig. 12) and margins",
            run: design,
        },
        Stage {
            name: "switch_on",
            title: "6. LQG switched on from the limit cycle (Figs. 13-14)",
            run: switch_on_stage,
        },
        Stage {
            name: "spectra",
            title: "7. Open- against closed-loop spectra, peak reduction (Fig. 15)",
            run: spectra,
        },
        Stage {
            name: "length_sweep",
            title: "8. Length sweep: LQG against the phase-shift controller",
            run: length_sweep,
        },
        Stage {
            name: "nu_gap",
            title: "9. nu-gap from each length's identified model to the design model",
            run: nu_gap_stage,
        },
    ]
}

pub(super) fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

pub(super) fn col(ts: &TimeSeries, name: &str) -> Vec<f64> {
    match name {
        "y" => ts.y.column(0).to_vec(),
        "u" => ts.u.column(0).to_vec(),
        "uw" => ts
            .uw
            .as_ref()
            .map(|a| a.column(0).to_vec())
            .unwrap_or_default(),
        _ => ts
            .uf
            .as_ref()
            .map(|a| a.column(0).to_vec())
            .unwrap_or_default(),
    }
}

fn db20(a: f64, b: f64) -> f64 {
    20.0 * (a / b).log10()
}

/// How a switch-on record ended (all rms of the measured pressure, Pa).
#[derive(Debug, Clone, Serialize)]
struct Outcome {
    /// Before switch-on.
    limit_cycle_rms: f64,
    /// Over the last 0.2 s.
    tail_rms: f64,
    /// 20 log10(limit_cycle_rms / tail_rms).
    rms_reduction_db: f64,
    /// Settled and not growing: at least 20 dB down and the last 0.1 s no
    /// more than 2 x the 0.1 s before it (noise
    /// rms over 0.1 s fluctuates by tens of percent).
    stable: bool,
    /// First time after switch-on when the 10 ms running rms is within
    /// 2 x tail_rms, s (None if never).
    time_to_noise: Option<f64>,
    /// Largest controller demand |u|, V (the speaker clips it at the saturation).
    max_voltage: f64,
}

fn outcome(ch: &Chain, ts: &TimeSeries) -> Outcome {
    let y = col(ts, "y");
    let n_on = ch.samples(ch.s.t_on_s);
    let n = y.len();
    let tail = ch.samples(0.2);
    let half = tail / 2;
    let lc = rms(&y[..n_on]);
    let t = rms(&y[n - tail..]);
    let growing = rms(&y[n - half..]) > 2.0 * rms(&y[n - tail..n - half]);
    let red = db20(lc, t);
    let w = ch.samples(0.01);
    let ttn = (n_on + w..=n)
        .find(|&k| rms(&y[k - w..k]) <= 2.0 * t)
        .map(|k| (k - n_on) as f64 * ch.dt());
    Outcome {
        limit_cycle_rms: lc,
        tail_rms: t,
        rms_reduction_db: red,
        stable: red >= 20.0 && !growing,
        time_to_noise: ttn,
        max_voltage: col(ts, "u").iter().fold(0.0f64, |m, v| m.max(v.abs())),
    }
}

fn trace_png(ch: &Chain, ts: &TimeSeries, path: &Path, title: &str) -> Result<()> {
    let t = ts.time.to_vec();
    lines(
        path,
        title,
        "t (s)",
        "measured pressure (Pa)",
        false,
        false,
        &[Curve::new("p_c", t.clone(), col(ts, "y"))],
    )?;
    let vpath = path.with_file_name(format!(
        "{}_voltage.png",
        path.file_stem().and_then(|s| s.to_str()).unwrap_or("trace")
    ));
    let sat = ch.case.saturation_v;
    lines(
        &vpath,
        &format!("{title}: loudspeaker voltage"),
        "t (s)",
        "V_c (V)",
        false,
        false,
        &[
            Curve::new("V_c", t.clone(), col(ts, "u")),
            Curve::new("saturation", vec![t[0], t[t.len() - 1]], vec![sat, sat]),
        ],
    )
}

/// Stage 1.
fn limit_cycle(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let mut p = RijkePlant::new(&ch.case)?;
    let n_settle = ch.samples(ch.s.settle_s);
    let n_open = ch.samples(ch.s.open_s);
    let mut whole = ch.record(&mut p, None, &Forcing::none(1), n_settle + n_open)?;
    ch.write_ts(
        &mut whole,
        &dir.join("open_loop.h5"),
        "open loop from the initial state",
    )?;
    let y = col(&whole, "y");
    let lc = &y[n_settle..];
    let sp = spectral::psd(lc, ch.dt(), &ch.welch())?;
    let peaks = spectral::find_peaks(&sp.freq, &sp.value, 3);
    let modes = linear_modes(p.modal())?;
    let m1 = modes.first().context("no linear modes")?;
    trace_png(
        ch,
        &whole,
        &dir.join("limit_cycle.png"),
        &format!(
            "Rijke tube at {} mm: growth to the limit cycle",
            ch.design_mm()
        ),
    )?;
    lines(
        &dir.join("limit_cycle_spectrum.png"),
        &format!("Limit-cycle spectrum at {} mm", ch.design_mm()),
        "f (Hz)",
        "PSD (dB re 1 Pa^2/Hz)",
        false,
        false,
        &[Curve::new(
            "open loop",
            sp.freq.clone(),
            sp.value.iter().map(|v| spectral::to_db(*v)).collect(),
        )],
    )?;
    // The zero-crossing frequency over the record (finer than the Welch bins).
    let crossings: Vec<usize> = (1..lc.len())
        .filter(|&k| lc[k - 1] < 0.0 && lc[k] >= 0.0)
        .collect();
    let f_zc = if crossings.len() > 2 {
        (crossings.len() - 1) as f64
            / ((crossings[crossings.len() - 1] - crossings[0]) as f64 * ch.dt())
    } else {
        f64::NAN
    };
    let rms_lc = rms(lc);
    let summary = json!({"open_loop": {
        "length_mm": ch.design_mm(),
        "frequency_hz": f_zc,
        "peak_frequencies_hz": peaks.iter().map(|p| p.freq).collect::<Vec<_>>(),
        "levels_db": peaks.iter().map(|p| spectral::to_db(p.value)).collect::<Vec<_>>(),
        "rms_pa": rms_lc,
        "linear_frequency_hz": m1.frequency_hz(),
        "linear_growth_rate_per_s": m1.growth_rate(),
    }});
    let md = format!(
        "At {} mm the tube grows from {} Pa at {:.2} /s (linearization: {:.2} Hz) to a limit \
         cycle of {rms_lc:.1} Pa rms at {f_zc:.2} Hz (zero crossings over {} s after {} s). \
         Strongest spectral peaks: {}.\n\nFiles: open_loop.h5, limit_cycle.png, \
         limit_cycle_voltage.png, limit_cycle_spectrum.png",
        ch.design_mm(),
        ch.case.initial_pressure_pa,
        m1.growth_rate(),
        m1.frequency_hz(),
        ch.s.open_s,
        ch.s.settle_s,
        peaks
            .iter()
            .map(|p| format!("{:.1} Hz ({:.1} dB)", p.freq, spectral::to_db(p.value)))
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(StageResult {
        summary,
        markdown: md,
        files: vec![
            "open_loop.h5".into(),
            "limit_cycle.png".into(),
            "limit_cycle_spectrum.png".into(),
        ],
    })
}

/// Stage 2.
fn phase_shift(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let mut p = ch.settled(ch.design_mm())?;
    let mut ts = ch.switch_on(&mut p, ch.phase_shift()?)?;
    let o = outcome(ch, &ts);
    ch.write_ts(
        &mut ts,
        &dir.join("phase_shift.h5"),
        "phase-shift controller switched on",
    )?;
    trace_png(
        ch,
        &ts,
        &dir.join("phase_shift.png"),
        &format!(
            "Phase-shift controller switched on at {} mm",
            ch.design_mm()
        ),
    )?;
    if !o.stable {
        bail!(
            "the hand-tuned phase-shift controller (gain {} V/Pa, delay {} samples) does not \
             stabilize {} mm: {o:?}",
            ch.s.ps_gain_v_per_pa,
            ch.s.ps_delay_samples,
            ch.design_mm()
        );
    }
    let summary = json!({"stabilization": {
        "controller": "phase shift: uf = gain y(t - delay), u = -uf",
        "gain_v_per_pa": ch.s.ps_gain_v_per_pa,
        "delay_samples": ch.s.ps_delay_samples,
        "delay_ms": ch.s.ps_delay_samples * ch.dt() * 1e3,
        "stable": o.stable,
        "rms_reduction_db": o.rms_reduction_db,
        "time_to_noise": o.time_to_noise,
        "max_voltage": o.max_voltage,
    }});
    let md = format!(
        "uf = {} V/Pa x y(t - {} samples = {:.2} ms), switched on at {} s: {:.1} Pa rms -> {:.3} \
         Pa rms ({:.1} dB), noise level after {}, peak demanded voltage {:.2} V.\n\nFiles: phase_shift.h5, \
         phase_shift.png, phase_shift_voltage.png",
        ch.s.ps_gain_v_per_pa,
        ch.s.ps_delay_samples,
        ch.s.ps_delay_samples * ch.dt() * 1e3,
        ch.s.t_on_s,
        o.limit_cycle_rms,
        o.tail_rms,
        o.rms_reduction_db,
        fmt_time(o.time_to_noise),
        o.max_voltage
    );
    Ok(StageResult {
        summary,
        markdown: md,
        files: vec!["phase_shift.h5".into(), "phase_shift.png".into()],
    })
}

fn fmt_time(t: Option<f64>) -> String {
    t.map_or("never".into(), |t| format!("{t:.3} s"))
}

/// The tube at the design length stabilized by the phase-shift controller
/// (from the limit cycle, 0.5 s of control): the operating point of stages 3-4.
fn stabilized(ch: &Chain) -> Result<(RijkePlant, PhaseShift)> {
    let mut p = ch.settled(ch.design_mm())?;
    let mut c = ch.phase_shift()?;
    ch.record(&mut p, Some(&mut c), &Forcing::none(1), ch.samples(0.5))?;
    Ok((p, c))
}

/// Stage 3.
fn linearity_stage(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let (p0, c0) = stabilized(ch)?;
    let n = ch.samples(ch.s.lin_s);
    let respond = |f: &Forcing| -> Result<Vec<f64>> {
        let (mut p, mut c) = (p0.clone(), c0.clone());
        Ok(col(&ch.record(&mut p, Some(&mut c), f, n)?, "y"))
    };
    // Same plant state and noise seeds in every run: y(0) holds the noise
    // and the decaying start, so y(u) - y(0) is the forced response.
    let y0 = respond(&Forcing::none(1))?;
    let mut std = ch.s.lin_std_v;
    let mut tried = Vec::new();
    let a = 2.0;
    let (lin, std) = loop {
        let forced = |f: Forcing| -> Result<Vec<f64>> {
            Ok(respond(&f)?.iter().zip(&y0).map(|(y, z)| y - z).collect())
        };
        let w1 = ch.white(std, 11, ch.s.lin_s)?;
        let w2 = ch.white(std, 12, ch.s.lin_s)?;
        let sum = Forcing::new(
            &ForcingSpec {
                amplitude: 1.0,
                channel: 0,
                components: vec![
                    white_component(std, 11, ch.s.lin_s),
                    white_component(std, 12, ch.s.lin_s),
                ],
            },
            ch.dt(),
            1,
        )?;
        let scaled = ch.white(a * std, 11, ch.s.lin_s)?;
        let (y1, y2, y12, ya) = (forced(w1)?, forced(w2)?, forced(sum)?, forced(scaled)?);
        let l = linearity::check(&y1, &y2, &y12, &ya, a)?;
        tried.push(json!({"std_v": std, "additivity_err": l.additivity_err, "homogeneity_err": l.homogeneity_err}));
        if l.additivity_err.max(l.homogeneity_err) < ch.s.lin_tol || tried.len() >= 6 {
            break (l, std);
        }
        std /= 2.0;
    };
    let holds = lin.additivity_err.max(lin.homogeneity_err) < ch.s.lin_tol;
    if !holds {
        bail!("the linearity check does not hold down to a forcing std of {std} V: {tried:?}");
    }
    std::fs::write(
        dir.join("linearity.json"),
        serde_json::to_string_pretty(&json!({"std_v": std, "tried": tried}))?,
    )?;
    let summary = json!({"identification": {"linearity": {
        "additivity_err": lin.additivity_err,
        "homogeneity_err": lin.homogeneity_err,
        "forcing_std_v": std,
        "scale": a,
        "tolerance": ch.s.lin_tol,
        "tried": tried,
    }}});
    let md = format!(
        "White-noise forcing uw (std {std} V) of the phase-shift-stabilized tube, from one \
         stabilized state with the same noise seeds, responses y(u) - y(0) over {} s: \
         additivity error {:.2e}, homogeneity error (a = {a}) {:.2e}, tolerance {}.\n\nFiles: \
         linearity.json",
        ch.s.lin_s, lin.additivity_err, lin.homogeneity_err, ch.s.lin_tol
    );
    Ok(StageResult {
        summary,
        markdown: md,
        files: vec!["linearity.json".into()],
    })
}

fn white_component(std: f64, seed: u64, secs: f64) -> ForcingComponent {
    ForcingComponent::WhiteNoise {
        std,
        band: None,
        seed,
        t_start: 0.0,
        duration: secs,
    }
}

pub(super) fn read_json(path: &Path) -> Result<Value> {
    serde_json::from_str(
        &std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?,
    )
    .with_context(|| format!("{}: not valid JSON", path.display()))
}

fn forcing_std(dir: &Path) -> Result<f64> {
    read_json(&dir.join("linearity.json"))?["std_v"]
        .as_f64()
        .context("linearity.json has no std_v")
}

/// Markov parameters of the plant from a closed-loop record (OCID).
pub(super) fn markov_of(
    ts: &TimeSeries,
    observer_order: usize,
    n_markov: usize,
) -> Result<(ndarray::Array3<f64>, f64)> {
    let opt = OkidOptions {
        observer_order,
        n_markov,
        remove_mean: true,
    };
    let r = ocid(
        &ts.y,
        ts.uw.as_ref().context("closed-loop record without uw")?,
        ts.uf.as_ref().context("closed-loop record without uf")?,
        &opt,
    )?;
    Ok((r.plant.markov, r.plant.relative_residual))
}

pub(super) fn log_freqs(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| lo * (hi / lo).powf(i as f64 / (n - 1) as f64))
        .collect()
}

pub(super) fn siso(sys: &StateSpace, f: &[f64]) -> Result<Vec<num_complex::Complex64>> {
    Ok(sys.freqresp(f)?.iter().map(|m| m[[0, 0]]).collect())
}

/// The Bode magnitude (dB) and unwrapped phase (deg) curves of a frequency
/// response `g` over the axis `x`.
pub(super) fn bode_curves(
    label: impl Into<String>,
    x: &[f64],
    g: &[num_complex::Complex64],
) -> (Curve, Curve) {
    let label = label.into();
    (
        Curve::new(
            label.clone(),
            x.to_vec(),
            g.iter().map(|v| 20.0 * v.norm().log10()).collect(),
        ),
        Curve::new(label, x.to_vec(), unwrap_deg(g)),
    )
}

pub(super) fn unwrap_deg(g: &[num_complex::Complex64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(g.len());
    let mut prev = 0.0f64;
    for (i, v) in g.iter().enumerate() {
        let mut p = v.arg().to_degrees();
        if i > 0 {
            p += 360.0 * ((prev - p) / 360.0).round();
        }
        out.push(p);
        prev = p;
    }
    out
}

/// Stage 4.
fn identification(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let std = forcing_std(dir)?;
    let (mut p, mut c) = stabilized(ch)?;
    let forcing = ch.white(std, 21, ch.s.id_s)?;
    let mut ts = ch.record(&mut p, Some(&mut c), &forcing, ch.samples(ch.s.id_s))?;
    ch.write_ts(
        &mut ts,
        &dir.join("identification.h5"),
        "closed-loop forcing for identification",
    )?;
    let (markov, rel) = markov_of(&ts, ch.s.observer_order, ch.s.n_markov)?;
    let mut files = vec!["identification.h5".to_string()];
    let mut models = BTreeMap::new();
    let mut hsv = Vec::new();
    for n in [ch.s.orders[0], ch.s.orders[1], ch.s.small_order] {
        let r = era(&markov, ch.dt(), &EraOptions::order(n))?;
        hsv = r.hankel_singular_values.to_vec();
        let name = format!("model-{n}.h5");
        let mut attrs = BTreeMap::new();
        attrs.insert("method".into(), "ocid".into());
        attrs.insert("source".into(), "identification.h5".into());
        attrs.insert("observer_order".into(), ch.s.observer_order.to_string());
        attrs.insert("hinf_bound".into(), format!("{:e}", r.hinf_bound));
        attrs.insert(
            "units".into(),
            "u: loudspeaker V, y: microphone Pa, dt in s".into(),
        );
        ModelFile {
            sys: r.sys.clone(),
            hankel_singular_values: r.hankel_singular_values.clone(),
            markov: markov.clone(),
            attrs,
        }
        .write(dir.join(&name))?;
        files.push(name);
        models.insert(n, r);
    }
    let [big, small] = ch.s.orders;
    bars_log(
        &dir.join("hankel_singular_values.png"),
        &format!(
            "Hankel singular values; H-inf bound: {:.2e} at {big}, {:.2e} at {small} states",
            models[&big].hinf_bound, models[&small].hinf_bound
        ),
        &hsv[..hsv.len().min(200)],
    )?;
    files.push("hankel_singular_values.png".into());
    // Fig. 11: model against the closed-loop spectral estimate S(y,uw)/S(u,uw).
    let est = spectral::tf_closed_loop(
        &col(&ts, "uw"),
        &col(&ts, "u"),
        &col(&ts, "y"),
        ch.dt(),
        &ch.welch(),
    )?;
    let band: Vec<usize> = (0..est.freq.len())
        .filter(|&i| est.freq[i] >= 50.0 && est.freq[i] <= 2000.0)
        .collect();
    let fb: Vec<f64> = band.iter().map(|&i| est.freq[i]).collect();
    let hb: Vec<_> = band.iter().map(|&i| est.h[i]).collect();
    let mut mags = vec![Curve::new(
        "spectral estimate",
        fb.clone(),
        hb.iter().map(|h| 20.0 * h.norm().log10()).collect(),
    )];
    let mut phases = vec![Curve::new("spectral estimate", fb.clone(), unwrap_deg(&hb))];
    let mut fit = serde_json::Map::new();
    // Agreement where the estimate is trustworthy: coherence above 0.9.
    let trusted: Vec<usize> = band
        .iter()
        .enumerate()
        .filter(|(_, i)| est.coherence[**i] > 0.9)
        .map(|(j, _)| j)
        .collect();
    for n in [big, small] {
        let g = siso(&models[&n].sys, &fb)?;
        let err: Vec<f64> = trusted
            .iter()
            .map(|&j| (g[j] - hb[j]).norm() / hb[j].norm())
            .collect();
        let med = median(&err);
        fit.insert(
            format!("{n}"),
            json!({"median_relative_error": med, "n_frequencies": err.len()}),
        );
        let (mc, pc) = bode_curves(format!("{n}-state model"), &fb, &g);
        mags.push(mc);
        phases.push(pc);
    }
    bode(
        &dir.join("model_vs_spectral.png"),
        "Fig. 11: models against the closed-loop spectral estimate (V -> Pa)",
        "f (Hz)",
        &mags,
        &phases,
    )?;
    files.push("model_vs_spectral.png".into());
    let pole_list = |sys: &StateSpace| -> Result<Vec<Value>> {
        Ok(sys
            .poles()?
            .iter()
            .filter(|z| z.im >= 0.0)
            .map(|z| {
                let s = z.ln() / ch.dt();
                json!({"frequency_hz": s.im / std::f64::consts::TAU, "growth_rate_per_s": s.re})
            })
            .collect())
    };
    let summary = json!({"identification": {
        "orders": [big, small],
        "small_order": ch.s.small_order,
        "hankel_singular_values": &hsv[..hsv.len().min(200)],
        "hinf_bound": {format!("{big}"): models[&big].hinf_bound, format!("{small}"): models[&small].hinf_bound,
                        format!("{}", ch.s.small_order): models[&ch.s.small_order].hinf_bound},
        "record_s": ch.s.id_s,
        "forcing_std_v": std,
        "observer_order": ch.s.observer_order,
        "n_markov": ch.s.n_markov,
        "relative_residual": rel,
        "fit_vs_spectral": fit,
        "poles_8": pole_list(&models[&small].sys)?,
    }});
    let md = format!(
        "{} s of white-noise forcing (std {std} V) with the phase-shift controller on; OCID \
         (observer order {}, {} Markov parameters, relative residual {rel:.3}), ERA at {big}, \
         {small} and {} states. H-infinity bounds (2 x discarded HSV): {:.3e} ({big}), {:.3e} \
         ({small}). Median relative error against the spectral estimate where coherence > 0.9 \
         ({} frequencies): {:.3} ({big} states), {:.3} ({small} states). Design-model poles: {}.\
         \n\nFiles: identification.h5, model-{big}.h5, model-{small}.h5, model-{}.h5, \
         hankel_singular_values.png, model_vs_spectral.png",
        ch.s.id_s,
        ch.s.observer_order,
        ch.s.n_markov,
        ch.s.small_order,
        models[&big].hinf_bound,
        models[&small].hinf_bound,
        trusted.len(),
        fit[&format!("{big}")]["median_relative_error"]
            .as_f64()
            .unwrap_or(f64::NAN),
        fit[&format!("{small}")]["median_relative_error"]
            .as_f64()
            .unwrap_or(f64::NAN),
        pole_list(&models[&small].sys)?
            .iter()
            .map(|p| format!(
                "{:.1} Hz ({:+.1} /s)",
                p["frequency_hz"].as_f64().unwrap_or(0.0),
                p["growth_rate_per_s"].as_f64().unwrap_or(0.0)
            ))
            .collect::<Vec<_>>()
            .join(", "),
        ch.s.small_order,
    );
    Ok(StageResult {
        summary,
        markdown: md,
        files,
    })
}

pub(super) fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[s.len() / 2]
}

fn lqg_options(ch: &Chain) -> LqgOptions {
    LqgOptions {
        qu: ch.s.qu,
        noise_var: ch.s.noise_var,
        process_var: ch.s.process_var,
        actuator: None,
    }
}

/// Stage 5.
fn design(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let mut out = serde_json::Map::new();
    let mut md = String::new();
    let mut files = Vec::new();
    let opt = lqg_options(ch);
    for n in [ch.s.orders[1], ch.s.small_order] {
        let model = ModelFile::read(dir.join(format!("model-{n}.h5")))?;
        let d =
            lqg::design(&model.sys, &opt).with_context(|| format!("LQG on the {n}-state model"))?;
        let radius = d
            .closed_loop_poles()?
            .iter()
            .map(|p| p.norm())
            .fold(0.0, f64::max);
        let m = margins::margins(&d.controller, &d.plant)?;
        let name = format!("lqg-{n}.h5");
        ControllerFile::from_design(&d, &opt, format!("model-{n}.h5")).write(dir.join(&name))?;
        files.push(name.clone());
        let fin = |x: f64| if x.is_finite() { json!(x) } else { Value::Null };
        let entry = json!({
            "gain_margin_db": fin(m.gain_margin_db),
            "upper_gain_margin_db": fin(m.upper_gain_margin_db),
            "lower_gain_margin_db": fin(m.lower_gain_margin_db),
            "phase_margin_deg": fin(m.phase_margin_deg),
            "phase_margin_hz": m.phase_margin_hz,
            "closed_loop_spectral_radius": radius,
            "stability_margin_b": stability_margin(&d.plant, &d.controller)?,
            "controller_file": name,
        });
        md.push_str(&format!(
            "{n}-state model: LQG with Qx = C^T C, qu = {:e}, sensor noise variance {:e} Pa^2, \
             input process noise variance {:e} V^2 -> closed-loop spectral radius {radius:.6}, \
             gain margin {:.2} dB (down {:.2} dB, up {:.2} dB), phase margin {:.1} deg at {} Hz, \
             generalized stability margin b = {:.3}.\n\n",
            opt.qu,
            opt.noise_var,
            opt.process_var,
            m.gain_margin_db,
            m.lower_gain_margin_db,
            m.upper_gain_margin_db,
            m.phase_margin_deg,
            m.phase_margin_hz.map_or("-".into(), |f| format!("{f:.1}")),
            entry["stability_margin_b"].as_f64().unwrap_or(f64::NAN),
        ));
        if n == ch.s.orders[1] {
            for (k, v) in entry.as_object().expect("object") {
                out.insert(k.clone(), v.clone());
            }
            let f = log_freqs(5.0, 0.5 * ch.fs() * 0.999, 600);
            let lg = d.plant.series(&d.controller)?;
            let mut mags = Vec::new();
            let mut phases = Vec::new();
            for (label, sys) in [
                ("C (regulator)", &d.controller),
                ("P (plant model)", &d.plant),
                ("CP (loop gain)", &lg),
            ] {
                let (m, p) = bode_curves(label, &f, &siso(sys, &f)?);
                mags.push(m);
                phases.push(p);
            }
            bode(
                &dir.join("lqg_bode.png"),
                &format!("Fig. 12: LQG regulator C, plant P and loop gain CP ({n} states)"),
                "f (Hz)",
                &mags,
                &phases,
            )?;
            files.push("lqg_bode.png".into());
        } else {
            out.insert("small_order".into(), entry);
        }
    }
    out.insert("qu".into(), json!(opt.qu));
    out.insert("noise_var".into(), json!(opt.noise_var));
    out.insert("process_var".into(), json!(opt.process_var));
    md.push_str(&format!("Files: {}", files.join(", ")));
    Ok(StageResult {
        summary: json!({"design": out}),
        markdown: md,
        files,
    })
}

/// Vinnicombe's generalized stability margin of the loop (P, C) with u = -C y:
/// b = min over frequency of |1 + P C| / sqrt((1 + |P|^2)(1 + |C|^2)) for a
/// stable loop (SISO), on a fine grid up to Nyquist. A plant P1 with
/// nu-gap(P, P1) < b is stabilized by C too.
pub(super) fn stability_margin(p: &StateSpace, c: &StateSpace) -> Result<f64> {
    let nyq = 0.5 / p.dt;
    let f: Vec<f64> = (1..20000).map(|i| nyq * i as f64 / 20000.0).collect();
    let gp = siso(p, &f)?;
    let gc = siso(c, &f)?;
    Ok(gp
        .iter()
        .zip(&gc)
        .map(|(p, c)| (1.0 + p * c).norm() / ((1.0 + p.norm_sqr()) * (1.0 + c.norm_sqr())).sqrt())
        .fold(f64::INFINITY, f64::min))
}

/// The chordal distance kappa(f) = |P1 - P2| / sqrt((1 + |P1|^2)(1 + |P2|^2))
/// maximized over the microphone's pass band only (a 4000-point log grid):
/// where the identification data has energy. Not the nu-gap (no winding
/// condition, not the whole circle); reported beside it.
fn max_chordal_in_band(p1: &StateSpace, p2: &StateSpace, lo: f64, hi: f64) -> Result<f64> {
    let f = log_freqs(lo, hi, 4000);
    let (g1, g2) = (siso(p1, &f)?, siso(p2, &f)?);
    Ok(g1
        .iter()
        .zip(&g2)
        .map(|(a, b)| (a - b).norm() / ((1.0 + a.norm_sqr()) * (1.0 + b.norm_sqr())).sqrt())
        .fold(0.0, f64::max))
}

fn controller_of(dir: &Path, n: usize) -> Result<StateSpace> {
    Ok(ControllerFile::read(dir.join(format!("lqg-{n}.h5")))?.controller)
}

fn three_lengths(ch: &Chain) -> Vec<f64> {
    let mut v = vec![ch.design_mm()];
    v.extend(
        ch.s.off_design_mm
            .iter()
            .copied()
            .filter(|l| *l != ch.design_mm()),
    );
    v
}

/// Stage 6.
fn switch_on_stage(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let k = controller_of(dir, ch.s.orders[1])?;
    let mut rows = Vec::new();
    let mut files = Vec::new();
    let mut md = String::from(
        "| length (mm) | stable | limit cycle (Pa rms) | controlled (Pa rms) | rms reduction (dB) | time to noise (s) | peak demanded voltage (V) |\n|---|---|---|---|---|---|---|\n",
    );
    let results: Vec<Result<(f64, TimeSeries, Outcome)>> = three_lengths(ch)
        .par_iter()
        .map(|&l| {
            let mut p = ch.settled(l)?;
            let ts = ch.switch_on(&mut p, LtiController::new(k.clone()))?;
            let o = outcome(ch, &ts);
            Ok((l, ts, o))
        })
        .collect();
    for r in results {
        let (l, mut ts, o) = r?;
        let name = format!("switch_on_{l:.0}");
        ch.write_ts(
            &mut ts,
            &dir.join(format!("{name}.h5")),
            "LQG switched on from the limit cycle",
        )?;
        trace_png(
            ch,
            &ts,
            &dir.join(format!("{name}.png")),
            &format!("LQG switched on at {} s, {l} mm", ch.s.t_on_s),
        )?;
        files.push(format!("{name}.h5"));
        files.push(format!("{name}.png"));
        md.push_str(&format!(
            "| {l:.0} | {} | {:.1} | {:.3} | {:.1} | {} | {:.2} |\n",
            o.stable,
            o.limit_cycle_rms,
            o.tail_rms,
            o.rms_reduction_db,
            o.time_to_noise
                .map_or("never".into(), |t| format!("{t:.3}")),
            o.max_voltage
        ));
        rows.push(json!({
            "length_mm": l,
            "stable": o.stable,
            "time_to_noise": o.time_to_noise,
            "limit_cycle_rms_pa": o.limit_cycle_rms,
            "controlled_rms_pa": o.tail_rms,
            "rms_reduction_db": o.rms_reduction_db,
            "max_voltage": o.max_voltage,
        }));
    }
    md.push_str(&format!(
        "\nTime to noise: first time after switch-on at which the 10 ms running rms is within 2x \
         the rms of the last 0.2 s.\n\nFiles: {}",
        files.join(", ")
    ));
    Ok(StageResult {
        summary: json!({"closed_loop": rows}),
        markdown: md,
        files,
    })
}

/// Stage 7.
fn spectra(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let mut rows = Vec::new();
    let mut files = Vec::new();
    let mut curves = Vec::new();
    let mut md = String::from(
        "| length (mm) | peak (Hz) | open loop (dB) | closed loop (dB) | peak reduction (dB) |\n|---|---|---|---|---|\n",
    );
    let n_skip = ch.samples(ch.s.t_on_s + 0.25);
    for l in three_lengths(ch) {
        let open = if l == ch.design_mm() {
            let ts = TimeSeries::read(dir.join("open_loop.h5"))?;
            let y = col(&ts, "y");
            y[y.len() - ch.samples(ch.s.open_s)..].to_vec()
        } else {
            let mut p = ch.settled(l)?;
            col(
                &ch.record(&mut p, None, &Forcing::none(1), ch.samples(ch.s.open_s))?,
                "y",
            )
        };
        let closed_ts = TimeSeries::read(dir.join(format!("switch_on_{l:.0}.h5")))?;
        let closed = col(&closed_ts, "y")[n_skip..].to_vec();
        let pr = spectral::peak_reduction_db(&open, &closed, ch.dt(), &ch.welch())?;
        let seg = WelchOptions {
            segment_len: ch.s.segment.min(open.len()).min(closed.len()),
            ..ch.welch()
        };
        for (label, y) in [("open", &open), ("LQG", &closed)] {
            let sp = spectral::psd(y, ch.dt(), &seg)?;
            curves.push(Curve::new(
                format!("{l:.0} mm {label}"),
                sp.freq.clone(),
                sp.value.iter().map(|v| spectral::to_db(*v)).collect(),
            ));
        }
        md.push_str(&format!(
            "| {l:.0} | {:.1} | {:.1} | {:.1} | {:.1} |\n",
            pr.freq, pr.open_db, pr.closed_db, pr.reduction_db
        ));
        rows.push(
            json!({"length_mm": l, "peak_reduction_db": pr.reduction_db, "peak_hz": pr.freq,
                         "open_db": pr.open_db, "closed_db": pr.closed_db}),
        );
    }
    lines(
        &dir.join("spectra.png"),
        "Fig. 15: pressure spectra, open loop and LQG",
        "f (Hz)",
        "PSD (dB re 1 Pa^2/Hz)",
        false,
        false,
        &curves,
    )?;
    files.push("spectra.png".into());
    md.push_str(&format!(
        "\nWelch, Hann, {} samples per segment, 50 % overlap; open loop: {} s of limit cycle; \
         closed loop: from 0.25 s after switch-on to the end of the record.\n\nFiles: spectra.png",
        ch.s.segment, ch.s.open_s
    ));
    Ok(StageResult {
        summary: json!({"closed_loop": rows}),
        markdown: md,
        files,
    })
}

/// One sweep length: LQG (design order), LQG (small order), phase shift, long-delay phase shift.
type SweepPoint = (f64, Outcome, Outcome, Outcome, Outcome);

/// Stage 8.
fn length_sweep(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let k8 = controller_of(dir, ch.s.orders[1])?;
    let k2 = controller_of(dir, ch.s.small_order)?;
    let results: Vec<Result<SweepPoint>> =
        ch.s.sweep_mm
            .par_iter()
            .map(|&l| {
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
            })
            .collect();
    let mut rows = Vec::new();
    let mut md = format!(
        "| length (mm) | LQG ({}) stable | reduction (dB) | LQG ({}) stable | reduction (dB) | phase shift ({} samples) stable | reduction (dB) | phase shift ({} samples) stable | reduction (dB) |\n|---|---|---|---|---|---|---|---|---|\n",
        ch.s.orders[1], ch.s.small_order, ch.s.ps_delay_samples, ch.s.ps_long_delay_samples
    );
    let (mut c8, mut c2, mut cps, mut clong) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let ls: Vec<f64> = ch.s.sweep_mm.clone();
    for r in results {
        let (l, o8, o2, ops, olong) = r?;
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
        clong.push(olong.rms_reduction_db);
        c8.push(o8.rms_reduction_db);
        c2.push(o2.rms_reduction_db);
        cps.push(ops.rms_reduction_db);
        rows.push(json!({
            "length_mm": l,
            "lqg_stable": o8.stable,
            "phase_shift_stable": ops.stable,
            "lqg_small_order_stable": o2.stable,
            "lqg_rms_reduction_db": o8.rms_reduction_db,
            "lqg_small_order_rms_reduction_db": o2.rms_reduction_db,
            "phase_shift_rms_reduction_db": ops.rms_reduction_db,
            "phase_shift_long_delay_stable": olong.stable,
            "phase_shift_long_delay_rms_reduction_db": olong.rms_reduction_db,
            "lqg_time_to_noise": o8.time_to_noise,
        }));
    }
    let range = |flags: &[bool]| -> String {
        let st: Vec<String> = ls
            .iter()
            .zip(flags)
            .filter(|(_, s)| **s)
            .map(|(l, _)| format!("{l:.0}"))
            .collect();
        if st.is_empty() {
            "none".into()
        } else {
            st.join(", ")
        }
    };
    let f8: Vec<bool> = rows
        .iter()
        .map(|r| r["lqg_stable"] == json!(true))
        .collect();
    let f2: Vec<bool> = rows
        .iter()
        .map(|r| r["lqg_small_order_stable"] == json!(true))
        .collect();
    let fps: Vec<bool> = rows
        .iter()
        .map(|r| r["phase_shift_stable"] == json!(true))
        .collect();
    let flong: Vec<bool> = rows
        .iter()
        .map(|r| r["phase_shift_long_delay_stable"] == json!(true))
        .collect();
    md.push_str(&format!(
        "\nStable (rms at least 20 dB below the limit cycle and the last 0.1 s at most 2x the 0.1 s before): LQG {} states at {} mm; \
         LQG {} states at {} mm; phase shift ({} samples) at {} mm; phase shift ({} samples) at {} mm.\n\nFiles: length_sweep.png",
        ch.s.orders[1], range(&f8), ch.s.small_order, range(&f2), ch.s.ps_delay_samples, range(&fps),
        ch.s.ps_long_delay_samples, range(&flong)
    ));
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
            Curve::new(format!("LQG {} states", ch.s.orders[1]), ls.clone(), c8),
            Curve::new(format!("LQG {} states", ch.s.small_order), ls.clone(), c2),
            Curve::new(
                format!("phase shift, delay {} samples", ch.s.ps_delay_samples),
                ls.clone(),
                cps,
            ),
            Curve::new(
                format!("phase shift, delay {} samples", ch.s.ps_long_delay_samples),
                ls.clone(),
                clong,
            ),
            Curve::new(
                "20 dB (stable threshold)",
                vec![ls[0], ls[ls.len() - 1]],
                vec![20.0, 20.0],
            ),
        ],
    )?;
    Ok(StageResult {
        summary: json!({"length_sweep": rows}),
        markdown: md,
        files: vec!["length_sweep.png".into()],
    })
}

/// Stage 9.
fn nu_gap_stage(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let n = ch.s.orders[1];
    let mut design_model = ModelFile::read(dir.join(format!("model-{n}.h5")))?.sys;
    design_model.d.fill(0.0);
    let k = controller_of(dir, n)?;
    let b = Some(stability_margin(&design_model, &k)?);
    let std = forcing_std(dir)?;
    let results: Vec<Result<(f64, StateSpace)>> =
        ch.s.nugap_mm
            .par_iter()
            .map(|&l| {
                let mut p = ch.settled(l)?;
                let mut c = LtiController::new(k.clone());
                // Control on for 0.5 s from the limit cycle, then forcing.
                ch.record(&mut p, Some(&mut c), &Forcing::none(1), ch.samples(0.5))?;
                let f = ch.white(std, 31, ch.s.nugap_id_s)?;
                let ts = ch.record(&mut p, Some(&mut c), &f, ch.samples(ch.s.nugap_id_s))?;
                let (markov, _) = markov_of(
                    &ts,
                    ch.s.nugap_observer_order,
                    4 * ch.s.nugap_observer_order,
                )?;
                let mut model = era(&markov, ch.dt(), &EraOptions::order(n))?.sys;
                // The tube has no feedthrough (the voltage held from t_k first
                // shows at t_k+1); OCID's D is noise, and out of band, where
                // both models are small, it alone would set the chordal distance.
                model.d.fill(0.0);
                Ok((l, model))
            })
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
    let mut gaps = BTreeMap::new();
    let mut detail = BTreeMap::new();
    for (l, m) in &models {
        let g = nu_gap(m, &reference)?;
        let gd = nu_gap(m, &design_model)?;
        let inband =
            max_chordal_in_band(m, &reference, ch.case.filter_low_hz, ch.case.filter_high_hz)?;
        gaps.insert(format!("{l:.0}"), g.value);
        detail.insert(
            format!("{l:.0}"),
            json!({"nu_gap": g.value, "max_chordal": g.max_chordal, "at_hz": g.at_hz,
                   "winding_condition": g.winding_condition,
                   "unstable_poles": g.unstable_poles_p1,
                   "nu_gap_to_design_model": gd.value,
                   "max_chordal_in_band": inband,
                   "max_chordal_to_design_model": gd.max_chordal}),
        );
    }
    let gap_at = |l: f64| gaps.get(&format!("{l:.0}")).copied();
    let closed: Vec<Value> = three_lengths(ch)
        .iter()
        .map(|&l| json!({"length_mm": l, "nu_gap": gap_at(l)}))
        .collect();
    let sweep: Vec<Value> =
        ch.s.sweep_mm
            .iter()
            .map(|&l| json!({"length_mm": l, "nu_gap": gap_at(l)}))
            .collect();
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
        if same_way.is_some() {
            ""
        } else {
            " (not in the list: the design model is used)"
        },
        b.map_or("-".into(), |b| format!("{b:.3}"))
    );
    let (mut xs, mut ys) = (Vec::new(), Vec::new());
    for l in &ch.s.nugap_mm {
        let g = gap_at(*l).unwrap_or(f64::NAN);
        let d = &detail[&format!("{l:.0}")];
        md.push_str(&format!(
            "| {l:.0} | {g:.3} | {:.3} ({:.0}) | {} | {} | {:.3} | {:.3} |\n",
            d["max_chordal"].as_f64().unwrap_or(f64::NAN),
            d["at_hz"].as_f64().unwrap_or(f64::NAN),
            d["winding_condition"],
            d["unstable_poles"],
            d["nu_gap_to_design_model"].as_f64().unwrap_or(f64::NAN),
            d["max_chordal_in_band"].as_f64().unwrap_or(f64::NAN)
        ));
        xs.push(*l);
        ys.push(g);
    }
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
    md.push_str("\nFiles: nu_gap.png");
    Ok(StageResult {
        summary: json!({"closed_loop": closed, "length_sweep": sweep, "nu_gap": {"stability_margin_b": b, "by_length_mm": detail}}),
        markdown: md,
        files: vec!["nu_gap.png".into()],
    })
}
