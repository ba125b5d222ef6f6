"""One sweep sample = one ``hydrarc-sim`` closed loop, and its row of the table (pure).

:func:`run_sample` builds the sample's :class:`~hydrarc.sim.runner.SimConfig`
(:func:`~hydrarc.sim.sweep.definition.sample_config`: the plant perturbed, the controller
nominal), runs :func:`hydrarc.sim.runner.simulate` -- the very code ``hydrarc-sim`` runs, no
other copy of plant or law -- and reduces the time series to the figures of one row. It reads no
clock and no global state: the row is a function of its arguments, whichever process runs it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..identification import SWEEP_CYCLE, condition_metrics, repeated_motion, run_identification
from ..runner import SCENARIOS, simulate, summarize
from .definition import PARAMETERS, SweepDefinition, sample_config, sample_seed, sample_values

__all__ = ["SampleKey", "KEY_COLUMNS", "METRIC_COLUMNS", "CONDITION_COLUMNS", "parameter_columns", "columns_for",
           "run_sample", "sample_keys", "current_ripple_a"]


@dataclass(frozen=True, order=True)
class SampleKey:
    """Which row: ``(scenario, controller, sample index)``; rows are sorted by it."""

    scenario: str
    controller: str
    sample: int


#: Key columns, then the parameters (:func:`parameter_columns`), then these metrics.
KEY_COLUMNS: tuple[tuple[str, type], ...] = (("scenario", str), ("controller", str), ("sample", int), ("seed", int))
METRIC_COLUMNS: tuple[tuple[str, type], ...] = (
    ("stable", bool),
    ("unstable_reason", str),           # "" when stable; error | nan | lost | not-settled | current-lockup
    ("max_abs_error_m", float),         # max |e1| over the run
    ("rms_error_m", float),
    ("final_max_abs_error_m", float),   # max |e1| over the last second
    ("max_abs_current_a", float),
    ("max_abs_load_pressure_pa", float),
    ("saturation_time_s", float),       # time with the current at its limit
    ("final_saturation_fraction", float),  # share of the last second at the limit
    ("nan_steps", int),                 # controller returned NaN (0 A applied)
    ("max_abs_law_current_a", float),   # the law's current before the saturation, largest |.|
    ("final_current_ripple_a", float),  # RMS of (u[k] - 2 u[k-1] + u[k-2])/4 over the last second
    ("theta_hat_final_1", float),       # NaN for the baseline
    ("theta_hat_final_2", float),
    ("theta_hat_final_3", float),
    ("theta_within_bounds", str),       # yes | no | "" (baseline)
)


#: With ``condition:`` (:class:`~hydrarc.sim.sweep.definition.ConditionSweep`), after the metrics:
#: when the baseline was complete (NaN: not within ``commission_s``, the monitor then started with
#: what was learnt), the alarms raised after it (all false: the plant does not change) and, per
#: monitored quantity, the estimator's errors against the plant's truth -- of the baseline, of the
#: final estimate, the largest of a *valid* estimate while monitoring -- and its valid share while
#: monitoring. Relative errors, the leakage's to ``max(truth, the nominal plant's leakage)`` (the box
#: reaches a leak-free plant); the friction force (``b v + Fc tanh(v/vc)`` at the monitor's
#: reference speed) in N, and the Coulomb estimate's final error in N.
CONDITION_COLUMNS: tuple[tuple[str, type], ...] = (
    ("baseline_complete_s", float),
    ("alarms", int),
    ("alarm_list", str),                # "NAME@t_s ..." ("" without)
    *((f"{q}_{what}", float) for q in ("bulk_modulus", "leakage", "mass")
      for what in ("baseline_error", "final_error", "max_valid_error", "valid_share")),
    ("friction_baseline_error_n", float),
    ("friction_final_error_n", float),
    ("friction_max_valid_error_n", float),
    ("friction_valid_share", float),
    ("coulomb_final_error_n", float),
)


def parameter_columns(definition: SweepDefinition) -> tuple[tuple[str, type], ...]:
    return tuple((n, str if PARAMETERS[n].categorical else float) for n, _d in definition.parameters)


def columns_for(definition: SweepDefinition) -> tuple[tuple[str, type], ...]:
    """Every column of the definition's table, in order, with its type."""
    extra = CONDITION_COLUMNS if definition.condition is not None else ()
    return KEY_COLUMNS + parameter_columns(definition) + METRIC_COLUMNS + extra


def sample_keys(definition: SweepDefinition) -> list[SampleKey]:
    """Every row the definition asks for, in table order."""
    return sorted(SampleKey(s, c, k) for s in definition.scenarios for c in definition.controllers
                  for k in range(definition.samples))


def _stability(m: dict, definition: SweepDefinition) -> str:
    """The first failed condition of the stable criterion, "" if none (see StabilityCriterion)."""
    crit = definition.stability
    if m["nan_steps"] or not all(math.isfinite(m[k]) for k in ("max_abs_error_m", "rms_error_m",
                                                               "final_max_abs_error_m")):
        return "nan"
    if not m["max_abs_error_m"] <= crit.max_error_m:
        return "lost"
    if not m["final_max_abs_error_m"] <= crit.final_max_error_m:
        return "not-settled"
    if m["final_saturation_fraction"] > crit.final_saturation_fraction:
        return "current-lockup"
    return ""


def current_ripple_a(current_a: np.ndarray) -> float:
    """RMS of ``(u[k] - 2 u[k-1] + u[k-2]) / 4`` [A]: the amplitude of a current alternating from
    one sample to the next (a period-2 limit cycle of amplitude A gives A, one of period 4 gives
    A/2), about 0 for any motion the valve can follow (a 1 Hz sine of 0.1 A: 1e-5 A)."""
    if current_a.size < 3:
        return 0.0
    d2 = (current_a[2:] - 2.0 * current_a[1:-1] + current_a[:-2]) * 0.25
    return float(np.sqrt(np.mean(d2 * d2)))


def run_sample(definition: SweepDefinition, key: SampleKey) -> dict:
    """Run the closed loop of ``key`` and return its row (column name -> value)."""
    values = sample_values(definition, key.sample)
    seed = sample_seed(definition, key.sample)
    cfg = sample_config(definition, values, seed)
    row: dict = {"scenario": key.scenario, "controller": key.controller, "sample": key.sample, "seed": seed}
    row.update(values)
    nan = math.nan
    m: dict = {"max_abs_error_m": nan, "rms_error_m": nan, "final_max_abs_error_m": nan, "max_abs_current_a": nan,
               "max_abs_load_pressure_pa": nan, "saturation_time_s": nan, "final_saturation_fraction": nan,
               "nan_steps": 0, "max_abs_law_current_a": nan, "final_current_ripple_a": nan,
               "theta_hat_final_1": nan, "theta_hat_final_2": nan, "theta_hat_final_3": nan,
               "theta_within_bounds": ""}
    cond = definition.condition
    if cond is not None:
        m.update({n: (0 if t is int else "" if t is str else nan) for n, t in CONDITION_COLUMNS})
    scenario, motion, duration = key.scenario, None, definition.duration_s
    if key.scenario == "mixed":  # the sweep's own motion: hydrarc-sim's sine scenario (no force) runs it
        motion = repeated_motion(SWEEP_CYCLE, duration or 0.0)
        scenario, duration = "sine", duration if duration is not None else motion.duration_s
    run = None
    try:
        with np.errstate(all="ignore"):  # a diverging sample is a result, not a warning per step
            if cond is None:
                r = simulate(scenario, key.controller, cfg, plant_kind=definition.plant_model,  # type: ignore[arg-type]
                             sensors=definition.sensors,  # type: ignore[arg-type]
                             duration_s=duration, motion=motion)
            else:
                length = duration if duration is not None else SCENARIOS[scenario].duration_s
                run = run_identification(scenario, key.controller, config=cfg, duration_s=length, motion=motion,
                                         commission_until_s=cond.commission_s, estimator=cond.estimator,
                                         monitor=cond.monitor, baseline=cond.baseline,
                                         plant_kind=definition.plant_model, sensors=definition.sensors)
                assert run.result is not None
                r = run.result
    except (ArithmeticError, ValueError) as exc:  # the model blew up (e.g. a singular stiff step)
        m["stable"], m["unstable_reason"] = False, f"error: {type(exc).__name__}"
        row.update(m)
        return row
    if run is not None:
        m.update(condition_metrics(run, definition.base.plant.leakage_m5_per_n_s))
    s = summarize(r)
    limit_a = cfg.controller.current_limit_a
    at_limit = np.abs(r.current_a) >= limit_a * (1.0 - 1e-9)
    last = r.t_s >= r.t_s[-1] + r.period_s - 1.0 - 1e-9
    m.update({k: s[k] for k in ("max_abs_error_m", "rms_error_m", "final_max_abs_error_m", "max_abs_current_a",
                                "max_abs_load_pressure_pa")})
    m["saturation_time_s"] = float(np.count_nonzero(at_limit)) * r.period_s
    m["final_saturation_fraction"] = float(np.count_nonzero(at_limit[last])) / float(np.count_nonzero(last))
    m["nan_steps"] = int(r.nan_steps)
    law = r.law_current_a[np.isfinite(r.law_current_a)]
    m["max_abs_law_current_a"] = float(np.max(np.abs(law))) if law.size else nan
    m["final_current_ripple_a"] = current_ripple_a(r.current_a[last])
    if s["theta_hat_final"] is not None:
        m["theta_hat_final_1"], m["theta_hat_final_2"], m["theta_hat_final_3"] = s["theta_hat_final"]
        m["theta_within_bounds"] = "yes" if s["theta_within_bounds"] else "no"
    reason = _stability(m, definition)
    m["stable"], m["unstable_reason"] = reason == "", reason
    row.update(m)
    return row
