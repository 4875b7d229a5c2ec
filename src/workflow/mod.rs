//! Workflows: what the subcommands and the chains run.
//!
//! - [`case`]: a case file read once, its plant kind ([`case::CaseKind`]);
//! - [`driver`]: the one sampled-data loop over any plant, with
//!   [`observers`] (record, checkpoints, snapshots, blow-up guard, stop);
//! - [`probe_file`]: the incremental probe record `probes.h5`;
//! - [`pipelines`]: record -> model (identify), model -> controller
//!   (design), spectra and statistics, one copy each;
//! - [`chains`]: the paper's sections as resumable stages over them;
//! - [`pool`]: the child-process pool of sweeps and chains;
//! - [`signals`]: SIGINT/SIGTERM for the whole process (one request, then
//!   a last signal); [`out_lock`]: one writer per output directory;
//! - [`status`]: a run's status as its record says it;
//! - [`budget`]: the memory and work of the linear-systems commands,
//!   estimated from the sizes before they allocate;
//! - [`slurm`]: their Slurm scripts.

pub mod budget;
pub mod case;
pub mod chains;
pub mod driver;
pub mod observers;
pub mod out_lock;
pub mod pipelines;
pub mod pool;
pub mod probe_file;
pub mod signals;
pub mod slurm;
pub mod status;
