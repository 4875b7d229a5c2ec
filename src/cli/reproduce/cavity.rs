//! The paper's Section 4 on the cavity DNS (issue 5), as nine stages of the
//! runner in `mod.rs`. Nondimensional units throughout: time in D/a_inf,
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

use super::rijke::{
    bode_curves, col, log_freqs, markov_of, median, read_json, siso, stability_margin, unwrap_deg,
};
use super::{Stage, StageResult};
use crate::cli::spectrum::{limit_cycle_time, refined_freq};
use crate::cli::sweep::{is_complete, record_status};
use anyhow::{Context, Result, anyhow, bail};
use cavity::plot::{Curve, bars_log, bode, lines};
use cavity_control::controller_io::ControllerFile;
use cavity_control::era::{EraOptions, era};
use cavity_control::linearity;
use cavity_control::lqg::{self, Actuator, LqgOptions};
use cavity_control::margins;
use cavity_control::model_io::ModelFile;
use cavity_control::nugap::nu_gap;
use cavity_control::okid::{OkidOptions, ocid_indirect, okid};
use cavity_control::spectral::{self, WelchOptions, find_peaks, psd, to_db};
use cavity_control::{StateSpace, TimeSeries};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use std::collections::{BTreeMap, VecDeque};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The chain's settings: the case's `[reproduce]` table. Times in D/a_inf.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Settings {
    /// Mach numbers of the open-loop runs and of the regulator sweep (the
    /// case's own Mach number, the design point, is always included).
    pub machs: Vec<f64>,
    /// DNS runs at a time (each gets cores / jobs threads).
    pub jobs: usize,
    /// Open-loop run length: start to the limit cycle, where branches start.
    pub open_t: f64,
    /// Measurement noise variance, (rho_inf a_inf^2)^2 (the paper's 7.5e-7).
    pub noise_var: f64,
    pub noise_seed: u64,
    /// "dynamic_phasor" (the paper's stabilizer) or "none" (an open-loop
    /// stable case: identify with OKID from open-loop forcing).
    pub stabilizer: String,
    /// Dynamic-phasor modes, as in `[control.feedback]` (frequencies in
    /// cycles per D/a_inf).
    pub phasor_modes: Vec<toml::Table>,
    /// Phasor switch-on time in its branch (warm start before it).
    pub phasor_t_on: f64,
    /// Phasor branch length.
    pub phasor_t: f64,
    /// White-noise forcing std (body-force amplitude) and optional band
    /// (a_inf/D; default: white up to the Nyquist frequency). OKID/OCID
    /// need broadband input: with a band-limited forcing the Markov
    /// parameters are undetermined out of band (measured: the 8-state model
    /// then sits at St 14, outside a [0.02, 1] band).
    pub forcing_std: f64,
    pub forcing_band: Option<[f64; 2]>,
    /// Where models and the spectral estimate are compared (a_inf/D).
    pub fit_band: [f64; 2],
    /// OCID route: "indirect" (through the closed loop from uw,
    /// `okid::ocid_indirect`) or "direct" (y on the measured u).
    pub ocid: String,
    /// Length of each linearity run, and the largest relative error accepted.
    pub lin_t: f64,
    pub lin_tol: f64,
    /// Halvings of the forcing std tried before giving up.
    pub lin_tries: usize,
    /// Identification record length (the first linearity run, continued),
    /// and the start of it left out of the fit (the stabilizer's restart).
    pub id_t: f64,
    pub id_skip: f64,
    /// Switch-on time of the fresh phasor in each forcing run (stages 3
    /// and 4), warm-started before it. 0 = on at once, cold: its filters then
    /// ring on the absolute pressure for a while (uf std 0.8 over the first
    /// 10 time units on the tiny case); the default chain in README ran so.
    pub forcing_phasor_t_on: f64,
    /// Switch-on time of the regulator in the stage-9 forcing runs (an
    /// open-loop stretch first; on the tiny case, OCID on the LQG-held
    /// loop alone blew up).
    pub nugap_lqg_t_on: f64,
    pub observer_order: usize,
    pub n_markov: usize,
    /// ERA orders: the large model and the design model.
    pub orders: [usize; 2],
    /// LQG: J = sum y^2 + qu u^2, process noise variance at the input.
    pub qu: f64,
    pub process_var: f64,
    /// Actuator L(s): [omega (rad per D/a_inf), zeta, gain].
    pub actuator: [f64; 3],
    /// Regulator switch-on time in its branch, and the branch length.
    pub lqg_t_on: f64,
    pub closed_t: f64,
    /// Closed-loop spectra start this long after switch-on.
    pub settle_t: f64,
    /// Window of the moving RMS for "at the noise level".
    pub noise_window: f64,
    /// Welch segment length (samples) of every spectrum of the chain.
    pub segment: usize,
    /// Off-design Mach numbers identified in stage 9, record length, order.
    pub nugap_machs: Vec<f64>,
    pub nugap_t: f64,
    pub nugap_order: usize,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            machs: vec![0.4, 0.5, 0.6, 0.7, 0.8],
            jobs: 2,
            open_t: 130.0,
            noise_var: 7.5e-7,
            noise_seed: 1,
            stabilizer: "dynamic_phasor".into(),
            phasor_modes: Vec::new(),
            phasor_t_on: 20.0,
            phasor_t: 100.0,
            forcing_std: 2e-2,
            forcing_band: None,
            fit_band: [0.02, 1.0],
            ocid: "indirect".into(),
            lin_t: 40.0,
            lin_tol: 0.1,
            lin_tries: 3,
            id_t: 300.0,
            id_skip: 10.0,
            forcing_phasor_t_on: 0.0,
            nugap_lqg_t_on: 0.0,
            observer_order: 100,
            n_markov: 400,
            orders: [140, 8],
            qu: 2.5e-3,
            process_var: 1e-4,
            // The paper's omega_L as printed (2 pi rounded: f_L = 1.0).
            #[allow(clippy::approx_constant)]
            actuator: [6.28, 0.3, 1.0],
            lqg_t_on: 5.0,
            closed_t: 100.0,
            settle_t: 40.0,
            noise_window: 10.0,
            segment: 256,
            nugap_machs: vec![0.5, 0.7],
            nugap_t: 150.0,
            nugap_order: 10,
        }
    }
}

pub struct Chain {
    /// The case without `[reproduce]` (after --set).
    base: toml::Table,
    /// The effective case text (after --set), for input.json.
    pub case_text: String,
    pub s: Settings,
    exe: PathBuf,
    design_mach: f64,
    l_over_d: f64,
    sample_dt: f64,
}

/// How a DNS run of the chain starts.
enum Start {
    Fresh,
    /// `--initial CKPT`: a new run from that flow.
    Initial(PathBuf),
    /// `--restart CKPT` of another directory: continue that run (same case
    /// but t_end), its record copied.
    Continue(PathBuf),
}

struct Run {
    name: String,
    case: String,
    start: Start,
}

fn num(t: &toml::Table, table: &str, key: &str) -> Option<f64> {
    let v = t.get(table)?.get(key)?;
    v.as_float().or_else(|| v.as_integer().map(|i| i as f64))
}

fn set(t: &mut toml::Table, table: &str, key: &str, v: toml::Value) {
    let e = t
        .entry(table.to_string())
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    if let toml::Value::Table(tt) = e {
        tt.insert(key.to_string(), v);
    }
}

/// A finite number above zero (NaN is not).
fn positive(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

fn mach_label(m: f64) -> String {
    format!("M{m}")
}

impl Chain {
    pub fn load(path: &Path, text: &str, sets: &[String], quick: bool) -> Result<Self> {
        let origin = path.display().to_string();
        let mut table: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| anyhow!("{origin}: {e}"))?;
        for s in sets {
            cavity::workflow::case::apply_set(&mut table, s)?;
        }
        if table.contains_key("control") {
            bail!(
                "{origin}: [control]: `cavity reproduce` builds the control loop of every stage \
                 itself; give it a case without a [control] table"
            );
        }
        let mut s: Settings = match table.remove("reproduce") {
            Some(v) => v
                .try_into()
                .map_err(|e: toml::de::Error| anyhow!("{origin}: [reproduce]: {e}"))?,
            None => Settings::default(),
        };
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
        }
        if !s.machs.contains(&design_mach) {
            s.machs.push(design_mach);
        }
        s.machs.sort_by(f64::total_cmp);
        s.machs.dedup();
        let errs: Vec<String> = [
            ("jobs", s.jobs == 0),
            ("open_t", !positive(s.open_t)),
            ("noise_var", !positive(s.noise_var)),
            ("forcing_std", !positive(s.forcing_std)),
            ("lin_t", !positive(s.lin_t)),
            ("id_t", !positive(s.id_t - s.lin_t)),
            ("closed_t", !positive(s.closed_t - s.lqg_t_on - s.settle_t)),
            ("orders", s.orders[1] == 0 || s.orders[0] < s.orders[1]),
            ("segment", s.segment < 16),
        ]
        .iter()
        .filter(|(_, bad)| *bad)
        .map(|(k, _)| k.to_string())
        .collect();
        if !errs.is_empty() {
            bail!(
                "{origin}: [reproduce]: bad value of {} (jobs >= 1, positive times and std, \
                 id_t > lin_t, closed_t > lqg_t_on + settle_t, orders = [large, small] with \
                 large >= small >= 1, segment >= 16)",
                errs.join(", ")
            );
        }
        if !matches!(s.ocid.as_str(), "indirect" | "direct") {
            bail!(
                "{origin}: [reproduce]: ocid = {:?}: expected \"indirect\" or \"direct\"",
                s.ocid
            );
        }
        match s.stabilizer.as_str() {
            "dynamic_phasor" if s.phasor_modes.is_empty() => bail!(
                "{origin}: [reproduce]: phasor_modes is empty; give the dynamic phasor's modes \
                 ([{{ freq, gain, phase_deg }}]) or stabilizer = \"none\""
            ),
            "dynamic_phasor" | "none" => {}
            other => bail!(
                "{origin}: [reproduce]: stabilizer = {other:?}: expected \"dynamic_phasor\" or \
                 \"none\""
            ),
        }
        let chain = Chain {
            l_over_d: case.geometry.l_over_d,
            sample_dt: case.time.sample_dt,
            base: table,
            case_text,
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

    fn noise_std(&self) -> f64 {
        self.s.noise_var.sqrt()
    }

    fn samples(&self, t: f64) -> usize {
        (t / self.sample_dt).round() as usize
    }

    /// St per unit frequency: St = f L / U = f (L/D) / M.
    fn st(&self, mach: f64) -> f64 {
        self.l_over_d / mach
    }

    /// A run's case text: the base case at Mach `mach`, run to `t_end`, with
    /// `[control]` and checkpoints every 10 time units at most.
    fn case_for(&self, mach: f64, t_end: f64, control: Option<toml::Table>) -> String {
        let mut t = self.base.clone();
        set(&mut t, "flow", "mach", toml::Value::Float(mach));
        set(&mut t, "time", "t_end", toml::Value::Float(t_end));
        let ck = num(&t, "output", "checkpoint_dt")
            .unwrap_or(f64::INFINITY)
            .min(10.0);
        set(&mut t, "output", "checkpoint_dt", toml::Value::Float(ck));
        if let Some(toml::Value::Table(o)) = t.get_mut("output") {
            o.remove("snapshot_dt");
        }
        if let Some(c) = control {
            t.insert("control".into(), toml::Value::Table(c));
        }
        format!(
            "# written by cavity reproduce (case {} at M = {mach})\n{}",
            self.base_name(),
            toml::to_string(&t).expect("a TOML table serializes")
        )
    }

    fn base_name(&self) -> String {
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

    fn noise_table(&self) -> toml::Table {
        let mut t = toml::Table::new();
        t.insert("variance".into(), self.s.noise_var.into());
        t.insert("seed".into(), (self.s.noise_seed as i64).into());
        t
    }

    fn phasor_table(&self, t_on: f64) -> toml::Table {
        let mut f = toml::Table::new();
        f.insert("kind".into(), "dynamic_phasor".into());
        f.insert("t_on".into(), t_on.into());
        f.insert("warm_start".into(), true.into());
        f.insert(
            "modes".into(),
            toml::Value::Array(
                self.s
                    .phasor_modes
                    .iter()
                    .cloned()
                    .map(toml::Value::Table)
                    .collect(),
            ),
        );
        f
    }

    /// `[control]` of the stabilized loop: noise and the stabilizer (none
    /// for an open-loop stable case).
    fn stabilized_control(&self, t_on: f64) -> toml::Table {
        let mut c = toml::Table::new();
        c.insert("noise".into(), toml::Value::Table(self.noise_table()));
        if self.s.stabilizer == "dynamic_phasor" {
            c.insert(
                "feedback".into(),
                toml::Value::Table(self.phasor_table(t_on)),
            );
        }
        c
    }

    /// `[control]` of an LQG run: noise, the actuator, the regulator file.
    fn lqg_control(&self, dir: &Path, t_on: f64) -> Result<toml::Table> {
        let mut c = toml::Table::new();
        c.insert("noise".into(), toml::Value::Table(self.noise_table()));
        let [omega, zeta, gain] = self.s.actuator;
        let mut a = toml::Table::new();
        a.insert("gain".into(), gain.into());
        a.insert("omega".into(), omega.into());
        a.insert("zeta".into(), zeta.into());
        c.insert("actuator".into(), toml::Value::Table(a));
        let file = std::path::absolute(dir.join(self.lqg_file()))?;
        let mut f = toml::Table::new();
        f.insert("kind".into(), "lti".into());
        f.insert("file".into(), file.display().to_string().into());
        f.insert("t_on".into(), t_on.into());
        c.insert("feedback".into(), toml::Value::Table(f));
        Ok(c)
    }

    fn lqg_file(&self) -> String {
        format!("lqg-{}.h5", self.s.orders[1])
    }

    /// White-noise components [(std, seed)] of a forcing table.
    fn forcing(&self, comps: &[(f64, u64)], duration: f64) -> toml::Table {
        let mut f = toml::Table::new();
        f.insert("amplitude".into(), 1.0.into());
        let list = comps
            .iter()
            .map(|&(std, seed)| {
                let mut c = toml::Table::new();
                c.insert("kind".into(), "white_noise".into());
                c.insert("std".into(), std.into());
                if let Some([lo, hi]) = self.s.forcing_band {
                    c.insert(
                        "band".into(),
                        toml::Value::Array(vec![lo.into(), hi.into()]),
                    );
                }
                c.insert("seed".into(), (seed as i64).into());
                c.insert("t_start".into(), 0.0.into());
                c.insert("duration".into(), duration.into());
                toml::Value::Table(c)
            })
            .collect();
        f.insert("components".into(), toml::Value::Array(list));
        f
    }

    /// Runs the DNS runs (`jobs` at a time), skipping finished ones and
    /// restarting unfinished ones from their checkpoints.
    fn run_all(&self, dir: &Path, runs: Vec<Run>) -> Result<()> {
        let jobs = self.s.jobs.min(runs.len()).max(1);
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let threads = std::env::var("RAYON_NUM_THREADS")
            .ok()
            .unwrap_or_else(|| (cores / jobs).max(1).to_string());
        let mut queue: VecDeque<Run> = runs.into();
        let mut active: Vec<(Child, String, Instant)> = Vec::new();
        let mut failed = Vec::new();
        loop {
            while active.len() < jobs
                && let Some(r) = queue.pop_front()
            {
                if let Some(child) = self.start(dir, &r, &threads)? {
                    active.push((child, r.name, Instant::now()));
                }
            }
            if active.is_empty() {
                break;
            }
            std::thread::sleep(Duration::from_millis(200));
            let mut i = 0;
            while i < active.len() {
                if let Some(st) = active[i].0.try_wait()? {
                    let (_, name, t0) = active.swap_remove(i);
                    let log = dir.join("runs").join(&name).join("log.txt");
                    if st.success() {
                        eprintln!("  run {name}: done in {:.0} s", t0.elapsed().as_secs_f64());
                    } else {
                        let last = std::fs::read_to_string(&log)
                            .ok()
                            .and_then(|t| {
                                t.lines()
                                    .rev()
                                    .find(|l| !l.trim().is_empty())
                                    .map(str::to_string)
                            })
                            .unwrap_or_default();
                        eprintln!("  run {name}: FAILED ({last})");
                        failed.push(format!("{name} ({}: {last})", log.display()));
                    }
                } else {
                    i += 1;
                }
            }
        }
        if !failed.is_empty() {
            bail!("DNS run(s) failed: {}", failed.join("; "));
        }
        Ok(())
    }

    fn start(&self, dir: &Path, r: &Run, threads: &str) -> Result<Option<Child>> {
        let rd = dir.join("runs").join(&r.name);
        std::fs::create_dir_all(&rd).with_context(|| format!("cannot create {}", rd.display()))?;
        let case_path = rd.join("case.toml");
        let same = std::fs::read_to_string(&case_path).ok().as_deref() == Some(r.case.as_str());
        if same && record_status(&rd).is_some_and(|s| !s.is_empty() && is_complete(&s)) {
            eprintln!("  run {}: complete before, skipped", r.name);
            return Ok(None);
        }
        let own = rd.join("checkpoint.h5");
        // A run of the same case but a later t_end (a longer setting) is
        // continued from its checkpoint, not run again.
        let extend = !same
            && own.exists()
            && std::fs::read_to_string(&case_path)
                .ok()
                .is_some_and(|old| cavity_solver::checkpoint::same_physics(&old, &r.case).is_ok());
        if !same {
            super::write_atomic(&case_path, &r.case)?;
        }
        let log_path = rd.join("log.txt");
        let mut log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log_path)
            .with_context(|| format!("cannot open {}", log_path.display()))?;
        let mut cmd = Command::new(&self.exe);
        cmd.arg("run").arg(&case_path).arg("--out").arg(&rd);
        let how = if (same || extend) && own.exists() {
            cmd.arg("--restart").arg(&own);
            if extend {
                "extended from its checkpoint"
            } else {
                "restarted from its checkpoint"
            }
        } else {
            match &r.start {
                Start::Fresh => "started",
                Start::Initial(p) => {
                    cmd.arg("--initial").arg(p);
                    "started from a checkpoint"
                }
                Start::Continue(p) => {
                    // A fresh directory: the record comes along from beside p.
                    let _ = std::fs::remove_file(rd.join("probes.h5"));
                    cmd.arg("--restart").arg(p);
                    "continued from another run"
                }
            }
        };
        writeln!(log, "# cavity reproduce: {cmd:?}")?;
        eprintln!("  run {}: {how} ({threads} thread(s))", r.name);
        let child = cmd
            .env("RAYON_NUM_THREADS", threads)
            .stdin(Stdio::null())
            .stdout(log.try_clone()?)
            .stderr(log)
            .spawn()
            .with_context(|| format!("cannot start {}", self.exe.display()))?;
        Ok(Some(child))
    }

    fn record(&self, dir: &Path, name: &str) -> Result<TimeSeries> {
        let p = dir.join("runs").join(name).join("probes.h5");
        TimeSeries::read(&p).with_context(|| format!("cannot read {}", p.display()))
    }

    fn checkpoint(&self, dir: &Path, name: &str) -> Result<PathBuf> {
        Ok(std::path::absolute(
            dir.join("runs").join(name).join("checkpoint.h5"),
        )?)
    }

    fn welch(&self) -> WelchOptions {
        WelchOptions {
            segment_len: self.s.segment,
            ..WelchOptions::default()
        }
    }
}

pub fn stages() -> Vec<Stage<Chain>> {
    vec![
        Stage {
            name: "open_loop",
            title: "1. Uncontrolled runs to the limit cycle: spectra and Strouhal peaks",
            run: open_loop,
        },
        Stage {
            name: "phasor",
            title: "2. Dynamic phasor on: the oscillation dies (Fig. 4b)",
            run: phasor,
        },
        Stage {
            name: "linearity",
            title: "3. Closed-loop broadband forcing: linearity check",
            run: linearity_stage,
        },
        Stage {
            name: "identification",
            title: "4. Identification: OCID, ERA, Hankel singular values (Fig. 5)",
            run: identification,
        },
        Stage {
            name: "design",
            title: "5. LQG design on the small model with the actuator (Fig. 6)",
            run: design,
        },
        Stage {
            name: "closed_loop_design",
            title: "6. The regulator switched on at the design point (Fig. 7)",
            run: closed_design,
        },
        Stage {
            name: "closed_loop_mach",
            title: "7. The same regulator at the other Mach numbers (Fig. 8)",
            run: closed_mach,
        },
        Stage {
            name: "spectra",
            title: "8. Open- against closed-loop spectra, peak reduction (Fig. 9)",
            run: spectra_stage,
        },
        Stage {
            name: "nu_gap",
            title: "9. Off-design identification and the nu-gap to the design model",
            run: nu_gap_stage,
        },
    ]
}

fn open_name(m: f64) -> String {
    format!("open-{}", mach_label(m))
}
fn closed_name(m: f64) -> String {
    format!("closed-{}", mach_label(m))
}

struct Peaks {
    st: Vec<f64>,
    freq: Vec<f64>,
    levels_db: Vec<f64>,
    spectrum: spectral::Spectrum,
}

/// Welch spectrum of the sensor samples `x` and its two strongest peaks.
fn peaks(ch: &Chain, x: &[f64], mach: f64) -> Result<Peaks> {
    let spec = psd(x, ch.sample_dt, &ch.welch())?;
    let found = find_peaks(&spec.freq, &spec.value, 2);
    let freq: Vec<f64> = found
        .iter()
        .map(|p| refined_freq(&spec.freq, &spec.value, p.index))
        .collect();
    Ok(Peaks {
        st: freq.iter().map(|f| f * ch.st(mach)).collect(),
        levels_db: found.iter().map(|p| to_db(p.value)).collect(),
        freq,
        spectrum: spec,
    })
}

/// The open-loop record of one Mach number after its limit-cycle time.
struct OpenLoop {
    ts: TimeSeries,
    /// Moving-RMS saturation time (None: not saturated).
    limit_cycle_t: Option<f64>,
    /// First sample of the analysed part.
    first: usize,
}

fn open_loop_record(ch: &Chain, dir: &Path, m: f64) -> Result<OpenLoop> {
    let ts = ch.record(dir, &open_name(m))?;
    let y = col(&ts, "y");
    let time = ts.time.to_vec();
    let w = ch.samples(20.0).min(y.len() / 4).max(2);
    let lc = limit_cycle_time(&time, &y, w);
    // The analysed part: from the limit cycle, but at least the last
    // third of the run (a run still growing gives its last third).
    let last_third = 2 * y.len() / 3;
    let first = lc
        .map(|t| ((t / ch.sample_dt).round() as usize).min(last_third))
        .unwrap_or(last_third);
    Ok(OpenLoop {
        ts,
        limit_cycle_t: lc,
        first,
    })
}

fn open_loop(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let runs =
        ch.s.machs
            .iter()
            .map(|&m| Run {
                name: open_name(m),
                case: ch.case_for(m, ch.s.open_t, None),
                start: Start::Fresh,
            })
            .collect();
    ch.run_all(dir, runs)?;
    let mut rows = Vec::new();
    let mut curves = Vec::new();
    let mut md = String::from(
        "| M | limit cycle at t | RMS | St 1 | dB 1 | St 2 | dB 2 |\n|---|---|---|---|---|---|---|\n",
    );
    let mut design = json!({});
    for &m in &ch.s.machs {
        let ol = open_loop_record(ch, dir, m)?;
        let y = col(&ol.ts, "y");
        let x = &y[ol.first..];
        let mean = x.iter().sum::<f64>() / x.len() as f64;
        let r = std_dev(x);
        let p = peaks(ch, x, m)?;
        let row = json!({
            "mach": m,
            "limit_cycle_time": ol.limit_cycle_t,
            "analysed_from": ol.first as f64 * ch.sample_dt,
            "rms": r,
            "mean": mean,
            "st_peaks": p.st,
            "freq_peaks": p.freq,
            "levels_db": p.levels_db,
        });
        let cell = |v: &[f64], k: usize, prec: usize| {
            v.get(k).map_or("-".into(), |x| format!("{x:.prec$}"))
        };
        md.push_str(&format!(
            "| {m} | {} | {r:.3e} | {} | {} | {} | {} |\n",
            ol.limit_cycle_t
                .map_or("not saturated".into(), |t| format!("{t:.1}")),
            cell(&p.st, 0, 3),
            cell(&p.levels_db, 0, 1),
            cell(&p.st, 1, 3),
            cell(&p.levels_db, 1, 1),
        ));
        curves.push(Curve::new(
            format!("M = {m}"),
            p.spectrum.freq.iter().map(|f| f * ch.st(m)).collect(),
            p.spectrum.value.iter().map(|v| to_db(*v)).collect(),
        ));
        if m == ch.design_mach {
            design = row.clone();
            lines(
                &dir.join("open_loop_trace.png"),
                &format!("Uncontrolled sensor pressure, M = {m}"),
                "t (D/a_inf)",
                "p - mean at (L, -D/2) (rho_inf a_inf^2)",
                false,
                false,
                &[Curve::new(
                    "p - mean",
                    ol.ts.time.to_vec(),
                    y.iter().map(|v| v - mean).collect(),
                )],
            )?;
        }
        rows.push(row);
    }
    lines(
        &dir.join("open_loop_spectra.png"),
        "Open-loop sensor spectra on the limit cycle",
        "St = f L / U",
        "PSD (dB re 1)",
        false,
        false,
        &curves,
    )?;
    md.push_str(&format!(
        "\nOpen-loop runs of {} time units from the case's initial state; spectra (Welch, {} \
         samples per segment) from the limit-cycle time (moving RMS over 20 at 90% of the last; \
         at most the last third of the run).\n\nFiles: open_loop_trace.png, \
         open_loop_spectra.png, runs/open-M*/probes.h5",
        ch.s.open_t, ch.s.segment
    ));
    Ok(StageResult {
        summary: json!({"open_loop": {
            "mach": ch.design_mach,
            "st_peaks": design["st_peaks"],
            "levels_db": design["levels_db"],
            "rms": design["rms"],
            "limit_cycle_time": design["limit_cycle_time"],
            "by_mach": rows,
        }}),
        markdown: md,
        files: vec!["open_loop_trace.png".into(), "open_loop_spectra.png".into()],
    })
}

/// Time series of a branch shifted to the open-loop run's time axis.
fn shifted_time(ts: &TimeSeries) -> Vec<f64> {
    let t0 = ts
        .attrs
        .get("initial_time")
        .and_then(|s| s.parse::<f64>().ok())
        .unwrap_or(0.0);
    ts.time.iter().map(|t| t + t0).collect()
}

/// Standard deviation (the RMS about the mean: the sensor reads the
/// absolute pressure).
fn std_dev(v: &[f64]) -> f64 {
    let m = v.iter().sum::<f64>() / v.len().max(1) as f64;
    (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

/// Moving standard deviation over `w` samples: entry k is that of samples
/// k .. k + w.
fn moving_std(y: &[f64], w: usize) -> Vec<f64> {
    if w == 0 || y.len() < w {
        return Vec::new();
    }
    // About the record mean first, so the running sums stay accurate.
    let m = y.iter().sum::<f64>() / y.len() as f64;
    let d: Vec<f64> = y.iter().map(|v| v - m).collect();
    let (mut s1, mut s2) = (0.0, 0.0);
    for v in &d[..w] {
        s1 += v;
        s2 += v * v;
    }
    let wf = w as f64;
    let var = |s1: f64, s2: f64| (s2 / wf - (s1 / wf).powi(2)).max(0.0).sqrt();
    let mut out = vec![var(s1, s2)];
    for k in w..d.len() {
        s1 += d[k] - d[k - w];
        s2 += d[k] * d[k] - d[k - w] * d[k - w];
        out.push(var(s1, s2));
    }
    out
}

fn phasor(ch: &Chain, dir: &Path) -> Result<StageResult> {
    if ch.s.stabilizer == "none" {
        return Ok(StageResult {
            summary: json!({"phasor": {"used": false}}),
            markdown: "No stabilizer: the case is open-loop stable (`stabilizer = \"none\"`)."
                .into(),
            files: vec![],
        });
    }
    let m = ch.design_mach;
    ch.run_all(
        dir,
        vec![Run {
            name: "phasor".into(),
            case: ch.case_for(
                m,
                ch.s.phasor_t,
                Some(ch.stabilized_control(ch.s.phasor_t_on)),
            ),
            start: Start::Initial(ch.checkpoint(dir, &open_name(m))?),
        }],
    )?;
    let ts = ch.record(dir, "phasor")?;
    let y = col(&ts, "y");
    let n_on = ch.samples(ch.s.phasor_t_on).min(y.len());
    let w = ch.samples(ch.s.noise_window).min(y.len());
    let lc = std_dev(&y[..n_on.max(1)]);
    let tail = std_dev(&y[y.len() - w..]);
    let sigma = ch.noise_std();
    let mr = moving_std(&y, w);
    // mr[k] is the std over samples k .. k + w.
    let ttn = (n_on..mr.len())
        .find(|&k| mr[k] <= 1.5 * sigma)
        .map(|k| (k + w) as f64 * ch.sample_dt - ch.s.phasor_t_on);
    let ol = ch.record(dir, &open_name(m))?;
    let mut t_all = ol.time.to_vec();
    let mut y_all = col(&ol, "y");
    t_all.extend(shifted_time(&ts));
    y_all.extend(&y);
    // Fluctuations about the limit cycle's mean (the sensor reads p).
    let p_mean = y_all.iter().sum::<f64>() / y_all.len() as f64;
    let y_all: Vec<f64> = y_all.iter().map(|v| v - p_mean).collect();
    let t_on_abs = ch.s.open_t + ch.s.phasor_t_on;
    lines(
        &dir.join("phasor_trace.png"),
        &format!("Dynamic phasor switched on at t = {t_on_abs} (M = {m})"),
        "t (D/a_inf)",
        "measured p - mean (rho_inf a_inf^2)",
        false,
        false,
        &[
            Curve::new("sensor", t_all, y_all),
            Curve::new(
                "switch-on",
                vec![t_on_abs, t_on_abs],
                vec![-3.0 * lc, 3.0 * lc],
            ),
        ],
    )?;
    let ratio = tail / sigma;
    Ok(StageResult {
        summary: json!({"phasor": {
            "used": true,
            "limit_cycle_rms": lc,
            "final_rms": tail,
            "noise_std": sigma,
            "final_rms_over_noise_std": ratio,
            "time_to_noise": ttn,
        }}),
        markdown: format!(
            "The dynamic phasor ({} modes) switched on at t = {} of its branch from the limit \
             cycle: the measured sensor RMS goes from {lc:.3e} to {tail:.3e} over the last {} \
             time units, {ratio:.2} x the noise std {sigma:.3e} (1 = the noise alone); at the \
             noise level (moving RMS <= 1.5 noise std) {} after switch-on.\n\nFiles: \
             phasor_trace.png, runs/phasor/probes.h5",
            ch.s.phasor_modes.len(),
            ch.s.phasor_t_on,
            ch.s.noise_window,
            ttn.map_or("never".into(), |t| format!("{t:.1} time units")),
        ),
        files: vec!["phasor_trace.png".into()],
    })
}

/// Where the stabilized loop's forcing runs start from.
fn stabilized_start(ch: &Chain, dir: &Path) -> Result<PathBuf> {
    if ch.s.stabilizer == "none" {
        ch.checkpoint(dir, &open_name(ch.design_mach))
    } else {
        ch.checkpoint(dir, "phasor")
    }
}

fn lin_name(std: f64, what: &str) -> String {
    format!("lin-{std:e}-{what}")
}

fn linearity_stage(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let m = ch.design_mach;
    let from = stabilized_start(ch, dir)?;
    let a = 2.0;
    let mut std = ch.s.forcing_std;
    let mut tried = Vec::new();
    let n = ch.samples(ch.s.lin_t);
    let run = |name: String, comps: &[(f64, u64)], t_end: f64| Run {
        name,
        // Forcing windows are as long as the identification run, so the
        // first linearity run can be continued into it (same case).
        case: ch.case_for(
            m,
            t_end,
            Some({
                let mut c = ch.stabilized_control(ch.s.forcing_phasor_t_on);
                if !comps.is_empty() {
                    c.insert(
                        "forcing".into(),
                        toml::Value::Table(ch.forcing(comps, ch.s.id_t)),
                    );
                }
                c
            }),
        ),
        start: Start::Initial(from.clone()),
    };
    let (lin, std) = loop {
        let specs: [(&str, Vec<(f64, u64)>); 5] = [
            ("zero", vec![]),
            ("u1", vec![(std, 21)]),
            ("u2", vec![(std, 22)]),
            ("sum", vec![(std, 21), (std, 22)]),
            ("scaled", vec![(a * std, 21)]),
        ];
        ch.run_all(
            dir,
            specs
                .iter()
                .map(|(w, c)| run(lin_name(std, w), c, ch.s.lin_t))
                .collect(),
        )?;
        let y = |w: &str| -> Result<Vec<f64>> {
            let ts = ch.record(dir, &lin_name(std, w))?;
            let v = col(&ts, "y");
            if v.len() < n {
                bail!("{}: {} samples, expected {n}", lin_name(std, w), v.len());
            }
            Ok(v[..n].to_vec())
        };
        let y0 = y("zero")?;
        let forced = |w: &str| -> Result<Vec<f64>> {
            Ok(y(w)?.iter().zip(&y0).map(|(a, b)| a - b).collect())
        };
        let l = linearity::check(
            &forced("u1")?,
            &forced("u2")?,
            &forced("sum")?,
            &forced("scaled")?,
            a,
        )?;
        tried.push(json!({"forcing_std": std, "additivity_err": l.additivity_err, "homogeneity_err": l.homogeneity_err}));
        if l.additivity_err.max(l.homogeneity_err) < ch.s.lin_tol || tried.len() > ch.s.lin_tries {
            break (l, std);
        }
        std /= 2.0;
    };
    if lin.additivity_err.max(lin.homogeneity_err) >= ch.s.lin_tol {
        bail!(
            "the linearity check does not hold down to a forcing std of {std:e}: {tried:?} \
             (tolerance {})",
            ch.s.lin_tol
        );
    }
    std::fs::write(
        dir.join("linearity.json"),
        serde_json::to_string_pretty(&json!({"forcing_std": std, "tried": tried}))?,
    )?;
    Ok(StageResult {
        summary: json!({"identification": {"linearity": {
            "additivity_err": lin.additivity_err,
            "homogeneity_err": lin.homogeneity_err,
            "forcing_std": std,
            "scale": a,
            "tolerance": ch.s.lin_tol,
            "record_t": ch.s.lin_t,
            "tried": tried,
        }}}),
        markdown: format!(
            "White-noise forcing uw (std {std:e}, band {} a_inf/D) of the \
             stabilized loop at M = {m}, every run from the same stabilized state with the same \
             noise seed; responses y(u) - y(0) over {} time units: additivity error {:.2e} \
             (u1, u2 of seeds 21, 22 and their sum), homogeneity error {:.2e} (u1 and {a} u1), \
             tolerance {}. Tried: {}.\n\nFiles: linearity.json, runs/lin-*",
            ch.s.forcing_band
                .map_or("up to Nyquist".to_string(), |b| format!("{b:?}")),
            ch.s.lin_t,
            lin.additivity_err,
            lin.homogeneity_err,
            ch.s.lin_tol,
            tried
                .iter()
                .map(|t| format!(
                    "std {:e}: {:.2e} / {:.2e}",
                    t["forcing_std"].as_f64().unwrap_or(0.0),
                    t["additivity_err"].as_f64().unwrap_or(0.0),
                    t["homogeneity_err"].as_f64().unwrap_or(0.0)
                ))
                .collect::<Vec<_>>()
                .join("; ")
        ),
        files: vec!["linearity.json".into()],
    })
}

/// The sensor column and the rows from `skip` on, for OCID/OKID.
fn fit_record(ts: &TimeSeries, skip: usize) -> TimeSeries {
    use ndarray::s;
    let rows = |a: &ndarray::Array2<f64>| a.slice(s![skip.., ..]).to_owned();
    TimeSeries {
        dt: ts.dt,
        time: ts.time.slice(s![skip..]).to_owned(),
        y: ts.y.slice(s![skip.., 0..1]).to_owned(),
        u: rows(&ts.u),
        uw: ts.uw.as_ref().map(rows),
        uf: ts.uf.as_ref().map(rows),
        attrs: BTreeMap::new(),
    }
}

/// Plant Markov parameters of a record: OCID with a feedback in the loop,
/// OKID from u without one.
fn plant_markov(
    ch: &Chain,
    ts: &TimeSeries,
    p: usize,
    k: usize,
) -> Result<(ndarray::Array3<f64>, f64, &'static str)> {
    let closed = ts
        .uf
        .as_ref()
        .is_some_and(|uf| uf.iter().any(|v| *v != 0.0));
    let opt = OkidOptions {
        observer_order: p,
        n_markov: k,
        remove_mean: true,
    };
    if closed && ch.s.ocid == "direct" {
        let (mk, rel) = markov_of(ts, p, k)?;
        Ok((mk, rel, "ocid"))
    } else if closed {
        let r = ocid_indirect(
            &ts.y,
            ts.uw.as_ref().context("closed-loop record without uw")?,
            ts.uf.as_ref().context("closed-loop record without uf")?,
            &opt,
        )?;
        Ok((r.plant.markov, r.plant.relative_residual, "ocid"))
    } else {
        let r = okid(&ts.u, &ts.y, &opt)?;
        Ok((r.markov, r.relative_residual, "okid"))
    }
}

fn write_model(
    path: &Path,
    r: &cavity_control::era::EraResult,
    markov: &ndarray::Array3<f64>,
    method: &str,
    source: &str,
    y_mean: f64,
    p: usize,
) -> Result<()> {
    let mut attrs = BTreeMap::new();
    attrs.insert("method".into(), method.into());
    attrs.insert("source".into(), source.into());
    attrs.insert("observer_order".into(), p.to_string());
    attrs.insert("hinf_bound".into(), format!("{:e}", r.hinf_bound));
    attrs.insert("y_mean".into(), format!("{y_mean:e}"));
    attrs.insert(
        "units".into(),
        "u: body-force amplitude, y: sensor pressure in rho_inf a_inf^2, dt in D/a_inf".into(),
    );
    ModelFile {
        sys: r.sys.clone(),
        hankel_singular_values: r.hankel_singular_values.clone(),
        markov: markov.clone(),
        attrs,
    }
    .write(path)?;
    Ok(())
}

fn forcing_std(dir: &Path) -> Result<f64> {
    read_json(&dir.join("linearity.json"))?["forcing_std"]
        .as_f64()
        .context("linearity.json has no forcing_std")
}

fn identification(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let m = ch.design_mach;
    let std = forcing_std(dir)?;
    let first = lin_name(std, "u1");
    // The first linearity run, continued to id_t (same case but t_end).
    let mut control = ch.stabilized_control(ch.s.forcing_phasor_t_on);
    control.insert(
        "forcing".into(),
        toml::Value::Table(ch.forcing(&[(std, 21)], ch.s.id_t)),
    );
    ch.run_all(
        dir,
        vec![Run {
            name: "identification".into(),
            case: ch.case_for(m, ch.s.id_t, Some(control)),
            start: Start::Continue(ch.checkpoint(dir, &first)?),
        }],
    )?;
    let ts = ch.record(dir, "identification")?;
    let skip = ch.samples(ch.s.id_skip);
    let fit = fit_record(&ts, skip);
    let y_mean = col(&fit, "y").iter().sum::<f64>() / fit.y.nrows() as f64;
    let (markov, rel, method) = plant_markov(ch, &fit, ch.s.observer_order, ch.s.n_markov)?;
    let [big, small] = ch.s.orders;
    let mut models = BTreeMap::new();
    let mut hsv = Vec::new();
    let mut files = Vec::new();
    for n in [big, small] {
        let r = era(&markov, ch.sample_dt, &EraOptions::order(n))?;
        hsv = r.hankel_singular_values.to_vec();
        let name = format!("model-{n}.h5");
        write_model(
            &dir.join(&name),
            &r,
            &markov,
            method,
            "runs/identification/probes.h5",
            y_mean,
            ch.s.observer_order,
        )?;
        files.push(name);
        models.insert(n, r);
    }
    let shown = hsv.len().min(2 * big).min(300);
    bars_log(
        &dir.join("hankel_singular_values.png"),
        &format!(
            "Hankel singular values; H-inf bound {:.2e} at {big}, {:.2e} at {small} states",
            models[&big].hinf_bound, models[&small].hinf_bound
        ),
        &hsv[..shown],
    )?;
    files.push("hankel_singular_values.png".into());
    // Fig. 5: the models against the closed-loop spectral estimate, with
    // segments twice the chain's (finer frequency bins; ~10 segments).
    let welch = WelchOptions {
        segment_len: 2 * ch.s.segment,
        ..WelchOptions::default()
    };
    let est = if method == "ocid" {
        spectral::tf_closed_loop(
            &col(&fit, "uw"),
            &col(&fit, "u"),
            &col(&fit, "y"),
            ch.sample_dt,
            &welch,
        )?
    } else {
        spectral::tf_h1(&col(&fit, "u"), &col(&fit, "y"), ch.sample_dt, &welch)?
    };
    let band: Vec<usize> = (1..est.freq.len())
        .filter(|&i| est.freq[i] >= ch.s.fit_band[0] && est.freq[i] <= ch.s.fit_band[1])
        .collect();
    let fb: Vec<f64> = band.iter().map(|&i| est.freq[i]).collect();
    let hb: Vec<_> = band.iter().map(|&i| est.h[i]).collect();
    let st = ch.st(m);
    let fst: Vec<f64> = fb.iter().map(|f| f * st).collect();
    let fine = log_freqs(ch.s.fit_band[0], ch.s.fit_band[1], 400);
    let fine_st: Vec<f64> = fine.iter().map(|f| f * st).collect();
    let mut mags = vec![Curve::new(
        "spectral estimate",
        fst.clone(),
        hb.iter().map(|h| 20.0 * h.norm().log10()).collect(),
    )];
    // Phases unwrapped from different first frequencies can differ by
    // whole turns: put the estimate's on the large model's branch.
    let mut est_phase = unwrap_deg(&hb);
    if let (Some(e0), Some(g0)) = (
        est_phase.first().copied(),
        unwrap_deg(&siso(&models[&big].sys, &fb)?).first().copied(),
    ) {
        let turns = ((g0 - e0) / 360.0).round() * 360.0;
        est_phase.iter_mut().for_each(|p| *p += turns);
    }
    let mut phases = vec![Curve::new("spectral estimate", fst.clone(), est_phase)];
    // Where the estimate is trustworthy: coherence of (uw, y) above 0.2
    // (the measurement noise and the stabilizer's feedback of it keep it
    // below 0.5 almost everywhere at this forcing level: measured 0.0-0.4).
    let trusted: Vec<usize> = band
        .iter()
        .enumerate()
        .filter(|(_, i)| est.coherence[**i] > 0.2)
        .map(|(j, _)| j)
        .collect();
    let mut fitq = serde_json::Map::new();
    for n in [big, small] {
        let g = siso(&models[&n].sys, &fb)?;
        let rel = |j: usize| (g[j] - hb[j]).norm() / hb[j].norm();
        let err: Vec<f64> = trusted.iter().map(|&j| rel(j)).collect();
        let all: Vec<f64> = (0..fb.len()).map(rel).collect();
        fitq.insert(
            format!("{n}"),
            json!({"median_relative_error": median(&err), "n_frequencies": err.len(),
                   "median_relative_error_all": median(&all), "n_all": all.len()}),
        );
        let (mc, pc) = bode_curves(
            format!("{n}-state model"),
            &fine_st,
            &siso(&models[&n].sys, &fine)?,
        );
        mags.push(mc);
        phases.push(pc);
    }
    bode(
        &dir.join("model_vs_spectral.png"),
        &format!("Fig. 5: models against the spectral estimate (u -> p, M = {m})"),
        "St = f L / U",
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
                let s = z.ln() / ch.sample_dt;
                json!({"st": s.im / std::f64::consts::TAU * st, "growth_rate": s.re})
            })
            .collect())
    };
    let poles = pole_list(&models[&small].sys)?;
    let med = |n: usize| {
        fitq[&format!("{n}")]["median_relative_error"]
            .as_f64()
            .unwrap_or(f64::NAN)
    };
    let md = format!(
        "{} time units of white-noise forcing (std {std:e}) of the stabilized loop at M = {m}, \
         the first {} left out; {} (observer order {}, {} Markov parameters, relative residual \
         {rel:.3}), ERA at {big} and {small} states. H-infinity error bounds (2 x the sum of \
         the discarded Hankel singular values): {:.3e} ({big}), {:.3e} ({small}). Median \
         relative error against the spectral estimate where the coherence exceeds 0.2 ({} \
         frequencies in the band {:?} a_inf/D): {:.3} ({big} states), {:.3} ({small} states). \
         Design-model poles (St, growth rate per D/a_inf): {}.\n\nFiles: model-{big}.h5, \
         model-{small}.h5, hankel_singular_values.png, model_vs_spectral.png, \
         runs/identification/probes.h5",
        ch.s.id_t,
        ch.s.id_skip,
        method.to_uppercase(),
        ch.s.observer_order,
        ch.s.n_markov,
        models[&big].hinf_bound,
        models[&small].hinf_bound,
        trusted.len(),
        ch.s.fit_band,
        med(big),
        med(small),
        poles
            .iter()
            .map(|p| format!(
                "{:.3} ({:+.4})",
                p["st"].as_f64().unwrap_or(0.0),
                p["growth_rate"].as_f64().unwrap_or(0.0)
            ))
            .collect::<Vec<_>>()
            .join(", "),
    );
    Ok(StageResult {
        summary: json!({"identification": {
            "orders": [big, small],
            "method": method,
            "hankel_singular_values": &hsv[..shown],
            "hinf_bound": {format!("{big}"): models[&big].hinf_bound, format!("{small}"): models[&small].hinf_bound},
            "record_t": ch.s.id_t,
            "forcing_std": std,
            "observer_order": ch.s.observer_order,
            "n_markov": ch.s.n_markov,
            "relative_residual": rel,
            "fit_vs_spectral": fitq,
            "design_model_poles": poles,
            "y_mean": y_mean,
        }}),
        markdown: md,
        files,
    })
}

fn lqg_options(ch: &Chain) -> LqgOptions {
    let [wn, zeta, k] = ch.s.actuator;
    LqgOptions {
        qu: ch.s.qu,
        noise_var: ch.s.noise_var,
        process_var: ch.s.process_var,
        actuator: Some(Actuator { wn, zeta, k }),
    }
}

fn design(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let n = ch.s.orders[1];
    let model = ModelFile::read(dir.join(format!("model-{n}.h5")))?;
    let opt = lqg_options(ch);
    let d = lqg::design(&model.sys, &opt).with_context(|| format!("LQG on the {n}-state model"))?;
    let radius = d
        .closed_loop_poles()?
        .iter()
        .map(|p| p.norm())
        .fold(0.0, f64::max);
    let mg = margins::margins(&d.controller, &d.plant)?;
    let mut cf = ControllerFile::from_design(&d, &opt, format!("model-{n}.h5"));
    if let Some(y) = model.attrs.get("y_mean") {
        cf.attrs.insert("y_offset".into(), y.clone());
    }
    cf.write(dir.join(ch.lqg_file()))?;
    let b = stability_margin(&d.plant, &d.controller)?;
    let st = ch.st(ch.design_mach);
    let f = log_freqs(0.01, 0.5 / ch.sample_dt * 0.999, 600);
    let fst: Vec<f64> = f.iter().map(|v| v * st).collect();
    let lg = d.plant.series(&d.controller)?;
    let mut mags = Vec::new();
    let mut phases = Vec::new();
    for (label, sys) in [
        ("C (regulator)", &d.controller),
        ("LP (actuator and plant model)", &d.plant),
        ("CLP (loop gain)", &lg),
    ] {
        let (m, p) = bode_curves(label, &fst, &siso(sys, &f)?);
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
    let fin = |x: f64| if x.is_finite() { json!(x) } else { Value::Null };
    let [wn, zeta, k] = ch.s.actuator;
    Ok(StageResult {
        summary: json!({"design": {
            "gain_margin_db": fin(mg.gain_margin_db),
            "upper_gain_margin_db": fin(mg.upper_gain_margin_db),
            "lower_gain_margin_db": fin(mg.lower_gain_margin_db),
            "phase_margin_deg": fin(mg.phase_margin_deg),
            "phase_margin_st": mg.phase_margin_hz.map(|f| f * st),
            "closed_loop_spectral_radius": radius,
            "stability_margin_b": b,
            "qu": opt.qu,
            "noise_var": opt.noise_var,
            "process_var": opt.process_var,
            "actuator": {"omega": wn, "zeta": zeta, "gain": k},
            "controller_states": d.controller.n_states(),
            "controller_file": ch.lqg_file(),
        }}),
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
            model.attrs.get("y_mean").map_or("0", |s| s.as_str()),
            ch.lqg_file(),
        ),
        files: vec![ch.lqg_file(), "lqg_bode.png".into()],
    })
}

/// What an LQG branch did at one Mach number.
#[derive(Debug, Clone, Serialize)]
struct Outcome {
    mach: f64,
    stable: bool,
    peak_reduction_db: f64,
    /// Time after switch-on to the noise level (None: never).
    time_to_noise: Option<f64>,
    /// Open-loop limit-cycle RMS and the final closed-loop RMS (measured).
    open_loop_rms: f64,
    final_rms: f64,
    final_rms_over_noise_std: f64,
    /// Strongest open-loop peak: St, level, and the closed-loop level there.
    peak_st: f64,
    open_loop_peak_db: f64,
    closed_loop_db: f64,
    max_abs_u: f64,
    nu_gap: Option<f64>,
}

fn closed_runs(ch: &Chain, dir: &Path, machs: &[f64]) -> Result<()> {
    let runs = machs
        .iter()
        .map(|&m| -> Result<Run> {
            Ok(Run {
                name: closed_name(m),
                case: ch.case_for(m, ch.s.closed_t, Some(ch.lqg_control(dir, ch.s.lqg_t_on)?)),
                start: Start::Initial(ch.checkpoint(dir, &open_name(m))?),
            })
        })
        .collect::<Result<Vec<_>>>()?;
    ch.run_all(dir, runs)
}

fn outcome(ch: &Chain, dir: &Path, m: f64) -> Result<(Outcome, Vec<(String, Curve)>)> {
    let ol = open_loop_record(ch, dir, m)?;
    let yo = col(&ol.ts, "y");
    let xo = &yo[ol.first..];
    let ts = ch.record(dir, &closed_name(m))?;
    let y = col(&ts, "y");
    let sigma = ch.noise_std();
    let w = ch.samples(ch.s.noise_window).min(y.len());
    let n_on = ch.samples(ch.s.lqg_t_on);
    let mr = moving_std(&y, w);
    // mr[k] is the std over samples k .. k + w.
    let ttn = (n_on..mr.len())
        .find(|&k| mr[k] <= 1.5 * sigma)
        .map(|k| (k + w) as f64 * ch.sample_dt - ch.s.lqg_t_on);
    let fin = std_dev(&y[y.len() - w..]);
    let stable = fin <= 1.5 * sigma;
    let po = peaks(ch, xo, m)?;
    let settled = &y[ch.samples(ch.s.lqg_t_on + ch.s.settle_t).min(y.len() - 32)..];
    let pc = psd(settled, ch.sample_dt, &ch.welch())?;
    let i = po
        .spectrum
        .value
        .iter()
        .enumerate()
        .skip(1)
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map_or(1, |(i, _)| i);
    let (lo, lc) = (to_db(po.spectrum.value[i]), to_db(pc.value[i]));
    let out = Outcome {
        mach: m,
        stable,
        peak_reduction_db: lo - lc,
        time_to_noise: ttn,
        open_loop_rms: std_dev(xo),
        final_rms: fin,
        final_rms_over_noise_std: fin / sigma,
        peak_st: po.spectrum.freq[i] * ch.st(m),
        open_loop_peak_db: lo,
        closed_loop_db: lc,
        max_abs_u: col(&ts, "u").iter().fold(0.0f64, |a, v| a.max(v.abs())),
        nu_gap: None,
    };
    let st = ch.st(m);
    let mut t_all = ol.ts.time.to_vec();
    let mut y_all = yo.clone();
    t_all.extend(shifted_time(&ts));
    y_all.extend(&y);
    // Fluctuations about the open-loop limit cycle's mean (the sensor reads p).
    let p_mean = xo.iter().sum::<f64>() / xo.len() as f64;
    let y_all: Vec<f64> = y_all.iter().map(|v| v - p_mean).collect();
    let curves = vec![
        (
            "trace".to_string(),
            Curve::new(format!("M = {m}"), t_all, y_all),
        ),
        (
            "open".to_string(),
            Curve::new(
                format!("open loop M = {m}"),
                po.spectrum.freq.iter().map(|f| f * st).collect(),
                po.spectrum.value.iter().map(|v| to_db(*v)).collect(),
            ),
        ),
        (
            "closed".to_string(),
            Curve::new(
                format!("closed loop M = {m}"),
                pc.freq.iter().map(|f| f * st).collect(),
                pc.value.iter().map(|v| to_db(*v)).collect(),
            ),
        ),
    ];
    Ok((out, curves))
}

fn fmt_outcome_row(o: &Outcome) -> String {
    format!(
        "| {} | {} | {:.1} | {} | {:.3e} | {:.3e} ({:.2} noise std) | {} |\n",
        o.mach,
        if o.stable { "yes" } else { "no" },
        o.peak_reduction_db,
        o.time_to_noise.map_or("-".into(), |t| format!("{t:.1}")),
        o.open_loop_rms,
        o.final_rms,
        o.final_rms_over_noise_std,
        o.nu_gap.map_or("-".into(), |g| format!("{g:.3}")),
    )
}

const TABLE_HEAD: &str = "| M | stable | peak reduction (dB) | time to noise | open-loop RMS | final RMS | nu-gap |\n|---|---|---|---|---|---|---|\n";

fn closed_design(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let m = ch.design_mach;
    closed_runs(ch, dir, &[m])?;
    let (o, curves) = outcome(ch, dir, m)?;
    let t_on = ch.s.open_t + ch.s.lqg_t_on;
    let trace = curves[0].1.clone();
    lines(
        &dir.join("closed_loop_design.png"),
        &format!("Fig. 7: LQG switched on at t = {t_on}, M = {m}"),
        "t (D/a_inf)",
        "measured p - mean (rho_inf a_inf^2)",
        false,
        false,
        &[trace],
    )?;
    Ok(StageResult {
        summary: json!({"closed_loop": [o]}),
        markdown: format!(
            "{TABLE_HEAD}{}\nThe regulator switched on at t = {t_on} on the limit cycle \
             (branch time {}); noise level = moving RMS over {} at most 1.5 noise std ({:.3e}); \
             largest |u| {:.3e}.\n\nFiles: closed_loop_design.png, runs/{}/probes.h5",
            fmt_outcome_row(&o),
            ch.s.lqg_t_on,
            ch.s.noise_window,
            1.5 * ch.noise_std(),
            o.max_abs_u,
            closed_name(m)
        ),
        files: vec!["closed_loop_design.png".into()],
    })
}

fn closed_mach(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let others: Vec<f64> =
        ch.s.machs
            .iter()
            .copied()
            .filter(|&m| m != ch.design_mach)
            .collect();
    closed_runs(ch, dir, &others)?;
    let mut rows = Vec::new();
    let mut traces = Vec::new();
    let mut files = vec!["closed_loop_mach.png".to_string()];
    let mut md = String::from(TABLE_HEAD);
    let t_on = ch.s.open_t + ch.s.lqg_t_on;
    for &m in &ch.s.machs {
        let (o, c) = outcome(ch, dir, m)?;
        md.push_str(&fmt_outcome_row(&o));
        // One panel per Mach number too: the levels differ by 10x.
        let name = format!("closed_loop-{}.png", mach_label(m));
        lines(
            &dir.join(&name),
            &format!(
                "Fig. 8: the M = {} regulator at M = {m}, on at t = {t_on}",
                ch.design_mach
            ),
            "t (D/a_inf)",
            "measured p - mean (rho_inf a_inf^2)",
            false,
            false,
            &[c[0].1.clone()],
        )?;
        files.push(name);
        traces.push(c[0].1.clone());
        rows.push(o);
    }
    lines(
        &dir.join("closed_loop_mach.png"),
        &format!(
            "Fig. 8: the M = {} regulator switched on at t = {}",
            ch.design_mach,
            ch.s.open_t + ch.s.lqg_t_on
        ),
        "t (D/a_inf)",
        "measured p - mean (rho_inf a_inf^2)",
        false,
        false,
        &traces,
    )?;
    md.push_str(&format!(
        "\nFiles: {}, runs/closed-M*/probes.h5",
        files.join(", ")
    ));
    Ok(StageResult {
        summary: json!({"closed_loop": rows}),
        markdown: md,
        files,
    })
}

fn spectra_stage(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let mut files = Vec::new();
    let mut md = String::from(
        "| M | strongest open-loop peak St | open loop (dB) | closed loop there (dB) | reduction (dB) | stable | time to noise |\n|---|---|---|---|---|---|---|\n",
    );
    let floor = to_db(2.0 * ch.s.noise_var * ch.sample_dt);
    let mut rows = Vec::new();
    // The spectra as data too: one group per Mach number.
    let h5_path = dir.join("spectra.h5");
    let tmp = cavity_control::timeseries::tmp_path(&h5_path);
    let h5 =
        hdf5::File::create(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
    let put = |g: &hdf5::Group, name: &str, v: &[f64]| -> Result<()> {
        g.new_dataset_builder()
            .with_data(v)
            .create(name)
            .with_context(|| format!("{}: cannot write {name}", h5_path.display()))?;
        Ok(())
    };
    for &m in &ch.s.machs {
        let (o, c) = outcome(ch, dir, m)?;
        let g = h5.create_group(&mach_label(m))?;
        put(&g, "st_open", &c[1].1.x)?;
        put(&g, "psd_open_db", &c[1].1.y)?;
        put(&g, "st_closed", &c[2].1.x)?;
        put(&g, "psd_closed_db", &c[2].1.y)?;
        let name = format!("spectra-{}.png", mach_label(m));
        let fl = c[1].1.x.clone();
        let n = fl.len();
        lines(
            &dir.join(&name),
            &format!("Fig. 9: open- and closed-loop sensor spectra, M = {m}"),
            "St = f L / U",
            "PSD (dB re 1)",
            false,
            false,
            &[
                c[1].1.clone(),
                c[2].1.clone(),
                Curve::new(
                    "noise floor 2 sigma^2 dt",
                    vec![fl[0], fl[n - 1]],
                    vec![floor, floor],
                ),
            ],
        )?;
        files.push(name);
        md.push_str(&format!(
            "| {m} | {:.3} | {:.1} | {:.1} | {:.1} | {} | {} |\n",
            o.peak_st,
            o.open_loop_peak_db,
            o.closed_loop_db,
            o.peak_reduction_db,
            if o.stable { "yes" } else { "no" },
            o.time_to_noise.map_or("-".into(), |t| format!("{t:.1}")),
        ));
        rows.push(json!({"mach": m, "open_loop_peak_db": o.open_loop_peak_db, "closed_loop_db": o.closed_loop_db, "peak_st": o.peak_st}));
    }
    cavity_control::timeseries::write_str_attr(
        &h5,
        "units",
        "St = f L / U; PSD of the measured sensor pressure (rho_inf a_inf^2), dB re 1, Welch",
    )?;
    h5.close()?;
    std::fs::rename(&tmp, &h5_path)
        .with_context(|| format!("cannot write {}", h5_path.display()))?;
    files.push("spectra.h5".into());
    md.push_str(&format!(
        "\nWelch PSD with {} samples per segment (open loop from the limit cycle, closed loop \
         from {} after switch-on); the measurement noise floor is {floor:.1} dB. The paper: \
         41 dB at M = 0.6, 44 dB at 0.5, 37 dB at 0.7; stable for 0.4 <= M <= 0.7, only \
         slightly reduced at 0.8.\n\nFiles: {}",
        ch.s.segment,
        ch.s.settle_t,
        files.join(", ")
    ));
    Ok(StageResult {
        summary: json!({"closed_loop": rows, "noise_floor_db": floor}),
        markdown: md,
        files,
    })
}

fn nu_gap_stage(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let std = forcing_std(dir)?;
    let design = ModelFile::read(dir.join(format!("model-{}.h5", ch.s.orders[1])))?;
    let [wn, zeta, k] = ch.s.actuator;
    let act = StateSpace::actuator(wn, zeta, k, ch.sample_dt)?;
    let design_la = act.series(&design.sys)?;
    let d = lqg::design(&design.sys, &lqg_options(ch))?;
    let b = stability_margin(&d.plant, &d.controller)?;
    // Identify where the regulator held the loop (OCID needs a stabilizer).
    let mut ok = Vec::new();
    let mut skipped = Vec::new();
    for &m in ch.s.nugap_machs.iter().filter(|m| ch.s.machs.contains(m)) {
        let (o, _) = outcome(ch, dir, m)?;
        if o.stable {
            ok.push(m)
        } else {
            skipped.push(m)
        }
    }
    let runs = ok
        .iter()
        .map(|&m| -> Result<Run> {
            let mut c = ch.lqg_control(dir, ch.s.nugap_lqg_t_on)?;
            c.insert(
                "forcing".into(),
                toml::Value::Table(ch.forcing(&[(std, 31)], ch.s.nugap_t)),
            );
            Ok(Run {
                name: format!("nugap-{}", mach_label(m)),
                case: ch.case_for(m, ch.s.nugap_t, Some(c)),
                start: Start::Initial(ch.checkpoint(dir, &closed_name(m))?),
            })
        })
        .collect::<Result<Vec<_>>>()?;
    ch.run_all(dir, runs)?;
    let mut gaps = BTreeMap::new();
    let mut md = String::new();
    let mut detail = Vec::new();
    for &m in &ok {
        let name = format!("nugap-{}", mach_label(m));
        let ts = ch.record(dir, &name)?;
        let fit = fit_record(&ts, ch.samples(ch.s.id_skip));
        let y_mean = col(&fit, "y").iter().sum::<f64>() / fit.y.nrows() as f64;
        let (markov, rel, method) = plant_markov(ch, &fit, ch.s.observer_order, ch.s.n_markov)?;
        let r = era(&markov, ch.sample_dt, &EraOptions::order(ch.s.nugap_order))?;
        let file = format!("model-{}-{}.h5", mach_label(m), ch.s.nugap_order);
        write_model(
            &dir.join(&file),
            &r,
            &markov,
            method,
            &format!("runs/{name}/probes.h5"),
            y_mean,
            ch.s.observer_order,
        )?;
        let g = nu_gap(&r.sys, &design_la)?;
        gaps.insert(format!("{m}"), g.value);
        md.push_str(&format!(
            "M = {m}: {method} in the LQG loop ({} time units, forcing std {std:e}, relative \
             residual {rel:.3}), ERA at {} states (actuator and flow): nu-gap to the design \
             model with the actuator {:.3} (largest chordal distance {:.3} at St {:.3}, winding \
             condition {}).\n\n",
            ch.s.nugap_t,
            ch.s.nugap_order,
            g.value,
            g.max_chordal,
            g.at_hz * ch.st(m),
            if g.winding_condition {
                "holds"
            } else {
                "fails"
            }
        ));
        detail.push(json!({"mach": m, "nu_gap": g.value, "max_chordal": g.max_chordal, "winding_condition": g.winding_condition, "model_file": file}));
    }
    for m in &skipped {
        md.push_str(&format!(
            "M = {m}: not identified: the regulator does not stabilize this Mach number (stage \
             7), and OCID needs a stabilized loop.\n\n"
        ));
    }
    md.push_str(&format!(
        "Generalized stability margin of the design loop b = {b:.3}: a plant within nu-gap b of \
         the design model is stabilized by the regulator for certain.\n\n"
    ));
    let rows: Vec<Value> =
        ch.s.machs
            .iter()
            .map(|m| json!({"nu_gap": gaps.get(&format!("{m}"))}))
            .collect();
    let mut table = String::from(TABLE_HEAD);
    for &m in &ch.s.machs {
        let (mut o, _) = outcome(ch, dir, m)?;
        o.nu_gap = gaps.get(&format!("{m}")).copied();
        table.push_str(&fmt_outcome_row(&o));
    }
    md.push_str(&table);
    Ok(StageResult {
        summary: json!({"closed_loop": rows, "nu_gap": {"stability_margin_b": b, "models": detail, "not_identified": skipped}}),
        markdown: md,
        files: detail
            .iter()
            .filter_map(|d| d["model_file"].as_str().map(str::to_string))
            .collect(),
    })
}
