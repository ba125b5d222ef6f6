"""CANopen start-up: the daemon's SDO configuration with read-back against the emulated devices.

The daemon side (``hydrarc.profiles.canopen.startup``, canopen RemoteNodes) and the emulated
devices (``hydrarc.profiles.canopen.slaves``, canopen LocalNodes from the EDS files) talk over
python-can's in-process ``virtual`` bus, each on its own ``canopen.Network``.
"""

from __future__ import annotations

import dataclasses

import itertools

import pytest

from hydrarc.profiles.canopen.config import DEVICE_EDS, check_against_contract, CanopenDevicesConfig
from hydrarc.profiles.canopen.plan import device_pdos, startup_plan
from hydrarc.config import ConfigError, from_mapping
from hydrarc.profiles.canopen import load_contract as load_canopen_contract

canopen = pytest.importorskip("canopen")

from hydrarc.profiles.canopen.startup import abort_text, configure_devices, StartupError  # noqa: E402
from hydrarc.profiles.canopen.slaves import ABORT_NOT_MAPPABLE, ABORT_VALUE_RANGE, EmulatedSlave  # noqa: E402

_channels = itertools.count()
# generous ceilings (30 s) for the SDO answers and the OPERATIONAL heartbeats: the emulated
# devices answer from threads of this process, which a loaded machine may not schedule for a
# while (a 0.5 s SDO timeout was missed twice in 50 runs under load); only a stall fails them
CFG = CanopenDevicesConfig(sdo_timeout_s=30.0, operational_timeout_s=30.0)


def _network(channel: str):
    net = canopen.Network()
    net.connect(interface="virtual", channel=channel, receive_own_messages=False)
    return net


@pytest.fixture()
def rig():
    """(daemon network, slaves network, make_slaves) on a fresh virtual channel."""
    channel = f"test-canopen-startup-{next(_channels)}"
    daemon_net, slave_net = _network(channel), _network(channel)
    slaves: list[EmulatedSlave] = []

    def make(cfg=CFG, refuse=None, devices=("valve", "encoder", "pressure")):
        for device in devices:
            s = EmulatedSlave(device, cfg.node_id(device), (refuse or {}).get(device))
            s.attach(slave_net)
            slaves.append(s)
        return {s.device: s for s in slaves}

    yield daemon_net, make
    for s in slaves:
        s.stop()
    daemon_net.disconnect()
    slave_net.disconnect()


# --- the plan (pure) -------------------------------------------------------------------------------

def test_plan_configures_every_pdo_by_the_cia301_procedure():
    plan = startup_plan(CFG)
    valve_tpdo = [(w.index, w.subindex, w.value) for w in plan if w.device == "valve" and w.index in (0x1800, 0x1A00)]
    assert valve_tpdo == [
        (0x1800, 1, 0x80000190), (0x1800, 2, 5), (0x1800, 6, 5), (0x1A00, 0, 0),
        (0x1A00, 1, 0x60410010), (0x1A00, 2, 0x63010110), (0x1A00, 0, 2), (0x1800, 1, 0x190)]
    pressure_map = [w.value for w in plan if w.device == "pressure" and w.index == 0x1A00 and w.subindex]
    assert pressure_map == [0x71300110, 0x71300210, 0x71300310]


def test_plan_sets_heartbeats_and_the_valve_modes():
    plan = {(w.device, w.index, w.subindex): w.value for w in startup_plan(CFG)}
    for device in ("valve", "encoder", "pressure"):
        assert plan[(device, 0x1017, 0)] == 100
    assert plan[("valve", 0x1016, 1)] == (1 << 16) | 250   # watches node 1, the daemon, for 250 ms
    assert plan[("valve", 0x6042, 0)] == 1                 # setpoint via bus
    assert plan[("valve", 0x6043, 0)] == 2                 # spool position, closed loop
    assert plan[("valve", 0x1400, 2)] == 1                 # RPDO on every SYNC


def test_plan_writes_the_sync_counter_overflow_first_and_the_valve_tpdos_sync_start():
    plan = startup_plan(CFG)
    for device in ("valve", "encoder", "pressure"):
        mine = [w for w in plan if w.device == device]
        # the daemon's SYNC carries the counter 1..240: each device is told so before anything else
        assert (mine[0].index, mine[0].subindex, mine[0].value) == (0x1019, 0, CFG.sync_counter_overflow)
    starts = {(w.device, w.index): w.value for w in plan if w.subindex == 6}
    # every 5th SYNC, first at the counter 5: the counter values the daemon expects it on
    assert starts == {("valve", 0x1800): CFG.valve_status_every_n_sync}
    every_sync = CanopenDevicesConfig(valve_status_every_n_sync=1, sync_counter_overflow=16)
    assert not [w for w in startup_plan(every_sync) if w.subindex == 6]
    assert {w.value for w in startup_plan(every_sync) if w.index == 0x1019} == {16}


def test_plan_writes_the_synchronous_window_to_every_device():
    """Issue 22: 0x1007 was only a config key; without it on the devices a TPDO delayed past the
    next SYNC reaches the daemon as that SYNC's sample."""
    plan = {(w.device, w.index, w.subindex): w.value for w in startup_plan(CFG)}
    for device in ("valve", "encoder", "pressure"):
        assert plan[(device, 0x1007, 0)] == CFG.sync_window_us == 800
    other = dataclasses.replace(CFG, sync_window_us=650)
    assert {w.value for w in startup_plan(other) if w.index == 0x1007} == {650}
    # 0x1007 is optional (CiA 301): 0 leaves a device without it alone
    assert not [w for w in startup_plan(dataclasses.replace(CFG, sync_window_us=0)) if w.index == 0x1007]


def test_pdos_agree_with_the_dbc():
    contract = load_canopen_contract()
    check_against_contract(CFG, contract)
    for pdo in device_pdos(CFG):
        assert contract.message(pdo.message).frame_id == pdo.cob_id
        assert contract.message(pdo.message).dlc == pdo.dlc


def test_node_ids_that_the_dbc_does_not_describe_are_a_one_line_config_error():
    cfg = CanopenDevicesConfig(encoder_node_id=33)
    with pytest.raises(ConfigError) as exc:
        check_against_contract(cfg, load_canopen_contract())
    assert "\n" not in str(exc.value) and "ENCODER_TPDO1" in str(exc.value) and "0x1A1" in str(exc.value)


def test_config_rejects_clashing_ids_and_a_short_consumer_time():
    with pytest.raises(ConfigError, match="node IDs must differ"):
        from_mapping(CanopenDevicesConfig, {"valve_node_id": 32})
    with pytest.raises(ConfigError, match="must exceed heartbeat_producer_ms"):
        from_mapping(CanopenDevicesConfig, {"valve_heartbeat_consumer_ms": 100})
    with pytest.raises(ConfigError, match="devices_typo|unknown"):
        from_mapping(CanopenDevicesConfig, {"devices_typo": 1})
    # the valve's TPDO on every n-th SYNC must stay on counter % n == 0 across the counter's wrap
    with pytest.raises(ConfigError, match=r"valve_status_every_n_sync: must divide sync_counter_overflow") as exc:
        from_mapping(CanopenDevicesConfig, {"valve_status_every_n_sync": 7})  # 240 % 7 = 2
    assert "\n" not in str(exc.value) and "240" in str(exc.value)
    with pytest.raises(ConfigError, match="must divide"):
        from_mapping(CanopenDevicesConfig, {"valve_status_every_n_sync": 5, "sync_counter_overflow": 12})
    assert from_mapping(CanopenDevicesConfig, {"valve_status_every_n_sync": 6, "sync_counter_overflow": 12})


# --- against the emulated devices ------------------------------------------------------------------

def test_every_sdo_is_written_read_back_and_the_devices_start(rig):
    daemon_net, make = rig
    slaves = make()
    report = configure_devices(daemon_net, CFG)
    plan = startup_plan(CFG)
    assert [w for w, _ in report.written] == list(plan)
    assert all(back == w.value for w, back in report.written)
    for device, slave in slaves.items():
        mine = [(w.index, w.subindex, w.value) for w in plan if w.device == device]
        assert slave.writes == mine, device          # every write reached the device, in order
        for index, sub, _ in mine:                   # and the device holds the last value written
            last = [v for i, s, v in mine if (i, s) == (index, sub)][-1]
            assert slave.value(index, sub) == last
        assert slave.nmt_state == "OPERATIONAL"
    assert report.nmt_states == {"valve": "OPERATIONAL", "encoder": "OPERATIONAL", "pressure": "OPERATIONAL"}


def test_a_refused_write_fails_the_start_in_one_line_naming_node_object_and_abort_code(rig):
    daemon_net, make = rig
    # the emulated valve has closed loop only
    cfg = CanopenDevicesConfig(sdo_timeout_s=30.0, operational_timeout_s=30.0, valve_control_mode=1)
    slaves = make(cfg)
    with pytest.raises(StartupError) as exc:
        configure_devices(daemon_net, cfg)
    msg = str(exc.value)
    assert msg == ("node 16 (valve): SDO write of 0x6043:00 (control mode) = 1 refused: "
                   "abort code 0x06090030 (Value range of parameter exceeded)")
    assert all(s.nmt_state == "PRE-OPERATIONAL" for s in slaves.values())   # nothing left started


def test_an_injected_abort_names_its_code(rig):
    daemon_net, make = rig
    make(refuse={"encoder": {(0x1017, 0): 0x08000020}})
    with pytest.raises(StartupError) as exc:
        configure_devices(daemon_net, CFG)
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith("node 32 (encoder): SDO write of 0x1017:00 (producer heartbeat time) = 100 refused")
    assert "0x08000020" in msg


def test_a_missing_device_is_a_one_line_timeout(rig):
    daemon_net, make = rig
    make(devices=("valve", "encoder"))
    with pytest.raises(StartupError) as exc:
        configure_devices(daemon_net, CanopenDevicesConfig(sdo_timeout_s=0.2))
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith("node 48 (pressure): no SDO answer writing 0x1019:00")


def test_emulated_device_refuses_what_a_device_cannot_do(rig):
    daemon_net, make = rig
    make(devices=("valve",))
    node = canopen.RemoteNode(16, canopen.import_od(str(DEVICE_EDS["valve"]), 16))
    daemon_net.add_node(node)
    node.sdo.RESPONSE_TIMEOUT = 3.0
    node.sdo[0x1800][1].raw = 0x80000190   # the CiA 301 mapping procedure: the PDO invalid,
    node.sdo[0x1A00][0].raw = 0            # its mapping count 0, then the entries
    cases = [
        ((0x1A00, 1), 0x60420008, ABORT_NOT_MAPPABLE),   # device mode is not PDO-mappable
        ((0x1A00, 1), 0x60410008, ABORT_NOT_MAPPABLE),   # status word with the wrong length
        ((0x1800, 2), 250, ABORT_VALUE_RANGE),           # reserved transmission type
        ((0x6042, 0), 2, ABORT_VALUE_RANGE),             # only setpoint via bus is emulated
        ((0x6041, 0), 1, 0x06010002),                    # status word is read-only (canopen's own check)
    ]
    for (index, sub), value, code in cases:
        obj = node.sdo[index]
        var = obj if isinstance(obj, canopen.sdo.SdoVariable) else obj[sub]
        with pytest.raises(canopen.SdoAbortedError) as exc:
            var.raw = value
            pytest.fail(f"0x{index:04X}:{sub:02X} = {value} accepted")
        assert exc.value.code == code, (hex(index), sub, abort_text(exc.value.code))


def test_emulated_device_emcy_reaches_the_daemon_and_decodes_with_the_dbc(rig):
    daemon_net, make = rig
    slaves = make(devices=("valve",))
    node = canopen.RemoteNode(16, canopen.import_od(str(DEVICE_EDS["valve"]), 16))
    daemon_net.add_node(node)
    frames = []
    daemon_net.subscribe(0x90, lambda can_id, data, ts: frames.append(bytes(data)))
    slaves["valve"].send_emcy(0x5000, register=0x01, manufacturer=b"\x2a")  # 0x5000: device hardware
    emcy = node.emcy.wait(timeout=2.0)
    assert emcy is not None and emcy.code == 0x5000 and emcy.register == 0x01
    codec = load_canopen_contract().message("EMCY_VALVE")
    values = dict(zip(codec.signal_names, codec.decode(frames[0]), strict=True))
    assert values == {"EMCY_VALVE_ErrorCode": 0x5000, "EMCY_VALVE_ErrorRegister": 1, "EMCY_VALVE_Manufacturer": 0x2A}
    assert slaves["valve"].value(0x1001) == 1


def test_a_synchronous_window_not_below_the_sync_period_is_a_one_line_error():
    """A window as long as the period keeps nothing out of the next SYNC's window."""
    from hydrarc.daemon.config import load_daemon_config
    from hydrarc.profiles.canopen.edge import CanopenEdge

    dcfg = load_daemon_config("config/daemon-canopen.yaml")
    devices = dataclasses.replace(dcfg.devices.canopen, sync_window_us=1000)
    with pytest.raises(ValueError, match=r"^devices.canopen.sync_window_us: must be below the SYNC period "
                                         r"\(1000 us, loop.period_s\), got 1000$"):
        CanopenEdge(dcfg, load_canopen_contract(), devices)
    CanopenEdge(dcfg, load_canopen_contract(), dataclasses.replace(devices, sync_window_us=999))
