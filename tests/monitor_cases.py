"""Random monitor logs and the JAX-vs-NumPy monitor comparison, shared by
``tests/integration/test_monitor_vs_reference.py`` and ``test_per_joint_e_m.py``."""

import functools

import jax
import jax.numpy as jnp
import numpy as np

import jaxmon as jm
from jaxmon import reference

MAX_WINDOW = 16
KINDS = ("none", "one", "two_close", "two_far")


def case(rng, n, T=320):
    """One synthetic log: residual steps at the impacts, a damped e_vel response, a tuning."""
    dt = 1e-3
    t0 = float(rng.choice([0.0, 0.37, 1.2345]))
    steps = np.full(T, dt)
    if rng.random() < 0.3:
        steps = dt * (1 + 0.2 * (rng.random(T) - 0.5))
    t = t0 + np.concatenate([[0.0], np.cumsum(steps[1:])])
    base = jm.tuning(str(rng.choice(jm.TUNING_NAMES)))
    tu = jm.Tuning(
        m_max=int(rng.integers(1, MAX_WINDOW + 1)),
        m_c=int(rng.choice([base.m_c, int(rng.integers(0, 20))])),
        a=float(rng.uniform(5.0, 40.0)),
        epsilon=base.epsilon,
        zeta=base.zeta,
        xi=float(rng.choice([base.xi, 0.05])),
        e_m=float(rng.choice([base.e_m, rng.uniform(0.0, 0.3)])),
        iota=float(rng.choice([base.iota, 0.03])),
    )
    kind = KINDS[rng.integers(len(KINDS))]
    k1 = int(rng.integers(30, 120))
    ks = {"none": [], "one": [k1], "two_close": [k1, k1 + int(rng.integers(3, 40))],
          "two_far": [k1, k1 + int(rng.integers(110, 180))]}[kind]
    r_b = 5.0 if rng.random() < 0.5 else rng.uniform(3.0, 8.0, n)
    r = 1e-4 * rng.standard_normal((T, n)).cumsum(axis=0) * 0.1
    for k in ks:
        j = rng.integers(n)
        width = int(rng.integers(1, 4))  # a step over 1..3 samples: one rising edge
        ramp = np.clip((np.arange(T) - k + 1) / width, 0.0, 1.0)  # 0 before k, 1 from k+w-1
        r[:, j] += rng.choice([-1, 1]) * rng.uniform(0.05, 0.3) * ramp
    qd_d = 0.3 * np.sin(np.linspace(0, 3, T))[:, None] * rng.standard_normal(n)
    amp = rng.choice([0.02, 0.1, 0.5])
    bias = rng.choice([0.0, 1.0, -1.0]) * rng.uniform(0.0, 0.4) * rng.random(n)
    e_vel = 0.005 * rng.standard_normal((T, n))
    for k in ks:
        s = np.clip(t - t[k], 0, None)
        on = (t >= t[k])[:, None]
        e_vel += on * (amp * np.exp(-s / 0.02) * np.sin(2 * np.pi * 40 * s))[:, None]
        e_vel += on * bias * (k == ks[-1])
    qd = qd_d + e_vel
    q_d = rng.uniform(-1, 1, n)
    q = q_d + 0.05 * rng.standard_normal((T, n)) * rng.choice([0.1, 1.0, 3.0])
    t_d = float(t[ks[0]] + rng.uniform(-0.15, 0.15)) if ks else float(t[100])
    return tu, (t, r, q, qd, qd_d, t_d, q_d, np.broadcast_to(r_b, (n,)).copy()), kind


def compare(cases):
    batch_t = jm.stack_tunings([c[0] for c in cases])
    args = [jnp.stack([jnp.asarray(c[1][i], float) for c in cases]) for i in range(8)]
    out = jax.vmap(functools.partial(jm.run_monitor, max_window=MAX_WINDOW))(
        batch_t, jm.MonitorInput(*args))
    verdicts = []
    for i, (tu, a, kind) in enumerate(cases):
        ref = reference.run_monitor(tu, *a)
        ctx = f"case {i} ({kind}, {tu})"
        for name in ("impact", "inst", "post", "detected"):
            np.testing.assert_array_equal(
                np.asarray(getattr(out, name)[i]), np.asarray(getattr(ref, name)),
                err_msg=f"{name}: {ctx}")
        np.testing.assert_allclose(out.lb[i], ref.lb, rtol=0, atol=1e-12, err_msg=f"lb: {ctx}")
        np.testing.assert_allclose(out.ub[i], ref.ub, rtol=0, atol=1e-12, err_msg=f"ub: {ctx}")
        assert int(out.verdict[i]) == int(ref.verdict), ctx
        assert int(out.n_impacts[i]) == int(ref.n_impacts), ctx
        np.testing.assert_equal(float(out.first_impact_t[i]), float(ref.first_impact_t))
        np.testing.assert_allclose(float(out.margin17[i]), float(ref.margin17), rtol=0,
                                   atol=1e-12, err_msg=f"margin17: {ctx}")
        assert not bool(out.nan_seen[i]) and not bool(out.invalid[i]), ctx
        verdicts.append((kind, int(ref.verdict)))
    return verdicts
