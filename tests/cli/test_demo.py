"""``jaxmon demo``: the printed M(q) and g(q) against the NumPy reference's at the printed q (to
the 4 decimals printed), the impact map's printed result (J_N qd+ = 0, impulses >= 0, and qd+
against the reference's KKT solve), and a bad robot name as one line with exit 2."""

import re

import numpy as np
import pytest
from _cli import run_cli

import jaxmon.reference as ref


def _arrays(text: str) -> list[np.ndarray]:
    """Every bracketed numeric block of the output, in order (nested for matrices)."""
    out = []
    for block in re.findall(r"\[(?:[^\[\]]|\[[^\[\]]*\])*\]", text):
        rows = re.findall(r"\[([^\[\]]*)\]", block) if block.count("[") > 1 else [block[1:-1]]
        out.append(np.array([[float(v) for v in r.split()] for r in rows]).squeeze())
    return out


@pytest.fixture
def run_demo():
    opts = np.get_printoptions()

    def run(*argv):
        return run_cli(["demo", *argv])

    yield run
    np.set_printoptions(**opts)  # the command sets NumPy's print options for its process


def test_planar_demo_against_the_reference(run_demo):
    rc, out, err = run_demo()
    assert rc == 0, err
    assert out.startswith("robot panda_planar: active joints panda_joint2, panda_joint4, "
                          "panda_joint6")
    q, M, g, qd_minus, qd_plus, impulses, JN_qd = _arrays(out)
    robot = ref.load_robot("panda_planar")
    np.testing.assert_array_equal(q, [0.0, -1.5, 1.5])
    np.testing.assert_allclose(M, ref.mass_matrix(robot, q), rtol=0, atol=6e-5)  # 4 decimals
    np.testing.assert_allclose(g, ref.gravity(robot, q), rtol=0, atol=6e-5)
    np.testing.assert_allclose(JN_qd, 0.0, atol=1e-4)
    assert (impulses > 0).all()
    # qd+ from the reference's eq. (4) with the corners' z rows (flat surface) and B_theta = B
    J_N = ref.corner_jacobians(robot, q)[:, 2, :]
    want, _ = ref.impact_map(robot, q, qd_minus, J_N, robot.B)
    np.testing.assert_allclose(qd_plus, want, rtol=0, atol=2e-4)


def test_bad_robot_one_line(run_demo):
    rc, out, err = run_demo("--robot", "ur5")
    assert rc == 2 and out == "" and err.count("\n") == 1
    assert err.startswith("jaxmon demo: error: ") and "ur5" in err and "panda_planar" in err
