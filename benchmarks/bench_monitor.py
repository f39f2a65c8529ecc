"""Per-sample cost of the NumPy reference monitor (jaxmon.reference.Monitor), n = 3 and n = 7.

Usage: ``python benchmarks/bench_monitor.py [--samples N]``. Prints microseconds per 1 kHz sample
for ``Monitor.update`` (residual given) and ``Monitor.update_raw`` (momentum observer included,
eq. 6-7, with the Panda's M qd, C^T qd, g), fed NumPy arrays one sample at a time as a robot loop
would, over a synthetic log with an impact and post-impact oscillations (so the envelope and
Algorithm 1 run their full paths). Also ``run_monitor`` over the whole log, per sample.
Goal: <= 50 us per sample in plain NumPy.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import jaxmon.reference as ref


def _log(n: int, T: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    dt = 1e-3
    t = np.arange(T) * dt
    k_imp = T // 3
    r = rng.normal(0.0, 0.01, (T, n))
    r[k_imp:] += 20.0  # a residual step: dr = 2e4 at the impact sample
    r[k_imp + 40 :] += 20.0  # a second impact
    tt = np.clip(np.arange(T) - k_imp, 0, None) * dt
    qd = 0.05 * np.exp(-30 * tt)[:, None] * np.cos(2 * np.pi * 12 * tt)[:, None] * np.ones(n)
    qd[:k_imp] = 0.0
    qd += rng.normal(0.0, 1e-3, (T, n))
    qd_d = np.zeros((T, n))
    q = 0.3 + 0.01 * rng.normal(size=(T, n))
    tau_J = rng.normal(0.0, 1.0, (T, n))
    dtau_J = rng.normal(0.0, 10.0, (T, n))
    return t, r, q, qd, qd_d, tau_J, dtau_J, t[k_imp], q[k_imp]


def _time(fn, reps: int) -> float:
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
    tuning = ref.load_tuning("fig7b")
    print(f"jaxmon.reference.Monitor, {T} samples, best of {args.reps}, tuning fig7b (m_max 15)")
    print(
        f"{'model':>14} {'n':>2} {'update':>10} {'update_raw':>12} {'run_monitor':>12}  [us/sample]"
    )
    for name in ("panda_planar", "panda"):
        us = _bench(name, tuning, T, args.reps)
        n = ref.load_robot(name).n
        print(f"{name:>14} {n:>2} {us[0]:>10.1f} {us[1]:>12.1f} {us[2]:>12.1f}")


def _bench(name: str, tuning, T: int, reps: int) -> list[float]:
    robot = ref.load_robot(name)
    t, r, q, qd, qd_d, tau_J, dtau_J, t_d, q_d = _log(robot.n, T)
    mon = ref.Monitor(tuning, t_d, q_d, r_b=1000.0, robot=robot, K_O=50.0)

    def run_update():
        mon.reset()
        for k in range(T):
            mon.update(t[k], r[k], q[k], qd[k], qd_d[k])

    def run_raw():
        mon.reset()
        for k in range(T):
            mon.update_raw(t[k], q[k], qd[k], tau_J[k], dtau_J[k], qd_d[k])

    def run_batch():
        ref.run_monitor(tuning, t, r, q, qd, qd_d, t_d, q_d, 1000.0)

    return [_time(f, reps) / T * 1e6 for f in (run_update, run_raw, run_batch)]


if __name__ == "__main__":
    main()
