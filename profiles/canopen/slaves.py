"""The emulated CANopen devices' communication side: SDO server, NMT slave, PDO parameters, EMCY.

Each device is a ``canopen`` :class:`canopen.LocalNode` with the object dictionary of its EDS file
(``profiles/canopen/eds/``): the package answers SDO uploads and downloads (expedited and
segmented) from the object dictionary. What this module adds is what a real device does and the
package does not:

* **NMT** (CiA 301 §7.3.2): this slave owns its state. START from PRE-OPERATIONAL or STOPPED,
  STOP, ENTER PRE-OPERATIONAL; RESET NODE restores every object's default (the application
  re-initialises too: :attr:`EmulatedSlave.on_reset`), RESET COMMUNICATION the communication
  objects 0x1000..0x1FFF; both send the boot-up message and enter PRE-OPERATIONAL on their own.
  In STOPPED the SDO server is silent (only NMT is served); an NMT command for another node is
  ignored.
* **What a real device refuses, with the abort code of CiA 301**:

  - PDO COB-ID bits 0..29 changed while the PDO exists (bit 31 = 0): 0x06090030;
  - a PDO mapping entry or count written while the PDO exists, or a mapping entry while the
    count is not 0 (the CiA 301 mapping procedure): 0x06040043;
  - a mapping entry naming an object that does not exist, is not mappable, has another length
    or is not byte-aligned: 0x06040041; a mapping longer than 8 bytes: 0x06040042;
  - a PDO transmission type 241..251 (reserved): 0x06090030;
  - a TPDO SYNC start value (0x18xx:06) written while the PDO exists or above 240: 0x06090030
    (CANopenNode's OD_write_18xx);
  - 0x1005 other than 0x80 (the emulated devices consume SYNC 0x80, they do not produce one),
    0x1019 of 1 or above 240: 0x06090030;
  - 0x1003:00 other than 0 (only 0 clears the error history): 0x06090030;
  - 0x1010 store without its signature "save" (0x65766173): 0x08000020; this device stores
    nothing (0x1010:01 reads 0), so a correct signature is also 0x08000020 -- nothing can be stored;
  - 0x1011 restore without its signature "load" (0x64616F6C): 0x08000020; with it, accepted
    (the defaults are in effect after the next reset, as CiA 301 says);
  - the valve's device mode 0x6042 other than 1 (setpoint via bus) and control mode 0x6043
    other than 2 (spool position, closed loop) -- the only ones it implements: 0x06090030.

* the **error register and history**: :meth:`EmulatedSlave.note_emcy` keeps 0x1001 and 0x1003
  (newest at sub-index 1) as each EMCY is sent.

Fault injection for the start-up: ``refuse`` maps ``(index, subindex)`` to the abort code the
device answers any write of that object with (``scenario: sdo_abort``).

The PDOs themselves, the heartbeat producer and the device behaviour behind the objects are the
bus shell's (:mod:`hydrarc.profiles.canopen.node`), which reads the parameters kept here.
"""

from __future__ import annotations

import struct
import threading
from collections.abc import Callable, Mapping

import canopen
from canopen.sdo.exceptions import SdoAbortedError

from hydrarc.profiles.canopen.config import DEVICE_EDS
from hydrarc.profiles.canopen.enums import NmtState

__all__ = ["EmulatedSlave", "ABORT_VALUE_RANGE", "ABORT_NOT_MAPPABLE", "ABORT_PDO_LENGTH",
           "ABORT_PARAMETER_INCOMPATIBLE", "ABORT_CANNOT_STORE", "PdoParams"]

ABORT_VALUE_RANGE = 0x06090030             #: value range of parameter exceeded
ABORT_NOT_MAPPABLE = 0x06040041            #: object cannot be mapped to the PDO
ABORT_PDO_LENGTH = 0x06040042              #: the mapped objects exceed the PDO length
ABORT_PARAMETER_INCOMPATIBLE = 0x06040043  #: general parameter incompatibility
ABORT_CANNOT_STORE = 0x08000020            #: data cannot be transferred or stored to the application
ABORT_COMMAND_SPECIFIER = 0x05040001       #: client/server command specifier not valid or unknown

_PDO_PARAMS = range(0x1400, 0x1C00)  # RPDO 0x14xx, RPDO mapping 0x16xx, TPDO 0x18xx, TPDO mapping 0x1Axx
_VALVE_MODES = {0x6042: (1,), 0x6043: (2,)}
_SIGNATURE_SAVE = 0x65766173   # "save", little-endian ASCII (CiA 301 0x1010)
_SIGNATURE_LOAD = 0x64616F6C   # "load" (0x1011)
_COB_ID_INVALID = 1 << 31
_HISTORY_MAX = 8               # sub-indices of 0x1003 in the EDS files

_NMT_NEXT: dict[int, dict[NmtState, NmtState]] = {  # command -> {from: to}; reset handled apart
    1: {NmtState.PRE_OPERATIONAL: NmtState.OPERATIONAL, NmtState.STOPPED: NmtState.OPERATIONAL,
        NmtState.OPERATIONAL: NmtState.OPERATIONAL},
    2: {NmtState.PRE_OPERATIONAL: NmtState.STOPPED, NmtState.OPERATIONAL: NmtState.STOPPED,
        NmtState.STOPPED: NmtState.STOPPED},
    0x80: {NmtState.PRE_OPERATIONAL: NmtState.PRE_OPERATIONAL, NmtState.OPERATIONAL: NmtState.PRE_OPERATIONAL,
           NmtState.STOPPED: NmtState.PRE_OPERATIONAL},
}


def _refused(index: int, subindex: int, value: int) -> int:
    """The abort code of CiA 301 for a write of a communication object outside the PDOs (0: accepted)."""
    if index == 0x1005:  # consumer of SYNC 0x80 only: not a producer (bit 30), no other COB-ID
        return ABORT_VALUE_RANGE if value & 0x7FF != 0x80 or value & (1 << 30) else 0
    if index == 0x1019:
        return ABORT_VALUE_RANGE if value == 1 or value > 240 else 0
    if index == 0x1003:  # only 0 written to sub-index 0 (clears the history)
        return ABORT_VALUE_RANGE if subindex != 0 or value != 0 else 0
    if index == 0x1010 or (index == 0x1011 and value != _SIGNATURE_LOAD):
        return ABORT_CANNOT_STORE  # nothing is stored; a wrong signature either way
    if index == 0x1029:
        return ABORT_VALUE_RANGE if value > 2 else 0
    return 0


#: COB-IDs a PDO may not take: NMT, SYNC, the SDO channels and heartbeats (CiA 301 restricted)
_RESTRICTED_COB_IDS = frozenset({0x000, 0x080, *range(0x581, 0x5FF + 1), *range(0x601, 0x67F + 1),
                                 *range(0x701, 0x77F + 1)})


class PdoParams:
    """One PDO's parameters as the object dictionary holds them (read by :meth:`EmulatedSlave.pdo`).

    ``mapping``: ``(index, subindex, length in bytes)`` per mapped object, in order."""

    __slots__ = ("comm_index", "cob_id", "valid", "rtr_allowed", "transmission_type", "inhibit_100us",
                 "event_timer_ms", "sync_start", "mapping", "length")

    def __init__(self, comm_index: int, cob_id: int, transmission_type: int, inhibit_100us: int,
                 event_timer_ms: int, mapping: tuple[tuple[int, int, int], ...], sync_start: int = 0) -> None:
        self.comm_index = comm_index
        self.cob_id = cob_id & 0x7FF
        self.valid = not cob_id & _COB_ID_INVALID
        self.rtr_allowed = not cob_id & (1 << 30)
        self.transmission_type = transmission_type
        self.inhibit_100us = inhibit_100us
        self.event_timer_ms = event_timer_ms
        self.sync_start = sync_start  #: TPDO 0x18xx:06, 0: not used
        self.mapping = mapping
        self.length = sum(n for _, _, n in mapping)


class EmulatedSlave:
    """One emulated device (``valve``, ``encoder`` or ``pressure``) as a CANopen slave.

    Parameters
    ----------
    device : str
        Which device; its EDS is ``hydrarc.profiles.canopen.config.DEVICE_EDS[device]``.
    node_id : int
        Its node ID (1..127).
    refuse : Mapping[tuple[int, int], int]
        ``(index, subindex) -> abort code`` for writes the device refuses (fault injection).
    """

    def __init__(self, device: str, node_id: int, refuse: Mapping[tuple[int, int], int] | None = None) -> None:
        self.device = device
        self.node_id = node_id
        self.refuse = dict(refuse or {})
        od = canopen.import_od(str(DEVICE_EDS[device]), node_id)
        self.node = canopen.LocalNode(node_id, od)
        self.node.add_write_callback(self._on_write)
        self.node.add_read_callback(self._on_read)
        #: the heartbeat producer is the package's wall-clock timer (0x1017, restarted when written)
        #: until a bus shell takes it over to send it on emulator time (:meth:`release_heartbeat`)
        self.package_heartbeat = True
        self.lock = threading.RLock()  #: held while NMT or an SDO request changes the dictionary
        self.writes: list[tuple[int, int, int]] = []  #: accepted SDO writes (index, subindex, raw value)
        self.generation = 0  #: counts the changes of PDO parameters, 0x1007/0x1016/0x1017 and NMT state
        #: called after an NMT transition as ``on_state(slave, old, new)`` and after a reset as
        #: ``on_reset(slave, communication_only)`` (both from the thread that received the command)
        self.on_state: Callable[[EmulatedSlave, NmtState, NmtState], None] | None = None
        self.on_reset: Callable[[EmulatedSlave, bool], None] | None = None
        self.nmt_commands = 0
        self.sdo_ignored = 0  #: SDO requests not answered (STOPPED)
        self._network: canopen.Network | None = None
        self.pdo_index = tuple(i for i in (*range(0x1400, 0x1600), *range(0x1800, 0x1A00))
                               if i in od and (i + 0x200) in od)

    # -- the network ------------------------------------------------------------------------------

    def attach(self, network: canopen.Network) -> None:
        """Join ``network`` and boot: the boot-up message, then PRE-OPERATIONAL (CiA 301)."""
        network.add_node(self.node)
        network.unsubscribe(0, self.node.nmt.on_command)
        network.subscribe(0, self.on_nmt)
        network.unsubscribe(self.node.sdo.rx_cobid, self.node.sdo.on_request)
        network.subscribe(self.node.sdo.rx_cobid, self.on_sdo)
        self._network = network
        self._boot(communication_only=False)

    def on_nmt(self, can_id: int, data: bytes | bytearray, timestamp: float) -> None:  # noqa: ARG002
        """An NMT command (COB-ID 0): command byte, node ID (0: all nodes). Never raises."""
        if len(data) != 2 or data[1] not in (0, self.node_id):
            return  # CiA 301: NMT frames are 2 bytes; another node's or malformed: not ours
        cmd = data[0]
        with self.lock:
            self.nmt_commands += 1
            if cmd in (0x81, 0x82):
                self._boot(communication_only=cmd == 0x82)
                return
            table = _NMT_NEXT.get(cmd)
            if table is None or self.state not in table:
                return  # unknown command, or not from this state: ignored
            self._set_state(table[self.state])

    def on_sdo(self, can_id: int, data: bytes | bytearray, timestamp: float) -> None:
        """An SDO request: answered by the package's server, except in STOPPED (only NMT there)."""
        with self.lock:
            if self.state not in (NmtState.PRE_OPERATIONAL, NmtState.OPERATIONAL):
                self.sdo_ignored += 1
                return
            if len(data) != 8:
                return  # CiA 301: an SDO is 8 bytes; the package would index past a short one
            sdo = self.node.sdo
            if sdo._index is None:  # the package's abort names the transfer's object: none yet
                sdo._index, sdo._subindex = 0, 0
            ccs = data[0] & 0xE0
            # what the package has no state for: a segment outside a segmented transfer, a block
            # download (not supported): abort "command specifier not valid" (CiA 301) here
            if ccs == 0xC0 or (ccs in (0x00, 0x60) and sdo._buffer is None):
                index, sub = (data[1] | data[2] << 8, data[3]) if ccs == 0xC0 else (sdo._index, sdo._subindex)
                if self._network is not None:
                    self._network.send_message(sdo.tx_cobid, struct.pack("<BHBL", 0x80, index, sub,
                                                                         ABORT_COMMAND_SPECIFIER))
                return
            sdo.on_request(can_id, data, timestamp)

    def _boot(self, communication_only: bool) -> None:
        """Reset node / reset communication (and power-on): defaults restored, the boot-up
        message, PRE-OPERATIONAL."""
        old = self.state
        store = self.node.data_store
        if communication_only:
            for index in [i for i in store if 0x1000 <= i <= 0x1FFF]:
                del store[index]
        else:
            store.clear()
        self.node.nmt._state = 0
        self.node.nmt.stop_heartbeat()  # a reset device starts its heartbeat anew (0x1017 restored)
        self.generation += 1
        if self.on_reset is not None:
            self.on_reset(self, communication_only)
        if self._network is not None:
            self._network.send_message(0x700 + self.node_id, bytes([0]))
        self._set_state(NmtState.PRE_OPERATIONAL, old)
        if self.package_heartbeat and self._network is not None:
            self.node.nmt.start_heartbeat(self.value(0x1017, 0))

    def _set_state(self, new: NmtState, old: NmtState | None = None) -> None:
        old = self.state if old is None else old
        self.node.nmt._state = int(new)
        self.node.nmt.update_heartbeat()
        self.generation += 1
        if self.on_state is not None and new != old:
            self.on_state(self, old, new)

    def set_state(self, new: NmtState) -> None:
        """Device-internal NMT transition (the error behaviour 0x1029, a scenario's reboot)."""
        with self.lock:
            self._set_state(new)

    @property
    def state(self) -> NmtState:
        """The NMT state; kept where the package keeps it (``node.nmt``), so that both agree."""
        try:
            return NmtState(self.node.nmt._state)
        except ValueError:  # a state CiA 301 does not give a slave (the package's SLEEP/STANDBY)
            return NmtState.STOPPED

    def release_heartbeat(self) -> None:
        """From now on the bus shell sends this device's heartbeat: the package's timer stops."""
        with self.lock:
            if self.package_heartbeat:
                self.package_heartbeat = False
                self.node._write_callbacks.remove(self.node.nmt.on_write)
                self.node.nmt.stop_heartbeat()

    @property
    def nmt_state(self) -> str:
        """The canopen package's name of the NMT state (``PRE-OPERATIONAL``, ``OPERATIONAL``, ...)."""
        return self.node.nmt.state

    # -- the object dictionary --------------------------------------------------------------------

    def value(self, index: int, subindex: int = 0) -> int:
        """The object's current value (what an SDO upload would return), as an integer."""
        var = self.var(index, subindex)
        return int(var.decode_raw(self.node.get_data(index, subindex)))

    def raw(self, index: int, subindex: int = 0) -> bytes:
        """The object's current bytes (the stored value, else its EDS default)."""
        sub = self.node.data_store.get(index)
        if sub is not None:
            data = sub.get(subindex)
            if data is not None:
                return data
        try:
            return self.node.get_data(index, subindex)
        except SdoAbortedError:
            return bytes(len(self.var(index, subindex)) // 8)

    def put(self, index: int, subindex: int, data: bytes) -> None:
        """Device-internal write of a process value (no SDO checks: the device's own)."""
        self.node.data_store.setdefault(index, {})[subindex] = data

    def var(self, index: int, subindex: int = 0) -> canopen.objectdictionary.ODVariable:
        """The dictionary's entry of ``index``/``subindex`` (KeyError if it has none)."""
        obj = self.node.object_dictionary[index]
        return obj if isinstance(obj, canopen.objectdictionary.ODVariable) else obj[subindex]

    def pdo(self, comm_index: int) -> PdoParams:
        """The PDO at ``comm_index`` (0x14xx / 0x18xx) as its parameters say now."""
        mapping = []
        m = comm_index + 0x200
        for sub in range(1, self.value(m, 0) + 1):
            entry = self.value(m, sub)
            if entry >> 16 >= 0x1000:  # not a dummy entry (0x0001..0x0007: skipped bytes)
                mapping.append((entry >> 16, (entry >> 8) & 0xFF, (entry & 0xFF) // 8))
            else:
                mapping.append((0, 0, (entry & 0xFF) // 8))
        comm = self.node.object_dictionary[comm_index]
        subs = set() if isinstance(comm, canopen.objectdictionary.ODVariable) else set(comm.subindices)

        def sub_or(s: int, default: int) -> int:
            return self.value(comm_index, s) if s in subs else default

        return PdoParams(comm_index, self.value(comm_index, 1), sub_or(2, 255), sub_or(3, 0), sub_or(5, 0),
                         tuple(mapping), sub_or(6, 0) if comm_index >= 0x1800 else 0)

    # -- errors -----------------------------------------------------------------------------------

    def note_emcy(self, error_code: int, register: int) -> None:
        """An EMCY this device sends: the error register 0x1001 and (not for the error reset,
        code 0) the history 0x1003, newest first."""
        with self.lock:
            self.put(0x1001, 0, bytes([register & 0xFF]))
            if error_code == 0 or 0x1003 not in self.node.object_dictionary:
                return
            n = min(self.value(0x1003, 0), _HISTORY_MAX - 1)
            for sub in range(n, 0, -1):
                self.put(0x1003, sub + 1, self.raw(0x1003, sub))
            self.put(0x1003, 1, (error_code & 0xFFFF).to_bytes(4, "little"))
            self.put(0x1003, 0, bytes([n + 1]))

    def send_emcy(self, error_code: int, register: int = 0x01, manufacturer: bytes = b"") -> None:
        """Send an emergency message (0x80 + node ID), keeping 0x1001 and 0x1003."""
        self.note_emcy(error_code, register)
        self.node.emcy.send(error_code, register, manufacturer)

    def stop(self) -> None:
        """Stop the package's heartbeat timer (the node stays on its network)."""
        self.node.nmt.stop_heartbeat()

    # -- SDO download checks --------------------------------------------------------------------

    @staticmethod
    def _on_read(index: int, subindex: int, od) -> int | None:  # noqa: ARG004
        """0x1010/0x1011 read what the device can do (CiA 301), whatever signature was written:
        it stores nothing (0), it restores the defaults (1)."""
        if subindex and index in (0x1010, 0x1011):
            return 0 if index == 0x1010 else 1
        return None

    def _on_write(self, index: int, subindex: int, od, data: bytes) -> None:
        code = self.refuse.get((index, subindex))
        if code is not None:
            raise SdoAbortedError(code)
        value = int(od.decode_raw(data)) if od.data_type in canopen.objectdictionary.INTEGER_TYPES else 0
        if index in _PDO_PARAMS:
            self._check_pdo_write(index, subindex, value)
        else:
            code = _refused(index, subindex, value)
            if code:
                raise SdoAbortedError(code)
        if self.device == "valve" and index in _VALVE_MODES and value not in _VALVE_MODES[index]:
            raise SdoAbortedError(ABORT_VALUE_RANGE)
        if index == 0x1003:  # 0 clears the history
            for sub in list(self.node.data_store.get(0x1003, {})):
                del self.node.data_store[0x1003][sub]
        if index in _PDO_PARAMS or index in (0x1007, 0x1016, 0x1017, 0x1019, 0x1029):
            self.generation += 1
        self.writes.append((index, subindex, value))

    def _check_pdo_write(self, index: int, subindex: int, value: int) -> None:
        is_mapping = (index & 0x0200) != 0
        comm = index & ~0x0200
        if comm not in self.node.object_dictionary:
            return
        pdo_valid = not self.value(comm, 1) & _COB_ID_INVALID
        if not is_mapping:
            if subindex == 1 and pdo_valid and not value & _COB_ID_INVALID \
                    and (value & 0x1FFFFFFF) != (self.value(comm, 1) & 0x1FFFFFFF):
                raise SdoAbortedError(ABORT_VALUE_RANGE)  # bits 0..29 only while the PDO does not exist
            if subindex == 1 and not value & _COB_ID_INVALID and (value & 0x7FF) in _RESTRICTED_COB_IDS:
                raise SdoAbortedError(ABORT_VALUE_RANGE)  # a COB-ID that NMT, SYNC or heartbeats own
            if subindex == 2 and 241 <= value <= 251:
                raise SdoAbortedError(ABORT_VALUE_RANGE)
            if subindex == 6 and index >= 0x1800 and (pdo_valid or value > 240):
                raise SdoAbortedError(ABORT_VALUE_RANGE)  # SYNC start value: only while invalid, 0..240
            return
        if pdo_valid:
            raise SdoAbortedError(ABORT_PARAMETER_INCOMPATIBLE)  # the mapping only while the PDO is invalid
        if subindex == 0:
            if value > 8:
                raise SdoAbortedError(ABORT_PDO_LENGTH)
            bits = 0
            for sub in range(1, value + 1):
                bits += self.value(index, sub) & 0xFF
            if bits > 64:
                raise SdoAbortedError(ABORT_PDO_LENGTH)
            return
        if self.value(index, 0) != 0:
            raise SdoAbortedError(ABORT_PARAMETER_INCOMPATIBLE)  # disable the mapping (count 0) first
        target, target_sub, length = value >> 16, (value >> 8) & 0xFF, value & 0xFF
        if length % 8 or length == 0:
            raise SdoAbortedError(ABORT_NOT_MAPPABLE)  # this device maps whole bytes (Granularity=8)
        if 1 <= target <= 7:
            return  # a dummy entry (CiA 301 data types 1..7), if the EDS allows it
        od = self.node.object_dictionary
        try:
            obj = od[target]
            var = obj if isinstance(obj, canopen.objectdictionary.ODVariable) else obj[target_sub]
        except KeyError:
            raise SdoAbortedError(ABORT_NOT_MAPPABLE) from None
        if not var.pdo_mappable or len(var) != length:
            raise SdoAbortedError(ABORT_NOT_MAPPABLE)
        receive = index < 0x1800
        if receive and not var.writable or not receive and not var.readable:
            raise SdoAbortedError(ABORT_NOT_MAPPABLE)
