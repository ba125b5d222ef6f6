"""The realtime loop over the CANopen profile, on a simulated clock (pure function of a seed).

The real :class:`DaemonLoop` in ``realtime`` timing with a :class:`CanopenCycle`, and the real
:class:`CanopenEmulatorNode` in ``realtime`` mode (plant to each SYNC's receive time, the valve's
heartbeat consumer on the clock, heartbeats every 0x1017), joined by
:class:`hydrarc.harness.simclock.World`: a discrete-event bus with drawn arrival delays, compute
times and stalls. No wall clock, no scheduling: what is asserted is what the loop does with a
given timing, not how fast this machine is. The devices are set up as the start-up leaves them
(its SDOs and NMT start are tested in tests/test_canopen_startup.py and on vcan0).
"""

from __future__ import annotations

import dataclasses
import itertools

import can
import pytest

from hydrarc.canbus import BusConfig
from hydrarc.profiles.canopen.config import CanopenDevicesConfig
from hydrarc.daemon.cycle import ControlCycle
from hydrarc.profiles.canopen.edge import CanopenEdge
from hydrarc.daemon.config import load_daemon_config
from hydrarc.daemon.loop import DaemonLoop
from hydrarc.daemon.service import Notifier
from hydrarc.profiles.canopen.enums import Cia408State
from hydrarc.profiles.canopen import fixtures
from hydrarc.profiles.canopen import load_contract as load_canopen_contract
from hydrarc.profiles.canopen.node import CanopenEmulatorNode
from hydrarc.profiles.canopen.cia408 import EMCY_HEARTBEAT
from hydrarc.emulator.config import load_emulator_config
from hydrarc.harness.simclock import MS, SimBus, Stall, TimingModel, World

canopen = pytest.importorskip("canopen")

CONTRACT = load_canopen_contract()
IDEAL = TimingModel(arrival_scale=0.0, compute=False, stall_rate=0.0)
_channels = itertools.count()


class Run:
    """Daemon and emulated CANopen rig on one simulated clock."""

    def __init__(self, model: TimingModel, seed: int, *, trajectory: str = "sine", stalls=(),
                 rx_offset_ns=None) -> None:
        m = CONTRACT.message
        dcfg = load_daemon_config("config/daemon-canopen.yaml")
        dcfg = dataclasses.replace(
            dcfg, loop=dataclasses.replace(dcfg.loop, timing="realtime"),
            supervisor=dataclasses.replace(dcfg.supervisor, auto_enable=True),
            trajectory=dataclasses.replace(dcfg.trajectory, name=trajectory),
            bus=BusConfig(interface="virtual", channel="unused"))
        ecfg = load_emulator_config("config/emulator-canopen.yaml", interface="virtual", channel="unused",
                                    timing="realtime")
        self.devices: CanopenDevicesConfig = dcfg.devices.canopen
        self.world = world = World(model, seed, m("SYNC").frame_id,
                                   {m("SYNC").frame_id, m("VALVE_RPDO1").frame_id, m("HB_HYDRARCD").frame_id},
                                   stalls=stalls)
        # the slaves' SDO/NMT side on a channel of its own: set as the start-up leaves them
        self.net = canopen.Network()
        self.net.connect(interface="virtual", channel=f"test-canopen-rt-{next(_channels)}",
                         receive_own_messages=False)
        node = CanopenEmulatorNode(ecfg, SimBus(world, "node"), self.net, CONTRACT,
                                   ecfg.devices.canopen.devices_config(), clock_ns=world.node_clock)
        d = self.devices
        fixtures.as_started(node, d)
        world.node = self.node = node
        self.core = core = ControlCycle(dcfg, CanopenEdge(dcfg, CONTRACT, d))
        core.warm_up()
        inner = core.compute

        def compute(time):  # the core's work, then the drawn compute time
            out = inner(time)
            world.spend_compute()
            return out

        core.compute = compute  # type: ignore[method-assign]
        lp = dcfg.loop
        self.loop = DaemonLoop(core, SimBus(world, "daemon"), Notifier(None), timing="realtime",
                               sensor_timeout_s=lp.sensor_timeout_s, sample_window_s=lp.sample_window_s,
                               spin_s=lp.spin_s, watchdog_s=lp.watchdog_s, command_guard_s=lp.command_guard_s,
                               max_start_late_s=lp.max_start_late_s, clock_ns=world.daemon_clock,
                               rx_timestamp_offset_ns=rx_offset_ns)

    def close(self) -> None:
        self.node.stop()
        self.net.disconnect()


@pytest.fixture()
def run_factory():
    runs: list[Run] = []

    def make(*args, **kwargs) -> Run:
        r = Run(*args, **kwargs)
        runs.append(r)
        return r

    yield make
    for r in runs:
        r.close()


def test_ideal_timing_tracks_as_the_lockstep_run(run_factory):
    """No delays: every slot a SYNC, every answer in its window, the paper's sine tracked as in
    lockstep (tests/test_canopen_inprocess.py; the same law, plant and one-period delay)."""
    r = run_factory(IDEAL, 0)
    result = r.loop.run(1500)
    s = r.core.summary()
    assert result.reason == "duration" and result.cycles == 1500
    assert s["state"] == "TRACKING" and s["fault"] == "NONE" and s["device_faults"] == {}
    assert s["rejected"] == {} and s["late_frames"] == 0 and s["held_cycles"] == 0
    assert r.loop.timing.skipped_cycles == 0 and r.core.withheld_commands == 0
    assert s["max_abs_error_m"] < 6e-5                     # lockstep, the rig's set: 4.9e-5 m (r1k: 3.25e-5 m)
    # the rig ran on the clock: 1500 SYNCs, a period apart, the shutdown's SYNC one more
    assert r.node.rig.cycles == 1501
    assert abs(r.node.rig.t_ns - 1500 * MS) < MS
    assert r.node.rig.valve_state == Cia408State.DISABLED  # the shutdown's RPDO took effect
    # heartbeats on the clock both ways: the valve never missed the daemon's
    assert r.node.rig.valve.fault_code == 0


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_drawn_delays_compute_times_and_stalls_keep_tracking(run_factory, seed):
    """The delays of this machine's realtime measurements (harness/simclock.py), stalls of 1-3 ms
    at 1e-3 per cycle: skipped slots, late samples and withheld commands happen, and the loop
    keeps tracking: no device fault (the heartbeat times are 100 ms and more), error within 2x
    the ideal run's."""
    ideal = run_factory(IDEAL, 0)
    ideal.loop.run(2000)
    r = run_factory(TimingModel(stall_rate=1e-2), seed)      # ten times the measured stall rate
    result = r.loop.run(2000)
    s = r.core.summary()
    assert result.reason == "duration"
    assert s["state"] == "TRACKING" and s["fault"] == "NONE" and s["device_faults"] == {}, s
    assert r.world.stalls > 0 and r.loop.timing.skipped_cycles > 0     # the model did bite
    assert s["rejected"] == {}
    assert s["max_abs_error_m"] <= 2.0 * ideal.core.summary()["max_abs_error_m"]
    # the skipped slots were plant time too: the rig's clock is the loop's
    assert abs(r.node.rig.t_ns - (result.cycles + r.loop.timing.skipped_cycles) * MS) < 3 * MS


def test_a_daemon_that_stops_dead_the_valves_heartbeat_consumer_trips_on_the_clock(run_factory):
    """The loop ends without its shutdown frames (killed): no SYNC, no RPDO, no heartbeat. The
    valve's consumer (250 ms) trips on the realtime clock: EMCY 0x8130, FAULT_DISABLED, null
    spool; the devices keep their heartbeats every 100 ms."""
    r = run_factory(IDEAL, 0)
    r.loop._shutdown = lambda reason: None  # noqa: SLF001 -- the kill: nothing more is sent
    r.loop.run(500)
    rig = r.node.rig
    assert rig.valve_state == Cia408State.ACTIVE
    last_hb_ns = rig.valve.last_heartbeat_ns
    assert last_hb_ns is not None
    sent: list[tuple[int, int]] = []
    send = r.node._send  # noqa: SLF001

    def record(frame_id, payload):
        sent.append((r.world.now_ns, frame_id))
        send(frame_id, payload)

    r.node._send = record  # noqa: SLF001
    t_start = r.world.now_ns
    for _ in range(400):                                       # 400 ms of silence, the node idling
        r.world.elapse(MS)
    emcy_id = CONTRACT.message("EMCY_VALVE").frame_id
    emcy_t = [t for t, fid in sent if fid == emcy_id]
    assert len(emcy_t) == 1 and rig.valve.fault_code == EMCY_HEARTBEAT
    t0 = r.node._t0_wall_ns  # noqa: SLF001
    # within a millisecond (the node's idle step) after the consumer time since the last heartbeat
    consumer_ns = r.devices.valve_heartbeat_consumer_ms * MS
    assert last_hb_ns + consumer_ns < emcy_t[0] - t0 <= last_hb_ns + consumer_ns + 2 * MS
    assert rig.valve_state == Cia408State.FAULT_DISABLED and rig.plant_input_a == 0.0
    hb_id = CONTRACT.message("HB_VALVE").frame_id
    hb_t = [t for t, fid in sent if fid == hb_id]
    assert len(hb_t) == 4 and all(99 * MS <= b - a <= 101 * MS for a, b in itertools.pairwise(hb_t))
    assert t_start <= hb_t[0]


@pytest.mark.parametrize("target", ["daemon", "both", "emulator"])
def test_stalls_below_the_watchdog_never_reach_safe(run_factory, target):
    """3, 6 and 9 ms stalls (watchdog 10 ms), twice each, over the CANopen profile: never SAFE,
    no device fault; an emulator stall leaves SYNCs unanswered, then only the newest queued one
    gets its TPDOs (no stale sample reaches the daemon). As tests/test_stall_ride_through.py."""
    ref = run_factory(TimingModel(stall_rate=0.0), 1)
    ref.loop.run(3000)
    plan = [Stall(int((0.5 + 0.4 * i) * 1e9), int((3.0, 6.0, 9.0)[i % 3] * MS), target) for i in range(6)]
    r = run_factory(TimingModel(stall_rate=0.0), 1, stalls=plan)
    states = []
    r.loop.on_cycle = lambda core: states.append(core.supervisor.state)
    result = r.loop.run(3000)
    s = r.core.summary()
    assert result.reason == "duration" and s["state"] == "TRACKING" and s["fault"] == "NONE", s
    assert all(st != st.SAFE for st in states) and s["device_faults"] == {}
    assert r.loop.timing.watchdog_misses == 0
    assert s["max_abs_error_m"] <= 1.5 * ref.core.summary()["max_abs_error_m"]
    if target == "emulator":
        assert r.node.syncs_superseded >= 2 * (2 + 5 + 8) and s["stale_frames"] == 0
    else:
        assert len(r.world.daemon_stalls_taken) == 6 and r.loop.timing.skipped_cycles >= 2 * (2 + 5 + 8)


def test_a_daemon_stall_beyond_the_watchdog_is_watchdog_safe(run_factory):
    r = run_factory(TimingModel(stall_rate=0.0), 1, stalls=[Stall(int(0.8e9), 12 * MS, "daemon")])
    faults = []
    r.loop.on_cycle = lambda core: faults.append(core.supervisor.fault) if core.in_safe else None
    r.loop.run(1200)
    assert faults and faults[0].name == "WATCHDOG" and r.loop.timing.watchdog_misses == 1


def _stretched_run(run_factory, sync_window_ns: int):
    m = CONTRACT.message
    model = TimingModel(arrival_scale=1.5, sync_window_ns=sync_window_ns)
    r = run_factory(model, 1)
    r.world.sync_pdo_ids = frozenset({m("ENCODER_TPDO1").frame_id, m("PRESSURE_TPDO1").frame_id,
                                      m("VALVE_TPDO1").frame_id})
    r.loop.run(max_cycles=3000)
    return r, r.core.summary()


def test_stale_tpdos_past_the_next_sync_are_kept_out_by_the_devices_synchronous_window(run_factory):
    """Issue 22. Arrivals stretched x1.5 (up to 1.35 ms, past the next SYNC): without a synchronous
    window a TPDO of SYNC k lands alone in window k+1 and is taken as its sample -- the loop
    degrades (max |e1| ~2.5 mm with r1k's law; 140 um with the rig's set and issue 19's filter
    restart; before over-range was a status, the pressure transducer's range EMCY ended it in
    SAFE). With 0x1007 = 800 us the devices discard what they could not send in time: those
    cycles hold, and the loop tracks as with ideal timing (49 um, the rig's 48.7 um on the
    nominal sine)."""
    _, without = _stretched_run(run_factory, 0)
    r, with_window = _stretched_run(run_factory, 800_000)
    assert r.world.window_discarded > 0
    assert with_window["state"] == "TRACKING" and with_window["max_abs_error_m"] < 60e-6
    assert without["max_abs_error_m"] > 2 * with_window["max_abs_error_m"]
    assert with_window["duplicate_samples"] == 0 < without["duplicate_samples"]


def test_a_stall_between_the_lateness_check_and_the_sync_is_ridden_through(run_factory):
    """Issue 19's NONFINITE_OUTPUT after a 3.3 ms host gap in the 120-s CANopen realtime run: a
    preemption after the loop's lateness check sends the SYNC late, the horizon to the nominal
    next deadline (already past) was negative and the law's output NaN. Now the first deadline
    after the SYNC (TimeBase.next_deadline_ns): 12 such stalls of 2-5 ms of both processes over
    the sine, never SAFE, no device fault. As tests/test_stall_ride_through.py."""
    probe = run_factory(TimingModel(stall_rate=0.0), 1)
    probe.loop.run(1)
    t0 = probe.loop._t_origin_ns  # noqa: SLF001 -- the loop's first deadline
    plan = [Stall(t0 + (500 + i * 263) * MS + 2 * probe.world.model.tick_ns, (2, 3, 4, 5)[i % 4] * MS, "both",
                  point="clock") for i in range(12)]
    ref = run_factory(TimingModel(stall_rate=0.0), 1)
    ref.loop.run(3800)
    r = run_factory(TimingModel(stall_rate=0.0), 1, stalls=plan)
    states = []
    r.loop.on_cycle = lambda core: states.append(core.supervisor.state)
    result = r.loop.run(3800)
    s = r.core.summary()
    taken = [a for a, _ in r.world.daemon_stalls_taken]
    assert len(taken) == len(plan) and sum(a == st.at_ns for a, st in zip(taken, plan, strict=True)) >= 9, taken
    assert r.loop.timing.max_jitter_ns >= 5 * MS
    assert result.reason == "duration" and s["state"] == "TRACKING" and s["fault"] == "NONE", s
    assert all(st != st.SAFE for st in states) and s["device_faults"] == {}
    assert s["max_abs_error_m"] <= 1.5 * ref.core.summary()["max_abs_error_m"]


def test_a_tpdo_past_the_synchronous_window_is_not_sent(run_factory):
    """CiA 301 0x1007 on the emulated devices: a node preempted between its read of a SYNC and
    its TPDOs' send (the stale samples of the 120-s CANopen realtime run, 44 and 96 um: a TPDO
    carries no counter, so one sent a period late is taken for the next SYNC's sample) sends
    none later than ``sync_window_us`` after the SYNC's receive time; within it, all of them."""
    r = run_factory(IDEAL, 0)
    r.loop.run(300)
    node, world = r.node, r.world
    window_ns = r.devices.sync_window_us * 1000
    sent: list[int] = []
    send = node._send  # noqa: SLF001

    def record(frame_id, payload):
        sent.append(frame_id)
        send(frame_id, payload)

    node._send = record  # noqa: SLF001
    sync = can.Message(arbitration_id=CONTRACT.message("SYNC").frame_id, is_extended_id=False, dlc=1, data=[7])
    tpdo_ids = {CONTRACT.message(n).frame_id for n in ("ENCODER_TPDO1", "PRESSURE_TPDO1")}
    for delay_ns, expect in ((window_ns // 2, True), (window_ns + 100_000, False)):
        sent.clear()
        late = node.tpdos_window_passed
        t_rx = world.now_ns
        reads = itertools.count()
        # read on time (its first clock read, the check of a starved read), then preempted
        # ``delay_ns`` after the SYNC's receive before its TPDOs go out
        node._clock_ns = lambda d=delay_ns, t=t_rx, n=reads: t + (100_000 if next(n) == 0 else d)  # noqa: SLF001
        node.handle(sync, t_rx)
        assert (tpdo_ids <= set(sent)) is expect, (delay_ns, sent)
        assert (node.tpdos_window_passed > late) is not expect
        world.elapse(MS)


class _CaptureBus(can.BusABC):
    """The node's bus in a unit test: what it sends, by frame ID."""

    def __init__(self) -> None:  # noqa: D107 (no super().__init__: no config merging)
        self.sent: list[int] = []
        self._filters = None
        self._periodic_tasks = []
        self.channel_info = "capture"

    def send(self, msg, timeout=None) -> None:  # noqa: ARG002
        self.sent.append(msg.arbitration_id)

    def _recv_internal(self, timeout):  # pragma: no cover
        return None, False


@pytest.mark.parametrize("window_us, sent", [(800, False), (1000, True)])
def test_a_device_sends_no_synchronous_tpdo_for_a_sync_served_after_its_0x1007(window_us, sent):
    """CiA 301: a synchronous PDO is sent within the synchronous window after its SYNC or not at
    all. The start-up writes devices.sync_window_us to 0x1007; a SYNC the node serves 0.9 ms after
    it arrived (its process starved) gets no TPDOs with a 0.8 ms window, and its TPDOs with a 1 ms
    one (before: a fixed 3/4-period guard of the node's, whatever the devices were told)."""
    m = CONTRACT.message
    ecfg = load_emulator_config("config/emulator-canopen.yaml", interface="virtual", channel="unused",
                                timing="realtime")
    devices = dataclasses.replace(load_daemon_config("config/daemon-canopen.yaml").devices.canopen,
                                  sync_window_us=window_us)
    net = canopen.Network()
    net.connect(interface="virtual", channel=f"test-canopen-rt-{next(_channels)}", receive_own_messages=False)
    clock = [0]
    bus = _CaptureBus()
    node = CanopenEmulatorNode(ecfg, bus, net, CONTRACT, ecfg.devices.canopen.devices_config(),
                               clock_ns=lambda: clock[0])
    try:
        fixtures.as_started(node, devices)
        sync_id, tpdos = m("SYNC").frame_id, {m("ENCODER_TPDO1").frame_id, m("PRESSURE_TPDO1").frame_id}
        for k in range(1, 4):  # served at once: answered
            clock[0] = k * MS
            node.handle(can.Message(arbitration_id=sync_id, data=[k], dlc=1, is_extended_id=False), k * MS)
        assert tpdos <= set(bus.sent) and node.tpdos_window_passed == 0
        bus.sent.clear()
        clock[0] = 4 * MS + 900_000  # SYNC 4 served 0.9 ms after it arrived
        node.handle(can.Message(arbitration_id=sync_id, data=[4], dlc=1, is_extended_id=False), 4 * MS)
        assert (tpdos <= set(bus.sent)) == sent
        assert node.tpdos_window_passed == (0 if sent else 2)
    finally:
        node.stop()
        net.disconnect()


def test_the_loop_times_frames_by_the_bus_receive_timestamp_so_a_stale_tpdo_is_caught():
    """Issue 22: the CANopen edge's "received before its SYNC" check compared the time the loop
    *read* a frame with the SYNC's, so it never fired: a TPDO that arrived before this cycle's
    SYNC but was read after it (the loop stalled, busy) was this cycle's sample. With the bus's
    receive timestamps (here the simulated clock's, as SocketCAN's kernel timestamp) it is
    stale. Arrivals stretched x1.3 with 1 % stalls (seeds 1, 2): 5-6 stale TPDOs in 3 s."""
    stale = {}
    for timestamps in (False, True):
        # the simulated bus stamps a frame's arrival on the simulated clock: the loop's
        r = Run(TimingModel(arrival_scale=1.3, stall_rate=1e-2), 1, rx_offset_ns=(lambda: 0) if timestamps else None)
        try:
            r.loop.run(max_cycles=3000)
            assert r.core.summary()["state"] == "TRACKING"
            stale[timestamps] = r.core.window.stale_frames
            assert (r.loop.rx_timestamps_used > 0) == timestamps and r.loop.rx_timestamps_ignored == 0
        finally:
            r.close()
    assert stale[False] == 0 < stale[True]


def test_a_bus_timestamp_off_the_loops_clock_is_not_used():
    """A hardware interface's own time base (or a wall-clock step) must not make every frame
    stale: a timestamp more than 100 ms old or in the future is ignored (the read time used)."""
    r = Run(IDEAL, 1, rx_offset_ns=lambda: 10**12)  # timestamps 1000 s behind the loop's clock
    try:
        r.loop.run(max_cycles=300)
        assert r.core.summary()["state"] == "TRACKING" and r.core.window.stale_frames == 0
        assert r.loop.rx_timestamps_used == 0 < r.loop.rx_timestamps_ignored
    finally:
        r.close()


def test_emulator_stalls_with_the_nodes_catch_up_are_ridden_through(run_factory):
    """The CANopen side of issue 19's host-emulator episodes (tests/test_stall_ride_through.py):
    a resumed node integrates the periods it missed before it samples at the newest SYNC
    (harness/simclock.py ``node_catch_up_ns``, 200 us a queued SYNC), so its first TPDOs after a
    stall come late -- here the devices' synchronous window (0x1007) keeps them off the bus, and
    a TPDO carries no counter to re-synchronise on: only the sensor timeout applies, sized for
    the watchdog plus that late first answer (12 cycles). 8 emulator stalls of 3-9 ms, 4 a second,
    at 8 phases of the period: never SAFE, no device fault, no stale sample used."""
    plan = [Stall((500 + 250 * i) * MS + (i * MS) // 8, (3, 5, 7, 9)[i % 4] * MS, "emulator") for i in range(8)]
    r = run_factory(TimingModel(stall_rate=0.0, node_catch_up_ns=200_000), 1, stalls=plan)
    states = []
    r.loop.on_cycle = lambda core: states.append(core.supervisor.state)
    result = r.loop.run(2700)
    s = r.core.summary()
    assert r.world.node_busy_ns >= 8 * 3 * 200_000
    assert result.reason == "duration" and s["state"] == "TRACKING" and s["fault"] == "NONE", s
    assert all(st != st.SAFE for st in states) and s["device_faults"] == {}
    assert r.node.syncs_superseded >= 2 * (2 + 4 + 6 + 8)
