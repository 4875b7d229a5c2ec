use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Model HDF5 file written by `cavity identify`.
    pub model: PathBuf,
    /// Input-output record (.h5 or .csv).
    pub data: PathBuf,
    /// Bode plot of the model against the spectral estimate.
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`cavity validate` is not implemented yet (issue 2)")
}
