//! The paper's Section 5 on the simulated Rijke tube (issue 6), as nine
//! stages of the runner in `chains/mod.rs`. SI units throughout: time in s,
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

mod outcome;
mod settings;
mod stages;

pub use settings::Settings;

use super::{Selection, Stage, in_process, read_json, run_stages};
use crate::workflow::pipelines::identify::{ClosedLoop, IdentifySpec};
use anyhow::{Context, Result};
use cavity_control::closed_loop::{MeasurementNoise, run_loop};
use cavity_control::controller_io::ControllerFile;
use cavity_control::controllers::{
    Controller, Forcing, ForcingComponent, ForcingSpec, PhaseShift, SwitchOn,
};
use cavity_control::era::Order;
use cavity_control::lqg::LqgOptions;
use cavity_control::spectral::WelchOptions;
use cavity_control::{StateSpace, TimeSeries};
use cavity_solver::rijke::{RijkeCase, RijkePlant};
use serde::Serialize;
use serde_json::Value;
use std::path::Path;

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
                crate::workflow::case::apply_set(&mut table, s)?;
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

    pub(super) fn fs(&self) -> f64 {
        self.case.sample_rate_hz()
    }
    pub(super) fn dt(&self) -> f64 {
        1.0 / self.case.sample_rate_hz()
    }
    pub(super) fn samples(&self, secs: f64) -> usize {
        (secs * self.fs()).round() as usize
    }
    pub(super) fn design_mm(&self) -> f64 {
        self.case.length_mm
    }

    /// The tube at another length (same rig otherwise, same seeds).
    pub(super) fn case_at(&self, length_mm: f64) -> Result<RijkeCase> {
        let mut c = self.case.clone();
        c.length_mm = length_mm;
        c.validate(&format!("the case at length_mm = {length_mm}"))?;
        Ok(c)
    }

    /// The tube at `length_mm` run open loop for `settle_s`: on its limit cycle.
    pub(super) fn settled(&self, length_mm: f64) -> Result<RijkePlant> {
        let mut p = RijkePlant::new(&self.case_at(length_mm)?)?;
        for _ in 0..self.samples(self.s.settle_s) {
            p.step_volts(0.0)?;
        }
        Ok(p)
    }

    pub(super) fn phase_shift(&self) -> Result<PhaseShift> {
        Ok(PhaseShift::new(
            self.s.ps_gain_v_per_pa,
            self.s.ps_delay_samples,
        )?)
    }

    pub(super) fn welch(&self) -> WelchOptions {
        crate::workflow::pipelines::spectra::welch(self.s.segment)
    }

    /// Runs the loop for n samples from the plant's state; record time 0 is
    /// the first sample.
    pub(super) fn record(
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
    pub(super) fn switch_on<C: Controller>(
        &self,
        plant: &mut RijkePlant,
        ctrl: C,
    ) -> Result<TimeSeries> {
        let t_on = plant.time_s() + self.s.t_on_s;
        // Warm start: an observer-based regulator has tracked the limit
        // cycle before it acts, as a DSP running from power-up would.
        let mut sw = SwitchOn::new(ctrl, t_on).warm();
        let n = self.samples(self.s.t_on_s + self.s.closed_s);
        self.record(plant, Some(&mut sw), &Forcing::none(1), n)
    }

    pub(super) fn white(&self, std: f64, seed: u64, secs: f64) -> Result<Forcing> {
        let spec = ForcingSpec {
            amplitude: 1.0,
            channel: 0,
            components: vec![white_component(std, seed, secs)],
        };
        Ok(Forcing::new(&spec, self.dt(), 1)?)
    }

    pub(super) fn write_ts(&self, ts: &mut TimeSeries, path: &Path, what: &str) -> Result<()> {
        ts.meta.units = Some(
            "SI: time in s (0 = start of the record), y = measured band-passed microphone \
             pressure in Pa, u = uw - uf = loudspeaker voltage in V"
                .into(),
        );
        for (k, v) in [("time", "s"), ("y", "Pa"), ("u", "V")] {
            ts.meta.dataset_units.insert(k.into(), v.into());
        }
        ts.meta.extra.insert("record".into(), what.into());
        ts.meta.case = Some(self.case_text.clone());
        ts.meta.program = Some(format!("cavity {}", env!("CARGO_PKG_VERSION")));
        ts.write_h5(path)
            .with_context(|| format!("cannot write {}", path.display()))
    }
}

/// `input.json`: what identifies a reproduction.
#[derive(Serialize)]
struct Input<'a> {
    case: &'a str,
    settings: &'a Settings,
}

impl Chain {
    /// Runs the chain's stages into `dir` (see [`run_stages`]).
    pub fn run(&self, dir: &Path, sel: &Selection) -> Result<Value> {
        let input = serde_json::to_value(Input {
            case: &self.case_text,
            settings: &self.s,
        })?;
        run_stages(self, dir, &input, &stages(), sel)
    }
}

/// The stages, in run order.
pub fn stages() -> Vec<Stage<Chain>> {
    vec![
        Stage {
            name: "limit_cycle",
            title: "Limit cycle (open loop)",
            run: stages::limit_cycle,
            width: in_process,
        },
        Stage {
            name: "phase_shift",
            title: "Stabilization by the hand-tuned phase-shift controller",
            run: stages::phase_shift,
            width: in_process,
        },
        Stage {
            name: "linearity",
            title: "Closed-loop broadband forcing: linearity check",
            run: stages::linearity,
            width: in_process,
        },
        Stage {
            name: "identification",
            title: "OCID + ERA, validated against the spectral estimate (Fig. 11)",
            run: stages::identification,
            width: in_process,
        },
        Stage {
            name: "design",
            title: "LQG design (Fig. 12) and margins",
            run: stages::design,
            width: in_process,
        },
        Stage {
            name: "switch_on",
            title: "LQG switched on from the limit cycle (Figs. 13-14)",
            run: stages::switch_on,
            width: in_process,
        },
        Stage {
            name: "spectra",
            title: "Open- against closed-loop spectra, peak reduction (Fig. 15)",
            run: stages::spectra,
            width: in_process,
        },
        Stage {
            name: "length_sweep",
            title: "Length sweep: LQG against the phase-shift controller",
            run: stages::length_sweep,
            width: in_process,
        },
        Stage {
            name: "nu_gap",
            title: "nu-gap from each length's identified model to the design model",
            run: stages::nu_gap,
            width: in_process,
        },
        Stage {
            name: "envelope",
            title: "Where a loop-shaping regulator holds: certificates along the sweep and a covering family",
            run: stages::envelope,
            width: in_process,
        },
    ]
}

pub(super) fn fmt_time(t: Option<f64>) -> String {
    t.map_or("never".into(), |t| format!("{t:.3} s"))
}

/// The tube at the design length stabilized by the phase-shift controller
/// (from the limit cycle, 0.5 s of control): the operating point of stages 3-4.
pub(super) fn stabilized(ch: &Chain) -> Result<(RijkePlant, PhaseShift)> {
    let mut p = ch.settled(ch.design_mm())?;
    let mut c = ch.phase_shift()?;
    ch.record(&mut p, Some(&mut c), &Forcing::none(1), ch.samples(0.5))?;
    Ok((p, c))
}

pub(super) fn white_component(std: f64, seed: u64, secs: f64) -> ForcingComponent {
    ForcingComponent::WhiteNoise {
        std,
        band: None,
        seed,
        t_start: 0.0,
        duration: secs,
    }
}

/// Markov parameters of the plant from a closed-loop record (OCID, the
/// direct route) and their relative residual.
/// The chain's identification of a record: the whole record, OCID's direct
/// route (the tube's records carry the stabilizer's feedback), observer
/// order `p`, ERA at `order` states.
pub(super) fn id_spec(ch: &Chain, source: &str, p: usize, order: usize) -> IdentifySpec {
    IdentifySpec {
        observer_order: Some(p),
        n_markov: Some(ch.s.n_markov),
        closed_loop: ClosedLoop::Direct,
        ..IdentifySpec::new(Order::Fixed(order), source)
    }
}

pub(super) fn forcing_std(dir: &Path) -> Result<f64> {
    #[derive(serde::Deserialize)]
    struct Linearity {
        std_v: f64,
    }
    let p = dir.join("linearity.json");
    let l: Linearity = serde_json::from_value(read_json(&p)?)
        .with_context(|| format!("{}: no std_v", p.display()))?;
    Ok(l.std_v)
}

pub(super) fn lqg_options(ch: &Chain) -> LqgOptions {
    LqgOptions {
        qx_output: None,
        qu: ch.s.qu,
        noise_var: ch.s.noise_var,
        process_var: ch.s.process_var,
        actuator: None,
    }
}

pub(super) fn controller_of(dir: &Path, n: usize) -> Result<StateSpace> {
    Ok(ControllerFile::read(dir.join(format!("lqg-{n}.h5")))?.controller)
}

pub(super) fn three_lengths(ch: &Chain) -> Vec<f64> {
    let mut v = vec![ch.design_mm()];
    v.extend(
        ch.s.off_design_mm
            .iter()
            .copied()
            .filter(|l| *l != ch.design_mm()),
    );
    v
}
