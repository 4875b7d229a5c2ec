//! Workflows: what the subcommands and the chains run.

pub mod case;
pub mod chains;
pub mod pipelines;
pub mod pool;
