"""The NumPy reference robot model against Pinocchio and against the JAX model
(jaxmon._src.model.robot)."""

from __future__ import annotations

import ast
import pathlib
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest

import jaxmon.reference.robot as rr

MODELS = [("panda_planar", "flat"), ("panda_planar", None), ("panda", "flat"), ("panda", None)]
ROOT = pathlib.Path(__file__).resolve().parents[2]
N_CONF = 5


def rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-12))


@pytest.fixture(scope="module", params=MODELS, ids=lambda p: f"{p[0]}-{p[1]}")
def pair(request):
    """(reference model, Pinocchio model + data, plate frame id, plate offset) for one model."""
    name, ee = request.param
    robot = rr.load_robot(name, ee)
    full = pin.buildModelFromUrdf(str(rr.panda_urdf()))
    q_ref = pin.neutral(full)
    lock = []
    for jn, v in robot.locked.items():
        jid = full.getJointId(jn)
        q_ref[full.joints[jid].idx_q] = v
        lock.append(jid)
    model = pin.buildReducedModel(full, lock, q_ref)
    assert [model.names[i] for i in range(1, model.njoints)] == list(robot.joint_names)
    if ee == "flat":
        from jaxmon.models import read_toml

        plate = read_toml("flat_end_effector.toml")
        fr = model.frames[model.getFrameId(plate["parent"])]
        inertia = pin.Inertia(plate["mass"], np.array(plate["center"]), np.diag(plate["inertia"]))
        model.inertias[fr.parentJoint] = model.inertias[fr.parentJoint] + fr.placement.act(inertia)
        key = "corners_planar" if name == "panda_planar" else "corners_full"
        fid, center, corners = model.getFrameId("panda_hand"), plate["center"], plate[key]
    else:
        fid, center, corners = model.getFrameId("panda_link8"), [0.0, 0.0, 0.0], []
    return robot, model, model.createData(), fid, np.array(center), np.array(corners)


def _confs(n: int, seed: int = 7):
    rng = np.random.default_rng(seed)
    for _ in range(N_CONF):
        yield rng.uniform(-2.0, 2.0, n), rng.normal(0, 1.5, n), rng.normal(0, 3.0, n)


def test_dynamics_vs_pinocchio(pair):
    robot, model, data, *_ = pair
    for q, qd, qdd in _confs(robot.n):
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        assert rel(rr.mass_matrix(robot, q), M) <= 1e-9
        assert rel(rr.gravity(robot, q), pin.computeGeneralizedGravity(model, data, q)) <= 1e-9
        C = pin.computeCoriolisMatrix(model, data, q, qd)
        assert rel(rr.coriolis_matrix(robot, q, qd), C) <= 1e-9
        assert rel(rr.coriolis_transpose_qd(robot, q, qd), C.T @ qd) <= 1e-9
        assert rel(rr.momentum(robot, q, qd), M @ qd) <= 1e-9
        assert rel(rr.bias_forces(robot, q, qd), pin.rnea(model, data, q, qd, 0 * qd)) <= 1e-9
        assert (
            rel(rr.inverse_dynamics(robot, q, qd, qdd), pin.rnea(model, data, q, qd, qdd)) <= 1e-9
        )
        p, ct, g = rr.momentum_terms(robot, q, qd)
        p2, ct2, g2 = rr._momentum_terms_np(robot, q, qd)  # the world-frame NumPy identities
        assert rel(p, p2) <= 1e-12 and rel(ct, ct2) <= 1e-12 and rel(g, g2) <= 1e-12


def _point_jac(J, oMf, x):
    """Linear Jacobian of the point x (frame coordinates) from a LOCAL_WORLD_ALIGNED frame J."""
    return J[:3] - pin.skew(oMf.act(x) - oMf.translation) @ J[3:]


def test_kinematics_vs_pinocchio(pair):
    robot, model, data, fid, center, corners = pair
    for q, _, _ in _confs(robot.n, seed=3):
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        oMf = data.oMf[fid]
        pos, R = rr.ee_pose(robot, q)
        assert rel(R, oMf.rotation) <= 1e-9
        assert rel(pos, oMf.act(center)) <= 1e-9
        x, z, phi = rr.planar_pose(robot, q)
        assert (x, z) == pytest.approx((pos[0], pos[2]), abs=1e-15)
        assert phi == pytest.approx(np.arctan2(oMf.rotation[2, 0], oMf.rotation[0, 0]), abs=1e-12)
        pin.computeJointJacobians(model, data, q)
        J = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)  # [v_origin; w]
        Jee = np.vstack([_point_jac(J, oMf, center), J[3:]])
        assert rel(rr.ee_jacobian(robot, q), Jee) <= 1e-9
        if len(corners):
            pts = np.array([oMf.act(c) for c in corners])
            assert rel(rr.corner_positions(robot, q), pts) <= 1e-9
            Jc = np.array([_point_jac(J, oMf, c) for c in corners])
            assert rel(rr.corner_jacobians(robot, q), Jc) <= 1e-9
        else:
            assert rr.corner_positions(robot, q).shape == (0, 3)


def test_vs_jax_model(pair):
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxmon as jm

    robot = pair[0]
    J = jm.load_robot(robot.name, robot.end_effector)
    assert J.joint_names == robot.joint_names and J.locked_dict == robot.locked
    for a in ("B", "K", "D"):
        np.testing.assert_array_equal(getattr(robot, a), np.asarray(getattr(J, a)))
    # eager (no jit: compiling C's jacfwd for n = 7 costs more than running it); 2 configurations
    for q, qd, qdd in list(_confs(robot.n, seed=11))[:2]:
        pairs = [
            (rr.mass_matrix(robot, q), jm.mass_matrix(J, q)),
            (rr.gravity(robot, q), jm.gravity(J, q)),
            (rr.coriolis_matrix(robot, q, qd), jm.coriolis_matrix(J, q, qd)),
            (rr.coriolis_transpose_qd(robot, q, qd), jm.coriolis_transpose_qd(J, q, qd)),
            (rr.inverse_dynamics(robot, q, qd, qdd), jm.inverse_dynamics(J, q, qd, qdd)),
            (rr.planar_pose(robot, q), jm.planar_pose(J, q)),
            (rr.ee_pose(robot, q)[0], jm.ee_pose(J, q)[0]),
            (rr.ee_pose(robot, q)[1], jm.ee_pose(J, q)[1]),
            (rr.ee_jacobian(robot, q), jm.ee_jacobian(J, q)),
        ]
        if robot.n_c:
            pairs += [
                (rr.corner_positions(robot, q), jm.corner_positions(J, q)),
                (rr.corner_jacobians(robot, q), jm.corner_jacobians(J, q)),
            ]
        for i, (a, b) in enumerate(pairs):
            assert rel(a, b) <= 1e-10, i


def test_properties(pair):
    robot = pair[0]
    for q, qd, _ in _confs(robot.n, seed=5):
        M = rr.mass_matrix(robot, q)
        np.testing.assert_allclose(M, M.T, atol=1e-14)
        assert np.linalg.eigvalsh(M).min() > 0
        C = rr.coriolis_matrix(robot, q, qd)
        h = 1e-6  # dM/dt by a central difference along qd
        Mdot = (rr.mass_matrix(robot, q + h * qd) - rr.mass_matrix(robot, q - h * qd)) / (2 * h)
        S = Mdot - 2 * C
        assert np.abs(S + S.T).max() <= 1e-7 * np.abs(Mdot).max()
        np.testing.assert_allclose(
            C @ qd + rr.gravity(robot, q), rr.bias_forces(robot, q, qd), rtol=0, atol=1e-11
        )


def test_planar_model_stays_in_plane():
    robot = rr.load_robot("panda_planar")
    assert robot.planar and robot.n == 3 and robot.n_c == 2
    assert robot.locked["panda_joint7"] == pytest.approx(np.pi / 4)
    assert all(robot.locked[f"panda_joint{i}"] == 0.0 for i in (1, 3, 5))
    q = np.array([0.3, -1.9, 2.0])
    c = rr.corner_positions(robot, q)
    np.testing.assert_allclose(c[:, 1], 0.0, atol=1e-12)  # corners in the x-z plane
    J = rr.corner_jacobians(robot, q)
    np.testing.assert_allclose(J[:, 1, :], 0.0, atol=1e-12)
    phi = rr.planar_pose(robot, q)[2]
    d = c[1] - c[0]
    assert phi == pytest.approx(np.arctan2(d[2], d[0]), abs=1e-12)  # plate x axis angle


def test_bad_input():
    with pytest.raises(ValueError, match="allowed: 'panda', 'panda_planar'"):
        rr.load_robot("ur5")
    with pytest.raises(ValueError, match="end_effector"):
        rr.load_robot("panda", "round")
    robot = rr.load_robot("panda_planar")
    with pytest.raises(ValueError, match=r"q has shape \(7,\).*\(3,\)"):
        rr.mass_matrix(robot, np.zeros(7))
    with pytest.raises(ValueError, match="qd has shape"):
        rr.coriolis_matrix(robot, np.zeros(3), np.zeros((3, 1)))


def test_reference_imports_no_jax():
    """Static: no module under jaxmon/reference imports jax or non-reference jaxmon code (but
    jaxmon.models, the standard-library reader of the shared model files)."""
    paths = [*(ROOT / "jaxmon" / "reference").glob("*.py"), ROOT / "models" / "__init__.py"]
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            for m in names:
                assert m.split(".")[0] not in ("jax", "jaxlib", "equinox"), (path, m)
                if m.split(".")[0] == "jaxmon":
                    assert m.startswith(("jaxmon.reference", "jaxmon.models")), (path, m)


def test_reference_runs_without_jax():
    """Dynamic: the reference package, loaded without jaxmon/__init__.py, never loads jax."""
    code = f"""
import sys, types
pkg = types.ModuleType("jaxmon"); pkg.__path__ = [{str(ROOT / "jaxmon")!r}]
sys.modules["jaxmon"] = pkg
import numpy as np
import jaxmon.reference as ref
r = ref.load_robot("panda_planar")
ref.mass_matrix(r, np.zeros(3)); ref.coriolis_matrix(r, np.zeros(3), np.ones(3))
t = np.arange(50) * 1e-3; x = np.zeros((50, 3))
ref.run_monitor(ref.load_tuning("fig7a"), t, x, x, x, x, 0.02, np.zeros(3), 1.0)
ref.momentum_observer(r, 50.0, t, x, x, x, x)
bad = [m for m in sys.modules if m.split(".")[0] in ("jax", "jaxlib")]
assert not bad, bad
print("ok")
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
