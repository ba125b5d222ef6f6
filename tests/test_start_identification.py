"""controller.params.start_identification_s: theta from the one-step residual filters in the
start-up window (docs/robustness.md, "Issue 17, session 4")."""

from __future__ import annotations

import pytest

from hydrarc.config import ConfigError
from hydrarc.daemon.control import ArcController, ControllerParams, make_controller
from hydrarc.sim.runner import SimConfig, simulate, summarize

T = 1e-3
RR_START = dict(parameter_set="rig-residual", start_identification_s=0.03)


def test_in_the_window_theta1_theta2_are_the_filters_then_the_gradient_continues_from_there():
    ctrl = make_controller("arcd", ControllerParams(**RR_START))
    assert isinstance(ctrl, ArcController)
    ref = (0.0, 0.01, 0.5, 0.0, 0.0)
    est = ctrl._residual
    th3 = []
    for k in range(30):  # 30 ms: the window
        ctrl.step(0.0, 1e-4 * k, 2e4 * k, 1e-6 * k, ref, T, T)
        assert ctrl.theta_hat[:2] == (est.theta1, est.theta2)  # type: ignore[union-attr]
        assert ctrl._delta2 == 0.0
        th3.append(ctrl.theta_hat[2])
    assert ctrl.theta_hat[:2] != (1.5, 0.5) and th3[-1] != 0.7  # the filter moved theta1, 2; the gradient theta3
    before = ctrl.theta_hat
    ctrl.step(0.0, 1e-2, 2e6, 1e-4, ref, T, T)  # after it: the gradient, from the filter's values
    assert abs(ctrl.theta_hat[0] - before[0]) <= T * ctrl.design.theta_rate_max[0] + 1e-12


def test_no_window_after_a_reset_to_a_given_estimate_and_none_for_arcs_drc():
    ctrl = make_controller("arcd", ControllerParams(**RR_START))
    ctrl.reset((2.0, 0.0, 1.0))  # keep_theta_hat / an estimate loaded: not re-identified
    ref = (0.0, 0.0, 0.0, 0.0, 0.0)
    for k in range(5):
        ctrl.step(0.0, 0.01 * k, 1e5 * k, 1e-6 * k, ref, T, T)
    assert abs(ctrl.theta_hat[0] - 2.0) <= 5 * T * 40.0 + 1e-12  # the gradient's rate limit, not the filter
    rig_start = make_controller("arcd", ControllerParams(start_identification_s=0.03))
    assert rig_start._residual is not None  # type: ignore[union-attr]  # the rig's set gets the filter too
    for name in ("arcs", "drc"):
        ctrl = make_controller(name, ControllerParams(start_identification_s=0.03))
        assert ctrl._residual is None and ctrl._start_id_s == 0.0  # type: ignore[union-attr]


def test_off_by_default_and_the_same_law_bit_for_bit():
    assert ControllerParams().start_identification_s == 0.0
    a = simulate("point-to-point", "arcd", SimConfig(controller=ControllerParams(parameter_set="rig-residual")),
                 duration_s=0.3)
    b = simulate("point-to-point", "arcd", SimConfig(controller=ControllerParams(
        parameter_set="rig-residual", start_identification_s=0.0)), duration_s=0.3)
    assert (a.current_a == b.current_a).all()


def test_the_fast_sine_start_on_the_nominal_plant_on_sync():
    """The fast sine's peak is the start from the paper's theta_hat(0): with a 30-ms window the
    rig-residual set tracks it at 0.61x its error (189.9 -> 115.4 um), the point-to-point move
    and the sine no worse (13.8 -> 12.3, 36.0 -> 26.6 um); the disturbance costs (47.5 -> 55.4)."""
    out = {}
    for name, p in (("rr", ControllerParams(parameter_set="rig-residual")), ("start", ControllerParams(**RR_START))):
        cfg = SimConfig(controller=p)
        out[name] = {sc: summarize(simulate(sc, "arcd", cfg))["max_abs_error_m"]
                     for sc in ("fast-sine", "point-to-point", "sine")}
    assert out["start"]["fast-sine"] < 0.7 * out["rr"]["fast-sine"]
    assert out["start"]["point-to-point"] <= out["rr"]["point-to-point"]
    assert out["start"]["sine"] <= out["rr"]["sine"]


def test_iarc_with_the_window_is_refused(tmp_path):
    from hydrarc.daemon.config import load_daemon_config

    f = tmp_path / "d.yaml"
    f.write_text("controller:\n  law: iarc\n  params:\n    start_identification_s: 0.03\n")
    with pytest.raises(ConfigError, match="controller: law: iarc and params.start_identification_s: 0.03 do not "):
        load_daemon_config(f)
    with pytest.raises(ValueError, match="controller iarc and start_identification_s: 0.03 do not combine"):
        make_controller("iarc", ControllerParams(start_identification_s=0.03))
