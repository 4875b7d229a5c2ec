//! `cavity`: simulate, identify, design and validate feedback control of
//! flow resonances. Only this binary prints and exits; the crates return errors.

mod cli;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "cavity",
    version,
    about = "Feedback control of flow resonances: cavity DNS, OCID/ERA models, LQG regulators"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a case (DNS or other plant) and write its probe record.
    Run(cli::run::Args),
    /// Validate a case file and print its derived quantities.
    Check(cli::check::Args),
    /// Strouhal numbers and levels of the strongest peaks of a probe record.
    Spectrum(cli::spectrum::Args),
    /// OKID/OCID + ERA: a balanced state-space model from an input-output record.
    Identify(cli::identify::Args),
    /// Regulator design on an identified model: LQG, or H-infinity loop shaping.
    Design(cli::design::Args),
    /// Vinnicombe's nu-gap between two models, and the chordal distance against frequency.
    Nugap(cli::nugap::Args),
    /// Model frequency response against the spectral estimate of a record.
    Validate(cli::validate::Args),
    /// Benchmarks of the hot loops (solver right-hand side, control algorithms).
    Bench(cli::bench::Args),
    /// Export a controller file as a C header (double and float step functions) or JSON.
    Export(cli::export::Args),
    /// Sweep a case key (e.g. --mach 0.4,0.5): one run per value, resumable, with a summary.
    Sweep(cli::sweep::Args),
    /// A paper section end to end as resumable stages (the Rijke tube: Section 5).
    Reproduce(cli::reproduce::Args),
}

fn main() {
    let cli = Cli::parse();
    if let Err(e) = cavity_solver::simd::check_isa_override() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
    // faer splits its dense work (SVD, eigen, products) into as many parts as
    // its parallelism says, and sums in that order: by default the rayon
    // pool's size, so a model identified on 1 core and on 2 differed in the
    // 14th digit. A fixed split of two keeps results the same whatever
    // RAYON_NUM_THREADS is (a one-thread pool runs both parts in turn).
    faer::set_global_parallelism(faer::Par::rayon(2));
    let res = match cli.cmd {
        Cmd::Run(a) => cli::run::run(a),
        Cmd::Check(a) => cli::check::run(a),
        Cmd::Spectrum(a) => cli::spectrum::run(a),
        Cmd::Identify(a) => cli::identify::run(a),
        Cmd::Design(a) => cli::design::run(a),
        Cmd::Nugap(a) => cli::nugap::run(a),
        Cmd::Validate(a) => cli::validate::run(a),
        Cmd::Bench(a) => cli::bench::run(a),
        Cmd::Export(a) => cli::export::run(a),
        Cmd::Sweep(a) => cli::sweep::run(a),
        Cmd::Reproduce(a) => cli::reproduce::run(a),
    };
    if let Err(e) = res {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
