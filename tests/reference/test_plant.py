"""jaxmon.reference.plant, the NumPy reference's planar plant: its chain against the reference's
own 3-D model, the Hunt-Crossley law in its documented form and at a constructed penetration,
its damping against a finite difference of the penetration, the task state against finite
differences of the forward kinematics, the linear solve against NumPy's, and the integrator's
first order of convergence."""

from __future__ import annotations

import math

import numpy as np
import pytest

import jaxmon.reference as ref
from jaxmon.reference import plant


@pytest.fixture(scope="module")
def chain():
    robot = ref.load_robot("panda_planar")
    return robot, ref.planar_chain(robot)


Q0 = np.array([0.3, -2.0, 2.2])  # a configuration with the plate in front of the base, tilted


def test_planar_model_matches_reference_robot():
    robot = ref.load_robot("panda_planar")
    ch = ref.planar_chain(robot)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform([-1.0, -2.8, 0.2], [1.0, -0.5, 3.0])
        qd = rng.normal(size=3)
        M, h = plant.planar_dynamics(ch, q, qd)
        np.testing.assert_allclose(M, ref.mass_matrix(robot, q), atol=1e-13)
        np.testing.assert_allclose(h, ref.bias_forces(robot, q, qd), atol=1e-12)
        np.testing.assert_allclose(plant.planar_fk(ch, q), ref.planar_pose(robot, q), atol=1e-14)
        Jref = ref.ee_jacobian(robot, q)  # rows: linear x y z, angular x y z
        J = np.array(plant.task_jacobian(ch, q))
        np.testing.assert_allclose(J[:2], Jref[[0, 2]], atol=1e-14)
        np.testing.assert_allclose(J[2], -Jref[4], atol=1e-14)  # phi turns about -y
        np.testing.assert_allclose(plant.planar_ik(ch, plant.planar_fk(ch, q)), q, atol=1e-12)
        # the corners, through the contact forces' geometry: a plane just touching corner 0
        P = ref.corner_positions(robot, q)[:, [0, 2]]
        p = plant.PlantParams((1.0,) * 3, (1.0,) * 3, (1.0,) * 3, tuple(P[0]), (0.0, 1.0),
                              1.0, 0.0, 1e-5)  # fmt: skip
        F = plant.contact_forces(ch, p, q, np.zeros(3))
        expect = 1e-5 * math.log(2.0)  # softplus gap at delta = 0
        assert F[0] == pytest.approx(expect**1.5, rel=1e-9)


def test_hunt_crossley_documented_form():
    p = plant.PlantParams((1.0,), (1.0,), (1.0,), (0.0, 0.0), (0.0, 1.0), 2e7, 8.0, 1e-5)
    d = 1e-3  # deep contact: the plain Hunt-Crossley law
    assert plant._hunt_crossley(d, 0.01, p) == pytest.approx(2e7 * d**1.5 * 1.08, rel=1e-12)
    assert 0.0 < plant._hunt_crossley(-1e-3, 0.0, p) < 1e-60  # 1 mm away: exponentially small
    assert plant._hunt_crossley(-1e-2, 0.0, p) == 0.0  # far away: exactly zero (underflow)
    assert plant._hunt_crossley(d, -1.0, p) == 0.0  # fast separation: no pulling force
    s = 1e-5 * math.log1p(math.exp(-1.0))  # delta = -delta0: smooth, exponentially small
    assert plant._hunt_crossley(-1e-5, 0.0, p) == pytest.approx(2e7 * s**1.5, rel=1e-12)


def _params(robot, surf, normal=(0.0, 1.0), k_c=2e7, c_hc=8.0, delta0=1e-5):
    return plant.PlantParams(tuple(robot.B), tuple(robot.K), tuple(robot.D), tuple(surf), normal,
                             k_c, c_hc, delta0)  # fmt: skip


def test_contact_force_at_a_constructed_penetration(chain):
    """A surface of inclination -10 deg placed 1 mm beyond corner 0 along its normal: corner 0
    carries k_c s^1.5 (s the softplus of 1 mm: 1 mm to 1e-40 relative), corner 1 (14 mm above
    the surface) exactly 0, and the damping factor is 1 + c_hc d(delta)/dt with
    d(delta)/dt by a central difference of the penetration along qd (the reference's 3-D
    corners, not the plant's Jacobian)."""
    robot, ch = chain
    b = math.radians(-10.0)
    nrm = np.array([-math.sin(b), math.cos(b)])
    P = ref.corner_positions(robot, Q0)[:, [0, 2]]
    depth = 1e-3
    surf = P[0] + depth * nrm
    p = _params(robot, surf, tuple(nrm))
    F = plant.contact_forces(ch, p, Q0, np.zeros(3))
    assert F[0] == pytest.approx(2e7 * depth**1.5, rel=1e-12)
    assert (P[1] - surf) @ nrm > 0.01 and F[1] == 0.0  # exp(-1000) underflows

    qd = np.array([0.05, -0.08, 0.03])
    eps = 1e-6

    def pen(s):
        return -((ref.corner_positions(robot, Q0 + s * qd)[0, [0, 2]] - surf) @ nrm)

    ddelta = (pen(eps) - pen(-eps)) / (2 * eps)  # O(eps^2 |P'''|) ~ 1e-12
    Fd = plant.contact_forces(ch, p, Q0, qd)
    assert abs(ddelta) > 1e-3
    assert Fd[0] / F[0] - 1 == pytest.approx(8.0 * ddelta, rel=1e-6)


def test_task_state_against_finite_differences(chain, rng):
    _, ch = chain
    for _ in range(3):
        q = Q0 + rng.uniform(-0.3, 0.3, 3)
        qd = rng.normal(size=3)
        x, xd, J, acc = plant.task_state(ch, q, qd)
        np.testing.assert_allclose(x, plant.planar_fk(ch, q), rtol=0, atol=1e-15)
        np.testing.assert_allclose(np.array(J), np.array(plant.task_jacobian(ch, q)), atol=1e-15)

        def f(s, q=q, qd=qd):
            return np.array(plant.planar_fk(ch, q + s * qd))

        h = 1e-5  # central differences: O(h^2) truncation, round-off 1e-16 / h^2 for the second
        np.testing.assert_allclose(xd, (f(h) - f(-h)) / (2 * h), rtol=1e-8, atol=1e-9)
        np.testing.assert_allclose(np.array(J) @ qd, xd, rtol=1e-13, atol=1e-14)
        h2 = 1e-4
        second = (f(h2) - 2 * f(0.0) + f(-h2)) / h2**2
        np.testing.assert_allclose(acc, second, rtol=1e-5, atol=1e-6)


def test_solve_is_numpy_solve(rng):
    for n in (1, 3, 5):
        A = rng.normal(size=(n, n)) + n * np.eye(n)
        b = rng.normal(size=n)
        np.testing.assert_allclose(plant.solve(A.tolist(), b.tolist()), np.linalg.solve(A, b),
                                   rtol=1e-12)  # fmt: skip
    assert all(math.isnan(v) for v in plant.solve([[1.0, 2.0], [2.0, 4.0]], [1.0, 1.0]))


def test_integrator_converges_at_first_order(chain):
    """Semi-implicit Euler on eq. (1), no contact (the surface 10 m below), a held motor torque
    off equilibrium: the error at T = 20 ms against a run with h / 16 falls with h as a first-order
    method's does, and the result is finite and moving."""
    robot, ch = chain
    p = _params(robot, (0.0, -10.0))
    x0 = (list(Q0), [0.1, -0.2, 0.3], list(Q0 + 0.002), [0.0, 0.0, 0.0])
    g = np.array(plant.planar_dynamics(ch, Q0, np.zeros(3))[1])
    tau = list(g + np.array([1.0, -2.0, 0.5]))
    T = 0.02

    def run(h):
        x = plant.integrate(ch, p, x0, tau, h, int(round(T / h)))
        return np.concatenate([np.asarray(v) for v in x])

    ref_x = run(1e-4 / 16)
    errs = [np.abs(run(h) - ref_x).max() for h in (1e-4, 5e-5, 2.5e-5)]
    assert errs[0] > 1e-8 and np.all(np.isfinite(ref_x))
    assert np.abs(ref_x[:3] - Q0).max() > 1e-4
    r1, r2 = errs[0] / errs[1], errs[1] / errs[2]
    # against h / 16 the measured error is C h - C h / 16: ratios 15 / 7 and 7 / 3 at order 1
    # (order 2 would give 255 / 63 = 4.05 and 63 / 15 = 4.2); within 5 %
    assert r1 == pytest.approx(15 / 7, rel=0.05) and r2 == pytest.approx(7 / 3, rel=0.05), errs
