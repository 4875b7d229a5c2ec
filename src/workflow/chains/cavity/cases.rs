//! The case texts of the chain's DNS runs: the base case at a Mach number
//! and length, with the `[control]` table of each kind of run.

use super::{Chain, num, set};
use anyhow::Result;
use cavity_control::controllers::spec::file_checksum;
use std::path::Path;

impl Chain {
    /// A run's case text: the base case at Mach `mach`, run to `t_end`, with
    /// `[control]` and checkpoints every 10 time units at most.
    pub(super) fn case_for(&self, mach: f64, t_end: f64, control: Option<toml::Table>) -> String {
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

    pub(super) fn noise_table(&self) -> toml::Table {
        let mut t = toml::Table::new();
        t.insert("variance".into(), self.s.noise_var.into());
        t.insert("seed".into(), (self.s.noise_seed as i64).into());
        t
    }

    pub(super) fn phasor_table(&self, t_on: f64) -> toml::Table {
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
    pub(super) fn stabilized_control(&self, t_on: f64) -> toml::Table {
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

    /// `[control]` of the forcing runs (stages 3 and 4): the stabilized loop
    /// with a fresh phasor that, with `phasor_offset`, subtracts the phasor
    /// branch's mean sensor pressure (its last half). Without it a phasor switched on at once
    /// demodulates the absolute pressure (0.7) and its filters ring:
    /// measured on the fast default, u std 0.33 over the first 50 time
    /// units of a forcing run against 0.035 after.
    pub(super) fn forcing_control(&self, dir: &Path) -> Result<toml::Table> {
        let mut c = self.stabilized_control(self.s.forcing_phasor_t_on);
        if let Some(toml::Value::Table(f)) = c.get_mut("feedback").filter(|_| self.s.phasor_offset)
        {
            let ts = self.record(dir, "phasor")?;
            let y = crate::workflow::pipelines::record::col(&ts, "y");
            let tail = &y[y.len() / 2..];
            let mean = tail.iter().sum::<f64>() / tail.len() as f64;
            f.insert("y_offset".into(), toml::Value::Array(vec![mean.into()]));
        }
        Ok(c)
    }

    /// `[control]` of the refined identification's loop: noise and the
    /// pilot regulator `file` (in DIR), on at once, without the actuator
    /// model, so that the plant identified in it is the flow alone, as in
    /// the phasor loop. (The actuator's phase at the Rossiter frequencies is
    /// under 8 degrees; the loop's phase margin is about 50.)
    pub(super) fn regulator_control(&self, dir: &Path, file: &str) -> Result<toml::Table> {
        let mut c = toml::Table::new();
        c.insert("noise".into(), toml::Value::Table(self.noise_table()));
        c.insert("feedback".into(), lti_feedback(dir, file, 0.0)?);
        Ok(c)
    }

    /// `[control]` of an LQG run: noise, the actuator, the regulator file.
    pub(super) fn lqg_control(&self, dir: &Path, t_on: f64) -> Result<toml::Table> {
        self.actuated_control(dir, &self.lqg_file(), t_on)
    }

    /// `[control]` of a run with the actuator and the regulator `file` of DIR.
    pub(super) fn actuated_control(
        &self,
        dir: &Path,
        file: &str,
        t_on: f64,
    ) -> Result<toml::Table> {
        let mut c = toml::Table::new();
        c.insert("noise".into(), toml::Value::Table(self.noise_table()));
        let [omega, zeta, gain] = self.s.actuator;
        let mut a = toml::Table::new();
        a.insert("gain".into(), gain.into());
        a.insert("omega".into(), omega.into());
        a.insert("zeta".into(), zeta.into());
        c.insert("actuator".into(), toml::Value::Table(a));
        c.insert("feedback".into(), lti_feedback(dir, file, t_on)?);
        Ok(c)
    }

    /// `[control.forcing]` of `comps` (std, seed) over `duration`: white
    /// noise in `forcing_band` (if set), each with a white floor up to
    /// Nyquist of `forcing_floor` times its std (seed + 1000) when the band
    /// is set and the floor is not zero: the forcing shaped strong where the
    /// model is compared and weaker, not absent, elsewhere (OKID/OCID need
    /// every frequency excited).
    pub(super) fn forcing(&self, comps: &[(f64, u64)], duration: f64) -> toml::Table {
        let mut f = toml::Table::new();
        f.insert("amplitude".into(), 1.0.into());
        let white = |std: f64, band: Option<[f64; 2]>, seed: u64| {
            let mut c = toml::Table::new();
            c.insert("kind".into(), "white_noise".into());
            c.insert("std".into(), std.into());
            if let Some([lo, hi]) = band {
                c.insert(
                    "band".into(),
                    toml::Value::Array(vec![lo.into(), hi.into()]),
                );
            }
            c.insert("seed".into(), (seed as i64).into());
            c.insert("t_start".into(), 0.0.into());
            c.insert("duration".into(), duration.into());
            toml::Value::Table(c)
        };
        let mut list = Vec::new();
        for &(std, seed) in comps {
            list.push(white(std, self.s.forcing_band, seed));
            if self.s.forcing_band.is_some() && self.s.forcing_floor > 0.0 {
                list.push(white(std * self.s.forcing_floor, None, seed + 1000));
            }
            for (i, &[lo, hi, ratio]) in self.s.forcing_extra.iter().enumerate() {
                list.push(white(std * ratio, Some([lo, hi]), seed + 2000 + i as u64));
            }
        }
        f.insert("components".into(), toml::Value::Array(list));
        f
    }
}

/// `[control.feedback]` of a regulator file in DIR, on at `t_on`, pinned by
/// its checksum: the file's content is part of the run's case, so a
/// regulator designed again (e.g. `--redo design` after a model file
/// changed) reruns its branches instead of taking the old records as
/// complete.
fn lti_feedback(dir: &Path, file: &str, t_on: f64) -> Result<toml::Value> {
    let file = std::path::absolute(dir.join(file))?;
    let mut f = toml::Table::new();
    f.insert("kind".into(), "lti".into());
    f.insert("file".into(), file.display().to_string().into());
    f.insert("checksum".into(), file_checksum(&file)?.into());
    f.insert("t_on".into(), t_on.into());
    Ok(toml::Value::Table(f))
}
