"""``hydrarc-emulator``: the emulated servo axis (encoder, pressure node, valve driver) on CAN.

::

    hydrarc-emulator --config config/emulator.yaml [--interface I] [--channel C]
                     [--timing realtime|lockstep]

Runs until SIGINT or SIGTERM, then sends STOPPING heartbeats and exits 0. A bad configuration
or command line (unknown key, wrong type, out-of-range value, missing DBC, invalid DBC) prints
one line on stderr naming the key and the problem and exits 2 before anything is opened; a bus
that cannot be opened prints one line and exits 1.

With ``devices.profile: canopen`` (``config/emulator-canopen.yaml``, docs/canopen.md) the three
devices are CANopen slaves instead -- a CiA 408 valve, a CiA 406 encoder, a CiA 404 pressure
transducer with the object dictionaries of ``dbc/eds/``: boot-up, SDO server and NMT slave for
the daemon's start-up, then the PDOs of ``dbc/canopen-rig.dbc`` in lockstep; on SIGINT/SIGTERM
it stops and exits 0 (no STOPPING heartbeat: CANopen has none).
"""

from __future__ import annotations

import argparse
import gc
import signal
import sys
from collections.abc import Callable, Sequence

from hydrarc.canbus import BusOpenError, open_bus
from hydrarc.cli import CommandLineError, OneLineArgumentParser
from hydrarc.config import ConfigError

__all__ = ["main"]

PROG = "hydrarc-emulator"


def _parser() -> argparse.ArgumentParser:
    p = OneLineArgumentParser(prog=PROG, description="Hardware-in-the-loop emulator of the hydrarc servo axis.")
    p.add_argument("--config", required=True, help="emulator YAML (config/emulator.yaml)")
    p.add_argument("--interface", help="python-can interface (overrides bus.interface)")
    p.add_argument("--channel", help="CAN channel (overrides bus.channel)")
    p.add_argument("--timing", choices=("realtime", "lockstep"), help="overrides timing.mode")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    from hydrarc.dbc.contract import ContractError, load_canopen_contract, load_contract

    from .config import load_emulator_config, resolve_dbc_path

    try:
        args = _parser().parse_args(argv)
        cfg = load_emulator_config(args.config, interface=args.interface, channel=args.channel,
                                   timing=args.timing)
        dbc_path = resolve_dbc_path(cfg, args.config)
        if cfg.devices.profile == "canopen":
            from hydrarc.canopen_devices import check_against_contract

            contract = load_canopen_contract(dbc_path)
            devices = cfg.devices.canopen.devices_config()
            try:
                check_against_contract(devices, contract)
            except ConfigError as exc:
                raise ConfigError(f"{args.config}: {exc}") from None
        else:
            contract = load_contract(dbc_path)
    except (CommandLineError, ConfigError, ContractError) as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2

    stop = {"requested": False}

    def on_signal(signum, _frame) -> None:
        stop["requested"] = True

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        if cfg.devices.profile == "canopen":
            return serve_canopen(cfg, contract, devices, lambda: stop["requested"])
        return serve_native(cfg, contract, lambda: stop["requested"])
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def serve_native(cfg, contract, should_stop: Callable[[], bool]) -> int:
    """The native devices on ``cfg.bus`` until ``should_stop()``; the exit status."""
    from .node import EmulatorNode, receive_filters

    try:
        bus = open_bus(cfg.bus, can_filters=receive_filters(contract))
    except BusOpenError as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 1
    try:
        node = EmulatorNode(cfg, bus, contract)
        gc.freeze()  # start-up objects out of the collector's way: fewer, shorter GC pauses in the loop
        print(f"{PROG}: {cfg.plant_model} plant on {cfg.bus.interface}/{cfg.bus.channel}, "
              f"{cfg.timing.mode} timing, period {cfg.timing.period_s * 1e3:g} ms", file=sys.stderr, flush=True)
        node.run(should_stop)
        print(f"{PROG}: stopped after {node.cycles} cycles, emulator time {node.t_s:.3f} s, "
              f"valve {node.driver.state.name}", file=sys.stderr)
    finally:
        bus.shutdown()
    return 0


def serve_canopen(cfg, contract, devices, should_stop: Callable[[], bool]) -> int:
    """The CANopen slaves and their PDOs on ``cfg.bus`` until ``should_stop()``; the exit status.

    Two handles on the channel: a ``canopen.Network`` for the slaves' SDO, NMT and boot-up
    (the ``canopen`` package's notifier thread), and a python-can bus for the process data,
    served in this thread (:class:`hydrarc.emulator.canopen_node.CanopenEmulatorNode`)."""
    import canopen

    from .canopen_node import CanopenEmulatorNode

    ids = [contract.message(n).frame_id for n in ("SYNC", "VALVE_RPDO1", "HB_HYDRARCD")]
    try:
        slave_bus = open_bus(cfg.bus)
    except BusOpenError as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 1
    try:
        pdo_bus = open_bus(cfg.bus, can_filters=[{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in ids])
    except BusOpenError as exc:
        slave_bus.shutdown()
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 1
    network = canopen.Network(slave_bus)
    network.connect()
    node = None
    try:
        node = CanopenEmulatorNode(cfg, pdo_bus, network, contract, devices)
        gc.freeze()
        print(f"{PROG}: {cfg.plant_model} plant behind CANopen devices on {cfg.bus.interface}/{cfg.bus.channel} "
              f"(valve {devices.valve_node_id}, encoder {devices.encoder_node_id}, pressure "
              f"{devices.pressure_node_id}), lockstep, period {cfg.timing.period_s * 1e3:g} ms",
              file=sys.stderr, flush=True)
        node.run(should_stop)
        rig = node.rig
        print(f"{PROG}: stopped after {rig.cycles if rig else 0} SYNCs, emulator time "
              f"{rig.t_s if rig else 0.0:.3f} s, valve {rig.valve_state.name if rig else 'not started'}",
              file=sys.stderr)
    finally:
        if node is not None:
            node.stop()
        pdo_bus.shutdown()
        network.disconnect()  # shuts slave_bus down
    return 0


if __name__ == "__main__":
    sys.exit(main())
