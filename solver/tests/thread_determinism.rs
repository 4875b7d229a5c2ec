//! The DNS gives bit-identical results on 1 and 2 rayon threads (restarts
//! and sweeps rely on it): every output point is computed by the same
//! arithmetic whichever thread computes it, and no step reduces across
//! threads.

use cavity_solver::case::Case;
use cavity_solver::solver::Solver;

/// State bits (all owned points of all blocks) and probe values after
/// `steps` steps of `text` on `threads` threads, actuated.
fn run(text: &str, threads: usize, steps: usize) -> (Vec<u64>, Vec<u64>) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let case = Case::from_toml_str(text, "tiny.toml").unwrap();
        let mut s = Solver::new(&case).unwrap();
        s.set_actuation(0.05);
        for _ in 0..steps {
            s.advance_step().unwrap();
        }
        let mut bits = Vec::new();
        for b in s.blocks() {
            for c in 0..4 {
                for j in 0..b.owned_rows() {
                    for i in 0..b.nx {
                        bits.push(b.q[c][b.idx(i, j as isize)].to_bits());
                    }
                }
            }
        }
        let probes = s.probe_values().iter().map(|p| p.to_bits()).collect();
        (bits, probes)
    })
}

#[test]
fn one_and_two_threads_agree_bit_for_bit() {
    let tiny = include_str!("../../cases/tiny.toml");
    // Isothermal (the cases' wall) and adiabatic (the wall-gradient fix-up
    // path), actuated so the source term runs too.
    for text in [
        tiny.to_string(),
        tiny.replace("\"isothermal\"", "\"adiabatic\""),
    ] {
        let (q1, p1) = run(&text, 1, 30);
        let (q2, p2) = run(&text, 2, 30);
        assert_eq!(q1.len(), q2.len());
        let differ = q1.iter().zip(&q2).filter(|(a, b)| a != b).count();
        assert_eq!(differ, 0, "{differ} of {} state values differ", q1.len());
        assert_eq!(p1, p2);
        // The run did something: the state moved away from its start.
        let (q0, _) = run(&text, 1, 0);
        assert!(q0.iter().zip(&q1).any(|(a, b)| a != b));
    }
}
