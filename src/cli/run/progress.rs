//! Progress of a run on stderr: an indicatif bar on a terminal (time, step,
//! steps per second, ETA, probe pressure), one log line per interval when
//! stderr is not a terminal (a batch job's log, a sweep's child).

use cavity::workflow::driver::{Ctx, Observer};
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::time::{Duration, Instant};

pub enum Progress {
    Bar(ProgressBar),
    Log {
        every: Duration,
        last: Instant,
        start: Instant,
        total: u64,
    },
}

impl Progress {
    /// `total` steps (or samples) to go in this invocation.
    pub fn new(total: u64) -> Progress {
        if std::io::stderr().is_terminal() {
            let bar = ProgressBar::new(total);
            bar.set_style(
                ProgressStyle::with_template(
                    "{elapsed_precise} [{wide_bar}] {pos}/{len} steps {per_sec} ETA {eta} {msg}",
                )
                .expect("the template is valid"),
            );
            Progress::Bar(bar)
        } else {
            let now = Instant::now();
            Progress::Log {
                every: log_interval(),
                last: now,
                start: now,
                total,
            }
        }
    }

    /// `done` of the total; `step` the solver's step index, `t` its time,
    /// `p` the sensor pressure.
    pub fn update(&mut self, done: u64, step: u64, t: f64, p: f64) {
        match self {
            Progress::Bar(bar) => {
                bar.set_position(done);
                bar.set_message(format!("step {step} t = {t:.3} p_sensor = {p:.6}"));
            }
            Progress::Log {
                every,
                last,
                start,
                total,
            } => {
                if last.elapsed() >= *every || done == *total {
                    *last = Instant::now();
                    let el = start.elapsed().as_secs_f64();
                    let rate = done as f64 / el.max(1e-9);
                    let eta = (*total - done.min(*total)) as f64 / rate.max(1e-9);
                    eprintln!(
                        "run: step {step} ({done}/{total}) t = {t:.4} p_sensor = {p:.6} \
                         {rate:.1} steps/s elapsed {el:.0} s ETA {eta:.0} s"
                    );
                }
            }
        }
    }

    pub fn finish(&self) {
        if let Progress::Bar(bar) = self {
            bar.finish();
        }
    }
}

/// Seconds between log lines: 10, or `CAVITY_LOG_EVERY` (tests, batch jobs).
fn log_interval() -> Duration {
    std::env::var("CAVITY_LOG_EVERY")
        .ok()
        .and_then(|s| s.parse::<f64>().ok())
        .filter(|s| s.is_finite() && *s >= 0.0)
        .map_or(Duration::from_secs(10), Duration::from_secs_f64)
}

/// Progress as a run observer: updated after every step with the sensor
/// reading the controller saw last.
impl<P: cavity_control::plant::Plant> Observer<P> for Progress {
    fn after_step(&mut self, cx: &mut Ctx<P>) -> anyhow::Result<()> {
        let p = cx.y_measured.first().copied().unwrap_or(f64::NAN);
        self.update(cx.step - cx.start, cx.step, cx.plant.time(), p);
        Ok(())
    }

    fn end(&mut self, _cx: &mut Ctx<P>) -> anyhow::Result<()> {
        self.finish();
        Ok(())
    }
}
