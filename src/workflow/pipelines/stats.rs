//! Statistics of sampled signals shared by the subcommands and the chains.

/// Root mean square about zero (0 for an empty slice).
pub fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

/// Standard deviation (the RMS about the mean: a pressure sensor reads the
/// absolute pressure).
pub fn std_dev(v: &[f64]) -> f64 {
    let m = v.iter().sum::<f64>() / v.len().max(1) as f64;
    (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

/// The RMS about the mean of a non-empty slice, as `cavity spectrum`
/// reports it (the mean with it).
pub fn mean_rms(x: &[f64]) -> (f64, f64) {
    let mean = x.iter().sum::<f64>() / x.len() as f64;
    let rms = (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / x.len() as f64).sqrt();
    (mean, rms)
}

/// Moving standard deviation over `w` samples: entry k is that of samples
/// k .. k + w.
pub fn moving_std(y: &[f64], w: usize) -> Vec<f64> {
    if w == 0 || y.len() < w {
        return Vec::new();
    }
    // About the record mean first, so the running sums stay accurate.
    let m = y.iter().sum::<f64>() / y.len() as f64;
    let d: Vec<f64> = y.iter().map(|v| v - m).collect();
    let (mut s1, mut s2) = (0.0, 0.0);
    for v in &d[..w] {
        s1 += v;
        s2 += v * v;
    }
    let wf = w as f64;
    let var = |s1: f64, s2: f64| (s2 / wf - (s1 / wf).powi(2)).max(0.0).sqrt();
    let mut out = vec![var(s1, s2)];
    for k in w..d.len() {
        s1 += d[k] - d[k - w];
        s2 += d[k] * d[k] - d[k - w] * d[k - w];
        out.push(var(s1, s2));
    }
    out
}

/// The upper median (the element at len / 2 after sorting; NaN if empty).
pub fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[s.len() / 2]
}

/// 20 log10(a / b).
pub fn db20(a: f64, b: f64) -> f64 {
    20.0 * (a / b).log10()
}

/// Largest |v| (0 for an empty slice).
pub fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |m, x| m.max(x.abs()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moving_std_matches_the_direct_one() {
        let y: Vec<f64> = (0..50).map(|k| (k as f64 * 0.7).sin() + 3.0).collect();
        let m = moving_std(&y, 10);
        assert_eq!(m.len(), 41);
        for (k, v) in m.iter().enumerate() {
            assert!((v - std_dev(&y[k..k + 10])).abs() < 1e-12);
        }
        assert_eq!(median(&[3.0, 1.0, 2.0, 4.0]), 3.0);
    }
}
