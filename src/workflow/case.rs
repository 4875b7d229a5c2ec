//! A case file read once: its plant kind, parsed into [`CaseKind`], with the
//! effective TOML text (the file's, or the table after `--set` overrides).
//! Every command dispatches on the kind instead of looking at the text.

use anyhow::{Context, Result, anyhow, bail};
use cavity_solver::case::Case;
use cavity_solver::rijke::RijkeCase;
use std::path::{Path, PathBuf};

/// Which plant a case describes, from its top-level `plant` key (absent for
/// the cavity DNS, `plant = "rijke"` for the Rijke tube).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlantKind {
    Cavity,
    Rijke,
}

impl PlantKind {
    /// The kind a case text names. Text that does not parse is taken as a
    /// cavity case, whose parser then reports the error with its line.
    pub fn of_text(text: &str) -> PlantKind {
        match cavity_solver::rijke::plant_of(text).as_deref() {
            Some("rijke") => PlantKind::Rijke,
            _ => PlantKind::Cavity,
        }
    }
}

/// A parsed case of either plant.
#[derive(Debug, Clone)]
pub enum CaseKind {
    Cavity(Box<Case>),
    Rijke(Box<RijkeCase>),
}

impl CaseKind {
    pub fn kind(&self) -> PlantKind {
        match self {
            CaseKind::Cavity(_) => PlantKind::Cavity,
            CaseKind::Rijke(_) => PlantKind::Rijke,
        }
    }
}

/// A case as read from its file.
#[derive(Debug, Clone)]
pub struct CaseFile {
    pub case: CaseKind,
    /// The effective TOML text (what runs write beside their record).
    pub text: String,
    /// The file's path as given (for messages).
    pub origin: String,
    /// The directory relative paths in the case are resolved against.
    pub dir: PathBuf,
}

/// Reads and parses a case file of any plant, with `--set` overrides.
pub fn load(path: &Path, sets: &[String]) -> Result<CaseFile> {
    let origin = path.display().to_string();
    let raw = std::fs::read_to_string(path)
        .with_context(|| format!("{origin}: cannot read the case file"))?;
    let (text, value, where_) = effective(&raw, &origin, sets)?;
    let case = match PlantKind::of_text(&text) {
        PlantKind::Rijke => CaseKind::Rijke(Box::new(RijkeCase::from_toml_str(&text, &where_)?)),
        PlantKind::Cavity => CaseKind::Cavity(Box::new(match value {
            Some(v) => Case::from_toml_value(v, &where_)?,
            None => Case::from_toml_str(&text, &where_)?,
        })),
    };
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
    Ok(CaseFile {
        case,
        text,
        origin,
        dir,
    })
}

/// The effective text of a case with overrides, the overridden table (when
/// there are overrides) and the name to give in messages.
fn effective(
    raw: &str,
    origin: &str,
    sets: &[String],
) -> Result<(String, Option<toml::Value>, String)> {
    if sets.is_empty() {
        return Ok((raw.to_string(), None, origin.to_string()));
    }
    let mut table: toml::Table = raw
        .parse()
        .map_err(|e: toml::de::Error| anyhow!("{origin}: {e}"))?;
    for s in sets {
        apply_set(&mut table, s)?;
    }
    let text = format!(
        "# {origin} with --set {}\n{}",
        sets.join(" --set "),
        toml::to_string(&table)?
    );
    Ok((
        text,
        Some(toml::Value::Table(table)),
        format!("{origin} (with --set)"),
    ))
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
