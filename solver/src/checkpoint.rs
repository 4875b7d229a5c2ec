//! Checkpoints: the solver's full state in one HDF5 file, written atomically
//! (temporary file beside the target, then rename), so a restart continues
//! bit for bit.
//!
//! Layout: per block a group `/<block name>` with the conserved variables
//! `rho`, `rho_u`, `rho_v`, `rho_E` as 1-D datasets of the block's whole
//! storage (nx * (ny + 2G) values, ghost rows included: restoring them is
//! what makes the next step identical) and attributes `nx`, `ny`; root
//! attributes `step` and `record_len` (u64: rows of the probe record that
//! belong to this state), `time`, `actuation` (f64: the held body-force
//! amplitude), and the strings `kind`, `case` (TOML text), `program`,
//! `units` and `loop_state` (the control loop's state as JSON); the reader
//! also takes a `record_len` written as a string. Everything else the solver
//! holds (metrics, sponge, target, actuator shape) follows from the case.

use std::path::{Path, PathBuf};

use cavity_control::h5io::{self, read_str_attr as read_str};

use crate::solver::Solver;

/// The conserved variables, by dataset name.
const VARS: [&str; 4] = ["rho", "rho_u", "rho_v", "rho_E"];
/// Each field's `units` attribute (nx * ny values, i fastest).
const VAR_UNITS: [(&str, &str); 4] = [
    ("rho", "rho_inf"),
    ("rho_u", "rho_inf a_inf"),
    ("rho_v", "rho_inf a_inf"),
    ("rho_E", "rho_inf a_inf^2 (total energy per unit volume)"),
];

/// Errors of the output writers and readers (checkpoints, snapshots); the
/// message names the file (`path: msg`).
pub use cavity_control::h5io::FileError as OutputError;

/// What a checkpoint holds besides the fields.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckpointMeta {
    /// The effective case TOML text.
    pub case: String,
    /// "cavity <version>".
    pub program: String,
    /// The control loop's state (`cavity_control::closed_loop::LoopState` as JSON).
    pub loop_state: String,
    /// Rows of the probe record written up to this state.
    pub record_len: u64,
}

/// A checkpoint read back (fields are applied by [`Solver::restore`]).
#[derive(Debug, Clone)]
pub struct Checkpoint {
    pub path: PathBuf,
    pub step: u64,
    pub time: f64,
    pub actuation: f64,
    pub meta: CheckpointMeta,
    /// Per block: name, nx, ny, the four conserved variables.
    blocks: Vec<(String, usize, usize, [Vec<f64>; 4])>,
}

/// The step and time root attributes that checkpoints and snapshots carry.
pub(crate) fn write_stamp(f: &hdf5::File, step: u64, time: f64) -> hdf5::Result<()> {
    h5io::write_scalar_attr(f, "step", step)?;
    h5io::write_scalar_attr(f, "time", time)
}

pub(crate) fn read_stamp(f: &hdf5::File) -> hdf5::Result<(u64, f64)> {
    // Read as f64 and checked: HDF5's conversion to u64 turned a step of -1
    // into 0 and 20.5 into 20 in silence.
    let step = h5io::read_scalar_attr::<f64>(f, "step")?;
    if !(step >= 0.0 && step.fract() == 0.0 && step < 2f64.powi(53)) {
        return Err(hdf5::Error::from(format!(
            "attribute step = {step}: expected a whole number >= 0"
        )));
    }
    let time = h5io::read_scalar_attr::<f64>(f, "time")?;
    Ok((step as u64, time))
}

impl Solver {
    /// Writes the full state to `path` atomically.
    pub fn write_checkpoint(&self, path: &Path, meta: &CheckpointMeta) -> Result<(), OutputError> {
        h5io::write_h5_atomic(path, |f| {
            write_stamp(f, self.step, self.time)?;
            h5io::write_scalar_attr(f, "actuation", self.actuation())?;
            h5io::write_str_attr(f, "kind", h5io::kind::CHECKPOINT)?;
            h5io::write_str_attr(f, "case", &meta.case)?;
            h5io::write_str_attr(f, "program", &meta.program)?;
            h5io::write_str_attr(f, "units", crate::case::UNITS)?;
            h5io::write_str_attr(f, "loop_state", &meta.loop_state)?;
            h5io::write_scalar_attr(f, "record_len", meta.record_len)?;
            for b in self.blocks() {
                let g = f.create_group(b.name)?;
                h5io::write_scalar_attr(&g, "nx", b.nx as u64)?;
                h5io::write_scalar_attr(&g, "ny", b.ny as u64)?;
                for (c, name) in VARS.iter().enumerate() {
                    h5io::write_vector(&g, name, b.q[c].as_slice())?;
                }
                h5io::write_dataset_units(&g, &VAR_UNITS)?;
            }
            Ok(())
        })
    }

    /// Applies a checkpoint's fields, step, time and actuation. The solver
    /// must have been built from the same case (see [`same_physics`]); the
    /// block names and sizes are checked here.
    pub fn restore(&mut self, ck: &Checkpoint) -> Result<(), OutputError> {
        let names: Vec<&str> = self.blocks().iter().map(|b| b.name).collect();
        let saved: Vec<&str> = ck.blocks.iter().map(|b| b.0.as_str()).collect();
        if names != saved {
            return Err(OutputError::new(
                &ck.path,
                format!("the checkpoint holds blocks {saved:?} but this case has {names:?}"),
            ));
        }
        for (b, (name, nx, ny, q)) in self.blocks_mut().iter_mut().zip(&ck.blocks) {
            if (b.nx, b.ny) != (*nx, *ny) || q.iter().any(|v| v.len() != b.q[0].len()) {
                return Err(OutputError::new(
                    &ck.path,
                    format!(
                        "block {name} is {nx} x {ny} in the checkpoint but {} x {} in this case",
                        b.nx, b.ny
                    ),
                ));
            }
            for (dst, src) in b.q.iter_mut().zip(q) {
                dst.copy_from_slice(src);
            }
        }
        self.step = ck.step;
        self.time = ck.time;
        self.set_actuation(ck.actuation);
        Ok(())
    }

    /// Starts a new run from the flow of a checkpoint: the fields only, at
    /// step 0 and t = 0 with no actuation (the new run's loop starts
    /// afresh). The solver has no explicit time dependence, so a branch
    /// from a limit cycle is the limit cycle with a new time origin.
    pub fn restore_initial(&mut self, ck: &Checkpoint) -> Result<(), OutputError> {
        self.restore(ck)?;
        self.step = 0;
        self.time = 0.0;
        self.set_actuation(0.0);
        Ok(())
    }
}

impl Checkpoint {
    pub fn read(path: &Path) -> Result<Checkpoint, OutputError> {
        let err =
            |e: hdf5::Error| OutputError::new(path, format!("not a readable checkpoint: {e}"));
        let f = h5io::open_verified(path).map_err(|e| OutputError::new(path, e.msg))?;
        if read_str(&f, "kind").ok().as_deref() != Some(h5io::kind::CHECKPOINT) {
            return Err(OutputError::new(
                path,
                "not a cavity checkpoint (no root attribute kind = \"cavity checkpoint\")",
            ));
        }
        let (step, time) = read_stamp(&f).map_err(err)?;
        let actuation = h5io::read_scalar_attr::<f64>(&f, "actuation").map_err(err)?;
        // A number, or (in older checkpoints) its text: both read.
        let record_len = h5io::read_number_attr::<u64>(&f, "record_len", "a sample count")
            .map_err(|e| OutputError::new(path, e))?
            .ok_or_else(|| OutputError::new(path, "missing attribute record_len"))?;
        let meta = CheckpointMeta {
            case: read_str(&f, "case").map_err(err)?,
            program: read_str(&f, "program").map_err(err)?,
            loop_state: read_str(&f, "loop_state").map_err(err)?,
            record_len,
        };
        let mut blocks = Vec::new();
        for g in f.groups().map_err(err)? {
            let name = g.name().trim_start_matches('/').to_string();
            let nx = h5io::read_scalar_attr::<u64>(&g, "nx").map_err(err)? as usize;
            let ny = h5io::read_scalar_attr::<u64>(&g, "ny").map_err(err)? as usize;
            let mut q: [Vec<f64>; 4] = Default::default();
            for (c, v) in VARS.iter().enumerate() {
                q[c] = h5io::bounded_dataset(&g, v)
                    .and_then(|d| d.read_raw::<f64>())
                    .map_err(err)?;
            }
            blocks.push((name, nx, ny, q));
        }
        // HDF5 lists groups by name; the solver's order is upper first.
        blocks.sort_by_key(|b| (b.0 != "upper", b.0.clone()));
        Ok(Checkpoint {
            path: path.to_path_buf(),
            step,
            time,
            actuation,
            meta,
            blocks,
        })
    }
}

/// A case text as a table with every default written out, so that a key
/// left at its default and the same key written explicitly compare equal
/// (a case written by `cavity reproduce` spells out what a hand-written one
/// leaves implicit). A text that is not a cavity case stays as it parses.
fn canonical(text: &str) -> Result<toml::Table, String> {
    let t: toml::Table = text.parse().map_err(|e: toml::de::Error| e.to_string())?;
    match toml::from_str::<crate::case::Case>(text) {
        Ok(case) => toml::Table::try_from(&case).map_err(|e| e.to_string()),
        Err(_) => Ok(t),
    }
}

/// Whether two case texts are the same case, defaults and formatting
/// aside (see `canonical`).
pub fn same_case(a: &str, b: &str) -> bool {
    matches!((canonical(a), canonical(b)), (Ok(x), Ok(y)) if x == y)
}

/// The parts of a case that decide the solution: everything but `[output]`
/// and `time.t_end` (a run may be extended or its output cadence changed on
/// restart). Comments and formatting do not matter.
fn physics(text: &str) -> Result<toml::Table, String> {
    let mut t = canonical(text)?;
    t.remove("output");
    if let Some(toml::Value::Table(time)) = t.get_mut("time") {
        time.remove("t_end");
    }
    Ok(t)
}

/// Whether the flow of a checkpoint of case `saved` can start a run of
/// case `current`: the same flow, geometry, grid and sponges (everything but
/// `[control]`, `[time]`, `[output]` and the probes may differ).
pub fn same_flow(saved: &str, current: &str) -> Result<(), String> {
    let strip = |text: &str| -> Result<toml::Table, String> {
        let mut t = canonical(text)?;
        for k in ["control", "time", "output", "probes"] {
            t.remove(k);
        }
        Ok(t)
    };
    let a = strip(saved).map_err(|e| format!("the checkpoint's case does not parse: {e}"))?;
    let b = strip(current)?;
    differing_tables(&a, &b).map_or(Ok(()), |d| {
        Err(format!(
            "the checkpoint holds another flow: {d} differ (an initial state may differ from the \
             case only in [control], [time], [output] and the probes)"
        ))
    })
}

/// The top-level tables in which two cases differ, as "[a], [b]" (None if
/// they are equal).
fn differing_tables(a: &toml::Table, b: &toml::Table) -> Option<String> {
    if a == b {
        return None;
    }
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    let differ: Vec<String> = keys
        .into_iter()
        .filter(|k| a.get(*k) != b.get(*k))
        .map(|k| format!("[{k}]"))
        .collect();
    Some(differ.join(", "))
}

/// Whether two case texts describe the same simulation (see `physics`);
/// the error says which top-level table differs.
pub fn same_physics(saved: &str, current: &str) -> Result<(), String> {
    let a = physics(saved).map_err(|e| format!("the checkpoint's case does not parse: {e}"))?;
    let b = physics(current)?;
    differing_tables(&a, &b).map_or(Ok(()), |d| {
        Err(format!(
            "the checkpoint was written for a different case: {d} differ (only [output] and \
             time.t_end may change on restart)"
        ))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::case::Case;

    fn tiny() -> (Case, String) {
        let text =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../cases/tiny.toml"))
                .unwrap();
        (Case::from_toml_str(&text, "tiny.toml").unwrap(), text)
    }

    #[test]
    fn restore_continues_bit_for_bit() {
        let (case, text) = tiny();
        let mut a = Solver::new(&case).unwrap();
        a.set_actuation(0.3);
        for _ in 0..7 {
            a.advance_step().unwrap();
        }
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("ck.h5");
        let meta = CheckpointMeta {
            case: text.clone(),
            program: "cavity test".into(),
            loop_state: "{}".into(),
            record_len: 3,
        };
        a.write_checkpoint(&p, &meta).unwrap();
        let ck = Checkpoint::read(&p).unwrap();
        assert_eq!(ck.meta, meta);
        assert_eq!((ck.step, ck.time, ck.actuation), (7, a.time(), 0.3));
        let mut b = Solver::new(&case).unwrap();
        b.restore(&ck).unwrap();
        for _ in 0..6 {
            a.advance_step().unwrap();
            b.advance_step().unwrap();
        }
        assert_eq!(a.step_index(), b.step_index());
        assert_eq!(a.time().to_bits(), b.time().to_bits());
        for (x, y) in a.blocks().iter().zip(b.blocks()) {
            for c in 0..4 {
                assert!(
                    x.q[c]
                        .iter()
                        .zip(&y.q[c])
                        .all(|(u, v)| u.to_bits() == v.to_bits())
                );
            }
        }
        assert_eq!(a.probe_values(), b.probe_values());
        // No temporary file is left behind.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    /// The checkpoint committed in tests/reference (written at d525b47,
    /// before the HDF5 helpers were gathered in `h5io`) still reads and
    /// restores, and a rewrite of it holds the same values.
    #[test]
    fn a_reference_checkpoint_still_reads() {
        let p = Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../tests/reference/tiny-loop/checkpoint.h5"
        ));
        let ck = Checkpoint::read(p).unwrap();
        let case = crate::case::Case::from_toml_str(&ck.meta.case, "tiny-loop.toml").unwrap();
        let mut s = Solver::new(&case).unwrap();
        s.restore(&ck).unwrap();
        assert_eq!((s.step_index(), s.actuation()), (ck.step, ck.actuation));
        let dir = tempfile::tempdir().unwrap();
        let q = dir.path().join("again.h5");
        s.write_checkpoint(&q, &ck.meta).unwrap();
        let again = Checkpoint::read(&q).unwrap();
        assert_eq!(again.meta, ck.meta);
        assert_eq!(
            (again.step, again.time.to_bits()),
            (ck.step, ck.time.to_bits())
        );
        assert_eq!(again.actuation.to_bits(), ck.actuation.to_bits());
        assert_eq!(again.blocks, ck.blocks);
    }

    #[test]
    fn a_different_case_is_named() {
        let (_, text) = tiny();
        let extended = text
            .replace("t_end = 2.0", "t_end = 9.0")
            .replace("check_every = 10", "check_every = 5");
        same_physics(&text, &format!("# a comment\n{extended}")).unwrap();
        let e = same_physics(&text, &text.replace("mach = 0.6", "mach = 0.5")).unwrap_err();
        assert!(e.contains("[flow]") && e.contains("different case"), "{e}");
        let e = same_physics(
            &text,
            &format!("{text}\n[control.noise]\nvariance = 1e-6\nseed = 1\n"),
        )
        .unwrap_err();
        assert!(e.contains("[control]"), "{e}");
        // A default written out is the same case.
        let explicit = text.replace("[time]", "[numerics]\ncfl = 1.0\n\n[time]");
        assert_ne!(explicit, text);
        same_physics(&text, &explicit).unwrap();
        same_flow(&text, &explicit).unwrap();
        assert!(same_case(&text, &format!("# a comment\n{explicit}")));
        assert!(!same_case(&text, &extended));
        let e = same_physics(&text, &explicit.replace("cfl = 1.0", "cfl = 0.9")).unwrap_err();
        assert!(e.contains("[numerics]"), "{e}");
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("not.h5");
        hdf5::File::create(&p).unwrap();
        let e = Checkpoint::read(&p).unwrap_err().to_string();
        assert!(
            e.contains("not.h5") && e.contains("not a cavity checkpoint"),
            "{e}"
        );
    }
}
