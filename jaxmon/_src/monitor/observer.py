"""Momentum observer, eq. (5)-(7), in discrete time at the monitor rate.

Continuous form (eq. 6):
    r(t) = K_O [p(t) - int_0^t (tau_J + D K^-1 dtau_J + C^T(q, qd) qd - g(q) + r) ds - p(0)],
p = M(q) qd (eq. 5), so that dr/dt = K_O (tau_ext - r) (eq. 7).

Discretisation used here: the trapezoidal rule (Tustin) for the whole integrand of eq. (6),
with sample k at time t_k, dt_k = t_k - t_{k-1}, h_k = K_O dt_k, and the model terms
f_k = tau_J,k + D K^-1 dtau_J,k + C^T(q_k, qd_k) qd_k - g(q_k):
    k = 0:   I_0 = 0,  p_0 = M(q_0) qd_0,  r_0 = 0;
    k >= 1:  J_k = I_{k-1} + dt_k / 2 (f_k + f_{k-1} + r_{k-1}),
             r_k = K_O (M(q_k) qd_k - J_k - p_0) / (1 + h_k / 2),
             I_k = J_k + dt_k / 2 r_k.
The r_k term of the trapezoid is solved for in closed form (a per-joint division), so the step
stays explicit. For a constant external torque this is the bilinear (Tustin) discretisation of
eq. (7), r_k = ((1 - h/2) r_{k-1} + h tau_ext) / (1 + h/2), unconditionally stable, with an
O(h^2) error against 1 - exp(-K_O t); the model terms are integrated with an O(dt^2) error, so a
smooth motion leaves r ~ 0 up to O(dt^2 d^2f/dt^2 / K_O). (A rectangle rule, the obvious
alternative, leaves an O(dt df/dt) bias in r.) Each step evaluates M(q_k),
C^T(q_k, qd_k) qd_k and g(q_k) once; f_{k-1} is kept in the state.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxmon._src.model.robot import Robot, coriolis_transpose_qd, gravity, mass_matrix


class ObserverState(NamedTuple):
    """State of the momentum observer.

    Attributes:
        integral: [n] I_{k-1}, the integral of eq. (6).
        p0: [n] p(0) = M(q_0) qd_0 (set at the first sample).
        r: [n] r_{k-1}.
        f_prev: [n] f_{k-1}, the model terms of the previous sample.
        t_prev: () t_{k-1}.
        started: () bool, False before the first sample.
    """

    integral: jax.Array
    p0: jax.Array
    r: jax.Array
    f_prev: jax.Array
    t_prev: jax.Array
    started: jax.Array


def observer_init(n: int, dtype: jnp.dtype | None = None) -> ObserverState:
    """Observer state before the first sample (p(0) is taken from that sample)."""
    dtype = dtype or jnp.zeros(()).dtype
    z = jnp.zeros((n,), dtype)
    return ObserverState(z, z, z, z, jnp.zeros((), dtype), jnp.zeros((), bool))


def observer_step(
    robot: Robot,
    K_O: jax.Array,
    state: ObserverState,
    t: jax.Array,
    q: jax.Array,
    qd: jax.Array,
    tau_J: jax.Array,
    dtau_J: jax.Array,
    model_terms: tuple[jax.Array, jax.Array] | None = None,
) -> tuple[ObserverState, jax.Array]:
    """Feed one sensor sample; return (new state, r_k).

    Args:
        robot: the rigid-body model (M, C^T qd, g; K, D for the D K^-1 dtau_J term).
        K_O: observer gain [1/s], scalar or [n] (diagonal).
        state: previous :class:`ObserverState`.
        t: sample time t_k [s].
        q, qd: [n] link positions / velocities.
        tau_J, dtau_J: [n] joint (spring) torque and its time derivative.
        model_terms: optional precomputed (M(q) [n, n], C(q, qd)^T qd - g(q) [n]) at this sample,
            for a caller (the closed loop) that already evaluated the model at (q, qd).
    """
    if model_terms is None:
        M = mass_matrix(robot, q)
        CTqd_minus_g = coriolis_transpose_qd(robot, q, qd) - gravity(robot, q)
    else:
        M, CTqd_minus_g = model_terms
    p = M @ qd  # eq. (5)
    f = tau_J + robot.D / robot.K * dtau_J + CTqd_minus_g
    started = state.started
    dt = jnp.where(started, t - state.t_prev, 0.0)
    K_O = jnp.asarray(K_O)
    J = state.integral + 0.5 * dt * (f + state.f_prev + state.r)  # trapezoid, eq. (6)
    r = K_O * (p - J - state.p0) / (1.0 + 0.5 * K_O * dt)
    integral = J + 0.5 * dt * r
    r = jnp.where(started, r, jnp.zeros_like(p))
    integral = jnp.where(started, integral, jnp.zeros_like(p))
    p0 = jnp.where(started, state.p0, p)
    new = ObserverState(integral, p0, r, f, jnp.asarray(t, p.dtype), jnp.ones((), bool))
    return new, r
