//! Reading a case with command-line `--set key=value` overrides (shared by
//! `cavity check` and `cavity run`).

use anyhow::{Context, Result, bail};
use cavity_solver::case::Case;
use std::path::Path;

/// Reads a case file, applies `key=value` overrides to the parsed TOML table
/// (so they are validated like the file itself) and returns the case with the
/// TOML text that describes it (the file's text, or the overridden table).
pub fn load_case(path: &Path, sets: &[String]) -> Result<(Case, String)> {
    let origin = path.display().to_string();
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{origin}: cannot read the case file"))?;
    if sets.is_empty() {
        return Ok((Case::from_toml_str(&text, &origin)?, text));
    }
    let mut table: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| anyhow::anyhow!("{origin}: {e}"))?;
    for s in sets {
        apply_set(&mut table, s)?;
    }
    let effective = format!(
        "# {origin} with --set {}\n{}",
        sets.join(" --set "),
        toml::to_string(&table)?
    );
    let case = Case::from_toml_value(toml::Value::Table(table), &format!("{origin} (with --set)"))?;
    Ok((case, effective))
}

/// `a.b.c=value`: value is read as a TOML value (number, boolean, string,
/// array); a bare word that is not valid TOML is taken as a string.
pub fn apply_set(table: &mut toml::Table, set: &str) -> Result<()> {
    let Some((key, raw)) = set.split_once('=') else {
        bail!("--set {set}: expected KEY=VALUE, e.g. --set flow.mach=0.5");
    };
    let key = key.trim();
    let raw = raw.trim();
    let value = match format!("v = {raw}").parse::<toml::Table>() {
        Ok(mut t) => t.remove("v").expect("the key v was just written"),
        Err(_) => toml::Value::String(raw.to_string()),
    };
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        bail!("--set {set}: the key '{key}' has an empty part; expected e.g. flow.mach");
    }
    let mut t = table;
    for p in &parts[..parts.len() - 1] {
        let entry = t
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        t = match entry {
            toml::Value::Table(sub) => sub,
            _ => bail!("--set {set}: '{p}' is not a table in the case"),
        };
    }
    t.insert(parts[parts.len() - 1].to_string(), value);
    Ok(())
}
