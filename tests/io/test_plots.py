"""jaxmon._src.io.plots: Fig. 4's dr/dt and Fig. 6a's masks against hand computation on constructed
signals, and the figures built without pyplot (no backend forced, PNGs written), in a fresh
interpreter."""

import json
import os
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.figure import Figure

from jaxmon._src.io import plots

# Run in a fresh interpreter: a backend chosen or pyplot imported by a library function would be
# hidden by anything an earlier test imported.
_NO_PYPLOT = r"""
import json, sys
import numpy as np
import matplotlib
before = dict.__getitem__(matplotlib.rcParams, "backend")
from matplotlib.figure import Figure
from jaxmon._src.io import plots
from jaxmon._src.io.results import expected_vs_beta_figure, plot_expected_vs_beta, Table

T, n = 400, 3
t = np.arange(T) * 1e-3
r = np.zeros((T, n)); r[200:, 0] = np.linspace(0.0, 5.0, T - 200)
det = np.zeros(T, bool); det[200] = True
qd = np.zeros((T, n)); qd[200:, 1] = 0.2
case = {"t": t, "qd": qd, "qd_d": np.zeros((T, n)), "lb": qd - 0.05, "ub": qd + 0.05,
        "detected": det, "title": "case"}
evb = Table({"tuning": ["fig7b"] * 3, "beta_deg": [-1.0, 0.0, 1.0],
             "expected_percent": [50.0, 100.0, 0.0], "n_seeds": [1, 1, 1],
             "seed_min_percent": [50.0, 100.0, 0.0], "seed_max_percent": [50.0, 100.0, 0.0]})
figs = [plots.fig4(t, r, 1.0, det, t_d=0.2, title="fig4"),
        plots.fig6a([case, case], e_m=[0.01, 0.02, 0.03], m_c=5, xi=0.1),
        expected_vs_beta_figure(evb, title="fig7")]
out = sys.argv[1]
sizes = []
for i, f in enumerate(figs):
    f.savefig(f"{out}/f{i}.png", dpi=50)
    sizes.append(len(f.axes))
plot_expected_vs_beta(evb, f"{out}/fig7.png")
print(json.dumps({
    "figures": all(type(f) is Figure for f in figs),
    "axes": sizes,
    "pyplot": "matplotlib.pyplot" in sys.modules,
    "backend_before": before,
    "backend_after": dict.__getitem__(matplotlib.rcParams, "backend"),
}))
"""


def test_plots_build_figures_without_pyplot_or_a_backend(tmp_path):
    env_backend = "svg"  # a user's choice the library must leave alone (never forced to Agg)
    p = subprocess.run([sys.executable, "-c", _NO_PYPLOT, str(tmp_path)], capture_output=True,
                       text=True, timeout=300, check=False,
                       env={**os.environ, "MPLBACKEND": env_backend})
    assert p.returncode == 0, p.stderr
    got = json.loads(p.stdout.strip().splitlines()[-1])
    assert got["figures"] and not got["pyplot"], got
    assert got["backend_before"] == got["backend_after"] == env_backend, got
    assert got["axes"] == [2, 3 * 2, 1], got  # fig4: r and dr/dt; fig6a: joints x cases; fig7
    for name in ("f0.png", "f1.png", "f2.png", "fig7.png"):
        data = (tmp_path / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 2000, name


def test_fig4_data_is_the_backward_difference():
    # r = c t^2 on uneven samples: (r_k - r_{k-1}) / (t_k - t_{k-1}) = c (t_k + t_{k-1}) exactly
    t = np.cumsum(np.r_[0.0, np.full(9, 1e-3), np.full(10, 2e-3)])
    c = np.array([1.0, -3.0, 0.5])
    r = t[:, None] ** 2 * c
    dr = plots.fig4_data(t, r)
    assert dr.shape == r.shape and (dr[0] == 0).all()
    np.testing.assert_allclose(dr[1:], (t[1:] + t[:-1])[:, None] * c, rtol=1e-9)


def _case(T=400, dt=1e-3, impacts=(100, 250)):
    t = np.arange(T) * dt
    det = np.zeros(T, bool)
    det[list(impacts)] = True
    qd = np.zeros((T, 2))
    qd[260:, 0] = 0.3  # joint 1 leaves 0 after the second impact
    lb, ub = qd - 0.05, qd + 0.05
    return {"t": t, "qd": qd, "qd_d": np.zeros((T, 2)), "lb": lb, "ub": ub, "detected": det}


def test_fig6a_data_masks_by_hand():
    """shown: first impact .. last impact + xi; checked: m_c samples after the last impact t_j
    up to t_j + xi (eq. 18); fails: checked and the envelope widened by e_m misses 0 (17)."""
    c = _case()
    xi, m_c = 0.05, 5
    d = plots.fig6a_data(c["t"], c["qd"], c["qd_d"], c["lb"], c["ub"], c["detected"],
                         e_m=[0.1, 0.3], m_c=m_c, xi=xi)  # fmt: skip
    k = np.arange(400)
    np.testing.assert_array_equal(d["shown"], (k >= 100) & (k <= 300))
    np.testing.assert_array_equal(d["checked"],
                                  ((k >= 105) & (k <= 150)) | ((k >= 255) & (k <= 300)))
    # joint 0: lb = 0.25 from k = 260: minus e_m 0.1 > 0 -> fails; joint 1 never
    np.testing.assert_array_equal(d["fails"][:, 0], (k >= 260) & (k <= 300))
    assert not d["fails"][:, 1].any()
    np.testing.assert_array_equal(d["e_vel"], c["qd"])
    # a wider margin on joint 0 (0.3 > 0.25) holds (17) everywhere
    d2 = plots.fig6a_data(c["t"], c["qd"], c["qd_d"], c["lb"], c["ub"], c["detected"],
                          e_m=0.3, m_c=m_c, xi=xi)  # fmt: skip
    assert not d2["fails"].any()
    none = plots.fig6a_data(c["t"], c["qd"], c["qd_d"], c["lb"], c["ub"], np.zeros(400, bool),
                            e_m=0.1, m_c=m_c, xi=xi)  # fmt: skip
    assert not (none["shown"].any() or none["checked"].any() or none["fails"].any())


def test_joint_labels():
    assert plots.joint_labels(3) == ["joint 2", "joint 4", "joint 6"]  # the planar Panda's
    assert plots.joint_labels(7) == [f"joint {i}" for i in range(1, 8)]
    assert plots.joint_labels(2, ["panda_joint1", "panda_joint7"]) == ["joint 1", "joint 7"]


def test_figures_in_process():
    c = _case()
    t, r = c["t"], np.cumsum(c["qd"], axis=0)
    f4 = plots.fig4(t, r, [1.0, 2.0], c["detected"], t_d=0.1, title="x")
    assert type(f4) is Figure and len(f4.axes) == 2
    ax_d = f4.axes[1]
    assert ax_d.get_xlim() == pytest.approx((0.05, 0.25))  # t_d + window
    # per-joint thresholds: one +- pair per joint; two impacts: a dotted line on both axes
    dashed = [ln for ln in ax_d.get_lines() if ln.get_linestyle() == "--" and len(ln.get_xdata())]
    assert len(dashed) == 4
    dotted = [ln for ln in f4.axes[0].get_lines() if ln.get_linestyle() == ":"]
    assert len(dotted) == 2
    f6 = plots.fig6a([{**c, "title": "a"}, {**c, "title": "b"}], e_m=0.3, m_c=5, xi=0.05)
    assert len(f6.axes) == 2 * 2 and f6.axes[0].get_title() == "a"
    labels = [tx.get_text() for tx in f6.legends[0].get_texts()]
    assert labels == [r"$e_{vel}$", "envelope", "envelope interior", "(17) violated"]


def test_monitor_case():
    c = _case()
    log = SimpleNamespace(t=c["t"], qd=c["qd"], qd_d=c["qd_d"])
    out = SimpleNamespace(lb=c["lb"], ub=c["ub"], detected=c["detected"])
    got = plots.monitor_case(log, out, "T")
    assert got["title"] == "T" and set(got) == {*c, "title"}
    for k in c:
        np.testing.assert_array_equal(got[k], c[k])
