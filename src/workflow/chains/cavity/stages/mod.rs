//! The eleven stages of the cavity chain, in groups.

mod closed;
mod envelope;
mod forcing_design;
mod identification_md;
mod model;
mod nu_gap;
mod open;
mod results;
mod robust;

pub(super) use closed::{closed_design, closed_mach, spectra};
pub(super) use envelope::{
    check_settings as envelope_check, default_grid as envelope_default_grid, envelope_dns,
    envelope_family, envelope_map, envelope_models,
};
pub(super) use model::{design, identification, reidentification};
pub(super) use nu_gap::nu_gap;
pub(super) use open::{LINEARITY_RUNS, linearity, open_loop, phasor};
pub(super) use robust::robust;
