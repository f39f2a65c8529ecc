"""Contact-state analysis of simulated logs: when the simultaneous impact completes.

The paper's premise (Sec. III-D, E) is that the plate comes down flat on the surface shortly
after the first impact and stays there. These NumPy helpers read that off a ``jm.simulate``
log's true corner forces, for tests and the fidelity experiment (``experiments/full_contact.py``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from jaxmon._src.model import planar
from jaxmon._src.model.impact_map import contact_normal_jacobian, impact_map
from jaxmon._src.plant.trajectory import planar_chain


class ContactCompletion(NamedTuple):
    """Per-scenario summary of the impact sequence.

    Attributes:
        t_first_detection: time of the first detected impact (NaN if none).
        t_full: first sample from which every corner carries >= ``f_min`` until the end of
            the run, lift-offs of at most ``max_gap`` samples allowed (NaN if never).
        delay: t_full - t_first_detection (NaN if either is).
        longest_gap: the longest run of samples with a corner below ``f_min`` after t_full.
        n_detections: number of detected impacts in the run.
    """

    t_first_detection: float
    t_full: float
    delay: float
    longest_gap: int
    n_detections: int


def contact_completion(t, contact_force, detected, f_min: float = 5.0,
                       max_gap: int = 2) -> ContactCompletion:
    """Summary of one log: ``t`` [T], ``contact_force`` [T, n_c], ``detected`` [T] bool."""
    t = np.asarray(t, float)
    F = np.asarray(contact_force, float)
    det = np.nonzero(np.asarray(detected, bool))[0]
    t1 = float(t[det[0]]) if det.size else float("nan")
    loaded = np.all(F >= f_min, axis=1)
    t_full, longest = float("nan"), 0
    if loaded[-1]:
        k, gap, start = len(loaded) - 1, 0, len(loaded) - 1
        while k >= 0:
            if loaded[k]:
                start, gap = k, 0
            else:
                gap += 1
                if gap > max_gap:
                    break
            k -= 1
        t_full = float(t[start])
        run = 0
        for ok in loaded[start:]:
            run = 0 if ok else run + 1
            longest = max(longest, run)
    return ContactCompletion(t1, t_full, t_full - t1, longest, int(det.size))


def contact_completions(log, f_min: float = 5.0, max_gap: int = 2) -> list[ContactCompletion]:
    """``contact_completion`` of every scenario of a (possibly vmapped) log."""
    F = np.asarray(log.contact_force)
    t = np.asarray(log.t)
    det = np.asarray(log.detected)
    if F.ndim == 2:
        return [contact_completion(t, F, det, f_min, max_gap)]
    t = np.broadcast_to(t, det.shape)
    return [contact_completion(t[i], F[i], det[i], f_min, max_gap) for i in range(F.shape[0])]


def impact_sequence_error(robot, params, log, beta_deg: float, t_full: float,
                          window=(0.010, 0.020)) -> float:
    """The impact sequence against eq. (4) on the ACTUAL surface, as a fraction of the approach
    speed.

    A rigid frictionless sequence of inelastic impacts with nothing acting in between ends with
    the simultaneous impact's velocity (each impact is an M_r-orthogonal projection, onto nested
    subspaces). So once both corners are down, the plate's sliding velocity along the surface
    of inclination ``beta_deg`` should be eq. (4)'s (``jm.impact_map``, both corners on that
    surface, M_r = M + B / (1 + k_T)) from the joint velocity at the sample before the first
    contact (a corner > 1 N). Returns |v_t(sim) - v_t(eq. 4)| / speed, v_t(sim) the mean over
    ``window`` [s] after ``t_full`` (``ContactCompletion.t_full``); ``robot`` is the plant's (no
    model error: the believed one), ``log`` ONE scenario's noise-free log.
    """
    t = np.asarray(log.t)
    F = np.asarray(log.contact_force)
    touching = F.max(axis=1) > 1.0
    k0 = int(np.argmax(touching)) - 1
    if not touching.any() or k0 < 0:
        raise ValueError("impact_sequence_error: the log needs a first contact (a corner > 1 N) "
                         "after its first sample")
    if not np.isfinite(t_full):
        raise ValueError(f"impact_sequence_error: t_full is {t_full}; "
                         "the log never reaches full contact")
    q, qd = jnp.asarray(log.q[k0]), jnp.asarray(log.qd[k0])
    b = np.deg2rad(beta_deg)
    qd_plus, _ = impact_map(robot, q, qd, contact_normal_jacobian(robot, q, b),
                            robot.B / (1.0 + params.control.k_T))
    tangent = np.array([np.cos(b), np.sin(b)])
    phi0 = planar_chain(robot).phi0

    def v_t(qq, vv):
        return float(np.asarray(planar.task_kinematics(robot.pp, qq, vv, phi0).xd)[:2] @ tangent)

    k1 = int(np.searchsorted(t, t_full - 1e-9))
    ks = range(k1 + int(round(window[0] / (t[1] - t[0]))),
               k1 + int(round(window[1] / (t[1] - t[0]))))
    sim = np.mean([v_t(jnp.asarray(log.q[k]), jnp.asarray(log.qd[k])) for k in ks])
    return abs(sim - v_t(q, qd_plus)) / float(params.task.speed)
