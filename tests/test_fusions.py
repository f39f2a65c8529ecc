"""The closed loop's compiled size: fusions (XLA kernels) per 1 kHz step must not grow back.

The optimised HLO of ``vmap(_simulate)`` (a block of 8 scenarios, float64, compiled with the
entry points' XLA flags, :data:`jaxmon.runtime.XLA_CPU_FLAGS`, in a fresh process) has two
loops that matter: the 1 kHz closed-loop step (sensors, model terms, observer, detector,
control, one plant substep) and the plant substeps (``substeps - 1`` trips per step). Each
fusion is one pass over the block in memory, so their count per step is what the speed issue
(14) drives down. Counted when this test was written (jax 0.10.2, issue 14): 108 fusions in
the step body + 43 in the substep body (x 9) = 495 per step; 11 sin + 11 cos per substep where
the planar chain needs 3 + 3 (the XLA defaults, without the flags: 112 + 47 x 9 = 535).
Lower counts pass (then lower the numbers here); more than today's + SLACK fail.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

#: today's counts (see the module docstring)
STEP_FUSIONS = 108
SUBSTEP_FUSIONS = 43
SUBSTEP_SIN = SUBSTEP_COS = 11
#: allowed growth: a few fusions of a small model change, not a new chain of kernels
SLACK = 4

CODE = """\
import importlib, json
from jaxmon import runtime
runtime.apply_xla_flags()
import jax
jax.config.update("jax_enable_x64", True)
import numpy as np
import jaxmon as jm
from jaxmon.bench import loop_fusions
from jaxmon.simulate import _simulate
sw = importlib.import_module("jaxmon.sweep")
cfg = jm.SimConfig(sensor_noise=False)
host = jm.Scenario(**sw._scenario_arrays(jm.get_grid("small").points(), 1, np.arange(8), cfg))
text = jax.jit(jax.vmap(lambda s: _simulate(s, cfg).q)).lower(host).compile().as_text()
loops = loop_fusions(text)
step = loops["jit(<lambda>)/vmap(jit(_simulate))/while"]
sub = loops["jit(<lambda>)/vmap(jit(_simulate))/while/body/closed_call/while"]
print(json.dumps(dict(step=step, sub=sub, substeps=cfg.substeps, steps=cfg.n_steps)))
"""


def test_fusions_per_closed_loop_step_do_not_grow():
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    p = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, env=env,
                       timeout=600, check=False)
    assert p.returncode == 0, p.stderr[-2000:]
    r = json.loads(p.stdout.strip().splitlines()[-1])
    step, sub = r["step"], r["sub"]
    assert step["trips"] >= r["steps"] and sub["trips"] == r["substeps"] - 1
    per_step = step["fusions"] + sub["trips"] * sub["fusions"]
    today = STEP_FUSIONS + (r["substeps"] - 1) * SUBSTEP_FUSIONS
    msg = (f"{step['fusions']} fusions in the step + {sub['fusions']} x {sub['trips']} substeps = "
           f"{per_step} per 1 kHz step (today {today})")
    assert step["fusions"] <= STEP_FUSIONS + SLACK, msg
    assert sub["fusions"] <= SUBSTEP_FUSIONS + SLACK, msg
    assert per_step <= today + 2 * SLACK, msg
    assert sub["sine"] <= SUBSTEP_SIN and sub["cosine"] <= SUBSTEP_COS, sub
