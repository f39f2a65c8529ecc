"""``jaxmon crosscheck``: one-line errors and exit 2 for bad scenarios and folders, exit 0 / 1 from
the quantities' verdicts and the summary line (the checks replaced by constructed rows, through
tests/_cli.py's run_cli), and (slow) the full command with MJX. The checks themselves are in
tests/analysis/test_crosscheck.py."""

import math

import pytest
from _cli import run_cli

from jaxmon._src.analysis.crosscheck import Row, ScenarioResult
from jaxmon.cli import main


@pytest.mark.parametrize(
    "argv",
    [["--scenario", "90,0.3"], ["--scenario", "200,0.3,0"], ["--scenario", "a,b,c"]],
)
def test_cli_bad_input_exit_2(argv, capsys):
    assert main(["crosscheck", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "crosscheck" in err[0]


@pytest.mark.slow
def test_cli_with_mjx(tmp_path, capsys):
    """Full command incl. MJX (compiles for ~1 min on 2 CPUs)."""
    rc = main(["crosscheck", "--out", str(tmp_path), "--scenario", "90,0.3,0"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert (tmp_path / "crosscheck.csv").exists() and list(tmp_path.glob("*.png"))
    rows = (tmp_path / "crosscheck.csv").read_text().splitlines()
    assert any("mjx vs C" in r for r in rows) and not math.isnan(len(rows))


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--scenario", "nan,0.3,0"], "--scenario 'nan,0.3,0': allowed 0 < alpha < 180"),
        (["--scenario", "90,0.5,0"], "0.15 <= x_imp <= 0.45"),
        (["--scenario", "90,0.3,20"], "-15 <= beta <= 15"),
        (["--scenario", "90,0.3,0", "--scenario", "90;0.3;0"], "need ALPHA,X_IMP,BETA (three"),
        (["--bogus"], "unrecognized arguments: --bogus"),
        (["--scenario", "90,0.3,0,2"], "GAMMA with --robot panda"),
        (["--robot", "panda", "--scenario", "90,0.3,0,20"], "-15 <= gamma <= 15"),
        (["--robot", "panda", "--scenario", "90,0.3"], "three or four numbers"),
        (["--robot", "ur5"], "invalid choice: 'ur5'"),
    ],
)
def test_bad_arguments_one_line(argv, match):
    rc, out, err = run_cli(["crosscheck", *argv])
    assert rc == 2 and out == "" and err.count("\n") == 1 and match in err, err


def test_unwritable_out_folder(tmp_path):
    f = tmp_path / "file"
    f.write_text("")
    rc, _, err = run_cli(["crosscheck", "--out", str(f / "sub"), "--no-mjx"])
    assert rc == 2 and err.startswith("jaxmon crosscheck: error: --out ") and err.count("\n") == 1


def _fake(calls, failing=()):
    """check_scenario's stand-in: two rows per scenario, the quantities in ``failing`` outside
    their tolerance."""

    def check(a, x, b, use_mjx=True, mjx_runner=None):
        calls.append((a, x, b, use_mjx))
        lab = f"a{a:g} x{x:g} b{b:+g}"
        rows = [Row(lab, q, "m/s", "mujoco", jaxmon=1.0, mujoco=1.0 + e, abs_err=e, rel_err=e,
                    tol=1e-3, passed=q not in failing) for q, e in (("qd+", 1e-4), ("F", 5e-3))]
        return ScenarioResult(rows, {})

    return check


def test_exit_code_and_summary_from_the_rows(tmp_path, monkeypatch):
    import jaxmon.cli.crosscheck as cmd

    calls = []
    monkeypatch.setattr(cmd, "check_scenario", _fake(calls))
    argv = ["crosscheck", "--out", str(tmp_path), "--no-mjx", "--no-plots",
            "--scenario", "90,0.3,0", "--scenario", "60,0.2,-4"]  # fmt: skip
    rc, out, _ = run_cli(argv)
    assert rc == 0 and calls == [(90.0, 0.3, 0.0, False), (60.0, 0.2, -4.0, False)]
    assert out.startswith("crosscheck: 4/4 quantities inside tolerance over 2 scenarios")
    assert "(worst: F [a90 x0.3 b+0] err 5.00e-03 / tol 1.0e-03)" in out and "MJX skipped" in out
    lines = (tmp_path / "crosscheck.csv").read_text().splitlines()
    assert len(lines) == 5 and lines[1].startswith("a90 x0.3 b+0,qd+,m/s,mujoco,1,")
    assert not list(tmp_path.glob("*.png"))
    monkeypatch.setattr(cmd, "check_scenario", _fake([], failing=("F",)))
    rc, out, _ = run_cli(argv)
    assert rc == 1 and out.startswith("crosscheck: 2/4 quantities inside tolerance")
