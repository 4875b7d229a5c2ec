//! The paper's Section 4 on the cavity DNS (issue 5), and a robust regulator
//! beyond it (issue 13), as eleven stages of the
//! runner in `chains/mod.rs`. Nondimensional units throughout: time in D/a_inf,
//! frequency in a_inf/D (St = f L / U), pressure in rho_inf a_inf^2, u the
//! body-force amplitude of the case's `[actuator]`.
//!
//! How the chain runs:
//! - Every DNS run is a child `cavity run DIR/runs/<name>/case.toml --out
//!   DIR/runs/<name>` of the same executable (`jobs` at a time, the cores
//!   shared between them; results do not depend on the thread count). Its
//!   log is `log.txt` beside the record. A run whose record says `complete`
//!   for the same case is skipped; an unfinished one restarts from its
//!   checkpoint, so a killed reproduction loses at most one checkpoint
//!   interval of each run.
//! - Branches start from the end of another run with `cavity run --initial`:
//!   the flow of the checkpoint at a new t = 0, a fresh loop and record. The
//!   open-loop runs (stage 1) go to `open_t`, the limit cycle; the dynamic
//!   phasor (stage 2) and every LQG run (stages 6 and 7) start from there.
//! - Records of a branch are in branch time; plots of a branch after an
//!   open-loop run shift it by the open-loop run's length (the record
//!   attribute `initial_time`).
//! - The chain's settings come from the case file's `[reproduce]` table
//!   (`Settings`: every key optional; the defaults are for the fast default
//!   case at M = 0.6); the case must not have a `[control]` table, since
//!   every stage builds its own loop.
//!
//! Choices (the measured reasons are in README):
//! - Identification (stage 4) uses the dynamic phasor as the stabilizer and
//!   no actuator model, as the paper did (Fig. 5); the LQG design adds the
//!   actuator L(s); every LQG run simulates it in the loop.
//! - "At the noise level" means the moving RMS (over `noise_window`) of the
//!   measured sensor is at most 1.5 x the noise standard deviation: the clean
//!   pressure is then at most about 1.1 noise std. The loop is "stable" when
//!   the last `noise_window` of the run is at that level.
//! - Peak reduction: the open-loop Welch PSD at its strongest peak against
//!   the closed-loop PSD (after `settle_t`) at the same frequency, the same
//!   segment length for both; the closed-loop level is bounded below by the
//!   measurement noise floor 2 sigma^2 dt.
//! - Off-design models (stage 9) are identified in the LQG-stabilized loop at
//!   that Mach number (OCID needs some stabilizing controller; the phasor is
//!   tuned for M = 0.6). That loop has the actuator in it, so those models
//!   are actuator + flow, of order `nugap_order`, and are compared with the
//!   design model in series with the actuator: the plant the regulator was
//!   designed for.

mod cases;
mod files;
mod runs;
mod settings;
mod stages;

pub(super) use files::{ChainFiles, Pass, mach_label, run_names};
pub use settings::{OcidRoute, RefineForcing, Settings, SmallModel, Stabilizer};

use super::{Selection, Stage, in_process, read_json, run_stages};
use anyhow::{Context, Result, anyhow, bail};
use cavity_control::lqg::{Actuator, LqgOptions};
use cavity_control::spectral::WelchOptions;
use serde_json::Value;
use std::path::{Path, PathBuf};

pub struct Chain {
    /// The case without `[reproduce]` (after --set): what every run's case
    /// is built from.
    base: cavity_solver::case::Case,
    /// The effective case text (after --set), for input.json.
    pub case_text: String,
    pub s: Settings,
    /// The names of the chain directory's files.
    pub(super) files: ChainFiles,
    exe: PathBuf,
    design_mach: f64,
    l_over_d: f64,
    sample_dt: f64,
}

impl Chain {
    pub fn load(path: &Path, text: &str, sets: &[String], quick: bool) -> Result<Self> {
        let origin = path.display().to_string();
        let mut table: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| anyhow!("{origin}: {e}"))?;
        for s in sets {
            crate::workflow::case::apply_set(&mut table, s)?;
        }
        if table.contains_key("control") {
            bail!(
                "{origin}: [control]: `cavity reproduce` builds the control loop of every stage \
                 itself; give it a case without a [control] table"
            );
        }
        let mut s = Settings::from_table(table.remove("reproduce"), &origin)?;
        let case_text = if sets.is_empty() {
            text.to_string()
        } else {
            format!("# {origin} with --set {}\n{}", sets.join(" --set "), text)
        };
        let base_text = toml::to_string(&table)?;
        let case = cavity_solver::case::Case::from_toml_str(&base_text, &origin)?;
        let design_mach = case.flow.mach;
        if quick {
            // Tests: the design point and one off-design Mach number.
            let off = s.nugap_machs.first().copied();
            s.machs = off.into_iter().collect();
            s.nugap_machs.truncate(1);
            // The envelope on the same two Mach numbers.
            s.envelope_machs = off.into_iter().chain([design_mach]).collect();
        }
        if !s.machs.contains(&design_mach) {
            s.machs.push(design_mach);
        }
        s.machs.sort_by(f64::total_cmp);
        s.machs.dedup();
        let chain = Chain {
            l_over_d: case.geometry.l_over_d,
            sample_dt: case.time.sample_dt,
            base: case,
            case_text,
            files: ChainFiles::new(&s),
            s,
            exe: std::env::current_exe().context("cannot find the cavity executable")?,
            design_mach,
        };
        // Every run's case is valid before anything runs (M >= 1, say).
        for &m in &chain.s.machs {
            let text = chain.case_for(m, chain.s.open_t, None);
            cavity_solver::case::Case::from_toml_str(&text, &origin)
                .with_context(|| format!("[reproduce] machs: M = {m}"))?;
        }
        Ok(chain)
    }

    pub fn settings_json(&self) -> Value {
        serde_json::to_value(&self.s).expect("settings serialize")
    }

    pub(super) fn noise_std(&self) -> f64 {
        self.s.noise_var.sqrt()
    }

    pub(super) fn samples(&self, t: f64) -> usize {
        (t / self.sample_dt).round() as usize
    }

    /// St per unit frequency: St = f L / U = f (L/D) / M.
    pub(super) fn st(&self, mach: f64) -> f64 {
        self.l_over_d / mach
    }

    pub(super) fn base_name(&self) -> String {
        self.case_text
            .lines()
            .next()
            .unwrap_or("")
            .trim_start_matches('#')
            .trim()
            .chars()
            .take(60)
            .collect()
    }

    /// The actuator L(s) of `[reproduce] actuator` at the chain's sample
    /// time: what stands before a flow-only model in the design plant.
    pub(super) fn actuator(&self) -> Result<cavity_control::StateSpace> {
        let [wn, zeta, k] = self.s.actuator;
        Ok(cavity_control::StateSpace::actuator(
            wn,
            zeta,
            k,
            self.sample_dt,
        )?)
    }

    pub(super) fn welch(&self) -> WelchOptions {
        crate::workflow::pipelines::spectra::welch(self.s.segment)
    }

    /// Runs the chain's stages into `dir` (see [`run_stages`]). The input's
    /// settings leave out `jobs`: it changes how runs share the cores, not
    /// what they give, so one job per stage on a cluster (`--jobs`) resumes
    /// the same reproduction.
    pub fn run(&self, dir: &Path, sel: &Selection) -> Result<Value> {
        let mut settings = self.settings_json();
        if let Some(o) = settings.as_object_mut() {
            o.remove("jobs");
        }
        let input = serde_json::to_value(Input {
            case: &self.case_text,
            settings,
        })?;
        run_stages(self, dir, &input, &stages(), sel)
    }
}

/// input.json: what a chain directory was made from (a rerun with another
/// input is refused).
#[derive(serde::Serialize)]
struct Input<'a> {
    case: &'a str,
    settings: Value,
}

// long: the stage list, one entry per stage in run order; a table reads best whole.
pub fn stages() -> Vec<Stage<Chain>> {
    vec![
        Stage {
            name: "open_loop",
            title: "Uncontrolled runs to the limit cycle: spectra and Strouhal peaks",
            run: stages::open_loop,
            width: |c: &Chain| c.s.machs.len(),
        },
        Stage {
            name: "phasor",
            title: "Dynamic phasor on: the oscillation dies (Fig. 4b)",
            run: stages::phasor,
            width: |_: &Chain| 1,
        },
        Stage {
            name: "linearity",
            title: "Closed-loop broadband forcing: linearity check",
            run: stages::linearity,
            width: |_: &Chain| stages::LINEARITY_RUNS,
        },
        Stage {
            name: "identification",
            title: "Identification: OCID, ERA, Hankel singular values (Fig. 5)",
            run: stages::identification,
            width: |c: &Chain| 1 + usize::from(!c.s.refine && c.s.validation_seed != 0),
        },
        Stage {
            name: "reidentification",
            title: "Identification again, in the pilot regulator's loop (refine = true)",
            run: stages::reidentification,
            width: |c: &Chain| {
                if c.s.refine {
                    stages::LINEARITY_RUNS
                } else {
                    0
                }
            },
        },
        Stage {
            name: "design",
            title: "LQG design on the small model with the actuator (Fig. 6)",
            run: stages::design,
            width: in_process,
        },
        Stage {
            name: "closed_loop_design",
            title: "The regulator switched on at the design point (Fig. 7)",
            run: stages::closed_design,
            width: |_: &Chain| 1,
        },
        Stage {
            name: "closed_loop_mach",
            title: "The same regulator at the other Mach numbers (Fig. 8)",
            run: stages::closed_mach,
            width: |c: &Chain| c.s.machs.len().saturating_sub(1),
        },
        Stage {
            name: "spectra",
            title: "Open- against closed-loop spectra, peak reduction (Fig. 9)",
            run: stages::spectra,
            width: in_process,
        },
        Stage {
            name: "nu_gap",
            title: "Off-design identification and the nu-gap to the design model",
            run: stages::nu_gap,
            width: |c: &Chain| c.s.nugap_machs.len(),
        },
        Stage {
            name: "robust",
            title: "Beyond the paper: an H-infinity loop-shaping regulator at every Mach number",
            run: stages::robust,
            width: |c: &Chain| if c.s.robust { c.s.machs.len() } else { 0 },
        },
        Stage {
            name: "envelope_models",
            title: "The envelope: a model at every grid Mach number, in the loop of a regulator that holds it",
            run: stages::envelope_models,
            width: |c: &Chain| {
                if c.s.envelope {
                    2 * c.s.envelope_machs.len()
                } else {
                    0
                }
            },
        },
        Stage {
            name: "envelope_map",
            title: "The envelope's nu-gap map, margins and measured uncertainty",
            run: stages::envelope_map,
            width: in_process,
        },
        Stage {
            name: "envelope_family",
            title: "A certified family of loop-shaping regulators, designed from the models",
            run: stages::envelope_family,
            width: in_process,
        },
        Stage {
            name: "envelope_dns",
            title: "Each family regulator in the DNS at every grid Mach number it claims",
            run: stages::envelope_dns,
            width: |c: &Chain| {
                if c.s.envelope {
                    2 * c.s.envelope_machs.len()
                } else {
                    0
                }
            },
        },
    ]
}

/// Where the stabilized loop's forcing runs start from.
pub(super) fn stabilized_start(ch: &Chain, dir: &Path) -> Result<PathBuf> {
    if ch.s.stabilizer == Stabilizer::None {
        ch.checkpoint(dir, &run_names::open(ch.design_mach))
    } else {
        ch.checkpoint(dir, "phasor")
    }
}

pub(super) fn forcing_std(ch: &Chain, dir: &Path) -> Result<f64> {
    #[derive(serde::Deserialize)]
    struct Linearity {
        forcing_std: f64,
    }
    let p = dir.join(ch.files.linearity());
    let l: Linearity = serde_json::from_value(read_json(&p)?)
        .with_context(|| format!("{}: no forcing_std", p.display()))?;
    Ok(l.forcing_std)
}

pub(super) fn lqg_options(ch: &Chain) -> LqgOptions {
    let [wn, zeta, k] = ch.s.actuator;
    LqgOptions {
        qx_output: None,
        qu: ch.s.qu,
        noise_var: ch.s.noise_var,
        process_var: ch.s.process_var,
        actuator: Some(Actuator { wn, zeta, k }),
    }
}
