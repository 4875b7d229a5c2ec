//! One module per subcommand: its arguments and its driver.

pub mod bench;
pub mod check;
pub mod design;
pub mod export;
pub mod identify;
pub mod reproduce;
pub mod run;
pub mod spectrum;
pub mod sweep;
pub mod validate;

/// Where `identify` and `design` write without `--out`: `<stem>-<what>.h5`
/// in the current directory (the next step of a pipeline needs the file;
/// writing nothing in silence broke it).
pub fn default_out(input: &std::path::Path, what: &str) -> std::path::PathBuf {
    let stem = input
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    std::path::PathBuf::from(format!("{stem}-{what}.h5"))
}

/// A record, its signals taken from `--columns` if given.
pub fn read_record(
    path: &std::path::Path,
    columns: Option<&str>,
) -> anyhow::Result<cavity_control::TimeSeries> {
    let cols = columns
        .map(cavity_control::columns::Columns::parse)
        .transpose()
        .map_err(anyhow::Error::msg)?;
    Ok(cavity_control::TimeSeries::read_with(path, cols.as_ref())?)
}
