"""Issue 22: pressure over-range as a status, two answers to one SYNC, the chattering monitor,
a frozen pressure transducer -- each case first reproduced on the code before it (issue-20's tip).
"""

from __future__ import annotations

import dataclasses

import pytest
from lockstep_util import daemon_config, emulator_config, rig, run_until

from hydrarc.daemon.cycle.window import SampleWindow
from hydrarc.daemon.supervisor import SupervisorConfig, SupervisorInputs
from hydrarc.dbc.enums import DaemonState as S
from hydrarc.dbc.enums import FaultCode as F
from hydrarc.emulator.scenario import ForceProfile, ScenarioConfig
from hydrarc.emulator.sensors import SensorFault
from hydrarc.harness.lockstep import Frame


def run(trajectory="sine", scenario=None, cycles=4000, profile="native", **dkw):
    """Lockstep on the shipped configs until SAFE or ``cycles``; ``parameter_set="r1k"`` in dkw for
    the findings made with the paper's set (the soak), which the rig's set (issue 17) does not show."""
    r = rig(daemon_config(trajectory=trajectory, profile=profile, **dkw), emulator_config(scenario, profile=profile))
    sup = r.core.supervisor
    run_until(r, lambda r: sup.state == S.SAFE, cycles)
    return r, sup, r.core.summary()


# -- pressure over-range: a status, not a fault -------------------------------------------------

@pytest.mark.parametrize("profile", ["native", "canopen"])
def test_a_hard_move_that_cavitates_a_chamber_is_no_sensor_fault(profile):
    """The point-to-point move cavitates chamber 2 on its deceleration (the soak's finding): the
    transducer clamps at 0 Pa and flags over-range; before, its Fault bit made SENSOR_FAULT. With
    the paper's set: the rig's set (the default) does not cavitate on this move at all (0 samples).
    CANopen's TPDO has no status bit: a reading at the range's end is counted (session 3; before,
    0 counted there)."""
    r, sup, s = run("point-to-point", parameter_set="r1k", profile=profile)
    assert sup.state == S.TRACKING and sup.fault == F.NONE
    assert s["pressure_over_range_samples"] > 0  # counted, reported


@pytest.mark.parametrize("profile", ["native", "canopen"])
def test_no_over_range_is_counted_on_the_paper_sine(profile):
    r, sup, s = run("sine", cycles=3000, profile=profile)
    assert sup.state == S.TRACKING and s["pressure_over_range_samples"] == 0


@pytest.mark.parametrize("profile", ["native", "canopen"])
@pytest.mark.parametrize("force_n", [6000.0, -6000.0, 4000.0])
def test_a_load_beyond_the_stall_force_trips_overload_early(profile, force_n):
    """More than the axis can hold (A Ps = 3.47 kN): the load drives the piston back, the loaded
    chamber is compressed above the supply. Before (issue 22's first round) nothing saw it until a
    chamber reached 13.5 MPa, PRESSURE_LIMIT 108 cycles after the step with the piston 115 mm off
    its path (a 4 kN load: POSITION_LIMIT after 311); now OVERLOAD 50 samples at the stall force."""
    scenario = ScenarioConfig(forces=(ForceProfile(kind="constant", force_n=force_n, start_s=0.3),))
    r = rig(daemon_config(profile=profile), emulator_config(scenario, profile=profile))
    sup = r.core.supervisor
    n = run_until(r, lambda r: sup.state == S.SAFE, 1000)  # the step at cycle 300 (0.3 s)
    assert sup.fault == F.OVERLOAD
    assert 350 <= n <= 360                   # the pressure built, then 50 samples at the stall force
    assert abs(r.core.error_m) < 0.04        # off the path by 33-35 mm at the trip, not 115 mm
    assert r.core.summary()["pressure_over_range_samples"] > 0  # natively the status bit, CANopen the range's end


@pytest.mark.parametrize("parameter_set", ["rig", "r1k"])
@pytest.mark.parametrize("force_n", [3000.0, -3000.0, 1500.0])
def test_a_load_the_axis_can_hold_keeps_tracking(parameter_set, force_n):
    """3 kN (87 % of the stall force) reaches it in the step's transient only: 12 samples with the
    rig's set, up to 43 with the paper's (r1k) -- under the check's 50."""
    scenario = ScenarioConfig(forces=(ForceProfile(kind="constant", force_n=force_n, start_s=0.3),))
    r, sup, s = run(scenario=scenario, cycles=2000, parameter_set=parameter_set)
    assert sup.state == S.TRACKING, sup.fault
    assert r.core.overload.count < 50


def test_overload_check_counts_fresh_samples_at_the_stall_force_in_a_row():
    from hydrarc.daemon.plausibility import OverloadCheck

    ck = OverloadCheck(3, 1.0)
    ps = 10e6
    assert not ck.update(10e6, 0.0, ps) and not ck.update(11e6, 0.5e6, ps)   # 2 of 3
    assert not ck.update(9e6, 0.5e6, ps)                                     # 8.5 MPa: the run ends
    assert [ck.update(0.0, 10.2e6, ps) for _ in range(4)] == [False, False, True, True]  # either direction
    ck.reset()
    assert not ck.update(12e6, 0.0, ps)
    off = OverloadCheck(0, 1.0)
    assert not any(off.update(13e6, 0.0, ps) for _ in range(100))


@pytest.mark.parametrize("profile", ["native", "canopen"])
def test_a_1_5kn_load_step_keeps_tracking(profile):
    scenario = ScenarioConfig(forces=(ForceProfile(kind="constant", force_n=1500.0, start_s=0.3),))
    r, sup, s = run(scenario=scenario, profile=profile)
    assert sup.state == S.TRACKING, (sup.fault, s.get("device_fault"))


@pytest.mark.parametrize("profile, fault", [("native", F.SENSOR_FAULT), ("canopen", F.DEVICE_EMCY)])
def test_a_broken_transducer_still_is_a_fault(profile, fault):
    scenario = ScenarioConfig(sensor_faults=(SensorFault(sensor="pressure", kind="fault_flag", start_s=0.3),))
    r, sup, s = run(scenario=scenario, profile=profile)
    assert sup.state == S.SAFE and sup.fault == fault


# -- two answers to one SYNC ----------------------------------------------------------------------

def test_two_samples_of_one_sensor_in_one_window_are_neither_used_and_count_as_e2e_errors():
    """Before, the last one won: a forged sample after the real one was the cycle's."""
    w = SampleWindow(SupervisorConfig(), lambda t, x: None)
    inp = SupervisorInputs()
    w.begin(0, 0)
    w.encoder(0.01, 0.0, True, 0)
    w.pressure(5e6, 5e6, 10e6, 0)
    w.close(0.0)
    w.to_supervisor(inp)
    w.begin(1, 1)
    w.encoder(0.011, 0.0, True, 0)
    w.encoder(0.05, 0.0, True, 0)   # a forged one
    w.encoder(0.012, 0.0, True, 0)  # and a third: the window stays spoilt
    w.pressure(5e6, 5e6, 10e6, 0)
    w.pressure(1e6, 1e6, 10e6, 0)
    w.close(0.001)
    bits = w.to_supervisor(inp)
    assert bits & 3 == 0                   # neither ENCODER nor PRESSURE is this cycle's
    assert w.duplicate_samples == 3
    assert inp.encoder_age_cycles == 1 and inp.position_m == 0.01  # the last good one, aged


def test_a_forged_canopen_tpdo_after_the_real_one_is_not_the_sample():
    r = rig(daemon_config(profile="canopen"), emulator_config(profile="canopen"))
    run_until(r, lambda r: False, 300)
    core = r.core
    enc = r.contract.message("ENCODER_TPDO1")

    def forge(frames):
        if any(f.frame_id == enc.frame_id for f in frames):
            data = enc.encode((0.05, 0.0))
            return [*frames, Frame(enc.frame_id, data, len(data))]
        return frames

    e2e = core.inputs.e2e_errors_total
    r.cycle(to_daemon=forge)
    assert core.position_m != pytest.approx(0.05)
    assert core.summary()["duplicate_samples"] == 1 and core.inputs.e2e_errors_total == e2e + 1
    assert core.supervisor.state == S.TRACKING  # within the budget


def test_a_forged_native_encoder_after_the_real_one_is_rejected_by_its_counter():
    """Natively the alive counter already rejects a second frame with this SYNC's counter
    (COUNTER_REPEAT, an E2E error); with another counter it is stale. Either way not the sample."""
    r = rig(daemon_config(), emulator_config())
    run_until(r, lambda r: False, 300)
    core = r.core
    enc = r.contract.message("ENCODER")

    def forge(frames):
        if any(f.frame_id == enc.frame_id for f in frames):
            data = enc.encode_mapping({"ENCODER_Position": 0.05, "ENCODER_Velocity": 0.0,
                                       "ENCODER_VelocityValid": 1}, core.window.sync_counter)
            return [*frames, Frame(enc.frame_id, data, len(data))]
        return frames

    r.cycle(to_daemon=forge)
    assert core.position_m != pytest.approx(0.05)
    assert core.summary()["rejected"] == {"ENCODER": {"COUNTER_REPEAT": 1}}


# -- a frozen pressure transducer -----------------------------------------------------------------

@pytest.mark.parametrize("parameter_set", ["rig", "r1k"])
@pytest.mark.parametrize("trajectory", ["sine", "fast-sine", "point-to-point", "hold"])
def test_a_stuck_pressure_transducer_is_caught_where_the_spool_swings(trajectory, parameter_set):
    """Before: not detected (harmless here: the law runs on a stale load pressure). Then: P1 and
    P2 bit-for-bit unchanged over 20 samples while the spool swung >= 20 % of its stroke, which
    with the rig's set (the default) missed the fast sine for 12 s (its spool swings 2.6 % in 20
    samples); now >= 2 %: caught 90-126 cycles after the transducer stuck (point-to-point r1k 20)."""
    scenario = ScenarioConfig(sensor_faults=(SensorFault(sensor="pressure", kind="stuck", start_s=0.5),))
    r, sup, s = run(trajectory, scenario, cycles=1000, parameter_set=parameter_set)
    assert sup.state == S.SAFE and sup.fault == F.PRESSURE_FROZEN


@pytest.mark.parametrize("parameter_set", ["rig", "r1k"])
@pytest.mark.parametrize("trajectory", ["sine", "fast-sine", "point-to-point", "hold"])
def test_a_quiet_healthy_transducer_never_trips_the_frozen_pressure_check(trajectory, parameter_set):
    """The false alarm the lower swing threshold could bring: a transducer without noise (only its
    250 Pa steps) reads the same value in a row where the pressure truly stands still -- then the
    spool does not swing 2 % of its stroke (a rest's jitter < 0.4 %)."""
    ecfg = emulator_config()
    ecfg = dataclasses.replace(ecfg, sensors=dataclasses.replace(
        ecfg.sensors, pressure=dataclasses.replace(ecfg.sensors.pressure, noise_pa=0.0)))
    r = rig(daemon_config(trajectory=trajectory, parameter_set=parameter_set), ecfg)
    sup = r.core.supervisor
    assert run_until(r, lambda r: sup.state == S.SAFE, 3000) == -1, sup.fault


@pytest.mark.parametrize("trajectory, disturbance", [("sine", False), ("sine", True), ("fast-sine", False),
                                                     ("point-to-point", False)])
def test_the_paper_scenarios_never_warn_of_chattering_nor_trip_a_frozen_sensor(trajectory, disturbance):
    scenario = ScenarioConfig(forces=(ForceProfile(kind="constant", force_n=196.0, start_s=0.0, end_s=1.0),)) \
        if disturbance else None
    r, sup, s = run(trajectory, scenario, cycles=4500 if trajectory != "point-to-point" else 2000)
    assert sup.state == S.TRACKING
    assert s["chattering_episodes"] == 0 and not r.core.chattering.warning


def test_frozen_pressure_check_needs_both_still_pressures_and_a_swinging_spool():
    from hydrarc.daemon.plausibility import FrozenPressureCheck

    ck = FrozenPressureCheck(4, 1e-3)
    spool = [0.0, 1e-3, 0.0, 1e-3, 0.0, 1e-3]
    assert not any(ck.update(5e6, 4e6, x) for x in spool[:4])  # the first sample starts the run
    assert ck.update(5e6, 4e6, spool[4])                         # 4 unchanged after it, swing 1 mm
    ck.reset()
    assert not any(ck.update(5e6, 4e6, 0.0) for _ in range(10))  # still pressures, still spool: a steady hold
    ck.reset()
    assert not any(ck.update(5e6 + 250.0 * (i % 2), 4e6, spool[i % 6]) for i in range(10))  # P1 moves
    off = FrozenPressureCheck(0, 1e-3)
    assert not any(off.update(5e6, 4e6, spool[i % 6]) for i in range(50))


# -- the law's chattering --------------------------------------------------------------------------

def _chattering_run(safe: bool):
    """The soak's chattering, reproduced: a load far lighter than the nominal 100 kg (25 kg) drives
    theta1 (A Sc3 / m) to its upper bound 4.0 -- as the soak's episode at t = 25.9 s (seed 1),
    theta = (4.0, -0.81, 1.549) -- and the 1 kHz law falls into a full-scale limit cycle, +-0.1 A
    alternating every cycle. With the paper's set, as in the soak: the rig's set (issue 17, the
    default) keeps tracking this plant without chattering (0 episodes in 6000 cycles)."""
    from hydrarc.daemon.plausibility import ChatteringParams
    from hydrarc.emulator.scenario import ParameterChange

    scenario = ScenarioConfig(parameter_changes=(ParameterChange(at_s=0.2, mass_kg=25.0),))
    r = rig(daemon_config(sensors={"chattering": ChatteringParams(safe=safe)}, parameter_set="r1k"),
            emulator_config(scenario))
    return r


def test_the_soaks_chattering_is_detected_as_a_warning_in_telem_status():
    r = _chattering_run(safe=False)
    core = r.core
    status_id = r.contract.message("TELEM_STATUS").frame_id
    n = run_until(r, lambda r: core.chattering_started, 6000)
    assert n > 0 and core.chattering.warning and core.chattering.episodes == 1
    assert core.supervisor.state == S.TRACKING          # a warning only, by default
    assert abs(core.current_a) == pytest.approx(0.1)    # full scale
    warned = []
    for _ in range(100):
        r.cycle()
        for fid, data in core.outbox:
            if fid == status_id:
                warned.append(r.contract.message("TELEM_STATUS").decode(data))
    i = r.contract.message("TELEM_STATUS").index("TELEM_STATUS_ChatteringWarning")
    assert warned and all(v[i] == 1 for v in warned)
    assert core.summary()["chattering_episodes"] == 1


def test_chattering_trips_safe_when_configured():
    r = _chattering_run(safe=True)
    sup = r.core.supervisor
    assert run_until(r, lambda r: sup.state == S.SAFE, 6000) > 0
    assert sup.fault == F.CHATTERING


def test_chattering_monitor_counts_full_scale_sign_flips_only():
    from hydrarc.daemon.plausibility import ChatteringMonitor

    mon = ChatteringMonitor(10, 0.09, 0.8)
    assert not any(mon.update(0.05 * (-1) ** k) for k in range(50))        # below full scale
    assert not any(mon.update(0.1) for _ in range(50))                      # saturated, no flips
    started = [mon.update(0.1 * (-1) ** k) for k in range(10)]
    assert started.count(True) == 1 and mon.warning                           # 8 flips of 10
    assert not any(mon.update(0.1) for _ in range(5)) and mon.warning        # hysteresis
    for _ in range(10):
        mon.update(0.1)
    assert not mon.warning and mon.episodes == 1
    off = ChatteringMonitor(0, 0.09, 0.8)
    assert not any(off.update(0.1 * (-1) ** k) for k in range(50))
