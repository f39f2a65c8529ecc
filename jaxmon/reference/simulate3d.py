"""The whole arm's closed loop in 3-D of the reference: NumPy / Python, sample by sample, no JAX.

An independent second implementation of the 7-joint loop of ``jm.simulate`` with
``SimConfig(robot="panda")`` (``jaxmon._src.plant.simulate3d``): nothing here imports jaxmon's
JAX code. Its rigid-body terms are the reference robot's (:mod:`jaxmon.reference.robot`: M by the
composite-rigid-body algorithm, C qd + g by the world-frame Newton-Euler algorithm, the plate's
Jacobian from its own forward kinematics), dJ/dt qd is written out analytically (the JAX loop
differentiates J along qd in forward mode), the rotations' exp / log are Rodrigues' formula and a
quaternion, the pseudo-inverse solves are least-squares (SVD) solves, and the 7-joint impact map
is a KKT solve on a basis of the constraints' row space (the JAX side uses G's pseudo-inverse).

Plan (the planner assumes the nominal, flat surface, beta = gamma = 0):

- the planar task's plan (:func:`jaxmon.reference.trajectory.plan` on the planar arm): the
  desired impact pose P_imp, its velocity V_imp, the start P0 and the ante-impact quintic in
  (x, z, phi);
- the 7-joint arm in the planar posture: joints 2, 4, 6 from the planar inverse kinematics,
  1, 3, 5 at 0 and 7 at pi/4 (velocities 0 out of the plane): q_imp, qd_minus;
- eq. (4) with the four corners on the plane z = const (normal e_z): with J_N [4, 7] of rank 3,
  A [3, 7] an orthonormal basis of its row space (SVD),

      M_r (qd_plus - qd_minus) = A^T mu,   A qd_plus = 0,   M_r = M + B / (1 + k_T),

  and the minimum-norm impulses lambda with J_N^T lambda = A^T mu;
- V_plus = J(q_imp) qd_plus (the plate's twist), null_plus = (I - J^+ J) qd_plus, and the
  post-impact quintic in X = (p, theta) from (X_imp, V_plus, 0) at t_d to rest at
  X_imp + post_slide (t_f - t_d) V_plus.

References on the 1 kHz grid t_k = k dt: ante X_a = (x, y_imp, z, 0, -phi, 0) of the planar
quintic (continued past t_d at V_imp) and the joint ante reference q_a = the planar IK embedded,
qd_a = J_planar^-1 v_a embedded; post X_p (continued before t_d at V_plus, held after t_f); the
joint post reference q_d, qd_d: before t_d (t_k <= t_d) q_imp + qd_plus (t_k - t_d) and qd_plus,
after it Heun's rule on

      qd_d = J^+(q_d) v_p(t) + w(s) (I - J^+ J)(q_d) null_plus,
      w(s) = 1 - 10 s^3 + 15 s^4 - 6 s^5,   s = clip((t - t_d) / (t_f - t_d), 0, 1),

      q_pred = q_{k-1} + h qd_{k-1},  q_k = q_{k-1} + h/2 (qd_{k-1} + qd_d(q_pred, t_k)),
      qd_k = qd_d(q_k, t_k),   h = t_k - t_{k-1}.

One step k of the loop (units: m, rad, s, N, Nm):

1. sensors of the true plant: q, qd, theta, tau_J = K (theta - q) (plus noise draws scaled by
   the scenario's levels), dtau_J = K (thd - qd) noise-free;
2. the nominal model at the measured (q, qd): M, h = C qd + g, the plate's pose (p, R), its
   Jacobian J [6, 7] (linear; angular, world frame), dJ/dt qd and twist (v, omega) = J qd;
3. the momentum observer eq. (6)-(7) (:class:`jaxmon.reference.MomentumObserver`, trapezoidal
   rule) -> r_k; the detector eq. (8)-(9): dr_k = (r_k - r_{k-1}) / dt, an impact when for some
   joint |dr_k| >= r_b and |dr_{k-1}| < r_b (never at k = 0);
4. the wrench estimate: (f; m) the least-squares solution of J^T (f; m) = r, f_n = n_p . f with
   n_p = -R e_z the plate face's normal reversed, m the moment about the plate centre;
5. the mode: ANTE -> INTERIM at the first detection (t_first = t_k); INTERIM -> POST (t_post =
   t_k) when the plate lies flat and t_k - t_first >= t_interim_min, or t_k - t_first >=
   t_interim (both 1e-9 s tolerance); flat: f_n > f_flat, |t2 . m| < rho_flat (L/2) f_n and
   |t1 . m| < rho_flat (W/2) f_n (t1 = R e_x, t2 = R e_y, L x W the plate);
6. re-anchoring: entering POST and while t_k - t_post < t_anchor - 1e-9, s = p - p_p(t_k) (held
   after); the post reference's position is p_p + s;
7. the 6-D reference-spreading command (:func:`impedance`), K_p = diag(K_x0, K_x0, K_x1),
   D_p = diag(D_x0, D_x0, D_x1), K_R = K_x2, D_R = D_x2, e_R(R_ref) = log(R_ref R^T),
   P = I - n_p n_p^T:

      ANTE:     f = K_p (p_a - p) + D_p (v_a - v),
                m = K_R e_R(R_a) + D_R P dw + D_yaw n_p n_p . dw,  dw = omega_a - omega;
      INTERIM:  f = g P (K_p (p_p - p) + D_p (v_p - v)) + n_p n_p . (K_p (p_a - p)
                    + D_int (v_a - v)),
                m = sum_{e = t1, t2} e (k_m e . m - D_phi_free e . omega) + m_yaw;
      POST:     f = P (K_p (p_p + s - p) + D_t_post (v_p - v)) + n_p (-f_press - D_x1 n_p . v),
                m = sum_{(e, h) = (t1, W/2), (t2, L/2)} e (k_m_post dz(e . m, rho_post h
                    max(f_n, 0)) - D_phi_post e . omega) + m_yaw;
      m_yaw = n_p n_p . (K_R e_R(R_p) + D_yaw (omega_p - omega)),  dz(x, w) = x - clip(x, -w, w),

      tau_cmd = J^T (f; m) + (M + B_theta) J^+ (a_ref - dJ/dt qd) + h
                + (I - J^+ J) (K_null (q_n - q) + D_null (qd_n - qd)),

   B_theta = B / (1 + k_T), a_ref the ante acceleration in ANTE and the post one after, the
   posture (q_n, qd_n) = (q_a, qd_a) in ANTE and (q_d, qd_d) after; R_a = exp(theta_a) R_imp,
   R_p = exp(theta_p) R_imp;
8. the arm's limits: tau = clip(tau_last + clip(tau_cmd - tau_last, +-dtau_max dt), +-tau_max)
   (applied with ``arm_limits``, always marked in ``saturated``); the torque loop tau_act =
   tau_cmd + k_T (tau_cmd - tau_J) - k_S dtau_J;
9. the corners' normal forces at the true state of t_k are logged; then ``substeps`` semi-implicit
   Euler steps of the 7-joint flexible plant (:mod:`jaxmon.reference.plant3d`) with tau_act
   held: four corners at k_c / 2 each (two 3-D corners per planar corner), Hunt-Crossley with
   friction on the plane through (x_origin + x_imp, y_imp, z_imp + surface_dz + z_offset) of
   normal n = cos(gamma) (-sin beta, 0, cos beta) + sin(gamma) (0, -1, 0).

The plant starts at rest at q0 = the planar posture of P0 with theta0 = q0 + g(q0) / K (true K);
the first step's tau_last is the believed g(q0). The defaults are read from
``models/closed_loop.toml`` and ``models/panda_flexible.toml`` (the JAX side's data files); a
``jm.Params`` (or any tree with its names) replaces them (:func:`as_params3d`). The plate's
``plate_mass`` / ``plate_inertia`` leaves act in the planar loop only (the 7-joint arm carries
the plate of ``models/flat_end_effector.toml``), so they are not read here.

Noise: ``simulate3d(..., noise=z)`` takes standard-normal draws z [T, 4, 7] (rows q, qd, theta,
tau_J) scaled by (noise_q, noise_qd, noise_q, noise_tau); without it the draws come from
``numpy.random.default_rng(seed)`` (so noisy runs agree with JAX's only given its draws).

Status: 0 ok, 1 diverged (a non-finite q or r, or a true joint speed above 50 rad/s), 2 invalid
(a bad scenario value, an unreachable or out-of-limits reference): ``ValueError`` by default,
a NaN log with status 2 with ``strict=False``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from jaxmon.models import read_toml
from jaxmon.reference.observer import MomentumObserver
from jaxmon.reference.plant import joint_limits, planar_chain, planar_ik, solve, task_jacobian
from jaxmon.reference.plant3d import PlantParams3D, contact, step, surface_normal
from jaxmon.reference.robot import (
    Q7_PLANAR,
    RobotModel,
    bias_forces,
    body_poses,
    corner_jacobians,
    ee_jacobian,
    ee_pose,
    gravity,
    load_robot,
    mass_matrix,
)
from jaxmon.reference.simulate import (
    DIVERGED_QD,
    STATUS_DIVERGED,
    STATUS_INVALID,
    STATUS_OK,
    Log,
    Phase,
    read_leaf,
)
from jaxmon.reference.trajectory import Plan, ante_reference, plan, quintic, quintic_eval

__all__ = [
    "IN_PLANE",
    "K_C_PER_CORNER",
    "ModelTerms",
    "Params3D",
    "Plan3D",
    "References3D",
    "Scenario3D",
    "SimConfig3D",
    "as_config3d",
    "as_params3d",
    "as_scenario3d",
    "contact_wrench",
    "impact_map_rank_deficient",
    "impedance",
    "lies_flat",
    "model_terms",
    "plan3d",
    "plate_axes",
    "plate_half_size",
    "references3d",
    "simulate3d",
    "so3_exp",
    "so3_log",
]

#: indices of the planar task's joints (2, 4, 6) among the seven
IN_PLANE = (1, 3, 5)
#: each 3-D corner's share of the contact stiffness k_c (two corners per planar corner)
K_C_PER_CORNER = 0.5
#: relative singular-value tolerance of the impact constraints' rank (four coplanar corners: 3)
RANK_TOL = 1e-10
_DEG = math.pi / 180.0


# ------------------------------------------------------------------------------------------
# Scenario, config, parameters
# ------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Scenario3D:
    """One scenario of the 7-joint loop (the fields of ``jaxmon.Scenario``).

    Attributes:
        alpha_deg: approach angle at impact [deg], in (0, 180); x_imp: impact location [m] from
            x_origin; beta_deg, gamma_deg: the true surface's inclination in the approach plane
            and its roll out of it [deg], each in (-60, 60) (the planner assumes 0).
        seed: the noise draws' seed; noise_q [rad], noise_qd [rad/s], noise_tau [Nm]: sensor
            noise standard deviations, >= 0.
        z_offset: true surface height minus the planned one [m] (adds to surface_dz).
        K_scale, k_contact_scale: true / nominal joint and contact stiffness, > 0.
    """

    alpha_deg: float = 90.0
    x_imp: float = 0.3
    beta_deg: float = 0.0
    seed: int = 0
    noise_q: float = 0.0
    noise_qd: float = 0.0
    noise_tau: float = 0.0
    z_offset: float = 0.0
    K_scale: float = 1.0
    k_contact_scale: float = 1.0
    gamma_deg: float = 0.0


def _toml_defaults() -> dict:
    d = read_toml("closed_loop.toml")
    return {"duration": float(d["task"]["duration"]), "dt": float(d["timing"]["dt"]),
            "substeps": int(d["timing"]["substeps_3d"])}  # fmt: skip


_T = _toml_defaults()


@dataclasses.dataclass(frozen=True)
class SimConfig3D:
    """The static settings of the 7-joint loop (the fields of ``jaxmon.SimConfig`` it uses).

    Attributes:
        duration: simulated time [s]; dt: control / monitor / sensor period [s]; substeps: plant
            steps per control step.
        sensor_noise: False: no sensor noise whatever the scenario's levels.
        arm_limits: apply the arm's torque and torque-rate limits to the command (default: on,
            as jaxmon's).
    """

    duration: float = _T["duration"]
    dt: float = _T["dt"]
    substeps: int = _T["substeps"]
    sensor_noise: bool = True
    arm_limits: bool = True

    def __post_init__(self) -> None:
        if int(self.substeps) != self.substeps or self.substeps < 1 or not self.dt > 0:
            raise ValueError("SimConfig3D: need dt > 0 and an integer substeps >= 1")
        if not self.duration > 0:
            raise ValueError(f"SimConfig3D.duration = {self.duration}; allowed: > 0")

    @property
    def plant_dt(self) -> float:
        """The plant's step [s]."""
        return self.dt / self.substeps

    @property
    def n_steps(self) -> int:
        """Number of 1 kHz samples in the log."""
        return round(self.duration / self.dt) + 1


def as_config3d(config: Any = None) -> SimConfig3D:
    """A :class:`SimConfig3D` from None (the TOML defaults), itself, a mapping or any object with
    its attribute names (e.g. ``jaxmon.SimConfig(robot="panda")``; other fields are ignored, a
    ``robot`` other than "panda" is refused)."""
    if config is None:
        return SimConfig3D()
    if isinstance(config, SimConfig3D):
        return config
    get = config.get if isinstance(config, Mapping) else lambda k, d=None: getattr(config, k, d)
    robot = get("robot", "panda")
    if robot != "panda":
        raise ValueError(f"config.robot = {robot!r}; the 3-D reference loop is 'panda''s")
    kw = {}
    for f in dataclasses.fields(SimConfig3D):
        v = get(f.name, None)
        if v is not None:
            kw[f.name] = (int(v) if f.name == "substeps" else
                          bool(v) if f.name in ("sensor_noise", "arm_limits") else float(v))
    return SimConfig3D(**kw)


def as_scenario3d(scenario: Any = None) -> Scenario3D:
    """A :class:`Scenario3D` from None (the defaults), itself, a mapping or any object with its
    attribute names (e.g. ``jaxmon.Scenario``), each value read as a float scalar."""
    if scenario is None:
        return Scenario3D()
    if isinstance(scenario, Scenario3D):
        return scenario
    names = [f.name for f in dataclasses.fields(Scenario3D)]
    if isinstance(scenario, Mapping):
        unknown = set(scenario) - set(names)
        if unknown:
            raise ValueError(f"scenario: unknown field(s) {sorted(unknown)}; allowed: {names}")
        kw = dict(scenario)
    else:
        kw = {nm: getattr(scenario, nm) for nm in names if hasattr(scenario, nm)}
    out = {}
    for nm, v in kw.items():
        a = np.asarray(v)
        if a.ndim != 0:
            raise ValueError(f"Scenario.{nm} must be a scalar, got shape {a.shape}")
        out[nm] = float(a)
    return Scenario3D(**out)


@dataclasses.dataclass(frozen=True)
class Params3D:
    """The 7-joint loop's physical numbers, plain floats and [7] arrays (a ``jm.Params`` read).

    Attributes:
        task: dict of x_origin, z_imp [m], speed [m/s], t_d, t_f [s], approach [m],
            post_slide [1].
        control: dict of the controller's constants (``models/closed_loop.toml`` [control]:
            K_x, D_x [3] each, f_press, k_T, k_S, the mode constants, K_null, D_null, D_yaw).
        contact: dict of k_c [N/m^1.5] (per planar corner), c_hc [s/m], delta0 [m], mu [1],
            v_stick [m/s], surface_dz [m].
        monitor: dict of K_O [1/s], r_b [Nm/s].
        believed: dict of B, K, D [7] (the planner's, controller's and observer's arm).
        world: dict of B, K, D, tau_max, dtau_max [7] (the plant's arm and the arm's limits).
    """

    task: dict
    control: dict
    contact: dict
    monitor: dict
    believed: dict
    world: dict


_TASK = ("x_origin", "z_imp", "speed", "t_d", "t_f", "approach", "post_slide")
_CONTROL = ("K_x", "D_x", "f_press", "k_T", "t_interim", "t_interim_min", "D_int", "rho_flat",
            "f_flat", "k_m", "k_m_post", "rho_post", "D_phi_post", "D_phi_free", "D_t_post",
            "t_anchor", "interim_tangential", "k_S", "K_null", "D_null", "D_yaw")  # fmt: skip
_CONTACT = ("k_c", "c_hc", "delta0", "mu", "v_stick")
_JOINT = ("B", "K", "D", "tau_max", "dtau_max")
_ARM = tuple(f"panda_joint{i}" for i in range(1, 8))


def _num(v: Any) -> Any:
    a = np.asarray(v, float)
    return float(a) if a.ndim == 0 else a.copy()


def as_params3d(params: Any = None) -> Params3D:
    """The loop's numbers from a ``jaxmon.Params`` of the 7-joint arm (or any tree with its
    attribute / key names); None: the TOML defaults (``believed`` = ``world``)."""
    if params is None:
        d = read_toml("closed_loop.toml")
        joints = read_toml("panda_flexible.toml")["joints"]
        arm = {k: np.array([float(joints[j][k]) for j in _ARM]) for k in _JOINT}
        c = d["control"]
        return Params3D(
            task={k: float(d["task"][k]) for k in _TASK},
            control={k: (np.array(c[k], float) if k in ("K_x", "D_x") else float(c[k]))
                     for k in _CONTROL},
            contact={**{k: float(d["contact"][k]) for k in _CONTACT},
                     "surface_dz": float(d.get("surface", {}).get("dz", 0.0))},
            monitor={k: float(d["monitor"][k]) for k in ("K_O", "r_b")},
            believed={k: arm[k].copy() for k in ("B", "K", "D")},
            world=arm,
        )  # fmt: skip
    return Params3D(
        task={k: _num(read_leaf(params, f"task.{k}")) for k in _TASK},
        control={k: _num(read_leaf(params, f"control.{k}")) for k in _CONTROL},
        contact={**{k: _num(read_leaf(params, f"world.{k}")) for k in _CONTACT},
                 "surface_dz": _num(read_leaf(params, "world.surface_dz"))},
        monitor={k: _num(read_leaf(params, f"monitor.{k}")) for k in ("K_O", "r_b")},
        believed={k: _num(read_leaf(params, f"believed.{k}")) for k in ("B", "K", "D")},
        world={k: _num(read_leaf(params, f"world.robot.{k}")) for k in _JOINT},
    )  # fmt: skip


class _TaskConfig:
    """The attribute view of the task and k_T that :func:`jaxmon.reference.trajectory.plan`
    and ``ante_reference`` read."""

    def __init__(self, task: dict, k_T: float):
        self.__dict__.update(task)
        self.k_T = k_T


def _with_joints(robot: RobotModel, B, K, D) -> RobotModel:
    """``robot`` with its B, K, D replaced (itself where they are its own)."""
    B, K, D = (np.asarray(x, float) for x in (B, K, D))
    if np.array_equal(B, robot.B) and np.array_equal(K, robot.K) and np.array_equal(D, robot.D):
        return robot
    return dataclasses.replace(robot, B=B, K=K, D=D, _c={})  # __post_init__ rebuilds helpers


# ------------------------------------------------------------------------------------------
# Rotations
# ------------------------------------------------------------------------------------------


def so3_exp(theta) -> np.ndarray:
    """The rotation matrix [3, 3] of the rotation vector ``theta`` [3] (rad), Rodrigues:

        exp(theta) = I + sin(a) K + (1 - cos a) K^2,   a = |theta|, K = hat(theta / a)

    (the identity plus hat(theta) + hat(theta)^2 / 2 for a below 1e-8, exact to O(a^3))."""
    th = np.asarray(theta, float)
    a = math.sqrt(float(th @ th))
    wx, wy, wz = th
    W = np.array([[0.0, -wz, wy], [wz, 0.0, -wx], [-wy, wx, 0.0]])
    if a < 1e-8:
        return np.eye(3) + W + 0.5 * (W @ W)
    K = W / a
    return np.eye(3) + math.sin(a) * K + (1.0 - math.cos(a)) * (K @ K)


def so3_log(R) -> np.ndarray:
    """The rotation vector [3] (rad) of the rotation matrix ``R`` (angle below pi), through its
    unit quaternion (w, u) (Shepperd's choice of the largest of w and |u_i|):

        theta = 2 atan2(|u|, w) u / |u|   (2 u / w (1 - |u|^2 / (3 w^2)) for |u| below 1e-8)."""
    R = np.asarray(R, float)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    cands = (tr, R[0, 0], R[1, 1], R[2, 2])
    i = int(np.argmax(cands))
    if i == 0:
        s = 2.0 * math.sqrt(1.0 + tr)  # 4 w
        w = 0.25 * s
        u = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / s
    else:
        a, b, c = (i - 1, i % 3, (i + 1) % 3)  # the largest diagonal entry first
        s = 2.0 * math.sqrt(1.0 + R[a, a] - R[b, b] - R[c, c])  # 4 |u_a|
        u = np.zeros(3)
        u[a] = 0.25 * s
        u[b] = (R[b, a] + R[a, b]) / s
        u[c] = (R[c, a] + R[a, c]) / s
        w = (R[c, b] - R[b, c]) / s
    if w < 0.0:  # the same rotation, the quaternion with w >= 0 (angle in [0, pi])
        w, u = -w, -u
    nu = math.sqrt(float(u @ u))
    if nu < 1e-8:
        return 2.0 * u / w * (1.0 - nu * nu / (3.0 * w * w))
    return 2.0 * math.atan2(nu, w) / nu * u


# ------------------------------------------------------------------------------------------
# The nominal model at a measured state
# ------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class ModelTerms:
    """The nominal model at (q, qd), shared by the controller and the wrench estimate.

    Attributes:
        M: [n, n] link inertia; h: [n] C(q, qd) qd + g(q).
        J: [6, n] the plate centre's geometric Jacobian (linear; angular), world frame;
            Jdot_qd: [6] dJ/dt qd.
        p: [3] plate centre [m]; R: [3, 3] plate orientation; v, w: [3] its linear [m/s] and
            angular [rad/s] velocity.
    """

    M: np.ndarray
    h: np.ndarray
    J: np.ndarray
    Jdot_qd: np.ndarray
    p: np.ndarray
    R: np.ndarray
    v: np.ndarray
    w: np.ndarray


def model_terms(robot: RobotModel, q, qd) -> ModelTerms:
    """:class:`ModelTerms` at (q, qd); dJ/dt qd analytically.

    With z_j, o_j the world axis and origin of joint j, omega_j = sum_{i <= j} z_i qd_i the
    angular velocity of body j and the plate centre p:

        J_v,j = z_j x (p - o_j),   J_w,j = z_j,
        dz_j/dt = omega_j x z_j,   do_j/dt = sum_{i < j} qd_i z_i x (o_j - o_i),
        dJ_v,j/dt = dz_j/dt x (p - o_j) + z_j x (v - do_j/dt),   v = J_v qd,
        dJ/dt qd = (sum_j dJ_v,j/dt qd_j; sum_j dz_j/dt qd_j).
    """
    q = np.asarray(q, float)
    qd = np.asarray(qd, float)
    M = mass_matrix(robot, q)
    h = bias_forces(robot, q, qd)
    T = body_poses(robot, q)
    z, o = T[:, :3, 2], T[:, :3, 3]
    R_last = T[-1, :3, :3]
    p = R_last @ robot.ee_p + o[-1]
    R = R_last @ robot.ee_R
    d = p[None, :] - o  # [n, 3]
    Jv = np.cross(z, d)  # [n, 3], row j = column j of J_v
    J = np.concatenate([Jv.T, z.T], axis=0)
    v = Jv.T @ qd
    w = z.T @ qd
    omega = np.cumsum(z * qd[:, None], axis=0)  # [n, 3]
    dz = np.cross(omega, z)
    n = robot.n
    do = np.zeros((n, 3))
    for j in range(1, n):
        do[j] = (qd[:j, None] * np.cross(z[:j], o[j][None, :] - o[:j])).sum(axis=0)
    dJv = np.cross(dz, d) + np.cross(z, v[None, :] - do)
    Jdot_qd = np.concatenate([dJv.T @ qd, dz.T @ qd])
    return ModelTerms(M, h, J, Jdot_qd, p, R, v, w)


def _pinv_solve(J: np.ndarray, b: np.ndarray) -> np.ndarray:
    """J^+ b [n]: the least-norm least-squares solution of J x = b (SVD)."""
    return np.linalg.lstsq(J, b, rcond=None)[0]


def _null_project(J: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(I - J^+ J) x [n], x's component in the null space of J."""
    return x - _pinv_solve(J, J @ x)


def plate_axes(R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t1, t2, n_p): the plate's length and width axes R e_x, R e_y and n_p = -R e_z (its face's
    outer normal reversed: the surface's upward normal when the plate lies flat)."""
    return R[:, 0].copy(), R[:, 1].copy(), -R[:, 2]


def plate_half_size(robot: RobotModel) -> tuple[float, float]:
    """(L/2, W/2) [m]: half the extent of the plate's corners along its x and y axes."""
    local = (robot.corners - robot.ee_p) @ robot.ee_R
    ext = local.max(axis=0) - local.min(axis=0)
    return float(ext[0] / 2), float(ext[1] / 2)


def contact_wrench(terms: ModelTerms, r) -> tuple[float, np.ndarray]:
    """(f_n, m [3]): the normal force on the plate (n_p . f, positive: the surface pushes it
    away) and the moment about its centre of the least-squares (f; m) with J^T (f; m) = r."""
    F = np.linalg.lstsq(terms.J.T, np.asarray(r, float), rcond=None)[0]
    _, _, n_p = plate_axes(terms.R)
    return float(n_p @ F[:3]), F[3:]


def lies_flat(f_n: float, m: np.ndarray, R: np.ndarray, half: tuple, rho: float,
              f_min: float) -> bool:
    """Every corner loaded: f_n > f_min and the centre of pressure within ``rho`` of the
    half-size along both plate axes, |t2 . m| < rho (L/2) f_n and |t1 . m| < rho (W/2) f_n."""
    t1, t2, _ = plate_axes(R)
    L2, W2 = half
    return bool(f_n > f_min and abs(t2 @ m) < rho * L2 * f_n and abs(t1 @ m) < rho * W2 * f_n)


def _dead_zone(x: float, w: float) -> float:
    """dz(x, w) = x - clip(x, -w, w) (w >= 0)."""
    return x - min(max(x, -w), w)


def impedance(ctl: dict, terms: ModelTerms, phase: int, ante: tuple, post: tuple,
              R_ante: np.ndarray, R_post: np.ndarray, wrench: tuple, B_theta: np.ndarray,
              half: tuple, posture: tuple, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """tau_cmd [n] [Nm] of the 6-D reference-spreading controller in mode ``phase`` (the module
    docstring's step 7).

    Args:
        ctl: the control numbers (:attr:`Params3D.control`).
        terms: the nominal model at the measured (q, qd).
        phase: the mode (:class:`jaxmon.reference.simulate.Phase`).
        ante, post: (x, v, a) [6] each in X = (p, theta) at t_k (``post``'s position already
            re-anchored); the orientations come as ``R_ante``, ``R_post`` [3, 3].
        wrench: (f_n [N], m [3] [Nm]) from :func:`contact_wrench`.
        B_theta: [n] the apparent motor inertia B / (1 + k_T) [kg m^2].
        half: (L/2, W/2) [m].
        posture: (q_n, qd_n) [n] each, the null-space posture reference.
        q, qd: [n] the measured joint state.
    """
    f_n, m_ext = wrench
    K_x, D_x = ctl["K_x"], ctl["D_x"]
    Kp = np.array([K_x[0], K_x[0], K_x[1]])
    Dp = np.array([D_x[0], D_x[0], D_x[1]])
    K_R, D_R = K_x[2], D_x[2]
    xa, va, aa = ante
    xp, vp, ap = post
    p, v, w = terms.p, terms.v, terms.w
    t1, t2, n_p = plate_axes(terms.R)
    D_yaw = ctl["D_yaw"]
    # the yaw about the plate's normal: the post reference's rotational impedance (both contact
    # modes), damped by D_yaw; m_yaw = n_p n_p . (K_R e_R(R_p) + D_yaw (omega_p - omega))
    if phase == Phase.ANTE:
        f = Kp * (xa[:3] - p) + Dp * (va[:3] - v)
        dw = va[3:] - w
        dw_n = float(n_p @ dw)
        # D_R on the part of the rate error in the plate's plane, D_yaw on its normal part
        m = K_R * so3_log(R_ante @ terms.R.T) + D_R * (dw - n_p * dw_n) + D_yaw * dw_n * n_p
        a_ref = aa
    else:
        m = n_p * float(n_p @ (K_R * so3_log(R_post @ terms.R.T) + D_yaw * (vp[3:] - w)))
        if phase == Phase.INTERIM:
            e_t = Kp * (xp[:3] - p) + Dp * (vp[:3] - v)
            e_n = Kp * (xa[:3] - p) + ctl["D_int"] * (va[:3] - v)
            # g P e_t + n_p n_p . e_n, P = I - n_p n_p^T
            f_t = e_t - n_p * float(n_p @ e_t)
            f = ctl["interim_tangential"] * f_t + n_p * float(n_p @ e_n)
            for e in (t1, t2):
                m = m + e * (ctl["k_m"] * float(e @ m_ext) - ctl["D_phi_free"] * float(e @ w))
        else:
            e_t = Kp * (xp[:3] - p) + ctl["D_t_post"] * (vp[:3] - v)
            f = (e_t - n_p * float(n_p @ e_t)) + n_p * (-ctl["f_press"] - D_x[1] * float(n_p @ v))
            fn_pos = max(f_n, 0.0)
            for e, hs in ((t1, half[1]), (t2, half[0])):
                band = ctl["rho_post"] * hs * fn_pos
                m = m + e * (ctl["k_m_post"] * _dead_zone(float(e @ m_ext), band)
                             - ctl["D_phi_post"] * float(e @ w))
        a_ref = ap
    J = terms.J
    qdd_ref = _pinv_solve(J, a_ref - terms.Jdot_qd)
    ff = terms.M @ qdd_ref + B_theta * qdd_ref  # M_r = M + diag(B_theta)
    q_n, qd_n = posture
    tau_n = ctl["K_null"] * (q_n - q) + ctl["D_null"] * (qd_n - qd)
    return J.T @ np.concatenate([f, m]) + ff + terms.h + _null_project(J, tau_n)


# ------------------------------------------------------------------------------------------
# Plan and references
# ------------------------------------------------------------------------------------------


def _embed(x3, q7: float = Q7_PLANAR) -> np.ndarray:
    """The 7-joint vector of the planar posture: joints 2, 4, 6 from x3, 1, 3, 5 at 0, 7 at q7."""
    out = np.zeros(7)
    out[list(IN_PLANE)] = np.asarray(x3, float)
    out[6] = q7
    return out


def impact_map_rank_deficient(robot: RobotModel, q, qd_minus, J_N,
                              B_theta) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (4) for constraint rows of any rank: (qd_plus [n], the minimum-norm impulses [n_c]).

    With J_N = U S V^T (SVD) and A the rows of V^T whose singular values exceed RANK_TOL times
    the largest, {J_N qd = 0} = {A qd = 0}; the KKT system

        [ M_r  -A^T ] [ qd_plus ]   [ M_r qd_minus ]
        [ A     0   ] [ mu      ] = [      0       ],   M_r = M(q) + diag(B_theta),

    has a unique solution, and the impulses are the least-norm lambda with J_N^T lambda = A^T mu
    (a rigid impact does not fix how the load splits among redundant contacts).
    """
    J_N = np.asarray(J_N, float)
    n = robot.n
    _, S, Vt = np.linalg.svd(J_N)
    A = Vt[: int(np.sum(S > RANK_TOL * S[0]))]
    k = A.shape[0]
    Mr = mass_matrix(robot, q) + np.diag(np.asarray(B_theta, float))
    K = np.zeros((n + k, n + k))
    K[:n, :n] = Mr
    K[:n, n:] = -A.T
    K[n:, :n] = A
    rhs = np.concatenate([Mr @ np.asarray(qd_minus, float), np.zeros(k)])
    x = np.linalg.solve(K, rhs)
    lam = np.linalg.lstsq(J_N.T, A.T @ x[n:], rcond=None)[0]
    return x[:n], lam


@dataclasses.dataclass(frozen=True)
class Plan3D:
    """The 7-joint impact plan (the fields of ``jaxmon``'s ``Plan3D``).

    Attributes:
        q_imp: [7] the desired impact configuration; qd_minus, qd_plus: [7] before / after eq.
            (4) with the four corners on the planned surface.
        impulses: [4] the minimum-norm normal impulses [N s].
        planar_qd_plus: [3] the planar plan's qd_plus (joints 2, 4, 6; the TOML's plate), for
            comparison only.
        planar: the planar :class:`jaxmon.reference.trajectory.Plan`.
        p_imp: [3] the plate centre at q_imp [m]; R_imp: [3, 3] its orientation.
        V_plus: [6] J(q_imp) qd_plus; null_plus: [7] (I - J^+ J) qd_plus.
        post_c: [6, 6] the post-impact quintic's coefficients in X = (p, theta).
    """

    q_imp: np.ndarray
    qd_minus: np.ndarray
    qd_plus: np.ndarray
    impulses: np.ndarray
    planar_qd_plus: np.ndarray
    planar: Plan
    p_imp: np.ndarray
    R_imp: np.ndarray
    V_plus: np.ndarray
    null_plus: np.ndarray
    post_c: np.ndarray


def _planar_arm(believed: dict) -> RobotModel:
    """The planar arm (joints 2, 4, 6) with the believed B, K, D of those joints."""
    idx = list(IN_PLANE)
    r = load_robot("panda_planar", "flat")
    return _with_joints(r, believed["B"][idx], believed["K"][idx], believed["D"][idx])


def plan3d(robot: RobotModel, sc: Scenario3D, prm: Params3D) -> Plan3D:
    """The 7-joint plan (module docstring); ``robot``: the believed 7-joint arm (M_r)."""
    k_T = float(prm.control["k_T"])
    tc = _TaskConfig(prm.task, k_T)
    planar_robot = _planar_arm(prm.believed)
    ch = planar_chain(planar_robot)
    pl = plan(planar_robot, ch, sc.alpha_deg, sc.x_imp, tc)
    q = _embed(pl.q_imp)
    qd_minus = _embed(pl.qd_minus, 0.0)
    J_N = corner_jacobians(robot, q)[:, 2, :]  # e_z . J_c: the planned, horizontal surface
    qd_plus, impulses = impact_map_rank_deficient(robot, q, qd_minus, J_N, robot.B / (1.0 + k_T))
    p_imp, R_imp = ee_pose(robot, q)
    J = ee_jacobian(robot, q)
    V_plus = J @ qd_plus
    null_plus = _null_project(J, qd_plus)
    T_post = prm.task["t_f"] - prm.task["t_d"]
    X_imp = np.concatenate([p_imp, np.zeros(3)])
    X_f = X_imp + prm.task["post_slide"] * T_post * V_plus
    z6 = np.zeros(6)
    post_c = quintic(X_imp, V_plus, z6, X_f, z6, z6, T_post)
    return Plan3D(q, qd_minus, qd_plus, impulses, np.asarray(pl.qd_plus), pl, p_imp, R_imp,
                  V_plus, null_plus, post_c)


@dataclasses.dataclass(frozen=True)
class References3D:
    """The references on the 1 kHz grid t [T].

    Attributes:
        ante_x, ante_v, ante_a: [T, 6] the ante-impact reference in X = (p, theta), its rate
            (v, omega) and acceleration; post_x, post_v, post_a: [T, 6] the post-impact one.
        q_a, qd_a: [T, 7] the joint ante reference (the planar posture).
        q_d, qd_d: [T, 7] the joint post reference (eq. 14's qd_d).
    """

    ante_x: np.ndarray
    ante_v: np.ndarray
    ante_a: np.ndarray
    post_x: np.ndarray
    post_v: np.ndarray
    post_a: np.ndarray
    q_a: np.ndarray
    qd_a: np.ndarray
    q_d: np.ndarray
    qd_d: np.ndarray


def _post_reference(pl: Plan3D, t: float, task: dict) -> tuple:
    """(X, V, A) [6] each of the post-impact reference at t: the quintic at
    min(t - t_d, t_f - t_d), and X_imp + V_plus (t - t_d), V_plus, 0 before t_d."""
    if t < task["t_d"]:
        X_imp = np.concatenate([pl.p_imp, np.zeros(3)])
        return X_imp + pl.V_plus * (t - task["t_d"]), pl.V_plus.copy(), np.zeros(6)
    return quintic_eval(pl.post_c, min(t - task["t_d"], task["t_f"] - task["t_d"]))


def references3d(robot: RobotModel, pl: Plan3D, t: np.ndarray, prm: Params3D) -> References3D:
    """Sample the 6-D and the joint references on the grid ``t`` (module docstring)."""
    task = prm.task
    tc = _TaskConfig(task, float(prm.control["k_T"]))
    ch = planar_chain(_planar_arm(prm.believed))
    y = float(pl.p_imp[1])
    T = t.shape[0]
    ante_x, ante_v, ante_a = np.zeros((T, 6)), np.zeros((T, 6)), np.zeros((T, 6))
    post_x, post_v, post_a = np.zeros((T, 6)), np.zeros((T, 6)), np.zeros((T, 6))
    q_a, qd_a = np.zeros((T, 7)), np.zeros((T, 7))
    for k, tk in enumerate(t.tolist()):
        x3, v3, a3 = ante_reference(pl.planar, tk, tc)
        # (x, z, phi) -> (x, y, z, 0, -phi, 0): the plate's angle phi in x-z is -phi about y
        ante_x[k] = [x3[0], y, x3[1], 0.0, -x3[2], 0.0]
        ante_v[k] = [v3[0], 0.0, v3[1], 0.0, -v3[2], 0.0]
        ante_a[k] = [a3[0], 0.0, a3[1], 0.0, -a3[2], 0.0]
        q3 = planar_ik(ch, x3)
        q_a[k] = _embed(q3)
        qd_a[k] = _embed(solve(task_jacobian(ch, q3), list(v3)), 0.0)
        post_x[k], post_v[k], post_a[k] = _post_reference(pl, tk, task)
    t_d, T_post = task["t_d"], task["t_f"] - task["t_d"]

    def qd_of(q: np.ndarray, v6: np.ndarray, tk: float) -> np.ndarray:
        # qd_d = J^+ v_p + w(s) (I - J^+ J) null_plus, w(s) = 1 - 10 s^3 + 15 s^4 - 6 s^5
        J = ee_jacobian(robot, q)
        s = min(max((tk - t_d) / T_post, 0.0), 1.0)
        w = 1.0 - s**3 * (10.0 - 15.0 * s + 6.0 * s * s)
        return _pinv_solve(J, v6) + w * _null_project(J, pl.null_plus)

    q_d, qd_d = np.zeros((T, 7)), np.zeros((T, 7))
    t_prev = float(t[0] - (t[1] - t[0]))
    q_prev, qd_prev = pl.q_imp + pl.qd_plus * (t_prev - t_d), pl.qd_plus.copy()
    for k, tk in enumerate(t.tolist()):
        if tk <= t_d:
            q_new, qd_new = pl.q_imp + pl.qd_plus * (tk - t_d), pl.qd_plus.copy()
        else:  # Heun's rule
            h = tk - t_prev
            q_pred = q_prev + h * qd_prev
            q_new = q_prev + 0.5 * h * (qd_prev + qd_of(q_pred, post_v[k], tk))
            qd_new = qd_of(q_new, post_v[k], tk)
        q_d[k], qd_d[k] = q_new, qd_new
        q_prev, qd_prev, t_prev = q_new, qd_new, tk
    return References3D(ante_x, ante_v, ante_a, post_x, post_v, post_a, q_a, qd_a, q_d, qd_d)


# ------------------------------------------------------------------------------------------
# The closed loop
# ------------------------------------------------------------------------------------------


def _problems(sc: Scenario3D) -> list[str]:
    """The bad scenario values (those the JAX loop marks invalid)."""
    out = [f"Scenario.{f.name} = {getattr(sc, f.name)} is not finite"
           for f in dataclasses.fields(sc) if not math.isfinite(getattr(sc, f.name))]
    if out:
        return out
    if not 0.0 < sc.alpha_deg < 180.0:
        out.append(f"Scenario.alpha_deg = {sc.alpha_deg}; allowed: 0 < alpha_deg < 180")
    for nm in ("beta_deg", "gamma_deg"):
        if not abs(getattr(sc, nm)) < 60.0:
            out.append(f"Scenario.{nm} = {getattr(sc, nm)}; allowed: -60 < {nm} < 60")
    for nm in ("noise_q", "noise_qd", "noise_tau"):
        if getattr(sc, nm) < 0:
            out.append(f"Scenario.{nm} = {getattr(sc, nm)}; allowed: >= 0")
    for nm in ("K_scale", "k_contact_scale"):
        if not getattr(sc, nm) > 0:
            out.append(f"Scenario.{nm} = {getattr(sc, nm)}; allowed: > 0")
    return out


def _nan_log(t: np.ndarray, refs: References3D | None, pl: Plan3D | None, prm: Params3D) -> Log:
    T = t.shape[0]
    nan = np.full((T, 7), np.nan)
    return Log(
        t=t, q=nan, qd=nan.copy(), theta=nan.copy(), tau_J=nan.copy(), dtau_J=nan.copy(),
        r=nan.copy(), q_d=nan.copy() if refs is None else refs.q_d,
        qd_d=nan.copy() if refs is None else refs.qd_d, contact_force=np.full((T, 4), np.nan),
        tau_cmd=nan.copy(), saturated=np.zeros((T, 7), bool), detected=np.zeros(T, bool),
        post=np.zeros(T, bool), phase=np.zeros(T, np.int32), t_d=float(prm.task["t_d"]),
        q_d_impact=np.full(7, np.nan) if pl is None else pl.q_imp,
        r_b=np.full(7, float(prm.monitor["r_b"])),
        status=STATUS_INVALID, plan=pl,
    )  # fmt: skip


def simulate3d(scenario: Any = None, config: Any = None, params: Any = None, *,
               noise: Any = None, strict: bool = True) -> Log:
    """Simulate one scenario of the 7-joint loop sample by sample; its 1 kHz :class:`Log`
    (n = 7, four corner forces, ``plan`` the :class:`Plan3D`).

    Args:
        scenario: a :class:`Scenario3D`, a mapping or any object with its names (e.g.
            ``jaxmon.Scenario``); None: the defaults.
        config: a :class:`SimConfig3D`, a mapping or any object with its names (e.g.
            ``jaxmon.SimConfig(robot="panda")``); None: the TOML defaults.
        params: a ``jaxmon.Params`` of the 7-joint arm (or a tree with its names); None: the
            TOML defaults.
        noise: optional standard-normal draws [T, 4, 7] (rows q, qd, theta, tau_J), scaled by
            the scenario's noise levels.
        strict: raise ``ValueError`` for an invalid scenario (default); else a NaN log, status 2.
    """
    sc = as_scenario3d(scenario)
    cfg = as_config3d(config)
    prm = as_params3d(params)
    N = cfg.n_steps
    t = np.arange(N, dtype=float) * cfg.dt
    bad = _problems(sc)
    if bad:
        if strict:
            raise ValueError(bad[0])
        return _nan_log(t, None, None, prm)
    base = load_robot("panda", "flat")
    b = prm.believed
    robot = _with_joints(base, b["B"], b["K"], b["D"])  # plan, control, observer
    pl = plan3d(robot, sc, prm)
    refs = references3d(robot, pl, t, prm)
    q0 = _embed(planar_ik(planar_chain(_planar_arm(b)), pl.planar.P0))
    lo, hi = (np.asarray(x) for x in joint_limits(robot.joint_names))
    feasible = (all(np.isfinite(x).all() for x in (refs.q_d, refs.qd_d, pl.qd_plus))
                and bool(((refs.q_d >= lo) & (refs.q_d <= hi)).all())
                and bool(((q0 >= lo) & (q0 <= hi)).all()))  # fmt: skip
    if not feasible:
        if strict:
            raise ValueError(
                f"scenario alpha_deg={sc.alpha_deg}, x_imp={sc.x_imp} is not feasible: its "
                "reference trajectory leaves the 7-joint Panda's workspace or joint limits")
        return _nan_log(t, refs, pl, prm)
    z = None
    if cfg.sensor_noise:
        stds = np.array([sc.noise_q, sc.noise_qd, sc.noise_q, sc.noise_tau])
        if noise is not None:
            z = np.asarray(noise, float)
            if z.shape != (N, 4, 7):
                raise ValueError(f"noise has shape {z.shape}; allowed: {(N, 4, 7)}")
            z = z * stds[None, :, None]
        elif stds.any():
            z = np.random.default_rng(int(sc.seed)).standard_normal((N, 4, 7))
            z = z * stds[None, :, None]
    return _run(robot, base, sc, cfg, prm, pl, refs, t, q0, z)


def _plant_params(sc: Scenario3D, prm: Params3D, point: np.ndarray) -> PlantParams3D:
    """The true plant: ``world``'s B, K (times K_scale), D; the surface through ``point`` raised
    by surface_dz + z_offset, normal of (beta, gamma); k_c / 2 per corner times
    k_contact_scale."""
    w, c = prm.world, prm.contact
    surf = point + np.array([0.0, 0.0, c["surface_dz"] + sc.z_offset])
    return PlantParams3D(
        B=np.asarray(w["B"], float), K=np.asarray(w["K"], float) * sc.K_scale,
        D=np.asarray(w["D"], float), surf=surf,
        normal=surface_normal(sc.beta_deg * _DEG, sc.gamma_deg * _DEG),
        k_c=K_C_PER_CORNER * c["k_c"] * sc.k_contact_scale, c_hc=c["c_hc"],
        delta0=c["delta0"], mu=c["mu"], v_stick=c["v_stick"],
    )  # fmt: skip


def _run(robot: RobotModel, true_robot: RobotModel, sc: Scenario3D, cfg: SimConfig3D,
         prm: Params3D, pl: Plan3D, refs: References3D, t: np.ndarray, q0: np.ndarray,
         z: np.ndarray | None) -> Log:
    """The 1 kHz loop (the module docstring's steps 1-9). ``robot``: the believed arm;
    ``true_robot``: the plant's kinematics and inertias (its B, K, D come from ``prm.world``)."""
    N, n = t.shape[0], robot.n
    ctl, task = prm.control, prm.task
    point = np.array([task["x_origin"] + sc.x_imp, pl.p_imp[1], task["z_imp"]])
    p = _plant_params(sc, prm, point)
    K = p.K
    x = (q0.copy(), np.zeros(n), q0 + gravity(true_robot, q0) / K, np.zeros(n))
    obs = MomentumObserver(robot, prm.monitor["K_O"], method="trapezoid")
    r_b = float(prm.monitor["r_b"])
    B_theta = robot.B / (1.0 + ctl["k_T"])
    k_T, k_S = ctl["k_T"], ctl["k_S"]
    half = plate_half_size(robot)
    tau_max = np.asarray(prm.world["tau_max"], float)
    rate = np.asarray(prm.world["dtau_max"], float) * cfg.dt
    tau_last = gravity(robot, q0)  # the command that held the arm at rest at q0
    h, subs = cfg.plant_dt, cfg.substeps
    t_int, t_int_min = ctl["t_interim"], ctl["t_interim_min"]
    rho_flat, f_flat, t_anchor = ctl["rho_flat"], ctl["f_flat"], ctl["t_anchor"]

    out = {k: np.full((N, n), np.nan)
           for k in ("q", "qd", "theta", "tau_J", "dtau_J", "r", "tau_cmd")}
    sat_log = np.zeros((N, n), bool)
    F_log = np.full((N, 4), np.nan)
    detected = np.zeros(N, bool)
    phase_log = np.zeros(N, np.int32)
    phase = Phase.ANTE
    t_first = t_post = math.inf
    shift = np.zeros(3)  # re-anchoring of the post reference's position
    r_prev = np.zeros(n)
    dr_prev = np.zeros(n)
    t_prev = 0.0
    qd_max = 0.0
    blown = False
    for k, tk in enumerate(t.tolist()):
        q, qd, th, thd = x
        impact = False
        try:
            # 1. sensors: tau_J = K (theta - q), dtau_J = K (thd - qd) (noise-free)
            tau_J = K * (th - q)
            dtau_J = K * (thd - qd)
            if z is None:
                q_m, qd_m, th_m = q, qd, th
            else:
                q_m, qd_m, th_m = q + z[k, 0], qd + z[k, 1], th + z[k, 2]
                tau_J = tau_J + z[k, 3]
            # 2. the nominal model at the measured state
            terms = model_terms(robot, q_m, qd_m)
            # 3. observer eq. (6)-(7) and detector eq. (8)-(9)
            r = np.array(obs.update(tk, q_m.tolist(), qd_m.tolist(), tau_J.tolist(),
                                    dtau_J.tolist(), check=False))
            if k > 0:
                dr = (r - r_prev) / (tk - t_prev)
                impact = bool(np.any((np.abs(dr) >= r_b) & (np.abs(dr_prev) < r_b)))
            else:
                dr = np.zeros(n)
            r_prev, dr_prev, t_prev = r, dr, tk
            # 4. the contact wrench from J^T (f; m) = r
            f_n, m_ext = contact_wrench(terms, r)
            # 5. the mode
            if phase == Phase.ANTE and impact:
                phase, t_first = Phase.INTERIM, tk
            to_post = False
            if phase == Phase.INTERIM:
                since = tk - t_first
                flat = lies_flat(f_n, m_ext, terms.R, half, rho_flat, f_flat)
                if (flat and since >= t_int_min - 1e-9) or since >= t_int - 1e-9:
                    phase, t_post, to_post = Phase.POST, tk, True
            # 6. re-anchoring: s = p - p_p entering POST and during its first t_anchor
            xp = refs.post_x[k].copy()
            if to_post or (phase == Phase.POST and tk - t_post < t_anchor - 1e-9):
                shift = terms.p - xp[:3]
            xp[:3] = xp[:3] + shift
            # 7. the command
            ante = (refs.ante_x[k], refs.ante_v[k], refs.ante_a[k])
            post = (xp, refs.post_v[k], refs.post_a[k])
            if phase == Phase.ANTE:
                posture = (refs.q_a[k], refs.qd_a[k])
            else:
                posture = (refs.q_d[k], refs.qd_d[k])
            tau_cmd = impedance(ctl, terms, phase, ante, post,
                                so3_exp(refs.ante_x[k, 3:]) @ pl.R_imp,
                                so3_exp(xp[3:]) @ pl.R_imp, (f_n, m_ext), B_theta, half,
                                posture, q_m, qd_m)
            # 8. the arm's limits (a rate step of dtau_max dt, then +-tau_max), torque loop
            dtc = tau_cmd - tau_last
            lim = np.where(dtc > rate, tau_last + rate,
                           np.where(dtc < -rate, tau_last - rate, tau_cmd))
            lim = np.where(lim > tau_max, tau_max, np.where(lim < -tau_max, -tau_max, lim))
            sat = lim != tau_cmd
            if cfg.arm_limits:
                tau_cmd = lim
            tau_last = tau_cmd
            tau_act = tau_cmd + k_T * (tau_cmd - tau_J) - k_S * dtau_J
            # 9. corner forces at t_k, then the plant from t_k to t_{k+1}
            F_log[k] = contact(true_robot, p, q, qd)[0]
            qd_max = max(qd_max, float(np.max(np.abs(qd))))
            for _ in range(subs):
                x = step(true_robot, p, x, tau_act, h)
        except (ValueError, OverflowError, ZeroDivisionError, np.linalg.LinAlgError):
            blown = True  # the state left the floats: the rest of the log stays NaN
        if not blown:
            out["q"][k], out["qd"][k], out["theta"][k] = q_m, qd_m, th_m
            out["tau_J"][k], out["dtau_J"][k], out["r"][k] = tau_J, dtau_J, r
            out["tau_cmd"][k], sat_log[k] = tau_cmd, sat
        detected[k] = impact
        phase_log[k] = phase
        if blown:
            break
    diverged = (blown or not np.isfinite(out["q"]).all() or not np.isfinite(out["r"]).all()
                or not qd_max <= DIVERGED_QD)  # fmt: skip
    return Log(
        t=t, q=out["q"], qd=out["qd"], theta=out["theta"], tau_J=out["tau_J"],
        dtau_J=out["dtau_J"], r=out["r"], q_d=refs.q_d, qd_d=refs.qd_d, contact_force=F_log,
        tau_cmd=out["tau_cmd"], saturated=sat_log, detected=detected,
        post=phase_log != Phase.ANTE, phase=phase_log, t_d=float(task["t_d"]),
        q_d_impact=pl.q_imp, r_b=np.full(n, r_b),
        status=STATUS_DIVERGED if diverged else STATUS_OK, plan=pl,
    )  # fmt: skip
