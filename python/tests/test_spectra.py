"""Welch PSD, coherence and the H1 estimate against scipy.signal."""

import numpy as np
import pytest
import scipy.signal as ss

import cavity


@pytest.fixture
def signals(rng):
    n = 20000
    u = rng.standard_normal(n)
    y = ss.lfilter([0.2, 0.1], [1, -1.6, 0.81], u) + 0.1 * rng.standard_normal(n)
    return u, y


def test_welch_matches_scipy(signals):
    u, y = signals
    f, p = cavity.welch(y, dt=0.01, nperseg=512, overlap=0.5)
    fs, ps = ss.welch(y, fs=100.0, window="hann", nperseg=512, noverlap=256,
                      detrend="constant")
    assert np.allclose(f, fs, rtol=1e-12)
    # The same estimator: equal to round-off (measured 1e-15 relative).
    assert np.allclose(p, ps, rtol=1e-9, atol=0)


def test_coherence_and_tfestimate_match_scipy(signals):
    u, y = signals
    f, c = cavity.coherence(u, y, dt=1.0, nperseg=256)
    fs, cs = ss.coherence(u, y, fs=1.0, window="hann", nperseg=256, noverlap=128)
    assert np.allclose(c, cs, rtol=1e-9, atol=1e-12)
    t = cavity.tfestimate(u, y, dt=1.0, nperseg=256)
    _, puy = ss.csd(u, y, fs=1.0, window="hann", nperseg=256, noverlap=128)
    _, puu = ss.welch(u, fs=1.0, window="hann", nperseg=256, noverlap=128)
    assert np.allclose(t.h, puy / puu, rtol=1e-9, atol=1e-12)
    assert np.allclose(t.coherence, cs, rtol=1e-9, atol=1e-12)
    # And the estimate approaches the filter where the coherence is high.
    _, hz = ss.freqz([0.2, 0.1], [1, -1.6, 0.81], worN=t.freq, fs=1.0)
    good = t.coherence > 0.95
    assert good.sum() > 10
    assert np.max(abs(t.h[good] - hz[good]) / abs(hz[good])) < 0.1


def test_welch_float32_and_strided_input(signals):
    _, y = signals
    ref = cavity.welch(y, nperseg=256)[1]
    y2 = np.repeat(y, 2)[::2]  # a strided view
    assert not y2.flags.c_contiguous
    assert np.array_equal(cavity.welch(y2, nperseg=256)[1], ref)
    p32 = cavity.welch(y.astype(np.float32), nperseg=256)[1]
    assert np.allclose(p32, ref, rtol=1e-5)  # float32's own rounding
