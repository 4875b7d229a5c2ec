//! `cavity design MODEL.h5 --qu Q --noise-var V [--process-var W]
//! [--actuator WN,ZETA,K] [--out CTRL.h5] [--json] [--png FILE]`:
//! the LQG regulator of Section 3.2 on an identified model.

use anyhow::{Context, Result, bail};
use cavity::workflow::pipelines::design::{self as pdesign, finite};
use cavity_control::lqg::{self, Actuator, LqgOptions};
use cavity_control::model_io::ModelFile;
use serde_json::json;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Model HDF5 file written by `cavity identify`.
    pub model: PathBuf,
    /// Control weight qu (scalar, Qu = qu I).
    #[arg(long)]
    pub qu: f64,
    /// Measurement noise variance.
    #[arg(long)]
    pub noise_var: f64,
    /// Process noise variance at the plant input.
    #[arg(long, default_value_t = 1.0)]
    pub process_var: f64,
    /// Actuator L(s) = K wn^2 / (s^2 + 2 zeta wn s + wn^2) in series: WN,ZETA,K.
    #[arg(long)]
    pub actuator: Option<String>,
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
    let actuator = args.actuator.as_deref().map(parse_actuator).transpose()?;
    let opt = LqgOptions {
        qu: args.qu,
        noise_var: args.noise_var,
        process_var: args.process_var,
        actuator,
    };
    let out = &args
        .out
        .clone()
        .unwrap_or_else(|| crate::cli::default_out(&args.model, "ctrl"));
    if out.is_dir() {
        bail!("--out {}: is a directory; give a file name", out.display());
    }
    let model = ModelFile::read(&args.model).context("cannot read the model")?;
    let designed = pdesign::design(&model.sys, &opt, || {
        format!(
            "cannot design an LQG regulator for {}",
            args.model.display()
        )
    })?;
    let (lqg, poles, radius, m) = (
        &designed.lqg,
        &designed.closed_loop_poles,
        designed.radius,
        designed.margins.as_ref(),
    );
    if radius >= 1.0 {
        // Cannot happen for an exact LQG design; guard against round-off.
        bail!("the designed closed loop is unstable (spectral radius {radius})");
    }
    let residual = lqg.control_residual.max(lqg.filter_residual);

    if let Some(png) = &args.png {
        write_png(png, lqg)?;
    }
    {
        let cf = pdesign::controller_file(lqg, &opt, args.model.display().to_string(), &model);
        if let Err(e) = cf.write(out) {
            if let Some(png) = &args.png {
                let _ = std::fs::remove_file(png);
            }
            return Err(e).context("cannot write the controller");
        }
    }

    if args.json {
        let pm = m;
        let obj = json!({
            "model": args.model.display().to_string(),
            "dt": lqg.plant.dt,
            "plant_states": lqg.plant.n_states(),
            "controller_states": lqg.controller.n_states(),
            "qu": opt.qu,
            "noise_var": opt.noise_var,
            "process_var": opt.process_var,
            "actuator": actuator.map(|a| json!({"wn": a.wn, "zeta": a.zeta, "k": a.k})),
            "closed_loop_poles": poles.iter().map(|p| [p.re, p.im]).collect::<Vec<_>>(),
            "closed_loop_spectral_radius": radius,
            "closed_loop_stable": radius < 1.0,
            "open_loop_unstable_poles": lqg.plant.poles()?.iter().filter(|p| p.norm() > 1.0).count(),
            "gain_margin_db": pm.map(|m| finite(m.gain_margin_db)),
            "upper_gain_margin_db": pm.map(|m| finite(m.upper_gain_margin_db)),
            "lower_gain_margin_db": pm.map(|m| finite(m.lower_gain_margin_db)),
            "phase_margin_deg": pm.map(|m| finite(m.phase_margin_deg)),
            "phase_margin_freq": pm.and_then(|m| m.phase_margin_hz),
            "gain_crossover_freqs": pm.map(|m| m.gain_crossover_hz.clone()),
            "phase_crossover_freqs": pm.map(|m| m.phase_crossover_hz.clone()),
            "riccati_residual": residual,
            "control_riccati_residual": lqg.control_residual,
            "filter_riccati_residual": lqg.filter_residual,
            "out": out.display().to_string(),
            "wrote": crate::cli::written(out, args.png.as_ref()),
        });
        println!("{}", serde_json::to_string_pretty(&obj)?);
    } else {
        println!(
            "LQG regulator: {} states (plant {}{}), dt = {}",
            lqg.controller.n_states(),
            model.sys.n_states(),
            if actuator.is_some() {
                " + 2 actuator"
            } else {
                ""
            },
            lqg.plant.dt
        );
        println!("closed-loop spectral radius {radius:.6} (stable)");
        println!(
            "Riccati relative residuals: control {:.2e}, filter {:.2e}",
            lqg.control_residual, lqg.filter_residual
        );
        match m {
            Some(m) => {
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
            }
            None => println!("margins: only computed for single-input single-output loops"),
        }
        for p in crate::cli::written(out, args.png.as_ref()) {
            println!("wrote {p}");
        }
    }
    Ok(())
}

/// Bode magnitudes and phases of C, P (with actuator) and CP on a log grid
/// up to the Nyquist frequency, as in Fig. 6 of the paper.
fn write_png(path: &std::path::Path, lqg: &lqg::Lqg) -> Result<()> {
    use cavity::plot::bode;
    use cavity::workflow::pipelines::response::bode_curves;
    let dt = lqg.plant.dt;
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
    .zip(pdesign::bode_data(lqg, &freqs)?)
    {
        let (mag, ph) = bode_curves(label, &freqs, &g);
        mags.push(mag);
        phases.push(ph);
    }
    bode(
        path,
        "LQG regulator C, plant P and loop gain CP",
        "frequency (cycles per unit time)",
        &mags,
        &phases,
    )
}
