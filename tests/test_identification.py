"""The physical-parameter estimator: RLS, regressor filters, the estimator on the plant model."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hydrarc.config import ConfigError, from_mapping
from hydrarc.daemon.control import ControllerParams
from hydrarc.daemon.identification import (AxisEstimator, EstimatorParams, KnownPlant, ParameterBounds,
                                           ProjectedRls, filter_coefficients)
from hydrarc.emulator.plant import PaperReducedPlant, PlantParams, TwoChamberPlant
from hydrarc.emulator.scenario import ParameterChange, Scenario, ScenarioConfig
from hydrarc.sim.runner import simulate

# ---------------------------------------------------------------------------------------------- RLS


def _rls(n=2, memory=math.inf, **kw):
    return ProjectedRls([0.0] * n, [-10.0] * n, [10.0] * n, [1e4] * n, memory, 1e9, **kw)


def test_rls_solves_a_noise_free_regression_exactly():
    rls = _rls(3)
    truth = (1.5, -2.0, 0.25)
    for k in range(200):
        phi = (math.sin(0.1 * k), math.cos(0.13 * k), 1.0)
        rls.update(phi, sum(p * t for p, t in zip(phi, truth, strict=True)))
    assert rls.theta == pytest.approx(truth, abs=1e-4)  # the prior's pull only


def test_projection_clips_the_published_estimate_not_the_least_squares_one():
    rls = ProjectedRls([0.0, 0.0], [-1.0, -1.0], [1.0, 1.0], [1e4, 1e4], math.inf, 1e9)
    for k in range(100):
        phi = (math.sin(0.3 * k), 1.0)
        rls.update(phi, 3.0 * phi[0] + 0.5)          # theta1 = 3 lies outside the box
    assert rls.theta[0] == 1.0                      # published: on the bound
    assert rls.raw[0] == pytest.approx(3.0, abs=1e-4)  # the LS solution is still right ...
    assert rls.theta[1] == pytest.approx(0.5, abs=1e-4)  # ... so the other parameter is not dragged


def test_forgetting_tracks_a_step_and_no_forgetting_does_not():
    results = {}
    for memory in (50.0, math.inf):
        rls = _rls(2, memory)
        for k in range(2000):
            phi = (math.sin(0.2 * k), 1.0)
            a = 1.0 if k < 1000 else 2.0
            rls.update(phi, a * phi[0])
        results[memory] = rls.theta[0]
    assert results[50.0] == pytest.approx(2.0, abs=1e-3)
    assert 1.3 < results[math.inf] < 1.7  # the mean of the two halves: no tracking without forgetting


def test_change_detection_resets_the_covariance_and_converges_at_once():
    rng = np.random.default_rng(1)
    rls = _rls(2, 1000.0, detect_ratio=16.0, detect_updates=10, detect_floor=0.01)
    errs = []
    for k in range(3000):
        phi = (math.sin(0.2 * k), 1.0)
        a = 1.0 if k < 2000 else 1.5
        rls.update(phi, a * phi[0] + 0.01 * rng.standard_normal())
        if k == 2050:
            errs.append(abs(rls.theta[0] - 1.5))
    assert 1 <= rls.resets <= 3
    assert errs[0] < 0.01  # 50 updates after the step, a 1000-update memory alone would be ~0.48 off
    quiet = _rls(2, 1000.0, detect_ratio=16.0, detect_updates=10, detect_floor=0.01)
    for k in range(3000):  # the same noise, no change: no reset
        quiet.update((math.sin(0.2 * k), 1.0), math.sin(0.2 * k) + 0.01 * rng.standard_normal())
    assert quiet.resets == 0


def test_covariance_stays_bounded_in_an_unexcited_direction():
    rls = ProjectedRls([0.0, 0.0], [-10, -10], [10, 10], [1.0, 1.0], 20.0, 4.0)
    for k in range(5000):
        rls.update((math.sin(0.3 * k), 0.0), 0.0)  # parameter 2 never excited
    assert rls.p[3] <= 4.0 * 1.06  # forgetting stopped at trace_max (one update's growth over it)
    assert rls.excitation(1) < 1.0 and rls.excitation(0) > 0.3  # sin^2 mean 0.5, minus the window's shortness


def test_excitation_is_the_mean_square_of_the_regressors_own_part():
    rls = _rls(2, 200.0)
    for k in range(5000):
        rls.update((2.0 * math.sin(0.05 * k), 1.0), 0.0)
    assert rls.excitation(0) == pytest.approx(2.0, rel=0.05)  # (2 sin)^2 averaged: 2
    assert rls.excitation(1) == pytest.approx(1.0, rel=0.05)


def test_standard_error_matches_the_scatter_of_a_mean():
    rng = np.random.default_rng(7)
    estimates = []
    for _ in range(200):
        rls = _rls(1, 100.0)
        for _k in range(600):
            rls.update((1.0,), 1.0 + rng.standard_normal())
        estimates.append(rls.theta[0])
    # window of 100 updates: var = sigma^2 (1 - lam)/(1 + lam) ~ 1/199; the LS std says sqrt(P) ~ 1/10
    assert np.std(estimates) == pytest.approx(math.sqrt(1 / 199), rel=0.2)
    assert rls.std(0) == pytest.approx(0.1, rel=0.25)


def test_rls_refuses_bad_arguments():
    with pytest.raises(ValueError, match="lower"):
        ProjectedRls([0.0], [1.0], [0.0], [1.0], 10.0, 1.0)
    with pytest.raises(ValueError, match="p0"):
        ProjectedRls([0.0], [-1.0], [1.0], [0.0], 10.0, 1.0)
    with pytest.raises(ValueError, match="memory_updates"):
        ProjectedRls([0.0], [-1.0], [1.0], [1.0], 0.5, 1.0)


# ---------------------------------------------------------------------------------------------- filters


def test_filter_has_unit_dc_gain_and_its_second_state_is_the_filtered_derivative():
    a11, a12, a21, a22, b1, b2 = filter_coefficients(40.0, 1e-3)
    f, g = 3.0, 0.0  # steady state of a constant 3
    f, g = a11 * f + a12 * g + b1 * 6.0, a21 * f + a22 * g + b2 * 6.0
    assert f == pytest.approx(3.0) and g == pytest.approx(0.0, abs=1e-12)
    w, dt = 2 * math.pi, 1e-3
    fs = gs = fd = gd = 0.0
    us_prev = 0.0
    ud_prev = w
    fd = w
    for k in range(1, 4000):
        us, ud = math.sin(w * k * dt), w * math.cos(w * k * dt)
        fs, gs = a11 * fs + a12 * gs + b1 * (us + us_prev), a21 * fs + a22 * gs + b2 * (us + us_prev)
        fd, gd = a11 * fd + a12 * gd + b1 * (ud + ud_prev), a21 * fd + a22 * gd + b2 * (ud + ud_prev)
        us_prev, ud_prev = us, ud
    assert gs == pytest.approx(fd, abs=1e-4 * w)  # s H[u] == H[u']


# ---------------------------------------------------------------------------------------------- on the plant


def _drive(plant, est, seconds, dt=1e-3, spool_input=False, amplitude=0.05, omega=2 * math.pi, hold_after=None,
           jitter_s=0.0):
    """A simple velocity feed-forward + P loop on a sine (enough to excite every parameter);
    ``jitter_s``: the sample instants move by up to that much (a realtime loop's SYNC)."""
    s = plant.initial_state(0.0)
    i_prev = 0.0
    t = 0.0
    rng = np.random.default_rng(3)
    for k in range(int(round(seconds / dt))):
        o = plant.outputs(s)
        spool = o.spool_m if spool_input else (o.spool_m if k % 5 == 0 else math.nan)
        est.update(int(round(t * 1e9)), o.position_m, o.velocity_mps, o.p1_pa, o.p2_pa, o.supply_pa, i_prev, spool)
        moving = hold_after is None or t < hold_after
        xr = amplitude * math.sin(omega * t) if moving else o.position_m
        ff = 0.0417 * amplitude / 0.05 * omega / (2 * math.pi) * math.cos(omega * t) if moving else 0.0
        i = 2.0 * (xr - o.position_m) + ff
        step = dt + (jitter_s * (2.0 * rng.random() - 1.0) if jitter_s else 0.0)
        s = plant.step(s, i, 0.0, step)
        t += step
        i_prev = i
    return s


def test_estimator_recovers_the_two_chamber_plant_exactly_from_ideal_signals():
    pp = PlantParams(leakage_m5_per_n_s=6e-14, viscous_n_s_per_m=300.0, coulomb_n=40.0, mass_kg=130.0,
                     bulk_modulus_pa=1.1e9)
    est = AxisEstimator(EstimatorParams())
    _drive(TwoChamberPlant(pp), est, 6.0)
    e = est.estimates()
    assert e.values[0] == pytest.approx(130.0, rel=2e-3)
    assert e.values[1] == pytest.approx(300.0, rel=2e-2)
    assert e.values[2] == pytest.approx(40.0, rel=2e-2)
    assert abs(e.values[3]) < 1.0
    assert e.values[4] == pytest.approx(1.1e9, rel=5e-3)
    assert e.values[5] == pytest.approx(6e-14, rel=2e-2)
    assert all(e.valid[i] for i in (0, 1, 2, 4, 5))


def test_sample_time_jitter_does_not_bias_the_estimates():
    """A realtime SYNC moves by tens of us: the estimates stay where they are (the interval's own
    length enters the increments and the spool's path; the filters keep their factors)."""
    pp = PlantParams(leakage_m5_per_n_s=6e-14)
    est = AxisEstimator(EstimatorParams())
    _drive(TwoChamberPlant(pp), est, 6.0, jitter_s=20e-6)
    assert est.mass_kg == pytest.approx(100.0, rel=2e-3)
    assert est.bulk_modulus_pa == pytest.approx(1.5e9, rel=5e-3)
    assert est.leakage_m5_per_n_s == pytest.approx(6e-14, rel=3e-2)


def test_load_pressure_mode_with_constant_volumes_recovers_the_paper_plant():
    pp = PlantParams(leakage_m5_per_n_s=1e-13, bulk_modulus_pa=1.2e9)
    params = EstimatorParams(pressure_source="load", plant=KnownPlant(null_underlap_m=0.0, volumes="constant"))
    est = AxisEstimator(params)
    _drive(PaperReducedPlant(pp), est, 6.0, spool_input=True)
    assert est.bulk_modulus_pa == pytest.approx(1.2e9, rel=5e-3)
    assert est.leakage_m5_per_n_s == pytest.approx(1e-13, rel=2e-2)
    # the position-dependent chamber volumes of a real cylinder would be wrong for this model
    est_wrong = AxisEstimator(dataclasses.replace(params, plant=KnownPlant(null_underlap_m=0.0)))
    _drive(PaperReducedPlant(pp), est_wrong, 6.0, spool_input=True)
    assert abs(est_wrong.bulk_modulus_pa / 1.2e9 - 1.0) > 5e-3 or abs(est_wrong.leakage_m5_per_n_s / 1e-13 - 1) > 2e-2


def test_at_rest_nothing_is_valid_for_long():
    est = AxisEstimator(EstimatorParams())
    _drive(TwoChamberPlant(), est, 4.0)
    assert est.valid[0] and est.valid[4]
    _drive(TwoChamberPlant(), est := AxisEstimator(EstimatorParams()), 12.0, hold_after=0.0)
    assert not est.valid[0] and not est.valid[4]  # never excited: mass and bulk modulus stay invalid


def test_a_saturated_valve_holds_both_equations_off():
    """Currents at the valve's limit (a full-scale limit cycle of a law out of its regime): no
    pressure update and, since session 4, no motion update either (the load pressure alternating
    at half the sampling rate is beyond the motion filters: friction 20-30 N off in the sweep's
    lock-ups); below the limit both learn."""
    held = AxisEstimator(EstimatorParams(saturated_current_a=0.01))  # the drive's currents reach ~0.04 A
    _drive(TwoChamberPlant(), held, 3.0)
    assert held._pressure.updates < 60 and held._motion.updates < 60 and not held.valid[4]
    free = AxisEstimator(EstimatorParams())
    _drive(TwoChamberPlant(), free, 3.0)
    assert free._pressure.updates > 400 and free._motion.updates > 400 and free.valid[4] and free.valid[0]


def test_bad_samples_are_skipped_and_gaps_restart_the_filters():
    est = AxisEstimator(EstimatorParams())
    est.update(0, 0.0, 0.0, 5e6, 5e6, 1e7, 0.0)
    est.update(1_000_000, math.nan, 0.0, 5e6, 5e6, 1e7, 0.0)
    assert est.skipped == 1 and est.restarts == 1
    est.update(2_000_000, 0.0, 0.0, 5e6, 5e6, 1e7, 0.0)
    est.update(100_000_000, 0.0, 0.0, 5e6, 5e6, 1e7, 0.0)  # 98 ms > max_gap_s
    assert est.restarts == 2
    est.update(100_000_000, 0.0, 0.0, 5e6, 5e6, 1e7, 0.0)  # time did not advance: a restart, never dt = 0
    assert est.restarts == 3


def test_closed_loop_with_realistic_sensors_and_a_mass_step():
    """The emulator's scenario injection in the offline loop: the mass steps 100 -> 150 kg at 3 s."""
    est = AxisEstimator(EstimatorParams())
    seen = {}

    def hook(t, s, plant):
        est.update(int(round(t * 1e9)), s.position_m, s.velocity_mps, s.p1_pa, s.p2_pa, s.supply_pa, s.current_a,
                   s.spool_measured_m)
        if abs(t - 2.9) < 1e-9:
            seen["before"] = (est.mass_kg, est.bulk_modulus_pa, plant.params.mass_kg)
        if abs(t - 6.0) < 1e-9:
            seen["after"] = (est.mass_kg, est.bulk_modulus_pa, plant.params.mass_kg)

    schedule = Scenario(ScenarioConfig(parameter_changes=(ParameterChange(at_s=3.0, mass_kg=150.0),)))
    simulate("fast-sine", "arcd", plant_kind="two-chamber", sensors="realistic", duration_s=6.5,
             plant_schedule=schedule, on_sample=hook)
    m0, b0, true0 = seen["before"]
    m1, b1, true1 = seen["after"]
    assert (true0, true1) == (100.0, 150.0)
    assert m0 == pytest.approx(100.0, rel=0.01) and m1 == pytest.approx(150.0, rel=0.02)
    assert b0 == pytest.approx(1.5e9, rel=0.04) and b1 == pytest.approx(1.5e9, rel=0.04)


# ---------------------------------------------------------------------------------------------- config


def test_config_rejects_unknown_keys_and_bad_boxes():
    with pytest.raises(ConfigError, match="plant.area"):
        from_mapping(EstimatorParams, {"plant": {"area": 1.0}})
    with pytest.raises(ValueError, match="mass_kg"):
        ParameterBounds(mass_kg=(200.0, 100.0))
    with pytest.raises(ValueError, match="initial"):
        ParameterBounds(initial=(5.0, 20.0, 0.0, 0.0, 1.5e9, 2.21e-14, 0.0))
    cfg = from_mapping(EstimatorParams, {"pressure_source": "load", "update_every": 2})
    assert cfg.pressure_source == "load" and cfg.update_every == 2


def test_known_plant_defaults_are_the_emulators_and_the_laws():
    k, p, law = KnownPlant(), PlantParams(), ControllerParams().plant
    assert (k.ram_area_m2, k.cd_w_over_sqrt_rho, k.null_underlap_m, k.orifice_transition_pa, k.coulomb_vc_mps) == (
        p.ram_area_m2, p.cd_w_over_sqrt_rho, p.null_underlap_m, p.orifice_transition_pa, p.coulomb_vc_mps)
    assert (k.volume_1_mid_m3, k.volume_2_mid_m3) == pytest.approx((p.volume_1_mid_m3, p.volume_2_mid_m3))
    assert k.ram_area_m2 == law.ram_area_m2 and k.cd_w_over_sqrt_rho == law.cd_w_over_sqrt_rho
    assert 4 * 1.5e9 / (k.volume_1_mid_m3 + k.volume_2_mid_m3) == pytest.approx(law.four_beta_e_over_vt_pa_per_m3)
    e = EstimatorParams()
    assert (e.spool.valve_gain_m_per_a, e.spool.valve_tau_s) == (p.valve_gain_m_per_a, p.valve_tau_s)
    assert e.bounds.initial[:6] == (p.mass_kg, p.viscous_n_s_per_m, p.coulomb_n, 0.0, p.bulk_modulus_pa,
                                    p.leakage_m5_per_n_s)
