"""experiments/damping_robustness.py: the loop under a joint-damping model error.

Independent reference: none (a characterisation of the calibrated defaults, docs/fidelity.md
"Known limits"). It pins the calibrated loop's robustness: at a true joint damping 40 % below
the believed one the calibrated loop stays ok, as does the same less damped joint WITHOUT the
model error (believed damping scaled with it) and the loop with the post mode's moment feedback
off; without the three robustness devices (the post mode's orientation damping D_phi_post, its
dead band rho_post and the torque loop's k_S) the same model error diverges.
"""

from __future__ import annotations

import csv
import importlib.util
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[2]


def _load():
    spec = importlib.util.spec_from_file_location("damping_robustness",
                                                  ROOT / "experiments" / "damping_robustness.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_damping_error_path(tmp_path):
    mod = _load()
    variants = ("defaults", "believed_follows", "k_m_post_0", "without_all_three")
    assert mod.main(["--out", str(tmp_path), "--scales", "1.0,0.6", "--variants",
                     ",".join(variants)]) == 0
    rows = list(csv.DictReader(open(tmp_path / "damping_robustness.csv")))
    status = {(r["variant"], r["scenario"], float(r["D_scale"])): int(r["status"]) for r in rows}
    for scen in ("alpha 90 x_imp 0.3 beta 0", "alpha 60 x_imp 0.3 beta -4"):
        assert all(status[(v, scen, 1.0)] == 0 for v in variants), scen
        assert all(status[(v, scen, 0.6)] == 0
                   for v in ("defaults", "believed_follows", "k_m_post_0")), scen
        assert status[("without_all_three", scen, 0.6)] == 1, scen


def test_bad_arguments(capsys):
    mod = _load()
    assert mod.main(["--variants", "nope"]) == 2
    assert "nope" in capsys.readouterr().err
    assert mod.main(["--scales", "a,b"]) == 2
