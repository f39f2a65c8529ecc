"""experiments/plant_step.py: verdicts and margins at several plant steps.

Independent reference: the same closed loop at a four times finer plant step (a convergence
check). Pinned here on a 5-scenario grid: frictionless, the default step's verdicts equal those
at 2.5e-5 s and its margins are within 0.05 of them; every run is ok; the friction step ratio the
script prints follows from its parts (h mu F / (v_stick m_t)), m_t a plausible corner mass.
"""

from __future__ import annotations

import csv
import importlib.util
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


def _load():
    spec = importlib.util.spec_from_file_location("plant_step",
                                                  ROOT / "experiments" / "plant_step.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow  # 2 closed-loop compilations and 4 sweeps (~25 s); .ci/run
def test_default_step_converged_frictionless(tmp_path, capsys):
    grid = tmp_path / "grid.toml"
    grid.write_text("alpha_deg = [90]\nx_imp = [0.3]\nbeta_deg = [-4, -2, 0, 2, 4]\n")
    assert _load().main(["--grid", str(grid), "--substeps", "10,40", "--friction",
                         "0:0.01,0.3:0.01", "--tuning", "fig7b", "--out", str(tmp_path)]) == 0
    rows = list(csv.DictReader(open(tmp_path / "plant_step.csv")))
    assert len(rows) == 4
    r = {(float(x["mu"]), int(x["substeps"])): x for x in rows}
    default = r[(0.0, 10)]
    assert int(default["n"]) == 5 and int(default["same_verdict"]) == 5
    assert int(default["not_ok"]) == 0 and float(default["max_margin_diff"]) < 0.05
    assert float(r[(0.0, 40)]["max_margin_diff"]) == 0.0  # the reference itself
    assert float(default["stick_ratio"]) == 0.0  # mu = 0: no friction to resolve
    ratio = float(r[(0.3, 10)]["stick_ratio"])
    m_t = 1e-4 * 0.3 * 48.0 / (0.01 * ratio)
    assert 0.3 < m_t < 5.0, m_t  # kg: a plate corner's tangential mass on the Panda's wrist
    assert float(r[(0.3, 40)]["stick_ratio"]) == pytest.approx(ratio / 4, rel=1e-12)
    assert "m_t =" in capsys.readouterr().out


def test_bad_arguments(capsys):
    mod = _load()
    assert mod.main(["--substeps", "10"]) == 2
    assert "--substeps" in capsys.readouterr().err
    assert mod.main(["--friction", "0.3:0"]) == 2
    assert "v_stick > 0" in capsys.readouterr().err
    assert mod.main(["--friction", "x"]) == 2
