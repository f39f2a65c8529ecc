"""jaxmon.runtime: the entry points' XLA flags (appended, never overriding the user's), the
devices a sweep compiles for, the memory a sweep needs (refused before anything is allocated,
one line, exit 2), and that the XLA CPU flags change no verdict of the README's first sweep."""

from __future__ import annotations

import csv
import os
import subprocess
import sys

import numpy as np
import pytest

from jaxmon import runtime
from jaxmon.cli import main

FLAG = "--xla_cpu_use_fusion_emitters"


def test_with_xla_flags_appends_and_keeps_the_users_setting():
    assert runtime.with_xla_flags(None) == " ".join(runtime.XLA_CPU_FLAGS)
    assert runtime.with_xla_flags("") == " ".join(runtime.XLA_CPU_FLAGS)
    mine = "--xla_force_host_platform_device_count=2"
    assert runtime.with_xla_flags(mine) == " ".join((mine, *runtime.XLA_CPU_FLAGS))
    rest = [f for f in runtime.XLA_CPU_FLAGS if not f.startswith(FLAG + "=")]
    for user in (f"{FLAG}=true", f"{FLAG}", f"-{FLAG[2:]}=true", f"{mine}  {FLAG}=true"):
        # the user's value wins; the other flags are appended
        assert runtime.with_xla_flags(user) == " ".join((*user.split(), *rest))
    every = " ".join(f.split("=")[0] + "=7" for f in runtime.XLA_CPU_FLAGS)
    assert runtime.with_xla_flags(every) == every  # nothing added where the user set them all
    again = runtime.with_xla_flags(runtime.with_xla_flags(mine))
    assert again == runtime.with_xla_flags(mine)  # idempotent


def test_flags_set_by_the_entry_point_only():
    """Importing jaxmon (and its sweep) leaves XLA_FLAGS alone; setup_runtime, before the
    backend starts, appends the flags; after, it leaves the variable alone."""
    code = (
        "import os, sys, jax, jaxmon._src.analysis.sweep, jaxmon.runtime as rt\n"
        "print(os.environ.get('XLA_FLAGS', ''))\n"
        "rt.setup_runtime(cache=False)\n"
        "print(os.environ['XLA_FLAGS'])\n"
        "jax.devices(); os.environ['XLA_FLAGS'] = '--xla_cpu_enable_fast_math=false'\n"
        "print(rt.apply_xla_flags(), os.environ['XLA_FLAGS'])\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       timeout=120, check=False)
    assert p.returncode == 0, p.stderr[-2000:]
    lines = p.stdout.splitlines()
    assert lines[0] == "" and lines[1] == " ".join(runtime.XLA_CPU_FLAGS)
    assert lines[2] == "False --xla_cpu_enable_fast_math=false"


def test_sweep_devices():
    devs = ["d0", "d1", "d2"]
    k = runtime.MIN_BLOCKS_PER_DEVICE
    assert runtime.sweep_devices(devs, 1) == ["d0"]
    assert runtime.sweep_devices(devs, 2 * k - 1) == ["d0"]
    assert runtime.sweep_devices(devs, 2 * k) == ["d0", "d1"]
    assert runtime.sweep_devices(devs, 100 * k) == devs
    assert runtime.sweep_devices(devs[:1], 0) == ["d0"]


def test_memory_estimate_and_refusal():
    base = runtime.sweep_memory(99, 1, 32, 128, 1, 601)
    assert runtime.BASE_BYTES < base < 2 * runtime.BASE_BYTES  # the README's first sweep
    # linear in scenarios x tunings, in block x devices
    assert runtime.sweep_memory(10**8, 3, 256, 1024, 2, 601) > 100 * 2**30
    assert runtime.sweep_memory(99, 1, 10**6, 10**6, 1, 601) > 2**37  # a block of 10^6: > 128 GiB
    runtime.check_sweep_memory(99, 1, 1, 32, 128, 1, 601, available=64 * 2**30)
    with pytest.raises(ValueError, match=r"needs about .* \(7161 grid points x 100000 seed\(s\) "
                                         r"= 716100000 scenarios x 3 tuning\(s\)"):
        runtime.check_sweep_memory(7161, 100_000, 3, 256, 1024, 2, 601, available=64 * 2**30)


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--grid", "paper", "--seeds", "1000000000"],
         "(7161 grid points x 1000000000 seed(s) = 7161000000000 scenarios x 1 tuning(s)"),
        (["--block", "100000000"], "block 100000000 on 1 device(s)"),
    ],
)
def test_cli_refuses_a_sweep_too_big_for_memory(tmp_path, capsys, argv, match):
    rc = main(["sweep", *argv, "--out", str(tmp_path / "o"), "--no-cache", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1, err
    assert "jaxmon sweep: error: the sweep needs about" in err and "available; allowed:" in err
    assert match in err
    assert not (tmp_path / "o" / "chunks").exists()  # refused before anything was written


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.mark.slow  # two sweeps compiled under other flags (~20 s); .ci/run
def test_xla_cpu_flags_change_no_verdict(tmp_path):
    """The README's first sweep (small grid, fig7b) with the entry point's XLA CPU flags and
    with XLA's defaults (the user's explicit setting wins): the same rows, verdicts, impact
    counts and times; margins within 1e-10 (observed: 2.9e-11 here; 6.9e-10 on the paper grid,
    whose margins reach ~10: 8.8e-11 relative)."""
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    outs = {}
    for name, flags in (("with", ""), ("without", f"{FLAG}=true")):
        out = tmp_path / name
        p = subprocess.run(
            [sys.executable, "-m", "jaxmon.cli", "sweep", "--out", str(out), "--no-cache",
             "--no-progress"], capture_output=True, text=True, timeout=600, check=False,
            env={**env, "XLA_FLAGS": flags})
        assert p.returncode == 0, p.stderr[-2000:]
        outs[name] = _rows(out / "results.csv")
    a, b = outs["with"], outs["without"]
    assert len(a) == len(b) == 99
    for col in a[0]:
        if col in ("margin", "margin17"):
            x = np.array([float(r[col]) for r in a])
            y = np.array([float(r[col]) for r in b])
            assert np.array_equal(np.isfinite(x), np.isfinite(y))
            f = np.isfinite(x)
            np.testing.assert_allclose(x[f], y[f], rtol=0, atol=1e-10)
        else:
            assert [r[col] for r in a] == [r[col] for r in b], col
