"""Bad input raises a clear exception, never crashes the interpreter;
float32 and non-contiguous arrays are taken."""

import numpy as np
import pytest

import cavity


def test_bad_shapes(stable4):
    A, B, C, D = stable4
    with pytest.raises(ValueError, match="dimension"):
        cavity.dare(A, B, np.eye(3), np.eye(1))
    with pytest.raises(ValueError, match="B has 3 rows"):
        cavity.nugap((A, B[:3], C, D, 1.0), (A, B, C, D, 1.0))
    with pytest.raises(ValueError, match="expected 3"):
        cavity.era(np.ones((4, 4)), order=2)
    with pytest.raises(ValueError, match="expected 2"):
        cavity.dare(np.ones(3), B, A, np.eye(1))


def test_nan_and_inf(stable4, rng):
    A, B, C, D = stable4
    u = rng.standard_normal(500)
    y = u.copy()
    y[17] = np.nan
    with pytest.raises(ValueError, match=r"y: holds NaN or Inf \(first at index \(17, 0\)\)"):
        cavity.okid(u, y, markov=10)
    A2 = A.copy()
    A2[0, 0] = np.inf
    with pytest.raises(ValueError, match="NaN or Inf"):
        cavity.lqg((A2, B, C, D, 1.0), qu=1, noise_var=1)


def test_wrong_dtypes(stable4):
    A, B, C, D = stable4
    with pytest.raises(TypeError, match="complex"):
        cavity.dare(A + 0j, B, np.eye(4), np.eye(1))
    with pytest.raises(TypeError, match="not numeric"):
        cavity.welch(np.array(["a", "b"]))
    with pytest.raises(TypeError, match="StateSpace"):
        cavity.nugap("not a system", (A, B, C, D, 1.0))
    with pytest.raises(TypeError, match="path"):
        cavity.read_model(3.5)
    with pytest.raises(ValueError, match="integer"):
        cavity.era(np.ones(10), order=2.5)


def test_crate_messages_pass_through(rng):
    u = rng.standard_normal(30)
    with pytest.raises(ValueError, match="record too short"):
        cavity.okid(u, u, markov=40, observer_order=20)
    with pytest.raises(ValueError, match="qu = -1: the control weight must be positive"):
        cavity.lqg((np.eye(1) * 0.5, np.eye(1), np.eye(1), np.zeros((1, 1)), 1.0), qu=-1,
                   noise_var=1)
    with pytest.raises(ValueError, match="gamma factor 0.9"):
        cavity.loop_shaping((np.eye(1) * 0.5, np.eye(1), np.eye(1), np.zeros((1, 1)), 1.0),
                            gamma_factor=0.9)
    with pytest.raises(ValueError, match="tuple needs dt"):
        cavity.nugap((np.eye(1), np.eye(1), np.eye(1), np.eye(1)), (np.eye(1),) * 4)


def test_files_raise_oserror(tmp_path):
    with pytest.raises(OSError, match="nothing.h5"):
        cavity.read_model(tmp_path / "nothing.h5")
    bad = tmp_path / "bad.csv"
    bad.write_text("time,y\n0,1\n")
    with pytest.raises(OSError, match="bad.csv"):
        cavity.read_record(bad)
    with pytest.raises(OSError, match="unknown data format"):
        cavity.identify(tmp_path / "x.txt", order=2)


def test_float32_and_fortran_order_give_the_float64_result(stable4):
    A, B, C, D = stable4
    Q = C.T @ C + 1e-3 * np.eye(4)
    X, K, _ = cavity.dare(A, B, Q, np.eye(1))
    Xf, Kf, _ = cavity.dare(np.asfortranarray(A), B, np.asfortranarray(Q), np.eye(1))
    assert np.array_equal(X, Xf) and np.array_equal(K, Kf)
    X32, _, _ = cavity.dare(A.astype(np.float32), B.astype(np.float32),
                            Q.astype(np.float32), np.eye(1, dtype=np.float32))
    assert np.allclose(X32, X, rtol=1e-5)
    Y = cavity.markov_of_system((A, B, C, D, 1.0), 40)
    r1 = cavity.era(Y, order=4)
    r2 = cavity.era(np.moveaxis(np.moveaxis(Y, 0, -1).copy(), -1, 0), order=4)  # strided
    assert np.array_equal(r1.sys.A, r2.sys.A)
