//! Tunes the dynamic-phasor controller on the cavity DNS.
//!
//! Runs a case uncontrolled (with the loop's seeded measurement noise) up
//! to `--t-switch`, then runs trials from clones of that solver state, each
//! for its own duration. A trial's feedback is a `[control.feedback]` table
//! (the case schema, `FeedbackSpec`); before the trial the controller is fed
//! the recorded baseline samples exactly as the loop fed it, so a trial is
//! bit-for-bit the continuous run `cavity run` makes with that feedback
//! table (switch-on at t_on, warm start as configured).
//!
//! The trials file is TOML, re-read between trials so trials can be added
//! while the program runs (it waits for new ones until a trial named
//! "stop" appears):
//! ```toml
//! [[trial]]
//! name = "a0"
//! duration = 25.0
//! actuator = false          # the paper's L(s) between u and the body force
//! [trial.feedback]
//! kind = "dynamic_phasor"
//! t_on = 100.0
//! warm_start = true
//! modes = [{ freq = 0.2127, gain = 5.0, phase_deg = 0.0 }]
//! ```
//! A trial without `feedback` continues uncontrolled.
//!
//! For each trial it writes `OUT/trial_<name>.csv` (t, y, ym, u) and a line
//! in `OUT/results.txt`: the sensor RMS over the trial's last `--tail` time
//! units against the noise standard deviation and the limit-cycle RMS, and
//! each watched frequency's amplitude in the first and last windows.
//!
//! `--plot NAME` instead reads `baseline.csv` and `trial_NAME.csv` from OUT
//! and writes the time trace as a PNG (`--png`).
//!
//! ```text
//! cargo run --release --example phasor_tune -- --case cases/default.toml \
//!     --trials /tmp/trials.toml --out /tmp/ph
//! ```

// The binary's plots; this example draws only some of them.
#[allow(dead_code)]
#[path = "../src/plot.rs"]
mod plot;

use anyhow::{Context, Result, bail};
use cavity_control::closed_loop::{Loop, MeasurementNoise};
use cavity_control::controllers::{ActuatorParams, DiscreteActuator, FeedbackSpec, Forcing};
use cavity_control::plant::Plant;
use cavity_solver::case::Case;
use cavity_solver::solver::Solver;
use serde::Deserialize;
use std::f64::consts::TAU;
use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct Trial {
    name: String,
    #[serde(default)]
    duration: f64,
    #[serde(default)]
    actuator: bool,
    feedback: Option<FeedbackSpec>,
}

#[derive(Debug, Deserialize)]
struct TrialFile {
    #[serde(default)]
    trial: Vec<Trial>,
}

struct Args {
    case: PathBuf,
    trials: PathBuf,
    out: PathBuf,
    t_switch: f64,
    noise: MeasurementNoise,
    tail: f64,
    watch: Vec<f64>,
    plot: Option<String>,
    png: Option<PathBuf>,
}

fn parse_args() -> Result<Args> {
    let mut a = Args {
        case: "cases/default.toml".into(),
        trials: PathBuf::new(),
        out: PathBuf::new(),
        t_switch: 100.0,
        // The paper's measurement-noise variance.
        noise: MeasurementNoise {
            variance: 7.5e-7,
            seed: 1,
        },
        tail: 30.0,
        // The fast default's limit-cycle peaks, St = 0.709 and 0.402 (f = St U / L).
        watch: vec![0.709 * 0.3, 0.402 * 0.3],
        plot: None,
        png: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(k) = it.next() {
        let mut v = || it.next().with_context(|| format!("{k} needs a value"));
        match k.as_str() {
            "--case" => a.case = v()?.into(),
            "--trials" => a.trials = v()?.into(),
            "--out" => a.out = v()?.into(),
            "--t-switch" => a.t_switch = v()?.parse()?,
            "--noise-var" => a.noise.variance = v()?.parse()?,
            "--seed" => a.noise.seed = v()?.parse()?,
            "--tail" => a.tail = v()?.parse()?,
            "--watch" => {
                a.watch = v()?
                    .split(',')
                    .map(|s| s.parse::<f64>())
                    .collect::<std::result::Result<_, _>>()?
            }
            "--plot" => a.plot = Some(v()?),
            "--png" => a.png = Some(v()?.into()),
            _ => bail!("unknown argument {k}"),
        }
    }
    if a.out.as_os_str().is_empty() {
        bail!("--out DIR is required");
    }
    if a.plot.is_none() && a.trials.as_os_str().is_empty() {
        bail!("--trials FILE is required");
    }
    Ok(a)
}

/// Amplitude of the component at frequency f over samples (t, y), by a
/// least-squares fit of a mean, cos and sin at every watched frequency.
fn amplitudes(t: &[f64], y: &[f64], freqs: &[f64]) -> Vec<f64> {
    let m = 1 + 2 * freqs.len();
    let basis = |tt: f64| {
        let mut b = vec![1.0];
        for f in freqs {
            b.push((TAU * f * tt).cos());
            b.push((TAU * f * tt).sin());
        }
        b
    };
    let mut ata = vec![vec![0.0; m]; m];
    let mut aty = vec![0.0; m];
    for (&tt, &yy) in t.iter().zip(y) {
        let b = basis(tt);
        for i in 0..m {
            aty[i] += b[i] * yy;
            for j in 0..m {
                ata[i][j] += b[i] * b[j];
            }
        }
    }
    // Gaussian elimination with partial pivoting (m <= 7).
    for c in 0..m {
        let p = (c..m)
            .max_by(|&i, &j| ata[i][c].abs().total_cmp(&ata[j][c].abs()))
            .unwrap();
        ata.swap(c, p);
        aty.swap(c, p);
        for r in c + 1..m {
            let f = ata[r][c] / ata[c][c];
            let (top, rest) = ata.split_at_mut(r);
            for (x, p) in rest[0][c..].iter_mut().zip(&top[c][c..]) {
                *x -= f * p;
            }
            aty[r] -= f * aty[c];
        }
    }
    let mut x = vec![0.0; m];
    for r in (0..m).rev() {
        let s: f64 = (r + 1..m).map(|k| ata[r][k] * x[k]).sum();
        x[r] = (aty[r] - s) / ata[r][r];
    }
    (0..freqs.len())
        .map(|i| x[1 + 2 * i].hypot(x[2 + 2 * i]))
        .collect()
}

fn fmt(v: &[f64]) -> String {
    let s: Vec<String> = v.iter().map(|x| format!("{x:.3e}")).collect();
    format!("[{}]", s.join(", "))
}

fn rms(y: &[f64]) -> f64 {
    let n = y.len().max(1) as f64;
    let mean = y.iter().sum::<f64>() / n;
    (y.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt()
}

/// Indices of samples with t in [t0, t1).
fn window(t: &[f64], t0: f64, t1: f64) -> std::ops::Range<usize> {
    let a = t.partition_point(|&x| x < t0);
    let b = t.partition_point(|&x| x < t1);
    a..b
}

struct Rec {
    t: Vec<f64>,
    y: Vec<f64>,
    ym: Vec<f64>,
    u: Vec<f64>,
}

impl Rec {
    fn new() -> Self {
        Rec {
            t: vec![],
            y: vec![],
            ym: vec![],
            u: vec![],
        }
    }
    fn write(&self, path: &Path) -> Result<()> {
        let mut f = std::io::BufWriter::new(
            std::fs::File::create(path).with_context(|| format!("{}", path.display()))?,
        );
        writeln!(f, "t,y,ym,u")?;
        for i in 0..self.t.len() {
            writeln!(
                f,
                "{},{:e},{:e},{:e}",
                self.t[i], self.y[i], self.ym[i], self.u[i]
            )?;
        }
        Ok(())
    }
    fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("{}", path.display()))?;
        let mut r = Rec::new();
        for line in text.lines().skip(1) {
            let v: Vec<f64> = line
                .split(',')
                .map(|s| s.parse::<f64>())
                .collect::<std::result::Result<_, _>>()?;
            r.t.push(v[0]);
            r.y.push(v[1]);
            r.ym.push(v[2]);
            r.u.push(v[3]);
        }
        Ok(r)
    }
}

fn log(out: &Path, line: &str) -> Result<()> {
    println!("{line}");
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(out.join("results.txt"))?;
    writeln!(f, "{line}")?;
    Ok(())
}

fn plot_run(a: &Args, name: &str) -> Result<()> {
    let base = Rec::read(&a.out.join("baseline.csv"))?;
    let tr = Rec::read(&a.out.join(format!("trial_{name}.csv")))?;
    let png = a
        .png
        .clone()
        .unwrap_or_else(|| a.out.join(format!("phasor_{name}.png")));
    let sd = a.noise.variance.sqrt();
    let t: Vec<f64> = base.t.iter().chain(&tr.t).copied().collect();
    let y: Vec<f64> = base.y.iter().chain(&tr.y).copied().collect();
    let u: Vec<f64> = base.u.iter().chain(&tr.u).copied().collect();
    let (t0, t1) = (t[0], *t.last().unwrap());
    // The RMS about the mean over blocks of one period of the slower mode
    // (8.3 time units) on a log scale shows the decay to the noise level.
    let w = 83usize;
    let block_rms = |v: &[f64]| -> (Vec<f64>, Vec<f64>) {
        let mut tx = vec![];
        let mut ex = vec![];
        for (i, c) in v.chunks_exact(w).enumerate() {
            tx.push(t[i * w + c.len() / 2]);
            ex.push(rms(c));
        }
        (tx, ex)
    };
    let ym: Vec<f64> = base.ym.iter().chain(&tr.ym).copied().collect();
    let (te, ye) = block_rms(&y);
    let (tm, yme) = block_rms(&ym);
    let (tu, ue) = block_rms(&u);
    plot::lines(
        &png,
        &format!(
            "Dynamic phasor on the fast default (M = 0.6), switched on at t = {:.0}",
            tr.t[0]
        ),
        "t (D / a_inf)",
        "RMS over 8.3 time units",
        false,
        true,
        &[
            plot::Curve::new("sensor pressure p (clean)", te, ye),
            plot::Curve::new("sensor as measured (with noise)", tm, yme),
            plot::Curve::new("actuation u", tu, ue),
            plot::Curve::new("noise std", vec![t0, t1], vec![sd, sd]),
        ],
    )?;
    println!("wrote {}", png.display());
    Ok(())
}

fn main() -> Result<()> {
    let a = parse_args()?;
    std::fs::create_dir_all(&a.out)?;
    if let Some(name) = &a.plot {
        return plot_run(&a, name);
    }
    let case = Case::from_file(&a.case)?;
    let mut solver = Solver::new(&case)?;
    let dt = solver.sample_dt();
    let sd = a.noise.variance.sqrt();

    // Baseline: the loop without feedback, so the noise stream (indexed by
    // sample) is the one every trial's controller saw before t_on.
    let mut lp = Loop::new(Forcing::none(1), None, a.noise, None)?;
    lp.check(&solver)?;
    let mut base = Rec::new();
    let t_start = std::time::Instant::now();
    while solver.time() < a.t_switch - 1e-9 {
        let s = lp.step(&mut solver)?;
        base.t.push(s.t);
        base.y.push(s.y[0]);
        base.ym.push(s.y_measured[0]);
        base.u.push(s.plant_input[0]);
        if base.t.len().is_multiple_of(100) {
            println!(
                "baseline t = {:.1}, {:.0} s",
                solver.time(),
                t_start.elapsed().as_secs_f64()
            );
        }
    }
    base.write(&a.out.join("baseline.csv"))?;
    let w = window(&base.t, a.t_switch - a.tail, a.t_switch);
    let lc_rms = rms(&base.y[w.clone()]);
    let lc_amp = amplitudes(&base.t[w.clone()], &base.y[w], &a.watch);
    log(
        &a.out,
        &format!(
            "# baseline to t = {:.2}: rms over last {} = {lc_rms:.4e}, amplitudes at {:?} = {:?}; \
             noise std {sd:.3e}; {:.0} s",
            solver.time(),
            a.tail,
            a.watch,
            lc_amp,
            t_start.elapsed().as_secs_f64()
        ),
    )?;

    let mut done: Vec<String> = vec![];
    loop {
        let text = std::fs::read_to_string(&a.trials)
            .with_context(|| format!("cannot read {}", a.trials.display()))?;
        let file: TrialFile = match toml::from_str(&text) {
            Ok(f) => f,
            Err(e) => {
                eprintln!("{}: {e}; waiting", a.trials.display());
                std::thread::sleep(std::time::Duration::from_secs(15));
                continue;
            }
        };
        let Some(tr) = file.trial.into_iter().find(|t| !done.contains(&t.name)) else {
            std::thread::sleep(std::time::Duration::from_secs(15));
            continue;
        };
        done.push(tr.name.clone());
        if tr.name == "stop" {
            break;
        }
        if let Err(e) = run_trial(&a, &tr, &solver, &base, dt, lc_rms) {
            log(&a.out, &format!("{}: FAILED {e:#}", tr.name))?;
        }
    }
    Ok(())
}

fn run_trial(
    a: &Args,
    tr: &Trial,
    solver0: &Solver,
    base: &Rec,
    dt: f64,
    lc_rms: f64,
) -> Result<()> {
    let t0 = std::time::Instant::now();
    let mut lp = trial_loop(a, tr, solver0, dt)?;
    let mut solver = solver0.clone();
    lp.check(&solver)?;
    replay_baseline(&mut lp, base, a.t_switch)?;
    let r = record_trial(&mut lp, &mut solver, tr.duration)?;
    r.write(&a.out.join(format!("trial_{}.csv", tr.name)))?;
    let n = r.t.len();
    let (ts, te) = (r.t[0], r.t[n - 1]);
    let win = a.tail.min(tr.duration / 2.0);
    let wl = window(&r.t, te - win, te + 1.0);
    let wf = window(&r.t, ts, ts + win);
    let tail_rms = rms(&r.y[wl.clone()]);
    let amp0 = amplitudes(&r.t[wf.clone()], &r.y[wf], &a.watch);
    let amp1 = amplitudes(&r.t[wl.clone()], &r.y[wl.clone()], &a.watch);
    let rate: Vec<f64> = amp0
        .iter()
        .zip(&amp1)
        .map(|(x0, x1)| (x1 / x0).ln() / (tr.duration - win))
        .collect();
    let umax = r.u.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let urms = rms(&r.u[wl.clone()]);
    // First time from which |y - mean| stays below 3 noise std for 10 time
    // units (the mean pressure over the trial's last window).
    let sd = a.noise.variance.sqrt();
    let p_mean = r.y[wl.clone()].iter().sum::<f64>() / wl.len() as f64;
    let t_noise = settled_from(&r, p_mean, 3.0 * sd);
    log(
        &a.out,
        &format!(
            "{}: t {ts:.1}-{te:.1} tail rms {tail_rms:.3e} = {:.3} noise std = {:.4} lc rms; \
             amp first {} last {} rate {}; |u| max {umax:.3e} tail rms {urms:.3e}; \
             |y|<3sd from {t_noise:?}; {:.0} s",
            tr.name,
            tail_rms / sd,
            tail_rms / lc_rms,
            fmt(&amp0),
            fmt(&amp1),
            fmt(&rate),
            t0.elapsed().as_secs_f64()
        ),
    )?;
    Ok(())
}

/// The trial's loop: its feedback (if any) and actuator, the run's noise.
fn trial_loop(a: &Args, tr: &Trial, solver0: &Solver, dt: f64) -> Result<Loop> {
    let fb = match &tr.feedback {
        Some(spec) => Some(spec.build(dt, 1, solver0.n_outputs(), Path::new("."))?),
        None => None,
    };
    let act = if tr.actuator {
        Some(DiscreteActuator::new(ActuatorParams::paper(), dt)?)
    } else {
        None
    };
    Ok(Loop::new(Forcing::none(1), fb, a.noise, act)?)
}

/// Replays the baseline: the controller sees what it would have seen; it
/// must not act before `t_switch`.
fn replay_baseline(lp: &mut Loop, base: &Rec, t_switch: f64) -> Result<()> {
    for (t, y) in base.t.iter().zip(&base.y) {
        let s = lp.compute(*t, vec![*y]);
        if s.plant_input[0] != 0.0 {
            bail!("the controller acts before t = {t_switch} (t_on too early)");
        }
    }
    Ok(())
}

/// The closed loop run on for `duration`, recorded.
fn record_trial(lp: &mut Loop, solver: &mut Solver, duration: f64) -> Result<Rec> {
    let mut r = Rec::new();
    let t_end = solver.time() + duration;
    while solver.time() < t_end - 1e-9 {
        let s = lp.step(solver)?;
        r.t.push(s.t);
        r.y.push(s.y[0]);
        r.ym.push(s.y_measured[0]);
        r.u.push(s.plant_input[0]);
        if !s.y[0].is_finite() {
            bail!("sensor not finite at t = {}", s.t);
        }
    }
    Ok(r)
}

/// The first time from which |y - p_mean| stays below `bound` for 10
/// time units.
fn settled_from(r: &Rec, p_mean: f64, bound: f64) -> Option<f64> {
    let n = r.t.len();
    for i in 0..n {
        let w = window(&r.t, r.t[i], r.t[i] + 10.0);
        if w.end == n {
            break;
        }
        if r.y[w].iter().all(|v| (v - p_mean).abs() < bound) {
            return Some(r.t[i]);
        }
    }
    None
}
