"""Batched analyses on top of the closed loop: the batching engine, sweeps, the verdict margin and
its gradients, batch tuning, benchmarks, the MuJoCo cross-check.
"""
