"""`identify`'s defaults against modred and python-control on noisy seeded
systems: with only the order and K given, the record chooses the observer
order, and the model is at least about as accurate as the better of the
two libraries' Markov parameters through the same ERA."""

import numpy as np
import pytest

import cavity

K = 100  # Markov parameters, every estimator alike
N = 5000  # samples
ORDER = 4
SEEDS = range(5)
# (SNR in dB, radius of a slow pole or None, outputs).
CONDITIONS = [(20, None, 1), (40, None, 1), (20, 0.999, 1), (20, None, 2)]


def seeded_system(rng, q, slow):
    """Two lightly damped modes (radius 0.7-0.98) in random coordinates;
    the first at radius `slow` when given."""
    A = np.zeros((4, 4))
    for i in range(2):
        r, t = rng.uniform(0.7, 0.98), rng.uniform(0.1, 2.5)
        if slow is not None and i == 0:
            r, t = slow, 0.3
        A[2 * i:2 * i + 2, 2 * i:2 * i + 2] = r * np.array([[np.cos(t), np.sin(t)],
                                                           [-np.sin(t), np.cos(t)]])
    T = rng.standard_normal((4, 4))
    A = T @ A @ np.linalg.inv(T)
    return A, rng.standard_normal((4, 1)), rng.standard_normal((q, 4)), np.zeros((q, 1))


def simulate(sys, u):
    A, B, C, D = sys
    x = np.zeros(A.shape[0])
    y = np.empty((len(u), C.shape[0]))
    for k, uk in enumerate(u):
        y[k] = C @ x + D @ uk
        x = A @ x + B @ uk
    return y


def frf(A, B, C, D, w):
    n = A.shape[0]
    return np.array([C @ np.linalg.solve(np.exp(1j * x) * np.eye(n) - A, B) + D for x in w])


def errors(A, B, C, D, hsv, truth, hsv_true):
    """Worst relative Hankel singular value error, worst pole distance (each
    true pole to its nearest estimate, matched once), relative FRF error."""
    rel_hsv = np.max(abs(hsv[:ORDER] - hsv_true[:ORDER]) / hsv_true[:ORDER])
    est = list(np.linalg.eigvals(A))
    pole = 0.0
    for z in np.linalg.eigvals(truth[0]):
        i = int(np.argmin([abs(z - e) for e in est]))
        pole = max(pole, abs(z - est.pop(i)))
    w = np.linspace(0.01, np.pi, 400)
    Ht, H = frf(*truth, w), frf(A, B, C, D, w)
    return np.array([rel_hsv, pole, np.linalg.norm(H - Ht) / np.linalg.norm(Ht)])


def through_era(markov, truth, hsv_true):
    e = cavity.era(markov, order=ORDER)
    return errors(e.sys.A, e.sys.B, e.sys.C, e.sys.D, e.hankel_singular_values, truth, hsv_true)


@pytest.mark.parametrize("snr,slow,q", CONDITIONS)
def test_defaults_at_least_as_accurate_as_the_better_library(snr, slow, q):
    modred = pytest.importorskip("modred", reason="modred did not install")
    ct = pytest.importorskip("control")
    ratios = []
    for seed in SEEDS:
        rng = np.random.default_rng(1000 * seed + snr + q)
        truth = seeded_system(rng, q, slow)
        u = rng.standard_normal((N, 1))
        clean = simulate(truth, u)
        y = clean + rng.standard_normal(clean.shape) * clean.std(axis=0) * 10 ** (-snr / 20)
        hsv_true = cavity.era(cavity.markov_of_system((*truth, 1.0), K),
                              order=ORDER).hankel_singular_values
        m = cavity.identify(cavity.Record(dt=1.0, y=y, u=u), order=ORDER, markov=K)
        assert m.observer_order_rule == "held-out prediction"
        assert m.validation is not None and m.validation["held_out_samples"] == N // 4
        mine = errors(m.sys.A, m.sys.B, m.sys.C, m.sys.D, m.hankel_singular_values,
                      truth, hsv_true)
        theirs_modred = through_era(np.asarray(modred.OKID(u.T, y.T, K + 1)), truth, hsv_true)
        h = ct.markov(y.T, u.T, K + 1, transpose=False) if q > 1 else \
            ct.markov(y[:, 0], u[:, 0], K + 1)
        theirs_control = through_era(np.moveaxis(np.asarray(h).reshape(q, 1, -1), -1, 0),
                                     truth, hsv_true)
        ratios.append(mine / np.minimum(theirs_modred, theirs_control))
    median = np.median(ratios, axis=0)
    print(f"SNR {snr} dB, slow pole {slow}, {q} output(s): median ratios {np.round(median, 2)}")
    # The better of two independent estimators is a hard bar on any one
    # record (single records at |z| = 0.999 range over 0.1-5x either way),
    # so the figure is the median over the seeds. Measured with this rule
    # (these 20 systems): medians 0.88-1.15 over the three figures and
    # four conditions; 1.25 is the target.
    assert np.all(median <= 1.25), (snr, slow, q, median, np.round(ratios, 2))
