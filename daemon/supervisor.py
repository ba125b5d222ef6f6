"""The daemon's supervisor: a pure state machine over sensor freshness, faults and operator commands.

States (:class:`hydrarc.dbc.DaemonState`, sent in TELEM_STATUS_State)::

    INIT -> WAIT_SENSORS -> READY -> TRACKING
                 |            |         |
                 +------------+---------+--> SAFE --(RESET with valid sensors)--> READY
                                                  |  ^
                     (JOG: only a position limit) |  | (any fault, DISABLE)
                                                  v  |
                                                  JOG --(back inside, at the target)--> READY

The machine is the table :data:`TRANSITIONS` ``(state, event) -> next state``. Each
:meth:`Supervisor.update` derives the events of the cycle from :class:`SupervisorInputs`, in the
priority order of :data:`EVENT_PRIORITY`, and takes the first one that has a row for the current
state: at most one transition per cycle, so every intermediate state lasts at least one cycle
(the valve command's Enable bit is 0 in each of them).

SAFE latches the *first* fault (:class:`hydrarc.dbc.FaultCode`) until an operator RESET, which
is accepted only when the sensors are valid and no fault condition of READY is active. Which
fault conditions are watched depends on the state (:data:`ARMED_FAULTS`): in WAIT_SENSORS the
daemon waits as long as it takes for the sensors (a missing one is no fault yet), in READY and
TRACKING every sensor, limit and bus fault counts, and in TRACKING also the valve's refusal to
stay ENABLED and a non-finite controller output.

JOG is the operator's way out of SAFE when the axis stands outside the soft limits (it coasted
there after a fail-safe; RESET is refused while POSITION_LIMIT holds): an operator JOG is taken
in SAFE when the sensors are valid and no READY fault condition but POSITION_LIMIT is active, the
target is inside the soft limits and the axis within ``jog_overtravel_m`` beyond them. It clears
the latched fault as a RESET does; the core then moves the axis with its slow, current-limited
jog law (:mod:`hydrarc.daemon.cycle.jog`) and reports ``jog_done`` once it stands at the target,
which makes READY. In JOG every READY fault counts but the position limit, which is watched
``jog_overtravel_m`` further out, as are the valve's refusal to stay ENABLED and a non-finite
output: any of them, or a DISABLE, is SAFE again.

Valve command (docs/interfaces.md, valve driver semantics): ``command_failsafe`` is 1 in INIT and
SAFE. ``valve_enable`` is 1 only in TRACKING and JOG, and only after ``enable_low_cycles`` consecutive
commands with Enable 0 and FailSafe 0: the driver leaves FAILSAFE or DISABLED only on a rising
edge of Enable after valid commands resumed, and several low frames make the edge survive a lost
frame.

Pure: no clock, no bus; ``now_ns`` is an argument, kept only to time-stamp transitions. The loop
calls :meth:`Supervisor.update` once per cycle, after the control law and before VALVE_CMD::

    sup = Supervisor(SupervisorConfig(...))
    inputs = SupervisorInputs()           # one mutable record, updated in place every cycle
    ...
    inputs.encoder_age_cycles = ...; inputs.output_current_a = i_a; ...
    state = sup.update(now_ns, inputs)    # consumes inputs.command (set back to NONE)
    current_a = i_a if sup.drive else 0.0
    VALVE_CMD: Enable = sup.valve_enable, FailSafe = sup.command_failsafe, Current = current_a
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

from hydrarc.config import spec
from hydrarc.dbc.enums import DaemonState, FaultCode, OperatorCommand, TrajectoryId, ValveState

__all__ = [
    "SupervisorConfig", "SupervisorInputs", "Supervisor", "Event", "TRANSITIONS", "EVENT_PRIORITY",
    "ARMED_FAULTS", "FAULT_PRIORITY", "NEVER",
]

#: Age [cycles] meaning "never received" (any timeout is shorter).
NEVER = 1 << 62

S = DaemonState
F = FaultCode


class Event(IntEnum):
    """What can happen in one cycle (derived from :class:`SupervisorInputs`)."""

    START = 0          #: the first update
    FAULT = 1          #: a fault condition armed in the current state holds (or :meth:`Supervisor.trip`)
    DISABLE = 2        #: operator DISABLE
    RESET = 3          #: operator RESET, sensors valid and no READY fault condition active
    ENABLE = 4         #: operator ENABLE, or ``auto_enable`` in READY
    SENSORS_VALID = 5  #: every sensor fresh and unfaulted, valve driver not in FAULT
    JOG = 6            #: operator JOG in SAFE, only a position limit active, target inside the limits
    JOG_DONE = 7       #: the jog stands at its target (``SupervisorInputs.jog_done``)


#: The state machine: ``(state, event) -> next state``. Anything not listed leaves the state as it is.
TRANSITIONS: dict[tuple[DaemonState, Event], DaemonState] = {
    (S.INIT, Event.START): S.WAIT_SENSORS,
    (S.INIT, Event.FAULT): S.SAFE,
    (S.INIT, Event.DISABLE): S.SAFE,
    (S.WAIT_SENSORS, Event.FAULT): S.SAFE,
    (S.WAIT_SENSORS, Event.DISABLE): S.SAFE,
    (S.WAIT_SENSORS, Event.SENSORS_VALID): S.READY,
    (S.READY, Event.FAULT): S.SAFE,
    (S.READY, Event.DISABLE): S.SAFE,
    (S.READY, Event.ENABLE): S.TRACKING,
    (S.TRACKING, Event.FAULT): S.SAFE,
    (S.TRACKING, Event.DISABLE): S.SAFE,
    (S.SAFE, Event.RESET): S.READY,
    (S.SAFE, Event.JOG): S.JOG,
    (S.JOG, Event.FAULT): S.SAFE,
    (S.JOG, Event.DISABLE): S.SAFE,
    (S.JOG, Event.JOG_DONE): S.READY,
}

#: Order in which the events of one cycle are tried: a fault wins over any command.
EVENT_PRIORITY: tuple[Event, ...] = (Event.FAULT, Event.DISABLE, Event.RESET, Event.JOG, Event.ENABLE,
                                     Event.JOG_DONE, Event.SENSORS_VALID, Event.START)

#: Order in which simultaneous fault conditions are reported: causes before consequences (a bus
#: flooded with bad frames makes sensors time out; limits are judged on fresh data only).
FAULT_PRIORITY: tuple[FaultCode, ...] = (
    F.WATCHDOG, F.E2E_BUDGET, F.ENCODER_TIMEOUT, F.PRESSURE_TIMEOUT, F.VALVE_STATUS_TIMEOUT,
    F.SENSOR_FAULT, F.VALVE_FAULT, F.VALVE_FAILSAFE, F.NONFINITE_OUTPUT, F.POSITION_LIMIT,
    F.PRESSURE_LIMIT,
)

_READY_FAULTS = frozenset({
    F.WATCHDOG, F.E2E_BUDGET, F.ENCODER_TIMEOUT, F.PRESSURE_TIMEOUT, F.VALVE_STATUS_TIMEOUT,
    F.SENSOR_FAULT, F.VALVE_FAULT, F.POSITION_LIMIT, F.PRESSURE_LIMIT,
})

#: what must be clear for a JOG out of SAFE: every READY condition but the position limit
_JOG_ENTRY_FAULTS = _READY_FAULTS - {F.POSITION_LIMIT}

#: Fault conditions watched in each state (in JOG, POSITION_LIMIT at the widened jog limits).
ARMED_FAULTS: dict[DaemonState, frozenset[FaultCode]] = {
    S.INIT: frozenset(),
    S.WAIT_SENSORS: frozenset({F.WATCHDOG, F.E2E_BUDGET, F.VALVE_FAULT}),
    S.READY: _READY_FAULTS,
    S.TRACKING: _READY_FAULTS | {F.VALVE_FAILSAFE, F.NONFINITE_OUTPUT},
    S.SAFE: frozenset(),
    S.JOG: _READY_FAULTS | {F.VALVE_FAILSAFE, F.NONFINITE_OUTPUT},
}


@dataclass(frozen=True)
class SupervisorConfig:
    """Supervisor limits and timeouts (``supervisor:`` section of the daemon config). Cycles are
    control periods (1 ms by default)."""

    # doc=: help texts that nothing reads or shows (the config reference is this source), hence
    # "no mutate" on their own lines; the defaults and bounds beside them are tested.
    # 12: the loop watchdog's 10 ms plus the first answer of a node after its own silence, which
    # comes up to a period late (a stalled node integrates the periods it missed before it can
    # sample at the newest SYNC), plus one for that catch-up: a node silent through a host stall
    # shorter than the watchdog is ridden through (issue 19); a dead sensor trips 12 ms after its
    # last sample (2 ms later than with 10)
    sensor_timeout_cycles: int = spec(
        12, ge=1,
        doc="ENCODER/PRESSURE older than this -> *_TIMEOUT [cycles]",  # pragma: no mutate
    )
    valve_status_timeout_cycles: int = spec(
        20, ge=1,
        doc="VALVE_STATUS (every 5th cycle) older than this -> VALVE_STATUS_TIMEOUT [cycles]",  # pragma: no mutate
    )
    e2e_window_cycles: int = spec(
        1000, ge=1,
        doc="sliding window of the E2E error budget [cycles]",  # pragma: no mutate
    )
    e2e_budget: int = spec(
        10, ge=0,
        doc="E2E errors (rejected + lost frames) allowed in the window; more -> E2E_BUDGET",  # pragma: no mutate
    )
    # |limit| < 1 m: beyond any stroke this axis has, a limit there would silently disarm the check
    position_min_m: float = spec(
        -0.17, gt=-1.0, lt=1.0,
        doc="soft limit: position below -> POSITION_LIMIT [m]",  # pragma: no mutate
    )
    position_max_m: float = spec(
        0.17, gt=-1.0, lt=1.0,
        doc="soft limit: position above -> POSITION_LIMIT [m]",  # pragma: no mutate
    )
    pressure_max_pa: float = spec(
        13.5e6, gt=0.0,
        doc="P1, P2 or PS above -> PRESSURE_LIMIT [Pa]",  # pragma: no mutate
    )
    supply_min_pa: float = spec(
        6.0e6, ge=0.0,
        doc="PS below (supply lost) -> PRESSURE_LIMIT [Pa]",  # pragma: no mutate
    )
    enable_low_cycles: int = spec(
        3, ge=1,
        doc="commands with Enable 0 before Enable 1 (the driver's rising edge) [cycles]",  # pragma: no mutate
    )
    valve_enable_grace_cycles: int = spec(  # >= 2: it must exceed valve_status_timeout_cycles >= 1
        25, ge=2,
        doc="after Enable 1, the driver must report ENABLED within [cycles]",  # pragma: no mutate
    )
    jog_overtravel_m: float = spec(
        0.01, ge=0.0, le=0.1,
        doc="JOG: taken with the axis at most this far beyond a soft limit, and SAFE (POSITION_LIMIT) "
            "if it goes further [m]",  # pragma: no mutate
    )
    auto_enable: bool = False  #: READY -> TRACKING without an operator ENABLE (demos, tests)

    def __post_init__(self) -> None:
        if not self.position_min_m < self.position_max_m:
            raise ValueError("position_min_m must be below position_max_m")
        if not self.supply_min_pa < self.pressure_max_pa:
            raise ValueError("supply_min_pa must be below pressure_max_pa")
        if not self.valve_enable_grace_cycles > self.valve_status_timeout_cycles:
            # a VALVE_STATUS still counted as fresh must have been sent after the enable edge
            raise ValueError("valve_enable_grace_cycles must exceed valve_status_timeout_cycles")


@dataclass(slots=True)
class SupervisorInputs:
    """What the loop knows at one cycle; one record, updated in place (no per-cycle allocation).

    Ages count cycles since the last *accepted* frame of the message (0 = this cycle, ``NEVER``
    before the first). Values are those of the last accepted frames.
    """

    encoder_age_cycles: int = NEVER
    pressure_age_cycles: int = NEVER
    valve_status_age_cycles: int = NEVER
    #: cumulative E2E errors of all received messages (rejections + lost frames), monotonic
    e2e_errors_total: int = 0
    encoder_fault: bool = False          #: ENCODER_Fault
    pressure_fault: bool = False         #: PRESSURE_Fault
    valve_state: int = ValveState.INIT   #: VALVE_STATUS_State
    position_m: float = 0.0              #: ENCODER_Position
    p1_pa: float = 0.0
    p2_pa: float = 0.0
    supply_pa: float = 0.0               #: PRESSURE_PS
    output_current_a: float = 0.0        #: the controller's output this cycle (NaN/inf -> fault)
    watchdog_missed: bool = False        #: the loop started this cycle later than its watchdog
    #: operator command received this cycle (OperatorCommand); update() sets it back to NONE
    command: int = OperatorCommand.NONE
    command_trajectory: int = TrajectoryId.HOLD  #: OPERATOR_CMD_Trajectory, for TRAJECTORY
    command_target_m: float = 0.0                #: OPERATOR_CMD_Target, for TARGET and JOG
    command_speed_mps: float = 0.0               #: the jog's speed (control socket); 0: the configured one
    jog_done: bool = False                       #: the core's jog stands at its target (JOG -> READY)


class Supervisor:
    """The daemon's state machine (see the module docstring and ``docs/daemon.md``).

    Attributes (read after :meth:`update`)
    --------------------------------------
    state : DaemonState
    fault : FaultCode
        The latched first fault: NONE outside SAFE; in SAFE the cause of entering it (the
        operator's DISABLE is OPERATOR_DISABLE), kept until the RESET.
    fault_ns : int | None
        ``now_ns`` of the update that latched :attr:`fault`.
    state_changed : bool
        True when this update changed the state (the loop re-initialises the trajectory
        filter and the controller on entering TRACKING).
    trajectory, target_m, selection_seq
        The operator's selection; ``selection_seq`` increments on every accepted TRAJECTORY or
        TARGET command.
    jog_target_m, jog_speed_mps, jog_seq
        The accepted JOG's target [m] and speed [m/s] (0: the configured one); ``jog_seq``
        increments on every accepted JOG.
    commands_accepted, commands_refused : int
        Operator commands acted upon / refused (ENABLE outside READY, RESET while unsafe, a target
        outside the soft limits, an unknown command or trajectory).
    e2e_errors_in_window : int
    """

    __slots__ = ("config", "state", "fault", "fault_ns", "state_since_ns", "state_changed",
                 "trajectory", "target_m", "selection_seq", "commands_accepted", "commands_refused",
                 "e2e_errors_in_window", "jog_target_m", "jog_speed_mps", "jog_seq", "_window", "_window_pos",
                 "_last_e2e_total", "_low_count",
                 "_enabled_cycles", "_tripped", "_enable_out", "_failsafe_out")

    def __init__(self, config: SupervisorConfig, trajectory: TrajectoryId = TrajectoryId.HOLD,
                 target_m: float = 0.0) -> None:
        self.config = config
        self.state = S.INIT
        self.fault = F.NONE
        self.fault_ns: int | None = None
        self.state_since_ns: int | None = None
        self.state_changed = False
        self.trajectory = TrajectoryId(trajectory)
        self.target_m = float(target_m)
        self.selection_seq = 0
        self.commands_accepted = 0
        self.commands_refused = 0
        self.e2e_errors_in_window = 0
        self.jog_target_m = 0.0
        self.jog_speed_mps = 0.0
        self.jog_seq = 0
        self._window = [0] * config.e2e_window_cycles  # per-cycle E2E errors, ring buffer
        self._window_pos = 0
        self._last_e2e_total: int | None = None
        self._low_count = 0        # consecutive commands sent with Enable 0 and FailSafe 0
        self._enabled_cycles = 0   # cycles with Enable 1 in this TRACKING episode
        self._tripped = F.NONE     # fault requested by trip(), taken at the next update
        self._enable_out = 0       # VALVE_CMD bits decided by the last update
        self._failsafe_out = 1

    # -- outputs for VALVE_CMD -------------------------------------------------------------

    @property
    def command_failsafe(self) -> int:
        """VALVE_CMD_FailSafe for the command after the last update: 1 in INIT and SAFE."""
        return self._failsafe_out

    @property
    def valve_enable(self) -> int:
        """VALVE_CMD_Enable for the command after the last update: 1 in TRACKING once
        ``enable_low_cycles`` commands with Enable 0 and FailSafe 0 were sent before it."""
        return self._enable_out

    @property
    def drive(self) -> bool:
        """True when VALVE_CMD_Current should carry the controller's output (else 0)."""
        return self.valve_enable == 1

    # -- inputs ----------------------------------------------------------------------------

    def trip(self, code: FaultCode) -> None:
        """Force SAFE with ``code`` at the next :meth:`update` (SHUTDOWN, INTERNAL_ERROR; any state)."""
        if self._tripped == F.NONE:
            self._tripped = FaultCode(code)

    def update(self, now_ns: int, inputs: SupervisorInputs) -> DaemonState:
        """Advance one control cycle; returns the new :attr:`state`. Consumes ``inputs.command``."""
        cfg = self.config
        if self.state_since_ns is None:
            self.state_since_ns = now_ns
        self._account_e2e(inputs.e2e_errors_total)
        command = inputs.command
        inputs.command = OperatorCommand.NONE

        state = self.state
        tripped = self._tripped
        self._tripped = F.NONE  # consumed: in SAFE a trip adds nothing to the latched fault
        fault = tripped if tripped != F.NONE else self._first_fault(inputs, ARMED_FAULTS[state])
        sensors_valid = self._sensors_valid(inputs)

        event = None
        for candidate in EVENT_PRIORITY:
            if candidate == Event.FAULT:
                happened = fault != F.NONE
            elif candidate == Event.DISABLE:
                happened = command == OperatorCommand.DISABLE
            elif candidate == Event.RESET:
                happened = (command == OperatorCommand.RESET and sensors_valid
                            and tripped == F.NONE
                            and self._first_fault(inputs, _READY_FAULTS) == F.NONE)
            elif candidate == Event.JOG:
                happened = (command == OperatorCommand.JOG and state == S.SAFE and sensors_valid
                            and tripped == F.NONE and self._jog_allowed(inputs))
            elif candidate == Event.JOG_DONE:
                happened = inputs.jog_done
            elif candidate == Event.ENABLE:
                happened = command == OperatorCommand.ENABLE or (cfg.auto_enable and state == S.READY)
            elif candidate == Event.SENSORS_VALID:
                happened = sensors_valid
            else:  # START
                happened = True
            if happened and (state, candidate) in TRANSITIONS:
                event = candidate
                break

        if command != OperatorCommand.NONE:
            self._handle_command(command, inputs, event)

        new_state = TRANSITIONS[(state, event)] if event is not None else state
        self.state_changed = new_state != state
        if self.state_changed:
            if new_state == S.SAFE:
                if self.fault == F.NONE:  # latch the first fault only
                    self.fault = fault if event == Event.FAULT else F.OPERATOR_DISABLE
                    self.fault_ns = now_ns
            elif state == S.SAFE:      # RESET
                self.fault = F.NONE
                self.fault_ns = None
            self.state = new_state
            self.state_since_ns = now_ns
            self._enabled_cycles = 0
        self._account_valve_command()
        return self.state

    # -- internals -------------------------------------------------------------------------

    def _account_e2e(self, total: int) -> None:
        last = self._last_e2e_total
        delta = 0 if last is None else max(0, total - last)
        self._last_e2e_total = total
        w = self._window
        pos = self._window_pos
        self.e2e_errors_in_window += delta - w[pos]
        w[pos] = delta
        self._window_pos = pos + 1 if pos + 1 < len(w) else 0

    def _account_valve_command(self) -> None:
        """Decide the Enable/FailSafe bits of the command sent after this update and count them
        (the driver's rising edge needs ``enable_low_cycles`` low commands first)."""
        state = self.state
        failsafe = 1 if state == S.INIT or state == S.SAFE else 0
        enable = 1 if ((state == S.TRACKING or state == S.JOG) and not failsafe
                       and self._low_count >= self.config.enable_low_cycles) else 0
        self._failsafe_out = failsafe
        self._enable_out = enable
        if failsafe:
            self._low_count = 0
        elif enable:
            self._enabled_cycles += 1
        else:
            self._low_count += 1

    def _sensors_valid(self, i: SupervisorInputs) -> bool:
        cfg = self.config
        return (i.encoder_age_cycles <= cfg.sensor_timeout_cycles
                and i.pressure_age_cycles <= cfg.sensor_timeout_cycles
                and i.valve_status_age_cycles <= cfg.valve_status_timeout_cycles
                and not i.encoder_fault and not i.pressure_fault
                and i.valve_state != ValveState.FAULT)

    def _jog_allowed(self, i: SupervisorInputs) -> bool:
        """A JOG's conditions but the command: no READY fault but the position limit, the target
        inside the soft limits, the axis within the jog's overtravel."""
        cfg = self.config
        t, x, over = i.command_target_m, i.position_m, cfg.jog_overtravel_m
        return (self._first_fault(i, _JOG_ENTRY_FAULTS) == F.NONE
                and math.isfinite(t) and cfg.position_min_m <= t <= cfg.position_max_m
                and cfg.position_min_m - over <= x <= cfg.position_max_m + over
                and math.isfinite(i.command_speed_mps) and i.command_speed_mps >= 0.0)

    def _first_fault(self, i: SupervisorInputs, armed: frozenset) -> FaultCode:
        """The highest-priority active fault condition among ``armed`` (NONE if none).

        Straight-line in :data:`FAULT_PRIORITY` order (a test checks the order): this runs every
        cycle.
        """
        if not armed:
            return F.NONE
        cfg = self.config
        timeout = cfg.sensor_timeout_cycles
        encoder_fresh = i.encoder_age_cycles <= timeout
        pressure_fresh = i.pressure_age_cycles <= timeout
        status_fresh = i.valve_status_age_cycles <= cfg.valve_status_timeout_cycles
        if i.watchdog_missed and F.WATCHDOG in armed:
            return F.WATCHDOG
        if self.e2e_errors_in_window > cfg.e2e_budget and F.E2E_BUDGET in armed:
            return F.E2E_BUDGET
        if not encoder_fresh and F.ENCODER_TIMEOUT in armed:
            return F.ENCODER_TIMEOUT
        if not pressure_fresh and F.PRESSURE_TIMEOUT in armed:
            return F.PRESSURE_TIMEOUT
        if not status_fresh and F.VALVE_STATUS_TIMEOUT in armed:
            return F.VALVE_STATUS_TIMEOUT
        if ((encoder_fresh and i.encoder_fault) or (pressure_fresh and i.pressure_fault)) \
                and F.SENSOR_FAULT in armed:
            return F.SENSOR_FAULT
        if status_fresh:
            if i.valve_state == ValveState.FAULT and F.VALVE_FAULT in armed:
                return F.VALVE_FAULT
            # once the driver had time to see the rising edge, anything but ENABLED is a
            # fall-back to fail-safe (or a refused enable)
            if (self._enabled_cycles >= cfg.valve_enable_grace_cycles
                    and i.valve_state != ValveState.ENABLED and F.VALVE_FAILSAFE in armed):
                return F.VALVE_FAILSAFE
        if not math.isfinite(i.output_current_a) and F.NONFINITE_OUTPUT in armed:
            return F.NONFINITE_OUTPUT
        lo, hi = cfg.position_min_m, cfg.position_max_m
        if self.state == S.JOG:  # the jog starts outside: only further out is a fault
            lo, hi = lo - cfg.jog_overtravel_m, hi + cfg.jog_overtravel_m
        if encoder_fresh and not (lo <= i.position_m <= hi) and F.POSITION_LIMIT in armed:
            return F.POSITION_LIMIT
        pmax = cfg.pressure_max_pa
        if pressure_fresh and not (i.p1_pa <= pmax and i.p2_pa <= pmax
                                   and cfg.supply_min_pa <= i.supply_pa <= pmax) \
                and F.PRESSURE_LIMIT in armed:
            return F.PRESSURE_LIMIT
        return F.NONE

    def _handle_command(self, command: int, i: SupervisorInputs, event: Event | None) -> None:
        cfg = self.config
        ok = False
        if command == OperatorCommand.TRAJECTORY:
            try:
                self.trajectory = TrajectoryId(i.command_trajectory)
            except ValueError:
                pass
            else:
                self.selection_seq += 1
                ok = True
        elif command == OperatorCommand.TARGET:
            t = i.command_target_m
            if math.isfinite(t) and cfg.position_min_m <= t <= cfg.position_max_m:
                self.target_m = float(t)
                self.selection_seq += 1
                ok = True
        elif command == OperatorCommand.DISABLE:
            ok = True  # always honoured: SAFE, or already SAFE/INIT
        elif command == OperatorCommand.RESET:
            ok = event == Event.RESET
        elif command == OperatorCommand.ENABLE:
            ok = event == Event.ENABLE or self.state == S.TRACKING
        elif command == OperatorCommand.JOG:
            ok = event == Event.JOG
            if ok:
                self.jog_target_m = float(i.command_target_m)
                self.jog_speed_mps = float(i.command_speed_mps)
                self.jog_seq += 1
        if ok:
            self.commands_accepted += 1
        else:
            self.commands_refused += 1
