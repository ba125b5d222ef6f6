"""``config/daemon.yaml`` -> :class:`DaemonConfig` (frozen dataclasses, unknown keys rejected).

Sections (every key optional; defaults are the paper's and the DBC's)::

    bus:         interface, channel, bitrate, receive_own_messages      (hydrarc.canbus.BusConfig)
    dbc:         null = the packaged dbc/hydrarc.dbc; a relative path is relative to the config file
    loop:        period_s, timing (realtime | lockstep), actuation (on-sync | on-receipt),
                 sensor_timeout_s, sample_window_s, command_guard_s, spin_s, max_start_late_s,
                 watchdog_s, duration_s
    controller:  law (arcd | arcs | drc | baseline), params (hydrarc.daemon.control.ControllerParams;
                 params.delay_compensation_s: with on-receipt actuation only, the sample ->
                 command-applied delay the ARC laws predict over; on-sync predicts to the next SYNC),
                 keep_theta_hat (keep the estimate across re-enables)
    trajectory:  name (sine | fast-sine | point-to-point | hold), params (TrajectoryParams)
    sensors:     velocity_source (encoder | estimator), max_counter_jump,
                 velocity (VelocityObserverParams), spool (SpoolEstimatorParams)
    supervisor:  hydrarc.daemon.supervisor.SupervisorConfig (timeouts, budget, limits, auto_enable)
    telemetry:   tracking_period_s, theta_period_s, status_period_s, heartbeat_period_s
                 (null = the DBC's GenMsgCycleTime, 0 = off)
    realtime:    hydrarc.daemon.service.RealtimeConfig (SCHED_FIFO, affinity, mlockall, gc)
    devices:     profile (hydrarc | canopen), canopen (hydrarc.canopen_devices.CanopenDevicesConfig:
                 node IDs, heartbeat times, valve modes, SYNC counter overflow, SDO timeout,
                 rated spool stroke); canopen: the DBC default is dbc/canopen-rig.dbc
    log_level:   debug | info | warning | error

:func:`load_daemon_config` reads the file and applies command-line overrides; any problem is a
:class:`hydrarc.config.ConfigError` with one line naming the key.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from hydrarc.canbus import BusConfig
from hydrarc.canopen_devices import CanopenDevicesConfig
from hydrarc.config import ConfigError, from_mapping, load_yaml, resolve_config_file, spec
from hydrarc.daemon.control import CONTROLLER_NAMES, ControllerParams
from hydrarc.daemon.estimation import SpoolEstimatorParams, VelocityObserverParams
from hydrarc.daemon.service.rt import RealtimeConfig
from hydrarc.daemon.supervisor import SupervisorConfig
from hydrarc.daemon.trajectory import TRAJECTORY_NAMES, TrajectoryParams

__all__ = [
    "DaemonConfig", "LoopConfig", "ControllerSection", "TrajectorySection", "SensorInputConfig",
    "TelemetryConfig", "load_daemon_config", "resolve_dbc_path", "Overrides", "TIMING_MODES", "DevicesSection",
]

TIMING_MODES = ("realtime", "lockstep")
ACTUATION_MODES = ("on-sync", "on-receipt")
LawName = Literal["arcd", "arcs", "drc", "baseline"]
TrajectoryName = Literal["sine", "fast-sine", "point-to-point", "hold"]
assert set(LawName.__args__) == set(CONTROLLER_NAMES)  # type: ignore[attr-defined]
assert set(TrajectoryName.__args__) == set(TRAJECTORY_NAMES)  # type: ignore[attr-defined]


@dataclass(frozen=True)
class LoopConfig:
    """``loop:`` -- period and timing of the control cycle (see :mod:`hydrarc.daemon.loop`)."""

    period_s: float = spec(0.001, gt=0.0, le=0.1, doc="control period [s] (paper: 1 ms)")
    timing: Literal["realtime", "lockstep"] = "realtime"
    #: when the valve driver applies VALVE_CMD: at the next SYNC (CANopen synchronous RPDO; the
    #: delay from samples to actuation is exactly the SYNC interval, which the law predicts over)
    #: or on receipt (an asynchronous driver; the law predicts controller.params.delay_compensation_s)
    actuation: Literal["on-sync", "on-receipt"] = "on-sync"
    sensor_timeout_s: float = spec(
        0.5, gt=0.0, le=60.0, doc="lockstep: wall-clock wait for a cycle's samples before it runs without them [s]")
    sample_window_s: float = spec(
        0.0008, gt=0.0, doc="realtime: wait at most this long after SYNC for the cycle's samples [s]")
    command_guard_s: float = spec(
        5e-5, ge=0.0, doc="realtime, on-sync: a VALVE_CMD not ready this long before the next SYNC is "
                          "withheld (the valve keeps the previous one, the law knows) [s]")
    spin_s: float = spec(0.0002, ge=0.0, doc="realtime: busy-wait this long before each deadline [s]")
    max_start_late_s: float = spec(
        0.0004, gt=0.0, doc="realtime: a SYNC that would go out later than this after its deadline is not "
                            "sent; the loop waits for the next deadline (the slot counts as skipped) [s]")
    watchdog_s: float = spec(
        0.01, gt=0.0, doc="realtime: a cycle starting later than this after its deadline -> SAFE (WATCHDOG) [s]")
    duration_s: float | None = spec(None, gt=0.0, doc="stop after this much control time [s]; null: run until a signal")

    def __post_init__(self) -> None:
        if not self.sample_window_s < self.period_s:
            raise ValueError(f"sample_window_s: must be < period_s ({self.sample_window_s:g} >= {self.period_s:g})")
        if not self.max_start_late_s < self.period_s:
            raise ValueError(f"max_start_late_s: must be < period_s ({self.max_start_late_s:g} >= {self.period_s:g})")
        if not self.command_guard_s < self.period_s:
            raise ValueError(f"command_guard_s: must be < period_s ({self.command_guard_s:g} >= {self.period_s:g})")
        if not self.spin_s < self.period_s:
            raise ValueError(f"spin_s: must be < period_s ({self.spin_s:g} >= {self.period_s:g})")
        if not self.watchdog_s >= self.period_s:
            raise ValueError(f"watchdog_s: must be >= period_s ({self.watchdog_s:g} < {self.period_s:g})")

    @property
    def max_cycles(self) -> int | None:
        """``duration_s / period_s`` cycles, or None."""
        return None if self.duration_s is None else max(1, int(round(self.duration_s / self.period_s)))


@dataclass(frozen=True)
class ControllerSection:
    """``controller:`` -- which law, and its design constants."""

    law: LawName = "arcd"
    params: ControllerParams = ControllerParams()
    keep_theta_hat: bool = spec(
        False, doc="keep theta_hat when tracking is re-enabled (only if the load did not change, spec §12)")

    def __post_init__(self) -> None:
        lim = self.params.current_limit_a
        if lim > 0.32767:
            raise ValueError(f"params.current_limit_a: must be <= 0.32767 A, the range of "
                             f"VALVE_CMD_Current (got {lim:g})")


@dataclass(frozen=True)
class TrajectorySection:
    """``trajectory:`` -- the desired motion at start-up (the operator may select another)."""

    name: TrajectoryName = "sine"
    params: TrajectoryParams = TrajectoryParams()


@dataclass(frozen=True)
class SensorInputConfig:
    """``sensors:`` -- how the daemon turns frames into the state [x1, x2, x3, x4].

    ``velocity_source``: ``encoder`` uses ENCODER_Velocity when ENCODER_VelocityValid is 1 (else
    the observer); ``estimator`` always uses the observer on the encoder position and the load
    pressure (:class:`hydrarc.daemon.estimation.VelocityObserver`). The spool is always the
    :class:`~hydrarc.daemon.estimation.SpoolEstimator` (valve model on the applied current,
    corrected by VALVE_STATUS_Spool every 5th cycle). The estimators' ``period_s`` is the loop's.
    """

    velocity_source: Literal["encoder", "estimator"] = "encoder"
    max_counter_jump: int = spec(2, ge=1, le=14, doc="largest accepted alive-counter step (1 = no frame may be lost)")
    velocity: VelocityObserverParams = VelocityObserverParams()
    spool: SpoolEstimatorParams = SpoolEstimatorParams()


@dataclass(frozen=True)
class TelemetryConfig:
    """``telemetry:`` -- periods of the daemon's own frames [s]; null: the DBC's GenMsgCycleTime,
    0: not sent. Rounded to whole control periods."""

    tracking_period_s: float | None = spec(None, ge=0.0, doc="TELEM_TRACKING (DBC: 10 ms)")
    theta_period_s: float | None = spec(None, ge=0.0, doc="TELEM_THETA (DBC: 50 ms)")
    status_period_s: float | None = spec(None, ge=0.0, doc="TELEM_STATUS (DBC: 50 ms)")
    heartbeat_period_s: float | None = spec(None, ge=0.0, doc="HB_HYDRARCD (DBC: 100 ms)")


@dataclass(frozen=True)
class DevicesSection:
    """``devices:`` -- which devices are on the bus (docs/canopen.md)."""

    profile: Literal["hydrarc", "canopen"] = "hydrarc"  #: hydrarc: the native E2E contract; canopen: CiA 408/406/404
    canopen: CanopenDevicesConfig = CanopenDevicesConfig()


@dataclass(frozen=True)
class DaemonConfig:
    """The whole of ``config/daemon.yaml``."""

    bus: BusConfig = BusConfig()
    dbc: str | None = None  #: DBC path (relative: to the config file's folder); null: the packaged one
    loop: LoopConfig = LoopConfig()
    controller: ControllerSection = ControllerSection()
    trajectory: TrajectorySection = TrajectorySection()
    sensors: SensorInputConfig = SensorInputConfig()
    supervisor: SupervisorConfig = SupervisorConfig()
    telemetry: TelemetryConfig = TelemetryConfig()
    realtime: RealtimeConfig = RealtimeConfig()
    devices: DevicesSection = DevicesSection()
    log_level: Literal["debug", "info", "warning", "error"] = "info"

    def __post_init__(self) -> None:
        if self.devices.profile == "canopen" and self.loop.timing != "lockstep":
            # the realtime loop has not run over the CANopen PDOs yet (docs/canopen.md)
            raise ValueError(f"devices.profile: canopen runs with loop.timing lockstep only so far, "
                             f"got {self.loop.timing}")
        period = self.loop.period_s
        d_c = self.controller.params.delay_compensation_s
        if not d_c < period:  # the command of a sample must land before the next sample
            raise ValueError(f"controller.params.delay_compensation_s: must be < loop.period_s "
                             f"({d_c:g} >= {period:g})")
        if d_c and self.loop.actuation == "on-sync":
            raise ValueError(f"controller.params.delay_compensation_s: must be 0 with loop.actuation on-sync "
                             f"(the law predicts to the next SYNC), got {d_c:g}")
        for name, p in (("sensors.velocity.period_s", self.sensors.velocity.period_s),
                        ("sensors.spool.period_s", self.sensors.spool.period_s)):
            # a value left at its default follows the loop; a different explicit one is a conflict
            if p != 1e-3 and not math.isclose(p, period, rel_tol=1e-9):
                raise ValueError(f"{name}: must equal loop.period_s ({p:g} != {period:g})")
        sensors = self.sensors
        if sensors.velocity.period_s != period or sensors.spool.period_s != period:
            sensors = dataclasses.replace(
                sensors,
                velocity=dataclasses.replace(sensors.velocity, period_s=period),
                spool=dataclasses.replace(sensors.spool, period_s=period))
            object.__setattr__(self, "sensors", sensors)


@dataclass(frozen=True)
class Overrides:
    """Command-line values that replace config values (None = keep the file's)."""

    interface: str | None = None
    channel: str | None = None
    controller: str | None = None
    trajectory: str | None = None
    timing: str | None = None
    duration_s: float | None = None


def _set(data: dict, path: tuple[str, ...], value: Any) -> None:
    node = data
    for key in path[:-1]:
        sub = node.get(key)
        if sub is None:
            sub = node[key] = {}
        elif not isinstance(sub, dict):
            raise ConfigError(f"{'.'.join(path[:-1])}: expected a mapping, got {type(sub).__name__} {sub!r}")
        node = sub
    node[path[-1]] = value


def load_daemon_config(path: str | Path | None, overrides: Overrides | None = None) -> DaemonConfig:
    """Read ``path`` (None: defaults only), apply ``overrides``, validate everything.

    Raises :class:`ConfigError` with one line: ``<file>: <key.path>: <problem>`` (or
    ``--option: <problem>`` for a bad command-line value).
    """
    data: Any = load_yaml(path) if path is not None else {}
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level: expected a mapping, got {type(data).__name__}")
    o = overrides or Overrides()
    if o.controller is not None and o.controller not in CONTROLLER_NAMES:
        raise ConfigError(f"--controller: must be one of {', '.join(CONTROLLER_NAMES)}, got {o.controller!r}")
    if o.trajectory is not None and o.trajectory not in TRAJECTORY_NAMES:
        raise ConfigError(f"--trajectory: must be one of {', '.join(TRAJECTORY_NAMES)}, got {o.trajectory!r}")
    if o.timing is not None and o.timing not in TIMING_MODES:
        raise ConfigError(f"--timing: must be one of {', '.join(TIMING_MODES)}, got {o.timing!r}")
    if o.duration_s is not None and not (math.isfinite(o.duration_s) and o.duration_s > 0.0):
        raise ConfigError(f"--duration: must be a positive number of seconds, got {o.duration_s!r}")
    if o.channel is not None and not o.channel:
        raise ConfigError("--channel: must not be empty")
    try:
        for value, keys in ((o.interface, ("bus", "interface")), (o.channel, ("bus", "channel")),
                            (o.controller, ("controller", "law")), (o.trajectory, ("trajectory", "name")),
                            (o.timing, ("loop", "timing")), (o.duration_s, ("loop", "duration_s"))):
            if value is not None:
                _set(data, keys, value)
        cfg = from_mapping(DaemonConfig, data)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}" if path is not None else str(exc)) from None
    where = "--interface" if o.interface is not None else (f"{path}: bus.interface" if path is not None
                                                           else "bus.interface")
    _check_interface(cfg.bus.interface, where)
    resolve_dbc_path(cfg, path)
    return cfg


def _check_interface(interface: str, where: str) -> None:
    """An interface python-can does not know is a config error (exit 2), not a bus failure."""
    import can

    if interface not in can.VALID_INTERFACES:
        known = ", ".join(sorted(can.VALID_INTERFACES))
        raise ConfigError(f"{where}: unknown python-can interface {interface!r} (known: {known})")


def resolve_dbc_path(cfg: DaemonConfig, config_path: str | Path | None) -> Path | None:
    """The DBC file to load (None: the packaged ``hydrarc.dbc``); :class:`ConfigError` naming
    the config file and ``dbc`` if the file does not exist."""
    try:
        return resolve_config_file(cfg.dbc, config_path, "dbc")
    except ConfigError as exc:
        raise ConfigError(f"{config_path}: {exc}" if config_path is not None else str(exc)) from None
