"""Per-sample cost of the online monitor API (``jaxmon.reference.online.OnlineMonitor.update``).

Usage: ``python benchmarks/bench_online_monitor.py [--samples N] [--reps R]``. Prints
microseconds per 1 kHz sample for ``OnlineMonitor.update(Sample(...))`` (momentum observer
eq. 6-7 with the Panda's M qd, C^T qd, g; detector; envelope; Algorithm 1; the bookkeeping of
why), for n = 3 (panda_planar) and n = 7 (panda), fed 1-D NumPy arrays one sample at a time as a
control loop would, over a synthetic log at rest with two torque steps (two detected impacts)
and a post-impact velocity oscillation (so every path runs). Also ``dtau_J = None`` (backward
difference inside) and, for comparison, the bare ``Monitor.update_raw``. The budget at 1 kHz is
1000 us per sample for everything the loop does.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from jaxmon.reference.monitor import Monitor
from jaxmon.reference.online import OnlineMonitor, Sample
from jaxmon.reference.robot import gravity, load_robot
from jaxmon.reference.tuning import load_tuning

Q0 = {
    "panda_planar": np.array([0.33, -2.07, 2.40]),
    "panda": np.array([0.0, 0.33, 0.0, -2.07, 0.0, 2.40, 0.785]),
}


def _samples(name: str, T: int, seed: int = 0) -> list[Sample]:
    rng = np.random.default_rng(seed)
    robot = load_robot(name)
    q0 = Q0[name]
    n = q0.size
    dt = 1e-3
    t = np.arange(T) * dt
    tau = np.tile(gravity(robot, q0), (T, 1)) + rng.normal(0.0, 0.05, (T, n))
    k1, k2 = T // 3, T // 3 + 40
    tau[k1:] += 100.0
    tau[k2:] += 100.0
    tt = np.clip(t - t[k1], 0.0, None)
    dq = 0.05 * np.exp(-30 * tt)[:, None] * np.cos(2 * np.pi * 12 * tt)[:, None] * np.ones(n)
    dq[:k1] = 0.0
    dq += rng.normal(0.0, 1e-5, (T, n))
    q = q0 + 1e-6 * rng.normal(size=(T, n))
    dtau = rng.normal(0.0, 1.0, (T, n))
    dq_d = np.zeros((T, n))
    return [Sample(float(t[k]), q[k], dq[k], tau[k], dtau[k], dq_d[k]) for k in range(T)]


def _best(fn, reps: int) -> float:
    best = np.inf
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=3000)
    ap.add_argument("--reps", type=int, default=5)
    args = ap.parse_args()
    T = args.samples
    tuning = load_tuning("fig7b")
    print(f"OnlineMonitor.update, {T} samples, best of {args.reps}, tuning fig7b  [us/sample]")
    print(f"{'model':>14} {'n':>2} {'update':>9} {'dtau_J=None':>12} {'Monitor.update_raw':>19}")
    for name in ("panda_planar", "panda"):
        samples = _samples(name, T)
        no_dtau = [s._replace(dtau_J=None) for s in samples]
        n = samples[0].q.size
        q_d, t_d = samples[T // 3].q, samples[T // 3].t
        mon = OnlineMonitor(tuning, t_d, q_d, 2000.0, name, 100.0)
        raw = Monitor(tuning, t_d, q_d, 2000.0, robot=name, K_O=100.0)

        def run_online(seq, mon=mon):
            mon.reset()
            for s in seq:
                mon.update(s)

        def run_with(samples=samples, run=run_online):
            run(samples)

        def run_none(no_dtau=no_dtau, run=run_online):
            run(no_dtau)

        def run_raw(raw=raw, seq=samples):
            raw.reset()
            for s in seq:
                raw.update_raw(s.t, s.q, s.dq, s.tau_J, s.dtau_J, s.dq_d)

        us = [
            1e6 * _best(run_with, args.reps) / T,
            1e6 * _best(run_none, args.reps) / T,
            1e6 * _best(run_raw, args.reps) / T,
        ]
        assert len(mon.impact_times) == 2, mon.impact_times
        print(f"{name:>14} {n:>2} {us[0]:>9.1f} {us[1]:>12.1f} {us[2]:>19.1f}")


if __name__ == "__main__":
    main()
