//! The case texts of the chain's DNS runs: the base case at a Mach number
//! and length, with the `[control]` table of each kind of run.

use super::{Chain, Pass, Stabilizer, num, set};
use anyhow::Result;
use cavity_control::controllers::spec::file_checksum;
use std::path::Path;

/// What a forcing run's uw is made of, besides its (std, seed) pairs.
#[derive(Clone, Copy, Debug)]
pub(super) enum Shape<'a> {
    /// White in `forcing_band`, the floor and the `forcing_extra` bands.
    Bands,
    /// `shaped_noise` of these (f, amplitude) breakpoints, and the floor:
    /// stage 4b with `refine_forcing = "snr"`.
    Table(&'a [(f64, f64)]),
}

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
                    .map(|m| toml::Value::try_from(m).expect("a phasor mode serializes"))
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
        if self.s.stabilizer == Stabilizer::DynamicPhasor {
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
        self.actuated_control(dir, &self.files.lqg(Pass::Final), t_on)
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

    /// `[control.forcing]` of `comps` (std, seed) over `duration`. With
    /// `Shape::Bands`: white noise in `forcing_band` (if set), each with a
    /// white floor up to Nyquist of `forcing_floor` times its std (seed +
    /// 1000) when the band is set and the floor is not zero, and the
    /// `forcing_extra` bands: the forcing shaped strong where the model is
    /// compared and weaker, not absent, elsewhere (OKID/OCID need every
    /// frequency excited). With `Shape::Table`: one `shaped_noise` of that
    /// amplitude spectrum per pair, with the same floor.
    pub(super) fn forcing(&self, comps: &[(f64, u64)], duration: f64, shape: Shape) -> toml::Table {
        let mut f = toml::Table::new();
        f.insert("amplitude".into(), 1.0.into());
        let component = |kind: &str, std: f64, seed: u64| {
            let mut c = toml::Table::new();
            c.insert("kind".into(), kind.into());
            c.insert("std".into(), std.into());
            c.insert("seed".into(), (seed as i64).into());
            c.insert("t_start".into(), 0.0.into());
            c.insert("duration".into(), duration.into());
            c
        };
        let white = |std: f64, band: Option<[f64; 2]>, seed: u64| {
            let mut c = component("white_noise", std, seed);
            if let Some([lo, hi]) = band {
                c.insert(
                    "band".into(),
                    toml::Value::Array(vec![lo.into(), hi.into()]),
                );
            }
            toml::Value::Table(c)
        };
        let floor = self.s.forcing_band.is_some() && self.s.forcing_floor > 0.0;
        let mut list = Vec::new();
        for &(std, seed) in comps {
            match shape {
                Shape::Bands => list.push(white(std, self.s.forcing_band, seed)),
                Shape::Table(points) => {
                    let mut c = component("shaped_noise", std, seed);
                    let pts = points
                        .iter()
                        .map(|&(f, a)| toml::Value::Array(vec![f.into(), a.into()]))
                        .collect();
                    c.insert("shape".into(), toml::Value::Array(pts));
                    list.push(toml::Value::Table(c));
                }
            }
            if floor {
                list.push(white(std * self.s.forcing_floor, None, seed + 1000));
            }
            if let Shape::Bands = shape {
                for (i, &[lo, hi, ratio]) in self.s.forcing_extra.iter().enumerate() {
                    list.push(white(std * ratio, Some([lo, hi]), seed + 2000 + i as u64));
                }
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

#[cfg(test)]
mod tests {
    use super::*;
    use cavity_control::controllers::{Forcing, ForcingSpec};
    use cavity_control::spectral::{WelchOptions, psd};

    fn tiny_chain() -> Chain {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("cases/tiny-reproduce.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        Chain::load(&path, &text, &[], false).unwrap()
    }

    /// The forcing table the chain writes is one the loop reads: a
    /// `shaped_noise` of the table plus the white floor, whose sum has the
    /// table's spectrum over the floor's.
    #[test]
    fn a_shaped_forcing_reaches_the_loop_with_its_spectrum() {
        let ch = tiny_chain();
        let table = [(0.1, 1.0), (0.3, 1.0), (0.31, 0.25), (0.6, 0.25)];
        let t = ch.forcing(&[(0.02, 21)], 2000.0, Shape::Table(&table));
        let text = toml::to_string(&t).unwrap();
        assert!(text.contains("kind = \"shaped_noise\""), "{text}");
        let spec: ForcingSpec = toml::from_str(&text).unwrap();
        // The tiny case's floor is off (forcing_floor = 0), so one component.
        assert_eq!(spec.components.len(), 1, "{text}");
        let dt = 0.2;
        let f = Forcing::new(&spec, dt, 1).unwrap();
        let uw: Vec<f64> = (0..f.len() as u64).map(|k| f.value(k)[0]).collect();
        let sd = (uw.iter().map(|v| v * v).sum::<f64>() / uw.len() as f64).sqrt();
        assert!((sd - 0.02).abs() < 1e-12, "{sd}");
        let opt = WelchOptions {
            segment_len: 512,
            ..WelchOptions::default()
        };
        let s = psd(&uw, dt, &opt).unwrap();
        let mean = |lo: f64, hi: f64| s.band_mean(lo, hi);
        // Amplitude 1 against 0.25: 16 in PSD. Welch scatter over 18
        // segments and ~50 bins each: measured 15.9.
        let ratio = mean(0.12, 0.28) / mean(0.35, 0.55);
        assert!((ratio / 16.0 - 1.0).abs() < 0.2, "{ratio}");
        // The bands forcing of the same pair is the white band (as before).
        let b = toml::to_string(&ch.forcing(&[(0.02, 21)], 100.0, Shape::Bands)).unwrap();
        assert!(
            b.contains("kind = \"white_noise\"") && !b.contains("shaped"),
            "{b}"
        );
    }
}
