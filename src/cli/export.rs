//! `cavity export CTRL.h5 --format c|json [--out FILE] [--name PREFIX]`:
//! the regulator of a controller file as a C99 header (double and float
//! step functions, for a DSP board) or as JSON.

use anyhow::{Context, Result};
use cavity_control::controller_io::ControllerFile;
use cavity_control::export::{self, ExportInfo};
use std::path::PathBuf;

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Format {
    /// Self-contained C99 header.
    C,
    /// JSON object with dt, sizes, A, B, C, D and the design attributes.
    Json,
}

#[derive(clap::Args)]
pub struct Args {
    /// Controller HDF5 file written by `cavity design`.
    pub controller: PathBuf,
    #[arg(long, value_enum)]
    pub format: Format,
    /// Output file (default: stdout).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Prefix of every C symbol (a C identifier).
    #[arg(long, default_value = "cavity_ctrl")]
    pub name: String,
}

pub fn run(args: Args) -> Result<()> {
    // Check the name before reading anything, so a typo costs nothing.
    export::check_c_name(&args.name).context("--name")?;
    let cf = ControllerFile::read(&args.controller)?;
    let info = ExportInfo::from_controller_file(&cf, &args.controller.display().to_string());
    let text = match args.format {
        Format::C => export::to_c_header(&cf.controller, &info, &args.name)?,
        Format::Json => {
            let mut s = serde_json::to_string_pretty(&export::to_json(&cf.controller, &info)?)?;
            s.push('\n');
            s
        }
    };
    match &args.out {
        Some(p) => cavity_control::h5io::write_text_atomic(p, &text)?,
        None => print!("{text}"),
    }
    Ok(())
}
