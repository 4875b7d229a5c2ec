//! The observers a run attaches to the [`driver`](super::driver), one
//! concern each: the probe record, checkpoints, snapshots + XDMF, the
//! blow-up guard and stop signals. (Progress printing is the binary's.)

pub mod checkpoint;
pub mod guard;
pub mod record;
pub mod snapshots;
pub mod stop;

pub use checkpoint::Checkpointer;
pub use guard::BlowUpGuard;
pub use record::Record;
pub use snapshots::Snapshots;
pub use stop::StopSignal;

/// Steps between two events `interval` apart (at least 1).
pub fn every(interval: f64, dt: f64) -> u64 {
    ((interval / dt).round() as u64).max(1)
}

/// "cavity <version>", as every file the runs write says.
pub fn program() -> String {
    format!("cavity {}", env!("CARGO_PKG_VERSION"))
}
