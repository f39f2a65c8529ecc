"""`jaxmon sweep` over two real processes joined by jax.distributed on localhost (CPU: two
processes of one device each see 2 global devices): one output folder, the single-process
results.csv byte for byte (verdicts and margins exactly), the process count in run.json, and a
process killed (SIGKILL) after its first chunk and started again completing the sweep; bad
combinations of the flags refused on one line (exit 2)."""

import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from jaxmon.cli import main

pytestmark = pytest.mark.slow  # two- and three-process sweeps (~35 s in all); .ci/run

# 8 x 1 x 6 = 48 grid points, 1 seed: 6 chunks of 8, 3 per process
GRID_TOML = """\
alpha_deg = {start = 64, stop = 120, step = 8}
x_imp = [0.3]
beta_deg = {start = -5, stop = 5, step = 2}
"""
N_CHUNKS = 6
TIMEOUT = 300


def _cmd(d, out, *extra):
    return [sys.executable, "-m", "jaxmon.cli", "sweep", "--grid", str(d / "grid.toml"),
            "--tuning", "fig7b", "--chunk", "8", "--block", "8", "--duration", "0.45",
            "--cpu-devices", "1", "--cache-dir", str(d / "cache"), "--no-progress",
            "--out", str(out), *extra]


def _env():
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env["JAX_PLATFORMS"] = "cpu"
    return env


def _port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def _joined(d, out, port, k):
    return _cmd(d, out, "--coordinator", f"localhost:{port}", "--num-processes", "2",
                "--process-id", str(k))


def _start(cmd):
    return subprocess.Popen(cmd, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _finish(p):
    out, err = p.communicate(timeout=TIMEOUT)
    assert p.returncode == 0, err[-3000:]
    return out


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("distributed")
    (d / "grid.toml").write_text(GRID_TOML)
    ref = d / "ref"
    p = subprocess.run(_cmd(d, ref), env=_env(), capture_output=True, text=True,
                       timeout=TIMEOUT, check=False)
    assert p.returncode == 0, p.stderr[-3000:]
    return d, (ref / "results.csv").read_bytes()


def test_two_processes_give_the_single_process_results(files):
    d, ref = files
    out, port = d / "two", _port()
    procs = [_start(_joined(d, out, port, k)) for k in (0, 1)]
    outs = [_finish(p) for p in procs]
    assert (out / "results.csv").read_bytes() == ref  # verdicts and margins, every bit
    info = json.loads((out / "run.json").read_text())
    assert info["devices"]["processes"] == 2 and info["devices"]["global"] == 2
    assert info["devices"]["count"] == 1 and info["chunks"] == N_CHUNKS
    assert info["chunks_computed"] == 3 and info["chunks_other_processes"] == 3
    assert "(process 0 of 2)" in outs[0] and "process 1 of 2: done" in outs[1]
    assert sorted(f.name for f in (out / "chunks").glob("chunk_*.npz")) == [
        f"chunk_{i:05d}.npz" for i in range(N_CHUNKS)]


def test_killed_process_started_again_completes_the_sweep(files):
    """Process 1 is killed (SIGKILL) as soon as one of its chunks is on disk; process 0 goes on
    and waits for the missing chunks; process 1 started again with the same command rejoins,
    computes only its missing chunks, and process 0 writes the single-process results."""
    d, ref = files
    out, port = d / "killed", _port()
    p0 = _start(_joined(d, out, port, 0))
    p1 = _start(_joined(d, out, port, 1))
    mine = [out / "chunks" / f"chunk_{i:05d}.npz" for i in range(1, N_CHUNKS, 2)]
    t0 = time.monotonic()
    while not any(f.exists() for f in mine):
        assert p1.poll() is None, p1.communicate()[1][-3000:]
        assert time.monotonic() - t0 < TIMEOUT
        time.sleep(0.02)
    p1.send_signal(signal.SIGKILL)
    p1.communicate(timeout=30)
    done1 = sum(f.exists() for f in mine)
    time.sleep(1.0)
    assert p0.poll() is None  # process 0 survives a killed process (and waits for its chunks)
    assert not (out / "results.csv").exists() or done1 == len(mine)
    again = _finish(_start(_joined(d, out, port, 1)))
    _finish(p0)
    assert (out / "results.csv").read_bytes() == ref
    assert f"{len(mine) - done1} chunk(s) computed" in again
    info = json.loads((out / "run.json").read_text())
    assert info["devices"]["processes"] == 2 and info["chunks_computed"] == 3


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--process-id", "0"], "--process-id without --coordinator and --num-processes; allowed"),
        (["--coordinator", "localhost:1234", "--num-processes", "2"],
         "--coordinator --num-processes without --process-id"),
        (["--coordinator", "localhost:1234", "--num-processes", "2", "--process-id", "2"],
         "--process-id 2; allowed: 0 .. 1 (--num-processes 2)"),
        (["--coordinator", "localhost:1234", "--num-processes", "2", "--process-id", "-1"],
         "--process-id -1; allowed: 0 .. 1"),
        (["--coordinator", "localhost:1234", "--num-processes", "0", "--process-id", "0"],
         "--num-processes 0; allowed: an integer >= 1"),
        (["--coordinator", "localhost", "--num-processes", "2", "--process-id", "0"],
         "--coordinator 'localhost'; allowed: HOST:PORT"),
        (["--coordinator", "host:99999", "--num-processes", "2", "--process-id", "0"],
         "allowed: HOST:PORT with a port 1 .. 65535"),
        (["--distributed", "--process-id", "0"], "--distributed with --process-id; allowed"),
    ],
)
def test_bad_combinations_one_line_exit_2(argv, match, tmp_path, capsys):
    rc = main(["sweep", *argv, "--out", str(tmp_path / "o"), "--no-cache", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1, err
    assert match in err, err
    assert not (tmp_path / "o").exists()  # refused before anything was written


def test_help_documents_the_flags(capsys):
    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for flag in ("--coordinator HOST:PORT", "--num-processes N", "--process-id K",
                 "--distributed", "jax.distributed"):
        assert flag in text, flag


def test_distributed_without_a_cluster_one_line_exit_2(tmp_path):
    """--distributed outside a cluster's job: jax.distributed finds nothing; one line, exit 2."""
    env = {k: v for k, v in _env().items()
           if not k.startswith(("SLURM_", "OMPI_", "JAX_COORDINATOR", "KUBERNETES_", "TPU_"))}
    p = subprocess.run([sys.executable, "-m", "jaxmon.cli", "sweep", "--distributed", "--out",
                        str(tmp_path / "o"), "--no-cache", "--no-progress"], env=env,
                       capture_output=True, text=True, timeout=120, check=False)
    assert p.returncode == 2, p.stderr[-2000:]
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "--distributed: no cluster found in the environment" in lines[0]
