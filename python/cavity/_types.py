"""The result and file types: plain dataclasses holding numpy arrays and
numbers, each convertible to python-control where that applies."""

from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

import numpy as np

__all__ = [
    "StateSpace", "Record", "Model", "Controller", "MarkovResult", "EraResult",
    "Identified", "LqgDesign", "LoopShapingDesign", "NuGap", "TfEstimate",
]


def _control():
    try:
        import control
    except ImportError:
        raise ImportError(
            "to_control() needs python-control (pip install control); the rest of cavity does not"
        ) from None
    return control


@dataclass
class StateSpace:
    """A discrete-time system x[k+1] = A x[k] + B u[k], y[k] = C x[k] + D u[k].

    Unpacks as ``A, B, C, D = sys``; ``sys.to_control()`` gives a
    ``control.StateSpace`` with the same sampling time.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float

    @classmethod
    def _from(cls, t):
        return cls(*t)

    def __iter__(self):
        return iter((self.A, self.B, self.C, self.D))

    @property
    def nstates(self):
        return self.A.shape[0]

    @property
    def ninputs(self):
        return self.B.shape[1]

    @property
    def noutputs(self):
        return self.C.shape[0]

    def poles(self):
        """Eigenvalues of A."""
        return np.linalg.eigvals(self.A)

    def to_control(self):
        """This system as a ``control.StateSpace`` (needs python-control)."""
        return _control().ss(self.A, self.B, self.C, self.D, self.dt)


@dataclass
class Record:
    """An input-output record: y (N x q), u (N x p) and, closed loop, the
    forcing uw and the controller output uf (u = uw - uf); time in the
    record's unit, dt its step; attrs its attributes as the file holds
    them (numbers as numbers, lists as lists; a dataset's units as
    ``"y/units"``)."""

    dt: float
    y: np.ndarray
    u: np.ndarray
    uw: Optional[np.ndarray] = None
    uf: Optional[np.ndarray] = None
    time: Optional[np.ndarray] = None
    attrs: Dict[str, Any] = field(default_factory=dict)

    @property
    def closed_loop(self):
        return self.uw is not None and self.uf is not None

    def __len__(self):
        return self.y.shape[0]


@dataclass
class Model:
    """A model file: the balanced model, its Hankel singular values, the
    Markov parameters it came from ((K+1) x q x p) and its attributes as
    the file holds them (``method``, ``route``, ``source``,
    ``observer_order``, ``n_markov``, ``hinf_bound``, ``y_mean`` (a list,
    one per output), ``outputs``, ``skip``, ``units``, ``program``, and
    any other text)."""

    sys: StateSpace
    hankel_singular_values: np.ndarray
    markov: np.ndarray
    attrs: Dict[str, Any] = field(default_factory=dict)
    path: Optional[str] = None

    def to_control(self):
        return self.sys.to_control()


@dataclass
class Controller:
    """A regulator y -> uf for a plant driven by u = uw - uf, with what its
    design kept: method ("lqg" or "loop_shaping"), the LQG's gains and
    Riccati solutions (K, L, X, Y) or the loop-shaping figures (gamma_min,
    gamma, b, b_unshaped), the output limit u_max and the file's attributes."""

    sys: StateSpace
    method: str
    model_file: str = ""
    u_max: Optional[float] = None
    actuator: Optional[Dict[str, float]] = None
    design: Dict[str, Any] = field(default_factory=dict)
    attrs: Dict[str, Any] = field(default_factory=dict)
    _handle: Any = field(default=None, repr=False, compare=False)

    def to_control(self):
        return self.sys.to_control()

    def __getattr__(self, name):
        # Design figures (gamma, b, qu, K, ...) as attributes.
        design = self.__dict__.get("design", {})
        if name in design:
            return design[name]
        raise AttributeError(name)


@dataclass
class MarkovResult:
    """Markov parameters Y_0..Y_K ((K+1) x q x p) with the observer's
    (K x q x q), the relative residual of the regression and, from OCID,
    the controller's ((K+1) x p x q)."""

    markov: np.ndarray
    observer_markov: np.ndarray
    relative_residual: float
    controller_markov: Optional[np.ndarray] = None


@dataclass
class EraResult:
    """A balanced model, all Hankel singular values (descending), the
    H-infinity error bound 2 x (sum of the discarded ones) and the rank."""

    sys: StateSpace
    hankel_singular_values: np.ndarray
    hinf_bound: float
    rank: int

    def __iter__(self):
        # A, B, C, D, hsv, bound = era(...)
        return iter((*self.sys, self.hankel_singular_values, self.hinf_bound))

    def to_control(self):
        return self.sys.to_control()


@dataclass
class Identified:
    """What `identify` found: the model, its Hankel singular values and
    error bound, the Markov parameters, the poles, the record's mean y
    (the operating point removed), the horizons chosen, the method
    ("okid" or "ocid"), the route ("okid", "ocid indirect", "ocid direct")
    and the model file's attributes (`Model.attrs`)."""

    sys: StateSpace
    hankel_singular_values: np.ndarray
    hinf_bound: float
    rank: int
    markov: np.ndarray
    relative_residual: float
    method: str
    route: str
    controller_markov: Optional[np.ndarray]
    observer_order: int
    n_markov: int
    poles: np.ndarray
    y_mean: np.ndarray
    attrs: Dict[str, Any]
    out: Optional[str]
    #: "given" or "held-out prediction" (the record chose P).
    observer_order_rule: str = "given"
    #: The horizons tried, each a dict (observer_order, fit_percent,
    #: scaled_sse); None when P was given.
    observer_order_candidates: Optional[List[Dict[str, Any]]] = None
    #: The fit on the record's last quarter, held out (see the CLI's
    #: report): held_out_samples, observer_one_step_fit_percent,
    #: model_one_step_fit_percent, model_simulation_fit_percent.
    validation: Optional[Dict[str, Any]] = None
    warnings: List[str] = field(default_factory=list)

    def to_control(self):
        return self.sys.to_control()


@dataclass
class LqgDesign:
    """An LQG regulator: the controller (y -> uf), the design plant (the
    model with the actuator, if any), gains K, L, Riccati solutions X, Y
    and residuals, the closed-loop poles, spectral radius and margins
    (classic and disk: see `cavity.margins`)."""

    controller: Controller
    plant: StateSpace
    K: np.ndarray
    L: np.ndarray
    X: np.ndarray
    Y: np.ndarray
    control_residual: float
    filter_residual: float
    closed_loop_poles: np.ndarray
    closed_loop_spectral_radius: float
    margins: Optional[Dict[str, Any]]

    def to_control(self):
        return self.controller.to_control()


@dataclass
class LoopShapingDesign:
    """A Glover-McFarlane loop-shaping regulator and its report: gamma_min
    (1/b_max), gamma, the margin b = b(Gs, Ks) of the shaped loop and
    b_unshaped of the loop itself, the closed loop and the margins
    (classic and disk: see `cavity.margins`)."""

    controller: Controller
    plant: StateSpace
    shaped_plant: StateSpace
    weight: StateSpace
    shaped_controller: StateSpace
    gamma_min: float
    gamma: float
    b: float
    b_max: float
    b_unshaped: float
    riccati_residual: float
    closed_loop_poles: np.ndarray
    closed_loop_spectral_radius: float
    margins: Optional[Dict[str, Any]]

    def to_control(self):
        return self.controller.to_control()


@dataclass
class NuGap:
    """Vinnicombe's nu-gap: the value in [0, 1], whether the winding
    condition holds (value 1 when it fails), the largest chordal distance
    and where, and the chordal distance kappa on the grid `freqs`."""

    value: float
    winding_condition: bool
    winding_number: int
    max_chordal: float
    at_hz: float
    freqs: np.ndarray
    chordal: np.ndarray
    unstable_poles: tuple
    circle_poles: tuple
    min_det: float

    def __float__(self):
        return float(self.value)


@dataclass
class TfEstimate:
    """H1 estimate H = Puy / Puu at `freq`, with the coherence of u and y
    and the number of Welch segments averaged."""

    freq: np.ndarray
    h: np.ndarray
    coherence: np.ndarray
    segments: int
