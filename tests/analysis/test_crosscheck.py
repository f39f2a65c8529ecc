"""Cross-check against MuJoCo C: the scene, the plant, the contact (the command, its MJX run
included: tests/cli/test_crosscheck.py)."""


import mujoco
import numpy as np
import pytest
from jaxmon.models import read_toml

from jaxmon._src.analysis import crosscheck as cc
from jaxmon._src.model.mjcf import SCENE_FILES, SCENE_KINDS, scene_mjmodel, scene_xml


@pytest.mark.parametrize("kind", SCENE_KINDS)
def test_scene_files_up_to_date(kind):
    """models/*.xml are what the generator writes (regenerate: python -m jaxmon._src.model.mjcf)."""
    assert SCENE_FILES[kind].read_text() == scene_xml(kind)


def test_scene_mass_matrix_matches_jaxmon(planar):
    from jaxmon._src.model import planar as pl

    q = np.array([0.3, -2.0, 2.0])
    Mj = np.asarray(pl.mass_matrix(planar.pp, q))
    B = np.asarray(planar.B)
    m, info = scene_mjmodel("rigid", from_file=True)
    d = mujoco.MjData(m)
    info.set(d, q, np.zeros(3))
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    k_T = read_toml("closed_loop.toml")["control"]["k_T"]
    np.testing.assert_allclose(M, Mj + np.diag(B / (1.0 + k_T)), atol=1e-12)  # apparent B
    m, info = scene_mjmodel("flexible", from_file=True)
    d = mujoco.MjData(m)
    info.set(d, q, np.zeros(3), q, np.zeros(3))
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    # (theta, phi = q - theta) coordinates: M_x = T^T blockdiag(B, M) T; rotor masses 1e-12
    T = np.zeros((6, 6))
    T[:3, info.theta_dof] = np.eye(3)
    T[3:, info.theta_dof] = np.eye(3)
    T[3:, info.q_dof] = np.eye(3)
    Mb = np.zeros((6, 6))
    Mb[:3, :3], Mb[3:, 3:] = np.diag(B), Mj
    np.testing.assert_allclose(M, T.T @ Mb @ T, atol=1e-10)


@pytest.fixture(scope="module")
def tilted():
    return cc.check_scenario(90.0, 0.3, 5.0, use_mjx=False)


def test_mujoco_c_quantities_inside_tolerance(tilted):
    bad = [(r.quantity, r.abs_err, r.tol) for r in tilted.rows if not r.passed]
    assert not bad, bad
    by = {r.quantity: r for r in tilted.rows}
    # measured: free motion and Hunt-Crossley runs agree to ~1e-13 (same ODE and integrator)
    assert by["free q_j6(t=0.2s)"].abs_err < 1e-10
    (rfj6,) = [r for q, r in by.items()
               if q.startswith("rfj qd_j6 after oscillations") and q.endswith("Hunt-Crossley")]
    assert rfj6.abs_err < 1e-9
    # friction on MuJoCo's kinematics: round-off too, and it does act on the run
    fric = [r for q, r in by.items() if "+ friction" in q]
    assert len(fric) == 3 and all(r.abs_err < 1e-9 for r in fric), fric
    effect = float(fric[0].note.split("up to ")[1].split(" rad/s")[0])
    assert effect > 1e-3, fric[0].note
    # beta = +5 deg: the front corner touches first, at the same plant step in both
    assert by["first_corner"].jaxmon == by["first_corner"].mujoco == 1.0
    assert by["t_first_contact"].abs_err == 0.0


def test_rollout_rate_runs():
    """mujoco.rollout (2 threads) steps every scenario exactly as a plain mj_step loop on that
    scenario's own model does (the independent reference: platform pose, initial state), the
    scenarios differ and move, and the rate is the timed run's scenario-steps per second."""
    n = 3
    out = cc.mujoco_rollout_rate(n_scenarios=n, duration=0.002, nthread=2, return_states=True)
    st, models, s0 = out["states"], out["models"], out["initial_states"]
    assert out["nstep"] == 20 and out["final_state_finite"] and st.shape[:2] == (n, 20)
    assert out["rate"] == pytest.approx(n * out["nstep"] / out["wall_s"])
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    assert len({tuple(s) for s in s0}) == n  # three different scenarios
    for i in range(n):
        m = models[i]
        d = mujoco.MjData(m)
        mujoco.mj_resetData(m, d)
        mujoco.mj_setState(m, d, s0[i], spec)
        ref = np.empty_like(st[i])
        for k in range(out["nstep"]):
            mujoco.mj_step(m, d)
            mujoco.mj_getState(m, d, ref[k], spec)
        np.testing.assert_array_equal(st[i], ref)
        assert d.time == pytest.approx(out["nstep"] * m.opt.timestep)
        assert np.abs(d.qvel).max() > 0.05 and not np.allclose(d.qpos, s0[i][1 : 1 + m.nq])




@pytest.mark.slow  # 7-joint scans and MuJoCo steps in Python (~25 s); .ci/run
@pytest.mark.parametrize("scenario", [(90.0, 0.3, 0.0, 0.0), (90.0, 0.3, 4.0, 6.0)])
def test_panda_quantities_inside_tolerance(scenario):
    """The 7-joint checks: free motion and the frictional slide to round-off, the four-corner
    eq. (4) against MuJoCo's soft contact where the plate lands flat."""
    res = cc.check_panda(*scenario)
    bad = [(r.quantity, r.abs_err, r.tol) for r in res.rows if not r.passed]
    assert not bad, bad
    by = {r.quantity: r for r in res.rows}
    assert by["free q_j1(t=0.2s)"].abs_err < 1e-10
    slide = [r for q, r in by.items() if "landing and slide" in q]
    assert len(slide) == 7 and max(r.abs_err for r in slide) < 1e-9
    jumps = [r for q, r in by.items() if "jump vs eq. (4), four corners" in q]
    assert len(jumps) == (7 if scenario[2:] == (0.0, 0.0) else 0)
    # the landing loads the plate: the largest corner force is in the notes
    assert float(slide[0].note.split("largest corner force ")[1].split(" N")[0]) > 50.0


@pytest.mark.slow  # MJX compiles the 7-joint flexible scene (~20 s) and runs 300 steps; .ci/run
def test_panda_free_motion_matches_mjx():
    """MJX (float64) on the 7-joint flexible scene against jaxmon's rfj3d and MuJoCo C: the free
    motion under the same torques agrees to round-off (measured 7.5e-15 rad over 30 ms)."""
    res = cc.check_panda(90.0, 0.3, 0.0, 0.0, mjx_runner=cc.Mjx())
    rows = [r for r in res.rows if r.quantity.endswith(" mjx")]
    assert len(rows) == 7
    for r in rows:
        assert r.passed and r.abs_err < 1e-10, (r.quantity, r.abs_err)
