"""Noise and lag of the velocity observer and the spool estimator (prints figures; not a test).

Closed loop: ARC(d) on the paper's reduced plant with *ideal* feedback (so the estimators do
not change the trajectory), while the estimators run beside it on the realistic sensor
readings: encoder 0.1 um without velocity output, pressure noise 2 kPa per transducer, spool
feedback every 5th cycle. Prints RMS / max / mean of (estimate - true) per scenario, for the
pressure-model observer, the same filter without the model (alpha-beta-gamma) and raw
differencing of the encoder.

    .venv/bin/python benchmarks/estimators.py [--mass-kg 150]
"""

from __future__ import annotations

import argparse

import numpy as np

from hydrarc.daemon.control import make_controller
from hydrarc.daemon.estimation import SpoolEstimator, VelocityObserver, VelocityObserverParams
from hydrarc.daemon.trajectory import InitialisationFilter, make_desired
from hydrarc.emulator.plant import make_plant
from hydrarc.emulator.sensors import EncoderParams, SensorsConfig, SensorSuite

SCENARIOS = [("sine", 0.0), ("sine-disturbance", 196.0), ("fast-sine", 0.0), ("point-to-point", 0.0)]


def run(scenario: str, force_n: float, mass_kg: float, duration_s: float = 2.5, period_s: float = 1e-3) -> dict:
    plant = make_plant("paper").replace_params(mass_kg=mass_kg)
    ctrl = make_controller("arcd")
    traj = "sine" if scenario == "sine-disturbance" else scenario
    start = -0.15 if traj == "point-to-point" else 0.0
    s = plant.initial_state(start)
    filt = InitialisationFilter(make_desired(traj, start_m=start))
    filt.start(0.0, ctrl.lemma1_initial_derivs(start, 0.0, 0.0, 0.0))
    sensors = SensorSuite(SensorsConfig(encoder=EncoderParams(velocity_output=False)), np.random.default_rng(1))
    observers = {"pressure-model KF": VelocityObserver(),
                 "alpha-beta-gamma": VelocityObserver(VelocityObserverParams(use_pressure_model=False))}
    spool = SpoolEstimator()
    err: dict[str, list[float]] = {k: [] for k in observers}
    err["raw difference"] = []
    spool_err: list[float] = []
    prev = None
    u = 0.0
    for k in range(int(round(duration_s / period_s))):
        t = k * period_s
        o = plant.outputs(s)
        enc = sensors.sample_encoder(o, t)
        pr = sensors.sample_pressure(o, t)
        meas = sensors.sample_spool(o, t) if k % 5 == 0 else None
        spool_err.append(spool.update(t, u, meas) - o.spool_m)
        for name, ob in observers.items():
            err[name].append(ob.update(t, enc.position_m, pr.p1_pa - pr.p2_pa) - o.velocity_mps)
        if prev is not None:
            err["raw difference"].append((enc.position_m - prev) / period_s - o.velocity_mps)
        prev = enc.position_m
        u = ctrl.step(o.position_m, o.velocity_mps, o.load_pressure_pa, o.spool_m, filt.ref(t), period_s)
        s = plant.step(s, u, force_n if t < 1.0 else 0.0, period_s)
    out = {name: np.asarray(e[50:]) for name, e in err.items()}
    out["spool estimate [m]"] = np.asarray(spool_err[50:])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mass-kg", type=float, default=100.0, help="true plant mass (observer assumes 100 kg)")
    args = ap.parse_args()
    for scenario, force in SCENARIOS:
        print(f"{scenario} (true mass {args.mass_kg:g} kg)")
        for name, e in run(scenario, force, args.mass_kg).items():
            print(f"  {name:20s} rms {np.sqrt(np.mean(e**2)):.2e}  max {np.abs(e).max():.2e}  mean {e.mean():+.1e}")
    ob = VelocityObserver()
    print("velocity observer gains (x, v, d):", ", ".join(f"{g:.4g}" for g in ob.gain))
    print("spool estimator gains (xv, i0):", ", ".join(f"{g:.4g}" for g in SpoolEstimator().gain))


if __name__ == "__main__":
    main()
