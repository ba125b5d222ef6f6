"""The control cycle: the orchestration of one period, frames in, valve command and telemetry out (pure).

No bus, no clock, no signals: the shell (:mod:`hydrarc.daemon.loop`) passes every received frame
to :meth:`ControlCycle.on_frame` with its receive time ``now_ns`` and calls, once per period::

    sync = core.begin_cycle(k, now_ns)               # SYNC payload; opens the cycle's sample window
    ... core.on_frame(arbitration_id, data, dlc, now_ns) for each received frame ...
    cmd  = core.compute(core.timebase.lockstep(k, now_ns))   # (or .realtime(...)); core.outbox: telemetry
    core.command_sent(ok, error); core.note_cycle_timing(cycle_ns)

so that tests replay exact frame streams through it without sleeping. The core holds a device
profile's :class:`~.edge.FrameEdge` and one of each collaborator; each owns its part and its counts:

======================  ========================================================================
:class:`FrameIntake`    dispatch by frame ID, E2E errors, ignored and foreign frames
:class:`SampleWindow`   which samples are this cycle's (late, stale, surplus), their ages
:class:`OperatorSlot`   the operator's one command per cycle, OPERATOR_CMD / OPERATOR_AUTH
:class:`StateEstimate`  x2 measured or observed, the spool model, the adaptation's step
:class:`MotionPlanner`  the desired motion and the eq. (48) filter, engagement and switches
:class:`CommandLedger`  clamp, sent and acting current, withheld / hold / repeat, refused sends
:class:`RunStatistics`  tracking errors, cycle counts, deadline misses, the longest cycle
:class:`ConditionMonitoring` the physical-parameter estimator, baseline, condition warnings
======================  ========================================================================

Per cycle (docs/daemon.md, "The loop"): frames into the window; at the compute the window
closes, the supervisor gets the samples' ages and values and the operator's command; the state
estimate; while the supervisor is in TRACKING and the valve drives, the law on the planner's
reference (a cycle whose ENCODER or PRESSURE is missing holds the previous current: the law does
not run, nor adapt, on stale data; the supervisor bounds such gaps); the profile's supervision
of its devices; the supervisor's update (state, Enable/FailSafe bits); the ledger's command; the
telemetry due (TELEM_TRACKING / THETA / STATUS / ESTIMATES_A / ESTIMATES_B, HB_HYDRARCD) in
:attr:`ControlCycle.outbox`. After the shell has sent the valve command, :meth:`after_command`:
the physical-parameter estimator's update on this cycle's samples and, every 100th cycle, the
condition monitor (:class:`ConditionMonitoring`, ``estimation:``; ``iarc``'s theta).

Hot path: preallocated rows and a reused outbox; no lookups by name, no dicts built, no logging
(the shell logs state changes once, from :attr:`ControlCycle.state_changed`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from hydrarc.daemon.control import Controller, make_controller
from hydrarc.daemon.control.iarc import IarcController, make_iarc
from hydrarc.daemon.identification import AxisEstimator, Baseline
from hydrarc.daemon.plausibility import ChatteringMonitor, FrozenEncoderCheck, FrozenPressureCheck, OverloadCheck
from hydrarc.daemon.supervisor import Supervisor, SupervisorInputs
from hydrarc.daemon.telemetry import TelemetryFrames, cycles_for_period
from hydrarc.dbc.enums import ControllerId, DaemonState, FaultCode

from . import report
from .condition import ConditionMonitoring
from .estimate import StateEstimate
from .intake import FrameIntake
from .jog import Jog
from .ledger import CommandLedger
from .operator_slot import OperatorSlot
from .planner import TRAJECTORY_IDS, MotionPlanner
from .stats import RunStatistics
from .timebase import CycleTime, TimeBase
from .window import SampleWindow

if TYPE_CHECKING:
    from hydrarc.daemon.config import DaemonConfig

    from .edge import FrameEdge

__all__ = ["ControlCycle", "CONTROLLER_IDS", "RESYNC_GAP_PERIODS"]

#: a gap of the law longer than this many periods (a host stall, lost samples) restarts the
#: initialisation filter from the measured state (MotionPlanner.resync): 3 or more cycles without it
RESYNC_GAP_PERIODS = 3.5

CONTROLLER_IDS: dict[str, ControllerId] = {
    "arcd": ControllerId.ARCD, "arcs": ControllerId.ARCS, "drc": ControllerId.DRC,
    "baseline": ControllerId.BASELINE, "iarc": ControllerId.IARC,
}


class ControlCycle:
    """One control period's work (see the module docstring).

    Parameters
    ----------
    cfg : DaemonConfig
        The validated configuration.
    edge : FrameEdge
        The device profile's frames (``profiles/<name>/edge.py``; the profile makes it).
    operator_key, operator_freshness
        The AES-128 key of authenticated CAN operator commands and the last accepted freshness
        value (``operator_can.mode`` authenticated; loaded and persisted by the shell).
    baseline : Baseline or None
        The stored commissioning baseline of the condition monitor (``estimation.baseline_file``,
        loaded and stored by the shell); None: learnt from the first valid estimates.

    Snapshot of the last :meth:`compute` (plain attributes, overwritten every cycle; for traces
    and benchmarks): ``fresh_bits`` (bit 0 ENCODER, 1 PRESSURE, 2 valve status), ``law_ran``,
    ``position_m``, ``p1_pa``, ``p2_pa``, ``supply_pa``, ``encoder_fault``, ``pressure_fault``,
    ``desired_m``, ``error_m`` (``e1 = x1 - x1d``), ``velocity_mps``, ``spool_m``, ``current_a``.
    """

    def __init__(self, cfg: DaemonConfig, edge: FrameEdge, operator_key: bytes | None = None,
                 operator_freshness: int = 0, baseline: Baseline | None = None) -> None:
        self.cfg = cfg
        self.edge = edge
        self.contract = contract = edge.contract
        self.period_s = cfg.loop.period_s
        self.timebase = TimeBase(self.period_s, cfg.loop.actuation == "on-sync",
                                 cfg.controller.params.delay_compensation_s)
        self.period_ns = self.timebase.period_ns
        self.intake = FrameIntake()
        self.estimate = StateEstimate(cfg)
        self.window = SampleWindow(cfg.supervisor, self.estimate.correct_late_status)
        edge.bind(self.window, self.intake)
        self.operator = OperatorSlot(cfg.operator_can, contract, self.intake, operator_key, operator_freshness,
                                     edge.on_operator_command)
        self.law = cfg.controller.law
        est_cfg = cfg.estimation
        self.controller: Controller | IarcController
        if self.law == "iarc":  # the law's estimator is the monitor's: one set of estimates
            self.controller = make_iarc(cfg.controller.params, AxisEstimator(est_cfg.estimator), cfg.controller.iarc)
        else:
            self.controller = make_controller(self.law, cfg.controller.params)
        self.condition: ConditionMonitoring | None = None
        if est_cfg.monitor or self.law == "iarc":
            self.condition = ConditionMonitoring(
                est_cfg, self.period_s, None if self.timebase.on_sync else cfg.controller.params.delay_compensation_s,
                estimator=getattr(self.controller, "estimator", None), baseline=baseline)
        self._controller_id = int(CONTROLLER_IDS[self.law])
        self.supervisor = Supervisor(cfg.supervisor, trajectory=TRAJECTORY_IDS[cfg.trajectory.name])
        self.inputs = SupervisorInputs()
        fe = cfg.sensors.frozen_encoder
        limit_a = cfg.controller.params.current_limit_a
        self.frozen_encoder = FrozenEncoderCheck(fe.cycles, fe.current_fraction * limit_a)
        fp = cfg.sensors.frozen_pressure
        self.frozen_pressure = FrozenPressureCheck(
            fp.cycles, fp.spool_swing_fraction * cfg.controller.params.plant.valve_gain_m_per_a * limit_a)
        ol = cfg.sensors.overload
        self.overload = OverloadCheck(ol.cycles, ol.supply_fraction)
        ch = cfg.sensors.chattering
        self.chattering = ChatteringMonitor(ch.window_cycles, ch.full_scale_fraction * limit_a, ch.share)
        self._chattering_safe = ch.safe
        self.chattering_started = False  #: the warning turned on this cycle (the shell journals it)
        self.jog = Jog(cfg.jog, self.period_s)
        # in a jog, a stuck encoder: the jog's current held for as many cycles as the frozen-encoder
        # check's window (the jog's own current limit is far below the tracking check's threshold)
        self.frozen_encoder_jog = FrozenEncoderCheck(max(fe.cycles, 1) * 4 if fe.cycles else 0,
                                                     0.2 * cfg.jog.current_max_a)
        self.planner = MotionPlanner(cfg, self.supervisor)
        self.ledger = CommandLedger(edge, self.supervisor, self.controller, cfg.controller.params.current_limit_a)
        t = cfg.telemetry

        def every(period: float | None, name: str) -> int:
            p = contract.message(name).cycle_time_s if period is None else period
            return 0 if not p else cycles_for_period(p, self.period_s)

        self.telemetry = TelemetryFrames(contract, (
            every(t.tracking_period_s, "TELEM_TRACKING"), every(t.theta_period_s, "TELEM_THETA"),
            every(t.status_period_s, "TELEM_STATUS"), every(t.heartbeat_period_s, "HB_HYDRARCD"),
            every(t.estimates_period_s, "TELEM_ESTIMATES_A") if self.condition is not None else 0),
            heartbeat_signal=edge.heartbeat_signal)
        self.intake.own_ids = frozenset({edge.sync_frame_id, edge.command_frame_id,
                                         *(s.frame_id for s in self.telemetry.streams)})
        self.outbox: list[tuple[int, bytes]] = []
        self.stats = RunStatistics(self.period_s)
        edge.check_telemetry(self.telemetry, self.period_s)
        self.cycle_index = -1
        self._watchdog_missed = False
        self._last_law_a = 0.0
        self._last_law_t_s = -math.inf  # the sample time of the law's last run [s]
        self.final: tuple[DaemonState, FaultCode] | None = None  #: state and fault when the shutdown began
        self.state_changed = False
        self.internal_error = ""
        self.fresh_bits = 0
        self.law_ran = False
        self.position_m = self.p1_pa = self.p2_pa = self.supply_pa = 0.0
        self.encoder_fault = self.pressure_fault = False
        self.desired_m = self.error_m = math.nan
        self.velocity_mps = self.spool_m = self.current_a = 0.0

    # -- frames ---------------------------------------------------------------------------------
    sync_frame_id = property(lambda self: self.edge.sync_frame_id)
    valve_cmd_frame_id = property(lambda self: self.edge.command_frame_id)
    checkers = property(lambda self: self.intake.checkers, doc="frame ID -> the checker of each message received")

    def tx_frames(self) -> list[tuple[int, int]]:
        """``(frame_id, dlc)`` of every frame this core produces (the shell preallocates them)."""
        e = self.edge
        return [(e.sync_frame_id, e.sync_dlc), (e.command_frame_id, e.command_dlc),
                *((s.frame_id, s.codec.dlc) for s in self.telemetry.streams)]

    def on_frame(self, arbitration_id: int, data: bytes | bytearray, dlc: int, now_ns: int) -> None:
        """One received classic 11-bit data frame. Never raises; every outcome is counted."""
        self.intake.on_frame(arbitration_id, data, dlc, now_ns)

    def on_foreign_frame(self) -> None:
        """An error, remote or extended-ID frame (not part of the contract): counted, ignored."""
        self.intake.foreign_frames += 1

    samples_complete = property(lambda self: self.window.samples_complete)
    law_samples_complete = property(lambda self: self.window.law_samples_complete)
    sensors_seen = property(lambda self: self.window.sensors_seen, doc="a complete valid set of samples came")

    # -- the operator (the control socket) ------------------------------------------------------
    def submit_command(self, command: int, trajectory: int = 0, target_m: float = 0.0, speed_mps: float = 0.0) -> int:
        """An operator command for the next compute (:meth:`OperatorSlot.submit`); its token."""
        return self.operator.submit(command, trajectory, target_m, speed_mps)

    taken_token = property(lambda self: self.operator.taken_token)
    taken_accepted = property(lambda self: self.operator.taken_accepted)
    operator_auth = property(lambda self: self.operator.auth)
    operator_frames_ignored = property(lambda self: self.operator.operator_frames_ignored)

    # -- the cycle ------------------------------------------------------------------------------
    def begin_cycle(self, cycle_index: int, now_ns: int) -> bytes:
        """Open cycle ``cycle_index``'s sample window; returns the SYNC payload to send now."""
        self.cycle_index = cycle_index
        self.window.begin(self.timebase.control_ns(cycle_index), now_ns)
        return self.edge.sync_payload(self.window)

    def sync_sent(self, now_ns: int) -> None:
        """The open cycle's SYNC went out at ``now_ns`` (the receive clock): a sample received
        before it answers an earlier SYNC (the CANopen edge's stale check)."""
        self.window.sync_ns = now_ns

    def warm_up(self, law_cycles: int = 64) -> int:
        """The whole cycle run on a throw-away core first (:func:`.warmup.warm_up`); law cycles run."""
        from .warmup import warm_up

        return warm_up(self, law_cycles)

    def compute(self, time: CycleTime) -> bytes:
        """Close the sample window, run estimators, law and supervisor; returns the valve command.

        ``time`` is the cycle's (:class:`TimeBase`): control time ``t_s`` of its samples, the
        horizon to the instant its command acts, its control-grid slot, the receive clock now.
        Never raises: an unexpected error trips the supervisor (INTERNAL_ERROR) and the fail-safe
        command is returned. The shell reports the send with :meth:`command_sent` (or sends the
        :meth:`hold_command` instead, when the command is too late for its SYNC).
        """
        self.window.close(time.t_s)
        self.outbox.clear()
        self.stats.cycles += 1
        self.edge.command_mark()
        try:
            return self._compute(time)
        except Exception as exc:  # noqa: BLE001 -- a bug must end in fail-safe, not a dead loop
            if not self.internal_error:
                self.internal_error = f"{type(exc).__name__}: {exc}"
            sup = self.supervisor
            sup.trip(FaultCode.INTERNAL_ERROR)
            try:  # take the trip now, so that the next cycle does not run the failing code again
                self.inputs.output_current_a = math.nan
                sup.update(time.now_ns, self.inputs)
            except Exception:  # noqa: BLE001 -- the supervisor itself failed: fail-safe regardless
                pass
            self.planner.disengage()
            self.ledger.note(0.0)
            self.current_a = 0.0
            self.state_changed = True
            self.outbox.clear()
            return self.ledger.failsafe()

    def _compute(self, time: CycleTime) -> bytes:
        inp, sup, w = self.inputs, self.supervisor, self.window
        # -- samples, the operator's command -> the supervisor's inputs -----------------------
        self.fresh_bits = w.to_supervisor(inp)
        inp.e2e_errors_total = self.intake.e2e_errors + w.duplicate_samples  # rejections, losses, two answers
        self.encoder_fault, self.pressure_fault = inp.encoder_fault, inp.pressure_fault
        position_m = self.position_m = w.position_m
        self.p1_pa, self.p2_pa, self.supply_pa = w.p1_pa, w.p2_pa, w.supply_pa
        op = self.operator
        op.take(inp)
        op.update_auth(time.now_ns)
        # -- state estimate ---------------------------------------------------------------------
        acted_a, acting_a = self.ledger.advance()
        t_s = time.t_s
        velocity_mps, spool_m, dt_s = self.estimate.update(t_s, w, acted_a, acting_a)
        self.velocity_mps, self.spool_m = velocity_mps, spool_m
        cm = self.condition
        if cm is not None:  # stored here, run by after_command(): not on the path to VALVE_CMD
            nan = math.nan
            enc, pres = w.enc_fresh, w.pres_fresh
            cm.note(int(t_s * 1e9 + 0.5), position_m if enc else nan,
                    self.estimate.observer_velocity_mps if enc else nan,
                    w.p1_pa if pres else nan, w.p2_pa if pres else nan, w.supply_pa if pres else nan,
                    acted_a, acting_a, w.spool_m if w.vs_fresh else nan)
        # -- the law, while the valve drives our current ----------------------------------------
        law_ran = False
        u_a = 0.0
        if sup.state == DaemonState.TRACKING and sup.drive:
            if not self.planner.engaged:
                self._last_law_a = 0.0
            load_pressure_pa = w.p1_pa - w.p2_pa
            if (w.enc_fresh and w.pres_fresh and self.planner.engaged
                    and t_s - self._last_law_t_s > RESYNC_GAP_PERIODS * self.period_s):
                self.planner.resync(t_s, self.controller, position_m, velocity_mps, load_pressure_pa, spool_m)
            ref = self.planner.reference(t_s, self.controller, position_m, velocity_mps, load_pressure_pa, spool_m,
                                         acting_a)
            self.desired_m = ref[0]
            if w.enc_fresh and w.pres_fresh:
                u_a = self.controller.step(position_m, velocity_mps, load_pressure_pa, spool_m, ref, dt_s,
                                           time.horizon_s)
                self._last_law_a = u_a
                self._last_law_t_s = t_s
                law_ran = True
                self.error_m = e = position_m - ref[0]
                if self.frozen_encoder.update(position_m, acted_a):  # a stuck encoder: SAFE this cycle
                    sup.trip(FaultCode.ENCODER_FROZEN)
            else:
                # a lost sample: hold the last command (zero-order hold over the gap) rather than
                # run the law, and adapt, on stale data; the supervisor bounds the gap
                u_a = self._last_law_a
                self.stats.held_cycles += 1
                e = math.nan
            self.stats.tracking(e)
            if w.pres_fresh and self.frozen_pressure.update(w.p1_pa, w.p2_pa, spool_m):
                sup.trip(FaultCode.PRESSURE_FROZEN)  # a stuck transducer: SAFE this cycle
            if w.pres_fresh and self.overload.update(w.p1_pa, w.p2_pa, w.supply_pa):
                sup.trip(FaultCode.OVERLOAD)  # a load the axis cannot hold: SAFE this cycle
        else:
            self.planner.disengage()
            self.frozen_encoder.reset()
            self.frozen_pressure.reset()
            self.overload.reset()
            self.desired_m = position_m
            self.error_m = 0.0
            if sup.state == DaemonState.JOG:
                u_a = self._jog(position_m, acted_a)
        if sup.state != DaemonState.JOG:
            inp.jog_done = False
            self.frozen_encoder_jog.reset()
        self.law_ran = law_ran
        # -- the devices' own supervision, the supervisor -> the valve command ------------------
        inp.output_current_a = u_a
        inp.watchdog_missed = self._watchdog_missed
        self._watchdog_missed = False
        fault = self.edge.supervise(time.control_ns)
        if fault is not None:
            sup.trip(fault)
        op.before_update(sup)
        sup.update(time.now_ns, inp)
        op.after_update(sup)
        self.state_changed = sup.state_changed
        self.planner.note_selection()
        current_a = self.ledger.clamp(u_a, sup.drive)
        if not sup.drive:
            self.planner.disengage()
        self._watch_chattering(current_a, sup.drive)
        self.ledger.note(current_a)
        self.current_a = current_a
        self.stats.current(current_a)
        payload = self.ledger.encode(current_a)
        self._queue_telemetry(self.cycle_index)
        return payload

    def _jog(self, position_m: float, acted_a: float) -> float:
        """The JOG state's cycle: the jog law (:mod:`.jog`) on a fresh position, else the last
        current held; ``jog_done`` for the supervisor, JOG_TIMEOUT and a stuck encoder tripped."""
        sup, jog, w, inp = self.supervisor, self.jog, self.window, self.inputs
        if jog.seq != sup.jog_seq:
            jog.start(sup.jog_seq, position_m, sup.jog_target_m, sup.jog_speed_mps)
            self.frozen_encoder_jog.reset()
        self.desired_m = jog.reference_m
        if not w.enc_fresh:
            self.stats.held_cycles += 1
            return self._last_law_a if sup.drive else 0.0
        cfg = self.cfg.supervisor
        u_a = jog.step(position_m, sup.drive, cfg.position_min_m, cfg.position_max_m)
        self._last_law_a = u_a
        self.error_m = position_m - jog.reference_m
        inp.jog_done = jog.done
        if jog.timed_out:
            sup.trip(FaultCode.JOG_TIMEOUT)
        elif sup.drive and self.frozen_encoder_jog.update(position_m, acted_a):
            sup.trip(FaultCode.ENCODER_FROZEN)
        return u_a

    def _watch_chattering(self, current_a: float, drive: bool) -> None:
        """The chattering monitor on the command sent (while it drives the valve)."""
        mon = self.chattering
        if not drive:
            self.chattering_started = False
            if mon.flips or mon.warning:
                mon.reset()
            return
        self.chattering_started = mon.update(current_a)
        if mon.warning and self._chattering_safe:
            self.supervisor.trip(FaultCode.CHATTERING)  # taken at the next update

    def _queue_telemetry(self, k: int) -> None:
        tm, out, sup = self.telemetry, self.outbox, self.supervisor
        if tm.tracking.due(k):
            out.append((tm.tracking.frame_id, tm.encode_tracking(self.desired_m, self.error_m)))
        if tm.theta.due(k):
            out.append((tm.theta.frame_id, tm.encode_theta(self.controller.theta_hat)))
        cm = self.condition
        if tm.status.due(k):
            out.append((tm.status.frame_id, tm.encode_status(
                sup.state, self._controller_id, sup.trajectory, sup.fault, self.stats.deadline_misses_reported,
                self.stats.take_max_cycle_s(), 1 if self.operator.auth_alarm else 0,
                1 if cm is not None and cm.latched else 0, 1 if self.chattering.warning else 0)))
        if tm.heartbeat.due(k):
            out.append((tm.heartbeat.frame_id, tm.encode_heartbeat(self.edge.heartbeat_state(sup.state))))
        ea = tm.estimates_a
        if ea is not None and cm is not None:
            if ea.due(k):
                out.append((ea.frame_id, tm.encode_estimates_a(cm.valid_bits, cm.mass_kg, cm.bulk_modulus_pa,
                                                               cm.leakage_m5_per_n_s)))
            eb = tm.estimates_b
            if eb is not None and eb.due(k):
                out.append((eb.frame_id, tm.encode_estimates_b(int(cm.active), cm.friction_n, cm.coulomb_n,
                                                               cm.excitation_codes)))

    def after_command(self) -> None:
        """After the shell sent this cycle's valve command: the physical-parameter estimator's
        update on this cycle's samples, the condition monitor every 100th cycle (warnings only:
        never a SAFE). Never raises: an error stops the estimator (logged once by the shell from
        :attr:`condition_error`), never the control."""
        cm = self.condition
        if cm is None:
            return
        try:
            cm.after_command()
        except Exception as exc:  # noqa: BLE001 -- a monitoring bug must not stop the control
            self.condition_error = f"{type(exc).__name__}: {exc}"
            self.condition = None

    condition_error = ""  #: why the estimator was stopped (an unexpected error), else ""

    # -- the shell's reports --------------------------------------------------------------------
    def loop_watchdog_miss(self) -> None:
        """The shell found this cycle starting later than the loop watchdog allows."""
        self._watchdog_missed = True

    def note_cycle_timing(self, cycle_ns: int) -> None:
        """The cycle just finished took ``cycle_ns`` (SYNC sent -> command sent), for TELEM_STATUS."""
        self.stats.cycle_time(cycle_ns)

    def command_sent(self, ok: bool, error: str = "") -> None:
        """The shell's send of the valve command: done, or refused by the bus (``error``) -- then
        withheld; a few refusals in a row: the valve is no longer commanded, SAFE latches."""
        if self.ledger.sent(ok):
            if not self.internal_error:
                self.internal_error = f"VALVE_CMD not sent: {error}"
            self.supervisor.trip(FaultCode.INTERNAL_ERROR)

    command_drives = property(lambda self: self.ledger.drives, doc="the last command drives the valve")
    withheld_commands = property(lambda self: self.ledger.withheld_commands)

    def hold_command(self) -> bytes:
        """This cycle's command is too late for its SYNC: withheld; the hold to send instead."""
        return self.ledger.hold()

    def repeat_command(self) -> bytes:
        """The last command again (dropped slots: it keeps the valve's command timeout fed)."""
        return self.ledger.repeat()

    def failsafe_payload(self) -> bytes:
        """The valve command with Enable 0, FailSafe 1, current 0."""
        return self.ledger.failsafe()

    def begin_shutdown(self) -> None:
        """Stop: :attr:`outbox` holds the fail-safe command (and what the profile's devices need
        with it), a last TELEM_STATUS and a stopping heartbeat. The summary keeps the state and
        fault of the last control cycle."""
        sup, tm, out = self.supervisor, self.telemetry, self.outbox
        if self.final is None:
            self.final = (sup.state, sup.fault)
        sup.trip(FaultCode.SHUTDOWN)
        self.planner.disengage()
        self.current_a = 0.0
        out.clear()
        out.append((self.edge.command_frame_id, self.ledger.failsafe()))
        self.edge.shutdown_frames(out, self.window)
        # The trip takes effect at the next update, which never comes: report what the fail-safe
        # command means now (SAFE, SHUTDOWN unless an earlier fault is already latched), so a log's
        # last status does not read TRACKING after the valve was commanded to its fail-safe.
        safe = sup.state == DaemonState.SAFE
        out.append((tm.status.frame_id, tm.encode_status(
            DaemonState.SAFE, self._controller_id, sup.trajectory, sup.fault if safe else FaultCode.SHUTDOWN,
            self.stats.deadline_misses_reported, self.stats.max_cycle_ns * 1e-9,
            1 if self.operator.auth_alarm else 0)))
        out.append((tm.heartbeat.frame_id, tm.encode_heartbeat(self.edge.heartbeat_stopping)))

    # -- reporting ------------------------------------------------------------------------------
    in_safe = property(lambda self: self.supervisor.state == DaemonState.SAFE)
    cycles = property(lambda self: self.stats.cycles)

    def status_text(self) -> str:
        """One line for ``STATUS=`` and the log: state, fault, law, trajectory."""
        return report.status_text(self)

    def summary(self) -> dict:
        """The run summary (:func:`.report.summary`)."""
        return report.summary(self)
