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
//! checkpoint stays), then `sync` with a status ("running", "complete",
//! "interrupted at step s"): the record makes its rows durable and says how
//! many; then `save`: the checkpointer writes the state with that count. A complete or interrupted run ends with a checkpoint; a failed run
//! ends with `failed` (the record keeps the failure as its status).
//!
//! A checkpoint at s holds the loop state after the sample at s, so a run
//! restarted from it does not sample s again and continues bit for bit.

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
    fn sync(&mut self, _cx: &mut Ctx<P>, _status: &str) -> Result<()> {
        Ok(())
    }
    /// After every observer's `sync`: write the run's state (the
    /// checkpointer, which stores `record_len` as the syncs left it).
    fn save(&mut self, _cx: &mut Ctx<P>, _status: &str) -> Result<()> {
        Ok(())
    }
    /// When stepping ends, before the final checkpoint or failure.
    fn end(&mut self, _cx: &mut Ctx<P>) -> Result<()> {
        Ok(())
    }
    /// The run failed with `msg` (no checkpoint follows).
    fn failed(&mut self, _cx: &mut Ctx<P>, _msg: &str) -> Result<()> {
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
    let spp = plant.steps_per_sample();
    let mut held = held;
    let mut y_measured = plant.measure();
    let mut record_len = 0u64;
    let mut s = start;
    let started = Instant::now();
    macro_rules! cx {
        () => {
            Ctx {
                plant: &*plant,
                lp: &mut *lp,
                step: s,
                start,
                end,
                y_measured: &y_measured,
                record_len: &mut record_len,
            }
        };
    }
    let ended: Result<(), Outcome> = 'run: loop {
        if s.is_multiple_of(spp) && lp.sample_index() == s / spp {
            let smp = lp.compute(plant.time(), plant.measure());
            y_measured.clone_from(&smp.y_measured);
            held.clone_from(&smp.plant_input);
            plant.hold(&held);
        }
        let mut checkpoint = false;
        for o in observers.iter_mut() {
            match o.boundary(&mut cx!())? {
                Flow::Continue => {}
                Flow::Checkpoint => checkpoint = true,
                Flow::Stop(msg) => break 'run Err(Outcome::Interrupted(msg)),
            }
        }
        if checkpoint {
            if let Err(msg) = verify(observers, &mut cx!()) {
                break Err(Outcome::Failed(msg));
            }
            checkpoint_all(observers, &mut cx!(), "running")?;
        }
        if s == end {
            break Ok(());
        }
        for o in observers.iter_mut() {
            if let Flow::Stop(msg) = o.before_step(&mut cx!())? {
                break 'run Err(Outcome::Interrupted(msg));
            }
        }
        if let Err(e) = plant.step(&held) {
            break Err(Outcome::Failed(format!("failed: {e}")));
        }
        s += 1;
        for o in observers.iter_mut() {
            o.after_step(&mut cx!())?;
        }
    };
    let wall_s = started.elapsed().as_secs_f64();
    for o in observers.iter_mut() {
        o.end(&mut cx!())?;
    }
    let status = match &ended {
        Ok(()) => Ok("complete".to_string()),
        Err(Outcome::Interrupted(msg)) => Ok(msg.clone()),
        Err(Outcome::Failed(msg)) => Err(msg.clone()),
        Err(Outcome::Complete) => unreachable!("a run ends complete only through Ok"),
    };
    let status = status.and_then(|st| verify(observers, &mut cx!()).map(|()| st));
    let outcome = match status {
        Ok(st) => {
            checkpoint_all(observers, &mut cx!(), &st)?;
            ended.err().unwrap_or(Outcome::Complete)
        }
        Err(msg) => {
            for o in observers.iter_mut() {
                o.failed(&mut cx!(), &msg)?;
            }
            Outcome::Failed(msg)
        }
    };
    Ok(Summary {
        outcome,
        steps: s - start,
        wall_s,
    })
}

/// `sync` of every observer, then `save` of every observer.
fn checkpoint_all<P>(
    observers: &mut [&mut dyn Observer<P>],
    cx: &mut Ctx<P>,
    status: &str,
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
