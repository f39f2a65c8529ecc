"""Cross-check of jaxmon's plant and contact dynamics against MuJoCo C and MJX.

The scenes are ``jaxmon._src.model.mjcf``'s generated MJCF (``models/panda_planar_scene.xml`` rigid,
``models/panda_planar_flexible_scene.xml`` RFJ): the same URDF inertias, the plate as a box
geom, a mocap plane as the tiltable platform, semi-implicit Euler at the plant step 1e-4 s with
explicit joint damping (``eulerdamp`` disabled), exactly ``rfj.step``'s method. Per scenario
(alpha, x_imp, beta) three checks run in jaxmon, MuJoCo C and MJX:

1. ``free``: the flexible plant (eq. 1) without contact, from the closed loop's start pose at
   rest with gravity-loaded springs, under the same motor torques
   tau(t) = g(q0) + A sin(2 pi t / T): jaxmon's ``rfj.step`` on ``simulate.plant_params``
   vs the flexible scene (rotor bodies). Both integrate the same ODE with the same method
   (MuJoCo in the coordinates (theta, q - theta), a constant linear change of coordinates
   that commutes with the Euler step), so they agree to round-off; tolerance 1e-6 rad.
   MuJoCo C runs 0.2 s (2000 steps), MJX the first ``MJX_FREE_STEPS`` steps.
2. ``impact``: the rigid plant (M + B / (1 + k_T), the planner's M_r) without gravity and
   without a controller, started ``approach`` metres before the desired impact pose with the
   planned approach velocity, straight into the surface. jaxmon integrates it with its own
   Hunt-Crossley law (``rfj.contact``); MuJoCo with its soft constraint (``CONTACT_SOLREF``).
   Compared: the time of first contact and the corner that touches first (the trajectories
   are identical before contact: tolerance one plant step), and the joint velocity once the
   contact has settled (``SETTLE`` after both corners touched) with jaxmon's impact map
   eq. (4) (``log.plan.qd_plus``, beta = 0 only: for beta != 0 the impact is sequential, not
   the simultaneous one eq. (4) models) and with jaxmon's Hunt-Crossley simulation; and the
   same run with friction (``MU_SLIDE``): jaxmon's rigid plant with its contact and friction
   laws against the same laws evaluated on MuJoCo's kinematics (round-off).
3. ``rfj_impact``: the same impact on the flexible plant (no gravity, zero motor torque): the
   link velocity after the joint oscillations (``RFJ_AFTER`` after first contact), jaxmon's
   RFJ + Hunt-Crossley vs the MuJoCo flexible scene (MuJoCo C only).

Why the velocities differ at all: eq. (4) is an instantaneous, perfectly inelastic impact;
Hunt-Crossley (k_c = 2e7 N/m^1.5, c_hc = 8 s/m) and MuJoCo's soft constraint (time constant
0.5 ms, impedance 0.99) both spread it over ~1 ms with a small rebound and penetration, during
which the plate also rotates; the tolerances below are sized on that, not on round-off.

MJX runs on the CPU in float64 (x64 is enabled by ``jaxmon crosscheck``,
:mod:`jaxmon.cli.crosscheck`; float32 is MJX's default without it), with the rigid scene's
collision pair plane-box.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import math
import os
import pathlib
import time
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import rollout

from jaxmon._src.model import planar
from jaxmon._src.model.impact_map import impact_map
from jaxmon._src.model.mjcf import platform_pose, scene_mjmodel, set_platform
from jaxmon._src.model.params import default_params
from jaxmon._src.model.robot import PLANAR_Q7, corner_jacobians, load_robot
from jaxmon._src.model.scenario import Scenario, SimConfig
from jaxmon._src.plant import rfj, rfj3d
from jaxmon._src.plant.simulate import initial_state, plant_params
from jaxmon._src.plant.trajectory import plan, planar_chain, planar_ik, planar_jacobian

#: plant step [s]
H = 1e-4
#: free motion: duration [s], torque amplitude [Nm] and period [s]; MJX steps
FREE_T = 0.2
FREE_AMP = (4.0, 3.0, 1.0)
FREE_PERIOD = 0.2
MJX_FREE_STEPS = 300
#: impact: time after both corners touched at which the settled velocity is compared [s]
SETTLE = 0.002
#: impact runs: steps (0.25 s: contact after <= 0.14 s for |beta| <= 15 deg), plot window [s]
IMPACT_STEPS = 2500
IMPACT_AFTER = 0.03
#: friction coefficient of the impact run with friction (the laws of ``jaxmon._src.plant.contact``)
MU_SLIDE = 0.3
#: flexible impact: compare the link velocity this long after first contact [s]
RFJ_AFTER = 0.15
#: default scenarios (alpha_deg, x_imp, beta_deg)
SCENARIOS = (
    (90.0, 0.3, 0.0),
    (90.0, 0.3, 5.0),
    (90.0, 0.3, -5.0),
    (70.0, 0.3, 0.0),
    (70.0, 0.3, 5.0),
)

#: tolerances (absolute) and why
TOL = {
    "free": (1e-6, "rad", "same ODE and integrator: round-off (tolerance ~ integration error)"),
    "free_mjx": (1e-6, "rad", "same ODE and integrator, MJX float64"),
    "t_contact": (H * 1.01, "s", "identical trajectories before contact: one plant step"),
    "corner": (0.0, "-", "same corner"),
    "qd_map": (2e-3, "rad/s", "instantaneous eq. (4) vs MuJoCo's ~0.3 ms soft contact + sliding"),
    "qd_hc": (1e-8, "rad/s", "same contact law and integrator on MuJoCo's kinematics: round-off"),
    "qd_fric": (1e-8, "rad/s", "same contact and friction laws and integrator on MuJoCo's "
                "kinematics: round-off"),
    "qd_mjx": (1e-6, "rad/s", "MJX vs MuJoCo C: same solver, float64"),
    "rfj_qd": (1e-8, "rad/s", "RFJ + Hunt-Crossley on the rotor scene: round-off"),
}


@dataclasses.dataclass
class Row:
    """One line of crosscheck.csv."""

    scenario: str
    quantity: str
    unit: str
    reference: str
    jaxmon: float = math.nan
    impact_map: float = math.nan
    mujoco: float = math.nan
    mujoco_hc: float = math.nan
    mjx: float = math.nan
    abs_err: float = math.nan
    rel_err: float = math.nan
    tol: float = math.nan
    passed: bool = False
    note: str = ""


def _finish(row: Row, tol_key: str, abs_err: float | None = None, over: str | None = None) -> Row:
    """Fill errors (max over the non-reference columns, or ``abs_err``) and the verdict.

    ``over``: what ``abs_err`` is the maximum over ("the run", "the trajectory"), said first in
    the note; the row's own note, if any, follows it, then the tolerance's reason.
    """
    tol, _, why = TOL[tol_key]
    ref = getattr(row, row.reference)
    others = [
        getattr(row, c)
        for c in ("jaxmon", "impact_map", "mujoco", "mujoco_hc", "mjx")
        if c != row.reference
    ]
    others = [v for v in others if not math.isnan(v)]
    err = max(abs(v - ref) for v in others) if abs_err is None else abs_err
    row.abs_err = float(err)
    row.rel_err = float(err / max(abs(ref), 1e-12))
    row.tol = tol
    row.passed = bool(np.isfinite(err) and err <= tol)
    row.note = (row.note + "; " if row.note else "") + why
    if over is not None:
        row.note = f"abs_err: max over {over}; " + row.note
    return row


def scenario_label(alpha: float, x_imp: float, beta: float) -> str:
    return f"alpha={alpha:g} x_imp={x_imp:g} beta={beta:+g}"


# --------------------------------------------------------------------------------------------
# jaxmon side
# --------------------------------------------------------------------------------------------


def _setup(alpha: float, x_imp: float, beta: float):
    """(robot, config, plan, plant params, start q0) of a scenario (float64)."""

    config = SimConfig()
    robot = load_robot("panda_planar")  # = the believed robot of the default params
    sc = Scenario(alpha_deg=alpha, x_imp=x_imp, beta_deg=beta)
    pl = plan(robot, sc, config)
    p = plant_params(robot, sc, config)
    q0 = planar_ik(planar_chain(robot), pl.P0)
    return robot, config, pl, p, jnp.asarray(q0)


def jaxmon_free(p, s0, tau):
    """jaxmon's RFJ plant under motor torques ``tau`` [N, n]: states after each step."""

    @jax.jit
    def run(p, s0, tau):
        def body(s, u):
            s = rfj.step(p, s, u, H)
            return s, s

        return jax.lax.scan(body, s0, tau)[1]

    return run(p, s0, tau)


def _no_gravity(p):
    return p._replace(pp=p.pp._replace(g=0.0 * p.pp.g))


def jaxmon_rigid_impact(p, B_theta, q0, qd0, n: int):
    """Rigid plant M + diag(B_theta) with jaxmon's Hunt-Crossley contact, no gravity, no torque.

    Returns (q [n, 3], qd [n, 3], corner penetrations [n, 2]) after each step.
    """

    @jax.jit
    def run(p, B_theta, q0, qd0):  # n is baked in (closure)
        def body(x, _):
            q, qd = x
            kin = planar.kinematics(p.pp, q)
            M = planar.mass_matrix(p.pp, q, kin) + jnp.diag(B_theta)
            hb = planar.bias_forces(p.pp, q, qd, kin)
            _, tau_ext = rfj.contact(p, q, qd, kin)
            qd = qd + H * rfj.spd_solve(M, tau_ext - hb)
            q = q + H * qd
            delta = -(planar.corners(p.pp, q) - p.surf_point) @ p.normal
            return (q, qd), (q, qd, delta)

        return jax.lax.scan(body, (q0, qd0), None, length=n)[1]

    return run(p, B_theta, q0, qd0)


def jaxmon_rfj_impact(p, s0, n: int):
    """Flexible plant, zero motor torque: (q, qd, corner penetrations) after each step."""

    @jax.jit
    def run(p, s0):
        def body(s, _):
            s = rfj.step(p, s, jnp.zeros_like(s.q), H)
            delta = -(planar.corners(p.pp, s.q) - p.surf_point) @ p.normal
            return s, (s.q, s.qd, delta)

        return jax.lax.scan(body, s0, None, length=n)[1]

    return run(p, s0)


# --------------------------------------------------------------------------------------------
# MuJoCo C side
# --------------------------------------------------------------------------------------------


def _corner_of_contacts(model, data, info) -> list[int]:
    """Corner indices (0 rear, 1 front) touching now: nearest corner site in the x-z plane."""
    out = set()
    corners = data.site_xpos[info.corner_sites][:, [0, 2]]
    for i in range(data.ncon):
        c = data.contact[i]
        if c.dist < 0:
            out.add(int(np.argmin(np.linalg.norm(corners - c.pos[[0, 2]], axis=1))))
    return sorted(out)


def hunt_crossley_qfrc(model, data, info, point_xz, normal_xz, k_c, c_hc, delta0, mu=0.0,
                       v_stick=0.01) -> np.ndarray:
    """jaxmon's contact law evaluated on MuJoCo's kinematics: qfrc [nv] of the corners.

    An independent evaluation of ``rfj.contact`` (corner positions and velocities from
    ``mj_kinematics`` / ``mj_jacSite``, the laws of ``jaxmon._src.plant.contact`` written in
    NumPy: Hunt-Crossley along the normal, regularised Coulomb friction with ``mu`` and
    ``v_stick`` along the surface's in-plane tangent), applied through ``qfrc_applied`` with
    MuJoCo's own contacts disabled.
    """
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    n3 = np.array([normal_xz[0], 0.0, normal_xz[1]])
    t3 = np.array([normal_xz[1], 0.0, -normal_xz[0]])
    P3 = np.array([point_xz[0], 0.0, point_xz[1]])
    qfrc = np.zeros(model.nv)
    jac = np.zeros((3, model.nv))
    for sid in info.corner_sites:
        mujoco.mj_jacSite(model, data, jac, None, sid)
        v = jac @ data.qvel
        delta = -(data.site_xpos[sid] - P3) @ n3
        s = delta0 * np.logaddexp(0.0, delta / delta0)
        F = k_c * s**1.5 * max(0.0, 1.0 + c_hc * -(n3 @ v))
        v_t = t3 @ v
        F_t = -mu * F * v_t / math.sqrt(v_t * v_t + v_stick * v_stick)
        qfrc += jac.T @ (n3 * F + t3 * F_t)
    return qfrc


def mujoco_run(model, info, data, n: int, ctrl: np.ndarray | None = None, hc=None):
    """``n`` mj_step calls; returns q [n, 3], qd [n, 3] after each step and, per step, the
    corners in contact at the state before it (MuJoCo detects contacts at the step's start).

    ``hc``: (point_xz, normal_xz, k_c, c_hc, delta0[, mu, v_stick]) to use jaxmon's contact law
    instead of MuJoCo's contacts (disabled then); "in contact" is then a positive penetration.
    """
    if hc is not None:
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    q, qd, touching = np.zeros((n, 3)), np.zeros((n, 3)), []
    for k in range(n):
        if ctrl is not None:
            data.ctrl[info.actuators] = ctrl[k]
        if hc is not None:
            data.qfrc_applied[:] = hunt_crossley_qfrc(model, data, info, *hc)
            n3 = np.array([hc[1][0], 0.0, hc[1][1]])
            pen = -(data.site_xpos[info.corner_sites] - np.array([hc[0][0], 0.0, hc[0][1]])) @ n3
            touching.append(sorted(np.flatnonzero(pen > 0).tolist()))
        mujoco.mj_step(model, data)
        if hc is None:
            touching.append(_corner_of_contacts(model, data, info))
        x = info.get(data)
        q[k], qd[k] = x[0], x[1]
    return q, qd, touching


# --------------------------------------------------------------------------------------------
# MJX side
# --------------------------------------------------------------------------------------------


class Mjx:
    """MJX runners with one compilation per (scene, step count)."""

    def __init__(self):
        # deferred: MJX loads only when it runs (``jaxmon crosscheck --no-mjx`` skips it)
        from mujoco import mjx

        self.jax, self.mjx = jax, mjx
        self._fns: dict = {}
        self.compile_s = 0.0
        self.run_s = 0.0
        self.steps = 0

    def run(self, model, data, n: int, ctrl: np.ndarray | None):
        """``n`` MJX steps from the MuJoCo C ``data``; (qpos, qvel, contact dist, contact pos)."""
        jax, mjx = self.jax, self.mjx
        key = (id(model), n)
        if key not in self._fns:
            mx = mjx.put_model(model)

            def f(dx, u):
                def body(dx, uk):
                    # under x64, mjx 3.17 returns int64 contact ids for int32 inputs: keep dtypes
                    dx = jax.tree.map(
                        lambda a, b: a.astype(b.dtype), mjx.step(mx, dx.replace(ctrl=uk)), dx
                    )
                    c = dx._impl.contact
                    return dx, (dx.qpos, dx.qvel, c.dist, c.pos)

                return jax.lax.scan(body, dx, u)[1]

            dx0 = mjx.put_data(model, data)
            u0 = np.zeros((n, model.nu))
            t0 = time.perf_counter()
            fn = jax.jit(f).lower(dx0, u0).compile()
            self.compile_s += time.perf_counter() - t0
            self._fns[key] = fn
        dx = mjx.put_data(model, data)
        u = np.zeros((n, model.nu)) if ctrl is None else np.asarray(ctrl, float)
        t0 = time.perf_counter()
        out = jax.block_until_ready(self._fns[key](dx, u))
        self.run_s += time.perf_counter() - t0
        self.steps += n
        return [np.asarray(x) for x in out]


def _mjx_q(info, qpos, qvel):
    if info.flexible:
        return qpos[:, info.theta_qpos] + qpos[:, info.q_qpos], qvel[:, info.theta_dof] + qvel[
            :, info.q_dof
        ]
    return qpos[:, info.q_qpos], qvel[:, info.q_dof]


def _mjx_touching(model, info, qpos_before, dist, pos) -> list[int]:
    """Corners in contact from MJX's contact arrays of one step (state before the step)."""
    d = mujoco.MjData(model)
    d.qpos[:] = qpos_before
    mujoco.mj_kinematics(model, d)
    corners = d.site_xpos[info.corner_sites][:, [0, 2]]
    out = set()
    for k in np.flatnonzero(dist < 0):
        out.add(int(np.argmin(np.linalg.norm(corners - pos[k][[0, 2]], axis=1))))
    return sorted(out)


# --------------------------------------------------------------------------------------------
# the checks
# --------------------------------------------------------------------------------------------


def _first(touching: Sequence[Sequence[int]]) -> tuple[int, list[int]]:
    for k, c in enumerate(touching):
        if c:
            return k, list(c)
    return -1, []


def _both(touching: Sequence[Sequence[int]]) -> int:
    seen: set = set()
    for k, c in enumerate(touching):
        seen |= set(c)
        if len(seen) == 2:
            return k
    return -1


@dataclasses.dataclass
class ScenarioResult:
    """Rows and traces of one scenario (traces for the plots)."""

    rows: list
    traces: dict


def check_scenario(
    alpha: float,
    x_imp: float,
    beta: float,
    use_mjx: bool = True,
    mjx_runner=None,
    rfj_impact: bool = True,
    approach: float | None = None,
) -> ScenarioResult:
    """All cross-check quantities of one scenario (see the module docstring)."""

    lab = scenario_label(alpha, x_imp, beta)
    robot, config, pl, p, q0 = _setup(alpha, x_imp, beta)
    rows: list[Row] = []
    traces: dict = {}
    runner = mjx_runner if use_mjx else None
    names = ("j2", "j4", "j6")

    # 1. free motion of the flexible plant, no contact (platform 1 m below its place)
    p_free = p._replace(surf_point=p.surf_point - jnp.array([0.0, 1.0]))
    s0 = initial_state(robot, p_free, q0)
    n_free = round(FREE_T / H)
    t = (np.arange(n_free)) * H
    g0 = np.asarray(planar.gravity(p.pp, q0))
    tau = g0 + np.outer(np.sin(2 * np.pi * t / FREE_PERIOD), FREE_AMP)
    sj = jaxmon_free(p_free, s0, jnp.asarray(tau))
    qj, thj = np.asarray(sj.q), np.asarray(sj.theta)
    mf, fi = scene_mjmodel("flexible")
    df = mujoco.MjData(mf)
    set_platform(df, fi, np.asarray(p_free.surf_point), beta * math.pi / 180)
    fi.set(df, s0.q, s0.qd, s0.theta, s0.theta_d)
    mujoco.mj_forward(mf, df)
    data_free0 = mujoco.MjData(mf)
    mujoco.mj_copyData(data_free0, mf, df)
    qm = np.zeros((n_free, 3))
    thm = np.zeros((n_free, 3))
    for k in range(n_free):
        df.ctrl[fi.actuators] = tau[k]
        mujoco.mj_step(mf, df)
        x = fi.get(df)
        qm[k], thm[k] = x[0], x[2]
    if runner is not None:
        qpos, qvel, _, _ = runner.run(mf, data_free0, MJX_FREE_STEPS, tau[:MJX_FREE_STEPS])
        qx, _ = _mjx_q(fi, qpos, qvel)
        thx = qpos[:, fi.theta_qpos]
    for i, nm in enumerate(names):
        r = Row(
            lab, f"free q_{nm}(t={FREE_T:g}s)", "rad", "jaxmon", jaxmon=qj[-1, i], mujoco=qm[-1, i]
        )
        rows.append(_finish(r, "free", np.abs(qm[:, i] - qj[:, i]).max(), over="the trajectory"))
        r = Row(
            lab,
            f"free theta_{nm}(t={FREE_T:g}s)",
            "rad",
            "jaxmon",
            jaxmon=thj[-1, i],
            mujoco=thm[-1, i],
        )
        rows.append(_finish(r, "free", np.abs(thm[:, i] - thj[:, i]).max(),
                            over="the trajectory"))
        if runner is not None:
            k = MJX_FREE_STEPS - 1
            err = max(
                np.abs(qx[:, i] - qj[: k + 1, i]).max(), np.abs(thx[:, i] - thj[: k + 1, i]).max()
            )
            r = Row(
                lab,
                f"free q_{nm}(t={MJX_FREE_STEPS * H:g}s) mjx",
                "rad",
                "jaxmon",
                jaxmon=qj[k, i],
                mujoco=qm[k, i],
                mjx=qx[k, i],
            )
            rows.append(
                _finish(r, "free_mjx", max(err, np.abs(qm[: k + 1, i] - qj[: k + 1, i]).max()),
                        over="the trajectory (q and theta)")
            )
    traces["free"] = {"t": t, "jaxmon": qj, "mujoco": qm}

    # 2. rigid impact, no gravity, no controller
    if approach is None:
        approach = 0.003 + 0.15 * abs(math.sin(beta * math.pi / 180))
    chain = planar_chain(robot)
    V = np.asarray(pl.V_imp)
    P_s = np.asarray(pl.P_imp) - approach * V / np.linalg.norm(V)
    q_s = planar_ik(chain, jnp.asarray(P_s))
    qd_s = jnp.linalg.solve(planar_jacobian(chain, q_s), jnp.asarray(V))

    params = default_params(config)
    t_fly = approach / float(params.task.speed)
    n_imp = IMPACT_STEPS  # one length for all scenarios: one MJX compilation
    B_theta = robot.B / (1.0 + params.control.k_T)
    p0 = _no_gravity(p)
    qj, qdj, dj = (np.asarray(x) for x in jaxmon_rigid_impact(p0, B_theta, q_s, qd_s, n_imp))
    # jaxmon "touching" at the state before step k: penetration of state k - 1 (state 0 = start)
    pen = np.vstack(
        [np.asarray(-(planar.corners(p.pp, q_s) - p.surf_point) @ p.normal)[None], dj[:-1]]
    )
    touch_j = [sorted(np.flatnonzero(pk > 0).tolist()) for pk in pen]
    mr, ri = scene_mjmodel("rigid")
    mr.opt.gravity[:] = 0.0
    dr = mujoco.MjData(mr)
    set_platform(dr, ri, np.asarray(p.surf_point), beta * math.pi / 180)
    ri.set(dr, q_s, qd_s)
    mujoco.mj_forward(mr, dr)
    data_imp0 = mujoco.MjData(mr)
    mujoco.mj_copyData(data_imp0, mr, dr)
    qm, qdm, touch_m = mujoco_run(mr, ri, dr, n_imp)
    kj, cj = _first(touch_j)
    km, cm = _first(touch_m)
    cols = {"jaxmon": kj * H, "mujoco": km * H}
    if runner is not None:
        qpos, qvel, dist, cpos = runner.run(mr, data_imp0, n_imp, None)
        qx, qdx = _mjx_q(ri, qpos, qvel)
        qpos_before = np.vstack([data_imp0.qpos[None], qpos[:-1]])
        touch_x = [
            _mjx_touching(mr, ri, qpos_before[k], dist[k], cpos[k]) if np.any(dist[k] < 0) else []
            for k in range(n_imp)
        ]
        kx, cx = _first(touch_x)
        cols["mjx"] = kx * H
    rows.append(_finish(Row(lab, "t_first_contact", "s", "jaxmon", **cols), "t_contact"))
    rows[-1].note = f"from {approach * 1e3:.1f} mm before the impact pose"
    code = lambda c: float(c[0]) if len(c) == 1 else 2.0
    ccols = {"jaxmon": code(cj), "mujoco": code(cm)}
    if runner is not None:
        ccols["mjx"] = code(cx)
    rows.append(
        _finish(Row(lab, "first_corner", "0 rear / 1 front / 2 both", "jaxmon", **ccols), "corner")
    )
    # the same run with jaxmon's Hunt-Crossley law on MuJoCo's kinematics
    hc = (
        np.asarray(p.surf_point),
        np.asarray(p.normal),
        float(p.k_c),
        float(p.c_hc),
        float(p.delta0),
    )
    mh, hi = scene_mjmodel("rigid")
    mh.opt.gravity[:] = 0.0
    dh = mujoco.MjData(mh)
    hi.set(dh, q_s, qd_s)
    _, qdh, _ = mujoco_run(mh, hi, dh, n_imp, hc=hc)
    # and with friction: the corners slide along the surface once landed (alpha != 90: the
    # approach has a tangential component), and the law stops or slows them
    p_f = p0._replace(mu=jnp.asarray(MU_SLIDE, p0.k_c.dtype))
    qdjf = np.asarray(jaxmon_rigid_impact(p_f, B_theta, q_s, qd_s, n_imp)[1])
    mh2, hi2 = scene_mjmodel("rigid")
    mh2.opt.gravity[:] = 0.0
    dh2 = mujoco.MjData(mh2)
    hi2.set(dh2, q_s, qd_s)
    _, qdhf, _ = mujoco_run(mh2, hi2, dh2, n_imp, hc=hc + (MU_SLIDE, float(p.v_stick)))
    fric_effect = float(np.abs(qdjf[-1] - qdj[-1]).max())
    # settled velocity: SETTLE after both corners touched (MuJoCo soft contact)
    kb = _both(touch_m)
    ks = min(kb + round(SETTLE / H), n_imp - 1) if kb >= 0 else n_imp - 1
    JN = np.einsum(
        "d,cdn->cn", np.asarray(p.normal), np.asarray(planar.corner_jacobians(p.pp, qm[km - 1]))
    )
    qd_map, _ = impact_map(
        robot, jnp.asarray(qm[km - 1]), jnp.asarray(qdm[km - 1]), jnp.asarray(JN), B_theta
    )
    vn_in = JN @ qdm[km - 1]
    JN_end = np.einsum(
        "d,cdn->cn", np.asarray(p.normal), np.asarray(planar.corner_jacobians(p.pp, qj[-1]))
    )
    vn_out = JN_end @ qdj[-1]
    for i, nm in enumerate(names):
        r = Row(
            lab,
            f"qd_{nm} end of impact run, Hunt-Crossley",
            "rad/s",
            "jaxmon",
            jaxmon=qdj[-1, i],
            mujoco_hc=qdh[-1, i],
        )
        rows.append(_finish(r, "qd_hc", np.abs(qdh[:, i] - qdj[:, i]).max(), over="the run"))
        r = Row(
            lab,
            f"qd_{nm} end of impact run, Hunt-Crossley + friction mu {MU_SLIDE:g}",
            "rad/s",
            "jaxmon",
            jaxmon=qdjf[-1, i],
            mujoco_hc=qdhf[-1, i],
            note=f"friction moves the final qd by up to {fric_effect:.3g} rad/s",
        )
        rows.append(_finish(r, "qd_fric", np.abs(qdhf[:, i] - qdjf[:, i]).max(), over="the run"))
        if beta == 0.0:
            r = Row(
                lab,
                f"qd_{nm} jump vs eq. (4) (t_both + {SETTLE * 1e3:g} ms)",
                "rad/s",
                "impact_map",
                impact_map=float(qd_map[i]),
                jaxmon=qdj[ks, i],
                mujoco=qdm[ks, i],
            )
            if runner is not None:
                r.mjx = qdx[ks, i]
            jv = r.jaxmon
            r.jaxmon = math.nan  # shown below, not compared: Hunt-Crossley rebounds
            rows.append(_finish(r, "qd_map"))
            r.jaxmon = jv
            rows[-1].note = (
                "eq. (4) at the pre-contact state (plan's log.plan.qd_plus "
                f"{float(pl.qd_plus[i]):+.5f}"
                f", qd_minus {float(qdm[km - 1, i]):+.5f}); jaxmon = Hunt-Crossley, not compared: "
                f"it rebounds, corner normal speeds {vn_in[0]:+.3f},{vn_in[1]:+.3f} -> "
                f"{vn_out[0]:+.3f},{vn_out[1]:+.3f} m/s; " + rows[-1].note
            )
        if runner is not None:
            err = np.abs(qdx[:, i] - qdm[:, i]).max()
            r = Row(
                lab,
                f"qd_{nm} soft contact mjx vs C (t_both + {SETTLE * 1e3:g} ms)",
                "rad/s",
                "mujoco",
                mujoco=qdm[ks, i],
                mjx=qdx[ks, i],
            )
            rows.append(_finish(r, "qd_mjx", err, over="the run"))
    traces["impact"] = {
        "t": np.arange(1, n_imp + 1) * H,
        "k_contact": kj,
        "jaxmon": qdj,
        "mujoco": qdm,
        "mujoco_hc": qdh,
        "mjx": qdx if runner is not None else None,
        "qd_plus": np.asarray(qd_map) if beta == 0 else None,
    }

    # 3. flexible impact, zero motor torque, no gravity: jaxmon's RFJ vs the rotor scene
    if rfj_impact:
        n_rfj = round((t_fly * 1.5 + 0.003 + RFJ_AFTER) / H)
        s0 = initial_state(robot, p0, q_s)._replace(qd=qd_s, theta_d=qd_s)
        qj, qdj, dj = (np.asarray(x) for x in jaxmon_rfj_impact(p0, s0, n_rfj))
        mf.opt.gravity[:] = 0.0
        df = mujoco.MjData(mf)
        fi.set(df, s0.q, s0.qd, s0.theta, s0.theta_d)
        qm, qdm, _ = mujoco_run(mf, fi, df, n_rfj, hc=hc)
        for i, nm in enumerate(names):
            r = Row(
                lab,
                f"rfj qd_{nm} after oscillations (t = {n_rfj * H:.3f} s), Hunt-Crossley",
                "rad/s",
                "jaxmon",
                jaxmon=qdj[-1, i],
                mujoco_hc=qdm[-1, i],
            )
            rows.append(_finish(r, "rfj_qd", np.abs(qdm[:, i] - qdj[:, i]).max(), over="the run"))
        traces["rfj"] = {"t": np.arange(1, n_rfj + 1) * H, "jaxmon": qdj, "mujoco_hc": qdm}
    return ScenarioResult(rows, traces)


# --------------------------------------------------------------------------------------------
# The 7-joint Panda: the 3-D plant (jaxmon._src.plant.rfj3d) against the 7-joint scenes
# --------------------------------------------------------------------------------------------

#: default 7-joint scenarios (alpha_deg, x_imp, beta_deg, gamma_deg); eq. (4) is compared where
#: the plate lands flat (beta = gamma = 0), the frictional slide everywhere
SCENARIOS_3D = (
    (90.0, 0.3, 0.0, 0.0),
    (70.0, 0.3, 0.0, 0.0),
    (90.0, 0.3, 4.0, 6.0),
)
#: free motion torque amplitudes [Nm] of the 7 joints
FREE_AMP_3D = (3.0, 4.0, 2.0, 3.0, 1.0, 1.0, 0.5)
#: frictional slide: duration [s]
SLIDE_T = 0.05
TOL.update({
    "free3d": (1e-6, "rad", "same ODE and integrator on the 7-joint rotor scene: round-off"),
    "free3d_mjx": (1e-6, "rad", "same ODE and integrator, MJX float64, 7-joint rotor scene"),
    "qd_map3d": (2e-3, "rad/s", "instantaneous eq. (4), four corners (rank 3) vs MuJoCo's soft "
                 "contact"),
    "qd_fric3d": (1e-8, "rad/s", "same contact and friction laws and integrator on MuJoCo's "
                  "7-joint kinematics: round-off"),
})  # fmt: skip


def panda_state(q3, qd3=None) -> tuple[np.ndarray, np.ndarray]:
    """The 7-joint (q, qd) of the planar configuration of the planar (q, qd): joints 1, 3, 5 at
    0, joint 7 at the planar task's value, at rest out of the plane."""
    q3 = np.asarray(q3, float)
    qd3 = np.zeros(3) if qd3 is None else np.asarray(qd3, float)
    q = np.array([0.0, q3[0], 0.0, q3[1], 0.0, q3[2], PLANAR_Q7])
    return q, np.array([0.0, qd3[0], 0.0, qd3[1], 0.0, qd3[2], 0.0])


def contact_qfrc_3d(model, data, info, point, normal, k_c, c_hc, delta0, mu, v_stick):
    """jaxmon's contact laws (``rfj3d.contact``) on MuJoCo's kinematics, written in NumPy: the
    generalised force [nv] of every corner's Hunt-Crossley force and regularised friction."""
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    n = np.asarray(normal, float)
    qfrc = np.zeros(model.nv)
    jac = np.zeros((3, model.nv))
    for sid in info.corner_sites:
        mujoco.mj_jacSite(model, data, jac, None, sid)
        v = jac @ data.qvel
        delta = -(data.site_xpos[sid] - point) @ n
        s = delta0 * np.logaddexp(0.0, delta / delta0)
        F = k_c * s**1.5 * max(0.0, 1.0 - c_hc * (n @ v))
        v_t = v - (n @ v) * n
        F_t = -mu * F * v_t / math.sqrt(v_t @ v_t + v_stick * v_stick)
        qfrc += jac.T @ (n * F + F_t)
    return qfrc


def _touching_3d(data, info) -> list[int]:
    """Corners (0 .. 3) touching now in MuJoCo's own contacts: the nearest corner site."""
    out = set()
    corners = data.site_xpos[info.corner_sites]
    for i in range(data.ncon):
        c = data.contact[i]
        if c.dist < 0:
            out.add(int(np.argmin(np.linalg.norm(corners - c.pos, axis=1))))
    return sorted(out)


@jax.jit
def _rfj3d_scan(robot, p, s0, tau):
    def body(s, u):
        s = rfj3d.step(robot, p, s, u, H)
        return s, (s.q, s.qd)

    return jax.lax.scan(body, s0, tau)[1]


def _rfj3d_run(robot, p, s0, tau):
    """rfj3d.step under ``tau`` [N, n]: (q, qd) after each step, NumPy (one compilation per
    length of ``tau``, shared by the scenarios)."""
    return [np.asarray(x) for x in _rfj3d_scan(robot, p, s0, tau)]


def check_panda(alpha: float, x_imp: float, beta: float, gamma: float,
                mjx_runner: Mjx | None = None) -> ScenarioResult:
    """The 7-joint checks of one scenario: free motion of the flexible plant (also against MJX
    when ``mjx_runner`` is given), the velocity jump against eq. (4) with four corners (flat
    landings), a landing and slide with friction."""
    lab = scenario_label(alpha, x_imp, beta) + f" gamma={gamma:+g}"
    robot3, config, pl, p3, _ = _setup(alpha, x_imp, beta)
    robot = load_robot("panda")
    params = default_params(config)
    w = params.world
    names = tuple(f"j{i}" for i in range(1, 8))
    rows: list[Row] = []
    deg = math.pi / 180
    n_vec = np.asarray(rfj3d.surface_normal(beta * deg, gamma * deg))
    sp = np.asarray(p3.surf_point)
    point = np.array([sp[0], 0.0, sp[1]])

    def plant(point, normal, mu=0.0):
        return rfj3d.PlantParams(robot.B, robot.K, robot.D, jnp.asarray(point),
                                 jnp.asarray(normal), w.k_c, w.c_hc, w.delta0,
                                 jnp.asarray(mu, w.k_c.dtype), w.v_stick)  # fmt: skip

    # 1. free motion of the flexible plant from the start pose, no contact
    q0, _ = panda_state(planar_ik(planar_chain(robot3), pl.P0))
    p_free = plant(point - np.array([0.0, 0.0, 1.0]), [0.0, 0.0, 1.0])
    s0 = rfj3d.rest_state(robot, p_free, jnp.asarray(q0))
    n_free = round(FREE_T / H)
    t = np.arange(n_free) * H
    g0 = np.asarray(rfj3d.gravity_3d(robot, jnp.asarray(q0)))
    tau = g0 + np.outer(np.sin(2 * np.pi * t / FREE_PERIOD), FREE_AMP_3D)
    qj, _ = _rfj3d_run(robot, p_free, s0, jnp.asarray(tau))
    mf, fi = scene_mjmodel("flexible", robot="panda")
    df = mujoco.MjData(mf)
    fi.set(df, *(np.asarray(x) for x in s0))
    mujoco.mj_forward(mf, df)
    if mjx_runner is not None:  # MJX from the same MuJoCo state, the same torques
        n_x = min(MJX_FREE_STEPS, n_free)
        u = np.zeros((n_x, mf.nu))
        u[:, fi.actuators] = tau[:n_x]
        qpos, qvel, _, _ = mjx_runner.run(mf, df, n_x, u)
        qx, _ = _mjx_q(fi, qpos, qvel)
    qm = np.zeros((n_free, 7))
    for k in range(n_free):
        df.ctrl[fi.actuators] = tau[k]
        mujoco.mj_step(mf, df)
        qm[k] = fi.get(df)[0]
    for i, nm in enumerate(names):
        r = Row(lab, f"free q_{nm}(t={FREE_T:g}s)", "rad", "jaxmon", jaxmon=qj[-1, i],
                mujoco=qm[-1, i])
        rows.append(_finish(r, "free3d", np.abs(qm[:, i] - qj[:, i]).max(), over="the trajectory"))
        if mjx_runner is not None:
            k = n_x - 1
            r = Row(lab, f"free q_{nm}(t={n_x * H:g}s) mjx", "rad", "jaxmon", jaxmon=qj[k, i],
                    mujoco=qm[k, i], mjx=qx[k, i])
            err = max(np.abs(qx[:, i] - qj[:n_x, i]).max(), np.abs(qm[:n_x, i] - qj[:n_x, i]).max())
            rows.append(_finish(r, "free3d_mjx", err, over="the trajectory (MJX and MuJoCo C)"))

    # the approach: 3 mm (plus the tilt's share) before the planned impact pose, the planned
    # approach velocity; the planar task's at gamma = 0, joints 1, 3, 5, 7 at rest
    chain = planar_chain(robot3)
    V = np.asarray(pl.V_imp)
    approach = 0.003 + 0.15 * abs(math.sin(beta * deg)) + 0.1 * abs(math.sin(gamma * deg))
    q3 = planar_ik(chain, jnp.asarray(np.asarray(pl.P_imp) - approach * V / np.linalg.norm(V)))
    qd3 = np.linalg.solve(np.asarray(planar_jacobian(chain, q3)), V)
    q_s, qd_s = panda_state(q3, qd3)
    B_theta = np.asarray(robot.B) / (1.0 + float(params.control.k_T))

    # 2. the velocity jump against eq. (4): rigid scene (M + B / (1 + k_T)), no gravity, MuJoCo's
    #    soft contact; flat landings only (four corners at once: rank-3 normal constraints)
    if beta == 0.0 and gamma == 0.0:
        mr, ri = scene_mjmodel("rigid", robot="panda")
        mr.opt.gravity[:] = 0.0
        dr = mujoco.MjData(mr)
        set_platform(dr, ri, sp, 0.0)
        ri.set(dr, q_s, qd_s)
        mujoco.mj_forward(mr, dr)
        k_all, pre = -1, None
        for k in range(IMPACT_STEPS):
            before = ri.get(dr)
            mujoco.mj_step(mr, dr)
            touch = _touching_3d(dr, ri)
            if pre is None and touch:
                pre = before
            if len(touch) == 4:
                k_all = k
                break
        for _ in range(round(SETTLE / H)):
            mujoco.mj_step(mr, dr)
        qd_after = ri.get(dr)[1]
        q_pre, qd_pre = (np.asarray(x) for x in pre)
        JN = np.einsum("d,cdn->cn", n_vec, np.asarray(corner_jacobians(robot, jnp.asarray(q_pre))))
        qd_map, _ = impact_map(robot, jnp.asarray(q_pre), jnp.asarray(qd_pre), jnp.asarray(JN),
                               jnp.asarray(B_theta))
        for i, nm in enumerate(names):
            r = Row(lab, f"qd_{nm} jump vs eq. (4), four corners (t_all + {SETTLE * 1e3:g} ms)",
                    "rad/s", "impact_map", impact_map=float(qd_map[i]), mujoco=qd_after[i])
            rows.append(_finish(r, "qd_map3d"))
            rows[-1].note = (f"all four corners touching {k_all + 1} steps after the start; "
                             f"qd_minus {qd_pre[i]:+.5f}; " + rows[-1].note)

    # 3. the landing and slide with friction on the tilted plane: flexible scene with MuJoCo's
    #    contacts off and jaxmon's laws on its kinematics, gravity on, the motors holding g(q_s)
    p_f = plant(point, n_vec, MU_SLIDE)
    s_s = rfj3d.rest_state(robot, p_f, jnp.asarray(q_s))._replace(
        qd=jnp.asarray(qd_s), theta_d=jnp.asarray(qd_s))
    n_sl = round(SLIDE_T / H)
    tau = np.tile(np.asarray(rfj3d.gravity_3d(robot, jnp.asarray(q_s))), (n_sl, 1))
    _, qdj = _rfj3d_run(robot, p_f, s_s, jnp.asarray(tau))
    ms, si = scene_mjmodel("flexible", robot="panda")
    ms.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    ds = mujoco.MjData(ms)
    si.set(ds, *(np.asarray(x) for x in s_s))
    mujoco.mj_forward(ms, ds)
    qdm = np.zeros((n_sl, 7))
    f_max = 0.0
    for k in range(n_sl):
        ds.ctrl[si.actuators] = tau[k]
        ds.qfrc_applied[:] = contact_qfrc_3d(ms, ds, si, point, n_vec, float(w.k_c),
                                             float(w.c_hc), float(w.delta0), MU_SLIDE,
                                             float(w.v_stick))  # fmt: skip
        mujoco.mj_step(ms, ds)
        qdm[k] = si.get(ds)[1]
        if k % 10 == 0:
            F, _, _ = rfj3d.contact(robot, p_f, jnp.asarray(si.get(ds)[0]), jnp.asarray(qdm[k]))
            f_max = max(f_max, float(np.max(np.asarray(F))))
    for i, nm in enumerate(names):
        r = Row(lab, f"qd_{nm} landing and slide, friction mu {MU_SLIDE:g} (t = {SLIDE_T:g} s)",
                "rad/s", "jaxmon", jaxmon=qdj[-1, i], mujoco_hc=qdm[-1, i],
                note=f"largest corner force {f_max:.0f} N")
        rows.append(_finish(r, "qd_fric3d", np.abs(qdm[:, i] - qdj[:, i]).max(), over="the run"))
    return ScenarioResult(rows, {})


# --------------------------------------------------------------------------------------------
# sweep benchmark: MuJoCo C rollout
# --------------------------------------------------------------------------------------------


def mujoco_rollout_rate(
    n_scenarios: int = 64,
    duration: float = 0.05,
    nthread: int | None = None,
    seed: int = 0,
    return_states: bool = False,
) -> dict:
    """Plant scenario-steps per second of MuJoCo C on the rigid contact scene, all cores.

    Builds the rigid planar scene (gravity on, plate-platform contact), draws ``n_scenarios``
    scenarios on the paper's grid (alpha 60..120 deg, x_imp 0.2..0.4 m, beta -10..10 deg), each
    started ``approach`` = 0.02 m before its impact pose with the planned approach velocity
    and the platform placed per scenario (mocap pose in the initial state), and steps them all
    with ``mujoco.rollout`` for ``duration`` s at the plant step 1e-4 s under zero motor torque.

    Returns:
        dict: rate (scenario-steps/s, timed run after a warm-up run), n_scenarios, nstep,
        nthread, wall_s, final_state_finite; with ``return_states`` also states
        [n_scenarios, nstep, 7] (time, qpos, qvel), models and initial_states (memory: 56 bytes
        per scenario-step).
    """


    if n_scenarios < 1 or duration <= 0:
        raise ValueError("mujoco_rollout_rate: need n_scenarios >= 1 and duration > 0")
    nthread = nthread or os.cpu_count() or 1
    model, info = scene_mjmodel("rigid")
    rng = np.random.default_rng(seed)
    alpha = rng.uniform(60, 120, n_scenarios)
    x_imp = rng.uniform(0.2, 0.4, n_scenarios)
    beta = rng.uniform(-10, 10, n_scenarios)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS  # what rollout's initial_state holds
    d = mujoco.MjData(model)
    states = np.zeros((n_scenarios, mujoco.mj_stateSize(model, spec)))
    models = []
    pbody = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "platform")
    for i in range(n_scenarios):
        robot, config, pl, p, _ = _setup(alpha[i], x_imp[i], beta[i])
        chain = planar_chain(robot)
        V = np.asarray(pl.V_imp)
        q = planar_ik(chain, jnp.asarray(np.asarray(pl.P_imp) - 0.02 * V / np.linalg.norm(V)))
        qd = np.linalg.solve(np.asarray(planar_jacobian(chain, q)), V)
        mujoco.mj_resetData(model, d)
        info.set(d, np.asarray(q), qd)
        mujoco.mj_getState(model, d, states[i], spec)
        # the platform pose per scenario: the mocap body's default pose in a model copy (rollout
        # resets mocap_pos / mocap_quat from body_pos / body_quat)
        mi = copy.copy(model)
        mi.body_pos[pbody], mi.body_quat[pbody] = platform_pose(
            np.asarray(p.surf_point), beta[i] * math.pi / 180
        )
        models.append(mi)
    nstep = max(1, round(duration / model.opt.timestep))
    datas = [mujoco.MjData(model) for _ in range(nthread)]
    ctrl = np.zeros((n_scenarios, nstep, model.nu))
    with rollout.Rollout(nthread=nthread) as r:
        r.rollout(models, datas, states, ctrl, nstep=nstep)  # warm-up (thread pool)
        t0 = time.perf_counter()
        st, _ = r.rollout(models, datas, states, ctrl, nstep=nstep)
        wall = time.perf_counter() - t0
    out = dict(
        rate=n_scenarios * nstep / wall,
        n_scenarios=n_scenarios,
        nstep=nstep,
        nthread=nthread,
        wall_s=wall,
        final_state_finite=bool(np.all(np.isfinite(st[:, -1]))),
    )
    if return_states:
        out.update(states=st, models=models, initial_states=states)
    return out


# --------------------------------------------------------------------------------------------
# plots, CSV
# --------------------------------------------------------------------------------------------

CSV_FIELDS = [f.name for f in dataclasses.fields(Row)]


def write_csv(rows: Sequence[Row], path: pathlib.Path) -> None:
    """crosscheck.csv: one row per quantity and scenario."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_FIELDS)
        for r in rows:
            vals = []
            for k in CSV_FIELDS:
                v = getattr(r, k)
                vals.append(
                    ""
                    if isinstance(v, float) and math.isnan(v)
                    else (f"{v:.10g}" if isinstance(v, float) else v)
                )
            w.writerow(vals)


def plot_impact(label: str, traces: dict, path: pathlib.Path) -> None:
    """Joint velocities through the impact: jaxmon (Hunt-Crossley), MuJoCo C, MJX (rigid plant)."""
    # deferred: matplotlib only when plotting; no pyplot: no backend chosen for the caller
    from matplotlib.figure import Figure

    tr = traces["impact"]
    t0 = tr["k_contact"] * H
    t = (tr["t"] - t0) * 1e3
    w = (t > -3) & (t < IMPACT_AFTER * 1e3)
    fig = Figure(figsize=(6.5, 6.5))
    axes = fig.subplots(3, 1, sharex=True)
    for i, ax in enumerate(axes):
        ax.plot(t[w], tr["jaxmon"][w, i], "k-", lw=1.5, label="jaxmon (Hunt-Crossley)")
        ax.plot(t[w], tr["mujoco"][w, i], "C0--", lw=1.2, label="MuJoCo C")
        if tr["mjx"] is not None:
            ax.plot(t[w], tr["mjx"][w, i], "C1:", lw=1.5, label="MJX")
        if tr["qd_plus"] is not None:
            ax.axhline(tr["qd_plus"][i], color="C3", lw=0.8, label="eq. (4)")
        ax.set_ylabel(f"qd joint {2 * i + 2} [rad/s]")
        ax.grid(alpha=0.3)
    axes[0].set_title(f"rigid plant, impact, {label}", fontsize=9)
    axes[0].legend(fontsize=7, loc="best")
    axes[-1].set_xlabel("time from first contact [ms]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)

