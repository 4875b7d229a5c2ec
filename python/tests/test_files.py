"""Records, models and controllers: written and read back, and read by h5py."""

import h5py
import numpy as np
import pytest

import cavity


def test_record_round_trip(tmp_path, rng):
    n, dt = 500, 0.01
    rec = cavity.Record(dt=dt, y=rng.standard_normal((n, 2)), u=None,
                        uw=rng.standard_normal((n, 1)), uf=rng.standard_normal((n, 1)),
                        attrs={"units": "Pa, V, s"})
    for name in ("r.h5", "r.csv"):
        cavity.write_record(rec, tmp_path / name)
        back = cavity.read_record(tmp_path / name)
        assert back.dt == pytest.approx(dt, rel=1e-12)
        assert np.array_equal(back.y, rec.y) and np.array_equal(back.uf, rec.uf)
        assert np.array_equal(back.u, rec.uw - rec.uf)
        assert back.closed_loop and len(back) == n
    with h5py.File(tmp_path / "r.h5", "r") as f:
        assert np.array_equal(f["y"][()], rec.y)


def test_model_round_trip_with_numbers(tmp_path, stable4):
    A, B, C, D = stable4
    Y = cavity.markov_of_system((A, B, C, D, 0.5), 40)
    r = cavity.era(Y, order=4, dt=0.5)
    m = cavity.Model(sys=r.sys, hankel_singular_values=r.hankel_singular_values, markov=Y,
                     attrs={"method": "okid", "observer_order": 12, "y_mean": [0.25]})
    cavity.write_model(m, tmp_path / "m.h5")
    back = cavity.read_model(tmp_path / "m.h5")
    assert np.array_equal(back.sys.A, r.sys.A) and back.sys.dt == 0.5
    assert np.array_equal(back.markov, Y)
    # Typed as the file holds them: a count, a list of one per output.
    assert back.attrs["observer_order"] == 12 and isinstance(back.attrs["observer_order"], int)
    assert back.attrs["y_mean"] == [0.25]
    assert back.attrs["method"] == "okid"
    assert back.to_control().nstates == 4 if _has_control() else True
    with h5py.File(tmp_path / "m.h5", "r") as f:
        assert f.attrs["dt"] == 0.5
        assert f.attrs["observer_order"].dtype == np.uint64
        assert f.attrs["y_mean"].dtype == np.float64 and list(f.attrs["y_mean"]) == [0.25]


def test_model_attrs_of_the_wrong_type_are_refused(tmp_path, stable4):
    A, B, C, D = stable4
    Y = cavity.markov_of_system((A, B, C, D, 0.5), 40)
    r = cavity.era(Y, order=4, dt=0.5)
    for attrs, msg in (({"observer_order": 2.5}, "observer_order"),
                       ({"y_mean": ["soon"]}, "y_mean"),
                       ({"method": 3}, "method: expected text")):
        m = cavity.Model(sys=r.sys, hankel_singular_values=r.hankel_singular_values, markov=Y,
                         attrs=attrs)
        with pytest.raises((ValueError, TypeError), match=msg):
            cavity.write_model(m, tmp_path / "bad.h5")
    assert not (tmp_path / "bad.h5").exists()


def _has_control():
    try:
        import control  # noqa: F401
        return True
    except ImportError:
        return False


def test_identified_to_file_and_design_from_it(tmp_path, lab_csv):
    path, _ = lab_csv
    m = cavity.identify(path, order=4, markov=200, observer_order=40)
    cavity.write_model(m, tmp_path / "m.h5")
    d1 = cavity.lqg(m, qu=0.1, noise_var=1e-6)
    d2 = cavity.lqg(tmp_path / "m.h5", qu=0.1, noise_var=1e-6)
    assert np.allclose(d1.K, d2.K, rtol=1e-12)
    assert d1.controller.attrs["y_offset"] == [pytest.approx(m.y_mean[0], rel=1e-15)]


def test_write_model_of_an_identified_is_the_identify_file(tmp_path, lab_csv):
    from test_cli import assert_same_file
    path, _ = lab_csv
    m = cavity.identify(path, order=4, markov=200, observer_order=40, out=tmp_path / "a.h5")
    cavity.write_model(m, tmp_path / "b.h5")
    assert_same_file(tmp_path / "a.h5", tmp_path / "b.h5")
    assert m.attrs["route"] == m.route == "ocid indirect"
    assert m.attrs["n_markov"] == 200 and m.attrs["observer_order"] == 40


def test_record_attrs_round_trip_typed(tmp_path, rng):
    n = 300
    rec = cavity.Record(dt=0.01, y=rng.standard_normal((n, 1)), u=rng.standard_normal((n, 1)),
                        attrs={"units": "Pa, V, s", "measurement_noise_variance": 1e-6,
                               "measurement_noise_seed": 3, "y/units": "Pa", "rig": "bench 2"})
    cavity.write_record(rec, tmp_path / "r.h5")
    back = cavity.read_record(tmp_path / "r.h5")
    for k, v in rec.attrs.items():
        assert back.attrs[k] == v and type(back.attrs[k]) is type(v), k
    with h5py.File(tmp_path / "r.h5", "r") as f:
        assert f.attrs["measurement_noise_seed"].dtype == np.uint64
        assert f["y"].attrs["units"] in ("Pa", b"Pa")
