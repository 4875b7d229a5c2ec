//! SIGINT / SIGTERM as an observer: a stop request (any number of signals
//! arriving together, see [`crate::workflow::signals`]) ends the run at the
//! next step boundary, with a checkpoint. A signal two seconds or more
//! after the first ends the process at once; then the record's status
//! still says so (`interrupted at step S without a checkpoint`).

use crate::workflow::driver::{Ctx, Flow, Observer};
use crate::workflow::probe_file::mark_status;
use crate::workflow::signals::{self, LastWordsGuard, Polling};
use crate::workflow::status::RunStatus;
use anyhow::Result;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

pub struct StopSignal {
    _polling: Polling,
    _last_words: Option<LastWordsGuard>,
    /// The step being run, for the last-signal path's status.
    step: Arc<AtomicU64>,
    /// `CAVITY_STEP_DELAY_MS`: a pause before every step, so that a test
    /// can hold a run inside a step while it sends its signals.
    delay: Option<std::time::Duration>,
}

impl StopSignal {
    /// Polls for stop requests; `record`: the record whose status the
    /// last-signal path rewrites (it must exist, written by a flush).
    pub fn register(record: Option<PathBuf>) -> Result<Self> {
        let step = Arc::new(AtomicU64::new(0));
        let polling = Polling::start()?;
        let last_words = record.map(|path| {
            let step = Arc::clone(&step);
            signals::on_last_signal(move |_| {
                let st = RunStatus::Interrupted {
                    step: step.load(Ordering::SeqCst),
                    checkpoint: false,
                };
                // Held: the process ends next, and no flush may follow.
                if let Err(e) = mark_status(&path, &st, true) {
                    eprintln!("error: {e:#}");
                }
            })
        });
        Ok(StopSignal {
            _polling: polling,
            _last_words: last_words,
            step,
            delay: std::env::var("CAVITY_STEP_DELAY_MS")
                .ok()
                .and_then(|s| s.parse().ok())
                .map(std::time::Duration::from_millis),
        })
    }
}

impl<P: ?Sized> Observer<P> for StopSignal {
    fn before_step(&mut self, cx: &mut Ctx<P>) -> Result<Flow> {
        self.step.store(cx.step, Ordering::SeqCst);
        if let Some(d) = self.delay {
            std::thread::sleep(d);
        }
        Ok(if signals::requested().is_some() {
            Flow::Stop(format!("interrupted at step {}", cx.step))
        } else {
            Flow::Continue
        })
    }
}
