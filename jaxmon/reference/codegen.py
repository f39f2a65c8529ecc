"""Generated straight-line code for the NumPy reference observer's terms (the 1 kHz hot path).

For n <= 7, NumPy's per-call overhead (~1 us) dominates any batched formulation, so the
observer's (M qd, C^T qd, g) are computed by plain-float code generated once per robot at load
(:func:`generate_momentum_terms`, called by :class:`jaxmon.reference.robot.RobotModel`): a
body-frame recursion (velocities outwards, subtree momenta and gravity wrenches inwards),
unrolled over the joints, with the model's constants inlined and zero terms dropped (the
Panda's joint rotations are mostly 0 / +-1). Constants within 1e-14 of 0 or +-1 in the joint
rotations and offsets are snapped to them (the URDF's cos(pi/2) = 6e-17); this changes results
by ~1e-16 relative. Checked against the NumPy recursions of :mod:`jaxmon.reference.robot` and
against Pinocchio (tests/reference/test_robot.py).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from jaxmon.reference.robot import RobotModel

def _snap(x: float, tol: float = 1e-14) -> float:
    for v in (0.0, 1.0, -1.0):
        if abs(x - v) < tol:
            return v
    return float(x)


class _Code:
    """Emits straight-line float code; a value is a variable name or the literal '0.0'."""

    def __init__(self) -> None:
        self.lines: list[str] = []
        self.k = 0

    @staticmethod
    def comb(terms) -> str:
        """Expression for sum(coef * var) over (coef, var) terms, dropping zeros."""
        out = []
        for coef, var in terms:
            if var == "0.0" or coef == 0.0:
                continue
            if coef == 1.0:
                out.append(f"+ {var}")
            elif coef == -1.0:
                out.append(f"- {var}")
            elif coef > 0:
                out.append(f"+ {coef!r} * {var}")
            else:
                out.append(f"- {-coef!r} * {var}")
        if not out:
            return "0.0"
        e = " ".join(out)
        return e[2:] if e.startswith("+") else "-" + e[2:]

    @staticmethod
    def mul(a: str, b: str) -> str:
        return "0.0" if "0.0" in (a, b) else f"{a} * {b}"

    def let(self, expr: str) -> str:
        if expr == "0.0" or expr.isidentifier():  # zeros and plain aliases need no variable
            return expr
        name = f"x{self.k}"
        self.k += 1
        self.lines.append(f"{name} = {expr}")
        return name

    def vec(self, exprs) -> list[str]:
        return [self.let(e) for e in exprs]

    def rz_t(self, x: list[str], c: str, s: str) -> list[str]:
        """Rz(q)^T x."""
        m = self.mul
        return self.vec(
            [
                self.comb([(1.0, m(c, x[0])), (1.0, m(s, x[1]))]),
                self.comb([(1.0, m(c, x[1])), (-1.0, m(s, x[0]))]),
                x[2],
            ]
        )

    def rz(self, x: list[str], c: str, s: str) -> list[str]:
        """Rz(q) x."""
        m = self.mul
        return self.vec(
            [
                self.comb([(1.0, m(c, x[0])), (-1.0, m(s, x[1]))]),
                self.comb([(1.0, m(s, x[0])), (1.0, m(c, x[1]))]),
                x[2],
            ]
        )

    def matvec(self, A, x: list[str]) -> list[str]:
        return self.vec([self.comb([(A[r][j], x[j]) for j in range(3)]) for r in range(3)])

    def cross_cv(self, a, x: list[str]) -> list[list]:
        """Terms of a x x (a constant)."""
        return [
            [(a[1], x[2]), (-a[2], x[1])],
            [(a[2], x[0]), (-a[0], x[2])],
            [(a[0], x[1]), (-a[1], x[0])],
        ]


def generate_momentum_terms(robot: RobotModel):
    """Compile ``f(q, qd) -> (M qd, C^T qd, g)`` (tuples of floats) for ``robot``."""
    n = robot.n
    cd = _Code()
    L = cd.lines
    qs = [f"q{i}" for i in range(n)]
    L.append(f"{', '.join(qs)}, = q")
    L.append(f"{', '.join('qd' + str(i) for i in range(n))}, = qd")
    for i in range(n):
        L.append(f"c{i} = cos(q{i}); s{i} = sin(q{i})")
    A = [[[_snap(x) for x in row] for row in robot.A[i]] for i in range(n)]
    P = [[_snap(x) for x in robot.pf[i]] for i in range(n)]
    w = ["0.0"] * 3
    v = ["0.0"] * 3
    # gravity as a fictitious base acceleration a_0 = -g (its subtree wrench gives g(q))
    L.extend(f"a{r} = {-float(x)!r}" for r, x in enumerate(robot.g_vec) if x != 0.0)
    g = [f"a{r}" if x != 0.0 else "0.0" for r, x in enumerate(robot.g_vec)]
    body = []
    for i in range(n):
        c, s = f"c{i}", f"s{i}"
        AT = [[A[i][j][r] for j in range(3)] for r in range(3)]
        # v at joint i's origin: v + w x p = v - p x w
        u = cd.vec(
            [
                cd.comb([(1.0, v[r])] + [(-a, b) for a, b in t])
                for r, t in enumerate(cd.cross_cv(P[i], w))
            ]
        )
        w = cd.rz_t(cd.matvec(AT, w), c, s)
        w[2] = cd.let(cd.comb([(1.0, w[2]), (1.0, f"qd{i}")]))
        v = cd.rz_t(cd.matvec(AT, u), c, s)
        g = cd.rz_t(cd.matvec(AT, g), c, s)
        m = float(robot.mass[i])
        h = (robot.mass[i] * robot.com[i]).tolist()
        cc = robot.com[i]
        J = (robot.Ic[i] + robot.mass[i] * (cc @ cc * np.eye(3) - np.outer(cc, cc))).tolist()
        # body momentum about its origin: l = m v + w x h = m v - h x w; k = J w + h x v
        lin = cd.vec(
            [
                cd.comb([(m, v[r])] + [(-a, b) for a, b in t])
                for r, t in enumerate(cd.cross_cv(h, w))
            ]
        )
        ang = cd.vec(
            [
                cd.comb([(J[r][j], w[j]) for j in range(3)] + t)
                for r, t in enumerate(cd.cross_cv(h, v))
            ]
        )
        # gravity wrench I a_g = (h x a_g; m a_g)
        fl = cd.vec([cd.comb([(m, g[r])]) for r in range(3)])
        fa = cd.vec([cd.comb(t) for t in cd.cross_cv(h, g)])
        body.append((w, v, lin, ang, fl, fa))
    out_p, out_ct, out_g = [None] * n, [None] * n, [None] * n
    K = Lm = N = F = None
    for i in reversed(range(n)):
        w, v, lin, ang, fl, fa = body[i]
        if K is None:
            K, Lm, N, F = ang, lin, fa, fl
        else:
            K = cd.vec([cd.comb([(1.0, a), (1.0, b)]) for a, b in zip(K, ang)])
            Lm = cd.vec([cd.comb([(1.0, a), (1.0, b)]) for a, b in zip(Lm, lin)])
            N = cd.vec([cd.comb([(1.0, a), (1.0, b)]) for a, b in zip(N, fa)])
            F = cd.vec([cd.comb([(1.0, a), (1.0, b)]) for a, b in zip(F, fl)])
        out_p[i] = K[2]
        out_g[i] = N[2]
        # (C^T qd)_i = (v_i x S_i) . H_i with S_i = (e_z; 0) in body i's frame
        out_ct[i] = cd.let(
            cd.comb(
                [
                    (1.0, cd.mul(w[1], K[0])),
                    (-1.0, cd.mul(w[0], K[1])),
                    (1.0, cd.mul(v[1], Lm[0])),
                    (-1.0, cd.mul(v[0], Lm[1])),
                ]
            )
        )
        if i == 0:
            break
        c, s = f"c{i}", f"s{i}"
        # to the parent's frame: rotate by A Rz(q_i), shift moments by the joint offset
        K, Lm, N, F = (cd.matvec(A[i], cd.rz(x, c, s)) for x in (K, Lm, N, F))
        K = cd.vec([cd.comb([(1.0, K[r])] + t) for r, t in enumerate(cd.cross_cv(P[i], Lm))])
        N = cd.vec([cd.comb([(1.0, N[r])] + t) for r, t in enumerate(cd.cross_cv(P[i], F))])
    L.append(f"return ({', '.join(out_p)},), ({', '.join(out_ct)},), ({', '.join(out_g)},)")
    src = "def momentum_terms(q, qd):\n" + "".join(f"    {ln}\n" for ln in L)
    ns = {"cos": math.cos, "sin": math.sin}
    exec(compile(src, f"<momentum_terms {robot.name}>", "exec"), ns)  # noqa: S102
    fn = ns["momentum_terms"]
    fn.source = src
    return fn
