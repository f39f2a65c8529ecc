"""Gradients of the verdict margin mu over a grid, and the beta boundary (``jaxmon sensitivity``).

For every (grid point, tuning) one reverse pass through the closed loop gives mu
(:func:`jaxmon._src.analysis.margin`, ``mu >= 0`` iff Algorithm 1 says Expected) and its derivatives
with respect to the scenario's beta, alpha, x_imp, K (``Scenario.K_scale``) and contact stiffness
(``Scenario.k_contact_scale``) and the tuning's e_m, epsilon and a, and with ``--wrt NAME``
(repeatable) with respect to any ``jm.Params`` leaf by its dotted name (``world.robot.K[1]``,
``control.f_press``, ``world.k_c`` ...; an array leaf without an index gives one column per
entry), written as ``dmu_d<NAME>`` columns in the leaf's own unit. ``--param NAME=VALUE`` sets
a leaf for the whole run. Scenarios are batched as in
:func:`jaxmon._src.analysis.sensitivity.sensitivity` (``jit(vmap(value_and_grad))`` over fixed-size
chunks, the last one padded, so one program is compiled per tuning window size); the simulation
status and whether an impact was decided ride along as auxiliary outputs, so each row carries a
status.

The outputs of ``jaxmon sensitivity`` in ``DIR`` (the command: :mod:`jaxmon.cli.sensitivity`):

- ``sensitivity.csv``: one row per scenario x tuning (:data:`CSV_COLUMNS`);
- ``dmu_dbeta.png``: heat map over (alpha, x_imp) of d mu / d beta at the grid's beta nearest
  to 0 (one panel per tuning; cells whose row is not ``ok`` are blanked and marked, never
  averaged);
- ``mu_vs_beta.png``: mu against beta for a few (alpha, x_imp), each point with its tangent
  (slope d mu / d beta);
- with ``--boundary``: ``boundary.csv`` (:data:`BOUNDARY_COLUMNS`) and ``boundary.png``: for each
  (alpha, x_imp) the beta on each side of an Expected start where mu = 0
  (:func:`jaxmon.boundary`: safeguarded Newton / bisection on the sign of the exact margin).
"""

from __future__ import annotations

import functools
import io
import pathlib

import jax
import numpy as np

from jaxmon._src.analysis.batching import even_block, map_sequential
from jaxmon._src.analysis.grids import Grid
from jaxmon._src.analysis.margin import margin_parts, max_window_of
from jaxmon._src.analysis.sensitivity import boundary, check_sensitivity_memory, split_floats
from jaxmon._src.io.results import Table, write_atomic
from jaxmon._src.model.params import astype, leaves, parse_name, resolve
from jaxmon._src.model.scenario import Scenario, SimConfig
from jaxmon._src.monitor.tuning import Tuning
from jaxmon._src.plant.simulate import STATUS_NAMES, simulate

#: (CSV column, "scenario" | "tuning", field) of every derivative written, in CSV order.
DERIVATIVES = (
    ("dmu_dbeta_deg", "scenario", "beta_deg"),
    ("dmu_dalpha_deg", "scenario", "alpha_deg"),
    ("dmu_dx_imp", "scenario", "x_imp"),
    ("dmu_de_m", "tuning", "e_m"),
    ("dmu_depsilon", "tuning", "epsilon"),
    ("dmu_da", "tuning", "a"),
    ("dmu_dK_scale", "scenario", "K_scale"),
    ("dmu_dk_contact_scale", "scenario", "k_contact_scale"),
)
#: Columns of ``sensitivity.csv``. Units: per deg (beta, alpha), per m (x_imp), per rad/s (e_m),
#: per rad (epsilon), per 1/s (a), per unit of the stiffness scales. For a per-joint e_m,
#: ``dmu_de_m`` is the sum over joints of d mu / d e_m,i (every e_m,i moved together).
CSV_COLUMNS = ("alpha_deg", "x_imp", "beta_deg", "tuning", "mu", "verdict",
               *(c for c, _, _ in DERIVATIVES), "status")
#: Columns of ``boundary.csv``: the flips below / above ``beta_start`` and their final brackets
#: (inner side Expected, outer side not), margin evaluations used, and a status.
BOUNDARY_COLUMNS = ("alpha_deg", "x_imp", "tuning", "beta_start", "beta_lo", "beta_hi",
                    "lo_inner", "lo_outer", "hi_inner", "hi_outer", "iterations", "status")
#: Status of a row (besides the simulation's ``diverged`` / ``invalid``).
STATUS_HELP = {
    "ok": "an impact was decided, mu and every derivative finite",
    "undecided": "YetUnknown: no impact decided; mu < 0 is a surrogate (how far from deciding)",
    "diverged": "the closed-loop simulation diverged (mu NaN)",
    "invalid": "the scenario is infeasible (mu NaN)",
    "nan_margin": "the simulation is ok but mu is NaN (non-finite log or failed tuning check)",
    "nan_grad": "mu is finite but a derivative is not",
}
#: Default chunk size (scenarios vmapped together).
CHUNK = 64
#: Boundary search: step of the bracketing walk and the half-width about 0 it covers [deg].
BOUNDARY_STEP = 1.0
BOUNDARY_RANGE = 10.0
BOUNDARY_TOL = 1e-3


# ---------------------------------------------------------------------------------------------
# computation


def _value_grad_aux(tuning: Tuning, scenario: Scenario, params, temperature: float,
                    config: SimConfig, max_window: int):
    """mu, d mu / d(float fields, params), (status, decided) of one scenario (cf.
    ``margin_and_grad``)."""
    sf, tf = split_floats(scenario, tuning, config.jdtype)

    def f(sf, tf, pr):
        s = Scenario(seed=scenario.seed, **sf)
        tu = Tuning(m_max=tuning.m_max, m_c=tuning.m_c, **tf)
        log = simulate(s, config, pr)
        p = margin_parts(tu, log, temperature, max_window=max_window)
        return p.mu, (log.status, p.decided)

    (mu, (status, decided)), (ds, dt, dp) = jax.value_and_grad(
        f, argnums=(0, 1, 2), has_aux=True)(sf, tf, params)
    return mu, ds, dt, dp, status, decided


@functools.partial(jax.jit, static_argnames=("temperature", "config", "max_window"))
def _chunk(tuning, scenarios, params, temperature, config, max_window):
    return jax.vmap(lambda s: _value_grad_aux(tuning, s, params, temperature, config,
                                              max_window))(scenarios)


def wrt_columns(names, params) -> list[tuple[str, str, int | None]]:
    """(CSV column, leaf path, index) of every ``--wrt`` name: an array leaf without an index
    gives one column per entry. ValueError naming an unknown leaf and the allowed ones."""
    out = []
    lv = leaves(params)
    for name in names:
        path, idx = parse_name(name, params)
        shape = np.shape(lv[path])
        size = int(np.prod(shape))
        if idx is None and shape:
            out += [(f"dmu_d{path}[{i}]", path, i) for i in range(size)]
        else:
            out.append((f"dmu_d{path}" + (f"[{idx}]" if idx is not None else ""), path, idx))
    cols = [c for c, _, _ in out]
    dup = sorted({c for c in cols if cols.count(c) > 1})
    if dup:
        raise ValueError(f"--wrt names {', '.join(dup)} more than once")
    return out


def _scenarios(points: dict[str, np.ndarray], idx: np.ndarray, dtype) -> Scenario:
    n = len(idx)
    zeros, ones = np.zeros(n, dtype), np.ones(n, dtype)
    return Scenario(
        alpha_deg=points["alpha_deg"][idx].astype(dtype), x_imp=points["x_imp"][idx].astype(dtype),
        beta_deg=points["beta_deg"][idx].astype(dtype), seed=np.zeros(n, np.uint32),
        noise_q=zeros, noise_qd=zeros, noise_tau=zeros, z_offset=zeros, K_scale=ones,
        k_contact_scale=ones,
        gamma_deg=(points["gamma_deg"][idx].astype(dtype) if "gamma_deg" in points else zeros),
    )


def _status(mu: np.ndarray, grads: np.ndarray, sim: np.ndarray, decided: np.ndarray) -> np.ndarray:
    out = np.where(decided, "ok", "undecided").astype(object)
    out[~np.all(np.isfinite(grads), axis=1)] = "nan_grad"
    out[~np.isfinite(mu)] = "nan_margin"
    bad_sim = sim != 0
    out[bad_sim] = np.asarray(STATUS_NAMES, dtype=object)[sim[bad_sim]]
    return out.astype(str)


def grid_sensitivity(tunings: list[tuple[str, Tuning]], grid: Grid, temperature: float,
                     config: SimConfig, chunk: int = CHUNK, params=None,
                     wrt: tuple[str, ...] = ()) -> Table:
    """The rows of ``sensitivity.csv``: every grid point (alpha outermost) for each tuning.

    Args:
        tunings: (name, tuning) pairs.
        grid: the scenario grid (noise-free scenarios; other fields nominal).
        temperature: 0 (exact margin) or > 0 (smooth margin, see
            :mod:`jaxmon._src.analysis.margin`).
        config: closed-loop settings (``checkpoint=True`` keeps reverse-mode memory small).
        chunk: most scenarios vmapped together (the grid is split into equal chunks <= chunk,
            :func:`jaxmon._src.analysis.batching.even_block`).
        params: ``jm.Params`` (None: the defaults).
        wrt: Params leaf names whose derivative columns to add (:func:`wrt_columns`).

    Returns:
        A :class:`jaxmon._src.io.results.Table` with :data:`CSV_COLUMNS` (plus the ``--wrt`` columns
        before ``status``).

    Raises:
        ValueError: a pass too big for memory (one line with its size), before anything is
            allocated (:func:`jaxmon._src.analysis.sensitivity.check_sensitivity_memory`).
    """
    params = astype(resolve(params, config), config.jdtype)
    extra = wrt_columns(wrt, params)
    pts = grid.points()
    B = len(grid)
    size = even_block(B, chunk)  # equal blocks of at most `chunk`, the last one padded
    check_sensitivity_memory(B, len(tunings), size, config)
    fdt = np.float32 if config.dtype == "float32" else np.float64
    parts = []
    for name, tu in tunings:
        mw = max_window_of(tu, None, "jaxmon sensitivity")

        def block(idx, tu=tu, mw=mw):
            return _chunk(tu, _scenarios(pts, idx, fdt), params, temperature, config, mw)

        mu, ds, dt, dp, sim, decided = map_sequential(block, B, size)
        dpl = leaves(dp)
        grads = np.stack([(ds if kind == "scenario" else dt)[f].astype(np.float64)
                          .reshape(B, -1).sum(axis=1)  # a per-joint e_m: [B, n] summed
                          for _, kind, f in DERIVATIVES]
                         + [np.asarray(dpl[path], np.float64).reshape(B, -1)[:, idx or 0]
                            for _, path, idx in extra], axis=1)
        mu = mu.astype(np.float64)
        status = _status(mu, grads, sim.astype(int), decided.astype(bool))
        verdict = np.where(np.isfinite(mu), np.where(mu >= 0, "Expected", "not Expected"), "")
        cols = {"alpha_deg": pts["alpha_deg"], "x_imp": pts["x_imp"], "beta_deg": pts["beta_deg"],
                "tuning": np.full(B, name), "mu": mu, "verdict": verdict}
        if "gamma_deg" in pts:  # a grid with the surface rolled out of the approach plane
            cols["gamma_deg"] = pts["gamma_deg"]
        cols.update({c: grads[:, i] for i, (c, _, _) in enumerate(DERIVATIVES)})
        cols.update({c: grads[:, len(DERIVATIVES) + i] for i, (c, _, _) in enumerate(extra)})
        cols["status"] = status
        parts.append(cols)
    order = [*CSV_COLUMNS[:3], *(["gamma_deg"] if "gamma_deg" in parts[0] else []),
             *CSV_COLUMNS[3:-1], *(c for c, _, _ in extra), "status"]
    return Table({k: np.concatenate([p[k] for p in parts]) for k in order})


def grid_boundary(tunings: list[tuple[str, Tuning]], grid: Grid, table: Table, temperature: float,
                  config: SimConfig, params=None) -> Table:
    """The rows of ``boundary.csv``: :func:`jaxmon.boundary` at every (alpha, x_imp, tuning).

    The start is the grid beta nearest 0 whose row is ``ok`` and Expected (from ``table``); the
    search walks in steps of :data:`BOUNDARY_STEP` deg over [-10, 10] deg (widened to the grid's
    beta range). Points with no Expected grid beta get status ``no_expected_beta``; a side with
    no flip inside the range has NaN and status ``no_flip_lo`` / ``no_flip_hi``.
    """
    lo_r = max(-59.0, min(-BOUNDARY_RANGE, min(grid.beta_deg)))
    hi_r = min(59.0, max(BOUNDARY_RANGE, max(grid.beta_deg)))
    rows = []
    for name, tu in tunings:
        for a in grid.alpha_deg:
            for x in grid.x_imp:
                m = (table["tuning"] == name) & (table["alpha_deg"] == a) & (table["x_imp"] == x)
                sel = m & (table["status"] == "ok") & (table["mu"] >= 0)
                row = {"alpha_deg": a, "x_imp": x, "tuning": name}
                nan = float("nan")
                row.update({k: nan for k in BOUNDARY_COLUMNS[3:10]})
                row["iterations"] = 0
                if not np.any(sel):
                    row["status"] = "no_expected_beta"
                    rows.append(row)
                    continue
                betas = table["beta_deg"][sel]
                b0 = float(betas[np.argmin(np.abs(betas))])
                try:
                    b = boundary(tu, a, x, beta_start=b0, beta_range=(lo_r, hi_r),
                                 step=BOUNDARY_STEP, temperature=temperature, tol=BOUNDARY_TOL,
                                 config=config, params=params)
                except ValueError as exc:  # the start no longer Expected (should not happen)
                    row.update(beta_start=b0, status=f"error: {exc}")
                    rows.append(row)
                    continue
                row.update(beta_start=b0, beta_lo=b.beta_lo, beta_hi=b.beta_hi,
                           lo_inner=b.bracket_lo[0], lo_outer=b.bracket_lo[1],
                           hi_inner=b.bracket_hi[0], hi_outer=b.bracket_hi[1],
                           iterations=b.iterations)
                flags = [f"no_flip_{s}" for s, v in (("lo", b.beta_lo), ("hi", b.beta_hi))
                         if not np.isfinite(v)]
                row["status"] = ",".join(flags) or "ok"
                rows.append(row)
    return Table({k: np.asarray([r[k] for r in rows]) for k in BOUNDARY_COLUMNS})


# ---------------------------------------------------------------------------------------------
# plots


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: pathlib.Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=150)
    _plt().close(fig)
    write_atomic(path, buf.getvalue())


def heat_beta(grid: Grid) -> float:
    """The beta of the heat map: the grid's beta nearest 0 (the smaller one on a tie)."""
    b = np.asarray(grid.beta_deg)
    return float(b[np.lexsort((b, np.abs(b)))[0]])


def plot_heatmap(table: Table, grid: Grid, path: pathlib.Path, title: str = "") -> None:
    """d mu / d beta over (alpha, x_imp) at :func:`heat_beta`, one panel per tuning; cells whose
    row is not ``ok`` are left blank and marked with their status."""
    plt = _plt()
    from matplotlib.colors import TwoSlopeNorm

    names = list(dict.fromkeys(table["tuning"].tolist()))
    beta0 = heat_beta(grid)
    A, X = np.asarray(grid.alpha_deg), np.asarray(grid.x_imp)
    fig, axes = plt.subplots(1, len(names), figsize=(max(5.0, 4.4 * len(names)), 3.8),
                             squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        t = table.where((table["tuning"] == name) & (table["beta_deg"] == beta0))
        val = np.full((len(X), len(A)), np.nan)
        stat = np.full((len(X), len(A)), "", dtype=object)
        for r in t.rows():
            i, j = int(np.searchsorted(X, r["x_imp"])), int(np.searchsorted(A, r["alpha_deg"]))
            stat[i, j] = r["status"]
            if r["status"] == "ok":
                val[i, j] = r["dmu_dbeta_deg"]
        finite = val[np.isfinite(val)]
        vmax = float(np.max(np.abs(finite))) if finite.size and np.max(np.abs(finite)) > 0 else 1.0
        ext = [*_edges(A), *_edges(X)]
        im = ax.imshow(np.ma.masked_invalid(val), origin="lower", aspect="auto", cmap="RdBu_r",
                       norm=TwoSlopeNorm(0.0, -vmax, vmax), extent=ext, interpolation="nearest")
        ax.set_facecolor("#d9d9d9")
        if len(A) * len(X) <= 150:
            for i in range(len(X)):
                for j in range(len(A)):
                    txt = f"{val[i, j] + 0.0:.2g}" if np.isfinite(val[i, j]) else f"×\n{stat[i, j]}"
                    ax.text(A[j], X[i], txt, ha="center", va="center", fontsize=6)
        ax.set_xlabel(r"$\alpha$ [deg]")
        ax.set_ylabel(r"$x_{imp}$ [m]")
        ax.set_title(f"{name}: $\\partial\\mu/\\partial\\beta$ [1/deg] at $\\beta$ = {beta0:g} deg",
                     fontsize=9)
        fig.colorbar(im, ax=ax, shrink=0.85)
    if title:
        fig.suptitle(title, fontsize=8)
    fig.tight_layout()
    _save(fig, path)


def _edges(v: np.ndarray) -> list[float]:
    if len(v) == 1:
        return [float(v[0]) - 0.5 * max(abs(float(v[0])) * 0.05, 1e-3),
                float(v[0]) + 0.5 * max(abs(float(v[0])) * 0.05, 1e-3)]
    d0, d1 = v[1] - v[0], v[-1] - v[-2]
    return [float(v[0] - d0 / 2), float(v[-1] + d1 / 2)]


def curve_points(grid: Grid, n: int = 4) -> list[tuple[float, float]]:
    """A few (alpha, x_imp) of the grid for the mu-vs-beta plot: along the diagonal, both ends."""
    A, X = grid.alpha_deg, grid.x_imp
    k = min(n, max(len(A), len(X)))
    fr = np.linspace(0.0, 1.0, k) if k > 1 else np.array([0.5])
    pts = [(A[round(f * (len(A) - 1))], X[round(f * (len(X) - 1))]) for f in fr]
    return list(dict.fromkeys(pts))


def plot_mu_vs_beta(table: Table, grid: Grid, path: pathlib.Path, title: str = "") -> None:
    """mu against beta for :func:`curve_points`, one panel per tuning; each ``ok`` point carries a
    short tangent of slope d mu / d beta; non-ok points are marked x on the zero line."""
    plt = _plt()
    names = list(dict.fromkeys(table["tuning"].tolist()))
    pts = curve_points(grid)
    b = np.asarray(grid.beta_deg)
    half = 0.3 * (float(np.min(np.diff(b))) if len(b) > 1 else 1.0)
    fig, axes = plt.subplots(1, len(names), figsize=(max(5.0, 4.4 * len(names)), 3.6), sharey=True,
                             squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, name in zip(axes[0], names, strict=True):
        for c, (a, x) in zip(colours, pts, strict=False):
            t = table.where((table["tuning"] == name) & (table["alpha_deg"] == a)
                            & (table["x_imp"] == x))
            ok = t["status"] == "ok"
            fin = np.isfinite(t["mu"])
            ax.plot(t["beta_deg"][fin], t["mu"][fin], "o-", ms=3, lw=1, color=c,
                    label=f"α {a:g}°, x {x:g} m")
            for bb, mm, g in zip(t["beta_deg"][ok], t["mu"][ok], t["dmu_dbeta_deg"][ok],
                                 strict=True):
                ax.plot([bb - half, bb + half], [mm - g * half, mm + g * half], "-", lw=2,
                        alpha=0.5, color=c)
            bad = ~ok
            if np.any(bad):
                ax.plot(t["beta_deg"][bad], np.zeros(int(bad.sum())), "x", color=c, ms=6)
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_xlabel(r"$\beta$ [deg]")
        ax.set_title(f"{name} (tangent: $\\partial\\mu/\\partial\\beta$; ×: not ok)", fontsize=9)
        ax.grid(True, lw=0.3, alpha=0.6)
    axes[0][0].set_ylabel(r"margin $\mu$ ($\geq 0$: Expected)")
    axes[0][-1].legend(fontsize=7, frameon=False)
    if title:
        fig.suptitle(title, fontsize=8)
    fig.tight_layout()
    _save(fig, path)


def plot_boundary(btab: Table, path: pathlib.Path, title: str = "") -> None:
    """beta_lo and beta_hi against alpha, one line pair per x_imp, the Expected band shaded."""
    plt = _plt()
    names = list(dict.fromkeys(btab["tuning"].tolist()))
    fig, axes = plt.subplots(1, len(names), figsize=(max(5.0, 4.4 * len(names)), 3.6), sharey=True,
                             squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, name in zip(axes[0], names, strict=True):
        t = btab.where(btab["tuning"] == name)
        for c, x in zip(colours * 10, sorted(set(t["x_imp"].tolist())), strict=False):
            u = t.where(t["x_imp"] == x)
            o = np.argsort(u["alpha_deg"])
            a, lo, hi = u["alpha_deg"][o], u["beta_lo"][o], u["beta_hi"][o]
            ax.fill_between(a, lo, hi, color=c, alpha=0.12, lw=0)
            ax.plot(a, lo, "v-", color=c, ms=4, lw=1, label=f"x {x:g} m")
            ax.plot(a, hi, "^-", color=c, ms=4, lw=1)
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_xlabel(r"$\alpha$ [deg]")
        ax.set_title(f"{name}: $\\mu = 0$ below (▼) / above (▲) the start", fontsize=9)
        ax.grid(True, lw=0.3, alpha=0.6)
    axes[0][0].set_ylabel(r"boundary $\beta$ [deg]")
    axes[0][-1].legend(fontsize=7, frameon=False)
    if title:
        fig.suptitle(title, fontsize=8)
    fig.tight_layout()
    _save(fig, path)
