"""jaxmon.reference._checks, the input checks the NumPy reference's observer and monitor share,
through the public functions that use them: the same one-line message, naming the bad value and
what is allowed, whichever caller meets the bad input; failed checks leave an online state alone."""

import math

import numpy as np
import pytest

import jaxmon.reference as ref

N, T = 3, 8
T_OK = np.arange(T) * 1e-3
Z = np.zeros((T, N))


def _observer(t=T_OK, q=Z, qd=Z, tau=Z, dtau=Z):
    return ref.momentum_observer("panda_planar", 50.0, t, q, qd, tau, dtau)


def _detect(t=T_OK, r=Z, r_b=1.0):
    return ref.detect_impacts(t, r, r_b)


def _with(x, idx, v):
    x = np.array(x, float)
    x[idx] = v
    return x


@pytest.mark.parametrize(
    ("t", "match"),
    [
        (np.zeros((2, 3)), r"^t has shape \(2, 3\); allowed: \[T\] with T >= 1$"),
        (np.zeros(0), r"^t has shape \(0,\); allowed: \[T\] with T >= 1$"),
        (_with(T_OK, 5, np.nan), r"^t\[5\] = nan; allowed: finite values only$"),
        (_with(T_OK, 3, T_OK[2]),
         r"^t must be strictly increasing: t\[3\] = 0.002 <= t\[2\] = 0.002$"),
        (T_OK[::-1], r"^t must be strictly increasing: t\[1\] = 0.006 <= t\[0\] = 0.007$"),
    ],
)
def test_time_checks_the_same_in_observer_and_detector(t, match):
    for call in (lambda: _observer(t=t), lambda: _detect(t=t)):
        with pytest.raises(ValueError, match=match):
            call()


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"q": np.zeros((T, 2))},
         r"^q has shape \(8, 2\); allowed: \(8, 3\) \(like r: \[T, n\]\)$"),
        ({"qd": np.zeros((T - 1, N))}, r"^qd has shape \(7, 3\); allowed: \(8, 3\)"),
        ({"tau": _with(Z, (6, 2), np.inf)}, r"^tau_J\[6, 2\] = inf; allowed: finite values only$"),
        ({"dtau": _with(Z, (0, 1), -np.inf)}, r"^dtau_J\[0, 1\] = -inf; allowed: finite"),
    ],
)
def test_signal_checks(kw, match):
    with pytest.raises(ValueError, match=match):
        _observer(**kw)


@pytest.mark.parametrize(
    ("r_b", "match"),
    [
        ([1.0, 2.0], r"^r_b has shape \(2,\); allowed: a scalar or \[3\]$"),
        ([1.0, 0.0, 1.0], r"^r_b\[1\] = 0.0; allowed: > 0 \(inf: never detect\)$"),
        (-5.0, r"^r_b\[0\] = -5.0; allowed: > 0"),
        ([1.0, 1.0, math.nan], r"^r_b\[2\] = nan; allowed: > 0"),
    ],
)
def test_threshold_checks(r_b, match):
    with pytest.raises(ValueError, match=match):
        _detect(r_b=r_b)


def test_good_input_passes_and_inf_never_detects():
    r = np.zeros((T, N))
    r[4:, 1] = 1.0  # a step: |dr/dt| = 1000 at k = 4
    assert np.flatnonzero(_detect(r=r, r_b=[1.0, 999.0, 1.0])).tolist() == [4]
    assert not _detect(r=r, r_b=[1.0, 1001.0, 1.0]).any()
    assert not _detect(r=r, r_b=math.inf).any()
    assert _observer().shape == (T, N)
    assert _observer(t=list(T_OK), q=Z.tolist()).shape == (T, N)  # lists convert


@pytest.mark.parametrize(
    ("sample", "match"),
    [
        ([0.0, 0.0], r"^q has shape \(2,\); allowed: \(3,\), one sample$"),
        (np.zeros((1, 3)), r"^q has shape \(1, 3\); allowed: \(3,\), one sample$"),
        (5.0, r"^q has shape \(\); allowed: \(3,\), one sample$"),
        ([0.0, math.nan, 0.0], r"^q\[1\] = nan; allowed: finite values only$"),
        (np.array([0.0, 0.0, -math.inf]), r"^q\[2\] = -inf; allowed: finite values only$"),
    ],
)
def test_one_sample_checks_online(sample, match):
    z = np.zeros(N)
    obs = ref.MomentumObserver("panda_planar", 50.0)
    mon = ref.Monitor(ref.load_tuning("fig7b"), 0.0, z, 1.0)
    obs.update(0.0, z, z, z, z)
    mon.update(0.0, z, z, z, z)
    with pytest.raises(ValueError, match=match):
        obs.update(1e-3, sample, z, z, z)
    with pytest.raises(ValueError, match=match.replace("q", "r", 1)):
        mon.update(1e-3, sample, z, z, z)
    assert obs.k == 1 and mon.k == 1  # a refused sample changes nothing
    assert len(obs.update(1e-3, (0, 0, 0), z, z, z)) == N and obs.k == 2  # any number sequence
