"""The nu-gap against the truth pairs of the project's notes
(loop-shaping-and-nu-gap.md, section 4: six printed decimals), and the
loop-shaping design against its demo plants (section 2)."""

import numpy as np
import pytest

import cavity
from conftest import modal


def tf(num, den, dt=1.0):
    """A SISO (A, B, C, D, dt) from polynomial coefficients in z."""
    from scipy.signal import tf2ss
    A, B, C, D = tf2ss(num, den)
    return (A, B, C, D, dt)


R = 1.015
PAIRS = {
    "a": (tf([0.1, 0.05], np.polymul([1, -0.9], [1, -0.6])),
          tf([0.11, 0.055], np.polymul([1, -0.91], [1, -0.6])), 0.053101, True),
    "b": (tf([0.5], [1, -1.2]), tf([0.55], [1, -1.2]), 0.047619, True),
    "c": (tf([0.001], [1, -0.99]), tf([0.001], [1, -1.01]), 1.0, False),
    "c2": (tf([0.05], [1, -0.99]), tf([0.05], [1, -1.01]), 0.384615, True),
    "d": (tf([0.02, 0.01], [1, -2 * R * np.cos(0.5), R * R]),
          tf([0.02, 0.01], [1, -2 * R * np.cos(0.515), R * R]), 0.385075, True),
    "f": (tf([0.1], [1, -1.0]), tf([0.1], [1, -0.98]), 0.196116, True),
}


def pair_e():
    A1 = np.array([[0.9, 0.3, 0, 0], [-0.3, 0.9, 0, 0], [0, 0, 1.05, 0], [0, 0, 0, 0.5]])
    B = np.array([[0.1, 0], [0, 0.1], [0.1, 0.05], [0, 0.2]])
    C = np.array([[1.0, 0, 1, 0], [0, 1, 0, 1]])
    A2 = A1.copy()
    A2[2, 2] = 1.06
    return (A1, B, C, np.array([[0.1, 0], [0, 0]]), 1.0), (A2, B, C, np.array([[0.12, 0], [0, 0]]), 1.0)


@pytest.mark.parametrize("pid", sorted(PAIRS))
def test_nugap_truth_pairs(pid):
    p1, p2, value, holds = PAIRS[pid]
    g = cavity.nugap(p1, p2)
    # Six printed decimals in the notes: half a unit of the last.
    assert g.value == pytest.approx(value, abs=5e-7), pid
    assert g.winding_condition == holds
    # Symmetric in its arguments.
    assert cavity.nugap(p2, p1).value == pytest.approx(g.value, abs=1e-9)
    # The curve never exceeds the sup (which the crate refines off-grid).
    assert np.all(g.chordal <= g.max_chordal + 1e-12)
    assert g.freqs.shape == g.chordal.shape == (1000,)


def test_nugap_pair_e_mimo():
    p1, p2 = pair_e()
    assert cavity.nugap(p1, p2).value == pytest.approx(0.098871, abs=5e-7)


def test_nugap_pair_c_is_one_despite_a_small_chordal_distance():
    p1, p2, _, _ = PAIRS["c"]
    g = cavity.nugap(p1, p2)
    # The notes: sup kappa = 0.2/1.01; the winding condition fails.
    assert g.max_chordal == pytest.approx(0.2 / 1.01, abs=1e-6)
    assert g.value == 1.0


def test_nugap_accepts_python_control_systems():
    ct = pytest.importorskip("control")
    p1, p2, value, _ = PAIRS["a"]
    g = cavity.nugap(ct.ss(*p1), ct.ss(*p2))
    assert g.value == pytest.approx(value, abs=5e-7)


def test_loop_shaping_demo_plant_siso():
    A, B, C, D = modal([(1.015, 0.6), (0.97, 0.25), (0.90, 1.5)],
                       [0.3, -0.2, 0.5, 0.1, -0.4, 0.25], [0.2, 0.4, -0.3, 0.35, 0.15, -0.25])
    # W1 = 0.5 (z - 0.9) / (z - 1) = 0.5 + 0.05 / (z - 1).
    w1 = (np.array([[1.0]]), np.array([[1.0]]), np.array([[0.05]]), np.array([[0.5]]), 0.1)
    d = cavity.loop_shaping((A, B, C, D, 0.1), weight=w1, gamma_factor=1.1)
    # Notes [2.2]: gamma_min 1.916077, gamma 2.107685, b = 0.480074 (route A).
    assert d.gamma_min == pytest.approx(1.916077, abs=6e-7)
    assert d.gamma == pytest.approx(1.1 * d.gamma_min, rel=1e-12)
    assert d.b == pytest.approx(0.480074, abs=2e-6)
    assert d.closed_loop_spectral_radius < 1
    # b(G, K) of the unshaped loop from an independent frequency sweep:
    # min |1 + P C| / sqrt((1 + |P|^2)(1 + |C|^2)) with u = -C y.
    z = np.exp(1j * np.linspace(1e-6, np.pi, 20001))

    def resp(s, z):
        a, b, c, dd = s
        return np.array([(c @ np.linalg.solve(zi * np.eye(a.shape[0]) - a, b) + dd)[0, 0]
                         for zi in z])
    P = resp((A, B, C, D), z)
    K = resp(tuple(d.controller.sys), z)
    b = np.min(abs(1 + P * K) / np.sqrt((1 + abs(P) ** 2) * (1 + abs(K) ** 2)))
    assert d.b_unshaped == pytest.approx(b, abs=1e-4)  # grid of 20001 points
    assert cavity.stability_margin((A, B, C, D, 0.1), d.controller.sys) == pytest.approx(
        d.b_unshaped, abs=1e-9)


def test_loop_shaping_demo_plant_mimo():
    A, B, C, D = modal([(1.015, 0.8), (0.96, 0.3), (0.85, 2.0)],
                       [[0.3, 0.1], [-0.2, 0.4], [0.5, -0.1], [0.1, 0.2], [-0.4, 0.3], [0.25, -0.2]],
                       [[0.2, 0.4, -0.3, 0.35, 0.15, -0.25], [0.1, -0.3, 0.2, 0.25, -0.35, 0.3]],
                       [[0.2, -0.1], [0.05, 0.3]])
    d = cavity.loop_shaping((A, B, C, D, 1.0))
    # Notes [2.6]: gamma_min 1.822814, b = 0.513262 (route A, factor 1.1).
    assert d.gamma_min == pytest.approx(1.822814, abs=6e-7)
    assert d.b == pytest.approx(0.513262, abs=2e-6)
    assert d.margins is None  # MIMO: no SISO margins
