"""What a simulated scenario returns: the 1 kHz ``Log`` of both closed loops (the planar one of
:mod:`jaxmon._src.plant.simulate` and the 7-joint one of :mod:`jaxmon._src.plant.simulate3d`) and
its status codes.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from jaxmon._src.model.scenario import FLOAT_FIELDS
from jaxmon._src.monitor.monitor import MonitorInput

#: status codes of a simulated scenario
STATUS_OK, STATUS_DIVERGED, STATUS_INVALID = 0, 1, 2
STATUS_NAMES = ("ok", "diverged", "invalid")
#: joint speed above which a run counts as diverged [rad/s]
DIVERGED_QD = 50.0


class Log(NamedTuple):
    """A simulated scenario at the 1 kHz rate.

    Attributes:
        t: [T] sample times.
        q, qd, theta, tau_J, dtau_J: [T, n] sensor samples (noisy when the scenario asks).
        r: [T, n] momentum observer residual (eq. 6).
        q_d, qd_d: [T, n] post-impact joint reference (extended before t_d), eq. (14)'s qd_d.
        contact_force: [T, n_c] true corner normal forces.
        tau_cmd: [T, n] the commanded joint torque handed to the joint torque loop (what
            libfranka sends, its ``tau_J_d``; after the arm's limits with
            ``SimConfig.arm_limits``) [Nm].
        saturated: [T, n] bool, joint i's command at step k was beyond the arm's torque or
            torque-rate limit (and limited, with ``SimConfig.arm_limits``).
        detected: [T] bool, the in-loop detector fired (eq. 9).
        post: [T] bool, the controller has left the ante-impact mode (interim or post).
        phase: [T] int, the controller mode (``jaxmon._src.plant.control.Phase``: ante, interim,
            post).
        t_d: () desired impact time; q_d_impact: [n] q_d(t_d); r_b: [n] detection threshold.
        status: () int: 0 ok, 1 diverged, 2 invalid (see ``STATUS_NAMES``).
        plan: the reference-spreading plan (impact map result included): a
            ``trajectory.Plan`` (planar) or a ``plan3d.Plan3D`` (7 joints).
    """

    t: jax.Array
    q: jax.Array
    qd: jax.Array
    theta: jax.Array
    tau_J: jax.Array
    dtau_J: jax.Array
    r: jax.Array
    q_d: jax.Array
    qd_d: jax.Array
    contact_force: jax.Array
    tau_cmd: jax.Array
    saturated: jax.Array
    detected: jax.Array
    post: jax.Array
    phase: jax.Array
    t_d: jax.Array
    q_d_impact: jax.Array
    r_b: jax.Array
    status: jax.Array
    plan: Any

    def monitor_input(self) -> MonitorInput:
        """What the monitor reads of this log (``jm.run_monitor``, ``jm.margin_parts``)."""
        return MonitorInput(
            t=self.t,
            r=self.r,
            q=self.q,
            qd=self.qd,
            qd_d=self.qd_d,
            t_d=self.t_d,
            q_d=self.q_d_impact,
            r_b=self.r_b,
        )


def sensor_noise(scenario: Any, n_steps: int, n: int, dtype: Any,
                 draw: bool) -> tuple[jax.Array, jax.Array]:
    """The sensor noise of a run: ([n_steps, 4, n] Gaussian draws for q, qd, theta, tau_J from
    the scenario's seed, scaled by its noise_q, noise_qd, noise_q, noise_tau; zeros when not
    ``draw``), and the four standard deviations [4]."""
    stds = jnp.stack(
        [jnp.asarray(x, dtype) for x in (scenario.noise_q, scenario.noise_qd, scenario.noise_q,
                                         scenario.noise_tau)]
    )
    if draw:
        key = jax.random.PRNGKey(jnp.asarray(scenario.seed, jnp.uint32))
        return jax.random.normal(key, (n_steps, 4, n), dtype) * stds[None, :, None], stds
    return jnp.zeros((n_steps, 4, n), dtype), stds


def run_status(scenario: Any, params: Any, dtype: Any, references_ok, surface_ok, q: jax.Array,
               r: jax.Array, qd_max: jax.Array) -> jax.Array:
    """The run's status code (``STATUS_NAMES``): invalid for infeasible input (a non-finite
    scenario field or parameter, alpha outside (0, 180), beta outside (-60, 60), a negative
    noise level, a non-positive stiffness scale, references not finite or outside the joint
    limits: ``references_ok`` False, a surface the loop cannot simulate: ``surface_ok`` False),
    else diverged for a non-finite or runaway run (a joint faster than ``DIVERGED_QD``), else ok.
    """
    alpha = jnp.asarray(scenario.alpha_deg, dtype)
    beta = jnp.asarray(scenario.beta_deg, dtype)
    fields = [jnp.asarray(getattr(scenario, f), dtype) for f in FLOAT_FIELDS]
    noise_ok = (
        (jnp.asarray(scenario.noise_q, dtype) >= 0)
        & (jnp.asarray(scenario.noise_qd, dtype) >= 0)
        & (jnp.asarray(scenario.noise_tau, dtype) >= 0)
    )
    scales_ok = (jnp.asarray(scenario.K_scale, dtype) > 0) & (
        jnp.asarray(scenario.k_contact_scale, dtype) > 0)
    params_finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x))
                                       for x in jax.tree_util.tree_leaves(params)]))
    invalid = (
        ~params_finite
        | ~jnp.all(jnp.isfinite(jnp.stack(fields)))
        | ~(jnp.abs(beta) < 60.0)
        | ~surface_ok
        | ~noise_ok
        | ~scales_ok
        | ~((alpha > 0) & (alpha < 180))
        | ~references_ok
    )
    diverged = ~jnp.all(jnp.isfinite(q)) | ~jnp.all(jnp.isfinite(r)) | (
        jnp.max(qd_max) > DIVERGED_QD)
    status = jnp.where(invalid, STATUS_INVALID, jnp.where(diverged, STATUS_DIVERGED, STATUS_OK))
    return status.astype(jnp.int32)


__all__ = [
    "DIVERGED_QD", "Log", "STATUS_DIVERGED", "STATUS_INVALID", "STATUS_NAMES", "STATUS_OK",
    "run_status", "sensor_noise",
]
