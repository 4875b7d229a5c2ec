//! Refactors keep the numbers: the tiny case (open loop) and the tiny case
//! with the whole loop in it (noise, actuator, forcing, phase-shift feedback,
//! checkpoints, snapshots) must give the probe record, final checkpoint,
//! last snapshot and XDMF index committed in tests/reference/, written by
//! `cavity run` at d525b47 (before the driver and solver were reorganized):
//!
//!     cavity run cases/tiny.toml --out tests/reference/tiny-open
//!     cavity run tests/reference/tiny-loop.toml --out tests/reference/tiny-loop
//!
//! (of the second run only probes.h5, checkpoint.h5, fields.xdmf and
//! snapshots/snap_400.h5 are kept). Every dataset is compared as f64 bits
//! and every attribute by value, so a change in any last bit fails.

use std::collections::BTreeMap;
use std::path::Path;

mod common;
use common::{cavity_env, root, text};

#[derive(Debug, PartialEq)]
enum Value {
    Bits(Vec<u64>),
    Text(String),
}

fn attr_value(a: &hdf5::Attribute) -> Value {
    if let Ok(s) = a.read_scalar::<hdf5::types::VarLenUnicode>() {
        return Value::Text(s.as_str().to_string());
    }
    if let Ok(s) = a.read_scalar::<hdf5::types::VarLenAscii>() {
        return Value::Text(s.as_str().to_string());
    }
    let v: Vec<f64> = a
        .read_raw()
        .unwrap_or_else(|e| panic!("attribute {}: {e}", a.name()));
    Value::Bits(v.iter().map(|x| x.to_bits()).collect())
}

/// Every dataset (as f64 bits) and every attribute of a file, by path.
fn contents(path: &Path) -> BTreeMap<String, Value> {
    fn attrs(loc: &hdf5::Location, at: &str, out: &mut BTreeMap<String, Value>) {
        for name in loc.attr_names().unwrap() {
            let a = loc.attr(&name).unwrap();
            out.insert(format!("{at}@{name}"), attr_value(&a));
        }
    }
    fn walk(g: &hdf5::Group, out: &mut BTreeMap<String, Value>) {
        attrs(g, &g.name(), out);
        for d in g.datasets().unwrap() {
            let v: Vec<f64> = d.read_raw().unwrap();
            out.insert(
                d.name(),
                Value::Bits(v.iter().map(|x| x.to_bits()).collect()),
            );
            attrs(&d, &d.name(), out);
        }
        for sub in g.groups().unwrap() {
            walk(&sub, out);
        }
    }
    let f = hdf5::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut out = BTreeMap::new();
    walk(&f, &mut out);
    out
}

/// Items a file may have gained since the reference was written, and only
/// these: a `units` attribute on every dataset, and the record's probe
/// positions (issue 14, 2026-12-21); the record's `kernels` path
/// (2026-12-24).
fn added_since_the_reference(key: &str) -> bool {
    key.ends_with("@units") && !key.starts_with("/@")
        || key.starts_with("/probe_position")
        || key == "/@kernels"
}

/// The same value, where an attribute the reference stored as text is now
/// stored as the number(s) it spelled (issue 14: numbers as numbers).
fn same_value(reference: &Value, got: &Value) -> bool {
    match (reference, got) {
        (Value::Text(t), Value::Bits(b)) => {
            let parsed: Result<Vec<f64>, _> = t
                .trim_matches(|c| c == '[' || c == ']')
                .split(',')
                .map(|v| v.trim().parse::<f64>())
                .collect();
            parsed.is_ok_and(|p| p.iter().map(|x| x.to_bits()).collect::<Vec<_>>() == *b)
        }
        _ => reference == got,
    }
}

fn same_file(reference: &Path, got: &Path) {
    let (a, b) = (contents(reference), contents(got));
    let missing: Vec<&String> = a.keys().filter(|k| !b.contains_key(*k)).collect();
    let extra: Vec<&String> = b
        .keys()
        .filter(|k| !a.contains_key(*k) && !added_since_the_reference(k))
        .collect();
    assert!(
        missing.is_empty() && extra.is_empty(),
        "{} vs {}: missing {missing:?}, unexpected {extra:?}",
        reference.display(),
        got.display()
    );
    for (k, v) in &a {
        assert!(
            same_value(v, &b[k]),
            "{} vs {}: {k} differs",
            reference.display(),
            got.display()
        );
    }
}

/// The default path (the widest without FMA) gives the reference bits.
fn run(case: &Path, out: &Path) {
    run_env(case, out, &[]);
}

/// Whether this CPU has the AVX-512 + FMA path (the detection of
/// `cavity_solver::ops`).
#[cfg(target_arch = "x86_64")]
fn cpu_has_fma_path() -> bool {
    use std::arch::is_x86_feature_detected as has;
    has!("avx512f") && has!("avx512dq") && has!("avx512vl") && has!("avx2") && has!("fma")
}

/// `run` with environment variables set (the kernels' `CAVITY_ISA`).
fn run_env(case: &Path, out: &Path, env: &[(&str, &str)]) {
    let (case, out) = (case.to_str().unwrap(), out.to_str().unwrap());
    let o = cavity_env(&["run", case, "--out", out], env);
    assert!(o.status.success(), "{}", text(&o.stderr));
}

/// The SSE2 kernels (two points per instruction) and, where the CPU has
/// them, the AVX2 (four) and AVX-512 ones (eight) give the reference's bits
/// too, the loop case included: the paths without FMA share their source
/// and do the same IEEE operations in the same order.
#[test]
#[cfg(target_arch = "x86_64")]
fn the_narrower_kernels_give_the_same_bits() {
    let mut paths = vec!["sse2"];
    if std::arch::is_x86_feature_detected!("avx2") {
        paths.push("avx2");
    }
    if cpu_has_fma_path() {
        paths.push("avx512");
    }
    for isa in paths {
        for (case, reference) in [
            ("cases/tiny.toml", "tests/reference/tiny-open"),
            (
                "tests/reference/tiny-loop.toml",
                "tests/reference/tiny-loop",
            ),
        ] {
            let dir = tempfile::tempdir().unwrap();
            run_env(&root().join(case), dir.path(), &[("CAVITY_ISA", isa)]);
            for f in ["probes.h5", "checkpoint.h5"] {
                same_file(&root().join(reference).join(f), &dir.path().join(f));
            }
            // The record names the path that made it.
            let rec = contents(&dir.path().join("probes.h5"));
            assert_eq!(rec["/@kernels"], Value::Text(isa.to_string()), "{case}");
        }
    }
}

/// Every dataset of a file as f64 values, by path.
fn values(path: &Path) -> BTreeMap<String, Vec<f64>> {
    contents(path)
        .into_iter()
        .filter_map(|(k, v)| match v {
            Value::Bits(b) if !k.contains('@') => {
                Some((k, b.into_iter().map(f64::from_bits).collect()))
            }
            _ => None,
        })
        .collect()
}

/// The FMA path (AVX-512 with fused multiply-adds and regrouped sums: not
/// the reference's bits) gives the reference's tiny runs, open loop and
/// with the whole loop in it, to round-off: every dataset of the probe
/// record and of the final checkpoint (the state) within 1e-10 of its
/// largest magnitude. Measured on 2026-12-24 (AMD EPYC, Zen 5): the worst
/// is 8.5e-14 (see the message), three orders below the bound; a
/// real error in an FMA kernel (a wrong coefficient, a dropped term) moves
/// the state by far more than 1e-10 in the first step. Only where the CPU
/// has that path; everywhere else it is not taken.
#[test]
#[cfg(target_arch = "x86_64")]
fn the_fma_path_matches_the_reference_to_round_off() {
    if !cpu_has_fma_path() {
        eprintln!("this CPU has no AVX-512 with FMA: no FMA path to compare");
        return;
    }
    let mut worst = (0.0_f64, String::new());
    for (case, reference) in [
        ("cases/tiny.toml", "tests/reference/tiny-open"),
        (
            "tests/reference/tiny-loop.toml",
            "tests/reference/tiny-loop",
        ),
    ] {
        let dir = tempfile::tempdir().unwrap();
        run_env(
            &root().join(case),
            dir.path(),
            &[("CAVITY_ISA", "avx512-fma")],
        );
        let mut differs = false;
        for f in ["probes.h5", "checkpoint.h5"] {
            let (a, b) = (
                values(&root().join(reference).join(f)),
                values(&dir.path().join(f)),
            );
            for (k, ra) in &a {
                let rb = &b[k];
                assert_eq!(ra.len(), rb.len(), "{f}: {k}");
                let scale = ra.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
                let d = ra
                    .iter()
                    .zip(rb)
                    .fold(0.0_f64, |m, (x, y)| m.max((x - y).abs()));
                differs |= d > 0.0;
                let rel = if scale > 0.0 { d / scale } else { d };
                if rel > worst.0 {
                    worst = (rel, format!("{case}: {f} {k}"));
                }
            }
        }
        assert!(
            differs,
            "{case}: the FMA path gave the reference's very bits"
        );
    }
    eprintln!("worst relative difference {:.2e} ({})", worst.0, worst.1);
    assert!(worst.0 < 1e-10, "{:e} in {}", worst.0, worst.1);
}

/// An unknown path in CAVITY_ISA is refused with the variable, the value
/// and what was expected, before anything is written.
#[test]
fn an_unknown_isa_override_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let case = root().join("cases/tiny.toml");
    let o = cavity_env(
        &[
            "run",
            case.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        &[("CAVITY_ISA", "avx1024")],
    );
    let err = text(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("CAVITY_ISA=\"avx1024\"")
            && err.contains("expected \"sse2\", \"avx2\", \"avx512\" or \"avx512-fma\""),
        "{err}"
    );
    assert!(!out.exists(), "nothing is written");
}

#[test]
fn tiny_open_loop_run_is_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    run(&root().join("cases/tiny.toml"), dir.path());
    let reference = root().join("tests/reference/tiny-open");
    for f in ["probes.h5", "checkpoint.h5"] {
        same_file(&reference.join(f), &dir.path().join(f));
    }
}

#[test]
fn tiny_closed_loop_run_is_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    run(&root().join("tests/reference/tiny-loop.toml"), dir.path());
    let reference = root().join("tests/reference/tiny-loop");
    for f in ["probes.h5", "checkpoint.h5"] {
        same_file(&reference.join(f), &dir.path().join(f));
    }
    same_file(
        &reference.join("snap_400.h5"),
        &dir.path().join("snapshots/snap_400.h5"),
    );
    let xdmf = |p: &Path| std::fs::read_to_string(p).unwrap();
    assert_eq!(
        xdmf(&reference.join("fields.xdmf")),
        xdmf(&dir.path().join("fields.xdmf")),
        "the XDMF index differs"
    );
}
