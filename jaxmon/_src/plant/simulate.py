"""One scenario's closed loop (Sec. III-A, IV-A) as ONE ``lax.scan`` of a pure 1 kHz step.

Each 1 kHz step k (time t_k = k dt):

1. sensors: q, qd, theta, tau_J = K (theta - q) of the true plant (+ seeded Gaussian noise when
   the scenario asks; dtau_J = K (thd - qd) noise-free);
2. momentum observer eq. (6)-(7) -> r_k (nominal model), detector eq. (8)-(9);
3. phase: post-impact from the first detected impact on (reference spreading);
4. impedance controller on the phase's reference -> tau_cmd; joint torque control -> tau_act;
5. the RFJ plant with Hunt-Crossley contact, ``substeps`` semi-implicit Euler steps with
   tau_act held (zero-order hold) from t_k to t_{k+1}.

The log holds the sensor samples at t_k (what a robot would record) and the true contact forces.
``simulate`` is jit- and vmap-able in the scenario; ``SimConfig`` is static.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxmon._src import perf
from jaxmon._src.model import planar
from jaxmon._src.model.params import Params, astype, planar_params, resolve, validate
from jaxmon._src.model.robot import Robot, load_robot
from jaxmon._src.model.scenario import DEG, Scenario, SimConfig
from jaxmon._src.monitor.detector import detector_init, detector_step
from jaxmon._src.monitor.monitor import MonitorOutput, run_monitor
from jaxmon._src.monitor.observer import observer_init, observer_step
from jaxmon._src.plant import rfj
from jaxmon._src.plant.contact import surface_normal_xz
from jaxmon._src.plant.control import (
    contact_wrench,
    impedance,
    lies_flat,
    limit_torque,
    switch_mode,
    torque_control,
)
from jaxmon._src.plant.simlog import (
    DIVERGED_QD,
    STATUS_DIVERGED,
    STATUS_INVALID,
    STATUS_NAMES,
    STATUS_OK,
    Log,
    run_status,
    sensor_noise,
)
from jaxmon._src.plant.simulate3d import closed_loop_3d
from jaxmon._src.plant.trajectory import plan, planar_chain, planar_ik, references
from jaxmon._src.pytree import is_traced


class _Carry(NamedTuple):
    plant: rfj.PlantState
    obs: object
    det: object
    phase: jax.Array  # control.Phase
    t_first: jax.Array  # time of the first detected impact (inf before)
    # [2] re-anchoring of the post-impact reference's (x, z), set in POST's first t_anchor
    x_shift: jax.Array
    t_post: jax.Array  # time the controller entered POST (inf before)
    tau_last: jax.Array  # [n] the joint torque command sent one step earlier (limited)


def believed_robot(robot: Robot, params: Params, config: SimConfig) -> Robot:
    """The robot as its software believes it (``params.believed``): planner, controller and
    observer use this one."""
    b = params.believed
    return robot.replace(B=b.B, K=b.K, D=b.D, pp=planar_params(robot.pp, b, config.robot))


def plant_params(
    robot: Robot, scenario: Scenario, config: SimConfig, params: Params | None = None
) -> rfj.PlantParams:
    """The TRUE plant of a scenario (``params.world``): the world's B, K (times the scenario's
    K_scale), D and plate, its contact constants (k_c times k_contact_scale; friction mu,
    v_stick), the surface through the desired impact point with inclination beta, raised by
    surface_dz + z_offset."""
    params = resolve(params, config)
    w = params.world
    dt = config.jdtype
    beta = jnp.asarray(scenario.beta_deg, dt) * DEG
    point = jnp.stack([
        params.task.x_origin + jnp.asarray(scenario.x_imp, dt),
        params.task.z_imp + w.surface_dz + jnp.asarray(scenario.z_offset, dt),
    ])  # fmt: skip
    return rfj.PlantParams(
        pp=planar_params(robot.pp, w.robot, config.robot),
        B=w.robot.B,
        K=w.robot.K * jnp.asarray(scenario.K_scale, dt),
        D=w.robot.D,
        surf_point=point,
        normal=surface_normal_xz(beta),
        k_c=w.k_c * jnp.asarray(scenario.k_contact_scale, dt),
        c_hc=jnp.asarray(w.c_hc, dt),
        delta0=w.delta0,
        mu=w.mu,
        v_stick=w.v_stick,
    )


def initial_state(robot: Robot, p: rfj.PlantParams, q0: jax.Array) -> rfj.PlantState:
    """At rest at q0 with the springs pre-loaded by gravity: K (theta - q) = g(q)."""
    g0 = planar.gravity(p.pp, q0)
    z = jnp.zeros_like(q0)
    return rfj.PlantState(q0, z, q0 + g0 / p.K, z)


def config_robot(config: SimConfig) -> Robot:
    """The robot model of ``config.robot`` in the config's float dtype (the URDF's, before
    ``Params.believed`` / ``Params.world`` replace its joint model)."""
    return load_robot(config.robot).astype(config.jdtype)


@functools.partial(jax.jit, static_argnames=("config",))
def closed_loop(scenario: Scenario, config: SimConfig, params: Params | None = None) -> Log:
    """One scenario's closed loop as one ``lax.scan``: the jittable core of ``jm.simulate``.

    Pure in every argument: jit it, ``jax.vmap`` it over a batch of scenarios or of ``Params``,
    ``jax.grad`` through it. Nothing is checked here (``jm.simulate`` checks concrete input
    first); a bad value shows in the returned log's ``status`` (``STATUS_NAMES``: ``invalid``
    for infeasible input, ``diverged`` for a non-finite or runaway run).

    Args:
        scenario: the ``jm.Scenario`` (traced leaves; batch it for vmap).
        config: the static ``jm.SimConfig`` (hashable: it fixes shapes and code paths).
        params: the physical numbers, ``jm.Params`` (traced); None: ``jm.default_params(config)``.

    Returns:
        The scenario's 1 kHz ``Log``.
    """
    if config.robot == "panda":
        return closed_loop_3d(scenario, config, params)
    params = resolve(params, config)
    params = astype(params, config.jdtype)
    robot0 = config_robot(config)
    robot = believed_robot(robot0, params, config)  # the nominal model: plan, control, observer
    dtype = config.jdtype
    chain = planar_chain(robot)
    n, N = robot.n, config.n_steps
    t = jnp.arange(N, dtype=dtype) * config.dt
    pl = plan(robot, scenario, config, params)
    refs = references(robot, pl, t, params.task)
    pparams = plant_params(robot0, scenario, config, params)
    q0 = planar_ik(chain, pl.P0)
    state0 = initial_state(robot, pparams, q0)

    noise, _ = sensor_noise(scenario, N, n, dtype, config.sensor_noise)

    ctl, mon = params.control, params.monitor
    K_O = mon.K_O
    r_b = jnp.broadcast_to(mon.r_b, (n,))
    h = config.plant_dt
    B_theta = robot.B / (1.0 + ctl.k_T)  # the motors as the torque loop shows them
    cc_static = planar.chain_consts(load_robot(config.robot).pp)
    cc_model = planar.with_last_body(cc_static, robot.pp)  # believed
    cc_true = planar.with_last_body(cc_static, pparams.pp)  # world
    half_length = 0.5 * abs(cc_static.corners[-1][0] - cc_static.corners[0][0])
    w_robot = params.world.robot  # the arm's own torque and torque-rate limits

    def closed_loop_step(c: _Carry, xs):
        tk, ax, av, aa, px, pv, pa, nz = xs
        s = c.plant
        # 1. sensors
        tau_J_true = pparams.K * (s.theta - s.q)
        q_m = s.q + nz[0]
        qd_m = s.qd + nz[1]
        th_m = s.theta + nz[2]
        tau_J = tau_J_true + nz[3]
        dtau_J = pparams.K * (s.theta_d - s.qd)
        # model terms at the measured state, shared by observer and controller
        terms = planar.model_terms(cc_model, q_m, qd_m, chain.phi0)
        # 2. observer and detector (nominal model)
        obs, r = observer_step(
            robot, K_O, c.obs, tk, q_m, qd_m, tau_J, dtau_J,
            model_terms=(terms.M, terms.CTqd_minus_g),
        )
        det, dout = detector_step(c.det, tk, r, r_b)
        # 3. phase: ante -> interim at the first detected impact -> post once the plate lies
        #    flat (estimated from the observer's wrench, J^T F = r) or t_interim after it
        f_n, m_ext = contact_wrench(terms, r)
        flat = lies_flat(f_n, m_ext, half_length, ctl.rho_flat, ctl.f_flat)
        mode = switch_mode(ctl, c.phase, c.t_first, c.t_post, tk, dout.impact, flat)
        phase, post = mode.phase, mode.post
        # re-anchoring (control.switch_mode): the post-impact reference's (x, z) moved onto the
        # measured pose
        x_shift = jnp.where(mode.anchoring, terms.x[:2] - px[:2], c.x_shift)
        px = px.at[:2].add(x_shift)
        # 4. control
        tau_cmd = impedance(
            ctl, terms, phase, (ax, av, aa), (px, pv, pa), (f_n, m_ext), B_theta, half_length
        )
        # the arm's limits on the command (libfranka's rate limit, the joint torque limits):
        # applied with config.arm_limits, else only marked where the command is beyond them
        tau_lim, limited = limit_torque(
            tau_cmd, c.tau_last, w_robot.tau_max, w_robot.dtau_max, config.dt
        )
        if config.arm_limits:
            tau_cmd = tau_lim
        tau_act = torque_control(ctl, tau_cmd, tau_J, dtau_J)
        # 5. plant (and the contact forces at t_k)
        s_next, F_now = rfj.integrate(cc_true, pparams, s, tau_act, h, config.substeps)
        out = (q_m, qd_m, th_m, tau_J, dtau_J, r, F_now, tau_cmd, limited, dout.impact, post,
               phase, jnp.max(jnp.abs(s.qd)))
        return _Carry(s_next, obs, det, phase, mode.t_first, x_shift, mode.t_post, tau_cmd), out

    def step(c: _Carry, xs):
        # the physics' fusion barriers (jaxmon._src.perf) take the scan's time t_k: runtime,
        # unbatched
        with perf.fusion_barriers(xs[0]):
            return closed_loop_step(c, xs)

    if config.checkpoint:
        step = jax.checkpoint(step)
    carry0 = _Carry(
        state0, observer_init(n, dtype), detector_init(n, dtype), jnp.zeros((), jnp.int32),
        jnp.asarray(jnp.inf, dtype), jnp.zeros(2, dtype), jnp.asarray(jnp.inf, dtype),
        # at rest at q0 the previous command held the arm: the believed gravity torque
        planar.gravity(robot.pp, q0),
    )
    xs = (t, refs.ante_x, refs.ante_v, refs.ante_a, refs.post_x, refs.post_v, refs.post_a, noise)
    _, outs = jax.lax.scan(step, carry0, xs)
    q, qd, theta, tau_J, dtau_J, r, F, tau_cmd, saturated, detected, post, phase, qd_max = outs

    in_limits = jnp.all((refs.q_d >= robot.lower) & (refs.q_d <= robot.upper)) & jnp.all(
        (q0 >= robot.lower) & (q0 <= robot.upper)
    )
    references_ok = (jnp.all(jnp.isfinite(refs.q_d)) & jnp.all(jnp.isfinite(refs.qd_d))
                     & jnp.all(jnp.isfinite(pl.qd_plus)) & in_limits)
    surface_ok = jnp.asarray(scenario.gamma_deg, dtype) == 0  # the planar loop's surface
    status = run_status(scenario, params, dtype, references_ok, surface_ok, q, r, qd_max)
    return Log(
        t=t, q=q, qd=qd, theta=theta, tau_J=tau_J, dtau_J=dtau_J, r=r, q_d=refs.q_d, qd_d=refs.qd_d,
        contact_force=F, tau_cmd=tau_cmd, saturated=saturated, detected=detected, post=post,
        phase=phase,
        t_d=jnp.asarray(params.task.t_d, dtype),
        q_d_impact=pl.q_imp, r_b=r_b, status=status, plan=pl,
    )


def simulate(scenario: Scenario, config: SimConfig | None = None,
             params: Params | None = None) -> Log:
    """Simulate one scenario's closed loop; returns its 1 kHz ``Log``.

    Args:
        scenario: the ``jm.Scenario`` (traced).
        config: the static ``jm.SimConfig`` (default ``SimConfig()``).
        params: the physical numbers, ``jm.Params`` (traced: vmap over it, differentiate with
            respect to it, change it without a recompile); None: ``jm.default_params(config)``.

    Called with concrete values, bad scenario or params values (alpha outside (0, 180), NaN, an
    unreachable impact location, a negative stiffness) raise ``ValueError``; under jit / vmap
    nothing is raised and the log's ``status`` says ``invalid`` (2) instead, so a sweep never
    classifies such a scenario silently.
    """
    config = config or SimConfig()
    params = resolve(params, config)
    if not is_traced((scenario, params)):
        scenario.validate(config)
        validate(params, n=load_robot(config.robot).n)
        noisy = any(float(getattr(scenario, f)) > 0 for f in ("noise_q", "noise_qd", "noise_tau"))
        config = config.replace(sensor_noise=noisy)
        log = closed_loop(scenario, config, params)
        if int(log.status) == STATUS_INVALID:
            raise ValueError(
                f"scenario alpha_deg={scenario.alpha_deg}, x_imp={scenario.x_imp}, "
                f"beta_deg={scenario.beta_deg} is not feasible: its reference trajectory leaves "
                f"the {config.robot} Panda's workspace or joint limits "
                "(x_imp allowed roughly 0.15 .. 0.45 m)"
            )
        return log
    return closed_loop(scenario, config, params)


def classify(tuning, log: Log, *, max_window: int | None = None) -> MonitorOutput:
    """Algorithm 1 over a simulated log: ``jm.run_monitor`` on ``log.monitor_input()``
    (jit / vmap-able).

    Returns the ``MonitorOutput`` (``impact``, ``inst``, ``post``, ``lb``, ``ub``, ``detected``,
    ``verdict``, ``margin`` (the signed verdict margin, >= 0 iff Expected; NaN when the log's
    ``status`` is not ok), ``margin17`` ...). A log whose ``status`` is not ok should not be
    classified: a sweep reports such scenarios as diverged / invalid instead.
    """
    out = run_monitor(tuning, log.monitor_input(), max_window=max_window)
    ok = jnp.asarray(log.status) == STATUS_OK
    return out._replace(margin=jnp.where(ok, out.margin, jnp.nan))


__all__ = [
    "DIVERGED_QD", "STATUS_DIVERGED", "STATUS_INVALID", "STATUS_NAMES", "STATUS_OK", "Log",
    "believed_robot", "classify", "closed_loop", "config_robot", "initial_state", "plant_params",
    "simulate",
]
