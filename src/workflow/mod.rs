//! Workflows: what the subcommands and the chains run.

pub mod case;
pub mod driver;
pub mod observers;
pub mod probe_file;
