"""The CANopen profile's config sections: ``devices.canopen`` of the daemon and of the emulator (pure).

Three devices as in ``canopen-rig.dbc``: a servovalve per CiA 408, a linear encoder per CiA 406
and a three-channel pressure transducer per CiA 404, each described by an EDS file in ``eds/``.
:class:`CanopenDevicesConfig` (the daemon's) holds what a rig may change (node IDs, heartbeat
times, the valve's modes; the start-up writes them, :mod:`.plan`); :class:`CanopenNodeIds` (the
emulator's) only the node IDs -- everything else the emulated devices learn from what the
start-up writes into their object dictionaries.

:func:`check_against_contract` refuses a configuration whose COB-IDs differ from the DBC's
frame IDs (the 1 kHz path decodes by the DBC), with one line (:func:`.eds.check_eds`: one whose
EDS files lack an object the start-up writes).
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from hydrarc.config import ConfigError, spec

__all__ = ["EDS_DIR", "DEVICE_EDS", "DEVICES", "CanopenDevicesConfig", "CanopenNodeIds", "check_against_contract"]

EDS_DIR: Path = Path(str(resources.files("hydrarc.profiles.canopen").joinpath("eds")))
#: device name -> its EDS file
DEVICE_EDS: dict[str, Path] = {
    "valve": EDS_DIR / "valve-cia408.eds",
    "encoder": EDS_DIR / "encoder-cia406.eds",
    "pressure": EDS_DIR / "pressure-cia404.eds",
}
DEVICES = ("valve", "encoder", "pressure")


@dataclass(frozen=True)
class CanopenDevicesConfig:
    """Node IDs, heartbeat times and the valve's modes of the CANopen rig (``devices:`` section)."""

    daemon_node_id: int = spec(1, ge=1, le=127, doc="the daemon's node ID: its heartbeat is 0x700 + id")
    valve_node_id: int = spec(16, ge=1, le=127, doc="CiA 408 servovalve")
    encoder_node_id: int = spec(32, ge=1, le=127, doc="CiA 406 linear encoder")
    pressure_node_id: int = spec(48, ge=1, le=127, doc="CiA 404 pressure transducer")
    heartbeat_producer_ms: int = spec(100, ge=1, le=65535, doc="heartbeat time 0x1017 written to every device [ms]")
    valve_heartbeat_consumer_ms: int = spec(
        250, ge=1, le=65535, doc="valve 0x1016:01: time without the daemon's heartbeat before its fault reaction [ms]")
    valve_status_every_n_sync: int = spec(5, ge=1, le=240, doc="valve TPDO1 transmission type (every n-th SYNC)")
    valve_device_mode: int = spec(1, ge=-128, le=127, doc="0x6042: 1 = setpoint input via bus")
    valve_control_mode: int = spec(2, ge=-128, le=127, doc="0x6043: 2 = spool position control, closed loop")
    sync_counter_overflow: int = spec(240, ge=2, le=240, doc="the daemon's SYNC counter runs 1 .. this value")
    sync_window_us: int = spec(
        800, ge=0, le=1_000_000,
        doc="synchronous window length 0x1007 written to every device [us]: a device sends no synchronous PDO "
            "later than this after SYNC (CiA 301); < the SYNC period; 0: not written (a device without 0x1007)")
    # CiA 404 clamps a process value outside its measuring range at the range's end; the TPDO has
    # no room for the AI status (0x6150), so a reading at the end is what the daemon can count
    pressure_range_min_pa: float = spec(0.0, ge=-1.0e8, le=1.0e8,
                                        doc="the transducer's measuring range, lower end (its data sheet) [Pa]: "
                                            "a reading there is counted over-range")
    pressure_range_max_pa: float = spec(16.0e6, ge=-1.0e8, le=1.0e8,
                                        doc="the measuring range's upper end (full scale) [Pa]")
    sdo_timeout_s: float = spec(0.5, gt=0.0, le=10.0, doc="SDO response timeout at start-up [s]")
    operational_timeout_s: float = spec(
        1.0, gt=0.0, le=60.0,
        doc="after NMT start, each device's heartbeat must say OPERATIONAL within this (and at least "
            "three heartbeat periods) [s]")
    valve_rated_stroke_m: float = spec(
        3.24e-3, gt=0.0, le=0.05,
        doc="spool stroke at 100 % setpoint (0x6311 = 16384) [m]; the emulated valve's: Kv 0.0324 m/A x 0.1 A")
    #: the device's EDS file (the vendor's, to bind a real device; relative: to the config file);
    #: null: the packaged one of the emulated device (profiles/canopen/eds/)
    valve_eds: str | None = None
    encoder_eds: str | None = None
    pressure_eds: str | None = None

    def __post_init__(self) -> None:
        ids = {"daemon_node_id": self.daemon_node_id, "valve_node_id": self.valve_node_id,
               "encoder_node_id": self.encoder_node_id, "pressure_node_id": self.pressure_node_id}
        if len(set(ids.values())) != len(ids):
            raise ConfigError(f"devices: node IDs must differ, got {ids}")
        if not self.pressure_range_min_pa < self.pressure_range_max_pa:
            raise ConfigError("devices.pressure_range_min_pa: must be below pressure_range_max_pa "
                              f"({self.pressure_range_min_pa:g} >= {self.pressure_range_max_pa:g})")
        if self.sync_counter_overflow % self.valve_status_every_n_sync:
            # the daemon expects the valve's TPDO where counter % n == 0; across the counter's wrap
            # (overflow -> 1) that rule only holds when n divides the overflow value
            raise ConfigError(f"devices.valve_status_every_n_sync: must divide sync_counter_overflow "
                              f"({self.sync_counter_overflow} is not a multiple of {self.valve_status_every_n_sync})")
        if self.valve_heartbeat_consumer_ms <= self.heartbeat_producer_ms:
            raise ConfigError("devices.valve_heartbeat_consumer_ms: must exceed heartbeat_producer_ms "
                              f"({self.valve_heartbeat_consumer_ms} <= {self.heartbeat_producer_ms})")

    def eds_path(self, device: str) -> Path:
        """The EDS file of ``device`` (valve, encoder, pressure): the configured one or the packaged."""
        configured = {"valve": self.valve_eds, "encoder": self.encoder_eds, "pressure": self.pressure_eds}[device]
        return Path(configured) if configured is not None else DEVICE_EDS[device]

    def node_id(self, device: str) -> int:
        """Node ID of ``device`` (valve, encoder, pressure)."""
        return {"valve": self.valve_node_id, "encoder": self.encoder_node_id,
                "pressure": self.pressure_node_id}[device]


@dataclass(frozen=True)
class CanopenNodeIds:
    """``devices.canopen:`` of the emulator -- the node IDs of the emulated CANopen devices (and the
    daemon's, whose heartbeat the valve may be told to watch). Everything else -- PDO mapping,
    transmission types, heartbeat times, the valve's modes -- the daemon writes by SDO at start-up."""

    daemon_node_id: int = spec(1, ge=1, le=127, doc="the daemon's node ID (its heartbeat 0x700 + id)")
    valve_node_id: int = spec(16, ge=1, le=127, doc="CiA 408 servovalve")
    encoder_node_id: int = spec(32, ge=1, le=127, doc="CiA 406 linear encoder")
    pressure_node_id: int = spec(48, ge=1, le=127, doc="CiA 404 pressure transducer")

    def devices_config(self) -> CanopenDevicesConfig:
        """As :class:`CanopenDevicesConfig` (node IDs set, the rest unused by the emulator);
        raises :class:`ConfigError` when two IDs are equal."""
        return CanopenDevicesConfig(daemon_node_id=self.daemon_node_id, valve_node_id=self.valve_node_id,
                                    encoder_node_id=self.encoder_node_id, pressure_node_id=self.pressure_node_id)


def check_against_contract(cfg: CanopenDevicesConfig, contract) -> None:
    """ConfigError (one line) unless every PDO, EMCY and heartbeat COB-ID is in the DBC, with the PDO's DLC."""
    from .plan import device_pdos

    by_name = {c.name: c for c in contract.messages}
    expected: dict[str, tuple[int, int | None]] = {p.message: (p.cob_id, p.dlc) for p in device_pdos(cfg)}
    for device, name in (("valve", "VALVE"), ("encoder", "ENCODER"), ("pressure", "PRESSURE")):
        expected[f"EMCY_{name}"] = (0x80 + cfg.node_id(device), None)
        expected[f"HB_{name}"] = (0x700 + cfg.node_id(device), None)
    expected["HB_HYDRARCD"] = (0x700 + cfg.daemon_node_id, None)
    where = getattr(contract, "path", "DBC")
    for name, (cob_id, dlc) in expected.items():
        codec = by_name.get(name)
        if codec is None:
            raise ConfigError(f"{where}: no message {name} for the configured devices")
        if codec.frame_id != cob_id:
            raise ConfigError(f"devices: {name} has COB-ID 0x{cob_id:03X} with the configured node IDs, "
                              f"but 0x{codec.frame_id:03X} in {where}")
        if dlc is not None and codec.dlc != dlc:
            raise ConfigError(f"devices: {name} maps {dlc} bytes, but its DLC in {where} is {codec.dlc}")
