"""The example script runs as users run it, and `run` drives a case
through the binary."""

import os
import subprocess
import sys

import numpy as np
import pytest

import cavity

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))


def test_example_lab_to_loop(tmp_path, cavity_bin):
    env = dict(os.environ, CAVITY_BIN=cavity_bin)
    p = subprocess.run([sys.executable, os.path.join(ROOT, "examples", "python", "lab_to_loop.py"),
                        str(tmp_path)], capture_output=True, text=True, env=env)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "stability guaranteed" in p.stdout
    assert "the same" in p.stdout  # the CLI cross-check ran
    assert (tmp_path / "model.h5").exists() and (tmp_path / "ls.h5").exists()


def test_run_a_rijke_case(tmp_path, cavity_bin):
    case = os.path.join(ROOT, "cases", "rijke-750.toml")
    rec = cavity.run(case, out=tmp_path / "a", cavity_bin=cavity_bin, time__t_end=0.05)
    # 0.05 s at the case's sample_dt = 2e-4 s.
    assert len(rec) == pytest.approx(0.05 / 2e-4, abs=1)
    assert rec.dt == pytest.approx(2e-4)
    assert np.all(np.isfinite(rec.y))
    # The record is the binary's own file.
    again = cavity.read_record(tmp_path / "a" / "probes.h5")
    assert np.array_equal(again.y, rec.y)


def test_run_reports_a_bad_key(tmp_path, cavity_bin):
    case = os.path.join(ROOT, "cases", "rijke-750.toml")
    with pytest.raises(OSError, match="no_such_key"):
        cavity.run(case, out=tmp_path / "b", cavity_bin=cavity_bin, time__no_such_key=1)


def test_run_without_a_binary(tmp_path, monkeypatch):
    monkeypatch.delenv("CAVITY_BIN", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(OSError, match="CAVITY_BIN"):
        cavity.run("x.toml")
