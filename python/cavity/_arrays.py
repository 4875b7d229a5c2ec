"""Checks and conversions of what users pass: array-likes to float64
C-ordered arrays of the right rank, state spaces from tuples or
python-control objects."""

import numbers

import numpy as np

__all__ = ["as_array", "as_ss", "as_signal"]


def as_array(x, name, ndim, allow_nan=False):
    """`x` as a float64 C-contiguous array of rank `ndim`.

    Raises TypeError for complex, text or object data and ValueError for a
    wrong rank or non-finite values (unless `allow_nan`).
    """
    try:
        a = np.asarray(x)
    except Exception as e:  # ragged lists and the like
        raise ValueError(f"{name}: cannot be read as an array ({e})") from None
    if a.dtype.kind == "c":
        raise TypeError(f"{name}: complex data (dtype {a.dtype}); expected real numbers")
    if a.dtype.kind not in "biuf":
        raise TypeError(f"{name}: dtype {a.dtype} is not numeric; expected real numbers")
    if a.ndim != ndim:
        raise ValueError(f"{name}: has {a.ndim} dimension(s) (shape {a.shape}); expected {ndim}")
    a = np.ascontiguousarray(a, dtype=np.float64)
    if not allow_nan and not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))[0]
        raise ValueError(f"{name}: holds NaN or Inf (first at index {tuple(int(i) for i in bad)})")
    return a


def as_signal(x, name):
    """A record's channel: N samples (1-D) or N x channels (2-D), as N x m."""
    a = np.asarray(x)
    if a.ndim == 1:
        a = a[:, None]
    return as_array(a, name, 2)


def _matrix(x, name):
    a = np.asarray(x)
    if a.ndim == 0:
        a = a.reshape(1, 1)
    return as_array(a, name, 2)


def as_ss(sys, name="sys", dt=None):
    """(A, B, C, D, dt) from a cavity StateSpace, a python-control
    StateSpace, an (A, B, C, D) tuple with `dt`, or (A, B, C, D, dt); a
    Model or Controller (anything with a StateSpace `.sys`) gives its system."""
    inner = getattr(sys, "sys", None)
    if inner is not None and not hasattr(sys, "A"):
        sys = inner
    if hasattr(sys, "A") and hasattr(sys, "B") and hasattr(sys, "C") and hasattr(sys, "D"):
        mats = (sys.A, sys.B, sys.C, sys.D)
        sdt = getattr(sys, "dt", None)
        if sdt is True or sdt is None or sdt == 0:
            # python-control: True is "discrete, unspecified"; 0 continuous.
            if dt is None:
                raise ValueError(
                    f"{name}: a continuous or unspecified-dt system; the toolkit works in "
                    "discrete time: give a discrete-time system or dt="
                )
            sdt = dt
    elif isinstance(sys, (tuple, list)) and len(sys) in (4, 5):
        mats = tuple(sys[:4])
        sdt = sys[4] if len(sys) == 5 else dt
        if sdt is None:
            raise ValueError(f"{name}: an (A, B, C, D) tuple needs dt= (or give (A, B, C, D, dt))")
    else:
        raise TypeError(
            f"{name}: expected a StateSpace (cavity or python-control) or an (A, B, C, D[, dt]) "
            f"tuple, got {type(sys).__name__}"
        )
    if not isinstance(sdt, numbers.Real):
        raise TypeError(f"{name}: dt = {sdt!r} is not a number")
    a, b, c, d = (_matrix(m, f"{name}.{k}") for m, k in zip(mats, "ABCD"))
    n = a.shape[0]
    # Empty-state systems arrive from python-control as 0 x 0 with 0-wide B, C.
    if n == 0:
        b = b.reshape(0, d.shape[1])
        c = c.reshape(d.shape[0], 0)
    return (a, b, c, d, float(sdt))
