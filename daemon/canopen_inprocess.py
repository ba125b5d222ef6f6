"""Daemon and emulated CANopen rig in one process on python-can's ``virtual`` bus (tests, demo).

The CANopen counterpart of :func:`hydrarc.daemon.loop.run_with_emulator`, with the whole
sequence of a real start: the emulated slaves boot on the channel, the daemon configures them
by SDO with read-back and starts them by NMT (:func:`configure_devices`, the ``canopen``
package), disconnects its SDO client, and runs the :class:`DaemonLoop` with a
:class:`CanopenCycle` against :class:`CanopenEmulatorNode` (lockstep).
"""

from __future__ import annotations

import dataclasses
import itertools
import threading
import time
from collections.abc import Mapping

import canopen

from hydrarc.canbus import open_bus
from hydrarc.canopen_devices import CanopenDevicesConfig, check_against_contract
from hydrarc.daemon.canopen_cycle import CanopenCycle
from hydrarc.daemon.canopen_startup import StartupReport, configure_devices
from hydrarc.daemon.loop import DaemonLoop, RunResult, _Recorder
from hydrarc.daemon.service import Notifier
from hydrarc.dbc import load_canopen_contract
from hydrarc.emulator.canopen_node import CanopenEmulatorNode

__all__ = ["run_canopen_with_emulator"]

_channel_ids = itertools.count()


def _network(channel: str) -> canopen.Network:
    net = canopen.Network()
    net.connect(interface="virtual", channel=channel, receive_own_messages=False)
    return net


def run_canopen_with_emulator(daemon_cfg, emulator_cfg, devices: CanopenDevicesConfig, *,
                              max_cycles: int | None = None, channel: str | None = None,
                              refuse: Mapping[str, Mapping[tuple[int, int], int]] | None = None,
                              warm_up: bool = True, log_path: str | None = None,
                              ) -> tuple[CanopenCycle, StartupReport, CanopenEmulatorNode, RunResult]:
    """Start-up, then ``max_cycles`` lockstep cycles; returns ``(core, startup report, node, result)``.

    ``log_path``: every frame (SDO and NMT included) in ``candump -L`` format, as
    :func:`hydrarc.daemon.loop.run_with_emulator` records it. A refused SDO write (``refuse``:
    fault injection) raises :class:`StartupError` before any
    SYNC, with the devices sent back to pre-operational and everything shut down.
    """
    contract = load_canopen_contract()
    check_against_contract(devices, contract)
    chan = channel or f"hydrarc-canopen-{next(_channel_ids)}"
    dcfg = dataclasses.replace(daemon_cfg, bus=dataclasses.replace(daemon_cfg.bus, interface="virtual", channel=chan))
    ecfg = dataclasses.replace(emulator_cfg, bus=dataclasses.replace(emulator_cfg.bus, interface="virtual",
                                                                     channel=chan))
    core = CanopenCycle(dcfg, contract, devices)
    if warm_up:
        core.warm_up()
    recorder = _Recorder(open_bus(dataclasses.replace(dcfg.bus)), log_path) if log_path is not None else None
    slave_net = _network(chan)
    emulator_bus = open_bus(ecfg.bus)
    node = CanopenEmulatorNode(ecfg, emulator_bus, slave_net, contract, devices, refuse)
    stop_emulator = threading.Event()
    thread = threading.Thread(target=node.run, args=(stop_emulator.is_set,), name="canopen-emulator", daemon=True)
    thread.start()
    daemon_bus = None
    try:
        sdo_net = _network(chan)
        try:
            report = configure_devices(sdo_net, devices)
        finally:
            sdo_net.disconnect()
        daemon_bus = open_bus(dcfg.bus, can_filters=[{"can_id": fid, "can_mask": 0x7FF, "extended": False}
                                                     for fid in sorted(core.checkers)])
        lp = dcfg.loop
        loop = DaemonLoop(core, daemon_bus, Notifier(None), timing=lp.timing, sensor_timeout_s=lp.sensor_timeout_s,
                          sample_window_s=lp.sample_window_s, spin_s=lp.spin_s, watchdog_s=lp.watchdog_s,
                          command_guard_s=lp.command_guard_s, max_start_late_s=lp.max_start_late_s)
        result = loop.run(max_cycles if max_cycles is not None else lp.max_cycles)
        # the emulator serves its queue in its own thread: let it take the shutdown's RPDO and
        # SYNC (one more than the cycles) before it stops -- a ceiling, not a timing
        deadline = time.monotonic() + 30.0
        while (node.rig is None or node.rig.cycles < core.cycles + 1) and time.monotonic() < deadline \
                and thread.is_alive():
            time.sleep(0.001)
    finally:
        stop_emulator.set()
        thread.join(timeout=30.0)
        node.stop()
        if daemon_bus is not None:
            daemon_bus.shutdown()
        emulator_bus.shutdown()
        slave_net.disconnect()
        if recorder is not None:
            recorder.stop()
    return core, report, node, result
