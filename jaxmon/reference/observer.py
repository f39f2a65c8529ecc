"""The momentum observer eq. (6)-(7) of the NumPy reference, one sample at a time.

Written independently of jaxmon's JAX code (nothing here imports it); its (M qd, C^T qd, g)
come from the generated straight-line code of :mod:`jaxmon.reference.codegen`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from jaxmon.reference._checks import check_sample, check_signal, check_time
from jaxmon.reference.robot import RobotModel, fast_momentum_terms, load_robot

__all__ = ["MomentumObserver", "momentum_observer"]


class MomentumObserver:
    """Discrete-time momentum observer, eq. (6)-(7), one sample at a time.

    With f_k = tau_J,k + (D / K) * dtau_J,k + C(q_k, qd_k)^T qd_k - g(q_k), p_k = M(q_k) qd_k,
    dt_k = t_k - t_{k-1}, and at k = 0: I_0 = 0, r_0 = 0, p_0 = M(q_0) qd_0. For k >= 1:

    ``method="trapezoid"`` (default; the discretisation of ``jaxmon._src.monitor.observer``, so that
    the two implementations agree): the trapezoidal rule on the whole integrand, the implicit r_k
    solved in closed form,

        J_k = I_{k-1} + dt_k / 2 * (f_k + f_{k-1} + r_{k-1}),
        r_k = K_O * (p_k - J_k - p_0) / (1 + K_O dt_k / 2),   I_k = J_k + dt_k / 2 * r_k,

    i.e. the bilinear (Tustin) discretisation of eq. (7): unconditionally stable, and a smooth
    motion leaves r ~ 0 up to O(dt^2).

    ``method="rectangle"`` (an option): the integral of eq. (6) by the rectangle rule with the
    integrand from the samples at k and the previous residual,

        I_k = I_{k-1} + dt_k * (f_k + r_{k-1}),   r_k = K_O * (p_k - I_k - p_0).

    For a constant tau_ext this is r_k = (1 - K_O dt) r_{k-1} + K_O dt tau_ext (eq. 7 by explicit
    Euler), stable for K_O dt < 2; it leaves an O(dt df/dt) bias in r.

    Attributes:
        robot: the reference RobotModel (its D and K enter the D K^-1 dtau_J term).
        K_O: [n] observer gains [1/s] (list).
        method: "trapezoid" (default) or "rectangle".
        r: the last residual (list of n floats); I: the integral; p0: p at the first sample.
    """

    def __init__(self, robot: RobotModel | str, K_O: Any, method: str = "trapezoid"):
        self.robot = load_robot(robot) if isinstance(robot, str) else robot
        n = self.robot.n
        ko = np.asarray(K_O, dtype=float)
        ko = np.full(n, float(ko)) if ko.ndim == 0 else ko
        if ko.shape != (n,) or not np.isfinite(ko).all() or (ko <= 0).any():
            raise ValueError(f"K_O = {K_O!r}; allowed: a finite scalar or [{n}], > 0")
        if method not in ("rectangle", "trapezoid"):
            raise ValueError(f"method = {method!r}; allowed: 'trapezoid', 'rectangle'")
        self.n = n
        self.K_O = ko.tolist()
        self.method = method
        self._dk = (self.robot.D / self.robot.K).tolist()  # D K^-1 (eq. 1, 6)
        self._terms = fast_momentum_terms(self.robot)
        self.reset()

    def reset(self) -> None:
        """Back to the state before the first sample."""
        self.k = 0
        self.t_prev = -math.inf
        self.I = [0.0] * self.n
        self.r = [0.0] * self.n
        self.p0 = [0.0] * self.n
        self._f_prev = [0.0] * self.n

    def update(self, t: float, q: Any, qd: Any, tau_J: Any, dtau_J: Any, check: bool = True):
        """Feed one sample; returns r_k (list of n floats)."""
        n = self.n
        if check:
            t = float(t)
            if not math.isfinite(t) or t <= self.t_prev:
                raise ValueError(f"t = {t!r}; allowed: finite and > the previous t {self.t_prev}")
            q, qd = check_sample(q, n, "q"), check_sample(qd, n, "qd")
            tau_J, dtau_J = check_sample(tau_J, n, "tau_J"), check_sample(dtau_J, n, "dtau_J")
        p, ctqd, g = self._terms(q, qd)
        # f = tau_J + D K^-1 dtau_J + C^T qd - g, eq. (6)
        f = [
            tj + dk * dtj + ct - gi
            for tj, dk, dtj, ct, gi in zip(tau_J, self._dk, dtau_J, ctqd, g, strict=True)
        ]
        if self.k == 0:
            self.p0 = list(p)
            self.I = [0.0] * n
            self.r = [0.0] * n
        elif self.method == "rectangle":
            dt = t - self.t_prev
            integ = [I_i + dt * (fi + ri) for I_i, fi, ri in zip(self.I, f, self.r)]
            self.I = integ
            self.r = [
                ko * (pi - I_i - p0i) for ko, pi, I_i, p0i in zip(self.K_O, p, integ, self.p0)
            ]
        else:
            h = 0.5 * (t - self.t_prev)
            J = [
                I_i + h * (fi + fp + ri) for I_i, fi, fp, ri in zip(self.I, f, self._f_prev, self.r)
            ]
            self.r = [
                ko * (pi - Ji - p0i) / (1.0 + ko * h)
                for ko, pi, Ji, p0i in zip(self.K_O, p, J, self.p0)
            ]
            self.I = [Ji + h * ri for Ji, ri in zip(J, self.r)]
        self._f_prev = f
        self.k += 1
        self.t_prev = t
        return self.r


def momentum_observer(
    robot: RobotModel | str,
    K_O: Any,
    t: Any,
    q: Any,
    qd: Any,
    tau_J: Any,
    dtau_J: Any,
    method: str = "trapezoid",
) -> np.ndarray:
    """Residuals r [T, n] of the discrete momentum observer (see :class:`MomentumObserver`)."""
    obs = MomentumObserver(robot, K_O, method)
    t = check_time(t)
    shape = (t.shape[0], obs.n)
    arrs = [
        check_signal(x, w, shape).tolist()
        for x, w in ((q, "q"), (qd, "qd"), (tau_J, "tau_J"), (dtau_J, "dtau_J"))
    ]
    out = np.empty(shape)
    for k, tk in enumerate(t.tolist()):
        out[k] = obs.update(tk, arrs[0][k], arrs[1][k], arrs[2][k], arrs[3][k], check=False)
    return out
