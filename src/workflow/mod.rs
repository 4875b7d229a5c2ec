//! Workflows: what the subcommands and the chains run.
