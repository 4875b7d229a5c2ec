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
/// Markov parameters) with the string attributes `attrs`.
pub fn write_model(
    path: &std::path::Path,
    sys: cavity_control::StateSpace,
    attrs: &[(&str, &str)],
) {
    cavity_control::model_io::ModelFile {
        sys,
        hankel_singular_values: ndarray::Array1::from(vec![1.0, 0.5, 0.2, 0.1]),
        markov: ndarray::Array3::zeros((3, 1, 1)),
        attrs: attrs
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect(),
    }
    .write(path)
    .unwrap();
}
