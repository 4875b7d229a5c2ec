use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Probe record (.h5).
    pub data: PathBuf,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Plot of the spectrum.
    #[arg(long)]
    pub png: Option<PathBuf>,
}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`cavity spectrum` is not implemented yet (issue 3)")
}
