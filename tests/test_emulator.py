"""The emulator process over python-can ``virtual`` in lock-step, in one process.

A test plays the daemon: it sends SYNC and VALVE_CMD frames built with the contract codecs and
checks every frame the emulator sends (E2E-valid, counters consecutive) and its physics against
an independent run of the plant model with the same inputs.
"""

from __future__ import annotations

import dataclasses
import itertools
import threading

import can
import pytest

from hydrarc.canbus import BusConfig, open_bus
from hydrarc.profiles.native.enums import NodeState
from hydrarc.dbc.enums import ValveFaultBit, ValveState
from hydrarc.profiles.native import load_contract
from hydrarc.dbc.checker import ACCEPTED, FrameChecker
from hydrarc.emulator.config import EmulatorConfig, TimingConfig
from hydrarc.profiles.native.node import receive_filters, EmulatorNode
from hydrarc.emulator.plant import TwoChamberPlant
from hydrarc.emulator.scenario import ForceProfile, ScenarioConfig
from hydrarc.emulator.sensors import PressureSensorParams, SensorFault, SensorsConfig, SpoolSensorParams
from hydrarc.profiles.native.valve_driver import ValveDriverConfig

CONTRACT = load_contract()
QUIET_SENSORS = SensorsConfig(pressure=PressureSensorParams(noise_pa=0.0), spool=SpoolSensorParams(noise_m=0.0))
_channels = itertools.count()


class FakeClock:
    def __init__(self) -> None:
        self.now_ns = 1_000_000_000

    def __call__(self) -> int:
        return self.now_ns


class Rig:
    """The emulator node and a daemon-side bus on a private virtual channel; single-threaded:
    :meth:`pump` hands the node what the daemon sent."""

    def __init__(self, **cfg_changes) -> None:
        channel = f"hydrarc-test-emu-{next(_channels)}"
        bus_cfg = BusConfig(interface="virtual", channel=channel)
        cfg_changes.setdefault("sensors", QUIET_SENSORS)
        # the tests below written for a driver that applies each command on receipt keep that
        # mode; the on-sync tests pass valve_driver=ValveDriverConfig(apply_mode="on-sync")
        cfg_changes.setdefault("valve_driver", ValveDriverConfig(apply_mode="on-receipt"))
        self.cfg = dataclasses.replace(EmulatorConfig(bus=bus_cfg, timing=TimingConfig(mode="lockstep")), **cfg_changes)
        self.node_bus = open_bus(bus_cfg, can_filters=receive_filters(CONTRACT))
        self.daemon_bus = open_bus(bus_cfg)
        self.clock = FakeClock()
        self.node = EmulatorNode(self.cfg, self.node_bus, CONTRACT, clock_ns=self.clock)
        m = CONTRACT.message
        self.sync, self.cmd = m("SYNC"), m("VALVE_CMD")
        self.sync_counter = itertools.cycle(range(15))
        self.cmd_counter = itertools.cycle(range(15))
        # daemon-side checks of everything the emulator sends: consecutive counters, valid CRC
        self.checkers = {c.frame_id: FrameChecker(c, max_counter_jump=1) for c in
                         (m("ENCODER"), m("PRESSURE"), m("VALVE_STATUS"), m("HB_ENCODER"),
                          m("HB_PRESSURE_NODE"), m("HB_VALVE_DRIVER"))}
        self.frames: list[tuple[str, dict]] = []
        self.strict = True  # every received frame must pass the E2E check

    def close(self) -> None:
        self.node_bus.shutdown()
        self.daemon_bus.shutdown()

    def pump(self) -> None:
        while (msg := self.node_bus.recv(timeout=0)) is not None:
            self.node.handle(msg, self.clock())

    def collect(self) -> list[tuple[str, dict]]:
        """Frames the emulator sent since the last call, decoded; asserts each passes the E2E check."""
        out = []
        while (msg := self.daemon_bus.recv(timeout=0)) is not None:
            checker = self.checkers[msg.arbitration_id]
            reason = checker.check(msg.data, msg.dlc, self.clock())
            assert reason == ACCEPTED or not self.strict, (checker.codec.name, reason)
            codec = checker.codec
            out.append((codec.name, dict(zip(codec.signal_names, codec.decode(msg.data), strict=True))))
        self.frames.extend(out)
        return out

    def send_sync(self) -> list[tuple[str, dict]]:
        data = self.sync.encode([0, 0], next(self.sync_counter))
        self.daemon_bus.send(can.Message(arbitration_id=self.sync.frame_id, data=data, is_extended_id=False))
        self.clock.now_ns += 1_000_000
        self.pump()
        return self.collect()

    def command_bytes(self, enable: bool, current_a: float, failsafe: bool = False) -> bytes:
        return self.cmd.encode_mapping({"VALVE_CMD_Enable": int(enable), "VALVE_CMD_FailSafe": int(failsafe),
                                        "VALVE_CMD_Current": current_a}, next(self.cmd_counter))

    def send_cmd(self, enable: bool, current_a: float, failsafe: bool = False, data: bytes | None = None):
        data = data if data is not None else self.command_bytes(enable, current_a, failsafe)
        self.daemon_bus.send(can.Message(arbitration_id=self.cmd.frame_id, data=data, is_extended_id=False))
        self.pump()
        return self.collect()

    def cycle(self, enable: bool, current_a: float):
        frames = self.send_sync()
        return frames + self.send_cmd(enable, current_a)


def by_name(frames, name):
    return [v for n, v in frames if n == name]


@pytest.fixture
def rig():
    r = Rig()
    yield r
    r.close()


def enable(rig: Rig) -> None:
    rig.cycle(False, 0.0)
    rig.cycle(True, 0.0)
    assert rig.node.driver.state is ValveState.ENABLED


def test_sensor_frames_follow_the_plant_exactly_in_lockstep(rig):
    """Each SYNC advances the plant one period with the current commanded in the previous
    cycle; ENCODER/PRESSURE carry the plant state at that SYNC (quantised)."""
    enable(rig)
    reference = TwoChamberPlant(rig.cfg.plant)
    s = rig.node.state  # the reference starts from the node's state after enabling (at rest)
    assert s == reference.initial_state(0.0)
    current = [0.01 if k < 60 else -0.004 for k in range(100)]
    period = rig.cfg.timing.period_s
    enc_x, ref_x = [], []
    for k, i in enumerate(current):
        frames = rig.send_sync()
        if k > 0:
            s = reference.step(s, current[k - 1], 0.0, period)
        o = reference.outputs(s)
        (e,) = by_name(frames, "ENCODER")
        (p,) = by_name(frames, "PRESSURE")
        assert abs(e["ENCODER_Position"] - o.position_m) <= 0.5e-7 + 1e-12
        assert e["ENCODER_VelocityValid"] == 1
        assert abs(e["ENCODER_Velocity"] - o.velocity_mps) <= 1e-5 + 1e-12
        assert abs(p["PRESSURE_P1"] - o.p1_pa) <= 125.0 + 1e-6 and abs(p["PRESSURE_P2"] - o.p2_pa) <= 125.0 + 1e-6
        assert abs(p["PRESSURE_PS"] - rig.cfg.plant.supply_pa) <= 125.0
        enc_x.append(e["ENCODER_Position"])
        ref_x.append(o.position_m)
        rig.send_cmd(True, i)
    # physically right: positive current drives +x, P1 > P2 while accelerating
    assert enc_x[59] > 5e-3 and enc_x[59] > enc_x[30] > 0
    assert rig.node.cycles == 102


@pytest.mark.parametrize("timing", ["lockstep", "realtime"])
def test_on_sync_a_command_acts_from_the_next_sync_exactly_one_period_after_its_samples(timing):
    """apply_mode on-sync: the command sent after SYNC k drives the plant from SYNC k+1 on, in
    both timing modes (realtime: the plant runs the actual interval between SYNCs, here 1 ms of
    the fake wall clock), and the samples of SYNC k+1 are taken before it acts."""
    rig = Rig(valve_driver=ValveDriverConfig(apply_mode="on-sync"), timing=TimingConfig(mode=timing))
    try:
        rig.clock.now_ns = rig.node._started_wall_ns  # realtime: emulator time 0 at the first SYNC
        rig.cycle(False, 0.0)
        rig.cycle(True, 0.0)
        assert rig.node.driver.state is ValveState.DISABLED  # the rising edge waits for its SYNC
        reference = TwoChamberPlant(rig.cfg.plant)
        s = reference.initial_state(0.0)
        current = [0.01 if k < 40 else -0.004 for k in range(60)]
        for k, i in enumerate(current):
            frames = rig.send_sync()
            assert rig.node.driver.state is ValveState.ENABLED
            if k > 1:  # SYNC k: the period before it ran on the command sent after SYNC k-2
                s = reference.step(s, current[k - 2], 0.0, 1e-3)
            (e,) = by_name(frames, "ENCODER")
            assert abs(e["ENCODER_Position"] - reference.outputs(s).position_m) <= 0.5e-7 + 1e-9
            rig.send_cmd(True, i)
            assert rig.node.driver.coil_current_a == (current[k - 1] if k > 0 else 0.0)  # not yet i
        assert reference.outputs(s).position_m > 1e-3
    finally:
        rig.close()


def test_lockstep_frames_are_a_pure_function_of_the_frames_received():
    """Two lockstep runs with the same input frames send the same frames in the same order
    (status slots, state-change reports and heartbeats paced by SYNCs, not by the wall clock)."""
    runs = []
    for run in range(2):
        rig = Rig(valve_driver=ValveDriverConfig(apply_mode="on-sync"), sensors=SensorsConfig())
        try:
            frames = []
            for k in range(230):
                frames += rig.send_sync()
                rig.clock.now_ns += 7_000_000 * ((k + run) % 3)  # the wall clock differs between the runs
                frames += rig.send_cmd(k > 3, 0.01 * (k > 3), failsafe=k == 150)
            runs.append(frames)
        finally:
            rig.close()
    assert runs[0] == runs[1]
    names = [n for n, _ in runs[0]]
    assert names.count("HB_ENCODER") == 2 and names.count("ENCODER") == 230


def test_valve_status_every_fifth_sync_reports_state_current_and_spool(rig):
    enable(rig)
    statuses = []
    for k in range(30):
        frames = rig.cycle(True, 0.02)
        statuses += [(k, v) for v in by_name(frames, "VALVE_STATUS")]
    # SYNC counter 2..31 -> counters 0, 5, 10 occur 6 times; before them, at the first SYNC
    # after the enable, the report of the state change (DISABLED -> ENABLED)
    assert [k for k, _ in statuses] == [0, 3, 8, 13, 18, 23, 28]
    assert statuses[0][1]["VALVE_STATUS_State"] == ValveState.ENABLED
    k, last = statuses[-1]
    assert last["VALVE_STATUS_State"] == ValveState.ENABLED
    assert last["VALVE_STATUS_Current"] == pytest.approx(0.02, abs=1e-5)
    assert last["VALVE_STATUS_FaultBits"] == 0
    spool = rig.node.plant.outputs(rig.node.state).spool_m
    assert 0 < last["VALVE_STATUS_Spool"] <= 0.0324 * 0.02
    assert last["VALVE_STATUS_Spool"] == pytest.approx(spool, abs=rig.node.plant.params.valve_gain_m_per_a * 0.02 * 0.2)


def test_failsafe_on_command_timeout_in_emulator_time(rig):
    """SYNCs keep coming but VALVE_CMD stops: after the 5 ms command timeout the driver falls to
    FAILSAFE (reported at once), drives no current and the spool returns to null."""
    enable(rig)
    for _ in range(20):
        rig.cycle(True, 0.02)
    frames = []
    for _ in range(60):
        frames += rig.send_sync()
    status = by_name(frames, "VALVE_STATUS")
    failsafe = [v for v in status if v["VALVE_STATUS_State"] == ValveState.FAILSAFE]
    assert failsafe and failsafe[0]["VALVE_STATUS_FaultBits"] == ValveFaultBit.COMMAND_TIMEOUT
    assert failsafe[-1]["VALVE_STATUS_Current"] == 0.0
    assert status[0]["VALVE_STATUS_State"] == ValveState.ENABLED
    assert abs(rig.node.plant.outputs(rig.node.state).spool_m) < 1e-6  # 60 ms ~ 9 tau_v later
    # it stays in FAILSAFE when commands with Enable = 1 resume, and leaves on Enable 0 -> 1
    rig.cycle(True, 0.02)
    assert rig.node.driver.state is ValveState.FAILSAFE
    rig.cycle(False, 0.0)
    rig.cycle(True, 0.02)
    assert rig.node.driver.state is ValveState.ENABLED and rig.node.driver.coil_current_a == 0.02


@pytest.mark.parametrize("corrupt,bit", [("crc", ValveFaultBit.COMMAND_CRC), ("repeat", ValveFaultBit.COMMAND_COUNTER)])
def test_failsafe_on_bad_crc_or_counter(rig, corrupt, bit):
    enable(rig)
    rig.cycle(True, 0.02)
    rig.send_sync()
    if corrupt == "crc":
        good = bytearray(rig.command_bytes(True, 0.02))
        good[3] ^= 0x10  # one flipped bit in the current
        assert not by_name(rig.send_cmd(True, 0.02, data=bytes(good)), "VALVE_STATUS")
    else:
        data = rig.command_bytes(True, 0.02)
        rig.send_cmd(True, 0.02, data=data)
        assert not by_name(rig.send_cmd(True, 0.02, data=data), "VALVE_STATUS")  # the same frame again: stale
    assert rig.node.driver.state is ValveState.FAILSAFE  # at once ...
    frames = rig.send_sync()
    assert frames[0][0] == "VALVE_STATUS"  # ... reported first thing at the next SYNC, never in between
    (status,) = by_name(frames, "VALVE_STATUS")
    assert status["VALVE_STATUS_State"] == ValveState.FAILSAFE
    assert status["VALVE_STATUS_FaultBits"] == bit and status["VALVE_STATUS_Current"] == 0.0
    assert rig.node.cmd_checker.rejected_total == 1


def test_wall_clock_watchdog_in_lockstep_makes_a_dead_daemon_visible(rig):
    """No SYNC or command at all: lock-step emulator time stands still, but after the wall-clock
    timeout the driver goes FAILSAFE and the status is sent with every heartbeat."""
    enable(rig)
    rig.cycle(True, 0.02)
    rig.clock.now_ns += round(0.2 * 1e9)
    rig.node.idle(rig.clock())
    assert rig.node.driver.state is ValveState.ENABLED
    rig.clock.now_ns += round(0.06 * 1e9)
    rig.node.idle(rig.clock())
    frames = rig.collect()
    assert rig.node.driver.state is ValveState.FAILSAFE
    status = by_name(frames, "VALVE_STATUS")
    assert status and status[0]["VALVE_STATUS_State"] == ValveState.FAILSAFE
    assert status[0]["VALVE_STATUS_FaultBits"] == ValveFaultBit.COMMAND_TIMEOUT
    for _ in range(3):
        rig.clock.now_ns += round(0.1 * 1e9)
        rig.node.idle(rig.clock())
    frames = rig.collect()
    assert len(by_name(frames, "VALVE_STATUS")) == 3 and len(by_name(frames, "HB_VALVE_DRIVER")) == 3


def test_scenario_force_parameter_change_and_encoder_dropout():
    scenario = ScenarioConfig(
        forces=(ForceProfile(kind="constant", force_n=196.0, start_s=0.0, end_s=0.05),),
        sensor_faults=(SensorFault("encoder", "dropout", 0.02, 0.025),))
    rig = Rig(scenario=scenario)
    rig.strict = False  # the dropout shows as a counter jump
    try:
        reference = TwoChamberPlant(rig.cfg.plant)
        s = reference.initial_state()
        encoder = []
        for k in range(80):  # valve never enabled: spool at null, the force acts on the oil springs
            frames = rig.send_sync()
            if k > 0:
                s = reference.step(s, 0.0, 196.0 if (k - 1) * 1e-3 < 0.05 else 0.0, 1e-3)
            e = by_name(frames, "ENCODER")
            encoder.append(e[0]["ENCODER_Position"] if e else None)
            if e:
                assert abs(e[0]["ENCODER_Position"] - s[0]) <= 0.5e-7 + 1e-12
        # 196 N on k_h = 5.07e6 N/m: the piston rides around +39 um while the force acts
        assert max(x for x in encoder[:50] if x is not None) > 50e-6
        # dropout 20..25 ms: no frames for SYNCs at t = 20, 21, 22, 23, 24 ms; the counter jumped
        assert [k for k, x in enumerate(encoder) if x is None] == [20, 21, 22, 23, 24]
        assert rig.checkers[CONTRACT.message("ENCODER").frame_id].rejected_total == 1  # the counter jump seen
    finally:
        rig.close()


def test_parameter_change_rebuilds_the_plant():
    from hydrarc.emulator.scenario import ParameterChange

    rig = Rig(scenario=ScenarioConfig(parameter_changes=(ParameterChange(at_s=0.01, mass_kg=250.0),)))
    try:
        for _ in range(12):
            rig.send_sync()
        assert rig.node.plant.params.mass_kg == 250.0
        assert rig.node.plant.params.bulk_modulus_pa == rig.cfg.plant.bulk_modulus_pa
    finally:
        rig.close()


def test_run_loop_heartbeats_and_clean_stop():
    """The blocking loop in a thread, real wall clock: heartbeats at 100 ms with valid counters,
    SYNCs answered, STOPPING heartbeats at the end."""
    import time

    channel = f"hydrarc-test-emu-{next(_channels)}"
    bus_cfg = BusConfig(interface="virtual", channel=channel)
    cfg = EmulatorConfig(bus=bus_cfg, timing=TimingConfig(mode="lockstep"))
    node_bus = open_bus(bus_cfg, can_filters=receive_filters(CONTRACT))
    daemon_bus = open_bus(bus_cfg)
    node = EmulatorNode(cfg, node_bus, CONTRACT)
    stop = threading.Event()
    thread = threading.Thread(target=node.run, args=(stop.is_set,))
    thread.start()
    sync = CONTRACT.message("SYNC")
    try:
        names = []
        k = 0
        while k < 250:  # lockstep heartbeats come every 100 SYNCs (heartbeat_period_s / period_s)
            daemon_bus.send(can.Message(arbitration_id=sync.frame_id, data=sync.encode([0, 0], k % 15),
                                        is_extended_id=False))
            k += 1
            time.sleep(0.001)
        # let the node answer every SYNC before it is told to stop: on a loaded machine its thread
        # may lag the sends (seen: 243 of 250), which is scheduling, not the behaviour under test
        deadline = time.monotonic() + 30.0
        while node.cycles < k and time.monotonic() < deadline:
            time.sleep(0.001)
        stop.set()
        thread.join(timeout=5)
        assert not thread.is_alive()
        hb = CONTRACT.message("HB_ENCODER")
        states = []
        while (msg := daemon_bus.recv(timeout=0)) is not None:
            codec = CONTRACT.by_frame_id[msg.arbitration_id]
            names.append(codec.name)
            if msg.arbitration_id == hb.frame_id:
                states.append(codec.decode(msg.data)[codec.index("HB_ENCODER_NodeState")])
        assert names.count("HB_ENCODER") >= 4  # INIT, RUNNING at SYNC 100 and 200, STOPPING
        assert names.count("HB_PRESSURE_NODE") == names.count("HB_VALVE_DRIVER") == names.count("HB_ENCODER")
        assert states[0] == NodeState.INIT and states[-1] == NodeState.STOPPING
        assert NodeState.RUNNING in states
        assert names.count("ENCODER") == node.cycles == k
    finally:
        stop.set()
        thread.join(timeout=5)
        node_bus.shutdown()
        daemon_bus.shutdown()


def test_realtime_mode_advances_the_plant_with_the_wall_clock():
    rig = Rig(timing=TimingConfig(mode="realtime"))
    try:
        start = rig.node._started_wall_ns
        rig.clock.now_ns = start
        rig.send_cmd(False, 0.0)
        rig.send_cmd(True, 0.01)
        rig.clock.now_ns = start + 40_000_000          # 40 ms of wall time later
        frames = rig.send_sync()                        # (send_sync adds 1 ms before the node sees it)
        assert rig.node.t_ns == 41_000_000
        reference = TwoChamberPlant(rig.cfg.plant)
        s = reference.initial_state()
        for _ in range(41):
            s = reference.step(s, 0.01, 0.0, 1e-3)
        (e,) = by_name(frames, "ENCODER")
        assert e["ENCODER_Position"] == pytest.approx(s[0], abs=1e-7)
        assert e["ENCODER_Position"] > 1e-3
        # no command for 10 ms of wall time: the idle poll finds the timeout
        rig.clock.now_ns += 10_000_000
        rig.node.idle(rig.clock())
        assert rig.node.driver.state is ValveState.FAILSAFE
    finally:
        rig.close()


def test_paper_plant_variant_and_failsafe_spool_offset():
    from hydrarc.profiles.native.valve_driver import ValveDriverConfig

    rig = Rig(plant_model="paper", valve_driver=ValveDriverConfig(failsafe_spool_offset_m=-1e-4,
                                                                  apply_mode="on-receipt"))
    try:
        enable(rig)
        for _ in range(10):
            rig.cycle(True, 0.01)
        assert rig.node.plant.outputs(rig.node.state).spool_m > 2e-4
        rig.send_cmd(True, 0.01, failsafe=True)
        assert rig.node.driver.state is ValveState.FAILSAFE
        x_at_failsafe = rig.node.state[0]
        frames = []
        for _ in range(60):
            frames += rig.send_sync()
        out = rig.node.plant.outputs(rig.node.state)
        assert out.spool_m == pytest.approx(-1e-4, rel=1e-3)  # the fail-safe position, not null
        assert out.position_m < x_at_failsafe - 5e-4             # and the axis drifts towards -x
        assert out.p1_pa + out.p2_pa == pytest.approx(rig.cfg.plant.supply_pa)  # the paper's P1 + P2 = Ps
        status = by_name(frames, "VALVE_STATUS")[-1]
        assert status["VALVE_STATUS_Current"] == 0.0
        assert status["VALVE_STATUS_FaultBits"] == ValveFaultBit.FAILSAFE_REQUESTED
    finally:
        rig.close()


@pytest.mark.parametrize("delay_s", [0.0, 3e-4])
def test_lockstep_command_delay_switches_the_current_d_after_the_sync(delay_s):
    """``timing.command_delay_s = d``: the plant runs d of each period on the previous current,
    the rest on the new one; d = 0 is the plain zero-order hold (same floats as before)."""
    rig = Rig(timing=TimingConfig(mode="lockstep", command_delay_s=delay_s))
    try:
        enable(rig)
        reference = TwoChamberPlant(rig.cfg.plant)
        s = rig.node.state
        delay_ns, period_ns = round(delay_s * 1e9), round(rig.cfg.timing.period_s * 1e9)
        rest_s, delay_s = (period_ns - delay_ns) * 1e-9, delay_ns * 1e-9  # the node's integer-ns steps
        current = [0.01 if k < 20 else -0.004 for k in range(40)]
        previous = 0.0
        for k, i in enumerate(current):
            rig.send_sync()
            if k > 0:
                s = reference.step(s, current[k - 1], 0.0, rest_s)
            assert rig.node.state == s  # exactly: the same steps in the same order
            rig.send_cmd(True, i)
            if delay_s:
                s = reference.step(s, previous, 0.0, delay_s)
                assert rig.node.t_ns == rig.node.sync_t_ns + delay_ns
            else:
                assert rig.node.t_ns == rig.node.sync_t_ns
            assert rig.node.state == s
            rig.send_cmd(True, i)  # a repeated command in the same cycle moves nothing
            assert rig.node.state == s
            previous = i
        assert rig.node.t_ns == rig.node.sync_t_ns + delay_ns
    finally:
        rig.close()


def test_command_delay_must_be_shorter_than_the_period():
    from hydrarc.config import ConfigError, from_mapping

    with pytest.raises(ConfigError, match="command_delay_s"):
        from_mapping(EmulatorConfig, {"timing": {"mode": "lockstep", "command_delay_s": 0.001}})
