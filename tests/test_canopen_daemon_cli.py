"""hydrarcd with ``devices.profile: canopen``: start-up by SDO, then the loop over the PDOs.

The emulated CANopen rig (:class:`CanopenEmulatorNode`) serves a ``virtual`` channel from a thread;
``hydrarcd``'s :func:`main` runs in the test's thread on the same channel, lockstep. SDO
timeouts are generous ceilings (30 s): only a stalled machine could miss one.
"""

from __future__ import annotations

import itertools
import logging
import json
import threading
import time

import pytest

from hydrarc.canbus import BusConfig, open_bus
from hydrarc.profiles.canopen.config import CanopenDevicesConfig
from hydrarc.daemon.cli import main
from hydrarc.profiles.canopen.enums import Cia408State
from hydrarc.profiles.canopen import load_contract as load_canopen_contract
from hydrarc.profiles.canopen.node import CanopenEmulatorNode
from hydrarc.emulator.config import load_emulator_config

canopen = pytest.importorskip("canopen")

_channels = itertools.count()
ECFG = load_emulator_config("config/emulator.yaml", interface="virtual", channel="unused", timing="lockstep")
RATED_STROKE_M = ECFG.plant.valve_gain_m_per_a * ECFG.plant.current_max_a


def daemon_yaml(tmp_path, extra_devices: str = "", timing: str = "lockstep") -> str:
    path = tmp_path / "daemon-canopen.yaml"
    path.write_text(f"""
loop:
  timing: {timing}
  sensor_timeout_s: 30.0
controller:
  law: arcd
trajectory:
  name: sine
supervisor:
  auto_enable: true
devices:
  profile: canopen
  canopen:
    operational_timeout_s: 30.0
    sdo_timeout_s: 10.0   # the config's ceiling: only a stalled machine misses it
    valve_rated_stroke_m: {RATED_STROKE_M!r}
{extra_devices}""")
    return str(path)


@pytest.fixture()
def emulated_rig():
    """Start the emulated rig on a fresh channel: ``start(refuse=None) -> (channel, node)``."""
    started = []

    def start(refuse=None):
        channel = f"test-canopen-cli-{next(_channels)}"
        net = canopen.Network()
        net.connect(interface="virtual", channel=channel, receive_own_messages=False)
        bus = open_bus(BusConfig(interface="virtual", channel=channel))
        node = CanopenEmulatorNode(ECFG, bus, net, load_canopen_contract(), CanopenDevicesConfig(), refuse)
        stop = threading.Event()
        thread = threading.Thread(target=node.run, args=(stop.is_set,), daemon=True)
        thread.start()
        started.append((net, bus, node, stop, thread))
        return channel, node

    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    yield start
    for net, bus, node, stop, thread in started:
        stop.set()
        thread.join(timeout=30.0)
        node.stop()
        bus.shutdown()
        net.disconnect()
    # hydrarcd's setup_logging put a handler on this test's captured stderr on the root logger:
    # remove it, or the next test's emulator thread logs into a closed stream
    for h in list(root.handlers):
        root.removeHandler(h)
    for h in handlers:
        root.addHandler(h)
    root.setLevel(level)


def wait_for(condition, ceiling_s: float = 30.0) -> bool:
    deadline = time.monotonic() + ceiling_s
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.001)
    return condition()


def test_hydrarcd_starts_the_devices_and_tracks_over_the_pdos(tmp_path, emulated_rig, capsys):
    channel, node = emulated_rig()
    summary_path = tmp_path / "summary.json"
    rc = main(["--config", daemon_yaml(tmp_path), "--interface", "virtual", "--channel", channel,
               "--duration", "1.0", "--summary-json", str(summary_path)])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "CANopen devices configured (42 SDO writes, each read back) and OPERATIONAL" in err
    s = json.loads(summary_path.read_text())
    assert s["state"] == "TRACKING" and s["fault"] == "NONE" and s["device_faults"] == {}
    assert s["cycles"] == 1000 and s["max_abs_error_m"] < 1e-3
    # every written object is in the emulated devices' dictionaries (no SDO left unwritten)
    assert node.slaves["valve"].value(0x6043, 0) == 2 and node.slaves["valve"].value(0x1016, 1) == 0x000100FA
    # the shutdown's DISABLED RPDO and its SYNC reached the valve
    assert wait_for(lambda: node.rig is not None and node.rig.valve_state == Cia408State.DISABLED)


def test_an_sdo_abort_at_start_up_is_one_line_exit_1_and_no_sync(tmp_path, emulated_rig, capsys):
    channel, node = emulated_rig(refuse={"valve": {(0x6043, 0): 0x06090030}})
    rc = main(["--config", daemon_yaml(tmp_path), "--interface", "virtual", "--channel", channel,
               "--duration", "1.0"])
    err = capsys.readouterr().err
    assert rc == 1
    lines = [ln for ln in err.splitlines() if "CANopen start-up failed" in ln]
    assert len(lines) == 1 and "Traceback" not in err
    assert "node 16 (valve): SDO write of 0x6043:00 (control mode) = 2 refused: abort code 0x06090030" in lines[0]
    assert node.rig is None and node.ignored_syncs == 0          # the loop never started
    assert wait_for(lambda: all(s.nmt_state == "PRE-OPERATIONAL" for s in node.slaves.values()))


@pytest.mark.parametrize(("extra", "timing", "message"), [
    ("    valve_node_id: 17\n", "lockstep", "devices: VALVE_RPDO1 has COB-ID 0x211"),
    ("    valve_node_id: 1\n", "realtime", "devices: node IDs must differ"),
    ("    bogus: 1\n", "lockstep", "devices.canopen.bogus: unknown key"),
    # the valve's heartbeat consumer would never start (killed daemon: last setpoint stays) or trip while running
    ("telemetry:\n  heartbeat_period_s: 0.0\n", "lockstep",
     "telemetry.heartbeat_period_s: the valve watches the daemon's heartbeat "
     "(devices.canopen.valve_heartbeat_consumer_ms: 250 ms), it must come more often than that, got 0 (no heartbeat)"),
    ("telemetry:\n  heartbeat_period_s: 0.25\n", "lockstep", "more often than that, got 250 ms"),
])
def test_bad_devices_config_is_one_line_exit_2(tmp_path, capsys, extra, timing, message):
    rc = main(["--config", daemon_yaml(tmp_path, extra, timing), "--interface", "virtual", "--channel", "unused"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("hydrarcd: ") and message in err, err


def test_a_vendors_eds_by_config_is_used_for_the_start_up(tmp_path, emulated_rig, capsys):
    """devices.canopen.valve_eds (relative to the config file): the start-up's RemoteNode reads
    the valve's dictionary from that file."""
    import shutil

    from hydrarc.profiles.canopen.config import DEVICE_EDS

    (tmp_path / "vendor").mkdir()
    shutil.copy(DEVICE_EDS["valve"], tmp_path / "vendor" / "moog-like.eds")
    channel, node = emulated_rig()
    rc = main(["--config", daemon_yaml(tmp_path, "    valve_eds: vendor/moog-like.eds\n"), "--interface", "virtual",
               "--channel", channel, "--duration", "0.2"])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "CANopen devices configured (42 SDO writes, each read back)" in err


def _eds_without(tmp_path, section: str) -> str:
    """The packaged valve EDS without the object ``section`` (e.g. 6300) and its sub-entries."""
    from hydrarc.profiles.canopen.config import DEVICE_EDS

    out, skip = [], False
    for line in DEVICE_EDS["valve"].read_text().splitlines():
        if line.startswith("["):
            skip = line[1:].upper().startswith(section.upper())
        if not skip:
            out.append(line)
    path = tmp_path / f"valve-without-{section}.eds"
    path.write_text("\n".join(out) + "\n")
    return path.name


@pytest.mark.parametrize(("make_eds", "message"), [
    (lambda tmp: "missing.eds", "devices.canopen.valve_eds: file not found:"),
    (lambda tmp: _eds_without(tmp, "6300"), "has no object 0x6300:01 (mapped into VALVE_RPDO1)"),
    (lambda tmp: _eds_without(tmp, "6043"), "has no object 0x6043:00 (control mode)"),
    (lambda tmp: (tmp / "garbage.eds").write_bytes(b"\x00\xff[[[\n=") and "garbage.eds", "not a readable EDS"),
])
def test_a_bad_vendor_eds_is_one_line_exit_2_before_the_bus(tmp_path, capsys, make_eds, message):
    name = make_eds(tmp_path)
    rc = main(["--config", daemon_yaml(tmp_path, f"    valve_eds: {name}\n"), "--interface", "virtual",
               "--channel", "unused"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("hydrarcd: ") and message in err, err

