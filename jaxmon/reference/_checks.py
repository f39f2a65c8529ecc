"""Input checks shared by the NumPy reference's observer and monitor: one-line ValueErrors that
name the bad value and what is allowed."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def check_finite(x: np.ndarray, what: str) -> None:
    """ValueError naming the first non-finite entry of ``x`` (called ``what``)."""
    bad = ~np.isfinite(x)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        where = ", ".join(map(str, idx))
        raise ValueError(f"{what}[{where}] = {float(x[idx])!r}; allowed: finite values only")


def check_time(t: Any, what: str = "t") -> np.ndarray:
    """Sample times as a [T] float array: finite and strictly increasing (ValueError otherwise)."""
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.shape[0] < 1:
        raise ValueError(f"{what} has shape {t.shape}; allowed: [T] with T >= 1")
    check_finite(t, what)
    d = np.diff(t)
    if (d <= 0).any():
        k = int(np.argmax(d <= 0)) + 1
        raise ValueError(
            f"{what} must be strictly increasing: {what}[{k}] = {float(t[k])!r} <= "
            f"{what}[{k - 1}] = {float(t[k - 1])!r}"
        )
    return t


def check_signal(x: Any, what: str, shape: tuple) -> np.ndarray:
    """A signal as a finite float array of ``shape`` (ValueError naming ``what`` otherwise)."""
    x = np.asarray(x, dtype=float)
    if x.shape != shape:
        raise ValueError(f"{what} has shape {x.shape}; allowed: {shape} (like r: [T, n])")
    check_finite(x, what)
    return x


def check_rb(r_b: Any, n: int) -> list[float]:
    """The detection threshold r_b (eq. 9) as n floats > 0 (a scalar broadcast; inf: never)."""
    rb = np.asarray(r_b, dtype=float)
    if rb.ndim == 0:
        rb = np.full(n, float(rb))
    if rb.shape != (n,):
        raise ValueError(f"r_b has shape {rb.shape}; allowed: a scalar or [{n}]")
    if np.isnan(rb).any() or (rb <= 0).any():
        i = int(np.argmax(np.isnan(rb) | (rb <= 0)))
        raise ValueError(f"r_b[{i}] = {float(rb[i])!r}; allowed: > 0 (inf: never detect)")
    return rb.tolist()


def check_sample(x: Any, n: int, what: str) -> list[float]:
    """One sample as a list of n finite floats (ValueError otherwise)."""
    if type(x) is np.ndarray and x.ndim == 1 and x.dtype.kind == "f":
        v = x.tolist()
    else:
        try:
            v = [float(e) for e in x]
        except TypeError:
            v = None
    if v is None or len(v) != n:
        raise ValueError(f"{what} has shape {np.shape(x)}; allowed: ({n},), one sample")
    if not math.isfinite(math.fsum(v)):
        for i, e in enumerate(v):
            if not math.isfinite(e):
                raise ValueError(f"{what}[{i}] = {e!r}; allowed: finite values only")
    return v
