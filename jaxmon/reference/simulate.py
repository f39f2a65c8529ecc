"""The closed loop of one scenario (Sec. III-A, IV-A) in plain NumPy / Python, sample by sample.

An independent second implementation of ``jaxmon._src.plant.simulate`` (nothing here imports
jaxmon's JAX code): a robot-style loop of 1 kHz control / monitor steps, each followed by
``substeps`` fine plant steps with the motor torque held. At step k, t_k = k dt (k = 0 ..
n_steps - 1):

1. sensors of the true plant: q, qd, theta, tau_J = K (theta - q), plus noise (below);
   dtau_J = K (thd - qd) noise-free;
2. momentum observer eq. (6)-(7) on the sensors (nominal model, trapezoidal / Tustin rule,
   :class:`jaxmon.reference.MomentumObserver`) -> r_k; detector eq. (8)-(9) with r_b;
3. phase (:class:`Phase`), reference spreading with an interim mode: ANTE until the first
   detected impact, which sets t_first = t_k and the mode INTERIM; in the same step, INTERIM
   becomes POST when the plate lies flat and t_k - t_first >= t_interim_min, or when
   t_k - t_first >= t_interim (both with a 1e-9 s tolerance). "Lies flat" is the contact-state
   estimate from the observer's wrench: the task wrench F with J^T F = r_k (J the task Jacobian
   of (x, z, phi) at the measured q) gives the normal force f_n = -sin(phi) F_x + cos(phi) F_z
   and the moment m = F_phi; flat: f_n > f_flat and |m| < rho_flat * l * f_n, l the plate's
   half-length (half the x-distance of its end corners in the last link's frame). The log's
   ``post`` is phase != ANTE;
4. control in the (updated) mode of step k at the measured (q, qd), x = (x, z, phi) = FK(q),
   xd = J qd, t = (cos phi, sin phi), n = (-sin phi, cos phi), references (x_a, v_a, a_a)
   ante-impact and (x_p, v_p, a_p) post-impact at t_k:

   ANTE:     F = K_x (x_a - x) + D_x (v_a - xd);
   INTERIM:  F_xz = g t (t . [K_x (x_p - x) + D_x (v_p - xd)]_xz)
                    + n (n . [K_x (x_a - x) + D_int (v_a - xd)]_xz),  g = interim_tangential,
             F_phi = k_m m - D_phi_free phid;
   POST:     F_xz = t (t . [K_x (x_p + s - x) + D_t_post (v_p - xd)]_xz)
                    + n (-f_press - D_x[1] n . xd_xz),
             F_phi = k_m_post dz(m, rho_post (L/2) max(f_n, 0)) - D_phi_post phid,
             dz(m, w) = 0 for |m| <= w, m - w sign(m) beyond (the moment fed back only while a
             corner unloads),

   where s = (x - x_p)_xz at the step that entered POST and at every step of the mode's first
   t_anchor s, then held (0 before: the post-impact reference is re-anchored on the measured
   pose during the landing's transient);

   (the law of ``jaxmon._src.plant.control.impedance``: in both contact modes the post-impact
   reference tangentially to the plate, in INTERIM scaled by g (0 by default: free); in INTERIM the
   ante-impact one along its normal);

   tau_cmd = J^T F + M_r J^-1 (a_ref - Jdot qd) + C qd + g with M_r = M + B / (1 + k_T) and
   a_ref = a_a in ANTE, a_p otherwise (INTERIM and POST); joint torque control
   tau_act = tau_cmd + k_T (tau_cmd - tau_J) - k_S dtau_J (measured tau_J, dtau_J);
5. the contact forces at the true state of t_k are logged; then ``substeps`` semi-implicit
   Euler steps of eq. (1) with Hunt-Crossley contact (:mod:`jaxmon.reference.plant`) from t_k
   to t_{k+1}.

The plant starts at rest at q0 = IK(P0) with the springs pre-loaded by gravity,
theta0 = q0 + g(q0) / K (true K). Plan and references: :mod:`jaxmon.reference.trajectory`.
The defaults are read from ``models/closed_loop.toml`` (the same data file as the JAX side).

Noise: NumPy cannot reproduce JAX's PRNG. ``simulate(..., noise=z)`` takes standard-normal draws
z of shape [T, 4, n] (rows: q, qd, theta, tau_J) and adds z * (noise_q, noise_qd, noise_q,
noise_tau); pass ``jax.random.normal(jax.random.PRNGKey(seed), (T, 4, n))`` to reproduce a
JAX run. Without ``noise`` the draws come from ``numpy.random.default_rng(seed)``, so noisy runs
of the two implementations agree only when given the same draws.

Status: 0 ok, 1 diverged (a non-finite sample, or a true joint speed above 50 rad/s),
2 invalid (alpha outside (0, 180), an unreachable or out-of-limits reference, a NaN ...).
By default an invalid scenario raises ``ValueError`` naming the field; with ``strict=False`` it
is not simulated and its log is NaN with status 2.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from jaxmon.models import path as _model_path
from jaxmon.models import read_toml as _read_model_toml
from jaxmon.reference.monitor import MonitorResult
from jaxmon.reference.monitor import run_monitor as _run_monitor
from jaxmon.reference.observer import MomentumObserver
from jaxmon.reference.plant import (
    PlanarChain,
    PlantParams,
    contact_forces,
    integrate,
    planar_chain,
    planar_dynamics,
    planar_ik,
    solve,
    task_state,
)
from jaxmon.reference.robot import load_robot
from jaxmon.reference.trajectory import Plan, plan, references
from jaxmon.reference.tuning import as_tuning, load_tuning

__all__ = [
    "STATUS_DIVERGED",
    "STATUS_INVALID",
    "STATUS_NAMES",
    "STATUS_OK",
    "Log",
    "Phase",
    "Scenario",
    "SimConfig",
    "classify",
    "read_leaf",
    "simulate",
]

CONFIG_FILE = _model_path("closed_loop.toml")
STATUS_OK, STATUS_DIVERGED, STATUS_INVALID = 0, 1, 2
STATUS_NAMES = ("ok", "diverged", "invalid")
#: true joint speed above which a run counts as diverged [rad/s]
DIVERGED_QD = 50.0


# ------------------------------------------------------------------------------------------
# Scenario and config
# ------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Scenario:
    """One impact scenario (the fields of ``jaxmon.Scenario``).

    Attributes:
        alpha_deg: approach angle at impact [deg], in (0, 180) (90 = straight down).
        x_imp: desired impact location [m] from ``SimConfig.x_origin``.
        beta_deg: true surface inclination [deg] (the planner assumes 0), in (-60, 60).
        seed: integer >= 0, the noise draws' seed.
        noise_q, noise_qd, noise_tau: sensor noise standard deviations (rad, rad/s, Nm), >= 0.
        z_offset: true surface height minus the planned one [m].
        K_scale, k_contact_scale: true / nominal joint and contact stiffness, > 0.
        gamma_deg: true surface roll out of the approach plane [deg]: 0 (this planar loop).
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


#: the [control] constants of the interim / post modes (floats)
_MODE_CONSTANTS = (
    "t_interim",
    "t_interim_min",
    "D_phi_free",
    "D_int",
    "k_m",
    "k_m_post",
    "rho_post",
    "D_phi_post",
    "D_t_post",
    "t_anchor",
    "interim_tangential",
    "rho_flat",
    "f_flat",
)


def _read_defaults() -> dict:
    d = _read_model_toml("closed_loop.toml")
    t, c, k, m, z = d["task"], d["control"], d["contact"], d["monitor"], d["noise"]
    return {
        "robot": "panda_planar",
        **{f: float(t[f]) for f in ("x_origin", "z_imp", "speed", "t_d", "t_f", "duration")},
        "approach": float(t["approach"]),
        "post_slide": float(t["post_slide"]),
        "dt": float(d["timing"]["dt"]),
        "substeps": int(d["timing"]["substeps"]),
        "K_x": tuple(float(v) for v in c["K_x"]),
        "D_x": tuple(float(v) for v in c["D_x"]),
        "f_press": float(c["f_press"]),
        **{f: float(c[f]) for f in _MODE_CONSTANTS},
        "k_T": float(c["k_T"]),
        "k_S": float(c["k_S"]),
        "k_c": float(k["k_c"]),
        "c_hc": float(k["c_hc"]),
        "delta0": float(k["delta0"]),
        "mu": float(k["mu"]),
        "v_stick": float(k["v_stick"]),
        "K_O": float(m["K_O"]),
        "r_b": float(m["r_b"]),
        "noise_q": float(z["q"]),
        "noise_qd": float(z["qd"]),
        "noise_tau": float(z["tau_J"]),
    }


_D = _read_defaults()


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Settings of the closed loop (the fields of ``jaxmon.SimConfig``).

    Attributes: see ``models/closed_loop.toml``, where each default is documented.
    """

    robot: str = _D["robot"]
    x_origin: float = _D["x_origin"]
    z_imp: float = _D["z_imp"]
    speed: float = _D["speed"]
    t_d: float = _D["t_d"]
    t_f: float = _D["t_f"]
    duration: float = _D["duration"]
    approach: float = _D["approach"]
    post_slide: float = _D["post_slide"]
    dt: float = _D["dt"]
    substeps: int = _D["substeps"]
    K_x: tuple = _D["K_x"]
    D_x: tuple = _D["D_x"]
    f_press: float = _D["f_press"]
    t_interim: float = _D["t_interim"]
    t_interim_min: float = _D["t_interim_min"]
    D_phi_free: float = _D["D_phi_free"]
    D_int: float = _D["D_int"]
    k_m: float = _D["k_m"]
    k_m_post: float = _D["k_m_post"]
    rho_post: float = _D["rho_post"]
    D_phi_post: float = _D["D_phi_post"]
    D_t_post: float = _D["D_t_post"]
    t_anchor: float = _D["t_anchor"]
    interim_tangential: float = _D["interim_tangential"]
    rho_flat: float = _D["rho_flat"]
    f_flat: float = _D["f_flat"]
    k_T: float = _D["k_T"]
    k_S: float = _D["k_S"]
    k_c: float = _D["k_c"]
    c_hc: float = _D["c_hc"]
    delta0: float = _D["delta0"]
    mu: float = _D["mu"]
    v_stick: float = _D["v_stick"]
    K_O: float = _D["K_O"]
    r_b: float = _D["r_b"]
    noise_q: float = _D["noise_q"]
    noise_qd: float = _D["noise_qd"]
    noise_tau: float = _D["noise_tau"]
    #: False: no sensor noise at all, whatever the scenario's noise levels (as jaxmon's)
    sensor_noise: bool = True
    #: True: the arm's torque and torque-rate limits act on the command (as jaxmon's)
    arm_limits: bool = True
    #: accepted for jaxmon.SimConfig's sake and ignored: the reference computes in float64
    dtype: str = "float64"

    def __post_init__(self) -> None:
        if self.robot != "panda_planar":
            raise ValueError(
                f"SimConfig.robot = {self.robot!r}; the closed loop supports 'panda_planar'"
            )
        if int(self.substeps) != self.substeps or self.substeps < 1 or not self.dt > 0:
            raise ValueError("SimConfig: need dt > 0 and an integer substeps >= 1")
        if not 0 < self.t_d < self.t_f:
            raise ValueError(f"SimConfig: need 0 < t_d ({self.t_d}) < t_f ({self.t_f})")
        if len(self.K_x) != 3 or len(self.D_x) != 3:
            raise ValueError("SimConfig: K_x and D_x need 3 entries (x, z, phi)")

    @property
    def plant_dt(self) -> float:
        """The fine integration step."""
        return self.dt / self.substeps

    @property
    def n_steps(self) -> int:
        """Number of 1 kHz samples in the log."""
        return round(self.duration / self.dt) + 1

    def replace(self, **changes: Any) -> SimConfig:
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)


def _fields_of(obj: Any, cls: type, what: str) -> dict:
    """The dataclass fields of ``cls`` read from a mapping or by attribute (duck typing)."""
    names = [f.name for f in dataclasses.fields(cls)]
    if isinstance(obj, Mapping):
        unknown = set(obj) - set(names)
        if unknown:
            raise ValueError(f"{what}: unknown field(s) {sorted(unknown)}; allowed: {names}")
        return dict(obj)
    return {nm: getattr(obj, nm) for nm in names if hasattr(obj, nm)}


def as_config(config: Any = None) -> SimConfig:
    """A :class:`SimConfig` from None (the TOML defaults), itself, a mapping or any object with
    the same attribute names (e.g. ``jaxmon.SimConfig``; ``dtype`` is ignored: float64)."""
    if config is None:
        return SimConfig()
    if isinstance(config, SimConfig):
        return config
    kw = _fields_of(config, SimConfig, "config")
    for nm in ("K_x", "D_x"):
        if nm in kw:
            kw[nm] = tuple(float(v) for v in np.asarray(kw[nm], float).ravel())
    if "substeps" in kw:
        kw["substeps"] = int(kw["substeps"])
    for nm in ("sensor_noise", "arm_limits"):
        if nm in kw:
            kw[nm] = bool(kw[nm])
    for f in dataclasses.fields(SimConfig):
        if f.name in kw and f.name not in (
            "robot",
            "K_x",
            "D_x",
            "substeps",
            "sensor_noise",
            "arm_limits",
            "dtype",
        ):
            kw[f.name] = float(kw[f.name])
    return SimConfig(**kw)


#: SimConfig fields set from a jm.Params-like tree: field -> dotted leaf path
_PARAM_FIELDS = {
    **{f: f"task.{f}" for f in ("x_origin", "z_imp", "speed", "t_d", "t_f", "approach",
                                "post_slide")},
    **{f: f"control.{f}" for f in ("K_x", "D_x", "f_press", "k_T", "k_S", *_MODE_CONSTANTS)},
    "k_c": "world.k_c", "c_hc": "world.c_hc", "delta0": "world.delta0", "mu": "world.mu",
    "v_stick": "world.v_stick",
    "K_O": "monitor.K_O", "r_b": "monitor.r_b",
    "noise_q": "noise.q", "noise_qd": "noise.qd", "noise_tau": "noise.tau_J",
}  # fmt: skip
_BODY_FIELDS = ("B", "K", "D", "plate_mass", "plate_inertia", "tau_max", "dtau_max")


def _toml_limits(robot: Any) -> tuple[tuple, tuple]:
    """The arm's joint torque [Nm] and torque-rate [Nm/s] limits of ``robot``'s joints, read
    from models/panda_flexible.toml (``tau_max``, ``dtau_max``)."""
    joints = _read_model_toml("panda_flexible.toml")["joints"]
    return (tuple(float(joints[j]["tau_max"]) for j in robot.joint_names),
            tuple(float(joints[j]["dtau_max"]) for j in robot.joint_names))


def read_leaf(tree: Any, path: str) -> Any:
    """The leaf at dotted ``path`` of a params tree (mappings or attributes: a ``jm.Params``
    or its dict form); ValueError naming a missing path."""
    obj = tree
    for part in path.split("."):
        if isinstance(obj, Mapping):
            if part not in obj:
                raise ValueError(f"params: missing {path!r}")
            obj = obj[part]
        elif hasattr(obj, part):
            obj = getattr(obj, part)
        else:
            raise ValueError(f"params: missing {path!r}")
    return obj


@dataclasses.dataclass(frozen=True)
class Body:
    """An arm's joint model and plate, plain numbers (the fields of ``jm.Params``'s bodies)."""

    B: tuple
    K: tuple
    D: tuple
    plate_mass: float
    plate_inertia: float
    tau_max: tuple
    dtau_max: tuple


@dataclasses.dataclass(frozen=True)
class ModelParams:
    """What a ``jm.Params`` tree says, read as plain numbers.

    Attributes:
        config: the :class:`SimConfig` with the params' task, control, contact, monitor and
            noise numbers.
        believed, world: the robot's nominal arm (planner, controller, observer) and the true
            one (the plant).
        surface_dz: true surface height minus the planned one [m].
    """

    config: SimConfig
    believed: Body
    world: Body
    surface_dz: float


def as_params(params: Any, config: Any = None) -> ModelParams:
    """Read a ``jaxmon.Params`` (or any tree with its attribute / key names, e.g. nested dicts)
    as plain numbers; None: the TOML defaults (``believed`` = ``world`` = the TOML's robot)."""
    cfg = as_config(config)
    if params is None:
        r = load_robot(cfg.robot, "flat")
        body = Body(tuple(r.B.tolist()), tuple(r.K.tolist()), tuple(r.D.tolist()), math.nan,
                    math.nan, *_toml_limits(r))
        return ModelParams(cfg, body, body, 0.0)
    kw = {}
    for f, path in _PARAM_FIELDS.items():
        v = np.asarray(read_leaf(params, path), float)
        kw[f] = tuple(float(x) for x in v.ravel()) if f in ("K_x", "D_x") else float(v)
    cfg = cfg.replace(**kw)

    def body(prefix: str) -> Body:
        v = {f: np.asarray(read_leaf(params, f"{prefix}.{f}"), float) for f in _BODY_FIELDS}
        return Body(*(tuple(v[f].ravel().tolist()) for f in ("B", "K", "D")),
                    float(v["plate_mass"]), float(v["plate_inertia"]),
                    *(tuple(v[f].ravel().tolist()) for f in ("tau_max", "dtau_max")))  # fmt: skip

    return ModelParams(cfg, body("believed"), body("world.robot"),
                       float(np.asarray(read_leaf(params, "world.surface_dz"), float)))


def _robot_of(name: str, body: Body):
    """The reference robot of ``body`` (its plate; B, K, D replaced)."""
    if math.isnan(body.plate_mass):
        r = load_robot(name, "flat")
    else:
        r = load_robot(name, "flat", plate_mass=body.plate_mass, plate_inertia=body.plate_inertia)
    if (tuple(r.B.tolist()), tuple(r.K.tolist()), tuple(r.D.tolist())) == (body.B, body.K, body.D):
        return r
    return dataclasses.replace(r, B=np.array(body.B), K=np.array(body.K), D=np.array(body.D),
                               _c={})  # fmt: skip


def _scalar(v: Any, name: str) -> float:
    a = np.asarray(v)
    if a.ndim != 0:
        raise ValueError(f"Scenario.{name} must be a scalar, got shape {a.shape}")
    try:
        return float(a)
    except (TypeError, ValueError):
        raise ValueError(f"Scenario.{name} = {v!r} is not a real number") from None


def as_scenario(scenario: Any) -> Scenario:
    """A :class:`Scenario` from itself, a mapping or any object with the same attribute names
    (e.g. ``jaxmon.Scenario``); values are read as float scalars (no range checks here)."""
    if isinstance(scenario, Scenario):
        return scenario
    kw = _fields_of(scenario, Scenario, "scenario")
    return Scenario(**{k: _scalar(v, k) for k, v in kw.items()})


def _field_problems(sc: Scenario) -> list[tuple[str, str]]:
    """(field, message) for every bad scenario value (the checks of ``jaxmon.Scenario``)."""
    out = []
    for f in dataclasses.fields(Scenario):
        v = _scalar(getattr(sc, f.name), f.name)
        if not math.isfinite(v):
            out.append((f.name, f"Scenario.{f.name} = {v} is not finite"))
    if out:
        return out
    if not 0.0 < sc.alpha_deg < 180.0:
        out.append(
            ("alpha_deg", f"Scenario.alpha_deg = {sc.alpha_deg}; allowed: 0 < alpha_deg < 180")
        )
    if not -60.0 < sc.beta_deg < 60.0:
        out.append(("beta_deg", f"Scenario.beta_deg = {sc.beta_deg}; allowed: -60 < beta_deg < 60"))
    if sc.gamma_deg != 0.0:
        out.append(("gamma_deg", f"Scenario.gamma_deg = {sc.gamma_deg}; allowed: 0 (the planar "
                                 "loop's surface)"))
    for nm in ("noise_q", "noise_qd", "noise_tau"):
        if getattr(sc, nm) < 0:
            out.append((nm, f"Scenario.{nm} = {getattr(sc, nm)}; allowed: >= 0"))
    for nm in ("K_scale", "k_contact_scale"):
        if not getattr(sc, nm) > 0:
            out.append((nm, f"Scenario.{nm} = {getattr(sc, nm)}; allowed: > 0"))
    seed = float(sc.seed)
    if seed < 0 or seed != int(seed):
        out.append(("seed", f"Scenario.seed = {sc.seed}; allowed: an integer >= 0"))
    return out


# ------------------------------------------------------------------------------------------
# The log
# ------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Log:
    """A simulated scenario at the 1 kHz rate (the fields of ``jaxmon.Log``; NumPy arrays).

    Attributes:
        t: [T] sample times.
        q, qd, theta, tau_J, dtau_J: [T, n] sensor samples (noisy when the scenario asks).
        r: [T, n] momentum observer residual (eq. 6).
        q_d, qd_d: [T, n] post-impact joint reference (extended before t_d), eq. (14)'s qd_d.
        contact_force: [T, n_c] true corner normal forces at t_k.
        tau_cmd: [T, n] the joint torque command handed to the torque loop [Nm] (after the
            arm's limits with ``SimConfig.arm_limits``).
        saturated: [T, n] bool, the command was beyond the arm's torque or torque-rate limit.
        detected: [T] bool, the in-loop detector fired (eq. 9).
        post: [T] bool, the controller has left the ante-impact mode (interim or post).
        phase: [T] int, the controller mode (:class:`Phase`: 0 ante, 1 interim, 2 post).
        t_d: desired impact time; q_d_impact: [n] q_d(t_d); r_b: [n] detection threshold.
        status: 0 ok, 1 diverged, 2 invalid (see ``STATUS_NAMES``).
        plan: the reference-spreading :class:`~jaxmon.reference.trajectory.Plan` (qd_plus,
            impulses ...).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    theta: np.ndarray
    tau_J: np.ndarray
    dtau_J: np.ndarray
    r: np.ndarray
    q_d: np.ndarray
    qd_d: np.ndarray
    contact_force: np.ndarray
    tau_cmd: np.ndarray
    saturated: np.ndarray
    detected: np.ndarray
    post: np.ndarray
    phase: np.ndarray
    t_d: float
    q_d_impact: np.ndarray
    r_b: np.ndarray
    status: int
    plan: Plan


# ------------------------------------------------------------------------------------------
# The closed loop
# ------------------------------------------------------------------------------------------


def _plant_params(robot, sc: Scenario, cfg: SimConfig, surface_dz: float = 0.0) -> PlantParams:
    """The true plant: ``robot`` is the WORLD's robot (its B, K, D)."""
    beta = sc.beta_deg * (math.pi / 180.0)
    return PlantParams(
        B=tuple(float(b) for b in robot.B),
        K=tuple(float(k) * sc.K_scale for k in robot.K),
        D=tuple(float(d) for d in robot.D),
        surf=(cfg.x_origin + sc.x_imp, cfg.z_imp + surface_dz + sc.z_offset),
        normal=(-math.sin(beta), math.cos(beta)),
        k_c=cfg.k_c * sc.k_contact_scale,
        c_hc=cfg.c_hc,
        delta0=cfg.delta0,
        mu=cfg.mu,
        v_stick=cfg.v_stick,
    )


def _feasible(ch: PlanarChain, pl: Plan, refs, q0: np.ndarray) -> bool:
    """The references exist and stay inside the joint limits (``jaxmon._src.plant.simulate``'s
    test)."""
    lo, hi = np.array(ch.lower), np.array(ch.upper)
    finite = all(np.isfinite(x).all() for x in (refs.q_d, refs.qd_d, pl.qd_plus))
    inside = bool(((refs.q_d >= lo) & (refs.q_d <= hi)).all() and ((q0 >= lo) & (q0 <= hi)).all())
    return finite and inside


def _noise(sc: Scenario, shape: tuple, noise: Any) -> np.ndarray | None:
    stds = np.array([sc.noise_q, sc.noise_qd, sc.noise_q, sc.noise_tau])
    if noise is None:
        if not stds.any():
            return None
        z = np.random.default_rng(int(sc.seed)).standard_normal(shape)
    else:
        z = np.asarray(noise, dtype=float)
        if z.shape != shape:
            raise ValueError(f"noise has shape {z.shape}; allowed: {shape} = [T, 4, n]")
        if not np.isfinite(z).all():
            raise ValueError("noise has non-finite entries; allowed: finite draws only")
    return z * stds[None, :, None]


def _empty_log(t, n, n_c, cfg, pl, refs, status) -> Log:
    T = t.shape[0]
    nan = np.full((T, n), np.nan)
    return Log(
        t=t, q=nan, qd=nan.copy(), theta=nan.copy(), tau_J=nan.copy(), dtau_J=nan.copy(),
        r=nan.copy(), q_d=refs.q_d, qd_d=refs.qd_d, contact_force=np.full((T, n_c), np.nan),
        tau_cmd=nan.copy(), saturated=np.zeros((T, n), bool), detected=np.zeros(T, bool),
        post=np.zeros(T, bool), phase=np.zeros(T, np.int32),
        t_d=float(cfg.t_d),
        q_d_impact=pl.q_imp, r_b=np.full(n, cfg.r_b), status=status, plan=pl,
    )  # fmt: skip


def simulate(
    scenario: Any = None, config: Any = None, params: Any = None, *, noise: Any = None,
    strict: bool = True,
) -> Log:
    """Simulate one scenario's closed loop sample by sample; returns its 1 kHz :class:`Log`.

    Args:
        scenario: a :class:`Scenario`, a mapping, or any object with its attribute names
            (e.g. ``jaxmon.Scenario``); None: the defaults.
        config: a :class:`SimConfig`, a mapping, any object with its attribute names (e.g.
            ``jaxmon.SimConfig``), or None (``models/closed_loop.toml``).
        params: a ``jaxmon.Params`` (or a tree with its names) read as plain numbers
            (:func:`as_params`): its task, control, contact, monitor and noise numbers replace
            the config's; ``believed`` is the arm of the planner, controller and observer,
            ``world.robot`` the plant's. None: the config's numbers, the TOML's arm for both.
        noise: optional standard-normal draws [T, 4, n] (q, qd, theta, tau_J rows), scaled by
            the scenario's noise levels; default: ``numpy.random.default_rng(seed)`` draws when
            a noise level is > 0.
        strict: raise ``ValueError`` for an invalid scenario (default); if False, return a NaN
            log with status 2 (invalid) instead.

    Raises:
        ValueError: a bad scenario value, naming the field (alpha outside (0, 180), a
            non-finite value, an x_imp whose references leave the workspace or joint limits
            ...), when ``strict``; a bad config or noise array always.
    """
    sc = as_scenario(Scenario() if scenario is None else scenario)
    mp = as_params(params, config)
    cfg = mp.config
    robot = _robot_of(cfg.robot, mp.believed)  # the nominal model: plan, control, observer
    true_robot = _robot_of(cfg.robot, mp.world)  # the plant
    ch = planar_chain(robot)
    n, n_c = robot.n, len(ch.corners)
    N = cfg.n_steps
    t = np.arange(N, dtype=float) * cfg.dt
    problems = _field_problems(sc)
    if problems:
        if strict:
            raise ValueError(problems[0][1])
        sc_ok = Scenario()  # any feasible plan, only for the shapes of the NaN log
        pl = plan(robot, ch, sc_ok.alpha_deg, sc_ok.x_imp, cfg)
        refs = references(ch, pl, t, cfg)
        nanp = dataclasses.replace(
            pl,
            **{f.name: np.full_like(getattr(pl, f.name), np.nan) for f in dataclasses.fields(pl)},
        )
        nanr = dataclasses.replace(
            refs, q_d=np.full_like(refs.q_d, np.nan), qd_d=np.full_like(refs.qd_d, np.nan)
        )
        return _empty_log(t, n, n_c, cfg, nanp, nanr, STATUS_INVALID)
    pl = plan(robot, ch, sc.alpha_deg, sc.x_imp, cfg)
    refs = references(ch, pl, t, cfg)
    q0 = np.array(planar_ik(ch, pl.P0))
    if not _feasible(ch, pl, refs, q0):
        if strict:
            raise ValueError(
                f"Scenario.x_imp = {sc.x_imp} (with alpha_deg = {sc.alpha_deg}) is not feasible: "
                "its reference trajectory leaves the planar Panda's workspace or joint limits "
                "(x_imp allowed roughly 0.15 .. 0.45 m)"
            )
        return _empty_log(t, n, n_c, cfg, pl, refs, STATUS_INVALID)
    z = _noise(sc, (N, 4, n), noise) if cfg.sensor_noise else None
    return _run(robot, ch, sc, cfg, pl, refs, t, q0, z, true_robot, mp.surface_dz,
                (mp.world.tau_max, mp.world.dtau_max))


class Phase(enum.IntEnum):
    """Controller mode (reference spreading; the values of ``jaxmon._src.plant.control.Phase``)."""

    ANTE = 0
    INTERIM = 1
    POST = 2


def plate_half_length(ch: PlanarChain) -> float:
    """Half the plate's length: half the x-distance of its first and last contact corner in
    the last link's frame."""
    return 0.5 * abs(ch.corners[-1][0] - ch.corners[0][0])


def _contact_wrench(J: list, phi: float, r: list) -> tuple[float, float]:
    """(normal force, moment) on the plate from the observer residual r ~ tau_ext.

    The task wrench F = (F_x, F_z, F_phi) with J^T F = r; f_n = -sin(phi) F_x + cos(phi) F_z
    along the plate's normal (positive: the surface pushes the plate away), m = F_phi about the
    plate centre.
    """
    n = len(r)
    JT = [[J[a][j] for a in range(3)] for j in range(n)]
    F = solve(JT, list(r))
    return -math.sin(phi) * F[0] + math.cos(phi) * F[1], F[2]


def _run(robot, ch, sc, cfg, pl, refs, t, q0, z, true_robot=None, surface_dz=0.0,
         limits=None) -> Log:
    """The 1 kHz loop (see the module docstring for the order inside one step). ``robot`` /
    ``ch``: the believed arm (control, observer); ``true_robot``: the plant's (default: the
    same)."""
    n, n_c = robot.n, len(ch.corners)
    N = t.shape[0]
    rn = range(n)
    true_robot = robot if true_robot is None else true_robot
    ch_true = planar_chain(true_robot)
    p = _plant_params(true_robot, sc, cfg, surface_dz)
    K = p.K
    g0 = planar_dynamics(ch_true, q0, [0.0] * n)[1]
    tau_max, dtau_max = _toml_limits(true_robot) if limits is None else limits
    rate_step = [float(d) * cfg.dt for d in dtau_max]  # libfranka's limitRate per command
    # the previous command: at rest at q0 it held the arm, the believed gravity torque
    tau_last = list(planar_dynamics(ch, q0, [0.0] * n)[1])
    x = (q0.tolist(), [0.0] * n, [q0[i] + g0[i] / K[i] for i in rn], [0.0] * n)
    obs = MomentumObserver(robot, cfg.K_O, method="trapezoid")
    r_b = [float(cfg.r_b)] * n
    K_x, D_x = cfg.K_x, cfg.D_x
    k_T, f_press, h, subs = cfg.k_T, cfg.f_press, cfg.plant_dt, cfg.substeps
    k_S = cfg.k_S
    B_theta = [float(robot.B[i]) / (1.0 + k_T) for i in rn]  # motors as the torque loop shows them
    D_int, D_phi_free, k_m, k_m_post = cfg.D_int, cfg.D_phi_free, cfg.k_m, cfg.k_m_post
    D_t_post, t_anchor, g_int = cfg.D_t_post, cfg.t_anchor, cfg.interim_tangential
    rho_post, D_phi_post = cfg.rho_post, cfg.D_phi_post
    t_int, t_int_min, rho_flat, f_flat = cfg.t_interim, cfg.t_interim_min, cfg.rho_flat, cfg.f_flat
    half_length = plate_half_length(ch)
    ante = [
        (a.tolist(), b.tolist(), c.tolist())
        for a, b, c in zip(refs.ante_x, refs.ante_v, refs.ante_a)
    ]
    post_r = [
        (a.tolist(), b.tolist(), c.tolist())
        for a, b, c in zip(refs.post_x, refs.post_v, refs.post_a)
    ]
    zl = None if z is None else z.tolist()

    out = {k: np.full((N, n), np.nan)
           for k in ("q", "qd", "theta", "tau_J", "dtau_J", "r", "tau_cmd")}
    sat_log = np.zeros((N, n), bool)
    F_log = np.full((N, n_c), np.nan)
    detected = np.zeros(N, bool)
    post_log = np.zeros(N, bool)
    phase_log = np.zeros(N, np.int32)
    phase = Phase.ANTE
    t_first = math.inf  # time of the first detected impact
    t_post = math.inf  # time the controller entered POST
    # re-anchoring of the post-impact reference's (x, z), set in POST's first t_anchor
    shift = [0.0, 0.0]
    r_prev = [0.0] * n
    dr_prev = [0.0] * n
    t_prev = 0.0
    qd_max = 0.0
    blown = False
    for k, tk in enumerate(t.tolist()):
        q, qd, th, thd = x
        q_m = qd_m = th_m = tau_J = dtau_J = r = tau_cmd = [math.nan] * n
        sat = [False] * n
        impact = False
        try:
            # 1. sensors
            tau_J = [K[i] * (th[i] - q[i]) for i in rn]
            dtau_J = [K[i] * (thd[i] - qd[i]) for i in rn]
            if zl is None:
                q_m, qd_m, th_m = q, qd, th
            else:
                nz = zl[k]
                q_m = [a + b for a, b in zip(q, nz[0])]
                qd_m = [a + b for a, b in zip(qd, nz[1])]
                th_m = [a + b for a, b in zip(th, nz[2])]
                tau_J = [a + b for a, b in zip(tau_J, nz[3])]
            # 2. observer (nominal model) and detector, eq. (6)-(9)
            r = list(obs.update(tk, q_m, qd_m, tau_J, dtau_J, check=False))
            if k > 0:
                dt = tk - t_prev
                dr = [(r[i] - r_prev[i]) / dt for i in rn]
                impact = any(abs(dr[i]) >= r_b[i] and abs(dr_prev[i]) < r_b[i] for i in rn)
            else:
                dr = [0.0] * n
            r_prev, dr_prev, t_prev = r, dr, tk
            # 3. phase: ante -> interim at the first detected impact -> post once the plate
            #    lies flat (and t_interim_min has passed) or t_interim after the first impact
            X, Xd, J, Jdq = task_state(ch, q_m, qd_m)
            if phase == Phase.ANTE and impact:
                phase, t_first = Phase.INTERIM, tk
            if phase != Phase.ANTE:
                f_n, m_c = _contact_wrench(J, X[2], r)  # the estimated contact wrench
            if phase == Phase.INTERIM:
                since = tk - t_first
                flat = f_n > f_flat and abs(m_c) < rho_flat * half_length * f_n
                if (flat and since >= t_int_min - 1e-9) or since >= t_int - 1e-9:
                    phase, t_post = Phase.POST, tk
            if phase == Phase.POST and (tk == t_post or tk - t_post < t_anchor - 1e-9):
                # the post-impact reference moves onto the measured (x, z) entering POST, and
                # again at every step of its first t_anchor; then it is held there
                shift = [X[0] - post_r[k][0][0], X[1] - post_r[k][0][1]]
            # 4. control at the measured state
            M, hb = planar_dynamics(ch, q_m, qd_m)
            phi = X[2]
            if phase == Phase.ANTE:
                xa, va, a_ref = ante[k]
                F = [K_x[i] * (xa[i] - X[i]) + D_x[i] * (va[i] - Xd[i]) for i in range(3)]
            else:
                # INTERIM and POST: tangentially the post-impact reference, whose acceleration
                # is also the feedforward's
                xp, vp, a_ref = post_r[k]
                xp = [xp[0] + shift[0], xp[1] + shift[1], xp[2]]
                tx, tz = math.cos(phi), math.sin(phi)  # plate tangent t; normal n = (-tz, tx)
                D_t = D_x if phase == Phase.INTERIM else (D_t_post, D_t_post)
                ex, ez = (K_x[i] * (xp[i] - X[i]) + D_t[i] * (vp[i] - Xd[i]) for i in range(2))
                e_t = tx * ex + tz * ez
                if phase == Phase.INTERIM:
                    e_t = g_int * e_t  # the tangential impedance scaled (0: free)
                    # along the normal the ante-impact reference, velocity gain D_int
                    xa, va, _ = ante[k]
                    ax, az = (K_x[i] * (xa[i] - X[i]) + D_int * (va[i] - Xd[i]) for i in range(2))
                    f_nrm = -tz * ax + tx * az
                    F_phi = k_m * m_c - D_phi_free * Xd[2]
                else:
                    f_nrm = -f_press - D_x[1] * (-tz * Xd[0] + tx * Xd[1])
                    # the moment beyond the dead band: a corner unloading
                    w = rho_post * half_length * max(f_n, 0.0)
                    m_out = m_c - w if m_c > w else (m_c + w if m_c < -w else 0.0)
                    F_phi = k_m_post * m_out - D_phi_post * Xd[2]
                F = [tx * e_t - tz * f_nrm, tz * e_t + tx * f_nrm, F_phi]
            qdd_ref = solve(J, [a_ref[i] - Jdq[i] for i in range(3)])
            tau_cmd = [
                sum(J[a][j] * F[a] for a in range(3))
                + sum(M[j][m] * qdd_ref[m] for m in rn)
                + B_theta[j] * qdd_ref[j]
                + hb[j]
                for j in rn
            ]
            # the arm's limits: one rate step of dtau_max dt from the last command, then
            # +-tau_max (applied with cfg.arm_limits, else only marked)
            lim = []
            for i in rn:
                last, step, cap = tau_last[i], rate_step[i], float(tau_max[i])
                v = tau_cmd[i]
                if v - last > step:
                    v = last + step
                elif v - last < -step:
                    v = last - step
                v = min(max(v, -cap), cap)
                lim.append(v)
            sat = [a != b for a, b in zip(lim, tau_cmd)]
            if cfg.arm_limits:
                tau_cmd = lim
            tau_last = tau_cmd
            tau_act = [tau_cmd[i] + k_T * (tau_cmd[i] - tau_J[i]) - k_S * dtau_J[i] for i in rn]
            # 5. contact force at t_k, then the plant from t_k to t_{k+1}
            F_log[k] = contact_forces(ch_true, p, q, qd)
            qd_max = max(qd_max, max(abs(v) for v in qd))
            x = integrate(ch_true, p, x, tau_act, h, subs)
        except (ValueError, OverflowError, ZeroDivisionError):
            blown = True  # the state left the floats: the rest of the log stays NaN
        out["q"][k], out["qd"][k], out["theta"][k] = q_m, qd_m, th_m
        out["tau_J"][k], out["dtau_J"][k], out["r"][k] = tau_J, dtau_J, r
        out["tau_cmd"][k], sat_log[k] = tau_cmd, sat
        detected[k] = impact
        post_log[k] = phase != Phase.ANTE
        phase_log[k] = phase
        if blown:
            break
    diverged = (
        blown
        or not np.isfinite(out["q"]).all()
        or not np.isfinite(out["r"]).all()
        or not qd_max <= DIVERGED_QD
    )
    return Log(
        t=t, q=out["q"], qd=out["qd"], theta=out["theta"], tau_J=out["tau_J"],
        dtau_J=out["dtau_J"], r=out["r"], q_d=refs.q_d, qd_d=refs.qd_d, contact_force=F_log,
        tau_cmd=out["tau_cmd"], saturated=sat_log, detected=detected, post=post_log,
        phase=phase_log, t_d=float(cfg.t_d),
        q_d_impact=pl.q_imp,
        r_b=np.full(n, float(cfg.r_b)), status=STATUS_DIVERGED if diverged else STATUS_OK,
        plan=pl,
    )  # fmt: skip


def classify(tuning: Any, log: Any) -> MonitorResult:
    """Algorithm 1 over a simulated log: :func:`jaxmon.reference.run_monitor` on its t, r, q,
    qd, qd_d, t_d, q_d_impact, r_b.

    Args:
        tuning: a name ("fig7a" ... "fig8b"), a :class:`~jaxmon.reference.TuningParams`, a
            mapping, or any object with the 8 fields (e.g. ``jaxmon.Tuning``).
        log: a reference :class:`Log` or any object with its fields (e.g. a ``jaxmon.Log``).

    Raises:
        ValueError: the log's status is not ok (a diverged or invalid scenario is never
            classified), or the monitor's own input checks fail.
    """
    status = int(np.asarray(log.status))
    if status != STATUS_OK:
        raise ValueError(
            f"log.status = {status} ({STATUS_NAMES[status] if 0 <= status < 3 else '?'}); "
            "only an ok log is classified"
        )
    tp = load_tuning(tuning) if isinstance(tuning, str) else as_tuning(tuning)
    a = np.asarray
    return _run_monitor(
        tp, a(log.t), a(log.r), a(log.q), a(log.qd), a(log.qd_d), float(a(log.t_d)),
        a(log.q_d_impact), a(log.r_b),
    )  # fmt: skip
