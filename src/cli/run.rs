use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Case file (TOML).
    pub case: PathBuf,
    /// Output directory.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`cavity run` is not implemented yet (issue 3)")
}
