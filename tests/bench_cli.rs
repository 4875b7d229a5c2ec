//! `cavity bench solver` on the tiny grid: the JSON shape (not the timing).

use std::process::Command;

#[test]
fn bench_solver_json_on_the_tiny_grid() {
    let out = Command::new(env!("CARGO_BIN_EXE_cavity"))
        .args(["bench", "solver", "--json", "--grid", "tiny"])
        .args(["--threads", "1,2", "--seconds", "0.05"])
        .output()
        .expect("the cavity binary runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    let runs = v["runs"].as_array().expect("runs: an array");
    assert_eq!(runs.len(), 2);
    for (r, threads) in runs.iter().zip([1, 2]) {
        let obj = r.as_object().unwrap();
        let mut keys: Vec<_> = obj.keys().map(String::as_str).collect();
        keys.sort();
        assert_eq!(
            keys,
            [
                "grid",
                "ns_per_point_stage",
                "peak_rss_mib",
                "points",
                "threads"
            ]
        );
        assert_eq!(r["grid"], "tiny");
        assert_eq!(r["threads"], threads);
        // tiny.toml: 48 x 20 above the cavity plus 24 x 13 owned in it.
        assert_eq!(r["points"], 48 * 20 + 24 * 13);
        let ns = r["ns_per_point_stage"].as_f64().unwrap();
        assert!(ns.is_finite() && ns > 0.0, "{ns}");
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
