//! A bounded, seeded mutation fuzzer over the readers (issue 15), run by the
//! binary so that a crash in libhdf5 (a signal) or an abort (a failed
//! allocation) fails the test as such:
//! - case files through `cavity check --json` (every file in cases/): text
//!   mutations (a number replaced by an extreme one, a line dropped or
//!   doubled, a byte flipped). A case that `check` accepts must have finite
//!   derived quantities;
//! - a model, a controller, a record and a checkpoint written by cavity,
//!   through `design`, `export`, `identify` and `run --restart`: bytes
//!   flipped, zeroed or cut. Past the userblock (4,096 bytes) every change must
//!   be refused by the file's checksum;
//! - a lab-style record with no checksum (written by another program)
//!   through `identify`: whatever it does, it exits with a code.
//!
//! `CAVITY_FUZZ_N` sets the inputs per kind (default 40, about 20 s here);
//! `CAVITY_FUZZ_SEED` the seed; scripts/fuzz runs it long.

use std::path::{Path, PathBuf};
use std::process::Output;

mod common;
use common::{cavity, root, text};

struct Rng(u64);

impl Rng {
    /// Any seed, 0 included (xorshift stays at 0 from 0): splitmix64 first.
    fn new(seed: u64) -> Rng {
        let mut z = seed.wrapping_add(0x9e37_79b9_7f4a_7c15);
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        Rng((z ^ (z >> 31)) | 1)
    }
    fn next(&mut self) -> u64 {
        // xorshift64*: seeded, the same inputs on every machine.
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

fn count() -> usize {
    std::env::var("CAVITY_FUZZ_N")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(40)
}

fn seed() -> u64 {
    std::env::var("CAVITY_FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0x5eed_cafe_f00d_d00d)
}

/// A case text with one mutation.
fn mutate_text(rng: &mut Rng, text: &str) -> String {
    const EXTREMES: [&str; 12] = [
        "1e308",
        "-1e308",
        "5e-324",
        "nan",
        "inf",
        "-inf",
        "0",
        "-1",
        "9223372036854775807",
        "18446744073709551616",
        "1e-300",
        "\"x\"",
    ];
    let lines: Vec<&str> = text.lines().collect();
    let mut out: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
    let i = rng.below(lines.len());
    match rng.below(4) {
        0 | 1 => {
            // The value of a `key = value` line (or a number inside it).
            let l = &lines[i];
            if let Some((k, _)) = l.split_once('=') {
                out[i] = format!("{k}= {}", EXTREMES[rng.below(EXTREMES.len())]);
            }
        }
        2 => {
            if rng.below(2) == 0 {
                out.remove(i);
            } else {
                out.insert(i, lines[i].to_string());
            }
        }
        _ => {
            let mut b = text.as_bytes().to_vec();
            let k = rng.below(b.len());
            b[k] ^= 1 << rng.below(8);
            return String::from_utf8_lossy(&b).into_owned();
        }
    }
    out.join("\n") + "\n"
}

/// A file's bytes with one change: a flipped bit, a zeroed run, or cut.
/// Returns the bytes and the first byte changed.
fn mutate_bytes(rng: &mut Rng, b: &[u8], from: usize) -> (Vec<u8>, usize) {
    let mut v = b.to_vec();
    let i = from + rng.below(b.len() - from);
    match rng.below(3) {
        0 => v[i] ^= 1 << rng.below(8),
        1 => {
            let n = 1 + rng.below(64).min(v.len() - i - 1);
            v[i..i + n].iter_mut().for_each(|x| *x = 0);
        }
        _ => v.truncate(i),
    }
    if v == b {
        // A zeroed run over zeros changes nothing: flip a bit instead.
        v[i] ^= 1;
    }
    (v, i)
}

fn no_signal(o: &Output, what: &str) {
    assert!(
        o.status.code().is_some(),
        "{what}: killed by a signal ({:?}): {}",
        o.status,
        text(&o.stderr)
    );
    let e = text(&o.stderr);
    assert!(
        !e.contains("panicked") && !e.contains("memory allocation"),
        "{what}: {e}"
    );
}

#[test]
fn mutated_cases_are_refused_or_checked_finite() {
    let mut rng = Rng::new(seed());
    let dir = tempfile::tempdir().unwrap();
    let mut cases: Vec<PathBuf> = std::fs::read_dir(root().join("cases"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    cases.sort();
    let (mut ok, mut refused) = (0, 0);
    for k in 0..count() * 3 {
        let base = &cases[k % cases.len()];
        let t = mutate_text(&mut rng, &std::fs::read_to_string(base).unwrap());
        let p = dir.path().join(format!("m{k}.toml"));
        std::fs::write(&p, &t).unwrap();
        let o = cavity(&["check", "--json", p.to_str().unwrap()]);
        no_signal(&o, &format!("{} mutated:\n{t}", base.display()));
        if o.status.success() {
            let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
            for (key, x) in v["derived"].as_object().into_iter().flatten() {
                assert!(
                    x.as_f64().is_none_or(f64::is_finite) && !x.is_null(),
                    "{}: accepted with derived {key} = {x}:\n{t}",
                    base.display()
                );
            }
            ok += 1;
        } else {
            let e = text(&o.stderr);
            assert!(
                e.contains(p.to_str().unwrap()),
                "error without the file: {e}"
            );
            refused += 1;
        }
    }
    eprintln!("cases: {ok} accepted, {refused} refused");
    assert!(refused > 0 && ok > 0);
}

/// The four kinds of file cavity writes and reads back, each with the
/// command that reads it.
struct Files {
    model: PathBuf,
    ctrl: PathBuf,
    record: PathBuf,
    case: PathBuf,
    ckpt: PathBuf,
}

fn written_files(dir: &Path) -> Files {
    let tiny = root().join("cases/tiny.toml");
    let case = dir.join("case.toml");
    std::fs::write(
        &case,
        std::fs::read_to_string(&tiny).unwrap()
            + "\n[control]\n[control.forcing]\ncomponents = [{ kind = \"white_noise\", std = 1e-3, seed = 3, duration = 100.0 }]\n",
    )
    .unwrap();
    let run = dir.join("run");
    let o = cavity(&[
        "run",
        case.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
        "--steps",
        "600",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let model = dir.join("model.h5");
    let o = cavity(&[
        "identify",
        run.join("probes.h5").to_str().unwrap(),
        "--order",
        "4",
        "--markov",
        "20",
        "--observer-order",
        "10",
        "--outputs",
        "0",
        "--out",
        model.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let ctrl = dir.join("ctrl.h5");
    let o = cavity(&[
        "design",
        model.to_str().unwrap(),
        "--qu",
        "1",
        "--noise-var",
        "1e-8",
        "--out",
        ctrl.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    Files {
        model,
        ctrl,
        record: run.join("probes.h5"),
        case,
        ckpt: run.join("checkpoint.h5"),
    }
}

#[test]
fn mutated_files_cavity_wrote_are_refused_by_their_checksum() {
    let mut rng = Rng::new(seed() ^ 1);
    let dir = tempfile::tempdir().unwrap();
    let f = written_files(dir.path());
    let bad = dir.path().join("bad.h5");
    let b = bad.to_str().unwrap().to_string();
    let out = dir.path().join("out");
    let kinds: [(&Path, Vec<String>); 4] = [
        (
            &f.model,
            vec![
                "design".into(),
                b.clone(),
                "--qu".into(),
                "1".into(),
                "--noise-var".into(),
                "1e-8".into(),
            ],
        ),
        (
            &f.ctrl,
            vec!["export".into(), b.clone(), "--format".into(), "json".into()],
        ),
        (
            &f.record,
            vec![
                "identify".into(),
                b.clone(),
                "--order".into(),
                "4".into(),
                "--markov".into(),
                "20".into(),
                "--observer-order".into(),
                "10".into(),
                "--outputs".into(),
                "0".into(),
            ],
        ),
        (
            &f.ckpt,
            vec![
                "run".into(),
                f.case.to_str().unwrap().into(),
                "--out".into(),
                out.to_str().unwrap().into(),
                "--steps".into(),
                "2".into(),
                "--restart".into(),
                b.clone(),
            ],
        ),
    ];
    for (good, args) in &kinds {
        let bytes = std::fs::read(good).unwrap();
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        for _ in 0..count() / 4 {
            let (m, i) = mutate_bytes(
                &mut rng,
                &bytes,
                cavity_control::h5io::integrity::USERBLOCK as usize,
            );
            std::fs::write(&bad, &m).unwrap();
            let o = cavity(&args);
            let what = format!("{} at byte {i} of {}", args[0], bytes.len());
            no_signal(&o, &what);
            assert!(!o.status.success(), "{what}: accepted");
            let e = text(&o.stderr);
            assert!(
                e.contains("fails its CRC-32 check") || e.contains("truncated or extended"),
                "{what}: {e}"
            );
            assert!(!out.exists(), "{what}: left {}", out.display());
        }
    }
}

#[test]
fn mutated_lab_records_without_a_checksum_never_crash() {
    let mut rng = Rng::new(seed() ^ 2);
    let dir = tempfile::tempdir().unwrap();
    // A lab DAQ's file: datasets and a numeric dt, no string attributes.
    let lab = dir.path().join("lab.h5");
    {
        let f = hdf5::File::create(&lab).unwrap();
        let n = 2000;
        let (u, y) = common::second_order(n);
        f.new_attr::<f64>()
            .create("dt")
            .unwrap()
            .write_scalar(&1e-3)
            .unwrap();
        f.new_dataset_builder().with_data(&y).create("y").unwrap();
        f.new_dataset_builder().with_data(&u).create("u").unwrap();
    }
    let bytes = std::fs::read(&lab).unwrap();
    let bad = dir.path().join("bad.h5");
    let (mut ok, mut refused) = (0, 0);
    for _ in 0..count() {
        let (m, i) = mutate_bytes(&mut rng, &bytes, 0);
        std::fs::write(&bad, &m).unwrap();
        let model = dir.path().join("lab-model.h5");
        let o = cavity(&[
            "identify",
            bad.to_str().unwrap(),
            "--order",
            "2",
            "--markov",
            "20",
            "--out",
            model.to_str().unwrap(),
        ]);
        no_signal(&o, &format!("lab record, byte {i}"));
        if o.status.success() {
            ok += 1;
        } else {
            refused += 1;
        }
    }
    eprintln!("lab records: {ok} identified, {refused} refused");
}

/// Runs `args` and returns its output, SIGKILLing it after `limit` (a
/// command that takes longer is a failure of its bounds).
fn bounded(args: &[&str], limit: std::time::Duration) -> (Output, std::time::Duration) {
    use std::process::{Command, Stdio};
    let t0 = std::time::Instant::now();
    let mut child = Command::new(env!("CARGO_BIN_EXE_cavity"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > limit {
            let _ = child.kill();
            panic!("{args:?}: still running after {limit:?}");
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    (child.wait_with_output().unwrap(), t0.elapsed())
}

/// The faults of a shared machine: huge sizes on the command line
/// (refused within seconds, with no abort, no signal and no output file),
/// signals at random steps (the run ends interrupted with its checkpoint),
/// a second writer into a running run's directory (refused, naming the
/// holder), and a reader of the running record (a whole file).
#[test]
fn huge_sizes_signals_second_writers_and_live_readers() {
    use std::process::{Command, Stdio};
    use std::time::Duration;
    let mut rng = Rng::new(seed() ^ 3);
    let dir = tempfile::tempdir().unwrap();
    let f = written_files(dir.path());
    let rec = f.record.to_str().unwrap().to_string();
    let model = f.model.to_str().unwrap().to_string();
    let out = dir.path().join("huge.h5");
    let o_s = out.to_str().unwrap().to_string();
    const HUGE: [&str; 8] = [
        "100000",
        "1000000000",
        "18446744073709551615",
        "5000",
        "601",
        "600",
        "300",
        "0",
    ];
    let mut refused = 0;
    for _ in 0..count() / 4 {
        let v = |rng: &mut Rng| HUGE[rng.below(HUGE.len())].to_string();
        let args: Vec<String> = match rng.below(3) {
            0 => {
                let mut a = vec![
                    "identify".into(),
                    rec.clone(),
                    "--outputs".into(),
                    "0".into(),
                ];
                for flag in ["--order", "--markov", "--observer-order"] {
                    if rng.below(3) > 0 {
                        a.extend([flag.to_string(), v(&mut rng)]);
                    }
                }
                if !a.iter().any(|x| x == "--order") {
                    a.extend(["--order".into(), "4".into()]);
                }
                a.extend(["--out".into(), o_s.clone()]);
                a
            }
            1 => vec![
                "nugap".into(),
                model.clone(),
                model.clone(),
                "--points".into(),
                v(&mut rng),
            ],
            _ => vec![
                "validate".into(),
                model.clone(),
                rec.clone(),
                ["--horizon", "--lags", "--segment"][rng.below(3)].into(),
                v(&mut rng),
            ],
        };
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        let (o, took) = bounded(&a, Duration::from_secs(60));
        no_signal(&o, &format!("{a:?}"));
        if !o.status.success() {
            refused += 1;
            assert!(!out.exists(), "{a:?}: left {}", out.display());
            // Refused before the work: well under the time the work takes.
            assert!(
                took < Duration::from_secs(20),
                "{a:?}: refused after {took:?}"
            );
        }
        let _ = std::fs::remove_file(&out);
    }
    // Signals at random steps, a second writer, a live reader.
    let case = f.case.to_str().unwrap().to_string();
    for i in 0..(count() / 20).max(2) {
        let d = dir.path().join(format!("sig{i}"));
        let d_s = d.to_str().unwrap().to_string();
        let child = Command::new(env!("CARGO_BIN_EXE_cavity"))
            .args(["run", &case, "--out", &d_s, "--steps", "100000000"])
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let t0 = std::time::Instant::now();
        // Past the first checkpoint, with rows enough for a spectrum (32).
        let rows = || cavity_control::TimeSeries::read(d.join("probes.h5")).map_or(0, |t| t.len());
        while !(d.join("checkpoint.h5").exists() && rows() >= 40)
            && t0.elapsed() < Duration::from_secs(60)
        {
            std::thread::sleep(Duration::from_millis(10));
        }
        std::thread::sleep(Duration::from_millis(rng.below(300) as u64));
        let second = cavity(&["run", &case, "--out", &d_s, "--steps", "5"]);
        assert!(!second.status.success(), "a second writer ran");
        let e = text(&second.stderr);
        assert!(
            e.contains("in use") && e.contains(&format!("pid {}", child.id())),
            "{e}"
        );
        let read = cavity(&[
            "spectrum",
            d.join("probes.h5").to_str().unwrap(),
            "--skip",
            "0",
        ]);
        no_signal(&read, "a live read");
        assert!(read.status.success(), "a live read: {}", text(&read.stderr));
        let sig = ["-INT", "-TERM"][rng.below(2)];
        let pid = child.id().to_string();
        for _ in 0..1 + rng.below(3) {
            assert!(
                Command::new("kill")
                    .args([sig, &pid])
                    .status()
                    .unwrap()
                    .success()
            );
        }
        let o = child.wait_with_output().unwrap();
        let e = text(&o.stderr);
        assert!(e.contains("interrupted at step"), "{sig}: {e}");
        let rf = cavity_control::h5io::open_verified(&d.join("probes.h5")).unwrap();
        let st = cavity_control::h5io::read_str_attrs(&rf)["status"].clone();
        assert!(
            st.starts_with("interrupted at step") && !st.contains("without"),
            "{st}"
        );
    }
    eprintln!(
        "faults: {refused} of {} huge-size commands refused",
        count() / 4
    );
}
