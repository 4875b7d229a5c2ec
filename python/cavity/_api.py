"""The public functions: argument checks and defaults here, the numbers in
the compiled module `_cavity`."""

import os

import numpy as np

from . import _cavity
from ._arrays import as_array, as_signal, as_ss
from ._types import (
    Controller, EraResult, Identified, LoopShapingDesign, LqgDesign, MarkovResult, Model,
    NuGap, Record, StateSpace, TfEstimate,
)


def _count(v, name, minimum=0):
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < minimum:
        raise ValueError(f"{name} = {v!r}: expected an integer >= {minimum}")
    return int(v)


def _real(v, name):
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} = {v!r}: expected a real number")
    v = float(v)
    if not np.isfinite(v):
        raise ValueError(f"{name} = {v}: expected a finite number")
    return v


def _ss(t):
    return StateSpace._from(t)


def _markov_default(markov, observer_order):
    k = _count(markov, "markov", 1)
    p = max(k // 2, 1) if observer_order is None else _count(observer_order, "observer_order", 1)
    return k, p


def okid(u, y, markov, observer_order=None, *, remove_mean=True):
    """Markov parameters of a plant from one input-output record (OKID).

    Parameters
    ----------
    u : array_like, shape (N,) or (N, p)
        Plant input (closed loop: the measured u = uw - uf).
    y : array_like, shape (N,) or (N, q)
        Plant output.
    markov : int
        Number K of Markov parameters beyond Y_0.
    observer_order : int, optional
        Observer horizon P; default ``max(markov // 2, 1)`` (the relation
        ``cavity identify``'s defaults keep, K = 2P). Keep it several times
        the model order.
    remove_mean : bool, default True
        Remove each channel's mean first.

    Returns
    -------
    MarkovResult
        ``markov`` (K+1, q, p) with ``markov[0] = D``, ``observer_markov``
        (K, q, q) and ``relative_residual`` (RMS residual / RMS y).

    Examples
    --------
    >>> import numpy as np, cavity
    >>> rng = np.random.default_rng(0); u = rng.standard_normal(2000)
    >>> y = np.convolve(u, 0.5 ** np.arange(30))[:2000]
    >>> r = cavity.okid(u, y, markov=10, observer_order=10)
    >>> np.round(r.markov[:4, 0, 0], 6)
    array([1.   , 0.5  , 0.25 , 0.125])
    """
    k, p = _markov_default(markov, observer_order)
    d = _cavity.okid(as_signal(u, "u"), as_signal(y, "y"), k, p, bool(remove_mean))
    return MarkovResult(d["markov"], d["observer_markov"], d["relative_residual"])


def ocid(uw, uf, y, markov, observer_order=None, *, route="indirect", remove_mean=True):
    """Plant and controller Markov parameters from a closed-loop record (OCID).

    The plant receives u = uw - uf, where uw is the external forcing and uf
    the controller's output.

    Parameters
    ----------
    uw, uf : array_like, shape (N,) or (N, p)
        Forcing and controller output.
    y : array_like, shape (N,) or (N, q)
        Plant output (the controller's measurement).
    markov : int
        Number K of Markov parameters beyond Y_0.
    observer_order : int, optional
        Observer horizon P; default ``max(markov // 2, 1)``.
    route : {"indirect", "direct"}, default "indirect"
        "indirect" identifies the closed loop from uw and deconvolves the
        plant (robust with a high-gain stabilizer); "direct" regresses y
        on the measured u.
    remove_mean : bool, default True

    Returns
    -------
    MarkovResult
        With ``controller_markov`` (K+1, p, q): the controller y -> uf.
    """
    k, p = _markov_default(markov, observer_order)
    if route not in ("indirect", "direct"):
        raise ValueError(f"route = {route!r}: expected 'indirect' or 'direct'")
    d = _cavity.ocid(as_signal(y, "y"), as_signal(uw, "uw"), as_signal(uf, "uf"), k, p,
                     bool(remove_mean), route)
    return MarkovResult(d["markov"], d["observer_markov"], d["relative_residual"],
                        d["controller_markov"])


def _markov_array(markov):
    m = np.asarray(markov)
    if m.ndim == 1:
        m = m[:, None, None]
    return as_array(m, "markov", 3)


def era(markov, order=None, dt=1.0, *, energy=None, block_rows=None, block_cols=None):
    """A balanced realization from Markov parameters (Eigensystem
    Realization Algorithm).

    Parameters
    ----------
    markov : array_like, shape (K+1, q, p) or (K+1,)
        Y_0 .. Y_K with ``markov[0] = D`` (a 1-D sequence is SISO). This is
        time first; python-control's ``eigensys_realization`` takes
        (q, p, K+1): ``np.moveaxis(Y, -1, 0)`` converts.
    order : int, optional
        Model order n. Give this or `energy`.
    dt : float, default 1.0
        Sampling interval of the model.
    energy : float, optional
        Choose the smallest n holding this fraction (0, 1] of the sum of
        the Hankel singular values.
    block_rows, block_cols : int, optional
        Hankel block rows a (default K/2) and columns b (default K - a).

    Returns
    -------
    EraResult
        ``sys`` (A, B, C, D), ``hankel_singular_values``, ``hinf_bound``
        (2 x the sum of the discarded singular values) and ``rank``;
        unpacks as ``A, B, C, D, hsv, bound = era(...)``.

    Examples
    --------
    >>> import numpy as np, cavity
    >>> r = cavity.era(0.9 ** np.arange(41) * (np.arange(41) > 0), order=1)
    >>> float(np.round(r.sys.A[0, 0], 12))
    0.9
    """
    if order is not None:
        order = _count(order, "order", 1)
    if energy is not None:
        energy = _real(energy, "energy")
    if block_rows is not None:
        block_rows = _count(block_rows, "block_rows", 1)
    if block_cols is not None:
        block_cols = _count(block_cols, "block_cols", 1)
    d = _cavity.era(_markov_array(markov), _real(dt, "dt"), order, energy, block_rows,
                    block_cols)
    return EraResult(_ss(d["sys"]), d["hankel_singular_values"], d["hinf_bound"], d["rank"])


def markov_of_system(sys, k_max, dt=None):
    """Exact Markov parameters Y_0 = D, Y_k = C A^(k-1) B, k = 1..k_max, of a
    system, shaped (k_max+1, q, p)."""
    a, b, c, d, _ = as_ss(sys, "sys", dt=1.0 if dt is None else dt)
    out = np.empty((_count(k_max, "k_max") + 1, c.shape[0], b.shape[1]))
    out[0] = d
    x = b
    for k in range(1, k_max + 1):
        out[k] = c @ x
        x = a @ x
    return out


def _record_arrays(rec, source="<python record>"):
    """A Record as the compiled module takes it (its attributes typed, as
    the record file holds them)."""
    y = as_signal(rec.y, "record.y")
    uw = None if rec.uw is None else as_signal(rec.uw, "record.uw")
    uf = None if rec.uf is None else as_signal(rec.uf, "record.uf")
    u = as_signal(rec.u, "record.u") if rec.u is not None else uw - uf
    dt = _real(rec.dt, "record.dt")
    time = (np.arange(y.shape[0]) * dt if rec.time is None
            else as_array(rec.time, "record.time", 1))
    return (dt, time, y, u, uw, uf, dict(rec.attrs), source)


def _path(p, name):
    if not isinstance(p, (str, os.PathLike)):
        raise TypeError(f"{name}: expected a path (str or os.PathLike), got {type(p).__name__}")
    return os.fspath(p)


def identify(record, order=None, *, energy=None, markov=None, observer_order=None,
             outputs=None, ocid="indirect", skip=None, out=None):
    """A balanced model from a record: ``cavity identify`` as a function.

    The command's own identification, route rule and defaults: OCID on a
    record whose uf is present and not all zero (a feedback acted), OKID
    of y on u otherwise, then ERA.

    Parameters
    ----------
    record : str, os.PathLike or Record
        A record file (.h5, .mat v7.3 or .csv, read as the command reads
        it) or a Record.
    order : int, optional
        Model order n (or give `energy`).
    energy : float, optional
        Choose n as the smallest order holding this fraction of the sum of
        the Hankel singular values.
    markov : int, optional
        Markov parameters K; default ``max(4 n, 2 P, 20)`` (n = 10 with
        `energy`).
    observer_order : int, optional
        Observer horizon P; default: chosen by the record, the longest
        horizon that predicts its last quarter (held out) one step ahead as
        well as the best, within half a standard error, among horizons up
        to `markov` (or ``4 max(4 n, 10)``); ``observer_order_candidates``
        lists them.
    outputs : sequence of int, optional
        Output columns of y to fit (default all).
    ocid : {"indirect", "direct"}, default "indirect"
        The closed-loop route (see `ocid`).
    skip : float, optional
        Leave out the first `skip` time units (a switch-on transient).
    out : str or os.PathLike, optional
        Write the model file here, the same file ``cavity identify --out``
        writes.

    Returns
    -------
    Identified

    Examples
    --------
    >>> m = cavity.identify("rig.csv", order=4, markov=200, observer_order=40)  # doctest: +SKIP
    >>> m.sys.to_control()                                                      # doctest: +SKIP
    """
    if isinstance(record, Record):
        rec = _record_arrays(record)
    else:
        rec = _path(record, "record")
    spec = {
        "order": None if order is None else _count(order, "order", 1),
        "energy": None if energy is None else _real(energy, "energy"),
        "markov": None if markov is None else _count(markov, "markov", 1),
        "observer_order": (None if observer_order is None
                           else _count(observer_order, "observer_order", 1)),
        "outputs": [] if outputs is None else [_count(c, "outputs") for c in outputs],
        "ocid": ocid,
        "skip": None if skip is None else _real(skip, "skip"),
        "out": None if out is None else _path(out, "out"),
    }
    d = _cavity.identify(rec, _Spec(spec))
    return Identified(
        sys=_ss(d["sys"]), hankel_singular_values=d["hankel_singular_values"],
        hinf_bound=d["hinf_bound"], rank=d["rank"], markov=d["markov"],
        relative_residual=d["relative_residual"], method=d["method"], route=d["route"],
        controller_markov=d["controller_markov"], observer_order=d["observer_order"],
        n_markov=d["n_markov"], poles=d["poles"], y_mean=d["y_mean"], attrs=d["attrs"],
        out=d["out"], observer_order_rule=d["observer_order_rule"],
        observer_order_candidates=d["observer_order_candidates"],
        validation=d["validation"], warnings=d["warnings"],
    )


class _Spec:
    """Attribute access for the compiled module's option structs."""

    def __init__(self, d):
        self.__dict__.update(d)


def dare(A, B, Q, R):
    """The stabilizing solution of the discrete algebraic Riccati equation
    X = A' X A - A' X B (R + B' X B)^-1 B' X A + Q.

    Structure-preserving doubling with a Newton polish, and a PBH check
    that names the failing condition (ValueError) when no stabilizing
    solution exists.

    Parameters
    ----------
    A : array_like, (n, n)
    B : array_like, (n, m)
    Q : array_like, (n, n)
    R : array_like, (m, m), positive definite

    Returns
    -------
    X : ndarray, (n, n)
        As ``scipy.linalg.solve_discrete_are(A, B, Q, R)``.
    K : ndarray, (m, n)
        The gain (R + B' X B)^-1 B' X A: A - B K is stable.
    info : dict
        ``residual`` (relative), ``iterations``, ``newton_steps``,
        ``closed_loop_radius``.
    """
    d = _cavity.dare(as_array(A, "A", 2), as_array(B, "B", 2), as_array(Q, "Q", 2),
                     as_array(R, "R", 2))
    info = {k: d[k] for k in ("residual", "iterations", "newton_steps", "closed_loop_radius")}
    return d["X"], d["K"], info


def dlqr(A, B, Q, R):
    """Discrete LQR for u = -K x, as python-control's ``dlqr``.

    Returns
    -------
    K : ndarray, (m, n)
    X : ndarray, (n, n)
    E : ndarray, (n,)
        Closed-loop eigenvalues of A - B K.
    """
    X, K, _ = dare(A, B, Q, R)
    return K, X, np.linalg.eigvals(np.asarray(A, float) - np.asarray(B, float) @ K)


def _model_in(model):
    """A design's model: (system, its y_mean, its name), from a path, a
    Model, an Identified, or any system."""
    if isinstance(model, (str, os.PathLike)):
        m = read_model(model)
        return {"sys": as_ss(m.sys, "model"), "y_mean": m.attrs.get("y_mean"),
                "source": os.fspath(model)}
    if isinstance(model, (Model, Identified)):
        y = model.attrs.get("y_mean")
        source = model.path if isinstance(model, Model) else model.out
        return {"sys": as_ss(model.sys, "model"),
                "y_mean": None if y is None else [float(v) for v in np.ravel(y)],
                "source": source or ""}
    return {"sys": as_ss(model, "model"), "y_mean": None, "source": ""}


def _actuator(a):
    if a is None:
        return None
    if isinstance(a, dict):
        a = (a["wn"], a["zeta"], a["k"])
    if len(a) != 3:
        raise ValueError(f"actuator = {a!r}: expected (wn, zeta, k)")
    wn, zeta, k = (_real(v, n) for v, n in zip(a, ("actuator wn", "actuator zeta", "actuator k")))
    if wn <= 0 or zeta < 0 or k == 0:
        raise ValueError(f"actuator = {a!r}: expected wn > 0, zeta >= 0 and k != 0")
    return (wn, zeta, k)


def _controller(d):
    design_keys = {"K", "L", "X", "Y", "qu", "noise_var", "process_var", "qx_output",
                   "gamma_factor", "gamma_min", "gamma", "b", "b_unshaped", "weight"}
    design = {k: d[k] for k in design_keys if k in d}
    return Controller(sys=_ss(d["sys"]), method=d["method"], model_file=d["model_file"],
                      u_max=d["u_max"], actuator=d["actuator"], design=design,
                      attrs=d["attrs"], _handle=d["handle"])


def _out(out, u_max):
    return _Spec({"path": None if out is None else _path(out, "out"),
                  "u_max": None if u_max is None else _real(u_max, "u_max")})


def lqg(model, qu, noise_var, *, process_var=1.0, qx_output=None, actuator=None, u_max=None,
        out=None):
    """The LQG regulator of a model (``cavity design --method lqg``).

    Qx = C' diag(qx_output) C, Qu = qu I; the Kalman predictor has process
    noise ``process_var B B'`` at the plant input and measurement noise
    ``noise_var I``. The regulator maps y to uf; the plant gets u = uw - uf.

    Parameters
    ----------
    model : str, os.PathLike, Model, Identified, StateSpace or tuple
        A model file, or a discrete-time system.
    qu : float
        Control weight (positive).
    noise_var : float
        Measurement noise variance (positive).
    process_var : float, default 1.0
    qx_output : sequence of float, optional
        One state weight per output (default all 1: Qx = C' C).
    actuator : (wn, zeta, k), optional
        Second-order actuator k wn^2 / (s^2 + 2 zeta wn s + wn^2) in series
        before the plant (ZOH).
    u_max : float, optional
        Output limit |uf| <= u_max stored in the controller file.
    out : str or os.PathLike, optional
        Write the controller file here (as ``cavity design --out``).

    Returns
    -------
    LqgDesign
    """
    m = _model_in(model)
    qx = None if qx_output is None else [_real(v, "qx_output") for v in qx_output]
    d = _cavity.lqg(_Spec(m), _real(qu, "qu"), _real(noise_var, "noise_var"),
                    _real(process_var, "process_var"), qx, _actuator(actuator), _out(out, u_max))
    c = _controller(d)
    return LqgDesign(
        controller=c, plant=_ss(d["plant"]), K=d["K"], L=d["L"], X=d["X"], Y=d["Y"],
        control_residual=d["control_residual"], filter_residual=d["filter_residual"],
        closed_loop_poles=d["closed_loop_poles"],
        closed_loop_spectral_radius=d["closed_loop_spectral_radius"], margins=d["margins"],
    )


def loop_shaping(model, *, weight=None, gamma_factor=1.1, actuator=None, u_max=None, out=None):
    """A Glover-McFarlane H-infinity loop-shaping regulator
    (``cavity design --method loop-shaping``).

    Parameters
    ----------
    model : str, os.PathLike, Model, Identified, StateSpace or tuple
    weight : str, StateSpace or tuple, optional
        The pre-compensator W1: text ``"gain=K; zeros=Z1,Z2; poles=P1,P2"``
        (continuous roots in rad per time unit, bilinear map), a model file
        path (.h5), or a discrete system with the model's dt. Default 1.
    gamma_factor : float, default 1.1
        gamma = gamma_factor x gamma_min (above 1).
    actuator : (wn, zeta, k), optional
    u_max : float, optional
    out : str or os.PathLike, optional
        Write the controller file here.

    Returns
    -------
    LoopShapingDesign
        With gamma_min, gamma, b (the margin of the shaped loop, which the
        nu-gap theorem uses), b_unshaped and the margins.
    """
    m = _model_in(model)
    if weight is None:
        # `cavity design`'s default, "1"; an identity for several inputs.
        p = m["sys"][1].shape[1]
        w = "1" if p == 1 else (np.zeros((0, 0)), np.zeros((0, p)), np.zeros((p, 0)), np.eye(p),
                                m["sys"][4])
        text = "1"
    elif isinstance(weight, (str, os.PathLike)):
        text = os.fspath(weight)
        w = (as_ss(read_model(text).sys, "weight")
             if text.endswith(".h5") or os.path.isfile(text) else text)
    else:
        w, text = as_ss(weight, "weight", dt=m["sys"][4]), "given as a system"
    d = _cavity.loop_shaping(_Spec(m), w, text, _real(gamma_factor, "gamma_factor"),
                             _actuator(actuator), _out(out, u_max))
    c = _controller(d)
    return LoopShapingDesign(
        controller=c, plant=_ss(d["plant"]), shaped_plant=_ss(d["shaped_plant"]),
        weight=_ss(d["weight_sys"]), shaped_controller=_ss(d["shaped_controller"]),
        gamma_min=d["gamma_min"], gamma=d["gamma"], b=d["b"], b_max=d["b_max"],
        b_unshaped=d["b_unshaped"], riccati_residual=d["riccati_residual"],
        closed_loop_poles=d["closed_loop_poles"],
        closed_loop_spectral_radius=d["closed_loop_spectral_radius"], margins=d["margins"],
    )


def margins(controller, plant):
    """Gain and phase margins of the SISO loop of `plant` and the regulator
    `controller` (y -> uf, u = uw - uf): a dict with gain_margin_db,
    upper/lower_gain_margin_db, phase_margin_deg, phase_margin_hz, the
    crossover frequencies, closed_loop_stable and `disk`, the balanced disk
    margin (Seiler, Packard & Gahinet 2020): a dict with alpha (the largest
    disk radius), lower_gain_db / upper_gain_db and phase_deg (the gain and
    phase changes it tolerates at once) and critical_hz, or None when the
    loop is unstable."""
    return _cavity.margins(as_ss(controller, "controller"), as_ss(plant, "plant"))


def stability_margin(plant, controller):
    """Vinnicombe's generalized stability margin b(P, C) in [0, 1] of the
    loop with u = uw - uf (0 when the loop is unstable)."""
    return _cavity.stability_margin(as_ss(plant, "plant"), as_ss(controller, "controller"))


def nugap(sys1, sys2, *, freqs=None, points=1000, dt=None):
    """Vinnicombe's nu-gap between two discrete-time systems.

    Parameters
    ----------
    sys1, sys2 : StateSpace or tuple
        Same inputs, outputs and dt.
    freqs : array_like, optional
        Frequencies (cycles per time unit) for the chordal-distance curve;
        default `points` from 0 to Nyquist.
    points : int, default 1000
    dt : float, optional
        For (A, B, C, D) tuples without dt.

    Returns
    -------
    NuGap
        ``value`` (1 when the winding condition fails), ``winding_condition``,
        ``max_chordal`` and ``at_hz``, and the curve ``freqs``, ``chordal``.
    """
    s1 = as_ss(sys1, "sys1", dt=dt)
    s2 = as_ss(sys2, "sys2", dt=dt)
    if freqs is None:
        freqs = np.linspace(0.0, 0.5 / s1[4], _count(points, "points", 2))
    f = as_array(freqs, "freqs", 1)
    d = _cavity.nugap(s1, s2, list(f))
    return NuGap(value=d["value"], winding_condition=d["winding_condition"],
                 winding_number=d["winding_number"], max_chordal=d["max_chordal"],
                 at_hz=d["at_hz"], freqs=f, chordal=d["chordal"],
                 unstable_poles=d["unstable_poles"], circle_poles=d["circle_poles"],
                 min_det=d["min_det"])


def _welch_args(dt, nperseg, overlap, remove_mean):
    return (_real(dt, "dt"), _count(nperseg, "nperseg", 2), _real(overlap, "overlap"),
            bool(remove_mean))


def welch(x, dt=1.0, *, nperseg=1024, overlap=0.5, remove_mean=True):
    """One-sided power spectral density by Welch's method (Hann window).

    As ``scipy.signal.welch(x, fs=1/dt, window="hann", nperseg=nperseg,
    noverlap=round(overlap * nperseg), detrend="constant" if remove_mean
    else False)``: density per unit frequency (cycles per time unit).

    Returns
    -------
    freq, psd : ndarray
    """
    d = _cavity.welch(as_array(x, "x", 1), *_welch_args(dt, nperseg, overlap, remove_mean))
    return d


def coherence(x, y, dt=1.0, *, nperseg=1024, overlap=0.5, remove_mean=True):
    """Magnitude-squared coherence |Pxy|^2 / (Pxx Pyy) (Welch, Hann).

    Returns
    -------
    freq, cxy : ndarray
    """
    return _cavity.coherence(as_array(x, "x", 1), as_array(y, "y", 1),
                             *_welch_args(dt, nperseg, overlap, remove_mean))


def tfestimate(u, y, dt=1.0, *, nperseg=1024, overlap=0.5, remove_mean=True):
    """H1 transfer-function estimate H = Puy / Puu from input u to output y
    (MATLAB's ``tfestimate``), with the coherence of u and y.

    Returns
    -------
    TfEstimate
        ``freq``, complex ``h``, ``coherence``, ``segments``.
    """
    d = _cavity.tfestimate(as_array(u, "u", 1), as_array(y, "y", 1),
                           *_welch_args(dt, nperseg, overlap, remove_mean))
    return TfEstimate(d["freq"], d["h"], d["coherence"], d["segments"])


def read_record(path):
    """A record file (.h5, .mat v7.3, .csv) as a Record; raises OSError
    with the reader's message (the file, the key, what was expected)."""
    d = _cavity.read_record(_path(path, "path"))
    return Record(dt=d["dt"], y=d["y"], u=d["u"], uw=d["uw"], uf=d["uf"], time=d["time"],
                  attrs=d["attrs"])


def write_record(record, path):
    """Writes a Record as .h5 or .csv (by the extension), atomically."""
    if not isinstance(record, Record):
        raise TypeError(f"record: expected a cavity.Record, got {type(record).__name__}")
    _cavity.write_record(_record_arrays(record), _path(path, "path"))


def read_model(path):
    """A model file (from ``cavity identify``) as a Model."""
    p = _path(path, "path")
    d = _cavity.read_model(p)
    return Model(sys=_ss(d["sys"]), hankel_singular_values=d["hankel_singular_values"],
                 markov=d["markov"], attrs=d["attrs"], path=p)


def write_model(model, path):
    """Writes a Model or an Identified result as a model file (an
    Identified's is the file ``identify(..., out=path)`` writes). The
    attributes are typed as the file holds them: text, numbers, lists."""
    if not isinstance(model, (Model, Identified)):
        raise TypeError(f"model: expected a cavity.Model or Identified, got {type(model).__name__}")
    _cavity.write_model(as_ss(model.sys, "model.sys"),
                        as_array(model.hankel_singular_values, "hankel_singular_values", 1),
                        _markov_array(model.markov), dict(model.attrs), _path(path, "path"))


def read_controller(path):
    """A controller file (from ``cavity design``) as a Controller."""
    return _controller(_cavity.read_controller(_path(path, "path")))


def write_controller(controller, path):
    """Writes a Controller (read, or designed by `lqg` / `loop_shaping`)
    as the controller file it is, atomically."""
    if isinstance(controller, (LqgDesign, LoopShapingDesign)):
        controller = controller.controller
    if not isinstance(controller, Controller) or controller._handle is None:
        raise TypeError("controller: expected a Controller from read_controller, lqg or "
                        "loop_shaping")
    _cavity.write_controller(controller._handle, _path(path, "path"))


def predictive_fit(model, u, y, *, horizon=10, dt=None):
    """How well a SISO model predicts a record: the fit of its Kalman
    predictor, with the process-to-sensor noise ratio fitted to the data.

    Parameters
    ----------
    model : Model, Identified, StateSpace or tuple
    u, y : array_like, shape (N,)
        Plant input and output (the mean removed, as the model was fitted).
    horizon : int, default 10
        Samples ahead for the k-step prediction.

    Returns
    -------
    dict
        ``one_step_fit``, ``horizon_fit``, ``simulation_fit`` (NRMSE %,
        100 is perfect; None for an unstable model), ``ratio``,
        ``residuals`` (the innovations) and ``predicted``.
    """
    sys = model.sys if isinstance(model, (Model, Identified)) else model
    return _cavity.predictive_fit(as_ss(sys, "model", dt=dt), as_array(u, "u", 1),
                                  as_array(y, "y", 1), _count(horizon, "horizon", 1))
