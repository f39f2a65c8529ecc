"""jaxmon._src.io.results.Table.to_pandas (pandas imported lazily, a clear error without it) and the
library plots: matplotlib Figures built without pyplot, no backend forced on the caller."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from jaxmon._src.io.results import RESULT_COLUMNS, Table, expected_vs_beta, read_csv


def _results() -> Table:
    """A small results table: 2 tunings x 3 betas x 2 seeds, one diverged row (NaN floats)."""
    rows = []
    for tuning in ("fig7a", "fig7b"):
        for beta in (-2.0, 0.0, 2.0):
            for seed in (0, 1):
                bad = tuning == "fig7b" and beta == 2.0 and seed == 1
                rows.append({
                    "scenario": len(rows) // 2, "alpha_deg": 90.0, "x_imp": 0.3, "beta_deg": beta,
                    "seed": seed, "tuning": tuning,
                    "verdict": "" if bad else ("Expected" if beta == 0.0 or seed else "Unexpected"),
                    "inst": "", "post": "", "n_impacts": -1 if bad else 1,
                    "first_impact_t": np.nan if bad else 0.25, "margin": np.nan if bad else beta,
                    "margin17": np.inf, "status": "diverged" if bad else "ok",
                })
    return Table({c: [r[c] for r in rows] for c in RESULT_COLUMNS})


def test_to_pandas_same_columns_values_and_dtypes():
    pd = pytest.importorskip("pandas")
    t = _results()
    df = t.to_pandas()
    assert isinstance(df, pd.DataFrame)
    assert tuple(df.columns) == t.columns and len(df) == len(t)
    for c in t.columns:
        a = t[c]
        if a.dtype.kind in "iufb":
            assert df[c].dtype == a.dtype, c
            np.testing.assert_array_equal(df[c].to_numpy(), a)  # NaN == NaN here
        else:
            assert df[c].tolist() == a.tolist(), c
    # a copy: changing the frame leaves the table alone
    df.loc[0, "margin"] = 123.0
    assert t["margin"][0] == -2.0


def test_to_pandas_roundtrips_a_results_csv(tmp_path):
    pytest.importorskip("pandas")
    t = _results()
    t.to_csv(tmp_path / "results.csv")
    back = read_csv(tmp_path / "results.csv").to_pandas()
    assert back["status"].tolist() == t["status"].tolist()
    assert np.isnan(back["margin"].to_numpy()).sum() == 1


def test_to_pandas_without_pandas(monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas -> ImportError
    with pytest.raises(ImportError, match=r"Table.to_pandas needs pandas.*pip install pandas"):
        _results().to_pandas()


def test_expected_vs_beta_summary():
    evb = expected_vs_beta(_results())
    a = evb.where(evb["tuning"] == "fig7a")
    # fig7a: beta 0 Expected for both seeds, +-2 only seed 1
    assert a["expected_percent"].tolist() == [50.0, 100.0, 50.0]
    b = evb.where(evb["tuning"] == "fig7b")
    assert b["n_diverged"].tolist() == [0, 0, 1] and b["n_ok"].tolist() == [2, 2, 1]
    assert b["expected_percent"][2] == 0.0  # the one ok row at beta 2 (seed 0) is Unexpected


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
    env_backend = "svg"  # a user's choice the library must leave alone (Agg was forced before)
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
