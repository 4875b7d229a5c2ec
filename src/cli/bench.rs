#[derive(clap::Args)]
pub struct Args {
    /// What to benchmark: `solver` (default) or `control`.
    #[arg(default_value = "solver")]
    pub what: String,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`cavity bench` is not implemented yet (issues 2 and 4)")
}
