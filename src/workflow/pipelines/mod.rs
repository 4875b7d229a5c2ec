//! The pipelines, one copy each: record -> model ([`identify`]), model ->
//! controller ([`design`]), spectra and peaks ([`spectra`]), statistics
//! ([`stats`]), with the record and frequency-response helpers they share.
//! The subcommands and both chains call them.

pub mod design;
pub mod fit;
pub mod identify;
pub mod record;
pub mod response;
pub mod spectra;
pub mod stats;
