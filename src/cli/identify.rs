use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Input-output record (.h5 or .csv). With uw and uf present, OCID (closed loop) is used.
    pub data: PathBuf,
    /// Model order n.
    #[arg(long)]
    pub order: Option<usize>,
    /// Number of Markov parameters K to compute.
    #[arg(long)]
    pub markov: Option<usize>,
    /// Observer order p (horizon of the observer Markov parameters).
    #[arg(long)]
    pub observer_order: Option<usize>,
    /// Where to write the model HDF5 file.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`cavity identify` is not implemented yet (issue 2)")
}
