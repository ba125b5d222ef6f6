"""``hydrarc-sim``: the paper's section-4 scenarios in one process, no bus.

::

    hydrarc-sim --scenario sine|sine-disturbance|fast-sine|point-to-point|all
                --controller arcd|arcs|drc|baseline|iarc|all    (all: the four but iarc)
                [--plant paper|two-chamber] [--sensors ideal|realistic] [--duration S]
                [--parameter-set rig|rig-residual|r1k|paper] [--period S] [--actuation on-sync|on-receipt]
                [--delay S] [--delay-compensation S] [--config FILE] [--json] [--plot DIR] [--estimate]

``--actuation on-sync`` (the default, the rig's scheme): each command takes effect at the next
SYNC, exactly one period after its samples, and the ARC laws compute it for the state predicted
there. ``--actuation on-receipt``: the command takes effect ``--delay S`` after its sample (``0 <=
S < 2 periods``; the plant runs on the previous current for S of every period, on the one
before it for S - period when S >= period; ``0``: the paper's ideal loop) and the ARC laws
predict ``--delay-compensation S`` ahead (at most one period)
(``controller.delay_compensation_s``). ``--delay`` or ``--delay-compensation`` without
``--actuation`` means on-receipt.

``--json`` prints one JSON object per line and controller (keys: scenario, controller,
max_abs_error_m, rms_error_m, final_max_abs_error_m, max_abs_current_a,
max_abs_load_pressure_pa, theta_hat_final, theta_hat_min, theta_hat_max, theta_within_bounds;
the theta keys are null for the baseline). Without ``--json`` a table. A bad command line or
config: one line on stderr, exit status 2, nothing run.

``--estimate``: the physical-parameter estimator (:mod:`hydrarc.daemon.identification`) beside
the law, fed every sample as the daemon feeds it (``iarc``: the law's own estimator); after each
run its final estimates against the plant's truth -- mass, viscous and Coulomb friction, bulk
modulus, leakage (value, truth, error, valid, standard error, excitation ratio), and the constant
force and flow offset without a truth. ``--json``: the record's ``estimates`` key. On the paper
plant the estimator knows its reduced model (constant volumes, no valve null leakage). The run
itself is the same with and without it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from typing import Any, NoReturn
from collections.abc import Callable, Sequence

from hydrarc.cli import CommandLineError, OneLineArgumentParser
from hydrarc.config import ConfigError, load_config
from hydrarc.daemon.control import COMPARISON_NAMES, CONTROLLER_NAMES, law_set_conflict

from .runner import SCENARIOS, SimConfig, simulate, summarize

__all__ = ["main", "build_parser"]

CONTROLLERS = CONTROLLER_NAMES


def build_parser() -> argparse.ArgumentParser:
    p = OneLineArgumentParser(prog="hydrarc-sim", description="Offline closed loop of the paper's section-4 scenarios.")
    p.add_argument("--scenario", required=True, choices=(*SCENARIOS, "all"))
    p.add_argument("--controller", required=True, choices=(*CONTROLLERS, "all"))
    p.add_argument("--plant", default="paper", choices=("paper", "two-chamber"))
    p.add_argument("--sensors", default="ideal", choices=("ideal", "realistic"))
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="simulated time [s] (default: 4.5 for the sines, 2.0 for point-to-point)")
    p.add_argument("--parameter-set", choices=("rig", "rig-residual", "r1k", "paper"), default=None,
                   help="controller parameter set (default: the config's, rig)")
    p.add_argument("--period", type=float, default=None, metavar="S", help="control period [s] (default 0.001)")
    p.add_argument("--actuation", choices=("on-sync", "on-receipt"), default=None,
                   help="when a command takes effect: at the next SYNC (default) or on receipt, "
                        "--delay after its sample")
    p.add_argument("--delay", type=float, default=None, metavar="S",
                   help="transport delay sample -> valve command, 0 <= S < 2 periods [s] (default: the config's, 0)")
    p.add_argument("--delay-compensation", type=float, default=None, metavar="S",
                   help="ARC laws: predict the state S ahead (controller.delay_compensation_s) [s]")
    p.add_argument("--config", default=None, metavar="FILE", help="YAML with any of the SimConfig sections")
    p.add_argument("--json", action="store_true", help="one JSON object per line and controller")
    p.add_argument("--plot", default=None, metavar="DIR", help="write PNG figures into DIR")
    p.add_argument("--estimate", action="store_true",
                   help="the physical-parameter estimator beside the law: final estimates against the plant's truth")
    return p


def _fail(message: str) -> NoReturn:
    sys.stderr.write(f"hydrarc-sim: {message}\n")
    raise SystemExit(2)


def _table_row(s: dict) -> str:
    th = s["theta_hat_final"]
    ths = "[" + ", ".join(f"{v:.3f}" for v in th) + "]" if th is not None else "-"
    inb = {True: "yes", False: "NO", None: "-"}[s["theta_within_bounds"]]
    return (f"{s['scenario']:17s} {s['controller']:9s} {s['max_abs_error_m']:10.3e} {s['rms_error_m']:10.3e} "
            f"{s['final_max_abs_error_m']:10.3e} {s['max_abs_current_a']:8.4f} "
            f"{s['max_abs_load_pressure_pa'] / 1e6:8.3f}  {ths:24s} {inb}")


#: (estimate name, PlantParams field of the truth or None, unit)
_ESTIMATED = (("mass_kg", "mass_kg", "kg"), ("viscous_n_s_per_m", "viscous_n_s_per_m", "N s/m"),
              ("coulomb_n", "coulomb_n", "N"), ("disturbance_n", None, "N"),
              ("bulk_modulus_pa", "bulk_modulus_pa", "Pa"), ("leakage_m5_per_n_s", "leakage_m5_per_n_s", "m^5/(N s)"),
              ("flow_offset_m3_per_s", None, "m^3/s"))


def _simulate_with_estimator(sc: str, c: str, cfg: SimConfig, args: argparse.Namespace):
    """One run with the estimator beside the law; (SimResult, per-parameter records)."""
    from hydrarc.daemon.control import make_controller
    from hydrarc.daemon.identification import PARAMETER_NAMES, AxisEstimator

    from .identification import paper_estimator_params

    holder: list = []
    make_law: Callable[[Any], Any] | None
    on_sample: Callable[..., None] | None
    if c == "iarc":  # the law's own estimator, built as simulate builds it
        def build(params):  # noqa: ANN001, ANN202
            ctrl = make_controller("iarc", params)
            holder.append(ctrl.estimator)
            return ctrl
        make_law, on_sample = build, None
    else:
        from hydrarc.daemon.identification import EstimatorParams

        est = AxisEstimator(paper_estimator_params() if args.plant == "paper" else EstimatorParams())
        holder.append(est)
        make_law = None

        def feed(t_s, m, plant):  # noqa: ANN001, ANN202, ARG001
            est.update(int(round(t_s * 1e9)), m.position_m, m.velocity_mps, m.p1_pa, m.p2_pa, m.supply_pa,
                       m.current_a, m.spool_measured_m)
        on_sample = feed
    r = simulate(sc, c, cfg, plant_kind=args.plant, sensors=args.sensors, duration_s=args.duration,
                 on_sample=on_sample, make_law=make_law)
    e = holder[0].estimates()
    rows = {}
    for name, field, unit in _ESTIMATED:
        i = PARAMETER_NAMES.index(name)
        truth = getattr(cfg.plant, field) if field is not None else None
        err = (abs(e.values[i] - truth) / abs(truth) if truth else None) if truth is not None else None
        rows[name] = {"value": e.values[i], "truth": truth, "relative_error": err, "valid": bool(e.valid[i]),
                      "std": e.std[i], "excitation": e.excitation[i], "unit": unit}
    return r, rows


def _estimates_table(rows: dict) -> str:
    out = [f"    {'estimate':22s} {'value':>11s} {'truth':>11s} {'error':>8s}  valid {'std':>10s} {'excit.':>8s}"]
    for name, d in rows.items():
        truth = "-" if d["truth"] is None else f"{d['truth']:.4g}"
        err = "-" if d["relative_error"] is None else f"{100 * d['relative_error']:.2f} %"
        std = f"{100 * d['std']:.2f} %" if name == "bulk_modulus_pa" else f"{d['std']:.3g}"
        out.append(f"    {name:22s} {d['value']:11.4g} {truth:>11s} {err:>8s}  {'yes' if d['valid'] else 'no':5s} "
                   f"{std:>10s} {d['excitation']:8.3g}")
    return "\n".join(out)


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except CommandLineError as exc:
        _fail(str(exc))
    try:
        cfg = load_config(SimConfig, args.config) if args.config else SimConfig()
    except ConfigError as exc:
        _fail(str(exc))
    if args.parameter_set is not None:
        cfg = dataclasses.replace(cfg, controller=dataclasses.replace(cfg.controller, parameter_set=args.parameter_set))
    if args.period is not None:
        if not (math.isfinite(args.period) and 0.0 < args.period <= 0.01):
            _fail(f"--period: must be in (0, 0.01] s, got {args.period!r}")
        try:
            cfg = dataclasses.replace(cfg, period_s=args.period)
        except ValueError as exc:  # e.g. the config's delay_s no longer fits the period
            _fail(str(exc))
    actuation = args.actuation
    if actuation is None and (args.delay is not None or args.delay_compensation is not None):
        actuation = "on-receipt"
    delay_s, compensation_s = cfg.delay_s, cfg.controller.delay_compensation_s
    if args.delay is not None:
        if actuation == "on-sync":
            _fail("--delay: applies to --actuation on-receipt (on-sync: one period, predicted)")
        if not (math.isfinite(args.delay) and 0.0 <= args.delay < 2.0 * cfg.period_s):
            _fail(f"--delay: must be in [0, 2 periods = {2.0 * cfg.period_s:g}) s, got {args.delay!r}")
        delay_s = args.delay
    if args.delay_compensation is not None:
        if actuation == "on-sync":
            _fail("--delay-compensation: applies to --actuation on-receipt (on-sync predicts one period)")
        if not (math.isfinite(args.delay_compensation) and 0.0 <= args.delay_compensation <= cfg.period_s):
            _fail(f"--delay-compensation: must be in [0, period = {cfg.period_s:g}] s, got {args.delay_compensation!r}")
        compensation_s = args.delay_compensation
    try:
        cfg = dataclasses.replace(
            cfg, actuation=actuation or cfg.actuation, delay_s=delay_s,
            controller=dataclasses.replace(cfg.controller, delay_compensation_s=compensation_s))
    except ValueError as exc:  # e.g. the config's delay_s with --actuation on-sync
        _fail(str(exc))
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration >= 2 * cfg.period_s):
        _fail(f"--duration: must be a finite time of at least two periods, got {args.duration!r}")
    scenarios = list(SCENARIOS) if args.scenario == "all" else [args.scenario]
    controllers = list(COMPARISON_NAMES) if args.controller == "all" else [args.controller]
    for c in controllers:
        conflict = law_set_conflict(c, cfg.controller)
        if conflict is not None:
            _fail(f"--controller {c}: does not combine with controller.{conflict[0]} (--parameter-set or the "
                  f"config): {conflict[1]}")
    if not args.json:
        print(f"{'scenario':17s} {'controller':9s} {'max|e1| m':>10s} {'rms e1 m':>10s} {'final m':>10s} "
              f"{'max|i| A':>8s} {'max|PL|':>8s}  {'theta_hat final':24s} in box")
    for sc in scenarios:
        results = {}
        for c in controllers:
            if args.estimate:
                r, est_rows = _simulate_with_estimator(sc, c, cfg, args)
            else:
                r, est_rows = simulate(sc, c, cfg, plant_kind=args.plant, sensors=args.sensors,
                                       duration_s=args.duration), None
            results[c] = r
            s = summarize(r)
            if est_rows is not None:
                s["estimates"] = est_rows
            if args.json:
                print(json.dumps(s), flush=True)
            else:
                print(_table_row(s), flush=True)
                if est_rows is not None:
                    print(_estimates_table(est_rows), flush=True)
            if r.nan_steps:
                sys.stderr.write(f"hydrarc-sim: {sc}/{c}: controller returned NaN at {r.nan_steps} steps "
                                 "(0 A applied there)\n")
        if args.plot:
            from .plots import plot_scenario

            try:
                plot_scenario(results, args.plot)
            except OSError as exc:
                _fail(f"--plot {args.plot}: {exc.strerror or exc}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
