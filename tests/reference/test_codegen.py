"""jaxmon.reference.codegen, the observer's generated straight-line (M qd, C^T qd, g): against
the reference's own CRBA and world-frame gravity, C^T qd against a central difference of the
kinetic energy (C^T qd = dT/dq, T = 1/2 qd^T M(q) qd), the scaling in qd, a changed plate
mass reaching the generated constants, and the code's form (straight-line, snapped constants)."""

from __future__ import annotations

import re

import numpy as np
import pytest

import jaxmon.reference.robot as rr
from jaxmon.reference.codegen import generate_momentum_terms

MODELS = [("panda_planar", "flat"), ("panda", "flat"), ("panda", None)]


def _rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-12))


def test_fast_terms_speed_shape():
    robot = rr.load_robot("panda")
    f = rr.fast_momentum_terms(robot)
    p, ct, g = f([0.1] * 7, [0.2] * 7)
    assert len(p) == len(ct) == len(g) == 7 and isinstance(p[0], float)
    assert "def momentum_terms" in f.source


@pytest.mark.parametrize(("name", "ee"), MODELS)
def test_generated_terms_against_crba_gravity_and_energy(name, ee):
    robot = rr.load_robot(name, ee)
    f = generate_momentum_terms(robot)
    rng = np.random.default_rng(3)
    for _ in range(4):
        q, qd = rng.uniform(-2.0, 2.0, robot.n), rng.normal(0, 1.5, robot.n)
        p, ct, g = (np.array(v) for v in f(q.tolist(), qd.tolist()))
        assert _rel(p, rr.mass_matrix(robot, q) @ qd) <= 1e-12
        assert _rel(g, rr.gravity(robot, q)) <= 1e-12
        # C^T qd = dT/dq: central differences of T, truncation O(h^2) ~ 1e-10 relative
        h = 1e-5
        dT = []
        for j in range(robot.n):
            e = np.zeros(robot.n)
            e[j] = h
            Tp = 0.5 * qd @ np.array(f((q + e).tolist(), qd.tolist())[0])
            Tm = 0.5 * qd @ np.array(f((q - e).tolist(), qd.tolist())[0])
            dT.append((Tp - Tm) / (2 * h))
        assert _rel(ct, dT) <= 1e-8
        # M qd linear and C^T qd quadratic in qd, g independent of it
        p2, ct2, g2 = (np.array(v) for v in f(q.tolist(), (-2.5 * qd).tolist()))
        assert _rel(p2, -2.5 * p) <= 1e-13 and _rel(ct2, 6.25 * ct) <= 1e-13
        np.testing.assert_array_equal(g2, g)


def test_the_plate_mass_reaches_the_constants():
    base = rr.load_robot("panda_planar")
    heavy = rr.load_robot("panda_planar", plate_mass=2.0)
    q, qd = np.array([0.3, -2.0, 2.2]), np.array([0.2, -0.4, 0.6])
    fb, fh = generate_momentum_terms(base), generate_momentum_terms(heavy)
    gb, gh = np.array(fb(q, qd)[2]), np.array(fh(q, qd)[2])
    assert _rel(gh, rr.gravity(heavy, q)) <= 1e-12 and not np.allclose(gh, gb)
    assert fb.source != fh.source


def test_straight_line_code_with_snapped_constants():
    for name in ("panda_planar", "panda"):
        src = rr.fast_momentum_terms(rr.load_robot(name)).source
        assert src.startswith("def momentum_terms(q, qd):")
        assert not re.search(r"\b(for|while|if|import|np\.)\b", src)  # plain float arithmetic
        # the URDF's cos(pi/2) = 6e-17 and its kind are snapped to 0 (dropped), never inlined
        lits = [abs(float(x)) for x in re.findall(r"(?<![\w.])\d+\.\d*(?:e-?\d+)?", src)]
        assert lits and min(v for v in lits if v > 0) > 1e-14
    short = len(rr.fast_momentum_terms(rr.load_robot("panda_planar")).source)
    assert short < len(rr.fast_momentum_terms(rr.load_robot("panda")).source)
