//! `cavity design MODEL.h5 --qu Q --noise-var V [--process-var W]
//! [--actuator WN,ZETA,K] [--out CTRL.h5] [--json] [--png FILE]`:
//! the LQG regulator of Section 3.2 on an identified model;
//! `cavity design MODEL.h5 --method loop-shaping [--weight W]
//! [--gamma-factor F] [--models M2.h5,M3.h5] [--force] ...`: the
//! H-infinity loop-shaping regulator, with the nu-gap to further models.

use anyhow::{Context, Result, bail};
use cavity::workflow::pipelines::design as pdesign;
use cavity_control::StateSpace;
use cavity_control::controller_io::{self, ControllerFile};
use cavity_control::lqg::{Actuator, LqgOptions};
use cavity_control::model_io::ModelFile;
use std::path::{Path, PathBuf};

mod report;

#[derive(Clone, Copy, PartialEq, Eq, Debug, clap::ValueEnum)]
pub enum Method {
    /// The paper's LQG regulator (Section 3.2): needs --qu and --noise-var.
    Lqg,
    /// Glover-McFarlane H-infinity loop shaping (normalized coprime factors).
    LoopShaping,
}

#[derive(clap::Args)]
pub struct Args {
    /// Model HDF5 file written by `cavity identify`.
    pub model: PathBuf,
    /// The design method.
    #[arg(long, value_enum, default_value_t = Method::Lqg)]
    pub method: Method,
    /// LQG: control weight qu (scalar, Qu = qu I).
    #[arg(long)]
    pub qu: Option<f64>,
    /// LQG: measurement noise variance.
    #[arg(long)]
    pub noise_var: Option<f64>,
    /// LQG: process noise variance at the plant input [default: 1].
    #[arg(long)]
    pub process_var: Option<f64>,
    /// LQG: one state weight per output, Qx = C^T diag(W) C (default: all
    /// 1, the paper's Qx = C^T C).
    #[arg(long, value_delimiter = ',', value_name = "W")]
    pub qx_output: Vec<f64>,
    /// Actuator L(s) = K wn^2 / (s^2 + 2 zeta wn s + wn^2) in series: WN,ZETA,K.
    #[arg(long)]
    pub actuator: Option<String>,
    /// Loop shaping: the weight W1 before the plant, as
    /// "gain=K; zeros=Z1,Z2; poles=P1,P2" (continuous roots in rad per time
    /// unit of the model's dt, a+bi for a complex pair; bilinear map to
    /// discrete time) or an HDF5 model file (discrete, the model's dt)
    /// [default: 1].
    #[arg(long)]
    pub weight: Option<String>,
    /// Loop shaping: gamma = FACTOR * gamma_min (above 1).
    #[arg(long)]
    pub gamma_factor: Option<f64>,
    /// Loop shaping: further models (comma-separated HDF5 files, e.g. other
    /// Mach numbers); the nu-gap from each to the shaped design plant must
    /// stay below the achieved margin b.
    #[arg(long, value_delimiter = ',')]
    pub models: Vec<PathBuf>,
    /// Loop shaping: write the regulator even when a further model lies
    /// beyond the margin b.
    #[arg(long)]
    pub force: bool,
    /// The regulator's output limit: |uf| <= U_MAX (units of u), applied by
    /// `cavity run` and by the exported C and JSON regulators (stored as the
    /// controller file's attribute `u_max`; a case's `u_max` overrides it).
    #[arg(long, value_name = "U_MAX")]
    pub u_max: Option<f64>,
    /// Where to write the controller HDF5 file (default: `<MODEL stem>-ctrl.h5`
    /// in the current directory).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Bode magnitudes of C, P (with actuator) and the loop gain CP (Fig. 6).
    #[arg(long)]
    pub png: Option<PathBuf>,
    #[command(flatten)]
    pub memory: crate::cli::MemoryArg,
}

/// Records the output limit `--u-max` (checked in `run`) in the file.
fn limit(cf: &mut ControllerFile, u_max: Option<f64>) {
    if let Some(u) = u_max {
        cf.meta.u_max = Some(u);
    }
}

/// Parses "WN,ZETA,K" (natural frequency in rad per model time unit,
/// damping ratio, static gain).
pub fn parse_actuator(s: &str) -> Result<Actuator> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 3 {
        bail!(
            "--actuator '{s}': expected three comma-separated numbers WN,ZETA,K (e.g. 6.28,0.3,1)"
        );
    }
    let mut v = [0.0; 3];
    for (i, (p, name)) in parts.iter().zip(["WN", "ZETA", "K"]).enumerate() {
        v[i] = p
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .with_context(|| format!("--actuator '{s}': {name} = '{p}' is not a finite number"))?;
    }
    let [wn, zeta, k] = v;
    if wn <= 0.0 {
        bail!("--actuator '{s}': WN = {wn} must be positive");
    }
    if zeta < 0.0 {
        bail!("--actuator '{s}': ZETA = {zeta} must not be negative");
    }
    if k == 0.0 {
        bail!("--actuator '{s}': K must not be zero");
    }
    Ok(Actuator { wn, zeta, k })
}

pub fn run(args: Args) -> Result<()> {
    let only = |what: &str, given: bool, method: &str| -> Result<()> {
        if given {
            bail!("{what} applies to --method {method} only");
        }
        Ok(())
    };
    if let Some(u) = args.u_max
        && !controller_io::valid_u_max(u)
    {
        bail!(
            "--u-max {u}: {} (units of u)",
            controller_io::U_MAX_EXPECTED
        );
    }
    match args.method {
        Method::Lqg => {
            only("--weight", args.weight.is_some(), "loop-shaping")?;
            only(
                "--gamma-factor",
                args.gamma_factor.is_some(),
                "loop-shaping",
            )?;
            only("--models", !args.models.is_empty(), "loop-shaping")?;
            only("--force", args.force, "loop-shaping")?;
            run_lqg(args)
        }
        Method::LoopShaping => {
            only("--qu", args.qu.is_some(), "lqg")?;
            only("--noise-var", args.noise_var.is_some(), "lqg")?;
            only("--process-var", args.process_var.is_some(), "lqg")?;
            only("--qx-output", !args.qx_output.is_empty(), "lqg")?;
            run_loop_shaping(args)
        }
    }
}

fn out_path(args: &Args) -> Result<PathBuf> {
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| crate::cli::default_out(&args.model, "ctrl"));
    if out.is_dir() {
        bail!("--out {}: is a directory; give a file name", out.display());
    }
    Ok(out)
}

fn run_lqg(args: Args) -> Result<()> {
    let opt = lqg_options(&args)?;
    let out = &out_path(&args)?;
    let model = ModelFile::read(&args.model).context("cannot read the model")?;
    let (n, m, q) = (
        model.sys.n_states(),
        model.sys.n_inputs(),
        model.sys.n_outputs(),
    );
    cavity::workflow::budget::check_design(n, m, q, &args.memory.budget())?;
    let designed = pdesign::design(&model.sys, &opt, || {
        format!(
            "cannot design an LQG regulator for {}",
            args.model.display()
        )
    })?;
    if designed.radius >= 1.0 {
        // Cannot happen for an exact LQG design; guard against round-off.
        bail!(
            "the designed closed loop is unstable (spectral radius {})",
            designed.radius
        );
    }
    let lqg = &designed.lqg;
    if let Some(png) = &args.png {
        write_png(
            png,
            &lqg.plant,
            &lqg.controller,
            "LQG regulator C, plant P and loop gain CP",
        )?;
    }
    let mut cf = pdesign::controller_file(lqg, &opt, args.model.display().to_string(), &model);
    limit(&mut cf, args.u_max);
    if let Err(e) = cf.write(out) {
        if let Some(png) = &args.png {
            let _ = std::fs::remove_file(png);
        }
        return Err(e).context("cannot write the controller");
    }
    if args.json {
        print_lqg_json(&args, &opt, &designed, out)
    } else {
        print_lqg_table(&args, &opt, &designed, model.sys.n_states(), out);
        Ok(())
    }
}

/// The LQG weights of the options given (--qu and --noise-var required).
fn lqg_options(args: &Args) -> Result<LqgOptions> {
    let actuator = args.actuator.as_deref().map(parse_actuator).transpose()?;
    let need = |v: Option<f64>, flag: &str| {
        v.with_context(|| format!("{flag} is required with --method lqg (the default)"))
    };
    Ok(LqgOptions {
        qx_output: (!args.qx_output.is_empty()).then(|| args.qx_output.clone()),
        qu: need(args.qu, "--qu")?,
        noise_var: need(args.noise_var, "--noise-var")?,
        process_var: args.process_var.unwrap_or(1.0),
        actuator,
    })
}

fn print_lqg_json(args: &Args, opt: &LqgOptions, d: &pdesign::Designed, out: &Path) -> Result<()> {
    let report = crate::cli::report_json(&report::LqgJson::new(args, opt, d, out)?)?;
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}

/// The design as text; `model_states` are the identified model's (without
/// the actuator).
fn print_lqg_table(
    args: &Args,
    opt: &LqgOptions,
    d: &pdesign::Designed,
    model_states: usize,
    out: &Path,
) {
    let lqg = &d.lqg;
    println!(
        "LQG regulator: {} states (plant {}{}), dt = {}",
        lqg.controller.n_states(),
        model_states,
        if opt.actuator.is_some() {
            " + 2 actuator"
        } else {
            ""
        },
        cavity_control::sampling::round_sig(lqg.plant.dt, 9)
    );
    println!("closed-loop spectral radius {:.6} (stable)", d.radius);
    println!(
        "Riccati relative residuals: control {:.2e}, filter {:.2e}",
        lqg.control_residual, lqg.filter_residual
    );
    match &d.margins {
        Some(m) => print_lqg_margins(m),
        None => println!("margins: only computed for single-input single-output loops"),
    }
    for p in crate::cli::written(out, args.png.as_ref()) {
        println!("wrote {p}");
    }
}

fn print_lqg_margins(m: &cavity_control::margins::Margins) {
    println!(
        "gain margin {:.2} dB (gain may drop {:.2} dB and rise {:.2} dB)",
        m.gain_margin_db, m.lower_gain_margin_db, m.upper_gain_margin_db
    );
    let freqs = |v: &[f64]| {
        v.iter()
            .map(|f| format!("{f:.4e}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    // Frequencies in cycles per time unit of the model's dt (Hz
    // for a lab model in s; a_inf/D for the cavity).
    match m.phase_margin_hz {
        Some(f) => println!(
            "phase margin {:.2} deg at f = {f:.4e} (cycles per time unit of dt)",
            m.phase_margin_deg
        ),
        None => println!("phase margin {:.2} deg", m.phase_margin_deg),
    }
    println!(
        "gain crossovers (|L| = 1) at f = [{}]; phase crossovers (L real < 0) at f = [{}]",
        freqs(&m.gain_crossover_hz),
        freqs(&m.phase_crossover_hz)
    );
    if let Some(line) = disk_line(m) {
        println!("{line}");
    }
}

/// Bode magnitudes and phases of C, P (with actuator) and CP on a log grid
/// up to the Nyquist frequency, as in Fig. 6 of the paper.
fn write_png(
    path: &std::path::Path,
    plant: &StateSpace,
    controller: &StateSpace,
    title: &str,
) -> Result<()> {
    use cavity::plot::bode;
    use cavity::workflow::pipelines::response::bode_curves;
    let dt = plant.dt;
    let nyquist = 0.5 / dt;
    let n = 600;
    let freqs: Vec<f64> = (0..n)
        .map(|i| nyquist * 10f64.powf(-3.0 + 3.0 * i as f64 / (n - 1) as f64))
        .collect();
    let mut mags = Vec::new();
    let mut phases = Vec::new();
    for (label, g) in [
        "C (regulator)",
        "P (plant incl. actuator)",
        "CP (loop gain)",
    ]
    .into_iter()
    .zip(pdesign::loop_bode_data(plant, controller, &freqs)?)
    {
        let (mag, ph) = bode_curves(label, &freqs, &g);
        mags.push(mag);
        phases.push(ph);
    }
    bode(
        path,
        title,
        "frequency (cycles per unit time)",
        &mags,
        &phases,
    )
}

/// The weight of `--weight`: a model file (its A, B, C, D; the model's dt)
/// or the text form of `loop_shaping::parse_weight`.
fn read_weight(text: &str, dt: f64) -> Result<StateSpace> {
    let path = std::path::Path::new(text);
    if text.ends_with(".h5") || path.is_file() {
        let w = ModelFile::read(path).with_context(|| format!("--weight {text}"))?;
        return Ok(w.sys);
    }
    cavity_control::loop_shaping::parse_weight(text, dt).context("--weight")
}

/// Each further model (`--models`) as the design plant is: the actuator
/// in front.
fn further_models(args: &Args, actuator: Option<Actuator>) -> Result<Vec<(String, StateSpace)>> {
    let mut others = Vec::new();
    for p in &args.models {
        let m =
            ModelFile::read(p).with_context(|| format!("--models: cannot read {}", p.display()))?;
        let plant = match actuator {
            Some(a) => StateSpace::actuator(a.wn, a.zeta, a.k, m.sys.dt)?.series(&m.sys)?,
            None => m.sys,
        };
        others.push((p.display().to_string(), plant));
    }
    Ok(others)
}

/// Refuses a design whose further models lie beyond its margin b, unless
/// `--force`; gives the names of those beyond it.
fn check_beyond<'a>(args: &Args, r: &'a pdesign::Robust) -> Result<Vec<&'a str>> {
    let ls = &r.ls;
    let beyond: Vec<&str> = r
        .others
        .iter()
        .filter(|o| o.gap.value >= ls.b)
        .map(|o| o.name.as_str())
        .collect();
    if !beyond.is_empty() && !args.force {
        let list = r
            .others
            .iter()
            .map(|o| format!("{}: {:.3}", o.name, o.gap.value))
            .collect::<Vec<_>>()
            .join(", ");
        bail!(
            "the nu-gap from {} to the shaped design plant reaches {:.3}, not below the \
             achieved margin b = {:.3} (b_max = {:.3}); the regulator is not guaranteed to \
             stabilize {}. nu-gaps: {list}. Change the weight, or pass --force to write it anyway",
            if beyond.len() == 1 {
                "a further model"
            } else {
                "further models"
            },
            r.largest_gap(),
            ls.b,
            ls.b_max(),
            beyond.join(", ")
        );
    }
    Ok(beyond)
}

/// What a loop-shaping design reports, in JSON and as text.
struct LoopShapingReport<'a> {
    args: &'a Args,
    model: &'a ModelFile,
    r: &'a pdesign::Robust,
    weight_text: &'a str,
    gamma_factor: f64,
    actuator: Option<Actuator>,
    forced: bool,
    out: &'a Path,
}

impl LoopShapingReport<'_> {
    fn print(&self) {
        let (r, ls) = (self.r, &self.r.ls);
        println!(
            "loop-shaping regulator: {} states (plant {}{}, weight {}), dt = {}",
            ls.controller.n_states(),
            self.model.sys.n_states(),
            if self.actuator.is_some() {
                " + 2 actuator"
            } else {
                ""
            },
            ls.weight.n_states(),
            cavity_control::sampling::round_sig(ls.plant.dt, 9)
        );
        println!(
            "gamma_min {:.4} (b_max {:.4}), gamma {:.4} = {} gamma_min; achieved b = {:.4} \
             on the shaped plant, {:.4} on the plant itself",
            ls.gamma_min,
            ls.b_max(),
            ls.gamma,
            self.gamma_factor,
            ls.b,
            ls.b_unshaped
        );
        println!("closed-loop spectral radius {:.6} (stable)", r.radius);
        if let Some(m) = r.margins.as_ref() {
            println!(
                "gain margin {:.2} dB (gain may drop {:.2} dB and rise {:.2} dB), phase margin {:.2} deg{}",
                m.gain_margin_db,
                m.lower_gain_margin_db,
                m.upper_gain_margin_db,
                m.phase_margin_deg,
                m.phase_margin_hz
                    .map(|f| format!(" at f = {f:.4e} (cycles per time unit of dt)"))
                    .unwrap_or_default()
            );
            if let Some(line) = disk_line(m) {
                println!("{line}");
            }
        }
        for o in &r.others {
            let (n, g, rho) = (&o.name, &o.gap, o.radius);
            println!(
                "nu-gap to {n}: {:.4} (winding condition {}; largest chordal distance {:.4} at f = {:.4e}; unstable poles {} and {}){}; \
                 closed loop with it: spectral radius {rho:.6} ({})",
                g.value,
                g.winding(),
                g.max_chordal,
                g.at_hz,
                g.unstable_poles_p1,
                g.unstable_poles_p2,
                if g.value < ls.b {
                    ": stabilized for certain"
                } else {
                    ": beyond b, not guaranteed (--force)"
                },
                if rho < 1.0 { "stable" } else { "unstable" }
            );
        }
        for p in crate::cli::written(self.out, self.args.png.as_ref()) {
            println!("wrote {p}");
        }
    }
}

fn run_loop_shaping(args: Args) -> Result<()> {
    use cavity_control::loop_shaping::LoopShapingOptions;
    let actuator = args.actuator.as_deref().map(parse_actuator).transpose()?;
    let out = &out_path(&args)?;
    let model = ModelFile::read(&args.model).context("cannot read the model")?;
    let sys = &model.sys;
    let (n, m, q) = (sys.n_states(), sys.n_inputs(), sys.n_outputs());
    cavity::workflow::budget::check_design(n, m, q, &args.memory.budget())?;
    let weight_text = args.weight.clone().unwrap_or_else(|| "1".into());
    let gamma_factor = args.gamma_factor.unwrap_or(1.1);
    let opt = LoopShapingOptions {
        weight: Some(read_weight(&weight_text, model.sys.dt)?),
        gamma_factor,
        actuator,
    };
    let others = further_models(&args, actuator)?;
    let r = pdesign::loop_shaping(&model.sys, &opt, &others).with_context(|| {
        format!(
            "cannot design a loop-shaping regulator for {}",
            args.model.display()
        )
    })?;
    if r.radius >= 1.0 {
        bail!(
            "the designed closed loop is unstable (spectral radius {})",
            r.radius
        );
    }
    let beyond = check_beyond(&args, &r)?;
    let ls = &r.ls;
    if let Some(png) = &args.png {
        write_png(
            png,
            &ls.plant,
            &ls.controller,
            "loop-shaping regulator C, plant P and loop gain CP",
        )?;
    }
    let mut cf = pdesign::robust_controller_file(
        ls,
        &opt,
        &weight_text,
        args.model.display().to_string(),
        &model,
    );
    limit(&mut cf, args.u_max);
    if let Err(e) = cf.write(out) {
        if let Some(png) = &args.png {
            let _ = std::fs::remove_file(png);
        }
        return Err(e).context("cannot write the controller");
    }
    let report = LoopShapingReport {
        args: &args,
        model: &model,
        r: &r,
        weight_text: &weight_text,
        gamma_factor,
        actuator,
        forced: args.force && !beyond.is_empty(),
        out,
    };
    if args.json {
        let v = crate::cli::report_json(&report.json()?)?;
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        report.print();
    }
    Ok(())
}

/// The disk margin's line in the text output: the gain and phase changes
/// the loop tolerates together, beside the classic margins (one at a time).
fn disk_line(m: &cavity_control::margins::Margins) -> Option<String> {
    m.disk.as_ref().map(|d| {
        format!(
            "disk margin alpha = {:.3} (balanced): gain {:+.2} / {:+.2} dB and phase +-{:.2} deg \
             together, critical f = {:.4e} (cycles per time unit of dt)",
            d.alpha, d.lower_gain_db, d.upper_gain_db, d.phase_deg, d.critical_hz
        )
    })
}
