//! The time loop of the DNS: blocks, interface exchange, classical RK4, the
//! filter, probes and the blow-up guard. Each step reads as the method:
//! for each RK stage, exchange halos -> fluxes -> exchange y-fluxes ->
//! divergence -> boundary conditions -> update; then filter and walls.

use rayon::prelude::*;

use crate::bc;
use crate::blasius::{self, WallThermal};
use crate::block::{Block, EdgeKind, Edges, Field};
use crate::case::{Case, CaseError, Kind, Wall};
use crate::grid;
use crate::ops::{self, End, G};
use crate::rhs::{self, Gas};

#[derive(Debug, thiserror::Error)]
pub enum SolverError {
    #[error(transparent)]
    Case(#[from] CaseError),
    #[error("{origin}: inflow boundary layer: {msg}")]
    Inflow { origin: String, msg: String },
    #[error(
        "blow-up at t = {time:.6} (step {step}): {variable} = {value:e} in block {block} at point \
         (i = {i}, j = {j}), x = {x:.4}, y = {y:.4}"
    )]
    Blowup {
        time: f64,
        step: u64,
        block: &'static str,
        i: usize,
        j: usize,
        x: f64,
        y: f64,
        variable: &'static str,
        value: f64,
    },
}

/// The interface between the top of block `lower` and the bottom of block
/// `upper`: lower column c is upper column col0 + c; the lower block's top
/// row is the upper block's bottom row.
#[derive(Debug, Clone, Copy)]
struct Iface {
    lower: usize,
    upper: usize,
    col0: usize,
    ncols: usize,
}

#[derive(Debug, Clone, Copy)]
struct ProbeLoc {
    block: usize,
    i: usize,
    j: usize,
    wx: f64,
    wy: f64,
}

#[derive(Clone)]
pub struct Solver {
    pub case: Case,
    gas: Gas,
    blocks: Vec<Block>,
    ifaces: Vec<Iface>,
    dt: f64,
    pub(crate) time: f64,
    pub(crate) step: u64,
    steps_per_sample: usize,
    a: f64,
    probes: Vec<ProbeLoc>,
    names: Vec<String>,
}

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
        let f = &case.flow;
        let gas = Gas {
            gamma: f.gamma,
            prandtl: f.prandtl,
            mu_inf: case.mu_inf(),
            visc_exp: f.viscosity_exponent,
            wall: f.wall,
            t_wall: 1.0,
            wall_velocity: f.wall_velocity,
        };
        let far = |b: bool| if b { EdgeKind::Far } else { EdgeKind::Wall };
        let kind = case.geometry.kind;
        let open = matches!(kind, Kind::Cavity | Kind::FlatPlate);
        let up = &grids.upper;
        let mut blocks = Vec::new();
        let mut ifaces = Vec::new();
        match (kind, split) {
            (Kind::Cavity, _) => {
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
                blocks.push(upper);
                blocks.push(cav);
                ifaces.push(Iface {
                    lower: 1,
                    upper: 0,
                    col0: grids.i0,
                    ncols: nxc,
                });
            }
            (_, None) => {
                let e = Edges {
                    left: far(open || kind == Kind::OpenBox),
                    right: far(open || kind == Kind::OpenBox),
                    bottom: far(kind == Kind::OpenBox),
                    top: far(open || kind == Kind::OpenBox),
                };
                blocks.push(Block::new(
                    "upper",
                    up.x.clone(),
                    &y_ext(&up.y, None, None),
                    None,
                    None,
                    e,
                    false,
                ));
            }
            (_, Some(js)) => {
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
                blocks.push(Block::new(
                    "upper",
                    up.x.clone(),
                    &y_ext(yhi, Some(ylo), None),
                    Some((0, nx)),
                    None,
                    e_hi,
                    false,
                ));
                blocks.push(Block::new(
                    "lower",
                    up.x.clone(),
                    &y_ext(ylo, None, Some(yhi)),
                    None,
                    Some((0, nx)),
                    e_lo,
                    true,
                ));
                ifaces.push(Iface {
                    lower: 1,
                    upper: 0,
                    col0: 0,
                    ncols: nx,
                });
            }
        }
        let mut s = Solver {
            case: case.clone(),
            gas,
            blocks,
            ifaces,
            dt: d.dt,
            time: 0.0,
            step: 0,
            steps_per_sample: d.steps_per_sample,
            a: 0.0,
            probes: Vec::new(),
            names: Vec::new(),
        };
        s.init_fields()?;
        // Probes: the sensor first.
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
            let loc = s.locate(x, y);
            s.probes.push(loc);
            s.names.push(name);
        }
        Ok(s)
    }

    fn locate(&self, x: f64, y: f64) -> ProbeLoc {
        // Below the upper block's first row lies the second block (the
        // cavity, or the lower half of a split box).
        let block = if self.blocks.len() > 1 && y < self.blocks[0].y[0] {
            1
        } else {
            0
        };
        let b = &self.blocks[block];
        let find = |v: &[f64], z: f64| {
            let n = v.len();
            let mut i = v.partition_point(|&c| c <= z).saturating_sub(1);
            i = i.min(n - 2);
            let w = ((z - v[i]) / (v[i + 1] - v[i])).clamp(0.0, 1.0);
            (i, w)
        };
        let (i, wx) = find(&b.x, x);
        let (j, wy) = find(&b.y, y);
        ProbeLoc {
            block,
            i,
            j,
            wx,
            wy,
        }
    }

    fn init_fields(&mut self) -> Result<(), SolverError> {
        let case = &self.case;
        let f = &case.flow;
        let gamma = f.gamma;
        let kind = case.geometry.kind;
        let m = f.mach;
        let profile = if matches!(kind, Kind::Cavity | Kind::FlatPlate) {
            let wall = match f.wall {
                Wall::Adiabatic => WallThermal::Adiabatic,
                _ => WallThermal::Isothermal {
                    t_wall_over_t_edge: 1.0,
                },
            };
            let p = blasius::compressible_blasius(m, gamma, f.prandtl, f.viscosity_exponent, wall)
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
            Some((p, x_le, re))
        } else {
            None
        };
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
        // Sponges (upper block only; all four sides in an open box), and the
        // actuator's Gaussian.
        let sp = &case.sponge;
        let g = &case.geometry;
        let l = g.l_over_d;
        let w = case.actuator.width;
        for b in self.blocks.iter_mut() {
            let mut any = false;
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
                    any |= s > 0.0;
                    let r2 = (x - l / 20.0).powi(2) + y * y;
                    b.act[k] = (-r2 / (2.0 * w * w)).exp();
                }
            }
            b.any_sponge = any && sp.strength > 0.0;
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

    pub fn dt(&self) -> f64 {
        self.dt
    }
    pub fn time(&self) -> f64 {
        self.time
    }
    pub fn step_index(&self) -> u64 {
        self.step
    }
    pub fn steps_per_sample(&self) -> usize {
        self.steps_per_sample
    }
    /// The body-force amplitude a(t), held until changed.
    pub fn set_actuation(&mut self, a: f64) {
        self.a = a;
    }
    pub fn actuation(&self) -> f64 {
        self.a
    }
    /// Grid points (each shared point counted once).
    pub fn points(&self) -> usize {
        self.blocks.iter().map(|b| b.points()).sum()
    }
    /// The blocks (read access for output writers and tests).
    pub fn blocks(&self) -> &[Block] {
        &self.blocks
    }
    /// Mutable blocks, for tests that set states directly.
    pub fn blocks_mut(&mut self) -> &mut [Block] {
        &mut self.blocks
    }

    fn exchange_q(&mut self) {
        for f in self.ifaces.clone() {
            let (lo, up) = pair(&mut self.blocks, f.lower, f.upper);
            for c in 0..4 {
                copy_rows(&lo.q[c], lo.nx, &mut up.q[c], up.nx, f, lo.ny, true, G);
                copy_rows(&up.q[c], up.nx, &mut lo.q[c], lo.nx, f, lo.ny, false, G);
            }
        }
    }

    fn exchange_fy(&mut self) {
        for f in self.ifaces.clone() {
            let (lo, up) = pair(&mut self.blocks, f.lower, f.upper);
            // fy[0] is unused (the divergence reads rho v from q).
            for c in 1..4 {
                copy_rows(&lo.fy[c], lo.nx, &mut up.fy[c], up.nx, f, lo.ny, true, 3);
                copy_rows(&up.fy[c], up.nx, &mut lo.fy[c], lo.nx, f, lo.ny, false, 3);
            }
        }
    }

    /// Evaluates the right-hand side of the current state into each block's
    /// `k` (public for the manufactured-solution test and the benchmark).
    pub fn eval_rhs(&mut self) {
        self.stage(None);
    }

    /// The right-hand side into `k` and, with `rk`, that RK stage's update
    /// (the new state replaces q). Each phase runs both blocks in one
    /// parallel region: every region's fork and join costs the second
    /// thread a wake-up, which on the default grid was a tenth of a stage.
    fn stage(&mut self, rk: Option<rhs::RkStage>) {
        self.exchange_q();
        let gas = self.gas;
        self.blocks
            .par_iter_mut()
            .for_each(|b| rhs::primitives_and_fluxes(b, &gas));
        self.exchange_fy();
        let a = self.a;
        self.blocks.par_iter_mut().for_each(|b| {
            if rk.is_some_and(|rk| rk.stage == 0) {
                // q0 and qn as full copies of q: their ghost rows become
                // q's when they are swapped in (filter, next stage).
                let own = G * b.nx..(G + b.ny) * b.nx;
                for c in 0..4 {
                    let q = &b.q[c];
                    for d in [&mut b.q0[c], &mut b.qn[c]] {
                        d[..own.start].copy_from_slice(&q[..own.start]);
                        d[own.end..].copy_from_slice(&q[own.end..]);
                    }
                }
            }
            rhs::divergence(b, a, &gas, rk);
            if rk.is_some() {
                std::mem::swap(&mut b.q, &mut b.qn);
            }
        });
    }

    /// One full RK4 step, then the filter; checks for blow-up every
    /// `output.check_every` steps.
    pub fn step(&mut self) -> Result<(), SolverError> {
        let dt = self.dt;
        for stage in 0..4 {
            let (w_acc, w_q) = match stage {
                0 => (1.0 / 6.0, 0.5 * dt),
                1 => (1.0 / 3.0, 0.5 * dt),
                2 => (1.0 / 3.0, dt),
                _ => (1.0 / 6.0, dt),
            };
            self.stage(Some(rhs::RkStage {
                stage,
                w_acc,
                w_q,
                dt,
            }));
        }
        let eps = self.case.numerics.filter;
        if eps > 0.0 {
            self.exchange_q();
            let gas = self.gas;
            self.blocks.par_iter_mut().for_each(|b| {
                filter_block(b, eps);
                bc::walls_state(b, &gas);
            });
        }
        self.exchange_q();
        self.time += dt;
        self.step += 1;
        if self
            .step
            .is_multiple_of(self.case.output.check_every as u64)
        {
            self.check()?;
        }
        Ok(())
    }

    /// NaN / Inf / non-positive density or pressure anywhere owned.
    pub fn check(&self) -> Result<(), SolverError> {
        let gm1 = self.gas.gamma - 1.0;
        for b in &self.blocks {
            for j in 0..b.owned_rows() {
                for i in 0..b.nx {
                    let k = b.idx(i, j as isize);
                    let r = b.q[0][k];
                    let (ru, rv, re) = (b.q[1][k], b.q[2][k], b.q[3][k]);
                    let p = gm1 * (re - 0.5 * (ru * ru + rv * rv) / r);
                    let bad = |variable: &'static str, value: f64| SolverError::Blowup {
                        time: self.time,
                        step: self.step,
                        block: b.name,
                        i,
                        j,
                        x: b.x[i],
                        y: b.y[j],
                        variable,
                        value,
                    };
                    if !r.is_finite() || r <= 0.0 {
                        return Err(bad("density", r));
                    }
                    if !ru.is_finite() {
                        return Err(bad("x-momentum", ru));
                    }
                    if !rv.is_finite() {
                        return Err(bad("y-momentum", rv));
                    }
                    if !p.is_finite() || p <= 0.0 {
                        return Err(bad("pressure", p));
                    }
                }
            }
        }
        Ok(())
    }

    /// Pressure at each probe (the sensor first), bilinear in the grid.
    pub fn probe_values(&self) -> Vec<f64> {
        let gm1 = self.gas.gamma - 1.0;
        self.probes
            .iter()
            .map(|pl| {
                let b = &self.blocks[pl.block];
                let p = |i: usize, j: usize| {
                    let k = b.idx(i, j as isize);
                    let (r, ru, rv, re) = (b.q[0][k], b.q[1][k], b.q[2][k], b.q[3][k]);
                    gm1 * (re - 0.5 * (ru * ru + rv * rv) / r)
                };
                let (i, j, wx, wy) = (pl.i, pl.j, pl.wx, pl.wy);
                (1.0 - wy) * ((1.0 - wx) * p(i, j) + wx * p(i + 1, j))
                    + wy * ((1.0 - wx) * p(i, j + 1) + wx * p(i + 1, j + 1))
            })
            .collect()
    }

    pub fn probe_names(&self) -> Vec<String> {
        self.names.clone()
    }

    /// Sum over all blocks of H-weighted (quadrature) integrals of the four
    /// conserved variables (tests: conservation).
    pub fn totals(&self) -> [f64; 4] {
        let mut t = [0.0; 4];
        for b in &self.blocks {
            let lo = if b.bot.is_some() {
                End::Ghost
            } else {
                End::Boundary
            };
            let hi = if b.top.is_some() {
                End::Ghost
            } else {
                End::Boundary
            };
            for j in 0..b.owned_rows() {
                let wy = ops::norm_weight(j, b.ny, lo, hi) / b.inv_yeta_b[j];
                for i in 0..b.nx {
                    let w =
                        wy * ops::norm_weight(i, b.nx, End::Boundary, End::Boundary) / b.inv_xxi[i];
                    let k = b.idx(i, j as isize);
                    for (c, tc) in t.iter_mut().enumerate() {
                        *tc += w * b.q[c][k];
                    }
                }
            }
        }
        t
    }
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

fn pair(blocks: &mut [Block], lower: usize, upper: usize) -> (&mut Block, &mut Block) {
    if lower < upper {
        let (a, b) = blocks.split_at_mut(upper);
        (&mut a[lower], &mut b[0])
    } else {
        let (a, b) = blocks.split_at_mut(lower);
        (&mut b[0], &mut a[upper])
    }
}

/// Copies interface rows. `to_upper`: lower rows ny_l-1-m -> upper rows -m
/// (m = 1..=depth); else upper rows m -> lower rows ny_l-1+m (m = 0..depth).
#[allow(clippy::too_many_arguments)]
fn copy_rows(
    src: &[f64],
    snx: usize,
    dst: &mut [f64],
    dnx: usize,
    f: Iface,
    ny_l: usize,
    to_upper: bool,
    depth: usize,
) {
    if to_upper {
        for m in 1..=depth {
            let sr = (G + ny_l - 1 - m) * snx;
            let dr = (G - m) * dnx + f.col0;
            dst[dr..dr + f.ncols].copy_from_slice(&src[sr..sr + f.ncols]);
        }
    } else {
        for m in 0..depth {
            let sr = (G + m) * snx + f.col0;
            let dr = (G + ny_l - 1 + m) * dnx;
            dst[dr..dr + f.ncols].copy_from_slice(&src[sr..sr + f.ncols]);
        }
    }
}

/// Rows `own` of a field in parallel tasks of `rhs::ROWS` rows.
fn row_tasks(
    f: &mut Field,
    own: std::ops::Range<usize>,
    nx: usize,
) -> rayon::slice::ChunksMut<'_, f64> {
    f[own].par_chunks_mut(rhs::ROWS * nx)
}

/// The filter of `ops` in x and y (from the same state) of the owned rows
/// of q, into q0 (then swapped into q). One pass over rows does all four
/// variables; rows and columns away from physical ends take the plain
/// 9-point stencil (vectorized), the others `ops::filter_at`.
fn filter_block(b: &mut Block, eps: f64) {
    let (nx, ny) = (b.nx, b.ny);
    let (bot, top) = (b.bot, b.top);
    let own = G * nx..(G + ny) * nx;
    let [o0, o1, o2, o3] = &mut b.q0;
    let q = &b.q;
    let tasks = |f| row_tasks(f, own.clone(), nx);
    tasks(o0)
        .zip(tasks(o1))
        .zip(tasks(o2))
        .zip(tasks(o3))
        .enumerate()
        .for_each(|(task, (((o0, o1), o2), o3))| {
            filter_task(q, [o0, o1, o2, o3], task, nx, ny, bot, top, eps)
        });
    // q0 now holds the filtered owned rows and (from stage 0) q's ghost
    // rows; it becomes the state and q the next step's scratch.
    std::mem::swap(&mut b.q, &mut b.q0);
}

ops::avx2_dispatch! {
    /// The filter of one task's rows (`rhs::ROWS` from row task * ROWS)
    /// of the four components of q into `outs`.
    #[allow(clippy::too_many_arguments)]
    fn filter_task = filter_task_imp(
        q: &[Field; 4],
        outs: [&mut [f64]; 4],
        task: usize,
        nx: usize,
        ny: usize,
        bot: ops::Cols,
        top: ops::Cols,
        eps: f64,
    )
}

#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn filter_task_imp(
    q: &[Field; 4],
    mut outs: [&mut [f64]; 4],
    task: usize,
    nx: usize,
    ny: usize,
    bot: ops::Cols,
    top: ops::Cols,
    eps: f64,
) {
    let in_range = |r: ops::Cols, i: usize| r.is_some_and(|(a, c)| i >= a && i < c);
    const C8: [f64; 9] = [1.0, -8.0, 28.0, -56.0, 70.0, -56.0, 28.0, -8.0, 1.0];
    let s8 = -eps / 256.0;
    {
        {
            for jl in 0..outs[0].len() / nx {
                let j = task * rhs::ROWS + jl;
                let row = |r: isize| (r + G as isize) as usize * nx;
                let rj = row(j as isize);
                // Rows far from both ends in y for every column.
                let y_plain = j >= 6 && j + 7 <= ny;
                for (c, out) in outs.iter_mut().enumerate() {
                    let q = &q[c];
                    let o = &mut out[jl * nx..(jl + 1) * nx];
                    let qr = &q[rj..rj + nx];
                    for i in (0..6).chain(nx - 6..nx) {
                        o[i] = qr[i]
                            + ops::filter_at(
                                |m| qr[m as usize],
                                i,
                                nx,
                                End::Boundary,
                                End::Boundary,
                                eps,
                            );
                    }
                    {
                        let m = nx - 12;
                        let w: [&[f64]; 9] = std::array::from_fn(|t| &qr[2 + t..2 + t + m]);
                        let (oi, qi) = (&mut o[6..6 + m], &qr[6..6 + m]);
                        for i in 0..m {
                            let mut s = 0.0;
                            for (t, ct) in C8.iter().enumerate() {
                                s += ct * w[t][i];
                            }
                            oi[i] = qi[i] + s8 * s;
                        }
                    }
                    let j_i = j as isize;
                    if y_plain {
                        let w: [&[f64]; 9] = std::array::from_fn(|t| {
                            let r = row(j_i + t as isize - 4);
                            &q[r..r + nx]
                        });
                        for i in 0..nx {
                            let mut s = 0.0;
                            for (t, ct) in C8.iter().enumerate() {
                                s += ct * w[t][i];
                            }
                            o[i] += s8 * s;
                        }
                        continue;
                    }
                    for i in 0..nx {
                        let lo = if in_range(bot, i) {
                            End::Ghost
                        } else {
                            End::Boundary
                        };
                        let hi = if in_range(top, i) {
                            End::Ghost
                        } else {
                            End::Boundary
                        };
                        if (lo == End::Ghost || j >= 6) && (hi == End::Ghost || j + 7 <= ny) {
                            let mut s = 0.0;
                            for (t, ct) in C8.iter().enumerate() {
                                s += ct * q[row(j_i + t as isize - 4) + i];
                            }
                            o[i] += s8 * s;
                        } else {
                            o[i] += ops::filter_at(|m| q[row(m) + i], j, ny, lo, hi, eps);
                        }
                    }
                }
            }
        }
    }
}

impl cavity_control::plant::Plant for Solver {
    fn n_inputs(&self) -> usize {
        1
    }
    fn n_outputs(&self) -> usize {
        self.probes.len()
    }
    fn sample_dt(&self) -> f64 {
        self.dt * self.steps_per_sample as f64
    }
    fn time(&self) -> f64 {
        self.time
    }
    fn measure(&self) -> Vec<f64> {
        self.probe_values()
    }
    fn advance(&mut self, u: &[f64]) -> cavity_control::error::Result<()> {
        for _ in 0..self.steps_per_sample {
            cavity_control::plant::Plant::step(self, u)?;
        }
        Ok(())
    }
    fn steps_per_sample(&self) -> u64 {
        self.steps_per_sample as u64
    }
    fn hold(&mut self, u: &[f64]) {
        self.set_actuation(u.first().copied().unwrap_or(0.0));
    }
    fn step(&mut self, u: &[f64]) -> cavity_control::error::Result<()> {
        cavity_control::plant::Plant::hold(self, u);
        Solver::step(self).map_err(|e| cavity_control::ControlError::Plant(e.to_string()))
    }
}

/// One benchmark measurement (see `bench`).
#[derive(Debug, Clone, Copy)]
pub struct BenchResult {
    /// Grid points (each shared point counted once).
    pub points: usize,
    /// Steps timed (4 RK stages each).
    pub steps: usize,
    pub ns_per_point_stage: f64,
}

/// Nanoseconds per grid point per RK stage of full steps (RHS, boundaries,
/// exchange, update and the once-per-step filter) on `threads` threads:
/// one warm-up step, then whole steps until at least `min_seconds` have
/// passed (at least `min_steps`).
pub fn bench(
    case: &Case,
    threads: usize,
    min_steps: usize,
    min_seconds: f64,
) -> Result<BenchResult, SolverError> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build()
        .expect("thread pool");
    pool.install(|| {
        let mut s = Solver::new(case)?;
        s.step()?;
        let t0 = std::time::Instant::now();
        let mut steps = 0;
        while steps < min_steps.max(1) || t0.elapsed().as_secs_f64() < min_seconds {
            s.step()?;
            steps += 1;
        }
        let ns = t0.elapsed().as_nanos() as f64;
        Ok(BenchResult {
            points: s.points(),
            steps,
            ns_per_point_stage: ns / (steps as f64 * 4.0 * s.points() as f64),
        })
    })
}

/// `bench` timing `stages` stages (rounded up to whole steps).
pub fn bench_rhs(case: &Case, threads: usize, stages: usize) -> Result<f64, SolverError> {
    Ok(bench(case, threads, stages.div_ceil(4).max(1), 0.0)?.ns_per_point_stage)
}
