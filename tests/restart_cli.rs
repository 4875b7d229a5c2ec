//! `cavity run` around the numerics: exact restart with a controller in the
//! loop, refusal of another case's checkpoint, SIGTERM, blow-ups, snapshots
//! with their XDMF index, and controller files that do not fit the case.

use cavity_control::TimeSeries;
use std::path::{Path, PathBuf};
use std::process::Command;

mod common;
use common::{cavity, root, text};

/// The tiny case with everything in the loop: noise, actuator, band-limited
/// noise forcing and a phase-shift feedback switched on at t = 0.5.
const LOOP: &str = r#"
[output]
check_every = 10
checkpoint_dt = 0.35
snapshot_dt = 0.5

[control.noise]
variance = 1e-8
seed = 11

[control.actuator]
gain = 1.0
omega = 6.28
zeta = 0.3

[control.forcing]
amplitude = 1.0
components = [{ kind = "white_noise", std = 0.005, band = [0.5, 5.0], seed = 5, duration = 20.0 }]

[control.feedback]
kind = "phase_shift"
gain = 0.05
delay = 2.5
t_on = 0.5
"#;

/// Writes the tiny case with `extra` tables (its [output] replaced) to dir.
fn case_with(dir: &Path, extra: &str) -> PathBuf {
    let tiny = std::fs::read_to_string(root().join("cases/tiny.toml")).unwrap();
    let base = tiny.split("[output]").next().unwrap().to_string();
    let p = dir.join("case.toml");
    std::fs::write(&p, format!("{base}{extra}")).unwrap();
    p
}

fn run_ok(args: &[&str]) -> String {
    let out = cavity(args);
    assert!(out.status.success(), "{args:?}: {}", text(&out.stderr));
    text(&out.stderr)
}

fn str_attr(f: &hdf5::File, name: &str) -> String {
    f.attr(name)
        .unwrap()
        .read_scalar::<hdf5::types::VarLenUnicode>()
        .unwrap()
        .as_str()
        .to_string()
}

/// Every dataset of a file (recursively) as raw f64 bits.
fn all_data(path: &Path) -> Vec<(String, Vec<u64>)> {
    fn walk(g: &hdf5::Group, out: &mut Vec<(String, Vec<u64>)>) {
        for d in g.datasets().unwrap() {
            let v: Vec<f64> = d.read_raw().unwrap();
            out.push((d.name(), v.iter().map(|x| x.to_bits()).collect()));
        }
        for sub in g.groups().unwrap() {
            walk(&sub, out);
        }
    }
    let f = hdf5::File::open(path).unwrap();
    let mut out = Vec::new();
    walk(&f, &mut out);
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

fn steps_per_sample(case: &Path) -> u64 {
    let c = cavity(&["check", "--json", case.to_str().unwrap()]);
    let v: serde_json::Value = serde_json::from_slice(&c.stdout).unwrap();
    v["derived"]["steps_per_sample"].as_u64().unwrap()
}

#[test]
fn restart_continues_bit_for_bit_with_the_loop_running() {
    let dir = tempfile::tempdir().unwrap();
    let case = case_with(dir.path(), LOOP);
    let c = case.to_str().unwrap();
    let spp = steps_per_sample(&case);
    // N a whole number of samples, and N + 2 (a restart inside a sampling
    // interval, with the held input in the checkpoint).
    for n in [30 * spp, 30 * spp + 2] {
        let one = dir.path().join(format!("one_{n}"));
        let two = dir.path().join(format!("two_{n}"));
        let (o, t) = (one.to_str().unwrap(), two.to_str().unwrap());
        let twice = (2 * n).to_string();
        let once = n.to_string();
        run_ok(&["run", c, "--out", o, "--steps", &twice]);
        run_ok(&["run", c, "--out", t, "--steps", &once]);
        let ck = two.join("checkpoint.h5");
        let f = hdf5::File::open(&ck).unwrap();
        assert_eq!(f.attr("step").unwrap().read_scalar::<u64>().unwrap(), n);
        drop(f);
        let log = run_ok(&[
            "run",
            c,
            "--out",
            t,
            "--steps",
            &once,
            "--restart",
            ck.to_str().unwrap(),
        ]);
        assert!(log.contains(&format!("to step {}", 2 * n)), "{log}");
        // Identical probe records (every dataset, bit for bit) and final fields.
        let (a, b) = (
            all_data(&one.join("probes.h5")),
            all_data(&two.join("probes.h5")),
        );
        assert_eq!(
            a.iter().map(|d| d.0.as_str()).collect::<Vec<_>>(),
            [
                "/a",
                "/probe_position",
                "/time",
                "/u",
                "/uf",
                "/uw",
                "/y",
                "/y_clean"
            ]
        );
        assert!(a == b, "probe records differ (n = {n})");
        let (a, b) = (
            all_data(&one.join("checkpoint.h5")),
            all_data(&two.join("checkpoint.h5")),
        );
        assert_eq!(a.len(), 8, "two blocks x four conserved variables");
        assert!(a == b, "final fields differ (n = {n})");
        let fa = hdf5::File::open(one.join("checkpoint.h5")).unwrap();
        let fb = hdf5::File::open(two.join("checkpoint.h5")).unwrap();
        assert_eq!(str_attr(&fa, "loop_state"), str_attr(&fb, "loop_state"));
        // The record is the closed-loop layout identify reads, and the loop
        // really ran: forcing, feedback after t_on, noise, the actuator.
        let ts = TimeSeries::read(one.join("probes.h5")).unwrap();
        assert!(ts.is_closed_loop());
        assert_eq!(ts.len() as u64, (2 * n) / spp + 1);
        assert_eq!(ts.meta.status.as_deref(), Some("complete"));
        let uf = ts.uf.as_ref().unwrap();
        let uw = ts.uw.as_ref().unwrap();
        for (k, t) in ts.time.iter().enumerate() {
            if *t < 0.5 - 1e-9 {
                assert_eq!(uf[[k, 0]], 0.0, "feedback before t_on at t = {t}");
            }
        }
        assert!(uf.iter().filter(|v| **v != 0.0).count() > 10);
        assert!(uw.iter().filter(|v| **v != 0.0).count() > 10);
        let fy = hdf5::File::open(one.join("probes.h5")).unwrap();
        let y_clean = fy.dataset("y_clean").unwrap().read_2d::<f64>().unwrap();
        assert!(y_clean != ts.y, "the measured y carries the noise");
    }
}

#[test]
fn sigterm_checkpoints_and_the_run_resumes_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let case = case_with(dir.path(), LOOP);
    let c = case.to_str().unwrap();
    let two = dir.path().join("two");
    let child = Command::new(env!("CARGO_BIN_EXE_cavity"))
        .args([
            "run",
            c,
            "--out",
            two.to_str().unwrap(),
            "--steps",
            "100000000",
        ])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Let it run past its first checkpoints, then ask it to stop.
    let t0 = std::time::Instant::now();
    while !two.join("checkpoint.h5").exists() && t0.elapsed().as_secs() < 30 {
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    std::thread::sleep(std::time::Duration::from_millis(300));
    let kill = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let out = child.wait_with_output().unwrap();
    let err = text(&out.stderr);
    assert!(!out.status.success(), "an interrupted run must fail: {err}");
    // Issue 14: the whole command, --out included.
    let resume = format!(
        "continue with: cavity run {} --out {} --restart {}",
        two.join("case.toml").display(),
        two.display(),
        two.join("checkpoint.h5").display()
    );
    assert!(
        err.contains("interrupted at step") && err.contains(&resume),
        "{err}"
    );
    let f = hdf5::File::open(two.join("checkpoint.h5")).unwrap();
    let k = f.attr("step").unwrap().read_scalar::<u64>().unwrap();
    drop(f);
    let p = hdf5::File::open(two.join("probes.h5")).unwrap();
    assert_eq!(str_attr(&p, "status"), format!("interrupted at step {k}"));
    drop(p);
    eprintln!("interrupted at step {k}");
    // Resume for 37 more steps; the same total in one go must agree.
    let ck = two.join("checkpoint.h5");
    run_ok(&[
        "run",
        c,
        "--out",
        two.to_str().unwrap(),
        "--steps",
        "37",
        "--restart",
        ck.to_str().unwrap(),
    ]);
    let one = dir.path().join("one");
    run_ok(&[
        "run",
        c,
        "--out",
        one.to_str().unwrap(),
        "--steps",
        &(k + 37).to_string(),
    ]);
    assert!(all_data(&one.join("probes.h5")) == all_data(&two.join("probes.h5")));
    assert!(all_data(&one.join("checkpoint.h5")) == all_data(&two.join("checkpoint.h5")));
}

#[test]
fn restart_refuses_a_checkpoint_of_another_case() {
    let dir = tempfile::tempdir().unwrap();
    let case = case_with(dir.path(), LOOP);
    let c = case.to_str().unwrap();
    let o = dir.path().join("out");
    run_ok(&["run", c, "--out", o.to_str().unwrap(), "--steps", "20"]);
    let ck = o.join("checkpoint.h5");
    let before = all_data(&o.join("probes.h5"));
    let out = cavity(&[
        "run",
        c,
        "--out",
        o.to_str().unwrap(),
        "--restart",
        ck.to_str().unwrap(),
        "--set",
        "flow.mach=0.5",
    ]);
    assert!(!out.status.success());
    let e = text(&out.stderr);
    assert!(
        e.contains("checkpoint.h5") && e.contains("different case") && e.contains("[flow]"),
        "{e}"
    );
    assert!(
        before == all_data(&o.join("probes.h5")),
        "the record was touched"
    );
    // Extending the run (a later t_end, other output cadences) is allowed.
    run_ok(&[
        "run",
        c,
        "--out",
        o.to_str().unwrap(),
        "--restart",
        ck.to_str().unwrap(),
        "--steps",
        "5",
        "--set",
        "time.t_end=50.0",
        "--set",
        "output.checkpoint_dt=1.0",
    ]);
    let elsewhere = dir.path().join("elsewhere");
    let out = cavity(&[
        "run",
        c,
        "--out",
        elsewhere.to_str().unwrap(),
        "--restart",
        case.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("case.toml"),
        "{}",
        text(&out.stderr)
    );
    assert!(!elsewhere.exists());
}

#[test]
fn a_blow_up_stops_with_a_diagnostic_and_keeps_the_last_good_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    // An absurd kick of the body force at t = 0.3 (the actuator's peak is 1
    // in the shear layer): the flow there goes far supersonic within one
    // sampling interval and the run must stop, not write garbage.
    let case = case_with(
        dir.path(),
        "[output]\ncheck_every = 2\ncheckpoint_dt = 0.1\n\n[control.forcing]\n\
         components = [{ kind = \"impulse\", amplitude = 1e4, t_start = 0.3 }]\n",
    );
    let o = dir.path().join("out");
    let out = cavity(&[
        "run",
        case.to_str().unwrap(),
        "--out",
        o.to_str().unwrap(),
        "--steps",
        "5000",
    ]);
    let e = text(&out.stderr);
    assert!(!out.status.success(), "{e}");
    assert!(
        e.contains("blow-up") && e.contains("in block") && e.contains("(i = "),
        "{e}"
    );
    let p = hdf5::File::open(o.join("probes.h5")).unwrap();
    let status = str_attr(&p, "status");
    assert!(status.starts_with("failed: blow-up at t = "), "{status}");
    let ck = hdf5::File::open(o.join("checkpoint.h5")).unwrap();
    let k = ck.attr("step").unwrap().read_scalar::<u64>().unwrap();
    eprintln!("{status}; last checkpoint at step {k}");
    for d in ["upper/rho", "upper/rho_E", "cavity/rho", "cavity/rho_E"] {
        let v: Vec<f64> = ck.dataset(d).unwrap().read_raw().unwrap();
        assert!(
            v.iter().all(|x| x.is_finite() && *x > 0.0),
            "{d} in the kept checkpoint"
        );
    }
}

/// Tags of an XML text, checked to nest; returns (name, attributes) of
/// each opening tag and the text inside each DataItem.
fn xml_tags(s: &str) -> (Vec<(String, String)>, Vec<String>) {
    let mut stack: Vec<String> = Vec::new();
    let mut tags = Vec::new();
    let mut items = Vec::new();
    let mut rest = s;
    while let Some(i) = rest.find('<') {
        let j = rest[i..].find('>').expect("unclosed tag") + i;
        let tag = &rest[i + 1..j];
        let after = &rest[j + 1..];
        if tag.starts_with('?') || tag.starts_with('!') {
        } else if let Some(name) = tag.strip_prefix('/') {
            assert_eq!(
                stack.pop().as_deref(),
                Some(name.trim()),
                "badly nested XML"
            );
        } else {
            let self_closing = tag.ends_with('/');
            let body = tag.trim_end_matches('/');
            let (name, attrs) = body.split_once(' ').unwrap_or((body, ""));
            tags.push((name.to_string(), attrs.to_string()));
            if name == "DataItem" {
                items.push(after[..after.find('<').unwrap()].trim().to_string());
            }
            if !self_closing {
                stack.push(name.to_string());
            }
        }
        rest = after;
    }
    assert!(stack.is_empty(), "unclosed elements {stack:?}");
    (tags, items)
}

#[test]
fn snapshots_and_their_xdmf_index() {
    let dir = tempfile::tempdir().unwrap();
    let case = case_with(dir.path(), "[output]\nsnapshot_dt = 0.25\n");
    let spp = steps_per_sample(&case);
    let o = dir.path().join("out");
    let steps = 12 * spp; // t = 0.6: snapshots at t = 0, 0.25, 0.5
    run_ok(&[
        "run",
        case.to_str().unwrap(),
        "--out",
        o.to_str().unwrap(),
        "--steps",
        &steps.to_string(),
    ]);
    let xdmf = std::fs::read_to_string(o.join("fields.xdmf")).unwrap();
    let (tags, items) = xml_tags(&xdmf);
    assert_eq!(tags[0].0, "Xdmf");
    assert!(tags[0].1.contains(r#"Version="3.0""#));
    let count = |pat: &str| tags.iter().filter(|t| t.1.contains(pat)).count();
    assert_eq!(count(r#"CollectionType="Temporal""#), 1);
    assert_eq!(count(r#"CollectionType="Spatial""#), 3);
    assert_eq!(tags.iter().filter(|t| t.0 == "Time").count(), 3);
    assert_eq!(
        count(r#"TopologyType="2DSMesh""#),
        6,
        "two blocks per snapshot"
    );
    assert_eq!(count(r#"GeometryType="X_Y""#), 6);
    let files: Vec<_> = std::fs::read_dir(o.join("snapshots")).unwrap().collect();
    assert_eq!(files.len(), 3);
    // Every DataItem names an existing dataset of the stated dimensions.
    let dims: Vec<String> = tags
        .iter()
        .filter(|t| t.0 == "DataItem")
        .map(|t| t.1.split('"').nth(1).unwrap().to_string())
        .collect();
    assert_eq!(items.len(), 3 * 2 * 9);
    for (item, dim) in items.iter().zip(&dims) {
        let (file, ds) = item.split_once(':').unwrap();
        let f = hdf5::File::open(o.join(file)).unwrap();
        let shape = f.dataset(ds).unwrap().shape();
        let want: Vec<usize> = dim.split(' ').map(|d| d.parse().unwrap()).collect();
        assert_eq!(shape, want, "{item}");
    }
    let f = hdf5::File::open(o.join("snapshots/snap_0.h5")).unwrap();
    assert_eq!(f.attr("time").unwrap().read_scalar::<f64>().unwrap(), 0.0);
    assert!(str_attr(&f, "case").contains("re_theta = 56.8"));
    assert!(str_attr(&f, "program").starts_with("cavity "));
    assert!(str_attr(&f, "units").contains("lengths by D"));
    // The initial state: ambient pressure 1/gamma and T = 1 in the cavity.
    let p = f.dataset("cavity/p").unwrap().read_2d::<f64>().unwrap();
    assert!(p.iter().all(|v| (v - 1.0 / 1.4).abs() < 1e-12));
}

#[test]
fn controller_files_that_do_not_fit_are_refused_before_the_run() {
    use cavity_control::controller_io::ControllerFile;
    use cavity_control::lqg::{self, LqgOptions};
    use cavity_control::lti::StateSpace;
    use ndarray::array;
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, c: ndarray::Array2<f64>, dt: f64| {
        let q = c.nrows();
        let model = StateSpace::new(
            array![[0.9, 0.3], [-0.3, 0.9]],
            array![[0.0], [1.0]],
            c,
            ndarray::Array2::zeros((q, 1)),
            dt,
        )
        .unwrap();
        let opt = LqgOptions::new(1e-2, 1e-3);
        let design = lqg::design(&model, &opt).unwrap();
        let mut cf = ControllerFile::from_design(&design, &opt, "model.h5");
        // The design of a two-output model holds transposed (non-standard
        // layout) matrices that the HDF5 writer refuses; copy them.
        if let cavity_control::controller_io::DesignRecord::Lqg { k, l, x, y, .. } = &mut cf.design
        {
            for m in [k, l, x, y] {
                *m = m.as_standard_layout().to_owned();
            }
        }
        let c = &mut cf.controller;
        for m in [&mut c.a, &mut c.b, &mut c.c, &mut c.d] {
            *m = m.as_standard_layout().to_owned();
        }
        cf.write(dir.path().join(name)).unwrap();
    };
    // tiny.toml samples every 0.05 and has one probe (the sensor).
    write("ctrl_dt_0.1.h5", array![[1.0, 0.0]], 0.1);
    write("ctrl_two_sensors.h5", array![[1.0, 0.0], [0.0, 1.0]], 0.05);
    write("ctrl_good.h5", array![[1.0, 0.0]], 0.05);
    let tiny = std::fs::read_to_string(root().join("cases/tiny.toml")).unwrap();
    let bad = root().join("tests/bad_cases/controllers");
    let mut seen = 0;
    for e in std::fs::read_dir(&bad).unwrap() {
        let src = e.unwrap().path();
        let body = std::fs::read_to_string(&src).unwrap();
        let expect: Vec<String> = body
            .lines()
            .find_map(|l| l.strip_prefix("# expect: "))
            .unwrap()
            .split('|')
            .map(str::to_string)
            .collect();
        let case = dir.path().join(src.file_name().unwrap());
        std::fs::write(&case, format!("{tiny}\n{body}")).unwrap();
        let o = dir.path().join("out");
        let out = cavity(&["run", case.to_str().unwrap(), "--out", o.to_str().unwrap()]);
        let err = text(&out.stderr);
        assert!(!out.status.success(), "{} was accepted", src.display());
        for w in expect.iter() {
            assert!(err.contains(w), "{}: {err:?} lacks {w:?}", src.display());
        }
        assert!(!o.exists(), "a refused run left output");
        // `cavity check` opens the controller file too.
        let out = cavity(&["check", case.to_str().unwrap()]);
        let err = text(&out.stderr);
        assert!(!out.status.success(), "check accepted {}", src.display());
        for w in expect.iter() {
            assert!(
                err.contains(w),
                "check {}: {err:?} lacks {w:?}",
                src.display()
            );
        }
        seen += 1;
    }
    assert!(seen >= 2);
    // The controller that fits runs in the loop.
    let case = dir.path().join("good.toml");
    std::fs::write(
        &case,
        format!("{tiny}\n[control.feedback]\nkind = \"lti\"\nfile = \"ctrl_good.h5\"\n"),
    )
    .unwrap();
    let o = dir.path().join("good");
    run_ok(&[
        "run",
        case.to_str().unwrap(),
        "--out",
        o.to_str().unwrap(),
        "--steps",
        "20",
    ]);
    let ts = TimeSeries::read(o.join("probes.h5")).unwrap();
    assert!(ts.uf.unwrap().iter().any(|v| *v != 0.0));
}

/// `--initial CKPT`: a new run (t = 0, fresh loop and record) from another
/// run's flow. The solver has no explicit time dependence, so without a
/// controller the branch must reproduce the restarted run's probe record
/// bit for bit (shifted in time); with another [control] it is accepted,
/// with another flow refused before anything is written.
#[test]
fn initial_starts_a_new_run_from_another_runs_flow() {
    let dir = tempfile::tempdir().unwrap();
    let plain = case_with(dir.path(), "[output]\ncheck_every = 10\n");
    let p = plain.to_str().unwrap();
    let a = dir.path().join("a");
    run_ok(&["run", p, "--out", a.to_str().unwrap(), "--steps", "100"]);
    let ck = a.join("checkpoint.h5");
    let b = dir.path().join("b");
    run_ok(&[
        "run",
        p,
        "--out",
        b.to_str().unwrap(),
        "--initial",
        ck.to_str().unwrap(),
        "--steps",
        "60",
    ]);
    let ta = TimeSeries::read(a.join("probes.h5")).unwrap();
    let t0 = ta.time[ta.time.len() - 1];
    // Continue run a itself by 60 steps: the reference.
    run_ok(&[
        "run",
        p,
        "--out",
        a.to_str().unwrap(),
        "--restart",
        ck.to_str().unwrap(),
        "--steps",
        "60",
    ]);
    let ta = TimeSeries::read(a.join("probes.h5")).unwrap();
    let tb = TimeSeries::read(b.join("probes.h5")).unwrap();
    assert_eq!(tb.time[0], 0.0);
    assert_eq!(tb.y.nrows(), 13, "60 steps of 5 per sample, both ends");
    let first = ta.y.nrows() - tb.y.nrows();
    for k in 0..tb.y.nrows() {
        assert_eq!(
            tb.y[[k, 0]].to_bits(),
            ta.y[[first + k, 0]].to_bits(),
            "sample {k}"
        );
        assert!((tb.time[k] + t0 - ta.time[first + k]).abs() < 1e-9);
    }
    let t0_attr: f64 = tb.meta.initial_time.unwrap();
    assert!((t0_attr - t0).abs() < 1e-12, "{t0_attr} vs {t0}");
    assert!(tb.meta.extra["initial_state"].ends_with("checkpoint.h5"));

    // Another [control] is a new run from the same flow: accepted.
    std::fs::create_dir_all(dir.path().join("c")).unwrap();
    let looped = case_with(dir.path().join("c").as_path(), LOOP);
    let c = dir.path().join("c-out");
    run_ok(&[
        "run",
        looped.to_str().unwrap(),
        "--out",
        c.to_str().unwrap(),
        "--initial",
        ck.to_str().unwrap(),
        "--steps",
        "10",
    ]);
    // Another flow is refused, and nothing is written.
    let d = dir.path().join("d");
    let out = cavity(&[
        "run",
        p,
        "--out",
        d.to_str().unwrap(),
        "--initial",
        ck.to_str().unwrap(),
        "--set",
        "flow.mach=0.5",
    ]);
    assert!(!out.status.success());
    let e = text(&out.stderr);
    assert!(
        e.contains("checkpoint.h5") && e.contains("another flow") && e.contains("[flow]"),
        "{e}"
    );
    assert!(!d.exists());
    // --initial and --restart exclude each other.
    let out = cavity(&[
        "run",
        p,
        "--out",
        d.to_str().unwrap(),
        "--initial",
        ck.to_str().unwrap(),
        "--restart",
        ck.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("--initial"),
        "{}",
        text(&out.stderr)
    );
}

/// A checkpoint whose state is unsound (a NaN, a non-positive density, an
/// infinite momentum, a NaN time) is refused before the first step, by
/// `--restart` and `--initial` alike, with the file named and nothing
/// written into the new output directory.
#[test]
fn an_unsound_checkpoint_is_refused_before_the_first_step() {
    let dir = tempfile::tempdir().unwrap();
    let case = case_with(dir.path(), "");
    let c = case.to_str().unwrap();
    let good = dir.path().join("good");
    run_ok(&["run", c, "--out", good.to_str().unwrap(), "--steps", "10"]);
    let corrupt = |name: &str, dataset: &str, value: f64| -> PathBuf {
        let p = dir.path().join(format!("{name}.h5"));
        std::fs::copy(good.join("checkpoint.h5"), &p).unwrap();
        let f = hdf5::File::open_rw(&p).unwrap();
        if dataset == "time" || dataset == "actuation" {
            f.attr(dataset).unwrap().write_scalar(&value).unwrap();
        } else if dataset == "step" {
            // As another program might write it: a float attribute.
            f.delete_attr("step").unwrap();
            f.new_attr::<f64>()
                .create("step")
                .unwrap()
                .write_scalar(&value)
                .unwrap();
        } else {
            let ds = f.dataset(dataset).unwrap();
            let mut v: Vec<f64> = ds.read_raw().unwrap();
            // A point in the owned rows (the ghost rows come first).
            let k = v.len() / 2;
            v[k] = value;
            ds.write_raw(&v).unwrap();
        }
        drop(f);
        // Sealed again, as if cavity had written the bad state: the state
        // check is what must catch it, not the checksum.
        cavity_control::h5io::integrity::seal(&p).unwrap();
        p
    };
    for (name, dataset, value, expect) in [
        ("nan_rho", "upper/rho", f64::NAN, "density = NaN"),
        ("zero_rho", "upper/rho", 0.0, "density = 0"),
        (
            "inf_rhou",
            "cavity/rho_u",
            f64::INFINITY,
            "x-momentum = inf",
        ),
        (
            "nan_time",
            "time",
            f64::NAN,
            "time = NaN: expected a finite time >= 0",
        ),
        (
            "nan_actuation",
            "actuation",
            f64::NAN,
            "actuation = NaN: expected a finite number",
        ),
        (
            "huge_rhou",
            "upper/rho_u",
            1e300,
            "pressure = -inf in block upper",
        ),
        // Issue 15: read as 0 and as 20 before.
        (
            "negative_step",
            "step",
            -1.0,
            "attribute step = -1: expected a whole number >= 0",
        ),
        (
            "fractional_step",
            "step",
            20.5,
            "attribute step = 20.5: expected a whole number >= 0",
        ),
    ] {
        let ck = corrupt(name, dataset, value);
        for flag in ["--restart", "--initial"] {
            let out = dir.path().join(format!("out_{name}_{flag}"));
            let o = cavity(&[
                "run",
                c,
                "--out",
                out.to_str().unwrap(),
                "--steps",
                "5",
                flag,
                ck.to_str().unwrap(),
            ]);
            let e = text(&o.stderr);
            assert!(!o.status.success(), "{name} {flag}: {e}");
            assert!(
                e.contains(ck.to_str().unwrap()) && e.contains(expect),
                "{name} {flag}: {e}"
            );
            assert!(
                !out.exists(),
                "{name} {flag}: {} was created",
                out.display()
            );
        }
    }
}

/// Seeded byte positions (xorshift), the same on every run.
fn positions(seed: u64, n: usize, len: usize) -> Vec<usize> {
    let mut x = seed;
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x % len as u64) as usize
        })
        .collect()
}

#[test]
fn a_checkpoint_with_a_flipped_byte_is_refused_without_a_crash() {
    // Issue 15: one flipped byte in a checkpoint crashed libhdf5 (SIGSEGV in
    // H5HG_read, from the string attributes). The checksum in the userblock
    // refuses it before libhdf5 parses anything.
    let dir = tempfile::tempdir().unwrap();
    let case = case_with(dir.path(), "");
    let c = case.to_str().unwrap();
    let good = dir.path().join("good");
    run_ok(&["run", c, "--out", good.to_str().unwrap(), "--steps", "10"]);
    let bytes = std::fs::read(good.join("checkpoint.h5")).unwrap();
    let mut refused = 0;
    for (k, i) in positions(0x9e37_79b9_7f4a_7c15, 12, bytes.len())
        .into_iter()
        .enumerate()
    {
        let mut b = bytes.clone();
        b[i] ^= 1 << (k % 8);
        let ck = dir.path().join(format!("flip{k}.h5"));
        std::fs::write(&ck, &b).unwrap();
        let out = dir.path().join(format!("out{k}"));
        let o = cavity(&[
            "run",
            c,
            "--out",
            out.to_str().unwrap(),
            "--steps",
            "5",
            "--restart",
            ck.to_str().unwrap(),
        ]);
        let e = text(&o.stderr);
        assert!(
            o.status.code().is_some(),
            "byte {i}: killed by a signal: {e}"
        );
        if i >= cavity_control::h5io::integrity::USERBLOCK as usize {
            assert!(!o.status.success(), "byte {i}: accepted");
            assert!(
                e.contains(ck.to_str().unwrap()) && e.contains("fails its CRC-32 check"),
                "byte {i}: {e}"
            );
            // The parts table names what the flip hit: a field or the rest.
            assert!(
                e.contains("damaged: dataset '") || e.contains("damaged: its HDF5 structure"),
                "byte {i}: {e}"
            );
            assert!(!out.exists(), "byte {i}: {} was created", out.display());
            refused += 1;
        }
    }
    assert!(refused >= 10, "{refused} of 12 flips past the userblock");
}

#[test]
fn restart_without_steps_continues_to_the_case_end() {
    // Issue 14: `--restart` with no `--steps` must run to t_end (tiny.toml:
    // 200 steps, 41 samples), not 0 steps marked complete.
    let dir = tempfile::tempdir().unwrap();
    let case = case_with(dir.path(), "");
    let c = case.to_str().unwrap();
    let run = dir.path().join("run");
    let r = run.to_str().unwrap();
    run_ok(&["run", c, "--out", r, "--steps", "60"]);
    let ck = run.join("checkpoint.h5");
    run_ok(&["run", c, "--out", r, "--restart", ck.to_str().unwrap()]);
    let ts = TimeSeries::read(run.join("probes.h5")).unwrap();
    assert_eq!(ts.len(), 41);
    let f = hdf5::File::open(run.join("probes.h5")).unwrap();
    assert_eq!(str_attr(&f, "status"), "complete");
    let step = hdf5::File::open(&ck)
        .unwrap()
        .attr("step")
        .unwrap()
        .read_scalar::<u64>()
        .unwrap();
    assert_eq!(step, 200);
}

#[test]
fn a_refused_restart_leaves_no_file_behind() {
    let dir = tempfile::tempdir().unwrap();
    let case = case_with(dir.path(), "");
    let c = case.to_str().unwrap();
    let a = dir.path().join("a");
    run_ok(&["run", c, "--out", a.to_str().unwrap(), "--steps", "60"]);
    // A checkpoint alone, no record beside it.
    let lone = dir.path().join("lone");
    std::fs::create_dir(&lone).unwrap();
    std::fs::copy(a.join("checkpoint.h5"), lone.join("checkpoint.h5")).unwrap();
    // The record beside the checkpoint cut short.
    let cut = dir.path().join("cut");
    std::fs::create_dir(&cut).unwrap();
    std::fs::copy(a.join("checkpoint.h5"), cut.join("checkpoint.h5")).unwrap();
    let bytes = std::fs::read(a.join("probes.h5")).unwrap();
    std::fs::write(cut.join("probes.h5"), &bytes[..bytes.len() / 2]).unwrap();
    for (src, needle) in [(&lone, "no probe record"), (&cut, "truncated")] {
        let new = dir
            .path()
            .join(format!("new-{}", src.file_name().unwrap().display()));
        let ck = src.join("checkpoint.h5");
        let out = cavity(&[
            "run",
            c,
            "--out",
            new.to_str().unwrap(),
            "--restart",
            ck.to_str().unwrap(),
        ]);
        let err = text(&out.stderr);
        assert!(!out.status.success() && err.contains(needle), "{err}");
        assert!(!new.exists(), "{}: {err}", new.display());
    }
}
