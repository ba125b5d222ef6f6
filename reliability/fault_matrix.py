"""Fault matrix: every fault the supervisor and the valve driver know, injected into the closed
loop at random instants; cycles to SAFE and to the valve's fail-safe, and the position excursion.

    python reliability/fault_matrix.py [--runs 100] [--seed 1] [--write ../docs/reliability.md]

Each run: the shipped configs in lockstep (:class:`hydrarc.harness.lockstep.LockstepRig`, on-sync
valve, 1 ms period), ARC(d) tracking the paper's sine; the fault is injected at a random cycle
``k0`` drawn uniformly in [100, 600] (0.1 .. 0.6 s, the loop TRACKING since cycle ~10); the run
goes on until both the daemon is in SAFE and the valve driver in FAILSAFE/FAULT, plus 50 cycles,
or until ``k0 + HORIZON`` cycles. Measured, in cycles of 1 ms after ``k0`` (the cycle whose
SYNC is the first one after the injection instant): the first cycle that ends in SAFE, and the
first at which the emulated valve driver is in FAILSAFE or FAULT. Excursion: the largest
``|x - x_ok|`` of the plant's piston position from ``k0`` until 50 cycles after the valve's
fail-safe (the whole horizon if it never came), ``x_ok`` being the position of the same run
without the fault (lockstep is deterministic: one fault-free run of the same seed is the
reference of all). ``--write``: the tables replace the part of the file between the
``fault-matrix`` markers.

The CANopen rows (:data:`CANOPEN_INJECTIONS`, ``--profile canopen``): the same over the CANopen
device profile (:class:`hydrarc.harness.lockstep.LockstepRig` over the profile ``canopen``: the core with
``CanopenEdge`` against the
emulated CiA 408 valve, CiA 406 encoder and CiA 404 pressure transducer, the devices configured
as ``config/daemon.yaml``'s ``devices.canopen`` says), each CANopen supervision fault. There the
valve's fail-safe is its CiA 408 device state leaving ACTIVE -- to HOLD, DISABLED, a fault state
or, rebooted, its power-on state: in every one of them its setpoint is no longer the bus's and
the emulated spool is null (HOLD: hold setpoint 0x6314 = 0, the centred spool); the state reached
is in the table.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import random
import sys
import time
from pathlib import Path

from common import CONTRACT, daemon_config, emulator_config, operator_frame

from hydrarc.profiles.canopen.enums import NmtState
from hydrarc.profiles.canopen import load_contract as load_canopen_contract
from hydrarc.daemon.plausibility import ChatteringParams
from hydrarc.dbc.enums import DaemonState, OperatorCommand
from hydrarc.emulator.scenario import (DeviceFaultInjection, ForceProfile, ParameterChange, ScenarioConfig,
                                       ValveFaultInjection)
from hydrarc.emulator.sensors import SensorFault
from hydrarc.harness.lockstep import Frame, LockstepRig

HORIZON = 500          #: cycles after the injection that a run lasts at most
TAIL = 50              #: cycles after the valve's fail-safe kept for the excursion
K_MIN, K_MAX = 100, 600
PERIOD_S = 1e-3
BEGIN, END = "<!-- fault-matrix:begin -->", "<!-- fault-matrix:end -->"
CANOPEN_CONTRACT = load_canopen_contract()


class Injection:
    """One fault: how it is set up (scenario, before the run) and what it does at ``k0``."""

    def __init__(self, name: str, expect: str, scenario=None, at_k0=None, hook=None, node_hook=None,
                 profile: str = "native", setup=None):
        self.name, self.expect, self.profile = name, expect, profile
        self.scenario = scenario      # (t0_s) -> ScenarioConfig
        self.at_k0 = at_k0            # (rig) -> None, called before cycle k0
        self.hook = hook              # () -> to_daemon hook factory (from k0 on)
        self.node_hook = node_hook    # () -> to_node hook factory (from k0 on)
        self.setup = setup            # a Setup: the run's configs and operator before k0 (None: the sine)


@dataclasses.dataclass(frozen=True)
class Setup:
    """What a row's runs start from, when not the shipped sine: emulator top-level keys, daemon
    ``sensors`` keys, operator frames ``(cycle, command, target_m)`` sent before ``k0``."""

    emulator: tuple = ()
    sensors: tuple = ()
    operator: tuple = ()


def _rig_for(profile: str, ecfg, setup: Setup | None) -> LockstepRig:
    dcfg = daemon_config()
    if setup is not None:
        if setup.emulator:
            ecfg = dataclasses.replace(ecfg, **dict(setup.emulator))
        if setup.sensors:
            dcfg = dataclasses.replace(dcfg, sensors=dataclasses.replace(dcfg.sensors, **dict(setup.sensors)))
    return LockstepRig(dcfg, ecfg, profile=profile)


def _operator_frames(setup: Setup | None, k: int) -> list[Frame]:
    if setup is None:
        return []
    return [operator_frame(int(cmd), 0, target, n % 15) for n, (at, cmd, target) in enumerate(setup.operator)
            if at == k]


def _sensor(sensor, kind):
    return lambda t0: ScenarioConfig(sensor_faults=(SensorFault(sensor=sensor, kind=kind, start_s=t0),))


def _late(frame_name):
    """Every frame of ``frame_name`` held back to the next step: it arrives after the compute."""
    fid = CONTRACT.message(frame_name).frame_id

    def factory():
        held: list[Frame] = []

        def hook(frames):
            out = held[:]
            held.clear()
            for f in frames:
                (held if f.frame_id == fid else out).append(f)
            return out
        return hook
    return factory


def _babbling():
    """A babbling node: three random payloads per step on the sensors' identifiers."""
    ids = [CONTRACT.message(n).frame_id for n in ("ENCODER", "PRESSURE")]

    def factory():
        rng = random.Random(7)

        def hook(frames):
            return frames + [Frame(rng.choice(ids), rng.randbytes(8), 8) for _ in range(3)]
        return hook
    return factory


def _encoder_reads(position_m: float):
    """The encoder's frames (valid: same counter, new CRC) read ``position_m`` from now on."""
    enc = CONTRACT.message("ENCODER")
    i_pos, i_counter = enc.index("ENCODER_Position"), enc.index("ENCODER_Counter")

    def factory():
        def hook(frames):
            out = []
            for f in frames:
                if f.frame_id == enc.frame_id:
                    values = list(enc.decode(f.data))
                    values[i_pos] = position_m
                    f = Frame(f.frame_id, enc.encode(values, int(values[i_counter])), f.dlc)
                out.append(f)
            return out
        return hook
    return factory


def _corrupt_one_command():
    cmd_id = CONTRACT.message("VALVE_CMD").frame_id

    def factory():
        done = []

        def hook(frames):
            out = []
            for f in frames:
                if f.frame_id == cmd_id and not done:
                    done.append(1)
                    data = bytearray(f.data)
                    data[3] ^= 0x10
                    f = Frame(f.frame_id, bytes(data), f.dlc)
                out.append(f)
            return out
        return hook
    return factory


def _operator_says(command: int, trajectory: int = 0, target_m: float = 0.0):
    """One OPERATOR_CMD at ``k0`` (the rig's operator is on plain CAN frames)."""
    def factory():
        sent = []

        def hook(frames):
            if sent:
                return frames
            sent.append(1)
            return [*frames, operator_frame(int(command), trajectory, target_m, 9)]
        return hook
    return factory


def _forged_encoder():
    """After every real ENCODER a forged one with this SYNC's counter (valid CRC): natively the
    counter repeats (COUNTER_REPEAT), on CANopen (no counter) a second TPDO in the window."""
    enc = CONTRACT.message("ENCODER")
    i_pos, i_counter = enc.index("ENCODER_Position"), enc.index("ENCODER_Counter")

    def factory():
        def hook(frames):
            out = []
            for f in frames:
                out.append(f)
                if f.frame_id == enc.frame_id:
                    values = list(enc.decode(f.data))
                    values[i_pos] = 0.05
                    out.append(Frame(f.frame_id, enc.encode(values, int(values[i_counter])), f.dlc))
            return out
        return hook
    return factory


def _forged_tpdo():
    enc = CANOPEN_CONTRACT.message("ENCODER_TPDO1")
    forged = enc.encode((0.05, 0.0))

    def factory():
        def hook(frames):
            out = []
            for f in frames:
                out.append(f)
                if f.frame_id == enc.frame_id:
                    out.append(Frame(f.frame_id, forged, len(forged)))
            return out
        return hook
    return factory


def _delayed_tpdo(window: bool):
    """ENCODER_TPDO1 delayed past the next SYNC: it arrives alone in the next window. With the
    devices' synchronous window (0x1007) the device discards it instead (never sent)."""
    fid = CANOPEN_CONTRACT.message("ENCODER_TPDO1").frame_id

    def factory():
        held: list[Frame] = []

        def hook(frames):
            late = [f for f in frames if f.frame_id == fid]
            if not late:  # the frames before the SYNC
                return frames
            out = [f for f in frames if f.frame_id != fid]
            if not window:  # the previous SYNC's TPDO arrives now, alone in this window
                out += held
                held[:] = late
            return out
        return hook
    return factory


def _chatter(rig):
    """The law's output alternates between +limit and -limit every cycle from now on (the soak's
    limit cycle after mass changes, made at once)."""
    limit = rig.core.cfg.controller.params.current_limit_a
    sign = [1.0]

    def step(*args, **kwargs):
        sign[0] = -sign[0]
        return sign[0] * limit
    rig.core.controller.step = step


def _nan_output(rig):
    def step(*args, **kwargs):
        return math.nan
    rig.core.controller.step = step


def _kill_daemon(rig):
    rig.daemon_alive = False


def _kill_emulator(rig):
    rig.emulator_alive = False


def _send_failure(rig):
    rig.command_send_fails = True


def _watchdog(rig):
    rig.core.loop_watchdog_miss()


INJECTIONS = [
    Injection("encoder missing (dropout)", "ENCODER_TIMEOUT", scenario=_sensor("encoder", "dropout")),
    Injection("pressure missing (dropout)", "PRESSURE_TIMEOUT", scenario=_sensor("pressure", "dropout")),
    Injection("valve status missing (LVDT dropout)", "VALVE_STATUS_TIMEOUT", scenario=_sensor("spool", "dropout")),
    Injection("encoder late (after the compute)", "ENCODER_TIMEOUT", hook=_late("ENCODER")),
    Injection("pressure late (after the compute)", "PRESSURE_TIMEOUT", hook=_late("PRESSURE")),
    Injection("encoder stuck", "ENCODER_FROZEN", scenario=_sensor("encoder", "stuck")),
    Injection("pressure stuck", "PRESSURE_FROZEN", scenario=_sensor("pressure", "stuck")),
    Injection("encoder fault flag", "SENSOR_FAULT", scenario=_sensor("encoder", "fault_flag")),
    Injection("pressure fault flag", "SENSOR_FAULT", scenario=_sensor("pressure", "fault_flag")),
    Injection("babbling node (E2E budget)", "E2E_BUDGET", hook=_babbling()),
    Injection("valve driver FAULT", "VALVE_FAULT",
              scenario=lambda t0: ScenarioConfig(valve_faults=(ValveFaultInjection(at_s=t0),))),
    Injection("valve FAILSAFE (corrupted VALVE_CMD)", "VALVE_FAILSAFE", node_hook=_corrupt_one_command()),
    Injection("position limit (the encoder reads 0.175 m)", "POSITION_LIMIT", hook=_encoder_reads(0.175)),
    Injection("load step 6 kN (beyond the stall force)", "OVERLOAD",
              scenario=lambda t0: ScenarioConfig(forces=(ForceProfile(force_n=6000.0, start_s=t0),))),
    Injection("pressure limit (supply lost to 4 MPa)", "PRESSURE_LIMIT",
              scenario=lambda t0: ScenarioConfig(parameter_changes=(ParameterChange(at_s=t0, supply_pa=4.0e6),))),
    Injection("non-finite controller output", "NONFINITE_OUTPUT", at_k0=_nan_output),
    Injection("loop watchdog miss", "WATCHDOG", at_k0=_watchdog),
    Injection("VALVE_CMD send failure (TX refused)", "INTERNAL_ERROR", at_k0=_send_failure),
    Injection("kill -9 hydrarcd", "(daemon gone)", at_k0=_kill_daemon),
    Injection("kill -9 hydrarc-emulator", "ENCODER_TIMEOUT", at_k0=_kill_emulator),
    # issue 22
    Injection("hard move: point-to-point selected (chamber 2 cavitates: over-range status)", "(none)",
              hook=_operator_says(OperatorCommand.TRAJECTORY, 3)),
    Injection("duplicate ENCODER sample (forged, this SYNC's counter)", "E2E_BUDGET", hook=_forged_encoder()),
    Injection("law chattering (+-limit every cycle; sensors.chattering.safe)", "CHATTERING", at_k0=_chatter,
              setup=Setup(sensors=(("chattering", ChatteringParams(safe=True)),))),
    Injection("jog: encoder stuck during a jog back from 1.6 mm beyond the limit", "ENCODER_FROZEN",
              scenario=_sensor("encoder", "stuck"),
              setup=Setup(emulator=(("initial_position_m", 0.1716),),
                          operator=((20, OperatorCommand.JOG, 0.0),))),
    Injection("jog: valve driver FAULT during a jog", "VALVE_FAULT",
              scenario=lambda t0: ScenarioConfig(valve_faults=(ValveFaultInjection(at_s=t0),)),
              setup=Setup(emulator=(("initial_position_m", 0.1716),),
                          operator=((20, OperatorCommand.JOG, 0.0),))),
]


# ---------------------------------------------------------------- the CANopen supervision faults

def _device_fault(device: str, kind: str):
    return lambda t0: ScenarioConfig(device_faults=(DeviceFaultInjection(at_s=t0, device=device, kind=kind),))


def _heartbeat_says(device: str, state: NmtState):
    """Every heartbeat of ``device`` from now on reports ``state`` (its PDOs go on): a device put
    out of OPERATIONAL by someone else's NMT command, seen only by what its heartbeat says."""
    codec = CANOPEN_CONTRACT.message(f"HB_{device.upper()}")
    payload = codec.encode((int(state),))

    def factory():
        def hook(frames):
            return [Frame(f.frame_id, payload, len(payload)) if f.frame_id == codec.frame_id else f for f in frames]
        return hook
    return factory


def _drop(frame_name: str):
    fid = CANOPEN_CONTRACT.message(frame_name).frame_id

    def factory():
        def hook(frames):
            return [f for f in frames if f.frame_id != fid]
        return hook
    return factory


CANOPEN_INJECTIONS = [
    *(Injection(f"CANopen: {d} heartbeat lost", "DEVICE_HEARTBEAT_LOSS", scenario=_device_fault(d, "heartbeat_stop"),
                profile="canopen") for d in ("valve", "encoder", "pressure")),
    *(Injection(f"CANopen: {d} boots up mid-run", "DEVICE_BOOTUP", scenario=_device_fault(d, "bootup"),
                profile="canopen") for d in ("valve", "encoder", "pressure")),
    *(Injection(f"CANopen: {d} heartbeat says PRE-OPERATIONAL", "DEVICE_NMT_STATE",
                hook=_heartbeat_says(d, NmtState.PRE_OPERATIONAL), profile="canopen")
      for d in ("valve", "encoder", "pressure")),
    *(Injection(f"CANopen: {d} EMCY 0x5000", "DEVICE_EMCY", scenario=_device_fault(d, "emcy"), profile="canopen")
      for d in ("valve", "encoder", "pressure")),
    Injection("CANopen: valve internal fault (EMCY + status word)", "DEVICE_EMCY", profile="canopen",
              scenario=lambda t0: ScenarioConfig(valve_faults=(ValveFaultInjection(at_s=t0),))),
    Injection("CANopen: valve status-word fault, no EMCY", "DEVICE_STATUS_FAULT", profile="canopen",
              scenario=lambda t0: ScenarioConfig(valve_faults=(ValveFaultInjection(at_s=t0),)),
              hook=_drop("EMCY_VALVE")),
    Injection("CANopen: kill -9 hydrarcd (valve heartbeat consumer)", "(daemon gone)", at_k0=_kill_daemon,
              profile="canopen"),
]

#: issue 22's CANopen rows: the sample window's and the plausibility checks' detections
CANOPEN_SAMPLE_INJECTIONS = [
    Injection("CANopen: duplicate ENCODER_TPDO1 (forged, after the real one: neither used)", "E2E_BUDGET",
              hook=_forged_tpdo(), profile="canopen"),
    Injection("CANopen: ENCODER_TPDO1 delayed past the next SYNC, no 0x1007 (taken, 1 period old)", "(none)",
              hook=_delayed_tpdo(window=False), profile="canopen"),
    Injection("CANopen: ENCODER_TPDO1 past its 0x1007 window (the device discards it)", "ENCODER_TIMEOUT",
              hook=_delayed_tpdo(window=True), profile="canopen"),
    Injection("CANopen: pressure stuck", "PRESSURE_FROZEN", scenario=_sensor("pressure", "stuck"), profile="canopen"),
    Injection("CANopen: load step 6 kN (beyond the stall force)", "OVERLOAD",
              scenario=lambda t0: ScenarioConfig(forces=(ForceProfile(force_n=6000.0, start_s=t0),)),
              profile="canopen"),
]

ALL_INJECTIONS = INJECTIONS + CANOPEN_INJECTIONS + CANOPEN_SAMPLE_INJECTIONS

#: per device profile: its faults, the title of its table (None: none), the valve-state column
PROFILE_TABLES: dict[str, tuple[list[Injection], str | None, bool]] = {
    "native": (INJECTIONS, None, False),
    "canopen": (CANOPEN_INJECTIONS + CANOPEN_SAMPLE_INJECTIONS,
                "CANopen device profile (`CanopenEdge` + the emulated CiA 408/406/404 "
                                    "devices); valve fail-safe = the CiA 408 valve's state leaving ACTIVE:", True),
}


def make_rig(profile: str, ecfg) -> LockstepRig:
    """The shipped daemon config over ``profile``'s devices (hydrarc.profiles), in lockstep."""
    return LockstepRig(daemon_config(), ecfg, profile=profile)


def reference_positions(seed: int, cycles: int, profile: str = "native",
                        setup: Setup | None = None) -> list[float]:
    rig = _rig_for(profile, emulator_config(seed=seed), setup)
    out = []
    for k in range(cycles):
        rig.cycle(extra_to_daemon=_operator_frames(setup, k) or None)
        out.append(rig.devices.position_m())
    return out


def run_one(inj: Injection, k0: int, seed: int, x_ok: list[float]):
    """One injection at cycle ``k0``: (cycles to SAFE or None, cycles to valve fail-safe or None,
    excursion [m], the fault latched, the valve's state at its fail-safe or None)."""
    t0 = k0 * PERIOD_S
    ecfg = emulator_config(inj.scenario(t0) if inj.scenario else None, seed=seed)
    rig = _rig_for(inj.profile, ecfg, inj.setup)
    sup, devices = rig.core.supervisor, rig.devices
    hook = node_hook = None
    to_safe = to_failsafe = None
    valve_state = None
    off_path = coast = 0.0
    x_closed = 0.0
    for k in range(k0 + HORIZON):
        if k == k0:
            if inj.at_k0:
                inj.at_k0(rig)
            hook = inj.hook() if inj.hook else None
            node_hook = inj.node_hook() if inj.node_hook else None
        rig.cycle(to_daemon=hook, to_node=node_hook, extra_to_daemon=_operator_frames(inj.setup, k) or None)
        if k < k0:
            continue
        if to_safe is None and rig.daemon_alive and sup.state == DaemonState.SAFE:
            to_safe = k - k0
        if to_failsafe is None and devices.valve_failsafe():
            to_failsafe = k - k0
            valve_state = devices.valve_state_text()
        x = devices.position_m()
        if to_failsafe is None or k - k0 == to_failsafe:  # off the fault-free path until the valve closed
            off_path = max(off_path, abs(x - x_ok[k]))
            x_closed = x
        elif k - k0 <= to_failsafe + TAIL:                # then: travel with the valve in its fail-safe
            coast = max(coast, abs(x - x_closed))
        done_safe = to_safe is not None or not rig.daemon_alive
        if done_safe and to_failsafe is not None and k - k0 > to_failsafe + TAIL:
            break
    fault = sup.fault.name if rig.daemon_alive else "-"
    excursion = None if not rig.emulator_alive else off_path + coast  # a dead emulator: no plant
    return to_safe, to_failsafe, excursion, fault, valve_state


def quantiles(values):
    """p50, p99, max by nearest rank; None when no run reached it."""
    v = sorted(x for x in values if x is not None)
    if not v:
        return None
    def rank(q):
        return v[max(0, math.ceil(q * len(v)) - 1)]
    return rank(0.5), rank(0.99), v[-1]


def excursions(values) -> tuple[str, str]:
    """Largest and median excursion [mm] (n/a without a plant)."""
    v = sorted(x for x in values if x is not None)
    if not v:
        return "n/a", "n/a"
    return f"{v[-1] * 1e3:.2f}", f"{v[len(v) // 2] * 1e3:.2f}"


def fmt(q, missing: int, n: int) -> str:
    if q is None:
        return "never" if missing == n else "-"
    text = f"{q[0]} / {q[1]} / {q[2]}"
    return text + (f" ({n - missing}/{n} runs)" if missing else "")


def counted(names: dict[str, int]) -> str:
    """``A`` when all runs gave A, else ``A 60, B 40``."""
    return ", ".join(f"{k} {v}" if len(names) > 1 else k for k, v in sorted(names.items()))


def run_injection(inj: Injection, runs: int, rng: random.Random, seed: int, x_ok: list[float]) -> tuple:
    """``runs`` injections at random cycles: the table row (name, fault latched, SAFE, valve
    fail-safe, largest and p50 excursion, the valve's state reached)."""
    safe, fs, exc, faults, states = [], [], [], {}, {}
    for _ in range(runs):
        k0 = rng.randint(K_MIN, K_MAX)
        s, f, e, fault, state = run_one(inj, k0, seed, x_ok)
        safe.append(s)
        fs.append(f)
        exc.append(e)
        faults[fault] = faults.get(fault, 0) + 1
        state = state or "-"
        states[state] = states.get(state, 0) + 1
    return (inj.name, counted(faults), fmt(quantiles(safe), safe.count(None), runs),
            fmt(quantiles(fs), fs.count(None), runs), *excursions(exc), counted(states))


def table(rows: list[tuple], with_state: bool) -> list[str]:
    head = ["| fault injected | fault latched (runs) | cycles to SAFE p50 / p99 / max | "
            "cycles to valve fail-safe p50 / p99 / max | largest excursion [mm] | p50 excursion [mm] |"
            + (" valve state reached (runs) |" if with_state else ""),
            "|---|---|---|---|---|---|" + ("---|" if with_state else "")]
    return head + [f"| {' | '.join(r if with_state else r[:-1])} |" for r in rows]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100, help="injections per fault")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--only", default="", help="substring of the fault names to run")
    ap.add_argument("--profile", choices=("all", "native", "canopen"), default="all",
                    help="the native profile's faults, the CANopen supervision faults, or both")
    ap.add_argument("--write", type=Path, default=None, help="replace the tables in this Markdown file")
    args = ap.parse_args(argv)
    if args.runs < 1:
        sys.exit(f"--runs: must be >= 1, got {args.runs}")
    rng = random.Random(args.seed)
    wall0 = time.perf_counter()
    tables = []
    n_rows = 0
    for profile, (injections, title, with_state) in PROFILE_TABLES.items():
        if args.profile not in ("all", profile):
            continue
        selected = [inj for inj in injections if not args.only or args.only in inj.name]
        if not selected:
            continue
        refs: dict = {}
        rows = []
        for inj in selected:
            if inj.setup not in refs:
                refs[inj.setup] = reference_positions(args.seed, K_MAX + HORIZON + 1, profile, inj.setup)
            row = run_injection(inj, args.runs, rng, args.seed, refs[inj.setup])
            rows.append(row)
            print(f"fault-matrix: {row[0]}: fault {row[1]}; SAFE {row[2]}; valve {row[3]} ({row[6]}); "
                  f"excursion max {row[4]} mm (p50 {row[5]}) [{time.perf_counter() - wall0:.0f} s]", flush=True)
        n_rows += len(rows)
        if title is not None:
            tables.append(title)
        tables.append("\n".join(table(rows, with_state=with_state)))
    text = "\n\n".join(tables)
    print(text)
    if args.write is not None:
        doc = args.write.read_text()
        if BEGIN not in doc or END not in doc:
            sys.exit(f"{args.write}: no {BEGIN} ... {END} markers")
        head, rest = doc.split(BEGIN, 1)
        _, tail = rest.split(END, 1)
        stamp = (f"\n_{args.runs} injections per fault, seed {args.seed}, "
                 f"{time.perf_counter() - wall0:.0f} s wall (`make fault-matrix RUNS={args.runs}`)._\n\n")
        args.write.write_text(head + BEGIN + stamp + text + "\n" + END + tail)
    print(f"fault-matrix: {n_rows} faults x {args.runs} runs in {time.perf_counter() - wall0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
