"""``config/daemon.yaml`` -> :class:`DaemonConfig` (frozen dataclasses, unknown keys rejected).

Sections (every key optional; defaults are the paper's and the DBC's)::

    bus:         interface, channel, bitrate, receive_own_messages      (hydrarc.canbus.BusConfig)
    dbc:         null = the profile's packaged DBC; a relative path is relative to the config file
    loop:        period_s, timing (realtime | lockstep), actuation (on-sync | on-receipt),
                 sensor_timeout_s, sample_window_s, command_guard_s, spin_s, max_start_late_s,
                 watchdog_s, duration_s
    controller:  law (arcd | arcs | drc | baseline | iarc), params (hydrarc.daemon.control.ControllerParams;
                 params.delay_compensation_s: with on-receipt actuation only, the sample ->
                 command-applied delay the ARC laws predict over; on-sync predicts to the next SYNC),
                 keep_theta_hat (keep the estimate across re-enables), iarc (IarcParams: the law
                 with the estimator's theta)
    estimation:  monitor, estimator, condition, baseline, baseline_file
                 (hydrarc.daemon.identification.EstimationSection: the physical-parameter estimator
                 and the condition warnings, docs/condition-monitoring.md)
    trajectory:  name (sine | fast-sine | point-to-point | hold), params (TrajectoryParams)
    sensors:     velocity_source (encoder | estimator), max_counter_jump,
                 velocity (VelocityObserverParams), spool (SpoolEstimatorParams),
                 frozen_encoder (FrozenEncoderParams: a stuck encoder -> ENCODER_FROZEN),
                 frozen_pressure (FrozenPressureParams: a stuck transducer -> PRESSURE_FROZEN),
                 chattering (ChatteringParams: the command's full-scale chattering -> a warning),
                 overload (OverloadParams: a load beyond the stall force -> OVERLOAD)
    jog:         hydrarc.daemon.cycle.jog.JogParams (the operator's recovery move out of SAFE)
    supervisor:  hydrarc.daemon.supervisor.SupervisorConfig (timeouts, budget, limits, auto_enable)
    telemetry:   tracking_period_s, theta_period_s, status_period_s, heartbeat_period_s,
                 estimates_period_s (null = the DBC's GenMsgCycleTime, 0 = off)
    realtime:    hydrarc.daemon.service.RealtimeConfig (SCHED_FIFO, affinity, mlockall, gc)
    devices:     profile (a device profile of hydrarc.profiles: native | canopen; ``hydrarc`` is
                 read as native, with a deprecation line), and the profiles' own sections
                 (canopen: hydrarc.profiles.canopen.config.CanopenDevicesConfig: node IDs,
                 heartbeat times, valve modes, SYNC counter overflow, SDO timeout, rated spool
                 stroke); the DBC default is the profile's
    control:     socket_path (auto | a path | null), socket_mode, group, max_clients, idle_timeout_s
                 (the local control socket of hydrarcctl, docs/security.md)
    operator_can: mode (ignore | plain | authenticated), key_file, key_credential, freshness_file,
                 auth_timeout_s, alarm_failures, alarm_window_s, alarm_clear_s (OPERATOR_CMD on CAN)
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

from hydrarc.busconfig import BusConfig
from hydrarc.config import ConfigError, from_mapping, load_yaml, resolve_config_file, spec
from hydrarc.daemon.control import CONTROLLER_NAMES, ControllerParams, law_set_conflict
from hydrarc.daemon.estimation import SpoolEstimatorParams, VelocityObserverParams
from hydrarc.daemon.cycle.jog import JogParams
from hydrarc.daemon.identification import EstimationSection, IarcParams
from hydrarc.daemon.plausibility import ChatteringParams, FrozenEncoderParams, FrozenPressureParams, OverloadParams
from hydrarc.daemon.service.rt import RealtimeConfig
from hydrarc.daemon.supervisor import SupervisorConfig
from hydrarc.daemon.trajectory import TRAJECTORY_NAMES, TrajectoryParams
from hydrarc.profiles.base import DaemonDevices

__all__ = [
    "DaemonConfig", "LoopConfig", "ControllerSection", "TrajectorySection", "SensorInputConfig",
    "TelemetryConfig", "ControlSocketConfig", "OperatorCanConfig", "load_daemon_config",
    "resolve_dbc_path", "Overrides", "TIMING_MODES", "OPERATOR_CAN_MODES",
]

TIMING_MODES = ("realtime", "lockstep")
OPERATOR_CAN_MODES = ("ignore", "plain", "authenticated")
ACTUATION_MODES = ("on-sync", "on-receipt")
LawName = Literal["arcd", "arcs", "drc", "baseline", "iarc"]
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
    iarc: IarcParams = IarcParams()  #: law iarc: how the estimator's theta enters the ARC law

    def __post_init__(self) -> None:
        conflict = law_set_conflict(self.law, self.params)
        if conflict is not None:
            raise ValueError(f"law: {self.law} and params.{conflict[0]} do not combine ({conflict[1]})")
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
    frozen_encoder: FrozenEncoderParams = FrozenEncoderParams()  #: hydrarc.daemon.plausibility
    frozen_pressure: FrozenPressureParams = FrozenPressureParams()  #: hydrarc.daemon.plausibility
    chattering: ChatteringParams = ChatteringParams()  #: hydrarc.daemon.plausibility
    overload: OverloadParams = OverloadParams()  #: hydrarc.daemon.plausibility


@dataclass(frozen=True)
class TelemetryConfig:
    """``telemetry:`` -- periods of the daemon's own frames [s]; null: the DBC's GenMsgCycleTime,
    0: not sent. Rounded to whole control periods."""

    tracking_period_s: float | None = spec(None, ge=0.0, doc="TELEM_TRACKING (DBC: 10 ms)")
    theta_period_s: float | None = spec(None, ge=0.0, doc="TELEM_THETA (DBC: 50 ms)")
    status_period_s: float | None = spec(None, ge=0.0, doc="TELEM_STATUS (DBC: 50 ms)")
    heartbeat_period_s: float | None = spec(None, ge=0.0, doc="HB_HYDRARCD (DBC: 100 ms)")
    estimates_period_s: float | None = spec(
        None, ge=0.0, doc="TELEM_ESTIMATES_A and _B, while the estimator runs (DBC: 100 ms)")


@dataclass(frozen=True)
class ControlSocketConfig:
    """``control:`` -- the local control socket (AF_UNIX, SOCK_SEQPACKET) of ``hydrarcctl``.

    ``socket_path``: ``auto`` = ``$RUNTIME_DIRECTORY/control.sock`` when systemd started the
    daemon with ``RuntimeDirectory=`` (config/hydrarcd.service: /run/hydrarc/control.sock), no
    socket otherwise; a path: always there; null: no socket. ``group``: the group (name or
    number) whose members may command the axis, and the socket file's group; root and the
    daemon's own user may always; null: only they. Peers are authenticated with SO_PEERCRED
    and SO_PEERGROUPS (docs/security.md).
    """

    socket_path: str | None = "auto"
    socket_mode: str = "0660"   #: octal permission bits of the socket file
    group: str | None = "hydrarc"
    max_clients: int = spec(8, ge=1, le=64, doc="connections served at once; more are refused")
    idle_timeout_s: float = spec(10.0, gt=0.0, doc="a connection that sends nothing this long is closed [s]")

    def __post_init__(self) -> None:
        try:
            mode = int(self.socket_mode, 8)
        except ValueError:
            raise ValueError(
                f"socket_mode: must be octal permission bits such as \"0660\", got {self.socket_mode!r}") from None
        if not 0 <= mode <= 0o777:
            raise ValueError(f"socket_mode: must be 0000..0777, got {self.socket_mode!r}")
        if self.socket_path is not None and not self.socket_path:
            raise ValueError("socket_path: must not be empty (null: no control socket)")
        if self.group is not None and not self.group:
            raise ValueError("group: must not be empty (null: only root and the daemon's user)")

    @property
    def mode_bits(self) -> int:
        return int(self.socket_mode, 8)


@dataclass(frozen=True)
class OperatorCanConfig:
    """``operator_can:`` -- what the daemon does with OPERATOR_CMD frames on the CAN bus.

    ``ignore`` (the rig, the default): counted, never acted upon -- any local process can send
    CAN frames, so commands come through the control socket. ``plain``: acted upon as received
    (demo, tests; no authentication at all). ``authenticated``: acted upon only with a valid
    OPERATOR_AUTH frame (truncated AES-128-CMAC and freshness value, AUTOSAR SecOC style,
    :mod:`hydrarc.dbc.secoc`); the key from ``key_file`` or the systemd credential
    ``key_credential`` (``LoadCredential=``), the last accepted freshness value kept in
    ``freshness_file`` across restarts.
    """

    mode: Literal["ignore", "plain", "authenticated"] = "ignore"
    key_file: str | None = None        #: 16 raw bytes or 32 hex digits; relative: to the config file
    key_credential: str | None = None  #: name under $CREDENTIALS_DIRECTORY
    freshness_file: str | None = None  #: last accepted freshness value; relative: to the config file
    auth_timeout_s: float = spec(0.05, gt=0.0, le=1.0, doc="OPERATOR_AUTH must follow its OPERATOR_CMD within [s]")
    alarm_failures: int = spec(5, ge=1, le=1000, doc="authentication failures that raise the alarm ...")
    alarm_window_s: float = spec(1.0, gt=0.0, doc="... within this time [s]")
    alarm_clear_s: float = spec(60.0, gt=0.0, doc="the alarm clears after this long without a failure [s]")

    def __post_init__(self) -> None:
        keys = [k for k in ("key_file", "key_credential") if getattr(self, k) is not None]
        if self.mode == "authenticated":
            if len(keys) != 1:
                raise ValueError("mode authenticated: set exactly one of key_file, key_credential")
            if self.freshness_file is None:
                raise ValueError("mode authenticated: freshness_file is required (the last accepted "
                                 "freshness value must survive a restart, or old frames replay)")
        else:
            for k in keys + (["freshness_file"] if self.freshness_file is not None else []):
                raise ValueError(f"{k}: only with mode authenticated (mode is {self.mode})")
        if self.key_credential is not None and ("/" in self.key_credential or self.key_credential in ("", ".", "..")):
            raise ValueError(f"key_credential: a credential name, not a path, got {self.key_credential!r}")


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
    jog: JogParams = JogParams()
    telemetry: TelemetryConfig = TelemetryConfig()
    realtime: RealtimeConfig = RealtimeConfig()
    #: which profile's devices are on the bus (hydrarc.profiles), and the profiles' sections
    devices: DaemonDevices = DaemonDevices()
    control: ControlSocketConfig = ControlSocketConfig()
    operator_can: OperatorCanConfig = OperatorCanConfig()
    estimation: EstimationSection = EstimationSection()  #: the estimator and condition monitor
    log_level: Literal["debug", "info", "warning", "error"] = "info"

    def __post_init__(self) -> None:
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
        est = self.estimation.estimator
        for name, p in (("estimation.estimator.period_s", est.period_s),
                        ("estimation.estimator.spool.period_s", est.spool.period_s)):
            if p != 1e-3 and not math.isclose(p, period, rel_tol=1e-9):
                raise ValueError(f"{name}: must equal loop.period_s ({p:g} != {period:g})")
        if est.period_s != period or est.spool.period_s != period:
            est = dataclasses.replace(est, period_s=period, spool=dataclasses.replace(est.spool, period_s=period))
            object.__setattr__(self, "estimation", dataclasses.replace(self.estimation, estimator=est))


@dataclass(frozen=True)
class Overrides:
    """Command-line values that replace config values (None = keep the file's)."""

    interface: str | None = None
    channel: str | None = None
    controller: str | None = None
    trajectory: str | None = None
    timing: str | None = None
    duration_s: float | None = None
    control_socket: str | None = None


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
    if o.control_socket is not None and not o.control_socket:
        raise ConfigError("--control-socket: must not be empty")
    try:
        for value, keys in ((o.interface, ("bus", "interface")), (o.channel, ("bus", "channel")),
                            (o.controller, ("controller", "law")), (o.trajectory, ("trajectory", "name")),
                            (o.timing, ("loop", "timing")), (o.duration_s, ("loop", "duration_s")),
                            (o.control_socket, ("control", "socket_path"))):
            if value is not None:
                _set(data, keys, value)
        cfg = from_mapping(DaemonConfig, data)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}" if path is not None else str(exc)) from None
    where = "--interface" if o.interface is not None else (f"{path}: bus.interface" if path is not None
                                                           else "bus.interface")
    _check_interface(cfg.bus.interface, where)
    cfg = estimator_plant_from_controller(cfg, data)
    resolve_dbc_path(cfg, path)
    return _resolve_eds_paths(cfg, path)


#: ``estimation.estimator.plant`` fields that are the same physical quantity as a
#: ``controller.params.plant`` field: (estimator's, law's)
_SHARED_PLANT_FIELDS = (("ram_area_m2", "ram_area_m2"), ("cd_w_over_sqrt_rho", "cd_w_over_sqrt_rho"),
                        ("coulomb_vc_mps", "coulomb_vc_mps"))


def _given(data: Any, *keys: str) -> dict:
    """The mapping at ``keys`` in the raw YAML data ({} where absent or not a mapping)."""
    for k in keys:
        data = data.get(k) if isinstance(data, dict) else None
    return data if isinstance(data, dict) else {}


def estimator_plant_from_controller(cfg: DaemonConfig, data: Any) -> DaemonConfig:
    """``estimation.estimator.plant`` defaults from ``controller.params.plant``: a value the
    YAML ``data`` writes for the law's plant -- the ram area, the valve's ``Cd w/sqrt(rho)``, the
    Coulomb shape ``vc``, ``total_volume_m3`` (both chambers' mid-stroke volumes, half each) --
    is the estimator's too, unless the estimator's own section writes that quantity (e.g. a flow
    gain calibrated at commissioning; for the volumes either of ``volume_1_mid_m3`` /
    ``volume_2_mid_m3``; and not from the paper's constant-stiffness ``total_volume_m3: 0``).
    The two default to the same rig (the emulator's), so a rig is described once."""
    law_given = _given(data, "controller", "params", "plant")
    mine_given = _given(data, "estimation", "estimator", "plant")
    law = cfg.controller.params.plant
    changes: dict[str, Any] = {mine: getattr(law, theirs) for mine, theirs in _SHARED_PLANT_FIELDS
                                 if theirs in law_given and mine not in mine_given}
    if ("total_volume_m3" in law_given and law.total_volume_m3 > 0.0
            and "volume_1_mid_m3" not in mine_given and "volume_2_mid_m3" not in mine_given):
        changes.update(volume_1_mid_m3=0.5 * law.total_volume_m3, volume_2_mid_m3=0.5 * law.total_volume_m3)
    if not changes:
        return cfg
    known = cfg.estimation.estimator.plant
    try:
        est = dataclasses.replace(cfg.estimation.estimator, plant=dataclasses.replace(known, **changes))
    except ValueError as exc:  # pragma: no cover - the law's own checks admit every value the estimator does
        raise ConfigError(f"estimation.estimator.plant (from controller.params.plant): {exc}") from None
    return dataclasses.replace(cfg, estimation=dataclasses.replace(cfg.estimation, estimator=est))


def _resolve_eds_paths(cfg: DaemonConfig, config_path: str | Path | None) -> DaemonConfig:
    """Every ``devices.<profile>`` section written, with its file names resolved by its profile
    against the config file's folder (a file that does not exist: :class:`ConfigError` naming the key)."""
    from hydrarc.profiles import get

    devices = cfg.devices
    for name, section in devices.sections.items():
        try:
            resolved = get(name).resolve_daemon_section(section, config_path)
        except ConfigError as exc:
            raise ConfigError(f"{config_path}: {exc}" if config_path is not None else str(exc)) from None
        if resolved is not section:
            devices = devices.with_section(name, resolved)
    return cfg if devices is cfg.devices else dataclasses.replace(cfg, devices=devices)


def _check_interface(interface: str, where: str) -> None:
    """An interface python-can does not know is a config error (exit 2), not a bus failure."""
    import can

    if interface not in can.VALID_INTERFACES:
        known = ", ".join(sorted(can.VALID_INTERFACES))
        raise ConfigError(f"{where}: unknown python-can interface {interface!r} (known: {known})")


def resolve_dbc_path(cfg: DaemonConfig, config_path: str | Path | None) -> Path | None:
    """The DBC file to load (None: the packaged one of ``devices.profile``); :class:`ConfigError`
    naming the config file and ``dbc`` if the file does not exist."""
    try:
        return resolve_config_file(cfg.dbc, config_path, "dbc")
    except ConfigError as exc:
        raise ConfigError(f"{config_path}: {exc}" if config_path is not None else str(exc)) from None
