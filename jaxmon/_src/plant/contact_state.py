"""Contact-state analysis of simulated logs: when the simultaneous impact completes.

The paper's premise (Sec. III-D, E) is that the plate comes down flat on the surface shortly
after the first impact and stays there. These NumPy helpers read that off a ``jm.simulate``
log's true corner forces, for tests and the fidelity experiment (``experiments/full_contact.py``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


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


def contact_completion(t, contact_force, detected, f_min: float = 5.0, max_gap: int = 2) -> ContactCompletion:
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
