//! Field snapshots as an observer: `snapshots/snap_<step>.h5` every `every`
//! steps, with `fields.xdmf` (the time series ParaView opens) rewritten
//! after each one.

use crate::workflow::driver::{Ctx, Flow, Observer};
use anyhow::{Context, Result};
use cavity_solver::snapshot::{SnapshotEntry, read_snapshot_stamp};
use cavity_solver::solver::Solver;
use std::path::{Path, PathBuf};

pub struct Snapshots {
    dir: PathBuf,
    xdmf: PathBuf,
    every: u64,
    case: String,
    entries: Vec<SnapshotEntry>,
    /// A restart does not write again the snapshot of its first step.
    resumed: bool,
}

impl Snapshots {
    /// Snapshots into `out/snapshots` indexed by `out/fields.xdmf`. A fresh
    /// run (`resume_at` None) removes old ones; a restart at step s keeps
    /// those up to s and removes later ones (they will be written again).
    pub fn new(out: &Path, every: u64, case: String, resume_at: Option<u64>) -> Result<Self> {
        let dir = out.join("snapshots");
        let entries = existing(&dir, resume_at)?;
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create {}", dir.display()))?;
        Ok(Snapshots {
            dir,
            xdmf: out.join("fields.xdmf"),
            every,
            case,
            entries,
            resumed: resume_at.is_some(),
        })
    }
}

impl Observer<Solver> for Snapshots {
    fn boundary(&mut self, cx: &mut Ctx<Solver>) -> Result<Flow> {
        let s = cx.step;
        if s.is_multiple_of(self.every) && !(self.resumed && s == cx.start) {
            let name = format!("snap_{s}.h5");
            let program = super::program();
            cx.plant
                .write_snapshot(&self.dir.join(&name), &self.case, &program)?;
            self.entries.push(SnapshotEntry {
                step: s,
                time: cx.plant.time(),
                file: format!("snapshots/{name}"),
            });
            cx.plant.write_xdmf(&self.xdmf, &self.entries, &program)?;
        }
        Ok(Flow::Continue)
    }
}

/// Existing snapshots of `dir` up to `max_step` (later ones, or all when
/// `max_step` is None, are removed).
pub fn existing(dir: &Path, max_step: Option<u64>) -> Result<Vec<SnapshotEntry>> {
    let mut out = Vec::new();
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Ok(out);
    };
    for e in rd {
        let p = e?.path();
        let name = p
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        if !(name.starts_with("snap_") && name.ends_with(".h5")) {
            continue;
        }
        let keep = match max_step {
            Some(m) => {
                let (step, time) = read_snapshot_stamp(&p)?;
                (step <= m).then_some((step, time))
            }
            None => None,
        };
        match keep {
            Some((step, time)) => out.push(SnapshotEntry {
                step,
                time,
                file: format!("snapshots/{name}"),
            }),
            None => std::fs::remove_file(&p)
                .with_context(|| format!("cannot remove the stale snapshot {}", p.display()))?,
        }
    }
    out.sort_by_key(|e| e.step);
    Ok(out)
}
