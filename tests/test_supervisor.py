"""The daemon's supervisor: the whole transition table, every SAFE cause, latching, valve enable."""

import dataclasses
import math

import pytest

from hydrarc.config import ConfigError, from_mapping
from hydrarc.daemon.supervisor import (
    ARMED_FAULTS, FAULT_PRIORITY, NEVER, TRANSITIONS, Event, Supervisor, SupervisorConfig,
    SupervisorInputs,
)
from hydrarc.dbc.enums import DaemonState as S
from hydrarc.dbc.enums import FaultCode as F
from hydrarc.dbc.enums import OperatorCommand as C
from hydrarc.dbc.enums import TrajectoryId, ValveState

CFG = SupervisorConfig(sensor_timeout_cycles=5)  # the ages below (6 = one past) are written for 5 cycles


def good(**changes) -> SupervisorInputs:
    """Inputs of a healthy rig at rest: every sensor fresh, in range, valve driver DISABLED."""
    base = SupervisorInputs(encoder_age_cycles=0, pressure_age_cycles=0, valve_status_age_cycles=2,
                            valve_state=ValveState.DISABLED, position_m=0.0, p1_pa=5.2e6,
                            p2_pa=5.1e6, supply_pa=10.34e6)
    return dataclasses.replace(base, **changes)


def OUTSIDE(**changes) -> SupervisorInputs:  # noqa: N802 -- a fixture-like constant
    """A healthy rig with the axis 1.6 mm beyond the upper soft limit (the soak's dead end)."""
    return good(position_m=CFG.position_max_m + 0.0016, **changes)


def no_sensors(**changes) -> SupervisorInputs:
    return dataclasses.replace(SupervisorInputs(), **changes)


class Rig:
    """A supervisor and its input record, stepped one cycle (1 ms) at a time."""

    def __init__(self, cfg: SupervisorConfig = CFG) -> None:
        self.sup = Supervisor(cfg)
        self.k = 0
        self.sent = []   # (enable, failsafe) of every command after an update

    def step(self, inputs: SupervisorInputs, command: int = C.NONE, **command_args) -> S:
        inputs.command = command
        for name, value in command_args.items():
            setattr(inputs, name, value)
        state = self.sup.update(self.k * 1_000_000, inputs)
        assert inputs.command == C.NONE  # consumed
        self.sent.append((self.sup.valve_enable, self.sup.command_failsafe))
        self.k += 1
        return state

    def run(self, inputs, cycles):
        for _ in range(cycles):
            self.step(inputs)
        return self.sup.state


def rig_in(state: S, cfg: SupervisorConfig = CFG) -> Rig:
    """A rig brought to ``state`` the ordinary way (SAFE through an operator DISABLE)."""
    rig = Rig(cfg)
    if state == S.INIT:
        return rig
    rig.step(no_sensors())
    if state == S.WAIT_SENSORS:
        return rig
    rig.step(good())
    if state == S.READY:
        return rig
    if state == S.SAFE:
        rig.step(good(), C.DISABLE)
        assert rig.sup.state == S.SAFE
        return rig
    if state == S.JOG:  # SAFE beyond the soft limit (the axis coasted there), then the operator's JOG
        rig.step(good(), C.DISABLE)
        rig.step(OUTSIDE(), C.RESET)
        assert rig.sup.state == S.SAFE  # the dead end the jog is for
        rig.step(OUTSIDE(), C.JOG, command_target_m=0.0)
        assert rig.sup.state == S.JOG
        rig.run(OUTSIDE(valve_state=ValveState.ENABLED), 5)
        assert rig.sup.valve_enable == 1  # the jog drives the valve
        return rig
    rig.step(good(), C.ENABLE)
    assert rig.sup.state == S.TRACKING
    rig.run(good(valve_state=ValveState.ENABLED), 5)
    assert rig.sup.valve_enable == 1
    return rig


# -- the transition table ------------------------------------------------------------------

# (state, event the stimulus produces, stimulus) -> expected next state: every row of the table
# and the notable non-rows (which must leave the state unchanged).
def _fault(rig):
    return rig.step(good(watchdog_missed=True))


def _trip(rig):
    rig.sup.trip(F.INTERNAL_ERROR)
    return rig.step(no_sensors())


CASES = [
    (S.INIT, Event.START, lambda r: r.step(no_sensors()), S.WAIT_SENSORS),
    (S.INIT, Event.FAULT, _trip, S.SAFE),
    (S.INIT, Event.DISABLE, lambda r: r.step(no_sensors(), C.DISABLE), S.SAFE),
    (S.WAIT_SENSORS, Event.START, lambda r: r.step(no_sensors()), S.WAIT_SENSORS),
    (S.WAIT_SENSORS, Event.FAULT, _fault, S.SAFE),
    (S.WAIT_SENSORS, Event.DISABLE, lambda r: r.step(no_sensors(), C.DISABLE), S.SAFE),
    (S.WAIT_SENSORS, Event.ENABLE, lambda r: r.step(no_sensors(), C.ENABLE), S.WAIT_SENSORS),
    (S.WAIT_SENSORS, Event.RESET, lambda r: r.step(no_sensors(), C.RESET), S.WAIT_SENSORS),
    (S.WAIT_SENSORS, Event.SENSORS_VALID, lambda r: r.step(good()), S.READY),
    (S.READY, Event.SENSORS_VALID, lambda r: r.step(good()), S.READY),
    (S.READY, Event.FAULT, _fault, S.SAFE),
    (S.READY, Event.DISABLE, lambda r: r.step(good(), C.DISABLE), S.SAFE),
    (S.READY, Event.ENABLE, lambda r: r.step(good(), C.ENABLE), S.TRACKING),
    (S.READY, Event.RESET, lambda r: r.step(good(), C.RESET), S.READY),
    (S.TRACKING, Event.SENSORS_VALID, lambda r: r.step(good(valve_state=ValveState.ENABLED)), S.TRACKING),
    (S.TRACKING, Event.FAULT, _fault, S.SAFE),
    (S.TRACKING, Event.DISABLE, lambda r: r.step(good(valve_state=ValveState.ENABLED), C.DISABLE), S.SAFE),
    (S.TRACKING, Event.ENABLE, lambda r: r.step(good(valve_state=ValveState.ENABLED), C.ENABLE), S.TRACKING),
    (S.TRACKING, Event.RESET, lambda r: r.step(good(valve_state=ValveState.ENABLED), C.RESET), S.TRACKING),
    (S.SAFE, Event.RESET, lambda r: r.step(good(), C.RESET), S.READY),
    (S.SAFE, Event.SENSORS_VALID, lambda r: r.step(good()), S.SAFE),
    (S.SAFE, Event.ENABLE, lambda r: r.step(good(), C.ENABLE), S.SAFE),
    (S.SAFE, Event.DISABLE, lambda r: r.step(good(), C.DISABLE), S.SAFE),
    (S.SAFE, Event.FAULT, _fault, S.SAFE),
    (S.SAFE, Event.JOG, lambda r: r.step(OUTSIDE(), C.JOG, command_target_m=0.0), S.JOG),
    (S.JOG, Event.FAULT, lambda r: r.step(OUTSIDE(valve_state=ValveState.ENABLED, watchdog_missed=True)), S.SAFE),
    (S.JOG, Event.DISABLE, lambda r: r.step(OUTSIDE(valve_state=ValveState.ENABLED), C.DISABLE), S.SAFE),
    (S.JOG, Event.JOG_DONE, lambda r: r.step(good(valve_state=ValveState.ENABLED, jog_done=True)), S.READY),
    (S.JOG, Event.ENABLE, lambda r: r.step(OUTSIDE(valve_state=ValveState.ENABLED), C.ENABLE), S.JOG),
    (S.JOG, Event.RESET, lambda r: r.step(OUTSIDE(valve_state=ValveState.ENABLED), C.RESET), S.JOG),
    (S.JOG, Event.JOG, lambda r: r.step(OUTSIDE(valve_state=ValveState.ENABLED), C.JOG), S.JOG),
    (S.JOG, Event.SENSORS_VALID, lambda r: r.step(OUTSIDE(valve_state=ValveState.ENABLED)), S.JOG),
    (S.READY, Event.JOG, lambda r: r.step(good(), C.JOG, command_target_m=0.0), S.READY),
    (S.TRACKING, Event.JOG, lambda r: r.step(good(valve_state=ValveState.ENABLED), C.JOG), S.TRACKING),
]


@pytest.mark.parametrize("state, event, stimulus, expected", CASES,
                         ids=[f"{s.name}-{e.name}" for s, e, _, _ in CASES])
def test_transition(state, event, stimulus, expected):
    rig = rig_in(state)
    assert stimulus(rig) == expected
    assert TRANSITIONS.get((state, event), state) == expected  # the case agrees with the table
    assert rig.sup.state_changed == (expected != state)


def test_cases_cover_every_row_of_the_table():
    covered = {(s, e) for s, e, _, _ in CASES}
    assert set(TRANSITIONS) <= covered
    assert {s for s, _ in TRANSITIONS} | set(TRANSITIONS.values()) == set(S)


def test_one_transition_per_update():
    """Valid sensors and an ENABLE in WAIT_SENSORS give READY, not TRACKING; the ENABLE is refused."""
    rig = rig_in(S.WAIT_SENSORS)
    assert rig.step(good(), C.ENABLE) == S.READY
    assert rig.sup.commands_refused == 1
    assert rig.step(good()) == S.READY


def test_a_fault_wins_over_a_command():
    rig = rig_in(S.READY)
    assert rig.step(good(position_m=0.5), C.ENABLE) == S.SAFE
    assert rig.sup.fault == F.POSITION_LIMIT


def test_waits_for_sensors_as_long_as_it_takes():
    for missing in [dict(encoder_age_cycles=NEVER), dict(pressure_age_cycles=6), dict(valve_status_age_cycles=21),
                    dict(encoder_fault=True), dict(pressure_fault=True), dict(valve_state=ValveState.FAULT,
                                                                              valve_status_age_cycles=NEVER)]:
        rig = rig_in(S.WAIT_SENSORS)
        assert rig.run(good(**missing), 3000) == S.WAIT_SENSORS, missing
        assert rig.sup.fault == F.NONE
        assert rig.step(good()) == S.READY


def test_ready_stays_without_enable_and_auto_enable_goes_on():
    rig = rig_in(S.READY)
    assert rig.run(good(), 500) == S.READY
    auto = rig_in(S.READY, SupervisorConfig(auto_enable=True))
    assert auto.step(good()) == S.TRACKING


# -- every cause of SAFE -------------------------------------------------------------------

ENABLED = dict(valve_state=ValveState.ENABLED)
SAFE_CAUSES = [
    (F.ENCODER_TIMEOUT, dict(encoder_age_cycles=6)),
    (F.ENCODER_TIMEOUT, dict(encoder_age_cycles=NEVER)),
    (F.PRESSURE_TIMEOUT, dict(pressure_age_cycles=6)),
    (F.VALVE_STATUS_TIMEOUT, dict(valve_status_age_cycles=21)),
    (F.VALVE_FAULT, dict(valve_state=ValveState.FAULT)),
    (F.VALVE_FAILSAFE, dict(valve_state=ValveState.FAILSAFE)),
    (F.VALVE_FAILSAFE, dict(valve_state=ValveState.DISABLED)),
    (F.POSITION_LIMIT, dict(position_m=-0.1701)),
    (F.POSITION_LIMIT, dict(position_m=0.1701)),
    (F.PRESSURE_LIMIT, dict(p1_pa=13.6e6)),
    (F.PRESSURE_LIMIT, dict(p2_pa=13.6e6)),
    (F.PRESSURE_LIMIT, dict(supply_pa=13.6e6)),
    (F.PRESSURE_LIMIT, dict(supply_pa=5.9e6)),
    (F.NONFINITE_OUTPUT, dict(output_current_a=math.nan)),
    (F.NONFINITE_OUTPUT, dict(output_current_a=-math.inf)),
    (F.WATCHDOG, dict(watchdog_missed=True)),
    (F.SENSOR_FAULT, dict(encoder_fault=True)),
    (F.SENSOR_FAULT, dict(pressure_fault=True)),
]


@pytest.mark.parametrize("code, change", SAFE_CAUSES, ids=[f"{c.name}-{list(d)[0]}" for c, d in SAFE_CAUSES])
def test_every_cause_sends_tracking_to_safe_and_latches(code, change):
    rig = rig_in(S.TRACKING)
    rig.run(good(**ENABLED), 30)                       # past the valve's enable grace
    assert rig.sup.state == S.TRACKING
    assert rig.step(good(**{**ENABLED, **change})) == S.SAFE
    assert rig.sup.fault == code
    assert (rig.sup.valve_enable, rig.sup.command_failsafe, rig.sup.drive) == (0, 1, False)
    fault_ns = rig.sup.fault_ns
    # latched: the condition goes away, another one comes and goes, nothing changes
    rig.run(good(), 50)
    rig.run(good(watchdog_missed=True, position_m=1.0), 5)
    rig.run(good(), 5)
    assert (rig.sup.state, rig.sup.fault, rig.sup.fault_ns) == (S.SAFE, code, fault_ns)
    assert rig.step(good(), C.RESET) == S.READY
    assert rig.sup.fault == F.NONE and rig.sup.fault_ns is None


def test_e2e_budget_sends_tracking_to_safe():
    rig = rig_in(S.TRACKING)
    inputs = good(**ENABLED)
    for _ in range(CFG.e2e_budget + 1):
        inputs.e2e_errors_total += 1
        rig.step(inputs)
    assert (rig.sup.state, rig.sup.fault) == (S.SAFE, F.E2E_BUDGET)


def test_operator_disable_and_trips():
    rig = rig_in(S.TRACKING)
    assert rig.step(good(**ENABLED), C.DISABLE) == S.SAFE and rig.sup.fault == F.OPERATOR_DISABLE
    for code in (F.SHUTDOWN, F.INTERNAL_ERROR):
        for state in (S.WAIT_SENSORS, S.READY, S.TRACKING):
            rig = rig_in(state)
            rig.sup.trip(code)
            assert rig.step(good(**ENABLED)) == S.SAFE and rig.sup.fault == code


def test_trip_in_safe_keeps_first_fault_and_blocks_that_cycles_reset():
    rig = rig_in(S.SAFE)
    rig.sup.trip(F.SHUTDOWN)
    assert rig.step(good(), C.RESET) == S.SAFE
    assert rig.sup.fault == F.OPERATOR_DISABLE


@pytest.mark.parametrize("code, change", [c for c in SAFE_CAUSES if c[0] in ARMED_FAULTS[S.READY]],
                         ids=lambda v: v.name if isinstance(v, F) else list(v)[0])
def test_ready_faults(code, change):
    rig = rig_in(S.READY)
    assert rig.step(good(**change)) == S.SAFE and rig.sup.fault == code


@pytest.mark.parametrize("change", [dict(output_current_a=math.nan), dict(valve_state=ValveState.FAILSAFE)])
def test_tracking_only_conditions_do_not_trip_ready(change):
    rig = rig_in(S.READY)
    assert rig.run(good(**change), 100) == S.READY


def test_wait_sensors_faults():
    for change, code in [(dict(watchdog_missed=True), F.WATCHDOG),
                         (dict(valve_state=ValveState.FAULT), F.VALVE_FAULT)]:
        rig = rig_in(S.WAIT_SENSORS)
        assert rig.step(no_sensors(valve_status_age_cycles=0, **change)) == S.SAFE and rig.sup.fault == code
    rig = rig_in(S.WAIT_SENSORS)
    inputs = no_sensors()
    for _ in range(CFG.e2e_budget + 1):
        inputs.e2e_errors_total += 1
        rig.step(inputs)
    assert rig.sup.fault == F.E2E_BUDGET
    # limits are judged on fresh data only, and not before READY
    rig = rig_in(S.WAIT_SENSORS)
    assert rig.run(no_sensors(encoder_age_cycles=0, position_m=5.0), 10) == S.WAIT_SENSORS


def test_armed_faults_table_matches_priority_list():
    assert set(FAULT_PRIORITY) == set().union(*ARMED_FAULTS.values())
    assert F.OPERATOR_DISABLE not in FAULT_PRIORITY and F.SHUTDOWN not in FAULT_PRIORITY


def test_simultaneous_faults_reported_in_priority_order():
    conditions = {F.WATCHDOG: dict(watchdog_missed=True), F.ENCODER_TIMEOUT: dict(encoder_age_cycles=9),
                  F.PRESSURE_TIMEOUT: dict(pressure_age_cycles=9), F.VALVE_STATUS_TIMEOUT: dict(
                      valve_status_age_cycles=99),
                  F.NONFINITE_OUTPUT: dict(output_current_a=math.nan), F.PRESSURE_LIMIT: dict(p1_pa=20e6)}
    order = [c for c in FAULT_PRIORITY if c in conditions]
    for k, code in enumerate(order):
        rig = rig_in(S.TRACKING)
        change = {}
        for later in order[k:]:
            change.update(conditions[later])
        assert rig.step(good(**{**ENABLED, **change})) == S.SAFE
        assert rig.sup.fault == code


# -- reset ---------------------------------------------------------------------------------

@pytest.mark.parametrize("change", [dict(encoder_age_cycles=NEVER), dict(pressure_fault=True),
                                    dict(valve_state=ValveState.FAULT), dict(position_m=0.2),
                                    dict(supply_pa=0.0), dict(watchdog_missed=True)])
def test_reset_refused_while_unsafe(change):
    rig = rig_in(S.TRACKING)
    rig.step(good(**ENABLED, position_m=0.3))
    assert rig.sup.fault == F.POSITION_LIMIT
    assert rig.step(good(**change), C.RESET) == S.SAFE
    assert rig.sup.fault == F.POSITION_LIMIT and rig.sup.commands_refused == 1
    assert rig.step(good(), C.RESET) == S.READY


def test_reset_refused_until_the_e2e_window_drains():
    cfg = SupervisorConfig(e2e_window_cycles=100, e2e_budget=3)
    rig = rig_in(S.READY, cfg)
    inputs = good()
    for _ in range(4):
        inputs.e2e_errors_total += 1
        rig.step(inputs)
    assert rig.sup.fault == F.E2E_BUDGET
    assert rig.step(inputs, C.RESET) == S.SAFE
    rig.run(inputs, 100)
    assert rig.sup.e2e_errors_in_window == 0
    assert rig.step(inputs, C.RESET) == S.READY


def test_e2e_window_slides():
    cfg = SupervisorConfig(e2e_window_cycles=100, e2e_budget=3)
    rig = rig_in(S.READY, cfg)
    inputs = good()
    for _ in range(20):        # one error every 34 cycles: never more than 3 in 100
        inputs.e2e_errors_total += 1
        rig.run(inputs, 34)
    assert rig.sup.state == S.READY
    inputs.e2e_errors_total += 4  # a burst in one cycle
    assert rig.step(inputs) == S.SAFE and rig.sup.fault == F.E2E_BUDGET


# -- valve command bits --------------------------------------------------------------------

def test_valve_enable_rising_edge_after_reset():
    cfg = SupervisorConfig(auto_enable=True, enable_low_cycles=3)
    rig = rig_in(S.TRACKING, cfg)
    rig.step(good(**ENABLED, watchdog_missed=True))
    assert rig.sup.state == S.SAFE
    rig.run(good(valve_state=ValveState.FAILSAFE), 10)
    rig.sent.clear()
    rig.step(good(valve_state=ValveState.FAILSAFE), C.RESET)       # -> READY
    rig.run(good(valve_state=ValveState.FAILSAFE), 3)              # -> TRACKING (auto), then the edge
    rig.run(good(**ENABLED), 3)
    assert rig.sent == [(0, 0)] * 3 + [(1, 0)] * 4
    assert rig.sup.drive


def test_valve_command_per_state():
    rig = Rig()
    assert (rig.sup.valve_enable, rig.sup.command_failsafe) == (0, 1)  # before the first update
    rig.step(no_sensors())
    rig.step(good())
    rig.step(good(), C.ENABLE)
    rig.run(good(**ENABLED), 3)
    rig.step(good(**ENABLED), C.DISABLE)
    assert rig.sent == [(0, 0), (0, 0), (0, 0), (1, 0), (1, 0), (1, 0), (0, 1)]


def test_valve_enable_grace():
    cfg = SupervisorConfig(valve_enable_grace_cycles=25)
    rig = rig_in(S.READY, cfg)
    rig.step(good(), C.ENABLE)
    still_disabled = good(valve_state=ValveState.DISABLED)
    while rig.sup.valve_enable == 0:
        rig.step(still_disabled)
    assert rig.run(still_disabled, 24) == S.TRACKING     # the driver has 25 cycles
    assert rig.step(still_disabled) == S.SAFE and rig.sup.fault == F.VALVE_FAILSAFE


# -- operator selections -------------------------------------------------------------------

def test_trajectory_and_target_selection():
    rig = rig_in(S.TRACKING)
    enabled = good(**ENABLED)
    rig.step(enabled, C.TRAJECTORY, command_trajectory=TrajectoryId.POINT_TO_POINT)
    rig.step(enabled, C.TARGET, command_target_m=0.15)
    assert (rig.sup.trajectory, rig.sup.target_m, rig.sup.selection_seq) == (TrajectoryId.POINT_TO_POINT, 0.15, 2)
    rig.step(enabled, C.TARGET, command_target_m=0.25)      # outside the soft limits: refused
    rig.step(enabled, C.TRAJECTORY, command_trajectory=9)   # unknown
    rig.step(enabled, 7)                                    # unknown command
    assert (rig.sup.trajectory, rig.sup.target_m, rig.sup.selection_seq) == (TrajectoryId.POINT_TO_POINT, 0.15, 2)
    assert rig.sup.commands_refused == 3 and rig.sup.state == S.TRACKING
    safe = rig_in(S.SAFE)
    safe.step(good(), C.TRAJECTORY, command_trajectory=TrajectoryId.SINE)
    assert safe.sup.trajectory == TrajectoryId.SINE


# -- config --------------------------------------------------------------------------------

def test_config_from_yaml_mapping_and_errors():
    cfg = from_mapping(SupervisorConfig, {"auto_enable": True, "position_min_m": -0.1, "e2e_budget": 0})
    assert cfg.auto_enable and cfg.position_min_m == -0.1 and cfg.e2e_budget == 0
    for bad, needle in [({"sensor_timeout_cycles": 0}, "sensor_timeout_cycles"),
                        ({"position_min_m": 0.2}, "position_min_m"),
                        ({"valve_enable_grace_cycles": 10}, "valve_enable_grace_cycles"),
                        ({"auto_enable": 1}, "auto_enable"),
                        ({"soft_limit": 1}, "soft_limit")]:
        with pytest.raises(ConfigError, match=needle):
            from_mapping(SupervisorConfig, bad)


# -- found by mutation testing (make mutation): defaults and bounds no unit test pinned down -----
def test_the_config_defaults_are_the_documented_ones():
    c = SupervisorConfig()
    assert (c.sensor_timeout_cycles, c.valve_status_timeout_cycles, c.e2e_window_cycles, c.e2e_budget,
            c.position_min_m, c.position_max_m, c.pressure_max_pa, c.supply_min_pa, c.enable_low_cycles,
            c.valve_enable_grace_cycles, c.auto_enable) == (12, 20, 1000, 10, -0.17, 0.17, 13.5e6, 6.0e6, 3, 25, False)


@pytest.mark.parametrize("key, bad, bound, good, others", [
    ("sensor_timeout_cycles", 0, ">= 1", 1, {}), ("valve_status_timeout_cycles", 0, ">= 1", 1, {}),
    ("e2e_window_cycles", 0, ">= 1", 1, {}), ("e2e_budget", -1, ">= 0", 0, {}),
    ("position_min_m", -1.0, "> -1", -0.999, {}), ("position_max_m", 1.0, "< 1", 0.999, {}),
    # the other side of each soft limit: its own bound is reported, not the cross-field check
    ("position_min_m", 1.0, "< 1", 0.169, {}), ("position_max_m", -1.0, "> -1", -0.169, {}),
    ("pressure_max_pa", 0.0, "> 0", 0.5, {"supply_min_pa": 0.0}), ("supply_min_pa", -1.0, ">= 0", 0.0, {}),
    ("enable_low_cycles", 0, ">= 1", 1, {}),
    ("valve_enable_grace_cycles", 1, ">= 2", 2, {"valve_status_timeout_cycles": 1}),
])
def test_the_config_bounds(key, bad, bound, good, others):
    # found by mutation testing: the bound itself is in the message the user reads
    with pytest.raises(ConfigError) as err:
        from_mapping(SupervisorConfig, {**others, key: bad})
    assert str(err.value) == f"{key}: must be {bound}, got {bad!r}"
    assert getattr(from_mapping(SupervisorConfig, {**others, key: good}), key) == good


@pytest.mark.parametrize("values, message", [
    ({"position_min_m": 0.1, "position_max_m": 0.1}, "position_min_m must be below position_max_m"),
    ({"supply_min_pa": 7e6, "pressure_max_pa": 7e6}, "supply_min_pa must be below pressure_max_pa"),
    ({"valve_enable_grace_cycles": 20, "valve_status_timeout_cycles": 20},
     "valve_enable_grace_cycles must exceed valve_status_timeout_cycles"),
])
def test_the_cross_field_checks_are_strict(values, message):
    """Found by mutation testing: equal limits are refused (the suite only tried crossed ones)."""
    with pytest.raises(ConfigError) as err:
        from_mapping(SupervisorConfig, values)
    assert str(err.value) == f"top level: {message}"
    with pytest.raises(ValueError, match=f"^{message}$"):
        SupervisorConfig(**values)


def test_the_config_is_frozen_and_the_inputs_record_has_slots():
    """Found by mutation testing: a config cannot change under a running supervisor, and a
    misspelt input (``inputs.encoder_age = 0``) is an error instead of a silently ignored attribute."""
    with pytest.raises(dataclasses.FrozenInstanceError):
        CFG.sensor_timeout_cycles = 50  # type: ignore[misc]
    with pytest.raises(AttributeError):
        SupervisorInputs().encoder_age = 0  # type: ignore[attr-defined]


def test_the_inputs_before_the_first_frame():
    """Found by mutation testing: the record the loop starts from says "nothing received yet"."""
    i = SupervisorInputs()
    assert (i.encoder_age_cycles, i.pressure_age_cycles, i.valve_status_age_cycles) == (NEVER, NEVER, NEVER)
    assert (i.e2e_errors_total, i.encoder_fault, i.pressure_fault, i.watchdog_missed) == (0, False, False, False)
    assert (i.position_m, i.p1_pa, i.p2_pa, i.supply_pa, i.output_current_a, i.command_target_m) == (0.0,) * 6
    assert i.valve_state is ValveState.INIT and i.command is C.NONE and i.command_trajectory is TrajectoryId.HOLD
    assert all(type(v) is bool for v in (i.encoder_fault, i.pressure_fault, i.watchdog_missed))


def test_a_new_supervisor():
    """Found by mutation testing: the state before the first update."""
    sup = Supervisor(CFG)
    assert (sup.state, sup.fault, sup.fault_ns, sup.state_since_ns, sup.state_changed) == (S.INIT, F.NONE, None,
                                                                                           None, False)
    assert (sup.trajectory, sup.target_m, sup.selection_seq) == (TrajectoryId.HOLD, 0.0, 0)
    assert type(sup.trajectory) is TrajectoryId and type(sup.target_m) is float
    assert (sup.commands_accepted, sup.commands_refused, sup.e2e_errors_in_window) == (0, 0, 0)
    given = Supervisor(CFG, trajectory=2, target_m=1)  # type: ignore[arg-type]
    assert (given.trajectory, given.target_m) == (TrajectoryId(2), 1.0)
    assert type(given.trajectory) is TrajectoryId and type(given.target_m) is float


def test_transitions_are_time_stamped():
    """Found by mutation testing: ``state_since_ns`` is the first update's time, then each
    transition's; ``fault_ns`` is the time of the update that latched the fault."""
    rig = Rig()
    rig.k = 7
    rig.step(no_sensors())                      # INIT -> WAIT_SENSORS at 7 ms
    assert rig.sup.state_since_ns == 7_000_000
    rig.run(no_sensors(), 3)
    assert rig.sup.state_since_ns == 7_000_000  # no transition, no new time stamp
    rig.step(good())                            # -> READY at 11 ms
    assert rig.sup.state_since_ns == 11_000_000
    rig.step(good(position_m=0.5))              # -> SAFE at 12 ms
    assert (rig.sup.state_since_ns, rig.sup.fault_ns) == (12_000_000, 12_000_000)
    rig.run(good(), 3)
    rig.step(good(), C.RESET)                   # -> READY at 16 ms
    assert (rig.sup.state_since_ns, rig.sup.fault_ns) == (16_000_000, None)


def test_the_first_update_stamps_its_time_even_without_a_transition():
    sup = Supervisor(CFG)
    sup.trip(F.SHUTDOWN)
    sup.update(5, no_sensors())                 # INIT -> SAFE
    assert (sup.state_since_ns, sup.fault_ns) == (5, 5)
    idle = Supervisor(CFG)
    idle.state = S.SAFE                         # (no transition possible without RESET)
    idle.update(9, no_sensors())
    assert idle.state_since_ns == 9


def test_e2e_window_is_exactly_e2e_window_cycles_long():
    """Found by mutation testing: an error leaves the window after exactly ``e2e_window_cycles``
    updates, on every turn of the ring buffer (the suite's windows were not probed at the edge)."""
    cfg = SupervisorConfig(e2e_window_cycles=10, e2e_budget=5)
    rig = rig_in(S.READY, cfg)
    inputs = good()
    for _ in range(5):                          # 5 turns: the ring buffer wraps 4 times or more
        inputs.e2e_errors_total += 1
        rig.step(inputs)
        assert rig.sup.e2e_errors_in_window == 1
        rig.run(inputs, 9)
        assert rig.sup.e2e_errors_in_window == 1  # 10 updates, the error's among them
        rig.run(inputs, 1)
        assert rig.sup.e2e_errors_in_window == 0
    assert rig.sup.state == S.READY


@pytest.mark.parametrize("age", ["encoder_age_cycles", "pressure_age_cycles", "valve_status_age_cycles"])
def test_a_sensor_exactly_as_old_as_its_timeout_is_fresh(age):
    """Found by mutation testing: ``age <= timeout`` is fresh, ``timeout + 1`` is not (the suite
    tried ``timeout + 1`` only)."""
    timeout = CFG.valve_status_timeout_cycles if age.startswith("valve") else CFG.sensor_timeout_cycles
    rig = rig_in(S.WAIT_SENSORS)
    assert rig.step(good(**{age: timeout})) == S.READY              # _sensors_valid
    rig = rig_in(S.TRACKING)
    assert rig.run(good(**ENABLED, **{age: timeout}), 30) == S.TRACKING  # _first_fault
    # fresh data is judged: a flagged or out-of-range value at that age is a fault
    judged = {"encoder_age_cycles": dict(position_m=0.2), "pressure_age_cycles": dict(p1_pa=20e6),
              "valve_status_age_cycles": dict(valve_state=ValveState.FAULT)}[age]
    expected = {"encoder_age_cycles": F.POSITION_LIMIT, "pressure_age_cycles": F.PRESSURE_LIMIT,
                "valve_status_age_cycles": F.VALVE_FAULT}[age]
    assert rig.step(good(**{**ENABLED, age: timeout, **judged})) == S.SAFE and rig.sup.fault == expected


@pytest.mark.parametrize("at_limit", [dict(position_m=-0.17), dict(position_m=0.17), dict(p1_pa=13.5e6),
                                      dict(p2_pa=13.5e6), dict(supply_pa=13.5e6), dict(supply_pa=6.0e6)])
def test_a_value_exactly_at_a_limit_is_within_it(at_limit):
    """Found by mutation testing: the soft limits are inclusive."""
    rig = rig_in(S.TRACKING)
    assert rig.run(good(**ENABLED, **at_limit), 30) == S.TRACKING and rig.sup.fault == F.NONE


@pytest.mark.parametrize("target_m", [-0.17, 0.17])
def test_a_target_exactly_at_a_soft_limit_is_accepted(target_m):
    rig = rig_in(S.TRACKING)
    rig.step(good(**ENABLED), C.TARGET, command_target_m=target_m)
    assert (rig.sup.target_m, rig.sup.selection_seq, rig.sup.commands_accepted) == (target_m, 1, 2)


def test_commands_are_counted_one_by_one():
    """Found by mutation testing: accepted and refused commands each count exactly once."""
    rig = rig_in(S.READY)
    rig.step(good(), C.ENABLE)                               # accepted: -> TRACKING
    rig.step(good(**ENABLED), C.ENABLE)                      # accepted: already TRACKING
    rig.step(good(**ENABLED), C.TRAJECTORY, command_trajectory=TrajectoryId.SINE)
    rig.step(good(**ENABLED), C.TRAJECTORY, command_trajectory=TrajectoryId.POINT_TO_POINT)
    assert (rig.sup.selection_seq, rig.sup.commands_accepted, rig.sup.commands_refused) == (2, 4, 0)
    rig.step(good(**ENABLED), C.RESET)                       # refused: nothing to reset
    rig.step(good(**ENABLED), C.DISABLE)                     # accepted: -> SAFE
    rig.step(good(), C.DISABLE)                              # accepted: already SAFE
    assert (rig.sup.commands_accepted, rig.sup.commands_refused) == (6, 1)
    rig.step(good(), C.RESET)                                # accepted: -> READY
    assert rig.sup.state == S.READY
    assert (rig.sup.commands_accepted, rig.sup.commands_refused) == (7, 1)
