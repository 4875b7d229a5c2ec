"""Shared fixtures: seeded systems and records, and the binary for the
comparisons with the command line."""

import os
import shutil

import numpy as np
import pytest


def modal(pairs, B, C, D=None):
    """A real block-diagonal system with blocks r [[cos t, sin t], [-sin t, cos t]]."""
    n = 2 * len(pairs)
    A = np.zeros((n, n))
    for i, (r, t) in enumerate(pairs):
        A[2 * i:2 * i + 2, 2 * i:2 * i + 2] = r * np.array([[np.cos(t), np.sin(t)],
                                                           [-np.sin(t), np.cos(t)]])
    B = np.asarray(B, float).reshape(n, -1)
    C = np.asarray(C, float).reshape(-1, n)
    D = np.zeros((C.shape[0], B.shape[1])) if D is None else np.asarray(D, float)
    return A, B, C, D


@pytest.fixture
def rng():
    return np.random.default_rng(20261225)


@pytest.fixture
def stable4():
    """Two lightly damped stable modes, SISO."""
    return modal([(0.95, 0.3), (0.9, 1.1)], [1.0, 0.0, 0.5, 0.0], [0.0, 1.0, 0.0, 0.4])


def lab_record(path, n=20000, seed=7):
    """The lab record of scripts/python-example: an unstable mode (|z| =
    1.01) and a stable one, held by uf = -0.2 y (closed-loop radius 0.978),
    forced by white uw, sensor noise 1e-3; columns time, y, uw, uf."""
    rng = np.random.default_rng(seed)
    r, t = 1.01, 0.3
    A = np.array([[r * np.cos(t), -r * np.sin(t), 0, 0], [r * np.sin(t), r * np.cos(t), 0, 0],
                  [0, 0, 0.9 * np.cos(1.1), -0.9 * np.sin(1.1)],
                  [0, 0, 0.9 * np.sin(1.1), 0.9 * np.cos(1.1)]])
    B = np.array([1.0, 0.0, 0.5, 0.0])
    C = np.array([0.0, 1.0, 0.0, 0.4])
    dt = 1e-3
    x = np.zeros(4)
    rows = np.empty((n, 4))
    for k in range(n):
        y = C @ x + 1e-3 * rng.standard_normal()
        uw = rng.standard_normal()
        uf = -0.2 * y
        rows[k] = (k * dt, y, uw, uf)
        x = A @ x + B * (uw - uf)
    np.savetxt(path, rows, delimiter=",", header="time,y,uw,uf", comments="")
    return A, B.reshape(4, 1), C.reshape(1, 4), np.zeros((1, 1)), dt


@pytest.fixture(scope="session")
def lab_csv(tmp_path_factory):
    d = tmp_path_factory.mktemp("lab")
    p = d / "rig.csv"
    truth = lab_record(p)
    return str(p), truth


@pytest.fixture(scope="session")
def cavity_bin():
    b = os.environ.get("CAVITY_BIN") or shutil.which("cavity")
    if not b or not os.path.exists(b):
        pytest.fail("CAVITY_BIN is not set to the cavity binary (scripts/test-python sets it)")
    return os.path.abspath(b)
