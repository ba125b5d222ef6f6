"""The daemon's bus shell: one control cycle per period, on the bus, in one of two timing modes.

All decisions are in the pure core :class:`hydrarc.daemon.cycle.ControlCycle`; this module only
moves frames between the bus and the core, keeps time, and talks to systemd:

    each cycle k:   SYNC out -> the cycle's ENCODER, PRESSURE (and, every 5th, VALVE_STATUS) in
                    -> core.compute -> VALVE_CMD out -> due telemetry out -> wait for cycle k+1

``lockstep`` -- wait for the cycle's samples (at most ``loop.sensor_timeout_s`` of wall-clock
time; after that the cycle runs with the samples missing, which the supervisor counts). Control
time is ``k * period_s`` whatever the wall clock does: deterministic, used by the tests and by the
VM stage where Python runs ~20x slower. The emulator must run in lockstep too.

``realtime`` -- cycle ``k`` starts at the absolute deadline ``t0 + k * period`` of
``time.monotonic_ns`` (no accumulated drift: a late cycle does not shift the later ones). The
samples are awaited until ``loop.sample_window_s`` after SYNC; the idle rest of the period is
spent in ``bus.recv`` (operator frames, heartbeats) until ``loop.spin_s`` before the next
deadline, then a short busy-wait. A cycle whose VALVE_CMD leaves after the next deadline is a
deadline miss; cycles skipped after an overrun count as misses too (their slots are dropped so
that the cycle grid stays on wall time). A start more than ``loop.watchdog_s`` late is a loop
watchdog miss: the supervisor goes to SAFE (FaultCode WATCHDOG).

systemd: ``READY=1`` once the bus is open and the first complete valid set of samples arrived;
``WATCHDOG=1`` from this loop only, after a completed cycle, paced by the notifier (so a stalled
loop stops pinging and systemd restarts it); ``STATUS=`` on every supervisor state change;
``STOPPING=1`` on shutdown. Nothing is logged per cycle: only transitions and faults.

Stopping (SIGTERM/SIGINT via :meth:`DaemonLoop.request_stop`, or the end of ``--duration``): the
loop leaves at the next wait (every blocking wait is at most ``_MAX_WAIT_S``), sends the fail-safe
command (Enable 0, FailSafe 1, current 0) and a STOPPING heartbeat.
"""

from __future__ import annotations

import itertools
import logging
import time
from dataclasses import dataclass, field
from typing import Callable

import can

from hydrarc.daemon.cycle import ControlCycle
from hydrarc.daemon.service.sdnotify import Notifier

__all__ = ["DaemonLoop", "LoopTiming", "RunResult", "run_with_emulator"]

_log = logging.getLogger("hydrarcd")

#: longest single blocking wait [s]: bounds the reaction time to a stop request (SIGTERM)
_MAX_WAIT_S = 0.01
#: most frames taken by one non-blocking drain (a cycle carries ~6)
_MAX_DRAIN = 64


@dataclass
class LoopTiming:
    """Timing figures of a run (realtime mode; lockstep fills what applies).

    ``compute_ns`` / ``jitter_ns`` are preallocated per-cycle records when ``record`` was asked
    (benchmark), else empty. ``compute`` = samples complete (or window closed) -> VALVE_CMD sent;
    ``cycle`` = SYNC sent -> VALVE_CMD sent; ``jitter`` = SYNC sent - deadline.
    """

    deadline_misses: int = 0
    skipped_cycles: int = 0
    watchdog_misses: int = 0
    max_cycle_ns: int = 0
    max_compute_ns: int = 0
    max_jitter_ns: int = 0
    compute_ns: list[int] = field(default_factory=list)
    cycle_ns: list[int] = field(default_factory=list)
    jitter_ns: list[int] = field(default_factory=list)


@dataclass
class RunResult:
    """How a run ended: ``reason`` is ``"duration"``, ``"signal"`` or ``"error"``."""

    reason: str
    cycles: int
    timing: LoopTiming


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
    sensor_timeout_s, sample_window_s, spin_s, watchdog_s : float
        See the module docstring (``loop:`` section of the config).
    clock_ns : callable
        The monotonic clock [ns] (``time.monotonic_ns``); the only clock this module reads.
    record_timing : bool
        Keep per-cycle timing records (benchmark); off in the service.
    """

    def __init__(self, core: ControlCycle, bus: can.BusABC, notifier: Notifier, *, timing: str,
                 sensor_timeout_s: float, sample_window_s: float, spin_s: float, watchdog_s: float,
                 clock_ns: Callable[[], int] = time.monotonic_ns, record_timing: bool = False) -> None:
        if timing not in ("lockstep", "realtime"):
            raise ValueError(f"timing: unknown mode {timing!r}")
        self.core = core
        self.bus = bus
        self.notifier = notifier
        self.timing_mode = timing
        self.period_ns = core.period_ns
        self.sensor_timeout_ns = int(sensor_timeout_s * 1e9)
        self.sample_window_ns = int(sample_window_s * 1e9)
        self.spin_ns = int(spin_s * 1e9)
        self.watchdog_ns = int(watchdog_s * 1e9)
        self.clock_ns = clock_ns
        self.record_timing = record_timing
        self.timing = LoopTiming()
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

    # ------------------------------------------------------------------ control from outside
    def request_stop(self) -> None:
        """Ask the loop to stop at its next wait (signal-handler safe: sets a flag only)."""
        self._stop = True

    @property
    def stopping(self) -> bool:
        return self._stop

    # ------------------------------------------------------------------ bus helpers
    def _send(self, msg: can.Message, payload: bytes) -> None:
        msg.data[:] = payload
        try:
            self.bus.send(msg)
        except (can.CanError, OSError) as exc:  # a full TX queue or a bus-off must not kill the loop
            self.send_errors += 1
            self.last_send_error = str(exc)

    def _feed(self, msg: can.Message) -> None:
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            self.core.on_foreign_frame()
            return
        self.core.on_frame(msg.arbitration_id, msg.data, msg.dlc, self.clock_ns())

    def _receive_until(self, until_ns: int, stop_when_complete: bool) -> None:
        """Feed received frames to the core until ``until_ns`` (or the cycle's samples are in)."""
        core = self.core
        clock = self.clock_ns
        recv = self.bus.recv
        while not self._stop:
            if stop_when_complete and core.samples_complete:
                return
            remaining = until_ns - clock()
            if remaining <= 0:
                return
            wait_s = remaining / 1e9
            msg = recv(wait_s if wait_s < _MAX_WAIT_S else _MAX_WAIT_S)
            if msg is not None:
                self._feed(msg)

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
        if not self._ready_sent and core.sensors_seen:
            self._ready_sent = True
            self.notifier.ready(core.status_text())
            _log.info("ready: bus open, first valid samples received")
        self.notifier.watchdog_if_due(now_ns)  # from the loop, after a completed cycle only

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
            for frame_id, payload in core.outbox:
                self._send(self._tx[frame_id], payload)
        except Exception:  # the fail-safe command must still be attempted from scratch
            _log.exception("error while building the shutdown frames")
            self._send(self._cmd_msg, core.failsafe_payload())

    def _run_lockstep(self, max_cycles: int | None) -> bool:
        core = self.core
        clock = self.clock_ns
        period_s = core.period_s
        k = 0
        while not self._stop:
            if max_cycles is not None and k >= max_cycles:
                return True
            self._drain()  # frames that came after the last compute are late, not this cycle's
            t_sync = clock()
            self._send(self._sync_msg, core.begin_cycle(k, t_sync))
            self._receive_until(t_sync + self.sensor_timeout_ns, stop_when_complete=True)
            if self._stop:
                break
            self._drain()  # operator frames, heartbeats queued behind the samples
            t_in = clock()
            payload = core.compute(k * period_s, t_in)
            self._send(self._cmd_msg, payload)
            t_out = clock()
            self._account(k, t_sync, t_in, t_out, deadline_ns=None)
            self._after_compute(t_out)
            k += 1
        return False

    def _run_realtime(self, max_cycles: int | None) -> bool:
        core = self.core
        clock = self.clock_ns
        period_ns = self.period_ns
        period_s = core.period_s
        spin_ns = self.spin_ns
        t0 = clock() + period_ns  # first deadline one period ahead: time to settle
        k = 0
        while not self._stop:
            if max_cycles is not None and k >= max_cycles:
                return True
            deadline = t0 + k * period_ns
            # idle part of the previous period: serve the bus, then spin to the deadline
            self._receive_until(deadline - spin_ns, stop_when_complete=False)
            if self._stop:
                break
            while clock() < deadline:
                pass
            t_sync = clock()
            late = t_sync - deadline
            if late >= period_ns:  # overran by whole periods: drop those slots, stay on the grid
                skip = late // period_ns
                self.timing.skipped_cycles += skip
                self.timing.deadline_misses += skip
                k += skip
                deadline += skip * period_ns
                if max_cycles is not None and k >= max_cycles:
                    return True
            if late > self.watchdog_ns:
                self.timing.watchdog_misses += 1
                core.loop_watchdog_miss()
            self._drain()  # frames queued during the spin belong to the previous cycle
            self._send(self._sync_msg, core.begin_cycle(k, t_sync))
            self._receive_until(t_sync + self.sample_window_ns, stop_when_complete=True)
            if self._stop:
                break
            t_in = clock()
            payload = core.compute(k * period_s, t_in)
            self._send(self._cmd_msg, payload)
            t_out = clock()
            self._account(k, t_sync, t_in, t_out, deadline_ns=deadline)
            self._after_compute(t_out)
            k += 1
        return False

    def _account(self, k: int, t_sync: int, t_in: int, t_out: int, deadline_ns: int | None) -> None:
        tm = self.timing
        cycle_ns = t_out - t_sync
        compute_ns = t_out - t_in
        if cycle_ns > tm.max_cycle_ns:
            tm.max_cycle_ns = cycle_ns
        if compute_ns > tm.max_compute_ns:
            tm.max_compute_ns = compute_ns
        jitter_ns = 0
        if deadline_ns is not None:
            jitter_ns = t_sync - deadline_ns
            if jitter_ns > tm.max_jitter_ns:
                tm.max_jitter_ns = jitter_ns
            if t_out > deadline_ns + self.period_ns:
                tm.deadline_misses += 1
        if self.record_timing:
            tm.compute_ns.append(compute_ns)
            tm.cycle_ns.append(cycle_ns)
            tm.jitter_ns.append(jitter_ns)
        self.core.note_cycle_timing(cycle_ns, tm.deadline_misses)


def run_with_emulator(daemon_cfg, emulator_cfg, *, channel: str | None = None, contract=None,
                      log_path: str | None = None, notifier: Notifier | None = None,
                      max_cycles: int | None = None, record_timing: bool = False,
                      core: ControlCycle | None = None):
    """Daemon and emulator in one process on python-can's ``virtual`` bus (tests, ``make demo``
    on a host without vcan0).

    The emulator node runs in a thread, the daemon loop in the calling thread; both should be in
    ``lockstep`` timing (one interpreter: realtime figures would be meaningless). ``log_path``
    records every frame in ``candump -L`` format (python-can's ``CanutilsLogWriter``, in its
    own listener thread). ``max_cycles`` defaults to ``daemon_cfg.loop.max_cycles``. ``core``: a
    :class:`ControlCycle` built by the caller from ``daemon_cfg`` (tests instrument it).

    Returns ``(core, loop, node, result)``: the :class:`ControlCycle` (``core.summary()``), the
    :class:`DaemonLoop`, the ``EmulatorNode`` and the :class:`RunResult`.
    """
    import dataclasses
    import threading

    from hydrarc.canbus import open_bus
    from hydrarc.dbc.contract import load_contract
    from hydrarc.emulator.node import EmulatorNode, receive_filters

    contract = contract if contract is not None else load_contract()
    chan = channel or f"hydrarc-inprocess-{next(_channel_ids)}"
    dcfg = dataclasses.replace(daemon_cfg, bus=dataclasses.replace(daemon_cfg.bus, interface="virtual", channel=chan))
    ecfg = dataclasses.replace(emulator_cfg, bus=dataclasses.replace(emulator_cfg.bus, interface="virtual", channel=chan))
    core = core if core is not None else ControlCycle(dcfg, contract)
    daemon_bus = open_bus(dcfg.bus, can_filters=[{"can_id": fid, "can_mask": 0x7FF, "extended": False}
                                                 for fid in sorted(core.checkers)])
    emulator_bus = open_bus(ecfg.bus, can_filters=receive_filters(contract))
    recorder = _Recorder(open_bus(dataclasses.replace(dcfg.bus)), log_path) if log_path is not None else None
    node = EmulatorNode(ecfg, emulator_bus, contract)
    stop_emulator = threading.Event()
    thread = threading.Thread(target=node.run, args=(stop_emulator.is_set,), name="emulator", daemon=True)
    thread.start()
    lp = dcfg.loop
    loop = DaemonLoop(core, daemon_bus, notifier or Notifier(None), timing=lp.timing,
                      sensor_timeout_s=lp.sensor_timeout_s, sample_window_s=lp.sample_window_s,
                      spin_s=lp.spin_s, watchdog_s=lp.watchdog_s, record_timing=record_timing)
    try:
        result = loop.run(max_cycles if max_cycles is not None else lp.max_cycles)
    finally:
        stop_emulator.set()
        thread.join(timeout=5.0)
        if recorder is not None:
            recorder.stop()
        daemon_bus.shutdown()
        emulator_bus.shutdown()
    return core, loop, node, result


_channel_ids = itertools.count()


class _Recorder:
    """Every frame on ``bus`` into a ``candump -L`` file, from a thread (like ``candump -L``)."""

    def __init__(self, bus: can.BusABC, path: str) -> None:
        import threading

        self.bus = bus
        self.writer = can.CanutilsLogWriter(path, channel="vcan0")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(0.02)
            if msg is not None:
                self.writer.on_message_received(msg)

    def stop(self) -> None:
        """Take the frames still queued, close the file and the bus."""
        self._stop.set()
        self._thread.join()
        while (msg := self.bus.recv(0.0)) is not None:
            self.writer.on_message_received(msg)
        self.writer.stop()
        self.bus.shutdown()
