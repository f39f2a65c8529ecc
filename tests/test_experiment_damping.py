"""experiments/damping_robustness.py: the measured path of the loop's damping-error instability.

Independent reference: none (a characterisation of the calibrated defaults, README "Known
limits"). It pins the diagnosis: at a true joint damping 40 % below the believed one the
calibrated loop diverges, while the same less damped joint WITHOUT the model error (believed
damping scaled with it), or with the post mode's moment feedback off, stays ok. When a fix makes
``defaults`` stable this test is to be updated with the README.
"""

from __future__ import annotations

import csv
import importlib.util
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _load():
    spec = importlib.util.spec_from_file_location("damping_robustness",
                                                  ROOT / "experiments" / "damping_robustness.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_damping_error_path(tmp_path):
    mod = _load()
    assert mod.main(["--out", str(tmp_path), "--scales", "1.0,0.6",
                     "--variants", "defaults,believed_follows,k_m_post_0"]) == 0
    rows = list(csv.DictReader(open(tmp_path / "damping_robustness.csv")))
    status = {(r["variant"], r["scenario"], float(r["D_scale"])): int(r["status"]) for r in rows}
    scen = "alpha 90 x_imp 0.3 beta 0"
    assert all(status[(v, scen, 1.0)] == 0 for v in ("defaults", "believed_follows", "k_m_post_0"))
    assert status[("defaults", scen, 0.6)] == 1
    assert status[("believed_follows", scen, 0.6)] == 0
    assert status[("k_m_post_0", scen, 0.6)] == 0


def test_bad_arguments(capsys):
    mod = _load()
    assert mod.main(["--variants", "nope"]) == 2
    assert "nope" in capsys.readouterr().err
    assert mod.main(["--scales", "a,b"]) == 2
