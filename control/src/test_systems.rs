//! Small systems the unit tests build by hand.

use crate::lti::StateSpace;
use ndarray::Array2;

/// b(z) / a(z) with a monic (highest power first) and deg b < deg a, in
/// observable canonical form, sampled every `dt`.
pub(crate) fn tf(num: &[f64], den: &[f64], dt: f64) -> StateSpace {
    let n = den.len() - 1;
    let mut a = Array2::zeros((n, n));
    for i in 0..n {
        a[[i, 0]] = -den[i + 1];
        if i + 1 < n {
            a[[i, i + 1]] = 1.0;
        }
    }
    let mut b = Array2::zeros((n, 1));
    let off = n - num.len();
    for (i, v) in num.iter().enumerate() {
        b[[off + i, 0]] = *v;
    }
    let mut c = Array2::zeros((1, n));
    c[[0, 0]] = 1.0;
    StateSpace::new(a, b, c, Array2::zeros((1, 1)), dt).unwrap()
}
