"""From a lab record to a robust regulator, in Python with the cavity package.

A rig's unstable lightly damped mode (|z| = 1.01) is held by a weak
proportional loop uf = -0.2 y and forced by white noise uw; the DAQ record
has columns time, y, uw, uf. This script identifies a model (OCID + ERA,
as `cavity identify`), validates it against the record, designs a
loop-shaping regulator, and checks with the nu-gap that the regulator
holds the true plant too. With matplotlib installed it plots the Hankel
singular values and the chordal distance against the margin b.

Usage: python examples/python/lab_to_loop.py [OUT_DIR]
With CAVITY_BIN set to the binary, the design is also checked against
`cavity design --json` on the same model file.
"""

import json
import os
import subprocess
import sys
import tempfile

import numpy as np

import cavity

out = sys.argv[1] if len(sys.argv) > 1 else tempfile.mkdtemp(prefix="cavity-example-")
os.makedirs(out, exist_ok=True)

# The rig (this script knows it; the identification does not).
rng = np.random.default_rng(7)
r, t = 1.01, 0.3
A = np.array([[r * np.cos(t), -r * np.sin(t), 0, 0], [r * np.sin(t), r * np.cos(t), 0, 0],
              [0, 0, 0.9 * np.cos(1.1), -0.9 * np.sin(1.1)],
              [0, 0, 0.9 * np.sin(1.1), 0.9 * np.cos(1.1)]])
B = np.array([[1.0], [0.0], [0.5], [0.0]])
C = np.array([[0.0, 1.0, 0.0, 0.4]])
dt, n = 1e-3, 20000
truth = cavity.StateSpace(A, B, C, np.zeros((1, 1)), dt)

x = np.zeros(4)
rows = np.empty((n, 4))
for k in range(n):
    y = (C @ x)[0] + 1e-3 * rng.standard_normal()
    uw = rng.standard_normal()
    uf = -0.2 * y
    rows[k] = (k * dt, y, uw, uf)
    x = A @ x + B[:, 0] * (uw - uf)
record_path = os.path.join(out, "rig.csv")
np.savetxt(record_path, rows, delimiter=",", header="time,y,uw,uf", comments="")

# 1. Identify: OCID (the record is closed loop) and ERA, the CLI's route.
record = cavity.read_record(record_path)
model_path = os.path.join(out, "model.h5")
model = cavity.identify(record_path, order=4, markov=200, observer_order=40, out=model_path)
print(f"identify: {model.method}, order {model.sys.nstates}, relative residual "
      f"{model.relative_residual:.2e}, H-infinity bound {model.hinf_bound:.2e}")
print("  Hankel singular values:", np.array2string(model.hankel_singular_values[:6],
                                                   precision=3))
print("  poles |z|:", np.round(np.sort(abs(model.poles))[::-1], 4))
assert max(abs(model.poles)) > 1, "the identified model keeps the unstable mode"

# 2. Validate against the record (the fluctuations: the model has no mean).
fit = cavity.predictive_fit(model, record.u[:, 0] - record.u[:, 0].mean(),
                            record.y[:, 0] - model.y_mean[0], horizon=10)
print(f"validate: one-step fit {fit['one_step_fit']:.1f} %, {fit['horizon']}-step fit "
      f"{fit['horizon_fit']:.1f} % (NRMSE, 100 is perfect)")
assert fit["one_step_fit"] > 50

# 3. Loop shaping on the model.
ls = cavity.loop_shaping(model_path, gamma_factor=1.1, out=os.path.join(out, "ls.h5"))
m = ls.margins
print(f"loop shaping: gamma_min {ls.gamma_min:.4f}, gamma {ls.gamma:.4f}, b = {ls.b:.4f}; "
      f"gain margin {m['gain_margin_db']:.2f} dB, phase margin {m['phase_margin_deg']:.1f} deg")

# 4. The nu-gap from the model to the true rig, both shaped by the weight
#    (W1 = 1 here): below b, the regulator holds the rig for certain.
gap = cavity.nugap(model.sys, truth)
print(f"nu-gap(model, rig) = {gap.value:.4f} (winding condition "
      f"{'holds' if gap.winding_condition else 'fails'}) < b = {ls.b:.4f}: "
      f"{'stability guaranteed' if gap.value < ls.b else 'no guarantee'}")
assert gap.value < ls.b
# And directly: the rig's loop with the regulator (u = uw - uf).
Ak, Bk, Ck, Dk = ls.controller.sys
acl = np.block([[A - B @ Dk @ C, -B @ Ck], [Bk @ C, Ak]])
rho = max(abs(np.linalg.eigvals(acl)))
print(f"rig + regulator: closed-loop spectral radius {rho:.6f}")
assert rho < 1

# 5. The same design by the command line, if the binary is at hand.
exe = os.environ.get("CAVITY_BIN")
if exe:
    j = json.loads(subprocess.run(
        [exe, "design", model_path, "--method", "loop-shaping", "--out",
         os.path.join(out, "ls-cli.h5"), "--json"],
        check=True, capture_output=True, text=True).stdout)
    theirs = np.sort_complex(np.array([complex(a, b) for a, b in j["closed_loop_poles"]]))
    mine = np.sort_complex(ls.closed_loop_poles)
    assert np.array_equal(mine, theirs), (mine, theirs)
    print(f"cavity design --json: the same {len(mine)} closed-loop poles, b = {j['b']:.4f}")

# 6. A figure, if matplotlib is installed.
try:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
except ImportError:
    print("matplotlib is not installed: no figure")
else:
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    hsv = model.hankel_singular_values[:20]
    a1.semilogy(np.arange(1, len(hsv) + 1), hsv, "o")
    a1.set(xlabel="index", ylabel="Hankel singular value", title="ERA")
    a2.plot(gap.freqs, gap.chordal, label="chordal distance (model, rig)")
    a2.axhline(ls.b, color="k", ls="--", label="margin b")
    a2.set(xlabel="frequency (Hz)", ylabel="kappa", title="nu-gap")
    a2.legend()
    fig.tight_layout()
    png = os.path.join(out, "lab_to_loop.png")
    fig.savefig(png, dpi=100)
    print("wrote", png)
print("wrote", out)
