"""Host stalls on the simulated clock: the realtime loop rides through a stall shorter than the
loop watchdog, and a longer one is WATCHDOG SAFE with the valve in fail-safe (issue 19).

The real :class:`DaemonLoop` (realtime) with the native core, and the real
:class:`~hydrarc.profiles.native.node.EmulatorNode` (realtime), joined by
:class:`hydrarc.harness.simclock.World` with planned stalls -- the deterministic counterpart of
``benchmarks/daemon_realtime.py --stall-ms ... --stall-target daemon|emulator|both`` (SIGSTOP /
SIGCONT). A stalled daemon reads its clock late and finds its slots gone; a stalled emulator
receives what the daemon sent meanwhile together at the stall's end (each frame with its send time
as its receive time, as a socket queue with kernel timestamps). Pure functions of their inputs:
no wall clock, no scheduling. The CANopen counterparts are in tests/test_canopen_realtime.py.
"""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import pytest

from hydrarc.daemon.config import load_daemon_config
from hydrarc.daemon.loop import DaemonLoop
from hydrarc.daemon.service import Notifier
from hydrarc.dbc.enums import DaemonState, FaultCode
from hydrarc.emulator.config import load_emulator_config
from hydrarc.harness.simclock import MS, SimBus, Stall, TimingModel, World
from hydrarc.profiles.native import fixtures, load_contract
from hydrarc.profiles.native.node import EmulatorNode

REPO = Path(__file__).resolve().parent.parent
CONTRACT = load_contract()
#: the measured arrival delays and compute times of harness/simclock.py, no random stalls: the
#: planned ones are the only ones
MODEL = TimingModel(stall_rate=0.0)
#: ... and an emulator that, resumed after a stall of its own, integrates the periods it missed
#: before it answers (harness/simclock.py ``node_catch_up_ns``): 200 us a queued SYNC, the
#: measured ~60 us of plant and frame work a period on this VM, three times over for the cold
#: vCPU right after a host stall and the socket reads of the backlog
CATCH_UP = TimingModel(stall_rate=0.0, node_catch_up_ns=200_000)


def stall_plan(ms: tuple[float, ...], target: str, every_s: float = 0.4, first_s: float = 0.5,
               n: int = 6) -> list[Stall]:
    """``n`` stalls every ``every_s`` from ``first_s`` on, their lengths cycling through ``ms``."""
    return [Stall(int((first_s + i * every_s) * 1e9), int(ms[i % len(ms)] * MS), target) for i in range(n)]


class NativeRun:
    """Daemon (realtime, config/daemon.yaml) and emulated rig (config/emulator.yaml) on one clock."""

    def __init__(self, stalls: list[Stall], seed: int = 1, model: TimingModel = MODEL) -> None:
        d = load_daemon_config(REPO / "config" / "daemon.yaml")
        d = dataclasses.replace(d, loop=dataclasses.replace(d.loop, timing="realtime"),
                                supervisor=dataclasses.replace(d.supervisor, auto_enable=True))
        self.dcfg = d
        e = load_emulator_config(REPO / "config" / "emulator.yaml", interface="virtual", channel="unused",
                                 timing="realtime")
        self.ecfg = e
        m = CONTRACT.message
        self.world = world = World(model, seed, m("SYNC").frame_id, {m("SYNC").frame_id, m("VALVE_CMD").frame_id},
                                   stalls=stalls)
        world.node = self.node = EmulatorNode(e, SimBus(world, "node"), CONTRACT, clock_ns=world.node_clock)
        self.core = core = fixtures.make_core(d, CONTRACT)
        core.warm_up()
        inner = core.compute

        def compute(time):  # the core's work, then the drawn compute time
            out = inner(time)
            world.spend_compute()
            return out

        core.compute = compute  # type: ignore[method-assign]
        self.states: list[tuple[int, DaemonState, FaultCode]] = []  # (cycle, state, fault) at each change
        self.cmd_times: list[int] = []  # when the node received each VALVE_CMD [ns]
        self.cmd_failsafe: list[bool] = []  # ... and its FailSafe bit
        handle = self.node.handle
        cmd = m("VALVE_CMD")
        cmd_id, i_failsafe = cmd.frame_id, cmd.index("VALVE_CMD_FailSafe")

        def node_handle(msg, wall_ns, answer=True):
            if msg.arbitration_id == cmd_id:
                self.cmd_times.append(wall_ns)
                self.cmd_failsafe.append(cmd.decode(msg.data)[i_failsafe] == 1)
            return handle(msg, wall_ns, answer)

        self.node.handle = node_handle  # type: ignore[method-assign]
        lp = d.loop
        self.loop = DaemonLoop(core, SimBus(world, "daemon"), Notifier(None), timing="realtime",
                               sensor_timeout_s=lp.sensor_timeout_s, sample_window_s=lp.sample_window_s,
                               spin_s=lp.spin_s, watchdog_s=lp.watchdog_s, command_guard_s=lp.command_guard_s,
                               max_start_late_s=lp.max_start_late_s, clock_ns=world.daemon_clock,
                               on_cycle=self._observe)

    def _observe(self, core) -> None:
        sup = core.supervisor
        if not self.states or self.states[-1][1] != sup.state or self.states[-1][2] != sup.fault:
            self.states.append((core.cycle_index, sup.state, sup.fault))

    @property
    def safe_faults(self) -> list[str]:
        return [f.name for _, s, f in self.states if s == DaemonState.SAFE]


def test_without_stalls_the_run_is_the_reference():
    r = NativeRun([])
    r.loop.run(3000)
    s = r.core.summary()
    assert s["state"] == "TRACKING" and r.safe_faults == [] and r.loop.timing.watchdog_misses == 0


@pytest.mark.parametrize("target", ["daemon", "both", "emulator"])
def test_stalls_below_the_watchdog_never_reach_safe(target):
    """3, 6 and 9 ms stalls (the watchdog and the valve's command timeout are 10 ms), twice
    each: never SAFE, TRACKING at the end, tracking error within 1.5x the run without stalls.
    A daemon stall drops its slots (counted, no sensor aged for a SYNC never sent); an
    emulator stall leaves SYNCs unanswered, then only the newest of those queued is answered."""
    ref = NativeRun([])
    ref.loop.run(3500)
    ref_error = ref.core.summary()["max_abs_error_m"]
    plan = stall_plan((3.0, 6.0, 9.0), target)
    r = NativeRun(plan)
    result = r.loop.run(3500)
    s = r.core.summary()
    assert result.reason == "duration"
    assert r.safe_faults == [] and s["state"] == "TRACKING" and s["fault"] == "NONE", (r.states, s)
    assert r.loop.timing.watchdog_misses == 0
    assert s["max_abs_error_m"] <= 1.5 * ref_error, (s["max_abs_error_m"], ref_error)
    skipped = r.loop.timing.skipped_cycles
    if target in ("daemon", "both"):
        assert len(r.world.daemon_stalls_taken) == len(plan)
        # every stall drops about its length in slots (3 + 6 + 9, twice, less the slot it ends
        # in), beside the one or two of a drawn compute tail now and then
        assert skipped >= 2 * (2 + 5 + 8)
    # after the gaps the filter restarted from the measured state (3 ms: 2-3 cycles without the
    # law, not always; a drawn 3 ms compute tail now and then too)
    assert r.core.planner.resyncs >= 4
    if target == "emulator":
        # the node answered only the newest SYNC of each backlog
        assert r.node.syncs_superseded >= 2 * (2 + 5 + 8)
        # at most the newest SYNC's answer of each stall, when it came too late for its window
        # (its counter tells; the older ones were never sent)
        assert s["stale_frames"] <= 2 * len(plan)
        assert s["held_cycles"] >= 2 * (3 + 6 + 9) - 6
    # no valve timeout: the valve was commanded within 10 ms all along
    assert r.node.timeout_events == []  # (FAILSAFE at the end: the shutdown's command)


def _valve_failsafe_after_last_command(r: NativeRun, start: int, end: int) -> tuple[int, int]:
    """(the daemon's last command before the stall [ns], when the valve was in fail-safe after
    it: its own command timeout or the daemon's fail-safe command, whichever came first)."""
    t0 = r.node._started_wall_ns  # noqa: SLF001 -- emulator time 0 on the shared clock
    last_cmd = max(t for t in r.cmd_times if t <= start + MS)
    first_after = next(i for i, t in enumerate(r.cmd_times) if t > last_cmd)
    failsafe_at = [r.cmd_times[first_after]] if r.cmd_failsafe[first_after] else []
    failsafe_at += [seen + t0 for seen, last in r.node.timeout_events if last + t0 == last_cmd]
    return last_cmd, min(failsafe_at)


def test_a_daemon_stall_beyond_the_watchdog_is_watchdog_safe_and_the_valve_fails_safe_in_time():
    """A 12 ms stall of the daemon alone: its next cycle is a watchdog miss -> SAFE (WATCHDOG); its
    first command after the stall is the fail-safe one (not a repeat of the driving command), and
    the valve, not commanded for longer than its command timeout (12 ms), went fail-safe by itself
    within one of its polls (1 ms) after that timeout -- during the stall."""
    plan = [Stall(int(0.8e9), 12 * MS, "daemon")]
    r = NativeRun(plan)
    r.loop.run(1500)
    assert r.safe_faults[:1] == ["WATCHDOG"], r.states
    assert r.loop.timing.watchdog_misses == 1
    start, end = r.world.daemon_stalls_taken[0]
    assert start >= plan[0].at_ns and end == plan[0].at_ns + 12 * MS
    timeout_ns = round(r.ecfg.valve_driver.command_timeout_s * 1e9)
    assert timeout_ns == 12 * MS
    assert len(r.node.timeout_events) == 1
    seen_ns, last_cmd_ns = r.node.timeout_events[0]
    t0 = r.node._started_wall_ns  # noqa: SLF001 -- emulator time 0 on the shared clock
    last_cmd_wall = last_cmd_ns + t0
    assert last_cmd_wall <= start + MS and last_cmd_wall == max(t for t in r.cmd_times if t <= end)
    assert timeout_ns < seen_ns - last_cmd_ns <= timeout_ns + MS
    first_after = r.cmd_times.index(next(t for t in r.cmd_times if t > end - MS))
    assert r.cmd_failsafe[first_after] and r.cmd_times[first_after] < end + MS  # at the stall's end


@pytest.mark.parametrize("stall_ms", [10.5, 12.0, 15.0])
def test_daemon_stalls_beyond_the_watchdog_at_any_phase_fail_the_valve_safe_within_its_timeout(stall_ms):
    """Issue 19's Done-means for ``--stall-ms 12 --stall-target daemon``, at 8 phases of the
    period (the daemon stopped at its next clock read: in the spin, the sample wait, the compute,
    before the command): every 12 or 15 ms stall a WATCHDOG SAFE (the first fault), and the valve
    in fail-safe within its command timeout (12 ms) after the daemon's last command -- by its own
    timeout, or by the daemon's fail-safe command sent at once at the stall's end. A 10.5 ms
    stall that strikes inside a cycle makes the next start less than 10 ms late: ridden through,
    and then the valve must not have timed out either (its gap < 12 ms) -- never a valve timeout
    without a WATCHDOG SAFE."""
    t0 = _origin()
    timeout_ns = 12 * MS
    for i in range(8):
        at = t0 + 700 * MS + (i * MS) // 8
        r = NativeRun([Stall(at, int(stall_ms * MS), "daemon", point="clock")])
        r.loop.run(760)
        if stall_ms < 11.0 and r.loop.timing.watchdog_misses == 0:
            assert r.safe_faults == [] and r.node.timeout_events == [], (i, r.states, r.node.timeout_events)
            continue
        assert r.safe_faults[:1] == ["WATCHDOG"], (i, r.states)
        start, end = r.world.daemon_stalls_taken[0]
        last_cmd, failsafe_at = _valve_failsafe_after_last_command(r, start, end)
        assert failsafe_at - last_cmd <= timeout_ns + MS, (i, failsafe_at - last_cmd)  # + one valve poll


def test_9_ms_stalls_at_every_phase_of_the_period_are_ridden_through():
    """9 ms of both processes, at ten phases of the 1 ms period (at the daemon's next bus read):
    never SAFE, no valve timeout."""
    r = NativeRun([Stall(int((0.5 + 0.2 * i) * 1e9) + i * MS // 10, 9 * MS, "both") for i in range(10)])
    r.loop.run(2700)
    assert len(r.world.daemon_stalls_taken) == 10
    assert r.safe_faults == [] and r.loop.timing.watchdog_misses == 0 and r.node.timeout_events == []
    assert r.core.summary()["state"] == "TRACKING"


def test_after_a_watchdog_safe_an_operator_reset_tracks_again():
    """12 ms daemon stall -> SAFE (WATCHDOG); 100 ms later the operator's RESET: TRACKING again and
    staying there (auto-enable), the error after the re-engagement within 1.5x of the run without
    stalls. The fail-safe left the axis 48 mm from the sine's offset: the motion restarts from
    there (re-phased, MotionPlanner), not about the offset -- which saturated the law at -0.1 A,
    grew the error to 5.8 mm and ended in SENSOR_FAULT."""
    from hydrarc.dbc.enums import OperatorCommand

    ref = NativeRun([])
    ref.loop.run(2500)
    ref_error = ref.core.summary()["max_abs_error_m"]
    r = NativeRun([Stall(int(0.8e9), 12 * MS, "daemon")])
    reset_at: list[int] = []
    errors_after: list[float] = []
    currents_after: list[float] = []

    def observe(core):
        r._observe(core)  # noqa: SLF001
        if core.in_safe and not reset_at:
            reset_at.append(core.cycle_index + 100)
        if reset_at and core.cycle_index == reset_at[0]:
            core.operator.submit(int(OperatorCommand.RESET))
        if reset_at and core.cycle_index > reset_at[0] and core.law_ran:
            errors_after.append(abs(core.error_m))
            currents_after.append(abs(core.current_a))

    r.loop.on_cycle = observe
    r.loop.run(2500)
    assert r.safe_faults == ["WATCHDOG"], r.states
    assert [s for _, s, _ in r.states[-3:]] == [DaemonState.SAFE, DaemonState.READY, DaemonState.TRACKING], r.states
    s = r.core.summary()
    assert s["state"] == "TRACKING" and s["fault"] == "NONE"
    assert len(errors_after) > 1400
    print(f"re-engaged: max |e1| {max(errors_after):.3e} m (reference {ref_error:.3e} m), "
          f"max |i| {max(currents_after):.4f} A")
    assert max(errors_after) <= 1.5 * ref_error, (max(errors_after), ref_error)
    # never saturated: the law answered a small distance, not the sine's offset 48 mm away
    assert max(currents_after) < 0.5 * r.dcfg.controller.params.current_limit_a


#: where the loop reads the SYNC's send time on the simulated clock: its deadline + 2 ticks (the
#: spin's last read, then the lateness check's read, then this one) in most cycles
SYNC_READ_OFFSET_NS = 2 * MODEL.tick_ns


def late_sync_plan(t_origin_ns: int, target: str, n: int = 16, every_ms: int = 263,
                   first_ms: int = 500) -> list[Stall]:
    """``n`` stalls of 2, 3, 4 and 5 ms at the daemon's clock read of a SYNC's send time --
    after the loop's lateness check, so that the SYNC goes out the stall's length late -- every
    ``every_ms`` cycles (a prime: the stalls fall at ever other phases of the 4-s sine)."""
    return [Stall(t_origin_ns + (first_ms + i * every_ms) * MS + SYNC_READ_OFFSET_NS, (2, 3, 4, 5)[i % 4] * MS,
                  target, point="clock") for i in range(n)]


def _origin() -> int:
    r = NativeRun([])
    r.loop.run(1)
    return r.loop._t_origin_ns  # noqa: SLF001 -- the loop's first deadline, control time 0


@pytest.mark.parametrize("target", ["both", "daemon"])
def test_a_stall_between_the_lateness_check_and_the_sync_is_ridden_through(target):
    """Issue 19's NONFINITE_OUTPUT after 2-5 ms host gaps (3 in the 600-s realtime run, 1 in the
    CANopen one: every cycle whose SYNC left more than a period after its deadline). A
    preemption after the loop's lateness check sends the SYNC late; the command's deadline was
    the nominal next one, already past, so the horizon to it was negative, the law refused it
    (NaN) and the supervisor went SAFE. The horizon is now to the first deadline after the SYNC
    (TimeBase.next_deadline_ns): 16 such stalls of 2-5 ms over the sine, never SAFE."""
    plan = late_sync_plan(_origin(), target)
    ref = NativeRun([])
    ref.loop.run(4800)
    r = NativeRun(plan)
    result = r.loop.run(4800)
    s = r.core.summary()
    assert result.reason == "duration"
    # the stalls struck where planned: at the SYNC read itself, its SYNC sent that late (a few
    # cycles read it a tick later, after a drawn compute tail: the stall struck just before)
    taken = [a for a, _ in r.world.daemon_stalls_taken]
    assert len(taken) == len(plan) and sum(a == st.at_ns for a, st in zip(taken, plan, strict=True)) >= 11, taken
    assert r.loop.timing.max_jitter_ns >= 5 * MS
    assert r.safe_faults == [] and s["state"] == "TRACKING" and s["fault"] == "NONE", (r.states, s)
    assert s["max_abs_error_m"] <= 1.5 * ref.core.summary()["max_abs_error_m"]
    assert r.node.timeout_events == []


def test_stalls_at_any_clock_read_are_ridden_through():
    """2-5 ms stalls of both processes at the daemon's next clock read, at 16 phases of the
    period (in the spin, the sample wait, the compute, before the command's send) and of the
    sine: never SAFE, no valve timeout."""
    t0 = _origin()
    plan = [Stall(t0 + (500 + i * 263) * MS + (i * 61_000) % MS, (2, 3, 4, 5)[i % 4] * MS, "both", point="clock")
            for i in range(16)]
    r = NativeRun(plan)
    r.loop.run(4800)
    s = r.core.summary()
    assert len(r.world.daemon_stalls_taken) == 16
    assert r.safe_faults == [] and s["state"] == "TRACKING", (r.states, s)
    assert r.node.timeout_events == []


def test_a_stall_of_both_right_before_a_command_is_ridden_through_up_to_the_watchdog():
    """Issue 19's VALVE_FAILSAFE of ``--stall-ms 3,6,9 --stall-target both``: a 9 ms stall that
    struck in a compute, just before its command. The valve's gap without commands is the stall
    plus the interval since the previous command (a command leaves at its SYNC + the samples'
    arrival + the compute: 0.6-1.5 ms apart here, up to 2 periods), so with a command timeout of
    10 ms -- the watchdog's -- no placement of the command in the cycle rides through every
    stall below the watchdog (8.5 ms did, 9.2 ms after a 1.47 ms interval did not). The valve's
    timeout is now the watchdog plus the longest interval (12 ms): 9.9 ms of both processes at
    the read right before 8 successive commands -- never SAFE, no valve timeout, the valve's
    longest command gap between 9.9 ms and its timeout."""
    ref = NativeRun([])
    ref.loop.run(560)
    for k in range(500, 508):
        r = NativeRun([Stall(ref.cmd_times[k], int(9.9 * MS), "both", point="clock")])
        r.loop.run(560)
        assert r.world.daemon_stalls_taken[0][0] == ref.cmd_times[k]
        gap = max(b - a for a, b in itertools.pairwise(r.cmd_times))
        assert r.safe_faults == [] and r.node.timeout_events == [], (k, r.states, r.node.timeout_events)
        assert 9.9 * MS < gap < round(r.ecfg.valve_driver.command_timeout_s * 1e9), (k, gap)


def test_the_emulated_valve_times_out_on_a_late_command_even_unpolled():
    """An independent valve's timer runs whatever happens: a command that arrives more than the
    command timeout after the last one finds the valve in fail-safe, also when the emulator was
    stopped with the daemon and polled nothing in between (before: the late command just reset
    the timer, and the emulator missed a fail-safe a real valve would have made)."""
    from hydrarc.dbc.enums import ValveState
    from hydrarc.profiles.native.valve_driver import ValveDriver, ValveDriverConfig

    d = ValveDriver(ValveDriverConfig(apply_mode="on-sync", command_timeout_s=0.012), current_max_a=0.1)
    for k in range(4):  # the rising edge: Enable 0 then Enable 1, applied at the SYNCs
        d.on_command(k >= 3, False, 0.01, k * MS + MS // 2)
        d.on_sync((k + 1) * MS)
    assert d.state is ValveState.ENABLED
    last = 3 * MS + MS // 2
    d.on_command(True, False, 0.01, last + 12 * MS)  # exactly the timeout after the last: in time
    d.on_sync(16 * MS)
    assert d.state is ValveState.ENABLED and d.timeouts == 0
    late = last + 24 * MS + 1
    d.on_command(True, False, 0.01, late)  # 12 ms + 1 ns after the last: too late
    assert d.state is ValveState.FAILSAFE and d.timeouts == 1
    assert d.timeout_last_valid_ns == last + 12 * MS and d.last_valid_ns == late


def emulator_stall_plan(every_ms: int = 250, n: int = 16, first_ms: int = 500) -> list[Stall]:
    """``n`` emulator stalls of 3 to 9 ms every ``every_ms`` (4 a second: the E2E budget's window
    holds four of them), each at another phase of the period (n phases 1/n ms apart)."""
    return [Stall((first_ms + i * every_ms) * MS + (i * MS) // n, (3, 4, 5, 6, 7, 8, 9, 9)[i % 8] * MS, "emulator")
            for i in range(n)]


def test_emulator_stalls_with_the_nodes_catch_up_are_ridden_through_without_e2e_errors():
    """Issue 19's host-emulator SAFE episodes of the 600-s realtime run (9 of 9: ENCODER_TIMEOUT
    x7, PRESSURE_TIMEOUT, E2E_BUDGET, some while the emulator's CPU was only 3-8 ms late). From
    the per-cycle records: the emulator stopped just after a SYNC for ~8 ms; the daemon saw 10
    cycles without ENCODER and PRESSURE, then its first answers after the silence (a) came a
    period or more late -- the resumed node integrates every period it missed before it can
    sample at the newest SYNC, so that answer misses its window and what came meanwhile is its
    next backlog -- and (b) the first one in a window was rejected as COUNTER_JUMP: the sensors'
    alive counter is the SYNC's and had jumped by the unanswered SYNCs. 11 cycles without a
    sample > sensor_timeout_cycles (10): SAFE; and every such stall cost 2 E2E errors, so a few
    within a second exhausted the budget (10 in 1000 cycles): E2E_BUDGET. Now the first answer
    after a silence is a resync (its counter is that of a SYNC the daemon sent since), and the
    sensor timeout is the watchdog's 10 cycles plus the late first answer and its catch-up (12).
    16 stalls of 3-9 ms, 4 a second, at 16 phases of the period, the node 200 us a queued SYNC
    behind: never SAFE, no COUNTER_JUMP, no E2E error, one resync per sensor and stall."""
    plan = emulator_stall_plan()
    r = NativeRun(plan, model=CATCH_UP)
    result = r.loop.run(4800)
    s = r.core.summary()
    assert result.reason == "duration"
    assert r.world.node_busy_ns >= 16 * 3 * 200_000  # the node did catch up after every stall
    assert r.safe_faults == [] and s["state"] == "TRACKING" and s["fault"] == "NONE", (r.states, s)
    assert s["rejected"] == {}, s
    assert s["resynced_frames"] == {"ENCODER": 16, "PRESSURE": 16}, s
    # what E2E still counts: a frame lost in a gap within max_counter_jump -- here the node's
    # second backlog (the SYNCs that came during its catch-up), of which only the newest is
    # answered: at most one a sensor and stall, against 2 COUNTER_JUMPs each before
    lost = s["lost_frames"]
    assert r.core.intake.e2e_errors == sum(lost.values()) <= 16, lost
    # the late first answers were counted (stale or late), not used
    assert s["stale_frames"] + s["late_frames"] > 16
    assert r.node.timeout_events == []


def test_a_dead_sensor_node_still_times_out_after_the_sensor_timeout():
    """The other side: an emulator that stops for good (here 60 ms, far beyond the watchdog) is
    ENCODER_TIMEOUT (or PRESSURE_TIMEOUT) SAFE once sensor_timeout_cycles + 1 cycles went without
    a sample -- the resync does not hide a silence, the timeout judges it."""
    at = 600 * MS
    r = NativeRun([Stall(at, 60 * MS, "emulator")], model=CATCH_UP)
    ages: list[tuple[int, int, int]] = []

    def observe(core):
        r._observe(core)  # noqa: SLF001
        ages.append((core.cycle_index, core.inputs.encoder_age_cycles, core.inputs.pressure_age_cycles))

    r.loop.on_cycle = observe
    r.loop.run(900)
    timeout = r.dcfg.supervisor.sensor_timeout_cycles
    assert timeout == 12
    faults = r.safe_faults
    assert faults and faults[0] in ("ENCODER_TIMEOUT", "PRESSURE_TIMEOUT"), r.states
    safe_cycle = next(c for c, st, _ in r.states if st == DaemonState.SAFE)
    age = {c: max(a, b) for c, a, b in ages}
    assert age[safe_cycle] == timeout + 1 and age[safe_cycle - 1] == timeout
    # SAFE well inside the stall: 12-13 ms after the last sample, not after the node came back
    assert r.world.now_ns >= at + 60 * MS and safe_cycle * MS < at - r.loop._t_origin_ns + 15 * MS + MS  # noqa: SLF001


def test_a_true_counter_jump_of_a_sensor_is_still_an_e2e_error_and_latches_the_budget():
    """A sensor node that answers on time but with its alive counter ahead of the SYNC it answers
    (a broken counter, a frame from elsewhere), once every 10 cycles: not a resync -- each is a
    COUNTER_JUMP, an E2E error, and no sample of that cycle (the next, correct answer re-syncs);
    the 11th within the budget's window (10 in 1000 cycles) is SAFE (E2E_BUDGET), latched."""
    from hydrarc.dbc.e2e import next_counter

    r = NativeRun([], model=CATCH_UP)
    enc = CONTRACT.message("ENCODER")
    sent = r.node._send  # noqa: SLF001
    jumped: list[int] = []

    def send(msg):
        if msg.arbitration_id == enc.frame_id and 300 <= r.node.cycles < 420 and r.node.cycles % 10 == 0:
            values = list(enc.decode(msg.data))
            counter = values[enc.index("ENCODER_Counter")]
            for _ in range(3):
                counter = next_counter(counter)
            msg = type(msg)(arbitration_id=msg.arbitration_id, is_extended_id=False, dlc=msg.dlc,
                            data=enc.encode(values, counter))  # re-encoded: a valid CRC
            jumped.append(r.node.cycles)
        sent(msg)

    r.node._send = send  # type: ignore[method-assign]  # noqa: SLF001
    r.loop.run(700)
    s = r.core.summary()
    assert len(jumped) == 12
    assert s["rejected"]["ENCODER"]["COUNTER_JUMP"] == 12, s["rejected"]
    assert r.safe_faults[:1] == ["E2E_BUDGET"], r.states
    assert s["state"] == "SAFE" and s["fault"] == "E2E_BUDGET"
