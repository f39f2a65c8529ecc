"""``jaxmon bench``: its argument errors (one line, exit 2, before anything is measured) and the
table it prints from a result (a constructed result: the ratios, sweep times and flop shares
against hand computation). The measurements themselves (``--quick``) are checked in
tests/analysis/test_bench.py."""

import pytest
from _cli import run_cli

from jaxmon.cli import main
from jaxmon.cli.bench import report


def test_bench_bad_input_one_line(capsys):
    assert main(["bench", "--cpu-devices", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--cpu-devices" in err[0]


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--cpu-devices", "-3"],
         "jaxmon bench: error: --cpu-devices -3; allowed: an integer >= 1"),
        (["--grid", "huge"], "argument --grid: invalid choice: 'huge'"),
        (["--cpu-devices", "two"], "argument --cpu-devices: invalid int value: 'two'"),
    ],
)
def test_bad_arguments_one_line(argv, match):
    rc, out, err = run_cli(["bench", *argv])
    assert rc == 2 and out == "" and err.count("\n") == 1 and match in err, err


def test_unwritable_out(tmp_path):
    f = tmp_path / "file"
    f.write_text("")
    rc, _, err = run_cli(["bench", "--quick", "--out", str(f / "b.json")])
    assert rc == 2 and "is not writable" in err and err.count("\n") == 1, err


def _result():
    loops = {"jit(sweep_block)/vmap(jit(closed_loop))/while": (600, 3.0e12),
             "jit(sweep_block)/vmap(jit(closed_loop))/while/body/closed_call/while": (6000, 6.0e12),
             "jit(sweep_block)/vmap(vmap(jit(_run_monitor_jit)))/while": (600, 0.6e12),
             "jit(sweep_block)/random_normal/while": (4, 0.4e12)}  # fmt: skip
    cold = {"grid": "paper", "scenarios": 7161, "tunings": ["fig7a", "fig7b"], "duration_s": 0.6,
            "plant_dt": 1e-4, "plant_steps": 4.3e7, "jax_version": "0.x", "devices": 2,
            "rate": 8.0e6, "rate_with_compile": 4.0e6, "compile_s": 12.5, "maxrss_mb": 900.0,
            "flops_total": 1.0e13, "transcendentals_total": 2.0e10, "flop_rate": 2.0e10,
            "flops_xla": 1.0e9, "flops_once": 1.01e9, "loops": loops, "xla_flags": "--f"}
    warm = {"rate_with_compile": 6.0e6, "compile_s": 2.0, "rate": 8.2e6, "maxrss_mb": 800.0}
    return {
        "jaxmon": {"float64_cold": cold, "float64_warm": warm},
        "machine": {"cpus": 2, "cpu": "test cpu", "peak_fp64": 1.0e11},
        "load": {"before": 1.0, "after": 2.5}, "paper_steps": 4.8e9,
        "mujoco": {"nthread": 2, "rate": 5.0e5, "n_scenarios": 64, "nstep": 6000, "wall_s": 3.0},
        "reference": {"rate": 1.0e4, "s_per_scenario": 0.6, "n_scenarios": 4},
        "mjx": {"batch": 64, "devices": 2, "rate": 2.0e5, "steps": 600, "compile_s": 40.0},
        "maxrss_mb": 1000.0,
    }  # fmt: skip


def test_report_table():
    lines = report(_result()).splitlines()
    assert lines[0].startswith("jaxmon bench: grid paper (7161 scenarios x 2 tunings, 0.6 s at "
                               "plant dt 0.0001 s = 43.0 M plant scenario-steps), 2 CPUs")
    rows = {ln[:44].strip(): ln[44:].split() for ln in lines if ln[:44].strip().startswith(
        ("jaxmon float64", "MuJoCo", "NumPy", "MJX"))}  # fmt: skip
    # M steps/s, the paper sweep's time (4.8e9 steps / rate), jaxmon's rate / the row's
    assert rows["jaxmon float64 (compute, compile apart)"][:4] == ["8.000", "10.0", "min", "1.0"]
    assert rows["jaxmon float64, cold compile included"][:4] == ["4.000", "20.0", "min", "2.0"]
    assert rows["MuJoCo C rollout, 2 threads"][:4] == ["0.500", "2.7", "h", "16.0"]
    assert rows["NumPy reference, 1 core"][:4] == ["0.010", "133.3", "h", "800.0"]
    assert rows["NumPy reference, ideal 2 processes"][:4] == ["0.020", "66.7", "h", "400.0"]
    assert rows["MJX CPU, batch 64 on 2 devices"][:4] == ["0.200", "6.7", "h", "40.0"]
    text = "\n".join(lines)
    assert ("ratios (jaxmon float64 compute rate / other): MuJoCo C 16.0x, reference 800x (1 core)"
            " / 400x (ideal all cores), MJX 40x") in text
    assert "= 20.0 % of 100 GFLOP/s fp64 peak (232558 flops per plant scenario-step" in text
    # the biggest loops by flops, by their readable names
    assert ("share of the flops (loop: trip count): plant substeps x6000: 60 %; closed loop "
            "(1 kHz) x600: 30 %; monitor (1 kHz x tunings) x600: 6 %; sensor-noise RNG x4: 4 %"
            ) in text  # fmt: skip
    assert ("peak RSS (ru_maxrss) per sweep process: float64_cold 900 MB, "
            "float64_warm 800 MB") in text
    assert "float32" not in text  # no float32 sweep: no float32 rows


def test_report_short_times():
    r = _result()
    r["paper_steps"] = 4.0e8  # 50 s at 8 M steps/s
    line = next(ln for ln in report(r).splitlines() if ln.startswith("jaxmon float64 (compute"))
    assert line[44:].split()[:4] == ["8.000", "50.0", "s", "1.0"]
