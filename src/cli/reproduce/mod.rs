//! `cavity reproduce CASE.toml --out DIR [--quick] [--set k=v]... [--redo STAGE]...
//! [--until STAGE] [--jobs N] [--emit-slurm SDIR]`: a paper section end to
//! end, as a list of resumable stages (the chains and their stage runner are
//! `cavity::workflow::chains`; the Slurm jobs `cavity::workflow::slurm`).

use ::cavity::workflow::case::PlantKind;
use ::cavity::workflow::chains::{Selection, Stage, cavity, rijke};
use ::cavity::workflow::out_lock::{OutLock, command_line};
use ::cavity::workflow::signals;
use ::cavity::workflow::slurm::{ChainJob, Cluster, emit_chain, quote, task_cap};
use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct Args {
    /// Case file (a Rijke tube case has `plant = "rijke"`).
    pub case: PathBuf,
    /// Output directory (created; a rerun into it resumes).
    #[arg(long)]
    pub out: PathBuf,
    /// Shorter records and a coarser length sweep (for tests).
    #[arg(long)]
    pub quick: bool,
    /// Override a case key: --set length_mm=900 (repeatable).
    #[arg(long = "set")]
    pub set: Vec<String>,
    /// Rerun this stage and all later ones even if done (repeatable).
    #[arg(long)]
    pub redo: Vec<String>,
    /// Stop after this stage (the stages before it run or are skipped as
    /// usual): one stage per process, as the --emit-slurm jobs do.
    #[arg(long, value_name = "STAGE")]
    pub until: Option<String>,
    /// Cavity chain: DNS runs at a time, instead of `[reproduce] jobs`
    /// (results do not depend on it, and a DIR made with another count
    /// resumes). With --emit-slurm: the most tasks (DNS runs at once) a
    /// stage's job asks for; the jobs also fit what `sinfo` reports.
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
    /// LQG control weight qu (J = sum y^2 + qu u^2); default: the chain's
    /// setting (cavity: the paper's 2.5e-3; Rijke: 1e4, see README).
    #[arg(long)]
    pub qu: Option<f64>,
    /// Write the chain as Slurm jobs into this directory instead of running
    /// it: one job per stage (its DNS runs in parallel, as job steps),
    /// chained with afterok, and a last one for the summary; submit with
    /// `bash SDIR/submit.sh`, follow with `bash SDIR/status.sh`. A job asks
    /// for the stage's runs as tasks, at most --jobs and what `sinfo`
    /// says the partition runs at once; a --slurm-cpus larger than every
    /// node is refused.
    #[arg(long, value_name = "SDIR")]
    pub emit_slurm: Option<PathBuf>,
    #[command(flatten)]
    pub slurm: crate::cli::SlurmArgs,
}

pub fn run(args: Args) -> Result<()> {
    if args.emit_slurm.is_some() {
        return run_locked(args);
    }
    let out = args.out.clone();
    let created = !out.exists();
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let lock = OutLock::acquire(&args.out);
    let Ok(lock) = lock else {
        if created {
            let _ = std::fs::remove_dir(&args.out);
        }
        return lock.map(drop);
    };
    // A last signal (or one during an in-process stage, which does not
    // stop at a boundary) ends the chain at once: say how to resume.
    signals::install()?;
    let _last_words = signals::on_last_signal(|sig| {
        eprintln!(
            "reproduce: ended by SIG{}; every finished stage is kept: resume with the same \
             command: {}",
            signals::name(sig),
            command_line()
        )
    });
    let res = run_locked(args);
    drop(lock);
    if created && res.is_err() {
        // A refused chain (a bad case, say) leaves no empty DIR behind
        // (remove_dir removes only an empty one).
        let _ = std::fs::remove_dir(&out);
    }
    match (&res, signals::requested()) {
        (Err(e), Some(sig)) => bail!(
            "reproduce interrupted by SIG{} ({e:#}): the DNS runs that were going stopped at \
             their checkpoints; resume with the same command: {}",
            signals::name(sig),
            command_line()
        ),
        _ => res,
    }
}

fn run_locked(args: Args) -> Result<()> {
    let origin = args.case.display().to_string();
    let text = std::fs::read_to_string(&args.case)
        .with_context(|| format!("{origin}: cannot read the case file"))?;
    if args.jobs == Some(0) {
        bail!("--jobs 0: expected at least 1 DNS run at a time");
    }
    let sel = Selection {
        redo: args.redo.clone(),
        until: args.until.clone(),
    };
    match PlantKind::of_text(&text) {
        PlantKind::Rijke => {
            if args.jobs.is_some() {
                bail!("--jobs: the Rijke chain runs in one process; it has no DNS runs to share");
            }
            let mut chain = rijke::Chain::load(&args.case, &text, &args.set, args.quick)?;
            if let Some(qu) = args.qu {
                chain.s.qu = qu;
            }
            match &args.emit_slurm {
                Some(sd) => emit(&args, sd, &chain, &rijke::stages()),
                None => chain.run(&args.out, &sel).map(drop),
            }
        }
        PlantKind::Cavity => {
            let mut chain = cavity::Chain::load(&args.case, &text, &args.set, args.quick)?;
            if let Some(qu) = args.qu {
                chain.s.qu = qu;
            }
            if let Some(j) = args.jobs {
                chain.s.jobs = j;
            }
            match &args.emit_slurm {
                Some(sd) => emit(&args, sd, &chain, &cavity::stages()),
                None => chain.run(&args.out, &sel).map(drop),
            }
        }
    }
}

fn absolute(p: &Path) -> Result<PathBuf> {
    std::path::absolute(p).with_context(|| format!("cannot resolve {}", p.display()))
}

/// Writes the chain's Slurm jobs (see `cavity::workflow::slurm`).
fn emit<C>(args: &Args, sdir: &Path, chain: &C, stages: &[Stage<C>]) -> Result<()> {
    if args.until.is_some() {
        bail!("--until with --emit-slurm: the jobs run every stage, one each");
    }
    Selection {
        redo: args.redo.clone(),
        until: None,
    }
    .check(stages)?;
    let exe = std::env::current_exe().context("cannot find the cavity executable")?;
    let mut base = format!(
        "{} reproduce {} --out {}",
        quote(&exe.display().to_string()),
        quote(&absolute(&args.case)?.display().to_string()),
        quote(&absolute(&args.out)?.display().to_string())
    );
    for s in &args.set {
        base.push_str(&format!(" --set {}", quote(s)));
    }
    if let Some(qu) = args.qu {
        base.push_str(&format!(" --qu {qu:e}"));
    }
    if args.quick {
        base.push_str(" --quick");
    }
    let mut jobs: Vec<ChainJob> = stages
        .iter()
        .enumerate()
        .map(|(i, st)| {
            let mut command = format!("{base} --until {}", st.name);
            // --redo in the first job only: it removes the markers from that
            // stage on, so the later jobs run those stages again.
            if i == 0 {
                for r in &args.redo {
                    command.push_str(&format!(" --redo {r}"));
                }
            }
            ChainJob {
                name: st.name.to_string(),
                width: (st.width)(chain),
                command,
            }
        })
        .collect();
    jobs.push(ChainJob {
        name: "summary".into(),
        width: 0,
        command: base,
    });
    let opt = args.slurm.options(&args.case, "")?;
    // Job sizes fit the cluster: a job of more tasks than it runs at once
    // pends for ever (reason PartitionConfig).
    let cap = task_cap(
        opt.cpus,
        args.jobs,
        &Cluster::query(opt.partition.as_deref()),
    )?;
    let what = format!(
        "cavity reproduce {} into {}",
        args.case.display(),
        args.out.display()
    );
    let written = emit_chain(sdir, &what, &jobs, &opt, cap.cap)?;
    for p in &written {
        println!("wrote {}", p.display());
    }
    let tasks: Vec<String> = jobs
        .iter()
        .map(|j| format!("{} {}", j.name, j.tasks(cap.cap)))
        .collect();
    println!(
        "{} jobs (tasks of {} cores each: {}; {}); submit with: bash {}",
        jobs.len(),
        opt.cpus,
        tasks.join(", "),
        cap.reason,
        written[0].display()
    );
    Ok(())
}
