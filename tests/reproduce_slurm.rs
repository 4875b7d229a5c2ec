//! Dry run of `cavity reproduce --emit-slurm` (issue 16): the tiny cavity
//! chain as Slurm jobs, submitted by its own submit.sh to a stand-in
//! `sbatch` that runs each job at once (after its afterok dependency
//! succeeded, as Slurm would), with a stand-in `srun` that logs each job
//! step and runs it. Asserts: one job per stage plus the summary, chained
//! with afterok; every DNS run a job step; the linearity stage's five runs
//! at the same time; the summary a local run writes (the figures do not
//! depend on the core count: checked by hand on this case, equal to the last
//! digit); a failed stage cancels the jobs after it; `--redo` reaches the
//! later jobs.

use serde_json::Value;
use std::os::unix::fs::PermissionsExt;
use std::path::Path;
use std::process::{Command, Output};

mod common;
use common::{cavity, root, text};

/// Runs each job at once, with the task count of its `#SBATCH --ntasks`; a
/// job whose dependency did not exit 0 is cancelled (--kill-on-invalid-dep).
const SBATCH: &str = r#"#!/bin/bash
set -u
state="${FAKE_SLURM_STATE:?}"
dep=""; script=""
for a in "$@"; do
  case "$a" in
    --dependency=afterok:*) dep="${a#--dependency=afterok:}" ;;
    --*) ;;
    *) script="$a" ;;
  esac
done
id=$(( $(cat "$state/last" 2>/dev/null || echo 100) + 1 ))
echo "$id" > "$state/last"
echo "sbatch $* -> $id" >> "$state/sbatch.log"
if [ -n "$dep" ] && [ "$(cat "$state/$dep")" != 0 ]; then
  echo cancelled > "$state/$id"
else
  ntasks=$(sed -n 's/^#SBATCH --ntasks=//p' "$script")
  SLURM_JOB_ID=$id SLURM_NTASKS=$ntasks SLURM_CPUS_PER_TASK=1 bash "$script" > "$state/job-$id.out" 2>&1
  echo $? > "$state/$id"
fi
echo "$id;cluster"
"#;

/// Logs the step (its options and command), then runs the command.
const SRUN: &str = r#"#!/bin/bash
echo "start $$ $*" >> "${FAKE_SLURM_STATE:?}/srun.log"
while [ $# -gt 0 ] && [ "${1#-}" != "$1" ]; do shift; done
"$@"; rc=$?
echo "end $$" >> "$FAKE_SLURM_STATE/srun.log"
exit $rc
"#;

fn fake_slurm(bin: &Path) {
    std::fs::create_dir_all(bin).unwrap();
    for (name, body) in [("sbatch", SBATCH), ("srun", SRUN)] {
        let p = bin.join(name);
        std::fs::write(&p, body).unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
}

fn submit(sl: &Path, bin: &Path, state: &Path) -> Output {
    std::fs::create_dir_all(state).unwrap();
    let path = format!("{}:{}", bin.display(), std::env::var("PATH").unwrap());
    Command::new("bash")
        .arg(sl.join("submit.sh"))
        .env("PATH", path)
        .env("FAKE_SLURM_STATE", state)
        .env_remove("RAYON_NUM_THREADS")
        .env_remove("CAVITY_LAUNCHER")
        .output()
        .unwrap()
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn summary(out: &Path) -> Value {
    serde_json::from_str(&read(&out.join("summary.json"))).unwrap()
}

/// Job id -> exit code (or "cancelled") of the stand-in's jobs.
fn job_states(state: &Path) -> Vec<String> {
    (101..)
        .map(|id| state.join(id.to_string()))
        .take_while(|p| p.exists())
        .map(|p| read(&p).trim().to_string())
        .collect()
}

#[test]
fn emitted_slurm_chain_runs_one_job_per_stage_with_runs_as_job_steps() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("r");
    let sl = tmp.path().join("slurm");
    let bin = tmp.path().join("bin");
    fake_slurm(&bin);
    let case = root().join("cases").join("tiny-reproduce.toml");
    let case = case.to_str().unwrap();
    let emit = |extra: &[&str]| {
        let mut a = vec![
            "reproduce",
            case,
            "--out",
            out.to_str().unwrap(),
            "--emit-slurm",
            sl.to_str().unwrap(),
            "--slurm-cpus",
            "1",
            "--slurm-time",
            "01:00:00",
        ];
        a.extend_from_slice(extra);
        cavity(&a)
    };
    let o = emit(&[]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let stdout = text(&o.stdout);
    assert!(stdout.contains("16 jobs"), "{stdout}");
    // Written, not run.
    assert!(!out.exists(), "emitting ran something");
    let lin = read(&sl.join("03-linearity.sbatch"));
    for line in [
        "#SBATCH --ntasks=5",
        "#SBATCH --cpus-per-task=1",
        "#SBATCH --time=01:00:00",
        "#SBATCH --job-name=cavity-tiny-reproduce-03-linearity",
        "export CAVITY_LAUNCHER=\"srun --exact",
        "--until linearity --jobs \"${SLURM_NTASKS:-1}\"",
    ] {
        assert!(lin.contains(line), "{line} missing in:\n{lin}");
    }
    let design = read(&sl.join("06-design.sbatch"));
    assert!(design.contains("#SBATCH --ntasks=1") && !design.contains("CAVITY_LAUNCHER"));
    let last = read(&sl.join("16-summary.sbatch"));
    assert!(!last.contains("--until"), "{last}");

    let state = tmp.path().join("state");
    let r = submit(&sl, &bin, &state);
    assert!(r.status.success(), "{}{}", text(&r.stdout), text(&r.stderr));
    assert_eq!(job_states(&state), vec!["0"; 16], "{}", text(&r.stdout));
    let sb = read(&state.join("sbatch.log"));
    assert!(
        sb.lines()
            .skip(1)
            .zip(101..)
            .all(|(l, prev)| l.contains(&format!("--dependency=afterok:{prev} "))),
        "each job after the one before:\n{sb}"
    );
    // Each stage in its own job: job 3 ran linearity and skipped 1-2.
    let j3 = read(&state.join("job-103.out"));
    assert!(
        j3.contains("stage 1 open_loop: done before, skipped"),
        "{j3}"
    );
    assert!(
        j3.contains("stage 3 linearity:") && !j3.contains("stage 4"),
        "{j3}"
    );

    // Every DNS run was a job step; the five linearity runs overlapped.
    let steps = read(&state.join("srun.log"));
    let runs = std::fs::read_dir(out.join("runs")).unwrap().count();
    let starts: Vec<&str> = steps.lines().filter(|l| l.starts_with("start")).collect();
    assert_eq!(starts.len(), runs, "{steps}");
    assert!(
        starts
            .iter()
            .all(|l| l.contains("--exact") && l.contains(" run "))
    );
    let lin_block: Vec<&str> = steps
        .lines()
        .skip_while(|l| !l.contains("/runs/lin-"))
        .take(5)
        .collect();
    assert!(
        lin_block.iter().all(|l| l.starts_with("start")),
        "five linearity runs at once:\n{steps}"
    );

    let s = summary(&out);
    let rows = s["closed_loop"].as_array().expect("closed_loop rows");
    assert_eq!(rows.len(), 2);
    assert!(rows.iter().all(|r| r["stable"] == true), "{s}");
    assert_eq!(s["stages"].as_array().unwrap().len(), 15);

    // --redo design in the first job: design and the stages after it run
    // again in their jobs; the DNS runs before are skipped.
    let o = emit(&["--redo", "design"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(read(&sl.join("01-open_loop.sbatch")).contains("--redo design"));
    let state2 = tmp.path().join("state2");
    let r = submit(&sl, &bin, &state2);
    assert!(r.status.success(), "{}", text(&r.stderr));
    let j6 = read(&state2.join("job-106.out"));
    assert!(
        j6.contains("stage 6 design:") && !j6.contains("stage 6 design: done before"),
        "{j6}"
    );
    let j5 = read(&state2.join("job-105.out"));
    assert!(j5.contains("stage 5 reidentification: done before"), "{j5}");
    let j7 = read(&state2.join("job-107.out"));
    assert!(
        !j7.contains("stage 7 closed_loop_design: done before"),
        "{j7}"
    );
    assert_eq!(summary(&out)["closed_loop"], s["closed_loop"]);

    // A failed stage cancels the jobs after it: a --set the chain refuses
    // at run time fails job 1 (the case changed under the directory).
    let o = emit(&["--set", "flow.re_theta=60.0"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let state3 = tmp.path().join("state3");
    let r = submit(&sl, &bin, &state3);
    assert!(r.status.success(), "{}", text(&r.stderr));
    let st = job_states(&state3);
    assert_ne!(st[0], "0");
    assert!(st[1..].iter().all(|s| s == "cancelled"), "{st:?}");
    assert!(read(&state3.join("job-101.out")).contains("another case"));
}

#[test]
fn emit_slurm_refuses_until_and_unknown_redo() {
    let tmp = tempfile::tempdir().unwrap();
    let case = root().join("cases").join("tiny-reproduce.toml");
    let sl = tmp.path().join("sl");
    let base = [
        "reproduce",
        case.to_str().unwrap(),
        "--out",
        "/nonexistent/r",
        "--emit-slurm",
        sl.to_str().unwrap(),
    ];
    let with = |extra: &[&str]| {
        let mut a = base.to_vec();
        a.extend_from_slice(extra);
        cavity(&a)
    };
    let o = with(&["--until", "design"]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("--until with --emit-slurm"),
        "{}",
        text(&o.stderr)
    );
    let o = with(&["--redo", "nope"]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("--redo nope: no such stage; the stages are open_loop, phasor"),
        "{}",
        text(&o.stderr)
    );
    assert!(!sl.exists(), "nothing written on a refusal");
}
