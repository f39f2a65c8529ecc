"""The sweep program's compiled size: fusions (XLA kernels) per 1 kHz step must not grow.

The optimised HLO of the sweep's block program
(:func:`jaxmon._src.analysis.sweep.sweep_block`: a block of 8 scenarios, tuning fig7b, float64,
compiled with the entry points' XLA flags, :data:`jaxmon.runtime.XLA_CPU_FLAGS`, in a fresh
process) has three loops of 1 kHz: the closed-loop step (sensors, model terms, observer,
detector, control, one plant substep), the plant substeps inside it (``substeps - 1`` trips per
step) and Algorithm 1 per tuning. Each fusion is one pass over the block in memory, so their
count per step is what the sweep's speed depends on.

The planar chain's sin / cos are ``numerics.sin_cos`` (one range reduction and two
polynomials, vectorised; XLA lowers float64 ``sine`` / ``cosine`` to one scalar C-library call
per element) and a fusion point of their own (otherwise XLA duplicates one angle's sin and cos
into each of the ten fusions of the joint origins and centres of mass), so the substep has no
``sine`` / ``cosine`` instruction and 6 range reductions (``round-nearest-even``): the 3 angles,
each in the fusion of its sin and in that of its cos (both need both polynomials for the
quadrant's select), and no more copies in the consumers (the barrier after the chain's cos /
sin). There is no fusion barrier before the plant's linear solve (one costs ~10 % of the
plant). The sweep's exact margin reads the online classifier's envelope
(``margin_parts(..., envelope=)``, bit-identical), so the sweep program has no margin loop and
the monitor's loop emits lb / ub. The counts: 125 fusions in the step, 42 in the substep body
(x 9) and 29 in the monitor's loop: 125 + 42 x 9 + 29 = 532 per step. Lower counts pass (then
lower the numbers here); more than today's + SLACK fail.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

#: today's counts (see the module docstring)
STEP_FUSIONS = 128
SUBSTEP_FUSIONS = 44
MONITOR_FUSIONS = 29
#: the sweep's margin has no loop: it reads the classifier's envelope (eq. 15-16)
MARGIN_LOOPS = 0
#: range reductions of numerics.sin_cos per substep: the chain's 3 angles x (its sin fusion,
#: its cos fusion); no sine / cosine instruction
SUBSTEP_ROUND = 6
#: gathers in the margin ([T] lookups of t at the impacts and at the deciding step)
MARGIN_GATHERS = 4
#: allowed growth per loop: a few fusions of a small model change, not a new chain of kernels
SLACK = 4

CODE = """\
import importlib, json, re
from jaxmon import runtime
runtime.apply_xla_flags()
import jax
jax.config.update("jax_enable_x64", True)
import numpy as np
import jaxmon as jm
from jaxmon._src.analysis.hlo import loop_fusions
from jaxmon._src.model.scenario import Scenario
sw = importlib.import_module("jaxmon._src.analysis.sweep")
cfg = jm.SimConfig(sensor_noise=False)
named = sw.resolve_tunings(["fig7b"])
par = jm.default_params(cfg)
pts = jm.get_grid("small").points()
host = Scenario(**sw.scenario_arrays(pts, 1, np.arange(8), cfg, par, False))
text = sw.sweep_block.lower(host, sw.stacked_tunings(named, cfg), par, config=cfg,
                             max_window=int(named[0][1].m_max)).compile().as_text()
loops = loop_fusions(text)
pre = "jit(sweep_block)/"
print(json.dumps(dict(
    step=loops[pre + "vmap(jit(closed_loop))/while"],
    sub=loops[pre + "vmap(jit(closed_loop))/while/body/closed_call/while"],
    monitor=loops[pre + "vmap(vmap(jit(_run_monitor_jit)))/while"],
    margin_loops=sum(1 for name in loops if "_parts_impl" in name),
    substeps=cfg.substeps, steps=cfg.n_steps,
    ops={f"{stage}/{op}": sum(1 for line in text.splitlines()
                              if re.search(rf"\\s{op}\\(", line) and stage in line)
         for stage in ("_parts_impl", "_run_monitor_jit") for op in ("gather", "scatter")})))
"""


@pytest.mark.slow  # compiles and counts the closed loop's HLO (~8 s); .ci/run
def test_fusions_per_closed_loop_step_do_not_grow():
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    p = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, env=env,
                       timeout=600, check=False)
    assert p.returncode == 0, p.stderr[-2000:]
    r = json.loads(p.stdout.strip().splitlines()[-1])
    step, sub, mon = r["step"], r["sub"], r["monitor"]
    assert step["trips"] >= r["steps"] and sub["trips"] == r["substeps"] - 1
    per_step = step["fusions"] + sub["trips"] * sub["fusions"] + mon["fusions"]
    today = STEP_FUSIONS + sub["trips"] * SUBSTEP_FUSIONS + MONITOR_FUSIONS
    msg = (f"{step['fusions']} fusions in the step + {sub['fusions']} x {sub['trips']} substeps "
           f"+ {mon['fusions']} monitor = {per_step} per 1 kHz step (today {today}); "
           f"{r['margin_loops']} margin loop(s)")
    for got, was in ((step, STEP_FUSIONS), (sub, SUBSTEP_FUSIONS), (mon, MONITOR_FUSIONS)):
        assert got["fusions"] <= was + SLACK, msg
    assert r["margin_loops"] == MARGIN_LOOPS, msg
    assert per_step <= today + 2 * SLACK, msg
    assert sub["sine"] == 0 and sub["cosine"] == 0 and sub["round"] <= SUBSTEP_ROUND, sub
    # the margin's window min / max is a chain of static slices, not a gather of every step's
    # window ([T, W, n]: 0.15 of the exact margin's 0.18 s), and the online envelope a shift
    # register, not a ring buffer written at a traced slot (a scatter under vmap); what the
    # margin still gathers is [T] (t at the impacts and the deciding step)
    ops = r["ops"]
    assert ops["_parts_impl/gather"] <= MARGIN_GATHERS and ops["_parts_impl/scatter"] == 0, ops
    assert ops["_run_monitor_jit/gather"] == 0 and ops["_run_monitor_jit/scatter"] == 0, ops
