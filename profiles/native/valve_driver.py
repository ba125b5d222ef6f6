"""The valve driver's state machine (emulated, and the reference for a real driver).

Pure: the caller passes ``now_ns`` (any monotonic time base: emulator time in lock-step, wall
time in real time) and the outcome of the E2E check of each VALVE_CMD frame. Semantics
(``docs/interfaces.md``, the DBC comments of VALVE_CMD / VALVE_STATUS):

* when a command takes effect (``apply_mode``): ``on-sync`` (default; a CANopen synchronous
  RPDO) -- a valid command received after SYNC k is checked and latched on receipt and applied
  (Enable edge, current) at SYNC k+1 (:meth:`ValveDriver.on_sync`), the instant the next samples
  are taken; a later one in the same period replaces it. The safe direction never waits: a
  rejected frame or a FailSafe request acts on receipt and discards the latched command (it
  came before the fault). ``on-receipt`` -- every command acts when it arrives (an
  asynchronous driver);
* the commanded current is applied only in ENABLED (saturated at the rated current);
* FAILSAFE (coil current 0, spool to null or to the configured fail-safe offset) on: no valid
  command within ``command_timeout_s``, a command rejected by the E2E check (CRC, counter,
  DLC), or ``VALVE_CMD_FailSafe = 1``;
* FAILSAFE and DISABLED are left only on an explicit enable: a valid command with
  ``Enable = 0`` followed by a valid one with ``Enable = 1`` (a rising edge), both after the
  last rejected frame or fail-safe request;
* FAULT (a driver-internal fault, injected by a scenario) latches until the driver restarts;
* the causes of FAILSAFE/FAULT are latched in ``fault_bits`` until the next rising edge.

The transitions are the table :data:`TRANSITIONS` ``(state, event) -> state``; the event
classification and the latched bits are the only logic outside it.
"""

from __future__ import annotations

from enum import IntEnum

from hydrarc.dbc.checker import Reject
from hydrarc.dbc.enums import ValveFaultBit, ValveState
from hydrarc.emulator.config import ValveDriverConfig

__all__ = ["ValveDriverConfig", "ValveDriver", "Event", "TRANSITIONS", "ValveState", "ValveFaultBit"]


class Event(IntEnum):
    """Inputs of the state machine."""

    CMD_DISABLE = 0       #: valid command, Enable = 0
    CMD_ENABLE_EDGE = 1   #: valid command, Enable = 1, the previous valid one had Enable = 0
    CMD_ENABLE_HOLD = 2   #: valid command, Enable = 1, no rising edge
    CMD_FAILSAFE = 3      #: valid command with FailSafe = 1
    CMD_REJECTED = 4      #: a frame rejected by the E2E check
    TIMEOUT = 5           #: no valid command within the command timeout
    DRIVER_FAULT = 6      #: internal fault (scenario injection)


S, E = ValveState, Event
#: ``(state, event) -> next state``. Every pair is listed (a test checks completeness).
TRANSITIONS: dict[tuple[ValveState, Event], ValveState] = {
    (S.INIT, E.CMD_DISABLE): S.DISABLED,
    (S.INIT, E.CMD_ENABLE_EDGE): S.DISABLED,   # cannot occur (no previous command); safe choice
    (S.INIT, E.CMD_ENABLE_HOLD): S.DISABLED,   # needs Enable 0 -> 1 before driving
    (S.INIT, E.CMD_FAILSAFE): S.FAILSAFE,
    (S.INIT, E.CMD_REJECTED): S.FAILSAFE,
    (S.INIT, E.TIMEOUT): S.INIT,               # never commanded: nothing to time out
    (S.INIT, E.DRIVER_FAULT): S.FAULT,

    (S.DISABLED, E.CMD_DISABLE): S.DISABLED,
    (S.DISABLED, E.CMD_ENABLE_EDGE): S.ENABLED,
    (S.DISABLED, E.CMD_ENABLE_HOLD): S.DISABLED,
    (S.DISABLED, E.CMD_FAILSAFE): S.FAILSAFE,
    (S.DISABLED, E.CMD_REJECTED): S.FAILSAFE,
    (S.DISABLED, E.TIMEOUT): S.FAILSAFE,       # the commanding node vanished: report it
    (S.DISABLED, E.DRIVER_FAULT): S.FAULT,

    (S.ENABLED, E.CMD_DISABLE): S.DISABLED,
    (S.ENABLED, E.CMD_ENABLE_EDGE): S.ENABLED,
    (S.ENABLED, E.CMD_ENABLE_HOLD): S.ENABLED,
    (S.ENABLED, E.CMD_FAILSAFE): S.FAILSAFE,
    (S.ENABLED, E.CMD_REJECTED): S.FAILSAFE,
    (S.ENABLED, E.TIMEOUT): S.FAILSAFE,
    (S.ENABLED, E.DRIVER_FAULT): S.FAULT,

    (S.FAILSAFE, E.CMD_DISABLE): S.FAILSAFE,   # arms the rising edge
    (S.FAILSAFE, E.CMD_ENABLE_EDGE): S.ENABLED,
    (S.FAILSAFE, E.CMD_ENABLE_HOLD): S.FAILSAFE,
    (S.FAILSAFE, E.CMD_FAILSAFE): S.FAILSAFE,
    (S.FAILSAFE, E.CMD_REJECTED): S.FAILSAFE,
    (S.FAILSAFE, E.TIMEOUT): S.FAILSAFE,
    (S.FAILSAFE, E.DRIVER_FAULT): S.FAULT,
}
for _event in Event:  # FAULT is absorbing: it needs a driver restart (DBC comment)
    TRANSITIONS[(S.FAULT, _event)] = S.FAULT
del S, E, _event

#: Fault bit latched by an event that leads to FAILSAFE/FAULT.
_EVENT_BIT = {
    Event.CMD_FAILSAFE: ValveFaultBit.FAILSAFE_REQUESTED,
    Event.TIMEOUT: ValveFaultBit.COMMAND_TIMEOUT,
}
#: Fault bit of an E2E rejection reason.
REJECT_BIT: dict[int, ValveFaultBit] = {
    Reject.DLC: ValveFaultBit.COMMAND_DLC,
    Reject.CRC: ValveFaultBit.COMMAND_CRC,
    Reject.COUNTER_INVALID: ValveFaultBit.COMMAND_COUNTER,
    Reject.COUNTER_REPEAT: ValveFaultBit.COMMAND_COUNTER,
    Reject.COUNTER_JUMP: ValveFaultBit.COMMAND_COUNTER,
    Reject.RANGE: ValveFaultBit.COMMAND_DLC,       # malformed payload
    Reject.MALFORMED: ValveFaultBit.COMMAND_DLC,
}


class ValveDriver:
    """The driver: state, latched fault bits and what it drives.

    Parameters
    ----------
    config : ValveDriverConfig
    current_max_a : float
        Rated current [A]; commands are saturated to it.

    Outputs (read after each input): ``state`` (:class:`ValveState`), ``fault_bits`` (int,
    :class:`ValveFaultBit` flags), ``coil_current_a`` (current driven into the coil [A]) and
    ``spool_offset_m`` (fail-safe spool position the valve's spring/pilot holds in FAILSAFE or
    FAULT [m], 0 otherwise).
    """

    __slots__ = ("config", "current_max_a", "state", "fault_bits", "coil_current_a",
                 "spool_offset_m", "last_valid_ns", "transitions", "timeouts", "_armed", "_timeout_ns",
                 "on_sync_apply", "_latched", "_latched_enable", "_latched_current_a", "timeout_last_valid_ns")

    def __init__(self, config: ValveDriverConfig | None = None, current_max_a: float = 0.1) -> None:
        self.config = config if config is not None else ValveDriverConfig()
        self.current_max_a = current_max_a
        self._timeout_ns = round(self.config.command_timeout_s * 1e9)
        self.state = ValveState.INIT
        self.fault_bits = 0
        self.coil_current_a = 0.0
        self.spool_offset_m = 0.0
        self.last_valid_ns: int | None = None
        self.timeout_last_valid_ns: int | None = None  #: the last valid command before the latest timeout
        self.transitions = 0  #: number of state changes (reported in the node's next SYNC answer)
        self.timeouts = 0     #: command timeouts (FAILSAFE, COMMAND_TIMEOUT) so far
        self._armed = False   # last valid command had Enable = 0 (and nothing bad since)
        self.on_sync_apply = self.config.apply_mode == "on-sync"
        self._latched = False  # on-sync: a valid command waits for the next SYNC
        self._latched_enable = False
        self._latched_current_a = 0.0

    # -- inputs -----------------------------------------------------------------------------

    def on_command(self, enable: bool, failsafe: bool, current_a: float, now_ns: int) -> ValveState:
        """A VALVE_CMD frame that passed the E2E check, received at ``now_ns``. On-sync a
        command without FailSafe is latched for :meth:`on_sync`; the state is unchanged.

        The command timeout is checked first, at the command's arrival: a real driver's timer
        runs whatever happens, so a command that comes after more than ``command_timeout_s``
        finds the valve in fail-safe already -- also when nothing polled this driver in the gap
        (the emulator stopped together with the daemon: SIGSTOP of both, a host stall)."""
        self.poll(now_ns)
        self.last_valid_ns = now_ns
        if self.on_sync_apply and not failsafe:
            self._latched = True
            self._latched_enable = enable
            self._latched_current_a = current_a
            return self.state
        self._latched = False
        return self._apply_command(enable, failsafe, current_a)

    def on_sync(self, now_ns: int) -> ValveState:
        """A SYNC at ``now_ns``: on-sync, the latched command takes effect; then the command
        timeout is checked (both modes; call it on every valid SYNC)."""
        if self._latched:
            self._latched = False
            self._apply_command(self._latched_enable, False, self._latched_current_a)
        return self.poll(now_ns)

    def _apply_command(self, enable: bool, failsafe: bool, current_a: float) -> ValveState:
        if failsafe:
            event = Event.CMD_FAILSAFE
        elif not enable:
            event = Event.CMD_DISABLE
        elif self._armed:
            event = Event.CMD_ENABLE_EDGE
        else:
            event = Event.CMD_ENABLE_HOLD
        self._apply(event, _EVENT_BIT.get(event, 0))
        self._armed = not enable and not failsafe
        if self.state is ValveState.ENABLED:
            i_max = self.current_max_a
            self.coil_current_a = i_max if current_a > i_max else -i_max if current_a < -i_max else current_a
        return self.state

    def on_rejected(self, reason: int, now_ns: int) -> ValveState:
        """A VALVE_CMD frame rejected by the E2E check with ``reason`` (:class:`Reject`): acts at
        once in both modes, and a latched command (received before it) is discarded."""
        self._armed = False
        self._latched = False
        return self._apply(Event.CMD_REJECTED, REJECT_BIT.get(reason, ValveFaultBit.COMMAND_DLC))

    def poll(self, now_ns: int) -> ValveState:
        """Check the command timeout at ``now_ns`` (call at least once per period)."""
        last = self.last_valid_ns
        if last is not None and now_ns - last > self._timeout_ns and self.state is not ValveState.FAILSAFE:
            self.timeout()
        return self.state

    def timeout(self) -> ValveState:
        """Force the command-timeout event (lock-step wall-clock watchdog: nothing arrives)."""
        if self.last_valid_ns is None:
            return self.state
        self._armed = False
        self._latched = False
        self.timeouts += 1
        self.timeout_last_valid_ns = self.last_valid_ns  # the last command before the gap (the record's)
        return self._apply(Event.TIMEOUT, ValveFaultBit.COMMAND_TIMEOUT)

    def inject_fault(self, bits: int = ValveFaultBit.DRIVER_INTERNAL) -> ValveState:
        """An internal driver fault (scenario injection): FAULT until restart."""
        self._latched = False
        return self._apply(Event.DRIVER_FAULT, bits)

    # -- the machine ------------------------------------------------------------------------

    def _apply(self, event: Event, bit: int) -> ValveState:
        old = self.state
        new = TRANSITIONS[(old, event)]
        if new is ValveState.ENABLED and event is Event.CMD_ENABLE_EDGE:
            self.fault_bits = 0  # the rising edge clears the latched causes
        elif new in (ValveState.FAILSAFE, ValveState.FAULT) and old is not ValveState.FAULT:
            self.fault_bits |= bit
        if new is not old:
            self.transitions += 1
            self.state = new
            if new is not ValveState.ENABLED:
                self.coil_current_a = 0.0
            if new is ValveState.FAILSAFE or new is ValveState.FAULT:
                self.spool_offset_m = self.config.failsafe_spool_offset_m
            elif new is ValveState.ENABLED or new is ValveState.DISABLED:
                self.spool_offset_m = 0.0
        return new
