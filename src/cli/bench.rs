use anyhow::{Result, bail};
use cavity_control::era::{EraOptions, era};
use cavity_control::lti::StateSpace;
use cavity_control::markov::of_system;
use cavity_control::okid::{OkidOptions, ocid};
use cavity_control::riccati::dare;
use cavity_control::signals::white_noise;
use ndarray::{Array1, Array2};
use std::time::Instant;

#[derive(clap::Args)]
pub struct Args {
    /// What to benchmark: `solver` (default) or `control`.
    #[arg(default_value = "solver")]
    pub what: String,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Solver grids, comma-separated: tiny, default, medium, paper (the
    /// cases/ files of those names, built into the binary).
    #[arg(long, default_value = "default,paper")]
    pub grid: String,
    /// Thread counts, comma-separated.
    #[arg(long, default_value = "1,2")]
    pub threads: String,
    /// Minimum timed wall time per measurement, in seconds.
    #[arg(long, default_value_t = 2.0)]
    pub seconds: f64,
    /// Measurements per configuration (each in a process of its own): the
    /// min and the median are reported. A shared machine's single run
    /// proves nothing.
    #[arg(long, default_value_t = 5)]
    pub repeats: usize,
    /// Internal: run one configuration in this process and print its JSON
    /// (the parent runs each configuration in a child so that each peak RSS
    /// belongs to one grid: VmHWM only grows).
    #[arg(long, hide = true)]
    pub child: bool,
}

pub fn run(args: Args) -> Result<()> {
    match args.what.as_str() {
        "control" => control(args.json),
        "solver" => solver(&args),
        other => bail!("unknown benchmark '{other}': use `solver` or `control`"),
    }
}

/// The benchmark grids: the case files themselves, so the numbers are those
/// of the cases users run.
fn grid_case(name: &str) -> Result<cavity_solver::case::Case> {
    let text = match name {
        "tiny" => include_str!("../../cases/tiny.toml"),
        "default" => include_str!("../../cases/default.toml"),
        "medium" => include_str!("../../cases/medium.toml"),
        "paper" => include_str!("../../cases/paper-m06.toml"),
        other => bail!("--grid: unknown grid '{other}': expected tiny, default, medium or paper"),
    };
    let origin = format!(
        "cases/{}.toml (built in)",
        if name == "paper" { "paper-m06" } else { name }
    );
    Ok(cavity_solver::case::Case::from_toml_str(text, &origin)?)
}

/// Peak resident set size of this process (VmHWM), MiB.
fn peak_rss_mib() -> Result<f64> {
    let s = std::fs::read_to_string("/proc/self/status")?;
    let line = s
        .lines()
        .find(|l| l.starts_with("VmHWM:"))
        .ok_or_else(|| anyhow::anyhow!("no VmHWM in /proc/self/status"))?;
    let kib: f64 = line
        .split_whitespace()
        .nth(1)
        .and_then(|v| v.parse().ok())
        .ok_or_else(|| anyhow::anyhow!("unreadable VmHWM line '{line}'"))?;
    Ok(kib / 1024.0)
}

fn list<T: std::str::FromStr>(flag: &str, s: &str) -> Result<Vec<T>> {
    s.split(',')
        .map(|v| {
            v.trim()
                .parse()
                .map_err(|_| anyhow::anyhow!("{flag}: cannot read '{v}' in '{s}'"))
        })
        .collect()
}

fn solver(args: &Args) -> Result<()> {
    let grids: Vec<String> = list("--grid", &args.grid)?;
    let threads: Vec<usize> = list("--threads", &args.threads)?;
    if threads.contains(&0) {
        bail!("--threads: thread counts must be at least 1");
    }
    for g in &grids {
        grid_case(g)?;
    }
    if args.child {
        return solver_child(args, &grids, &threads);
    }
    if args.repeats == 0 {
        bail!("--repeats 0: expected at least one measurement per configuration");
    }
    let exe = std::env::current_exe()?;
    let cpu = cpu_model();
    let isa = cavity_solver::simd::kernel_isa();
    let load = std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|l| l.split_whitespace().next().map(str::to_string))
        .unwrap_or_default();
    // By thread count as text (a JSON key).
    let mut triads = std::collections::BTreeMap::new();
    for &t in &threads {
        triads.insert(t.to_string(), triad_gb_s(t)?);
    }
    if !args.json {
        println!("CPU {cpu}; kernels: {isa}; load average {load} at the start");
        println!(
            "{:<8} {:>9} {:>7} {:>13} {:>13} {:>10} {:>9} {:>13}",
            "grid",
            "points",
            "threads",
            "ns/pt/stage",
            "(median)",
            "triad GB/s",
            "fraction",
            "peak RSS MiB"
        );
    }
    let mut runs = Vec::new();
    for g in &grids {
        for t in &threads {
            let triad = triads[&t.to_string()];
            runs.push(solver_configuration(args, &exe, g, *t, triad)?);
        }
    }
    if args.json {
        let report = SolverJson {
            cpu,
            isa,
            load_average_1min: load,
            repeats: args.repeats,
            runs,
            traffic_model: format!(
                "{} doubles per point streamed per RK stage",
                cavity_solver::solver::STREAMED_PER_POINT_STAGE
            ),
            triad_gb_s: triads,
        };
        println!("{}", crate::cli::report_json(&report)?);
    } else {
        println!(
            "ns/pt/stage: min and median of {} runs; fraction: the kernel's streamed bandwidth \
             ({} doubles per point per stage, a lower bound) over the triad's",
            args.repeats,
            cavity_solver::solver::STREAMED_PER_POINT_STAGE
        );
    }
    Ok(())
}

/// `cavity bench solver --json`.
#[derive(serde::Serialize)]
struct SolverJson {
    cpu: String,
    isa: &'static str,
    load_average_1min: String,
    repeats: usize,
    runs: Vec<SolverRun>,
    traffic_model: String,
    /// By thread count.
    triad_gb_s: std::collections::BTreeMap<String, f64>,
}

/// One grid on one thread count, over the repeats.
#[derive(serde::Serialize)]
struct SolverRun {
    fraction_of_triad: f64,
    grid: String,
    /// The least of the repeats.
    ns_per_point_stage: f64,
    ns_per_point_stage_all: Vec<f64>,
    ns_per_point_stage_median: f64,
    peak_rss_mib: f64,
    /// As the child printed it.
    points: serde_json::Value,
    streamed_gb_s: f64,
    threads: usize,
    triad_gb_s: f64,
}

/// What a `--child` measures, read back by the parent.
#[derive(serde::Serialize)]
struct ChildJson<'a> {
    grid: &'a str,
    ns_per_point_stage: f64,
    peak_rss_mib: f64,
    points: usize,
    threads: usize,
}

/// `cavity bench control --json`.
#[derive(serde::Serialize)]
struct ControlJson {
    runs: Vec<ControlTiming>,
}

/// A control kernel's name and wall time.
#[derive(serde::Serialize)]
struct ControlTiming {
    name: String,
    seconds: f64,
}

/// `--child`: one configuration measured in this process, its JSON printed.
fn solver_child(args: &Args, grids: &[String], threads: &[usize]) -> Result<()> {
    let [grid] = grids else {
        bail!("--child takes one grid");
    };
    let [t] = threads else {
        bail!("--child takes one thread count");
    };
    let r = cavity_solver::solver::bench(&grid_case(grid)?, *t, 2, args.seconds)?;
    let v = crate::cli::report_json(&ChildJson {
        grid,
        ns_per_point_stage: r.ns_per_point_stage,
        peak_rss_mib: peak_rss_mib()?,
        points: r.points,
        threads: *t,
    })?;
    println!("{v}");
    Ok(())
}

/// Grid `g` on `t` threads, `--repeats` times in a child process each: its
/// JSON, and its table row unless `--json`.
fn solver_configuration(
    args: &Args,
    exe: &std::path::Path,
    g: &str,
    t: usize,
    triad: f64,
) -> Result<SolverRun> {
    let mut ns = Vec::new();
    let mut rss: f64 = 0.0;
    let mut points = serde_json::Value::Null;
    for _ in 0..args.repeats {
        let out = std::process::Command::new(exe)
            .args(["bench", "solver", "--child", "--json", "--grid", g])
            .args([
                "--threads",
                &t.to_string(),
                "--seconds",
                &args.seconds.to_string(),
            ])
            .output()?;
        if !out.status.success() {
            bail!(
                "benchmark of grid {g} on {t} threads failed: {}",
                String::from_utf8_lossy(&out.stderr).trim()
            );
        }
        let v: serde_json::Value = serde_json::from_slice(&out.stdout)?;
        ns.push(v["ns_per_point_stage"].as_f64().unwrap_or(f64::NAN));
        rss = rss.max(v["peak_rss_mib"].as_f64().unwrap_or(0.0));
        points = v["points"].clone();
    }
    let mut sorted = ns.clone();
    sorted.sort_by(f64::total_cmp);
    let (min, median) = (sorted[0], sorted[sorted.len() / 2]);
    // Traffic model: what each RK stage must stream at the least
    // (STREAMED_PER_POINT_STAGE doubles per point); the true
    // traffic is at least this, so the fraction is a lower bound.
    let streamed = (cavity_solver::solver::STREAMED_PER_POINT_STAGE * 8) as f64 / min;
    if !args.json {
        println!(
            "{:<8} {:>9} {:>7} {:>13.1} {:>13.1} {:>10.1} {:>9.2} {:>13.0}",
            g,
            points,
            t,
            min,
            median,
            triad,
            streamed / triad,
            rss
        );
    }
    Ok(SolverRun {
        fraction_of_triad: streamed / triad,
        grid: g.to_string(),
        ns_per_point_stage: min,
        ns_per_point_stage_all: ns,
        ns_per_point_stage_median: median,
        peak_rss_mib: rss,
        points,
        streamed_gb_s: streamed,
        threads: t,
        triad_gb_s: triad,
    })
}

/// The CPU's model name (/proc/cpuinfo), or "unknown".
fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into())
}

/// STREAM triad a = b + s c on `threads` threads over 3 x 2^23 doubles (192
/// MiB, far past any cache), best of 6 passes (the first also touches the
/// pages), in GB/s counting 24 bytes per element as STREAM does.
fn triad_gb_s(threads: usize) -> Result<f64> {
    use rayon::prelude::*;
    let n = 1usize << 23;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()?;
    pool.install(|| {
        let b: Vec<f64> = (0..n).into_par_iter().map(|i| i as f64).collect();
        let c: Vec<f64> = (0..n).into_par_iter().map(|i| 0.5 * i as f64).collect();
        let mut a = vec![0.0f64; n];
        let chunk = n / (threads * 8).max(1);
        let (best, _) = best_of(6, || {
            a.par_chunks_mut(chunk)
                .zip(b.par_chunks(chunk).zip(c.par_chunks(chunk)))
                .for_each(|(a, (b, c))| {
                    for ((a, b), c) in a.iter_mut().zip(b).zip(c) {
                        *a = b + 3.0 * c;
                    }
                });
            Ok(std::hint::black_box(a[n / 2]))
        })?;
        Ok(24.0 * n as f64 / best / 1e9)
    })
}

/// Best wall time of `reps` runs of `f` (the first run warms caches too).
fn best_of<T>(reps: usize, mut f: impl FnMut() -> Result<T>) -> Result<(f64, T)> {
    let mut best = f64::INFINITY;
    let mut last = None;
    for _ in 0..reps {
        let t = Instant::now();
        let v = f()?;
        best = best.min(t.elapsed().as_secs_f64());
        last = Some(v);
    }
    Ok((best, last.expect("reps >= 1")))
}

/// Block-diagonal SISO system of n/2 lightly damped modes (radius 0.996,
/// angles spread over (0, pi)), so its Hankel matrix has full rank n with
/// slowly decaying singular values, like a resonant flow's.
fn modal_system(n: usize, radius: f64, dt: f64) -> Result<StateSpace> {
    let m = n / 2;
    let mut a = Array2::zeros((n, n));
    let mut b = Array2::zeros((n, 1));
    let mut c = Array2::zeros((1, n));
    for i in 0..m {
        let th = std::f64::consts::PI * (i as f64 + 0.5) / (m as f64 + 0.5);
        let (s, co) = th.sin_cos();
        let j = 2 * i;
        a[[j, j]] = radius * co;
        a[[j, j + 1]] = -radius * s;
        a[[j + 1, j]] = radius * s;
        a[[j + 1, j + 1]] = radius * co;
        b[[j, 0]] = 1.0;
        c[[0, j]] = 1.0 / (1.0 + i as f64).sqrt();
        c[[0, j + 1]] = 0.3;
    }
    Ok(StateSpace::new(a, b, c, Array2::zeros((1, 1)), dt)?)
}

/// Seeded closed-loop record: the 8-state modal plant with one unstable
/// mode stabilized by a static output feedback uf = g y (g chosen on a grid
/// for the smallest closed-loop spectral radius), forced by white uw, with 1%
/// measurement noise.
fn closed_loop(n: usize) -> Result<(Array2<f64>, Array2<f64>, Array2<f64>)> {
    let mut p = modal_system(8, 0.95, 1.0)?;
    p.a[[0, 0]] = 1.05; // an unstable real mode in the first block
    p.a[[0, 1]] = 0.0;
    p.a[[1, 0]] = 0.0;
    let mut best = (f64::INFINITY, 0.0);
    for i in 1..=40 {
        let g = 0.05 * i as f64;
        let a_cl = &p.a - &(p.b.dot(&p.c) * g);
        let r =
            StateSpace::new(a_cl, p.b.clone(), p.c.clone(), p.d.clone(), 1.0)?.spectral_radius()?;
        if r < best.0 {
            best = (r, g);
        }
    }
    if best.0 >= 1.0 {
        bail!("no static gain stabilizes the benchmark plant (a bug in the benchmark)");
    }
    let g = best.1;
    let uw = white_noise(n, 1.0, None, 1.0, 11);
    let nz = white_noise(n, 0.01, None, 1.0, 12);
    let mut x = Array1::<f64>::zeros(8);
    let (mut y, mut uwm, mut ufm) = (
        Array2::zeros((n, 1)),
        Array2::zeros((n, 1)),
        Array2::zeros((n, 1)),
    );
    for k in 0..n {
        let yk = p.c.row(0).dot(&x) + nz[k];
        let uf = g * yk;
        x = p.a.dot(&x) + &(&p.b.column(0) * (uw[k] - uf));
        y[[k, 0]] = yk;
        uwm[[k, 0]] = uw[k];
        ufm[[k, 0]] = uf;
    }
    if !y.iter().all(|v| v.is_finite() && v.abs() < 1e6) {
        bail!("the benchmark's closed loop is unstable (a bug in the benchmark)");
    }
    Ok((y, uwm, ufm))
}

fn control(json: bool) -> Result<()> {
    let mut runs = era_runs()?;
    runs.push(ocid_run()?);
    runs.push(dare_run()?);
    if json {
        let runs = runs
            .iter()
            .map(|(name, seconds, _)| ControlTiming {
                name: name.clone(),
                seconds: *seconds,
            })
            .collect();
        println!("{}", crate::cli::report_json(&ControlJson { runs })?);
    } else {
        for (n, s, note) in &runs {
            println!("{n:<28} {s:>9.4} s   ({note})");
        }
    }
    Ok(())
}

/// One control benchmark: its name, best time (s) and a note on the result.
type ControlRun = (String, f64, String);

/// (a) ERA: 1000 x 1000 Hankel of a SISO record needs Y_0..Y_2000; exact
/// Markov parameters, then noisy ones.
fn era_runs() -> Result<Vec<ControlRun>> {
    let mut runs = Vec::new();
    let sys = modal_system(140, 0.996, 1.0)?;
    let markov = of_system(&sys, 2000);
    let opt = EraOptions {
        block_rows: Some(1000),
        block_cols: Some(1000),
        ..EraOptions::order(140)
    };
    let (t, r) = best_of(2, || Ok(era(&markov, 1.0, &opt)?))?;
    runs.push((
        "era_140_from_1000x1000".into(),
        t,
        format!(
            "sigma_140/sigma_1 = {:.2e}",
            r.hankel_singular_values[139] / r.hankel_singular_values[0]
        ),
    ));

    // (a') The same from noisy Markov parameters (seeded white noise at 1e-3
    // of the largest), as from a record: the Hankel singular values then have
    // no gap and the symmetric EVD deflates less, so this is the harder case.
    let scale = markov.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let noise = white_noise(markov.len(), 1e-3 * scale, None, 1.0, 13);
    let mut noisy = markov.clone();
    noisy
        .iter_mut()
        .zip(noise.iter())
        .for_each(|(y, e)| *y += e);
    let (t, r) = best_of(2, || Ok(era(&noisy, 1.0, &opt)?))?;
    runs.push((
        "era_140_from_1000x1000_noisy".into(),
        t,
        format!(
            "sigma_141/sigma_140 = {:.3}",
            r.hankel_singular_values[140] / r.hankel_singular_values[139]
        ),
    ));
    Ok(runs)
}

/// (b) OCID on 100,000 closed-loop samples.
fn ocid_run() -> Result<ControlRun> {
    let (y, uw, uf) = closed_loop(100_000)?;
    let oopt = OkidOptions {
        observer_order: 40,
        n_markov: 100,
        remove_mean: true,
    };
    let (t, r) = best_of(2, || Ok(ocid(&y, &uw, &uf, &oopt)?))?;
    Ok((
        "ocid_100000_samples_p40".into(),
        t,
        format!("relative residual {:.2e}", r.plant.relative_residual),
    ))
}

/// (c) DARE with 150 states: the modal system (stable, lightly damped),
/// Qx = C^T C + 1e-3 I, R = 1.
fn dare_run() -> Result<ControlRun> {
    let s150 = modal_system(150, 0.996, 1.0)?;
    let q = s150.c.t().dot(&s150.c) + &(Array2::<f64>::eye(150) * 1e-3);
    let r1 = Array2::<f64>::eye(1);
    let (t, d) = best_of(3, || Ok(dare(&s150.a, &s150.b, &q, &r1)?))?;
    Ok((
        "dare_150_states".into(),
        t,
        format!(
            "relative residual {:.2e}, {} doubling steps",
            d.residual, d.iterations
        ),
    ))
}
