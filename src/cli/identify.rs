//! `cavity identify DATA [--order N | --energy F] [--out MODEL.h5] ...`:
//! OKID/OCID + ERA (`cavity::workflow::pipelines::identify`) on a record.

use anyhow::{Context, Result, bail};
use cavity::workflow::pipelines::identify::{self, IdentifyOptions, Route, model_attrs};
use cavity::workflow::pipelines::record;
use cavity_control::TimeSeries;
use cavity_control::era::Order;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Input-output record (.h5 or .csv). With uw and uf present, OCID (closed loop) is used.
    pub data: PathBuf,
    #[command(flatten)]
    pub columns: crate::cli::ColumnsArg,
    /// Model order n.
    #[arg(long)]
    pub order: Option<usize>,
    /// Number of Markov parameters K to compute.
    #[arg(long)]
    pub markov: Option<usize>,
    /// Observer order p (horizon of the observer Markov parameters).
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
    #[arg(long, value_name = "ROUTE", default_value = "indirect", value_parser = ["indirect", "direct"])]
    pub ocid: String,
    /// Leave out the first T time units of the record (a switch-on
    /// transient); T in the record's time unit.
    #[arg(long, value_name = "T")]
    pub skip: Option<f64>,
    #[command(flatten)]
    pub memory: crate::cli::MemoryArg,
}

/// The part of the record to fit: rows from `skip` on, the chosen columns.
fn select(ts: TimeSeries, args: &Args) -> Result<TimeSeries> {
    let n = ts.y.nrows();
    let first = record::first_row(args.skip, ts.dt, n)?;
    let q = ts.y.ncols();
    let cols: Vec<usize> = if args.outputs.is_empty() {
        (0..q).collect()
    } else {
        args.outputs.clone()
    };
    if let Some(&c) = cols.iter().find(|&&c| c >= q) {
        bail!(
            "--outputs: column {c} does not exist: {} has {q} output column(s) (0..{})",
            args.data.display(),
            q.saturating_sub(1)
        );
    }
    let mut out = record::slice(&ts, first, &cols);
    out.attrs.insert("outputs".into(), format!("{cols:?}"));
    Ok(out)
}

pub fn run(args: Args) -> Result<()> {
    let order = match (args.order, args.energy) {
        (Some(n), None) => Order::Fixed(n),
        (None, Some(f)) => Order::Energy(f),
        (Some(_), Some(_)) => bail!("give either --order or --energy, not both"),
        (None, None) => bail!("the model order is missing: give --order N (or --energy FRACTION)"),
    };
    let ts = args
        .columns
        .read(&args.data)
        .with_context(|| format!("cannot read the record {}", args.data.display()))?;
    let ts = select(ts, &args)?;
    let n_hint = match order {
        Order::Fixed(n) => n,
        Order::Energy(_) => 10,
    };
    // Defaults: observer horizon a few times the order; K enough for a
    // square Hankel matrix with room for the requested order.
    let big_p = args.observer_order.unwrap_or((4 * n_hint).max(10));
    let k = args.markov.unwrap_or((4 * n_hint).max(2 * big_p).max(20));
    cavity::workflow::budget::check_identify(
        &cavity::workflow::budget::IdentifySizes {
            samples: ts.y.nrows(),
            inputs: ts.u.ncols(),
            outputs: ts.y.ncols(),
            observer_order: big_p,
            markov: k,
            order: match order {
                Order::Fixed(n) => Some(n),
                Order::Energy(_) => None,
            },
        },
        &args.memory.budget(),
    )?;
    let route = if ts.uw.is_some() && ts.uf.is_some() {
        Route::ocid(&args.ocid)
    } else {
        Route::Okid
    };
    let opt = IdentifyOptions {
        observer_order: big_p,
        n_markov: k,
        route,
    };
    let identify::Markov {
        markov,
        relative_residual: rel_res,
        method,
        controller_markov: ctrl,
    } = identify::markov(&ts, &opt).with_context(|| {
        format!(
            "{} on {}",
            route.method().to_uppercase(),
            args.data.display()
        )
    })?;
    let res = identify::model(&markov, ts.dt, order).context("ERA")?;
    let poles = res.sys.poles().context("model poles")?;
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
        .unwrap_or_else(|| crate::cli::default_out(&args.data, "model"));
    {
        let mut attrs = model_attrs(method, &args.data.display().to_string(), big_p, &res);
        // The operating point OCID/OKID removed: a controller designed on
        // this model must see the sensor minus this mean (`cavity design`
        // passes it on as the controller's y_offset).
        let mean = ts.y.mean_axis(ndarray::Axis(0)).expect("non-empty record");
        attrs.insert(
            "y_mean".to_string(),
            join_f64(mean.as_slice().unwrap_or(&[])),
        );
        attrs.insert("outputs".to_string(), ts.attrs["outputs"].clone());
        // The model's y, u and dt are the record's.
        attrs.insert(
            "units".to_string(),
            ts.attrs.get("units").cloned().unwrap_or_else(|| {
                "those of the record's y, u and time (the record states none)".to_string()
            }),
        );
        attrs.insert("skip".to_string(), format!("{}", args.skip.unwrap_or(0.0)));
        attrs.insert(
            "program".to_string(),
            format!("cavity {}", env!("CARGO_PKG_VERSION")),
        );
        identify::write_model(out, &res, &markov, attrs)
            .with_context(|| format!("cannot write the model {}", out.display()))?;
    }
    let n = res.sys.n_states();
    if args.json {
        let j = serde_json::json!({
            "method": method,
            "order": n,
            "dt": ts.dt,
            "n_markov": k,
            "observer_order": big_p,
            "hankel_singular_values": res.hankel_singular_values.to_vec(),
            "poles": poles.iter().map(|z| [z.re, z.im]).collect::<Vec<_>>(),
            "hinf_bound": res.hinf_bound,
            "relative_residual": rel_res,
            "controller_markov": ctrl.as_ref().map(|c| c.iter().copied().collect::<Vec<f64>>()),
            "out": out.display().to_string(),
            "wrote": crate::cli::written(out, args.png.as_ref()),
        });
        println!("{j}");
    } else {
        println!(
            "{method}: {} samples, dt = {}, K = {k}, observer order {big_p}, relative residual {rel_res:.3e}",
            ts.len(),
            ts.dt
        );
        println!(
            "order {n}, H-infinity error bound 2 x tail = {:.4e}",
            res.hinf_bound
        );
        let hsv: Vec<String> = res
            .hankel_singular_values
            .iter()
            .take(n + 5)
            .map(|v| format!("{v:.4e}"))
            .collect();
        println!("Hankel singular values: {}", hsv.join(" "));
        for z in &poles {
            println!("pole {:+.6} {:+.6}i  |z| = {:.6}", z.re, z.im, z.norm());
        }
        for p in crate::cli::written(out, args.png.as_ref()) {
            println!("wrote {p}");
        }
    }
    Ok(())
}

/// Comma-separated shortest round-trip decimals.
pub fn join_f64(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{x:e}"))
        .collect::<Vec<_>>()
        .join(",")
}
