//! The points of a sweep: the swept values, each point's directory and its
//! effective case, all validated before anything is written.

use anyhow::{Context, Result, bail};
use cavity::workflow::case::PlantKind;
use cavity::workflow::case::apply_set;
use cavity_control::h5io;
use cavity_solver::case::Case;
use std::path::{Path, PathBuf};

/// One point of the sweep: `DIR/<key>=<raw>/` with its own case file.
#[derive(Debug, Clone)]
pub struct Point {
    /// `<key>=<raw>`, also the directory name.
    pub label: String,
    /// The value as given on the command line (kept as text so that an
    /// integer key stays an integer in the case).
    pub raw: String,
    pub value: f64,
    pub dir: PathBuf,
    /// The point's case table and its text (what `case.toml` holds).
    pub table: toml::Table,
    pub text: String,
}

#[derive(Debug)]
pub struct Plan {
    pub key: String,
    /// The base case file, absolute.
    pub base: PathBuf,
    /// A Rijke-tube case (`plant = "rijke"`): `--steps` goes to the child,
    /// since those cases have no solver step to fold into t_end.
    pub rijke: bool,
    pub out: PathBuf,
    pub points: Vec<Point>,
}

/// `0.4,0.5,0.6` -> [("0.4", 0.4), ...]: finite numbers, no empty item, no
/// value twice (two points would share a directory's meaning).
pub fn parse_values(flag: &str, list: &str) -> Result<Vec<(String, f64)>> {
    let items: Vec<&str> = list.split(',').map(str::trim).collect();
    if items.iter().all(|s| s.is_empty()) {
        bail!("{flag} '{list}': expected a comma-separated list of numbers, e.g. 0.4,0.5");
    }
    let mut out: Vec<(String, f64)> = Vec::new();
    for s in items {
        if s.is_empty() {
            bail!("{flag} '{list}': an empty item; expected numbers separated by single commas");
        }
        let v: f64 = s
            .parse()
            .ok()
            .filter(|v: &f64| v.is_finite())
            .with_context(|| format!("{flag} '{list}': '{s}' is not a finite number"))?;
        if let Some((prev, _)) = out.iter().find(|(_, w)| *w == v) {
            bail!("{flag} '{list}': '{s}' repeats the value '{prev}'");
        }
        out.push((s.to_string(), v));
    }
    Ok(out)
}

/// The table path `a.b.c` of a dotted key, checked for empty parts.
fn key_parts(key: &str) -> Result<Vec<&str>> {
    let parts: Vec<&str> = key.split('.').collect();
    if key.trim() != key || parts.iter().any(|p| p.is_empty()) {
        bail!("--key '{key}': expected a dotted case key, e.g. flow.mach or geometry.l_over_d");
    }
    Ok(parts)
}

/// Relative paths in keys named `file` or `*_file` (controller files) are
/// taken from the case's directory; a point's case lives elsewhere, so they
/// are made absolute.
fn absolutize_files(table: &mut toml::Table, base_dir: &Path) {
    for (k, v) in table.iter_mut() {
        match v {
            toml::Value::Table(t) => absolutize_files(t, base_dir),
            toml::Value::String(s) if k == "file" || k.ends_with("_file") => {
                let p = Path::new(s.as_str());
                if p.is_relative() {
                    *s = base_dir.join(p).display().to_string();
                }
            }
            _ => {}
        }
    }
}

/// The first key (dotted) at which two tables differ, for error messages.
pub fn first_difference(a: &toml::Table, b: &toml::Table, prefix: &str) -> Option<String> {
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    for k in keys {
        let name = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match (a.get(k), b.get(k)) {
            (Some(toml::Value::Table(x)), Some(toml::Value::Table(y))) => {
                if let Some(d) = first_difference(x, y, &name) {
                    return Some(d);
                }
            }
            (x, y) if x != y => return Some(name),
            _ => {}
        }
    }
    None
}

/// Builds and validates every point. Nothing is written here.
pub fn build(
    case: &Path,
    key: &str,
    values: &[(String, f64)],
    sets: &[String],
    steps: Option<u64>,
    out: &Path,
) -> Result<Plan> {
    let parts = key_parts(key)?;
    for s in sets {
        let k = s.split_once('=').map_or(s.as_str(), |(k, _)| k).trim();
        if k == key {
            bail!("--set {s}: the swept key {key} cannot also be set");
        }
    }
    if steps == Some(0) {
        bail!("--steps 0: expected at least one step");
    }
    let b = Base::read(case, sets)?;
    check_swept_key(&b, &parts, key)?;
    let points = values
        .iter()
        .map(|v| point(&b, key, v, sets, steps, out))
        .collect::<Result<Vec<_>>>()?;
    Ok(Plan {
        key: key.to_string(),
        base: b.path,
        rijke: b.rijke,
        out: out.to_path_buf(),
        points,
    })
}

/// The base case with the `--set`s applied, the points' common start.
struct Base {
    /// The case path as given, for messages.
    origin: String,
    /// The case path, absolute.
    path: PathBuf,
    table: toml::Table,
    rijke: bool,
}

impl Base {
    fn read(case: &Path, sets: &[String]) -> Result<Base> {
        let origin = case.display().to_string();
        let text = std::fs::read_to_string(case)
            .with_context(|| format!("{origin}: cannot read the case file"))?;
        let path = std::fs::canonicalize(case)
            .with_context(|| format!("{origin}: cannot resolve the case path"))?;
        let base_dir = path.parent().unwrap_or(Path::new("/")).to_path_buf();
        let mut table: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| anyhow::anyhow!("{origin}: {e}"))?;
        let rijke = PlantKind::of_text(&text) == PlantKind::Rijke;
        absolutize_files(&mut table, &base_dir);
        for s in sets {
            apply_set(&mut table, s)?;
        }
        Ok(Base {
            origin,
            path,
            table,
            rijke,
        })
    }
}

/// The swept key must name a number that the case has (or may have): a
/// key the schema does not know fails the case validation of each point,
/// but a key holding a table or a string would be silently replaced.
fn check_swept_key(b: &Base, parts: &[&str], key: &str) -> Result<()> {
    let mut cur = &b.table;
    for (i, p) in parts.iter().enumerate() {
        match cur.get(*p) {
            Some(toml::Value::Table(t)) if i + 1 < parts.len() => cur = t,
            Some(toml::Value::Integer(_) | toml::Value::Float(_)) if i + 1 == parts.len() => {}
            None => break,
            Some(v) => bail!(
                "--key {key}: '{}' in {} is a {}, expected a number to sweep",
                parts[..=i].join("."),
                b.origin,
                v.type_str()
            ),
        }
    }
    Ok(())
}

/// The point `key = raw`: its case validated, and its case file's text.
fn point(
    b: &Base,
    key: &str,
    (raw, value): &(String, f64),
    sets: &[String],
    steps: Option<u64>,
    out: &Path,
) -> Result<Point> {
    let label = format!("{key}={raw}");
    let mut t = b.table.clone();
    apply_set(&mut t, &label)?;
    let porigin = format!("{} with {label}", b.origin);
    let mut note = String::new();
    if b.rijke {
        cavity_solver::rijke::RijkeCase::from_toml_str(&toml::to_string(&t)?, &porigin)?;
    } else {
        let derived = Case::from_toml_value(toml::Value::Table(t.clone()), &porigin)?.derived()?;
        if let Some(n) = steps {
            // --steps N becomes the point's end time N dt (dt depends on
            // the point, e.g. on Mach), so the case says what was run
            // and a restart from a checkpoint runs to the same end.
            let t_end = n as f64 * derived.dt;
            apply_set(&mut t, &format!("time.t_end={t_end:?}"))?;
            let check =
                Case::from_toml_value(toml::Value::Table(t.clone()), &porigin)?.derived()?;
            if check.steps_total != n {
                bail!(
                    "{porigin}: --steps {n} as t_end = {t_end} gives {} steps (internal error)",
                    check.steps_total
                );
            }
            note = format!("; --steps {n} as time.t_end = {n} dt");
        }
    }
    let sets_note = if sets.is_empty() {
        String::new()
    } else {
        format!(" --set {}", sets.join(" --set "))
    };
    let text = format!(
        "# cavity sweep point {label} of {}{sets_note}{note}\n{}",
        b.path.display(),
        toml::to_string(&t)?
    );
    Ok(Point {
        dir: out.join(&label),
        label,
        raw: raw.clone(),
        value: *value,
        table: t,
        text,
    })
}

/// Checks that a point directory that already exists holds the same case
/// (else the sweep would mix results of different cases), then writes the
/// point's `case.toml` if it is missing.
pub fn prepare(p: &Point) -> Result<()> {
    let path = p.dir.join("case.toml");
    if let Ok(old) = std::fs::read_to_string(&path) {
        let old: toml::Table = old
            .parse()
            .map_err(|e: toml::de::Error| anyhow::anyhow!("{}: {e}", path.display()))?;
        if let Some(k) = first_difference(&old, &p.table, "") {
            bail!(
                "{} holds a different case ({k} differs from this sweep's); \
                 use another --out or remove that directory",
                path.display()
            );
        }
        return Ok(());
    }
    std::fs::create_dir_all(&p.dir)
        .with_context(|| format!("cannot create the point directory {}", p.dir.display()))?;
    Ok(h5io::write_bytes_atomic(&path, p.text.as_bytes())?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_are_checked() {
        let v = parse_values("--mach", "0.4, 0.5").unwrap();
        assert_eq!(v, vec![("0.4".into(), 0.4), ("0.5".into(), 0.5)]);
        for bad in [
            "", " , ", "0.4,,0.5", "0.4,abc", "0.4,0.40", "nan", "0.4,inf",
        ] {
            assert!(parse_values("--mach", bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn first_difference_names_the_key() {
        let a: toml::Table = "[flow]\nmach = 0.4\nre = 1".parse().unwrap();
        let b: toml::Table = "[flow]\nmach = 0.5\nre = 1".parse().unwrap();
        assert_eq!(first_difference(&a, &b, "").as_deref(), Some("flow.mach"));
        assert_eq!(first_difference(&a, &a, ""), None);
    }

    #[test]
    fn relative_controller_files_become_absolute() {
        let mut t: toml::Table = "[control.feedback]\nkind = \"lti\"\nfile = \"k.h5\""
            .parse()
            .unwrap();
        absolutize_files(&mut t, Path::new("/cases"));
        assert_eq!(
            t["control"]["feedback"]["file"].as_str(),
            Some("/cases/k.h5")
        );
        assert_eq!(t["control"]["feedback"]["kind"].as_str(), Some("lti"));
    }
}
