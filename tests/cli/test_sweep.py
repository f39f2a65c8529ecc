"""`jaxmon sweep`: bad input (one line, exit 2), resume after kill -9, 1 vs 2 devices bit for bit
(a model-uncertainty sweep: seed 1 draws its own params and sensor noise)."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from jaxmon.cli import main

GRID_TOML = """\
# 8 x 1 x 6 = 48 grid points x 2 seeds = 96 scenarios: 12 chunks of 8
alpha_deg = {start = 64, stop = 120, step = 8}
x_imp = [0.3]
beta_deg = {start = -5, stop = 5, step = 2}
"""
N_CHUNKS = 12


def _cmd(grid, out, cache, *extra):
    return [sys.executable, "-m", "jaxmon.cli", "sweep", "--grid", str(grid), "--tuning", "fig7a",
            "--tuning", "fig7b", "--chunk", "8", "--block", "8", "--duration", "0.45",
            "--out", str(out), "--cache-dir", str(cache), "--no-progress", "--seeds", "2",
            "--uncertainty", "default", *extra]


def _env(**kw):
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env.update(kw)
    return env


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli_sweep")
    (d / "grid.toml").write_text(GRID_TOML)
    return d


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["sweep", "--grid", "nope"],
         "unknown grid 'nope'; allowed: paper, small or a grid TOML file"),
        (["sweep", "--grid", "missing.toml"], "grid file 'missing.toml' not found"),
        (["sweep", "--tuning", "fig9"], "unknown tuning 'fig9'; allowed: fig7a, fig7b, fig7c"),
        (["sweep", "--seeds", "-1"], "--seeds -1; allowed: an integer >= 1"),
        (["sweep", "--chunk", "0"], "--chunk 0; allowed: an integer >= 1"),
        (["sweep", "--dtype", "float16"], "invalid choice: 'float16'"),
        (["sweep", "--seeds", "two"], "invalid int value: 'two'"),
        (["nosuchcommand"], "unknown command 'nosuchcommand'; allowed: demo"),
        (["sweep", "--uncertainty", "nope.toml"], "uncertainty file 'nope.toml' not found"),
        (["sweep", "--param", "world.kc=3"], "unknown parameter 'world.kc'; allowed: believed.B"),
        (["sweep", "--param", "control.f_press"], "--param 'control.f_press'; allowed: NAME=VALUE"),
        (["sweep", "--param", "world.robot.K[0]=-5"], "allowed: > 0"),
        (["sweep", "--param", "control.f_press=abc"], "'abc' is not a number"),
        (["sweep", "--substeps", "0"], "--substeps 0; allowed: an integer >= 1"),
        (["sweep", "--param", "world.mu=-1"], "Params.world.mu = -1.0; allowed: >= 0"),
        (["sweep", "--robot", "kuka"], "invalid choice: 'kuka'"),
    ],
)
def test_bad_input_one_line_exit_2(argv, match, capsys):
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse's own errors
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert match in err


def test_gamma_grid_needs_the_seven_joint_robot(tmp_path, capsys):
    g = tmp_path / "g.toml"
    g.write_text("alpha_deg = 90\nx_imp = 0.3\nbeta_deg = 0\ngamma_deg = [0, 3]\n")
    assert main(["sweep", "--grid", str(g), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert "gamma_deg = [0.0, 3.0]; allowed: [0] with robot 'panda_planar'" in err
    bad = tmp_path / "b.toml"
    bad.write_text("alpha_deg = 90\nx_imp = 0.3\nbeta_deg = 0\ngamma_deg = 75\n")
    assert main(["sweep", "--robot", "panda", "--grid", str(bad)]) == 2
    assert "gamma_deg = 75.0; allowed: -60 < gamma_deg < 60 deg" in capsys.readouterr().err


def test_bad_tuning_file_and_unwritable_dir(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("m_max = 10\n")
    assert main(["sweep", "--tuning", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "invalid tuning file" in err and "missing keys" in err
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    assert main(["sweep", "--out", str(blocker / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot write to output folder" in err


def test_subprocess_error_has_no_traceback():
    p = subprocess.run(check=False,
                       args=[sys.executable, "-m", "jaxmon.cli", "sweep", "--grid", "nope"],
                       capture_output=True, text=True, timeout=120, env=_env())
    assert p.returncode == 2
    assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr
    assert p.stdout == ""


@pytest.mark.slow  # three sweep processes, one killed (~30 s); .ci/run
def test_kill_resume_and_two_devices(files):
    grid, cache = files / "grid.toml", files / "cache"
    a, b = files / "a", files / "b"
    # run A on 1 device, SIGKILL as soon as the first chunk is on disk
    proc = subprocess.Popen(_cmd(grid, a, cache, "--cpu-devices", "1"), env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        if list((a / "chunks").glob("chunk_*.npz")):
            proc.send_signal(signal.SIGKILL)
            break
        time.sleep(0.002)
    proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()[-2000:]
    done = len(list((a / "chunks").glob("chunk_*.npz")))
    assert 1 <= done < N_CHUNKS
    assert not (a / "results.csv").exists()

    # rerun A: only the missing chunks are computed
    p = subprocess.run(check=False, args=_cmd(grid, a, cache, "--cpu-devices", "1"), env=_env(),
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    info = json.loads((a / "run.json").read_text())
    assert info["chunks_resumed"] >= done and info["chunks_computed"] == (
        N_CHUNKS - info["chunks_resumed"])
    assert info["devices"]["count"] == 1

    # B: uninterrupted, 2 forced host devices
    p = subprocess.run(check=False, args=_cmd(grid, b, cache), capture_output=True, text=True,
                       timeout=300, env=_env(XLA_FLAGS="--xla_force_host_platform_device_count=2"))
    assert p.returncode == 0, p.stderr[-2000:]
    info_b = json.loads((b / "run.json").read_text())
    assert info_b["devices"]["count"] == 2 and info_b["chunks_resumed"] == 0
    assert info_b["chunk"] == info["chunk"] == 8

    # exactly the same rows, bit for bit (no row lost or doubled)
    rows_a = (a / "results.csv").read_text()
    assert rows_a == (b / "results.csv").read_text()
    assert (a / "expected_vs_beta.csv").read_text() == (b / "expected_vs_beta.csv").read_text()
    lines = rows_a.splitlines()
    assert "scale_world.robot.K" in lines[0] and "offset_world.surface_dz" in lines[0]
    lines = lines[1:]
    assert len(lines) == 96 * 2
    keys = [(ln.split(",")[0], ln.split(",")[5]) for ln in lines]
    assert len(set(keys)) == len(keys)
    for k in ("scenarios", "tunings", "seeds", "plant_dt", "duration_s", "dtype", "devices",
              "chunk", "wall_s", "compile_s", "jaxmon_version", "git_commit", "counts"):
        assert k in info_b
    assert (b / "fig7.png").stat().st_size > 1000

    # resume on another device count: A's folder, one chunk lost, finished on 2 devices
    sorted((a / "chunks").glob("chunk_*.npz"))[3].unlink()
    p = subprocess.run(check=False, args=_cmd(grid, a, cache), capture_output=True, text=True,
                       timeout=300, env=_env(XLA_FLAGS="--xla_force_host_platform_device_count=2"))
    assert p.returncode == 0, p.stderr[-2000:]
    info = json.loads((a / "run.json").read_text())
    assert info["chunks_computed"] == 1 and info["devices"]["count"] == 2
    assert (a / "results.csv").read_text() == rows_a

    # the same folder with other settings: refused in one line, exit 2
    p = subprocess.run(check=False, args=_cmd(grid, a, cache, "--seeds", "3"), capture_output=True,
                       text=True, timeout=120, env=_env())
    assert p.returncode == 2 and p.stderr.count("\n") == 1
    assert "other settings (seeds)" in p.stderr and "--overwrite" in p.stderr


def test_bad_uncertainty_files(tmp_path, capsys):
    cases = {
        "unknown_leaf.toml": ('["world.kc"]\ndist = "normal"\nspread = 0.1\n',
                              "unknown parameter 'world.kc'"),
        "bad_dist.toml": ('["world.k_c"]\ndist = "cauchy"\nspread = 0.1\n',
                          "dist = 'cauchy'; allowed: normal"),
        "zero_nominal.toml": ('["world.surface_dz"]\ndist = "normal"\nspread = 0.1\n',
                              "nominal value 0"),
        "no_spread.toml": ('["world.k_c"]\ndist = "lognormal"\n', "needs spread > 0"),
        "nested.toml": ('[world.k_c]\ndist = "normal"\nspread = 0.1\n', "not a leaf spec"),
        "not_toml.toml": ("[[[", "not readable TOML"),
    }
    for name, (text, match) in cases.items():
        f = tmp_path / name
        f.write_text(text)
        assert main(["sweep", "--uncertainty", str(f)]) == 2, name
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err and match in err, (name, err)


@pytest.mark.slow  # four sweep processes (~25 s); .ci/run
def test_traced_program_cache(files):
    """With the compilation cache on, the traced block program is kept (jax.export) and a
    second run takes it from there; the results are byte-identical to a run without any cache,
    and a damaged file is reported on one line and traced again."""
    grid, cache = files / "grid.toml", files / "tcache"
    args = ["--tuning", "fig7b", "--block", "8", "--duration", "0.3", "--cpu-devices", "1"]

    def run(out, *extra):
        cmd = [sys.executable, "-m", "jaxmon.cli", "sweep", "--grid", str(grid), *args,
               "--out", str(files / out), "--no-progress", *extra]
        p = subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=300,
                           check=False)
        assert p.returncode == 0, p.stderr[-2000:]
        info = json.loads((files / out / "run.json").read_text())
        return (files / out / "results.csv").read_bytes(), info["programs"], p.stderr

    first, prog1, _ = run("t1", "--cache-dir", str(cache))
    assert prog1 == {"traced": 1, "from_cache": 0}
    (kept,) = (cache / "jaxmon-exported").glob("*.jaxexport")
    second, prog2, _ = run("t2", "--cache-dir", str(cache))
    assert prog2 == {"traced": 0, "from_cache": 1}
    plain, prog3, _ = run("t3", "--no-cache")
    assert prog3 == {"traced": 1, "from_cache": 0}
    assert first == second == plain
    kept.write_bytes(b"not a program")
    again, prog4, err = run("t4", "--cache-dir", str(cache))
    assert prog4 == {"traced": 1, "from_cache": 0} and again == plain
    assert err.count("unreadable") == 1 and "Traceback" not in err
    assert kept.read_bytes() != b"not a program"  # written again
