//! The stages of the Rijke chain, in groups.

mod closed;
mod envelope;
mod model;
mod open;
mod sweep;

pub(super) use closed::{spectra, switch_on};
pub(super) use envelope::envelope;
pub(super) use model::{design, identification};
pub(super) use open::{limit_cycle, linearity, phase_shift};
pub(super) use sweep::{length_sweep, nu_gap};
