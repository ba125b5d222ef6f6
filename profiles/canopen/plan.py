"""The start-up plan of the CANopen devices: every SDO write, in order (pure; docs/canopen.md).

:func:`startup_plan` turns :class:`~.config.CanopenDevicesConfig` into the ordered SDO writes that
the daemon's start-up (:mod:`.startup`) performs, each read back:

* the synchronous counter overflow value 0x1019 of every device, first: the daemon's SYNC carries
  the counter 1..``sync_counter_overflow``, and a CiA 301 device takes a SYNC of one data byte
  only when its 0x1019 says so (else EMCY 0x8240, unexpected SYNC data length);
* every PDO per the CiA 301 procedure: COB-ID invalid (bit 31), transmission type, (a TPDO sent
  every n-th SYNC, n > 1: the SYNC start value 0x18xx:06 = n, so that it answers the SYNCs whose
  counter is a multiple of n whenever the device was started), mapping count 0, the mapping
  entries, the mapping count, COB-ID valid;
* the synchronous window length 0x1007 of every device (``sync_window_us``: a synchronous PDO
  not sent within it after its SYNC is not sent at all, so none answers the next SYNC; 0: not
  written, for a device without the object);
* the producer heartbeat time 0x1017 of every device;
* the valve's heartbeat consumer 0x1016:01 watching the daemon's heartbeat (its own fault
  reaction when the daemon dies), device mode 0x6042 (setpoint via bus) and control mode 0x6043
  (spool position, closed loop).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .config import CanopenDevicesConfig

__all__ = ["PdoSpec", "SdoWrite", "device_pdos", "startup_plan", "COB_ID_INVALID"]

COB_ID_INVALID = 1 << 31  #: PDO COB-ID bit 31: the PDO does not exist (CiA 301)


@dataclass(frozen=True)
class PdoSpec:
    """One PDO of a device: its DBC message, COB-ID, transmission type and mapping entries.

    ``comm_index`` is 0x1400 (RPDO1) or 0x1800 (TPDO1); the mapping is at ``comm_index + 0x200``.
    Each mapping entry is ``(index, subindex, bit length)``. ``sync_start``: a TPDO's SYNC start
    value (0x18xx:06), 0 not written.
    """

    device: str
    message: str
    comm_index: int
    cob_id: int
    transmission_type: int
    mapping: tuple[tuple[int, int, int], ...]
    sync_start: int = 0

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
                ((0x6041, 0, 16), (0x6301, 1, 16)),
                cfg.valve_status_every_n_sync if cfg.valve_status_every_n_sync > 1 else 0),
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
           SdoWrite(d, node_id, c, 2, pdo.transmission_type, f"{kind} transmission type")]
    if pdo.sync_start:
        out.append(SdoWrite(d, node_id, c, 6, pdo.sync_start, f"{kind} SYNC start value"))
    out.append(SdoWrite(d, node_id, m, 0, 0, f"{kind} mapping count, 0"))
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
        out.append(SdoWrite(device, node_id, 0x1019, 0, cfg.sync_counter_overflow,
                            f"synchronous counter overflow value, {cfg.sync_counter_overflow}"))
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
        if cfg.sync_window_us:  # 0: left alone (0x1007 is optional in CiA 301)
            out.append(SdoWrite(device, node_id, 0x1007, 0, cfg.sync_window_us, "synchronous window length"))
        out.append(SdoWrite(device, node_id, 0x1017, 0, cfg.heartbeat_producer_ms, "producer heartbeat time"))
    return tuple(out)
