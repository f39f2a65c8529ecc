"""``jaxmon simulate``: simulate one scenario, classify it, print the verdict, write plots / a log.

    jaxmon simulate --alpha 90 --x-imp 0.3 --beta 0 [--gamma 0] [--robot panda_planar|panda]
                    [--tuning fig7b|FILE.toml] [--seed N] [--noise] [--out DIR] [--log FILE.csv]
                    [--json]

``--robot panda`` simulates all seven joints in 3-D (the four-corner plate, a surface that
``--gamma`` rolls out of the approach plane); the default is the paper's planar task.

``--out DIR`` writes ``fig4.png`` (residual, eq. 6-9) and ``fig6a.png`` (envelope of e_vel,
eq. 14-17). ``--log FILE.csv`` writes the simulated scenario as a robot log (see
:func:`jaxmon._src.io.logs.write_robot_log` and the README's "Robot log format"). ``--json`` prints
ONE JSON object instead of the text (scenario, status, verdict, inst, post, margin, margin17,
impact_times, t_d, first_contact, tuning, written files); the exit code is the same (0, or 1 when
the run diverged).
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
from typing import Any

import numpy as np

from jaxmon._src.io.logs import sidecar_path, write_robot_log
from jaxmon.cli import UsageError
from jaxmon.cli.params import add_param_flag, params_from_args


def register(parser: argparse.ArgumentParser) -> None:
    """Add ``jaxmon simulate``'s arguments."""
    add_param_flag(parser)
    parser.add_argument(
        "--alpha",
        type=float,
        default=90.0,
        help="approach angle [deg], 0 < alpha < 180 (default 90)",
    )
    parser.add_argument(
        "--x-imp",
        type=float,
        default=0.3,
        help="desired impact location [m] (default 0.3; paper grid 0.2 .. 0.4)",
    )
    parser.add_argument(
        "--beta", type=float, default=0.0, help="true surface inclination [deg] (default 0)"
    )
    parser.add_argument(
        "--gamma", type=float, default=0.0,
        help="true surface roll out of the approach plane [deg] (default 0; --robot panda)",
    )
    parser.add_argument(
        "--robot", choices=("panda_planar", "panda"), default="panda_planar",
        help="panda_planar (default: the paper's planar task, joints 2 / 4 / 6) or panda (all "
        "seven joints in 3-D)",
    )
    parser.add_argument(
        "--tuning",
        default="fig7b",
        help="classifier tuning: a paper name (fig7a..fig8b) or a TOML file",
    )
    parser.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    parser.add_argument(
        "--noise",
        action="store_true",
        help="add the default sensor noise (models/closed_loop.toml [noise])",
    )
    parser.add_argument("--out", type=pathlib.Path, help="write fig4.png and fig6a.png here")
    parser.add_argument(
        "--log",
        type=pathlib.Path,
        metavar="FILE.csv",
        help="write the simulated scenario as a robot log (+ FILE.json sidecar)",
    )
    parser.add_argument(
        "--arm-limits",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="apply the arm's torque (87 / 12 Nm) and torque-rate (1000 Nm/s) limits to the "
        "command, or not (default: jm.SimConfig's arm_limits)",
    )
    parser.add_argument(
        "--substeps",
        type=int,
        metavar="N",
        help="plant steps per 1 ms control step (default 10 from models/closed_loop.toml; "
        "with friction 40: docs/fidelity.md)",
    )
    parser.add_argument(
        "--json",
        action="store_true",
        help="print one JSON object (scenario, status, verdict, times, margin ...) instead of text",
    )


def _tuning(jm, spec: str, n: int = 3):
    try:
        if spec.endswith(".toml") or pathlib.Path(spec).is_file():
            return jm.load_tuning(spec).validate(n=n)  # a per-joint e_m: one per joint
        return jm.tuning(spec)
    except (ValueError, KeyError, OSError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise UsageError(f"--tuning {spec!r}: {msg}") from None


def _check_args(args: argparse.Namespace) -> None:
    for flag, v in (("--alpha", args.alpha), ("--x-imp", args.x_imp), ("--beta", args.beta),
                    ("--gamma", args.gamma)):
        if not math.isfinite(v):
            raise UsageError(f"{flag} = {v} is not finite")
    if not 0.0 < args.alpha < 180.0:
        raise UsageError(f"--alpha = {args.alpha:g}; allowed: 0 < alpha < 180 (deg)")
    if args.seed < 0:
        raise UsageError(f"--seed = {args.seed}; allowed: an integer >= 0")
    if args.gamma != 0.0 and args.robot != "panda":
        raise UsageError(f"--gamma = {args.gamma:g}; allowed: 0 with --robot {args.robot} (a "
                         "surface rolled out of the approach plane needs --robot panda)")
    if args.substeps is not None and args.substeps < 1:
        raise UsageError(f"--substeps = {args.substeps}; allowed: an integer >= 1")
    if args.log is not None and args.log.suffix.lower() != ".csv":
        raise UsageError(f"--log {str(args.log)!r}: the file name must end in .csv")


def run(args: argparse.Namespace) -> int:
    """Simulate, classify, print; write plots / the robot log when asked."""
    import jax

    jax.config.update("jax_enable_x64", True)
    # deferred: registering the command (jaxmon --help) loads no JAX
    import jaxmon as jm
    from jaxmon._src.model.params import scenario_with_noise
    from jaxmon._src.plant.simulate import STATUS_NAMES, STATUS_OK

    _check_args(args)
    config = jm.SimConfig(robot=args.robot)
    if args.arm_limits is not None:
        config = config.replace(arm_limits=args.arm_limits)
    tuning = _tuning(jm, args.tuning, 7 if args.robot == "panda" else 3)
    if args.substeps is not None:
        config = config.replace(substeps=args.substeps)
    params = params_from_args(args, config)
    scenario = jm.Scenario(
        alpha_deg=args.alpha, x_imp=args.x_imp, beta_deg=args.beta, seed=args.seed,
        gamma_deg=args.gamma,
    )
    if args.noise:
        scenario = scenario_with_noise(scenario, config, params=params)
    try:
        scenario.validate(config)
        log = jm.simulate(scenario, config, params)
    except ValueError as exc:
        raise UsageError(str(exc).splitlines()[0]) from None
    status = STATUS_NAMES[int(log.status)]
    log = jax.tree_util.tree_map(np.asarray, log)
    t = log.t
    say = (lambda *a, **k: None) if args.json else print
    rep: dict[str, Any] = {
        "scenario": {
            "alpha_deg": args.alpha, "x_imp": args.x_imp, "beta_deg": args.beta,
            "gamma_deg": args.gamma, "seed": args.seed, "noise": bool(args.noise),
            "robot": args.robot,
        },
        "status": status,
        "tuning": args.tuning,
        "t_d": float(log.t_d),
        "wrote": [],
    }
    say(
        f"scenario: alpha = {args.alpha:g} deg, x_imp = {args.x_imp:g} m, "
        f"beta = {args.beta:g} deg, "
        + (f"gamma = {args.gamma:g} deg, " if args.robot == "panda" else "")
        + f"seed = {args.seed}, noise {'on' if args.noise else 'off'}; robot {args.robot}"
    )
    if int(log.status) != STATUS_OK:
        say(f"status: {status} (not classified)")
        if args.log is not None:
            write_robot_log(args.log, log, config, scenario, params)
            say(f"wrote {args.log} and {sidecar_path(args.log)}")
            rep["wrote"] += [str(args.log), str(sidecar_path(args.log))]
        if args.json:
            rep["verdict"] = None
            print(json.dumps(rep, allow_nan=False))
        return 1
    out = jax.tree_util.tree_map(np.asarray, jm.classify(tuning, log))
    det = t[out.detected]
    F = log.contact_force.max(axis=1)
    t_contact = float(t[np.argmax(F > 1e-3)]) if (F > 1e-3).any() else None
    first = "none" if t_contact is None else f"{t_contact:.3f} s"
    verdict = jm.Mode(int(out.verdict)).name
    margin, margin17 = float(out.margin), float(out.margin17)
    rep.update(
        verdict=verdict,
        inst=jm.Mode(int(out.inst[-1])).name,
        post=jm.Mode(int(out.post[-1])).name,
        margin=margin if math.isfinite(margin) else None,
        margin17=margin17 if math.isfinite(margin17) else None,
        impact_times=[float(x) for x in det],
        n_impacts=int(det.size),
        first_contact=t_contact,
        arm_limits=bool(config.arm_limits),
        saturated_ms=float(np.any(np.asarray(log.saturated), axis=1).sum() * config.dt * 1e3),
    )
    say(f"verdict: {verdict}")
    say(
        f"  instantaneous (eq. 10-12): {rep['inst']}; "
        f"time window (eq. 17-18): {rep['post']}"
    )
    say(
        f"  verdict margin: {margin:.4g} (>= 0 iff Expected); "
        f"smallest (17) slack: {margin17:.4g} rad/s"
    )
    say(
        f"  detected impacts (eq. 9): {len(det)} at [{', '.join(f'{x:.3f}' for x in det)}] s "
        f"(t_d = {float(log.t_d):.3f} s); first contact {first}; tuning {args.tuning}"
    )
    lim = "limited" if config.arm_limits else "not limited: --no-arm-limits"
    say(f"  command beyond the arm's torque / torque-rate limits: {rep['saturated_ms']:.0f} ms "
        f"({lim})")
    if args.out is not None:
        rep["wrote"] += _plots(jm, args, log, out, tuning, verdict, say)
    if args.log is not None:
        try:
            write_robot_log(args.log, log, config, scenario, params)
        except OSError as exc:
            raise UsageError(f"--log {str(args.log)!r}: {exc.strerror or exc}") from None
        say(f"wrote {args.log} and {sidecar_path(args.log)}")
        rep["wrote"] += [str(args.log), str(sidecar_path(args.log))]
    if args.json:
        print(json.dumps(rep, allow_nan=False))
    return 0


def _plots(jm, args, log, out, tuning, verdict: str, say=print) -> list[str]:
    # deferred: only with --plot
    from jaxmon._src.io import plots
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {str(args.out)!r}: {exc.strerror or exc}") from None
    label = (
        f"$\\alpha$ = {args.alpha:g} deg, $x_{{imp}}$ = {args.x_imp:g} m, "
        f"$\\beta$ = {args.beta:g} deg: {verdict}"
    )
    fig = plots.fig4(log.t, log.r, log.r_b, out.detected, t_d=float(log.t_d), title=label)
    fig.savefig(args.out / "fig4.png", dpi=150)
    fig = plots.fig6a(
        [plots.monitor_case(log, out, title=label)],
        e_m=np.asarray(tuning.e_m, float),  # one number, or one per joint
        m_c=int(tuning.m_c),
        xi=float(tuning.xi),
    )
    fig.savefig(args.out / "fig6a.png", dpi=150)
    say(f"wrote {args.out / 'fig4.png'} and {args.out / 'fig6a.png'}")
    return [str(args.out / "fig4.png"), str(args.out / "fig6a.png")]
