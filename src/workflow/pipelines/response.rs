//! Frequency responses of SISO models: grids, responses and Bode curves.

use crate::plot::Curve;
use anyhow::Result;
use cavity_control::StateSpace;
use num_complex::Complex64;

/// `n` frequencies spaced logarithmically from `lo` to `hi`.
pub fn log_freqs(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| lo * (hi / lo).powf(i as f64 / (n - 1) as f64))
        .collect()
}

/// The (0, 0) entry of the model's frequency response at `f`.
pub fn siso(sys: &StateSpace, f: &[f64]) -> Result<Vec<Complex64>> {
    Ok(sys.freqresp(f)?.iter().map(|m| m[[0, 0]]).collect())
}

/// The Bode magnitude (dB) and unwrapped phase (deg) curves of a frequency
/// response `g` over the axis `x`.
pub fn bode_curves(label: impl Into<String>, x: &[f64], g: &[Complex64]) -> (Curve, Curve) {
    let label = label.into();
    (
        Curve::new(
            label.clone(),
            x.to_vec(),
            g.iter().map(|v| 20.0 * v.norm().log10()).collect(),
        ),
        Curve::new(label, x.to_vec(), unwrap_deg(g)),
    )
}

/// Phase in degrees, continuous across the grid.
pub fn unwrap_deg(g: &[Complex64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(g.len());
    let mut prev = 0.0f64;
    for (i, v) in g.iter().enumerate() {
        let mut p = v.arg().to_degrees();
        if i > 0 {
            p += 360.0 * ((prev - p) / 360.0).round();
        }
        out.push(p);
        prev = p;
    }
    out
}

/// The chordal distance kappa(f) = |P1 - P2| / sqrt((1 + |P1|^2)(1 + |P2|^2))
/// maximized over [lo, hi] only (a 4000-point log grid): where the
/// identification data has energy. Not the nu-gap (no winding condition,
/// not the whole circle); reported beside it.
pub fn max_chordal_in_band(p1: &StateSpace, p2: &StateSpace, lo: f64, hi: f64) -> Result<f64> {
    let f = log_freqs(lo, hi, 4000);
    let (g1, g2) = (siso(p1, &f)?, siso(p2, &f)?);
    Ok(g1
        .iter()
        .zip(&g2)
        .map(|(a, b)| (a - b).norm() / ((1.0 + a.norm_sqr()) * (1.0 + b.norm_sqr())).sqrt())
        .fold(0.0, f64::max))
}
