"""The CANopen rig's devices: their configuration and the start-up plan (pure; docs/canopen.md).

Three devices as in ``dbc/canopen-rig.dbc``: a servovalve per CiA 408, a linear encoder per
CiA 406 and a three-channel pressure transducer per CiA 404, each described by an EDS file in
``dbc/eds/``. :class:`CanopenDevicesConfig` holds what a rig may change (node IDs, heartbeat
times, the valve's modes); :func:`startup_plan` turns it into the ordered SDO writes that the
daemon's start-up (:mod:`hydrarc.daemon.canopen_startup`) performs, each read back:

* every PDO per the CiA 301 procedure: COB-ID invalid (bit 31), transmission type, mapping count
  0, the mapping entries, the mapping count, COB-ID valid;
* the producer heartbeat time 0x1017 of every device;
* the valve's heartbeat consumer 0x1016:01 watching the daemon's heartbeat (its own fault
  reaction when the daemon dies), device mode 0x6042 (setpoint via bus) and control mode 0x6043
  (spool position, closed loop).

:func:`check_against_contract` refuses a configuration whose COB-IDs differ from the DBC's
frame IDs (the 1 kHz path decodes by the DBC), with one line.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from hydrarc.config import ConfigError, spec

__all__ = [
    "EDS_DIR", "DEVICE_EDS", "CanopenDevicesConfig", "PdoSpec", "SdoWrite", "device_pdos",
    "startup_plan", "check_against_contract", "COB_ID_INVALID", "SpoolScaling", "check_eds", "DEVICES",
]

EDS_DIR: Path = Path(str(resources.files("hydrarc.dbc").joinpath("eds")))
#: device name -> its EDS file
DEVICE_EDS: dict[str, Path] = {
    "valve": EDS_DIR / "valve-cia408.eds",
    "encoder": EDS_DIR / "encoder-cia406.eds",
    "pressure": EDS_DIR / "pressure-cia404.eds",
}
COB_ID_INVALID = 1 << 31  #: PDO COB-ID bit 31: the PDO does not exist (CiA 301)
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
    sdo_timeout_s: float = spec(0.5, gt=0.0, le=10.0, doc="SDO response timeout at start-up [s]")
    operational_timeout_s: float = spec(
        1.0, gt=0.0, le=60.0,
        doc="after NMT start, each device's heartbeat must say OPERATIONAL within this (and at least "
            "three heartbeat periods) [s]")
    valve_rated_stroke_m: float = spec(
        3.24e-3, gt=0.0, le=0.05,
        doc="spool stroke at 100 % setpoint (0x6311 = 16384) [m]; the emulated valve's: Kv 0.0324 m/A x 0.1 A")
    #: the device's EDS file (the vendor's, to bind a real device; relative: to the config file);
    #: null: the packaged one of the emulated device (dbc/eds/)
    valve_eds: str | None = None
    encoder_eds: str | None = None
    pressure_eds: str | None = None

    def __post_init__(self) -> None:
        ids = {"daemon_node_id": self.daemon_node_id, "valve_node_id": self.valve_node_id,
               "encoder_node_id": self.encoder_node_id, "pressure_node_id": self.pressure_node_id}
        if len(set(ids.values())) != len(ids):
            raise ConfigError(f"devices: node IDs must differ, got {ids}")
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
class PdoSpec:
    """One PDO of a device: its DBC message, COB-ID, transmission type and mapping entries.

    ``comm_index`` is 0x1400 (RPDO1) or 0x1800 (TPDO1); the mapping is at ``comm_index + 0x200``.
    Each mapping entry is ``(index, subindex, bit length)``.
    """

    device: str
    message: str
    comm_index: int
    cob_id: int
    transmission_type: int
    mapping: tuple[tuple[int, int, int], ...]

    @property
    def mapping_index(self) -> int:
        return self.comm_index + 0x200

    @property
    def dlc(self) -> int:
        return sum(bits for _, _, bits in self.mapping) // 8


def device_pdos(cfg: CanopenDevicesConfig) -> tuple[PdoSpec, ...]:
    """The four PDOs of the rig (as in ``dbc/canopen-rig.dbc`` with the default node IDs)."""
    v, e, p = cfg.valve_node_id, cfg.encoder_node_id, cfg.pressure_node_id
    return (
        PdoSpec("valve", "VALVE_RPDO1", 0x1400, 0x200 + v, 1, ((0x6040, 0, 16), (0x6300, 1, 16))),
        PdoSpec("valve", "VALVE_TPDO1", 0x1800, 0x180 + v, cfg.valve_status_every_n_sync,
                ((0x6041, 0, 16), (0x6301, 1, 16))),
        PdoSpec("encoder", "ENCODER_TPDO1", 0x1800, 0x180 + e, 1, ((0x6004, 0, 32), (0x6030, 1, 16))),
        PdoSpec("pressure", "PRESSURE_TPDO1", 0x1800, 0x180 + p, 1,
                ((0x7130, 1, 16), (0x7130, 2, 16), (0x7130, 3, 16))),
    )


@dataclass(frozen=True)
class SdoWrite:
    """One SDO download of the start-up, read back after writing."""

    device: str
    node_id: int
    index: int
    subindex: int
    value: int
    what: str

    def where(self) -> str:
        """``0x1800:01 (TPDO1 COB-ID, invalid)``"""
        return f"0x{self.index:04X}:{self.subindex:02X} ({self.what})"


def _pdo_writes(pdo: PdoSpec, node_id: int) -> list[SdoWrite]:
    kind = "RPDO1" if pdo.comm_index == 0x1400 else "TPDO1"
    d, c, m = pdo.device, pdo.comm_index, pdo.mapping_index
    out = [SdoWrite(d, node_id, c, 1, pdo.cob_id | COB_ID_INVALID, f"{kind} COB-ID, invalid"),
           SdoWrite(d, node_id, c, 2, pdo.transmission_type, f"{kind} transmission type"),
           SdoWrite(d, node_id, m, 0, 0, f"{kind} mapping count, 0")]
    for i, (index, sub, bits) in enumerate(pdo.mapping, start=1):
        out.append(SdoWrite(d, node_id, m, i, (index << 16) | (sub << 8) | bits,
                            f"{kind} mapping {i}: 0x{index:04X}:{sub:02X}, {bits} bit"))
    out.append(SdoWrite(d, node_id, m, 0, len(pdo.mapping), f"{kind} mapping count"))
    out.append(SdoWrite(d, node_id, c, 1, pdo.cob_id, f"{kind} COB-ID, valid"))
    return out


def startup_plan(cfg: CanopenDevicesConfig) -> tuple[SdoWrite, ...]:
    """Every SDO write of the start-up, in order (device by device: valve, encoder, pressure)."""
    out: list[SdoWrite] = []
    pdos = device_pdos(cfg)
    for device in ("valve", "encoder", "pressure"):
        node_id = cfg.node_id(device)
        for pdo in pdos:
            if pdo.device == device:
                out += _pdo_writes(pdo, node_id)
        if device == "valve":
            out.append(SdoWrite(device, node_id, 0x1016, 1,
                                (cfg.daemon_node_id << 16) | cfg.valve_heartbeat_consumer_ms,
                                f"consumer heartbeat time: node {cfg.daemon_node_id}, "
                                f"{cfg.valve_heartbeat_consumer_ms} ms"))
            out.append(SdoWrite(device, node_id, 0x6042, 0, cfg.valve_device_mode, "device mode"))
            out.append(SdoWrite(device, node_id, 0x6043, 0, cfg.valve_control_mode, "control mode"))
        out.append(SdoWrite(device, node_id, 0x1017, 0, cfg.heartbeat_producer_ms, "producer heartbeat time"))
    return tuple(out)


def check_against_contract(cfg: CanopenDevicesConfig, contract) -> None:
    """ConfigError (one line) unless every PDO, EMCY and heartbeat COB-ID is in the DBC, with the PDO's DLC."""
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


@dataclass(frozen=True)
class SpoolScaling:
    """CiA 408 spool setpoint / actual value [%, 16384 = 100 %] <-> spool position and current.

    ``rated_stroke_m`` is the spool position at 100 % (the device's 0x6311 reference value);
    ``valve_gain_m_per_a`` is the valve model's Kv (xv = Kv u): the daemon's model gain when it
    maps the law's current to a setpoint, the plant's when the emulated valve maps a setpoint
    back to the current that drives the (unchanged) plant model.
    """

    rated_stroke_m: float
    valve_gain_m_per_a: float

    def __post_init__(self) -> None:
        if not (self.rated_stroke_m > 0.0 and self.valve_gain_m_per_a > 0.0):
            raise ValueError(f"rated stroke and valve gain must be > 0, got {self.rated_stroke_m}, "
                             f"{self.valve_gain_m_per_a}")

    def percent_from_spool_m(self, spool_m: float) -> float:
        return 100.0 * spool_m / self.rated_stroke_m

    def spool_m_from_percent(self, percent: float) -> float:
        return percent * 0.01 * self.rated_stroke_m

    def percent_from_current_a(self, current_a: float) -> float:
        """The setpoint that asks for the spool position the current ``current_a`` would give."""
        return self.percent_from_spool_m(self.valve_gain_m_per_a * current_a)

    def current_a_from_percent(self, percent: float) -> float:
        """The current that gives the spool position of setpoint ``percent``."""
        return self.spool_m_from_percent(percent) / self.valve_gain_m_per_a


def check_eds(cfg: CanopenDevicesConfig) -> None:
    """ConfigError (one line) unless each device's EDS parses and holds every object the
    start-up writes (:func:`startup_plan`) and every object its PDOs map, with the mapped length:
    a vendor's EDS that lacks one is refused before the bus is touched."""
    import canopen

    plan = startup_plan(cfg)
    pdos = device_pdos(cfg)
    for device in DEVICES:
        path = cfg.eds_path(device)
        key = f"devices.canopen.{device}_eds"
        try:
            od = canopen.import_od(str(path), cfg.node_id(device))
        except Exception as exc:  # the parser raises anything from KeyError to ValueError on a bad file
            raise ConfigError(f"{key}: {path}: not a readable EDS ({type(exc).__name__}: "
                              f"{str(exc).splitlines()[0] if str(exc) else 'no detail'})") from None
        needed: list[tuple[int, int, int | None, str]] = [
            (w.index, w.subindex, None, w.what) for w in plan if w.device == device]
        needed += [(index, sub, bits, f"mapped into {pdo.message}") for pdo in pdos if pdo.device == device
                   for index, sub, bits in pdo.mapping]
        for index, sub, bits, what in needed:
            try:
                obj = od[index]
                var = obj if isinstance(obj, canopen.objectdictionary.ODVariable) else obj[sub]
            except (KeyError, TypeError):
                raise ConfigError(f"{key}: {path}: has no object 0x{index:04X}:{sub:02X} ({what})") from None
            if bits is not None and len(var) != bits:
                raise ConfigError(f"{key}: {path}: object 0x{index:04X}:{sub:02X} is {len(var)} bit, "
                                  f"the PDO maps {bits} bit ({what})")
