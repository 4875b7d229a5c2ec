//! cavity-control: pure linear-systems code with no fluid in it.
//!
//! State-space models, Markov parameters, OKID/OCID, ERA, Riccati, LQG,
//! spectra, forcing signals and the nu-gap, following Illingworth, Morgans
//! & Rowley (J. Sound Vib. 2010), Sections 2-3 and Appendices A-B.

pub mod certificate;
pub mod closed_loop;
pub mod columns;
pub mod controller_io;
pub mod controllers;
pub mod coprime;
pub mod daq;
pub mod disk_margin;
pub mod era;
pub mod error;
pub mod export;
pub mod filters;
pub mod frf;
pub mod frf_io;
pub mod growth;
pub mod h5io;
pub mod input_design;
pub mod linalg;
pub mod linearity;
pub mod loop_shaping;
pub mod lqg;
pub mod lti;
pub mod lti_plant;
pub mod margins;
pub mod markov;
pub mod model_io;
pub mod nugap;
pub mod observer_order;
pub mod okid;
pub mod plant;
pub mod record_meta;
pub mod reduce;
pub mod riccati;
pub mod sampling;
pub mod signals;
pub mod spectral;
pub mod timeseries;
pub mod validation;

pub use error::{ControlError, Result};
pub use lti::StateSpace;
pub use timeseries::TimeSeries;

#[cfg(test)]
mod test_systems;
