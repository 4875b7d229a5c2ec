//! The library layer between the crates (`cavity-control`, `cavity-solver`)
//! and the command line: the sampled-data driver and its observers, the
//! pipelines (record -> model -> controller) and the chains that reproduce
//! the paper, so that every subcommand and every chain calls one copy of
//! each. The binary (`src/main.rs`, `src/cli/`) parses arguments, prints and
//! exits; this layer returns errors.
//!
//! It returns `anyhow` errors with context: it is the application's own
//! orchestration (child processes, files, stages), and every error it
//! returns ends in the binary's message. The crates below it return typed
//! (`thiserror`) errors.

pub mod plot;
pub mod workflow;
