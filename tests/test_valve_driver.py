"""Valve-driver state machine: enable edge, fail-safe causes, latching, timeout, FAULT."""

from __future__ import annotations

import dataclasses
import sys

import pytest

from hydrarc.dbc.checker import Reject
from hydrarc.profiles.native import valve_driver as vd
from hydrarc.profiles.native.valve_driver import TRANSITIONS, Event, ValveDriverConfig, ValveFaultBit, ValveState

MS = 1_000_000


class _SyncAfterEachCommand(vd.ValveDriver):
    """On-sync driver with a SYNC right after every command: the state machine must then
    behave exactly as the on-receipt one (the tests below run in both modes)."""

    __slots__ = ()

    def on_command(self, enable, failsafe, current_a, now_ns):
        super().on_command(enable, failsafe, current_a, now_ns)
        return self.on_sync(now_ns)


@pytest.fixture(autouse=True, params=["on-receipt", "on-sync"])
def apply_mode(request, monkeypatch):
    """``ValveDriver(...)`` in this module builds a driver of the parametrised apply mode."""
    def factory(config=None, current_max_a=0.1):
        cfg = dataclasses.replace(config or ValveDriverConfig(), apply_mode=request.param)
        cls = _SyncAfterEachCommand if request.param == "on-sync" else vd.ValveDriver
        return cls(cfg, current_max_a=current_max_a)
    monkeypatch.setattr(sys.modules[__name__], "ValveDriver", factory, raising=False)
    return request.param


ValveDriver = vd.ValveDriver  # replaced per test by the fixture


def enabled_driver(**cfg):
    d = ValveDriver(ValveDriverConfig(**cfg), current_max_a=0.1)
    d.on_command(False, False, 0.0, 0)
    d.on_command(True, False, 0.02, 1 * MS)
    assert d.state is ValveState.ENABLED
    return d


def test_table_is_complete_and_fault_is_absorbing():
    for state in ValveState:
        for event in Event:
            assert (state, event) in TRANSITIONS
    assert all(TRANSITIONS[(ValveState.FAULT, e)] is ValveState.FAULT for e in Event)


def test_enable_needs_a_rising_edge_from_init():
    d = ValveDriver()
    assert d.state is ValveState.INIT and d.coil_current_a == 0.0
    d.on_command(True, False, 0.05, 0)  # Enable = 1 without a preceding 0: not driven
    assert d.state is ValveState.DISABLED and d.coil_current_a == 0.0
    d.on_command(True, False, 0.05, 1 * MS)
    assert d.state is ValveState.DISABLED
    d.on_command(False, False, 0.05, 2 * MS)
    assert d.state is ValveState.DISABLED and d.coil_current_a == 0.0
    d.on_command(True, False, 0.05, 3 * MS)
    assert d.state is ValveState.ENABLED and d.coil_current_a == 0.05


def test_current_applied_only_when_enabled_and_saturated():
    d = enabled_driver()
    assert d.coil_current_a == 0.02
    d.on_command(True, False, -0.5, 2 * MS)
    assert d.coil_current_a == -0.1
    d.on_command(False, False, 0.03, 3 * MS)
    assert d.state is ValveState.DISABLED and d.coil_current_a == 0.0 and d.fault_bits == 0


@pytest.mark.parametrize("reason,bit", [(Reject.CRC, ValveFaultBit.COMMAND_CRC),
                                        (Reject.COUNTER_REPEAT, ValveFaultBit.COMMAND_COUNTER),
                                        (Reject.COUNTER_JUMP, ValveFaultBit.COMMAND_COUNTER),
                                        (Reject.DLC, ValveFaultBit.COMMAND_DLC)])
def test_rejected_command_goes_failsafe_and_latches_the_cause(reason, bit):
    d = enabled_driver(failsafe_spool_offset_m=-2e-4)
    d.on_rejected(reason, 2 * MS)
    assert d.state is ValveState.FAILSAFE and d.coil_current_a == 0.0
    assert d.fault_bits == bit and d.spool_offset_m == -2e-4
    # valid commands with Enable = 1 do not leave FAILSAFE ...
    d.on_command(True, False, 0.02, 3 * MS)
    assert d.state is ValveState.FAILSAFE and d.coil_current_a == 0.0
    # ... Enable 0 then 1 does, and clears the latched bits
    d.on_command(False, False, 0.0, 4 * MS)
    assert d.state is ValveState.FAILSAFE and d.fault_bits == bit
    d.on_command(True, False, 0.02, 5 * MS)
    assert d.state is ValveState.ENABLED and d.fault_bits == 0 and d.coil_current_a == 0.02
    assert d.spool_offset_m == 0.0


def test_a_rejected_frame_between_enable_0_and_1_disarms_the_edge():
    d = enabled_driver()
    d.on_rejected(Reject.CRC, 2 * MS)
    d.on_command(False, False, 0.0, 3 * MS)
    d.on_rejected(Reject.CRC, 4 * MS)
    d.on_command(True, False, 0.02, 5 * MS)
    assert d.state is ValveState.FAILSAFE
    d.on_command(False, False, 0.0, 6 * MS)
    d.on_command(True, False, 0.02, 7 * MS)
    assert d.state is ValveState.ENABLED


def test_command_timeout():
    d = enabled_driver(command_timeout_s=0.003)
    d.poll(4 * MS)   # 3 ms after the last valid command: not yet
    assert d.state is ValveState.ENABLED
    d.poll(4 * MS + 1)
    assert d.state is ValveState.FAILSAFE and d.fault_bits == ValveFaultBit.COMMAND_TIMEOUT
    assert d.coil_current_a == 0.0
    n = d.transitions
    d.poll(50 * MS)
    assert d.transitions == n  # no repeated transitions while it stays silent
    d.on_command(False, False, 0.0, 60 * MS)
    d.on_command(True, False, 0.01, 61 * MS)
    assert d.state is ValveState.ENABLED


def test_timeout_also_from_disabled_but_not_before_any_command():
    d = ValveDriver()
    d.poll(10_000 * MS)
    d.timeout()
    assert d.state is ValveState.INIT and d.fault_bits == 0
    d.on_command(False, False, 0.0, 0)
    d.poll(13 * MS)  # beyond the default 12 ms command timeout
    assert d.state is ValveState.FAILSAFE and d.fault_bits == ValveFaultBit.COMMAND_TIMEOUT


def test_forced_timeout_for_the_wall_clock_watchdog():
    d = enabled_driver()
    d.timeout()
    assert d.state is ValveState.FAILSAFE and d.fault_bits == ValveFaultBit.COMMAND_TIMEOUT


def test_failsafe_request_bit_and_accumulated_causes():
    d = enabled_driver()
    d.on_command(True, True, 0.02, 2 * MS)
    assert d.state is ValveState.FAILSAFE and d.fault_bits == ValveFaultBit.FAILSAFE_REQUESTED
    d.on_rejected(Reject.CRC, 3 * MS)
    assert d.fault_bits == ValveFaultBit.FAILSAFE_REQUESTED | ValveFaultBit.COMMAND_CRC
    # FailSafe = 1 with Enable 0 -> 1 does not count as an enable
    d.on_command(False, True, 0.0, 4 * MS)
    d.on_command(True, False, 0.0, 5 * MS)
    assert d.state is ValveState.FAILSAFE


def test_driver_fault_latches_until_restart():
    d = enabled_driver()
    d.inject_fault(ValveFaultBit.SPOOL_DEVIATION)
    assert d.state is ValveState.FAULT and d.fault_bits == ValveFaultBit.SPOOL_DEVIATION
    for k in range(3):
        d.on_command(False, False, 0.0, (10 + 2 * k) * MS)
        d.on_command(True, False, 0.02, (11 + 2 * k) * MS)
    assert d.state is ValveState.FAULT and d.coil_current_a == 0.0


def test_on_sync_a_command_takes_effect_at_the_next_sync_only():
    d = vd.ValveDriver(ValveDriverConfig(apply_mode="on-sync"), current_max_a=0.1)
    d.on_command(False, False, 0.0, 0)
    assert d.state is ValveState.INIT          # latched, not applied
    d.on_sync(1 * MS)
    assert d.state is ValveState.DISABLED
    d.on_command(True, False, 0.02, 1 * MS + 300_000)
    assert d.state is ValveState.DISABLED and d.coil_current_a == 0.0
    d.on_sync(2 * MS)
    assert d.state is ValveState.ENABLED and d.coil_current_a == 0.02
    d.on_command(True, False, 0.03, 2 * MS + 100_000)
    d.on_command(True, False, 0.04, 2 * MS + 200_000)  # the later one in the period wins
    assert d.coil_current_a == 0.02
    d.on_sync(3 * MS)
    assert d.coil_current_a == 0.04
    d.on_sync(4 * MS)                                   # nothing new: the valve holds it
    assert d.state is ValveState.ENABLED and d.coil_current_a == 0.04


def test_on_sync_the_safe_direction_never_waits_for_a_sync():
    d = vd.ValveDriver(ValveDriverConfig(apply_mode="on-sync"), current_max_a=0.1)
    d.on_command(False, False, 0.0, 0)
    d.on_sync(1 * MS)
    d.on_command(True, False, 0.02, 1 * MS)
    d.on_sync(2 * MS)
    d.on_command(True, True, 0.0, 2 * MS + 100_000)   # FailSafe request: at once
    assert d.state is ValveState.FAILSAFE and d.coil_current_a == 0.0
    d.on_command(False, False, 0.0, 2 * MS + 200_000)
    d.on_sync(3 * MS)
    d.on_command(True, False, 0.02, 3 * MS + 100_000)  # latched rising edge ...
    d.on_rejected(Reject.CRC, 3 * MS + 200_000)         # ... discarded by a later bad frame
    assert d.state is ValveState.FAILSAFE
    d.on_sync(4 * MS)
    assert d.state is ValveState.FAILSAFE and d.coil_current_a == 0.0
    assert d.fault_bits & ValveFaultBit.COMMAND_CRC


def test_on_sync_timeout_is_checked_at_the_sync():
    d = vd.ValveDriver(ValveDriverConfig(apply_mode="on-sync", command_timeout_s=0.005), current_max_a=0.1)
    d.on_command(False, False, 0.0, 0)
    d.on_sync(1 * MS)
    d.on_command(True, False, 0.02, 1 * MS)
    d.on_sync(2 * MS)
    d.on_sync(6 * MS)
    assert d.state is ValveState.ENABLED
    d.on_sync(7 * MS)                                   # 6 ms since the last valid command
    assert d.state is ValveState.FAILSAFE and d.fault_bits & ValveFaultBit.COMMAND_TIMEOUT


# -- found by mutation testing (make mutation): behaviour no test pinned down --------------------
def test_after_a_rejected_frame_or_a_timeout_enable_needs_a_new_low_command():
    """A rejected frame and a timeout disarm the rising edge: Enable 1 right after them must not
    drive (mutmut: ``_armed = True`` there survived)."""
    for cause in ("rejected", "timeout"):
        d = enabled_driver()
        d.on_command(False, False, 0.0, 2 * MS)       # armed
        if cause == "rejected":
            d.on_rejected(Reject.CRC, 3 * MS)
        else:
            d.poll(20 * MS)
        assert d.state is ValveState.FAILSAFE
        d.on_command(True, False, 0.05, 21 * MS)
        assert d.state is ValveState.FAILSAFE and d.coil_current_a == 0.0
        d.on_command(False, False, 0.0, 22 * MS)
        d.on_command(True, False, 0.05, 23 * MS)
        assert d.state is ValveState.ENABLED and d.coil_current_a == 0.05


def test_a_rejected_frame_discards_the_command_latched_before_it():
    d = vd.ValveDriver(ValveDriverConfig(apply_mode="on-sync"))
    d.on_command(False, False, 0.0, 0)
    d.on_sync(1 * MS)
    d.on_command(True, False, 0.03, 1 * MS)   # latched for the next SYNC
    d.on_rejected(Reject.COUNTER_JUMP, 1 * MS)
    d.on_sync(2 * MS)
    assert d.state is ValveState.FAILSAFE and d.coil_current_a == 0.0
    d.on_command(False, False, 0.0, 2 * MS)   # a fresh low command then a rising edge: enabled
    d.on_sync(3 * MS)
    d.on_command(True, False, 0.03, 3 * MS)
    assert d.state is ValveState.FAILSAFE     # latched, not applied before the SYNC
    d.on_sync(4 * MS)
    assert d.state is ValveState.ENABLED and d.coil_current_a == 0.03


def test_transitions_count_every_state_change_once():
    d = ValveDriver()
    assert d.transitions == 0
    d.on_command(False, False, 0.0, 0)            # INIT -> DISABLED
    d.on_command(False, False, 0.0, 1 * MS)       # no change
    d.on_command(True, False, 0.01, 2 * MS)       # -> ENABLED
    d.on_rejected(Reject.CRC, 3 * MS)             # -> FAILSAFE
    assert d.transitions == 3


def test_an_enable_edge_in_fault_keeps_the_latched_fault_bits():
    d = enabled_driver()
    d.inject_fault(ValveFaultBit.DRIVER_INTERNAL)
    bits = d.fault_bits
    d.on_command(False, False, 0.0, 2 * MS)
    d.on_command(True, False, 0.05, 3 * MS)
    assert d.state is ValveState.FAULT and d.fault_bits == bits and d.coil_current_a == 0.0


def test_the_events_are_distinct_and_the_defaults_are_the_documented_ones():
    """An aliased event value (CMD_FAILSAFE = 4 = CMD_REJECTED) or another default survived."""
    assert len({e.value for e in Event}) == len(Event.__members__) == 7
    cfg = ValveDriverConfig()
    assert (cfg.command_timeout_s, cfg.max_counter_jump, cfg.failsafe_spool_offset_m, cfg.apply_mode) == \
        (0.012, 2, 0.0, "on-sync")
    d = vd.ValveDriver()
    assert (d.current_max_a, d.spool_offset_m, d.last_valid_ns, d.fault_bits) == (0.1, 0.0, None, 0)


@pytest.mark.parametrize("data, message", [
    ({"command_timeout_s": 0.0}, "command_timeout_s: must be > 0"),
    ({"max_counter_jump": 0}, "max_counter_jump: must be >= 1"),
    ({"max_counter_jump": 15}, "max_counter_jump: must be <= 14"),
    ({"failsafe_spool_offset_m": -0.0011}, "failsafe_spool_offset_m: must be >= -0.001"),
    ({"failsafe_spool_offset_m": 0.0011}, "failsafe_spool_offset_m: must be <= 0.001"),
    ({"apply_mode": "on-receive"}, "apply_mode: must be one of 'on-sync', 'on-receipt'"),
])
def test_the_config_bounds(data, message):
    from hydrarc.config import ConfigError, from_mapping
    with pytest.raises(ConfigError, match=message):
        from_mapping(ValveDriverConfig, data)
    ok = {k: (v if not isinstance(v, float) else (0.001 if v > 0 else -0.001)) for k, v in data.items()}
    if "max_counter_jump" in data:
        ok = {"max_counter_jump": 1 if data["max_counter_jump"] < 1 else 14}
    if "command_timeout_s" in data:
        ok = {"command_timeout_s": 1e-6}
    if "apply_mode" in data:
        ok = {"apply_mode": "on-receipt"}
    from_mapping(ValveDriverConfig, ok)  # the bound itself is accepted


@pytest.mark.parametrize("event", ["failsafe-command", "timeout", "fault", "rejected"])
def test_nothing_latched_before_a_fail_safe_event_is_applied_after_it(event):
    """On-sync: a low command latched before a fail-safe event must neither act at the next SYNC
    nor arm the enable edge (mutmut: ``_latched = True`` after those events survived)."""
    d = vd.ValveDriver(ValveDriverConfig(apply_mode="on-sync"))
    d.on_command(False, False, 0.0, 0)
    d.on_sync(1 * MS)
    d.on_command(True, False, 0.02, 1 * MS)
    d.on_sync(2 * MS)
    assert d.state is ValveState.ENABLED
    d.on_command(False, False, 0.0, 2 * MS)           # latched: would arm the edge at the next SYNC
    if event == "failsafe-command":
        d.on_command(False, True, 0.0, 2 * MS)
    elif event == "timeout":
        d.timeout()
    elif event == "fault":
        d.inject_fault(ValveFaultBit.DRIVER_INTERNAL)
    else:
        d.on_rejected(Reject.CRC, 2 * MS)
    failed = d.state
    assert failed in (ValveState.FAILSAFE, ValveState.FAULT)
    d.on_sync(3 * MS)
    d.on_command(True, False, 0.02, 3 * MS)           # Enable 1 without a new low command first
    d.on_sync(4 * MS)
    assert d.state is failed and d.coil_current_a == 0.0


def test_a_sync_before_any_command_leaves_the_driver_in_init():
    d = vd.ValveDriver(ValveDriverConfig(apply_mode="on-sync"))
    d.on_sync(1 * MS)
    assert d.state is ValveState.INIT and d.transitions == 0


def test_the_config_is_frozen():
    """Found by mutation testing: a driver's config cannot change under it."""
    with pytest.raises(dataclasses.FrozenInstanceError):
        ValveDriverConfig().command_timeout_s = 1.0  # type: ignore[misc]


def test_a_timeout_before_the_first_command_took_effect_keeps_init_and_sets_no_bit():
    """Found by mutation testing: on-sync, a command received but not yet applied (no SYNC since)
    leaves the driver in INIT; a timeout then is the table's ``(INIT, TIMEOUT) -> INIT`` and
    latches no cause (``... or old is not FAULT`` had set COMMAND_TIMEOUT in INIT)."""
    d = vd.ValveDriver(ValveDriverConfig(apply_mode="on-sync"))
    d.on_command(False, False, 0.0, 0)
    for expire in (lambda: d.timeout(), lambda: d.poll(20 * MS)):
        expire()
        assert (d.state, d.fault_bits, d.transitions) == (ValveState.INIT, 0, 0)
    d.on_sync(21 * MS)                                # the timed-out command was discarded
    assert d.state is ValveState.INIT
    d.on_command(False, False, 0.0, 22 * MS)
    d.on_sync(23 * MS)
    assert (d.state, d.fault_bits) == (ValveState.DISABLED, 0)
