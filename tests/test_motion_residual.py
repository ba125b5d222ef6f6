"""parameter_set rig-residual: theta2 from the motion equation's one-step residual
(hydrarc.daemon.control.residual; docs/robustness.md, "Issue 17, session 3")."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hydrarc.daemon.control import ArcController, ControllerParams, make_controller, resolve_design
from hydrarc.daemon.control.residual import MotionResidualEstimator
from hydrarc.sim.runner import SimConfig, simulate, summarize

LO, HI = (1.0, -3.0), (4.0, 3.0)
T = 1e-3


def _feed(est: MotionResidualEstimator, theta1: float, theta2: float, y: np.ndarray, v0: float = 0.0) -> float:
    """Velocity samples that obey x2' = theta1 y + theta2 exactly (y at the interval's midpoint)."""
    v = v0
    est.update(v, float(y[0]), T)
    for k in range(1, y.size):
        v += T * (theta1 * 0.5 * (y[k] + y[k - 1]) + theta2)
        est.update(v, float(y[k]), T)
    return v


def test_theta2_follows_at_once_and_the_mass_converges_where_y_varies():
    """theta2 walks fast: within 0.1 s it carries what the wrong mass leaves unexplained (the sum
    theta1 y + theta2 predicts the acceleration); theta1 walks slowly and reaches the mass in
    seconds of a motion that varies y."""
    est = MotionResidualEstimator(LO, HI)
    est.reset(1.5, 0.5)
    y = np.sin(2.0 * math.pi * 5.0 * np.arange(5000) * T)
    v = _feed(est, 2.0, -0.8, y[:100])
    assert abs(est.theta1 * y[99] + est.theta2 - (2.0 * y[99] - 0.8)) < 0.05
    _feed(est, 2.0, -0.8, y[99:], v0=v)  # y[99] again: the held sample is skipped
    assert est.theta1 == pytest.approx(2.0, abs=0.05)
    assert est.theta2 == pytest.approx(-0.8, abs=0.02)


def test_without_excitation_a_step_of_the_force_goes_to_theta2_not_to_the_mass():
    """Constant y: the new acceleration is explained by theta2 within a few samples; theta1 stays."""
    est = MotionResidualEstimator(LO, HI)
    est.reset(2.0, 0.0)
    y = np.full(300, 0.4)
    v = _feed(est, 2.0, 0.0, y[:100])
    _feed(est, 2.0, 1.96, y[99:], v0=v)
    assert est.theta2 == pytest.approx(1.96, abs=0.05)
    assert est.theta1 == pytest.approx(2.0, abs=0.1)


def test_first_held_and_non_finite_samples_do_not_update():
    est = MotionResidualEstimator(LO, HI)
    est.reset(1.5, 0.5)
    assert not est.update(0.0, 0.2, T)  # the first: no interval yet
    assert est.update(0.001, 0.2, T)
    before = (est.theta1, est.theta2)
    assert not est.update(0.001, 0.2, T)  # the same sample again: a held frame, no new data
    assert (est.theta1, est.theta2) == before
    assert not est.update(math.nan, 0.2, T)
    assert not est.update(0.002, 0.2, T)  # after a NaN: a new first sample
    assert (est.theta1, est.theta2) == before


def test_the_estimate_stays_in_the_box():
    est = MotionResidualEstimator(LO, HI)
    est.reset(1.5, 0.5)
    _feed(est, 2.0, 50.0, np.full(50, 0.1))  # an acceleration no theta in the box explains
    assert LO[0] <= est.theta1 <= HI[0] and est.theta2 == HI[1]


def test_the_set_is_the_rigs_with_the_residual_and_only_arcd_uses_it():
    rig, res = resolve_design(ControllerParams()), resolve_design(ControllerParams(parameter_set="rig-residual"))
    assert not rig.motion_residual and res.motion_residual
    assert res.gamma == rig.gamma and res.loop_k2_cap == rig.loop_k2_cap and res.theta_max == rig.theta_max
    p = ControllerParams(parameter_set="rig-residual")
    for name, uses in (("arcd", True), ("arcs", False), ("drc", False)):
        assert (make_controller(name, p)._residual is not None) == uses  # type: ignore[union-attr]


def test_reset_restarts_the_estimator_from_theta_hat0():
    ctrl = ArcController(resolve_design(ControllerParams(parameter_set="rig-residual")))
    ref = (0.0, 0.0, 0.0, 0.0, 0.0)
    for k in range(5):
        ctrl.step(0.0, 0.01 * k, 1e5 * k, 0.0, ref, T, T)
    ctrl.reset()
    assert ctrl.theta_hat == (1.5, 0.5, 0.7)
    assert ctrl._residual.theta1 == 1.5 and ctrl._residual.theta2 == 0.5  # type: ignore[union-attr]


def test_on_sync_the_disturbance_is_rejected_twice_as_well_as_by_the_baseline():
    """The 196 N step (figs. 3-4) on the nominal plant, on-sync: the residual set >= 2x ahead of
    the baseline (the rig's set is 0.81x: its theta2 moves through the valve loop)."""
    cfg = SimConfig(controller=ControllerParams(parameter_set="rig-residual"))
    res = summarize(simulate("sine-disturbance", "arcd", cfg))["max_abs_error_m"]
    base = summarize(simulate("sine-disturbance", "baseline", cfg))["max_abs_error_m"]
    rig = summarize(simulate("sine-disturbance", "arcd", SimConfig()))["max_abs_error_m"]
    assert res <= 0.5 * base < rig


# ---------------------------------------------------------------- iarc with rig-residual: refused
_IARC_RR = "iarc reloads the law's theta every step"


def test_the_daemon_config_refuses_iarc_with_rig_residual(tmp_path):
    """iarc loads its estimator's theta into the law every step (load_theta resets the law, hence
    rig-residual's filter): the loader says so in one line naming both keys; rig stays allowed."""
    from hydrarc.config import ConfigError
    from hydrarc.daemon.config import Overrides, load_daemon_config

    f = tmp_path / "d.yaml"
    f.write_text("controller:\n  law: iarc\n  params:\n    parameter_set: rig-residual\n")
    with pytest.raises(ConfigError) as exc:
        load_daemon_config(f)
    msg = str(exc.value)
    assert "\n" not in msg
    assert f"{f}: controller: law: iarc and params.parameter_set: rig-residual do not combine" in msg
    assert _IARC_RR in msg
    f.write_text("controller:\n  params:\n    parameter_set: rig-residual\n")  # arcd: fine
    assert load_daemon_config(f).controller.params.parameter_set == "rig-residual"
    with pytest.raises(ConfigError, match="law: iarc and params.parameter_set: rig-residual"):
        load_daemon_config(f, Overrides(controller="iarc"))  # the command line's law too
    f.write_text("controller:\n  law: iarc\n  params:\n    parameter_set: rig\n")
    assert load_daemon_config(f).controller.law == "iarc"


def test_make_controller_the_sim_and_the_sweep_refuse_iarc_with_rig_residual(capsys):
    from hydrarc.config import ConfigError
    from hydrarc.sim.cli import main
    from hydrarc.sim.sweep.definition import parse_definition

    with pytest.raises(ValueError, match="controller iarc and parameter_set: rig-residual do not combine"):
        make_controller("iarc", ControllerParams(parameter_set="rig-residual"))
    assert make_controller("iarc", ControllerParams(parameter_set="rig")).name == "iarc"
    with pytest.raises(SystemExit) as exc:
        main(["--scenario", "sine", "--controller", "iarc", "--parameter-set", "rig-residual"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--controller iarc" in err and "rig-residual" in err and _IARC_RR in err
    with pytest.raises(ConfigError, match="controllers: iarc and base.controller.parameter_set: rig-residual"):
        parse_definition({"controllers": ["arcd", "iarc"],
                          "base": {"controller": {"parameter_set": "rig-residual"}}})
    base = {"controller": {"parameter_set": "rig-residual"}}
    ok = parse_definition({"controllers": ["arcd", "baseline"], "base": base})
    assert ok.controllers == ("arcd", "baseline")
