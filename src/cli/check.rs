//! `cavity check CASE.toml`: validate a case and print what follows from it.

use anyhow::{Result, anyhow};
use cavity::workflow::case::{CaseFile, CaseKind, load};
use cavity_solver::blasius::{WallThermal, compressible_blasius};
use cavity_solver::case::{Case, Kind, Wall};
use cavity_solver::rijke::RijkeCase;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Case file (TOML).
    pub case: PathBuf,
    /// Override a case key, e.g. `--set flow.mach=0.5` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Print one JSON object on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
}

use cavity_solver::solver::DOUBLES_PER_POINT;
/// Ghost rows on each side of a block (the solver's 8th-order filter stencil).
const GHOST: usize = 4;

pub fn run(args: Args) -> Result<()> {
    let cf = load(&args.case, &args.set)?;
    let case = match &cf.case {
        CaseKind::Rijke(case) => return check_rijke(&args, &cf, case),
        CaseKind::Cavity(case) => case,
    };
    let facts = cavity_facts(&args, &cf, case)?;
    if args.json {
        print_cavity_json(&args, case, &facts)?;
    } else {
        print_cavity_table(&args, case, &facts);
    }
    if facts.plate_at_inflow <= 0.0 {
        anyhow::bail!(
            "{}: geometry.x_in = {}: expected an inflow plane downstream of the Blasius virtual \
             leading edge at x = {:.4} (theta grows from zero there)",
            args.case.display(),
            case.geometry.x_in,
            -facts.x_le
        );
    }
    Ok(())
}

/// What `check` reports of a cavity case beyond its derived quantities.
struct CavityFacts {
    d: cavity_solver::derived::Derived,
    /// Points of the upper block along x.
    nx: usize,
    /// The cavity block (nx, ny), if the geometry has one.
    cavity_block: Option<(usize, usize)>,
    /// Distance of the Blasius virtual leading edge upstream of x = 0.
    x_le: f64,
    plate_at_inflow: f64,
    samples: u64,
    memory_mib: f64,
}

/// The cavity case checked as `cavity run` and `cavity reproduce` would
/// check it, and what follows from it.
fn cavity_facts(args: &Args, cf: &CaseFile, case: &Case) -> Result<CavityFacts> {
    let d = case.derived()?;
    // `[reproduce]` as `cavity reproduce` types and checks it.
    if let Some(t) = &case.reproduce {
        cavity::workflow::chains::cavity::Settings::from_table(
            Some(toml::Value::Table(t.clone())),
            &args.case.display().to_string(),
        )?;
    }
    // The loop as `cavity run` builds it: controller files are opened and
    // their sampling interval and sizes checked against the case (the
    // sensor is output 0, the case's probes follow).
    case.control
        .build_loop(case.time.sample_dt, 1, 1 + case.probes.len(), 1, &cf.dir)
        .map_err(|e| anyhow::anyhow!("{}: {e}", args.case.display()))?;
    let g = &case.geometry;
    let gr = &case.grid;
    let nx = gr.nx_upstream + gr.nx_cavity + gr.nx_downstream;
    let cavity_block = (case.geometry.kind == Kind::Cavity).then_some((gr.nx_cavity, gr.ny_cavity));
    // Where the inflow profile's virtual leading edge lies: the Blasius layer
    // grows to theta at x = 0, so it starts at x = -x_le.
    let wall = match case.flow.wall {
        Wall::Adiabatic => WallThermal::Adiabatic,
        Wall::Isothermal | Wall::Slip => WallThermal::Isothermal {
            t_wall_over_t_edge: 1.0,
        },
    };
    let bl = compressible_blasius(
        case.flow.mach,
        case.flow.gamma,
        case.flow.prandtl,
        case.flow.viscosity_exponent,
        wall,
    )?;
    // Lengths are in D and U = M, so U/nu_inf per unit length is Re_D.
    let x_le = bl.x_for_theta(d.theta, d.re_d);
    let plate_at_inflow = x_le + g.x_in;
    let stored =
        nx * (gr.ny_upper + 2 * GHOST) + cavity_block.map_or(0, |(cx, cy)| cx * (cy + 2 * GHOST));
    let memory_mib = (stored * DOUBLES_PER_POINT * 8) as f64 / (1024.0 * 1024.0);
    let samples = (case.time.t_end / case.time.sample_dt).round() as u64 + 1;
    Ok(CavityFacts {
        d,
        nx,
        cavity_block,
        x_le,
        plate_at_inflow,
        samples,
        memory_mib,
    })
}

/// `cavity check --json` on a cavity case.
#[derive(serde::Serialize)]
struct CavityJson<'a> {
    case: String,
    derived: &'a cavity_solver::derived::Derived,
    grid: GridJson,
    leading_edge_distance: f64,
    memory_estimate_mib: f64,
    plate_length_at_inflow: f64,
    samples: u64,
}

/// The blocks' points: the upper block's (nx, ny) and the cavity's, if any.
#[derive(serde::Serialize)]
struct GridJson {
    cavity: Option<(usize, usize)>,
    upper: [usize; 2],
}

fn print_cavity_json(args: &Args, case: &Case, f: &CavityFacts) -> Result<()> {
    let v = crate::cli::report_json(&CavityJson {
        case: args.case.display().to_string(),
        derived: &f.d,
        grid: GridJson {
            cavity: f.cavity_block,
            upper: [f.nx, case.grid.ny_upper],
        },
        leading_edge_distance: f.x_le,
        memory_estimate_mib: f.memory_mib,
        plate_length_at_inflow: f.plate_at_inflow,
        samples: f.samples,
    })?;
    println!("{}", serde_json::to_string_pretty(&v)?);
    Ok(())
}

fn print_cavity_table(args: &Args, case: &Case, f: &CavityFacts) {
    let (g, gr, d) = (&case.geometry, &case.grid, &f.d);
    let (nx, x_le, plate_at_inflow, samples) = (f.nx, f.x_le, f.plate_at_inflow, f.samples);
    let line = |k: &str, v: String| println!("  {k:<34} {v}");
    println!("{}: valid case", args.case.display());
    line("kind", format!("{:?}", case.geometry.kind));
    line(
        "M, L/D, Re_theta, L/theta",
        format!(
            "{}, {}, {}, {}",
            case.flow.mach, g.l_over_d, case.flow.re_theta, case.flow.l_over_theta
        ),
    );
    line("Re_D = U D / nu", format!("{:.2}", d.re_d));
    line("a D / nu", format!("{:.2}", d.re_a));
    line("theta at the leading edge (D)", format!("{:.6}", d.theta));
    line("x of the inflow plane (D)", format!("{}", d.x_in));
    line(
        "Blasius origin upstream of x=0 (D)",
        format!("{x_le:.4} (plate length at the inflow plane {plate_at_inflow:.4})"),
    );
    line(
        "upper block (nx x ny)",
        format!(
            "{nx} x {} over x in [{}, {}], y in [0, {}]",
            gr.ny_upper, g.x_in, g.x_out, g.y_top
        ),
    );
    if let Some((cx, cy)) = f.cavity_block {
        line(
            "cavity block (nx x ny)",
            format!("{cx} x {cy} over x in [0, {}], y in [-1, 0]", g.l_over_d),
        );
    }
    line("grid points", format!("{}", d.points));
    line(
        "smallest dx, dy (D)",
        format!("{:.3e}, {:.3e}", d.dx_min, d.dy_min),
    );
    line(
        "points per theta (wall-normal)",
        format!("{:.2}", d.points_per_theta),
    );
    line(
        "dt (D/a), stable limit",
        format!("{:.4e}, {:.4e}", d.dt, d.dt_stable),
    );
    line(
        "control sample interval (D/a)",
        format!("{}", case.time.sample_dt),
    );
    line(
        "steps per control sample",
        format!("{}", d.steps_per_sample),
    );
    line(
        "t_end (D/a), steps, samples",
        format!("{}, {}, {samples}", case.time.t_end, d.steps_total),
    );
    line("memory estimate (MiB)", format!("{:.1}", f.memory_mib));
    if plate_at_inflow <= 0.0 {
        println!(
            "  warning: the inflow plane x_in = {} lies upstream of the Blasius virtual leading \
             edge (x = {:.4}); move it downstream or the inflow profile is undefined",
            g.x_in, -x_le
        );
    }
}

/// `cavity check --json` on a Rijke-tube case.
#[derive(serde::Serialize)]
struct RijkeJson {
    case: String,
    derived: RijkeDerived,
    plant: &'static str,
}

#[derive(serde::Serialize)]
struct RijkeDerived {
    closed_loop: bool,
    /// The strongest growth first.
    modes: Vec<ModeJson>,
    sample_dt_s: f64,
    samples: usize,
}

/// A linear mode of the tube.
#[derive(serde::Serialize)]
struct ModeJson {
    freq_hz: f64,
    growth_per_s: f64,
}

/// A Rijke-tube case: the case and its `[control]` loop as `cavity run`
/// builds them (controller files opened and checked against the tube).
fn check_rijke(args: &Args, cf: &CaseFile, case: &RijkeCase) -> Result<()> {
    use cavity_control::plant::Plant;
    let plant = cavity_solver::rijke::RijkePlant::new(case)
        .map_err(|e| anyhow!("{}: the tube model cannot be built: {e}", cf.origin))?;
    let samples = case.n_samples() + 1;
    let lp = case
        .control
        .build_loop(plant.sample_dt(), 1, 1, samples, &cf.dir)
        .map_err(|e| anyhow!("{}: {e}", cf.origin))?;
    lp.check(&plant)
        .map_err(|e| anyhow!("{}: [control]: {e}", cf.origin))?;
    let mut modes = cavity_solver::rijke::linear_modes(plant.modal())
        .map_err(|e| anyhow!("{}: the tube's linear modes: {e}", cf.origin))?;
    // The strongest growth first: the modes that make the tube sing.
    modes.sort_by(|a, b| b.s.re.total_cmp(&a.s.re));
    if args.json {
        let v = crate::cli::report_json(&RijkeJson {
            case: args.case.display().to_string(),
            derived: RijkeDerived {
                closed_loop: !case.control.is_empty(),
                modes: modes
                    .iter()
                    .map(|m| ModeJson {
                        freq_hz: m.frequency_hz(),
                        growth_per_s: m.s.re,
                    })
                    .collect(),
                sample_dt_s: plant.sample_dt(),
                samples,
            },
            plant: "rijke",
        })?;
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        let line = |k: &str, v: String| println!("  {k:<34} {v}");
        println!("{}: valid case", args.case.display());
        line("plant", "Rijke tube (SI units, lengths in mm)".into());
        line(
            "length, flame, mic, speaker (mm)",
            format!(
                "{}, {}, {}, {}",
                case.length_mm, case.flame_mm, case.mic_mm, case.speaker_mm
            ),
        );
        line(
            "sample rate (Hz), substeps",
            format!("{}, {}", case.sample_rate_hz(), case.substeps),
        );
        line(
            "t_end (s), samples",
            format!("{}, {samples}", case.time.t_end),
        );
        line(
            "control loop",
            if case.control.is_empty() {
                "none (open loop)".into()
            } else {
                "[control]".into()
            },
        );
        for m in modes.iter().take(3) {
            line(
                "linear mode f (Hz), growth (1/s)",
                format!("{:.2}, {:.2}", m.frequency_hz(), m.s.re),
            );
        }
    }
    Ok(())
}
