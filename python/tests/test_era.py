"""ERA against python-control's eigensys_realization on exact Markov parameters."""

import numpy as np
import pytest

import cavity
from conftest import modal

ct = pytest.importorskip("control")


def systems():
    siso = modal([(0.95, 0.3), (0.9, 1.1)], [1.0, 0.0, 0.5, 0.0], [0.0, 1.0, 0.0, 0.4])
    mimo = modal([(0.97, 0.4), (0.85, 1.4), (0.6, 2.5)],
                 [[0.3, 0.1], [-0.2, 0.4], [0.5, -0.1], [0.1, 0.2], [-0.4, 0.3], [0.25, -0.2]],
                 [[0.2, 0.4, -0.3, 0.35, 0.15, -0.25], [0.1, -0.3, 0.2, 0.25, -0.35, 0.3]],
                 [[0.2, -0.1], [0.05, 0.3]])
    return [("siso", siso), ("mimo", mimo)]


@pytest.mark.parametrize("name,sys", systems())
def test_era_matches_eigensys_realization(name, sys):
    A, B, C, D = sys
    n = A.shape[0]
    K = 80
    Y = cavity.markov_of_system((A, B, C, D, 1.0), K)
    r = cavity.era(Y, order=n, dt=0.5, block_rows=40, block_cols=40)
    # python-control's layout is (outputs, inputs, time).
    # (Its dt= would rescale B by dt for a unit-area impulse: dt=True does not.)
    ref, S = ct.eigensys_realization(np.moveaxis(Y, 0, -1), n, m=40, n=40, dt=True)
    assert r.sys.dt == 0.5
    # Same Hankel matrix, so the same singular values to round-off.
    assert np.allclose(r.hankel_singular_values[:n], S[:n], rtol=1e-10)
    # Realizations differ by a similarity; poles and Markov parameters do not.
    mine = np.sort_complex(np.linalg.eigvals(r.sys.A))
    theirs = np.sort_complex(np.linalg.eigvals(ref.A))
    truth = np.sort_complex(np.linalg.eigvals(A))
    assert np.allclose(mine, theirs, atol=1e-9)
    assert np.allclose(mine, truth, atol=1e-9)
    Ym = cavity.markov_of_system(r.sys, K)
    Yr = cavity.markov_of_system((ref.A, ref.B, ref.C, ref.D, 1.0), K)
    assert np.max(abs(Ym - Y)) < 1e-10 * np.max(abs(Y))
    assert np.max(abs(Ym - Yr)) < 1e-10 * np.max(abs(Y))
    # The discarded singular values are round-off: the bound is tiny.
    assert r.hinf_bound < 1e-10 * S[0]


def test_era_energy_and_unpacking():
    A, B, C, D = systems()[0][1]
    Y = cavity.markov_of_system((A, B, C, D, 1.0), 60)
    r = cavity.era(Y[:, 0, 0], energy=0.999999)  # 1-D SISO sequence
    assert r.sys.nstates == 4
    a, b, c, d, hsv, bound = r
    assert a.shape == (4, 4) and b.shape == (4, 1) and hsv.ndim == 1 and bound >= 0
    assert r.to_control().nstates == 4
