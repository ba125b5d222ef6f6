"""A sweep definition (YAML) and the samples it stands for (pure).

A sweep runs the same ``hydrarc-sim`` closed loop (:func:`hydrarc.sim.runner.simulate`) many
times: for each scenario, each controller and each sample index ``0 <= k < samples``, with the
*plant's* true parameters drawn for that index while the controller keeps its nominal design
(``base.controller``, which knows only the nominal plant). Sample ``k`` has the same plant, the
same disturbance and the same sensor-noise seed for every scenario and controller, so that the
controllers are compared on identical plants (paired samples).

Everything a sample's row holds is a function of the definition and ``(scenario, controller,
k)``: the draws come from ``numpy.random.SeedSequence([seed, k, parameter code])`` -- one stream
per parameter, so adding a parameter does not change the others' draws --, never from the order
in which samples happen to run. Which executor runs a sample cannot change its row.

Example (``config/sweep.yaml``)::

    seed: 20261215
    samples: 200                       # per scenario and controller (--samples overrides)
    scenarios: [fast-sine, point-to-point]
    controllers: [arcd, arcs, drc, baseline]   # or iarc
    plant_model: paper                 # paper | two-chamber
    sensors: ideal                     # ideal | realistic
    duration_s: null                   # null: the scenario's default length
    base: {}                           # hydrarc-sim's SimConfig sections: the nominal loop
    parameters:
      mass_kg: {uniform: [50, 200]}
      bulk_modulus_factor: {uniform: [0.5, 1.5]}
      disturbance_n: {choice: [0, 196]}
    stability: {}                      # the thresholds of the stable criterion (StabilityCriterion)
    condition: null                    # or a mapping (ConditionSweep): the estimator as a condition
                                       # monitor beside each sample's law, commissioned on each plant

Scenarios: hydrarc-sim's four and ``mixed`` -- the commission-then-monitor motion
(:data:`hydrarc.sim.identification.SWEEP_CYCLE`: 20 s of the fast sine, then the slow sine, moves
across the stroke, 4 and 8 rad/s sines and rests; 61.8 s, repeated for a longer ``duration_s``).

Distributions: ``{uniform: [lo, hi]}``, ``{loguniform: [lo, hi]}`` (``lo > 0``),
``{choice: [v, ...]}`` (each value equally likely), ``{grid: [v, ...]}`` (every value: the
grids' Cartesian product is walked by the sample index, point ``k mod G`` -- take ``samples`` a
multiple of the ``G`` points for a balanced grid), ``{value: v}`` or a bare ``v`` (fixed).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hydrarc.config import ConfigError, from_mapping, load_yaml, spec
from hydrarc.daemon.control import law_set_conflict
from hydrarc.daemon.identification import BaselineParams, EstimatorParams, MonitorParams

from ..runner import SCENARIOS, SimConfig

__all__ = [
    "ParameterSpec", "PARAMETERS", "Distribution", "StabilityCriterion", "ConditionSweep", "SweepDefinition",
    "SWEEP_SCENARIOS",
    "parse_definition", "load_definition", "sample_values", "sample_seed", "sample_config",
]

CONTROLLERS = ("arcd", "arcs", "drc", "baseline", "iarc")
#: a definition without ``controllers:`` compares these (iarc by name)
DEFAULT_CONTROLLERS = ("arcd", "arcs", "drc", "baseline")
ACTUATIONS = ("on-sync", "on-receipt")


@dataclass(frozen=True)
class ParameterSpec:
    """One sweepable quantity: what it changes in the sample's :class:`SimConfig`.

    ``code`` is fixed forever (it seeds the parameter's random stream); ``low``/``high`` the
    admissible range (``low_open``: ``low`` itself excluded); ``categorical`` values are strings.
    """

    name: str
    code: int
    unit: str
    doc: str
    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    categorical: tuple[str, ...] = ()


#: The sweepable parameters, in table-column order. Factors multiply the base config's plant
#: value (by default the nominal plant: what the controller assumes).
PARAMETERS: dict[str, ParameterSpec] = {p.name: p for p in (
    ParameterSpec("mass_kg", 1, "kg", "moving mass m (plant.mass_kg)", 0.0, low_open=True),
    ParameterSpec("bulk_modulus_factor", 2, "-", "x plant.bulk_modulus_pa (the oil's beta_e)", 0.0, low_open=True),
    ParameterSpec("supply_factor", 3, "-", "x plant.supply_pa; the relief valves keep their ratio to it "
                  "(plant.relief_pa scaled alike)", 0.0, low_open=True),
    ParameterSpec("leakage_factor", 4, "-", "x plant.leakage_m5_per_n_s (internal leakage Ctm)", 0.0),
    ParameterSpec("viscous_n_s_per_m", 5, "N s/m", "viscous friction b (plant.viscous_n_s_per_m)", 0.0),
    ParameterSpec("coulomb_n", 6, "N", "Coulomb friction Fc (plant.coulomb_n)", 0.0),
    ParameterSpec("valve_gain_factor", 7, "-", "x plant.valve_gain_m_per_a (Kv)", 0.0, low_open=True),
    ParameterSpec("valve_time_constant_factor", 8, "-", "x plant.valve_tau_s (tau_v)", 0.0, low_open=True),
    ParameterSpec("disturbance_n", 9, "N", "external force during [disturbance.start_s, disturbance.end_s) "
                  "in every scenario (0: none)"),
    ParameterSpec("sensor_noise_factor", 10, "-", "x every noise std of the sensor models (pressure, spool, "
                  "encoder velocity); sensors: realistic only", 0.0),
    ParameterSpec("delay_s", 11, "s", "transport delay sample -> command applied (delay_s, on-receipt "
                  "actuation only; the laws keep base controller.delay_compensation_s)", 0.0),
    ParameterSpec("actuation", 12, "", "on-sync | on-receipt", categorical=ACTUATIONS),
)}

_DISTRIBUTIONS = ("uniform", "loguniform", "choice", "grid", "value")


@dataclass(frozen=True)
class Distribution:
    """How one parameter is drawn: ``kind`` in uniform, loguniform, choice, grid, value."""

    kind: str
    values: tuple  # uniform/loguniform: (lo, hi); choice/grid: the values; value: (v,)

    def as_json(self) -> dict:
        return {"kind": self.kind, "values": list(self.values)}


@dataclass(frozen=True)
class StabilityCriterion:
    """When a sample counts as *stable* (every condition must hold; ``sweep.yaml`` ``stability:``).

    1. the run finished with finite numbers: no exception in the model, the controller never
       returned NaN, every error finite (reason ``error`` / ``nan``);
    2. ``max |e1| <= max_error_m`` over the whole run (reason ``lost``: control was lost at some
       point; 10 mm by default, within the 25 mm the point-to-point move leaves to the end stops);
    3. ``max |e1| <= final_max_error_m`` over the last second (reason ``not-settled``: diverging,
       or oscillating at the end; 1 mm by default);
    4. the current at its limit for at most ``final_saturation_fraction`` of the last second
       (reason ``current-lockup``: a limit cycle held by the saturation).

    *Stable* says the loop is still under control at the end, not that it is accurate (a DRC
    with a steady 0.3 mm error is stable): accuracy is what the error columns are for.
    """

    max_error_m: float = spec(1e-2, gt=0.0, doc="bound on max |e1| over the run [m]")
    final_max_error_m: float = spec(1e-3, gt=0.0, doc="bound on max |e1| over the last second [m]")
    final_saturation_fraction: float = spec(0.1, ge=0.0, le=1.0,
                                            doc="largest share of the last second at the current limit")


@dataclass(frozen=True)
class ConditionSweep:
    """``condition:`` -- each sample runs the physical-parameter estimator beside its law
    (``estimation.monitor: true`` as in the daemon; ``iarc``: its own estimator) and
    commissions on its plant: the baseline is learnt from the first ``baseline.valid_time_s``
    of valid estimates, until it is complete or ``commission_s`` has passed, then the condition
    monitor runs with it for the rest of the sample. The plant does not change, so every alarm
    counted (column ``alarms``) is a false one. Adds the condition columns (``CONDITION_COLUMNS``
    of :mod:`hydrarc.sim.sweep.sample`): the alarms and, per monitored quantity, the estimator's
    errors against the plant's truth."""

    commission_s: float = spec(30.0, gt=0.0, doc="longest commissioning: the monitor starts then at the latest [s]")
    monitor: MonitorParams = MonitorParams()
    baseline: BaselineParams = BaselineParams()
    estimator: EstimatorParams = EstimatorParams()


@dataclass(frozen=True)
class SweepDefinition:
    """A parsed sweep YAML (see module doc). ``parameters`` in :data:`PARAMETERS` order."""

    seed: int
    samples: int
    scenarios: tuple[str, ...]
    controllers: tuple[str, ...]
    plant_model: str
    sensors: str
    duration_s: float | None
    base: SimConfig
    parameters: tuple[tuple[str, Distribution], ...]
    stability: StabilityCriterion
    condition: ConditionSweep | None = None

    @property
    def grid_points(self) -> int:
        """G: the number of points of the grids' Cartesian product (1 without grids)."""
        n = 1
        for _name, d in self.parameters:
            if d.kind == "grid":
                n *= len(d.values)
        return n

    def fingerprint(self) -> str:
        """Hash of everything that determines a row's content (not ``samples``, scenarios or
        controllers, which only choose which rows exist): a table is resumable under it."""
        doc = {
            "seed": self.seed, "plant_model": self.plant_model, "sensors": self.sensors,
            "duration_s": self.duration_s, "base": dataclasses.asdict(self.base),
            "parameters": [[n, d.as_json()] for n, d in self.parameters],
            "stability": dataclasses.asdict(self.stability),
        }
        if self.condition is not None:  # (absent without it: older tables keep their fingerprint)
            doc["condition"] = dataclasses.asdict(self.condition)
        text = json.dumps(doc, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def with_samples(self, samples: int) -> SweepDefinition:
        return dataclasses.replace(self, samples=samples)


_TOP_KEYS = ("seed", "samples", "scenarios", "controllers", "plant_model", "sensors", "duration_s",
             "base", "base_config", "parameters", "stability", "condition")
#: the scenarios a sweep knows: hydrarc-sim's and the commission-then-monitor motion
SWEEP_SCENARIOS = (*SCENARIOS, "mixed")


def _names(value: Any, where: str, known: tuple[str, ...]) -> tuple[str, ...]:
    if isinstance(value, str):
        value = list(known) if value == "all" else [value]
    if not isinstance(value, list) or not value:
        raise ConfigError(f"{where}: expected a non-empty list of names (or all), got {value!r}")
    out = []
    for i, v in enumerate(value):
        if v not in known:
            raise ConfigError(f"{where}[{i}]: unknown {where[:-1]} {v!r} (known: {', '.join(known)})")
        if v in out:
            raise ConfigError(f"{where}[{i}]: {v!r} listed twice")
        out.append(v)
    return tuple(out)


def _number(value: Any, where: str, p: ParameterSpec) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(f"{where}: must be a finite number, got {value!r}")
    if v < p.low or (p.low_open and v == p.low) or v > p.high:
        lo = f"> {p.low:g}" if p.low_open else f">= {p.low:g}"
        raise ConfigError(f"{where}: {p.name} must be {lo}" + (f" and <= {p.high:g}" if p.high < math.inf else "")
                          + f", got {value!r}")
    return v


def _parse_distribution(name: str, raw: Any, where: str) -> Distribution:
    p = PARAMETERS[name]
    if not isinstance(raw, dict):
        raw = {"value": raw}
    if len(raw) != 1:
        raise ConfigError(f"{where}: expected one of {', '.join(_DISTRIBUTIONS)} (a mapping with one key), got {raw!r}")
    (kind, arg), = raw.items()
    sub = f"{where}.{kind}"
    if kind not in _DISTRIBUTIONS:
        raise ConfigError(f"{sub}: unknown distribution (known: {', '.join(_DISTRIBUTIONS)})")

    def one(v: Any, w: str) -> Any:
        if p.categorical:
            if v not in p.categorical:
                raise ConfigError(f"{w}: must be one of {', '.join(p.categorical)}, got {v!r}")
            return v
        return _number(v, w, p)

    if kind == "value":
        return Distribution(kind, (one(arg, sub),))
    if kind in ("choice", "grid"):
        if not isinstance(arg, list) or not arg:
            raise ConfigError(f"{sub}: expected a non-empty list of values, got {arg!r}")
        values = tuple(one(v, f"{sub}[{i}]") for i, v in enumerate(arg))
        if len(set(values)) != len(values):
            raise ConfigError(f"{sub}: a value is listed twice")
        return Distribution(kind, values)
    # uniform, loguniform
    if p.categorical:
        raise ConfigError(f"{sub}: {name} takes choice, grid or value, not a continuous distribution")
    if not isinstance(arg, list) or len(arg) != 2:
        raise ConfigError(f"{sub}: expected [low, high], got {arg!r}")
    lo, hi = _number(arg[0], f"{sub}[0]", p), _number(arg[1], f"{sub}[1]", p)
    if not lo < hi:
        raise ConfigError(f"{sub}: low must be < high, got [{lo:g}, {hi:g}]")
    if kind == "loguniform" and lo <= 0.0:
        raise ConfigError(f"{sub}[0]: loguniform needs low > 0, got {lo:g}")
    return Distribution(kind, (lo, hi))


def _possible(d: Distribution) -> tuple:
    return d.values if d.kind in ("choice", "grid", "value") else ()


def parse_definition(data: Any, path: str | Path | None = None) -> SweepDefinition:
    """Build a :class:`SweepDefinition` from YAML data; errors are :class:`ConfigError` (one line,
    the key's path). ``path`` (the YAML file) resolves ``base_config`` relative to it."""
    if not isinstance(data, dict):
        raise ConfigError(f"top level: expected a mapping, got {type(data).__name__} {data!r}")
    for key in data:
        if key not in _TOP_KEYS:
            raise ConfigError(f"{key}: unknown key (known keys: {', '.join(sorted(_TOP_KEYS))})")
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"seed: expected an integer >= 0, got {seed!r}")
    samples = data.get("samples", 100)
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise ConfigError(f"samples: expected an integer >= 1, got {samples!r}")
    scenarios = _names(data.get("scenarios", ["fast-sine"]), "scenarios", SWEEP_SCENARIOS)
    controllers = _names(data.get("controllers", list(DEFAULT_CONTROLLERS)), "controllers", CONTROLLERS)
    plant_model = data.get("plant_model", "paper")
    if plant_model not in ("paper", "two-chamber"):
        raise ConfigError(f"plant_model: must be one of 'paper', 'two-chamber', got {plant_model!r}")
    sensors = data.get("sensors", "ideal")
    if sensors not in ("ideal", "realistic"):
        raise ConfigError(f"sensors: must be one of 'ideal', 'realistic', got {sensors!r}")
    duration = data.get("duration_s")
    if duration is not None:
        if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not math.isfinite(duration) \
                or duration <= 0.0:
            raise ConfigError(f"duration_s: expected a positive number of seconds (or null), got {duration!r}")
        duration = float(duration)
    if "base" in data and "base_config" in data:
        raise ConfigError("base_config: give either base or base_config, not both")
    if "base_config" in data:
        ref = data["base_config"]
        if not isinstance(ref, str):
            raise ConfigError(f"base_config: expected a file name, got {ref!r}")
        file = Path(ref)
        if not file.is_absolute() and path is not None:
            file = Path(path).parent / file
        try:
            base = from_mapping(SimConfig, load_yaml(file))
        except ConfigError as exc:
            where = "" if str(exc).startswith(str(file)) else f"{file}: "
            raise ConfigError(f"base_config: {where}{exc}") from None
    else:
        base = from_mapping(SimConfig, data.get("base"), "base")
    if duration is not None and duration < 2 * base.period_s:
        raise ConfigError(f"duration_s: must be at least two control periods, got {duration!r}")
    raw_params = data.get("parameters") or {}
    if not isinstance(raw_params, dict):
        raise ConfigError(f"parameters: expected a mapping of parameter: distribution, got {raw_params!r}")
    if any(old in raw_params for old in _RENAMED_PARAMETERS):
        raw_params = dict(raw_params)
        for old, new in _RENAMED_PARAMETERS.items():
            if old in raw_params:
                if new in raw_params:
                    raise ConfigError(f"parameters.{old}: the old name of {new}, which is given too: give one")
                logging.getLogger("hydrarc.config").warning(
                    "parameters.%s: %r is deprecated, use %r (the same parameter)", old, old, new)
                raw_params[new] = raw_params.pop(old)
    for name in raw_params:
        if name not in PARAMETERS:
            raise ConfigError(f"parameters.{name}: unknown parameter (known: {', '.join(PARAMETERS)})")
    params = tuple((name, _parse_distribution(name, raw_params[name], f"parameters.{name}"))
                   for name in PARAMETERS if name in raw_params)
    stability = from_mapping(StabilityCriterion, data.get("stability"), "stability")
    condition = None
    if data.get("condition") is not None:
        if not isinstance(data["condition"], dict):
            raise ConfigError(f"condition: expected a mapping (or null), got {data['condition']!r}")
        condition = from_mapping(ConditionSweep, data["condition"], "condition")
    _check_combinations(dict(params), base, sensors)
    for law in controllers:
        conflict = law_set_conflict(law, base.controller)
        if conflict is not None:
            raise ConfigError(f"controllers: {law} and base.controller.{conflict[0]} do not combine ({conflict[1]})")
    return SweepDefinition(seed=seed, samples=samples, scenarios=scenarios, controllers=controllers,
                           plant_model=plant_model, sensors=sensors, duration_s=duration, base=base,
                           parameters=params, stability=stability, condition=condition)


def _check_combinations(params: dict[str, Distribution], base: SimConfig, sensors: str) -> None:
    """Reject what some sample could not run (checked once, not per sample)."""
    if "sensor_noise_factor" in params and sensors != "realistic":
        raise ConfigError("parameters.sensor_noise_factor: needs sensors: realistic (ideal sensors have no noise)")
    actuations = set(_possible(params["actuation"])) if "actuation" in params else {base.actuation}
    if "delay_s" in params:
        if actuations != {"on-receipt"}:
            raise ConfigError("parameters.delay_s: needs on-receipt actuation in every sample (set base.actuation: "
                              "on-receipt or parameters.actuation: on-receipt)")
        d = params["delay_s"]
        top = max(d.values)
        if top >= 2.0 * base.period_s:
            raise ConfigError(f"parameters.delay_s: must stay below two control periods {2.0 * base.period_s:g} s, "
                              f"got up to {top:g}")
    if "on-sync" in actuations and (base.delay_s or base.controller.delay_compensation_s):
        raise ConfigError("parameters.actuation: on-sync samples need base delay_s and "
                          "controller.delay_compensation_s = 0")


def load_definition(path: str | Path) -> SweepDefinition:
    """Read and parse a sweep YAML; errors read ``<file>: <key.path>: <problem>``."""
    data = load_yaml(path)
    try:
        return parse_definition(data, path)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def _stream(seed: int, index: int, code: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, index, code]))


def sample_seed(definition: SweepDefinition, index: int) -> int:
    """The sensor-noise seed of sample ``index`` (a pure function of the sweep seed and the index)."""
    return int(np.random.SeedSequence([definition.seed, index, 0]).generate_state(1)[0])


def sample_values(definition: SweepDefinition, index: int) -> dict[str, float | str]:
    """The parameter values of sample ``index`` (pure; the same for every scenario and controller)."""
    grid = [(n, d) for n, d in definition.parameters if d.kind == "grid"]
    point = index % definition.grid_points
    grid_values: dict[str, Any] = {}
    for n, d in reversed(grid):  # mixed radix, the last grid parameter the fastest
        point, r = divmod(point, len(d.values))
        grid_values[n] = d.values[r]
    out: dict[str, float | str] = {}
    for name, d in definition.parameters:
        if d.kind == "grid":
            out[name] = grid_values[name]
        elif d.kind == "value":
            out[name] = d.values[0]
        else:
            rng = _stream(definition.seed, index, PARAMETERS[name].code)
            if d.kind == "choice":
                out[name] = d.values[int(rng.integers(len(d.values)))]
            elif d.kind == "uniform":
                out[name] = float(rng.uniform(d.values[0], d.values[1]))
            else:  # loguniform
                out[name] = float(math.exp(rng.uniform(math.log(d.values[0]), math.log(d.values[1]))))
    return out


#: old parameter names (the plant's, before it took the law's names): old -> current
_RENAMED_PARAMETERS = {"viscous_n_per_mps": "viscous_n_s_per_m"}

#: parameter -> the PlantParams fields it sets: (field, True = factor on the base value | False = the value)
_PLANT_FIELDS: dict[str, tuple[tuple[str, bool], ...]] = {
    "mass_kg": (("mass_kg", False),),
    "bulk_modulus_factor": (("bulk_modulus_pa", True),),
    "supply_factor": (("supply_pa", True), ("relief_pa", True)),
    "leakage_factor": (("leakage_m5_per_n_s", True),),
    "viscous_n_s_per_m": (("viscous_n_s_per_m", False),),
    "coulomb_n": (("coulomb_n", False),),
    "valve_gain_factor": (("valve_gain_m_per_a", True),),
    "valve_time_constant_factor": (("valve_tau_s", True),),
}


def _scale_noise(sensors, f: float):
    r = dataclasses.replace
    return r(sensors,
             encoder=r(sensors.encoder, velocity_noise_mps=sensors.encoder.velocity_noise_mps * f),
             pressure=r(sensors.pressure, noise_pa=sensors.pressure.noise_pa * f),
             spool=r(sensors.spool, noise_m=sensors.spool.noise_m * f))


def sample_config(definition: SweepDefinition, values: dict[str, float | str], seed: int) -> SimConfig:
    """The :class:`SimConfig` of one sample: the base config with the *plant* (and disturbance,
    sensors, actuation) changed; ``controller`` untouched -- it keeps its nominal assumptions."""
    base = definition.base
    pl = base.plant
    plant_changes: dict[str, float] = {}
    for name, v in values.items():
        for field, scaled in _PLANT_FIELDS.get(name, ()):
            plant_changes[field] = getattr(pl, field) * float(v) if scaled else float(v)
    cfg = dataclasses.replace(base, plant=dataclasses.replace(pl, **plant_changes),
                              sensors=dataclasses.replace(base.sensors, seed=seed))
    if "disturbance_n" in values:
        cfg = dataclasses.replace(cfg, disturbance=dataclasses.replace(
            cfg.disturbance, force_n=float(values["disturbance_n"]), enabled=True))
    if "sensor_noise_factor" in values:
        cfg = dataclasses.replace(cfg, sensors=_scale_noise(cfg.sensors, float(values["sensor_noise_factor"])))
    actuation = values.get("actuation", cfg.actuation)
    if actuation == "on-sync":
        cfg = dataclasses.replace(cfg, actuation="on-sync")
    else:
        cfg = dataclasses.replace(cfg, actuation="on-receipt", delay_s=float(values.get("delay_s", cfg.delay_s)))
    return cfg
