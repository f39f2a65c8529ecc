"""jaxmon._src.analysis.sensitivity_grid: the --wrt columns, the heat map's beta and the curves'
points, the boundary table's rows where no beta is Expected, the three figures from hand-built
tables (valid PNGs, every figure closed), and (slow) grid runs whose d mu / d alpha and
d mu / d x_imp columns match central differences of their own mu. The
command's run (files, d mu / d beta, --wrt and --boundary against finite differences and
Algorithm 1) is tests/cli/test_sensitivity.py."""

import numpy as np
import pytest

import jaxmon as jm
from jaxmon._src.analysis import sensitivity_grid as sg
from jaxmon._src.io.results import Table

PNG = b"\x89PNG\r\n\x1a\n"


def test_wrt_columns():
    p = jm.default_params()
    assert sg.wrt_columns(["world.k_c", "control.K_x", "world.robot.D[2]"], p) == [
        ("dmu_dworld.k_c", "world.k_c", None),
        ("dmu_dcontrol.K_x[0]", "control.K_x", 0), ("dmu_dcontrol.K_x[1]", "control.K_x", 1),
        ("dmu_dcontrol.K_x[2]", "control.K_x", 2),
        ("dmu_dworld.robot.D[2]", "world.robot.D", 2),
    ]  # fmt: skip
    assert sg.wrt_columns([], p) == []
    with pytest.raises(ValueError, match=r"^--wrt names dmu_dcontrol.K_x\[1\] more than once$"):
        sg.wrt_columns(["control.K_x", "control.K_x[1]"], p)
    with pytest.raises(ValueError, match=r"unknown parameter 'world.kc'; allowed: believed.B"):
        sg.wrt_columns(["world.kc"], p)
    with pytest.raises(ValueError, match=r"allowed indices: 0 .. 2"):
        sg.wrt_columns(["control.K_x[3]"], p)


def test_heat_beta_and_curve_points():
    assert sg.heat_beta(jm.Grid((90.0,), (0.3,), (-3.0, -1.0, 1.0, 4.0))) == -1.0  # tie: smaller
    assert sg.heat_beta(jm.Grid((90.0,), (0.3,), (2.0, -0.5, 5.0))) == -0.5
    g = jm.Grid((60.0, 75.0, 90.0, 105.0, 120.0), (0.2, 0.3, 0.4), (0.0,))
    assert sg.curve_points(g) == [(60.0, 0.2), (75.0, 0.3), (105.0, 0.3), (120.0, 0.4)]
    assert sg.curve_points(jm.Grid((90.0,), (0.3,), (0.0,))) == [(90.0, 0.3)]
    assert sg.curve_points(g, n=2) == [(60.0, 0.2), (120.0, 0.4)]


def _table(grid, names=("fig7a", "fig7b")):
    """A sensitivity table over ``grid`` with made-up values: mu = 1 - |beta| / 3 and
    d mu / d beta its slope, one row per status besides ok."""
    pts = grid.points()
    n = len(grid)
    cols = {c: [] for c in sg.CSV_COLUMNS}
    for name in names:
        mu = 1.0 - np.abs(pts["beta_deg"]) / 3.0
        status = np.full(n, "ok", dtype=object)
        status[1], status[2] = "undecided", "diverged"
        mu[2] = np.nan
        for k in ("alpha_deg", "x_imp", "beta_deg"):
            cols[k].append(pts[k])
        cols["tuning"].append(np.full(n, name))
        cols["mu"].append(mu)
        cols["verdict"].append(np.where(mu >= 0, "Expected", "not Expected"))
        for c, _, _ in sg.DERIVATIVES:
            cols[c].append(-np.sign(pts["beta_deg"]) / 3.0)
        cols["status"].append(status.astype(str))
    return Table({k: np.concatenate(v) for k, v in cols.items()})


def test_figures_written(tmp_path):
    grid = jm.Grid((80.0, 90.0, 100.0), (0.25, 0.35), (-2.0, 0.0, 2.0))
    t = _table(grid, names=("fig7b",))
    sg.plot_heatmap(t, grid, tmp_path / "h.png", title="t")
    sg.plot_mu_vs_beta(t, grid, tmp_path / "m.png")
    bt = Table({
        "alpha_deg": np.array([80.0, 90.0, 100.0] * 2), "x_imp": np.array([0.25] * 3 + [0.35] * 3),
        "tuning": np.array(["fig7b"] * 6),
        "beta_lo": np.array([-3.0, -2.5, -2.0, -3.5, np.nan, -2.0]),
        "beta_hi": np.array([3.0, 2.5, 2.0, 3.0, 2.0, np.nan]),
    })  # fmt: skip
    sg.plot_boundary(bt, tmp_path / "b.png")
    import matplotlib.image as mpimg

    for f in ("h.png", "m.png", "b.png"):
        data = (tmp_path / f).read_bytes()
        assert data.startswith(PNG), f
        img = mpimg.imread(tmp_path / f)
        assert img.shape[0] > 400 and img.shape[1] > 600  # 150 dpi, at least 5 x 3.6 in
    assert not list(tmp_path.glob(".*.tmp"))  # written atomically
    import matplotlib.pyplot as plt

    assert plt.get_fignums() == []  # every figure closed


def test_boundary_rows_without_an_expected_beta():
    """No Expected ok row for a point: status no_expected_beta, NaNs, and no simulation run."""
    grid = jm.Grid((80.0, 100.0), (0.3,), (-1.0, 1.0))
    t = _table(grid, names=("fig7b",))
    t = Table({**{c: t[c] for c in t.columns}, "mu": -np.abs(t["mu"]) - 0.1})
    bt = sg.grid_boundary([("fig7b", jm.tuning("fig7b"))], grid, t, 0.0, jm.SimConfig())
    assert bt.columns == sg.BOUNDARY_COLUMNS and len(bt) == 2
    assert bt["status"].tolist() == ["no_expected_beta"] * 2
    assert bt["alpha_deg"].tolist() == [80.0, 100.0] and (bt["iterations"] == 0).all()
    assert np.isnan(np.asarray(bt["beta_lo"], float)).all()


@pytest.mark.slow
def test_grid_derivatives_match_central_differences():
    """Two 3-point runs, alpha 90 +- h and x_imp 0.3 +- h at beta 1 deg (where the margin is
    smooth), through ONE compiled block program (the settings of tests/cli/test_sensitivity.py's
    run): the d mu / d alpha and d mu / d x_imp columns at the centre against central
    differences of each run's own mu; truncation O(h^2), round-off ~1e-12 / h: rtol 1e-3."""
    ha, hx = 1e-3, 1e-5
    cfg = jm.SimConfig(checkpoint=True, sensor_noise=False, duration=0.5)
    tunings = [("fig7b", jm.tuning("fig7b"))]
    for axis, h, col in (("alpha_deg", ha, "dmu_dalpha_deg"), ("x_imp", hx, "dmu_dx_imp")):
        c0 = {"alpha_deg": 90.0, "x_imp": 0.3}[axis]
        axes = {"alpha_deg": (90.0,), "x_imp": (0.3,), axis: (c0 - h, c0, c0 + h)}
        grid = jm.Grid(axes["alpha_deg"], axes["x_imp"], (1.0,))
        t = sg.grid_sensitivity(tunings, grid, 0.0, cfg)
        assert t.columns == sg.CSV_COLUMNS and (t["status"] == "ok").all()
        fd = (t["mu"][2] - t["mu"][0]) / (2 * h)
        assert abs(fd) > 1e-4, (axis, fd)
        np.testing.assert_allclose(t[col][1], fd, rtol=1e-3, err_msg=axis)
        assert (t["verdict"] == np.where(t["mu"] >= 0, "Expected", "not Expected")).all()
