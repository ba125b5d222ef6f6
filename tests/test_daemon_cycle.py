"""hydrarc.daemon.cycle: the pure per-cycle core, driven by exact frame streams (no bus, no sleep)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from hydrarc.daemon.config import DaemonConfig, load_daemon_config
from hydrarc.daemon.plausibility import FrozenEncoderCheck, FrozenEncoderParams, FrozenPressureParams
from hydrarc.daemon.cycle import ControlCycle
from hydrarc.profiles.native import fixtures
from hydrarc.dbc.enums import DaemonState, FaultCode, OperatorCommand, TrajectoryId, ValveState
from hydrarc.profiles.native.enums import NodeState
from hydrarc.profiles.native import load_contract

CONTRACT = load_contract()
PERIOD_NS = 1_000_000


def make_core(delay_compensation_s: float | None = None, actuation: str | None = None, **supervisor) -> ControlCycle:
    """The shipped config/daemon.yaml with auto-enable and plain CAN operator commands (the
    tests send OPERATOR_CMD frames; the rig's file ignores them). ``delay_compensation_s``
    given: an on-receipt valve with that delay predicted (the file: on-sync); ``actuation``: the mode."""
    cfg = load_daemon_config("config/daemon.yaml")
    # the scripted dropouts below are timed for a 5-cycle sensor timeout (the file's is 10)
    sup = dataclasses.replace(cfg.supervisor, **{"auto_enable": True, "sensor_timeout_cycles": 5, **supervisor})
    # the scripted Rig's position and pressures do not follow the valve: no frozen-encoder or
    # frozen-pressure check (tested on their own, and in closed loop in tests/test_fault_matrix.py)
    cfg = dataclasses.replace(cfg, supervisor=sup,
                              operator_can=dataclasses.replace(cfg.operator_can, mode="plain"),
                              sensors=dataclasses.replace(cfg.sensors, frozen_encoder=FrozenEncoderParams(cycles=0),
                                                          frozen_pressure=FrozenPressureParams(cycles=0)))
    if delay_compensation_s is not None or actuation is not None:
        cfg = dataclasses.replace(
            cfg, loop=dataclasses.replace(cfg.loop, actuation=actuation or "on-receipt"),
            controller=dataclasses.replace(cfg.controller, params=dataclasses.replace(
                cfg.controller.params, delay_compensation_s=delay_compensation_s or 0.0)))
    return fixtures.make_core(cfg, CONTRACT)


class Rig:
    """Encodes the sensor nodes' answers exactly as the emulator would (own alive counters)."""

    def __init__(self) -> None:
        self.codecs = {n: CONTRACT.message(n) for n in ("ENCODER", "PRESSURE", "VALVE_STATUS", "OPERATOR_CMD")}
        self.counters = dict.fromkeys(self.codecs, 0)
        self.position_m = 0.0
        self.valve_state = ValveState.DISABLED

    def frame(self, name: str, counter: int | None = None, **values) -> tuple[int, bytes]:
        codec = self.codecs[name]
        c = self.counters[name] if counter is None else counter
        self.counters[name] = (c + 1) % 15
        return codec.frame_id, codec.encode_mapping({f"{name}_{k}": v for k, v in values.items()}, c)

    def encoder(self, **kw):
        v = {"Position": self.position_m, "Velocity": 0.0, "VelocityValid": 1, "Fault": 0}
        v.update(kw)
        return self.frame("ENCODER", **v)

    def pressure(self, **kw):
        v = {"P1": 5.17e6, "P2": 5.17e6, "PS": 10.34e6, "Fault": 0}
        v.update(kw)
        return self.frame("PRESSURE", **v)

    def status(self, **kw):
        v = {"State": int(self.valve_state), "Spool": 0.0, "Current": 0.0, "FaultBits": 0}
        v.update(kw)
        return self.frame("VALVE_STATUS", **v)

    def operator(self, command: OperatorCommand, trajectory: int = 0, target_m: float = 0.0):
        return self.frame("OPERATOR_CMD", Command=int(command), Trajectory=trajectory, Target=target_m)


def decode_cmd(payload: bytes) -> tuple[int, int, float]:
    codec = CONTRACT.message("VALVE_CMD")
    v = codec.decode(payload)
    return (v[codec.index("VALVE_CMD_Enable")], v[codec.index("VALVE_CMD_FailSafe")],
            v[codec.index("VALVE_CMD_Current")])


def run_cycle(core: ControlCycle, rig: Rig, k: int, frames=None, *, encoder=True, pressure=True):
    """One cycle: SYNC, the rig's answers (or ``frames``), compute; returns the decoded command."""
    now = k * PERIOD_NS
    sync = core.begin_cycle(k, now)
    sync_counter = CONTRACT.message("SYNC").decode(sync)[1]
    if frames is None:
        frames = []
        if encoder:
            frames.append(rig.encoder())
        else:  # a dropout still uses up the node's counter value (one per SYNC, as the emulator)
            rig.counters["ENCODER"] = (rig.counters["ENCODER"] + 1) % 15
        if pressure:
            frames.append(rig.pressure())
        else:
            rig.counters["PRESSURE"] = (rig.counters["PRESSURE"] + 1) % 15
        if sync_counter % 5 == 0:
            frames.append(rig.status())
    for fid, data in frames:
        core.on_frame(fid, data, len(data), now + 1000)
    payload = core.compute(core.timebase.lockstep(k, now + 2000))
    enable, failsafe, current = decode_cmd(payload)
    # the emulated driver: ENABLED on a rising edge of Enable, FAILSAFE on FailSafe
    if failsafe:
        rig.valve_state = ValveState.FAILSAFE
    elif enable:
        rig.valve_state = ValveState.ENABLED
    elif rig.valve_state != ValveState.FAILSAFE:
        rig.valve_state = ValveState.DISABLED
    if rig.valve_state == ValveState.FAILSAFE and not failsafe and not enable:
        rig.valve_state = ValveState.DISABLED  # valid commands resumed: next rising edge enables
    return enable, failsafe, current


def test_start_up_sequence_reaches_tracking_with_a_rising_edge():
    core, rig = make_core(), Rig()
    bits = [run_cycle(core, rig, k)[:2] for k in range(12)]
    states = core.supervisor.state
    assert bits[0] == (0, 0)                      # WAIT_SENSORS: Enable 0, FailSafe 0
    assert (0, 0) in bits[:5] and bits[-1] == (1, 0)
    first_enable = bits.index((1, 0))
    assert all(b == (0, 0) for b in bits[:first_enable])  # the low commands before the edge
    assert states == DaemonState.TRACKING
    assert core.sensors_seen


def test_bad_crc_repeated_counter_and_wrong_dlc_are_rejected_counted_never_used():
    core, rig = make_core(), Rig()
    for k in range(20):
        run_cycle(core, rig, k)
    assert core.supervisor.state == DaemonState.TRACKING
    good_position = core.inputs.position_m

    k = 20
    fid, good = rig.encoder(Position=0.1)
    bad_crc = bytes([good[0] ^ 0x01]) + good[1:]
    run_cycle(core, rig, k, [(fid, bad_crc), rig.pressure()])
    assert core.checkers[fid].rejected_by_reason() == {"CRC": 1}
    assert core.inputs.position_m == good_position      # never used
    assert core.inputs.encoder_age_cycles == 1          # and not counted as a sample

    k += 1
    fid, first = rig.encoder(Position=0.0)
    _, repeat = rig.encoder(Position=0.1, counter=rig.counters["ENCODER"] - 1)  # same counter again
    run_cycle(core, rig, k, [(fid, first), (fid, repeat), rig.pressure()])
    assert core.checkers[fid].rejected_by_reason() == {"CRC": 1, "COUNTER_REPEAT": 1}
    assert core.inputs.position_m == 0.0                # the repeat (0.1 m) was not used

    k += 1
    fid, frame = rig.encoder(Position=0.1)
    run_cycle(core, rig, k, [(fid, frame[:7]), rig.pressure()])  # DLC 7 instead of 8
    assert core.checkers[fid].rejected_by_reason() == {"CRC": 1, "COUNTER_REPEAT": 1, "DLC": 1}
    assert core.inputs.position_m == 0.0
    assert core.summary()["rejected"] == {"ENCODER": {"CRC": 1, "COUNTER_REPEAT": 1, "DLC": 1}}
    assert core.supervisor.state == DaemonState.TRACKING  # 3 errors: within the E2E budget


def test_e2e_errors_beyond_budget_go_safe():
    core, rig = make_core(e2e_budget=3), Rig()
    for k in range(15):
        run_cycle(core, rig, k)
    assert core.supervisor.state == DaemonState.TRACKING
    fid, good = rig.pressure()
    bad = bytes([good[0] ^ 0xFF]) + good[1:]
    for k in range(15, 20):
        run_cycle(core, rig, k, [rig.encoder(), (fid, bad), rig.pressure()])
    assert core.supervisor.state == DaemonState.SAFE
    assert core.supervisor.fault == FaultCode.E2E_BUDGET


@pytest.mark.parametrize("missing", ["encoder", "pressure"])
def test_sensor_dropout_goes_safe_within_the_configured_cycles_with_the_failsafe_command(missing):
    core, rig = make_core(sensor_timeout_cycles=4), Rig()
    for k in range(20):
        run_cycle(core, rig, k)
    assert core.supervisor.state == DaemonState.TRACKING
    cmds = []
    for k in range(20, 30):
        cmds.append(run_cycle(core, rig, k, encoder=missing != "encoder", pressure=missing != "pressure"))
        if core.supervisor.state == DaemonState.SAFE:
            break
    # age 1..4 are tolerated, age 5 (> 4 cycles missing) trips
    assert len(cmds) == 5
    assert core.supervisor.fault == (FaultCode.ENCODER_TIMEOUT if missing == "encoder" else FaultCode.PRESSURE_TIMEOUT)
    assert cmds[-1] == (0, 1, 0.0)                       # Enable 0, FailSafe 1, current 0
    for k in range(30, 40):                              # latched, even when the sensor is back
        assert run_cycle(core, rig, k) == (0, 1, 0.0)
    assert core.supervisor.state == DaemonState.SAFE


def test_reset_after_safe_needs_an_operator_and_re_engages():
    core, rig = make_core(), Rig()
    for k in range(15):
        run_cycle(core, rig, k)
    for k in range(15, 22):
        run_cycle(core, rig, k, encoder=False)
    assert core.supervisor.state == DaemonState.SAFE
    # the first encoder frame after the dropout answers the newest SYNC: a resync (issue 19), not a
    # COUNTER_JUMP -- the SYNCs it left unanswered were all sent by the daemon
    run_cycle(core, rig, 22)
    assert "ENCODER" not in core.intake.rejected_by_message()
    assert core.intake.resynced_frames().get("ENCODER") == 1
    k = 23
    run_cycle(core, rig, k, [rig.encoder(), rig.pressure(), rig.status(), rig.operator(OperatorCommand.RESET)])
    assert core.supervisor.state == DaemonState.READY
    for k in range(24, 35):
        run_cycle(core, rig, k)
    assert core.supervisor.state == DaemonState.TRACKING and core.supervisor.drive


def test_operator_disable_and_trajectory_selection():
    core, rig = make_core(auto_enable=False), Rig()
    for k in range(5):
        run_cycle(core, rig, k)
    assert core.supervisor.state == DaemonState.READY
    run_cycle(core, rig, 5, [rig.encoder(), rig.pressure(), rig.status(),
                             rig.operator(OperatorCommand.TRAJECTORY, trajectory=int(TrajectoryId.HOLD))])
    run_cycle(core, rig, 6, [rig.encoder(), rig.pressure(), rig.operator(OperatorCommand.ENABLE)])
    for k in range(7, 30):
        run_cycle(core, rig, k)
    assert core.supervisor.state == DaemonState.TRACKING
    assert core.supervisor.trajectory == TrajectoryId.HOLD
    assert abs(core.desired_m) < 1e-4                    # holds where it engaged (x = 0; eq. 49 transient)
    run_cycle(core, rig, 30, [rig.encoder(), rig.pressure(), rig.status(), rig.operator(OperatorCommand.TARGET,
                                                                                        target_m=0.01)])
    for k in range(31, 400):
        run_cycle(core, rig, k)
    assert core.desired_m > 0.005                        # moving to the target (the rig does not follow)
    assert run_cycle(core, rig, 400, [rig.encoder(), rig.pressure(), rig.operator(OperatorCommand.DISABLE)]) == (0, 1,
                                                                                                                 0.0)
    assert core.supervisor.fault == FaultCode.OPERATOR_DISABLE


def test_a_disable_is_never_replaced_by_a_later_command_in_the_same_cycle():
    core, rig = make_core(), Rig()
    for k in range(30):
        run_cycle(core, rig, k)
    assert core.supervisor.state == DaemonState.TRACKING
    run_cycle(core, rig, 30, [rig.encoder(), rig.pressure(), rig.operator(OperatorCommand.DISABLE),
                              rig.operator(OperatorCommand.TARGET, target_m=0.01),
                              rig.operator(OperatorCommand.ENABLE)])
    assert run_cycle(core, rig, 31) == (0, 1, 0.0)
    assert core.supervisor.state == DaemonState.SAFE and core.supervisor.fault == FaultCode.OPERATOR_DISABLE
    assert core.summary()["commands_dropped"] == 2


def test_frames_outside_the_cycle_window_are_late_and_not_used():
    core, rig = make_core(), Rig()
    for k in range(10):
        run_cycle(core, rig, k)
    fid, data = rig.encoder(Position=0.05)
    core.on_frame(fid, data, 8, 0)   # between compute and the next SYNC
    assert core.window.late_frames == 1
    run_cycle(core, rig, 10, [rig.pressure()])
    assert core.inputs.position_m == 0.0 and core.inputs.encoder_age_cycles == 1


def test_nonfinite_controller_output_goes_safe_and_sends_zero():
    core, rig = make_core(), Rig()
    for k in range(15):
        run_cycle(core, rig, k)
    assert core.supervisor.drive
    core.controller.step = lambda *a, **kw: math.nan
    assert run_cycle(core, rig, 15) == (0, 1, 0.0)
    assert core.supervisor.fault == FaultCode.NONFINITE_OUTPUT


def test_current_is_always_clamped_to_the_configured_limit():
    core, rig = make_core(), Rig()
    for k in range(15):
        run_cycle(core, rig, k)
    core.controller.step = lambda *a, **kw: 5.0          # a law that ignored its own limit
    enable, failsafe, current = run_cycle(core, rig, 15)
    assert (enable, failsafe) == (1, 0) and current == pytest.approx(0.1, abs=1e-5)
    core.controller.step = lambda *a, **kw: -5.0
    assert run_cycle(core, rig, 16)[2] == pytest.approx(-0.1, abs=1e-5)
    assert core.summary()["max_abs_current_a"] == pytest.approx(0.1)


def test_an_exception_in_the_core_ends_in_failsafe_and_internal_error():
    core, rig = make_core(), Rig()
    for k in range(15):
        run_cycle(core, rig, k)

    def broken(*a, **kw):
        raise ZeroDivisionError("boom")

    core.controller.step = broken
    assert run_cycle(core, rig, 15) == (0, 1, 0.0)
    run_cycle(core, rig, 16)
    assert core.supervisor.state == DaemonState.SAFE and core.supervisor.fault == FaultCode.INTERNAL_ERROR
    assert "ZeroDivisionError" in core.status_text()


def test_telemetry_rates_are_the_dbcs_and_frames_decode():
    core, rig = make_core(), Rig()
    counts: dict[int, int] = {}
    for k in range(200):
        run_cycle(core, rig, k)
        for fid, data in core.outbox:
            counts[fid] = counts.get(fid, 0) + 1
            codec = CONTRACT.by_frame_id[fid]
            assert len(data) == codec.dlc and codec.crc(data) == data[0]
    ids = {n: CONTRACT.message(n).frame_id for n in ("TELEM_TRACKING", "TELEM_THETA", "TELEM_STATUS", "HB_HYDRARCD",
                                                      "TELEM_ESTIMATES_A", "TELEM_ESTIMATES_B")}
    assert counts == {ids["TELEM_TRACKING"]: 20, ids["TELEM_THETA"]: 4, ids["TELEM_STATUS"]: 4, ids["HB_HYDRARCD"]: 2,
                      ids["TELEM_ESTIMATES_A"]: 2, ids["TELEM_ESTIMATES_B"]: 2}
    st = CONTRACT.message("TELEM_STATUS")
    last = [d for fid, d in [(f, p) for f, p in core.outbox] if fid == st.frame_id]
    th = CONTRACT.message("TELEM_THETA").decode(core.telemetry.theta.codec.encode(core.telemetry.theta.row, 0))
    assert th[2] == pytest.approx(core.controller.theta_hat[0], abs=1e-4)
    assert last == [] or st.decode(last[0])[st.index("TELEM_STATUS_State")] == DaemonState.TRACKING


def test_shutdown_sends_failsafe_status_and_stopping_heartbeat():
    core, rig = make_core(), Rig()
    for k in range(20):
        run_cycle(core, rig, k)
    core.begin_shutdown()
    ids = [fid for fid, _ in core.outbox]
    cmd = dict(core.outbox)[CONTRACT.message("VALVE_CMD").frame_id]
    assert decode_cmd(cmd) == (0, 1, 0.0)
    hb = CONTRACT.message("HB_HYDRARCD")
    assert hb.decode(dict(core.outbox)[hb.frame_id])[hb.index("HB_HYDRARCD_NodeState")] == NodeState.STOPPING
    assert ids[0] == CONTRACT.message("VALVE_CMD").frame_id
    st = CONTRACT.message("TELEM_STATUS")
    status = st.decode(dict(core.outbox)[st.frame_id])
    # the last status of the log matches the fail-safe command just sent
    assert status[st.index("TELEM_STATUS_State")] == DaemonState.SAFE
    assert status[st.index("TELEM_STATUS_FaultCode")] == FaultCode.SHUTDOWN
    s = core.summary()
    assert s["state"] == "TRACKING" and s["fault"] == "NONE" and s["cycles"] == 20
    assert set(s) >= {"max_abs_error_m", "rms_error_m", "final_max_abs_error_m", "theta_hat_final",
                      "deadline_misses", "cycles", "state", "fault", "rejected", "max_abs_current_a"}


def test_velocity_source_estimator_ignores_the_encoder_velocity():
    cfg = load_daemon_config("config/daemon.yaml")
    cfg = dataclasses.replace(cfg, sensors=dataclasses.replace(cfg.sensors, velocity_source="estimator"),
                              supervisor=dataclasses.replace(cfg.supervisor, auto_enable=True))
    core, rig = fixtures.make_core(cfg, CONTRACT), Rig()
    for k in range(10):
        run_cycle(core, rig, k, [rig.encoder(Velocity=0.3), rig.pressure()] + ([rig.status()] if k % 5 == 0 else []))
    assert abs(core.velocity_mps) < 1e-3                 # the position does not move: the observer says ~0
    enc_core, rig2 = make_core(), Rig()
    for k in range(10):
        run_cycle(enc_core, rig2, k, [rig2.encoder(Velocity=0.3), rig2.pressure()] + ([rig2.status(
            )] if k % 5 == 0 else []))
    assert enc_core.velocity_mps == pytest.approx(0.3, abs=2e-5)


def test_config_defaults_equal_the_shipped_file():
    """Every value of config/daemon.yaml is the code default: realtime, on-sync actuation (the
    law predicts to the next SYNC, nothing to measure on the rig), no configured delay."""
    shipped = load_daemon_config("config/daemon.yaml")
    assert shipped == DaemonConfig()
    assert shipped.loop.timing == "realtime" and shipped.loop.actuation == "on-sync"
    assert shipped.controller.params.delay_compensation_s == 0.0
    demo = load_daemon_config("config/demo.yaml")
    assert demo.loop.timing == "lockstep" and demo.loop.actuation == "on-sync"


def test_on_sync_refuses_a_configured_delay():
    from hydrarc.config import ConfigError, from_mapping

    with pytest.raises(ConfigError, match="delay_compensation_s: must be 0 with loop.actuation on-sync"):
        from_mapping(DaemonConfig, {"controller": {"params": {"delay_compensation_s": 5.0e-4}}})
    from_mapping(DaemonConfig, {"loop": {"actuation": "on-receipt"},
                                "controller": {"params": {"delay_compensation_s": 5.0e-4}}})


def test_delay_compensation_must_be_shorter_than_the_period():
    from hydrarc.config import ConfigError, from_mapping

    with pytest.raises(ConfigError, match="controller.params.delay_compensation_s: must be < loop.period_s"):
        from_mapping(DaemonConfig, {"loop": {"actuation": "on-receipt"},
                                    "controller": {"params": {"delay_compensation_s": 1.0e-3}}})


def test_switching_the_trajectory_while_tracking_keeps_the_reference_continuous():
    core, rig = make_core(), Rig()
    desired = []
    for k in range(400):
        frames = None
        if k == 200:
            frames = [rig.encoder(), rig.pressure(), rig.status(),
                      rig.operator(OperatorCommand.TRAJECTORY, trajectory=int(TrajectoryId.HOLD))]
        run_cycle(core, rig, k, frames)
        desired.append(core.desired_m)
    assert core.supervisor.trajectory == TrajectoryId.HOLD and core.supervisor.state == DaemonState.TRACKING
    steps = [abs(b - a) for a, b in zip(desired[150:399], desired[151:400], strict=True)]
    # the sine moves up to 0.0785 m/s (79 um per cycle); a jump to the hold position would be mm
    assert max(steps) < 1e-4
    assert abs(desired[-1] - desired[-2]) < 1e-6     # settled: holding


def test_configured_point_to_point_stays_inside_the_soft_limits():
    cfg = load_daemon_config("config/daemon.yaml")
    cfg = dataclasses.replace(cfg, trajectory=dataclasses.replace(cfg.trajectory, name="point-to-point"),
                              supervisor=dataclasses.replace(cfg.supervisor, auto_enable=True))
    core, rig = fixtures.make_core(cfg, CONTRACT), Rig()
    for k in range(30):
        run_cycle(core, rig, k)
    motion = core.planner.motion
    assert motion.start_m == 0.0 and motion.end_m == pytest.approx(0.165)  # 0.3 m does not fit from 0
    rig.position_m = -0.15
    core2, rig2 = fixtures.make_core(cfg, CONTRACT), Rig()
    rig2.position_m = -0.15
    for k in range(30):
        run_cycle(core2, rig2, k)
    assert core2.planner.motion.end_m == pytest.approx(0.15)                      # the paper's 0.3 m move


def _scripted_stream(core: ControlCycle, rig: Rig) -> list:
    """Per cycle: the VALVE_CMD payload, the telemetry payloads, the core's outputs -- over an
    engagement, a sensor gap into SAFE, an operator RESET and re-engagement, and a trajectory
    switch while tracking."""
    out: list = []
    for k in range(400):
        rig.position_m = 1e-4 * math.sin(0.01 * k)  # a moving measurement: the law's output varies
        frames = None
        if k == 170:
            frames = [rig.encoder(), rig.pressure(), rig.status(), rig.operator(OperatorCommand.RESET)]
        elif k == 300:
            frames = [rig.encoder(), rig.pressure(),
                      rig.operator(OperatorCommand.TRAJECTORY, trajectory=int(TrajectoryId.FAST_SINE))]
        cmd = run_cycle(core, rig, k, frames, encoder=not 150 <= k < 158)  # gap -> ENCODER_TIMEOUT
        out.append((k, cmd, [bytes(p) for _, p in core.outbox], core.current_a, core.desired_m, core.error_m,
                    core.spool_m, core.velocity_mps, int(core.supervisor.state)))
    return out


def test_warm_up_leaves_the_command_stream_unchanged():
    """The warm-up runs on a throw-away core: the real one behaves bit for bit as without it."""
    cold, warm = make_core(), make_core()
    assert warm.warm_up() == 64
    assert warm.cycles == 0 and warm.supervisor.state == DaemonState.INIT
    assert warm.controller.theta_hat == cold.controller.theta_hat
    a, b = _scripted_stream(cold, Rig()), _scripted_stream(warm, Rig())
    assert cold.summary() == warm.summary()
    assert cold.stats.tracking_cycles > 300 and cold.supervisor.commands_accepted == 2
    assert a == b


def test_valve_status_after_the_compute_is_accounted_as_if_on_time():
    """Realtime does not wait for VALVE_STATUS: when it comes after the compute of its cycle it
    still counts as fresh for the supervisor and corrects the spool estimate at its sample time,
    so from the next cycle on the estimate is the on-time one (next test). 200 cycles with every
    status late: no VALVE_STATUS_TIMEOUT, tracking throughout."""
    on_time, late = make_core(), make_core()
    rig_a, rig_b = Rig(), Rig()
    for k in range(200):
        run_cycle(on_time, rig_a, k)
        # the late core: the status frame of a status cycle only after compute
        now = k * PERIOD_NS
        sync = late.begin_cycle(k, now)
        frames = [rig_b.encoder(), rig_b.pressure()]
        status_cycle = CONTRACT.message("SYNC").decode(sync)[1] % 5 == 0
        for fid, data in frames:
            late.on_frame(fid, data, len(data), now + 1000)
        assert late.law_samples_complete and (late.samples_complete != status_cycle)
        enable, failsafe, _ = decode_cmd(late.compute(late.timebase.lockstep(k, now + 2000)))
        if status_cycle:
            fid, data = rig_b.status(Spool=2e-6 * math.sin(0.05 * k))
            late.on_frame(fid, data, len(data), now + 3000)
        rig_b.valve_state = (ValveState.FAILSAFE if failsafe else ValveState.ENABLED if enable
                             else rig_b.valve_state if rig_b.valve_state == ValveState.ENABLED else ValveState.DISABLED)
    assert late.supervisor.state == DaemonState.TRACKING and late.supervisor.fault == FaultCode.NONE
    assert late.window.status_after_compute == 40 and late.summary()["status_after_compute"] == 40
    assert on_time.window.status_after_compute == 0
    assert late.window.late_frames == 0


def test_late_status_correction_equals_the_on_time_correction():
    """The estimator corrected after the compute (same sample time) ends where an on-time
    correction puts it, bit for bit."""
    a, b = make_core(), make_core()
    for core in (a, b):
        core.estimate.spool_estimator.update(0.0, 0.01)
        core.estimate.spool_estimator.update(0.001, 0.01)
    a.estimate.spool_estimator.update(0.002, 0.01, 3e-4)          # on time: propagate + correct
    b.estimate.spool_estimator.update(0.002, 0.01)                 # compute without the sample
    b.estimate.spool_estimator.update(0.002, 0.0, 3e-4)            # the late frame: correct at the same t_s
    assert a.estimate.spool_estimator.spool_m == b.estimate.spool_estimator.spool_m
    assert a.estimate.spool_estimator.null_offset_a == b.estimate.spool_estimator.null_offset_a
    assert a.estimate.spool_estimator.update(0.003, 0.01) == b.estimate.spool_estimator.update(0.003, 0.01)


def test_snapshot_attributes_describe_the_last_cycle():
    core, rig = make_core(), Rig()
    for k in range(10):
        run_cycle(core, rig, k)
    assert core.law_ran and core.fresh_bits == 3 and core.p1_pa == pytest.approx(5.17e6) and not core.pressure_fault
    run_cycle(core, rig, 10, encoder=False)
    assert not core.law_ran and core.fresh_bits == 2 + 4


# ---------------------------------------------------------------- transport-delay compensation


def _reference_spool(core: ControlCycle, delay_s: float, cycles: int, rig: Rig, **kw):
    """Run ``cycles`` cycles; per cycle (the core's spool estimate, the one of an independent
    SpoolEstimator fed the currents actually sent: on-receipt u[k-2] until t_{k-1} + delay, then
    u[k-1]; on-sync u[k-2] until t_k, when u[k-1] is applied)."""
    from hydrarc.daemon.estimation import SpoolEstimator

    ref = SpoolEstimator(core.cfg.sensors.spool)
    sent = [0.0, 0.0]  # u[k-2], u[k-1]
    out = []
    for k in range(cycles):
        run_cycle(core, rig, k, encoder=k not in (60, 63), **kw)  # two held cycles while tracking
        t = k * 1e-3
        meas = 0.0 if core.fresh_bits & 4 else None
        if core.timebase.on_sync:
            xv = ref.update(t, sent[0], meas)
        else:
            if delay_s > 0.0 and k > 0:
                ref.update((k - 1) * 1e-3 + delay_s, sent[0])
            xv = ref.update(t, sent[1], meas)
        out.append((core.spool_m, xv))
        sent = [sent[1], core.current_a]
    return out


@pytest.mark.parametrize("actuation,delay_s", [("on-receipt", 0.0), ("on-receipt", 0.5e-3), ("on-sync", 0.0)])
def test_spool_estimator_switches_each_command_when_the_valve_applies_it(actuation, delay_s):
    """x4 must be the spool *at* the sample (the predictor moves it ahead itself): on-receipt the
    model switches u[k-2] -> u[k-1] at t_{k-1} + d_c (d_c = 0: one update per cycle on u[k-1], the
    estimator of before the compensation existed, bit for bit); on-sync at t_k."""
    core, rig = make_core(delay_s, actuation), Rig()
    rig.position_m = 0.0
    pairs = _reference_spool(core, delay_s, 120, rig)
    assert core.supervisor.state == DaemonState.TRACKING and core.stats.held_cycles == 2
    assert max(abs(a) for a, _ in pairs) > 1e-7          # the law drove the spool: a real comparison
    assert all(a == b for a, b in pairs)


def test_without_delay_compensation_the_command_stream_ignores_the_applied_current_note():
    """d_c = 0: telling the law what was applied changes nothing (only the predictor uses it), so
    with the one-step estimator (previous test) the command stream is the old one bit for bit."""
    a, b = make_core(0.0), make_core(0.0)
    b.controller.note_applied_current = lambda current_a: None  # type: ignore[method-assign]
    sa, sb = _scripted_stream(a, Rig()), _scripted_stream(b, Rig())
    assert a.stats.tracking_cycles > 300 and sa == sb


@pytest.mark.parametrize("actuation,delay_s", [("on-receipt", 0.5e-3), ("on-sync", 0.0)])
def test_delay_predictor_integrates_the_current_really_sent(actuation, delay_s):
    """The predictor's u[k-1] is the current sent in the previous cycle -- 0 A before Enable and at
    the engagement, the held current over a lost sample, after SAFE and RESET 0 A again -- not the
    law's last output; its horizon is the configured delay (on-receipt) or one period (on-sync)."""
    core, rig = make_core(delay_s, actuation), Rig()
    seen: list[float] = []
    horizons: set[float] = set()

    class Spy:  # the law's predictor, recording the current it is given
        def __init__(self, inner) -> None:  # noqa: ANN001
            self.inner = inner

        def predict(self, x1, x2, x3, x4, theta_hat, previous_current_a, horizon_s):  # noqa: ANN001, ANN201
            seen.append(previous_current_a)
            horizons.add(horizon_s)
            return self.inner.predict(x1, x2, x3, x4, theta_hat, previous_current_a, horizon_s)

    core.controller._predictor = Spy(core.controller._predictor)
    # the shell's clamp below the law's own saturation: the current sent differs from the law's
    core.ledger.limit_a = 0.02
    sent: list[float] = []
    expected: list[float] = []
    for k in range(260):
        rig.position_m = 1e-4 * math.sin(0.02 * k)
        frames = [rig.encoder(), rig.pressure(), rig.status(), rig.operator(
            OperatorCommand.RESET)] if k == 200 else None
        n = len(seen)
        run_cycle(core, rig, k, frames, encoder=not (100 <= k < 102 or 150 <= k < 158))
        if len(seen) > n:
            expected.append(sent[-1] if sent else 0.0)
        sent.append(core.current_a)
    assert core.stats.held_cycles >= 2 and core.supervisor.commands_accepted == 1
    assert core.supervisor.state == DaemonState.TRACKING and len(seen) > 150
    assert seen == expected
    assert any(a != 0.0 for a in seen) and max(abs(a) for a in seen) == 0.02   # clamped values seen
    assert horizons == {delay_s or 1e-3}


def test_a_withheld_command_is_taken_back_everywhere():
    """The shell did not send a command (late for its SYNC, or the bus refused it): the valve
    keeps the previous one, so the predictor and the spool model use that, and the next command
    carries the alive counter the withheld one would have had (no gap at the valve driver)."""
    base = make_core()
    cfg = dataclasses.replace(base.cfg, trajectory=dataclasses.replace(base.cfg.trajectory, name="hold"))
    a, b = fixtures.make_core(cfg, CONTRACT), fixtures.make_core(cfg, CONTRACT)  # unsaturated on this static rig
    rig_a, rig_b = Rig(), Rig()
    k = 0
    while True:  # up to a tracking cycle whose command differs from the previous one
        for rig in (rig_a, rig_b):
            rig.position_m = 1e-6 * math.sin(0.05 * k)
        before = b.ledger.sent_a
        counter_before = b.edge.command_counter  # the alive counter the next VALVE_CMD carries
        run_cycle(a, rig_a, k)
        run_cycle(b, rig_b, k)
        k += 1
        if a.law_ran and k > 60 and b.ledger.sent_a != before:
            break
        assert k < 400
    b.command_sent(False, "TX refused")
    assert b.withheld_commands == 1 and b.ledger.sent_a == before
    assert b.controller._u_sat == before  # noqa: SLF001 -- the predictor's input
    assert b.edge.command_counter == counter_before != a.edge.command_counter
    for rig in (rig_a, rig_b):
        rig.position_m = 1e-6 * math.sin(0.05 * k)
    run_cycle(a, rig_a, k)
    run_cycle(b, rig_b, k)
    assert b.spool_m == a.spool_m  # on-sync: the withheld command would only act from this SYNC on ...
    run_cycle(a, rig_a, k + 1)
    run_cycle(b, rig_b, k + 1)
    assert b.spool_m != a.spool_m  # ... so b's valve model ran the last period on the older current
    assert b.summary()["withheld_commands"] == 1


def test_a_sample_of_the_previous_sync_delayed_into_this_window_is_stale():
    """Samples carry no SYNC number, but a node answers every SYNC with the next alive counter
    (a dropout uses one up): the previous SYNC's ENCODER arriving after this SYNC (its own
    answer late) is not taken for this cycle's sample -- a 0.5-1 ms older position on the fast
    sine is 0.2-0.3 mm of false error."""
    core, rig = make_core(), Rig()
    for k in range(30):
        run_cycle(core, rig, k)
    k = 30
    core.begin_cycle(k, k * PERIOD_NS)  # cycle 30: the encoder's answer is late (not in the window)
    late_enc = rig.encoder(Position=1e-3)
    core.on_frame(*rig.pressure(), 8, k * PERIOD_NS + 1000)
    core.compute(core.timebase.lockstep(k, k * PERIOD_NS + 2000))
    assert not core.law_ran
    k = 31
    core.begin_cycle(k, k * PERIOD_NS)  # ... and arrives in cycle 31's window
    core.on_frame(late_enc[0], late_enc[1], 8, k * PERIOD_NS + 100)
    core.on_frame(*rig.pressure(), 8, k * PERIOD_NS + 1000)
    core.compute(core.timebase.lockstep(k, k * PERIOD_NS + 2000))
    assert core.window.stale_frames == 1 and not core.law_ran and core.position_m != 1e-3
    rig.frame("ENCODER")  # cycle 31's own answer, lost: it used up its counter value
    run_cycle(core, rig, 32)
    assert core.law_ran and core.summary()["stale_frames"] == 1


def test_a_sample_is_this_cycles_only_with_this_syncs_counter():
    """A sensor node's alive counter is the counter of the SYNC it latched at: a node that missed
    a SYNC answers the next one with that one's counter (fresh at once, the E2E check sees one
    gap), while a node whose counter no longer follows the SYNCs is never taken as fresh."""
    core, rig = make_core(), Rig()
    for k in range(30):
        run_cycle(core, rig, k)
    ran = []
    for k in range(30, 34):  # SYNC 30 never reached the encoder node: no answer; then on time
        if k == 30:
            rig.counters["ENCODER"] = (rig.counters["ENCODER"] + 1) % 15
        run_cycle(core, rig, k, [rig.pressure()] if k == 30 else None)
        ran.append(core.law_ran)
    assert ran == [False, True, True, True] and core.window.stale_frames == 0
    rig.counters["ENCODER"] = (rig.counters["ENCODER"] - 2) % 15  # out of step with the SYNCs
    for k in range(34, 40):
        run_cycle(core, rig, k)
    assert core.window.stale_frames >= 5 and core.supervisor.state == DaemonState.SAFE
    assert core.supervisor.fault == FaultCode.ENCODER_TIMEOUT


# ---------------------------------------------------------------- plausibility: a frozen encoder

def test_frozen_encoder_check_counts_unchanged_samples_under_a_driving_command_only():
    ck = FrozenEncoderCheck(cycles=4, current_min_a=0.01)
    assert [ck.update(0.1, 0.02) for _ in range(5)] == [False] * 4 + [True]   # 1st: no history yet
    ck.reset()
    assert [ck.update(0.1, -0.02) for _ in range(5)] == [False] * 4 + [True]  # either direction
    ck.reset()
    assert not any(ck.update(0.1, 0.0099) for _ in range(10))                 # not driven
    ck.reset()
    # a command chattering between the limits moves the slow spool by nothing: no fault
    assert not any(ck.update(0.1, 0.1 if k % 2 else -0.1) for k in range(20))
    assert ck.count == 19
    ck.reset()
    out = [ck.update(x, 0.05) for x in (0.1, 0.1, 0.1, 0.1, 0.1000001, 0.1000001, 0.1000001, 0.1000001)]
    assert not any(out) and ck.count == 3                                     # a change restarts
    assert ck.update(0.1000001, 0.01) is True       # mean of 0.05, 0.05, 0.05, 0.01: over the bound
    edge = FrozenEncoderCheck(cycles=2, current_min_a=0.01)
    assert [edge.update(0.0, 0.01) for _ in range(3)] == [False, False, True]  # exactly the bound
    never = FrozenEncoderCheck(cycles=0, current_min_a=0.01)
    assert not any(never.update(0.0, 0.1) for _ in range(100))


def test_a_frozen_encoder_position_while_the_law_drives_goes_safe_with_encoder_frozen():
    """The shipped check (6 samples, 10 % of 0.1 A): the scripted Rig holds the position while
    the trajectory moves away, the law opens the valve, and six unchanged samples under an
    average >= 10 mA trip ENCODER_FROZEN; that cycle's command is the fail-safe."""
    cfg = load_daemon_config("config/daemon.yaml")
    assert cfg.sensors.frozen_encoder == FrozenEncoderParams(cycles=6, current_fraction=0.1)
    cfg = dataclasses.replace(cfg, supervisor=dataclasses.replace(cfg.supervisor, auto_enable=True))
    core, rig = fixtures.make_core(cfg, CONTRACT), Rig()
    driven = 0
    for k in range(400):
        enable, failsafe, current = run_cycle(core, rig, k)
        if core.supervisor.state == DaemonState.SAFE:
            break
        driven = driven + 1 if abs(core.ledger.acting_a) >= 0.01 else 0  # what acted next cycle
    assert core.supervisor.state == DaemonState.SAFE and core.supervisor.fault == FaultCode.ENCODER_FROZEN
    assert (enable, failsafe, current) == (0, 1, 0.0)
    assert core.stats.tracking_cycles > 6 and driven <= 7
