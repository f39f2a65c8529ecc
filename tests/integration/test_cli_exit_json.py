"""``jaxmon monitor --exit-code`` and ``jaxmon simulate --json``.

--exit-code: 0 Expected, 1 Unexpected, 3 YetUnknown; 2 stays bad input. A YetUnknown log is a
nominal log cut 30 ms after its impacts (xi = 100 ms not yet elapsed).
"""

from __future__ import annotations

import json

import pytest
from _cli import run_cli as _run

from jaxmon._src.io.logs import sidecar_path


@pytest.fixture(scope="module")
def sims(tmp_path_factory):
    """{name: (log path, simulate --json report)} for beta 0 and 8; 'cut': b0 ending at 0.28 s."""
    d = tmp_path_factory.mktemp("exit")
    out = {}
    for name, beta in (("b0", "0"), ("b8", "8")):
        path = d / f"{name}.csv"
        rc, text, err = _run(["simulate", "--beta", beta, "--log", str(path), "--json"])
        assert rc == 0, err
        out[name] = (path, json.loads(text))  # ONE JSON object on stdout, nothing else
    lines = out["b0"][0].read_text().splitlines()
    cut = d / "cut.csv"
    cut.write_text("\n".join(lines[: 1 + 281]) + "\n")  # samples 0 .. 0.280 s
    sidecar_path(cut).write_text(sidecar_path(out["b0"][0]).read_text())
    out["cut"] = (cut, None)
    return out


@pytest.mark.parametrize(
    "name, verdict, code",
    [("b0", "Expected", 0), ("b8", "Unexpected", 1), ("cut", "YetUnknown", 3)]
)
def test_exit_code_is_the_verdict(sims, name, verdict, code):
    path = sims[name][0]
    rc, out, _ = _run(["monitor", str(path)])
    assert rc == 0 and f"verdict: {verdict}" in out  # without --exit-code: 0 with any verdict
    rc, out, _ = _run(["monitor", str(path), "--exit-code"])
    assert rc == code and f"verdict: {verdict}" in out
    rc, out, _ = _run(["monitor", str(path), "--exit-code", "--json"])
    assert rc == code and json.loads(out)["verdict"] == verdict


def test_exit_code_bad_input_is_2(sims, tmp_path):
    rc, _, err = _run(["monitor", str(tmp_path / "none.csv"), "--exit-code"])
    assert rc == 2 and len(err.strip().splitlines()) == 1


def test_help_documents_exit_codes():
    rc, out, _ = _run(["monitor", "--help"])
    assert rc == 0
    text = " ".join(out.split())
    assert "0 Expected, 1 Unexpected, 3 YetUnknown (2: bad input)" in text


def test_simulate_json(sims):
    path, rep = sims["b8"]
    assert rep["scenario"] == {
        "alpha_deg": 90.0, "x_imp": 0.3, "beta_deg": 8.0, "gamma_deg": 0.0, "seed": 0,
        "noise": False, "robot": "panda_planar",
    }  # fmt: skip
    assert rep["status"] == "ok" and rep["verdict"] == "Unexpected" and rep["tuning"] == "fig7b"
    assert rep["inst"] == "Unexpected" and rep["margin"] < 0 and rep["t_d"] == 0.25
    assert rep["n_impacts"] == len(rep["impact_times"]) >= 1
    assert 0.2 < rep["first_contact"] <= rep["impact_times"][0]
    assert rep["wrote"] == [str(path), str(sidecar_path(path))]
    # the same numbers as the monitor reads back from the written log
    rc, out, _ = _run(["monitor", str(path), "--json"])
    mon = json.loads(out)
    assert mon["verdict"] == rep["verdict"]
    assert mon["impact_times"] == pytest.approx(rep["impact_times"], abs=1e-12)
    assert mon["margin"] == pytest.approx(rep["margin"], abs=1e-9)
    assert sims["b0"][1]["verdict"] == "Expected" and sims["b0"][1]["margin"] > 0
