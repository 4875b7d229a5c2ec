//! SIGINT / SIGTERM as an observer: the first signal ends the run at the
//! next step boundary (with a checkpoint); a second one while the first is
//! pending ends the process at once.

use crate::workflow::driver::{Ctx, Flow, Observer};
use anyhow::Result;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

pub struct StopSignal {
    flag: Arc<AtomicBool>,
}

impl StopSignal {
    /// Registers the handlers (once per process is enough; more is harmless).
    pub fn register() -> Result<Self> {
        let flag = Arc::new(AtomicBool::new(false));
        for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            signal_hook::flag::register_conditional_shutdown(sig, 130, Arc::clone(&flag))?;
            signal_hook::flag::register(sig, Arc::clone(&flag))?;
        }
        Ok(StopSignal { flag })
    }
}

impl<P: ?Sized> Observer<P> for StopSignal {
    fn before_step(&mut self, cx: &mut Ctx<P>) -> Result<Flow> {
        Ok(if self.flag.load(Ordering::SeqCst) {
            Flow::Stop(format!("interrupted at step {}", cx.step))
        } else {
            Flow::Continue
        })
    }
}
