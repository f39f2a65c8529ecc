"""SO(3) exp / log (jaxmon._src.model.so3) against closed forms and each other."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmon._src.model import so3


def _rodrigues_numpy(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


@pytest.mark.parametrize("angle", [0.0, 1e-7, 1e-3, 0.3, 2.5])
def test_exp_matches_rodrigues_and_log_inverts(angle):
    axis = np.array([0.3, -0.8, 0.5])
    theta = jnp.asarray(axis / np.linalg.norm(axis) * angle)
    R = so3.exp(theta)
    np.testing.assert_allclose(np.asarray(R), _rodrigues_numpy(axis, angle), atol=1e-14)
    np.testing.assert_allclose(np.asarray(R @ R.T), np.eye(3), atol=1e-14)
    np.testing.assert_allclose(np.asarray(so3.log(R)), np.asarray(theta), atol=1e-12)


def test_planar_rotation_log_is_the_angle_difference():
    # a rotation about y by d has log (0, d, 0) exactly: the planar task's phi error
    for d in (-0.2, 0.05):
        R = jnp.asarray(_rodrigues_numpy([0, 1, 0], d))
        np.testing.assert_allclose(np.asarray(so3.log(R)), [0.0, d, 0.0], atol=1e-15)


def test_gradients_finite_at_zero():
    g = jax.jacfwd(lambda t: so3.log(so3.exp(t)))(jnp.zeros(3))
    np.testing.assert_allclose(np.asarray(g), np.eye(3), atol=1e-12)
    g2 = jax.grad(lambda t: jnp.sum(so3.exp(t)))(jnp.zeros(3))
    assert np.all(np.isfinite(np.asarray(g2)))


def test_hat_vee():
    v = jnp.array([1.0, -2.0, 3.0])
    w = jnp.array([0.5, 0.1, -0.7])
    np.testing.assert_allclose(np.asarray(so3.hat(v) @ w), np.cross(v, w), atol=1e-15)
    np.testing.assert_allclose(np.asarray(so3.vee(so3.hat(v))), np.asarray(v), atol=1e-15)
