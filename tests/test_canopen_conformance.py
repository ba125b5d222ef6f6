"""CiA 301 / 408 / 406 / 404 conformance of the emulated CANopen devices, against a master that is
not ours: the ``canopen`` package's own ``Network``, ``RemoteNode`` (SDO client, NMT master,
SYNC producer) on python-can's in-process ``virtual`` bus, the emulator (``InProcessRig``: the
slaves and the plant, served from their own thread) on the same channel. Nothing of the daemon's
CANopen code is used.

The emulator runs lockstep: one period of plant time per SYNC, so heartbeat times are counted
in SYNCs of 1 ms. Each step waits for what it caused (a frame, a state), with a generous
ceiling, never for a time.

Sources of the rules checked: CiA 301 v4.2 (NMT 7.3.2, SYNC 7.2.5 and 0x1019, PDO 7.2.2 and the
mapping procedure of 0x1600/0x1A00, heartbeat 7.2.8.3.2, EMCY 7.2.7, 0x1003, 0x1010/0x1011,
0x1029); the vendor manuals cited in docs/canopen.md for the profile objects.
"""

from __future__ import annotations

import dataclasses
import itertools
import struct
import threading
import time
from collections import defaultdict

import can
import pytest

canopen = pytest.importorskip("canopen")

from hydrarc.emulator.config import load_emulator_config  # noqa: E402
from hydrarc.profiles.canopen import load_contract  # noqa: E402
from hydrarc.profiles.canopen.config import DEVICE_EDS  # noqa: E402
from hydrarc.profiles.canopen.emulated import InProcessRig  # noqa: E402
from hydrarc.profiles.canopen.enums import Cia408State, NmtState  # noqa: E402

CONTRACT = load_contract()
IDS = {"valve": 16, "encoder": 32, "pressure": 48}
_channels = itertools.count()
CEILING_S = 30.0


def wait_for(predicate, what: str, ceiling_s: float = CEILING_S) -> None:
    deadline = time.monotonic() + ceiling_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"not within {ceiling_s:g} s: {what}")
        time.sleep(0.001)


class Master:
    """The ``canopen`` package as the master, and the frames it has seen, by COB-ID.

    ``interface``: python-can's ``virtual`` (in process; :meth:`barrier` available) or another
    (``socketcan`` in the VM stage, tests/vcan/test_vcan_canopen_conformance.py), every
    ``can.Bus`` argument explicit; ``sdo_timeout_s``: the SDO client's response ceiling."""

    def __init__(self, channel: str, interface: str = "virtual", sdo_timeout_s: float = CEILING_S) -> None:
        bus = can.Bus(interface=interface, channel=channel, receive_own_messages=False, ignore_config=True)
        self.net = canopen.Network(bus)
        self.net.connect()
        self.frames: dict[int, list[bytes]] = defaultdict(list)
        self._lock = threading.Lock()
        self.nodes = {}
        # the barrier: a frame sent after the emulator's answers reaches the master after them
        # (python-can's virtual bus delivers at send time, in order; a real bus promises no such thing)
        self._aux = can.Bus(interface="virtual", channel=channel, receive_own_messages=False,
                            ignore_config=True) if interface == "virtual" else None
        self._barriers = 0
        self.sync_counter = 0  # the counter of the last SYNC sent with one
        self.net.subscribe(0x7FF, self._seen)
        for device, node_id in IDS.items():
            node = canopen.RemoteNode(node_id, canopen.import_od(str(DEVICE_EDS[device]), node_id))
            node.sdo.RESPONSE_TIMEOUT = sdo_timeout_s
            self.net.add_node(node)
            self.nodes[device] = node
            for cob in (0x180 + node_id, 0x280 + node_id, 0x80 + node_id, 0x700 + node_id):
                self.net.subscribe(cob, self._seen)

    def _seen(self, can_id: int, data, timestamp) -> None:  # noqa: ARG002
        with self._lock:
            self.frames[can_id].append(bytes(data))

    def barrier(self) -> None:
        """Every frame sent before now has reached the master's callbacks (virtual bus only)."""
        assert self._aux is not None, "no barrier on a real bus: wait for a frame sent after"
        self._barriers += 1
        self._aux.send(can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False))
        n = self._barriers
        wait_for(lambda: self.count(0x7FF) >= n, "the barrier frame")

    def close(self) -> None:
        if self._aux is not None:
            self._aux.shutdown()
        self.net.disconnect()

    def count(self, cob: int) -> int:
        with self._lock:
            return len(self.frames[cob])

    def last(self, cob: int) -> bytes:
        with self._lock:
            return self.frames[cob][-1]

    def clear(self) -> None:
        with self._lock:
            barriers = self.frames.get(0x7FF, [])
            self.frames.clear()
            self.frames[0x7FF] = barriers

    def sdo(self, device: str, index: int, sub: int = 0):
        obj = self.nodes[device].sdo[index]
        return obj if isinstance(obj, canopen.sdo.SdoVariable) else obj[sub]

    def nmt(self, command: int, node_id: int = 0) -> None:
        self.net.send_message(0, bytes((command, node_id)))


@pytest.fixture()
def bench():
    """(master, emulator) on a fresh virtual channel; the emulator lockstep, its slaves booted."""
    channel = f"test-canopen-conformance-{next(_channels)}"
    cfg = load_emulator_config("config/emulator-canopen.yaml", interface="virtual", channel=channel,
                               timing="lockstep")
    # a loaded machine may pause between two SYNCs: no silent-bus (wall-clock) timers in between
    cfg = dataclasses.replace(cfg, timing=dataclasses.replace(cfg.timing, lockstep_wall_timeout_s=3600.0))
    master = Master(channel)
    rig = InProcessRig(cfg, CONTRACT, cfg.devices.canopen.devices_config())
    rig.start()
    try:
        yield master, rig
    finally:
        rig.stop()
        master.close()


def state(rig, device: str) -> NmtState:
    return rig.node.slaves[device].state


def start(master: Master, rig, node_id: int = 0) -> None:
    master.nmt(0x01, node_id)
    devices = [d for d, i in IDS.items() if node_id in (0, i)]
    wait_for(lambda: all(state(rig, d) == NmtState.OPERATIONAL for d in devices), "NMT start")


def syncs(master: Master, rig, n: int, counter: bool = False, overflow: int = 240) -> None:
    """``n`` SYNCs (DLC 0 unless ``counter``: the master's counter, on from its last SYNC, 1 ..
    ``overflow``), each waited for until the emulator took (or refused) it."""
    for _ in range(n):
        served = rig.node.syncs_served
        ignored = rig.node.ignored_syncs
        bad = rig.node.bad_syncs
        if counter:
            master.sync_counter = master.sync_counter % overflow + 1
        master.net.sync.transmit(master.sync_counter if counter else None)
        wait_for(lambda s=served, i=ignored, b=bad: rig.node.syncs_served > s or rig.node.ignored_syncs > i
                 or rig.node.bad_syncs > b, "the SYNC served (or refused)")
    master.barrier()


def set_cyclic(master: Master, device: str, n: int = 1) -> None:
    master.sdo(device, 0x1800, 2).raw = n


# -- SYNC -----------------------------------------------------------------------------------------

def test_a_sync_without_counter_gets_every_devices_tpdo(bench):
    master, rig = bench
    for device in IDS:
        set_cyclic(master, device)
    start(master, rig)
    syncs(master, rig, 3)   # DLC 0, what CiA 301 sends with 0x1019 = 0 and canopen's sync.start()
    for node_id in IDS.values():
        assert master.count(0x180 + node_id) == 3, hex(0x180 + node_id)


def test_sync_with_counter_and_its_overflow_and_a_bad_sync_length(bench):
    master, rig = bench
    set_cyclic(master, "encoder")
    for device in IDS:                     # a master that sends the counter says so first (0x1019)
        master.sdo(device, 0x1019).raw = 240
    start(master, rig, IDS["encoder"])
    syncs(master, rig, 245, counter=True)  # 1..240, then 1..5 again
    assert master.count(0x1A0) == 245
    master.net.send_message(0x80, b"\x01\x02")   # DLC 2: no SYNC (CiA 301), EMCY 0x8240 once
    master.net.send_message(0x80, b"\xf5")       # counter 245 > 240: no SYNC either
    wait_for(lambda: rig.node.bad_syncs == 2, "both bad SYNCs seen")
    master.barrier()
    assert master.count(0x1A0) == 245
    assert master.count(0xA0) == 1, "EMCY 0x8240"
    assert struct.unpack_from("<HB", master.last(0xA0)) == (0x8240, 0x11)
    assert master.sdo("encoder", 0x1003, 1).raw == 0x8240 and master.sdo("encoder", 0x1001).raw == 0x11


def test_a_sync_whose_length_disagrees_with_0x1019_is_no_sync_and_an_emcy_8240(bench):
    """CiA 301 §7.2.5 (and CANopenNode's CO_SYNC.c): 0x1019 = 0, a SYNC has no data; 0x1019 =
    2..240, one byte, the counter. The other length is refused by that device alone."""
    master, rig = bench
    for device in IDS:
        set_cyclic(master, device)
    master.sdo("encoder", 0x1019).raw = 16        # the encoder expects the counter 1..16
    start(master, rig)
    syncs(master, rig, 3)                         # DLC 0: valve and transducer take it, the encoder not
    assert (master.count(0x190), master.count(0x1A0), master.count(0x1B0)) == (3, 0, 3)
    assert master.count(0xA0) == 1 and master.count(0x90) == master.count(0xB0) == 0   # once, until a good one
    assert struct.unpack_from("<HB", master.last(0xA0)) == (0x8240, 0x11)
    syncs(master, rig, 20, counter=True)          # counter 1..20: now only the encoder takes them
    assert (master.count(0x190), master.count(0x1A0), master.count(0x1B0)) == (3, 16, 3)  # 17..20 > 16
    assert master.count(0x90) == master.count(0xB0) == 1 and master.count(0xA0) == 2
    assert all(struct.unpack_from("<H", master.last(cob))[0] == 0x8240 for cob in (0x90, 0xA0, 0xB0))
    # an SDO write of 0x1019 takes effect at once: back to no counter
    master.sdo("encoder", 0x1019).raw = 0
    syncs(master, rig, 2)
    assert (master.count(0x190), master.count(0x1A0), master.count(0x1B0)) == (5, 18, 5)


def test_sync_start_value_first_tpdo_at_that_counter_then_every_nth(bench):
    """CiA 301 0x18xx:06: with a counter SYNC (0x1019 > 0) a TPDO of type n is first sent at the
    SYNC whose counter equals the start value, then every n-th SYNC; 0 or no counter: not used.
    Written only while the PDO is invalid (else 0x06090030), 0..240."""
    master, rig = bench
    enc = lambda i, s=0: master.sdo("encoder", i, s)  # noqa: E731
    with pytest.raises(canopen.SdoAbortedError) as exc:
        enc(0x1800, 6).raw = 3                       # the PDO exists
    assert exc.value.code == 0x06090030
    enc(0x1800, 1).raw = 0x800001A0
    with pytest.raises(canopen.SdoAbortedError) as exc:
        enc(0x1800, 6).raw = 241
    assert exc.value.code == 0x06090030
    enc(0x1800, 2).raw = 4
    enc(0x1800, 6).raw = 7
    enc(0x1800, 1).raw = 0x1A0
    assert enc(0x1800, 6).raw == 7 and enc(0x1800, 0).raw == 6
    set_cyclic(master, "pressure")
    for device in ("encoder", "pressure"):
        master.sdo(device, 0x1019).raw = 20
    start(master, rig)
    sent_at = []
    for k in range(1, 41):                           # counters 1..20, 1..20
        n = master.count(0x1A0)
        syncs(master, rig, 1, counter=True, overflow=20)
        if master.count(0x1A0) > n:
            sent_at.append((k - 1) % 20 + 1)
    # first at counter 7, then every 4th SYNC: 11, 15, 19, (20 wraps) 3, 7, ...
    assert sent_at == [7, 11, 15, 19, 3, 7, 11, 15, 19]
    # without a counter SYNC the start value is not used: every 4th SYNC from the start
    master.nmt(0x80, IDS["encoder"])
    wait_for(lambda: state(rig, "encoder") == NmtState.PRE_OPERATIONAL, "pre-operational")
    enc(0x1019).raw = 0
    master.sdo("pressure", 0x1019).raw = 0
    master.clear()
    start(master, rig, IDS["encoder"])
    syncs(master, rig, 8)
    assert master.count(0x1A0) == 2


def test_canopen_sync_producer_alone_makes_all_three_send_and_nmt_stopped_stops_them(bench):
    master, rig = bench
    for device in IDS:
        set_cyclic(master, device)
    master.net.nmt.state = "OPERATIONAL"
    wait_for(lambda: all(state(rig, d) == NmtState.OPERATIONAL for d in IDS), "NMT start")
    master.net.sync.start(0.001)
    try:
        wait_for(lambda: all(master.count(0x180 + i) >= 10 for i in IDS.values()), "TPDOs of all three")
        master.net.nmt.state = "STOPPED"
        wait_for(lambda: all(state(rig, d) == NmtState.STOPPED for d in IDS), "NMT stop")
        master.barrier()   # every TPDO sent before the stop has reached the master (a loaded
        cycles = rig.node.rig.cycles   # machine may leave several in its notifier's queue)
        counts = {i: master.count(0x180 + i) for i in IDS.values()}
        wait_for(lambda: rig.node.rig.cycles >= cycles + 20, "SYNCs go on")
        master.barrier()
        # a TPDO of the SYNC in flight when STOPPED was taken may still arrive; then none
        assert all(master.count(0x180 + i) <= counts[i] + 1 for i in IDS.values())
    finally:
        master.net.sync.stop()


# -- NMT ------------------------------------------------------------------------------------------

def test_a_node_sends_its_tpdos_whatever_the_others_state(bench):
    master, rig = bench
    set_cyclic(master, "encoder")
    set_cyclic(master, "pressure")
    start(master, rig, IDS["encoder"])
    syncs(master, rig, 4)
    assert master.count(0x1A0) == 4 and master.count(0x1B0) == 0 and master.count(0x190) == 0


def test_stopped_answers_nothing_but_nmt_preoperational_sdo_but_no_pdo(bench):
    master, rig = bench
    set_cyclic(master, "encoder")
    start(master, rig, IDS["encoder"])
    syncs(master, rig, 2)
    master.nmt(0x02, IDS["encoder"])
    wait_for(lambda: state(rig, "encoder") == NmtState.STOPPED, "stopped")
    syncs(master, rig, 3)
    assert master.count(0x1A0) == 2
    node = master.nodes["encoder"]
    node.sdo.RESPONSE_TIMEOUT = 0.3
    with pytest.raises(canopen.SdoCommunicationError):
        _ = master.sdo("encoder", 0x1017).raw      # STOPPED: the SDO server is silent
    assert rig.node.slaves["encoder"].sdo_ignored >= 1
    node.sdo.RESPONSE_TIMEOUT = CEILING_S
    master.nmt(0x80, IDS["encoder"])
    wait_for(lambda: state(rig, "encoder") == NmtState.PRE_OPERATIONAL, "pre-operational")
    assert master.sdo("encoder", 0x1800, 2).raw == 1
    syncs(master, rig, 3)
    assert master.count(0x1A0) == 2


@pytest.mark.parametrize("command", [0x81, 0x82])
def test_reset_node_and_communication_boot_up_and_restore_defaults(bench, command):
    master, rig = bench
    for device in IDS:
        master.sdo(device, 0x1017).raw = 7
    master.sdo("valve", 0x6300, 1).raw = 1000   # an application object: kept by reset communication
    start(master, rig)
    master.clear()
    master.nmt(command, IDS["valve"])
    # (the 7 ms heartbeats run on the wall clock before the first SYNC: one may come first)
    wait_for(lambda: b"\x00" in master.frames[0x710], "the boot-up message")
    wait_for(lambda: state(rig, "valve") == NmtState.PRE_OPERATIONAL, "pre-operational after the boot-up")
    assert master.sdo("valve", 0x1017).raw == 0                    # communication objects: defaults
    assert master.sdo("encoder", 0x1017).raw == 7                  # the other nodes untouched
    assert state(rig, "encoder") == NmtState.OPERATIONAL
    assert master.sdo("valve", 0x6300, 1).raw == (0 if command == 0x81 else 1000)
    master.nmt(0x01, IDS["valve"])   # and it starts again
    wait_for(lambda: state(rig, "valve") == NmtState.OPERATIONAL, "restarted")


def test_nmt_for_another_node_or_malformed_is_ignored(bench):
    master, rig = bench
    master.nmt(0x01, 99)
    master.net.send_message(0, b"\x01")          # DLC 1
    master.net.send_message(0, b"\x07\x00")      # no such command
    master.nmt(0x01, IDS["pressure"])
    wait_for(lambda: state(rig, "pressure") == NmtState.OPERATIONAL, "the pressure node started")
    assert state(rig, "valve") == NmtState.PRE_OPERATIONAL and state(rig, "encoder") == NmtState.PRE_OPERATIONAL


# -- heartbeat ------------------------------------------------------------------------------------

def test_heartbeat_producer_in_milliseconds_changed_at_run_time_with_the_nmt_state(bench):
    master, rig = bench
    master.sdo("encoder", 0x1017).raw = 0
    master.sdo("pressure", 0x1017).raw = 0
    start(master, rig, IDS["valve"])
    syncs(master, rig, 1)                        # the plant's clock starts: heartbeats on it from here
    master.sdo("valve", 0x1017).raw = 10         # 10 ms = 10 SYNCs of 1 ms (lockstep)
    master.clear()
    syncs(master, rig, 100)
    assert master.count(0x710) in (9, 10, 11) and set(master.frames[0x710]) == {b"\x05"}
    master.sdo("valve", 0x1017).raw = 25
    master.nmt(0x80, IDS["valve"])
    wait_for(lambda: state(rig, "valve") == NmtState.PRE_OPERATIONAL, "pre-operational")
    master.clear()
    syncs(master, rig, 100)
    assert master.count(0x710) in (3, 4, 5) and set(master.frames[0x710]) == {b"\x7f"}
    assert master.count(0x720) == 0 and master.count(0x730) == 0


def test_heartbeat_consumer_from_0x1016_with_the_emcy_history_and_error_behaviour(bench):
    master, rig = bench
    set_cyclic(master, "valve")
    master.sdo("valve", 0x1016, 1).raw = (5 << 16) | 20   # watch node 5 for 20 ms
    master.sdo("valve", 0x1029, 1).raw = 2                # communication error: STOPPED
    start(master, rig, IDS["valve"])
    syncs(master, rig, 1)
    master.net.send_message(0x705, b"\x05")               # node 5's first heartbeat arms the consumer
    wait_for(lambda: rig.node.rig.valve.last_heartbeat_ns is not None, "the consumer armed")
    syncs(master, rig, 40)
    wait_for(lambda: master.count(0x90) >= 1, "EMCY 0x8130")
    assert struct.unpack_from("<H", master.frames[0x90][0])[0] == 0x8130
    assert rig.node.rig.valve_state == Cia408State.FAULT_DISABLED
    wait_for(lambda: state(rig, "valve") == NmtState.STOPPED, "0x1029:01 = 2: STOPPED")
    master.nmt(0x80, IDS["valve"])
    wait_for(lambda: state(rig, "valve") == NmtState.PRE_OPERATIONAL, "pre-operational")
    assert master.sdo("valve", 0x1003, 0).raw == 1 and master.sdo("valve", 0x1003, 1).raw == 0x8130
    master.sdo("valve", 0x1003, 0).raw = 0               # clears the history
    assert master.sdo("valve", 0x1003, 0).raw == 0
    with pytest.raises(canopen.SdoAbortedError) as exc:
        master.sdo("valve", 0x1003, 0).raw = 1
    assert exc.value.code == 0x06090030


# -- PDOs -----------------------------------------------------------------------------------------

def test_every_tpdo_value_equals_the_sdo_read_of_the_mapped_object(bench):
    master, rig = bench
    for device in IDS:
        set_cyclic(master, device)
    start(master, rig)
    for k in range(1, 6):
        syncs(master, rig, 1)
        wait_for(lambda k=k: all(master.count(0x180 + i) == k for i in IDS.values()), "the TPDOs of this SYNC")
        v, e, p = master.last(0x190), master.last(0x1A0), master.last(0x1B0)
        assert struct.unpack("<Hh", v) == (master.sdo("valve", 0x6041).raw, master.sdo("valve", 0x6301, 1).raw)
        assert struct.unpack("<ih", e) == (master.sdo("encoder", 0x6004).raw, master.sdo("encoder", 0x6030, 1).raw)
        assert struct.unpack("<hhh", p) == tuple(master.sdo("pressure", 0x7130, s).raw for s in (1, 2, 3))
        assert master.sdo("pressure", 0x6130, 1).raw == pytest.approx(struct.unpack_from("<h", p)[0])
    assert master.sdo("pressure", 0x7130, 3).raw > 1000   # the supply pressure [kPa], not the EDS default 0


def test_sdo_writes_of_the_control_word_and_setpoint_drive_the_valve(bench):
    master, rig = bench
    start(master, rig, IDS["valve"])
    master.sdo("valve", 0x6040).raw = 0x0007        # D H M: ACTIVE (CiA 408 device control)
    master.sdo("valve", 0x6300, 1).raw = 1638       # 10 % of the rated spool stroke
    syncs(master, rig, 3)
    assert Cia408State(master.sdo("valve", 0x6041).raw & 0xF) == Cia408State.ACTIVE
    assert rig.node.rig.plant_input_a > 0.0
    master.sdo("valve", 0x6040).raw = 0x0001        # DISABLED: null spool
    syncs(master, rig, 1)
    assert rig.node.rig.plant_input_a == 0.0 and master.sdo("valve", 0x6041).raw & 0xF == Cia408State.DISABLED


def test_transmission_type_0_is_acyclic_synchronous_and_does_not_crash(bench):
    master, rig = bench
    set_cyclic(master, "valve", 0)
    start(master, rig, IDS["valve"])
    syncs(master, rig, 5)
    # the status (NOT_READY -> INIT ...) and the noisy spool: sent at a SYNC when changed
    assert 1 <= master.count(0x190) <= 5 and rig._thread.is_alive()
    n = master.count(0x190)
    payloads = master.frames[0x190]
    assert all(a != b for a, b in zip(payloads, payloads[1:], strict=False)), "type 0 sends only a change"
    assert n == len(payloads)


def test_cyclic_every_nth_sync_and_event_driven_with_event_timer(bench):
    master, rig = bench
    set_cyclic(master, "encoder", 4)
    master.sdo("pressure", 0x1800, 2).raw = 254
    master.sdo("pressure", 0x1800, 5).raw = 5   # event timer 5 ms
    start(master, rig)
    syncs(master, rig, 20)
    assert master.count(0x1A0) == 5
    assert master.count(0x1B0) >= 4              # on change (the transducer's noise) or every 5 ms


def test_pdo_mapping_and_cob_id_follow_the_cia301_procedure(bench):
    master, rig = bench
    enc = lambda i, s=0: master.sdo("encoder", i, s)  # noqa: E731
    with pytest.raises(canopen.SdoAbortedError) as exc:
        enc(0x1A00, 0).raw = 0                       # the PDO exists: its mapping is fixed
    assert exc.value.code == 0x06040043
    with pytest.raises(canopen.SdoAbortedError) as exc:
        enc(0x1800, 1).raw = 0x2A0                   # COB-ID bits 0..29 while it exists
    assert exc.value.code == 0x06090030
    enc(0x1800, 1).raw = 0x800001A0                  # 1. invalid
    with pytest.raises(canopen.SdoAbortedError) as exc:
        enc(0x1A00, 1).raw = 0x60300110              # entries only with the count 0
    assert exc.value.code == 0x06040043
    enc(0x1A00, 0).raw = 0                           # 2. count 0
    enc(0x1A00, 1).raw = 0x60300110                  # 3. the speed only
    with pytest.raises(canopen.SdoAbortedError) as exc:
        enc(0x1A00, 2).raw = 0x60420008              # no such object
    assert exc.value.code == 0x06040041
    with pytest.raises(canopen.SdoAbortedError) as exc:
        enc(0x1A00, 0).raw = 9
    assert exc.value.code == 0x06040042
    enc(0x1A00, 0).raw = 1                           # 4. count 1
    enc(0x1800, 2).raw = 1
    with pytest.raises(canopen.SdoAbortedError) as exc:
        enc(0x1800, 2).raw = 245                     # reserved transmission type
    assert exc.value.code == 0x06090030
    start(master, rig, IDS["encoder"])
    syncs(master, rig, 2)
    assert master.count(0x1A0) == 0                  # still invalid: not sent
    master.nmt(0x80, IDS["encoder"])
    wait_for(lambda: state(rig, "encoder") == NmtState.PRE_OPERATIONAL, "pre-operational")
    enc(0x1800, 1).raw = 0x2A0                       # 5. valid, on another COB-ID
    master.net.subscribe(0x2A0, master._seen)
    start(master, rig, IDS["encoder"])
    syncs(master, rig, 3)
    assert master.count(0x2A0) == 3 and master.count(0x1A0) == 0
    frame = master.last(0x2A0)
    assert len(frame) == 2 and struct.unpack("<h", frame)[0] == enc(0x6030, 1).raw


# -- object dictionary: what a generic master reads ---------------------------------------------

@pytest.mark.parametrize(("device", "device_type"), [("valve", 0x00000198), ("encoder", 0x00080196),
                                                     ("pressure", 0x00020194)])
def test_what_a_generic_master_reads_at_start_up(bench, device, device_type):
    master, _ = bench
    r = lambda i, s=0: master.sdo(device, i, s).raw  # noqa: E731
    assert r(0x1000) == device_type
    assert r(0x1018, 1) == 0 and r(0x1018, 2) in (404, 406, 408)
    assert "hydrarc" in master.sdo(device, 0x1008).raw   # segmented upload (longer than 4 bytes)
    assert master.sdo(device, 0x1009).raw and master.sdo(device, 0x100A).raw
    assert r(0x1005) == 0x80 and r(0x1019) == 0 and r(0x1003, 0) == 0
    assert r(0x1010, 1) == 0 and r(0x1011, 1) == 1 and r(0x1029, 1) == 1
    with pytest.raises(canopen.SdoAbortedError) as exc:
        master.sdo(device, 0x1010, 1).raw = 0x65766173   # "save": nothing can be stored here
    assert exc.value.code == 0x08000020
    master.sdo(device, 0x1011, 1).raw = 0x64616F6C        # "load": accepted
    assert r(0x1011, 1) == 1                              # and it still says what it can do
    with pytest.raises(canopen.SdoAbortedError) as exc:
        master.sdo(device, 0x1019).raw = 1
    assert exc.value.code == 0x06090030
    with pytest.raises(canopen.SdoAbortedError) as exc:
        master.nodes[device].sdo.download(0x2000, 0, b"\x01")
    assert exc.value.code == 0x06020000


def test_profile_objects_and_defaults_the_devices_accept(bench):
    master, _ = bench
    for index in (0x6042, 0x6043):   # the valve's own defaults written back are accepted
        var = master.sdo("valve", index)
        var.raw = var.od.default
    assert master.sdo("valve", 0x6043).raw == 2
    assert master.sdo("encoder", 0x6005, 1).raw == 1           # 1 nm per position count (0x6004)
    assert master.sdo("encoder", 0x6005, 2).raw == 20          # 20 um/s per speed count (0x6030)
    for sub in (1, 2, 3):
        assert master.sdo("pressure", 0x6131, sub).raw == 0x03220000   # kPa (CiA 303-2: prefix 10^3, Pa)
        assert master.sdo("pressure", 0x6132, sub).raw == 0
        assert master.sdo("pressure", 0x6110, sub).raw == 90
