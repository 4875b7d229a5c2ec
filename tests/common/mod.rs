//! Helpers shared by the end-to-end tests (each tests/*.rs uses a subset).
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Command, Output};

/// The project root (for the shipped cases).
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Runs the cavity binary with `args` and collects its output.
pub fn cavity(args: &[&str]) -> Output {
    cavity_env(args, &[])
}

/// `cavity` with environment variables set for the child.
pub fn cavity_env(args: &[&str], env: &[(&str, &str)]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cavity"))
        .args(args)
        .envs(env.iter().copied())
        .output()
        .expect("the cavity binary runs")
}

pub fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// A second-order plant, poles of z^2 - 1.5 z + 0.7, driven by a seeded
/// input: (u, y), n samples each.
pub fn second_order(n: usize) -> (Vec<f64>, Vec<f64>) {
    let u: Vec<f64> = (0..n)
        .map(|k| ((k * 7919) % 101) as f64 / 50.0 - 1.0)
        .collect();
    let mut y = vec![0.0; n];
    for k in 2..n {
        y[k] = 1.5 * y[k - 1] - 0.7 * y[k - 2] + 0.5 * u[k - 1];
    }
    (u, y)
}

/// Writes `sys` as a model file (placeholder Hankel singular values and
/// Markov parameters) with the attributes `meta`.
pub fn write_model(
    path: &std::path::Path,
    sys: cavity_control::StateSpace,
    meta: cavity_control::model_io::ModelMeta,
) {
    cavity_control::model_io::ModelFile {
        sys,
        hankel_singular_values: ndarray::Array1::from(vec![1.0, 0.5, 0.2, 0.1]),
        markov: ndarray::Array3::zeros((3, 1, 1)),
        meta,
    }
    .write(path)
    .unwrap();
}

/// Every root attribute of an HDF5 file: its name, its type and its value
/// (Debug text of the numbers' bits or the string), to compare two files.
pub fn root_attrs(path: &std::path::Path) -> std::collections::BTreeMap<String, String> {
    use hdf5::types::{TypeDescriptor as T, VarLenUnicode};
    let f = hdf5::File::open(path).unwrap();
    let mut out = std::collections::BTreeMap::new();
    for name in f.attr_names().unwrap() {
        let a = f.attr(&name).unwrap();
        let d = a.dtype().unwrap().to_descriptor().unwrap();
        let v = match &d {
            T::VarLenUnicode => a.read_scalar::<VarLenUnicode>().unwrap().to_string(),
            T::Float(_) => format!("{:x?}", {
                let v: Vec<f64> = a.read_raw().unwrap();
                v.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
            }),
            T::Unsigned(_) => format!("{:?}", a.read_raw::<u64>().unwrap()),
            other => format!("{other:?}"),
        };
        out.insert(name, format!("{d:?} {:?} {v}", a.shape()));
    }
    out
}

/// `cavity identify` run in `dir` on `record` (relative to it) with `args`
/// gives the model file `model` bit for bit: its system, Hankel singular
/// values, Markov parameters and every root attribute (names, types,
/// values), `dt` to round-off.
pub fn assert_cli_gives_the_chain_model(
    dir: &std::path::Path,
    record: &str,
    args: &[&str],
    model: &str,
) {
    let out = Command::new(env!("CARGO_BIN_EXE_cavity"))
        .current_dir(dir)
        .args(["identify", record, "--out", "cli-model.h5"])
        .args(args)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let (cli, chain) = (dir.join("cli-model.h5"), dir.join(model));
    let a = cavity_control::model_io::ModelFile::read(&cli).unwrap();
    let b = cavity_control::model_io::ModelFile::read(&chain).unwrap();
    let bits = |v: &mut dyn Iterator<Item = &f64>| v.map(|x| x.to_bits()).collect::<Vec<_>>();
    for (name, x, y) in [
        ("A", &a.sys.a, &b.sys.a),
        ("B", &a.sys.b, &b.sys.b),
        ("C", &a.sys.c, &b.sys.c),
        ("D", &a.sys.d, &b.sys.d),
    ] {
        assert_eq!(bits(&mut x.iter()), bits(&mut y.iter()), "{name}");
    }
    // The chain's dt is its case's sample_dt; the CLI's is the record's,
    // the solver's step times the steps per sample (0.19999999999999998
    // for 0.2 in the tiny case): within round-off of each other.
    assert!(
        (a.sys.dt - b.sys.dt).abs() <= 4.0 * f64::EPSILON * b.sys.dt,
        "dt {} vs {}",
        a.sys.dt,
        b.sys.dt
    );
    assert_eq!(
        bits(&mut a.hankel_singular_values.iter()),
        bits(&mut b.hankel_singular_values.iter())
    );
    assert_eq!(bits(&mut a.markov.iter()), bits(&mut b.markov.iter()));
    let without_dt = |p: &std::path::Path| {
        let mut m = root_attrs(p);
        m.remove("dt");
        m
    };
    assert_eq!(without_dt(&cli), without_dt(&chain));
    std::fs::remove_file(cli).unwrap();
}
