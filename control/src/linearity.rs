//! The linearity check of Section 3.1: additivity y(u1 + u2) = y(u1) + y(u2)
//! and homogeneity y(a u) = a y(u), as relative errors of given responses.

use crate::error::{ControlError, Result};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Linearity {
    /// ||y(u1+u2) - y(u1) - y(u2)|| / ||y(u1+u2)||
    pub additivity_err: f64,
    /// ||y(a u1) - a y(u1)|| / ||y(a u1)||
    pub homogeneity_err: f64,
}

/// Relative errors (2-norms over the records) of the two properties, from
/// the responses to u1, u2, u1 + u2 and a u1. Responses must be equally long
/// and finite; subtract any operating-point mean before calling.
pub fn check(y1: &[f64], y2: &[f64], y12: &[f64], ya: &[f64], a: f64) -> Result<Linearity> {
    let n = y1.len();
    for (name, y) in [("y(u2)", y2), ("y(u1+u2)", y12), ("y(a u1)", ya)] {
        if y.len() != n {
            return Err(ControlError::invalid(format!(
                "mismatched lengths: {name} has {} samples but y(u1) has {n}",
                y.len()
            )));
        }
    }
    if [y1, y2, y12, ya]
        .iter()
        .any(|y| y.iter().any(|v| !v.is_finite()))
    {
        return Err(ControlError::invalid("responses hold NaN or Inf"));
    }
    if !(a.is_finite() && a != 0.0) {
        return Err(ControlError::invalid(format!(
            "scale a = {a}: it must be finite and nonzero"
        )));
    }
    let norm = |f: &dyn Fn(usize) -> f64| (0..n).map(|k| f(k).powi(2)).sum::<f64>().sqrt();
    let d12 = norm(&|k| y12[k]);
    let da = norm(&|k| ya[k]);
    if d12 == 0.0 || da == 0.0 {
        return Err(ControlError::invalid(
            "a response is identically zero: the forcing did not reach the output",
        ));
    }
    Ok(Linearity {
        additivity_err: norm(&|k| y12[k] - y1[k] - y2[k]) / d12,
        homogeneity_err: norm(&|k| ya[k] - a * y1[k]) / da,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn respond(u: &[f64], cubic: f64) -> Vec<f64> {
        let mut x = 0.0;
        u.iter()
            .map(|&v| {
                x = 0.8 * x + v + cubic * x * x * x;
                x
            })
            .collect()
    }

    #[test]
    fn linear_passes_and_cubic_fails() {
        let u1 = crate::signals::white_noise(2000, 0.5, None, 1.0, 1);
        let u2 = crate::signals::white_noise(2000, 0.5, None, 1.0, 2);
        let u12: Vec<f64> = u1.iter().zip(&u2).map(|(a, b)| a + b).collect();
        let ua: Vec<f64> = u1.iter().map(|v| 2.0 * v).collect();
        let l = check(
            &respond(&u1, 0.0),
            &respond(&u2, 0.0),
            &respond(&u12, 0.0),
            &respond(&ua, 0.0),
            2.0,
        )
        .unwrap();
        assert!(
            l.additivity_err < 1e-13 && l.homogeneity_err < 1e-13,
            "{l:?}"
        );
        let c = -0.05;
        let l = check(
            &respond(&u1, c),
            &respond(&u2, c),
            &respond(&u12, c),
            &respond(&ua, c),
            2.0,
        )
        .unwrap();
        // A weak cubic term shows up at the percent level.
        assert!(l.additivity_err > 1e-3 && l.homogeneity_err > 1e-3, "{l:?}");
        assert!(check(&[1.0], &[1.0, 2.0], &[1.0], &[1.0], 2.0).is_err());
    }
}
