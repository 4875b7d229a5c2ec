use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Case file (TOML).
    pub case: PathBuf,
}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`cavity check` is not implemented yet (issue 3)")
}
