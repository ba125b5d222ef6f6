"""``hydrarc-emulator`` with ``devices.profile: canopen`` (``config/emulator-canopen.yaml``).

The emulator's process shell (:func:`hydrarc.profiles.canopen.node.serve`: its own
``canopen.Network`` for SDO/NMT and a PDO bus, as in the separate process) serves a ``virtual``
channel from a thread; ``hydrarcd``'s :func:`main` with ``config/daemon-canopen.yaml`` runs in the
test's thread. The SocketCAN stage runs the two as OS processes (tests/vcan/test_vcan_canopen.py).
Also: the emulator's config errors, and its silent-bus behaviour on an injected clock.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import logging
import threading
import time
from pathlib import Path

import can
import pytest
import yaml

from hydrarc.canbus import BusConfig, open_bus
from hydrarc.profiles.canopen.enums import Cia408State, NmtState
from hydrarc.profiles.canopen import load_contract as load_canopen_contract
from hydrarc.emulator import cli as emulator_cli
from hydrarc.profiles.canopen.node import serve as serve_canopen
from hydrarc.profiles.canopen.node import CanopenEmulatorNode
from hydrarc.profiles.canopen.cia408 import EMCY_HEARTBEAT
from hydrarc.emulator.config import load_emulator_config

canopen = pytest.importorskip("canopen")

_channels = itertools.count()
CONTRACT = load_canopen_contract()
MS = 1_000_000


def _yaml(tmp_path, name: str, base: str, overrides: dict) -> str:
    data = yaml.safe_load(Path(base).read_text())

    def merge(a: dict, b: dict) -> dict:
        out = dict(a)
        for k, v in b.items():
            out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
        return out

    path = tmp_path / name
    path.write_text(yaml.safe_dump(merge(data, overrides), sort_keys=False))
    return str(path)


@pytest.fixture()
def emulator_process_shell():
    """``start() -> (channel, thread, result)``: serve_canopen on a fresh virtual channel."""
    started = []

    def start():
        channel = f"test-canopen-emu-{next(_channels)}"
        cfg = load_emulator_config("config/emulator-canopen.yaml", interface="virtual", channel=channel,
                                   timing="lockstep")
        stop = threading.Event()
        result: dict = {}

        def serve() -> None:
            result["rc"] = serve_canopen(cfg, CONTRACT, stop.is_set, "hydrarc-emulator")

        thread = threading.Thread(target=serve, name="canopen-emulator-shell", daemon=True)
        thread.start()
        started.append((stop, thread))
        return channel, thread, stop, result

    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    yield start
    for stop, thread in started:
        stop.set()
        thread.join(timeout=30.0)
    for h in list(root.handlers):  # hydrarcd's setup_logging: its handler on this test's stderr
        root.removeHandler(h)
    for h in handlers:
        root.addHandler(h)
    root.setLevel(level)


def test_the_shipped_canopen_configs_run_the_sine_through_the_emulators_process_shell(
        tmp_path, emulator_process_shell, capsys):
    from hydrarc.daemon.cli import main

    channel, thread, stop, result = emulator_process_shell()
    daemon_yaml = _yaml(tmp_path, "daemon.yaml", "config/daemon-canopen.yaml", {
        "loop": {"timing": "lockstep", "sensor_timeout_s": 30.0},
        "supervisor": {"auto_enable": True},
        # ceilings, not timings: only a stalled machine could miss one
        "devices": {"canopen": {"sdo_timeout_s": 10.0, "operational_timeout_s": 30.0}},
    })
    summary_path = tmp_path / "summary.json"
    rc = main(["--config", daemon_yaml, "--interface", "virtual", "--channel", channel, "--duration", "1.0",
               "--summary-json", str(summary_path)])
    stop.set()
    thread.join(timeout=30.0)
    err = capsys.readouterr().err
    assert rc == 0, err
    assert result == {"rc": 0}
    assert "CANopen devices configured (42 SDO writes, each read back) and OPERATIONAL" in err
    s = json.loads(summary_path.read_text())
    assert s["state"] == "TRACKING" and s["fault"] == "NONE" and s["device_faults"] == {}
    assert s["cycles"] == 1000 and s["max_abs_error_m"] < 1e-3
    assert s["rejected"] == {} and s["late_frames"] == 0
    # the emulator's last line: the SYNCs it served (the daemon's 1000 + the shutdown's) and the
    # valve DISABLED by the shutdown's RPDO
    last = [ln for ln in err.splitlines() if ln.startswith("hydrarc-emulator: stopped")]
    assert last == ["hydrarc-emulator: stopped after 1001 SYNCs, emulator time 1.000 s, valve DISABLED"], err


@pytest.mark.parametrize(("overrides", "message"), [
    ({"timing": {"mode": "free-running"}}, "timing.mode"),
    ({"devices": {"canopen": {"valve_node_id": 32}}}, "devices: node IDs must differ"),
    ({"devices": {"canopen": {"valve_node_id": 17}}}, "devices: VALVE_RPDO1 has COB-ID 0x211"),
    ({"devices": {"canopen": {"heartbeat_producer_ms": 100}}}, "devices.canopen.heartbeat_producer_ms: unknown key"),
    ({"devices": {"profile": "cia408"}}, "devices.profile"),
])
def test_bad_canopen_emulator_config_is_one_line_exit_2(tmp_path, capsys, overrides, message):
    path = _yaml(tmp_path, "emulator.yaml", "config/emulator-canopen.yaml", overrides)
    rc = emulator_cli.main(["--config", path, "--interface", "virtual", "--channel", "unused"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("hydrarc-emulator: ") and message in err, err


class _Clock:
    def __init__(self) -> None:
        self.ns = 10**12

    def __call__(self) -> int:
        return self.ns


def test_a_silent_bus_runs_the_valves_heartbeat_consumer_and_the_heartbeats_on_the_wall_clock():
    """The daemon gone after a few SYNCs: nothing for ``lockstep_wall_timeout_s`` (250 ms), then
    the valve's consumer time (250 ms after the daemon's last heartbeat, on the wall clock from
    the last SYNC) -> FAULT_DISABLED and EMCY 0x8130, and heartbeats every 0x1017 of wall time."""
    channel = f"test-canopen-idle-{next(_channels)}"
    cfg = load_emulator_config("config/emulator-canopen.yaml", interface="virtual", channel=channel,
                               timing="lockstep")
    cfg = dataclasses.replace(cfg, timing=dataclasses.replace(cfg.timing, lockstep_wall_timeout_s=0.25))
    net = canopen.Network()
    net.connect(interface="virtual", channel=channel, receive_own_messages=False)
    bus = open_bus(BusConfig(interface="virtual", channel=channel))
    listener = open_bus(BusConfig(interface="virtual", channel=channel))
    clock = _Clock()
    node = CanopenEmulatorNode(cfg, bus, net, CONTRACT, cfg.devices.canopen.devices_config(), clock_ns=clock)
    try:
        valve = node.slaves["valve"]
        # what the daemon's start-up writes (tests/test_canopen_startup.py covers the SDOs)
        valve.node.set_data(0x1016, 1, (0x0001_00FA).to_bytes(4, "little"))   # watch node 1, 250 ms
        for slave in node.slaves.values():
            slave.node.set_data(0x1019, 0, (240).to_bytes(1, "little"))  # the daemon's SYNC counter 1..240
            slave.node.set_data(0x1017, 0, (100).to_bytes(2, "little"))
            slave.node.nmt.state = "OPERATIONAL"
        m = CONTRACT.message
        sync, rpdo, hb = m("SYNC"), m("VALVE_RPDO1"), m("HB_HYDRARCD")

        def frame(codec, values):
            return can.Message(arbitration_id=codec.frame_id, data=codec.encode(values), is_extended_id=False)

        for k in range(1, 4):   # three SYNCs 1 ms apart, the daemon's heartbeat, the valve ACTIVE
            node.handle(frame(hb, (int(NmtState.OPERATIONAL),)))
            node.handle(frame(rpdo, (1, 1, 1, 0, 0.0)))
            node.handle(frame(sync, (k,)))
            clock.ns += MS
        assert node.rig is not None and node.rig.valve_state == Cia408State.ACTIVE
        while listener.recv(0) is not None:
            pass
        t_last_sync = clock.ns - MS
        emcy_valve, hb_ids = m("EMCY_VALVE"), {m(f"HB_{d}").frame_id for d in ("VALVE", "ENCODER", "PRESSURE")}
        seen: list[tuple[int, int, bytes]] = []   # (ms after the last SYNC, frame ID, data)
        for step_ms in range(0, 501, 10):
            clock.ns = t_last_sync + step_ms * MS
            node.on_idle(clock.ns)
            while (msg := listener.recv(0)) is not None:
                seen.append((step_ms, msg.arbitration_id, bytes(msg.data)))
        assert all(t > 250 for t, _, _ in seen), seen            # silent for lockstep_wall_timeout_s
        emcy = [(t, emcy_valve.decode(d)) for t, i, d in seen if i == emcy_valve.frame_id]
        # the daemon's last heartbeat came with SYNC 3 (emulator time 2 ms): its 250 ms end at once
        assert [t for t, _ in emcy] == [260] and emcy[0][1][0] == EMCY_HEARTBEAT
        assert node.rig.valve_state == Cia408State.FAULT_DISABLED and node.rig.plant_input_a == 0.0
        hb_times = sorted({t for t, i, _ in seen if i in hb_ids})
        assert hb_times == [260, 360, 460], hb_times             # every 100 ms of wall time
        assert sum(1 for _, i, _ in seen if i in hb_ids) == 9    # the three devices each time
        # a SYNC again: back to lockstep, no idle frames
        node.handle(frame(sync, (4,)))
        clock.ns += 10 * MS
        node.on_idle(clock.ns)
        assert node.idle_heartbeats == 3
    finally:
        node.stop()
        listener.shutdown()
        bus.shutdown()
        net.disconnect()
    time.sleep(0)  # nothing left running: the node has no thread of its own
