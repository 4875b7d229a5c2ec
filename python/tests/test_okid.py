"""OKID/OCID: exact recovery on noise-free data, modred's OKID on the same
record, and the closed-loop lab record."""

import numpy as np
import pytest

import cavity


def simulate(sys, u):
    A, B, C, D = sys
    x = np.zeros(A.shape[0])
    y = np.empty((len(u), C.shape[0]))
    for k, uk in enumerate(u):
        y[k] = C @ x + D @ uk
        x = A @ x + B @ uk
    return y


def test_okid_recovers_exact_markov_parameters(stable4, rng):
    u = rng.standard_normal((3000, 1))
    y = simulate(stable4, u)
    r = cavity.okid(u, y, markov=30, observer_order=8, remove_mean=False)
    truth = cavity.markov_of_system((*stable4, 1.0), 30)
    # Noise-free and P = 8 >= n = 4: the observer fit is exact up to the
    # least-squares round-off (measured 1e-13).
    assert np.max(abs(r.markov - truth)) < 1e-9
    assert r.relative_residual < 1e-10


def test_okid_matches_modred(stable4, rng):
    modred = pytest.importorskip("modred", reason="modred did not install")
    u = rng.standard_normal((4000, 1))
    y = simulate(stable4, u) + 1e-3 * rng.standard_normal((4000, 1))
    K = 40
    mine = cavity.okid(u, y, markov=K - 1, observer_order=K - 1, remove_mean=False).markov
    theirs = np.asarray(modred.OKID(u.T, y.T, K))  # [time, output, input]
    truth = cavity.markov_of_system((*stable4, 1.0), K - 1)
    assert theirs.shape == mine.shape
    # Both are least-squares fits of the same observer model; modred keeps
    # the first P rows (zero initial state), the crate drops them. With
    # 1e-3 sensor noise both land within 3e-3 of the truth (measured:
    # cavity 8e-4, modred 8e-4) and within 1e-3 of each other.
    assert np.max(abs(mine - truth)) < 3e-3
    assert np.max(abs(theirs - truth)) < 3e-3
    assert np.max(abs(mine - theirs)) < 1e-3


def test_ocid_on_the_lab_record(lab_csv):
    path, (A, B, C, D, dt) = lab_csv
    rec = cavity.read_record(path)
    assert rec.closed_loop
    for route in ("indirect", "direct"):
        r = cavity.ocid(rec.uw, rec.uf, rec.y, markov=60, observer_order=40, route=route)
        truth = cavity.markov_of_system((A, B, C, D, dt), 60)
        scale = np.max(abs(truth))
        # uf = -0.2 y exactly, so the controller's sequence is -0.2, 0, 0, ...
        assert r.controller_markov[0, 0, 0] == pytest.approx(-0.2, abs=1e-9)
        assert np.max(abs(r.controller_markov[1:])) < 1e-9
        # The plant's, with 1e-3 sensor noise on 20000 samples: within 2 %
        # of the largest (measured 0.3 % indirect, 0.2 % direct).
        assert np.max(abs(r.markov - truth)) < 0.02 * scale, route
