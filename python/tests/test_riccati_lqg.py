"""DARE, LQR and LQG against SciPy and python-control."""

import numpy as np
import pytest
import scipy.linalg as sla

import cavity

ct = pytest.importorskip("control")


def problem(rng, n=6, m=2):
    A = rng.standard_normal((n, n))
    A *= 1.05 / max(abs(np.linalg.eigvals(A)))  # one unstable mode at least
    B = rng.standard_normal((n, m))
    Q = np.eye(n) + 0.1 * np.ones((n, n))
    R = np.eye(m) * 0.5
    return A, B, Q, R


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_dare_matches_scipy_and_python_control(seed):
    A, B, Q, R = problem(np.random.default_rng(seed))
    X, K, info = cavity.dare(A, B, Q, R)
    Xs = sla.solve_discrete_are(A, B, Q, R)
    # Both solvers are backward stable: agreement to ~1e-12 relative was
    # seen on these problems; 1e-9 leaves room for conditioning.
    assert np.linalg.norm(X - Xs) / np.linalg.norm(Xs) < 1e-9
    Xc, Lc, Gc = ct.dare(A, B, Q, R)
    assert np.linalg.norm(X - Xc) / np.linalg.norm(Xc) < 1e-9
    assert np.linalg.norm(K - Gc) / np.linalg.norm(Gc) < 1e-9
    assert info["residual"] < 1e-12
    assert info["closed_loop_radius"] < 1


def test_dlqr_matches_python_control():
    A, B, Q, R = problem(np.random.default_rng(4))
    K, X, E = cavity.dlqr(A, B, Q, R)
    Kc, Xc, Ec = ct.dlqr(A, B, Q, R)
    assert np.allclose(K, Kc, rtol=1e-9, atol=1e-12)
    assert np.allclose(X, Xc, rtol=1e-9, atol=1e-12)
    assert np.allclose(np.sort_complex(E), np.sort_complex(Ec), atol=1e-9)


def test_dare_reports_an_unstabilizable_problem():
    A = np.diag([1.2, 0.5])
    B = np.array([[0.0], [1.0]])  # the unstable mode is not reachable
    with pytest.raises(ValueError, match="stabiliz"):
        cavity.dare(A, B, np.eye(2), np.eye(1))


def test_lqg_gains_and_loop_against_scipy_and_python_control(stable4):
    A, B, C, D = stable4
    A = A.copy()
    A[:2, :2] *= 1.06  # make the first mode unstable (|z| = 1.007)
    sys = ct.ss(A, B, C, D, 0.01)
    qu, nv, pv = 0.1, 1e-2, 2.0
    d = cavity.lqg(sys, qu=qu, noise_var=nv, process_var=pv)
    # Regulator: Qx = C'C, Qu = qu.
    X = sla.solve_discrete_are(A, B, C.T @ C, qu * np.eye(1))
    K = np.linalg.solve(qu * np.eye(1) + B.T @ X @ B, B.T @ X @ A)
    assert np.allclose(d.K, K, rtol=1e-9, atol=1e-12)
    assert np.allclose(d.X, X, rtol=1e-9, atol=1e-12)
    # Predictor: W = pv B B', V = nv; L = A Y C' (C Y C' + V)^-1.
    Y = sla.solve_discrete_are(A.T, C.T, pv * B @ B.T, nv * np.eye(1))
    L = A @ Y @ C.T @ np.linalg.inv(C @ Y @ C.T + nv * np.eye(1))
    assert np.allclose(d.L, L, rtol=1e-9, atol=1e-12)
    # The loop u = uw - uf with uf = controller(y), rebuilt by python-control:
    # its poles are the separation poles eig(A - B K) and eig(A - L C).
    loop = ct.feedback(sys, d.controller.to_control(), sign=-1)
    mine = np.sort_complex(np.linalg.eigvals(loop.A))
    sep = np.sort_complex(np.concatenate([np.linalg.eigvals(A - B @ K),
                                          np.linalg.eigvals(A - L @ C)]))
    assert np.allclose(np.sort_complex(d.closed_loop_poles), sep, atol=1e-9)
    assert np.allclose(mine, sep, atol=1e-9)
    assert d.closed_loop_spectral_radius == pytest.approx(max(abs(sep)), abs=1e-12)


def test_margins_match_python_control(stable4):
    A, B, C, D = stable4
    plant = ct.ss(A, B, C, D, 1.0)
    d = cavity.lqg(plant, qu=1.0, noise_var=1.0)
    L = plant * d.controller.to_control()
    m = d.margins
    gm, pm, sm, wpc, wgc, wms = ct.stability_margins(L, returnall=True)
    # python-control solves for the crossings too: agreement to 1e-7 seen.
    assert m["gain_margin_db"] == pytest.approx(20 * np.log10(min(gm)), abs=1e-6)
    # Each gain crossover of the crate is one of python-control's, with the
    # same phase margin there. (python-control also reports a spurious
    # crossing at 1.097 rad/sample where |L| = 0.31, and takes the smallest
    # margin over all, so its single answer is not a reference here.)
    w = 2 * np.pi * np.array(m["gain_crossover_hz"])  # dt = 1
    for wi in w:
        assert np.min(abs(wgc - wi)) < 1e-6
        assert abs(abs(L(np.exp(1j * wi))) - 1) < 1e-9
    at = 2 * np.pi * m["phase_margin_hz"]
    k = np.argmin(abs(wgc - at))
    assert m["phase_margin_deg"] == pytest.approx(pm[k], abs=1e-6)
    # And from the frequency response: the phase there is pm - 180 degrees.
    assert np.angle(L(np.exp(1j * at)), deg=True) == pytest.approx(m["phase_margin_deg"] - 180,
                                                                     abs=1e-6)
    assert m["closed_loop_stable"]


@pytest.mark.parametrize("method", ["lqg", "loop_shaping"])
def test_disk_margin_matches_python_control(stable4, method):
    A, B, C, D = stable4
    A = A.copy()
    A[:2, :2] *= 1.06  # an unstable mode, so the loop matters
    plant = ct.ss(A, B, C, D, 0.01)
    if method == "lqg":
        d = cavity.lqg(plant, qu=0.1, noise_var=1e-2, process_var=2.0)
    else:
        d = cavity.loop_shaping(plant)
    disk = d.margins["disk"]
    dm = cavity.margins(d.controller, plant)["disk"]
    assert dm == d.margins["disk"]
    L = plant * d.controller.to_control()
    # python-control's balanced (skew 0) disk margin on a dense grid that
    # holds the crate's critical frequency: its worst case over the grid is
    # the crate's alpha where the crate found the true peak.
    at = 2 * np.pi * disk["critical_hz"]
    omega = np.sort(np.concatenate([np.linspace(1e-3, np.pi / 0.01, 20001), [at]]))
    DM, DGM, DPM = ct.disk_margins(L, omega, skew=0.0)
    # Agreement to ~1e-12 seen; 1e-9 leaves room for the frequency response.
    assert disk["alpha"] == pytest.approx(DM, rel=1e-9)
    # python-control's DGM is in dB already; a balanced disk is symmetric.
    assert disk["upper_gain_db"] == pytest.approx(DGM, rel=1e-9)
    assert disk["lower_gain_db"] == pytest.approx(-DGM, rel=1e-9)
    assert disk["phase_deg"] == pytest.approx(DPM, rel=1e-9)
    # The disk's guarantees are within the classic margins.
    assert disk["upper_gain_db"] <= d.margins["upper_gain_margin_db"] + 1e-9
    assert disk["phase_deg"] <= d.margins["phase_margin_deg"] + 1e-9


def test_disk_margin_is_none_for_an_unstable_loop(stable4):
    A, B, C, D = stable4
    plant = ct.ss(A, B, C, D, 1.0)
    # A gain of -50 in the loop (uf = -50 y, u = uw + 50 y) destabilizes it.
    m = cavity.margins(ct.ss([], [], [], [[-50.0]], 1.0), plant)
    assert not m["closed_loop_stable"]
    assert m["disk"] is None
