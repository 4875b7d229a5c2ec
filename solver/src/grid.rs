//! Tensor-product grids of the two blocks, from smooth analytic stretchings.
//!
//! x (shared by both blocks over 0 <= x <= L): inside the cavity span the
//! spacing is h(s) = h0 (1 + (r - 1) sin^2(pi s / n)) in the index s, smallest
//! (h0 = dx_corner) at both corners with zero slope; upstream and downstream
//! x = x_c +- h0 sinh(b s) / b, which starts at the same spacing h0 with zero
//! slope and grows smoothly towards the sponges. y: the upper block uses the
//! sinh mapping from y = 0; the cavity block the sin^2 mapping between the
//! floor and the mouth, so the spacing is dy_wall, with zero slope, on both
//! sides of the mouth. Metrics are computed by the solver with the same
//! difference operator that differentiates the fields.

use crate::case::{Case, Kind};

/// A stretching that cannot be built; names the case key at fault.
#[derive(Debug, Clone)]
pub struct GridError {
    pub key: &'static str,
    pub value: String,
    pub expected: String,
}

/// Coordinates of one block (x along rows, y along columns).
#[derive(Debug, Clone)]
pub struct BlockCoords {
    pub x: Vec<f64>,
    pub y: Vec<f64>,
}

/// The grids of a case. For `Kind::Cavity` the cavity block's columns are
/// `upper.x[i0..=il]`.
#[derive(Debug, Clone)]
pub struct Grids {
    pub upper: BlockCoords,
    pub cavity: Option<BlockCoords>,
    /// Upper-block column of x = 0.
    pub i0: usize,
    /// Upper-block column of x = L.
    pub il: usize,
}

/// `n` intervals over a length `len`, spacing h0 at both ends with zero
/// slope, largest in the middle: returns offsets 0..=len.
pub fn sin2_segment(n: usize, len: f64, h0: f64) -> Option<Vec<f64>> {
    let nf = n as f64;
    let r = 2.0 * len / (nf * h0) - 1.0;
    if r.is_nan() || r <= 0.0 {
        return None;
    }
    Some(
        (0..=n)
            .map(|s| {
                let s = s as f64;
                let t = s / 2.0
                    - nf * (2.0 * std::f64::consts::PI * s / nf).sin()
                        / (4.0 * std::f64::consts::PI);
                h0 * (s + (r - 1.0) * t)
            })
            .collect(),
    )
}

/// `n` intervals over `len` with first spacing h0 (zero slope), growing as
/// sinh: offsets 0..=len. Needs len >= n h0.
pub fn sinh_segment(n: usize, len: f64, h0: f64) -> Option<Vec<f64>> {
    let nf = n as f64;
    let target = len / (nf * h0);
    if target.is_nan() || target < 1.0 - 1e-12 {
        return None;
    }
    // sinh(b n)/(b n) = target, monotone in b: bisection on z = b n.
    let f = |z: f64| {
        if z < 1e-8 {
            1.0 + z * z / 6.0
        } else {
            z.sinh() / z
        }
    };
    let (mut lo, mut hi) = (0.0_f64, 1.0_f64);
    while f(hi) < target {
        hi *= 2.0;
        if hi > 700.0 {
            return None;
        }
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if f(mid) < target { lo = mid } else { hi = mid }
    }
    let b = 0.5 * (lo + hi) / nf;
    let mut out: Vec<f64> = (0..=n)
        .map(|s| {
            let s = s as f64;
            if b * nf < 1e-8 {
                h0 * s
            } else {
                h0 * (b * s).sinh() / b
            }
        })
        .collect();
    out[n] = len;
    Some(out)
}

fn err(key: &'static str, value: impl ToString, expected: impl Into<String>) -> GridError {
    GridError {
        key,
        value: value.to_string(),
        expected: expected.into(),
    }
}

/// Builds the grids of a case.
pub fn build(case: &Case) -> Result<Grids, GridError> {
    let g = &case.geometry;
    let gs = &case.grid;
    let l = g.l_over_d;
    let h0 = gs.dx_corner;
    let cav = sin2_segment(gs.nx_cavity - 1, l, h0).ok_or_else(|| {
        err(
            "grid.dx_corner",
            h0,
            format!(
                "dx_corner < 2 L / (nx_cavity - 1) = {}",
                2.0 * l / (gs.nx_cavity - 1) as f64
            ),
        )
    })?;
    let up = sinh_segment(gs.nx_upstream, -g.x_in, h0).ok_or_else(|| {
        err(
            "grid.nx_upstream",
            gs.nx_upstream,
            format!("at most -x_in / dx_corner = {:.0} points (the spacing must grow away from the corner)", -g.x_in / h0),
        )
    })?;
    let down = sinh_segment(gs.nx_downstream, g.x_out - l, h0).ok_or_else(|| {
        err(
            "grid.nx_downstream",
            gs.nx_downstream,
            format!(
                "at most (x_out - L) / dx_corner = {:.0} points",
                (g.x_out - l) / h0
            ),
        )
    })?;
    let mut x = Vec::with_capacity(gs.nx_upstream + gs.nx_cavity + gs.nx_downstream);
    for s in (1..=gs.nx_upstream).rev() {
        x.push(-up[s]);
    }
    x.extend_from_slice(&cav);
    for s in down.iter().skip(1) {
        x.push(l + s);
    }
    let i0 = gs.nx_upstream;
    let il = i0 + gs.nx_cavity - 1;
    let yu = sinh_segment(gs.ny_upper - 1, g.y_top, gs.dy_wall).ok_or_else(|| {
        err(
            "grid.ny_upper",
            gs.ny_upper,
            format!(
                "at most y_top / dy_wall + 1 = {:.0} points",
                g.y_top / gs.dy_wall + 1.0
            ),
        )
    })?;
    let cavity = if g.kind == Kind::Cavity {
        let yc = sin2_segment(gs.ny_cavity - 1, 1.0, gs.dy_wall).ok_or_else(|| {
            err(
                "grid.dy_wall",
                gs.dy_wall,
                format!(
                    "dy_wall < 2 / (ny_cavity - 1) = {}",
                    2.0 / (gs.ny_cavity - 1) as f64
                ),
            )
        })?;
        let mut y: Vec<f64> = yc.iter().map(|v| v - 1.0).collect();
        let n = y.len();
        y[n - 1] = 0.0;
        Some(BlockCoords {
            x: x[i0..=il].to_vec(),
            y,
        })
    } else {
        None
    };
    Ok(Grids {
        upper: BlockCoords { x, y: yu },
        cavity,
        i0,
        il,
    })
}

fn min_spacing(v: &[f64]) -> f64 {
    v.windows(2)
        .map(|w| w[1] - w[0])
        .fold(f64::INFINITY, f64::min)
}

impl Grids {
    pub fn points(&self) -> usize {
        let mut n = self.upper.x.len() * self.upper.y.len();
        if let Some(c) = &self.cavity {
            n += c.x.len() * (c.y.len() - 1);
        }
        n
    }
    pub fn dx_min(&self) -> f64 {
        min_spacing(&self.upper.x)
    }
    pub fn dy_min(&self) -> f64 {
        let mut d = min_spacing(&self.upper.y);
        if let Some(c) = &self.cavity {
            d = d.min(min_spacing(&c.y));
        }
        d
    }

    /// The largest stable step (acoustic CFL and viscous limit) for the
    /// case's flow, and which limit was active ("acoustic" or "viscous").
    /// Uses the free-stream speed everywhere (the upper bound of |u|), a
    /// sound speed at the adiabatic recovery temperature, and the effective
    /// diffusivity max(4/3, gamma/Pr) nu at that temperature.
    pub fn stable_dt(&self, case: &Case) -> (f64, &'static str) {
        let f = &case.flow;
        let t_rec = 1.0 + 0.5 * (f.gamma - 1.0) * f.mach * f.mach;
        let c = t_rec.sqrt();
        let u = f.mach;
        let nu = case.mu_inf() * t_rec.powf(f.viscosity_exponent) / (1.0 / t_rec)
            * (4.0_f64 / 3.0).max(f.gamma / f.prandtl);
        let mut dt_a = f64::INFINITY;
        let mut dt_v = f64::INFINITY;
        let mut blocks = vec![&self.upper];
        if let Some(cb) = &self.cavity {
            blocks.push(cb);
        }
        for b in blocks {
            let dxs = spacings(&b.x);
            let dys = spacings(&b.y);
            let dxm = dxs.iter().copied().fold(f64::INFINITY, f64::min);
            let dym = dys.iter().copied().fold(f64::INFINITY, f64::min);
            // The acoustic bound is separable on a tensor grid: the worst
            // point is the one with both spacings smallest.
            dt_a = dt_a.min(case.numerics.cfl / ((u + c) / dxm + c / dym));
            dt_v = dt_v.min(case.numerics.fourier / (nu * (1.0 / (dxm * dxm) + 1.0 / (dym * dym))));
        }
        if dt_a <= dt_v {
            (dt_a, "acoustic")
        } else {
            (dt_v, "viscous")
        }
    }
}

/// Local spacing at each point (centred where possible).
pub fn spacings(v: &[f64]) -> Vec<f64> {
    let n = v.len();
    (0..n)
        .map(|i| {
            if i == 0 {
                v[1] - v[0]
            } else if i == n - 1 {
                v[n - 1] - v[n - 2]
            } else {
                0.5 * (v[i + 1] - v[i - 1])
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_hit_their_ends_and_spacing() {
        let s = sin2_segment(40, 2.0, 0.02).unwrap();
        assert!((s[40] - 2.0).abs() < 1e-13);
        // The first interval averages h(s) over 0..1, slightly above h0.
        assert!((s[1] - 0.02).abs() < 0.02 * 0.01);
        let t = sinh_segment(30, 5.0, 0.02).unwrap();
        assert!((t[30] - 5.0).abs() < 1e-12);
        assert!((t[1] - 0.02).abs() < 0.02 * 0.01);
        assert!(t.windows(3).all(|w| w[2] - w[1] > w[1] - w[0]));
        assert!(sinh_segment(300, 5.0, 0.02).is_none());
    }
}
