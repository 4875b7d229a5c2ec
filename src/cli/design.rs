use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Model HDF5 file written by `cavity identify`.
    pub model: PathBuf,
    /// Control weight qu (scalar, Qu = qu I).
    #[arg(long)]
    pub qu: f64,
    /// Measurement noise variance.
    #[arg(long)]
    pub noise_var: f64,
    /// Process noise variance at the plant input.
    #[arg(long, default_value_t = 1.0)]
    pub process_var: f64,
    /// Actuator L(s) = K wn^2 / (s^2 + 2 zeta wn s + wn^2) in series: WN,ZETA,K.
    #[arg(long)]
    pub actuator: Option<String>,
    /// Where to write the controller HDF5 file.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`cavity design` is not implemented yet (issue 2)")
}
