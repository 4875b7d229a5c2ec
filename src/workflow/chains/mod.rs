//! The chains: a paper section end to end (`cavity reproduce`), as a list
//! of resumable stages that call the pipelines.
//!
//! # The stage runner (generic: the Rijke chain is one stage list, the
//! cavity DNS chain another)
//! - A chain is a context `C` (the case and its settings) and a list of
//!   [`Stage<C>`]. A stage reads what earlier stages wrote into DIR (HDF5
//!   records, model and controller files) and writes its own files there, so
//!   every stage can run in a later process than the one before it.
//! - After a stage succeeds the runner writes its done marker
//!   `DIR/stages/NN-name.json` (atomically, after the stage's files): its
//!   summary fragment, its markdown, its files and its wall time. A rerun
//!   skips every stage whose marker exists and whose files are all present;
//!   `--redo NAME` reruns that stage and every stage after it (their markers
//!   are removed first, so a later process with `--until` runs them too).
//! - `--until NAME` stops after that stage: one stage per process, as the
//!   Slurm jobs of `cavity reproduce --emit-slurm` run them
//!   ([`crate::workflow::slurm`]).
//! - `DIR/summary.json` is the deep merge of the done stages' fragments in
//!   stage order (objects merge key by key; two arrays of objects of the same
//!   length merge row by row, so a later stage can add a column, e.g.
//!   `nu_gap`, to an earlier stage's table), plus `"stages"` with the timings.
//!   `DIR/summary.md` is the stages' markdown in order. Both are rewritten
//!   after every stage.
//! - `DIR/input.json` holds the effective case text and the chain's settings;
//!   a rerun with a different case or settings into the same DIR is refused
//!   rather than mixing two reproductions.

pub mod cavity;
pub mod rijke;

use anyhow::{Context, Result, bail};
use cavity_control::h5io;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What a stage hands back to the runner.
#[derive(Debug, Clone, Default)]
pub struct StageResult {
    /// JSON object deep-merged into summary.json: the stage's summary
    /// struct through `serde_json::to_value`, so its keys are sorted
    /// (serde_json without `preserve_order`), whatever the field order.
    pub summary: Value,
    /// Markdown for summary.md (a few lines or a table).
    pub markdown: String,
    /// Files the stage wrote, relative to DIR (checked on resume).
    pub files: Vec<String>,
}

/// One stage of a chain.
pub struct Stage<C> {
    /// File-safe identifier (the done marker's name and `--redo` argument).
    pub name: &'static str,
    /// One-line description: summary.md's heading after the stage's
    /// number, its place in the list (from 1), as in its marker's name.
    pub title: &'static str,
    pub run: fn(&C, &Path) -> Result<StageResult>,
    /// DNS runs the stage starts at once, at most (0: none, all its work is
    /// in this process): the task count of its Slurm job.
    pub width: fn(&C) -> usize,
}

/// A stage with no DNS runs of its own (see [`Stage::width`]).
pub fn in_process<C>(_: &C) -> usize {
    0
}

/// Which stages a call runs: all not done, `redo` from the first named
/// one on, and none after `until`.
#[derive(Debug, Clone, Default)]
pub struct Selection {
    pub redo: Vec<String>,
    pub until: Option<String>,
}

impl Selection {
    /// Refuses a `--redo` or `--until` that names no stage of `stages`.
    pub fn check<C>(&self, stages: &[Stage<C>]) -> Result<()> {
        let names: Vec<&str> = stages.iter().map(|s| s.name).collect();
        for (flag, r) in self
            .redo
            .iter()
            .map(|r| ("--redo", r))
            .chain(self.until.iter().map(|u| ("--until", u)))
        {
            if !names.contains(&r.as_str()) {
                bail!(
                    "{flag} {r}: no such stage; the stages are {}",
                    names.join(", ")
                );
            }
        }
        Ok(())
    }
}

/// Each stage's number: its place in the list, from 1.
pub fn labels<C>(stages: &[Stage<C>]) -> Vec<String> {
    (1..=stages.len()).map(|i| i.to_string()).collect()
}

/// A stage's done marker, `stages/NN-name.json`.
fn marker_path(dir: &Path, label: &str, name: &str) -> PathBuf {
    dir.join("stages").join(format!("{label:0>2}-{name}.json"))
}

/// A stage's done marker: what it wrote and found, and how long it took.
/// Fields in the alphabetical order the markers have always had.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Marker {
    files: Vec<String>,
    markdown: String,
    #[serde(default)]
    program: String,
    seconds: f64,
    #[serde(default)]
    stage: String,
    summary: Value,
    /// "N. title".
    title: String,
}

/// A stage's line of `summary.json`'s `stages`.
#[derive(Debug, Clone, Serialize)]
struct Timing {
    name: String,
    seconds: f64,
    skipped: bool,
}

/// Reads a stage's done marker if it is complete (all its files present).
fn read_marker(path: &Path, dir: &Path) -> Option<Marker> {
    let m: Marker = serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()?;
    m.files.iter().all(|f| dir.join(f).exists()).then_some(m)
}

/// A JSON file an earlier stage wrote.
pub(crate) fn read_json(path: &Path) -> Result<Value> {
    serde_json::from_str(
        &std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?,
    )
    .with_context(|| format!("{}: not valid JSON", path.display()))
}

/// Refuses a directory that holds a reproduction of another input; writes
/// `input.json` into a new one.
fn check_input(dir: &Path, input: &Value) -> Result<()> {
    std::fs::create_dir_all(dir.join("stages"))
        .with_context(|| format!("cannot create the output directory {}", dir.display()))?;
    let input_path = dir.join("input.json");
    let Ok(old) = std::fs::read_to_string(&input_path) else {
        h5io::write_text_atomic(&input_path, &serde_json::to_string_pretty(input)?)?;
        return Ok(());
    };
    let old: Value = serde_json::from_str(&old)
        .with_context(|| format!("{}: not valid JSON", input_path.display()))?;
    if &old != input {
        bail!(
            "{} holds a reproduction of another case or with other settings ({}); \
             give a new --out directory or remove this one",
            dir.display(),
            input_path.display()
        );
    }
    Ok(())
}

/// Runs one stage and writes its done marker at `path`.
fn run_one<C>(ctx: &C, dir: &Path, st: &Stage<C>, label: &str, path: &Path) -> Result<Marker> {
    let _ = std::fs::remove_file(path);
    let t0 = Instant::now();
    let res = (st.run)(ctx, dir).with_context(|| format!("stage {label} ({})", st.name))?;
    let m = Marker {
        stage: st.name.to_string(),
        title: format!("{label}. {}", st.title),
        seconds: t0.elapsed().as_secs_f64(),
        files: res.files,
        summary: res.summary,
        markdown: res.markdown,
        program: format!("cavity {}", env!("CARGO_PKG_VERSION")),
    };
    h5io::write_text_atomic(path, &serde_json::to_string_pretty(&m)?)?;
    Ok(m)
}

/// Runs the chain's stages into `dir`, skipping the finished ones (see the
/// module docs). `input` identifies the reproduction (case and settings).
/// Returns the merged summary.
pub fn run_stages<C>(
    ctx: &C,
    dir: &Path,
    input: &Value,
    stages: &[Stage<C>],
    sel: &Selection,
) -> Result<Value> {
    sel.check(stages)?;
    let labels = labels(stages);
    let last = sel
        .until
        .as_ref()
        .and_then(|u| stages.iter().position(|s| s.name == u))
        .unwrap_or(stages.len() - 1);
    check_input(dir, input)?;
    let first_redo = stages
        .iter()
        .position(|s| sel.redo.iter().any(|r| r == s.name))
        .unwrap_or(stages.len());
    for (i, st) in stages.iter().enumerate().skip(first_redo) {
        let _ = std::fs::remove_file(marker_path(dir, &labels[i], st.name));
    }
    let bar = indicatif::ProgressBar::new(last as u64 + 1);
    bar.set_style(
        indicatif::ProgressStyle::with_template("reproduce [{pos}/{len}] {msg} ({elapsed})")
            .expect("valid template"),
    );
    let mut markers = Vec::new();
    let mut timings = Vec::new();
    for (i, st) in stages.iter().enumerate().take(last + 1) {
        let (label, path) = (&labels[i], marker_path(dir, &labels[i], st.name));
        bar.set_message(format!("{label}. {}", st.title));
        let done = (i < first_redo).then(|| read_marker(&path, dir)).flatten();
        let skipped = done.is_some();
        let m = match done {
            Some(m) => m,
            None => run_one(ctx, dir, st, label, &path)?,
        };
        bar.suspend(|| match skipped {
            true => eprintln!("stage {label} {}: done before, skipped", st.name),
            false => eprintln!("stage {label} {}: {:.1} s", st.name, m.seconds),
        });
        timings.push(Timing {
            name: st.name.to_string(),
            seconds: m.seconds,
            skipped,
        });
        markers.push(m);
        if !skipped {
            write_summary(dir, &markers, &timings)?;
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    // After --until: the summary still holds the later stages done before.
    for (i, st) in stages.iter().enumerate().skip(last + 1) {
        if let Some(m) = read_marker(&marker_path(dir, &labels[i], st.name), dir) {
            timings.push(Timing {
                name: st.name.to_string(),
                seconds: m.seconds,
                skipped: true,
            });
            markers.push(m);
        }
    }
    write_summary(dir, &markers, &timings)
}

fn write_summary(dir: &Path, markers: &[Marker], timings: &[Timing]) -> Result<Value> {
    // Value, not a struct: the fragments' keys are the stages' own.
    let mut summary = Value::Object(serde_json::Map::new());
    let mut md = String::from("# Reproduction summary\n\n");
    for m in markers {
        merge(&mut summary, &m.summary);
        md.push_str(&format!("## {}\n\n{}\n\n", m.title, m.markdown.trim_end()));
    }
    summary["stages"] = serde_json::to_value(timings)?;
    h5io::write_text_atomic(
        &dir.join("summary.json"),
        &serde_json::to_string_pretty(&summary)?,
    )?;
    h5io::write_text_atomic(&dir.join("summary.md"), &md)?;
    Ok(summary)
}

/// Deep merge of `b` into `a` (see the module docs).
pub fn merge(a: &mut Value, b: &Value) {
    match (a, b) {
        (Value::Object(a), Value::Object(b)) => {
            for (k, v) in b {
                match a.get_mut(k) {
                    Some(old) => merge(old, v),
                    None => {
                        a.insert(k.clone(), v.clone());
                    }
                }
            }
        }
        (Value::Array(a), Value::Array(b))
            if a.len() == b.len()
                && a.iter().chain(b.iter()).all(Value::is_object)
                && !a.is_empty() =>
        {
            for (x, y) in a.iter_mut().zip(b) {
                merge(x, y);
            }
        }
        (a, b) => *a = b.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;
    use std::cell::Cell;

    #[test]
    fn merge_adds_columns_to_tables() {
        let mut a = json!({"x": {"p": 1}, "t": [{"l": 1, "s": true}, {"l": 2, "s": false}]});
        merge(
            &mut a,
            &json!({"x": {"q": 2}, "t": [{"g": 0.1}, {"g": 0.2}], "v": [1, 2]}),
        );
        assert_eq!(
            a,
            json!({"x": {"p": 1, "q": 2}, "t": [{"l": 1, "s": true, "g": 0.1},
                   {"l": 2, "s": false, "g": 0.2}], "v": [1, 2]})
        );
    }

    struct Ctx {
        runs: Cell<usize>,
    }

    fn first(c: &Ctx, dir: &Path) -> Result<StageResult> {
        c.runs.set(c.runs.get() + 1);
        std::fs::write(dir.join("a.txt"), "a")?;
        Ok(StageResult {
            summary: json!({"a": 1}),
            markdown: "first".into(),
            files: vec!["a.txt".into()],
        })
    }

    fn second(c: &Ctx, dir: &Path) -> Result<StageResult> {
        c.runs.set(c.runs.get() + 10);
        assert!(dir.join("a.txt").exists(), "reads the first stage's file");
        Ok(StageResult {
            summary: json!({"b": 2}),
            markdown: "second".into(),
            files: vec![],
        })
    }

    fn two_stages() -> [Stage<Ctx>; 2] {
        [
            Stage {
                name: "one",
                title: "One",
                run: first,
                width: in_process,
            },
            Stage {
                name: "two",
                title: "Two",
                run: second,
                width: in_process,
            },
        ]
    }

    #[test]
    fn resumes_skips_done_stages_and_refuses_another_input() {
        let dir = tempfile::tempdir().unwrap();
        let stages = two_stages();
        let all = Selection::default();
        let redo = |n: &str| Selection {
            redo: vec![n.into()],
            until: None,
        };
        let ctx = Ctx { runs: Cell::new(0) };
        let input = json!({"case": "x"});
        let s = run_stages(&ctx, dir.path(), &input, &stages, &all).unwrap();
        assert_eq!((s["a"].clone(), s["b"].clone()), (json!(1), json!(2)));
        assert_eq!(ctx.runs.get(), 11);
        // Rerun: both skipped, same summary.
        let s2 = run_stages(&ctx, dir.path(), &input, &stages, &all).unwrap();
        assert_eq!(ctx.runs.get(), 11);
        assert_eq!(s2["a"], json!(1));
        assert_eq!(s2["stages"][0]["skipped"], json!(true));
        // A stage whose file went missing runs again; the later one does not.
        std::fs::remove_file(dir.path().join("a.txt")).unwrap();
        run_stages(&ctx, dir.path(), &input, &stages, &all).unwrap();
        assert_eq!(ctx.runs.get(), 12);
        // --redo one reruns it and everything after it.
        run_stages(&ctx, dir.path(), &input, &stages, &redo("one")).unwrap();
        assert_eq!(ctx.runs.get(), 23);
        let md = std::fs::read_to_string(dir.path().join("summary.md")).unwrap();
        assert!(md.contains("## 1. One\n\nfirst") && md.contains("## 2. Two\n\nsecond"));
        assert!(dir.path().join("stages/02-two.json").is_file());
        let e = run_stages(&ctx, dir.path(), &json!({"case": "y"}), &stages, &all).unwrap_err();
        assert!(e.to_string().contains("another case"), "{e}");
        let e = run_stages(&ctx, dir.path(), &input, &stages, &redo("three")).unwrap_err();
        assert!(e.to_string().contains("--redo three: no such stage"), "{e}");
    }

    #[test]
    fn until_runs_one_stage_per_call_and_redo_reaches_later_calls() {
        let dir = tempfile::tempdir().unwrap();
        let stages = two_stages();
        let ctx = Ctx { runs: Cell::new(0) };
        let input = json!({"case": "x"});
        let until = |redo: &[&str], u: &str| Selection {
            redo: redo.iter().map(|r| r.to_string()).collect(),
            until: Some(u.into()),
        };
        let s = run_stages(&ctx, dir.path(), &input, &stages, &until(&[], "one")).unwrap();
        assert_eq!(ctx.runs.get(), 1);
        assert_eq!(s["a"], json!(1));
        assert!(s.get("b").is_none(), "{s}");
        let s = run_stages(&ctx, dir.path(), &input, &stages, &until(&[], "two")).unwrap();
        assert_eq!(ctx.runs.get(), 11, "one skipped, two run");
        assert_eq!(s["b"], json!(2));
        // Until one: the summary keeps two, done before.
        let s = run_stages(&ctx, dir.path(), &input, &stages, &until(&[], "one")).unwrap();
        assert_eq!(ctx.runs.get(), 11);
        assert_eq!((s["a"].clone(), s["b"].clone()), (json!(1), json!(2)));
        // --redo one with --until one: the next call (no --redo) reruns two.
        run_stages(&ctx, dir.path(), &input, &stages, &until(&["one"], "one")).unwrap();
        assert_eq!(ctx.runs.get(), 12);
        run_stages(&ctx, dir.path(), &input, &stages, &until(&[], "two")).unwrap();
        assert_eq!(ctx.runs.get(), 22);
        let e = run_stages(&ctx, dir.path(), &input, &stages, &until(&[], "six")).unwrap_err();
        assert!(e.to_string().contains("--until six: no such stage"), "{e}");
    }
}
