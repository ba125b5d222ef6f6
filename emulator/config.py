"""Configuration of the emulator process (``config/emulator.yaml``), frozen dataclasses.

Top-level keys: ``bus``, ``dbc``, ``plant_model``, ``plant``, ``initial_position_m``,
``sensors``, ``valve_driver``, ``timing``, ``heartbeat_period_s``, ``scenario``, ``devices``.
Every key is optional (the defaults are the paper's axis on ``socketcan``/``vcan0``, the native
profile's devices); unknown keys are rejected with their path. See ``docs/emulator.md``;
``devices.profile`` names a device profile (:mod:`hydrarc.profiles`; ``canopen``:
``config/emulator-canopen.yaml``, ``docs/canopen.md``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, cast

from hydrarc.busconfig import BusConfig
from hydrarc.config import ConfigError, from_mapping, load_yaml, resolve_config_file, spec
from hydrarc.profiles.base import EmulatorDevices

from .plant.params import PlantParams
from .scenario import ScenarioConfig
from .sensors import SensorsConfig

__all__ = ["ValveDriverConfig", "TimingConfig", "EmulatorConfig", "load_emulator_config", "resolve_dbc_path"]


@dataclass(frozen=True)
class ValveDriverConfig:
    """``valve_driver:`` section of ``config/emulator.yaml``: the emulated valve driver of the native
    profile (:mod:`hydrarc.profiles.native.valve_driver`); ``apply_mode`` is the valve's in both."""

    # doc=: help texts that nothing reads or shows (the config reference is this source), hence
    # "no mutate" on their own lines; the defaults and bounds beside them are tested.
    # 12 ms: the daemon's loop watchdog (10 ms) plus the longest interval between two commands
    # (each leaves after its SYNC, the samples and the compute: up to ~2 periods apart), so that a
    # daemon stall shorter than the watchdog never fails the valve safe, and every one that does
    # is a WATCHDOG SAFE too (issue 19, docs/daemon.md "Host stalls")
    command_timeout_s: float = spec(
        0.012, gt=0.0,
        doc="FAILSAFE when no valid VALVE_CMD for this long [s] (the daemon's watchdog_s 10 ms "  # pragma: no mutate
            "+ the longest command interval, 2 periods)",  # pragma: no mutate
    )
    max_counter_jump: int = spec(
        2, ge=1, le=14,
        doc="largest accepted alive-counter step (2: one lost frame tolerated)",  # pragma: no mutate
    )
    failsafe_spool_offset_m: float = spec(
        0.0, ge=-1e-3, le=1e-3,
        doc="spool position held in FAILSAFE/FAULT (0: null) [m]",  # pragma: no mutate
    )
    #: ``on-sync``: a command takes effect at the next SYNC; ``on-receipt``: when it arrives
    apply_mode: Literal["on-sync", "on-receipt"] = "on-sync"


@dataclass(frozen=True)
class TimingConfig:
    """``timing:`` section."""

    mode: Literal["realtime", "lockstep"] = "realtime"
    period_s: float = spec(0.001, gt=0.0, le=0.1, doc="control period: plant advance per SYNC in lockstep [s]")
    lockstep_wall_timeout_s: float = spec(0.25, gt=0.0,
                                          doc="lockstep: wall-clock time without SYNC/VALVE_CMD after which "
                                              "the valve driver goes fail-safe [s]")
    realtime_max_step_s: float = spec(0.001, gt=0.0, le=0.01,
                                      doc="realtime: the plant is advanced in chunks of at most this [s]")
    command_delay_s: float = spec(0.0, ge=0.0,
                                  doc="lockstep, valve_driver.apply_mode on-receipt: a VALVE_CMD takes effect "
                                      "this long after its cycle's SYNC, 0 <= d < period_s (a rig's bus frames "
                                      "+ compute) [s]")

    def __post_init__(self) -> None:
        if not self.command_delay_s < self.period_s:
            raise ValueError(f"command_delay_s: must be < period_s "
                             f"({self.command_delay_s:g} >= {self.period_s:g})")


@dataclass(frozen=True)
class EmulatorConfig:
    """The whole ``config/emulator.yaml``."""

    bus: BusConfig = BusConfig()
    dbc: str | None = None  #: DBC path (relative: to the config file's folder); null: the packaged one
    plant_model: Literal["two-chamber", "paper"] = "two-chamber"
    plant: PlantParams = PlantParams()
    initial_position_m: float = 0.0
    sensors: SensorsConfig = SensorsConfig()
    valve_driver: ValveDriverConfig = ValveDriverConfig()
    timing: TimingConfig = TimingConfig()
    heartbeat_period_s: float = spec(0.1, gt=0.0, doc="period of HB_ENCODER/HB_PRESSURE_NODE/HB_VALVE_DRIVER [s]")
    scenario: ScenarioConfig = ScenarioConfig()
    #: which profile's devices the emulator plays (hydrarc.profiles), and the profiles' sections
    devices: EmulatorDevices = EmulatorDevices()

    def __post_init__(self) -> None:
        from hydrarc.profiles import get

        devices = self.devices
        profile = get(devices.profile)
        if profile.emulator_section is not None:
            profile.check_emulator_section(getattr(devices, devices.profile))
        if self.timing.command_delay_s and self.valve_driver.apply_mode == "on-sync":
            raise ValueError(f"timing.command_delay_s: must be 0 with valve_driver.apply_mode on-sync (a command "
                             f"takes effect at the next SYNC), got {self.timing.command_delay_s:g}")
        p = self.plant
        if not p.position_min_m <= self.initial_position_m <= p.position_max_m:
            raise ValueError(f"initial_position_m: {self.initial_position_m} is outside the stroke "
                             f"[{p.position_min_m}, {p.position_max_m}]")


def resolve_dbc_path(cfg: EmulatorConfig, config_path: str | Path | None) -> Path | None:
    """The DBC file to load (None: the packaged one of ``devices.profile``); raises
    :class:`ConfigError` naming ``dbc`` if the file does not exist."""
    return resolve_config_file(cfg.dbc, config_path, "dbc")


def load_emulator_config(path: str | Path, *, interface: str | None = None, channel: str | None = None,
                         timing: str | None = None) -> EmulatorConfig:
    """Load ``path`` and apply the command-line overrides; :class:`ConfigError` on any problem
    (the message is one line: ``<file>: <key.path>: <problem>``)."""
    data = load_yaml(path)
    try:
        cfg = from_mapping(EmulatorConfig, data)
        if interface is not None or channel is not None:
            changes: dict[str, Any] = {k: v for k, v in (("interface", interface), ("channel", channel))
                                       if v is not None}
            bus = dataclasses.replace(cfg.bus, **changes)
            cfg = dataclasses.replace(cfg, bus=bus)
        if timing is not None:
            if timing not in ("realtime", "lockstep"):
                raise ConfigError(f"--timing: must be 'realtime' or 'lockstep', got {timing!r}")
            mode = cast(Literal["realtime", "lockstep"], timing)  # checked just above
            cfg = dataclasses.replace(cfg, timing=dataclasses.replace(cfg.timing, mode=mode))
        resolve_dbc_path(cfg, path)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    return cfg
