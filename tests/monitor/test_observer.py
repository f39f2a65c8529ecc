"""Momentum observer, eq. (6)-(7), on a rigid arm driven with a known external torque step."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import lax

import jaxmon as jm

DT = 1e-3  # monitor rate
SUB = 10  # fine RK4 steps per sample (1e-4 s)
T = 400
T0 = 0.2  # external torque step time (a sample time)
TAU_EXT = np.array([3.0, -2.0, 1.5])
K_O = np.array([50.0, 80.0, 120.0])
A, W = 5.0, 20.0  # sinusoidal torque A sin(W t) on top of a PD hold


def _simulate(robot, tau_ext_on: bool):
    """Integrate M qdd + C qd + g = u + tau_ext finely (RK4); sample at 1 kHz.

    u = g(q) + Kp (q0 - q) - Kd qd + A sin(W t). The joint torque sensor reports
    tau_J = u - D K^-1 s'(t), dtau_J = s'(t) with s = A sin(W t), so that
    tau_J + D K^-1 dtau_J = u, which exercises the D K^-1 dtau_J term of eq. (6).
    """
    q0 = jnp.array([0.3, -1.8, 1.9])
    Kp, Kd = 200.0, 20.0
    ext = jnp.asarray(TAU_EXT) if tau_ext_on else jnp.zeros(3)

    def u_of(t, q, qd):
        return jm.gravity(robot, q) + Kp * (q0 - q) - Kd * qd + A * jnp.sin(W * t)

    def f(t, x, on):
        q, qd = x[:3], x[3:]
        tau = u_of(t, q, qd) + jnp.where(on, ext, 0.0)
        qdd = jnp.linalg.solve(jm.mass_matrix(robot, q), tau - jm.bias_forces(robot, q, qd))
        return jnp.concatenate([qd, qdd])

    h = DT / SUB

    def rk4(x, t):
        on = t >= T0 - 1e-12  # the step is on for the whole substep that starts at T0
        k1 = f(t, x, on)
        k2 = f(t + h / 2, x + h / 2 * k1, on)
        k3 = f(t + h / 2, x + h / 2 * k2, on)
        k4 = f(t + h, x + h * k3, on)
        return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), None

    def sample(x, k):
        t = k * DT
        q, qd = x[:3], x[3:]
        ds = A * W * jnp.cos(W * t)
        tau_J = u_of(t, q, qd) - robot.D / robot.K * ds
        x, _ = lax.scan(rk4, x, t + h * jnp.arange(SUB))
        return x, (t, q, qd, tau_J, jnp.full(3, ds))

    x0 = jnp.concatenate([q0, jnp.zeros(3)])
    _, logs = jax.jit(lambda x: lax.scan(sample, x, jnp.arange(T)))(x0)
    return logs


def _observe(robot, logs, K_O, use_dtau=True):
    t, q, qd, tau_J, dtau_J = logs
    if not use_dtau:
        dtau_J = jnp.zeros_like(dtau_J)

    def step(s, x):
        return jm.observer_step(robot, K_O, s, *x)

    _, r = jax.jit(lambda xs: lax.scan(step, jm.observer_init(3), xs))((t, q, qd, tau_J, dtau_J))
    return np.asarray(t), np.asarray(r)


@pytest.fixture(scope="module")
def logs(planar):
    return {on: _simulate(planar, on) for on in (False, True)}


def test_residual_follows_first_order_response(planar, logs):
    t, r = _observe(planar, logs[True], K_O)
    on = (t >= T0)[:, None]
    expected = np.where(on, TAU_EXT * (1 - np.exp(-K_O * (t[:, None] - T0))), 0.0)
    err = np.abs(r - expected)
    # Tustin discretisation of eq. (7): |rho^k - exp(-h k)| <= h^2 / (12 e), h = K_O dt,
    # rho = (1 - h/2) / (1 + h/2); plus the quadrature error of the model terms f, O(dt^2 f'')
    # on smooth motion, but O(dt * jump of f') on the few samples after the step, where qdd
    # jumps (measured: <= 0.45 % of tau_ext on the light wrist joint).
    h = K_O * DT
    tol = (h**2 / (12 * np.e) + 0.006) * np.abs(TAU_EXT) + 2e-3
    assert np.all(err <= tol), (err.max(axis=0), tol)
    # the exact discrete response, to the quadrature error
    k = np.clip(np.round((t - T0) / DT), 0, None)[:, None]
    rho = (1 - h / 2) / (1 + h / 2)
    discrete = np.where(on, TAU_EXT * (1 - rho**k), 0.0)
    assert np.all(np.abs(r - discrete) <= tol)
    assert np.max(np.abs(r - expected)[t > T0 + 0.05]) < 2e-3  # after the transient
    np.testing.assert_allclose(r[-1], TAU_EXT, atol=2e-3)  # settled at tau_ext


def test_residual_is_zero_without_external_torque(planar, logs):
    _, r = _observe(planar, logs[False], K_O)
    assert np.max(np.abs(r)) < 2e-3
    assert r[0].tolist() == [0.0, 0.0, 0.0]
    # without the D K^-1 dtau_J term the residual would show it (|D/K A W| ~ 0.1-0.25 Nm)
    _, r_bad = _observe(planar, logs[False], K_O, use_dtau=False)
    assert np.max(np.abs(r_bad)) > 0.05


def test_scalar_gain_and_jit_vmap(planar, logs):
    _, r_scalar = _observe(planar, logs[True], 60.0)
    _, r_vec = _observe(planar, logs[True], np.full(3, 60.0))
    np.testing.assert_allclose(r_scalar, r_vec, rtol=0, atol=1e-12)
