//! Workflows: what the subcommands and the chains run.

pub mod case;
