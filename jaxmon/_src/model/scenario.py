"""Scenarios of the paper's numerical validation (Sec. IV-A, Fig. 5a) and the simulation config.

A ``Scenario`` is ONE impact experiment: a frozen pytree whose float fields are traced (vmap over
them for a sweep, differentiate with respect to them). ``SimConfig`` holds what is static
(robot, rates, duration, dtype, switches): it is hashable and passed to jit as a static
argument. The physical numbers are ``jm.Params`` (jaxmon/_src/model/params.py). Defaults live in
``models/closed_loop.toml``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax.numpy as jnp
import numpy as np

from jaxmon import models
from jaxmon._src.pytree import pytree_dataclass

CONFIG_FILE = models.path("closed_loop.toml")
#: robots the closed loop simulates
ROBOTS = ("panda_planar", "panda")


@pytree_dataclass
class Scenario:
    """One impact scenario.

    Attributes:
        alpha_deg: approach angle of the end-effector velocity at impact, deg, in (0, 180)
            (90 = straight down; Fig. 5a).
        x_imp: desired impact location, m, measured horizontally from the platform's reference
            point ``Params.task.x_origin`` (the paper's grid: 0.20 .. 0.40).
        beta_deg: true surface inclination, deg (the planner always assumes 0).
        seed: integer key of the sensor-noise draws.
        noise_q, noise_qd, noise_tau: sensor noise standard deviations (rad, rad/s, Nm); 0 = none.
        z_offset: true surface height minus the planned one, m (added to
            ``Params.world.surface_dz``).
        K_scale: true joint stiffness / ``Params.world.robot.K`` (a per-scenario model error on
            top of the params' own world-vs-believed difference).
        k_contact_scale: true contact stiffness / ``Params.world.k_c``.
        gamma_deg: true surface roll out of the approach plane, deg, -60 < gamma_deg < 60: the
            surface turned by gamma about its own line in the approach plane (the 7-joint
            ``SimConfig(robot="panda")`` only; the planar loop needs 0). The planner assumes 0.
    """

    alpha_deg: Any = 90.0
    x_imp: Any = 0.3
    beta_deg: Any = 0.0
    seed: Any = 0
    noise_q: Any = 0.0
    noise_qd: Any = 0.0
    noise_tau: Any = 0.0
    z_offset: Any = 0.0
    K_scale: Any = 1.0
    k_contact_scale: Any = 1.0
    gamma_deg: Any = 0.0

    def validate(self, config: SimConfig | None = None) -> Scenario:
        """Check concrete values; raise ValueError naming the bad field and what is allowed."""
        config = config or SimConfig()
        for f in dataclasses.fields(self):
            v = np.asarray(getattr(self, f.name))
            if v.ndim != 0:
                raise ValueError(f"Scenario.{f.name} must be a scalar (vmap for batches), "
                                 f"got shape {v.shape}")
            if not np.isfinite(v):
                raise ValueError(f"Scenario.{f.name} = {v} is not finite")
        if not 0.0 < float(self.alpha_deg) < 180.0:
            raise ValueError(f"Scenario.alpha_deg = {self.alpha_deg}; allowed: 0 < alpha_deg < 180")
        if not -60.0 < float(self.beta_deg) < 60.0:
            raise ValueError(f"Scenario.beta_deg = {self.beta_deg}; allowed: -60 < beta_deg < 60")
        if not -60.0 < float(self.gamma_deg) < 60.0:
            raise ValueError(
                f"Scenario.gamma_deg = {self.gamma_deg}; allowed: -60 < gamma_deg < 60")
        if float(self.gamma_deg) != 0.0 and config.robot != "panda":
            raise ValueError(
                f"Scenario.gamma_deg = {self.gamma_deg}; allowed: 0 with robot "
                f"{config.robot!r} (a surface rolled out of the approach plane needs the 7-joint "
                "robot 'panda')")
        for name in ("noise_q", "noise_qd", "noise_tau"):
            if float(getattr(self, name)) < 0:
                raise ValueError(f"Scenario.{name} = {getattr(self, name)}; allowed: >= 0")
        for name in ("K_scale", "k_contact_scale"):
            if float(getattr(self, name)) <= 0:
                raise ValueError(f"Scenario.{name} = {getattr(self, name)}; allowed: > 0")
        if int(self.seed) < 0 or int(self.seed) != float(self.seed):
            raise ValueError(f"Scenario.seed = {self.seed}; allowed: an integer >= 0")
        return self

    def as_arrays(self, dtype: Any = jnp.float64) -> Scenario:
        """All float fields as ``dtype`` arrays, the seed as uint32."""
        kw = {
            f.name: jnp.asarray(getattr(self, f.name), dtype)
            for f in dataclasses.fields(self)
            if f.name != "seed"
        }
        return Scenario(seed=jnp.asarray(self.seed, jnp.uint32), **kw)


#: the Scenario's float fields (every field but the integer seed), in declaration order
FLOAT_FIELDS = tuple(f.name for f in dataclasses.fields(Scenario) if f.name != "seed")


def _defaults() -> dict:
    return models.read_toml("closed_loop.toml")


_D = _defaults()


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Static settings of the closed loop (hashable; a jit static argument): what fixes shapes
    and code paths. Every physical number is a leaf of ``jm.Params`` (``jm.default_params``).

    Attributes:
        robot: the robot model: ``"panda_planar"`` (the paper's planar task: joints 2 / 4 / 6)
            or ``"panda"`` (all seven joints in 3-D, ``jaxmon._src.plant.simulate3d``).
        duration: simulated time [s] (fixes the log's length).
        dt: control / monitor / sensor period [s]; substeps: plant steps per control step
            (default: models/closed_loop.toml [timing], ``substeps`` for the planar loop,
            ``substeps_3d`` for robot "panda").
        dtype: ``"float64"`` or ``"float32"``.
        sensor_noise: draw sensor noise at all (False skips the random draws, faster, and
            IGNORES the scenario's noise levels; ``jm.simulate`` and ``jm.sweep`` set it from
            the scenarios).
        checkpoint: rematerialise each 1 kHz step in reverse mode (``jax.checkpoint``):
            gradients through the whole scan then need memory for the step inputs only.
        arm_limits: apply the arm's own limits to the commanded joint torque (libfranka's
            1000 Nm/s rate limit, the 87 / 12 Nm joint torque limits: ``world.robot.dtau_max``,
            ``tau_max``), as a real Panda does. On by default: the calibrated controller
            (docs/calibration.md) was fitted with them. False gives the unlimited command (an
            ideal motor), e.g. to measure what the limits change. Either way the log's
            ``saturated`` marks the steps whose command is beyond a limit (limited when on).
    """

    robot: str = "panda_planar"
    duration: float = _D["task"]["duration"]
    dt: float = _D["timing"]["dt"]
    substeps: int | None = None
    dtype: str = "float64"
    sensor_noise: bool = True
    checkpoint: bool = False
    arm_limits: bool = True

    def __post_init__(self) -> None:
        if self.robot not in ROBOTS:
            raise ValueError(
                f"SimConfig.robot = {self.robot!r}; allowed: 'panda_planar' (the paper's planar "
                "task), 'panda' (all seven joints in 3-D)"
            )
        if self.substeps is None:  # the robot's own default plant step
            key = "substeps_3d" if self.robot == "panda" else "substeps"
            object.__setattr__(self, "substeps", int(_D["timing"][key]))
        if self.substeps < 1 or self.dt <= 0:
            raise ValueError("SimConfig: need dt > 0 and substeps >= 1")
        if not self.duration > 0:
            raise ValueError(f"SimConfig.duration = {self.duration}; allowed: > 0")
        if self.dtype not in ("float64", "float32"):
            raise ValueError(f"SimConfig.dtype = {self.dtype!r}; allowed: 'float64', 'float32'")

    @property
    def plant_dt(self) -> float:
        """The fine integration step."""
        return self.dt / self.substeps

    @property
    def n_steps(self) -> int:
        """Number of 1 kHz samples in the log."""
        return int(round(self.duration / self.dt)) + 1

    def replace(self, **changes: Any) -> SimConfig:
        return dataclasses.replace(self, **changes)

    @property
    def jdtype(self) -> Any:
        return jnp.float32 if self.dtype == "float32" else jnp.float64


DEG = math.pi / 180.0
