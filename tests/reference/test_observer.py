"""jaxmon.reference.observer, the momentum observer eq. (6)-(7): both discretisations by hand on
random samples, their step responses against eq. (7)'s closed form on an exact rigid motion, the
trapezoid against jaxmon's JAX observer, and the online Monitor's update_raw (observer inside)
against the observer then update."""

from __future__ import annotations

import numpy as np
import pytest

import jaxmon.reference as ref
from jaxmon.reference import Mode

E = Mode.EXPECTED


def tuning(**kw):
    base = {"m_max": 4, "m_c": 3, "a": 30.0, "epsilon": 0.1, "zeta": 0.05, "xi": 10.5 / 1024}
    return {**base, "e_m": 0.1, "iota": 0.05, **kw}


def _rigid_motion(robot, T, dt, tau_ext_fn):
    """Exact samples of a smooth motion with tau_J from inverse dynamics, so that
    M qdd + C qd + g = tau_J + D K^-1 dtau_J + tau_ext holds at every sample."""
    t = np.arange(T) * dt
    n = robot.n
    w = np.linspace(2.0, 4.0, n)
    q = 0.3 * np.sin(w * t[:, None]) + np.linspace(-0.5, 0.5, n)
    qd = 0.3 * w * np.cos(w * t[:, None])
    qdd = -0.3 * w**2 * np.sin(w * t[:, None])
    dtau = 5.0 * np.cos(7 * t[:, None]) * np.ones(n)
    tau_ext = np.array([np.broadcast_to(tau_ext_fn(tk), (n,)) for tk in t])
    tau = np.array([ref.inverse_dynamics(robot, q[k], qd[k], qdd[k]) for k in range(T)])
    tau_J = tau - robot.D / robot.K * dtau - tau_ext
    return t, q, qd, tau_J, dtau, tau_ext


def test_observer_default_is_trapezoid():
    robot = ref.load_robot("panda_planar")
    assert ref.MomentumObserver(robot, 50.0).method == "trapezoid"
    mon = ref.Monitor(tuning(), 0.0, np.zeros(3), 1.0, robot=robot, K_O=50.0)
    assert mon.observer.method == "trapezoid"
    rng = np.random.default_rng(3)
    t = np.arange(10) * 1e-3
    q, qd, tau, dtau = (rng.normal(size=(10, 3)) for _ in range(4))
    np.testing.assert_array_equal(
        ref.momentum_observer(robot, 50.0, t, q, qd, tau, dtau),
        ref.momentum_observer(robot, 50.0, t, q, qd, tau, dtau, method="trapezoid"),
    )
    with pytest.raises(ValueError, match="method = 'euler'; allowed: 'trapezoid', 'rectangle'"):
        ref.MomentumObserver(robot, 50.0, method="euler")


@pytest.mark.parametrize("name", ["panda_planar", "panda"])
def test_observer_rectangle_first_order_response(name):
    robot = ref.load_robot(name)
    dt, K_O, T, ks = 1e-3, 50.0, 300, 100
    step = np.linspace(1.0, 3.0, robot.n)
    t, q, qd, tau_J, dtau, _ = _rigid_motion(robot, T, dt, lambda tk: step * (tk >= ks * dt))
    r = ref.momentum_observer(robot, K_O, t, q, qd, tau_J, dtau, method="rectangle")
    assert np.abs(r[:ks]).max() < 0.02  # no external torque: r ~ 0 (discretisation error)
    # eq. (7): r = tau_ext (1 - exp(-K_O (t - t_s))); explicit Euler: 1 - (1 - K_O dt)^(k-ks+1)
    kk = np.arange(ks, T)
    disc = 1 - (1 - K_O * dt) ** (kk - ks + 1)
    cont = 1 - np.exp(-K_O * (t[kk] - t[ks]))
    np.testing.assert_allclose(r[ks:], disc[:, None] * step, atol=0.02)
    np.testing.assert_allclose(r[ks:], cont[:, None] * step, atol=1.1 * K_O * dt * step.max())
    # without the D K^-1 dtau_J term the residual would be off by it: the sign is right
    r_wrong = ref.momentum_observer(robot, K_O, t, q, qd, tau_J, 0 * dtau, method="rectangle")
    assert np.abs(r_wrong[:ks]).max() > 10 * np.abs(r[:ks]).max()


def _random_samples(seed, T=20):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, T))
    return (t, *(rng.normal(size=(T, 3)) for _ in range(4)))


def test_observer_trapezoid_discretisation_exact():
    # the documented (default) recursion, by hand, on random (non-physical) samples
    robot = ref.load_robot("panda_planar")
    K_O = np.array([40.0, 50.0, 60.0])
    t, q, qd, tau, dtau = _random_samples(2)
    r = ref.momentum_observer(robot, K_O, t, q, qd, tau, dtau)
    I_ = np.zeros(3)
    rp = np.zeros(3)
    f_prev = np.zeros(3)
    p0 = ref.mass_matrix(robot, q[0]) @ qd[0]
    for k in range(len(t)):
        ct = ref.coriolis_matrix(robot, q[k], qd[k]).T @ qd[k]
        f = tau[k] + robot.D / robot.K * dtau[k] + ct - ref.gravity(robot, q[k])
        if k:
            h = 0.5 * (t[k] - t[k - 1])
            J = I_ + h * (f + f_prev + rp)
            rp = K_O * (ref.mass_matrix(robot, q[k]) @ qd[k] - J - p0) / (1 + K_O * h)
            I_ = J + h * rp
        f_prev = f
        np.testing.assert_allclose(r[k], rp, rtol=1e-10, atol=1e-10)
    assert (r[0] == 0).all()


def test_observer_rectangle_discretisation_exact():
    # the documented rectangle recursion, by hand, on random (non-physical) samples
    robot = ref.load_robot("panda_planar")
    K_O = np.array([40.0, 50.0, 60.0])
    t, q, qd, tau, dtau = _random_samples(1)
    T = len(t)
    r = ref.momentum_observer(robot, K_O, t, q, qd, tau, dtau, method="rectangle")
    I_ = np.zeros(3)
    rp = np.zeros(3)
    p0 = ref.mass_matrix(robot, q[0]) @ qd[0]
    for k in range(T):
        M = ref.mass_matrix(robot, q[k])
        if k:
            ct = ref.coriolis_matrix(robot, q[k], qd[k]).T @ qd[k]
            g = ref.gravity(robot, q[k])
            I_ = I_ + (t[k] - t[k - 1]) * (tau[k] + robot.D / robot.K * dtau[k] + ct - g + rp)
        rp = K_O * (M @ qd[k] - I_ - p0)
        np.testing.assert_allclose(r[k], rp, rtol=1e-10, atol=1e-10)
    assert (r[0] == 0).all()


def test_update_raw_equals_observer_then_update():
    robot = ref.load_robot("panda_planar")
    T, dt, ks = 200, 1e-3, 80
    t, q, qd, tau_J, dtau, _ = _rigid_motion(robot, T, dt, lambda tk: 30.0 * (tk >= ks * dt))
    r = ref.momentum_observer(robot, 200.0, t, q, qd, tau_J, dtau)
    qd_d = qd.copy()
    tun = ref.load_tuning("fig7a")
    res = ref.run_monitor(tun, t, r, q, qd, qd_d, t[ks], q[ks], 2000.0)
    assert np.flatnonzero(res.detected).tolist() == [ks]
    mon = ref.Monitor(tun, t[ks], q[ks], 2000.0, robot=robot, K_O=200.0)
    for k in range(T):
        assert mon.update_raw(t[k], q[k], qd[k], tau_J[k], dtau[k], qd_d[k]) == res.impact[k]
        np.testing.assert_array_equal(mon.observer.r, r[k])
    assert mon.verdict == E == res.verdict


def test_observer_trapezoid_tustin_response():
    robot = ref.load_robot("panda_planar")
    dt, K_O, T, ks = 1e-3, 50.0, 250, 100
    step = np.array([1.0, 2.0, 3.0])
    t, q, qd, tau_J, dtau, _ = _rigid_motion(robot, T, dt, lambda tk: step * (tk >= ks * dt))
    r = ref.momentum_observer(robot, K_O, t, q, qd, tau_J, dtau, method="trapezoid")
    assert np.abs(r[:ks]).max() < 1e-3  # O(dt^2): much smaller than the rectangle rule's
    # bilinear (Tustin) response: the trapezoid sees the step half a sample early, so compare
    # with eq. (7)'s 1 - exp(-K_O (t - t_s + dt / 2)), within one K_O dt
    h = K_O * dt
    cont = 1 - np.exp(-K_O * (t[ks:] - t[ks] + dt / 2))
    np.testing.assert_allclose(r[ks:], cont[:, None] * step, atol=h * step.max())


def test_observer_trapezoid_matches_jax_observer():
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxmon as jm

    robot = ref.load_robot("panda_planar")
    J = jm.load_robot("panda_planar")
    rng = np.random.default_rng(4)
    T, K_O = 12, np.array([40.0, 50.0, 60.0])
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, T))
    q, qd, tau, dtau = (rng.normal(size=(T, 3)) for _ in range(4))
    r = ref.momentum_observer(robot, K_O, t, q, qd, tau, dtau, method="trapezoid")
    st = jm.observer_init(3)
    step = jax.jit(jm.observer_step)  # one compiled step (op-by-op dispatch compiles every op)
    for k in range(T):
        st, rj = step(J, K_O, st, t[k], q[k], qd[k], tau[k], dtau[k])
        np.testing.assert_allclose(r[k], np.asarray(rj), rtol=1e-10, atol=1e-10)
