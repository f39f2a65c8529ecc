"""`jaxmon sensitivity`: CSV gradients vs a central finite difference, files, --boundary, bad
input."""

import csv

import jax.numpy as jnp
import numpy as np
import pytest

import jaxmon as jm
from jaxmon._src.analysis.sensitivity_grid import BOUNDARY_COLUMNS, CSV_COLUMNS
from jaxmon._src.monitor.classifier import Mode
from jaxmon._src.plant.simulate import closed_loop
from jaxmon.cli import main

# one sensitivity run with derivatives and a boundary search, shared by the module (~45 s)
pytestmark = pytest.mark.slow

H = 1e-3  # deg, finite-difference step
B0 = 1.0  # deg: at beta 0 and 0.5 the active slack is a discrete one (d mu / d beta = 0 there)
# one (alpha, x_imp), beta = B0 - H, B0, B0 + H: the CSV's own mu at +-H gives the central
# difference
GRID_TOML = f"alpha_deg = 90.0\nx_imp = 0.3\nbeta_deg = [{B0 - H}, {B0}, {B0 + H}]\n"
DURATION = "0.5"
WRT_COLUMNS = ("dmu_dworld.k_c", "dmu_dcontrol.K_x[0]", "dmu_dcontrol.K_x[1]",
               "dmu_dcontrol.K_x[2]")


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli_sensitivity")
    (d / "grid.toml").write_text(GRID_TOML)
    out = d / "out"
    rc = main(["sensitivity", "--grid", str(d / "grid.toml"), "--duration", DURATION, "--out",
               str(out), "--cache-dir", str(d / "cache"), "--boundary", "--wrt", "world.k_c",
               "--wrt", "control.K_x"])
    assert rc == 0
    return out


def test_files_written(run_dir):
    for f in ("sensitivity.csv", "dmu_dbeta.png", "mu_vs_beta.png", "boundary.csv", "boundary.png"):
        assert (run_dir / f).stat().st_size > 0, f
    rows = _rows(run_dir / "sensitivity.csv")
    assert tuple(rows[0]) == (*CSV_COLUMNS[:-1], *WRT_COLUMNS, "status")
    assert len(rows) == 3 and {r["tuning"] for r in rows} == {"fig7b"}
    assert all(r["status"] == "ok" for r in rows)
    assert tuple(_rows(run_dir / "boundary.csv")[0]) == BOUNDARY_COLUMNS


def test_dmu_dbeta_matches_central_difference(run_dir):
    """d mu / d beta at beta = B0 equals (mu(B0 + H) - mu(B0 - H)) / 2H from the same CSV.

    The margin is smooth there (the same impact decides, the same slack is active); the central
    difference's truncation error is O(H^2 mu''') ~ 1e-6 relative, round-off ~1e-12 / H: rtol 1e-4.
    """
    rows = {float(r["beta_deg"]): r for r in _rows(run_dir / "sensitivity.csv")}
    fd = (float(rows[B0 + H]["mu"]) - float(rows[B0 - H]["mu"])) / (2 * H)
    g = float(rows[B0]["dmu_dbeta_deg"])
    assert abs(g) > 1e-3  # a non-trivial derivative
    np.testing.assert_allclose(g, fd, rtol=1e-4)
    # the other derivative columns are finite numbers
    for c in CSV_COLUMNS[6:-1]:
        assert np.isfinite(float(rows[B0][c])), c


def test_dmu_dparams_match_central_difference(run_dir):
    """--wrt: d mu / d world.k_c and d mu / d control.K_x[1] at beta = B0 against central
    differences of jm.margin with the params changed (the CSV's default temperature 0)."""
    import jax

    from jaxmon._src.model.params import get_leaf, set_leaf

    rows = {float(r["beta_deg"]): r for r in _rows(run_dir / "sensitivity.csv")}
    cfg = jm.SimConfig(checkpoint=True, sensor_noise=False, duration=float(DURATION))
    tu = jm.tuning("fig7b")
    sc = jm.Scenario(alpha_deg=90.0, x_imp=0.3, beta_deg=B0).as_arrays()
    p0 = jm.default_params(cfg)
    f = jax.jit(lambda p: jm.margin(tu, sc, 0.0, cfg, params=p, max_window=15))
    np.testing.assert_allclose(float(f(p0)), float(rows[B0]["mu"]), rtol=1e-9)
    for col, leaf, h in (("dmu_dworld.k_c", "world.k_c", 2.0),
                         ("dmu_dcontrol.K_x[1]", "control.K_x[1]", 3e-3)):
        v = float(get_leaf(p0, leaf))
        fd = (float(f(set_leaf(p0, leaf, v + h))) - float(f(set_leaf(p0, leaf, v - h)))) / (2 * h)
        g = float(rows[B0][col])
        np.testing.assert_allclose(g * v, fd * v, rtol=1e-3, atol=1e-7, err_msg=col)


def test_boundary_flips_the_verdict(run_dir):
    """Each flip is bracketed: Algorithm 1 (jm.classify, an independent evaluation) says Expected
    at the bracket's inner end and not at its outer end, the two <= 1e-3 deg apart, the flip
    between them. (The verdict need not be monotone in beta: an Expected gap can lie between the
    start and the flip, so points a fixed distance inside the flip are not checked.)"""
    (row,) = _rows(run_dir / "boundary.csv")
    assert row["status"] == "ok"
    lo, hi = float(row["beta_lo"]), float(row["beta_hi"])
    assert lo < float(row["beta_start"]) < hi
    cfg = jm.SimConfig(checkpoint=True, sensor_noise=False, duration=float(DURATION))
    tu = jm.tuning("fig7b")

    def verdict(beta):
        s = jm.Scenario(alpha_deg=90.0, x_imp=0.3, beta_deg=jnp.asarray(beta)).as_arrays()
        return int(jm.classify(tu, closed_loop(s, cfg)).verdict)

    for side in ("lo", "hi"):
        inner, outer = float(row[f"{side}_inner"]), float(row[f"{side}_outer"])
        flip = float(row[f"beta_{side}"])
        assert abs(outer - inner) <= 1e-3 + 1e-12 and min(inner, outer) <= flip <= max(inner, outer)
        assert verdict(inner) == Mode.Expected and verdict(outer) != Mode.Expected, side
    assert verdict(float(row["beta_start"])) == Mode.Expected


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--tuning", "fig9"], "unknown tuning 'fig9'; allowed: fig7a"),
        (["--grid", "nope"], "unknown grid 'nope'; allowed: paper, small or a grid TOML file"),
        (["--grid", "missing.toml"], "grid file 'missing.toml' not found"),
        (["--temperature", "-0.1"], "--temperature -0.1; allowed: a number >= 0"),
        (["--temperature", "nan"], "--temperature nan; allowed: a number >= 0"),
        (["--duration", "0.1"], "--duration 0.1; allowed: > t_d"),
        (["--temperature", "hot"], "invalid float value: 'hot'"),
        (["--wrt", "world.kc"], "unknown parameter 'world.kc'; allowed: believed.B"),
        (["--param", "task.t_d=x"], "'x' is not a number"),
        # refused before anything is allocated or written (jaxmon.runtime.sensitivity_memory)
        (["--grid", "paper", "--chunk", "100000", "--duration", "100"],
         "the gradient pass needs about"),
    ],
)
def test_bad_input_one_line_exit_2(argv, match, capsys, tmp_path):
    try:
        rc = main(["sensitivity", "--out", str(tmp_path / "o"), *argv])
    except SystemExit as exc:  # argparse's own errors
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2
    assert len(err.strip().splitlines()) == 1 and match in err, err


def test_unwritable_out_dir_exit_2(capsys, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    rc = main(["sensitivity", "--out", str(blocker / "sub")])
    err = capsys.readouterr().err
    assert rc == 2
    assert len(err.strip().splitlines()) == 1 and "cannot write to output folder" in err, err
