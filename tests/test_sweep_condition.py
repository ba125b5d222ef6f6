"""hydrarc-sweep ``condition:``: the estimator as a condition monitor beside each sample's law,
commissioned on each plant (issue 23's false-alarm study over the uncertainty box)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml

from hydrarc.config import ConfigError
from hydrarc.daemon.identification import Baseline
from hydrarc.sim.identification import SWEEP_CYCLE, IdentificationRun, MixedMotion, condition_metrics
from hydrarc.sim.sweep.definition import load_definition, parse_definition
from hydrarc.sim.sweep.sample import CONDITION_COLUMNS, METRIC_COLUMNS, SampleKey, columns_for, run_sample

REPO = Path(__file__).resolve().parents[1]


def _defn(text: str):
    return parse_definition(yaml.safe_load(text))


def test_the_study_definition_parses():
    d = load_definition(REPO / "config" / "sweep-condition.yaml")
    assert d.scenarios == ("mixed",) and d.controllers == ("arcd",) and d.samples == 1000
    assert d.plant_model == "two-chamber" and d.sensors == "realistic"
    assert d.condition is not None and d.condition.commission_s == 30.0
    assert [n for n, _ in d.parameters] == ["mass_kg", "bulk_modulus_factor", "supply_factor", "leakage_factor",
                                             "coulomb_n"]
    names = [n for n, _ in columns_for(d)]
    assert names[-len(CONDITION_COLUMNS):] == [n for n, _ in CONDITION_COLUMNS]


def test_without_condition_no_condition_columns_and_the_same_fingerprint():
    plain = _defn("scenarios: [mixed]\n")
    with_condition = _defn("scenarios: [mixed]\ncondition: {}\n")
    assert plain.condition is None and with_condition.condition is not None
    assert [n for n, _ in columns_for(plain)][-len(METRIC_COLUMNS):] == [n for n, _ in METRIC_COLUMNS]
    assert plain.fingerprint() == _defn("scenarios: [mixed]\ncondition: null\n").fingerprint()
    assert plain.fingerprint() != with_condition.fingerprint()  # a condition table never resumes a plain one
    assert with_condition.fingerprint() != _defn("scenarios: [mixed]\ncondition: {commission_s: 20}\n").fingerprint()


@pytest.mark.parametrize("text, message", [
    ("condition: {comission_s: 20}\n", "condition.comission_s: unknown key"),
    ("condition: {commission_s: 0}\n", "condition.commission_s: must be > 0"),
    ("condition: {monitor: {method: sometimes}}\n", "condition.monitor.method"),
    ("condition: {monitor: {leakage: {band: 1}}}\n", "condition.monitor.leakage.band: unknown key"),
    ("condition: [1]\n", "condition: expected a mapping"),
])
def test_condition_errors_name_the_key(text, message):
    with pytest.raises(ConfigError) as exc:
        _defn(text)
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_the_mixed_motion_commissions_on_the_fast_sine_first():
    m = MixedMotion(SWEEP_CYCLE)
    assert 60.0 < m.duration_s < 65.0
    assert m.segments[1].kind == "sine" and m.segments[1].omega_rad_s == pytest.approx(2.0 * math.pi)
    assert m.segments[1].duration_s == 20.0
    assert {s.kind for s in m.segments} == {"rest", "sine", "move"}
    assert m.end_m == pytest.approx(0.0)


def test_a_commissioned_sample_has_no_alarm_and_small_estimator_errors():
    # 22 s of the mixed motion: the baseline complete on the fast sine, then 5 s of monitoring
    d = _defn("scenarios: [mixed]\ncontrollers: [arcd]\nplant_model: two-chamber\nsensors: realistic\n"
              "duration_s: 22\nparameters: {mass_kg: {uniform: [50, 200]}, bulk_modulus_factor: {uniform: [0.5, 1.5]},"
              " leakage_factor: {uniform: [0, 10]}, coulomb_n: {uniform: [0, 100]}}\n"
              "condition: {commission_s: 20}\n")
    row = run_sample(d, SampleKey("mixed", "arcd", 0))
    assert set(n for n, _ in CONDITION_COLUMNS) <= set(row)
    assert row["stable"]
    assert 10.0 < row["baseline_complete_s"] < 20.0
    assert row["alarms"] == 0 and row["alarm_list"] == ""
    for q in ("bulk_modulus", "leakage", "mass"):  # the plant's truth, not the nominal plant
        assert row[f"{q}_baseline_error"] < 0.02, q
        assert row[f"{q}_max_valid_error"] < 0.05, q
        assert 0.0 <= row[f"{q}_valid_share"] <= 1.0
    assert row["friction_baseline_error_n"] < 5.0 and row["coulomb_final_error_n"] < 5.0


def _run(values, truth, valid, events=(), baseline_at_s=1.0, complete=True):
    n = len(values)
    r = IdentificationRun()
    r.t_s = [0.5 * k for k in range(n)]
    for v, t, ok in zip(values, truth, valid, strict=True):
        r.values.append((v[2], 0.0, 0.0, 0.0, v[0], v[1], 0.0))
        r.friction_n.append(v[3])
        r.truth.append((t[2], 0.0, 0.0, 0.0, t[0], t[1], t[3]))
        r.monitored_valid.append(ok)
    r.events = list(events)
    r.baseline = Baseline(*values[0])
    r.baseline_at_s, r.baseline_complete = baseline_at_s, complete
    return r


def test_condition_metrics_count_alarms_and_measure_against_the_truth():
    truth = [(1.5e9, 2e-14, 100.0, 10.0)] * 4
    values = [(1.5e9, 2e-14, 100.0, 10.0), (1.2e9, 4e-14, 110.0, 12.0), (1.65e9, 2e-14, 100.0, 10.0),
              (1.5e9, 0.0, 99.0, 9.0)]
    valid = [(True,) * 4, (False, True, True, True), (True, True, False, False), (True,) * 4]
    run = _run(values, truth, valid, events=[(1.2, "LEAKAGE", True), (1.4, "LEAKAGE", False),
                                             (1.5, "LOAD_CHANGED", True)])
    m = condition_metrics(run, leakage_floor_m5_per_n_s=4e-14)
    assert m["alarms"] == 2 and m["alarm_list"] == "LEAKAGE@1.2 LOAD_CHANGED@1.5"
    assert m["baseline_complete_s"] == 1.0
    # monitoring from t = 1.0 s: samples 2 and 3
    assert m["bulk_modulus_max_valid_error"] == pytest.approx(0.1)   # sample 1 invalid, not counted
    assert m["bulk_modulus_valid_share"] == 1.0
    assert m["mass_valid_share"] == 0.5 and m["mass_max_valid_error"] == pytest.approx(0.01)
    assert m["leakage_final_error"] == pytest.approx(0.5)            # 2e-14 off, relative to the 4e-14 floor
    assert m["friction_final_error_n"] == pytest.approx(1.0)
    assert m["mass_baseline_error"] == 0.0
    incomplete = condition_metrics(_run(values, truth, valid, complete=False), 4e-14)
    assert math.isnan(incomplete["baseline_complete_s"]) and incomplete["alarms"] == 0


def test_the_report_counts_the_alarms_per_controller():
    from hydrarc.sim.sweep.report import summarize_table, summary_markdown

    def row(k: int, alarms: int) -> dict:
        r = {"scenario": "mixed", "controller": "arcd", "sample": k, "stable": True, "unstable_reason": "",
             "max_abs_error_m": 1e-4, "rms_error_m": 1e-5, "max_abs_law_current_a": 0.04,
             "final_current_ripple_a": 1e-4}
        r.update({n: (0 if t is int else "" if t is str else 0.01) for n, t in CONDITION_COLUMNS})
        r["alarms"], r["alarm_list"] = alarms, "LEAKAGE@30.0" * alarms
        return r

    summary = summarize_table([row(0, 0), row(1, 1), row(2, 0)])
    c = summary[0]["condition"]
    assert c["alarms"] == 1 and c["samples_with_alarms"] == 1 and c["alarm_samples"] == [1]
    assert c["baseline_complete"] == 3 and c["mass_max_valid_error"] == {"p50": 0.01, "max": 0.01}
    assert "**1 alarms** on 1 of 3 samples (1)" in summary_markdown(summary)
