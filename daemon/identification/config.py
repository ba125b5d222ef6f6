"""Configuration of the parameter estimator, the condition monitor and the ``iarc`` law.

Frozen typed dataclasses (loadable with :func:`hydrarc.config.from_mapping`, unknown keys
rejected with their path): the daemon's ``estimation:`` section is :class:`EstimationSection`
(``monitor``, ``estimator``, ``condition``, ``baseline``, ``baseline_file``), its
``controller.iarc`` :class:`IarcParams` (``docs/condition-monitoring.md``).

SI units throughout. Defaults: the paper's axis (section 4) as the emulator builds it
(``hydrarc.emulator.plant.PlantParams``: beta_e 1.5e9 Pa, V01 = V02 = 66.37 cm^3), the
emulator's valve model (null leakage as a 10 um equivalent underlap), and tolerances chosen
with the offline evaluation (``python -m hydrarc.sim.identification``,
``docs/condition-monitoring.md``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from hydrarc.config import spec
from hydrarc.daemon.estimation import SpoolEstimatorParams

__all__ = ["KnownPlant", "ParameterBounds", "EstimatorParams", "AlarmRule", "MonitorParams", "BaselineParams",
           "IarcParams", "EstimationSection", "PARAMETER_NAMES"]

#: The physical parameters the estimator reports, in this order everywhere (telemetry, summary).
PARAMETER_NAMES = ("mass_kg", "viscous_n_s_per_m", "coulomb_n", "disturbance_n", "bulk_modulus_pa",
                   "leakage_m5_per_n_s", "flow_offset_m3_per_s")

_BULK_MODULUS_PA = 1.5e9
_VOLUME_MID_M3 = 2.0 * _BULK_MODULUS_PA / 4.52e13  # 4 beta_e/(V01 + V02) = the paper's 4.52e13 N/m^5


@dataclass(frozen=True)
class KnownPlant:
    """What the estimator takes as known: geometry, the valve's flow model, the friction shape.

    The regressions are exact for the emulator's two-chamber model with these values; on a rig
    they come from the data sheets and commissioning (the flow gain ``cd_w_over_sqrt_rho`` matters
    most: the compressibility flow is ~1e-3 of the valve flow on a 1 Hz sine, see
    :mod:`hydrarc.daemon.identification.estimator`).
    """

    ram_area_m2: float = spec(3.35e-4, gt=0.0, doc="ram area A [m^2]")
    volume_1_mid_m3: float = spec(_VOLUME_MID_M3, gt=0.0, doc="V01: chamber 1 + hose at x = 0 [m^3]")
    volume_2_mid_m3: float = spec(_VOLUME_MID_M3, gt=0.0, doc="V02: chamber 2 + hose at x = 0 [m^3]")
    volumes: Literal["position", "constant"] = "position"  #: V0i +- A x (a real cylinder) or V0i (the paper's model)
    cd_w_over_sqrt_rho: float = spec(3.42e-5, gt=0.0, doc="Cd w/sqrt(rho) [m^2/sqrt(kg/m^3)] of each land")
    orifice_transition_pa: float = spec(5.0e4, gt=0.0, doc="regularisation of the orifice law near dp = 0 [Pa]")
    null_underlap_m: float = spec(1.0e-5, ge=0.0, doc="valve null leakage as an equivalent underlap [m] (0: none)")
    tank_pa: float = spec(0.0, doc="return-line pressure [Pa]")
    coulomb_vc_mps: float = spec(0.005, gt=0.0, doc="Coulomb friction shape Fc tanh(v/vc): vc [m/s]")


@dataclass(frozen=True)
class ParameterBounds:
    """The projection box of the estimates (physical units) and their initial values."""

    mass_kg: tuple[float, float] = spec((10.0, 1000.0), gt=0.0)
    viscous_n_s_per_m: tuple[float, float] = spec((0.0, 5000.0), ge=0.0)
    coulomb_n: tuple[float, float] = spec((0.0, 2000.0), ge=0.0)
    disturbance_n: tuple[float, float] = (-5000.0, 5000.0)
    bulk_modulus_pa: tuple[float, float] = spec((1.0e8, 3.0e9), gt=0.0)
    leakage_m5_per_n_s: tuple[float, float] = spec((0.0, 1.0e-11), ge=0.0)
    flow_offset_m3_per_s: tuple[float, float] = (-1.0e-5, 1.0e-5)
    initial: tuple[float, float, float, float, float, float, float] = spec(
        (100.0, 20.0, 0.0, 0.0, 1.5e9, 2.21e-14, 0.0),
        doc="initial estimates in PARAMETER_NAMES order (the nominal plant)")

    def __post_init__(self) -> None:
        for i, name in enumerate(PARAMETER_NAMES):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"{name}: lower bound must be below the upper ({lo:g} >= {hi:g})")
            if not lo <= self.initial[i] <= hi:
                raise ValueError(f"initial[{i}]: {self.initial[i]:g} is outside {name} [{lo:g}, {hi:g}]")


@dataclass(frozen=True)
class EstimatorParams:
    """The physical-plant estimator (:class:`~hydrarc.daemon.identification.AxisEstimator`).

    ``pressure_source``: ``chambers`` uses P1 and P2 (two chamber equations per sample, volumes
    ``V0i +- A x``); ``load`` uses only ``PL = P1 - P2`` and the supply pressure (the chamber
    pressures taken as ``(Ps +- PL)/2``, the paper's symmetric valve), for a contract without the
    chamber pressures.
    ``spool_source``: ``model`` -- the spool from the estimator's own valve model on the applied
    current, corrected by the spool feedback when a frame brings it (``spool``); ``input`` -- the
    spool value passed with each sample is used as it is (a valve that reports it every cycle).
    """

    plant: KnownPlant = KnownPlant()
    bounds: ParameterBounds = ParameterBounds()
    pressure_source: Literal["chambers", "load"] = "chambers"
    spool_source: Literal["model", "input"] = "model"
    #: the estimator's own spool model (``spool_source: model``): the valve lag on the applied
    #: current, corrected by the spool feedback with a *low* gain -- a smooth path matters more
    #: here than following each noisy feedback sample (the control loop's SpoolEstimator: gain
    #: 0.76, here 5.6e-5 on the spool and 1.7e-3 A/m on the null offset: 1/1000 and 1/10 000 of
    #: its model noise and null drift). The null drift is the one that matters: on the 0.25 Hz
    #: sine its corrections (2e-9 A per period, gain 1.9e-2 A/m) were the larger of the bulk
    #: modulus's two error sources (RMS error 9.0 % -> 5.9 % with 2e-10; 0.0 % with ideal pressures)
    spool: SpoolEstimatorParams = SpoolEstimatorParams(model_noise_m=2e-10, null_drift_a=2e-10)
    period_s: float = spec(1e-3, gt=0.0, doc="nominal sample period: sets the forgetting per update [s]")
    filter_bandwidth_rad_s: float = spec(
        40.0, gt=0.0, doc="motion: omega_f of the regressor filter H(s) = omega_f^2/(s + omega_f)^2 [rad/s]")
    pressure_filter_rad_s: float = spec(
        15.0, gt=0.0, doc="pressures: omega of the low-pass L(z) of the interval increments [rad/s]")
    update_every: int = spec(5, ge=1, le=100, doc="RLS updates every n-th sample (filters run every sample)")
    motion_memory_s: float = spec(1.5, gt=0.0, doc="forgetting window of the motion equation [s]")
    pressure_memory_s: float = spec(1.5, gt=0.0, doc="forgetting window of the pressure equations [s]")
    change_ratio: float = spec(
        16.0, ge=0.0, doc="covariance resetting when the short-term residual power exceeds this many times "
                          "the window's (0: off)")
    change_window_s: float = spec(0.1, gt=0.0, doc="the short-term window of the change detector [s]")
    motion_floor_n: float = spec(0.3, ge=0.0, doc="change detector: residual floor of the motion equation [N]")
    flow_floor_m3_per_s: float = spec(1e-8, ge=0.0,
                                      doc="change detector: residual floor of the pressure equations [m^3/s]")
    motion_noise_n: float = spec(1.0, gt=0.0, doc="assumed force residual, sizes the prior covariance [N]")
    flow_noise_m3_per_s: float = spec(1e-8, gt=0.0,
                                      doc="assumed flow residual, sizes the prior covariance [m^3/s]")
    prior_std: tuple[float, float, float, float, float, float, float] = spec(
        (100.0, 200.0, 200.0, 500.0, 1.0, 2e-13, 1e-6), gt=0.0,
        doc="prior standard deviations in PARAMETER_NAMES order (bulk modulus: of beta_e0/beta_e, "
            "dimensionless); the covariance is reset to them")
    min_pressure_pa: float = spec(3.0e5, doc="a chamber below this (near cavitation): skip the pressure equations [Pa]")
    max_pressure_ratio: float = spec(1.05, gt=0.0, doc="a chamber above this x supply (relief): skip them")
    max_gap_s: float = spec(0.02, gt=0.0, doc="a longer gap between samples restarts the filters [s]")
    saturated_current_a: float = spec(
        0.099, ge=0.0, doc="a valve current at or beyond this (the rated 0.1 A: the loop out of its regime, "
                           "chattering at full scale) holds the pressure and motion equations off [A] (0: never)")
    valid_std: tuple[float, float, float, float, float, float, float] = spec(
        (2.0, 20.0, 8.0, 20.0, 0.025, 8e-15, 1e-8), gt=0.0,
        doc="an estimate is valid while its standard error is below this, PARAMETER_NAMES order "
            "(bulk modulus: relative)")
    valid_excitation: tuple[float, float, float, float, float, float, float] = spec(
        (1e-3, 1e-4, 0.05, 0.5, 1e-6, 2e-6, 0.5), ge=0.0,
        doc="... and its excitation (windowed mean square of its regressor's own part, scaled units) above this "
            "(bulk modulus 1e-6: the paper's 0.25 Hz sine reaches 1.4e-6, the fast sine 4.5e-3; with noisy "
            "pressures the standard error keeps it invalid there)")

    def __post_init__(self) -> None:
        if self.max_gap_s <= self.period_s:
            raise ValueError(f"max_gap_s: must exceed period_s ({self.max_gap_s:g} <= {self.period_s:g})")


@dataclass(frozen=True)
class AlarmRule:
    """One condition alarm: the valid estimate outside ``baseline +- max(band_rel |baseline|,
    band_abs)`` (in the alarm's direction) for ``dwell_s`` of valid time raises it; back inside
    ``hysteresis`` x that band for ``clear_s`` clears it."""

    band_rel: float = spec(0.2, ge=0.0, doc="band as a fraction of the baseline")
    band_abs: float = spec(0.0, ge=0.0, doc="smallest band, in the parameter's unit")
    dwell_s: float = spec(3.0, gt=0.0, doc="valid time outside the band before the alarm [s]")
    clear_s: float = spec(10.0, gt=0.0, doc="valid time back inside before it clears [s]")
    hysteresis: float = spec(0.5, gt=0.0, le=1.0, doc="clear inside this fraction of the band")

    def __post_init__(self) -> None:
        if not (self.band_rel > 0.0 or self.band_abs > 0.0):
            raise ValueError("band_rel, band_abs: at least one must be > 0")


@dataclass(frozen=True)
class MonitorParams:
    """The condition monitor (:class:`~hydrarc.daemon.identification.ConditionMonitor`).

    ``method``: ``dwell`` (the estimate outside its band for ``dwell_s``) or ``cusum`` (a
    one-sided CUSUM of the deviation in band units, ``S <- max(0, S + (d - cusum_drift) dt)``,
    alarm at ``S > cusum_threshold_s``: a larger excursion alarms sooner). Warnings only: the
    monitor never commands SAFE.
    """

    method: Literal["dwell", "cusum"] = "dwell"
    air_in_oil: AlarmRule = AlarmRule(band_rel=0.2)                          # bulk modulus down
    leakage: AlarmRule = AlarmRule(band_rel=1.0, band_abs=3e-14)              # leakage up
    load_changed: AlarmRule = AlarmRule(band_rel=0.15)                        # mass, either way
    friction: AlarmRule = AlarmRule(band_rel=0.3, band_abs=40.0)              # friction force up
    friction_reference_mps: float = spec(
        0.05, gt=0.0, doc="FRICTION compares b v + Fc tanh(v/vc) at this speed [m/s]")
    cusum_drift: float = spec(1.0, ge=0.0, doc="CUSUM drift k in band units (1: the band edge)")
    cusum_threshold_s: float = spec(3.0, gt=0.0, doc="CUSUM alarm level h [band units x s]")


@dataclass(frozen=True)
class BaselineParams:
    """Commissioning: how long each parameter must have been valid before its baseline is taken."""

    valid_time_s: float = spec(15.0, gt=0.0, doc="valid time averaged into each baseline value [s]")


@dataclass(frozen=True)
class IarcParams:
    """The ``iarc`` law: the ARC structure with the estimator's theta (indirect adaptation).

    ``mode``: ``indirect`` -- all three of the law's theta from the estimator (Mohanty & Yao
    2011); ``integrated`` -- theta1 and theta3 from the estimator, theta2 (the lumped disturbance)
    by the law's own gradient adaptation (Yao's integrated direct/indirect ARC: a fast direct
    term for the disturbance, physical estimates for the parameters).
    ``rate_limit_per_s``: largest change of each theta per second (IARC's rate-limited
    adaptation, which the law's robust terms must dominate). ``use_invalid``: feed estimates
    whose excitation is too low (False: the last valid value, initially ``theta_hat0``).
    """

    mode: Literal["indirect", "integrated"] = "integrated"
    rate_limit_per_s: tuple[float, float, float] = spec((2.0, 20.0, 1.0), gt=0.0)
    use_invalid: bool = False


@dataclass(frozen=True)
class EstimationSection:
    """The daemon's ``estimation:`` section: the physical-parameter estimator and the condition
    monitor in the control cycle (``hydrarc.daemon.cycle.condition``).

    ``monitor``: run them beside any law (``controller.law: iarc`` runs them regardless: its theta
    comes from the estimator). ``baseline_file``: the commissioning baseline (``hydrarcctl baseline
    save``), read at start and written atomically when learnt; ``auto`` = ``baseline.json`` in
    ``$STATE_DIRECTORY`` (systemd's ``StateDirectory=hydrarc``: /var/lib/hydrarc) and none without
    one; a relative path is relative to the config file; null: never stored (learnt anew at every
    start).
    """

    monitor: bool = True
    estimator: EstimatorParams = EstimatorParams()
    condition: MonitorParams = MonitorParams()
    baseline: BaselineParams = BaselineParams()
    baseline_file: str | None = "auto"

    def __post_init__(self) -> None:
        if self.baseline_file is not None and not self.baseline_file:
            raise ValueError("baseline_file: must not be empty (null: the baseline is not stored)")
