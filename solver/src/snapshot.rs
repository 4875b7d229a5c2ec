//! Field snapshots for viewing (ParaView, VisIt, h5py) and the XDMF index
//! that opens the whole series, both blocks together.
//!
//! `snap_<step>.h5`: per block a group `/<block name>` with the 2-D datasets
//! (ny x nx, row j at y[j], column i at x[i]) `x`, `y`, `rho`, `u`, `v`, `p`,
//! `T`, `vorticity` (dv/dx - du/dy) and `dilatation` (du/dx + dv/dy); root
//! attributes `time`, `step` and the strings `units`, `case`, `program`.
//! Every row of a block is written, the cavity block's top row (a copy of
//! the upper block's bottom row) included, so the two grids meet in the view.
//!
//! The derivatives are second-order centred differences on the stretched
//! grid (one-sided at the edges): snapshots are for looking at the flow,
//! and this keeps them independent of the solver's operators.

use std::fmt::Write as _;
use std::path::Path;

use ndarray::Array2;

use cavity_control::h5io;

use crate::checkpoint::{OutputError, read_stamp, write_stamp};
use crate::solver::Solver;

/// One snapshot in the XDMF index.
#[derive(Debug, Clone, PartialEq)]
pub struct SnapshotEntry {
    pub step: u64,
    pub time: f64,
    /// Path of the snapshot file relative to the XDMF file.
    pub file: String,
}

/// One block's named 2-D fields (coordinates first).
pub type BlockFields = Vec<(&'static str, Array2<f64>)>;

/// The fields of a snapshot, in the order written.
pub const FIELDS: [&str; 7] = ["rho", "u", "v", "p", "T", "vorticity", "dilatation"];

/// d f / d s at each point of a line with coordinates s (second order on a
/// nonuniform line: the three-point Lagrange derivative).
fn deriv(s: &[f64], f: &[f64], out: &mut [f64]) {
    let n = s.len();
    let three = |i0: usize, at: usize| {
        let (x0, x1, x2) = (s[i0], s[i0 + 1], s[i0 + 2]);
        let x = s[at];
        f[i0] * (2.0 * x - x1 - x2) / ((x0 - x1) * (x0 - x2))
            + f[i0 + 1] * (2.0 * x - x0 - x2) / ((x1 - x0) * (x1 - x2))
            + f[i0 + 2] * (2.0 * x - x0 - x1) / ((x2 - x0) * (x2 - x1))
    };
    for (i, o) in out.iter_mut().enumerate() {
        *o = three(i.clamp(1, n - 2) - 1, i);
    }
}

/// The `units` attribute of each snapshot field (ny x nx, the grid's
/// nodes).
fn field_units(name: &str) -> &'static str {
    match name {
        "x" | "y" => "D",
        "rho" => "rho_inf",
        "u" | "v" => "a_inf",
        "p" => "rho_inf a_inf^2",
        "T" => "T_inf",
        "vorticity" | "dilatation" => "a_inf/D",
        _ => "not given",
    }
}

impl Solver {
    /// The block's primitive fields, vorticity and dilatation, and its
    /// coordinates, each ny x nx (see the module doc).
    pub fn snapshot_fields(&self) -> Vec<(&'static str, BlockFields)> {
        let gamma = self.case.flow.gamma;
        self.blocks()
            .iter()
            .map(|b| {
                let (nx, ny) = (b.nx, b.ny);
                let at = |c: usize, i: usize, j: usize| b.q[c][b.idx(i, j as isize)];
                let rho = Array2::from_shape_fn((ny, nx), |(j, i)| at(0, i, j));
                let u = Array2::from_shape_fn((ny, nx), |(j, i)| at(1, i, j) / at(0, i, j));
                let v = Array2::from_shape_fn((ny, nx), |(j, i)| at(2, i, j) / at(0, i, j));
                let p = Array2::from_shape_fn((ny, nx), |(j, i)| {
                    let (r, ru, rv, re) = (at(0, i, j), at(1, i, j), at(2, i, j), at(3, i, j));
                    (gamma - 1.0) * (re - 0.5 * (ru * ru + rv * rv) / r)
                });
                // T by T_inf with p by rho_inf a_inf^2: p = rho T / gamma.
                let t = Array2::from_shape_fn((ny, nx), |(j, i)| gamma * p[[j, i]] / rho[[j, i]]);
                let dx = |f: &Array2<f64>| {
                    let mut d = Array2::zeros((ny, nx));
                    for j in 0..ny {
                        let row: Vec<f64> = f.row(j).to_vec();
                        let mut o = vec![0.0; nx];
                        deriv(&b.x, &row, &mut o);
                        d.row_mut(j).assign(&ndarray::Array1::from(o));
                    }
                    d
                };
                let dy = |f: &Array2<f64>| {
                    let mut d = Array2::zeros((ny, nx));
                    for i in 0..nx {
                        let col: Vec<f64> = f.column(i).to_vec();
                        let mut o = vec![0.0; ny];
                        deriv(&b.y, &col, &mut o);
                        d.column_mut(i).assign(&ndarray::Array1::from(o));
                    }
                    d
                };
                let vort = dx(&v) - dy(&u);
                let dil = dx(&u) + dy(&v);
                let x = Array2::from_shape_fn((ny, nx), |(_, i)| b.x[i]);
                let y = Array2::from_shape_fn((ny, nx), |(j, _)| b.y[j]);
                (
                    b.name,
                    vec![
                        ("x", x),
                        ("y", y),
                        ("rho", rho),
                        ("u", u),
                        ("v", v),
                        ("p", p),
                        ("T", t),
                        ("vorticity", vort),
                        ("dilatation", dil),
                    ],
                )
            })
            .collect()
    }

    /// Writes a snapshot of the current state to `path` (atomically).
    pub fn write_snapshot(
        &self,
        path: &Path,
        case: &str,
        program: &str,
    ) -> Result<(), OutputError> {
        let fields = self.snapshot_fields();
        h5io::write_h5_atomic(path, |f| {
            write_stamp(f, self.step_index(), self.time())?;
            h5io::write_str_attr(f, "units", crate::case::UNITS)?;
            h5io::write_str_attr(f, "case", case)?;
            h5io::write_str_attr(f, "program", program)?;
            for (name, data) in &fields {
                let g = f.create_group(name)?;
                for (dname, a) in data {
                    h5io::write_matrix(&g, dname, a)?;
                    let ds = g.dataset(dname)?;
                    h5io::write_str_attr(&ds, "units", field_units(dname))?;
                }
            }
            Ok(())
        })
    }

    /// Writes the XDMF 3 index of `entries` to `path` (atomically): a
    /// temporal collection of spatial collections, one structured grid
    /// (2DSMesh, X_Y geometry) per block, fields as node-centred scalars
    /// referring to the HDF5 datasets.
    pub fn write_xdmf(
        &self,
        path: &Path,
        entries: &[SnapshotEntry],
        program: &str,
    ) -> Result<(), OutputError> {
        let mut s = String::new();
        let w = &mut s;
        // Writing to a String cannot fail.
        let _ = writeln!(w, r#"<?xml version="1.0" ?>"#);
        let _ = writeln!(
            w,
            "<!-- written by {program}; open this file in ParaView -->"
        );
        let _ = writeln!(w, r#"<Xdmf Version="3.0">"#);
        let _ = writeln!(w, "  <Domain>");
        let _ = writeln!(
            w,
            r#"    <Grid Name="fields" GridType="Collection" CollectionType="Temporal">"#
        );
        for e in entries {
            let _ = writeln!(
                w,
                r#"      <Grid Name="step_{}" GridType="Collection" CollectionType="Spatial">"#,
                e.step
            );
            let _ = writeln!(w, r#"        <Time Value="{:e}"/>"#, e.time);
            for b in self.blocks() {
                let dims = format!("{} {}", b.ny, b.nx);
                let item = |name: &str| {
                    format!(
                        r#"<DataItem Dimensions="{dims}" NumberType="Float" Precision="8" Format="HDF">{}:/{}/{name}</DataItem>"#,
                        e.file, b.name
                    )
                };
                let _ = writeln!(w, r#"        <Grid Name="{}" GridType="Uniform">"#, b.name);
                let _ = writeln!(
                    w,
                    r#"          <Topology TopologyType="2DSMesh" Dimensions="{dims}"/>"#
                );
                let _ = writeln!(w, r#"          <Geometry GeometryType="X_Y">"#);
                let _ = writeln!(w, "            {}", item("x"));
                let _ = writeln!(w, "            {}", item("y"));
                let _ = writeln!(w, "          </Geometry>");
                for f in FIELDS {
                    let _ = writeln!(
                        w,
                        r#"          <Attribute Name="{f}" AttributeType="Scalar" Center="Node">"#
                    );
                    let _ = writeln!(w, "            {}", item(f));
                    let _ = writeln!(w, "          </Attribute>");
                }
                let _ = writeln!(w, "        </Grid>");
            }
            let _ = writeln!(w, "      </Grid>");
        }
        let _ = writeln!(w, "    </Grid>");
        let _ = writeln!(w, "  </Domain>");
        let _ = writeln!(w, "</Xdmf>");
        h5io::write_text_atomic(path, &s)
            .map_err(|e| OutputError::new(path, format!("cannot write the XDMF index: {}", e.msg)))
    }
}

/// Reads a snapshot's step and time (for rebuilding the index on restart).
pub fn read_snapshot_stamp(path: &Path) -> Result<(u64, f64), OutputError> {
    let err = |e: hdf5::Error| OutputError::new(path, format!("not a readable snapshot: {e}"));
    let f = h5io::open_verified(path).map_err(|e| OutputError::new(path, e.msg))?;
    read_stamp(&f).map_err(err)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivative_is_exact_for_quadratics_on_a_stretched_line() {
        let s: Vec<f64> = (0..9).map(|i: i32| (i as f64 * 0.3).sinh()).collect();
        let f: Vec<f64> = s.iter().map(|x| 2.0 * x * x - x + 3.0).collect();
        let mut d = vec![0.0; s.len()];
        deriv(&s, &f, &mut d);
        for (x, dv) in s.iter().zip(&d) {
            // Three-point Lagrange is exact for quadratics, edges included.
            assert!(
                (dv - (4.0 * x - 1.0)).abs() < 1e-9,
                "{dv} vs {}",
                4.0 * x - 1.0
            );
        }
    }

    #[test]
    fn snapshot_of_a_uniform_flow() {
        let text =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../cases/tiny.toml"))
                .unwrap();
        let case = crate::case::Case::from_toml_str(&text, "tiny.toml").unwrap();
        let mut s = Solver::new(&case).unwrap();
        // Solid-body rotation u = -w y, v = w x: vorticity 2w, dilatation 0.
        let w = 0.01;
        for b in s.blocks_mut() {
            for jj in 0..b.ny as isize {
                for i in 0..b.nx {
                    let k = b.idx(i, jj);
                    let (x, y) = (b.x[i], b.y[jj as usize]);
                    let (u, v) = (-w * y, w * x);
                    b.q[0][k] = 1.0;
                    b.q[1][k] = u;
                    b.q[2][k] = v;
                    b.q[3][k] = (1.0 / 1.4) / 0.4 + 0.5 * (u * u + v * v);
                }
            }
        }
        for (_, fields) in s.snapshot_fields() {
            let get = |n: &str| &fields.iter().find(|f| f.0 == n).unwrap().1;
            assert!(get("vorticity").iter().all(|v| (v - 2.0 * w).abs() < 1e-12));
            assert!(get("dilatation").iter().all(|v| v.abs() < 1e-12));
            assert!(get("T").iter().all(|t| (t - 1.0).abs() < 1e-12));
        }
    }
}
