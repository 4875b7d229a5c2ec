//! Building a solver from a case: the blocks and their interfaces (the
//! topology), the probes' grid locations, the initial (and target) state
//! from the Blasius profile, the sponge rates and the actuator's Gaussian.

use super::halo::Iface;
use super::{Solver, SolverError};
use crate::bc;
use crate::blasius::{self, BlasiusProfile, WallThermal};
use crate::block::{Block, EdgeKind, Edges};
use crate::case::{Case, CaseError, Kind, Wall};
use crate::gas::Gas;
use crate::grid::{self, BlockCoords, Grids};
use crate::ops::G;

fn y_ext(own: &[f64], below: Option<&[f64]>, above: Option<&[f64]>) -> Vec<f64> {
    let n = own.len();
    let mut e = vec![0.0; n + 2 * G];
    e[G..G + n].copy_from_slice(own);
    for m in 1..=G {
        e[G - m] = match below {
            Some(b) => b[b.len() - 1 - m],
            None => own[0] - m as f64 * (own[1] - own[0]),
        };
        e[G + n - 1 + m] = match above {
            Some(a) => a[m],
            None => own[n - 1] + m as f64 * (own[n - 1] - own[n - 2]),
        };
    }
    e
}

impl Solver {
    /// Builds the blocks of a case and its initial (and target) state.
    pub fn new(case: &Case) -> Result<Solver, SolverError> {
        Self::build(case, None)
    }

    /// For tests: a `box` or `open_box` rectangle split into two blocks along
    /// grid row `j_split` of the upper grid (the row belongs to both).
    pub fn new_split(case: &Case, j_split: usize) -> Result<Solver, SolverError> {
        Self::build(case, Some(j_split))
    }

    fn build(case: &Case, split: Option<usize>) -> Result<Solver, SolverError> {
        case.validate()?;
        let d = case.derived()?;
        let grids = grid::build(case).map_err(|e| case_err(case, e))?;
        let kind = case.geometry.kind;
        let (blocks, ifaces) = match (kind, split) {
            (Kind::Cavity, _) => cavity_blocks(&grids),
            (_, None) => (vec![single_block(kind, &grids.upper)], Vec::new()),
            (_, Some(js)) => split_blocks(kind, &grids.upper, js),
        };
        let mut s = Solver {
            case: case.clone(),
            gas: gas_of(case),
            blocks,
            ifaces,
            dt: d.dt,
            time: 0.0,
            step: 0,
            steps_per_sample: d.steps_per_sample,
            a: 0.0,
            probes: Vec::new(),
            names: Vec::new(),
            coords: Vec::new(),
            part_rows: None,
        };
        s.init_fields()?;
        s.place_probes();
        Ok(s)
    }

    /// The probes' grid locations, the sensor first.
    fn place_probes(&mut self) {
        let case = &self.case;
        let kind = case.geometry.kind;
        let l = case.geometry.l_over_d;
        let sensor = if kind == Kind::Cavity {
            (l, -0.5)
        } else {
            (l.min(case.geometry.x_out), 0.0)
        };
        let mut pts = vec![("sensor".to_string(), sensor.0, sensor.1)];
        for p in &case.probes {
            pts.push((p.name.clone(), p.x, p.y));
        }
        for (name, x, y) in pts {
            let loc = self.locate(x, y);
            self.probes.push(loc);
            self.names.push(name);
            self.coords.push([x, y]);
        }
    }

    fn init_fields(&mut self) -> Result<(), SolverError> {
        let case = &self.case;
        let f = &case.flow;
        let gamma = f.gamma;
        let m = f.mach;
        let profile = inflow_profile(case)?;
        let state = |x: f64, y: f64, cavity: bool| -> [f64; 4] {
            match &profile {
                Some((p, x_le, re)) if !cavity => {
                    let (u, v, t) = p.sample(x_le + x, y.max(0.0), *re);
                    [1.0 / t, m * u, m * v, 1.0 / gamma]
                }
                _ => [1.0, 0.0, 0.0, 1.0 / gamma],
            }
        };
        let prims: Vec<Vec<[f64; 4]>> = self
            .blocks
            .iter()
            .map(|b| {
                let cavity = b.name == "cavity";
                let mut out = Vec::with_capacity(b.nx * (b.ny + 2 * G));
                for jj in 0..b.ny + 2 * G {
                    let j = (jj as isize - G as isize).clamp(0, b.ny as isize - 1) as usize;
                    for i in 0..b.nx {
                        out.push(state(b.x[i], b.y[j], cavity));
                    }
                }
                out
            })
            .collect();
        for (b, pr) in self.blocks.iter_mut().zip(&prims) {
            set_from_prims(b, pr, gamma);
        }
        for b in self.blocks.iter_mut() {
            sponge_and_actuator(b, case);
        }
        self.set_target_to_state();
        Ok(())
    }

    /// For tests: sets the state from primitives (rho, u, v, p) at (x, y).
    pub fn set_state(&mut self, f: impl Fn(f64, f64) -> [f64; 4]) {
        let gamma = self.gas.gamma;
        for b in self.blocks.iter_mut() {
            let mut pr = Vec::with_capacity(b.nx * (b.ny + 2 * G));
            for jj in 0..b.ny + 2 * G {
                let j = (jj as isize - G as isize).clamp(0, b.ny as isize - 1) as usize;
                for i in 0..b.nx {
                    pr.push(f(b.x[i], b.y[j]));
                }
            }
            set_from_prims(b, &pr, gamma);
            bc::walls_state(b, &self.gas);
        }
        self.exchange_q();
    }

    /// For tests: makes the current state the far-field / sponge target.
    pub fn set_target_to_state(&mut self) {
        for b in self.blocks.iter_mut() {
            for c in 0..4 {
                b.target[c].copy_from_slice(&b.q[c]);
            }
        }
    }
}

/// The gas of a case (walls at the free-stream temperature).
fn gas_of(case: &Case) -> Gas {
    let f = &case.flow;
    Gas {
        gamma: f.gamma,
        prandtl: f.prandtl,
        mu_inf: case.mu_inf(),
        visc_exp: f.viscosity_exponent,
        wall: f.wall,
        t_wall: 1.0,
        wall_velocity: f.wall_velocity,
    }
}

fn far(b: bool) -> EdgeKind {
    if b { EdgeKind::Far } else { EdgeKind::Wall }
}

/// A cavity case's blocks: the upper block over the cavity block, whose top
/// row is the upper block's bottom row across the mouth.
fn cavity_blocks(grids: &Grids) -> (Vec<Block>, Vec<Iface>) {
    let up = &grids.upper;
    let cb = grids.cavity.as_ref().expect("cavity grid");
    let nxc = cb.x.len();
    let upper = Block::new(
        "upper",
        up.x.clone(),
        &y_ext(&up.y, Some(&cb.y), None),
        Some((grids.i0, grids.il + 1)),
        None,
        Edges {
            left: EdgeKind::Far,
            right: EdgeKind::Far,
            bottom: EdgeKind::Wall,
            top: EdgeKind::Far,
        },
        false,
    );
    let cav = Block::new(
        "cavity",
        cb.x.clone(),
        &y_ext(&cb.y, None, Some(&up.y)),
        None,
        Some((0, nxc)),
        Edges {
            left: EdgeKind::Wall,
            right: EdgeKind::Wall,
            bottom: EdgeKind::Wall,
            top: EdgeKind::Wall,
        },
        true,
    );
    let iface = Iface {
        lower: 1,
        upper: 0,
        col0: grids.i0,
        ncols: nxc,
    };
    (vec![upper, cav], vec![iface])
}

/// The one block of a flat plate, box or open box.
fn single_block(kind: Kind, up: &BlockCoords) -> Block {
    let open = matches!(kind, Kind::Cavity | Kind::FlatPlate);
    let e = Edges {
        left: far(open || kind == Kind::OpenBox),
        right: far(open || kind == Kind::OpenBox),
        bottom: far(kind == Kind::OpenBox),
        top: far(open || kind == Kind::OpenBox),
    };
    Block::new(
        "upper",
        up.x.clone(),
        &y_ext(&up.y, None, None),
        None,
        None,
        e,
        false,
    )
}

/// For tests: a box or open box as two blocks split along grid row `js`
/// (the row belongs to both).
fn split_blocks(kind: Kind, up: &BlockCoords, js: usize) -> (Vec<Block>, Vec<Iface>) {
    let ob = kind == Kind::OpenBox;
    let nx = up.x.len();
    let (ylo, yhi) = (&up.y[..=js], &up.y[js..]);
    let e_hi = Edges {
        left: far(ob),
        right: far(ob),
        bottom: EdgeKind::Wall,
        top: far(ob),
    };
    let e_lo = Edges {
        left: far(ob),
        right: far(ob),
        bottom: far(ob),
        top: EdgeKind::Wall,
    };
    let upper = Block::new(
        "upper",
        up.x.clone(),
        &y_ext(yhi, Some(ylo), None),
        Some((0, nx)),
        None,
        e_hi,
        false,
    );
    let lower = Block::new(
        "lower",
        up.x.clone(),
        &y_ext(ylo, None, Some(yhi)),
        None,
        Some((0, nx)),
        e_lo,
        true,
    );
    let iface = Iface {
        lower: 1,
        upper: 0,
        col0: 0,
        ncols: nx,
    };
    (vec![upper, lower], vec![iface])
}

/// The Blasius inflow of a case with a boundary layer (cavity, flat plate),
/// with the virtual leading edge x_le (x = 0 at the layer's theta) and the
/// Reynolds number; None for the boxes (uniform rest state).
fn inflow_profile(case: &Case) -> Result<Option<(BlasiusProfile, f64, f64)>, SolverError> {
    let f = &case.flow;
    if !matches!(case.geometry.kind, Kind::Cavity | Kind::FlatPlate) {
        return Ok(None);
    }
    let wall = match f.wall {
        Wall::Adiabatic => WallThermal::Adiabatic,
        _ => WallThermal::Isothermal {
            t_wall_over_t_edge: 1.0,
        },
    };
    let p = blasius::compressible_blasius(f.mach, f.gamma, f.prandtl, f.viscosity_exponent, wall)
        .map_err(|e| SolverError::Inflow {
        origin: case.origin.clone(),
        msg: e.to_string(),
    })?;
    let re = case.re_d();
    let x_le = p.x_for_theta(case.theta(), re);
    if x_le + case.geometry.x_in <= 0.0 {
        return Err(SolverError::Inflow {
            origin: case.origin.clone(),
            msg: format!(
                "geometry.x_in = {} lies upstream of the virtual leading edge (x = {:.4}) of a layer with theta = {:.5} at x = 0; expected x_in > {:.4}",
                case.geometry.x_in,
                -x_le,
                case.theta(),
                -x_le
            ),
        });
    }
    Ok(Some((p, x_le, re)))
}

/// The sponge rates of block `b` (upper block only; all four sides in an
/// open box) and the actuator's Gaussian, then their runs.
fn sponge_and_actuator(b: &mut Block, case: &Case) {
    let kind = case.geometry.kind;
    let sp = &case.sponge;
    let g = &case.geometry;
    let l = g.l_over_d;
    let w = case.actuator.width;
    for jj in 0..b.ny + 2 * G {
        let j = (jj as isize - G as isize).clamp(0, b.ny as isize - 1) as usize;
        for i in 0..b.nx {
            let (x, y) = (b.x[i], b.y[j]);
            let ramp = |d: f64, width: f64| {
                if width > 0.0 && d > 0.0 {
                    (d / width).min(1.0).powf(sp.exponent)
                } else {
                    0.0
                }
            };
            let mut s = 0.0_f64;
            if b.name != "cavity" && kind != Kind::Box {
                s = s.max(ramp(x - (g.x_out - sp.outflow_width), sp.outflow_width));
                s = s.max(ramp((g.x_in + sp.inflow_width) - x, sp.inflow_width));
                s = s.max(ramp(y - (g.y_top - sp.top_width), sp.top_width));
                if kind == Kind::OpenBox {
                    s = s.max(ramp(sp.top_width - y, sp.top_width));
                }
            }
            let k = jj * b.nx + i;
            b.sigma[k] = sp.strength * s;
            let r2 = (x - l / 20.0).powi(2) + y * y;
            b.act[k] = (-r2 / (2.0 * w * w)).exp();
        }
    }
    b.set_runs();
}

fn case_err(case: &Case, e: grid::GridError) -> SolverError {
    SolverError::Case(CaseError::Invalid {
        origin: case.origin.clone(),
        key: e.key.to_string(),
        value: e.value,
        expected: e.expected,
    })
}

fn set_from_prims(b: &mut Block, pr: &[[f64; 4]], gamma: f64) {
    for (k, s) in pr.iter().enumerate() {
        let [r, u, v, p] = *s;
        b.q[0][k] = r;
        b.q[1][k] = r * u;
        b.q[2][k] = r * v;
        b.q[3][k] = p / (gamma - 1.0) + 0.5 * r * (u * u + v * v);
    }
}
