"""`run`: a case through the `cavity` binary."""

import os
import shutil
import subprocess
import tempfile

from ._api import read_record


def _binary(cavity_bin):
    b = cavity_bin or os.environ.get("CAVITY_BIN") or shutil.which("cavity")
    if not b:
        raise OSError(
            "run: the cavity binary was not found: set CAVITY_BIN (e.g. "
            "target/release/cavity), pass cavity_bin=, or put cavity on PATH"
        )
    return os.fspath(b)


def _value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return v
    return repr(v) if isinstance(v, float) else str(v)


def run(case_path, out=None, *, steps=None, cavity_bin=None, quiet=True, **overrides):
    """Run a case (TOML) with ``cavity run`` and return its probe record.

    The run goes through the binary, in a child process: it owns the
    run's files (checkpoints, the record, the status file), its signal
    handling and its progress output, and a run that fails or is
    interrupted ends that process, not the interpreter. A run lasts
    seconds to hours, so the process start (milliseconds) does not count.

    Parameters
    ----------
    case_path : str or os.PathLike
        The case file.
    out : str or os.PathLike, optional
        Output directory (default: a new temporary directory, kept).
    steps : int, optional
        Run exactly this many solver steps (``--steps``).
    cavity_bin : str, optional
        The binary (default: $CAVITY_BIN, else ``cavity`` on PATH).
    quiet : bool, default True
        Capture the binary's output (shown in the error if the run fails).
    **overrides
        Case keys, with dots as double underscores or as a dict:
        ``flow__mach=0.5`` or ``**{"flow.mach": 0.5}`` become
        ``--set flow.mach=0.5``.

    Returns
    -------
    Record
        ``out/probes.h5``, with ``record.attrs["run_dir"]`` the directory.

    Raises
    ------
    OSError
        The binary is missing, or the run failed (its message, including
        a bad case key, is in the exception).
    """
    exe = _binary(cavity_bin)
    out = os.fspath(out) if out is not None else tempfile.mkdtemp(prefix="cavity-run-")
    cmd = [exe, "run", os.fspath(case_path), "--out", out]
    if steps is not None:
        cmd += ["--steps", str(int(steps))]
    for k, v in overrides.items():
        cmd += ["--set", f"{k.replace('__', '.')}={_value(v)}"]
    p = subprocess.run(cmd, capture_output=quiet, text=True)
    if p.returncode != 0:
        msg = (p.stderr or "").strip() if quiet else ""
        raise OSError(f"cavity run {os.fspath(case_path)} failed (exit {p.returncode}): {msg}")
    rec = read_record(os.path.join(out, "probes.h5"))
    rec.attrs["run_dir"] = out
    return rec
