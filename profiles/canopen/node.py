"""The emulated CANopen rig on a bus: three object-dictionary-driven slaves and the plant (thin shell).

:class:`CanopenEmulatorNode` joins two parts on one CAN channel:

* the three :class:`hydrarc.profiles.canopen.slaves.EmulatedSlave` (``canopen`` LocalNodes from
  the EDS files) on a ``canopen.Network``: SDO server, NMT slave with boot-up and restored
  defaults, the CiA 301 checks of every write. Any CiA 301 master configures them by SDO and
  starts them by NMT -- the daemon's start-up is one such master;
* the process data: :class:`hydrarc.profiles.canopen.devices.CanopenRig` (plant, sensors, the
  CiA 408 state machine), built at the first SYNC at which a device is OPERATIONAL.

The object dictionary drives the devices (CiA 301 §7.2, §7.4.8):

* **process values live in the OD**: each SYNC's samples are written into 0x6041/0x6301:01
  (valve), 0x6004/0x6030:01 (encoder), 0x7130:01..03 (transducer), so that an SDO upload reads
  what the TPDO carries; the valve's control word 0x6040 and setpoint 0x6300:01 are read from
  the OD at each SYNC, however they got there (RPDO or SDO download);
* **PDOs from their parameters**, re-read at every NMT transition and after each write of a PDO
  parameter: COB-ID (bit 31 invalid: not sent / not received; bit 30: no RTR), mapping (the
  frame is the mapped objects' bytes), transmission type -- TPDO 0 acyclic synchronous (at a
  SYNC, when the mapped values changed), 1..240 every n-th SYNC, 252/253 on RTR only, 254/255
  event-driven (on change, inhibit time 0x18xx:03, event timer 0x18xx:05); RPDO 0..240 latched
  until the next SYNC, 254/255 at once;
* **NMT states obeyed, each device on its own**: PDOs only in OPERATIONAL, SDO in
  PRE-OPERATIONAL and OPERATIONAL, nothing but NMT in STOPPED; a device sends its TPDOs whatever
  the other devices' states;
* **synchronous window length 0x1007** (us, 0: none; re-read when written): in realtime a
  device sends no synchronous TPDO later than that after its SYNC arrived (CiA 301: within the
  window or not at all), checked at each send -- a node preempted between its read of the SYNC
  and the send sends none for it; counted in ``tpdos_window_passed``; without a window the
  node's own guard stays (3/4 of a period);
* **SYNC with and without counter, as each device's 0x1019 says** (CiA 301 §7.2.5): 0x1019 = 0,
  a SYNC has DLC 0; 0x1019 = 2..240, DLC 1 with the counter 1..0x1019. A SYNC of the other length
  (or a counter outside that range) is no SYNC for that device, which sends EMCY 0x8240
  (unexpected SYNC data length) once until a good SYNC comes -- as CANopenNode's CO_SYNC.c does;
  the devices that take it go on. A master that sends the counter writes 0x1019 first;
* **heartbeat producer** every 0x1017 ms (re-read when written) with the device's NMT state, on
  emulator time (lockstep: plant time; realtime: the clock), on a silent bus on the wall clock,
  before the first SYNC from the slaves' own (wall-clock) timers; **heartbeat consumer** of the
  valve from 0x1016:01 (node and time, re-read when written): the node it names, for its time;
* **EMCY** with the error register 0x1001 and the history 0x1003; **0x1029:01** error behaviour
  of the valve on a communication error (its heartbeat consumer's timeout): 0 PRE-OPERATIONAL,
  1 no change, 2 STOPPED.

Timing (``timing.mode``): lockstep -- one period of plant time per SYNC; realtime -- emulator
time is the clock since the first SYNC, the plant runs to each SYNC's receive time, the valve's
heartbeat consumer runs on that clock all the time.

A silent bus (lockstep): a device's own timers do not stop with its master. When no SYNC has
come for ``timing.lockstep_wall_timeout_s`` of wall clock (the daemon killed, its bus gone),
emulator time runs on the wall clock from the last SYNC on: the valve's heartbeat consumer
(0x1016:01) reaches its fault reaction -- FAULT_DISABLED, null spool, EMCY 0x8130 -- and the
devices send their heartbeats every producer period (0x1017) of wall time
(:meth:`CanopenEmulatorNode.on_idle`). The next SYNC returns to lockstep.

Scenario (``scenario.device_faults``, ``scenario.sdo_aborts`` of the emulator config): the device
faults -- from ``at_s`` of emulator time a device stops its heartbeat, sends an EMCY, or boots up
again (its defaults restored, PRE-OPERATIONAL) -- are the rig's (:class:`CanopenRig`, pure, so
the lockstep campaigns inject them without a bus); an SDO abort makes the slave refuse every
write of one object.
"""

from __future__ import annotations

import gc
import struct
import sys
import time
from collections.abc import Callable, Mapping

import can
import canopen
# The rig is built at the first SYNC (the slaves are OPERATIONAL only then); its sensor noise
# generator is numpy.random's, imported here at start-up rather than inside that first SYNC's
# answer -- the import is ~90 % of the build (a few ms here, most of a second under TCG, where
# the first answer must beat the daemon's lockstep sensor timeout).
import numpy.random  # noqa: F401

from hydrarc.canbus import BusOpenError, open_bus
from hydrarc.profiles.canopen.config import CanopenDevicesConfig
from hydrarc.dbc import Contract
from hydrarc.profiles.canopen.enums import NmtState

from .devices import CanopenRig
from .plan import device_pdos
from .slaves import EmulatedSlave, PdoParams
from hydrarc.emulator.config import EmulatorConfig

__all__ = ["CanopenEmulatorNode", "serve"]

_DEVICES = ("valve", "encoder", "pressure")


#: EMCY error codes of CiA 301 the shell sends itself
EMCY_SYNC_LENGTH = 0x8240    #: unexpected SYNC data length
EMCY_PDO_SHORT = 0x8210      #: PDO not processed due to length error
EMCY_PDO_LONG = 0x8220       #: PDO length exceeded
EMCY_HEARTBEAT = 0x8130      #: life guard error or heartbeat error (the valve's consumer)
_ERROR_REGISTER_COMMUNICATION = 0x11
_REAL32 = struct.Struct("<f")  # generic (bit 0) + communication error (bit 4)


class _Tpdo:
    """A TPDO's parameters and what its transmission type needs remembered."""

    __slots__ = ("params", "syncs", "last", "last_sent_ns", "latest", "waiting_start")

    def __init__(self, params: PdoParams) -> None:
        self.params = params
        self.syncs = 0                   # SYNCs since the last transmission (types 1..240)
        self.last: bytes | None = None   # the payload sent last (types 0, 254, 255: on change)
        self.last_sent_ns: int | None = None
        self.latest: bytes | None = None  # sampled at the last SYNC (type 252: sent on RTR)
        self.waiting_start = False       # types 1..240: waiting for the SYNC start value (0x18xx:06)


class _Device:
    """One slave as the shell serves it: its PDOs and timers, re-read when the slave's
    parameters or NMT state change (``generation``)."""

    def __init__(self, name: str, slave: EmulatedSlave, sample: tuple[tuple[int, int, int], ...],
                 sample_id: int, emcy_id: int) -> None:
        self.name = name
        self.slave = slave
        self.sample = sample           # (index, subindex, bytes) of the rig's TPDO layout, in order
        self.sample_id = sample_id     # the rig's TPDO frame id (its sample of this device)
        self.emcy_id = emcy_id
        self.seen: tuple[int, NmtState] | None = None
        self.tpdos: list[_Tpdo] = []
        self.rpdos: list[PdoParams] = []
        self.heartbeat_ms = 0
        self.sync_window_ns = 0  # 0x1007 [us] -> ns; 0: no window
        self.next_hb_ns: int | None = None       # on emulator time
        self.next_hb_wall_ns: int | None = None  # on the wall clock (before the first SYNC, a silent bus)
        self.pending: list[tuple[PdoParams, bytes]] = []  # synchronous RPDOs for the next SYNC
        self.sampled = False
        self.bad_sync_reported = False
        self.sync_overflow = 0         # 0x1019: 0 SYNC without counter, 2..240 with the counter 1..this

    def takes_sync(self, data: bytes, dlc: int) -> bool:
        """A frame on the SYNC COB-ID is a SYNC for this device (CiA 301 §7.2.5, 0x1019)."""
        overflow = self.sync_overflow
        if not overflow:
            return dlc == 0
        return dlc == 1 and 1 <= data[0] <= overflow

    def refresh(self) -> bool:
        """Re-read the PDO parameters and 0x1017 if they (or the NMT state) changed; True if so."""
        slave = self.slave
        seen = (slave.generation, slave.state)
        if seen == self.seen:
            return False
        with slave.lock:
            self.seen = seen
            self.sync_overflow = slave.value(0x1019, 0) if 0x1019 in slave.node.object_dictionary else 0
            old = {t.params.comm_index: t for t in self.tpdos}
            self.tpdos = []
            self.rpdos = []
            for comm in slave.pdo_index:
                params = slave.pdo(comm)
                if comm >= 0x1800:
                    t = _Tpdo(params)
                    # the SYNC start value counts only with a counter SYNC (0x1019 > 0)
                    t.waiting_start = bool(params.sync_start and self.sync_overflow
                                           and 1 <= params.transmission_type <= 240)
                    prev = old.get(comm)
                    if prev is not None and slave.state == NmtState.OPERATIONAL:
                        t.last, t.last_sent_ns = prev.last, prev.last_sent_ns
                        if prev.params.transmission_type == params.transmission_type \
                                and prev.params.sync_start == params.sync_start:
                            t.syncs, t.waiting_start = prev.syncs, prev.waiting_start  # running on
                    self.tpdos.append(t)
                else:
                    self.rpdos.append(params)
            self.sync_window_ns = slave.value(0x1007, 0) * 1000 if 0x1007 in slave.node.object_dictionary else 0
            ms = slave.value(0x1017, 0)
            if ms != self.heartbeat_ms:
                self.heartbeat_ms = ms
                self.next_hb_ns = self.next_hb_wall_ns = None
        return True

    def payload(self, params: PdoParams) -> bytes:
        raw = self.slave.raw
        return b"".join(raw(i, s)[:n] if i else bytes(n) for i, s, n in params.mapping)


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
        ``hydrarc.profiles.canopen.load_contract()``.
    devices : CanopenDevicesConfig
        Node IDs of the slaves.
    refuse : device -> {(index, subindex): abort code}
        SDO writes a slave refuses (fault injection at start-up).
    clock_ns : callable
        Monotonic wall clock [ns] for the silent-bus timers (``time.monotonic_ns``); injectable.
    """

    def __init__(self, cfg: EmulatorConfig, bus: can.BusABC, network: canopen.Network, contract: Contract,
                 devices: CanopenDevicesConfig,
                 refuse: Mapping[str, Mapping[tuple[int, int], int]] | None = None,
                 clock_ns: Callable[[], int] = time.monotonic_ns) -> None:
        self.cfg = cfg
        self.realtime = cfg.timing.mode == "realtime"
        self._clock_ns = clock_ns
        self._t0_wall_ns: int | None = None   # realtime: the first SYNC's receive time (emulator time 0)
        self._silence_ns = round(cfg.timing.lockstep_wall_timeout_s * 1e9)
        self._last_sync_wall_ns = 0
        self._last_sync_t_ns = 0            # emulator time at the last SYNC
        self.idle_heartbeats = 0            # heartbeat rounds sent on the wall clock (silent bus)
        self.bus = bus
        self.contract = contract
        self.devices = devices
        refusals = cfg.scenario.sdo_refusals()
        for device, objects in (refuse or {}).items():
            refusals.setdefault(device, {}).update(objects)
        self.slaves = {d: EmulatedSlave(d, devices.node_id(d), refusals.get(d)) for d in _DEVICES}
        sample = {p.device: (p.message, p.mapping) for p in device_pdos(devices) if p.comm_index == 0x1800}
        self._dev: dict[str, _Device] = {}
        for d, slave in self.slaves.items():
            message, mapping = sample[d]
            self._dev[d] = _Device(d, slave, tuple((i, s, bits // 8) for i, s, bits in mapping),
                                   contract.message(message).frame_id, contract.message(f"EMCY_{d.upper()}").frame_id)
            slave.on_state = self._on_state
            slave.on_reset = self._on_reset
        self._by_sample_id = {dev.sample_id: dev for dev in self._dev.values()}
        self._by_emcy_id = {dev.emcy_id: dev for dev in self._dev.values()}
        self._sync_id = contract.message("SYNC").frame_id
        self.rig: CanopenRig | None = None
        self._pending_bootups: list[str] = []   # devices reset by NMT, for the rig at the next SYNC
        self._watch_id = -1                     # the valve's heartbeat consumer: 0x700 + node, -1 none
        self._consumer_ms = 0
        self.ignored_syncs = 0
        self.syncs_served = 0                   #: SYNCs whose answers have all been sent
        self.bad_syncs = 0
        self.send_errors = 0
        self.pdo_length_errors = 0
        self.syncs_superseded = 0   #: realtime: SYNCs whose TPDOs were not sent, a newer one already received
        self.syncs_read_late = 0    #: realtime: SYNCs whose TPDOs were not sent, read > 3/4 of a period after arrival
        #: realtime: synchronous TPDOs not sent because their send came later than their device's
        #: synchronous window 0x1007 after the SYNC's receive time (CiA 301: the device discards them)
        self.tpdos_window_passed = 0
        self.period_ns = round(cfg.timing.period_s * 1e9)
        #: realtime on the real clock: a frame's time is its kernel receive timestamp
        self.rx_timestamps = self.realtime and clock_ns is time.monotonic_ns
        self._last_rx_ns = 0
        for slave in self.slaves.values():
            slave.attach(network)

    @property
    def operational(self) -> bool:
        """All three devices OPERATIONAL."""
        return all(s.state == NmtState.OPERATIONAL for s in self.slaves.values())

    def tpdos(self, device: str) -> tuple[PdoParams, ...]:
        """The device's TPDO parameters as the shell serves them now (read from its OD)."""
        dev = self._dev[device]
        dev.refresh()
        return tuple(t.params for t in dev.tpdos)

    # -- NMT hooks (from the network's thread) -----------------------------------------------------

    def _on_state(self, slave: EmulatedSlave, old: NmtState, new: NmtState) -> None:  # noqa: ARG002
        rig = self.rig
        if new == NmtState.OPERATIONAL and rig is not None:
            rig.restarted(slave.device)

    def _on_reset(self, slave: EmulatedSlave, communication_only: bool) -> None:
        dev = self._dev.get(slave.device)
        if dev is not None:
            dev.pending = []
        if not communication_only and slave.device == "valve":
            self._pending_bootups.append("valve")  # the application restarts too: power-on state

    # -- the valve's heartbeat consumer ------------------------------------------------------------

    def _refresh(self) -> None:
        for dev in self._dev.values():
            if dev.refresh() and dev.name == "valve":
                consumer = dev.slave.value(0x1016, 1)
                node, ms = (consumer >> 16) & 0x7F, consumer & 0xFFFF
                self._watch_id = 0x700 + node if node and ms else -1
                self._consumer_ms = ms if node and ms else 0

    def _build_rig(self) -> CanopenRig:
        # the shell decides the transmissions and sends the heartbeats: the rig samples the valve
        # at every SYNC and sends no heartbeat of its own
        rig = CanopenRig(self.cfg, self.contract, heartbeat_consumer_ms=self._consumer_ms,
                         valve_status_every_n_sync=1, heartbeat_period_ns=0)
        for dev in self._dev.values():
            dev.next_hb_ns = None
            dev.slave.release_heartbeat()  # from here on emulator time, sent by this shell
        return rig

    def _rig_time_ns(self, wall_ns: int) -> int:
        """Emulator time of a frame received at ``wall_ns``: realtime the clock since the first
        SYNC, lockstep the plant time of the last SYNC."""
        assert self.rig is not None
        if self.realtime and self._t0_wall_ns is not None:
            return wall_ns - self._t0_wall_ns
        return self.rig.t_ns

    # -- frames ------------------------------------------------------------------------------------

    def _rx_time_ns(self, msg: can.Message) -> int:
        """Realtime on the real clock: the frame's kernel receive timestamp (monotonic), kept
        within [the previous frame's, now] -- a node starved for a few ms still latches at the
        SYNC's arrival, as hardware does; else the clock now."""
        now = self._clock_ns()
        t = now
        if self.rx_timestamps and msg.timestamp:
            t = int(msg.timestamp * 1e9) - (time.time_ns() - time.monotonic_ns())
            if t > now:
                t = now
            if t < self._last_rx_ns:
                t = self._last_rx_ns
        self._last_rx_ns = t
        return t

    def serve_backlog(self, frames: list[tuple[can.Message, int | None]]) -> None:
        """Frames received together, in order, each with its receive time (None:
        :meth:`_rx_time_ns`): after a stall only the newest SYNC is answered with its TPDOs --
        at once, sampled at its receive time; the older ones still run the plant, apply the
        latched RPDOs and count (transmission type n), but their TPDOs are not sent (nor the
        newest one's when it was read more than 3/4 of a period after it arrived): a real
        device sent them in time, and sending them now only delays the answer the daemon waits
        for. EMCY and heartbeats are sent whatever the SYNC."""
        sync_id = self._sync_id
        last = -1
        for i, (msg, _) in enumerate(frames):
            if msg.arbitration_id == sync_id:
                last = i
        for i, (msg, t_ns) in enumerate(frames):
            self.handle(msg, t_ns, answer=i >= last)

    def handle(self, msg: can.Message, wall_ns: int | None = None, answer: bool = True) -> None:
        """One received frame; ``wall_ns``: when (default: its receive time, :meth:`_rx_time_ns`);
        a SYNC with ``answer`` False is superseded (:meth:`serve_backlog`). Never raises on any
        frame content."""
        if msg.is_error_frame or msg.is_extended_id:
            return
        if wall_ns is None:
            wall_ns = self._rx_time_ns(msg)
        fid = msg.arbitration_id
        self._refresh()
        if msg.is_remote_frame:
            self._on_rtr(fid)
            return
        if fid == self._sync_id:
            self._on_sync(bytes(msg.data[:msg.dlc]), msg.dlc, wall_ns, answer)
            return
        if fid == self._watch_id and msg.dlc >= 1 and self.rig is not None:
            self.rig.on_heartbeat(self._rig_time_ns(self._clock_ns() if wall_ns is None else wall_ns))
            return
        for dev in self._dev.values():
            if dev.slave.state != NmtState.OPERATIONAL:
                continue
            for params in dev.rpdos:
                if params.valid and params.cob_id == fid:
                    self._on_rpdo(dev, params, bytes(msg.data[:msg.dlc]))

    def _on_rpdo(self, dev: _Device, params: PdoParams, data: bytes) -> None:
        if len(data) != params.length:  # CiA 301: not processed, EMCY
            self.pdo_length_errors += 1
            self._emcy(dev, EMCY_PDO_SHORT if len(data) < params.length else EMCY_PDO_LONG)
            return
        if params.transmission_type <= 240:
            dev.pending.append((params, data))  # synchronous: takes effect at the next SYNC
        else:
            self._write_rpdo(dev, params, data)

    @staticmethod
    def _write_rpdo(dev: _Device, params: PdoParams, data: bytes) -> None:
        offset = 0
        for index, sub, n in params.mapping:
            if index:
                dev.slave.put(index, sub, data[offset:offset + n])
            offset += n

    def _on_rtr(self, fid: int) -> None:
        for dev in self._dev.values():
            if dev.slave.state != NmtState.OPERATIONAL:
                continue
            for t in dev.tpdos:
                p = t.params
                if p.valid and p.cob_id == fid and p.rtr_allowed and p.length:
                    payload = t.latest if p.transmission_type == 252 and t.latest is not None else dev.payload(p)
                    self._send(p.cob_id, payload)

    def _on_sync(self, data: bytes, dlc: int, wall_ns: int | None, answer: bool = True) -> None:
        takers = [dev for dev in self._dev.values() if dev.takes_sync(data, dlc)]
        if len(takers) < len(self._dev):
            self.bad_syncs += 1
            for dev in self._dev.values():  # CiA 301: not a SYNC for it; one EMCY until a good one
                if dev not in takers and not dev.bad_sync_reported \
                        and dev.slave.state in (NmtState.PRE_OPERATIONAL, NmtState.OPERATIONAL):
                    dev.bad_sync_reported = True
                    self._emcy(dev, EMCY_SYNC_LENGTH)
            if not takers:
                return
        counter = data[0] if dlc else 0
        if self.rig is None:
            if not any(s.state == NmtState.OPERATIONAL for s in self.slaves.values()):
                self.ignored_syncs += 1
                return
            self.rig = self._build_rig()
        rig = self.rig
        now = self._clock_ns() if wall_ns is None else wall_ns
        self._last_sync_wall_ns = now
        for dev in takers:
            dev.bad_sync_reported = False
            for params, payload in dev.pending:
                self._write_rpdo(dev, params, payload)
            dev.pending = []
        while self._pending_bootups:
            self._pending_bootups.pop()
            rig.reboot_valve()
        valve = self.slaves["valve"]
        rig.valve.heartbeat_consumer_ms = self._consumer_ms
        rig.command(int.from_bytes(valve.raw(0x6040, 0), "little"),
                    int.from_bytes(valve.raw(0x6300, 1), "little", signed=True) * (100.0 / 16384))
        was_rebooted = set(rig.rebooted)
        if self.realtime:
            if self._t0_wall_ns is None:
                self._t0_wall_ns = now
            frames = rig.on_sync(counter, max(now - self._t0_wall_ns, rig.t_ns))
        else:
            frames = rig.on_sync(counter)
        self._last_sync_t_ns = rig.t_ns
        for dev in self._dev.values():
            dev.sampled = False
        for frame_id, payload in frames:
            sampled = self._by_sample_id.get(frame_id)
            if sampled is not None:  # a sample: into the device's object dictionary
                dev = sampled
                if dev not in takers:
                    continue  # not a SYNC for this device: it latches nothing
                offset = 0
                put = dev.slave.put
                for index, sub, n in dev.sample:
                    put(index, sub, payload[offset:offset + n])
                    if index == 0x7130:  # CiA 404: the same process value as REAL32 (0x6130, kPa)
                        put(0x6130, sub, _REAL32.pack(float(int.from_bytes(payload[offset:offset + n], "little",
                                                                           signed=True))))
                    offset += n
                dev.sampled = True
                continue
            self._send_emcy([(frame_id, payload)])
        for device in rig.rebooted - was_rebooted:  # the scenario's reboot: defaults, PRE-OPERATIONAL
            slave = self.slaves[device]
            with slave.lock:
                slave.node.data_store.clear()
                slave.set_state(NmtState.PRE_OPERATIONAL)
        t_ns = rig.t_ns
        served_after_ns = self._clock_ns() - now if self.realtime else 0
        if answer and served_after_ns > (3 * self.period_ns) // 4 and not any(
                d.sync_window_ns for d in self._dev.values()):
            # read more than 3/4 of a period after it arrived (starved): the daemon's next SYNC
            # is due, and TPDOs now -- which carry no SYNC counter -- would be taken for its
            self.syncs_read_late += 1
            answer = False
        elif not answer:
            self.syncs_superseded += 1
        for dev in takers:
            if dev.slave.state == NmtState.OPERATIONAL:
                self._transmit(dev, t_ns, answer, counter)
        self._heartbeats(t_ns, wall=False)
        self.syncs_served += 1

    def _transmit(self, dev: _Device, t_ns: int, send: bool = True, counter: int = 0) -> None:
        """The device's TPDOs at this SYNC (``counter``: its counter, 0 without), each as its
        transmission type says; without ``send`` (a superseded or starved SYNC,
        :meth:`serve_backlog`) the SYNC is counted, nothing sent."""
        for t in dev.tpdos:
            p = t.params
            if not p.valid or not p.length:
                continue
            tt = p.transmission_type
            if tt <= 240:
                if tt and t.waiting_start:
                    # CiA 301 0x18xx:06: first sent at the SYNC whose counter is the start value
                    # (CANopenNode's CO_TPDO_process), then every tt-th SYNC
                    if counter != p.sync_start:
                        continue
                    t.waiting_start = False
                    t.syncs = 0
                elif tt:
                    t.syncs += 1
                    if t.syncs < tt:
                        continue
                    t.syncs = 0
                if not dev.sampled or not send:
                    continue  # no sample at this SYNC (a sensor dropout): nothing to send
                payload = dev.payload(p)
                if tt == 0 and payload == t.last:
                    continue  # acyclic synchronous: only when the values changed
                if (self.realtime and dev.sync_window_ns
                        and self._clock_ns() - self._last_sync_wall_ns > dev.sync_window_ns):
                    # past the synchronous window (0x1007): a TPDO without a counter sent now would
                    # reach the daemon after its next SYNC and be taken for that one's sample (the
                    # 44 and 96 um errors of the 120-s CANopen realtime run, issue 19)
                    self.tpdos_window_passed += 1
                    continue
            elif tt >= 252 and tt < 254:
                t.latest = dev.payload(p) if dev.sampled else t.latest
                continue
            else:  # 254/255: on change (not before the inhibit time), or when the event timer runs out
                if not dev.sampled or not send:
                    continue
                payload = dev.payload(p)
                since = None if t.last_sent_ns is None else t_ns - t.last_sent_ns
                timer = p.event_timer_ms and since is not None and since >= p.event_timer_ms * 1_000_000
                if payload == t.last and not timer:
                    continue
                if since is not None and since < p.inhibit_100us * 100_000:
                    continue
            t.last, t.last_sent_ns = payload, t_ns
            self._send(p.cob_id, payload)

    def _error_behaviour(self, slave: EmulatedSlave) -> None:
        """0x1029:01 on a communication error (CiA 301): 0 PRE-OPERATIONAL (from OPERATIONAL),
        1 no change, 2 STOPPED."""
        if 0x1029 not in slave.node.object_dictionary:
            return
        behaviour = slave.value(0x1029, 1)
        if behaviour == 0 and slave.state == NmtState.OPERATIONAL:
            slave.set_state(NmtState.PRE_OPERATIONAL)
        elif behaviour == 2:
            slave.set_state(NmtState.STOPPED)

    def _emcy(self, dev: _Device, code: int) -> None:
        dev.slave.note_emcy(code, _ERROR_REGISTER_COMMUNICATION)
        self._send(0x80 + dev.slave.node_id, bytes((code & 0xFF, code >> 8, _ERROR_REGISTER_COMMUNICATION,
                                                    0, 0, 0, 0, 0)))

    def _heartbeats(self, now_ns: int, wall: bool) -> int:
        """Each device's heartbeat when its producer time 0x1017 has passed (``now_ns`` on
        emulator time, or on the wall clock with ``wall``); the number sent."""
        rig = self.rig
        sent = 0
        for dev in self._dev.values():
            period = dev.heartbeat_ms * 1_000_000
            slave = dev.slave
            if not period or slave.state == NmtState.BOOTUP or (rig is not None and rig.heartbeat_stopped(dev.name)):
                continue
            due = dev.next_hb_wall_ns if wall else dev.next_hb_ns
            if due is None:  # on the wall clock at once (a silent bus), on emulator time a period on
                due = now_ns if wall else now_ns + period
            if now_ns >= due:
                self._send(0x700 + slave.node_id, bytes((int(slave.state),)))
                sent += 1
                due += period
                if due <= now_ns:
                    due = now_ns + period
            if wall:
                dev.next_hb_wall_ns = due
            else:
                dev.next_hb_ns = due
        return sent

    def _send(self, frame_id: int, payload: bytes) -> None:
        try:
            self.bus.send(can.Message(arbitration_id=frame_id, data=payload, is_extended_id=False))
        except (can.CanError, OSError):
            self.send_errors += 1

    def on_idle(self, wall_ns: int) -> None:
        """The time between frames at wall time ``wall_ns``: lockstep, nothing while a SYNC came within
        ``timing.lockstep_wall_timeout_s``, then the valve's heartbeat consumer on the wall clock
        from the last SYNC on (its fault reaction's EMCY) and the heartbeats every producer
        period of wall time; realtime, the consumer and the heartbeats on the clock."""
        self._refresh()
        rig = self.rig
        if rig is None:
            return  # before the first SYNC the slaves' own (wall-clock) heartbeat timers run
        if self.realtime:
            if self._t0_wall_ns is not None:
                t_ns = wall_ns - self._t0_wall_ns
                if t_ns > rig.t_ns:  # never behind the last SYNC (a frame handled late)
                    self._send_emcy(rig.check_heartbeat(t_ns))
                    self._heartbeats(t_ns, wall=False)
            return
        silent_ns = wall_ns - self._last_sync_wall_ns
        if silent_ns <= self._silence_ns:
            for dev in self._dev.values():
                dev.next_hb_wall_ns = None
            return
        self._send_emcy(rig.check_heartbeat(self._last_sync_t_ns + silent_ns))
        if self._heartbeats(wall_ns, wall=True):
            self.idle_heartbeats += 1

    def idle(self, wall_ns: int) -> None:
        """:meth:`on_idle` (the name :class:`hydrarc.profiles.native.node.EmulatorNode` has)."""
        self.on_idle(wall_ns)

    def _send_emcy(self, frames: list[tuple[int, bytes]]) -> None:
        for frame_id, payload in frames:
            dev = self._by_emcy_id.get(frame_id)
            if dev is not None and len(payload) >= 3:
                code = payload[0] | payload[1] << 8
                dev.slave.note_emcy(code, payload[2])
                if code == EMCY_HEARTBEAT and dev.name == "valve":
                    self._error_behaviour(dev.slave)
            self._send(frame_id, payload)

    #: frames already received that :meth:`run` still serves after ``should_stop()`` (a bound:
    #: a flooded bus must not keep a stopping emulator alive)
    DRAIN_FRAMES = 1000
    #: realtime: most frames taken from the socket at once after a wake-up
    MAX_BACKLOG = 64

    def run(self, should_stop: Callable[[], bool]) -> None:
        """Serve the bus until ``should_stop()``, then the frames already received (the daemon's
        last RPDO and SYNC of its shutdown, when both stop together)."""
        # realtime: the valve's heartbeat consumer is checked at least every 5 ms on a silent bus
        timeout_s = 0.005 if self.realtime else 0.05
        recv = self.bus.recv
        backlog: list[tuple[can.Message, int | None]] = []
        while not should_stop():
            msg = recv(timeout_s)
            if msg is not None:
                if not self.realtime:
                    self.handle(msg)
                else:  # what else is queued comes with it: after a stall the newest SYNC only
                    backlog.clear()
                    backlog.append((msg, None))
                    while len(backlog) < self.MAX_BACKLOG:
                        more = recv(0)
                        if more is None:
                            break
                        backlog.append((more, None))
                    if len(backlog) == 1:
                        self.handle(msg)
                    else:
                        self.serve_backlog(backlog)
            self.on_idle(self._clock_ns())
        for _ in range(self.DRAIN_FRAMES):
            msg = self.bus.recv(0)
            if msg is None:
                break
            self.handle(msg)

    def stop(self) -> None:
        for slave in self.slaves.values():
            slave.stop()


def serve(cfg: EmulatorConfig, contract: Contract, should_stop: Callable[[], bool], prog: str) -> int:
    """The CANopen slaves and their PDOs on ``cfg.bus`` until ``should_stop()``; the exit status.

    Two handles on the channel: a ``canopen.Network`` for the slaves' SDO, NMT and boot-up
    (the ``canopen`` package's notifier thread), and a python-can bus for the process data,
    served in this thread (:class:`CanopenEmulatorNode`)."""
    devices = cfg.devices.canopen.devices_config()
    try:
        slave_bus = open_bus(cfg.bus)
    except BusOpenError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 1
    try:
        # every frame: a master may move a PDO to any COB-ID (the SDO and NMT frames are ignored here)
        pdo_bus = open_bus(cfg.bus)
    except BusOpenError as exc:
        slave_bus.shutdown()
        print(f"{prog}: {exc}", file=sys.stderr)
        return 1
    network = canopen.Network(slave_bus)
    network.connect()
    node = None
    try:
        node = CanopenEmulatorNode(cfg, pdo_bus, network, contract, devices)
        gc.freeze()
        print(f"{prog}: {cfg.plant_model} plant behind CANopen devices on {cfg.bus.interface}/{cfg.bus.channel} "
              f"(valve {devices.valve_node_id}, encoder {devices.encoder_node_id}, pressure "
              f"{devices.pressure_node_id}), {cfg.timing.mode} timing, period {cfg.timing.period_s * 1e3:g} ms",
              file=sys.stderr, flush=True)
        node.run(should_stop)
        rig = node.rig
        print(f"{prog}: stopped after {rig.cycles if rig else 0} SYNCs, emulator time "
              f"{rig.t_s if rig else 0.0:.3f} s, valve {rig.valve_state.name if rig else 'not started'}",
              file=sys.stderr)
    finally:
        if node is not None:
            node.stop()
        pdo_bus.shutdown()
        network.disconnect()  # shuts slave_bus down
    return 0
