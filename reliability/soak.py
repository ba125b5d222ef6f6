"""Soak: hours of simulated operation in lockstep with random operator commands and random faults.

    python reliability/soak.py [--duration-s 3600] [--seed 1]      (make soak DURATION=3600)

Daemon core and emulator in lockstep (:class:`hydrarc.harness.lockstep.LockstepRig`, the shipped
configs). A random operator (seeded) sends ENABLE, DISABLE, RESET, TRAJECTORY and TARGET commands
(also invalid ones: unknown trajectories, targets outside the soft limits) and answers SAFE with a
RESET -- or, when the axis stands beyond a soft limit (RESET is refused there), with a JOG back to
0 (issue 22) -- and READY with an ENABLE after a random pause. A random scenario (seeded, generated for the
whole run before it starts) injects sensor dropouts, stuck readings, noise bursts and fault flags,
force steps, mass changes, valve-driver FAULTs (the driver is restarted a second later), bursts
of corrupted sensor frames and corrupted valve commands.

Checked: no exception; every entry into SAFE has an injected cause that can produce its fault
code, active shortly before (an operator DISABLE explains OPERATOR_DISABLE); RSS and the number
of objects the garbage collector tracks, sampled every simulated minute, do not grow beyond the
bounds below after the first simulated minute. The last line: ``soak: ...`` with the figures;
exit status 1 when a check failed.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import random
import signal
import sys
import time

from common import CONTRACT, daemon_config, emulator_config, operator_frame, rss_bytes

from hydrarc.dbc.enums import DaemonState, FaultCode, OperatorCommand
from hydrarc.emulator.scenario import ForceProfile, ParameterChange, ScenarioConfig, ValveFaultInjection
from hydrarc.emulator.sensors import SensorFault
from hydrarc.profiles.native.valve_driver import ValveDriver
from hydrarc.harness.lockstep import LockstepRig

#: bounds after the first simulated minute (the run's steady state)
RSS_GROWTH_BOUND_BYTES = 4 << 20
OBJECT_GROWTH_BOUND = 2000
F = FaultCode
# what a load or mass event may rightly end in; OVERLOAD (issue 22, session 3): a load beyond the stall force
LIMITS = {F.POSITION_LIMIT, F.PRESSURE_LIMIT, F.NONFINITE_OUTPUT, F.OVERLOAD}


@dataclasses.dataclass
class Cause:
    """An injected event: ``[start_s, end_s]`` and the fault codes it can produce."""

    kind: str
    start_s: float
    end_s: float
    codes: frozenset


def make_scenario(rng: random.Random, duration_s: float):
    """Random sensor faults, forces, mass changes and valve faults over ``duration_s``; and the
    causes they stand for."""
    sensor_faults, forces, changes, valve_faults, causes = [], [], [], [], []
    t = 5.0
    while t < duration_s - 5.0:
        kind = rng.choice(["dropout", "dropout", "stuck", "noise_burst", "fault_flag", "force", "mass"])
        if kind == "force":
            length = rng.uniform(0.5, 5.0)
            forces.append(ForceProfile(kind="constant", force_n=rng.uniform(-400.0, 400.0), start_s=t,
                                       end_s=t + length))
            causes.append(Cause("force", t, t + length, frozenset(LIMITS)))
        elif kind == "mass":
            changes.append(ParameterChange(at_s=t, mass_kg=rng.uniform(60.0, 160.0)))
            causes.append(Cause("mass", t, t + 2.0, frozenset(LIMITS)))
        else:
            sensor = rng.choice(["encoder", "pressure", "spool"] if kind in ("dropout", "noise_burst")
                                else ["encoder", "pressure"])
            length = {"dropout": rng.uniform(0.001, 0.03), "stuck": rng.uniform(0.05, 1.0),
                      "noise_burst": rng.uniform(0.05, 0.5), "fault_flag": rng.uniform(0.005, 0.1)}[kind]
            std = {"encoder": 2e-4, "pressure": 2e5, "spool": 2e-6}[sensor] if kind == "noise_burst" else 0.0
            sensor_faults.append(SensorFault(sensor=sensor, kind=kind, start_s=t, end_s=t + length, noise_std=std))
            if kind == "dropout":
                codes = {"encoder": F.ENCODER_TIMEOUT, "pressure": F.PRESSURE_TIMEOUT,
                         "spool": F.VALVE_STATUS_TIMEOUT}[sensor]
                causes.append(Cause(f"dropout {sensor}", t, t + length, frozenset({codes, F.E2E_BUDGET})))
            elif kind == "fault_flag":
                causes.append(Cause(f"fault_flag {sensor}", t, t + length, frozenset({F.SENSOR_FAULT})))
            elif kind == "stuck" and sensor == "encoder":  # caught by the frozen-encoder check
                causes.append(Cause(f"{kind} {sensor}", t, t + length, frozenset(LIMITS) | {F.ENCODER_FROZEN}))
            elif kind == "stuck" and sensor == "pressure":  # caught by the frozen-pressure check
                causes.append(Cause(f"{kind} {sensor}", t, t + length, frozenset(LIMITS) | {F.PRESSURE_FROZEN}))
            else:
                causes.append(Cause(f"{kind} {sensor}", t, t + length, frozenset(LIMITS)))
        t += rng.uniform(3.0, 30.0)
    for _ in range(max(1, int(duration_s / 600))):
        at = rng.uniform(10.0, duration_s - 10.0)
        valve_faults.append(ValveFaultInjection(at_s=at, cause=rng.choice(["spool_deviation", "driver_internal",
                                                                          "over_current"])))
        causes.append(Cause("valve fault", at, at + 1.5, frozenset({F.VALVE_FAULT, F.VALVE_FAILSAFE})))
    scenario = ScenarioConfig(forces=tuple(forces), parameter_changes=tuple(changes),
                              sensor_faults=tuple(sensor_faults), valve_faults=tuple(valve_faults))
    return scenario, causes


def corrupt(rng: random.Random, frames):
    """One random bit flipped in every frame (the E2E check must reject each)."""
    out = []
    for f in frames:
        data = bytearray(f.data)
        if data:
            i = rng.randrange(len(data) * 8)
            data[i // 8] ^= 1 << (i % 8)
        out.append(dataclasses.replace(f, data=bytes(data)))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=3600.0, help="simulated time [s]")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--verbose", action="store_true", help="describe each unexplained SAFE entry")
    args = ap.parse_args(argv)
    rng = random.Random(args.seed)
    duration_s = args.duration_s
    scenario, causes = make_scenario(rng, duration_s)
    dcfg = daemon_config(auto_enable=False)
    ecfg = emulator_config(scenario, seed=args.seed)
    rig = LockstepRig(dcfg, ecfg, CONTRACT)
    core, node = rig.core, rig.node
    period_s = core.period_s
    n_cycles = int(round(duration_s / period_s))
    sup = core.supervisor
    lo, hi = dcfg.supervisor.position_min_m, dcfg.supervisor.position_max_m

    # bus faults and the operator, decided as the run goes (same seed: same run)
    bursts: list[tuple[int, int]] = []   # (first cycle, last cycle) of corrupted sensor frames
    cmd_corruptions: set[int] = set()
    t = 20.0
    while t < duration_s - 5.0:
        if rng.random() < 0.5:
            k0 = int(t / period_s)
            bursts.append((k0, k0 + rng.randint(1, 40)))
            causes.append(Cause("corrupted sensor frames", t, t + 0.04 + 0.01,
                                frozenset({F.E2E_BUDGET, F.ENCODER_TIMEOUT, F.PRESSURE_TIMEOUT,
                                           F.VALVE_STATUS_TIMEOUT})))
        else:
            k0 = int(t / period_s)
            cmd_corruptions.add(k0)
            causes.append(Cause("corrupted VALVE_CMD", t, t + 0.1, frozenset({F.VALVE_FAILSAFE})))
        t += rng.uniform(20.0, 120.0)
    burst_at = {k for a, b in bursts for k in range(a, b + 1)}

    next_op_k = int(rng.uniform(0.5, 3.0) / period_s)
    respond_k: int | None = None
    restart_driver_k: dict[int, bool] = {}
    valve_fault_ks = sorted(int(f.at_s / period_s) for f in scenario.valve_faults)
    for k in valve_fault_ks:
        restart_driver_k[k + int(1.0 / period_s)] = True
    disables: list[float] = []
    safe_entries: list[tuple[float, FaultCode]] = []
    unexplained: list[tuple[float, str]] = []
    by_plant = 0            # SAFE entries the plant itself caused (pressure outside the transducer range)
    over_range_k = -10**9   # last cycle whose true chamber/supply pressure left the transducer range
    p_lo, p_hi = ecfg.sensors.pressure.range_min_pa, ecfg.sensors.pressure.range_max_pa
    exceptions = 0
    op_counter = 0
    commands_sent = {c.name: 0 for c in OperatorCommand if c != OperatorCommand.NONE}
    samples: list[tuple[float, int, int]] = []
    tracking_cycles = 0
    jog_cycles = 0
    safe_since_k: int | None = None
    safe_fault = "-"
    longest_safe: tuple[float, str, float] = (0.0, "-", 0.0)  # (length [s], its fault, its start [s])
    max_excursion_m = 0.0
    wall0 = time.perf_counter()
    previous_state = sup.state

    def corrupt_hook(frames):
        return corrupt(rng, frames)

    def cmd_hook(frames):
        return [f if f.frame_id != core.valve_cmd_frame_id else corrupt(rng, [f])[0] for f in frames]

    interrupted: list[int] = []  # SIGINT/SIGTERM (a time budget): stop, and report what was simulated
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: interrupted.append(1))
    for k in range(n_cycles):
        t_s = k * period_s
        if interrupted:
            print(f"soak: interrupted at t = {t_s:.3f} s; the summary covers that much", file=sys.stderr)
            n_cycles, duration_s = k, t_s
            break
        extra = []
        if k == next_op_k:
            command = rng.choice([OperatorCommand.ENABLE, OperatorCommand.DISABLE, OperatorCommand.RESET,
                                  OperatorCommand.TRAJECTORY, OperatorCommand.TARGET, OperatorCommand.TARGET])
            traj = rng.choice([0, 1, 2, 3, 3, 7])  # 7: unknown, refused
            target = rng.uniform(1.3 * lo, 1.3 * hi)  # some outside the soft limits, refused
            extra.append(operator_frame(int(command), traj, target, op_counter))
            commands_sent[command.name] += 1
            if command == OperatorCommand.DISABLE:
                disables.append(t_s)
            next_op_k = k + int(rng.uniform(0.5, 20.0) / period_s)
        elif respond_k is not None and k == respond_k:
            command = OperatorCommand.RESET if sup.state == DaemonState.SAFE else OperatorCommand.ENABLE
            if sup.state == DaemonState.SAFE and not lo <= core.position_m <= hi:
                command = OperatorCommand.JOG  # beyond a soft limit: RESET is refused, jog back
            extra.append(operator_frame(int(command), 0, 0.0, op_counter))
            commands_sent[command.name] += 1
            respond_k = None
        if extra:
            op_counter = (op_counter + 1) % 15
        if k in restart_driver_k:  # the driver restarts after its FAULT (a power cycle of it)
            node.driver = ValveDriver(ecfg.valve_driver, current_max_a=ecfg.plant.current_max_a)
        try:
            rig.cycle(to_daemon=corrupt_hook if k in burst_at else None,
                      to_node=cmd_hook if k in cmd_corruptions else None, extra_to_daemon=extra)
        except Exception as exc:  # noqa: BLE001 -- counted and reported: the soak's finding
            exceptions += 1
            print(f"soak: exception at t = {t_s:.3f} s: {type(exc).__name__}: {exc}", file=sys.stderr)
            break
        state = sup.state
        o = node.plant.outputs(node.state)
        if not (p_lo <= o.p1_pa <= p_hi and p_lo <= o.p2_pa <= p_hi):
            over_range_k = k
        if state == DaemonState.JOG:
            jog_cycles += 1
        if state == DaemonState.TRACKING:
            tracking_cycles += 1
            x = node.state[0]  # the plant's piston position [m]
            ex = max(0.0, lo - x, x - hi)
            max_excursion_m = max(max_excursion_m, ex)
        if state != previous_state:
            if previous_state == DaemonState.SAFE and safe_since_k is not None:
                length_s = (k - safe_since_k) * period_s
                if length_s > longest_safe[0]:
                    longest_safe = (length_s, safe_fault, safe_since_k * period_s)
                safe_since_k = None
            if state == DaemonState.SAFE:
                safe_since_k, safe_fault = k, sup.fault.name
                fault = sup.fault
                safe_entries.append((t_s, fault))
                if fault == F.OPERATOR_DISABLE:
                    ok = any(0.0 <= t_s - d <= 0.01 for d in disables)
                elif fault == F.PRESSURE_LIMIT and k - over_range_k <= 5:
                    ok = True  # a true pressure outside the transducer's range (and the limits)
                    by_plant += 1
                else:
                    ok = any(c.start_s - 0.002 <= t_s <= c.end_s + 1.0 and fault in c.codes for c in causes)
                if not ok:
                    unexplained.append((t_s, fault.name))
                    if args.verbose:
                        print(f"soak: unexplained SAFE {fault.name} at {t_s:.3f} s: x {node.state[0]:.4f} m, "
                              f"p1 {core.p1_pa:.4g} p2 {core.p2_pa:.4g} ps {core.supply_pa:.4g} Pa, "
                              f"encoder fault {core.encoder_fault}, pressure fault {core.pressure_fault}, "
                              f"plant {node.plant.outputs(node.state)}")
            previous_state = state
        if respond_k is None and state in (DaemonState.SAFE, DaemonState.READY):
            respond_k = k + int(rng.uniform(0.2, 2.0) / period_s)  # again after a refused RESET
        if k % int(60.0 / period_s) == 0:
            gc.collect()
            samples.append((t_s, rss_bytes(), len(gc.get_objects())))
            print(f"soak: t = {t_s:7.0f} s  state {state.name:12s} fault {sup.fault.name:16s} "
                  f"valve {node.driver.state.name:8s} rss {samples[-1][1] / 2**20:7.2f} MiB  "
                  f"objects {samples[-1][2]}  SAFE entries {len(safe_entries)}  "
                  f"wall {time.perf_counter() - wall0:7.0f} s", flush=True)
    gc.collect()
    samples.append((n_cycles * period_s, rss_bytes(), len(gc.get_objects())))
    wall_s = time.perf_counter() - wall0
    base = samples[1] if len(samples) > 2 else samples[0]
    rss_growth = max(s[1] for s in samples[1:]) - base[1] if len(samples) > 1 else 0
    obj_growth = max(s[2] for s in samples[1:]) - base[2] if len(samples) > 1 else 0
    by_fault: dict[str, int] = {}
    for _, fault in safe_entries:
        by_fault[fault.name] = by_fault.get(fault.name, 0) + 1
    if safe_since_k is not None and (n_cycles - safe_since_k) * period_s > longest_safe[0]:
        longest_safe = ((n_cycles - safe_since_k) * period_s, safe_fault, safe_since_k * period_s)
    s = core.summary()
    print(f"soak: operator commands sent {commands_sent}; accepted {s['commands_accepted']}, "
          f"refused {s['commands_refused']}")
    print(f"soak: injected {len(causes)} events; SAFE entries by fault {by_fault}; "
          f"{by_plant} of them PRESSURE_LIMIT caused by the plant (a true pressure outside the transducer range)")
    print(f"soak: rejected frames {s['rejected']}")
    print(f"soak: longest SAFE {longest_safe[0]:.2f} s ({longest_safe[1]}, from t = {longest_safe[2]:.1f} s); "
          f"jogging {jog_cycles * period_s:.1f} s; chattering episodes {s['chattering_episodes']}; "
          f"pressure over-range samples {s['pressure_over_range_samples']}; duplicate samples "
          f"{s['duplicate_samples']}")
    print(f"soak: tracking {tracking_cycles * period_s:.0f} s of {duration_s:.0f} s; "
          f"largest excursion beyond the soft limits while tracking {max_excursion_m * 1e3:.3f} mm")
    if unexplained:
        print(f"soak: UNEXPLAINED SAFE entries: {unexplained[:20]}")
    ok = (exceptions == 0 and not unexplained and rss_growth <= RSS_GROWTH_BOUND_BYTES
          and obj_growth <= OBJECT_GROWTH_BOUND)
    print(f"soak: {duration_s:.0f} s simulated in {wall_s:.0f} s wall, {exceptions} exceptions, "
          f"{len(safe_entries)} SAFE entries ({len(unexplained)} unexplained), "
          f"RSS growth {rss_growth / 2**20:.2f} MiB (bound {RSS_GROWTH_BOUND_BYTES / 2**20:.0f}), "
          f"object growth {obj_growth} (bound {OBJECT_GROWTH_BOUND})")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
