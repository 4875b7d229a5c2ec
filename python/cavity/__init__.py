"""cavity: closed-loop system identification and robust control for
Python, numpy in and numpy out.

The functions call the Rust crate `cavity-control` and the pipelines of
the ``cavity`` command line in-process (the GIL released): OKID/OCID
Markov parameters, ERA, the CLI's whole identify route, the DARE, LQG and
Glover-McFarlane loop shaping, Vinnicombe's nu-gap, Welch spectra, and the
project's HDF5 files. Every state-space result converts to a
``control.StateSpace`` with ``.to_control()`` when python-control is
installed; every function taking a system accepts a cavity or
python-control StateSpace or an (A, B, C, D[, dt]) tuple.

Errors raise ValueError (bad shapes, NaN, impossible designs) or OSError
(files), with the crate's messages; non-numeric or complex data raise
TypeError.
"""

from ._api import (
    coherence,
    dare,
    dlqr,
    era,
    identify,
    loop_shaping,
    lqg,
    margins,
    markov_of_system,
    nugap,
    ocid,
    okid,
    predictive_fit,
    read_controller,
    read_model,
    read_record,
    stability_margin,
    tfestimate,
    welch,
    write_controller,
    write_model,
    write_record,
)
from ._run import run
from ._types import (
    Controller,
    EraResult,
    Identified,
    LoopShapingDesign,
    LqgDesign,
    MarkovResult,
    Model,
    NuGap,
    Record,
    StateSpace,
    TfEstimate,
)
from . import _cavity

__version__ = _cavity.__version__

__all__ = [
    "okid", "ocid", "era", "identify", "predictive_fit", "markov_of_system", "dare", "dlqr", "lqg",
    "loop_shaping", "margins", "stability_margin", "nugap", "welch", "tfestimate",
    "coherence", "read_record", "read_model", "read_controller", "write_record",
    "write_model", "write_controller", "run", "StateSpace", "Record", "Model",
    "Controller", "MarkovResult", "EraResult", "Identified", "LqgDesign",
    "LoopShapingDesign", "NuGap", "TfEstimate",
]
