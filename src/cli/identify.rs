//! `cavity identify DATA [--order N | --energy F] [--out MODEL.h5] ...`:
//! `cavity::workflow::pipelines::identify::identify` (OKID/OCID + ERA) on a
//! record, the model file, and a report.

use anyhow::{Context, Result, bail};
use cavity::workflow::pipelines::identify::{
    ClosedLoop, Identified, IdentifySpec, Validation, identify,
};
use cavity_control::era::Order;
use cavity_control::observer_order::Candidate;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Input-output record (.h5 or .csv). OCID (closed loop) when it has a
    /// uf that is not all zero (a feedback acted); OKID of y on u otherwise.
    /// Not with --frf.
    #[arg(required_unless_present = "frf")]
    pub data: Option<PathBuf>,
    #[command(flatten)]
    pub frf: crate::cli::identify_frf::FrfArgs,
    #[command(flatten)]
    pub columns: crate::cli::ColumnsArg,
    /// Model order n.
    #[arg(long)]
    pub order: Option<usize>,
    /// Number of Markov parameters K to compute [default: max(4 n, 2 p,
    /// 20), n the order (10 with --energy), p the observer order used].
    #[arg(long)]
    pub markov: Option<usize>,
    /// Observer order p (horizon of the observer Markov parameters)
    /// [default: chosen by the record: the longest horizon that predicts
    /// the record's last quarter, held out, one step ahead as well as the
    /// best (within half a standard error), among horizons from ceil(n / q)
    /// up to K (with --markov) or 4 max(4 n, 10); n the order (10 with
    /// --energy), q the outputs]. The report lists the horizons tried.
    #[arg(long)]
    pub observer_order: Option<usize>,
    /// Where to write the model HDF5 file (default: `<DATA stem>-model.h5`
    /// in the current directory).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Choose the order as the smallest n holding this fraction of the sum
    /// of the Hankel singular values (instead of --order).
    #[arg(long)]
    pub energy: Option<f64>,
    /// Plot of the Hankel singular values.
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Sensor columns of `y` to fit, 0-based, comma-separated (default:
    /// all; a cavity record's sensor is column 0, the other probes follow).
    #[arg(long, value_delimiter = ',', value_name = "LIST")]
    pub outputs: Vec<usize>,
    /// Closed-loop records: `indirect` (default) identifies the closed loop
    /// from the forcing uw and deconvolves the plant (robust with a
    /// high-gain stabilizer); `direct` regresses y on the measured u.
    #[arg(long, value_name = "ROUTE", default_value = ClosedLoop::default().name(), value_parser = ["indirect", "direct"])]
    pub ocid: String,
    /// Leave out the first T time units of the record (a switch-on
    /// transient); T in the record's time unit [default: 0].
    #[arg(long, value_name = "T")]
    pub skip: Option<f64>,
    #[command(flatten)]
    pub memory: crate::cli::MemoryArg,
}

impl Args {
    /// DATA (given unless --frf is: clap requires it then).
    fn record(&self) -> &std::path::Path {
        self.data.as_deref().unwrap_or(std::path::Path::new(""))
    }
}

/// The identification the arguments ask for.
fn spec(args: &Args) -> Result<IdentifySpec> {
    let order = match (args.order, args.energy) {
        (Some(n), None) => Order::Fixed(n),
        (None, Some(f)) => Order::Energy(f),
        (Some(_), Some(_)) => bail!("give either --order or --energy, not both"),
        (None, None) => bail!("the model order is missing: give --order N (or --energy FRACTION)"),
    };
    Ok(IdentifySpec {
        observer_order: args.observer_order,
        n_markov: args.markov,
        closed_loop: ClosedLoop::from_name(&args.ocid).context("--ocid")?,
        skip: args.skip.unwrap_or(0.0),
        outputs: (!args.outputs.is_empty()).then(|| args.outputs.clone()),
        budget: Some(args.memory.budget()),
        validate: true,
        ..IdentifySpec::new(order, args.record().display().to_string())
    })
}

pub fn run(args: Args) -> Result<()> {
    if let Some(file) = &args.frf.frf {
        return crate::cli::identify_frf::run(crate::cli::identify_frf::FrfRequest {
            file,
            frf: &args.frf,
            dt: args.columns.dt,
            fs: args.columns.fs,
            order: args.order,
            energy: args.energy,
            out: args.out.clone(),
            png: args.png.clone(),
            json: args.json,
        });
    }
    let spec = spec(&args)?;
    let ts = args
        .columns
        .read(args.record())
        .with_context(|| format!("cannot read the record {}", args.record().display()))?;
    let id = identify(&ts, &spec)?;
    let res = &id.model;
    let poles = res.sys.poles().context("model poles")?;
    let method = id.route.method();
    if let Some(path) = &args.png {
        cavity::plot::bars_log(
            path,
            &format!(
                "Hankel singular values ({method}, order {})",
                res.sys.n_states()
            ),
            res.hankel_singular_values.as_slice().unwrap_or(&[]),
        )?;
    }
    let out = &args
        .out
        .clone()
        .unwrap_or_else(|| crate::cli::default_out(args.record(), "model"));
    id.write(out)?;
    let wrote = crate::cli::written(out, args.png.as_ref());
    if args.json {
        println!("{}", report_json(&id, &poles, out, &wrote)?);
    } else {
        print_report(&id, &poles, &wrote);
    }
    Ok(())
}

/// The `--json` report.
#[derive(serde::Serialize)]
struct IdentifyJson<'a> {
    controller_markov: Option<Vec<f64>>,
    dt: f64,
    hankel_singular_values: Vec<f64>,
    /// 2 x the sum of the Hankel singular values ERA discarded: how far the
    /// model is from the Markov parameters' full realization, not an error
    /// against the data.
    hinf_bound: f64,
    method: &'static str,
    n_markov: usize,
    observer_order: usize,
    /// "given" or "held-out prediction".
    observer_order_rule: &'static str,
    /// The horizons the record's choice tried (None: given).
    observer_order_candidates: Option<&'a [Candidate]>,
    /// The model on data it did not fit.
    validation: Option<&'a Validation>,
    warnings: &'a [String],
    order: usize,
    out: String,
    /// Discrete-time, (re, im).
    poles: Vec<[f64; 2]>,
    relative_residual: f64,
    route: &'static str,
    y_mean: Option<&'a [f64]>,
    wrote: &'a [String],
}

fn report_json(
    id: &Identified,
    poles: &[num_complex::Complex64],
    out: &std::path::Path,
    wrote: &[String],
) -> Result<serde_json::Value> {
    let res = &id.model;
    crate::cli::report_json(&IdentifyJson {
        controller_markov: id
            .controller_markov
            .as_ref()
            .map(|c| c.iter().copied().collect()),
        dt: id.dt,
        hankel_singular_values: res.hankel_singular_values.to_vec(),
        hinf_bound: res.hinf_bound,
        method: id.route.method(),
        n_markov: id.n_markov,
        observer_order: id.observer_order,
        observer_order_rule: if id.observer_choice.is_some() {
            "held-out prediction"
        } else {
            "given"
        },
        observer_order_candidates: id.observer_choice.as_ref().map(|c| c.candidates.as_slice()),
        validation: id.validation.as_ref(),
        warnings: &id.warnings,
        order: res.sys.n_states(),
        out: out.display().to_string(),
        poles: poles.iter().map(|z| [z.re, z.im]).collect(),
        relative_residual: id.relative_residual,
        route: id.route.name(),
        y_mean: id.meta.y_mean.as_deref(),
        wrote,
    })
}

/// The report on stdout.
fn print_report(id: &Identified, poles: &[num_complex::Complex64], wrote: &[String]) {
    let res = &id.model;
    let n = res.sys.n_states();
    let rule = match &id.observer_choice {
        Some(c) => format!(
            " (chosen by held-out prediction among {})",
            c.candidates
                .iter()
                .map(|k| k.observer_order.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
        None => " (given)".to_string(),
    };
    println!(
        "{}: {} samples, dt = {}, K = {}, observer order {}{rule}, relative residual {:.3e}",
        id.route.method(),
        id.n_samples,
        cavity_control::sampling::round_sig(id.dt, 12),
        id.n_markov,
        id.observer_order,
        id.relative_residual
    );
    println!(
        "order {n}, ERA truncation bound 2 x (discarded Hankel singular values) = {:.4e} \
         (the distance to the Markov parameters' full realization, not an error against the data)",
        res.hinf_bound
    );
    if let Some(v) = &id.validation {
        let pct = |x: Option<f64>| x.map_or("-".to_string(), |x| format!("{x:.1}%"));
        println!(
            "held out (last {} samples, not fitted): observer one-step fit {}, model one-step \
             fit {}, model simulation fit {}",
            v.held_out_samples,
            pct(v.observer_one_step_fit_percent),
            pct(v.model_one_step_fit_percent),
            pct(v.model_simulation_fit_percent)
        );
    }
    for w in &id.warnings {
        eprintln!("warning: {w}");
    }
    let hsv: Vec<String> = res
        .hankel_singular_values
        .iter()
        .take(n + 5)
        .map(|v| format!("{v:.4e}"))
        .collect();
    println!("Hankel singular values: {}", hsv.join(" "));
    for z in poles {
        println!("pole {:+.6} {:+.6}i  |z| = {:.6}", z.re, z.im, z.norm());
    }
    for p in wrote {
        println!("wrote {p}");
    }
}
