"""experiments/data_driven_reference.py end to end on a tiny configuration: it runs, writes
its PNG / CSV / JSON, its table has the model-based, data-driven and biased references
side by side per beta with percentages in [0, 100], and the data-driven reference spans the
window asked for."""

import csv
import json
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.mark.slow  # the experiment end to end (~11 s); .ci/run
def test_data_driven_experiment_tiny(tmp_path):
    out = tmp_path / "ddr"
    cmd = [sys.executable, str(ROOT / "experiments" / "data_driven_reference.py"), "--train", "2",
           "--seeds", "1", "--beta-max", "2", "--window", "0.15", "--out", str(out)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    for f in ("expected_vs_beta.csv", "expected_vs_beta.png", "reference.csv", "reference.json",
              "reference.png", "runs.csv"):
        assert (out / f).stat().st_size > 0, f
    rows = list(csv.DictReader(open(out / "expected_vs_beta.csv")))
    names = {r["tuning"] for r in rows}
    assert "model-based (eq. 4)" in names and "data-driven" in names
    assert any("+5%" in n for n in names) and any("-5%" in n for n in names)
    for r in rows:
        assert float(r["beta_deg"]) in (-2.0, -1.0, 0.0, 1.0, 2.0)
        pct = float(r["expected_percent"])
        assert 0.0 <= pct <= 100.0
    ref = json.loads((out / "reference.json").read_text())
    tau = [float(r["tau_s"]) for r in csv.DictReader(open(out / "reference.csv"))]
    assert abs(tau[-1] - 0.15) <= 1e-3 + 1e-12 and len(tau) >= 100
    assert isinstance(ref, dict)
