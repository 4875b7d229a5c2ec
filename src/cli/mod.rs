//! One module per subcommand: its arguments and its driver.

pub mod bench;
pub mod check;
pub mod design;
pub mod export;
pub mod identify;
pub mod identify_frf;
pub mod nugap;
pub mod reproduce;
pub mod run;
pub mod spectrum;
pub mod sweep;
pub mod validate;

/// The file name of `path` without its extension (`fallback` if it has
/// none): what default output names and Slurm job names are made of.
pub fn stem(path: &std::path::Path, fallback: &str) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| fallback.into())
}

/// Where `identify` and `design` write without `--out`: `<stem>-<what>.h5`
/// in the current directory (the next step of a pipeline needs the file;
/// writing nothing in silence broke it).
pub fn default_out(input: &std::path::Path, what: &str) -> std::path::PathBuf {
    std::path::PathBuf::from(format!("{}-{what}.h5", stem(input, "out")))
}

/// A report as JSON, through `serde_json::Value`: its keys are sorted
/// (serde_json without `preserve_order`), so they stay in the alphabetical
/// order the reports have always had, whatever the field order of the
/// report's types and of the library types it holds.
pub fn report_json(report: &impl serde::Serialize) -> anyhow::Result<serde_json::Value> {
    Ok(serde_json::to_value(report)?)
}

/// The files a subcommand wrote, for `wrote PATH` lines and `--json`'s
/// `wrote`: its output and its plot, if any.
pub fn written(out: &std::path::Path, png: Option<&std::path::PathBuf>) -> Vec<String> {
    std::iter::once(out)
        .chain(png.map(|p| p.as_path()))
        .map(|p| p.display().to_string())
        .collect()
}

/// `--columns` and the sampling options of `identify`, `spectrum` and
/// `validate`: how a lab file is read.
#[derive(clap::Args, Clone, Debug)]
pub struct ColumnsArg {
    /// Which columns are which signal, for a lab file with its own names:
    /// `time=NAME,y=NAME[,NAME...],u=NAME[,...][,uw=...,uf=...]` (CSV header
    /// names or 0-based indices; HDF5 dataset names); other columns are
    /// left out, and a column may serve one signal only.
    #[arg(long, value_name = "SPEC")]
    pub columns: Option<String>,
    /// Sampling interval, in the record's time unit: overrides the time
    /// column's steps (its first value stays the start) and the file's dt,
    /// or replaces a missing time column (default: the file's dt, else the
    /// time column's mean step).
    #[arg(long, value_name = "DT", conflicts_with = "fs")]
    pub dt: Option<f64>,
    /// Sampling rate, samples per time unit (1 / --dt; default: as --dt).
    #[arg(long, value_name = "RATE")]
    pub fs: Option<f64>,
    /// Unit of the record's time column and dt: s, ms or us; the record is
    /// converted to seconds, so frequencies are in Hz (default: the time
    /// dataset's `units` attribute if it names one of these, else the
    /// record's own unit, taken as is).
    #[arg(long, value_name = "UNIT", value_parser = ["s", "ms", "us"])]
    pub time_unit: Option<String>,
    /// Tolerance of the uniform-sampling check, as a fraction of a step:
    /// each timestamp must lie within it of the uniform grid, plus the
    /// rounding of its printed digits (CSV) or of float32.
    #[arg(long, value_name = "FRACTION", default_value_t = cavity_control::sampling::DEFAULT_TOLERANCE)]
    pub sampling_tolerance: f64,
}

impl ColumnsArg {
    /// The record at `path`, its signals taken from `--columns` if given
    /// and its time axis as the sampling options say.
    pub fn read(&self, path: &std::path::Path) -> anyhow::Result<cavity_control::TimeSeries> {
        let cols = self
            .columns
            .as_deref()
            .map(cavity_control::columns::Columns::parse)
            .transpose()
            .map_err(anyhow::Error::msg)?;
        Ok(cavity_control::TimeSeries::read_opts(
            path,
            cols.as_ref(),
            &self.sampling()?,
        )?)
    }

    /// The sampling options, checked.
    fn sampling(&self) -> anyhow::Result<cavity_control::sampling::Sampling> {
        use cavity_control::sampling::{Sampling, TimeUnit};
        let dt = match (self.dt, self.fs) {
            (Some(dt), _) if !(dt > 0.0 && dt.is_finite()) => {
                anyhow::bail!("--dt {dt}: expected a positive sampling interval")
            }
            (_, Some(fs)) if !(fs > 0.0 && fs.is_finite()) => {
                anyhow::bail!("--fs {fs}: expected a positive sampling rate")
            }
            (dt, fs) => dt.or(fs.map(|f| 1.0 / f)),
        };
        if !(self.sampling_tolerance >= 0.0 && self.sampling_tolerance < 0.5) {
            anyhow::bail!(
                "--sampling-tolerance {}: expected a fraction of a step in [0, 0.5)",
                self.sampling_tolerance
            );
        }
        Ok(Sampling {
            dt,
            time_unit: self.time_unit.as_deref().and_then(TimeUnit::parse),
            tolerance: self.sampling_tolerance,
        })
    }
}

/// `--max-memory` of the linear-systems commands.
#[derive(clap::Args, Clone, Debug)]
pub struct MemoryArg {
    /// Memory budget of the command's linear algebra, e.g. 4G or 512MiB
    /// (default: half of the machine's memory): above it the command is
    /// refused before it allocates, with its estimate.
    #[arg(long, value_name = "SIZE", value_parser = cavity::workflow::budget::parse_bytes)]
    pub max_memory: Option<u64>,
}

impl MemoryArg {
    pub fn budget(&self) -> cavity::workflow::budget::Budget {
        cavity::workflow::budget::Budget::new(self.max_memory)
    }
}

/// The Slurm options of `sweep` and `reproduce` with `--emit-slurm`.
#[derive(clap::Args, Clone, Debug)]
pub struct SlurmArgs {
    /// Slurm --time of each job (each array task of a sweep).
    #[arg(long, default_value = "24:00:00")]
    pub slurm_time: String,
    /// Slurm --cpus-per-task: the cores (RAYON_NUM_THREADS) of each DNS run.
    #[arg(long, default_value_t = 2)]
    pub slurm_cpus: usize,
    /// Slurm partition (none: the cluster's default).
    #[arg(long)]
    pub slurm_partition: Option<String>,
}

impl SlurmArgs {
    /// The options of jobs named `cavity-<case stem><suffix>`.
    pub fn options(
        &self,
        case: &std::path::Path,
        suffix: &str,
    ) -> anyhow::Result<cavity::workflow::slurm::SlurmOptions> {
        if self.slurm_cpus == 0 {
            anyhow::bail!("--slurm-cpus 0: expected at least 1 core per DNS run");
        }
        Ok(cavity::workflow::slurm::SlurmOptions {
            time: self.slurm_time.clone(),
            cpus: self.slurm_cpus,
            partition: self.slurm_partition.clone(),
            job_name: format!("cavity-{}{suffix}", stem(case, "case")),
        })
    }
}
