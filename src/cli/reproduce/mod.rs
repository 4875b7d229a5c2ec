//! `cavity reproduce CASE.toml --out DIR [--quick] [--set k=v]... [--redo STAGE]...`:
//! a paper section end to end, as a list of resumable stages (the chains
//! and their stage runner are `cavity::workflow::chains`).

use ::cavity::workflow::case::PlantKind;
use ::cavity::workflow::chains::{cavity, rijke};
use anyhow::{Context, Result};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Case file (a Rijke tube case has `plant = "rijke"`).
    pub case: PathBuf,
    /// Output directory (created; a rerun into it resumes).
    #[arg(long)]
    pub out: PathBuf,
    /// Shorter records and a coarser length sweep (for tests).
    #[arg(long)]
    pub quick: bool,
    /// Override a case key: --set length_mm=900 (repeatable).
    #[arg(long = "set")]
    pub set: Vec<String>,
    /// Rerun this stage and all later ones even if done (repeatable).
    #[arg(long)]
    pub redo: Vec<String>,
    /// LQG control weight qu (J = sum y^2 + qu u^2); default: the chain's
    /// setting (cavity: the paper's 2.5e-3; Rijke: 1e4, see README).
    #[arg(long)]
    pub qu: Option<f64>,
}

pub fn run(args: Args) -> Result<()> {
    let origin = args.case.display().to_string();
    let text = std::fs::read_to_string(&args.case)
        .with_context(|| format!("{origin}: cannot read the case file"))?;
    match PlantKind::of_text(&text) {
        PlantKind::Rijke => {
            let mut chain = rijke::Chain::load(&args.case, &text, &args.set, args.quick)?;
            if let Some(qu) = args.qu {
                chain.s.qu = qu;
            }
            chain.run(&args.out, &args.redo)?;
        }
        PlantKind::Cavity => {
            let mut chain = cavity::Chain::load(&args.case, &text, &args.set, args.quick)?;
            if let Some(qu) = args.qu {
                chain.s.qu = qu;
            }
            chain.run(&args.out, &args.redo)?;
        }
    }
    Ok(())
}
