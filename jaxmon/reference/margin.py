"""The signed verdict margin of Algorithm 1, exact, in plain NumPy (no JAX).

``mu >= 0`` iff Algorithm 1's final verdict is Expected, ``mu < 0`` iff it is Unexpected or
YetUnknown: the definition of :func:`jaxmon.margin_parts` at temperature 0, written again here
from that definition (nothing shared with the JAX code), over a whole log's arrays and the
NumPy monitor's own detections and envelope. :class:`jaxmon.reference.monitor.Monitor` keeps
the same margin step by step (its ``margin``) for a robot's loop; the two are checked against
each other and against the JAX margin:

- (10) ``s10_j = (zeta - |t_j - t_d|) / zeta``, (11) ``s11_j = (epsilon - ||q(t_j) - q_d||) /
  epsilon``, (12) ``s12_j = (iota - |t_j - t_{j-1}|) / iota`` (impacts j >= 2);
- (17) ``s17_k = min_i min(ub_k,i + e_m,i, e_m,i - lb_k,i) / e_s,i`` with ``e_s,i = e_m,i``
  (1 rad/s where e_m,i = 0);
- the deciding impact j* is the last impact followed by a step more than xi later (a later
  impact, too close to the end, never decides); ``inst`` is the minimum of (10)-(12) over the
  impacts up to j*, ``post`` the minimum of s17 over j*'s window (its steps up to the first one
  more than xi after it, where (18) ``t_k >= m_c dt + t_j*`` holds), and ``mu = min(inst,
  post)`` (an empty window counts as passed);
- YetUnknown: no impact, ``mu = min(max_k,i |dr_k,i| / r_b,i - 1, -1e-12)`` (how far the
  detector, eq. 8-9, was from firing); impacts but none decided,
  ``mu = min((t_end - t_J - xi) / xi, -1e-12)``.

The comparisons use the float forms of :class:`jaxmon.reference.monitor.Monitor` (``t_k >= m_c *
dt + t_j``, ``t_k - t_j > xi``, ``sqrt(fsum((q_j - q_d)^2))``), so the sign is that monitor's
verdict exactly when ``detected``, ``lb`` and ``ub`` are its own.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from jaxmon.reference.tuning import as_tuning, e_m_per_joint

__all__ = ["YET_UNKNOWN_CAP", "verdict_margin"]

#: the strictly negative cap of a YetUnknown margin
YET_UNKNOWN_CAP = -1e-12


def verdict_margin(
    tuning: Any,
    t: Any,
    q: Any,
    detected: Any,
    lb: Any,
    ub: Any,
    t_d: float,
    q_d: Any,
    r_b: Any,
    r: Any = None,
) -> float:
    """The signed verdict margin mu of one log (see the module docstring).

    Args:
        tuning: a ``TuningParams`` or anything :func:`jaxmon.reference.tuning.as_tuning` takes.
        t: [T] sample times [s]; q: [T, n] joint positions [rad].
        detected: [T] bool, the impact times (eq. 9) the monitor found.
        lb, ub: [T, n] the monitor's envelope of e_vel (eq. 15-16).
        t_d: desired impact time [s]; q_d: [n] desired impact configuration [rad].
        r_b: detection bound (eq. 9), scalar or [n].
        r: [T, n] observer residual; needed only when no impact was detected.

    Returns:
        mu (>= 0 iff Expected).

    Raises:
        ValueError: mismatched shapes, or no impact detected and no ``r``.
    """
    tp = as_tuning(tuning)
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    lb = np.asarray(lb, dtype=float)
    ub = np.asarray(ub, dtype=float)
    det = np.asarray(detected, dtype=bool)
    T = t.shape[0]
    if q.ndim != 2 or q.shape[0] != T or lb.shape != q.shape or ub.shape != q.shape:
        raise ValueError(
            f"q, lb, ub have shapes {q.shape}, {lb.shape}, {ub.shape}; allowed: [T = {T}, n] each"
        )
    if det.shape != (T,):
        raise ValueError(f"detected has shape {det.shape}; allowed: [T = {T}]")
    n = q.shape[1]
    q_d = [float(x) for x in np.asarray(q_d, dtype=float).reshape(-1)]
    if len(q_d) != n:
        raise ValueError(f"q_d has {len(q_d)} entries; allowed: n = {n}")
    xi = tp.xi
    ks = np.flatnonzero(det)
    if ks.size == 0:  # YetUnknown, no impact: how far |dr/dt| came to r_b (eq. 8-9)
        if r is None:
            raise ValueError("no impact detected: the margin needs the residual r [T, n]")
        r = np.asarray(r, dtype=float)
        dr = np.zeros_like(r)
        dr[1:] = (r[1:] - r[:-1]) / (t[1:] - t[:-1])[:, None]
        rb = np.broadcast_to(np.asarray(r_b, dtype=float), (n,))
        return min(float(np.max(np.abs(dr) / rb)) - 1.0, YET_UNKNOWN_CAP)
    tl = t.tolist()
    # the last impact at or before each step, and the steps more than xi after it
    kj = np.maximum.accumulate(np.where(det, np.arange(T), -1))
    timeout = [kj[k] >= 0 and tl[k] - tl[kj[k]] > xi for k in range(T)]
    decided = [k for k in range(T) if timeout[k]]
    if not decided:  # YetUnknown: impacts, but the log ends before xi after each
        return min((tl[-1] - tl[ks[-1]] - xi) / xi, YET_UNKNOWN_CAP)
    j_star = int(kj[decided[-1]])
    # instantaneous slacks (10)-(12) at every impact up to j*
    inst = math.inf
    prev = None
    for k in ks[ks <= j_star].tolist():
        qn = math.sqrt(math.fsum([(float(a) - b) ** 2 for a, b in zip(q[k], q_d)]))
        inst = min(inst, (tp.zeta - abs(tl[k] - t_d)) / tp.zeta, (tp.epsilon - qn) / tp.epsilon)
        if prev is not None:
            inst = min(inst, (tp.iota - abs(tl[k] - tl[prev])) / tp.iota)
        prev = k
    # (17) over j*'s window: its steps up to the first more than xi after it, with (18)
    e_m = e_m_per_joint(tp, n)
    e_s = [e if e > 0 else 1.0 for e in e_m]
    t_j = tl[j_star]
    post = math.inf
    for k in range(j_star, T):
        if kj[k] != j_star:
            break
        if k >= 1 and tl[k] >= tp.m_c * (tl[k] - tl[k - 1]) + t_j:  # (18)
            for lo, hi, e, s in zip(lb[k].tolist(), ub[k].tolist(), e_m, e_s):
                post = min(post, (hi + e) / s, (e - lo) / s)
        if timeout[k]:
            break
    return inst if math.isinf(post) else min(inst, post)
