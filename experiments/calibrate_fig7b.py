"""Calibration of the simulator's free constants against the paper's Fig. 7(b) ONLY.

    python experiments/calibrate_fig7b.py [--samples N] [--seed S] [--top K] [--out DIR]
        [--local SPREAD [--around JSON] [--only NAME,NAME]] [--candidates FILE.json] [--robust]

The constants the paper leaves open (controller gains and modes, contact constants, joint
damping, detection threshold, approach speed, post-impact reference) are ``jm.Params`` leaves,
TRACED: every candidate runs through the SAME compiled closed loop (one compile for the whole
calibration), ``lax.map`` over the scenarios of a grid.

1. Search: ``--samples`` random candidates (log-uniform / uniform in the ranges of
   :data:`RANGES`, or with ``--local SPREAD`` around today's defaults, from
   ``numpy.random.default_rng(seed)``; candidate 0 is today's defaults), or
   the candidates of a JSON file (a list of ``{leaf: value}`` objects), each simulated on a
   coarse grid (alpha 60..120 step 15, x_imp 0.24 / 0.32 / 0.40, beta -6..6 step 1; noise-free)
   and classified with Tab. 1's fig7b. Score: the percentage points by which the fig7b curve
   misses the paper's (100 % Expected for |beta| <= 2, 0 % for |beta| >= 5; 3 and 4 free).
2. Check: the ``--top`` best re-run on a finer grid (alpha 60..120 step 6, x_imp 0.20..0.40 step
   0.04, beta -10..10 step 1; or with ``--check-grid paper`` the paper grid itself), scored the
   same way; the best of those is the result (equal scores: the larger worst fig7b margin,
   the smallest mu inside the band or -mu from 5 deg).

Fidelity first: a candidate is ADMISSIBLE only if it keeps the simulator's physics requirements
(``tests/integration/test_fidelity.py`` and ``tests/plant/test_simulate.py`` check the same on
their grids), here on alpha 60 / 90 / 120 x x_imp 0.2 / 0.3 x beta -10 .. 10, plus beta +-3 and
x_imp 0.4 at |beta| 10, with the plant's true corner forces: every run ok; item 1, full contact
(both corners >= 5 N to the end, lift-offs <= 2 ms) within 100 ms of the first detection for
|beta| <= 4 and 250 ms for any |beta| <= 10; item 2, at beta 0 one detection (no rebound, and on
:data:`FLAT_PAIRS`, the paper's whole alpha x x_imp range, no second detection either) and the
plate never leaves the surface; item 3, the mean post-impact velocity over t_d + 0.1 .. 0.3 s
within 5 % of eq. (4)'s (carried on by the post-impact reference, or of 10 % of the approach
velocity where that prediction is smaller: :data:`ITEM3_FLOOR`), also on FLAT_PAIRS. With
``--robust`` also ROBUST: under two model errors of 1-2 sigma of models/uncertainty.toml in the
destabilising directions (true joint damping x 0.6 with the stiffness x 1.1; and damping x 1.5,
stiffness x 0.8, motor inertia x 1.1, a plate 1.5 times heavier, a contact 2.7 times softer with
half the damping), every run of :data:`ROBUST_CASES` stays ok and, where an impact is detected,
settles (max |qd - qd_d| over the last 0.1 s at most 0.2 rad/s above the same case's without
model error, or at most 0.8 times its max over the 0.1 s before: decaying); a run whose impact
the detector misses under the model error presses on along the ante-impact reference, a slow
drift that says nothing about the loop's stability).
Inadmissible candidates are reported and never chosen.

fig7a and fig7c are classified too and written next to fig7b, never scored: they are the
held-out check. Writes into DIR (default out/calibration): ``search.csv`` and ``check.csv`` (one
row per candidate and tuning: the overrides, fig7b's score, Expected % per beta) and
``best.json`` (the chosen overrides, their scores and curves).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import pathlib
import sys
import time

import numpy as np

#: the searched leaves: (leaf or group, kind, low, high); "K_xz" / "D_xz" set K_x / D_x's x and
#: z entries together, "D_joint" scales the joint damping D of world AND believed (no model error).
#: Not searched: the interim's control.k_m and control.D_phi_free, 0 by design like
#: control.interim_tangential (the interim leaves the tangential motion and the orientation free;
#: models/closed_loop.toml)
RANGES = (
    ("K_xz", "log", 1500.0, 15000.0),
    ("D_xz", "log", 60.0, 600.0),
    ("control.K_x[2]", "log", 50.0, 400.0),
    ("control.D_x[2]", "log", 5.0, 40.0),
    ("control.f_press", "log", 10.0, 120.0),
    ("control.D_int", "log", 5.0, 400.0),
    ("control.k_m_post", "lin", 0.0, 16.0),
    ("control.rho_post", "lin", 0.0, 0.9),
    ("control.D_phi_post", "log", 0.5, 60.0),
    ("control.t_interim_min", "log", 0.005, 0.04),
    ("control.rho_flat", "lin", 0.05, 0.8),
    ("world.c_hc", "log", 9.0, 80.0),
    ("world.k_c", "log", 1e5, 1e7),
    ("monitor.r_b", "log", 1500.0, 16000.0),
    ("task.post_slide", "lin", 0.2, 1.0),
    ("task.speed", "lin", 0.2, 0.5),
    ("D_joint", "log", 0.3, 3.0),
    ("control.k_T", "log", 1.0, 25.0),
    ("control.D_t_post", "log", 60.0, 1000.0),
)
#: drawn too with --robust: the joint torque loop's derivative gain, which robustness needs
RANGES_ROBUST = (("control.k_S", "log", 0.003, 0.1),)
TUNINGS = ("fig7b", "fig7a", "fig7c")  # fig7b scored; fig7a, fig7c held out
EXPECTED = 1  # jm.Mode.Expected (checked in main)


def score_fig7b(betas: np.ndarray, pct: np.ndarray) -> float:
    """Percentage points missed against the paper's fig7b: 100 for |beta| <= 2, 0 for >= 5."""
    inside = np.abs(betas) <= 2
    outside = np.abs(betas) >= 5
    return float(np.sum(100.0 - pct[inside]) + np.sum(pct[outside]))


def sample(rng: np.random.Generator, around: dict | None = None, spread: float = 0.0,
           only: frozenset | None = None, ranges: tuple = RANGES) -> dict:
    """One random candidate: {name in ranges: value}, uniform (log-uniform for "log") in the
    range, or with ``around`` (the defaults' values) a local draw: value x exp(spread z) for
    "log" leaves, value + spread (high - low) z / 2 for "lin" ones, clipped to the range."""
    out = {}
    for name, kind, lo, hi in ranges:
        if only is not None and name not in only:
            if around is not None:
                out[name] = around[name]
            continue
        if around is None:
            u = rng.uniform()
            out[name] = (lo + (hi - lo) * u if kind == "lin"
                         else math.exp(math.log(lo) + (math.log(hi) - math.log(lo)) * u))
        else:
            z = rng.standard_normal()
            v = (around[name] * math.exp(spread * z) if kind == "log"
                 else around[name] + spread * (hi - lo) * z / 2)
            out[name] = float(min(max(v, lo), hi))
    return out


def default_values(params, ranges: tuple = RANGES) -> dict:
    """The defaults' value of every searched leaf (groups: K_x[0], D_x[0], scale 1)."""
    from jaxmon._src.model.params import get_leaf

    out = {}
    for name, _, _, _ in ranges:
        if name == "K_xz":
            out[name] = float(get_leaf(params, "control.K_x[0]"))
        elif name == "D_xz":
            out[name] = float(get_leaf(params, "control.D_x[0]"))
        elif name == "D_joint":
            out[name] = 1.0
        else:
            out[name] = float(get_leaf(params, name))
    return out


def apply(params, cand: dict):
    """The params with a candidate's values (groups expanded; ValueError for an unknown leaf)."""
    from jaxmon._src.model.params import get_leaf, set_leaf

    for name, v in cand.items():
        if name == "K_xz":
            params = set_leaf(set_leaf(params, "control.K_x[0]", v), "control.K_x[1]", v)
        elif name == "D_xz":
            params = set_leaf(set_leaf(params, "control.D_x[0]", v), "control.D_x[1]", v)
        elif name == "D_joint":
            for base in ("world.robot.D", "believed.D"):
                params = set_leaf(params, base, get_leaf(params, base) * v)
        else:
            params = set_leaf(params, name, v)
    return params


def evaluate(runner, params, cand: dict, betas: np.ndarray, B: np.ndarray) -> dict:
    import jax

    v, st, *mu = jax.tree_util.tree_map(np.asarray, runner(apply(params, cand)))
    ok = st == 0
    pct = {}
    for j, name in enumerate(TUNINGS):
        e = v[:, j] == EXPECTED
        pct[name] = np.array([100.0 * e[(B == b) & ok].mean() if ((B == b) & ok).any() else np.nan
                              for b in betas])
    worst = np.nan  # a runner without margins (the search's): no tie-break needed there
    if mu:
        mu, = mu
        inside, outside = ok & (np.abs(B) <= 2), ok & (np.abs(B) >= 5)
        # the tie-break of equal scores: fig7b's worst margin on the side the paper wants, the
        # smallest mu inside the band or the smallest -mu from 5 deg (larger: verdicts that
        # hold under more noise and model error); fig7b only, like the score
        worst = min(mu[inside].min() if inside.any() else np.inf,
                    (-mu[outside]).min() if outside.any() else np.inf)
    return {"cand": cand, "score": score_fig7b(betas, pct["fig7b"]), "pct": pct,
            "not_ok": int((~ok).sum()), "worst_margin": float(worst)}


FIDELITY_PAIRS = [(a, x, b) for a in (60.0, 90.0, 120.0) for x in (0.2, 0.3)
                  for b in (-10.0, -6.0, -4.0, -2.0, 0.0, 2.0, 4.0, 6.0, 10.0)] + [
                      (70.0, 0.3, 3.0), (110.0, 0.3, -3.0), (90.0, 0.4, -10.0), (90.0, 0.4, 10.0)]


def _batch(cases):
    """A noise-free jm.Scenario batch of (alpha, x_imp, beta) cases."""
    import jax.numpy as jnp

    import jaxmon as jm

    n = len(cases)
    z, o = jnp.zeros(n), jnp.ones(n)
    return jm.Scenario(alpha_deg=jnp.array([a for a, _, _ in cases]),
                       x_imp=jnp.array([x for _, x, _ in cases]),
                       beta_deg=jnp.array([b for _, _, b in cases]),
                       seed=jnp.zeros(n, jnp.uint32), noise_q=z, noise_qd=z, noise_tau=z,
                       z_offset=z, K_scale=o, k_contact_scale=o, gamma_deg=z)  # fmt: skip


#: item 3's relative error is taken against max(|eq. (4)'s prediction|, ITEM3_FLOOR |qd^-|): where
#: eq. (4) predicts nearly no motion after the impact (alpha ~104-108, where its mean over the
#: window crosses zero: down to 0.5 % of the approach velocity qd^-), 5 % of the prediction
#: itself is below the sensors' noise (2 mrad/s) and says nothing about the impact law
ITEM3_FLOOR = 0.1


def _post_velocity_error(lg):
    """Item 3 of one log: |mean qd - mean qd_d| over t_d + 0.1 .. 0.3 s, relative to
    max(|mean qd_d|, ITEM3_FLOOR |qd^-|) (qd_d: eq. (4)'s qd_plus carried on by the post-impact
    reference)."""
    import jax.numpy as jnp

    w = ((lg.t >= lg.t_d + 0.1 - 1e-9) & (lg.t < lg.t_d + 0.3 - 1e-9))[:, None]
    mean = lambda x: jnp.sum(jnp.where(w, x, 0.0), axis=0) / jnp.sum(w)  # noqa: E731
    scale = jnp.maximum(jnp.linalg.norm(mean(lg.qd_d)),
                        ITEM3_FLOOR * jnp.linalg.norm(lg.plan.qd_minus))
    return jnp.linalg.norm(mean(lg.qd) - mean(lg.qd_d)) / scale


def make_fidelity_runner(config):
    """jit(params -> (status, all-corners-loaded [N, T], detected [N, T], any-contact [N, T],
    post-impact velocity error [N])) over :data:`FIDELITY_PAIRS` (alpha, x_imp, beta)."""
    import jax
    import jax.numpy as jnp

    from jaxmon._src.plant.simulate import closed_loop

    n = len(FIDELITY_PAIRS)
    sc = _batch(FIDELITY_PAIRS)

    @jax.jit
    def run(p):
        def one(s):
            lg = closed_loop(s, config, p)
            F = lg.contact_force
            return (lg.status, jnp.all(F >= 5.0, axis=1), lg.detected, jnp.max(F, axis=1) > 0.5,
                    _post_velocity_error(lg))

        return jax.lax.map(one, sc, batch_size=n)

    return run


#: beta 0 over the paper's whole (alpha, x_imp) range (step 4 deg x 0.04 m): one detected impact
#: (at most two consecutive samples of its rising edge) and the plate never leaving the surface.
#: FIDELITY_PAIRS alone can miss a band of second detections 10 ms after the impact (e.g. alpha
#: 66-88, x_imp 0.34-0.40: |dr/dt| over r_b again while the impact force unloads), so this row is
#: checked on its own. Item 3 (the post-impact velocity within 5 % of eq. (4)) too: at alpha
#: 100-120 eq. (4)'s prediction is small and a tangential drift of ~1 mm/s already breaks it,
#: where the FIDELITY_PAIRS' beta-0 rows (alpha 60 / 90 / 120) need not.
FLAT_PAIRS = [(a, x, 0.0) for a in np.arange(60.0, 120.5, 4.0).tolist()
              for x in (0.2, 0.24, 0.28, 0.32, 0.36, 0.4)]


def make_flat_runner(config):
    """jit(params -> (status [N], detected [N, T], any-contact [N, T], post-impact velocity
    error [N])) over FLAT_PAIRS."""
    import jax
    import jax.numpy as jnp

    from jaxmon._src.plant.simulate import closed_loop

    sc = _batch(FLAT_PAIRS)

    @jax.jit
    def run(p):
        def one(s):
            lg = closed_loop(s, config, p)
            return (lg.status, lg.detected, jnp.max(lg.contact_force, axis=1) > 0.5,
                    _post_velocity_error(lg))

        return jax.lax.map(one, sc, batch_size=48)

    return run


def flat_violations(lrun, params, cand: dict) -> list[str]:
    """beta 0 on FLAT_PAIRS: a second detection, the plate leaving the surface, or the
    post-impact velocity more than 5 % off eq. (4)'s."""
    import jax

    status, det, touching, rel = jax.tree_util.tree_map(np.asarray, lrun(apply(params, cand)))
    t = np.arange(det.shape[1]) * 1e-3
    bad = []
    for i, _, where in _ok_cases(FLAT_PAIRS, status, bad):
        bad += _flat_violations(where, t[det[i]], touching[i], rel[i])
    return bad


def _ok_cases(cases, status, bad: list):
    """(index, beta, "alpha .. x_imp .. beta .." label) of every case whose run is ok; a run that
    is not ok is reported into ``bad`` (its other checks then say nothing) and skipped."""
    for i, (a, x, b) in enumerate(cases):
        where = f"alpha {a:g} x_imp {x:g} beta {b:g}"
        if status[i] != 0:
            bad.append(f"{where}: status {int(status[i])}")
            continue
        yield i, b, where


def _flat_violations(where: str, det_t: np.ndarray, touching: np.ndarray, rel: float) -> list[str]:
    """beta 0: detections beyond two consecutive samples of the impact's rising edge (a second
    detection, e.g. a rebound), the plate leaving the surface after its first contact, and the
    post-impact velocity error ``rel`` (item 3) above 5 %."""
    bad = []
    if not rel <= 0.05:
        bad.append(f"{where}: post-impact velocity {100 * rel:.1f} % off eq. (4)")
    if det_t.size and det_t.max() - det_t.min() > 2e-3 + 1e-9:
        bad.append(f"{where}: second detection at {det_t.tolist()}")
    k1 = int(np.argmax(touching))
    if not touching[k1 + 1:].all():
        bad.append(f"{where}: the plate left the surface")
    return bad


#: robustness: the closed loop must stay stable under model errors of 1-2 sigma of
#: models/uncertainty.toml in the destabilising directions (the world only; believed nominal)
ROBUST_CASES = [(60.0, 0.3, 0.0), (90.0, 0.3, -4.0), (120.0, 0.3, 4.0), (90.0, 0.2, 10.0),
                (90.0, 0.4, -10.0), (60.0, 0.2, -2.0)]
ROBUST_VARIANTS = (
    {"world.robot.D": 0.6, "world.robot.K": 1.1},
    {"world.robot.D": 1.5, "world.robot.K": 0.8, "world.robot.B": 1.1,
     "world.robot.plate_mass": 1.5, "world.k_c": 0.37, "world.c_hc": 0.5},
)
#: largest growth [rad/s] of max |qd - qd_d| over the last 0.1 s against the same case without
#: model error that still counts as settled (a tilted surface leaves a tail error of its own)
ROBUST_TAIL = 0.2
#: ... or settling all the same: max |qd - qd_d| over the last 0.1 s at most this fraction of its
#: max over the 0.1 s before (a decaying transient, neither growing nor a sustained oscillation).
#: The re-anchoring (t_anchor) settles the runs WITHOUT model error fast, while under model
#: error 2 the tail stays ~0.3 rad/s and decays (the plate rocking on its corners at ~25 Hz on
#: the 2.7 times softer contact, its amplitude falling ~0.7 times per 0.1 s), which the growth
#: bound alone rejects; a sustained oscillation keeps a ratio of ~1, a growing one more
ROBUST_DECAY = 0.8


def settles(err: float, err0: float, err_before: float) -> bool:
    """A model-error run's tail counts as settled: max |qd - qd_d| over the last 0.1 s ``err``
    at most ROBUST_TAIL above the same case's without model error ``err0``, or at most
    ROBUST_DECAY times its own max over the 0.1 s before, ``err_before`` (decaying); never for a
    non-finite tail."""
    return bool(math.isfinite(err)
                and (err <= ROBUST_TAIL + err0 or err <= ROBUST_DECAY * err_before))


def make_robust_runner(config):
    """jit(params -> (status [N], max |qd - qd_d| over the last 0.1 s [N], any detection [N],
    max |qd - qd_d| over the 0.1 s before [N])) over ROBUST_CASES."""
    import jax
    import jax.numpy as jnp

    from jaxmon._src.plant.simulate import closed_loop

    n = len(ROBUST_CASES)
    sc = _batch(ROBUST_CASES)

    @jax.jit
    def run(p):
        def one(s):
            lg = closed_loop(s, config, p)
            tail = lg.t >= lg.t[-1] - 0.1 + 1e-9
            before = (lg.t >= lg.t[-1] - 0.2 + 1e-9) & ~tail
            e = jnp.abs(lg.qd - lg.qd_d)
            err, err_before = (jnp.max(jnp.where(w[:, None], e, 0.0)) for w in (tail, before))
            fin = lambda x: jnp.where(jnp.isfinite(x), x, jnp.inf)  # noqa: E731
            return lg.status, fin(err), jnp.any(lg.detected), fin(err_before)

        return jax.lax.map(one, sc, batch_size=n)

    return run


def robust_violations(rrun, params, cand: dict) -> list[str]:
    """Model-error variants under which a candidate's closed loop diverges or oscillates."""
    import jax

    from jaxmon._src.model.params import get_leaf, set_leaf

    base = apply(params, cand)
    _, err0, _, _ = jax.tree_util.tree_map(np.asarray, rrun(base))  # the same cases, no model error
    bad = []
    for j, var in enumerate(ROBUST_VARIANTS):
        p = base
        for leaf, f in var.items():
            p = set_leaf(p, leaf, get_leaf(p, leaf) * f)
        status, err, detected, before = jax.tree_util.tree_map(np.asarray, rrun(p))
        for (a, x, b), st, e, e0, d, eb in zip(ROBUST_CASES, status, err, err0, detected, before):
            # an impact the detector misses under the model error leaves the ante-impact
            # reference pressing on (a slowly growing, not oscillating, tail error): the
            # monitor's matter, not the loop's stability; only status counts there
            if st != 0 or (d and not settles(e, e0, eb)):
                bad.append(f"model error {j + 1}, alpha {a:g} x_imp {x:g} beta {b:g}: "
                           f"status {int(st)}, tail |e_vel| {float(e):.3g} rad/s")
    return bad


def fidelity_violations(frun, params, cand: dict) -> list[str]:
    """The physics requirements a candidate breaks (empty: admissible)."""
    import jax

    from jaxmon._src.plant.contact_state import contact_completion

    status, loaded, det, touching, rel = jax.tree_util.tree_map(np.asarray,
                                                                frun(apply(params, cand)))
    t = np.arange(loaded.shape[1]) * 1e-3
    bad = []
    for i, b, where in _ok_cases(FIDELITY_PAIRS, status, bad):
        F = np.where(loaded[i][:, None], 10.0, 0.0).repeat(2, axis=1)  # loaded <=> both >= 5 N
        c = contact_completion(t, F, det[i])
        limit = 0.100 if abs(b) <= 4 else 0.250  # item 1
        if not (np.isfinite(c.delay) and c.delay <= limit + 1e-9 and c.longest_gap <= 2):
            bad.append(f"{where}: full contact after {c.delay:.3f} s (limit {limit:g})")
        if b == 0.0:
            bad += _flat_violations(where, t[det[i]], touching[i], rel[i])
    return bad


def edge_grid():
    """With ``--edge``, a second search grid: the paper grid's corner of shallow, far-reaching
    impacts (alpha 60..72, x_imp 0.32..0.40) at beta -2..2, a corner the coarse grid does not
    sample and where a candidate can miss inside the band (e.g. alpha 60 / x_imp 0.38 and alpha
    62 / x_imp 0.40 at beta -2; docs/calibration.md). Scored like the coarse grid (its
    betas are all inside the band: percentage points below 100)."""
    import jaxmon as jm

    return jm.Grid(np.arange(60, 72.5, 2.0), np.round(np.arange(0.32, 0.401, 0.02), 2),
                   np.arange(-2, 2.5, 1.0))


def make_runner(grid, config, margins: bool = False):
    """jit(params -> (verdicts [N, tunings], status [N][, fig7b's exact margin mu [N]])) over
    ``grid``; the margins (``margins=True``) only where the check stage breaks ties."""
    import jax
    import jax.numpy as jnp

    import jaxmon as jm
    from jaxmon._src.analysis.sweep import grid_scenarios
    from jaxmon._src.plant.simulate import closed_loop

    sc = grid_scenarios(grid, config=config)
    tus = [jm.tuning(k) for k in TUNINGS]

    @jax.jit
    def run(p):
        def one(s):
            lg = closed_loop(s, config, p)
            out = (jnp.stack([jm.classify(t, lg).verdict for t in tus]), lg.status)
            if margins:  # fig7b's exact margin (>= 0 iff Expected)
                out += (jm.margin_parts(tus[0], lg).mu,)
            return out

        return jax.lax.map(one, sc, batch_size=64)

    return run, np.asarray(sc.beta_deg)


def _write(path: pathlib.Path, rows: list[dict], betas: np.ndarray) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["candidate", "overrides", "tuning", "score_fig7b", "worst_margin_fig7b",
                    "n_not_ok", "fidelity_violations"] + [f"beta_{int(b)}" for b in betas])
        for i, r in enumerate(rows):
            for name in TUNINGS:
                w.writerow([i, json.dumps(r["cand"]), name,
                            r["score"] if name == "fig7b" else "",
                            r["worst_margin"] if name == "fig7b" else "", r["not_ok"],
                            "; ".join(r.get("violations", []))]
                           + np.round(r["pct"][name], 1).tolist())


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="out/calibration")
    p.add_argument("--samples", type=int, default=300, help="random candidates (default 300)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random candidates")
    p.add_argument("--top", type=int, default=8, help="candidates re-run on the finer grid")
    p.add_argument("--local", type=float, default=None, metavar="SPREAD",
                   help="draw the candidates around today's defaults (log-normal factor "
                        "exp(SPREAD z)) instead of uniformly over the ranges")
    p.add_argument("--around", default=None, metavar="JSON",
                   help="with --local: a {leaf: value} object that moves the centre of the local "
                        "draws away from today's defaults (e.g. '{\"control.k_T\": 10}')")
    p.add_argument("--robust", action="store_true",
                   help="also require stability under ROBUST_VARIANTS' model errors, and draw "
                        "the torque loop's derivative gain control.k_S")
    p.add_argument("--only", default=None, metavar="LEAF,LEAF",
                   help="draw only these names of RANGES (the others stay at the centre)")
    p.add_argument("--check-grid", default="fine", choices=("fine", "paper"),
                   help="grid of the check (step 2): 'fine' (default, 1386 scenarios) or the "
                        "paper grid (7161, ~5x the time per checked candidate)")
    p.add_argument("--edge", action="store_true",
                   help="also score every candidate on edge_grid(), the paper grid's corner of "
                        "shallow, far-reaching impacts that the coarse grid does not sample "
                        "(alpha 60..72 step 2 x x_imp 0.32..0.40 step 0.02 x beta -2..2)")
    p.add_argument("--candidates", default=None,
                   help="JSON list of {leaf: value} objects instead of random candidates")
    p.add_argument("--arm-limits", dest="arm_limits", action=argparse.BooleanOptionalAction,
                   default=None,
                   help="apply the arm's torque and torque-rate limits in every run "
                        "(default: jm.SimConfig's default)")
    args = p.parse_args(argv)
    ranges = RANGES + (RANGES_ROBUST if args.robust else ())
    if args.samples < 1 or args.top < 1:
        print("calibrate_fig7b: --samples and --top must be >= 1", file=sys.stderr)
        return 2
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxmon as jm
    from jaxmon._src.analysis.grids import get_grid

    assert int(jm.Mode.Expected) == EXPECTED
    config = jm.SimConfig(sensor_noise=False)
    if args.arm_limits is not None:
        config = config.replace(arm_limits=args.arm_limits)
    params = jm.default_params(config)
    if args.candidates is not None:
        try:
            cands = json.loads(pathlib.Path(args.candidates).read_text())
        except (OSError, json.JSONDecodeError) as e:
            print(f"calibrate_fig7b: --candidates {args.candidates}: {e}", file=sys.stderr)
            return 2
        if not isinstance(cands, list) or not all(isinstance(c, dict) for c in cands):
            print("calibrate_fig7b: --candidates must be a JSON list of {leaf: value} objects",
                  file=sys.stderr)
            return 2
        for c in cands:
            try:
                apply(params, c)
            except (ValueError, TypeError) as e:
                print(f"calibrate_fig7b: --candidates {json.dumps(c)}: {e}", file=sys.stderr)
                return 2
    else:
        rng = np.random.default_rng(args.seed)
        around = default_values(params, ranges) if args.local is not None else None
        centre = {}
        if args.around is not None:
            try:
                centre = json.loads(args.around)
                apply(params, centre)
            except (ValueError, TypeError) as e:
                print(f"calibrate_fig7b: --around {args.around}: {e}", file=sys.stderr)
                return 2
            if around is None:
                print("calibrate_fig7b: --around needs --local", file=sys.stderr)
                return 2
            around.update(centre)
        cands = [{}] + ([dict(centre)] if centre else []) + [
            sample(rng, around, args.local or 0.0,
                   frozenset(args.only.split(",")) if args.only else None, ranges)
            for _ in range(args.samples - 1 - (1 if centre else 0))]
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    coarse = jm.Grid(np.arange(60, 121, 15.0), (0.24, 0.32, 0.40), np.arange(-6, 6.5, 1.0))
    fine = (jm.Grid(np.arange(60, 121, 6.0), np.round(np.arange(0.2, 0.401, 0.04), 2),
                    np.arange(-10, 10.5, 1.0)) if args.check_grid == "fine" else get_grid("paper"))
    t0 = time.perf_counter()
    run, B = make_runner(coarse, config)
    edge = edge_grid() if args.edge else None
    erun, eB = make_runner(edge, config) if args.edge else (None, None)
    frun = make_fidelity_runner(config)
    lrun = make_flat_runner(config)
    rrun = make_robust_runner(config) if args.robust else None
    betas = np.asarray(coarse.beta_deg)
    rows = []
    for i, c in enumerate(cands):
        r = evaluate(run, params, c, betas, B)
        if erun is not None:
            e = evaluate(erun, params, c, np.asarray(edge.beta_deg), eB)
            r["edge_score"] = e["score"]
            r["score"] += e["score"]
        fid = fidelity_violations(frun, params, c) + flat_violations(lrun, params, c)
        rob = robust_violations(rrun, params, c) if rrun is not None else []
        r["violations"] = fid + rob
        rows.append(r)
        print(f"search {i}: score {r['score']:.1f}"
              + (f" (edge {r['edge_score']:.1f})" if erun is not None else "") + "  fig7b "
              + " ".join(f"{q:.0f}" for q in r["pct"]["fig7b"])
              + (f"  INADMISSIBLE (fidelity {len(fid)}, robust {len(rob)}: {r['violations'][0]})"
                 if r["violations"] else ""), flush=True)
    _write(out / "search.csv", rows, betas)
    admissible = [i for i in range(len(rows)) if not rows[i]["violations"]]
    if not admissible:
        print("calibrate_fig7b: no candidate keeps the fidelity requirements", file=sys.stderr)
        return 1
    best = sorted(admissible, key=lambda i: rows[i]["score"])[: args.top]
    if 0 in admissible and 0 not in best and not args.candidates:
        best.append(0)  # today's defaults, for comparison
    print(f"search: {len(rows)} candidates on {len(coarse)} scenarios in "
          f"{time.perf_counter() - t0:.0f} s; re-running the best {len(best)} on {len(fine)}",
          flush=True)
    run, B = make_runner(fine, config, margins=True)
    betas = np.asarray(fine.beta_deg)
    check = [evaluate(run, params, rows[i]["cand"], betas, B) for i in best]
    for r in check:
        r["violations"] = []
    _write(out / "check.csv", check, betas)
    win = min(check, key=lambda r: (r["score"], -r["worst_margin"]))
    result = {"overrides": win["cand"], "score_fig7b": win["score"],
              "worst_margin_fig7b": win["worst_margin"],
              "betas": betas.tolist(),
              "percent": {k: np.round(v, 1).tolist() for k, v in win["pct"].items()},
              "held_out": ["fig7a", "fig7c"], "grid": fine.as_dict(),
              # candidate 0 is today's defaults only when the candidates are drawn
              "defaults_score_fig7b": next((r["score"] for r, i in zip(check, best)
                                            if i == 0 and not args.candidates), None),
              "defaults_percent": next(({k: np.round(v, 1).tolist() for k, v in r["pct"].items()}
                                        for r, i in zip(check, best)
                                        if i == 0 and not args.candidates), None),
              "admissible": f"{len(admissible)} of {len(rows)}", "seed": args.seed,
              "samples": len(rows)}
    (out / "best.json").write_text(json.dumps(result, indent=1) + "\n")
    print(f"best (fig7b score {win['score']:.0f}): {json.dumps(win['cand'])}")
    for name in TUNINGS:
        print(f"  {name}{' (held out)' if name != 'fig7b' else ''}: "
              + " ".join(f"{int(b)}:{q:.0f}" for b, q in zip(betas, win["pct"][name])))
    print(f"wrote {out}/search.csv, check.csv, best.json ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
