"""ERA-140 and DARE-150 called from Python against `cavity bench control`.

The same problems as the Rust benchmark (src/cli/bench.rs): ERA of order
140 from a 1000 x 1000 Hankel matrix of a 140-state SISO modal system's
exact Markov parameters, and the DARE of the 150-state modal system with
Qx = C'C + 1e-3 I, R = 1. Rust and Python runs alternate, so that both
see the same load; each figure is the min and the median of REPS runs
(the Rust one is `cavity bench control`'s own best-of-2 / best-of-3 per
run). Prints a table and one JSON line. Not a test: it asserts nothing.

Usage: python control_bench.py CAVITY_BIN [REPS]
"""

import json
import os
import statistics
import subprocess
import sys
import time

import numpy as np

import cavity


def modal_system(n, radius):
    """src/cli/bench.rs's modal_system(n, radius, 1.0)."""
    m = n // 2
    A = np.zeros((n, n))
    B = np.zeros((n, 1))
    C = np.zeros((1, n))
    for i in range(m):
        th = np.pi * (i + 0.5) / (m + 0.5)
        s, c = np.sin(th), np.cos(th)
        j = 2 * i
        A[j:j + 2, j:j + 2] = radius * np.array([[c, -s], [s, c]])
        B[j, 0] = 1.0
        C[0, j] = 1.0 / np.sqrt(1.0 + i)
        C[0, j + 1] = 0.3
    return A, B, C, np.zeros((1, 1))


def timed(f):
    t = time.perf_counter()
    f()
    return time.perf_counter() - t


def main():
    exe = sys.argv[1]
    reps = int(sys.argv[2]) if len(sys.argv) > 2 else 5
    markov = cavity.markov_of_system((*modal_system(140, 0.996), 1.0), 2000)
    A, B, C, _ = modal_system(150, 0.996)
    Q = C.T @ C + 1e-3 * np.eye(150)
    R = np.eye(1)
    era = lambda: cavity.era(markov, order=140, block_rows=1000, block_cols=1000)  # noqa: E731
    dare = lambda: cavity.dare(A, B, Q, R)  # noqa: E731
    era(), dare()  # warm-up: page in the code, start rayon's pool
    t = {"era_rust": [], "era_python": [], "dare_rust": [], "dare_python": []}
    load = [os.getloadavg()[0]]
    for _ in range(reps):
        out = subprocess.run([exe, "bench", "control", "--json"], check=True,
                             capture_output=True, text=True).stdout
        runs = {r["name"]: r["seconds"] for r in json.loads(out)["runs"]}
        t["era_rust"].append(runs["era_140_from_1000x1000"])
        t["dare_rust"].append(runs["dare_150_states"])
        # As the Rust bench: best of 2 (ERA) and of 3 (DARE) per run.
        t["era_python"].append(min(timed(era) for _ in range(2)))
        t["dare_python"].append(min(timed(dare) for _ in range(3)))
        load.append(os.getloadavg()[0])
    res = {k: {"min": min(v), "median": statistics.median(v)} for k, v in t.items()}
    res["reps"] = reps
    res["load_average_1min"] = [round(x, 2) for x in load]
    res["cpu"] = os.cpu_count()
    for what in ("era", "dare"):
        r, p = res[f"{what}_rust"], res[f"{what}_python"]
        print(f"{what}: Rust min {r['min']:.4f} s median {r['median']:.4f} s; Python min "
              f"{p['min']:.4f} s median {p['median']:.4f} s; ratio of minima "
              f"{p['min'] / r['min']:.3f}, of medians {p['median'] / r['median']:.3f}")
    print(f"load average (1 min) at the start and after each rep: {res['load_average_1min']}")
    print(json.dumps(res))


if __name__ == "__main__":
    main()
