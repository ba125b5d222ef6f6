"""The emulated CANopen rig on a bus: the three slaves' start-up side, then the PDOs (thin shell).

:class:`CanopenEmulatorNode` joins two pure/owned parts on one CAN channel:

* start-up: the three :class:`hydrarc.emulator.canopen_slaves.EmulatedSlave` (``canopen``
  LocalNodes from the EDS files: SDO server, NMT slave, boot-up, heartbeat) on a
  ``canopen.Network``; the daemon configures them by SDO and starts them by NMT;
* process data: :class:`hydrarc.emulator.canopen_rig.CanopenRig`, built at the first SYNC after
  all three are OPERATIONAL **from what the start-up wrote into their object dictionaries** --
  the valve's heartbeat consumer time 0x1016:01 (node and time), its TPDO1 transmission type
  0x1800:02 and the producer heartbeat time 0x1017 -- so that the emulated devices behave as
  configured, not as assumed. From then on the slaves' own heartbeat timers (wall clock) are
  stopped: the rig sends the heartbeats on emulator time, one period of plant time per SYNC
  (lockstep).

Before the rig exists (devices not OPERATIONAL) a SYNC is ignored, as a CANopen device sends no
PDO outside OPERATIONAL.

Scenario (``scenario.device_faults``, ``scenario.sdo_aborts`` of the emulator config): the device
faults -- from ``at_s`` of emulator time a device stops its heartbeat, sends an EMCY, or boots up
again -- are the rig's (:class:`CanopenRig`, pure, so the lockstep campaigns inject them without
a bus); an SDO abort makes the slave refuse every write of one object at start-up.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import can
import canopen

from hydrarc.canopen_devices import CanopenDevicesConfig
from hydrarc.dbc import ACCEPTED, Contract, PdoChecker

from .canopen_rig import CanopenRig
from .canopen_slaves import EmulatedSlave
from .config import EmulatorConfig

__all__ = ["CanopenEmulatorNode"]

_DEVICES = ("valve", "encoder", "pressure")


class CanopenEmulatorNode:
    """The emulated CANopen rig: slaves on ``network``, PDOs on ``bus`` (both on one channel).

    Parameters
    ----------
    cfg : EmulatorConfig
        Plant, sensors, scenario, timing (lockstep).
    bus : can.BusABC
        python-can bus for the process data (SYNC, RPDO, TPDOs, heartbeats, EMCY).
    network : canopen.Network
        Connected network on the same channel for the slaves' SDO/NMT.
    contract : Contract
        ``load_canopen_contract()``.
    devices : CanopenDevicesConfig
        Node IDs of the slaves.
    refuse : device -> {(index, subindex): abort code}
        SDO writes a slave refuses (fault injection at start-up).
    """

    def __init__(self, cfg: EmulatorConfig, bus: can.BusABC, network: canopen.Network, contract: Contract,
                 devices: CanopenDevicesConfig,
                 refuse: Mapping[str, Mapping[tuple[int, int], int]] | None = None) -> None:
        self.cfg = cfg
        self.bus = bus
        self.contract = contract
        self.devices = devices
        refusals = cfg.scenario.sdo_refusals()
        for device, objects in (refuse or {}).items():
            refusals.setdefault(device, {}).update(objects)
        self.slaves = {d: EmulatedSlave(d, devices.node_id(d), refusals.get(d)) for d in _DEVICES}
        for slave in self.slaves.values():
            slave.attach(network)
        sync = contract.message("SYNC")
        self._sync_id = sync.frame_id
        self._sync_checker = PdoChecker(sync)
        self._to_rig = {contract.message("VALVE_RPDO1").frame_id, contract.message("HB_HYDRARCD").frame_id}
        self.rig: CanopenRig | None = None
        self.ignored_syncs = 0
        self.send_errors = 0

    @property
    def operational(self) -> bool:
        return all(s.nmt_state == "OPERATIONAL" for s in self.slaves.values())

    def _build_rig(self) -> CanopenRig:
        valve = self.slaves["valve"]
        consumer = valve.value(0x1016, 1)
        consumer_node, consumer_ms = (consumer >> 16) & 0xFF, consumer & 0xFFFF
        # the valve watches the daemon's heartbeat only if the entry names the daemon's node
        watch_ms = consumer_ms if consumer_node == self.devices.daemon_node_id else 0
        producer_ms = valve.value(0x1017, 0)
        period_ms = self.cfg.timing.period_s * 1e3
        heartbeat_every = max(1, round(producer_ms / period_ms)) if producer_ms else 0
        for slave in self.slaves.values():
            slave.stop()  # from here the rig sends the heartbeats, on emulator time
        return CanopenRig(self.cfg, self.contract, heartbeat_consumer_ms=watch_ms,
                          valve_status_every_n_sync=valve.value(0x1800, 2),
                          heartbeat_every_n_sync=heartbeat_every if heartbeat_every else 1 << 62)

    def handle(self, msg: can.Message) -> None:
        """One received frame."""
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            return
        fid = msg.arbitration_id
        if fid == self._sync_id:
            if self._sync_checker.check(msg.data, msg.dlc, 0) != ACCEPTED:
                return
            if self.rig is None:
                if not self.operational:
                    self.ignored_syncs += 1
                    return
                self.rig = self._build_rig()
            for frame_id, payload in self.rig.on_sync(self._sync_checker.values[0]):
                self._send(frame_id, payload)
        elif fid in self._to_rig and self.rig is not None:
            self.rig.on_frame(fid, msg.data, msg.dlc, self.rig.t_ns)

    def _send(self, frame_id: int, payload: bytes) -> None:
        try:
            self.bus.send(can.Message(arbitration_id=frame_id, data=payload, is_extended_id=False))
        except (can.CanError, OSError):
            self.send_errors += 1

    def run(self, should_stop: Callable[[], bool]) -> None:
        """Serve the bus until ``should_stop()``."""
        while not should_stop():
            msg = self.bus.recv(0.05)
            if msg is not None:
                self.handle(msg)

    def stop(self) -> None:
        for slave in self.slaves.values():
            slave.stop()
