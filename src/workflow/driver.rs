//! The one sampled-data driver: any [`Plant`] in the control [`Loop`],
//! stepped solver step by solver step, with [`Observer`]s for everything a
//! run does besides stepping (the record, checkpoints, snapshots, the
//! blow-up guard, stop requests, progress).
//!
//! At each step boundary s (solver steps since t = 0), in order:
//! 1. at a sampling instant not yet sampled (s a multiple of
//!    `steps_per_sample` and the loop's next sample index s / spp): read y,
//!    the loop computes u = uw - uf (with noise, through the actuator), and
//!    that plant input is held (zero-order hold: `Plant::hold`, then every
//!    `Plant::step` gets it) until the next sample;
//! 2. `boundary` of every observer (snapshots; the checkpointer asks for a
//!    checkpoint here);
//! 3. a checkpoint, if one was asked for (see below);
//! 4. if s is the last boundary, the run is complete;
//! 5. `before_step` of every observer (a stop request ends the run here);
//! 6. the plant's step with the held input, then `after_step`.
//!
//! A checkpoint is three passes over the observers: `verify` (the blow-up
//! guard refuses an unsound state: the run then fails and the last good
//! checkpoint stays), then `sync` with a [`RunStatus`] (running, complete,
//! interrupted at step s): the record makes its rows durable and says how
//! many; then `save`: the checkpointer writes the state with that count. A complete or interrupted run ends with a checkpoint; a failed run
//! ends with `failed` (the record keeps the failure as its status).
//!
//! A checkpoint at s holds the loop state after the sample at s, so a run
//! restarted from it does not sample s again and continues bit for bit.

use crate::workflow::status::RunStatus;
use anyhow::Result;
use cavity_control::closed_loop::Loop;
use cavity_control::plant::Plant;
use std::time::Instant;

/// What an observer asks of the driver.
#[derive(Debug, Clone, PartialEq)]
pub enum Flow {
    Continue,
    /// Write a checkpoint at this boundary.
    Checkpoint,
    /// End the run, interrupted, with this message.
    Stop(String),
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    Complete,
    /// Stopped on request ("interrupted at step s"); a checkpoint was written.
    Interrupted(String),
    /// A step or the blow-up guard failed ("failed: ..."); no checkpoint was
    /// written for this state.
    Failed(String),
}

/// What an observer sees at each call.
pub struct Ctx<'a, P: ?Sized> {
    pub plant: &'a P,
    pub lp: &'a mut Loop,
    /// The current step boundary (solver steps since t = 0).
    pub step: u64,
    /// The first boundary of this invocation (a restart's step, or 0).
    pub start: u64,
    /// The last boundary of this invocation.
    pub end: u64,
    /// The sensor readings the controller saw at the last sample (the
    /// plant's clean reading before the first sample).
    pub y_measured: &'a [f64],
    /// Rows of the record made durable, set by the record at each `sync`
    /// (the checkpointer stores it).
    pub record_len: &'a mut u64,
}

/// One concern of a run, called at its own cadence. Every method has a
/// do-nothing default, so an observer implements only what it needs.
pub trait Observer<P: ?Sized> {
    /// At every step boundary, after the sample.
    fn boundary(&mut self, _cx: &mut Ctx<P>) -> Result<Flow> {
        Ok(Flow::Continue)
    }
    /// Just before a step (after the end check).
    fn before_step(&mut self, _cx: &mut Ctx<P>) -> Result<Flow> {
        Ok(Flow::Continue)
    }
    /// Just after a step (`cx.step` is the new boundary).
    fn after_step(&mut self, _cx: &mut Ctx<P>) -> Result<()> {
        Ok(())
    }
    /// Before a checkpoint: `Err(message)` if the state must not be kept.
    fn verify(&mut self, _cx: &mut Ctx<P>) -> std::result::Result<(), String> {
        Ok(())
    }
    /// Make this observer's part of the run durable, with the run's status.
    fn sync(&mut self, _cx: &mut Ctx<P>, _status: &RunStatus) -> Result<()> {
        Ok(())
    }
    /// After every observer's `sync`: write the run's state (the
    /// checkpointer, which stores `record_len` as the syncs left it).
    fn save(&mut self, _cx: &mut Ctx<P>, _status: &RunStatus) -> Result<()> {
        Ok(())
    }
    /// When stepping ends, before the final checkpoint or failure.
    fn end(&mut self, _cx: &mut Ctx<P>) -> Result<()> {
        Ok(())
    }
    /// The run failed with `status` (a [`RunStatus::Failed`]; no
    /// checkpoint follows).
    fn failed(&mut self, _cx: &mut Ctx<P>, _status: &RunStatus) -> Result<()> {
        Ok(())
    }
}

/// What a run did.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    pub outcome: Outcome,
    /// Solver steps taken in this invocation.
    pub steps: u64,
    /// Wall-clock seconds of the stepping.
    pub wall_s: f64,
}

/// Runs `plant` in `lp` from step boundary `start` to `end`. `held` is the
/// plant input held at `start` (a restart's; ignored when `start` is a
/// sampling instant not yet sampled). Observers are called in the order
/// given; errors they return (I/O) end the run at once.
pub fn drive<P: Plant>(
    plant: &mut P,
    lp: &mut Loop,
    start: u64,
    end: u64,
    held: Vec<f64>,
    observers: &mut [&mut dyn Observer<P>],
) -> Result<Summary> {
    let y_measured = plant.measure();
    let mut run = Run {
        plant,
        lp,
        start,
        end,
        s: start,
        held,
        y_measured,
        record_len: 0,
    };
    let started = Instant::now();
    let ended = run.steps(observers)?;
    let wall_s = started.elapsed().as_secs_f64();
    let outcome = run.finish(observers, ended)?;
    Ok(Summary {
        outcome,
        steps: run.s - start,
        wall_s,
    })
}

/// The driver's state at a step boundary.
struct Run<'a, P> {
    plant: &'a mut P,
    lp: &'a mut Loop,
    start: u64,
    end: u64,
    /// The current step boundary.
    s: u64,
    /// The plant input held since the last sample.
    held: Vec<f64>,
    /// The sensor readings of the last sample.
    y_measured: Vec<f64>,
    /// Rows of the record made durable (set by the record's `sync`).
    record_len: u64,
}

impl<P: Plant> Run<'_, P> {
    fn cx(&mut self) -> Ctx<'_, P> {
        Ctx {
            plant: &*self.plant,
            lp: &mut *self.lp,
            step: self.s,
            start: self.start,
            end: self.end,
            y_measured: &self.y_measured,
            record_len: &mut self.record_len,
        }
    }

    /// Steps 1-6 of the module's list at each boundary until the last
    /// one (`Ok(())`), a stop request or a failure (`Err` with how the run
    /// ended); an observer's error ends the run at once.
    fn steps(
        &mut self,
        observers: &mut [&mut dyn Observer<P>],
    ) -> Result<std::result::Result<(), Outcome>> {
        let spp = self.plant.steps_per_sample();
        Ok('run: loop {
            if self.s.is_multiple_of(spp) && self.lp.sample_index() == self.s / spp {
                let smp = self.lp.compute(self.plant.time(), self.plant.measure());
                self.y_measured.clone_from(&smp.y_measured);
                self.held.clone_from(&smp.plant_input);
                self.plant.hold(&self.held);
            }
            let mut checkpoint = false;
            for o in observers.iter_mut() {
                match o.boundary(&mut self.cx())? {
                    Flow::Continue => {}
                    Flow::Checkpoint => checkpoint = true,
                    Flow::Stop(msg) => break 'run Err(Outcome::Interrupted(msg)),
                }
            }
            if checkpoint {
                if let Err(msg) = verify(observers, &mut self.cx()) {
                    break Err(Outcome::Failed(msg));
                }
                checkpoint_all(observers, &mut self.cx(), &RunStatus::Running)?;
            }
            if self.s == self.end {
                break Ok(());
            }
            for o in observers.iter_mut() {
                if let Flow::Stop(msg) = o.before_step(&mut self.cx())? {
                    break 'run Err(Outcome::Interrupted(msg));
                }
            }
            if let Err(e) = self.plant.step(&self.held) {
                break Err(Outcome::Failed(format!("failed: {e}")));
            }
            self.s += 1;
            for o in observers.iter_mut() {
                o.after_step(&mut self.cx())?;
            }
        })
    }

    /// Once stepping `ended`: `end` of every observer, then the final
    /// checkpoint of a complete or interrupted run that `verify` accepts,
    /// else `failed`.
    fn finish(
        &mut self,
        observers: &mut [&mut dyn Observer<P>],
        ended: std::result::Result<(), Outcome>,
    ) -> Result<Outcome> {
        for o in observers.iter_mut() {
            o.end(&mut self.cx())?;
        }
        let status = match &ended {
            Ok(()) => Ok(RunStatus::Complete),
            Err(Outcome::Interrupted(_)) => Ok(RunStatus::Interrupted {
                step: self.s,
                checkpoint: true,
            }),
            Err(Outcome::Failed(msg)) => Err(msg.clone()),
            Err(Outcome::Complete) => unreachable!("a run ends complete only through Ok"),
        };
        let status = status.and_then(|st| verify(observers, &mut self.cx()).map(|()| st));
        Ok(match status {
            Ok(st) => {
                checkpoint_all(observers, &mut self.cx(), &st)?;
                ended.err().unwrap_or(Outcome::Complete)
            }
            Err(msg) => {
                let st = RunStatus::failed(&msg);
                for o in observers.iter_mut() {
                    o.failed(&mut self.cx(), &st)?;
                }
                Outcome::Failed(msg)
            }
        })
    }
}

/// `sync` of every observer, then `save` of every observer.
fn checkpoint_all<P>(
    observers: &mut [&mut dyn Observer<P>],
    cx: &mut Ctx<P>,
    status: &RunStatus,
) -> Result<()> {
    for o in observers.iter_mut() {
        o.sync(cx, status)?;
    }
    for o in observers.iter_mut() {
        o.save(cx, status)?;
    }
    Ok(())
}

/// `verify` of every observer; the first refusal, as "failed: ...".
fn verify<P>(
    observers: &mut [&mut dyn Observer<P>],
    cx: &mut Ctx<P>,
) -> std::result::Result<(), String> {
    for o in observers.iter_mut() {
        o.verify(cx).map_err(|m| {
            if m.starts_with("failed") {
                m
            } else {
                format!("failed: {m}")
            }
        })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use cavity_control::closed_loop::{MeasurementNoise, run_loop};
    use cavity_control::controllers::{Forcing, ForcingComponent, ForcingSpec, PhaseShift};
    use cavity_control::lti::StateSpace;
    use cavity_control::lti_plant::LtiPlant;
    use ndarray::array;

    /// A lightly damped mode sampled at dt = 0.1.
    fn plant() -> LtiPlant {
        let (r, th) = (0.99f64, 0.4f64);
        let sys = StateSpace::new(
            array![[r * th.cos(), -r * th.sin()], [r * th.sin(), r * th.cos()]],
            array![[0.0], [1.0]],
            array![[1.0, 0.0]],
            array![[0.0]],
            0.1,
        )
        .unwrap();
        LtiPlant::new(sys)
            .unwrap()
            .with_state(array![1.0, 0.0])
            .unwrap()
    }

    fn forcing() -> Forcing {
        let spec = ForcingSpec {
            amplitude: 1.0,
            channel: 0,
            components: vec![ForcingComponent::WhiteNoise {
                std: 0.1,
                band: None,
                seed: 7,
                t_start: 0.0,
                duration: 100.0,
            }],
        };
        Forcing::new(&spec, 0.1, 1).unwrap()
    }

    const NOISE: MeasurementNoise = MeasurementNoise {
        variance: 1e-4,
        seed: 3,
    };

    /// The LTI plant through the driver gives the record of the control
    /// crate's in-memory `run_loop`, bit for bit (samples 0..n-1; the
    /// driver also samples the last boundary n).
    #[test]
    fn the_driver_runs_an_lti_plant_as_run_loop_does() {
        let n = 200;
        let mut p1 = plant();
        let mut ps = PhaseShift::new(0.3, 1.5).unwrap();
        let ts = run_loop(&mut p1, &forcing(), Some(&mut ps), NOISE, None, n).unwrap();
        let mut p2 = plant();
        let ctrl = Box::new(PhaseShift::new(0.3, 1.5).unwrap());
        let mut lp = Loop::new(forcing(), Some(ctrl), NOISE, None).unwrap();
        let s = drive(&mut p2, &mut lp, 0, n as u64, vec![0.0], &mut []).unwrap();
        assert_eq!(s.outcome, Outcome::Complete);
        assert_eq!(s.steps, n as u64);
        let rec = lp.take_record();
        assert_eq!(rec.len(), n + 1);
        for (k, smp) in rec.samples[..n].iter().enumerate() {
            assert_eq!(
                smp.y_measured[0].to_bits(),
                ts.y[[k, 0]].to_bits(),
                "y[{k}]"
            );
            assert_eq!(smp.u[0].to_bits(), ts.u[[k, 0]].to_bits(), "u[{k}]");
        }
    }

    /// A plant of 3 solver steps per sample: the input is held over each
    /// interval, and observers see every boundary in order.
    struct Substepped {
        x: f64,
        t: f64,
        inputs: Vec<f64>,
        /// The inputs `hold` was given, one per sample.
        holds: Vec<f64>,
    }

    impl Plant for Substepped {
        fn n_inputs(&self) -> usize {
            1
        }
        fn n_outputs(&self) -> usize {
            1
        }
        fn sample_dt(&self) -> f64 {
            0.3
        }
        fn time(&self) -> f64 {
            self.t
        }
        fn measure(&self) -> Vec<f64> {
            vec![self.x]
        }
        fn advance(&mut self, u: &[f64]) -> cavity_control::Result<()> {
            for _ in 0..3 {
                self.step(u)?;
            }
            Ok(())
        }
        fn steps_per_sample(&self) -> u64 {
            3
        }
        fn hold(&mut self, u: &[f64]) {
            self.holds.push(u[0]);
        }
        fn step(&mut self, u: &[f64]) -> cavity_control::Result<()> {
            if self.x.is_nan() {
                return Err(cavity_control::ControlError::Plant("x is NaN".into()));
            }
            self.inputs.push(u[0]);
            self.x += 0.1 * u[0];
            self.t += 0.1;
            Ok(())
        }
    }

    /// Logs what it sees; asks for a checkpoint every 4 steps and a stop
    /// at `stop_at`.
    #[derive(Default)]
    struct Log {
        events: Vec<String>,
        stop_at: Option<u64>,
        refuse: bool,
    }

    impl<P: Plant> Observer<P> for Log {
        fn boundary(&mut self, cx: &mut Ctx<P>) -> Result<Flow> {
            self.events.push(format!("b{}", cx.step));
            Ok(if cx.step.is_multiple_of(4) && cx.step != cx.start {
                Flow::Checkpoint
            } else {
                Flow::Continue
            })
        }
        fn before_step(&mut self, cx: &mut Ctx<P>) -> Result<Flow> {
            Ok(match self.stop_at {
                Some(s) if s == cx.step => Flow::Stop(format!("interrupted at step {s}")),
                _ => Flow::Continue,
            })
        }
        fn verify(&mut self, _cx: &mut Ctx<P>) -> std::result::Result<(), String> {
            if self.refuse {
                Err("unsound".into())
            } else {
                Ok(())
            }
        }
        fn sync(&mut self, cx: &mut Ctx<P>, status: &RunStatus) -> Result<()> {
            *cx.record_len = cx.lp.record().len() as u64;
            self.events.push(format!("sync{}:{status}", cx.step));
            Ok(())
        }
        fn save(&mut self, cx: &mut Ctx<P>, _status: &RunStatus) -> Result<()> {
            self.events
                .push(format!("save{}:{}", cx.step, cx.record_len));
            Ok(())
        }
        fn failed(&mut self, cx: &mut Ctx<P>, msg: &RunStatus) -> Result<()> {
            self.events.push(format!("failed{}:{msg}", cx.step));
            Ok(())
        }
    }

    fn substepped_loop() -> Loop {
        let spec = ForcingSpec {
            amplitude: 1.0,
            channel: 0,
            components: vec![ForcingComponent::Impulse {
                amplitude: 1.0,
                t_start: 0.0,
            }],
        };
        let f = Forcing::new(&spec, 0.3, 1).unwrap();
        Loop::new(f, None, MeasurementNoise::none(), None).unwrap()
    }

    #[test]
    fn the_input_is_held_and_observers_see_every_boundary() {
        let mut p = Substepped {
            x: 0.0,
            t: 0.0,
            inputs: Vec::new(),
            holds: Vec::new(),
        };
        let mut lp = substepped_loop();
        let mut log = Log::default();
        let s = drive(&mut p, &mut lp, 0, 9, vec![0.0], &mut [&mut log]).unwrap();
        assert_eq!(s.outcome, Outcome::Complete);
        // The impulse of sample 0 is held over steps 0-2, then zero.
        assert_eq!(p.inputs, [1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        // Held once per sample (boundaries 0, 3, 6, 9), not once per step.
        assert_eq!(p.holds, [1.0, 0.0, 0.0, 0.0]);
        // Samples at boundaries 0, 3, 6, 9.
        assert_eq!(lp.record().len(), 4);
        let b: Vec<String> = (0..=9).map(|k| format!("b{k}")).collect();
        let mut want: Vec<String> = b[..=4].to_vec();
        want.extend(["sync4:running".into(), "save4:2".into()]);
        want.extend(b[5..=8].iter().cloned());
        want.extend(["sync8:running".into(), "save8:3".into(), "b9".into()]);
        want.extend(["sync9:complete".into(), "save9:4".into()]);
        assert_eq!(log.events, want);
    }

    #[test]
    fn a_stop_checkpoints_and_a_refused_state_fails() {
        let new = || Substepped {
            x: 0.0,
            t: 0.0,
            inputs: Vec::new(),
            holds: Vec::new(),
        };
        let (mut p, mut lp) = (new(), substepped_loop());
        let mut log = Log {
            stop_at: Some(5),
            ..Log::default()
        };
        let s = drive(&mut p, &mut lp, 0, 9, vec![0.0], &mut [&mut log]).unwrap();
        assert_eq!(
            s.outcome,
            Outcome::Interrupted("interrupted at step 5".into())
        );
        assert_eq!(s.steps, 5);
        assert_eq!(log.events.last().unwrap(), "save5:2");
        let (mut p, mut lp) = (new(), substepped_loop());
        let mut log = Log {
            refuse: true,
            ..Log::default()
        };
        let s = drive(&mut p, &mut lp, 0, 9, vec![0.0], &mut [&mut log]).unwrap();
        assert_eq!(s.outcome, Outcome::Failed("failed: unsound".into()));
        assert_eq!(s.steps, 4);
        assert_eq!(log.events.last().unwrap(), "failed4:failed: unsound");
        // A plant's own failure ends the run as failed, with its message.
        let (mut p, mut lp) = (new(), substepped_loop());
        p.x = f64::NAN;
        let s = drive(&mut p, &mut lp, 0, 9, vec![0.0], &mut []).unwrap();
        assert_eq!(s.outcome, Outcome::Failed("failed: x is NaN".into()));
    }
}
