"""Issue 23, phase 2: the estimator and condition monitor in the daemon -- frames, config, iarc, status."""

from __future__ import annotations

import dataclasses
import json
import math

import cantools
import pytest

from hydrarc.config import ConfigError
from hydrarc.daemon.config import Overrides, load_daemon_config
from hydrarc.daemon.cycle.condition import (MONITOR_EVERY, ConditionMonitoring, describe_event, excitation_code)
from hydrarc.daemon.identification import AlarmBit, AlarmEvent, Baseline, EstimationSection, MonitoredValues
from hydrarc.daemon.service.baseline_store import BaselineStore, resolve_baseline_path
from hydrarc.daemon.telemetry import DEADLINE_MISSES_MAX, TelemetryFrames
from hydrarc.dbc.enums import ControllerId, DaemonState
from hydrarc.emulator.config import load_emulator_config
from hydrarc.harness.lockstep import LockstepRig
from hydrarc.profiles import get as get_profile

PROFILES = ("native", "canopen")


def _contract(profile: str):
    return get_profile(profile).load_contract()


def _frames(profile: str, every=(10, 50, 50, 100, 100)) -> TelemetryFrames:
    hb = "HB_HYDRARCD_State" if profile == "canopen" else "HB_HYDRARCD_NodeState"
    return TelemetryFrames(_contract(profile), every, heartbeat_signal=hb)


def _cantools(profile: str):
    return cantools.database.load_file(str(_contract(profile).path), strict=True)


# --- the frames ---------------------------------------------------------------------------------

@pytest.mark.parametrize("profile", PROFILES)
def test_estimates_frames_decode_with_cantools_to_what_was_encoded(profile):
    contract = _contract(profile)
    tm = _frames(profile)
    a = tm.encode_estimates_a((1, 0, 1, 1), 123.45, 1.234e9, 4.4e-14)
    b = tm.encode_estimates_b(int(AlarmBit.AIR_IN_OIL | AlarmBit.FRICTION), 101.3, 99.95, (8, 3, 15, 0))
    db = _cantools(profile)
    da = db.decode_message(0x403, a, decode_choices=False)
    assert (da["TELEM_ESTIMATES_A_MassValid"], da["TELEM_ESTIMATES_A_BulkModulusValid"],
            da["TELEM_ESTIMATES_A_LeakageValid"], da["TELEM_ESTIMATES_A_FrictionValid"]) == (1, 0, 1, 1)
    assert da["TELEM_ESTIMATES_A_Mass"] == pytest.approx(123.45, abs=0.025)
    assert da["TELEM_ESTIMATES_A_BulkModulus"] == pytest.approx(1.234e9, abs=25e3)
    assert da["TELEM_ESTIMATES_A_Leakage"] == pytest.approx(4.4e-14, abs=1e-16)
    dbb = db.decode_message(0x404, b, decode_choices=False)
    assert dbb["TELEM_ESTIMATES_B_Warnings"] == 9
    assert dbb["TELEM_ESTIMATES_B_Friction"] == pytest.approx(101.3, abs=0.025)
    assert dbb["TELEM_ESTIMATES_B_Coulomb"] == pytest.approx(99.95, abs=0.025)
    assert [dbb[f"TELEM_ESTIMATES_B_Excitation{n}"] for n in ("Mass", "BulkModulus", "Leakage", "Friction")] == \
        [8, 3, 15, 0]
    # the E2E protection of every TELEM_*: CRC over the data ID, counter +1 per frame
    for codec, data in ((tm.estimates_a.codec, a), (tm.estimates_b.codec, b)):
        assert codec.protected and codec.crc(data) == data[0]
    a2 = tm.encode_estimates_a((0, 0, 0, 0), 1.0, 1.0, 0.0)
    assert contract.message("TELEM_ESTIMATES_A").decode(a2)[1] == 1


@pytest.mark.parametrize("profile", PROFILES)
def test_estimates_saturate_to_their_ranges_and_nan_goes_out_as_zero(profile):
    tm = _frames(profile)
    da = _cantools(profile).decode_message(0x403, tm.encode_estimates_a((1, 1, 1, 1), 1e6, -5.0, math.nan))
    assert da["TELEM_ESTIMATES_A_Mass"] == pytest.approx(3276.75)
    assert da["TELEM_ESTIMATES_A_BulkModulus"] == 0 and da["TELEM_ESTIMATES_A_Leakage"] == 0


@pytest.mark.parametrize("profile", PROFILES)
def test_status_condition_warning_is_bit_47_and_deadline_misses_14_bits(profile):
    contract = _contract(profile)
    tm = _frames(profile, (10, 50, 50, 100))
    st = contract.message("TELEM_STATUS")
    misses = st.signals[st.index("TELEM_STATUS_DeadlineMisses")]
    warn = st.signals[st.index("TELEM_STATUS_ConditionWarning")]
    assert (misses.start_bit, misses.length, misses.maximum) == (32, 14, 16383) == (32, 14, DEADLINE_MISSES_MAX)
    assert (warn.start_bit, warn.length) == (47, 1)
    data = tm.encode_status(DaemonState.TRACKING, ControllerId.IARC, 1, 0, 10 ** 6, 1e-4, 0, 1)
    word = int.from_bytes(data, "little")
    assert (word >> 47) & 1 == 1 and (word >> 32) & 0x3FFF == 16383
    d = _cantools(profile).decode_message(st.frame_id, data, decode_choices=True)
    assert str(d["TELEM_STATUS_Controller"]) == "IARC" and str(d["TELEM_STATUS_ConditionWarning"]) == "WARNING"
    off = int.from_bytes(tm.encode_status(DaemonState.TRACKING, 0, 1, 0, 5, 1e-4, 0, 0), "little")
    assert (off >> 47) & 1 == 0 and (off >> 32) & 0x3FFF == 5


def test_excitation_code_is_log2_plus_8_clipped():
    assert [excitation_code(r) for r in (0.0, math.nan, 1 / 512, 0.5, 1.0, 1.9, 2.0, 100.0, math.inf)] == \
        [0, 0, 0, 7, 8, 8, 9, 14, 15]


# --- the collaborator ---------------------------------------------------------------------------

def _values(beta=1.5e9, leak=2e-14, mass=100.0, friction=1.0, valid=(True, True, True, True)):
    return MonitoredValues(beta, leak, mass, friction, valid)


class _FakeEstimator:
    """Stands in for AxisEstimator: counts updates, reports scripted monitored values."""

    def __init__(self):
        self.updates = []
        self.values = _values()

    def update(self, *args):
        self.updates.append(args)

    def monitored(self, _speed):
        return self.values

    def monitored_with(self, _e, _speed):
        return self.values

    def estimates(self):
        from hydrarc.daemon.identification import Estimates

        v = self.values
        return Estimates((v.mass_kg, 20.0, 5.0, 0.0, v.bulk_modulus_pa, v.leakage_m5_per_n_s, 0.0),
                         (True,) * 7, (0.1,) * 7, (2.0,) * 7, 1, 1, 0.0, 0.0)

    def friction_force(self, _speed):
        return self.values.friction_n, 0.1


def _monitoring(baseline=None, **section):
    sec = EstimationSection(baseline=dataclasses.replace(EstimationSection().baseline, valid_time_s=1.0), **section)
    return ConditionMonitoring(sec, 1e-3, None, estimator=_FakeEstimator(), baseline=baseline)  # type: ignore[arg-type]


def _run(cm, cycles, start=0):
    for k in range(start, start + cycles):
        cm.note(k * 1_000_000, 0.01, 0.1, 5e6, 4e6, 7e6, 0.02, 0.03, math.nan)
        cm.after_command()


def test_estimator_runs_after_the_command_on_the_noted_sample_only():
    cm = _monitoring()
    cm.after_command()  # nothing noted: nothing runs
    assert cm.estimator.updates == []
    cm.note(3_000_000, 0.01, 0.1, 5e6, 4e6, 7e6, 0.02, 0.03, 1e-5)
    assert cm.estimator.updates == []  # note() only stores: nothing of the estimator before VALVE_CMD
    cm.after_command()
    cm.after_command()  # once per noted sample
    # on-sync: the current that acted over the interval is the acted one (0.02), not the new one
    assert cm.estimator.updates == [(3_000_000, 0.01, 0.1, 5e6, 4e6, 7e6, 0.02, 1e-5)]


def test_on_receipt_current_is_the_time_average_of_the_two_that_acted():
    sec = EstimationSection()
    cm = ConditionMonitoring(sec, 1e-3, 0.25e-3, estimator=_FakeEstimator())  # type: ignore[arg-type]
    cm.note(0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.04, 0.08, math.nan)
    cm.after_command()
    assert cm.estimator.updates[0][6] == pytest.approx(0.04 * 0.25 + 0.08 * 0.75)


def test_baseline_is_learnt_then_a_step_raises_the_right_warning_and_ack_clears_it():
    cm = _monitoring()
    _run(cm, 20 * MONITOR_EVERY)  # 2 s of valid estimates, 1 s needed
    assert not cm.learning and cm.baseline_changed
    assert cm.take_baseline_change().values() == pytest.approx((1.5e9, 2e-14, 100.0, 1.0), rel=1e-12)
    assert cm.active == AlarmBit(0)
    cm.estimator.values = _values(beta=0.9e9)  # air in the oil
    _run(cm, 50 * MONITOR_EVERY, start=20 * MONITOR_EVERY)
    assert cm.active == AlarmBit.AIR_IN_OIL and cm.latched == AlarmBit.AIR_IN_OIL
    events = cm.pop_events()
    assert [(e.alarm, e.raised) for e in events] == [("AIR_IN_OIL", True)] and not cm.has_events
    assert "AIR_IN_OIL raised: effective bulk modulus 0.9 GPa, baseline 1.5 GPa" in describe_event(events[0])
    assert cm.report()["warnings"]["events"][0]["warning"] == "AIR_IN_OIL"
    cm.acknowledge()
    assert cm.latched == AlarmBit.AIR_IN_OIL  # still active: stays latched
    cm.estimator.values = _values()
    _run(cm, 150 * MONITOR_EVERY, start=70 * MONITOR_EVERY)
    assert cm.active == AlarmBit(0) and cm.latched == AlarmBit.AIR_IN_OIL
    cm.acknowledge()
    assert cm.latched == AlarmBit(0)


def test_a_quantity_never_valid_does_not_hold_the_others_baseline_back():
    cm = _monitoring()
    cm.estimator.values = _values(valid=(False, True, True, True))  # the slow sine: bulk modulus never valid
    _run(cm, 20 * MONITOR_EVERY)
    assert cm.learning  # the bulk modulus is still missing ...
    b = cm.monitor.baseline
    assert b.bulk_modulus_pa is None
    assert (b.leakage_m5_per_n_s, b.mass_kg, b.friction_n) == pytest.approx((2e-14, 100.0, 1.0), rel=1e-12)
    cm.estimator.values = _values(mass=150.0, valid=(False, True, True, True))
    _run(cm, 60 * MONITOR_EVERY, start=20 * MONITOR_EVERY)
    assert cm.active == AlarmBit.LOAD_CHANGED  # ... but the mass is watched already


def test_baseline_clear_and_save():
    cm = _monitoring(baseline=Baseline(1.5e9, 2e-14, 100.0, 1.0))
    assert not cm.learning
    cm.clear_baseline()
    assert cm.monitor.baseline == Baseline() and cm.take_baseline_change() == Baseline()
    cm.estimator.values = _values(beta=0.5e9)
    _run(cm, 50 * MONITOR_EVERY)
    assert cm.active == AlarmBit(0)  # no baseline, no warning
    cm.save_baseline()
    assert cm.learning
    _run(cm, 20 * MONITOR_EVERY, start=50 * MONITOR_EVERY)
    assert cm.monitor.baseline.bulk_modulus_pa == pytest.approx(0.5e9)


def test_baseline_store_round_trip_and_bad_files(tmp_path):
    store = BaselineStore(tmp_path / "baseline.json")
    assert store.load() is None
    store.write(Baseline(1.4e9, None, 101.0, 2.0))
    assert store.load() == Baseline(1.4e9, None, 101.0, 2.0)
    assert not list(tmp_path.glob(".*.tmp"))
    (tmp_path / "baseline.json").write_text("{not json")
    with pytest.raises(ConfigError, match=r"^estimation.baseline_file: .*baseline.json: not a baseline"):
        store.load()
    (tmp_path / "baseline.json").write_text(json.dumps({"mass_kg": "heavy"}))
    with pytest.raises(ConfigError, match="baseline.mass_kg: expected a finite number"):
        store.load()
    with pytest.raises(ConfigError, match="folder does not exist"):
        BaselineStore(tmp_path / "no" / "baseline.json").load()
    assert resolve_baseline_path("auto", None, {"STATE_DIRECTORY": "/var/lib/hydrarc"}) == \
        tmp_path.__class__("/var/lib/hydrarc/baseline.json")
    assert resolve_baseline_path("auto", None, {}) is None and resolve_baseline_path(None, None, {}) is None
    assert resolve_baseline_path("b.json", tmp_path / "daemon.yaml", {}) == tmp_path / "b.json"


# --- config -------------------------------------------------------------------------------------

def _load(tmp_path, text: str):
    p = tmp_path / "daemon.yaml"
    p.write_text(text)
    return load_daemon_config(p)


@pytest.mark.parametrize("text, message", [
    ("estimation: {bogus: 1}\n", "estimation.bogus"),
    ("estimation: {estimator: {plant: {area: 1}}}\n", "estimation.estimator.plant.area"),
    ("estimation: {condition: {air_in_oil: {band: 0.1}}}\n", "estimation.condition.air_in_oil.band"),
    ("estimation: {condition: {method: fuzzy}}\n", "estimation.condition.method"),
    ("estimation: {baseline: {valid_time_s: -1}}\n", "estimation.baseline.valid_time_s"),
    ("estimation: {monitor: maybe}\n", "estimation.monitor"),
    ("estimation: {baseline_file: ''}\n", "baseline_file"),
    ("estimation: {estimator: {period_s: 0.002}}\n", "estimation.estimator.period_s: must equal loop.period_s"),
    ("controller: {law: iarcx}\n", "controller.law"),
    ("controller: {iarc: {mode: both}}\n", "controller.iarc.mode"),
])
def test_estimation_config_errors_name_the_key(tmp_path, text, message):
    with pytest.raises(ConfigError) as exc:
        _load(tmp_path, text)
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_estimation_config_loads_and_follows_the_loop_period(tmp_path):
    cfg = _load(tmp_path, "loop: {period_s: 0.002}\ncontroller: {law: iarc, iarc: {mode: indirect}}\n"
                          "estimation: {monitor: false, condition: {method: cusum}, baseline_file: null}\n")
    assert cfg.controller.law == "iarc" and cfg.controller.iarc.mode == "indirect"
    assert cfg.estimation.condition.method == "cusum" and cfg.estimation.baseline_file is None
    assert cfg.estimation.estimator.period_s == 0.002 and cfg.estimation.estimator.spool.period_s == 0.002
    shipped = load_daemon_config("config/daemon.yaml")
    assert shipped.estimation.monitor is True
    assert load_daemon_config("config/daemon.yaml", Overrides(controller="iarc")).controller.law == "iarc"


def test_estimator_plant_defaults_from_the_law_plant_and_its_own_values_win(tmp_path):
    from hydrarc.daemon.control.params import LawPlantConstants
    from hydrarc.daemon.identification import KnownPlant

    default = _load(tmp_path, "{}\n").estimation.estimator.plant
    assert default == KnownPlant()  # neither written: the same rig (the emulator's) on both sides
    law = LawPlantConstants()
    assert (default.ram_area_m2, default.cd_w_over_sqrt_rho, default.coulomb_vc_mps) == \
        (law.ram_area_m2, law.cd_w_over_sqrt_rho, law.coulomb_vc_mps)
    cfg = _load(tmp_path, "controller: {params: {plant: {ram_area_m2: 4.0e-4, cd_w_over_sqrt_rho: 3.0e-5, "
                          "coulomb_vc_mps: 0.01, total_volume_m3: 2.0e-4}}}\n")
    p = cfg.estimation.estimator.plant
    assert (p.ram_area_m2, p.cd_w_over_sqrt_rho, p.coulomb_vc_mps) == (4.0e-4, 3.0e-5, 0.01)
    assert p.volume_1_mid_m3 == p.volume_2_mid_m3 == 1.0e-4
    assert p.null_underlap_m == KnownPlant().null_underlap_m  # not a law quantity: its own default
    own = _load(tmp_path, "controller: {params: {plant: {ram_area_m2: 4.0e-4, cd_w_over_sqrt_rho: 3.0e-5, "
                          "total_volume_m3: 2.0e-4}}}\n"
                          "estimation: {estimator: {plant: {cd_w_over_sqrt_rho: 3.1e-5, volume_1_mid_m3: 9.0e-5}}}\n")
    q = own.estimation.estimator.plant
    assert q.ram_area_m2 == 4.0e-4 and q.cd_w_over_sqrt_rho == 3.1e-5  # the estimator's own value wins
    assert q.volume_1_mid_m3 == 9.0e-5 and q.volume_2_mid_m3 == KnownPlant().volume_2_mid_m3
    paper = _load(tmp_path, "controller: {params: {plant: {total_volume_m3: 0}}}\n").estimation.estimator.plant
    assert paper.volume_1_mid_m3 == KnownPlant().volume_1_mid_m3  # the paper's constant stiffness: no volume
    assert cfg.controller.params.plant.ram_area_m2 == 4.0e-4  # the law keeps its own
    with pytest.raises(ConfigError, match="estimation.estimator.plant.ram_area: unknown key"):
        _load(tmp_path, "controller: {params: {plant: {ram_area_m2: 4.0e-4}}}\n"
                        "estimation: {estimator: {plant: {ram_area: 1}}}\n")
    shipped = load_daemon_config("config/daemon.yaml").estimation.estimator.plant
    assert shipped == dataclasses.replace(KnownPlant(), volumes="position")


# --- the daemon in closed loop (lockstep rig) ---------------------------------------------------

def _rig(profile: str, law: str, **estimation):
    dcfg = load_daemon_config("config/daemon-canopen.yaml" if profile == "canopen" else "config/daemon.yaml",
                              Overrides(controller=law, trajectory="fast-sine", timing="lockstep"))
    dcfg = dataclasses.replace(dcfg, supervisor=dataclasses.replace(dcfg.supervisor, auto_enable=True),
                               estimation=dataclasses.replace(dcfg.estimation, **estimation))
    ecfg = load_emulator_config("config/emulator-canopen.yaml" if profile == "canopen" else "config/emulator.yaml",
                                timing="lockstep")
    return LockstepRig(dcfg, ecfg, profile=profile)


@pytest.mark.parametrize("profile, law", [("native", "iarc"), ("canopen", "arcd")])
def test_daemon_sends_the_estimates_at_100_ms_and_they_find_the_plant(profile, law):
    rig = _rig(profile, law)
    core = rig.core
    contract = core.contract
    a, b, st = (contract.message(n) for n in ("TELEM_ESTIMATES_A", "TELEM_ESTIMATES_B", "TELEM_STATUS"))
    seen: dict[int, list] = {a.frame_id: [], b.frame_id: [], st.frame_id: []}
    for _ in range(3000):
        rig.cycle()
        for fid, data in core.outbox:
            if fid in seen:
                seen[fid].append(data)
    assert len(seen[a.frame_id]) == len(seen[b.frame_id]) == 30
    last = a.decode(seen[a.frame_id][-1])
    assert last[a.index("TELEM_ESTIMATES_A_MassValid")] == 1
    assert last[a.index("TELEM_ESTIMATES_A_Mass")] == pytest.approx(100.0, rel=0.05)  # the emulator's plant
    assert last[a.index("TELEM_ESTIMATES_A_BulkModulus")] == pytest.approx(1.5e9, rel=0.05)
    s = st.decode(seen[st.frame_id][-1])
    assert s[st.index("TELEM_STATUS_Controller")] == int(ControllerId[law.upper()])
    assert s[st.index("TELEM_STATUS_ConditionWarning")] == 0
    summary = core.summary()
    assert summary["state"] == "TRACKING" and summary["controller"] == law
    assert summary["estimates"]["mass_kg"]["valid"] is True
    assert summary["baseline"]["learning"] is True and summary["warnings"]["active"] == []
    if law == "iarc":  # its theta comes from the estimator: theta1 = A Sc3 / m
        assert core.controller.estimator is core.condition.estimator
        assert summary["max_abs_error_m"] < 2e-4


def test_estimation_off_sends_no_estimates_and_reports_none():
    rig = _rig("native", "arcd", monitor=False)
    ids = set()
    for _ in range(300):
        rig.cycle()
        ids.update(fid for fid, _ in rig.core.outbox)
    assert rig.core.condition is None and not ids & {0x403, 0x404}
    assert rig.core.summary()["estimates"] is None


# --- iarc in hydrarc-sim and hydrarc-sweep ------------------------------------------------------

def test_hydrarc_sim_runs_iarc(capsys):
    from hydrarc.sim.cli import main

    assert main(["--scenario", "fast-sine", "--controller", "iarc", "--duration", "0.5", "--json"]) == 0
    row = json.loads(capsys.readouterr().out.splitlines()[0])
    assert row["controller"] == "iarc" and row["max_abs_error_m"] < 1e-3


def test_hydrarc_sim_estimate_prints_the_estimates_against_the_truth_and_leaves_the_run_alone(capsys):
    from hydrarc.sim.cli import main

    base = ["--scenario", "fast-sine", "--plant", "two-chamber", "--duration", "3", "--json"]
    for law in ("arcd", "iarc"):
        assert main([*base, "--controller", law]) == 0
        plain = json.loads(capsys.readouterr().out.splitlines()[0])
        assert main([*base, "--controller", law, "--estimate"]) == 0
        row = json.loads(capsys.readouterr().out.splitlines()[0])
        est = row.pop("estimates")
        assert "estimates" not in plain and row == plain  # the same closed loop
        assert est["mass_kg"]["truth"] == 100.0 and est["mass_kg"]["valid"]
        assert est["mass_kg"]["relative_error"] < 0.01, law
        assert est["bulk_modulus_pa"]["truth"] == 1.5e9 and est["bulk_modulus_pa"]["relative_error"] < 0.02, law
        assert est["disturbance_n"]["truth"] is None and est["leakage_m5_per_n_s"]["unit"] == "m^5/(N s)"
    assert main(["--scenario", "sine", "--controller", "baseline", "--duration", "1", "--estimate"]) == 0
    out = capsys.readouterr().out
    assert "bulk_modulus_pa" in out and "truth" in out


def test_hydrarc_sweep_runs_iarc():
    import yaml

    from hydrarc.sim.sweep.definition import parse_definition
    from hydrarc.sim.sweep.sample import SampleKey, run_sample

    d = parse_definition(yaml.safe_load("samples: 1\nduration_s: 0.3\ncontrollers: [iarc]\nscenarios: [fast-sine]\n"
                                        "parameters: {mass_kg: 100}\n"))
    assert d.controllers == ("iarc",)
    row = run_sample(d, SampleKey("fast-sine", "iarc", 0))
    assert row["stable"] is True and math.isfinite(row["max_abs_error_m"])
    assert parse_definition({}).controllers == ("arcd", "arcs", "drc", "baseline")  # iarc by name only


# --- the operator's view ------------------------------------------------------------------------

def test_status_report_and_hydrarcctl_show_the_estimates_and_condition_commands_work():
    from hydrarc.daemon.operator import condition_command, encode_reply, parse_request, status_report
    from hydrarc.tools.ctl import _format_condition, _format_status, build_request

    rig = _rig("native", "arcd")
    for _ in range(1500):
        rig.cycle()
    core = rig.core
    reply = json.loads(encode_reply({"ok": True, "result": "status", **status_report(core)}))
    text = _format_status(reply)
    assert "estimates" in text and "mass" in text and "bulk mod." in text and "valid" in text
    assert "baseline    " in text and "learning" in text and "warnings    active none" in text
    assert build_request("baseline", "save").command == "baseline-save"
    assert build_request("warnings", "ack").command == "warnings-ack"
    assert parse_request(b'{"command": "baseline-clear"}').command == "baseline-clear"
    done = json.loads(encode_reply(condition_command(core, "baseline-clear")))
    assert done["result"] == "done" and done["baseline"]["mass_kg"] is None and not done["baseline"]["learning"]
    assert "baseline-clear: done" in _format_condition(done, "baseline-clear")
    assert condition_command(core, "baseline-save")["baseline"]["learning"] is True
    core.condition = None
    refused = condition_command(core, "warnings-ack")
    assert refused["result"] == "refused" and "estimation.monitor" in refused["reason"]


@pytest.mark.parametrize("argv, message", [
    (["baseline"], "baseline: expected save, show or clear, got None"),
    (["baseline", "drop"], "baseline: expected save, show or clear, got 'drop'"),
    (["warnings", "clear"], "warnings: expected ack, got 'clear'"),
    (["--can", "baseline", "save"], "baseline: only over the control socket"),
])
def test_hydrarcctl_condition_command_line_errors(argv, message, capsys):
    from hydrarc.tools.ctl import main

    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_alarm_event_for_the_journal_names_value_and_baseline():
    line = describe_event(AlarmEvent(0, "LEAKAGE", True, 1.1e-13, 2.2e-14))
    assert line == "condition warning LEAKAGE raised: leakage 1.1e-13 m^5/(N s), baseline 2.2e-14 m^5/(N s)"


def test_a_mass_step_in_the_emulator_raises_load_changed_in_the_daemon_and_nothing_else():
    """The whole path: emulator frames -> cycle -> estimator -> monitor -> TELEM_STATUS bit 47."""
    from hydrarc.config import from_mapping
    from hydrarc.emulator.scenario import ScenarioConfig

    dcfg = load_daemon_config("config/daemon.yaml", Overrides(trajectory="fast-sine", timing="lockstep"))
    est = dataclasses.replace(dcfg.estimation, baseline=dataclasses.replace(dcfg.estimation.baseline, valid_time_s=4.0))
    dcfg = dataclasses.replace(dcfg, supervisor=dataclasses.replace(dcfg.supervisor, auto_enable=True), estimation=est)
    ecfg = load_emulator_config("config/emulator.yaml", timing="lockstep")
    ecfg = dataclasses.replace(ecfg, scenario=from_mapping(
        ScenarioConfig, {"parameter_changes": [{"at_s": 7.0, "mass_kg": 150.0}]}))
    rig = LockstepRig(dcfg, ecfg)
    core = rig.core
    st = core.contract.message("TELEM_STATUS")
    bit = st.index("TELEM_STATUS_ConditionWarning")
    warning_s = None
    for k in range(13000):
        rig.cycle()
        if warning_s is None:
            for fid, data in core.outbox:
                if fid == st.frame_id and st.decode(data)[bit] == 1:
                    warning_s = k * 1e-3
    s = core.summary()
    assert s["baseline"]["mass_kg"] == pytest.approx(100.0, rel=0.02)
    assert [(e["warning"], e["raised"]) for e in s["warnings"]["events"]] == [("LOAD_CHANGED", True)]
    assert 7.0 < s["warnings"]["events"][0]["t_s"] < 13.0 and warning_s is not None and warning_s < 13.0
    assert s["estimates"]["mass_kg"]["value"] == pytest.approx(150.0, rel=0.05)
