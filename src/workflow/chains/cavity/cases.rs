//! The case texts of the chain's DNS runs: the base case at a Mach number
//! and length, with the `[control]` of each kind of run, built as the
//! typed `Case` and `ControlConfig` and serialized once.

use super::{Chain, Pass, Stabilizer};
use anyhow::Result;
use cavity_control::closed_loop::MeasurementNoise;
use cavity_control::controllers::spec::file_checksum;
use cavity_control::controllers::{
    ActuatorParams, ControlConfig, FeedbackSpec, ForcingComponent, ForcingSpec,
};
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
    /// `control` (none: the open loop), checkpoints every 10 time units at
    /// most and no snapshots.
    pub(super) fn case_for(&self, mach: f64, t_end: f64, control: Option<ControlConfig>) -> String {
        let mut case = self.base.clone();
        case.flow.mach = mach;
        case.time.t_end = t_end;
        let ck = case.output.checkpoint_dt.unwrap_or(f64::INFINITY).min(10.0);
        case.output.checkpoint_dt = Some(ck);
        case.output.snapshot_dt = None;
        case.control = control.unwrap_or_default();
        format!(
            "# written by cavity reproduce (case {} at M = {mach})\n{}",
            self.base_name(),
            toml::to_string(&case).expect("a case serializes")
        )
    }

    fn noise(&self) -> MeasurementNoise {
        MeasurementNoise {
            variance: self.s.noise_var,
            seed: self.s.noise_seed,
        }
    }

    fn phasor(&self, t_on: f64) -> FeedbackSpec {
        FeedbackSpec::DynamicPhasor {
            modes: self.s.phasor_modes.clone(),
            y_offset: None,
            t_on,
            warm_start: true,
        }
    }

    /// `[control]` of the stabilized loop: noise and the stabilizer (none
    /// for an open-loop stable case).
    pub(super) fn stabilized_control(&self, t_on: f64) -> ControlConfig {
        ControlConfig {
            noise: Some(self.noise()),
            feedback: (self.s.stabilizer == Stabilizer::DynamicPhasor).then(|| self.phasor(t_on)),
            ..ControlConfig::default()
        }
    }

    /// `[control]` of the forcing runs (stages 3 and 4): the stabilized loop
    /// with a fresh phasor that, with `phasor_offset`, subtracts the phasor
    /// branch's mean sensor pressure (its last half). Without it a phasor switched on at once
    /// demodulates the absolute pressure (0.7) and its filters ring:
    /// measured on the fast default, u std 0.33 over the first 50 time
    /// units of a forcing run against 0.035 after.
    pub(super) fn forcing_control(&self, dir: &Path) -> Result<ControlConfig> {
        let mut c = self.stabilized_control(self.s.forcing_phasor_t_on);
        if let Some(FeedbackSpec::DynamicPhasor { y_offset, .. }) = c.feedback.as_mut()
            && self.s.phasor_offset
        {
            let ts = self.record(dir, "phasor")?;
            let y = crate::workflow::pipelines::record::col(&ts, "y");
            let tail = &y[y.len() / 2..];
            *y_offset = Some(vec![tail.iter().sum::<f64>() / tail.len() as f64]);
        }
        Ok(c)
    }

    /// `[control]` of the refined identification's loop: noise and the
    /// pilot regulator `file` (in DIR), on at once, without the actuator
    /// model, so that the plant identified in it is the flow alone, as in
    /// the phasor loop. (The actuator's phase at the Rossiter frequencies is
    /// under 8 degrees; the loop's phase margin is about 50.)
    pub(super) fn regulator_control(&self, dir: &Path, file: &str) -> Result<ControlConfig> {
        Ok(ControlConfig {
            noise: Some(self.noise()),
            feedback: Some(lti_feedback(dir, file, 0.0)?),
            ..ControlConfig::default()
        })
    }

    /// `[control]` of an LQG run: noise, the actuator, the regulator file.
    pub(super) fn lqg_control(&self, dir: &Path, t_on: f64) -> Result<ControlConfig> {
        self.actuated_control(dir, &self.files.lqg(Pass::Final), t_on)
    }

    /// `[control]` of a run with the actuator and the regulator `file` of DIR.
    pub(super) fn actuated_control(
        &self,
        dir: &Path,
        file: &str,
        t_on: f64,
    ) -> Result<ControlConfig> {
        let [omega, zeta, gain] = self.s.actuator;
        Ok(ControlConfig {
            noise: Some(self.noise()),
            actuator: Some(ActuatorParams { gain, omega, zeta }),
            feedback: Some(lti_feedback(dir, file, t_on)?),
            forcing: None,
        })
    }

    /// `[control.forcing]` of `comps` (std, seed) over `duration`. With
    /// `Shape::Bands`: white noise in `forcing_band` (if set), each with a
    /// white floor up to Nyquist of `forcing_floor` times its std (seed +
    /// 1000) when the band is set and the floor is not zero, and the
    /// `forcing_extra` bands: the forcing shaped strong where the model is
    /// compared and weaker, not absent, elsewhere (OKID/OCID need every
    /// frequency excited). With `Shape::Table`: one `shaped_noise` of that
    /// amplitude spectrum per pair, with the same floor.
    pub(super) fn forcing(&self, comps: &[(f64, u64)], duration: f64, shape: Shape) -> ForcingSpec {
        let white = |std: f64, band: Option<[f64; 2]>, seed: u64| ForcingComponent::WhiteNoise {
            std,
            band: band.map(|[lo, hi]| (lo, hi)),
            seed,
            t_start: 0.0,
            duration,
        };
        let floor = self.s.forcing_band.is_some() && self.s.forcing_floor > 0.0;
        let mut components = Vec::new();
        for &(std, seed) in comps {
            components.push(match shape {
                Shape::Bands => white(std, self.s.forcing_band, seed),
                Shape::Table(points) => ForcingComponent::ShapedNoise {
                    std,
                    shape: points.to_vec(),
                    seed,
                    t_start: 0.0,
                    duration,
                },
            });
            if floor {
                components.push(white(std * self.s.forcing_floor, None, seed + 1000));
            }
            if let Shape::Bands = shape {
                for (i, &[lo, hi, ratio]) in self.s.forcing_extra.iter().enumerate() {
                    components.push(white(std * ratio, Some([lo, hi]), seed + 2000 + i as u64));
                }
            }
        }
        ForcingSpec {
            amplitude: 1.0,
            channel: 0,
            components,
        }
    }
}

/// `[control.feedback]` of a regulator file in DIR, on at `t_on`, pinned by
/// its checksum: the file's content is part of the run's case, so a
/// regulator designed again (e.g. `--redo design` after a model file
/// changed) reruns its branches instead of taking the old records as
/// complete.
fn lti_feedback(dir: &Path, file: &str, t_on: f64) -> Result<FeedbackSpec> {
    let file = std::path::absolute(dir.join(file))?;
    Ok(FeedbackSpec::Lti {
        checksum: Some(file_checksum(&file)?),
        file,
        y_offset: None,
        u_max: None,
        t_on,
        warm_start: false,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use cavity_control::controllers::Forcing;
    use cavity_control::spectral::{WelchOptions, psd};

    fn tiny_chain() -> Chain {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("cases/tiny-reproduce.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        Chain::load(&path, &text, &[], false).unwrap()
    }

    /// A run's case is the typed case written once: it reads back as the
    /// same case, control included, and a hand-written case that leaves
    /// the same defaults implicit is the same case to the runs' resume test.
    #[test]
    fn a_run_case_reads_back_as_the_case_it_was_built_from() {
        let ch = tiny_chain();
        let mut control = ch.stabilized_control(7.0);
        control.forcing = Some(ch.forcing(&[(0.02, 21), (0.01, 5)], 300.0, Shape::Bands));
        control.actuator = Some(ActuatorParams::paper());
        control.feedback = Some(FeedbackSpec::Lti {
            file: "/k.h5".into(),
            checksum: Some("crc32:0123abcd".into()),
            y_offset: Some(vec![0.7]),
            u_max: None,
            t_on: 3.0,
            warm_start: false,
        });
        let text = ch.case_for(0.55, 40.0, Some(control.clone()));
        let case = cavity_solver::case::Case::from_toml_str(&text, "run").unwrap();
        assert_eq!(case.control, control, "{text}");
        assert_eq!((case.flow.mach, case.time.t_end), (0.55, 40.0));
        assert_eq!(
            case.output.checkpoint_dt,
            Some(10.0f64.min(ch.base.output.checkpoint_dt.unwrap_or(f64::INFINITY)))
        );
        assert_eq!(case.output.snapshot_dt, None);
        assert_eq!(
            toml::to_string(&case).unwrap(),
            text.split_once('\n').unwrap().1
        );
        // The open loop writes no [control].
        let open = ch.case_for(0.55, 40.0, None);
        assert!(!open.contains("[control"), "{open}");
        let tiny =
            std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("cases/tiny.toml"))
                .unwrap();
        let case = cavity_solver::case::Case::from_toml_str(&tiny, "tiny").unwrap();
        let explicit = toml::to_string(&case).unwrap();
        assert_ne!(explicit, tiny);
        assert!(cavity_solver::checkpoint::same_case(&tiny, &explicit));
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
        assert_eq!(toml::from_str::<ForcingSpec>(&text).unwrap(), t, "{text}");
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
