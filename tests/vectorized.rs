//! The DNS kernels' wide paths are vector code in the binary that is
//! shipped: every `avx512`, `avx512_fma` and `avx2` instance of a solver
//! kernel uses registers of its width, and none calls `std::array::from_fn`.
//! The kernels rely on the compiler's vectorization, which an unrelated
//! change once undid: `from_fn` stopped being inlined into `filter_task` and
//! `dy_row`, and the filter ran 1.7 times slower on the AVX-512 path with
//! nothing in it changed (docs/performance.md, "One schedule for both
//! blocks"). Reads the disassembly with binutils' objdump (gcc's
//! dependency on Debian).

use std::collections::BTreeMap;
use std::process::Command;

/// Per solver kernel instance of a wide path: the count of instructions
/// naming a register of the path's width, and whether it calls from_fn.
fn kernels() -> BTreeMap<String, (usize, bool)> {
    let out = Command::new("objdump")
        .args([
            "-d",
            "--no-show-raw-insn",
            "-C",
            env!("CARGO_BIN_EXE_cavity"),
        ])
        .output()
        .expect("objdump (binutils) runs");
    assert!(
        out.status.success(),
        "objdump failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let mut found = BTreeMap::new();
    let mut current: Option<(String, &str)> = None;
    for line in text.lines() {
        if let Some(name) = line.strip_suffix(">:").and_then(|l| l.split_once(" <")) {
            let name = name.1;
            current = None;
            if !name.starts_with("cavity_solver::") {
                continue;
            }
            let reg = if name.ends_with("avx512") || name.ends_with("avx512_fma") {
                "zmm"
            } else if name.ends_with("avx2") {
                "ymm"
            } else {
                continue;
            };
            found.insert(name.to_string(), (0, false));
            current = Some((name.to_string(), reg));
        } else if let Some((name, reg)) = &current {
            let e = found.get_mut(name).expect("inserted");
            if line.contains(reg) {
                e.0 += 1;
            }
            if line.contains("call") && line.contains("from_fn") {
                e.1 = true;
            }
        }
    }
    found
}

#[test]
fn wide_kernels_are_vector_code() {
    if cfg!(debug_assertions) {
        // An unoptimized build vectorizes nothing; README's test command
        // (scripts/test) builds with --release, as CI does.
        eprintln!("debug build: the kernels are not optimized, nothing to check");
        return;
    }
    let k = kernels();
    // The kernels of `simd_dispatch` (and the viscosity's own): 9 per path
    // on 2026-12-24. Fewer found means the names changed and the check
    // would pass on nothing.
    for path in ["avx512", "avx512_fma", "avx2"] {
        let n = k
            .keys()
            .filter(|f| f.ends_with(&format!("::{path}")) || f.ends_with(&format!("_{path}")))
            .count();
        assert!(
            n >= 9,
            "{n} solver kernels on the {path} path in the binary: {:?}",
            k.keys()
        );
    }
    for (name, &(wide, from_fn)) in &k {
        // The least on 2026-12-24: 20 (primitives_rows::avx512_fma); the
        // de-vectorized filter had 0.
        assert!(
            wide >= 8,
            "{name}: {wide} instructions on registers of its width"
        );
        assert!(!from_fn, "{name} calls std::array::from_fn (not inlined)");
    }
}
