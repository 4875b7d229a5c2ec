"""identify and design from Python against the command line on the same
record: the same files, dataset for dataset and attribute for attribute,
read with h5py (not the crate's reader)."""

import json
import subprocess

import h5py
import numpy as np
import pytest

import cavity


def h5_contents(path):
    out = {}
    with h5py.File(path, "r") as f:
        for k, v in f.attrs.items():
            out["@" + k] = v.decode() if isinstance(v, bytes) else v
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                out[name] = obj[()]
                for k, v in obj.attrs.items():
                    out[f"{name}@{k}"] = v.decode() if isinstance(v, bytes) else v
        f.visititems(visit)
    return out


def assert_same_file(a, b):
    ca, cb = h5_contents(a), h5_contents(b)
    assert sorted(ca) == sorted(cb)
    for k in ca:
        va, vb = np.asarray(ca[k]), np.asarray(cb[k])
        # The same code on the same data with the same parallel split:
        # bit-for-bit equal, not merely close.
        assert va.dtype == vb.dtype and va.shape == vb.shape, k
        assert np.array_equal(va, vb), k


def cli(bin_, *args):
    p = subprocess.run([bin_, *map(str, args)], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    return p.stdout


@pytest.fixture(scope="module")
def models(lab_csv, cavity_bin, tmp_path_factory):
    path, _ = lab_csv
    d = tmp_path_factory.mktemp("cli")
    cli_model, py_model = d / "cli-model.h5", d / "py-model.h5"
    out = json.loads(cli(cavity_bin, "identify", path, "--order", 4, "--markov", 200,
                         "--observer-order", 40, "--out", cli_model, "--json"))
    m = cavity.identify(path, order=4, markov=200, observer_order=40, out=py_model)
    return out, m, cli_model, py_model, d


def test_identify_writes_the_cli_model_file(models):
    out, m, cli_model, py_model, _ = models
    assert_same_file(cli_model, py_model)
    assert m.method == out["method"] == "ocid"
    assert np.array_equal(m.hankel_singular_values, out["hankel_singular_values"])
    assert m.hinf_bound == out["hinf_bound"]
    assert m.relative_residual == out["relative_residual"]
    poles = np.array([complex(a, b) for a, b in out["poles"]])
    assert np.array_equal(np.sort_complex(m.poles), np.sort_complex(poles))


def test_identify_defaults_are_the_cli_defaults(lab_csv, cavity_bin, tmp_path):
    path, _ = lab_csv
    out = json.loads(cli(cavity_bin, "identify", path, "--order", 3, "--skip", 0.5,
                         "--out", tmp_path / "c.h5", "--json"))
    m = cavity.identify(path, order=3, skip=0.5, out=tmp_path / "p.h5")
    assert (m.n_markov, m.observer_order) == (out["n_markov"], out["observer_order"])
    assert_same_file(tmp_path / "c.h5", tmp_path / "p.h5")


def test_the_route_rule_is_the_cli_rule(lab_csv, cavity_bin, tmp_path):
    # uw and uf present but uf all zero (the controller off): no feedback
    # acted, so OKID, in the CLI and here alike.
    path, _ = lab_csv
    rec = cavity.read_record(path)
    rec.uf = np.zeros_like(rec.uf)
    rec.u = rec.uw.copy()
    cavity.write_record(rec, tmp_path / "off.h5")
    out = json.loads(cli(cavity_bin, "identify", tmp_path / "off.h5", "--order", 4,
                         "--out", tmp_path / "c.h5", "--json"))
    m = cavity.identify(tmp_path / "off.h5", order=4, out=tmp_path / "p.h5")
    assert m.method == out["method"] == "okid" and m.route == "okid"
    assert_same_file(tmp_path / "c.h5", tmp_path / "p.h5")
    assert cavity.identify(path, order=4).route == "ocid indirect"


def test_identify_from_a_record_object(lab_csv):
    path, _ = lab_csv
    a = cavity.identify(path, order=4, markov=200, observer_order=40)
    b = cavity.identify(cavity.read_record(path), order=4, markov=200, observer_order=40)
    assert np.array_equal(a.sys.A, b.sys.A) and np.array_equal(a.markov, b.markov)


def test_lqg_writes_the_cli_controller_file(models, cavity_bin):
    _, _, cli_model, _, d = models
    cli(cavity_bin, "design", cli_model, "--qu", 0.1, "--noise-var", 1e-6, "--u-max", 2.5,
        "--out", d / "cli-lqg.h5")
    r = cavity.lqg(str(cli_model), qu=0.1, noise_var=1e-6, u_max=2.5, out=d / "py-lqg.h5")
    assert_same_file(d / "cli-lqg.h5", d / "py-lqg.h5")
    c = cavity.read_controller(d / "py-lqg.h5")
    assert c.method == "lqg" and c.qu == 0.1 and c.u_max == 2.5
    assert np.array_equal(c.sys.A, r.controller.sys.A)
    assert [type(v) for v in c.attrs["y_offset"]] == [float]


def test_loop_shaping_writes_the_cli_controller_file(models, cavity_bin):
    _, _, cli_model, _, d = models
    w = "gain=2; zeros=-5; poles=-0.01"
    j = json.loads(cli(cavity_bin, "design", cli_model, "--method", "loop-shaping", "--weight",
                       w, "--gamma-factor", 1.2, "--out", d / "cli-ls.h5", "--json"))
    r = cavity.loop_shaping(str(cli_model), weight=w, gamma_factor=1.2, out=d / "py-ls.h5")
    assert_same_file(d / "cli-ls.h5", d / "py-ls.h5")
    assert r.b == j["b"] and r.gamma_min == j["gamma_min"]
    # The written file reads back and writes again unchanged.
    c = cavity.read_controller(d / "py-ls.h5")
    cavity.write_controller(c, d / "again.h5")
    assert_same_file(d / "py-ls.h5", d / "again.h5")
