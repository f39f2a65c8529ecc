"""The whole arm's closed loop in 3-D (``SimConfig(robot="panda")``): ONE ``lax.scan`` of a pure
1 kHz step, as the planar loop of :mod:`jaxmon._src.plant.simulate`.

Each step k: the seven joints' sensors (q, qd, theta, tau_J = K (theta - q), with the scenario's
noise), the momentum observer eq. (6)-(7) and the detector eq. (8)-(9) with n = 7, the mode
switch (ante -> interim at the first detection -> post once the plate lies flat on all four
corners, estimated from the observer's wrench), the 6-D reference-spreading controller of
:mod:`jaxmon._src.plant.control3d` with its null-space posture, the arm's limits, the joint
torque loop on all seven joints, and ``substeps`` steps of the 7-joint flexible plant of
:mod:`jaxmon._src.plant.rfj3d` (four corners, Hunt-Crossley contact and friction on a surface
inclined by beta and rolled by gamma).

The planner and the references are :mod:`jaxmon._src.plant.plan3d`'s (the planar task's desired
impact, the arm in the planar posture, eq. (4) with four corners). The surface passes through
the desired contact point (raised by ``world.surface_dz + scenario.z_offset``) with the normal
``rfj3d.surface_normal(beta, gamma)``. The true arm's B, K, D (``params.world.robot``, 7 joints)
and the believed ones (``params.believed``) are 7-vectors; the plate is the URDF-merged body of
``models/flat_end_effector.toml`` (``plate_mass`` / ``plate_inertia`` act in the planar loop
only).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxmon._src import perf
from jaxmon._src.model.params import Body, Params, astype, planar_params, resolve
from jaxmon._src.model.robot import Robot, gravity_3d, load_robot
from jaxmon._src.model.scenario import DEG, Scenario, SimConfig
from jaxmon._src.monitor.detector import detector_init, detector_step
from jaxmon._src.monitor.observer import observer_init, observer_step
from jaxmon._src.plant import rfj3d
from jaxmon._src.plant.control import limit_torque, switch_mode, torque_control
from jaxmon._src.plant.control3d import (
    contact_wrench_3d,
    impedance_3d,
    lies_flat_3d,
    model_terms_3d,
)
from jaxmon._src.plant.plan3d import IN_PLANE, embed, plan_panda, reference_rotation, references_3d
from jaxmon._src.plant.rfj import PlantState
from jaxmon._src.plant.simlog import (
    Log,
    run_status,
    sensor_noise,
)
from jaxmon._src.plant.trajectory import planar_chain, planar_ik

FLOAT_FIELDS = (
    "alpha_deg", "x_imp", "beta_deg", "gamma_deg", "noise_q", "noise_qd", "noise_tau", "z_offset",
    "K_scale", "k_contact_scale",
)

#: each 3-D corner's share of ``world.k_c`` (two corners per planar corner)
K_C_PER_CORNER = 0.5


class _Carry(NamedTuple):
    plant: PlantState
    obs: object
    det: object
    phase: jax.Array
    t_first: jax.Array
    x_shift: jax.Array  # [3] re-anchoring of the post-impact reference's position
    t_post: jax.Array
    tau_last: jax.Array


def robots(config: SimConfig) -> tuple[Robot, Robot]:
    """The 7-joint robot and its planar arm in the config's float dtype (the URDF's joint
    models, before ``Params`` replaces them)."""
    dt = config.jdtype
    return load_robot("panda").astype(dt), load_robot("panda_planar").astype(dt)


def believed_robots(robot: Robot, planar: Robot, params: Params) -> tuple[Robot, Robot]:
    """The 7-joint robot and its planar arm as the software believes them (``params.believed``,
    7 joints; the planar arm takes joints 2, 4, 6)."""
    b = params.believed
    idx = jnp.asarray(IN_PLANE)
    r7 = robot.replace(B=b.B, K=b.K, D=b.D)
    b3 = Body(B=b.B[idx], K=b.K[idx], D=b.D[idx], plate_mass=b.plate_mass,
              plate_inertia=b.plate_inertia, tau_max=b.tau_max[idx], dtau_max=b.dtau_max[idx])
    r3 = planar.replace(B=b3.B, K=b3.K, D=b3.D, pp=planar_params(planar.pp, b3, "panda_planar"))
    return r7, r3


@functools.lru_cache(maxsize=None)
def _plate_half_size() -> tuple[float, float]:
    """(L/2, W/2) [m] of the plate from its four corners in the plate frame."""
    r = load_robot("panda")
    T = np.asarray(r.T_ee)
    local = (np.asarray(r.corners) - T[:3, 3]) @ T[:3, :3]
    ext = local.max(axis=0) - local.min(axis=0)
    return float(ext[0] / 2), float(ext[1] / 2)


def plant_params_3d(robot: Robot, scenario: Scenario, config: SimConfig, point: jax.Array,
                    params: Params) -> rfj3d.PlantParams:
    """The TRUE 3-D plant of a scenario: ``params.world`` (K times K_scale, k_c times
    k_contact_scale), the surface through ``point`` + (0, 0, surface_dz + z_offset) with the
    normal of (beta, gamma).

    ``world.k_c`` is the Hunt-Crossley stiffness of one of the planar plate's two corners, i.e.
    of one edge of the plate across its width; the 3-D plate has two corners on each edge, so
    each takes k_c / 2 (``K_C_PER_CORNER``): the same total stiffness, and in the approach
    plane exactly the planar plant's contact torques (``rfj3d``'s module docstring)."""
    w = params.world
    dt = config.jdtype
    beta = jnp.asarray(scenario.beta_deg, dt) * DEG
    gamma = jnp.asarray(scenario.gamma_deg, dt) * DEG
    dz = w.surface_dz + jnp.asarray(scenario.z_offset, dt)
    return rfj3d.PlantParams(
        B=w.robot.B, K=w.robot.K * jnp.asarray(scenario.K_scale, dt), D=w.robot.D,
        surf_point=point + jnp.stack([jnp.zeros_like(dz), jnp.zeros_like(dz), dz]),
        normal=rfj3d.surface_normal(beta, gamma),
        k_c=K_C_PER_CORNER * w.k_c * jnp.asarray(scenario.k_contact_scale, dt),
        c_hc=jnp.asarray(w.c_hc, dt),
        delta0=w.delta0, mu=w.mu, v_stick=w.v_stick,
    )


def _integrate(robot: Robot, p: rfj3d.PlantParams, s: PlantState, tau_act: jax.Array, h,
               substeps: int) -> tuple[PlantState, jax.Array]:
    """``substeps`` plant steps with the motor torque held; the corner forces at the start."""
    F, _, _ = rfj3d.contact(robot, p, s.q, s.qd)
    s = jax.lax.fori_loop(0, substeps, lambda i, x: rfj3d.step(robot, p, x, tau_act, h), s)
    return s, F


@functools.partial(jax.jit, static_argnames=("config",))
def closed_loop_3d(scenario: Scenario, config: SimConfig, params: Params | None = None) -> Log:
    """One scenario of the 7-joint arm as one ``lax.scan`` (the core of ``jm.simulate`` for
    ``SimConfig(robot="panda")``); jit-, vmap- and grad-able like the planar
    ``simulate.closed_loop``. Returns the 1 kHz ``Log`` with n = 7 and four corner forces;
    ``log.plan`` is the ``plan3d.Plan3D``."""
    params = astype(resolve(params, config), config.jdtype)
    dtype = config.jdtype
    robot0, planar0 = robots(config)
    robot, planar = believed_robots(robot0, planar0, params)
    true_robot = robot0.replace(B=params.world.robot.B, K=params.world.robot.K,
                                D=params.world.robot.D)
    n, N = robot.n, config.n_steps
    t = jnp.arange(N, dtype=dtype) * config.dt
    pl = plan_panda(robot, planar, scenario, config, params)
    refs = references_3d(robot, planar, pl, t, params.task)
    chain = planar_chain(planar)
    q0 = embed(planar_ik(chain, pl.planar.P0))
    point = jnp.stack([params.task.x_origin + jnp.asarray(scenario.x_imp, dtype), pl.p_imp[1],
                       params.task.z_imp + jnp.zeros((), dtype)])
    pparams = plant_params_3d(robot0, scenario, config, point, params)
    state0 = rfj3d.rest_state(true_robot, pparams, q0)

    noise, _ = sensor_noise(scenario, N, n, dtype, config.sensor_noise)

    ctl, mon = params.control, params.monitor
    r_b = jnp.broadcast_to(mon.r_b, (n,))
    h = config.plant_dt
    B_theta = robot.B / (1.0 + ctl.k_T)
    half = _plate_half_size()
    w_robot = params.world.robot

    def closed_loop_step(c: _Carry, xs):
        tk, ax, av, aa, px, pv, pa, qa, qda, qdp, qddp, nz = xs
        s = c.plant
        tau_J_true = pparams.K * (s.theta - s.q)
        q_m = s.q + nz[0]
        qd_m = s.qd + nz[1]
        th_m = s.theta + nz[2]
        tau_J = tau_J_true + nz[3]
        dtau_J = pparams.K * (s.theta_d - s.qd)
        terms = model_terms_3d(robot, q_m, qd_m)
        obs, r = observer_step(robot, mon.K_O, c.obs, tk, q_m, qd_m, tau_J, dtau_J,
                               model_terms=(terms.M, terms.CTqd_minus_g))
        det, dout = detector_step(c.det, tk, r, r_b)
        f_n, m_ext = contact_wrench_3d(terms, r)
        flat = lies_flat_3d(f_n, m_ext, terms.R, half, ctl.rho_flat, ctl.f_flat)
        mode = switch_mode(ctl, c.phase, c.t_first, c.t_post, tk, dout.impact, flat)
        phase, post = mode.phase, mode.post
        x_shift = jnp.where(mode.anchoring, terms.p - px[:3], c.x_shift)
        px = px.at[:3].add(x_shift)
        posture = (jnp.where(post, qdp, qa), jnp.where(post, qddp, qda))
        tau_cmd = impedance_3d(
            ctl, terms, phase, (ax, av, aa), (px, pv, pa), reference_rotation(pl, ax),
            reference_rotation(pl, px), (f_n, m_ext), B_theta, half, posture, q_m, qd_m)
        tau_lim, limited = limit_torque(tau_cmd, c.tau_last, w_robot.tau_max,
                                        w_robot.dtau_max, config.dt)
        if config.arm_limits:
            tau_cmd = tau_lim
        tau_act = torque_control(ctl, tau_cmd, tau_J, dtau_J)
        s_next, F_now = _integrate(true_robot, pparams, s, tau_act, h, config.substeps)
        out = (q_m, qd_m, th_m, tau_J, dtau_J, r, F_now, tau_cmd, limited, dout.impact, post,
               phase, jnp.max(jnp.abs(s.qd)))
        return _Carry(s_next, obs, det, phase, mode.t_first, x_shift, mode.t_post, tau_cmd), out

    def step(c: _Carry, xs):
        with perf.fusion_barriers(xs[0]):
            return closed_loop_step(c, xs)

    if config.checkpoint:
        step = jax.checkpoint(step)
    carry0 = _Carry(
        state0, observer_init(n, dtype), detector_init(n, dtype), jnp.zeros((), jnp.int32),
        jnp.asarray(jnp.inf, dtype), jnp.zeros(3, dtype), jnp.asarray(jnp.inf, dtype),
        gravity_3d(robot, q0),
    )
    xs = (t, refs.ante_x, refs.ante_v, refs.ante_a, refs.post_x, refs.post_v, refs.post_a,
          refs.q_a, refs.qd_a, refs.q_d, refs.qd_d, noise)
    _, outs = jax.lax.scan(step, carry0, xs)
    q, qd, theta, tau_J, dtau_J, r, F, tau_cmd, saturated, detected, post, phase, qd_max = outs

    in_limits = jnp.all((refs.q_d >= robot.lower) & (refs.q_d <= robot.upper)) & jnp.all(
        (q0 >= robot.lower) & (q0 <= robot.upper))
    references_ok = (jnp.all(jnp.isfinite(refs.q_d)) & jnp.all(jnp.isfinite(refs.qd_d))
                     & jnp.all(jnp.isfinite(pl.qd_plus)) & in_limits)
    surface_ok = jnp.abs(jnp.asarray(scenario.gamma_deg, dtype)) < 60.0
    status = run_status(scenario, params, dtype, references_ok, surface_ok, q, r, qd_max)
    return Log(
        t=t, q=q, qd=qd, theta=theta, tau_J=tau_J, dtau_J=dtau_J, r=r, q_d=refs.q_d,
        qd_d=refs.qd_d, contact_force=F, tau_cmd=tau_cmd, saturated=saturated,
        detected=detected, post=post, phase=phase,
        t_d=jnp.asarray(params.task.t_d, dtype), q_d_impact=pl.q_imp, r_b=r_b,
        status=status, plan=pl,
    )


__all__ = ["believed_robots", "closed_loop_3d", "plant_params_3d", "robots"]
