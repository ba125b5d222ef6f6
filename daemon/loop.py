"""The daemon's bus shell: one control cycle per period, on the bus, in one of two timing modes.

All decisions are in the pure core :class:`hydrarc.daemon.cycle.ControlCycle`; this module only
moves frames between the bus and the core, keeps time, and talks to systemd:

    each cycle k:   SYNC out -> the cycle's ENCODER, PRESSURE (and, every 5th, VALVE_STATUS) in
                    -> core.compute -> VALVE_CMD out -> due telemetry out -> wait for cycle k+1

``lockstep`` -- wait for the cycle's samples (at most ``loop.sensor_timeout_s`` of wall-clock
time; after that the cycle runs with the samples missing, which the supervisor counts). Control
time is ``k * period_s`` whatever the wall clock does, and each command takes effect one period
after its samples: deterministic, used by the tests and by the VM stage where Python runs ~20x
slower. The emulator must run in lockstep too.

Actuation (``loop.actuation``, what the valve driver does): ``on-sync`` -- the driver applies the
VALVE_CMD it received after SYNC k at SYNC k+1, the instant the next samples are latched
(CANopen synchronous RPDO), so the delay from samples to actuation is exactly the SYNC interval,
and the law computes the command for the state predicted at the next deadline (``horizon_s``).
VALVE_CMD k goes out on the same socket before SYNC k+1, so it cannot arrive after it. A
driving command that is not ready ``loop.command_guard_s`` before the next deadline is
*withheld*, not sent late: a *hold* goes out instead (the current the valve already applies, so
its command timeout stays fed) and the core knows it (its predictor and spool model use what the
valve really applies); a command that disables or asks for the fail-safe always goes out.
``on-receipt`` -- the driver applies each command when it arrives; the law predicts the
configured ``delay_compensation_s``.

``realtime`` -- cycle ``k`` starts at the absolute deadline ``t0 + k * period`` of
``time.monotonic_ns`` (no accumulated drift: a late cycle does not shift the later ones). The
control time of a cycle is the instant its SYNC was actually sent (``t_sync - t0``: the sensors
latch then, so a late SYNC is a late sample; reference, filter and adaptation are evaluated
there), and the prediction horizon is the interval from it to the next deadline. The
samples are awaited until ``loop.sample_window_s`` after SYNC; the idle rest of the period is
spent in ``bus.recv`` (operator frames, heartbeats) until ``loop.spin_s`` before the next
deadline, then a short busy-wait. A cycle whose VALVE_CMD leaves after the next deadline is a
deadline miss; cycles skipped after an overrun count as misses too (their slots are dropped so
that the cycle grid stays on wall time), and so does a slot whose SYNC would go out more than
``loop.max_start_late_s`` after its deadline (too late for its command to make the next SYNC:
the loop waits for that one instead of starting a chain of late cycles). A start more than
``loop.watchdog_s`` late is a loop
watchdog miss: the fail-safe command goes out at once and the supervisor goes to SAFE (FaultCode
WATCHDOG). The valve's own command timeout must exceed ``watchdog_s`` by the longest interval
between two commands (a command leaves after its SYNC, the samples and the compute: up to ~2
periods apart), else a stall shorter than the watchdog can still fail the valve safe
(docs/daemon.md, "Host stalls": the emulated valve's 12 ms against the 10 ms watchdog).

systemd: ``READY=1`` once the bus is open and the first complete valid set of samples arrived;
``WATCHDOG=1`` from this loop only, after a completed cycle, paced by the notifier (so a stalled
loop stops pinging and systemd restarts it); ``STATUS=`` on every supervisor state change;
``STOPPING=1`` on shutdown. Nothing is logged per cycle: only transitions and faults.

Control socket (docs/security.md): after every compute the loop calls
:meth:`~hydrarc.daemon.service.control_socket.ControlServer.service` -- one non-blocking
``poll(0)``, at most a few events -- which answers the commands that compute decided and hands
new ones to the core for the next; CAN operator frames the rig ignores and authentication
failures are logged from here, rate-limited.

Stopping (SIGTERM/SIGINT via :meth:`DaemonLoop.request_stop`, or the end of ``--duration``): the
loop leaves at the next wait (every blocking wait is at most ``_MAX_WAIT_S``), sends the fail-safe
command (Enable 0, FailSafe 1, current 0) and a STOPPING heartbeat.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import can

from hydrarc.daemon.cycle import SEND_FAILURES_TO_SAFE, ControlCycle
from hydrarc.daemon.cycle.condition import describe_baseline, describe_event
from hydrarc.daemon.service.sdnotify import Notifier
from hydrarc.daemon.timing import LoopTiming, RunResult, TimingHistogram, TimingRecords

__all__ = ["DaemonLoop", "LoopTiming", "RunResult", "TimingHistogram", "TimingRecords"]

_log = logging.getLogger("hydrarcd")

#: longest single blocking wait [s]: bounds the reaction time to a stop request (SIGTERM)
_MAX_WAIT_S = 0.01
_PEER_POLL_S = 0.001
#: lockstep with an in-process emulator: the wait for a peer that stopped answering [s]
LOCKSTEP_PEER_CEILING_S = 10.0
#: most frames taken by one non-blocking drain (a cycle carries ~6)
_MAX_DRAIN = 64

#: a bus receive timestamp older than this (or later than the clock now) is not on the loop's
#: clock -- a hardware interface's own time base, a wall-clock step -- and the read time is used
RX_TIMESTAMP_MAX_AGE_NS = 100_000_000
#: added to a wall-clock bus timestamp (never past the clock now): ``Message.timestamp`` is a
#: float of seconds since 1970, resolved to ~0.25 us today, and the offset between the clocks is
#: read apart from it -- an answer a few us after the SYNC must not look as if it came before it
WALL_CLOCK_SLACK_NS = 2_000


def wall_clock_offset_ns() -> int:
    """python-can's ``Message.timestamp`` clock (the wall clock: SocketCAN's kernel receive
    timestamp, ``virtual``'s send time) minus the monotonic clock [ns], read now."""
    return time.time_ns() - time.monotonic_ns()
#: VALVE_CMD send failures in a row (full TX queue, bus-off) after which the daemon goes SAFE
#: (the core's command ledger counts them: hydrarc.daemon.cycle.ledger)
COMMAND_SEND_FAILURES_TO_SAFE = SEND_FAILURES_TO_SAFE
#: the shutdown's fail-safe VALVE_CMD: retries of a failed send, and the pause between them
FAILSAFE_RETRIES = 5
FAILSAFE_RETRY_S = 0.002
#: at most one log line per this interval about ignored CAN operator frames [s]
OPERATOR_LOG_INTERVAL_S = 10.0


class DaemonLoop:
    """Drive :class:`ControlCycle` on ``bus`` (see the module docstring).

    Parameters
    ----------
    core : ControlCycle
        The pure per-cycle core, built (DBC loaded, controller constructed) before the bus opened.
    bus : can.BusABC
        The open bus (from :func:`hydrarc.canbus.open_bus`).
    notifier : Notifier
        sd_notify sender (a disabled one outside systemd).
    timing : {"lockstep", "realtime"}
    sensor_timeout_s, sample_window_s, spin_s, watchdog_s, command_guard_s, max_start_late_s : float
        See the module docstring (``loop:`` section of the config). The actuation mode is the
        core's (``core.timebase.on_sync``, from ``loop.actuation``).
    clock_ns : callable
        The monotonic clock [ns] (``time.monotonic_ns``); the only clock this module reads.
    record_timing : bool
        Keep per-cycle timing records (benchmark; :class:`TimingRecords` in
        ``timing.records``); off in the service. The histograms are kept always.
    record_capacity : int
        Cycles the records hold (preallocated, 40 bytes each; default 200 000 = 200 s at 1 kHz).
    on_cycle : callable(core) or None
        Called after each cycle, outside the timed interval (benchmark traces of the core's
        snapshot attributes). None in the service.
    control : ControlServer or None
        The control socket (:mod:`hydrarc.daemon.service.control_socket`), served after every
        compute; None: no socket.
    freshness_store : FreshnessStore or None
        Where the last accepted freshness value of authenticated CAN operator commands is kept
        (``operator_can.mode`` authenticated), written when the core accepts one.
    baseline_store : BaselineStore or None
        Where a learnt or cleared condition-monitoring baseline is written
        (:mod:`hydrarc.daemon.service.baseline_store`); None: kept in memory only.
    rx_timestamp_offset_ns : callable() -> int, None or "auto"
        A frame's receive time is its bus timestamp (``Message.timestamp`` [s]) minus this offset
        [ns] to the loop's clock, where that lands within ``RX_TIMESTAMP_MAX_AGE_NS`` before now;
        else (and with None) the clock when the loop reads it. "auto": the wall clock's offset
        (:func:`wall_clock_offset_ns`, with ``WALL_CLOCK_SLACK_NS``) in realtime timing on the
        monotonic clock, else None.
    rx_timestamp_slack_ns : int
        Added to each converted timestamp, never past the clock now (an explicit offset's).
        What it is for: the CANopen edge's stale check (a TPDO received before this cycle's
        SYNC went out is never its sample) needs when a frame arrived, not when it was read.
    lockstep_peer_done : callable(n_syncs) or None
        Lockstep with an emulator in the same process (:mod:`hydrarc.harness.inprocess`): true once the
        emulator has handled the first ``n_syncs`` SYNCs, i.e. every frame of its answer is in
        this loop's receive queue (python-can ``virtual`` delivers at send). The cycle then
        takes what is queued and goes on: whether a sample is missing no longer depends on a
        wall-clock wait (``sensor_timeout_s`` stays only as the ceiling for a dead peer, at
        least ``LOCKSTEP_PEER_CEILING_S``), so the run is a pure function of its inputs on a
        loaded machine too. None (a separate emulator process): the wait ends when the
        samples are complete or at ``sensor_timeout_s``.
    """

    def __init__(self, core: ControlCycle, bus: can.BusABC, notifier: Notifier, *, timing: str,
                 sensor_timeout_s: float, sample_window_s: float, spin_s: float, watchdog_s: float,
                 command_guard_s: float = 5e-5, max_start_late_s: float = 4e-4,
                 clock_ns: Callable[[], int] = time.monotonic_ns, record_timing: bool = False,
                 record_capacity: int = 200_000,
                 on_cycle: Callable[[ControlCycle], None] | None = None, control=None,
                 freshness_store=None, lockstep_peer_done: Callable[[int], bool] | None = None,
                 baseline_store=None, rx_timestamp_offset_ns: Callable[[], int] | None | str = "auto",
                 rx_timestamp_slack_ns: int = 0) -> None:
        if timing not in ("lockstep", "realtime"):
            raise ValueError(f"timing: unknown mode {timing!r}")
        self.core = core
        self.bus = bus
        self.notifier = notifier
        self.timing_mode = timing
        self.period_ns = core.period_ns
        self.sensor_timeout_ns = int(sensor_timeout_s * 1e9)
        self.lockstep_peer_done = lockstep_peer_done
        if lockstep_peer_done is not None:
            self.sensor_timeout_ns = max(self.sensor_timeout_ns, int(LOCKSTEP_PEER_CEILING_S * 1e9))
        self.sample_window_ns = int(sample_window_s * 1e9)
        self.spin_ns = int(spin_s * 1e9)
        self.watchdog_ns = int(watchdog_s * 1e9)
        self.command_guard_ns = int(command_guard_s * 1e9)
        self.max_start_late_ns = int(max_start_late_s * 1e9)
        self._t_origin_ns = 0  # realtime: the first deadline, control time 0
        self.clock_ns = clock_ns
        self._rx_offset_ns: Callable[[], int] | None
        if isinstance(rx_timestamp_offset_ns, str):  # "auto": where the timestamps are on a known clock
            wall = timing == "realtime" and clock_ns is time.monotonic_ns
            self._rx_offset_ns = wall_clock_offset_ns if wall else None
            self._rx_slack_ns = WALL_CLOCK_SLACK_NS if wall else 0
        else:
            self._rx_offset_ns = rx_timestamp_offset_ns
            self._rx_slack_ns = rx_timestamp_slack_ns
        self.rx_timestamps_used = 0      #: frames timed by the bus's receive timestamp
        self.rx_timestamps_ignored = 0   #: frames whose timestamp was not on the loop's clock
        self.record_timing = record_timing
        self.timing = LoopTiming(stats=core.stats,
                                 records=TimingRecords(record_capacity) if record_timing else None)
        self.on_cycle = on_cycle
        self._stop = False
        self._ready_sent = False
        # one preallocated Message per frame the daemon sends; only .data changes per cycle
        self._tx: dict[int, can.Message] = {}
        for frame_id, dlc in core.tx_frames():
            self._tx[frame_id] = can.Message(arbitration_id=frame_id, is_extended_id=False,
                                             data=bytearray(dlc), dlc=dlc)
        self._sync_msg = self._tx[core.sync_frame_id]
        self._cmd_msg = self._tx[core.valve_cmd_frame_id]
        self.send_errors = 0
        self.last_send_error = ""
        self.failsafe_sent = False  # the shutdown's fail-safe VALVE_CMD went out
        self.control = control
        self.freshness_store = freshness_store
        self.baseline_store = baseline_store
        self._condition_error_logged = False
        # what of the CAN operator frames has been logged (rate-limited: never per cycle)
        self._ignored_logged = 0
        self._ignored_log_ns: int | None = None
        self._auth_failures_logged = 0
        self._auth_fail_log_ns: int | None = None
        self._auth_alarm_logged = False

    # ------------------------------------------------------------------ control from outside
    def request_stop(self) -> None:
        """Ask the loop to stop at its next wait (signal-handler safe: sets a flag only)."""
        self._stop = True

    @property
    def stopping(self) -> bool:
        return self._stop

    # ------------------------------------------------------------------ bus helpers
    def _send(self, msg: can.Message, payload: bytes) -> bool:
        msg.data[:] = payload
        try:
            self.bus.send(msg)
        except (can.CanError, OSError) as exc:  # a full TX queue or a bus-off must not kill the loop
            self.send_errors += 1
            self.last_send_error = str(exc)
            return False
        return True

    def _send_command(self, payload: bytes) -> None:
        """VALVE_CMD; the core's ledger takes the outcome: a refused send is a withheld command
        (the valve keeps the previous one), a few in a row mean the valve is no longer commanded."""
        ok = self._send(self._cmd_msg, payload)
        self.core.command_sent(ok, "" if ok else self.last_send_error)

    def _feed(self, msg: can.Message) -> None:
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            self.core.on_foreign_frame()
            return
        now = self.clock_ns()
        offset = self._rx_offset_ns
        if offset is not None and msg.timestamp:
            # when the frame arrived, not when this loop got to it: a TPDO that came before this
            # cycle's SYNC went out but was read after it (the loop busy, stalled) is stale
            slack = self._rx_slack_ns
            rx = int(msg.timestamp * 1e9) - offset() + slack
            if now - RX_TIMESTAMP_MAX_AGE_NS <= rx <= now + slack:
                now = rx if rx < now else now
                self.rx_timestamps_used += 1
            else:
                self.rx_timestamps_ignored += 1
        self.core.on_frame(msg.arbitration_id, msg.data, msg.dlc, now)

    def _receive_until(self, until_ns: int, stop_when_complete: bool, law_samples_only: bool = False) -> None:
        """Feed received frames to the core until ``until_ns`` (or the cycle's samples are in:
        all of them, or with ``law_samples_only`` ENCODER and PRESSURE)."""
        core = self.core
        clock = self.clock_ns
        recv = self.bus.recv
        while not self._stop:
            if stop_when_complete and (core.law_samples_complete if law_samples_only else core.samples_complete):
                return
            remaining = until_ns - clock()
            if remaining <= 0:
                return
            wait_s = remaining / 1e9
            msg = recv(wait_s if wait_s < _MAX_WAIT_S else _MAX_WAIT_S)
            if msg is not None:
                self._feed(msg)

    def _receive_until_peer_done(self, n_syncs: int, until_ns: int) -> None:
        """Lockstep, emulator in this process: feed frames until it has answered SYNC
        ``n_syncs`` and its answer is consumed (or ``until_ns``: a dead peer)."""
        done = self.lockstep_peer_done
        assert done is not None
        clock = self.clock_ns
        recv = self.bus.recv
        while not self._stop:
            if done(n_syncs):  # its whole answer is queued by now: take it, then compute
                self._drain()
                return
            msg = recv(_PEER_POLL_S)  # a wait for the peer's thread, not a decision
            if msg is not None:
                self._feed(msg)
            elif clock() > until_ns:
                return

    def _drain(self) -> None:
        """Feed the frames already queued, without blocking (at most ``_MAX_DRAIN`` of them, so
        that a flooded bus cannot hold the loop here)."""
        recv = self.bus.recv
        for _ in range(_MAX_DRAIN):
            msg = recv(0.0)
            if msg is None:
                return
            self._feed(msg)

    def _after_compute(self, now_ns: int) -> None:
        core = self.core
        for frame_id, payload in core.outbox:
            self._send(self._tx[frame_id], payload)
        if core.state_changed:
            text = core.status_text()
            self.notifier.status(text)
            if core.in_safe:
                _log.warning("%s", text)
            else:
                _log.info("%s", text)
        if core.chattering_started:  # once per episode (the monitor's hysteresis)
            _log.warning("chattering: the valve command flips sign at full scale in %d of the last %d cycles "
                         "(episode %d; docs/reliability.md); %s", core.chattering.flips,
                         core.chattering.window_cycles, core.chattering.episodes, core.status_text())
        if not self._ready_sent and core.sensors_seen:
            self._ready_sent = True
            self.notifier.ready(core.status_text())
            _log.info("ready: bus open, first valid samples received")
        if self.control is not None:
            self.control.service(core, now_ns)  # commands for the next compute, replies of this one
        if core.operator_frames_ignored != self._ignored_logged:
            self._log_ignored(now_ns)
        if core.operator_auth is not None:
            self._watch_auth(core.operator_auth, now_ns)
        self.notifier.watchdog_if_due(now_ns)  # from the loop, after a completed cycle only

    def _condition_report(self) -> None:
        """The condition monitor's warnings to the journal (one line each), a learnt or cleared
        baseline to its file (``estimation.baseline_file``)."""
        cm = self.core.condition
        assert cm is not None
        if cm.has_events:
            for ev in cm.pop_events():
                _log.warning("%s", describe_event(ev))
        if cm.baseline_changed:
            baseline = cm.take_baseline_change()
            store = self.baseline_store
            if store is not None:
                try:
                    store.write(baseline)
                except OSError as exc:  # a full or read-only disk: the baseline stays in memory
                    _log.error("estimation.baseline_file: %s: cannot write: %s", store.path, exc)
                    return
            _log.info("estimation: baseline %s%s", describe_baseline(baseline),
                      f" (stored in {store.path})" if store is not None else "")

    def _log_ignored(self, now_ns: int) -> None:
        """OPERATOR_CMD frames on a bus whose daemon ignores them: the first at once, then at
        most one line per :data:`OPERATOR_LOG_INTERVAL_S`."""
        last = self._ignored_log_ns
        if last is not None and now_ns - last < OPERATOR_LOG_INTERVAL_S * 1e9:
            return
        n = self.core.operator_frames_ignored
        _log.warning("operator_can: %d OPERATOR_CMD frame(s) on the bus ignored (%d in all; mode ignore: "
                     "commands come through the control socket, hydrarcctl)", n - self._ignored_logged, n)
        self._ignored_logged = n
        self._ignored_log_ns = now_ns

    def _watch_auth(self, auth, now_ns: int) -> None:
        """Authenticated CAN operator commands: persist the freshness value, log (rate-limited)."""
        store = self.freshness_store
        if store is not None and auth.last_freshness != store.value:
            store.write(auth.last_freshness)
            _log.info("operator_can: authenticated OPERATOR_CMD accepted (freshness %d)", auth.last_freshness)
        if auth.failures != self._auth_failures_logged:
            last = self._auth_fail_log_ns
            if last is None or now_ns - last >= 1e9:
                _log.warning("operator_can: %d authentication failure(s) (bad MAC %d, replay %d in all)",
                             auth.failures - self._auth_failures_logged, auth.bad_mac, auth.replayed)
                self._auth_failures_logged = auth.failures
                self._auth_fail_log_ns = now_ns
        if auth.alarm_active != self._auth_alarm_logged:
            self._auth_alarm_logged = auth.alarm_active
            if auth.alarm_active:
                _log.error("operator_can: ALARM: a burst of operator authentication failures (%d bad MAC, "
                           "%d replay in all): someone on the bus is forging or replaying OPERATOR_CMD; "
                           "TELEM_STATUS_AuthAlarm 1", auth.bad_mac, auth.replayed)
            else:
                _log.warning("operator_can: authentication alarm cleared (no failure for %g s)",
                             self.core.cfg.operator_can.alarm_clear_s)

    # ------------------------------------------------------------------ the loop
    def run(self, max_cycles: int | None = None) -> RunResult:
        """Run until :meth:`request_stop` or ``max_cycles`` control cycles, then fail-safe.

        Always leaves the valve commanded to fail-safe; exceptions from the core propagate after
        that (the caller logs them and exits non-zero).
        """
        reason = "signal"
        try:
            if self.timing_mode == "lockstep":
                reached = self._run_lockstep(max_cycles)
            else:
                reached = self._run_realtime(max_cycles)
            if reached:
                reason = "duration"
        except BaseException:
            reason = "error"
            raise
        finally:
            self._shutdown(reason)
        return RunResult(reason, self.core.cycles, self.timing)

    def _shutdown(self, reason: str) -> None:
        core = self.core
        self.notifier.stopping(f"stopping ({reason}); {core.status_text()}")
        try:
            core.begin_shutdown()
            frames = list(core.outbox)
        except Exception:  # the fail-safe command must still be attempted from scratch
            _log.exception("error while building the shutdown frames")
            frames = [(core.valve_cmd_frame_id, core.failsafe_payload())]
        for frame_id, payload in frames:
            sent = self._send(self._tx[frame_id], payload)
            if frame_id != core.valve_cmd_frame_id:
                continue
            # the last word to the valve: retry a full TX queue for a few ms before giving up
            for _ in range(FAILSAFE_RETRIES):
                if sent:
                    break
                time.sleep(FAILSAFE_RETRY_S)
                sent = self._send(self._tx[frame_id], payload)
            self.failsafe_sent = sent
            if not sent:
                _log.error("fail-safe VALVE_CMD could not be sent (%s); the valve driver's command "
                           "timeout is the remaining guard", self.last_send_error)

    def _run_lockstep(self, max_cycles: int | None) -> bool:
        core = self.core
        clock = self.clock_ns
        k = 0
        syncs_sent = 0
        while not self._stop:
            if max_cycles is not None and k >= max_cycles:
                return True
            self._drain()  # frames that came after the last compute are late, not this cycle's
            t_sync = clock()
            self._send(self._sync_msg, core.begin_cycle(k, t_sync))
            syncs_sent += 1
            if self.lockstep_peer_done is not None:
                self._receive_until_peer_done(syncs_sent, t_sync + self.sensor_timeout_ns)
            else:
                self._receive_until(t_sync + self.sensor_timeout_ns, stop_when_complete=True)
            if self._stop:
                break
            self._drain()  # operator frames, heartbeats queued behind the samples
            self._compute_and_command(k, t_sync, deadline_ns=None)
            k += 1
        return False

    def _run_realtime(self, max_cycles: int | None) -> bool:
        core = self.core
        clock = self.clock_ns
        period_ns = self.period_ns
        spin_ns = self.spin_ns
        t0 = clock() + period_ns  # first deadline one period ahead: time to settle
        self._t_origin_ns = t0
        k = 0
        while not self._stop:
            if max_cycles is not None and k >= max_cycles:
                return True
            deadline = t0 + k * period_ns
            # idle part of the previous period: serve the bus, then spin to the deadline
            self._receive_until(deadline - spin_ns, stop_when_complete=False)
            if self._stop:
                break
            t = clock()
            if t >= deadline - spin_ns:  # (else the wait ended early: a stop request)
                self.timing.wake_late.add(t - deadline + spin_ns)
            while t < deadline:
                t = clock()
            self._drain()  # frames queued during the spin belong to the previous cycle
            late = clock() - deadline
            if late > self.watchdog_ns:
                self.timing.watchdog_misses += 1
                core.loop_watchdog_miss()
            # overran by whole periods: drop those slots, stay on the grid; a SYNC too late in
            # its slot for the command to make the next one drops that slot too (else one stall
            # makes several late cycles in a row, each command withheld)
            skip = late // period_ns
            too_late = late - skip * period_ns > self.max_start_late_ns
            if too_late:
                skip += 1
            if skip:
                if max_cycles is not None and k + skip >= max_cycles:
                    skip = max_cycles - k  # only the slots of the run count, not those after its end
                self.timing.skipped_cycles += skip
                core.stats.deadline_misses += skip
                k += skip
                deadline += skip * period_ns
                if max_cycles is not None and k >= max_cycles:
                    return True
                if core.cycles:
                    # the loop is alive: feed the valve's command timeout now; after a watchdog
                    # miss command the fail-safe at once instead (SAFE latches at the next
                    # compute): the valve is in fail-safe at the stall's end at the latest,
                    # whether or not its own command timeout ran out during the stall
                    self._send_command(core.failsafe_payload() if late > self.watchdog_ns
                                       else core.repeat_command())
                if too_late:
                    continue  # wait for that deadline
            sync_payload = core.begin_cycle(k, deadline)
            # the sensors latch when SYNC goes out: read the clock right before the send, after
            # everything else (a preemption before this point makes a late sample, not a wrong one)
            t_sync = clock()
            self._send(self._sync_msg, sync_payload)
            core.sync_sent(t_sync)
            # the law needs ENCODER and PRESSURE only; VALVE_STATUS (monitoring, every 5th
            # cycle) is not waited for: the core accounts it when it arrives after the compute
            self._receive_until(t_sync + self.sample_window_ns, stop_when_complete=True, law_samples_only=True)
            if self._stop:
                break
            self._compute_and_command(k, t_sync, deadline_ns=deadline)
            k += 1
        return False

    def _compute_and_command(self, k: int, t_sync: int, deadline_ns: int | None) -> None:
        """The end of every cycle in both timing modes: law, VALVE_CMD, timing, telemetry.

        Lockstep (``deadline_ns`` None): control time ``k T``, nominal horizon. Realtime: the
        SYNC's send time and, on-sync, the interval to the next deadline; a driving command
        not ready ``command_guard`` before that deadline is withheld."""
        clock = self.clock_ns
        core = self.core
        timebase = core.timebase
        t_in = clock()
        if deadline_ns is None:
            payload = core.compute(timebase.lockstep(k, t_in))
        else:
            # the first deadline after the SYNC: the next one, or a later one when the SYNC went
            # out more than a period late (a preemption between the lateness check and its send)
            next_deadline = timebase.next_deadline_ns(deadline_ns, t_sync)
            payload = core.compute(timebase.realtime(k, t_sync, self._t_origin_ns, next_deadline, t_in))
        t_core = clock()
        if (deadline_ns is not None and timebase.on_sync and core.command_drives
                and t_core > next_deadline - self.command_guard_ns):
            # too late for its SYNC: the valve keeps the previous command; say so (a hold)
            self._send_command(core.hold_command())
        else:
            self._send_command(payload)
        t_out = clock()
        self._account(k, t_sync, t_in, t_core, t_out, deadline_ns=deadline_ns)
        self._after_compute(t_out)
        core.after_command()  # the parameter estimator: after VALVE_CMD, off its path
        if core.condition is not None and (core.condition.has_events or core.condition.baseline_changed):
            self._condition_report()
        elif core.condition_error and not self._condition_error_logged:
            self._condition_error_logged = True
            _log.error("estimation: the parameter estimator stopped (the control goes on): %s", core.condition_error)

    def _account(self, k: int, t_sync: int, t_in: int, t_core: int, t_out: int, deadline_ns: int | None) -> None:
        core = self.core
        cycle_ns = self.timing.account(k, t_sync, t_in, t_core, t_out, deadline_ns, self.period_ns, core.law_ran)
        core.note_cycle_timing(cycle_ns)
        if self.on_cycle is not None:
            self.on_cycle(core)

    def timing_report(self) -> dict:
        """:meth:`LoopTiming.report` of this run, plus the send errors."""
        out = self.timing.report(self.timing_mode, self.core.period_s)
        out["send_errors"] = self.send_errors
        out["withheld_commands"] = self.core.withheld_commands
        return out
