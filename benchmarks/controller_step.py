"""Time per Controller.step (prints microseconds per step; not a test).

Replays recorded closed-loop states of the fast-sine scenario (paper plant, ARC(d), 1 kHz)
through each controller, so the law sees realistic inputs (caps and branches as in a run).

    .venv/bin/python benchmarks/controller_step.py [--steps 3000]
"""

from __future__ import annotations

import argparse
import time

from hydrarc.daemon.control import CONTROLLER_NAMES, make_controller
from hydrarc.daemon.trajectory import InitialisationFilter, make_desired
from hydrarc.emulator.plant import make_plant


def record(steps: int, period_s: float = 1e-3) -> list[tuple]:
    plant = make_plant("paper")
    ctrl = make_controller("arcd")
    s = plant.initial_state(0.0)
    filt = InitialisationFilter(make_desired("fast-sine"))
    filt.start(0.0, ctrl.lemma1_initial_derivs(0.0, 0.0, 0.0, 0.0))
    rows = []
    for k in range(steps):
        o = plant.outputs(s)
        ref = filt.ref(k * period_s)
        rows.append((o.position_m, o.velocity_mps, o.load_pressure_pa, o.spool_m, ref, period_s))
        s = plant.step(s, ctrl.step(*rows[-1]), 0.0, period_s)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    rows = record(args.steps)
    for name in CONTROLLER_NAMES:
        best = float("inf")
        for _ in range(args.repeat):
            ctrl = make_controller(name)
            step = ctrl.step
            t0 = time.perf_counter()
            for r in rows:
                step(*r)
            best = min(best, (time.perf_counter() - t0) / len(rows))
        print(f"{name:9s} {best * 1e6:7.1f} us per step (best of {args.repeat} x {len(rows)} steps)")


if __name__ == "__main__":
    main()
