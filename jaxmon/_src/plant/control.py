"""Impact-aware task-space control with reference spreading, and the joint torque controller.

Three modes (Sec. III-A and the reference-spreading work it builds on, its refs. [20], [21],
[31]: van Steen et al., "Robot control for simultaneous impact tasks via QP-based reference
spreading", ACC 2022, and "... through time-invariant reference spreading", 2022/2024):

- ANTE (until the first detected impact): impedance on the ante-impact reference in
  (x, z, phi) of the plate centre,

      F = K_x (x_a - x) + D_x (v_a - xd).

- INTERIM (from the first detected impact until the plate lies flat, ``lies_flat``, at the
  earliest ``t_interim_min`` and at the latest ``t_interim`` s after it; the switching is in
  ``jaxmon._src.plant.simulate``): the impact sequence on a surface that is not where the plan
  put it is under way. Along the plate's normal the translation tracks the ante-impact reference
  (which goes on at the ante-impact velocity into the surface, so the plate is pushed onto the
  surface until every corner is down) with the velocity gain ``D_int``. Tangentially to the plate
  and in orientation the interim leaves the motion FREE by default: g = ``interim_tangential``
  = 0 (g scales the impedance on the post-impact reference; g = 1 tracks it) and k_m =
  ``D_phi_free`` = 0 (a feedback ``k_m`` of the estimated contact moment and a damping
  ``D_phi_free``):

      F_xz = g t (t . [K_x (x_p - x) + D_x (v_p - xd)]_xz)
             + n (n . [K_x (x_a - x) + D_int (v_a - xd)]_xz),
      F_phi = k_m m - D_phi_free phid.

  Why free: the impact map eq. (4) maps the ANTE-impact velocity onto the post-impact one, and
  the monitor's reference is eq. (4)'s. For a rigid, frictionless, inelastic sequence of impacts
  with nothing acting in between, the first corner's impact is the M_r-orthogonal projection of
  the velocity onto the one-contact subspace and the last one's the projection onto the
  full-contact subspace; the subspaces are nested, so the two projections in a row are the
  full-contact projection alone: the sequence ends with eq. (4)'s velocity, as if both corners
  had landed at once. What the interim does in between in the free directions (tangentially and
  in orientation) is not undone by the last impact: an interim that tracks the post-impact
  tangential velocity and amplifies the contact moment to turn the plate flat brings it, where
  the rear corner lands first (beta < 0: the rear corner's effective mass along the normal is
  1.6 kg against the front one's 4.7), to the front corner's landing already at v_p's tangential
  velocity and spinning at ~1.1 rad/s about its rear corner; the last impact turns the spin into
  tangential sliding (alpha 90, x_imp 0.38, beta -4: eq. (4) from the state before the landing
  0.275 m/s, 0.039 m/s with the spin removed; the reference 0.09), which (17) reads as an
  unexpected post-impact motion at beta -3 / -4 (docs/calibration.md). The normal push is what
  completes the contact; the post mode takes over the tangential motion and the orientation once
  the plate lies flat.

- POST: the post-impact reference tangentially to the plate, a constant force ``f_press`` into
  the surface along the plate's normal (measured orientation, i.e. the surface's once the plate
  lies flat), damping ``D_x[1]`` of the normal velocity, and the orientation compliant with the
  moment feedback ``k_m_post`` outside a dead band:

      F_xz = t (t . [K_x (x_p + s - x) + D_t_post (v_p - xd)]_xz) + n (-f_press - D_x[1] n . xd_xz),
      F_phi = k_m_post dz(m, rho_post (L/2) max(f_n, 0)) - D_phi_post phid,
      dz(m, w) = m - clip(m, -w, w),

  so the moment is fed back only while the centre of pressure |m| / f_n lies outside the
  central ``rho_post`` of the plate's half-length L/2, i.e. while a corner unloads. In steady
  two-corner contact the estimated moment is small and mostly the observer's model error (a
  joint damping that is not the believed one puts (D_believed - D) (theta_d - q_d) into r);
  fed back there, the torque loop amplifies it (1 + k_T) times at the joints' elastic modes
  and the loop goes unstable for a true damping 20 % off the believed one
  (``experiments/damping_robustness.py``). The dead band removes that small-signal path; the
  righting of an unloading corner stays. The orientation damping ``D_phi_post`` is the post mode's
  own (the interim's ``D_phi_free`` limits how fast the plate turns onto the surface, so it is low):
  it damps the plate's rocking on its two corners, the mode that grows when the loop goes unstable.

  where s = (x - x_p)_xz at the step that entered POST and at every step of the mode's first
  ``t_anchor`` s, then held: the post-impact reference is RE-ANCHORED on the measured pose
  (``jaxmon._src.plant.simulate`` passes x_p + s here). In the interim the plate turns about its
  first corner and its centre falls centimetres behind x_p; without the re-anchoring the
  tangential impedance would catch that up after the landing, a tangential velocity error of the
  order of the whole post-impact velocity for ~100 ms, which (17) reads as an unexpected
  post-impact motion at |beta| of 1-2 deg. Re-anchored at one step only, the position error of
  the landing's own transient (the plate moving on for ~20-50 ms after it lies flat) would be
  caught up in the same way, at (K_x / D_t_post) x error: a tangential drift of ~1.5 mm/s, most
  of eq. (4)'s small post-impact velocity at alpha 100-120; so during the first ``t_anchor`` the
  tangential control is on the velocity alone. The velocity reference v_p, the one the monitor
  compares with, is unchanged (as in time-invariant reference spreading, the paper's ref. [31],
  where the post-impact reference is shifted rather than caught up). The tangential velocity
  gain ``D_t_post`` is the post mode's own: the second corner's landing leaves a tangential
  velocity error that decays with the arm's apparent mass over this gain.

Here x = (x, z, phi) and xd = J qd at the measured (q, qd), the subscript xz its first two
components, t = (cos phi, sin phi) and n = (-sin phi, cos phi) the plate's tangent and normal,
and f_n, m the normal force and the moment about the plate centre of the external wrench F_ext
estimated from the observer residual r, J^T F_ext = r (``contact_wrench``).

In every mode

      tau_cmd = J^T F + M_r(q) J^-1 (a_ref - Jdot qd) + C(q, qd) qd + g(q),
      M_r = M + B / (1 + k_T)   (the rigid-equivalent inertia of the impact map eq. (2)-(4)),

with the feedforward acceleration a_ref = a_a (ante-impact reference) in ANTE and a_ref = a_p
(post-impact reference) in INTERIM and POST.

The joint torque controller is a proportional feedback on the measured spring torque, with a
derivative term on its rate,

      tau_act = tau_cmd + k_T (tau_cmd - tau_J) - k_S dtau_J,

which makes the motors' reflected inertia appear (1 + k_T) times smaller to the link side.
"""

from __future__ import annotations

import enum
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxmon._src.model import planar
from jaxmon._src.model.params import Control
from jaxmon._src.model.planar import ModelTerms


class Phase(enum.IntEnum):
    """Controller mode (reference spreading)."""

    ANTE = 0
    INTERIM = 1
    POST = 2


def impedance(
    ctl: Control,
    terms: ModelTerms,
    phase: jax.Array,
    ante: tuple,
    post: tuple,
    wrench: tuple[jax.Array, jax.Array],
    B_theta: jax.Array,
    half_length,
) -> jax.Array:
    """tau_cmd [n] of the reference-spreading controller in mode ``phase`` (a ``Phase`` int).

    Args:
        ctl: the controller's gains and mode constants (``params.control``, a
            ``jaxmon._src.model.params.Control``): K_x, D_x, f_press, D_int, k_m, D_phi_free,
            interim_tangential (the scale g of the interim's tangential impedance: 0 free, 1 on
            the post-impact reference), k_m_post, rho_post, D_phi_post, D_t_post.
        terms: the nominal model at the measured (q, qd) (``jaxmon._src.model.planar.model_terms``):
            the task pose x = (x, z, phi), its rate, J, Jdot qd, M and C qd + g, shared with the
            momentum observer.
        phase: the controller mode (``Phase``).
        ante, post: (x, v, a) [3] each, the two references at t_k (``post`` re-anchored).
        wrench: (f_n, m), the contact normal force and the moment about the plate centre
            estimated from the observer (``contact_wrench``).
        B_theta: [n] the apparent motor inertia added to M in the feedforward.
        half_length: L/2, the plate's half-length [m]: the post mode's dead band on m is
            rho_post (L/2) max(f_n, 0).
    """
    f_n, m_ext = wrench
    m_dead = ctl.rho_post * half_length * jnp.maximum(f_n, 0.0)
    K_x, D_x = ctl.K_x, ctl.D_x
    xa, va, aa = ante
    xp, vp, ap = post
    x, xd = terms.x, terms.xd
    phi = x[2]
    t_hat = jnp.stack([jnp.cos(phi), jnp.sin(phi)])
    n_hat = jnp.stack([-jnp.sin(phi), jnp.cos(phi)])
    F_phi_free = -ctl.D_phi_free * xd[2]
    F_phi_int = ctl.k_m * m_ext + F_phi_free
    F_phi_post = ctl.k_m_post * dead_zone(m_ext, m_dead) - ctl.D_phi_post * xd[2]
    # ANTE: full impedance
    F_ante = K_x * (xa - x) + D_x * (va - xd)
    # tangentially to the plate both contact modes follow the post-impact reference
    e_xz = K_x[:2] * (xp[:2] - x[:2]) + D_x[:2] * (vp[:2] - xd[:2])
    F_t = t_hat * (t_hat @ e_xz)
    # INTERIM: along the plate's normal the ante-impact reference, which goes on into the
    # surface at the ante-impact velocity; tangentially F_t scaled by interim_tangential (0:
    # free); orientation compliant with moment feedback (k_m, D_phi_free: 0, free)
    e_int = K_x[:2] * (xa[:2] - x[:2]) + ctl.D_int * (va[:2] - xd[:2])
    F_int = jnp.concatenate(
        [ctl.interim_tangential * F_t + n_hat * (n_hat @ e_int), F_phi_int[None]]
    )
    # POST: a constant force into the surface along the plate's normal
    F_n = -ctl.f_press - D_x[1] * (n_hat @ xd[:2])
    e_post = K_x[:2] * (xp[:2] - x[:2]) + ctl.D_t_post * (vp[:2] - xd[:2])
    F_post_xz = t_hat * (t_hat @ e_post) + n_hat * F_n
    F_post = jnp.concatenate([F_post_xz, F_phi_post[None]])
    is_post = phase == Phase.POST
    is_int = phase == Phase.INTERIM
    F = jnp.where(is_post, F_post, jnp.where(is_int, F_int, F_ante))
    a_ref = jnp.where(phase == Phase.ANTE, aa, ap)
    qdd_ref = planar.solve3(terms.J, a_ref - terms.Jdot_qd)
    ff = terms.M @ qdd_ref + B_theta * qdd_ref  # M_r = M + diag(B_theta)
    return terms.J.T @ F + ff + terms.h


def dead_zone(m: jax.Array, w: jax.Array) -> jax.Array:
    """dz(m, w) = m - clip(m, -w, w): 0 for |m| <= w, m -+ w beyond (w >= 0)."""
    return m - jnp.clip(m, -w, w)


def contact_wrench(terms: ModelTerms, r: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(normal force, moment) on the plate estimated from the observer residual r ~ tau_ext.

    The task wrench F with J^T F = r, its force along the plate's normal (positive: the
    surface pushes the plate away) and its moment about the plate centre.
    """
    F = planar.solve3(terms.J.T, r)
    phi = terms.x[2]
    f_n = -jnp.sin(phi) * F[0] + jnp.cos(phi) * F[1]
    return f_n, F[2]


def lies_flat(f_n: jax.Array, m: jax.Array, half_length, rho, f_min) -> jax.Array:
    """Contact state estimate: the plate lies flat on the surface (every corner loaded).

    ``f_n``, ``m``: the estimated normal force and moment (``contact_wrench``).

    True when the estimated normal force exceeds ``f_min`` and its centre of pressure
    |m| / f_n lies within ``rho`` of the plate's half-length from the centre: a single loaded
    corner puts it at the half-length (ratio 1), both corners equally loaded at 0.
    """
    return (f_n > f_min) & (jnp.abs(m) < rho * half_length * f_n)


class ModeSwitch(NamedTuple):
    """The controller mode after one step of :func:`switch_mode`.

    Attributes:
        phase: () int32 ``Phase``; post: () bool, phase != ANTE.
        t_first: () the first detected impact's time (inf before).
        t_post: () the time POST was entered (inf before).
        anchoring: () bool, the post-impact reference is re-anchored on the measured pose at
            this step (entering POST and during its first ``t_anchor``).
    """

    phase: jax.Array
    post: jax.Array
    t_first: jax.Array
    t_post: jax.Array
    anchoring: jax.Array


def switch_mode(ctl: Control, phase: jax.Array, t_first: jax.Array, t_post: jax.Array,
                tk: jax.Array, impact: jax.Array, flat: jax.Array) -> ModeSwitch:
    """Reference spreading's mode switch at time ``tk`` (both closed loops).

    ANTE -> INTERIM at the first detected ``impact``; INTERIM -> POST once the plate lies
    ``flat`` (the contact-state estimate, at the earliest ``t_interim_min`` after the first
    detection) or ``t_interim`` after it. Entering POST and during its first ``t_anchor`` the
    post-impact reference is re-anchored (``anchoring``): the position error left by the
    interim (the plate turning about its first corner) and by the landing's transient is then
    not caught up by the tangential impedance (the module docstring).
    """
    first = (phase == Phase.ANTE) & impact
    t_first = jnp.where(first, tk, t_first)
    phase = jnp.where(first, Phase.INTERIM, phase)
    since = tk - t_first
    done = (flat & (since >= ctl.t_interim_min - 1e-9)) | (since >= ctl.t_interim - 1e-9)
    to_post = (phase == Phase.INTERIM) & done
    phase = jnp.where(to_post, Phase.POST, phase).astype(jnp.int32)
    t_post = jnp.where(to_post, tk, t_post)
    anchoring = to_post | ((phase == Phase.POST) & (tk - t_post < ctl.t_anchor - 1e-9))
    return ModeSwitch(phase, phase != Phase.ANTE, t_first, t_post, anchoring)


def torque_control(
    ctl: Control, tau_cmd: jax.Array, tau_J: jax.Array, dtau_J: jax.Array
) -> jax.Array:
    """tau_act = tau_cmd + k_T (tau_cmd - tau_J) - k_S dtau_J (``ctl``: ``params.control``).

    The torque feedback k_T and the torque-derivative feedback k_S [s] of a torque-controlled
    flexible joint (Albu-Schaeffer, Ott, Hirzinger, IJRR 2007: the motor-side controller
    tau_m = ... + K_T (tau_d - tau_J) - D_S dtau_J); k_S damps the joints' elastic modes, which
    the 1 kHz torque loop otherwise destabilises when the true joint damping is below the model's.
    """
    return tau_cmd + ctl.k_T * (tau_cmd - tau_J) - ctl.k_S * dtau_J


def limit_torque(
    tau_cmd: jax.Array, tau_last: jax.Array, tau_max: jax.Array, dtau_max: jax.Array, dt
) -> tuple[jax.Array, jax.Array]:
    """The Panda's limits on a commanded joint torque: libfranka's rate limit, then saturation.

    ``tau = clip(tau_last + clip(tau_cmd - tau_last, -dtau_max dt, dtau_max dt), -tau_max,
    tau_max)``: libfranka's ``limitRate`` (kMaxTorqueRate, one step of dt from the last command
    sent) and the joint torque limits. Where no limit binds the command passes unchanged, bit
    for bit (selects, not arithmetic).

    Args:
        tau_cmd: [n] the controller's command [Nm].
        tau_last: [n] the command sent one step earlier (already limited) [Nm].
        tau_max: [n] joint torque limits [Nm]; dtau_max: [n] torque-rate limits [Nm/s].
        dt: the command period [s].

    Returns:
        (tau [n], limited [n] bool: a limit changed joint i's command).
    """
    step = dtau_max * dt
    d = tau_cmd - tau_last
    rated = jnp.where(d > step, tau_last + step, jnp.where(d < -step, tau_last - step, tau_cmd))
    tau = jnp.where(rated > tau_max, tau_max, jnp.where(rated < -tau_max, -tau_max, rated))
    return tau, tau != tau_cmd


__all__ = [
    "ModeSwitch", "Phase", "contact_wrench", "dead_zone", "impedance", "lies_flat",
    "limit_torque", "switch_mode", "torque_control",
]
