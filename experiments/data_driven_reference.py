"""Model-based vs data-driven post-impact reference (paper Sec. IV-B and Fig. 8).

    python experiments/data_driven_reference.py [--out DIR] [--alpha 90] [--x-imp 0.3]
        [--train 8] [--seeds 10] [--beta-max 10] [--tuning fig7c] [--bias 0.05 ...]
        [--window 0.2] [--uncertainty default|none|FILE.toml]

One trajectory family (fixed alpha, x_imp). Every run has the default sensor noise and its own
draw of the model uncertainty (``jm.load_uncertainty``; seed s draws model s, as ``jaxmon sweep
--uncertainty`` does):

- training: ``--train`` nominal (beta = 0) runs, seeds 1 .. train;
- test: beta = -beta_max .. beta_max step 1, ``--seeds`` runs each, seeds 1001 .. (models and
  noise never seen in training).

Each test run is classified three ways with the same tuning, by ``jm.run_monitor`` on the run's
own residual (the detection, hence t_j, is the same for all three):

- **model-based**: qd_d of the log, the reference-spreading post-impact reference (eq. 4);
- **data-driven**: from the run's first detected impact on, the mean post-impact dq of the
  training runs aligned at THEIR first detected impacts
  (``jaxmon._src.monitor.datadriven.build_reference``, what ``jaxmon reference`` builds from logs)
  over the window [0, ``--window``] (default 0.2 s: the verdict is final xi = 0.1 s after the last
  impact; later, a model draw with a growing post-contact oscillation would dominate the spread),
  held after it;
- **data-driven, biased**: the same with the velocity jump scaled by 1 + b for each ``--bias``
  (``jaxmon._src.monitor.datadriven.biased``): a prediction that over- or under-estimates the jump.

Writes into DIR (default ``out/data_driven_reference``): ``runs.csv`` (one row per test run and
reference: beta, seed, status, verdict, margin, first detected impact), ``expected_vs_beta.csv``
and ``expected_vs_beta.png`` (Fig. 7-style curves, one panel per reference), ``reference.csv``
and ``reference.png`` (the data-driven reference: mean +- std over the training runs against
each training run's model-based qd_d), ``reference.json`` (for ``jaxmon monitor --reference``).
The defaults run in about 1-3 minutes on 2 CPU cores.
"""

from __future__ import annotations

import argparse
import csv
import pathlib
import sys
import time

import numpy as np


def _parse(argv):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="out/data_driven_reference", help="output folder")
    p.add_argument("--alpha", type=float, default=90.0, help="approach angle [deg] (default 90)")
    p.add_argument("--x-imp", type=float, default=0.3, help="impact location [m] (default 0.3)")
    p.add_argument("--train", type=int, default=8, help="nominal training runs (default 8)")
    p.add_argument("--seeds", type=int, default=10, help="test runs per beta (default 10)")
    p.add_argument("--beta-max", type=int, default=10, help="betas -B..B step 1 (default 10)")
    p.add_argument("--tuning", default="fig7c", help="classifier tuning (default fig7c)")
    p.add_argument(
        "--window", type=float, default=0.2,
        help="reference window after the first detected impact [s] (default 0.2; 0: to the "
        "shortest run's end)",
    )  # fmt: skip
    p.add_argument(
        "--bias", type=float, action="append",
        help="relative bias of the data-driven jump, repeatable (default 0.05 and -0.05)",
    )  # fmt: skip
    p.add_argument(
        "--uncertainty", default="default",
        help="model uncertainty: default (models/uncertainty.toml), none or a TOML file",
    )  # fmt: skip
    p.add_argument("--batch", type=int, default=32, help="simulations per lax.map batch")
    args = p.parse_args(argv)
    if args.bias is None:
        args.bias = [0.05, -0.05]
    for flag in ("train", "seeds", "batch"):
        if getattr(args, flag) < 1:
            p.error(f"--{flag} = {getattr(args, flag)}; allowed: >= 1")
    if args.beta_max < 0:
        p.error(f"--beta-max = {args.beta_max}; allowed: >= 0")
    return args


def _simulate_all(jm, jax, jnp, scenarios, config, uncertainty, batch):
    """Logs of a batch of scenarios, each with the model of its own seed (numpy leaves)."""
    base = jm.default_params(config)

    def one(sc):
        params = base
        if uncertainty is not None:
            params = uncertainty.apply(base, uncertainty.draw(sc.seed, config.jdtype))
        return jm.simulate(sc, config, params)

    logs = jax.lax.map(one, scenarios, batch_size=batch)
    return jax.tree_util.tree_map(np.asarray, logs)


def _classify(jm, jax, tuning, logs, qd_d):
    """Verdict, margin and first impact time of each log against the given qd_d [N, T, n]."""
    run = jax.jit(jax.vmap(lambda inputs: jm.run_monitor(tuning, inputs)))
    out = run(jm.MonitorInput(logs.t, logs.r, logs.q, logs.qd, qd_d, logs.t_d, logs.q_d_impact,
                              logs.r_b))
    return jax.tree_util.tree_map(np.asarray, out)


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)
    import jax

    from jaxmon.runtime import setup_runtime

    setup_runtime(split_cpu=False)
    import jax.numpy as jnp

    import jaxmon as jm
    from jaxmon._src.io import plots
    from jaxmon._src.io.results import Table, expected_vs_beta, plot_expected_vs_beta
    from jaxmon._src.monitor.datadriven import (
        biased,
        build_reference,
        reference_values,
        save_reference,
    )

    t_start = time.time()
    config = jm.SimConfig()
    tuning = (jm.tuning(args.tuning) if not args.tuning.endswith(".toml")
              else jm.load_tuning(args.tuning))
    unc = jm.load_uncertainty(args.uncertainty)
    betas = np.arange(-args.beta_max, args.beta_max + 1, dtype=float)
    train_seeds = np.arange(1, args.train + 1)
    test_seeds = 1001 + np.arange(args.seeds)
    B = np.concatenate([np.zeros(args.train), np.repeat(betas, args.seeds)])
    S = np.concatenate([train_seeds, np.tile(test_seeds, betas.size)]).astype(np.uint32)
    n = B.size
    nz = jm.default_params(config).noise  # the default sensor noise, every run
    full = {f: jnp.full(n, float(v)) for f, v in (
        ("alpha_deg", args.alpha), ("x_imp", args.x_imp), ("noise_q", nz.q), ("noise_qd", nz.qd),
        ("noise_tau", nz.tau_J), ("z_offset", 0.0), ("K_scale", 1.0), ("k_contact_scale", 1.0),
        ("gamma_deg", 0.0))}
    sc = jm.Scenario(beta_deg=jnp.asarray(B), seed=jnp.asarray(S), **full)  # fmt: skip
    logs = _simulate_all(jm, jax, jnp, sc, config, unc, args.batch)
    t_sim = time.time() - t_start
    ok = logs.status == 0
    model = _classify(jm, jax, tuning, logs, logs.qd_d)
    first = model.detected.argmax(axis=1)  # first detected impact (eq. 9) of each run
    has_impact = model.detected.any(axis=1)
    tr = np.arange(args.train)
    good = tr[ok[tr] & has_impact[tr]]
    if good.size == 0:
        print("no training run was simulated ok with a detected impact", file=sys.stderr)
        return 1
    dt = float(config.dt)
    ref = build_reference(
        [logs.qd[i] for i in good], [int(first[i]) for i in good], dt,
        robot=config.robot, t_d=float(logs.t_d[0]), q_d=logs.q_d_impact[good[0]],
        joint_names=("panda_joint2", "panda_joint4", "panda_joint6"),
        sources=[f"train seed {int(S[i])}" for i in good], t=[logs.t[i] for i in good],
        window=args.window or None,
    )  # fmt: skip
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    save_reference(ref, out / "reference.json")
    refs = [("model-based (eq. 4)", None), ("data-driven", ref)]
    refs += [(f"data-driven, jump {b:+.0%}", biased(ref, b)) for b in args.bias]
    test = np.arange(args.train, n)
    rows = []
    for label, r in refs:
        if r is None:
            res = model
        else:
            qdd = logs.qd_d.copy()
            for i in test:
                if has_impact[i]:
                    qdd[i, first[i]:] = reference_values(r, qdd.shape[1], int(first[i]))
            res = _classify(jm, jax, tuning, logs, qdd)
        for i in test:
            status = jm.STATUS_NAMES[int(logs.status[i])]
            rows.append({
                "tuning": label, "beta_deg": B[i], "seed": int(S[i]), "status": status,
                "verdict": jm.Mode(int(res.verdict[i])).name if status == "ok" else "",
                "margin17": float(res.margin17[i]), "first_impact_t": float(res.first_impact_t[i]),
            })  # fmt: skip
    with open(out / "runs.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    table = Table({k: np.asarray([r[k] for r in rows])
                   for k in ("tuning", "beta_deg", "status", "verdict")})
    evb = expected_vs_beta(table)
    evb.to_csv(out / "expected_vs_beta.csv")
    title = (
        f"alpha = {args.alpha:g} deg, x_imp = {args.x_imp:g} m, tuning {args.tuning}; "
        f"{args.seeds} test runs per beta, reference from {good.size} nominal runs over "
        f"{ref.window:.3g} s (sensor noise, model uncertainty {args.uncertainty})"
    )
    plot_expected_vs_beta(evb, out / "expected_vs_beta.png", title=title)
    _reference_files(plots, ref, logs, good, first, out)
    print(f"{n} runs simulated in {t_sim:.0f} s; total {time.time() - t_start:.0f} s; wrote {out}")
    print(f"reference: {good.size} runs, window {ref.window:.3f} s, "
          f"max std {ref.dq_std.max():.3g} rad/s")
    for label, _ in refs:
        t = evb.where(evb["tuning"] == label)
        pct = " ".join(f"{p:3.0f}" for p in t["expected_percent"])
        print(f"{label:>26}: {pct}")
    print(f"{'beta':>26}: " + " ".join(f"{b:3.0f}" for b in betas))
    return 0


def _reference_files(plots, ref, logs, good, first, out):
    """reference.csv and reference.png: mean +- std against the training runs' model qd_d."""
    K = ref.tau.size
    model = np.stack([logs.qd_d[i, first[i] : first[i] + K] for i in good]).mean(axis=0)
    cols = ["tau_s"] + [f"{p}_{j + 1}" for p in ("dq_mean", "dq_std", "dq_d_model")
                        for j in range(ref.n)]
    data = np.column_stack([ref.tau, ref.dq, ref.dq_std, model])
    np.savetxt(out / "reference.csv", data, delimiter=",", header=",".join(cols), comments="",
               fmt="%.10g")
    from matplotlib.figure import Figure

    names = plots.joint_labels(ref.n, ref.joint_names)
    fig = Figure(figsize=(6.0, 1.9 * ref.n + 0.6))
    axes = fig.subplots(ref.n, 1, sharex=True, squeeze=False)
    for j, ax in enumerate(axes[:, 0]):
        ms = ref.tau * 1e3
        ax.fill_between(ms, ref.dq[:, j] - ref.dq_std[:, j], ref.dq[:, j] + ref.dq_std[:, j],
                        color=plots.SHADE_BLUE, lw=0, label="+- std over runs")  # fmt: skip
        ax.plot(ms, ref.dq[:, j], color=plots.BLUE, lw=1.0, label="data-driven (mean dq)")
        ax.plot(ms, model[:, j], color="k", ls="--", lw=0.9, label="model-based qd_d (eq. 4)")
        ax.axhline(ref.dq_minus[j], color="0.6", lw=0.6, ls=":", label="ante-impact dq")
        ax.set_ylabel(f"{names[j]} [rad/s]")
        ax.grid(True, lw=0.3, alpha=0.6)
    axes[-1, 0].set_xlabel("time since the first detected impact [ms]")
    axes[0, 0].legend(fontsize=7, frameon=False, loc="best")
    axes[0, 0].set_title(f"post-impact reference from {ref.n_runs} nominal runs", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "reference.png", dpi=150)


if __name__ == "__main__":
    sys.exit(main())
