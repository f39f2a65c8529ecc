"""jaxmon._src.plant.contact_state on constructed logs: corner-force traces with a known
full-contact time and lift-offs, and an impact sequence whose sliding velocity after the landing
is eq. (4)'s from the NumPy reference (``jaxmon.reference.trajectory.impact_map``) plus a known
offset. The closed loop's own completion times are checked in tests/integration/test_fidelity.py."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

import jaxmon as jm
from jaxmon import reference as ref
from jaxmon._src.plant.contact_state import contact_completion, contact_completions


def test_contact_completion_on_hand_built_forces():
    t = np.arange(10) * 1e-3
    F = np.array([[0, 0], [9, 0], [9, 9], [9, 0], [9, 9], [9, 9], [9, 9], [0, 9], [9, 9], [9, 9.0]])
    det = np.zeros(10, bool)
    det[1] = True
    c = contact_completion(t, F, det, f_min=5.0, max_gap=2)
    assert c.t_full == pytest.approx(2e-3) and c.delay == pytest.approx(1e-3) and c.longest_gap == 1
    c0 = contact_completion(t, F, det, f_min=5.0, max_gap=0)
    assert c0.t_full == pytest.approx(8e-3)
    F[-1, 1] = 0.0
    assert np.isnan(contact_completion(t, F, det).t_full)


def _trace(T, k_full, lift_offs, n_c=3, f=20.0):
    """[T, n_c] forces: corners land one by one before ``k_full`` (the last at k_full), then
    each (start, length, corner) of ``lift_offs`` drops that corner to 0 for ``length`` samples."""
    F = np.zeros((T, n_c))
    for c in range(n_c):
        F[k_full - 3 * (n_c - 1 - c) :, c] = f
    for start, length, corner in lift_offs:
        F[start : start + length, corner] = 0.0
    return F


def test_full_contact_time_and_longest_lift_off():
    T, dt = 200, 1e-3
    t = 0.1 + dt * np.arange(T)
    det = np.zeros(T, bool)
    det[[40, 44, 47]] = True  # one detection per landing
    lifts = [(80, 2, 0), (120, 1, 2), (150, 2, 1)]
    c = contact_completion(t, _trace(T, 47, lifts), det, f_min=5.0, max_gap=2)
    assert c.t_full == t[47] and c.t_first_detection == t[40]
    assert c.delay == pytest.approx(7 * dt, rel=1e-9)
    assert (c.longest_gap, c.n_detections) == (2, 3)
    # a 3-sample lift-off is longer than max_gap: full contact starts after it
    c3 = contact_completion(t, _trace(T, 47, [*lifts, (170, 3, 0)]), det, f_min=5.0, max_gap=2)
    assert c3.t_full == t[173] and c3.longest_gap == 0
    # the same trace with max_gap = 3 keeps the first landing and reports the 3-sample gap
    c3b = contact_completion(t, _trace(T, 47, [*lifts, (170, 3, 0)]), det, f_min=5.0, max_gap=3)
    assert c3b.t_full == t[47] and c3b.longest_gap == 3
    # f_min: a corner just below it is not loaded
    F = _trace(T, 47, [])
    F[100:, 1] = 4.99
    assert np.isnan(contact_completion(t, F, det, f_min=5.0).t_full)
    assert contact_completion(t, F, det, f_min=4.9).t_full == t[47]


def test_no_detection_and_no_contact():
    t = np.arange(50) * 1e-3
    c = contact_completion(t, _trace(50, 20, []), np.zeros(50, bool))
    assert math.isnan(c.t_first_detection) and math.isnan(c.delay) and c.t_full == t[20]
    assert c.n_detections == 0
    c = contact_completion(t, np.zeros((50, 2)), np.ones(50, bool))
    assert math.isnan(c.t_full) and c.longest_gap == 0 and c.n_detections == 50


def test_contact_completions_of_a_batch():
    t = np.arange(100) * 1e-3
    F = np.stack([_trace(100, k, [(k + 20, 2, 0)], n_c=2) for k in (30, 40, 50)])
    det = np.zeros((3, 100), bool)
    det[np.arange(3), [28, 38, 48]] = True
    got = contact_completions(SimpleNamespace(t=t, contact_force=F, detected=det))
    assert got == [contact_completion(t, F[i], det[i]) for i in range(3)]
    assert [c.t_full for c in got] == [t[30], t[40], t[50]]
    one = contact_completions(SimpleNamespace(t=t, contact_force=F[1], detected=det[1]))
    assert one == [got[1]]


def test_impact_sequence_error_against_reference_impact_map(planar):
    """A log whose joint velocity jumps, at the first contact, to the reference eq. (4) map on
    the tilted surface plus an offset dq: the error is the offset's sliding velocity |t^T J dq|
    (J the NumPy reference's plate-centre Jacobian) over the approach speed; 0 without it."""
    robot, params = planar, jm.default_params()
    rrobot = ref.load_robot("panda_planar")
    beta = 3.0
    b = math.radians(beta)
    q0 = np.array([0.1, -2.1, 2.4])
    qd_minus = np.array([0.3, -0.2, 0.5])
    n3 = np.array([-math.sin(b), 0.0, math.cos(b)])
    J_N = np.einsum("d,cdn->cn", n3, ref.corner_jacobians(rrobot, q0))
    B_theta = np.asarray(robot.B) / (1.0 + float(params.control.k_T))
    qd_plus, _ = ref.impact_map(rrobot, q0, qd_minus, J_N, B_theta)
    J = ref.ee_jacobian(rrobot, q0)[[0, 2]]
    tangent = np.array([math.cos(b), math.sin(b)])
    speed = float(params.task.speed)

    T, k_first, k_full = 60, 10, 14
    t = np.arange(T) * 1e-3
    F = np.zeros((T, 2))
    F[k_first:, 0] = 30.0
    F[k_full:, 1] = 30.0
    for dq, want in (
        (np.zeros(3), 0.0),
        (np.array([0.02, -0.01, 0.03]), None),
    ):
        qd = np.where(np.arange(T)[:, None] < k_first, qd_minus, qd_plus + dq)
        log = SimpleNamespace(t=t, contact_force=F, q=np.tile(q0, (T, 1)), qd=qd)
        err = jm.impact_sequence_error(robot, params, log, beta, t[k_full])
        want = abs(tangent @ J @ dq) / speed if want is None else want
        assert want == 0.0 or want > 1e-3
        assert err == pytest.approx(want, abs=1e-9), (err, want)


def test_impact_sequence_error_refuses_a_log_without_contact():
    from types import SimpleNamespace

    t = np.arange(10) * 1e-3
    none = SimpleNamespace(t=t, contact_force=np.zeros((10, 2)))
    with pytest.raises(ValueError, match="first contact"):
        jm.impact_sequence_error(None, None, none, 2.0, 5e-3)
    F = np.zeros((10, 2))
    F[3:] = 9.0
    with pytest.raises(ValueError, match="t_full is nan"):
        jm.impact_sequence_error(None, None, SimpleNamespace(t=t, contact_force=F), 2.0,
                                 float("nan"))
