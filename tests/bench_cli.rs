//! `cavity bench solver` on the tiny grid: the JSON shape, the repeats and
//! their min and median, the CPU, the ISA path and the triad (not the
//! timing); `cavity bench control`: its names.

use std::process::Command;

/// `cavity bench ARGS`, which must succeed, and its JSON output.
fn bench_json(args: &[&str]) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_cavity"))
        .arg("bench")
        .args(args)
        .output()
        .expect("the cavity binary runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

#[test]
fn bench_solver_json_on_the_tiny_grid() {
    let v = bench_json(&[
        "solver",
        "--json",
        "--grid",
        "tiny",
        "--threads",
        "1,2",
        "--seconds",
        "0.05",
        "--repeats",
        "3",
    ]);
    assert!(v["cpu"].as_str().is_some_and(|c| !c.is_empty()), "{v}");
    assert!(
        ["avx512-fma", "avx512", "avx2", "sse2", "scalar"].contains(&v["isa"].as_str().unwrap())
    );
    assert_eq!(v["repeats"], 3);
    for t in ["1", "2"] {
        let gb = v["triad_gb_s"][t].as_f64().unwrap();
        assert!(gb > 0.1 && gb < 1e4, "triad {gb} GB/s");
    }
    let runs = v["runs"].as_array().expect("runs: an array");
    assert_eq!(runs.len(), 2);
    for (r, threads) in runs.iter().zip([1, 2]) {
        let obj = r.as_object().unwrap();
        let mut keys: Vec<_> = obj.keys().map(String::as_str).collect();
        keys.sort();
        assert_eq!(
            keys,
            [
                "fraction_of_triad",
                "grid",
                "ns_per_point_stage",
                "ns_per_point_stage_all",
                "ns_per_point_stage_median",
                "peak_rss_mib",
                "points",
                "streamed_gb_s",
                "threads",
                "triad_gb_s"
            ]
        );
        assert_eq!(r["grid"], "tiny");
        assert_eq!(r["threads"], threads);
        // tiny.toml: 48 x 20 above the cavity plus 24 x 13 owned in it.
        assert_eq!(r["points"], 48 * 20 + 24 * 13);
        let ns = r["ns_per_point_stage"].as_f64().unwrap();
        assert!(ns.is_finite() && ns > 0.0, "{ns}");
        // The min of the three, and the median between it and the max.
        let all: Vec<f64> = r["ns_per_point_stage_all"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert_eq!(all.len(), 3);
        assert_eq!(ns, all.iter().copied().fold(f64::INFINITY, f64::min));
        let med = r["ns_per_point_stage_median"].as_f64().unwrap();
        assert!(med >= ns && med <= all.iter().copied().fold(0.0, f64::max));
        let rss = r["peak_rss_mib"].as_f64().unwrap();
        assert!(rss > 1.0 && rss < 1024.0, "{rss}");
    }
}

#[test]
fn bench_rejects_an_unknown_grid() {
    let out = Command::new(env!("CARGO_BIN_EXE_cavity"))
        .args(["bench", "solver", "--grid", "huge"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--grid") && err.contains("huge"), "{err}");
}

/// `cavity bench control --json`: the names issue 16 asks to keep (and the
/// noisy ERA case beside them), each with a finite positive time.
#[test]
fn bench_control_json_keeps_its_names() {
    let v = bench_json(&["control", "--json"]);
    let runs = v["runs"].as_array().expect("runs: an array");
    let names: Vec<&str> = runs.iter().map(|r| r["name"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        [
            "era_140_from_1000x1000",
            "era_140_from_1000x1000_noisy",
            "ocid_100000_samples_p40",
            "dare_150_states"
        ]
    );
    for r in runs {
        let s = r["seconds"].as_f64().unwrap();
        assert!(s.is_finite() && s > 0.0, "{r}");
    }
}
