"""Offline evaluation of the physical estimator, the condition monitor and the ``iarc`` law.

``python -m hydrarc.sim.identification cases|soak|plants|iarc|all [options]`` runs the closed
loop of ``hydrarc-sim`` (:func:`hydrarc.sim.runner.simulate`: the same plant, sensors, observer,
spool estimator and laws) with :class:`~hydrarc.daemon.identification.AxisEstimator` beside the
law, and prints the tables of ``docs/condition-monitoring.md``:

* ``cases`` -- issue 23's step changes: at ``t = 20 s`` of a 60 s sine / fast sine, one of bulk
  modulus x0.6, leakage x5, mass +50 %, Coulomb friction +100 N (emulator scenario injection,
  :class:`hydrarc.emulator.scenario.ParameterChange`). The baseline is learnt before the change
  (commissioning, :class:`~hydrarc.daemon.identification.BaselineLearner`), the monitor runs
  from then on. Reported: the changed parameter's estimate 5 s after the change (error against
  the truth), the time it needs to enter its tolerance for good (5 % mass and bulk modulus,
  20 % leakage and friction), the delay of the right alarm, every other alarm.
* ``soak`` -- no change: an hour of mixed motion (:class:`MixedMotion`: sine, fast sine,
  point-to-point moves, rests), commissioning on the first cycle, then alarms counted.
* ``plants`` -- no change, ``--plants N`` plants drawn over the sweep's uncertainty box
  (mass, bulk modulus, supply, leakage, Coulomb friction), commissioning on each.
* ``iarc`` -- ``iarc`` against ARC(d) on the paper's four scenarios (on-sync loop, paper plant,
  ideal sensors; and the two-chamber plant with realistic sensors): max ``|e1|`` and the final
  estimates.

Everything is deterministic (seeded sensor noise). Two-chamber plant, realistic sensors and the
on-sync loop unless stated.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hydrarc.daemon.control import ControllerParams
from hydrarc.daemon.control.iarc import IarcController, make_iarc
from hydrarc.daemon.identification import (AxisEstimator, Baseline, BaselineLearner, BaselineParams,
                                           ConditionMonitor, EstimatorParams, IarcParams, KnownPlant, MonitorParams)
from hydrarc.daemon.trajectory import PointToPoint
from hydrarc.emulator.plant import PlantParams
from hydrarc.emulator.scenario import ParameterChange, ScenarioConfig
from hydrarc.emulator.scenario import Scenario as PlantSchedule

from .runner import SCENARIOS, MeasuredSample, SimConfig, SimResult, simulate, summarize

__all__ = ["MixedMotion", "smoothstep4", "SWEEP_CYCLE", "repeated_motion", "condition_metrics",
           "IdentificationRun", "run_identification", "CHANGE_CASES", "run_case",
           "case_metrics", "soak_schedule", "run_soak", "run_plants", "iter_plants", "compare_iarc", "main"]

#: monitoring / recording rate: every n-th control sample (10 Hz at 1 kHz)
RECORD_EVERY = 100


# --------------------------------------------------------------------------------------------
# mixed motion for the soak


def smoothstep4(s: float) -> tuple[float, float, float, float, float]:
    """``w(s)`` and its first four derivatives: 0 at ``s <= 0``, 1 at ``s >= 1``, C^4 in between
    (``126 s^5 - 420 s^6 + 540 s^7 - 315 s^8 + 70 s^9``)."""
    if s <= 0.0:
        return (0.0, 0.0, 0.0, 0.0, 0.0)
    if s >= 1.0:
        return (1.0, 0.0, 0.0, 0.0, 0.0)
    c = (0.0, 0.0, 0.0, 0.0, 0.0, 126.0, -420.0, 540.0, -315.0, 70.0)
    out = []
    coeffs = list(c)
    for _ in range(5):
        v = 0.0
        for k in range(len(coeffs) - 1, -1, -1):
            v = v * s + coeffs[k]
        out.append(v)
        coeffs = [k * coeffs[k] for k in range(1, len(coeffs))]
    return (out[0], out[1], out[2], out[3], out[4])


@dataclass(frozen=True)
class _Segment:
    kind: str          # rest | sine | move
    start_s: float
    duration_s: float
    position_m: float  # start position
    amplitude_m: float = 0.0
    omega_rad_s: float = 0.0
    ramp_s: float = 1.0
    move: PointToPoint | None = None


class MixedMotion:
    """A planned motion of segments, each smooth (C^4) into the next: rests, sines with a
    smooth envelope (ramp in/out over ``ramp_s``), point-to-point moves. ``derivs(t)`` like the
    motions of :mod:`hydrarc.daemon.trajectory`; after the last segment it holds the end."""

    def __init__(self, segments: Sequence[tuple], start_m: float = 0.0) -> None:
        """``segments``: ``("rest", s)``, ``("sine", s, amplitude_m, omega_rad_s)``,
        ``("move", distance_m)`` (the move's own duration, 0.432 m/s, 6 m/s^2)."""
        out = []
        t, pos = 0.0, start_m
        for seg in segments:
            kind = seg[0]
            if kind == "rest":
                out.append(_Segment("rest", t, float(seg[1]), pos))
                t += float(seg[1])
            elif kind == "sine":
                out.append(_Segment("sine", t, float(seg[1]), pos, float(seg[2]), float(seg[3]),
                                    min(1.0, float(seg[1]) / 4.0)))
                t += float(seg[1])
            elif kind == "move":
                mv = PointToPoint(pos, float(seg[1]), 0.432, 6.0, t0_s=t)
                out.append(_Segment("move", t, mv.duration_s, pos, move=mv))
                t += mv.duration_s
                pos += float(seg[1])
            else:
                raise ValueError(f"unknown segment kind {kind!r}")
        self.segments = tuple(out)
        self.duration_s = t
        self.end_m = pos
        self._i = 0

    def derivs(self, t_s: float) -> tuple[float, float, float, float, float]:
        segs = self.segments
        i = self._i
        if not (segs[i].start_s <= t_s < segs[i].start_s + segs[i].duration_s):
            i = 0
            while i < len(segs) - 1 and t_s >= segs[i].start_s + segs[i].duration_s:
                i += 1
            self._i = i
        seg = segs[i]
        if t_s >= seg.start_s + seg.duration_s or seg.kind == "rest":
            p = seg.position_m if t_s < self.duration_s else self.end_m
            return (p, 0.0, 0.0, 0.0, 0.0)
        if seg.kind == "move":
            assert seg.move is not None
            return seg.move.derivs(t_s)
        tau = t_s - seg.start_s
        a, w, tr = seg.amplitude_m, seg.omega_rad_s, seg.ramp_s
        if tr <= tau <= seg.duration_s - tr:  # the envelope is 1 with zero derivatives: the same numbers, cheaper
            s, c = math.sin(w * tau), math.cos(w * tau)
            return (seg.position_m + a * s, a * (w * c), a * (-w * w * s), a * (-w ** 3 * c), a * (w ** 4 * s))
        up = smoothstep4(tau / tr)
        down = smoothstep4((seg.duration_s - tau) / tr)
        # envelope e = up * down (derivatives w.r.t. tau; down's argument runs backwards)
        u = [up[k] / tr ** k for k in range(5)]
        d = [down[k] * (-1.0 / tr) ** k for k in range(5)]
        binom = ((1,), (1, 1), (1, 2, 1), (1, 3, 3, 1), (1, 4, 6, 4, 1))
        env = [sum(binom[n][k] * u[k] * d[n - k] for k in range(n + 1)) for n in range(5)]
        s, c = math.sin(w * tau), math.cos(w * tau)
        sin_d = (s, w * c, -w * w * s, -w ** 3 * c, w ** 4 * s)
        out = [seg.position_m + a * env[0] * sin_d[0]]
        for n in range(1, 5):
            out.append(a * sum(binom[n][k] * env[k] * sin_d[n - k] for k in range(n + 1)))
        return (out[0], out[1], out[2], out[3], out[4])


#: one cycle of the soak's mixed motion (100.3 s): the paper's sines with envelopes, moves
#: across the stroke and back, rests in between
SOAK_CYCLE: tuple[tuple, ...] = (
    ("rest", 3.0), ("sine", 24.0, 0.05, math.pi / 2.0), ("rest", 2.0), ("sine", 12.0, 0.05, 2.0 * math.pi),
    ("rest", 2.0), ("move", 0.15), ("rest", 2.0), ("move", -0.3), ("rest", 2.0), ("move", 0.15), ("rest", 5.0),
    ("sine", 20.0, 0.03, 4.0), ("rest", 3.0), ("sine", 16.0, 0.02, 8.0), ("rest", 4.0),
)


#: the sweep's commission-then-monitor motion (``hydrarc-sweep`` scenario ``mixed``, 64.1 s):
#: 20 s of the fast sine first -- every monitored quantity valid there, so the baseline is
#: complete after ~17 s -- then each kind of motion of :data:`SOAK_CYCLE`, shorter (the slow
#: sine, moves across the stroke, the 4 and 8 rad/s sines, rests), so that a baseline learnt on
#: one motion is checked on all the others at 1/6 of the soak cycle's cost per plant
SWEEP_CYCLE: tuple[tuple, ...] = (
    ("rest", 1.0), ("sine", 20.0, 0.05, 2.0 * math.pi), ("rest", 2.0), ("sine", 12.0, 0.05, math.pi / 2.0),
    ("rest", 2.0), ("move", 0.15), ("rest", 1.0), ("move", -0.3), ("rest", 1.0), ("move", 0.15), ("rest", 2.0),
    ("sine", 8.0, 0.03, 4.0), ("rest", 1.0), ("sine", 8.0, 0.02, 8.0), ("rest", 2.0),
)


def repeated_motion(cycle: Sequence[tuple], duration_s: float) -> MixedMotion:
    """Enough repetitions of ``cycle`` for ``duration_s``."""
    one = MixedMotion(cycle)
    return MixedMotion(tuple(cycle) * max(1, int(math.ceil(duration_s / one.duration_s))))


def soak_schedule(duration_s: float) -> MixedMotion:
    """Enough soak cycles for ``duration_s``."""
    one = MixedMotion(SOAK_CYCLE)
    n = int(math.ceil(duration_s / one.duration_s))
    return MixedMotion(SOAK_CYCLE * n)


# --------------------------------------------------------------------------------------------
# one run: estimator + commissioning + monitor beside the law


@dataclass
class IdentificationRun:
    """Records of one run at ``RECORD_EVERY`` samples (10 Hz)."""

    t_s: list[float] = field(default_factory=list)
    values: list[tuple[float, ...]] = field(default_factory=list)     # PARAMETER_NAMES order
    valid: list[tuple[bool, ...]] = field(default_factory=list)
    friction_n: list[float] = field(default_factory=list)
    truth: list[tuple[float, ...]] = field(default_factory=list)      # the plant's values then
    active: list[int] = field(default_factory=list)                   # alarm masks
    events: list[tuple[float, str, bool]] = field(default_factory=list)  # (t, alarm, raised)
    monitored_valid: list[tuple[bool, ...]] = field(default_factory=list)  # MONITORED order
    baseline: Baseline | None = None
    baseline_at_s: float = math.nan                                   # when the monitor started
    baseline_complete: bool = False                                   # every value learnt by then
    summary: dict = field(default_factory=dict)                       # hydrarc-sim's summary of the run
    result: SimResult | None = None                                   # the closed loop's time series

    def raised(self, after_s: float = -math.inf) -> list[tuple[float, str]]:
        return [(t, a) for t, a, up in self.events if up and t >= after_s]


def _truth(p: PlantParams, speed_mps: float) -> tuple[float, ...]:
    fr = p.viscous_n_s_per_m * speed_mps + p.coulomb_n * math.tanh(speed_mps / p.coulomb_vc_mps)
    return (p.mass_kg, p.viscous_n_s_per_m, p.coulomb_n, 0.0, p.bulk_modulus_pa, p.leakage_m5_per_n_s, fr)


def run_identification(scenario: str, law: str = "arcd", *, config: SimConfig | None = None,
                       duration_s: float = 60.0, motion: Any = None,
                       changes: Sequence[ParameterChange] = (), commission_until_s: float = 19.0,
                       estimator: EstimatorParams | None = None, monitor: MonitorParams | None = None,
                       baseline: BaselineParams | None = None, plant_kind: str = "two-chamber",
                       sensors: str = "realistic", iarc: IarcParams | None = None) -> IdentificationRun:
    """One closed loop with the estimator beside ``law`` (its own estimator for ``iarc``):
    the baseline is learnt until ``commission_until_s`` (or until complete), then the monitor
    runs with it. ``changes``: plant parameter changes (the emulator's scenario injection)."""
    cfg = config if config is not None else SimConfig()
    ep = estimator if estimator is not None else EstimatorParams()
    mp = monitor if monitor is not None else MonitorParams()
    est = AxisEstimator(ep)
    schedule = PlantSchedule(ScenarioConfig(parameter_changes=tuple(changes))) if changes else None
    make_law = None
    if law == "iarc":
        def make_law(params: ControllerParams) -> IarcController:
            return make_iarc(params, est, iarc)
    learner = BaselineLearner(baseline)
    mon: list[ConditionMonitor] = []
    rec = IdentificationRun()
    counter = [0]
    v_ref = mp.friction_reference_mps

    def on_sample(t_s: float, s: MeasuredSample, plant: Any) -> None:
        now_ns = int(round(t_s * 1e9))
        if law != "iarc":  # iarc's own observe() feeds the shared estimator
            est.update(now_ns, s.position_m, s.velocity_mps, s.p1_pa, s.p2_pa, s.supply_pa, s.current_a,
                       s.spool_measured_m)
        counter[0] += 1
        if counter[0] % RECORD_EVERY:
            return
        values = est.monitored(v_ref)
        if not mon:
            if t_s < commission_until_s and not learner.complete:
                learner.update(now_ns, values)
            else:
                rec.baseline = learner.baseline()
                rec.baseline_at_s = t_s
                rec.baseline_complete = learner.complete
                m = ConditionMonitor(mp, rec.baseline)
                m.update(now_ns, values)
                mon.append(m)
        else:
            m = mon[0]
            m.update(now_ns, values)
            for ev in m.pop_events():
                rec.events.append((ev.now_ns * 1e-9, ev.alarm, ev.raised))
        e = est.estimates()
        rec.t_s.append(t_s)
        rec.values.append(e.values)
        rec.valid.append(e.valid)
        rec.friction_n.append(values.friction_n)
        rec.monitored_valid.append(values.valid)
        rec.truth.append(_truth(plant.params, v_ref))
        rec.active.append(int(mon[0].active) if mon else 0)

    r = simulate(scenario, law, cfg, plant_kind=plant_kind, sensors=sensors, duration_s=duration_s,  # type: ignore[arg-type]
                 motion=motion, plant_schedule=schedule, on_sample=on_sample, make_law=make_law)
    rec.summary = summarize(r)
    rec.result = r
    return rec


#: the monitored quantities' columns (``hydrarc-sweep`` with ``condition:``), MONITORED order:
#: (column stem, index in IdentificationRun.truth, unit of the error -- "rel" or "n")
_MONITORED_COLUMNS = (("bulk_modulus", 4, "rel"), ("leakage", 5, "rel"), ("mass", 0, "rel"), ("friction", 6, "n"))


def condition_metrics(run: IdentificationRun, leakage_floor_m5_per_n_s: float) -> dict:
    """The condition-monitoring figures of one commission-then-monitor run (no change): when the
    baseline was taken, the alarms raised after it, and per monitored quantity the error of the
    baseline, of the final estimate and the largest error of a *valid* estimate while monitoring
    against the plant's truth, with its valid share while monitoring. Errors relative to the truth
    (the leakage's to ``max(truth, leakage_floor)``: the box reaches a leak-free plant), the
    friction force's in N; the Coulomb estimate's final error in N besides."""
    t = np.asarray(run.t_s)
    truth = np.asarray(run.truth)
    vals = np.column_stack([np.asarray(run.values)[:, [4, 5, 0]], np.asarray(run.friction_n)])
    valid = np.asarray(run.monitored_valid, dtype=bool)
    watching = t >= run.baseline_at_s if math.isfinite(run.baseline_at_s) else np.zeros(t.size, dtype=bool)
    raised = run.raised()
    out: dict = {"baseline_complete_s": run.baseline_at_s if run.baseline_complete else math.nan,
                 "alarms": len(raised), "alarm_list": " ".join(f"{a}@{tt:.1f}" for tt, a in raised)}
    base = run.baseline.values() if run.baseline is not None else (None,) * 4
    for j, (stem, ti, unit) in enumerate(_MONITORED_COLUMNS):
        tr = truth[:, ti]
        if unit == "n":
            scale = np.ones_like(tr)
        elif stem == "leakage":
            scale = np.maximum(np.abs(tr), leakage_floor_m5_per_n_s)
        else:
            scale = np.abs(tr)
        err = np.abs(vals[:, j] - tr) / scale
        ok = watching & valid[:, j]
        n = "_n" if unit == "n" else ""
        out[f"{stem}_baseline_error{n}"] = (abs(base[j] - tr[0]) / scale[0]) if base[j] is not None else math.nan
        out[f"{stem}_final_error{n}"] = float(err[-1])
        out[f"{stem}_max_valid_error{n}"] = float(np.max(err[ok])) if np.any(ok) else math.nan
        out[f"{stem}_valid_share"] = float(np.mean(valid[watching, j])) if np.any(watching) else math.nan
    out["coulomb_final_error_n"] = float(abs(run.values[-1][2] - run.truth[-1][2]))
    return out


# --------------------------------------------------------------------------------------------
# the step-change cases


@dataclass(frozen=True)
class ChangeCase:
    name: str
    parameter: int          # index in IdentificationRun.values (PARAMETER_NAMES order)
    alarm: str
    tolerance: float        # relative to the truth after the change
    change: dict[str, float]


_NOMINAL = PlantParams()
CHANGE_CASES: dict[str, ChangeCase] = {c.name: c for c in (
    ChangeCase("bulk-modulus-x0.6", 4, "AIR_IN_OIL", 0.05, {"bulk_modulus_pa": 0.6 * _NOMINAL.bulk_modulus_pa}),
    ChangeCase("leakage-x5", 5, "LEAKAGE", 0.20, {"leakage_m5_per_n_s": 5.0 * _NOMINAL.leakage_m5_per_n_s}),
    ChangeCase("mass+50%", 0, "LOAD_CHANGED", 0.05, {"mass_kg": 1.5 * _NOMINAL.mass_kg}),
    ChangeCase("coulomb+100N", 2, "FRICTION", 0.20, {"coulomb_n": _NOMINAL.coulomb_n + 100.0}),
)}


def run_case(case: str, scenario: str, *, change_at_s: float = 20.0, duration_s: float = 60.0,
             law: str = "arcd", **kw: Any) -> tuple[IdentificationRun, dict]:
    c = CHANGE_CASES[case]
    run = run_identification(scenario, law, duration_s=duration_s,
                             changes=(ParameterChange(at_s=change_at_s, **c.change),),
                             commission_until_s=change_at_s - 1.0, **kw)
    return run, case_metrics(run, c, change_at_s)


def case_metrics(run: IdentificationRun, case: ChangeCase, change_at_s: float) -> dict:
    """The figures of one step-change run (see module docstring)."""
    t = np.asarray(run.t_s)
    j = case.parameter
    est = np.asarray([v[j] for v in run.values])
    truth = np.asarray([v[j] for v in run.truth])
    after = t >= change_at_s
    scale = np.where(np.abs(truth) > 0, np.abs(truth), 1.0)
    err = np.abs(est - truth) / scale
    k5 = int(np.searchsorted(t, change_at_s + 5.0))
    inside = err <= case.tolerance
    settle = math.nan
    idx = np.nonzero(after)[0]
    if idx.size:
        bad = idx[~inside[idx]]
        last_bad = bad[-1] if bad.size else idx[0] - 1
        if last_bad < idx[-1]:
            settle = float(t[last_bad + 1] - change_at_s) if last_bad >= idx[0] else 0.0
    raised = run.raised()
    right = [tt - change_at_s for tt, a in raised if a == case.alarm and tt >= change_at_s]
    other = [(round(tt, 1), a) for tt, a in raised if a != case.alarm or tt < change_at_s]
    valid_after = np.asarray([v[j] for v in run.valid])[after]
    return {
        "case": case.name, "parameter": case.parameter, "truth": float(truth[-1]),
        "estimate_at_5s": float(est[min(k5, len(est) - 1)]), "error_at_5s": float(err[min(k5, len(err) - 1)]),
        "max_error_after_10s": (float(np.max(err[t >= change_at_s + 10.0])) if np.any(t >= change_at_s + 10.0)
                                else math.nan),
        "settle_s": settle, "valid_share_after": float(np.mean(valid_after)) if valid_after.size else math.nan,
        "alarm": case.alarm, "alarm_delay_s": right[0] if right else math.nan,
        "other_alarms": other, "baseline_at_s": run.baseline_at_s,
        "baseline": run.baseline.as_dict() if run.baseline else None,
        "max_abs_error_m": run.summary.get("max_abs_error_m"),
    }


# --------------------------------------------------------------------------------------------
# no change: soak, plants


def run_soak(duration_s: float = 3600.0, *, law: str = "arcd", commission_s: float = 110.0,
             config: SimConfig | None = None, **kw: Any) -> tuple[IdentificationRun, dict]:
    motion = soak_schedule(duration_s)
    run = run_identification("sine", law, config=config, duration_s=duration_s, motion=motion,
                             commission_until_s=commission_s, **kw)
    raised = run.raised()
    valid = np.asarray(run.valid)
    return run, {"duration_s": duration_s, "baseline_at_s": run.baseline_at_s,
                 "baseline": run.baseline.as_dict() if run.baseline else None,
                 "alarms": [(round(t, 1), a) for t, a in raised],
                 "valid_share": {n: float(np.mean(valid[:, i])) for i, n in
                                 ((0, "mass"), (2, "coulomb"), (4, "bulk_modulus"), (5, "leakage"))},
                 "max_abs_error_m": run.summary.get("max_abs_error_m")}


#: the sweep's uncertainty box (config/sweep.yaml), without the disturbance force
PLANT_BOX = {
    "mass_kg": {"uniform": [50, 200]},
    "bulk_modulus_factor": {"uniform": [0.5, 1.5]},
    "supply_factor": {"uniform": [0.8, 1.2]},
    "leakage_factor": {"uniform": [0, 10]},
    "coulomb_n": {"uniform": [0, 100]},
}


def run_plants(n: int, **kw: Any) -> list[dict]:
    """``n`` plants from :data:`PLANT_BOX` (:func:`iter_plants`), as a list."""
    return list(iter_plants(n, **kw))


def iter_plants(n: int, *, first: int = 0, duration_s: float = 160.0, commission_s: float = 80.0,
                law: str = "arcd", seed: int = 20261215, **kw: Any) -> Iterator[dict]:
    """``n`` plants from :data:`PLANT_BOX` (the sweep's draws, sample indices ``first..``): for
    each, commissioning over the first ``commission_s`` of a mixed motion, then monitoring; one
    row per plant as it is done."""
    from .sweep.definition import parse_definition, sample_config, sample_seed, sample_values

    # the sweep's definition only draws the plants (its controller list does not matter here)
    definition = parse_definition({"seed": seed, "samples": first + n, "scenarios": ["sine"], "controllers": ["arcd"],
                                   "plant_model": "two-chamber", "sensors": "realistic",
                                   "parameters": PLANT_BOX})
    motion_cycle = SOAK_CYCLE
    for k in range(first, first + n):
        values = sample_values(definition, k)
        cfg = sample_config(definition, values, sample_seed(definition, k))
        motion = MixedMotion(motion_cycle * int(math.ceil(duration_s / MixedMotion(motion_cycle).duration_s)))
        run = run_identification("sine", law, config=cfg, duration_s=duration_s, motion=motion,
                                 commission_until_s=commission_s, **kw)
        truth = run.truth[-1]
        last = run.values[-1]
        yield ({"sample": k, "values": {kk: (round(v, 4) if isinstance(v, float) else v)
                                             for kk, v in values.items()},
                     "alarms": [(round(t, 1), a) for t, a in run.raised()],
                     "baseline": run.baseline.as_dict() if run.baseline else None,
                     "final_rel_error": {name: (abs(last[i] - truth[i]) / abs(truth[i]) if truth[i] else abs(last[i]))
                                         for i, name in ((0, "mass"), (4, "bulk_modulus"), (5, "leakage"))},
                     "coulomb_error_n": abs(last[2] - truth[2]),
                     "max_abs_error_m": run.summary.get("max_abs_error_m")})


# --------------------------------------------------------------------------------------------
# iarc against ARC(d)


def paper_estimator_params() -> EstimatorParams:
    """The estimator's known plant for the paper's reduced model (constant volumes, the
    critically lapped valve without null leakage)."""
    return EstimatorParams(plant=KnownPlant(null_underlap_m=0.0, volumes="constant"))


def compare_iarc(plant_kind: str = "paper", sensors: str = "ideal", duration_s: float | None = 8.0,
                 iarc: IarcParams | None = None) -> list[dict]:
    """ARC(d) and iarc on the four paper scenarios (on-sync): max |e1| and final estimates."""
    cfg = SimConfig()
    ep = paper_estimator_params() if plant_kind == "paper" else EstimatorParams()
    if plant_kind == "paper":  # the law's predictor with the paper's constant 4 beta_e/Vt too
        cfg = dataclasses.replace(cfg, controller=dataclasses.replace(
            cfg.controller, plant=dataclasses.replace(cfg.controller.plant, total_volume_m3=0.0)))
    truth = ControllerParams().plant
    theta_true = (truth.ram_area_m2 * truth.sc3_pa / truth.mass_kg, 0.0,
                  truth.four_beta_e_over_vt_pa_per_m3 * truth.cd_w_over_sqrt_rho * truth.sc4_m
                  / math.sqrt(truth.sc3_pa))
    rows = []
    for sc in SCENARIOS:
        out: dict = {"scenario": sc}
        for law in ("arcd", "iarc"):
            holder: list[IarcController] = []

            def make_law(params: ControllerParams, holder: list = holder) -> IarcController:
                ctrl = make_iarc(params, AxisEstimator(ep), iarc)
                holder.append(ctrl)
                return ctrl

            r = simulate(sc, law, cfg, plant_kind=plant_kind, sensors=sensors, duration_s=duration_s,  # type: ignore[arg-type]
                         make_law=make_law if law == "iarc" else None)
            s = summarize(r)
            th = s["theta_hat_final"]
            out[law] = {"max_abs_error_m": s["max_abs_error_m"], "rms_error_m": s["rms_error_m"],
                        "final_max_abs_error_m": s["final_max_abs_error_m"],
                        "max_abs_current_a": s["max_abs_current_a"],
                        "theta_hat_final": th,
                        "theta_error": [abs(th[0] / theta_true[0] - 1.0), abs(th[2] / theta_true[2] - 1.0)]}
            if holder:
                e = holder[0].estimator.estimates()
                out[law]["estimates"] = {"mass_kg": e.values[0], "bulk_modulus_pa": e.values[4],
                                         "valid": [e.valid[0], e.valid[4]]}
        out["ratio"] = out["iarc"]["max_abs_error_m"] / out["arcd"]["max_abs_error_m"]
        rows.append(out)
    return rows


# --------------------------------------------------------------------------------------------
# command line


def _fmt(v: float, spec: str = ".3g") -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def _print_cases(rows: list[dict]) -> None:
    print("| trajectory | change | truth | estimate at +5 s | error | in tolerance after | "
          "max error after +10 s | alarm | after | other alarms | max \\|e1\\| m |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['scenario']} | {r['case']} | {_fmt(r['truth'])} | {_fmt(r['estimate_at_5s'])} | "
              f"{_fmt(100 * r['error_at_5s'], '.1f')} % | {_fmt(r['settle_s'], '.1f')} s | "
              f"{_fmt(100 * r['max_error_after_10s'], '.1f')} % | {r['alarm']} | {_fmt(r['alarm_delay_s'], '.1f')} s | "
              f"{r['other_alarms'] or 'none'} | {_fmt(r['max_abs_error_m'])} |")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hydrarc.sim.identification", description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=("cases", "soak", "plants", "iarc", "all"))
    ap.add_argument("--law", default="arcd", choices=("arcd", "arcs", "drc", "baseline", "iarc"))
    ap.add_argument("--scenarios", default="sine,fast-sine", help="cases: comma-separated trajectories")
    ap.add_argument("--cases", default=",".join(CHANGE_CASES), help="cases: comma-separated case names")
    ap.add_argument("--duration", type=float, default=None, help="cases 60 s, soak 3600 s, plants 160 s")
    ap.add_argument("--plants", type=int, default=20, help="plants: how many")
    ap.add_argument("--first", type=int, default=0, help="plants: first sample index")
    ap.add_argument("--method", choices=("dwell", "cusum"), default="dwell", help="the monitor's detector")
    ap.add_argument("--json", action="store_true", help="JSON lines instead of tables")
    args = ap.parse_args(argv)
    monitor = MonitorParams(method=args.method)
    todo = ("cases", "soak", "plants", "iarc") if args.what == "all" else (args.what,)
    for what in todo:
        if what == "cases":
            rows = []
            for sc in args.scenarios.split(","):
                for case in args.cases.split(","):
                    _run, m = run_case(case, sc, law=args.law, duration_s=args.duration or 60.0, monitor=monitor)
                    m["scenario"] = sc
                    rows.append(m)
                    if args.json:
                        print(json.dumps(m), flush=True)
            if not args.json:
                _print_cases(rows)
        elif what == "soak":
            _run, m = run_soak(args.duration or 3600.0, law=args.law, monitor=monitor)
            print(json.dumps(m) if args.json else
                  f"soak {m['duration_s']:.0f} s ({args.law}): baseline at {m['baseline_at_s']:.1f} s "
                  f"{m['baseline']}; alarms {m['alarms'] or 'none'}; valid share {m['valid_share']}; "
                  f"max |e1| {_fmt(m['max_abs_error_m'])} m", flush=True)
        elif what == "plants":
            rows = []
            for r in iter_plants(args.plants, first=args.first, duration_s=args.duration or 160.0, law=args.law,
                                 monitor=monitor):
                rows.append(r)
                if args.json:
                    print(json.dumps(r), flush=True)
                else:
                    print(f"plant {r['sample']:4d} {r['values']} alarms {r['alarms'] or 'none'} "
                          f"err {({k: round(v, 3) for k, v in r['final_rel_error'].items()})} "
                          f"Fc err {r['coulomb_error_n']:.1f} N max|e1| {r['max_abs_error_m']:.3g} m", flush=True)
            if not args.json:
                print(f"{len(rows)} plants, {sum(1 for r in rows if r['alarms'])} with an alarm")
        else:
            for plant_kind, sensors in (("paper", "ideal"), ("two-chamber", "realistic")):
                rows = compare_iarc(plant_kind, sensors)
                for r in rows:
                    if args.json:
                        r["plant"], r["sensors"] = plant_kind, sensors
                        print(json.dumps(r), flush=True)
                    else:
                        a, i = r["arcd"], r["iarc"]
                        print(f"{plant_kind:11s} {sensors:9s} {r['scenario']:17s} "
                              f"max|e1| arcd {a['max_abs_error_m']:.3g} "
                              f"iarc {i['max_abs_error_m']:.3g} (x{r['ratio']:.2f})  theta err arcd "
                              f"{100 * a['theta_error'][0]:.1f}/{100 * a['theta_error'][1]:.1f} % iarc "
                              f"{100 * i['theta_error'][0]:.1f}/{100 * i['theta_error'][1]:.1f} %", flush=True)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
