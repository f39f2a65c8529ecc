"""Plots in the style of the paper's Fig. 4 (residual) and Fig. 6a (envelope of e_vel).

- :func:`fig4`: the momentum observer residual r (eq. 6) and its numerical derivative
  dr/dt (eq. 8) per joint, with the detection threshold +-r_b (eq. 9) as a dashed red line and
  the detected impact times as thin grey lines.
- :func:`fig6a`: per joint, the joint-velocity error e_vel = qd - qd_d (eq. 14, bright blue)
  inside the causal envelope (eq. 15-16) from the first detected impact to the final
  classification t_j + xi; the inside of the envelope shaded light blue, and where (17) fails
  (the envelope, widened by e_m, does not contain 0) the gap between the envelope and 0 shaded
  red. One column per scenario, so expected and unexpected cases sit side by side as in Fig. 6a.

The data behind each figure is available as plain arrays (:func:`fig4_data`,
:func:`fig6a_data`) for CSV export. Each function returns a ``matplotlib.figure.Figure`` built
without pyplot: no global figure state and no backend chosen for the caller (``fig.savefig``
renders files without one; nothing is registered with pyplot, so nothing needs closing).
matplotlib is imported lazily, so importing this module is cheap.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

#: colours close to the paper's figures
BLUE = "#1f9bff"  # e_vel, "bright blue"
ENVELOPE = "#1f4e9c"  # envelope bounds
SHADE_BLUE = "#bfe0ff"  # inside of the envelope
SHADE_RED = "#ff6b6b"  # where (17) fails
THRESHOLD = "#d62728"  # r_b
JOINT_COLOURS = ("#0072bd", "#d95319", "#edb120", "#7e2f8e", "#77ac30", "#4dbeee", "#a2142f")


def joint_labels(n: int, names: Sequence[str] | None = None) -> list[str]:
    """Axis labels "joint 2" ... from URDF joint names (``panda_joint2`` ...), or "joint i"."""
    if names is None:
        if n == 3:  # panda_planar: the Panda's joints 2, 4, 6 move the plate in the plane
            names = ("panda_joint2", "panda_joint4", "panda_joint6")
        else:
            names = [f"joint{i + 1}" for i in range(n)]
    return [f"joint {str(s).rsplit('joint', 1)[-1]}" for s in names]


def _new_figure(figsize: tuple[float, float]):
    """A pyplot-free ``matplotlib.figure.Figure`` with the constrained layout."""
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, layout="constrained")


def _rcparams() -> dict[str, Any]:
    return {
        "font.size": 9,
        "axes.grid": True,
        "grid.alpha": 0.3,
        "axes.spines.top": False,
        "axes.spines.right": False,
        "legend.fontsize": 8,
        "legend.frameon": False,
    }


# --------------------------------------------------------------------------------------------
# Fig. 4
# --------------------------------------------------------------------------------------------


def fig4_data(t: np.ndarray, r: np.ndarray) -> np.ndarray:
    """dr/dt of eq. (8): (r_k - r_{k-1}) / (t_k - t_{k-1}), 0 at k = 0; [T, n]."""
    t, r = np.asarray(t, float), np.asarray(r, float)
    dr = np.zeros_like(r)
    dr[1:] = np.diff(r, axis=0) / np.diff(t)[:, None]
    return dr


def fig4(
    t: np.ndarray,
    r: np.ndarray,
    r_b: np.ndarray | float,
    detected: np.ndarray | None = None,
    *,
    t_d: float | None = None,
    window: tuple[float, float] | None = (-0.05, 0.15),
    names: Sequence[str] | None = None,
    title: str | None = None,
):
    """Fig. 4: residual r (top) and dr/dt with the threshold +-r_b dashed red (bottom).

    Args:
        t: [T] sample times [s]; r: [T, n] residual [Nm]; r_b: () or [n] threshold [Nm/s].
        detected: [T] bool impact times (eq. 9), drawn as thin vertical lines.
        t_d: desired impact time; with ``window`` the time axis is t_d + window.
        names: joint names for the legend (default: the planar Panda's joints 2, 4, 6).
        title: figure title.

    Returns:
        The matplotlib ``Figure``.
    """
    t, r = np.asarray(t, float), np.asarray(r, float)
    n = r.shape[1]
    dr = fig4_data(t, r)
    rb = np.broadcast_to(np.asarray(r_b, float), (n,))
    labels = joint_labels(n, names)
    import matplotlib

    with matplotlib.rc_context(_rcparams()):
        fig = _new_figure(figsize=(6.0, 4.6))
        ax_r, ax_d = fig.subplots(2, 1, sharex=True)
        for i in range(n):
            c = JOINT_COLOURS[i % len(JOINT_COLOURS)]
            ax_r.plot(t, r[:, i], color=c, lw=1.2, label=labels[i])
            ax_d.plot(t, dr[:, i], color=c, lw=1.2, label=labels[i])
        if np.allclose(rb, rb[0]):
            ax_d.axhline(rb[0], color=THRESHOLD, ls="--", lw=1.2, label=r"$\pm r_b$")
            ax_d.axhline(-rb[0], color=THRESHOLD, ls="--", lw=1.2)
        else:
            for i in range(n):
                ax_d.axhline(rb[i], color=JOINT_COLOURS[i], ls="--", lw=0.9)
                ax_d.axhline(-rb[i], color=JOINT_COLOURS[i], ls="--", lw=0.9)
            ax_d.plot([], [], color=THRESHOLD, ls="--", label=r"$\pm r_b$")
        if detected is not None:
            for tk in t[np.asarray(detected, bool)]:
                for ax in (ax_r, ax_d):
                    ax.axvline(tk, color="0.55", lw=0.6, ls=":")
            ax_d.plot([], [], color="0.55", lw=0.6, ls=":", label="detected impact")
        ax_r.set_ylabel(r"$\mathbf{r}$ [Nm]")
        ax_d.set_ylabel(r"$\Delta\mathbf{r}/\Delta t$ [Nm/s]")
        ax_d.set_xlabel("time [s]")
        ax_r.legend(loc="upper right", ncols=n)
        ax_d.legend(loc="upper right", ncols=2)
        if t_d is not None and window is not None:
            ax_d.set_xlim(t_d + window[0], t_d + window[1])
            _autoscale_y(ax_r, t, r, t_d + window[0], t_d + window[1])
            _autoscale_y(
                ax_d,
                t,
                np.concatenate([dr, np.tile(rb, (len(t), 1))], 1),
                t_d + window[0],
                t_d + window[1],
                symmetric=True,
            )
        if title:
            fig.suptitle(title)
    return fig


def _autoscale_y(ax, t, y, t0, t1, symmetric=False, pad=0.08):
    m = (t >= t0) & (t <= t1)
    if not np.any(m):
        return
    lo, hi = float(np.min(y[m])), float(np.max(y[m]))
    if symmetric:
        hi = max(abs(lo), abs(hi))
        lo = -hi
    span = hi - lo or 1.0
    ax.set_ylim(lo - pad * span, hi + pad * span)


# --------------------------------------------------------------------------------------------
# Fig. 6a
# --------------------------------------------------------------------------------------------


def fig6a_data(
    t: np.ndarray,
    qd: np.ndarray,
    qd_d: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    detected: np.ndarray,
    *,
    e_m: float | Sequence[float],
    m_c: int,
    xi: float,
) -> dict[str, np.ndarray]:
    """What Fig. 6a draws, as arrays (``e_m`` one number for every joint, or one per joint).

    Returns:
        dict with ``t`` [T], ``e_vel``, ``lb``, ``ub`` [T, n], ``shown`` [T] (from the first
        detected impact to the last one + xi), ``checked`` [T] (eq. 18 holds and t_k - t_j <= xi
        for the last impact t_j: where Algorithm 1 evaluates (17)) and ``fails`` [T, n]
        (checked and lb - e_m > 0 or ub + e_m < 0, i.e. (17) fails on that joint).
    """
    t = np.asarray(t, float)
    e_vel = np.asarray(qd, float) - np.asarray(qd_d, float)
    lb, ub = np.asarray(lb, float), np.asarray(ub, float)
    det = np.asarray(detected, bool)
    shown = np.zeros(t.shape, bool)
    checked = np.zeros(t.shape, bool)
    if det.any():
        t_imp = t[det]
        idx = np.searchsorted(t_imp, t, side="right") - 1  # last impact at or before t_k
        has = idx >= 0
        t_j = np.where(has, t_imp[np.maximum(idx, 0)], np.nan)
        dt = np.median(np.diff(t)) if t.size > 1 else 1.0
        with np.errstate(invalid="ignore"):
            shown = has & (t <= t_imp[-1] + xi + 1e-12)
            checked = has & (t >= t_j + m_c * dt - 1e-12) & (t - t_j <= xi + 1e-12)
    e_m = np.broadcast_to(np.asarray(e_m, float), lb.shape[1:])  # [n]
    fails = checked[:, None] & ((lb - e_m > 0) | (ub + e_m < 0))
    return {
        "t": t,
        "e_vel": e_vel,
        "lb": lb,
        "ub": ub,
        "shown": shown,
        "checked": checked,
        "fails": fails,
    }


def fig6a(
    cases: Sequence[dict[str, Any]],
    *,
    e_m: float | Sequence[float],
    m_c: int,
    xi: float,
    names: Sequence[str] | None = None,
    pad: tuple[float, float] = (0.02, 0.03),
):
    """Fig. 6a: envelope of e_vel per joint (rows) for one or more scenarios (columns).

    Args:
        cases: one dict per column with keys ``t``, ``qd``, ``qd_d``, ``lb``, ``ub``,
            ``detected`` (as :func:`fig6a_data` takes them) and ``title``.
        e_m, m_c, xi: the tuning's margin (one number, or one per joint), classification delay
            and final time (eq. 17-18).
        names: joint names (default: the planar Panda's joints 2, 4, 6).
        pad: time shown before the first impact and after the final classification [s].

    Returns:
        The matplotlib ``Figure``.
    """
    import matplotlib

    data = [
        fig6a_data(
            c["t"], c["qd"], c["qd_d"], c["lb"], c["ub"], c["detected"], e_m=e_m, m_c=m_c, xi=xi
        )
        for c in cases
    ]
    n = data[0]["e_vel"].shape[1]
    e_ms = np.broadcast_to(np.asarray(e_m, float), (n,))
    labels = joint_labels(n, names)
    ncol = len(cases)
    with matplotlib.rc_context(_rcparams()):
        fig = _new_figure(figsize=(max(3.4 * ncol + 0.6, 6.0), 1.5 * n + 1.0))
        axes = fig.subplots(n, ncol, sharex="col", squeeze=False)
        for j, (case, d) in enumerate(zip(cases, data)):
            t = d["t"]
            if d["shown"].any():
                ts = t[d["shown"]]
                view = (t >= ts[0] - pad[0]) & (t <= ts[-1] + pad[1])
            else:
                view = np.ones(t.shape, bool)
            for i in range(n):
                ax = axes[i, j]
                e_mi = e_ms[i]
                sh = d["shown"]
                lo, hi = d["lb"][:, i], d["ub"][:, i]
                ax.fill_between(
                    t,
                    lo,
                    hi,
                    where=sh,
                    color=SHADE_BLUE,
                    lw=0,
                    step=None,
                    label="envelope interior",
                )
                f = d["fails"][:, i]
                # the gap between the envelope and 0 where (17) fails
                ax.fill_between(
                    t,
                    0.0,
                    lo,
                    where=f & (lo - e_mi > 0),
                    color=SHADE_RED,
                    lw=0,
                    label="(17) violated",
                )
                ax.fill_between(t, hi, 0.0, where=f & (hi + e_mi < 0), color=SHADE_RED, lw=0)
                lo_m = np.where(sh, lo, np.nan)
                hi_m = np.where(sh, hi, np.nan)
                ax.plot(t, lo_m, color=ENVELOPE, lw=0.9, label="envelope")
                ax.plot(t, hi_m, color=ENVELOPE, lw=0.9)
                ax.plot(t[view], d["e_vel"][view, i], color=BLUE, lw=1.3, label=r"$e_{vel}$")
                ax.axhline(0.0, color="k", lw=0.6)
                ax.set_xlim(t[view][0], t[view][-1])
                _autoscale_y(
                    ax,
                    t,
                    np.stack([d["e_vel"][:, i], np.where(sh, lo, 0), np.where(sh, hi, 0)], 1),
                    t[view][0],
                    t[view][-1],
                )
                if j == 0:
                    ax.set_ylabel(f"{labels[i]}\n" + r"$e_{vel}$ [rad/s]")
                if i == 0:
                    ax.set_title(case.get("title", ""))
            axes[-1, j].set_xlabel("time [s]")
        handles, labs = axes[0, 0].get_legend_handles_labels()
        seen = dict(zip(labs, handles))
        if "(17) violated" not in seen:
            from matplotlib.patches import Patch

            seen["(17) violated"] = Patch(color=SHADE_RED)
        order = [
            k for k in (r"$e_{vel}$", "envelope", "envelope interior", "(17) violated") if k in seen
        ]
        fig.legend([seen[k] for k in order], order, loc="outside lower center", ncols=4)
    return fig


def monitor_case(log: Any, out: Any, title: str = "") -> dict[str, Any]:
    """The :func:`fig6a` case of a simulated ``log`` and its ``jm.classify`` output."""
    return {
        "t": np.asarray(log.t),
        "qd": np.asarray(log.qd),
        "qd_d": np.asarray(log.qd_d),
        "lb": np.asarray(out.lb),
        "ub": np.asarray(out.ub),
        "detected": np.asarray(out.detected),
        "title": title,
    }
