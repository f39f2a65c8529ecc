"""Physical parameters of the closed loop as ONE frozen pytree (MJX's Model / Data split).

``jm.SimConfig`` (static, hashable) fixes shapes and code paths: robot, rates, duration, dtype,
switches. Every physical number is a leaf of :class:`Params`: traced under jit, vmappable (a
Monte Carlo over the model is a ``jax.vmap`` over params), differentiable (``jax.grad`` of the
verdict margin with respect to any leaf), and a changed value never recompiles.

The tree makes the split between what the robot BELIEVES and what the world IS explicit:

- ``believed`` (:class:`Body`): the nominal model of the arm the robot's software uses: the
  planner (impact map eq. (2)-(4), M_r = M + B / (1 + k_T)), the controller's M, C, g and
  feedforward, and the momentum observer eq. (6) (M, C^T qd - g, D K^-1).
- ``world`` (:class:`World`): the true plant (its own :class:`Body`) and the true surface and
  contact (Hunt-Crossley constants, a surface height offset).

A model error is exactly ``world.robot`` minus ``believed``: :func:`default_params` makes them
equal. The robot's own settings (``control``, ``monitor``, ``task``) are single: the robot knows
its gains. ``noise`` holds the sensor noise levels a sweep gives its noisy seeds (a scenario
carries its own levels: ``jm.Scenario.noise_*``).

Leaves are named by their dotted path, ``"world.robot.K"`` or ``"control.f_press"``
(:func:`leaf_names`, :func:`get_leaf`, :func:`set_leaf`); an array leaf's entry by an index,
``"world.robot.K[1]"``. Defaults (package data in ``models/``): ``panda_flexible.toml``
(B, K, D), ``flat_end_effector.toml`` (the plate) and ``closed_loop.toml`` (the rest), each number
documented there.
"""

from __future__ import annotations

import dataclasses
import functools
import re
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxmon import models
from jaxmon._src.model.robot import load_robot
from jaxmon._src.model.scenario import Scenario, SimConfig
from jaxmon._src.pytree import pytree_dataclass

#: the model files (package data, ``models/``)
MODELS = models.path()
CONFIG_FILE = MODELS / "closed_loop.toml"


@pytree_dataclass
class Body:
    """The arm's joint model and the plate's inertia (planar model: inertias about the joint axes).

    Attributes:
        B: [n] motor inertias (reflected) [kg m^2].
        K: [n] joint stiffnesses [Nm/rad].
        D: [n] joint dampings [Nms/rad].
        plate_mass: () the flat end effector's mass [kg], at the plate centre (a payload: add it).
        plate_inertia: () its inertia about the joint axis through the plate centre [kg m^2].
        tau_max: [n] joint torque limits [Nm] (the Panda's 87 / 12 Nm): the commanded joint
            torque is saturated there.
        dtau_max: [n] torque-rate limits [Nm/s] (libfranka's 1000 Nm/s): each command moves at
            most dtau_max * dt from the previous one. The limits act in the robot, so the closed
            loop reads ``world.robot``'s; ``believed``'s are the software's copy (unused by it).
    """

    B: Any
    K: Any
    D: Any
    plate_mass: Any
    plate_inertia: Any
    tau_max: Any
    dtau_max: Any


@pytree_dataclass
class World:
    """The true plant and the true surface.

    Attributes:
        robot: the arm as it is (:class:`Body`).
        k_c: Hunt-Crossley stiffness [N/m^1.5] (models/closed_loop.toml [contact]).
        c_hc: Hunt-Crossley damping [s/m].
        delta0: softplus width of the smoothed penetration [m].
        surface_dz: true surface height minus the planned one [m] (adds to
            ``Scenario.z_offset``).
        mu: Coulomb friction coefficient of the plate's corners on the surface [1] (0:
            frictionless, the paper's simulation).
        v_stick: regularisation speed of the friction law [m/s]
            (``jaxmon._src.plant.contact.friction``).
    """

    robot: Body
    k_c: Any
    c_hc: Any
    delta0: Any
    surface_dz: Any
    mu: Any
    v_stick: Any


@pytree_dataclass
class Control:
    """The impedance controller, its modes and the joint torque loop (jaxmon/_src/plant/control.py).

    Attributes: ``K_x`` [3], ``D_x`` [3], ``f_press``, ``k_T``, ``t_interim``, ``t_interim_min``,
    ``D_int``, ``rho_flat``, ``f_flat``, ``k_m``, ``k_m_post``, ``rho_post``, ``D_phi_post``,
    ``D_phi_free``, ``D_t_post``, ``t_anchor``, ``interim_tangential``, ``k_S``, and the 7-joint
    loop's null-space posture gains ``K_null`` [Nm/rad], ``D_null`` [Nms/rad] and its damping
    of the yaw about the plate's normal ``D_yaw`` [Nms/rad]: see models/closed_loop.toml
    [control].
    """

    K_x: Any
    D_x: Any
    f_press: Any
    k_T: Any
    t_interim: Any
    t_interim_min: Any
    D_int: Any
    rho_flat: Any
    f_flat: Any
    k_m: Any
    k_m_post: Any
    rho_post: Any
    D_phi_post: Any
    D_phi_free: Any
    D_t_post: Any
    t_anchor: Any
    interim_tangential: Any
    k_S: Any
    K_null: Any
    D_null: Any
    D_yaw: Any


@pytree_dataclass
class Monitor:
    """The in-loop momentum observer (eq. 6-7) and impact detector (eq. 8-9).

    Attributes:
        K_O: observer gain [1/s] (all joints).
        r_b: detection threshold on |dr/dt| [Nm/s] (all joints).
    """

    K_O: Any
    r_b: Any


@pytree_dataclass
class Task:
    """The task's numbers (models/closed_loop.toml [task]).

    Attributes: ``x_origin``, ``z_imp`` [m], ``speed`` [m/s], ``t_d``, ``t_f`` [s],
    ``approach`` [m], ``post_slide`` [-].
    """

    x_origin: Any
    z_imp: Any
    speed: Any
    t_d: Any
    t_f: Any
    approach: Any
    post_slide: Any


@pytree_dataclass
class Noise:
    """Sensor noise standard deviations a sweep's noisy seeds get: ``q`` [rad], ``qd`` [rad/s],
    ``tau_J`` [Nm]."""

    q: Any
    qd: Any
    tau_J: Any


@pytree_dataclass
class Params:
    """Every physical number of the closed loop (a frozen pytree; see the module docstring).

    Attributes:
        believed: the robot's nominal model of its arm (planner, controller, observer).
        world: the true arm, contact and surface.
        control, monitor, task: the robot's settings.
        noise: sensor noise levels of a sweep's noisy seeds.
    """

    believed: Body
    world: World
    control: Control
    monitor: Monitor
    task: Task
    noise: Noise

    def replace_leaf(self, name: str, value: Any) -> Params:
        """A copy with the leaf ``name`` (dotted path, optional ``[i]``) set to ``value``."""
        return set_leaf(self, name, value)

    def validate(self) -> Params:
        """Check concrete values; raise ValueError naming the bad leaf and what is allowed."""
        validate(self)
        return self


# ------------------------------------------------------------------------------------------
# Defaults
# ------------------------------------------------------------------------------------------


def _toml(name: str) -> dict:
    return models.read_toml(name)


@functools.lru_cache(maxsize=None)
def plate_split(robot_name: str = "panda_planar") -> dict:
    """The planar chain's last body split into the arm's rest and the plate (NumPy, static).

    The flat plate is merged into the last link's body in ``jm.load_robot``. Here its mass sits
    at the plate centre ``L`` (joint n -> plate centre at q = 0), the rest of that body is
    exactly the URDF's (``load_robot(name, None)``), and the plate's planar inertia follows from
    the parallel-axis theorem on the merged body.

    Returns:
        dict of ``mass_rest`` [n], ``d_rest`` [n, 2], ``I_rest`` [n] (the bodies without the
        plate), ``L`` [2], ``plate_mass``, ``plate_inertia`` (the defaults).
    """
    with jax.ensure_compile_time_eval():
        flat = load_robot(robot_name, "flat").pp
        bare = load_robot(robot_name, None).pp
    m_f, d_f, I_f = (np.asarray(x, float) for x in (flat.mass, flat.d, flat.I))
    m_b, d_b, I_b = (np.asarray(x, float) for x in (bare.mass, bare.d, bare.I))
    L = np.asarray(flat.links, float)[-1]
    m_p = float(_toml("flat_end_effector.toml")["mass"])
    if abs(m_f[-1] - m_b[-1] - m_p) > 1e-12:
        raise RuntimeError("the flat plate's mass does not add up in the merged last body")
    c = d_f[-1]
    I_p = I_f[-1] - I_b[-1] - m_b[-1] * np.sum((d_b[-1] - c) ** 2) - m_p * np.sum((L - c) ** 2)
    return {"mass_rest": m_b, "d_rest": d_b, "I_rest": I_b, "L": L, "plate_mass": m_p,
            "plate_inertia": float(I_p)}  # fmt: skip


def default_params(config: SimConfig | None = None) -> Params:
    """The defaults from models/*.toml, ``world`` equal to ``believed`` (no model error).

    Args:
        config: a ``jm.SimConfig`` (its ``robot`` and ``dtype``); None: ``SimConfig()``.

    Returns:
        ``Params`` of ``config.dtype`` arrays (float64 needs ``jax_enable_x64``; without it JAX
        keeps float32).
    """
    config = config or SimConfig()
    return _default_params(config.robot, config.dtype, bool(jax.config.jax_enable_x64))


@functools.lru_cache(maxsize=None)
def _default_params(robot_name: str, dtype: str, x64: bool) -> Params:
    dt = jnp.float32 if dtype == "float32" or not x64 else jnp.float64
    with jax.ensure_compile_time_eval():
        return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dt), numpy_defaults(robot_name))


@functools.lru_cache(maxsize=None)
def numpy_defaults(robot_name: str = "panda_planar") -> Params:
    """The defaults as NumPy float64 arrays (host side; no JAX arrays, no x64 needed)."""
    d = _toml("closed_loop.toml")
    joints = _toml("panda_flexible.toml")["joints"]
    names = load_robot(robot_name, "flat").joint_names
    # the same plate on both arms; the 7-joint loop takes its plate from the merged URDF body
    # (models/flat_end_effector.toml), so these two leaves act in the planar loop only
    split = plate_split("panda_planar")
    a = lambda x: np.asarray(x, np.float64)  # noqa: E731

    def body() -> Body:
        return Body(
            B=a([joints[j]["B"] for j in names]),
            K=a([joints[j]["K"] for j in names]),
            D=a([joints[j]["D"] for j in names]),
            plate_mass=a(split["plate_mass"]),
            plate_inertia=a(split["plate_inertia"]),
            tau_max=a([joints[j]["tau_max"] for j in names]),
            dtau_max=a([joints[j]["dtau_max"] for j in names]),
        )

    c, k, m, t, z = d["control"], d["contact"], d["monitor"], d["task"], d["noise"]
    surface = d.get("surface", {})
    return Params(
        believed=body(),
        world=World(
            robot=body(), k_c=a(k["k_c"]), c_hc=a(k["c_hc"]), delta0=a(k["delta0"]),
            surface_dz=a(surface.get("dz", 0.0)), mu=a(k["mu"]), v_stick=a(k["v_stick"]),
        ),
        control=Control(**{f.name: a(c[f.name]) for f in dataclasses.fields(Control)}),
        monitor=Monitor(K_O=a(m["K_O"]), r_b=a(m["r_b"])),
        task=Task(**{f.name: a(t[f.name]) for f in dataclasses.fields(Task)}),
        noise=Noise(q=a(z["q"]), qd=a(z["qd"]), tau_J=a(z["tau_J"])),
    )  # fmt: skip


def default_t_d() -> float:
    """The default desired impact time [s] (read from the TOML: no JAX, no robot load)."""
    return float(_toml("closed_loop.toml")["task"]["t_d"])


def resolve(params: Params | None, config: SimConfig | None = None) -> Params:
    """``params``, or the defaults when None."""
    return default_params(config) if params is None else params


def scenario_with_noise(
    scenario: Scenario, config: SimConfig | None = None, on: bool | jax.Array = True,
    params: Params | None = None,
) -> Scenario:
    """The scenario with the default sensor noise levels (``params.noise``, default
    ``jm.default_params(config)``) switched on (or off)."""
    nz = resolve(params, config).noise
    s = jnp.asarray(on, jnp.float64) if not isinstance(on, bool) else float(on)
    return scenario.replace(noise_q=nz.q * s, noise_qd=nz.qd * s, noise_tau=nz.tau_J * s)


def astype(params: Params, dtype: Any) -> Params:
    """Every leaf as a ``dtype`` array."""
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), params)


# ------------------------------------------------------------------------------------------
# Leaves by name
# ------------------------------------------------------------------------------------------


def _walk(obj: Any, prefix: str):
    if dataclasses.is_dataclass(obj):
        for f in dataclasses.fields(obj):
            yield from _walk(getattr(obj, f.name), f"{prefix}.{f.name}" if prefix else f.name)
    else:
        yield prefix, obj


def leaves(params: Params) -> dict[str, Any]:
    """Dotted leaf name -> value, in the tree's order."""
    return dict(_walk(params, ""))


def leaf_names(params: Params | None = None) -> list[str]:
    """Every leaf's dotted name (``"world.robot.K"``, ``"control.f_press"`` ...)."""
    return list(leaves(params if params is not None else default_params()))


_NAME = re.compile(r"^([A-Za-z_][A-Za-z0-9_.]*?)(?:\[(\d+)\])?$")


def parse_name(name: str, params: Params | None = None) -> tuple[str, int | None]:
    """(leaf path, index or None) of ``"a.b.c"`` / ``"a.b.c[i]"``; ValueError naming the
    allowed names when it is not a leaf (or the index is out of range)."""
    params = params if params is not None else default_params()
    m = _NAME.match(name.strip())
    lv = leaves(params)
    if m is None or m.group(1) not in lv:
        raise ValueError(f"unknown parameter {name!r}; allowed: {', '.join(lv)} "
                         "(an array leaf's entry as NAME[i])")  # fmt: skip
    path, idx = m.group(1), m.group(2)
    if idx is None:
        return path, None
    shape = np.shape(lv[path])
    size = int(np.prod(shape))
    if not shape or int(idx) >= size:
        raise ValueError(f"parameter {name!r}: {path} has shape {shape}; allowed indices: "
                         f"{'none (a scalar)' if not shape else f'0 .. {size - 1}'}")  # fmt: skip
    return path, int(idx)


def get_leaf(params: Params, name: str) -> Any:
    """The value of leaf ``name`` (an entry for ``NAME[i]``)."""
    path, idx = parse_name(name, params)
    v = leaves(params)[path]
    return v if idx is None else jnp.asarray(v)[idx]


def set_leaf(params: Params, name: str, value: Any) -> Params:
    """A copy of ``params`` with leaf ``name`` (or its entry ``NAME[i]``) set to ``value``."""
    path, idx = parse_name(name, params)
    parts = path.split(".")

    def rec(obj: Any, i: int) -> Any:
        cur = getattr(obj, parts[i])
        if i == len(parts) - 1:
            if idx is None:
                new = jnp.broadcast_to(jnp.asarray(value, jnp.asarray(cur).dtype), jnp.shape(cur))
            else:
                new = jnp.asarray(cur).at[idx].set(value)
            return obj.replace(**{parts[i]: new})
        return obj.replace(**{parts[i]: rec(cur, i + 1)})

    return rec(params, 0)


# ------------------------------------------------------------------------------------------
# Checks
# ------------------------------------------------------------------------------------------

#: leaves that must be > 0 (all their entries)
_POSITIVE = (
    "believed.B", "believed.K", "believed.plate_mass", "believed.plate_inertia",
    "world.robot.B", "world.robot.K", "world.robot.plate_mass", "world.robot.plate_inertia",
    "believed.tau_max", "believed.dtau_max", "world.robot.tau_max", "world.robot.dtau_max",
    "world.k_c", "world.delta0", "world.v_stick", "control.K_x", "task.speed", "task.t_d",
    "task.t_f", "monitor.K_O", "monitor.r_b", "control.t_interim",
)  # fmt: skip
#: leaves that must be >= 0
_NONNEG = (
    "believed.D", "world.robot.D", "world.c_hc", "world.mu", "control.D_x", "control.f_press",
    "control.k_T", "control.t_interim_min", "control.D_int", "control.rho_flat", "control.f_flat",
    "control.D_phi_free", "task.approach", "noise.q", "noise.qd", "noise.tau_J",
    "control.K_null", "control.D_null", "control.D_yaw",
)  # fmt: skip


def leaf_lower_bound(path: str) -> tuple[float, bool] | None:
    """The range ``validate`` allows a leaf (``path`` without an index): (0, True) for > 0,
    (0, False) for >= 0, None for any finite value."""
    if path in _POSITIVE:
        return 0.0, True
    if path in _NONNEG:
        return 0.0, False
    return None


def validate(params: Params, n: int | None = None) -> None:
    """Raise ValueError naming the first bad leaf (non-finite, wrong shape, out of range)."""
    lv = leaves(params)
    shapes = {"control.K_x": (3,), "control.D_x": (3,)}
    for name, v in lv.items():
        a = np.asarray(v, float)
        if name.endswith((".B", ".K", ".D", ".tau_max", ".dtau_max")):
            want = (n,) if n is not None else a.shape
            if a.ndim != 1 or a.shape != want:
                raise ValueError(f"Params.{name} has shape {a.shape}; allowed: [n_joints]")
        elif name in shapes:
            if a.shape != shapes[name]:
                raise ValueError(f"Params.{name} has shape {a.shape}; allowed: {shapes[name]}")
        elif a.ndim != 0:
            raise ValueError(f"Params.{name} has shape {a.shape}; allowed: a scalar")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"Params.{name} = {a} is not finite")
        if name in _POSITIVE and not np.all(a > 0):
            raise ValueError(f"Params.{name} = {a}; allowed: > 0")
        if name in _NONNEG and not np.all(a >= 0):
            raise ValueError(f"Params.{name} = {a}; allowed: >= 0")
    t_d, t_f = float(lv["task.t_d"]), float(lv["task.t_f"])
    if not t_d < t_f:
        raise ValueError(f"Params.task: need t_d ({t_d}) < t_f ({t_f})")
    if float(lv["control.t_interim_min"]) > float(lv["control.t_interim"]):
        raise ValueError("Params.control: need t_interim_min <= t_interim")


# ------------------------------------------------------------------------------------------
# The planar chain of a Body
# ------------------------------------------------------------------------------------------


def planar_params(pp: Any, body: Body, robot_name: str = "panda_planar") -> Any:
    """The planar chain constants ``pp`` with the last body's inertia of ``body``'s plate.

    The last body = the URDF's rest of it + the plate (mass ``plate_mass`` at the plate centre,
    inertia ``plate_inertia``): m = m_r + m_p, c = (m_r c_r + m_p L) / m,
    I = I_r + m_r |c_r - c|^2 + I_p + m_p |L - c|^2 (parallel axes). Differentiable in the plate.
    """
    s = plate_split(robot_name)
    dt = jnp.asarray(pp.mass).dtype
    m_r, c_r = jnp.asarray(s["mass_rest"][-1], dt), jnp.asarray(s["d_rest"][-1], dt)
    I_r, L = jnp.asarray(s["I_rest"][-1], dt), jnp.asarray(s["L"], dt)
    m_p, I_p = jnp.asarray(body.plate_mass, dt), jnp.asarray(body.plate_inertia, dt)
    m = m_r + m_p
    c = (m_r * c_r + m_p * L) / m
    I = I_r + m_r * jnp.sum((c_r - c) ** 2) + I_p + m_p * jnp.sum((L - c) ** 2)
    mass = jnp.concatenate([jnp.asarray(s["mass_rest"][:-1], dt), m[None]])
    d = jnp.concatenate([jnp.asarray(s["d_rest"][:-1], dt), c[None]])
    II = jnp.concatenate([jnp.asarray(s["I_rest"][:-1], dt), I[None]])
    return pp._replace(mass=mass, d=d, I=II)
