//! Markov parameters (Appendix A): Y_0 = D, Y_k = C A^(k-1) B, shaped
//! (K+1) x q x p. The model maps sampled u[k] to sampled y[k]: no dt factor.

use crate::error::{ControlError, Result};
use crate::linalg;
use crate::lti::StateSpace;
use ndarray::{Array2, Array3, s};

/// Exact Markov parameters Y_0..Y_K of a state-space model.
pub fn of_system(sys: &StateSpace, k_max: usize) -> Array3<f64> {
    let (q, p) = (sys.n_outputs(), sys.n_inputs());
    let mut out = Array3::zeros((k_max + 1, q, p));
    out.slice_mut(s![0, .., ..]).assign(&sys.d);
    // ab = A^(k-1) B, advanced one step per k.
    let mut ab = sys.b.clone();
    for k in 1..=k_max {
        out.slice_mut(s![k, .., ..]).assign(&sys.c.dot(&ab));
        ab = sys.a.dot(&ab);
    }
    out
}

/// Checks that a record is usable for a regression: equal lengths, finite
/// values, and no zero or constant input channel (nothing to identify from).
pub fn check_record(u: &Array2<f64>, y: &Array2<f64>, what: &str) -> Result<()> {
    if u.nrows() != y.nrows() {
        return Err(ControlError::invalid(format!(
            "mismatched lengths in {what}: u has {} samples but y has {}",
            u.nrows(),
            y.nrows()
        )));
    }
    for (name, a) in [("u", u), ("y", y)] {
        if let Some(((k, j), v)) = a.indexed_iter().find(|(_, v)| !v.is_finite()) {
            return Err(ControlError::invalid(format!(
                "{what}: {name}[{k}, {j}] = {v}: the data must be finite (no NaN or Inf)"
            )));
        }
    }
    for (j, col) in u.columns().into_iter().enumerate() {
        let first = col.first().copied().unwrap_or(0.0);
        if col.iter().all(|&v| v == first) {
            let kind = if first == 0.0 { "zero" } else { "constant" };
            return Err(ControlError::invalid(format!(
                "{what}: input channel u{j} is {kind}; identification needs an input that varies \
                 (impulse, noise, chirp)"
            )));
        }
    }
    Ok(())
}

/// Least-squares Markov parameters Y_0..Y_K from one or several records
/// (u: N x p, y: N x q), any input. Each row is y(k) = sum_i Y_i u(k-i).
/// With `from_rest` the records start from x(0) = 0 and u(k < 0) = 0, so every
/// sample is a row (an impulse record then gives Y_k = y(k) exactly); otherwise
/// only rows k >= K are used and the response to the unknown initial state is
/// left in the residual.
pub fn from_data(
    records: &[(&Array2<f64>, &Array2<f64>)],
    k_max: usize,
    from_rest: bool,
) -> Result<Array3<f64>> {
    let (u0, y0) = records
        .first()
        .ok_or_else(|| ControlError::invalid("no records given"))?;
    let (p, q) = (u0.ncols(), y0.ncols());
    let mut rows = 0;
    for (i, (u, y)) in records.iter().enumerate() {
        let what = format!("record {i}");
        check_record(u, y, &what)?;
        if u.ncols() != p || y.ncols() != q {
            return Err(ControlError::invalid(format!(
                "{what} has {} inputs and {} outputs; record 0 has {p} and {q}",
                u.ncols(),
                y.ncols()
            )));
        }
        rows += if from_rest {
            u.nrows()
        } else {
            u.nrows().saturating_sub(k_max)
        };
    }
    let cols = p * (k_max + 1);
    if rows < cols {
        return Err(ControlError::invalid(format!(
            "record too short for the requested horizon: K = {k_max} needs at least {cols} \
             regression rows but the records give {rows}"
        )));
    }
    let mut phi = Array2::zeros((rows, cols));
    let mut rhs = Array2::zeros((rows, q));
    let mut r = 0;
    for (u, y) in records {
        let start = if from_rest { 0 } else { k_max };
        for k in start..u.nrows() {
            for i in 0..=k_max.min(k) {
                phi.slice_mut(s![r, i * p..(i + 1) * p])
                    .assign(&u.row(k - i));
            }
            rhs.row_mut(r).assign(&y.row(k));
            r += 1;
        }
    }
    let theta = linalg::lstsq(&phi, &rhs)?; // cols x q
    let mut out = Array3::zeros((k_max + 1, q, p));
    for i in 0..=k_max {
        out.slice_mut(s![i, .., ..])
            .assign(&theta.slice(s![i * p..(i + 1) * p, ..]).t());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::signals;
    use ndarray::array;

    fn sys2() -> StateSpace {
        StateSpace::new(
            array![[0.5, 0.2], [-0.2, 0.5]],
            array![[1.0, 0.0], [0.5, 1.0]],
            array![[1.0, -1.0]],
            array![[0.1, 0.0]],
            0.01,
        )
        .unwrap()
    }

    #[test]
    fn noise_and_impulse_records_give_the_exact_sequence() {
        let sys = sys2();
        let truth = of_system(&sys, 40);
        // Y_1 = C B by definition.
        assert!((truth[[1, 0, 0]] - 0.5).abs() < 1e-15 && (truth[[1, 0, 1]] + 1.0).abs() < 1e-15);
        let n = 3000;
        let u = Array2::from_shape_fn((n, 2), |(k, j)| {
            signals::white_noise(n, 1.0, None, 0.01, 11 + j as u64)[k]
        });
        let y = sys.simulate(&u, None).unwrap();
        // Two records: the same system from rest, and a second noise record.
        let u2 = u.slice(s![..1500, ..]).to_owned() * 0.5;
        let y2 = sys.simulate(&u2, None).unwrap();
        let est = from_data(&[(&u, &y), (&u2, &y2)], 40, true).unwrap();
        let err = (&est - &truth).iter().fold(0.0f64, |m, v| m.max(v.abs()));
        // |lambda| = 0.54, so the tail beyond Y_40 is ~0.54^41 = 1e-11.
        assert!(err < 1e-8, "{err}");
        // Not from rest: rows k >= K only; the tail 0.54^80 is negligible.
        let est = from_data(&[(&u, &y)], 80, false).unwrap();
        let err = (&est.slice(s![..41, .., ..]) - &truth)
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(err < 1e-8, "{err}");
        // SISO impulse from rest: Y_k = y(k).
        let s1 = StateSpace::new(
            array![[0.5]],
            array![[1.0]],
            array![[2.0]],
            array![[0.0]],
            1.0,
        )
        .unwrap();
        let ui = Array2::from_shape_vec((20, 1), signals::impulse(20, 1.0)).unwrap();
        let yi = s1.simulate(&ui, None).unwrap();
        let est = from_data(&[(&ui, &yi)], 19, true).unwrap();
        assert!((est[[3, 0, 0]] - 2.0 * 0.25).abs() < 1e-12);
    }

    #[test]
    fn bad_records_are_named() {
        let u = Array2::zeros((50, 1));
        let y = Array2::zeros((50, 1));
        let e = from_data(&[(&u, &y)], 5, true).unwrap_err().to_string();
        assert!(e.contains("zero"), "{e}");
        let u = Array2::from_elem((50, 1), 2.0);
        let e = from_data(&[(&u, &y)], 5, true).unwrap_err().to_string();
        assert!(e.contains("constant"), "{e}");
        let u = Array2::from_shape_fn((10, 1), |(k, _)| k as f64);
        let y = Array2::zeros((10, 1));
        let e = from_data(&[(&u, &y)], 8, false).unwrap_err().to_string();
        assert!(e.contains("too short"), "{e}");
        let y = Array2::zeros((9, 1));
        let e = from_data(&[(&u, &y)], 2, false).unwrap_err().to_string();
        assert!(e.contains("mismatched"), "{e}");
    }
}
