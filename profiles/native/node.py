"""The emulator's bus shell: the rig's encoder, pressure node and valve driver on one CAN bus.

Receives SYNC and VALVE_CMD (kernel-side receive filters where the interface supports them) and
answers each valid SYNC with frames sampled at the SYNC: VALVE_STATUS first when it is due --
every 5th SYNC (SYNC counter 0, 5, 10) and the first SYNC after a valve-driver state change
(never at another time: what the daemon counts cannot depend on scheduling) -- then ENCODER and
PRESSURE. Heartbeats (HB_ENCODER, HB_PRESSURE_NODE, HB_VALVE_DRIVER) every
``heartbeat_period_s``: of wall time in realtime, of SYNCs in lockstep. Every frame carries its
alive counter and CRC (the contract codecs fill them in).

The valve driver's ``apply_mode`` (:mod:`.valve_driver`): ``on-sync`` -- a VALVE_CMD received
after SYNC k takes effect at SYNC k+1, after the plant has run the period on the previous
command and the samples are taken; ``on-receipt`` -- it takes effect when it arrives.

Timing modes (``timing.mode``):

* ``realtime``: emulator time is wall time since start; the plant is advanced to the wall clock
  (in chunks of at most ``realtime_max_step_s``) on every received frame and every idle wake-up.
* ``lockstep``: the plant advances exactly one ``period_s`` per valid SYNC (the first SYNC is
  t = 0), so a run is deterministic and independent of CPU speed: the frames it sends are a
  pure function of the frames it receives. On-receipt with ``timing.command_delay_s = d > 0``
  the first VALVE_CMD after a SYNC first advances the plant by ``d`` under the old current,
  then takes effect; the next SYNC completes the period (``d = 0``: the command acts at the
  sample instant, the paper's ideal loop). The valve driver's command timeout runs on emulator
  time; in addition, when no SYNC or VALVE_CMD arrives for ``lockstep_wall_timeout_s`` of wall
  time the driver goes fail-safe (COMMAND_TIMEOUT) and, as long as the bus stays silent,
  heartbeats and VALVE_STATUS are sent every ``heartbeat_period_s`` of wall time: a killed
  daemon is visible in a candump log.

All physics, sensors, the valve driver and the scenario are the pure modules of this package;
this module only moves frames and time.
"""

from __future__ import annotations

import gc
import sys
import time
from collections.abc import Callable

import can
import numpy as np

from hydrarc.canbus import BusOpenError, open_bus
from hydrarc.dbc.contract import Contract
from hydrarc.profiles.native.enums import NodeState
from hydrarc.dbc.enums import ValveState
from hydrarc.dbc.checker import ACCEPTED, FrameChecker

from hydrarc.emulator.config import EmulatorConfig
from hydrarc.emulator.plant import make_plant
from hydrarc.emulator.scenario import Scenario
from hydrarc.emulator.sensors import SensorSuite
from .valve_driver import ValveDriver

__all__ = ["EmulatorNode", "receive_filters", "serve"]

_STATUS_SYNC_COUNTERS = frozenset((0, 5, 10))  # DBC: VALVE_STATUS on SYNC counter 0, 5, 10
MAX_TIMEOUT_EVENTS = 1000
#: realtime: most frames taken from the socket at once after a wake-up (a backlog after a stall)
MAX_BACKLOG = 64


def receive_filters(contract: Contract) -> list[dict]:
    """Kernel-side receive filters: only SYNC and VALVE_CMD (11-bit) reach the emulator."""
    return [{"can_id": contract.message(name).frame_id, "can_mask": 0x7FF, "extended": False}
            for name in ("SYNC", "VALVE_CMD")]


class _Tx:
    """One transmitted message: codec, value row in signal order, alive counter."""

    __slots__ = ("codec", "row", "counter", "frame_id", "dlc")

    def __init__(self, codec) -> None:
        self.codec = codec
        self.row = [0.0] * len(codec.signal_names)
        self.counter = 0
        self.frame_id = codec.frame_id
        self.dlc = codec.dlc

    def frame(self, timestamp: float) -> can.Message:
        data = self.codec.encode(self.row, self.counter)
        self.counter = self.counter + 1 if self.counter < 14 else 0
        return can.Message(arbitration_id=self.frame_id, is_extended_id=False, dlc=self.dlc,
                           data=data, timestamp=timestamp)

    def skip(self) -> None:
        """A frame that is not sent (sensor dropout) still uses up its counter value."""
        self.counter = self.counter + 1 if self.counter < 14 else 0


class EmulatorNode:
    """The emulated rig on ``bus``. Call :meth:`run` (blocking) or feed :meth:`handle` /
    :meth:`idle` yourself (tests).

    Parameters
    ----------
    cfg : EmulatorConfig
    bus : can.BusABC
        Opened by the caller with :func:`receive_filters` (see ``cli.py``).
    contract : Contract
        The loaded DBC (``hydrarc.dbc.contract.load_contract``).
    clock_ns : callable
        Monotonic wall clock [ns] (``time.monotonic_ns``); injectable for tests.
    """

    def __init__(self, cfg: EmulatorConfig, bus: can.BusABC, contract: Contract,
                 clock_ns: Callable[[], int] = time.monotonic_ns) -> None:
        self.cfg = cfg
        self.bus = bus
        self.clock_ns = clock_ns
        self.lockstep = cfg.timing.mode == "lockstep"
        self.period_ns = round(cfg.timing.period_s * 1e9)
        self._chunk_ns = self.period_ns if self.lockstep else round(cfg.timing.realtime_max_step_s * 1e9)
        self._hb_period_ns = round(cfg.heartbeat_period_s * 1e9)
        self._wall_timeout_ns = round(cfg.timing.lockstep_wall_timeout_s * 1e9)
        self._delay_ns = round(cfg.timing.command_delay_s * 1e9) if self.lockstep else 0
        # lockstep heartbeats are paced by SYNCs (deterministic); by the wall clock when silent
        self._hb_every_syncs = max(1, round(cfg.heartbeat_period_s / cfg.timing.period_s))

        # pure parts
        self.scenario = Scenario(cfg.scenario)
        self.plant = make_plant(cfg.plant_model, cfg.plant)
        self.state = self.plant.initial_state(cfg.initial_position_m)
        self.sensors = SensorSuite(cfg.sensors, np.random.default_rng(cfg.sensors.seed), self.scenario.sensor_faults)
        self.driver = ValveDriver(cfg.valve_driver, current_max_a=cfg.plant.current_max_a)
        self._changes_applied = 0
        self._valve_fault_bits = 0
        self._next_event_s = self.scenario.next_event_s(-1.0)

        # codecs, resolved once
        m = contract.message
        sync, cmd = m("SYNC"), m("VALVE_CMD")
        self._sync_id, self._cmd_id = sync.frame_id, cmd.frame_id
        self.sync_checker = FrameChecker(sync, max_counter_jump=14)  # fresh and intact is enough
        self.cmd_checker = FrameChecker(cmd, max_counter_jump=cfg.valve_driver.max_counter_jump)
        self._i_sync_counter = sync.index("SYNC_Counter")
        self._i_enable = cmd.index("VALVE_CMD_Enable")
        self._i_failsafe = cmd.index("VALVE_CMD_FailSafe")
        self._i_current = cmd.index("VALVE_CMD_Current")
        self._enc = _Tx(m("ENCODER"))
        self._prs = _Tx(m("PRESSURE"))
        self._sts = _Tx(m("VALVE_STATUS"))
        enc, prs, sts = self._enc.codec, self._prs.codec, self._sts.codec
        self._ie = (enc.index("ENCODER_Position"), enc.index("ENCODER_Velocity"),
                    enc.index("ENCODER_VelocityValid"), enc.index("ENCODER_Fault"))
        self._ip = (prs.index("PRESSURE_P1"), prs.index("PRESSURE_P2"), prs.index("PRESSURE_PS"),
                    prs.index("PRESSURE_Fault"), prs.index("PRESSURE_OverRange"))
        self._is = (sts.index("VALVE_STATUS_State"), sts.index("VALVE_STATUS_Spool"),
                    sts.index("VALVE_STATUS_Current"), sts.index("VALVE_STATUS_FaultBits"))
        self._hb = [(_Tx(m(name)), m(name).index(f"{name}_NodeState"))
                    for name in ("HB_ENCODER", "HB_PRESSURE_NODE", "HB_VALVE_DRIVER")]

        # time
        self.t_ns = 0                     #: emulator (plant) time since start [ns]
        self.sync_t_ns = 0                #: lockstep: emulator time of the last valid SYNC [ns]
        self.cycles = 0                   #: valid SYNCs answered
        self._started_wall_ns = clock_ns()
        self._last_rx_wall_ns = self._started_wall_ns
        self._last_sync_wall_ns = self._started_wall_ns
        self._last_frame_rx_ns = self._started_wall_ns
        #: realtime on the real clock: sample and act at each frame's receive timestamp
        self.rx_timestamps = not self.lockstep and clock_ns is time.monotonic_ns
        self._next_hb_wall_ns = self._started_wall_ns
        self._synced_since_hb = False
        self._first_sync = True
        self._transitions_seen = 0
        self.syncs_handled = 0            #: SYNC frames handled (answered, superseded, or rejected)
        self.syncs_superseded = 0         #: realtime: SYNCs not answered, a newer one already received
        #: (always 0 here: a late answer carries its SYNC's counter, so the daemon tells it stale, and
        #: leaving it out would make a counter gap -- lost frames, E2E errors; the CANopen node,
        #: whose TPDOs carry no counter, does not answer a SYNC read more than 3/4 period late)
        self.syncs_read_late = 0
        #: the driver's command timeouts: (emulator time seen [ns], its last valid command [ns]),
        #: the first :data:`MAX_TIMEOUT_EVENTS` (the benchmark reports each fail-safe's delay)
        self.timeout_events: list[tuple[int, int]] = []
        self._timeouts_seen = 0
        self.sent = 0                     #: frames sent
        self.send_errors = 0              #: frames the bus refused (counted, never raised)

    # -- time and physics -------------------------------------------------------------------

    @property
    def t_s(self) -> float:
        """Emulator time [s]."""
        return self.t_ns * 1e-9

    def _plant_input_a(self) -> float:
        d = self.driver
        if d.spool_offset_m:  # fail-safe offset: the spool's spring/pilot, expressed as the equivalent current
            return d.coil_current_a + d.spool_offset_m / self.plant.params.valve_gain_m_per_a
        return d.coil_current_a

    def _scenario_events(self, t_s: float) -> None:
        n = self.scenario.changes_applied(t_s)
        if n != self._changes_applied:
            self._changes_applied = n
            self.plant = make_plant(self.cfg.plant_model, self.scenario.plant_params_at(self.cfg.plant, t_s))
        bits = self.scenario.valve_fault_bits(t_s)
        if bits != self._valve_fault_bits:
            self._valve_fault_bits = bits
            self.driver.inject_fault(bits)
        self._next_event_s = self.scenario.next_event_s(t_s)

    def advance_to(self, t_target_ns: int) -> None:
        """Integrate the plant from :attr:`t_ns` to ``t_target_ns`` with the driver's present
        output held, in chunks of at most one period (force and events evaluated per chunk)."""
        chunk = self._chunk_ns
        while self.t_ns < t_target_ns:
            t_s = self.t_ns * 1e-9
            if self._next_event_s is not None and t_s >= self._next_event_s:
                self._scenario_events(t_s)
            step_ns = min(chunk, t_target_ns - self.t_ns)
            self.state = self.plant.step(self.state, self._plant_input_a(), self.scenario.force_n(t_s), step_ns * 1e-9)
            self.t_ns += step_ns
        if self._next_event_s is not None and self.t_ns * 1e-9 >= self._next_event_s:
            self._scenario_events(self.t_ns * 1e-9)

    # -- frames -----------------------------------------------------------------------------

    def _send(self, msg: can.Message) -> None:
        try:
            self.bus.send(msg)
            self.sent += 1
        except can.CanError:
            self.send_errors += 1

    def _send_status(self, wall_s: float) -> None:
        self._transitions_seen = self.driver.transitions  # this frame reports the present state
        out = self.plant.outputs(self.state)
        spool = self.sensors.sample_spool(out, self.t_s)
        if spool is None:  # LVDT dropout: the driver's status frame is missing
            self._sts.skip()
            return
        row, (i_state, i_spool, i_cur, i_bits) = self._sts.row, self._is
        d = self.driver
        row[i_state] = int(d.state)
        row[i_spool] = spool
        row[i_cur] = d.coil_current_a
        row[i_bits] = d.fault_bits
        self._send(self._sts.frame(wall_s))

    def _on_sync(self, sync_counter: int, wall_ns: int, answer: bool = True) -> None:
        if self.lockstep:
            if self._first_sync:
                self._first_sync = False
            else:  # one period after the last SYNC (part of it may have run at the command)
                self.sync_t_ns += self.period_ns
                self.advance_to(self.sync_t_ns)
        else:  # the actual interval since the last SYNC, as on a rig
            self.advance_to(wall_ns - self._started_wall_ns)
        wall_s = wall_ns * 1e-9
        # on-sync the latched command takes effect now, at the sample instant; then the timeout
        self.driver.on_sync(self.t_ns)
        if self.driver.timeouts != self._timeouts_seen:
            self._note_timeout()
        self.cycles += 1
        self._synced_since_hb = True
        if not answer:  # superseded by a newer SYNC already received: a real node answered it long ago
            self.syncs_superseded += 1
            return
        # VALVE_STATUS first: in its slot, or right after a state change (the daemon has it
        # before the samples it waits for, whatever the scheduling)
        if sync_counter in _STATUS_SYNC_COUNTERS or self.driver.transitions != self._transitions_seen:
            self._send_status(wall_s)
        t_s = self.t_s
        out = self.plant.outputs(self.state)
        # the sensor nodes' alive counter is the SYNC's: it says which SYNC a sample answers
        self._enc.counter = self._prs.counter = sync_counter
        enc = self.sensors.sample_encoder(out, t_s)
        if enc is None:
            self._enc.skip()
        else:
            row, (i_x, i_v, i_vv, i_f) = self._enc.row, self._ie
            row[i_x], row[i_v], row[i_vv], row[i_f] = enc.position_m, enc.velocity_mps, int(enc.velocity_valid), int(
                enc.fault)
            self._send(self._enc.frame(wall_s))
        prs = self.sensors.sample_pressure(out, t_s)
        if prs is None:
            self._prs.skip()
        else:
            row, (i_p1, i_p2, i_ps, i_f, i_o) = self._prs.row, self._ip
            row[i_p1], row[i_p2], row[i_ps], row[i_f] = prs.p1_pa, prs.p2_pa, prs.supply_pa, int(prs.fault)
            row[i_o] = int(prs.over_range)
            self._send(self._prs.frame(wall_s))
        if self.lockstep and self.cycles % self._hb_every_syncs == 0:
            self.send_heartbeats(NodeState.RUNNING, wall_s)

    def serve_backlog(self, frames: list[tuple[can.Message, int]]) -> None:
        """Frames received together, in order, each with its receive time: a node that was
        starved (a host stall, SIGSTOP) answers only the newest SYNC among them -- at once, with
        the samples of that SYNC's receive time (its counter tells the daemon when it is stale) --
        and lets the older ones go unanswered (a real
        node answered them in time; answering them now only delays the answer the daemon waits
        for, and the daemon counts them stale). Every SYNC still latches its command and runs
        the plant (on-sync), and every VALVE_CMD is taken in its place in the order."""
        sync_id = self._sync_id
        last = -1
        for i, (msg, _) in enumerate(frames):
            if msg.arbitration_id == sync_id:
                last = i
        for i, (msg, wall_ns) in enumerate(frames):
            self.handle(msg, wall_ns, answer=i >= last)

    def handle(self, msg: can.Message, wall_ns: int, answer: bool = True) -> None:
        """One received frame (anything but SYNC and VALVE_CMD is ignored); a SYNC with
        ``answer`` False is superseded (:meth:`serve_backlog`): no frames sent for it."""
        fid = msg.arbitration_id
        if msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame:
            return
        if fid == self._sync_id:
            self._last_rx_wall_ns = wall_ns
            rx_ns = self._rx_time_ns(msg, wall_ns)
            self._last_sync_wall_ns = rx_ns
            now = self.t_ns if self.lockstep else rx_ns - self._started_wall_ns
            if self.sync_checker.check(msg.data, msg.dlc, now) == ACCEPTED:
                self._on_sync(self.sync_checker.values[self._i_sync_counter], rx_ns, answer)
            self.syncs_handled += 1  # after the answer: every frame of it is on the bus
        elif fid == self._cmd_id:
            self._last_rx_wall_ns = wall_ns
            driver = self.driver
            checker = self.cmd_checker
            now = self.t_ns if self.lockstep else self._rx_time_ns(msg, wall_ns) - self._started_wall_ns
            reason = checker.check(msg.data, msg.dlc, now)
            v = checker.values
            acts_now = not driver.on_sync_apply or reason != ACCEPTED or v[self._i_failsafe]
            if acts_now:  # the plant runs on the old input up to the instant this one acts
                if not self.lockstep:
                    self.advance_to(now)
                elif self._delay_ns and not self._first_sync:
                    self.advance_to(self.sync_t_ns + self._delay_ns)  # old current until the command lands
                now = self.t_ns
            # (on-sync, a plain command only waits for the next SYNC: nothing to integrate now)
            if reason == ACCEPTED:
                driver.on_command(bool(v[self._i_enable]), bool(v[self._i_failsafe]), v[self._i_current], now)
                if driver.timeouts != self._timeouts_seen:  # the gap before this command was too long
                    self._note_timeout()
            else:
                driver.on_rejected(reason, now)

    def _rx_time_ns(self, msg: can.Message, wall_ns: int) -> int:
        """Realtime: the instant the frame arrived (its kernel receive timestamp, on the monotonic
        clock), not when this node got round to it -- a node starved for a few ms still latches
        its samples and applies its command at the SYNC's arrival, as a real node does in
        hardware. Kept within [the previous frame's, ``wall_ns``]; ``wall_ns`` itself without
        timestamps (an injected clock, lockstep)."""
        t = wall_ns
        if self.rx_timestamps and msg.timestamp:
            t = int(msg.timestamp * 1e9) - (time.time_ns() - time.monotonic_ns())
            if t > wall_ns:
                t = wall_ns
            if t < self._last_frame_rx_ns:
                t = self._last_frame_rx_ns
        self._last_frame_rx_ns = t
        return t

    def idle(self, wall_ns: int, advance: bool = True) -> None:
        """Periodic work between frames: real-time advance, timeouts, heartbeats. ``advance``
        False: frames may be queued (a backlog after the node was starved), so the plant must
        not run past their receive timestamps; only timeouts and heartbeats."""
        wall_s = wall_ns * 1e-9
        if self.lockstep:
            silent = wall_ns - self._last_rx_wall_ns > self._wall_timeout_ns
            if silent and self.driver.state in (ValveState.DISABLED, ValveState.ENABLED):
                self.driver.timeout()
                self._send_status(wall_s)  # no SYNC will come to carry the news
            if not silent:
                return  # heartbeats come with the SYNCs (before the first: INIT, sent at start)
        else:
            if advance:
                self.advance_to(wall_ns - self._started_wall_ns)
            self.driver.poll(self.t_ns)
            if self.driver.timeouts != self._timeouts_seen:
                self._note_timeout()
        if wall_ns >= self._next_hb_wall_ns:
            self._next_hb_wall_ns += self._hb_period_ns
            if self._next_hb_wall_ns <= wall_ns:  # we were suspended: do not burst
                self._next_hb_wall_ns = wall_ns + self._hb_period_ns
            self.send_heartbeats(NodeState.RUNNING, wall_s)
            if not self._synced_since_hb and not self._first_sync:
                # SYNCs stopped: keep the driver state visible (a killed daemon). Not before the
                # first SYNC: such a status could race the daemon's first SYNC into its window
                self._send_status(wall_s)
            self._synced_since_hb = False

    def _note_timeout(self) -> None:
        """The driver went fail-safe on its command timeout: when, and its last valid command."""
        self._timeouts_seen = self.driver.timeouts
        if len(self.timeout_events) < MAX_TIMEOUT_EVENTS:
            d = self.driver
            self.timeout_events.append((self.t_ns, d.timeout_last_valid_ns or 0))

    def send_heartbeats(self, state: NodeState, wall_s: float) -> None:
        """HB_ENCODER, HB_PRESSURE_NODE, HB_VALVE_DRIVER (the driver reports FAULT when it is)."""
        for k, (tx, i_state) in enumerate(self._hb):
            node_state = state
            if k == 2 and self.driver.state is ValveState.FAULT and state is NodeState.RUNNING:
                node_state = NodeState.FAULT
            tx.row[i_state] = int(node_state)
            self._send(tx.frame(wall_s))

    def _idle_wait_s(self, wall_ns: int) -> float:
        until_hb = max(0, self._next_hb_wall_ns - wall_ns)
        if self.lockstep:  # wake for the silence timeout, then for the silent heartbeats
            until_silent = max(0, self._last_rx_wall_ns + self._wall_timeout_ns - wall_ns)
            return max(until_hb, until_silent) * 1e-9 + 1e-4
        # real time: poll the command timeout every period, and wake half a period after the
        # last SYNC to integrate the plant up to now (the input is constant until the next SYNC
        # on-sync): answering the next SYNC then costs half a period of physics, and the period
        # still costs two RK4 sub-steps of 0.5 ms (a 3/4 split would cost three)
        until_pre = self._last_sync_wall_ns + self.period_ns // 2 - wall_ns
        wait = until_pre if 0 < until_pre < self.period_ns else self.period_ns
        return min(until_hb, wait) * 1e-9

    def run(self, should_stop: Callable[[], bool]) -> None:
        """Serve the bus until ``should_stop()`` is true, then send STOPPING heartbeats."""
        clock, bus, handle, idle = self.clock_ns, self.bus, self.handle, self.idle
        recv = bus.recv
        backlog: list[tuple[can.Message, int]] = []
        self.send_heartbeats(NodeState.INIT, clock() * 1e-9)
        idle_every_ns = 2 * self.period_ns
        next_idle = clock()
        while not should_stop():
            now = clock()
            msg = bus.recv(timeout=min(self._idle_wait_s(now), 0.1))
            now = clock()
            if msg is not None:
                if self.lockstep:
                    handle(msg, now)
                    if now < self._next_hb_wall_ns:
                        continue  # lock-step hot path: straight back to the bus
                else:
                    # what else is already queued comes with it: after a stall only the newest
                    # SYNC is answered (serve_backlog)
                    backlog.clear()
                    backlog.append((msg, now))
                    while len(backlog) < MAX_BACKLOG:
                        more = recv(0.0)
                        if more is None:
                            break
                        backlog.append((more, now))
                    if len(backlog) == 1:
                        handle(msg, now)
                    else:
                        self.serve_backlog(backlog)
                    now = clock()
                    if now >= next_idle:  # busy bus: timeouts and heartbeats, no plant advance (a
                        idle(now, advance=False)  # queued SYNC must not be overtaken)
                        next_idle = now + idle_every_ns
                    continue
            idle(now)
            next_idle = now + idle_every_ns
        self.send_heartbeats(NodeState.STOPPING, clock() * 1e-9)


def serve(cfg: EmulatorConfig, contract: Contract, should_stop: Callable[[], bool], prog: str) -> int:
    """The native devices on ``cfg.bus`` until ``should_stop()``; the exit status."""
    try:
        bus = open_bus(cfg.bus, can_filters=receive_filters(contract))
    except BusOpenError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 1
    try:
        node = EmulatorNode(cfg, bus, contract)
        gc.freeze()  # start-up objects out of the collector's way: fewer, shorter GC pauses in the loop
        print(f"{prog}: {cfg.plant_model} plant on {cfg.bus.interface}/{cfg.bus.channel}, "
              f"{cfg.timing.mode} timing, period {cfg.timing.period_s * 1e3:g} ms", file=sys.stderr, flush=True)
        node.run(should_stop)
        print(f"{prog}: stopped after {node.cycles} cycles, emulator time {node.t_s:.3f} s, "
              f"valve {node.driver.state.name}", file=sys.stderr)
    finally:
        bus.shutdown()
    return 0
