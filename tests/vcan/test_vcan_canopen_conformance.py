"""The CANopen conformance suite on real SocketCAN: ``hydrarc-emulator`` (config/emulator-canopen.yaml,
lockstep) as its own OS process on vcan0, the ``canopen`` package as the master over python-can's
``socketcan`` -- the master of tests/test_canopen_conformance.py (``Master``), nothing of the
daemon's CANopen code.

The subset of that suite that a real bus changes: the kernel's frames between two processes (SDO
expedited and segmented and their aborts, SYNC without and with the counter of 0x1019 and of the
wrong length, each transmission type, a remote frame, a PDO moved to another COB-ID, NMT and
heartbeats, EMCY), none of the emulator's internals. What the in-process suite reads from the
emulator's objects is read here from the bus, and every wait is for a frame that the awaited
event causes, in an order the emulator's sockets keep (a generous ceiling, never a sleep):

* an NMT command has been taken when an SDO answer of a node comes after it -- the emulator's
  NMT slave and SDO server are one thread reading one socket in order;
* a SYNC has been served when the transducer's TPDO of type 1 (the witness) has come: the
  emulator sends each SYNC's TPDOs from one thread, one socket, valve, encoder, transducer, so
  the other devices' TPDOs of that SYNC have come before it (SocketCAN keeps a socket's order);
* a heartbeat sent after a state change says the state (the PDO thread sends both).

One emulator process serves the module; each test starts from NMT reset node of all three
(their defaults restored, three boot-up messages). ``HYDRARC_VCAN_CONFORMANCE_BUS`` =
``udp_multicast:<group>`` runs the same tests over python-can's UDP multicast instead
(development on a kernel without CAN, inside ``unshare -n`` with only ``lo``: nothing leaves
the machine).
"""

from __future__ import annotations

import contextlib
import os
import signal
import struct
import sys

import can
import pytest

import vcan_harness as h

sys.path.insert(0, str(h.REPO / "tests"))
conf = pytest.importorskip("test_canopen_conformance")  # the suite's Master (and canopen itself)

import canopen  # noqa: E402

from hydrarc.profiles.canopen.enums import Cia408State  # noqa: E402

_OTHER_BUS = os.environ.get("HYDRARC_VCAN_CONFORMANCE_BUS", "")
INTERFACE, CHANNEL = _OTHER_BUS.split(":", 1) if _OTHER_BUS else ("socketcan", h.CHANNEL)

pytestmark = [pytest.mark.vcan] + ([] if _OTHER_BUS else [h.requires_vcan])

IDS = conf.IDS
TPDO1 = {d: 0x180 + i for d, i in IDS.items()}
EMCY = {d: 0x80 + i for d, i in IDS.items()}
HB = {d: 0x700 + i for d, i in IDS.items()}
WITNESS = "pressure"
CEILING_S = h.wall(30.0)


def wait_for(predicate, what: str, ceiling_s: float = CEILING_S) -> None:
    conf.wait_for(predicate, what, ceiling_s)


@pytest.fixture(scope="module")
def emulator(tmp_path_factory):
    """The master on the bus first (it sees the boot-up), then ``hydrarc-emulator`` as a process."""
    workdir = tmp_path_factory.mktemp("canopen-conformance")
    # lockstep, and no silent-bus timers: between two SYNCs of a test the devices' time stands still
    cfg = h.emulator_config(workdir, {"bus": {"interface": INTERFACE, "channel": CHANNEL},
                                      "timing": {"lockstep_wall_timeout_s": 3600.0}},
                            base="emulator-canopen.yaml")
    master = conf.Master(CHANNEL, interface=INTERFACE, sdo_timeout_s=h.wall(10.0))
    proc = h.Proc("hydrarc-emulator", h.loop_argv([h.BIN / "hydrarc-emulator", "--config", cfg]), workdir).start()
    try:
        wait_for(lambda: all(b"\x00" in master.frames[HB[d]] for d in IDS) or not proc.running,
                 "the boot-up messages of the three devices", h.wall(h.PROCESS_START_S) + h.wall(10.0))
        assert proc.running, f"hydrarc-emulator exited {proc.returncode}: {proc.stderr_tail()}"
        yield master, proc
    finally:
        master.close()
        rc = proc.stop(signal.SIGTERM, timeout_s=h.wall(10.0))
    assert rc == 0, proc.stderr_tail()


@pytest.fixture()
def bench(emulator):
    """The devices as after power-on: NMT reset node of all, the three boot-ups, each answering SDO."""
    master, proc = emulator
    master.clear()
    master.sync_counter = 0
    master.nmt(0x81)
    wait_for(lambda: all(b"\x00" in master.frames[HB[d]] for d in IDS), "the boot-up messages")
    for device in IDS:
        assert master.sdo(device, 0x1000).raw      # PRE-OPERATIONAL: the SDO server answers
    master.clear()
    yield master
    assert proc.running, f"hydrarc-emulator exited {proc.returncode}: {proc.stderr_tail()}"


def sdo_barrier(master, *devices: str) -> None:
    """Every NMT command sent before has been taken by the emulator (one thread: NMT, then SDO)."""
    for device in devices:
        _ = master.sdo(device, 0x1000).raw


def start(master, *devices: str) -> None:
    for device in devices:
        master.nmt(0x01, IDS[device])
    sdo_barrier(master, *devices)


def syncs(master, n: int, counter: bool = False, overflow: int = 240) -> None:
    """``n`` SYNCs, each waited for until the witness (OPERATIONAL, type 1) has sent its TPDO."""
    for _ in range(n):
        seen = master.count(TPDO1[WITNESS])
        if counter:
            master.sync_counter = master.sync_counter % overflow + 1
        master.net.sync.transmit(master.sync_counter if counter else None)
        wait_for(lambda s=seen: master.count(TPDO1[WITNESS]) > s, "the witness's TPDO of the SYNC")


def cyclic(master, *devices: str, n: int = 1) -> None:
    for device in devices:
        master.sdo(device, 0x1800, 2).raw = n


@contextlib.contextmanager
def aborted(code: int):
    """The SDO transfer inside is aborted by the device with ``code``."""
    with pytest.raises(canopen.SdoAbortedError) as exc:
        yield
    assert exc.value.code == code, hex(exc.value.code)


# -- SDO ------------------------------------------------------------------------------------------

def test_boot_up_and_sdo_expedited_segmented_and_the_abort_codes(bench):
    master = bench
    for device, device_type in (("valve", 0x00000198), ("encoder", 0x00080196), ("pressure", 0x00020194)):
        assert master.sdo(device, 0x1000).raw == device_type                 # expedited upload
        assert "hydrarc" in master.sdo(device, 0x1008).raw                  # segmented upload
        assert master.sdo(device, 0x1019).raw == 0 and master.sdo(device, 0x1005).raw == 0x80
    master.sdo("valve", 0x1017).raw = 250                                    # expedited download
    assert master.sdo("valve", 0x1017).raw == 250
    with aborted(0x06020000):
        master.nodes["encoder"].sdo.upload(0x2000, 0)                        # no such object
    with aborted(0x06090030):
        master.sdo("encoder", 0x1019).raw = 1                                # reserved overflow value
    with aborted(0x06040043):
        master.sdo("encoder", 0x1A00, 0).raw = 0                             # mapping of a valid PDO
    with aborted(0x08000020):
        master.sdo("pressure", 0x1010, 1).raw = 0x65766173                   # nothing can be stored
    with aborted(0x06090030):
        master.sdo("valve", 0x6043).raw = 1                                  # a control mode it lacks


# -- SYNC and the PDOs ----------------------------------------------------------------------------

def test_a_sync_without_counter_gets_every_devices_tpdo_and_each_equals_the_sdo_read(bench):
    master = bench
    cyclic(master, *IDS)
    start(master, *IDS)
    for k in range(1, 6):
        syncs(master, 1)   # DLC 0: what a master without 0x1019 (canopen's sync.start) sends
        assert [master.count(TPDO1[d]) for d in IDS] == [k, k, k]
        # SYNC paused and its TPDOs in: the object dictionary holds what they carry (it changes
        # only at a SYNC), a strict barrier
        v, e, p = master.last(TPDO1["valve"]), master.last(TPDO1["encoder"]), master.last(TPDO1["pressure"])
        assert struct.unpack("<Hh", v) == (master.sdo("valve", 0x6041).raw, master.sdo("valve", 0x6301, 1).raw)
        assert struct.unpack("<ih", e) == (master.sdo("encoder", 0x6004).raw, master.sdo("encoder", 0x6030, 1).raw)
        assert struct.unpack("<hhh", p) == tuple(master.sdo("pressure", 0x7130, s).raw for s in (1, 2, 3))
    assert master.sdo("pressure", 0x7130, 3).raw > 1000      # the supply pressure [kPa], not the EDS default


def test_the_sync_counter_of_0x1019_its_overflow_and_a_sync_of_the_wrong_length(bench):
    master = bench
    cyclic(master, "encoder", "pressure")
    for device in IDS:
        master.sdo(device, 0x1019).raw = 16
    start(master, "encoder", "pressure")
    syncs(master, 20, counter=True, overflow=16)            # 1..16, 1..4
    assert master.count(TPDO1["encoder"]) == 20
    assert all(master.count(EMCY[d]) == 0 for d in IDS)
    master.net.sync.transmit(None)                          # DLC 0 while 0x1019 = 16: no SYNC, EMCY 0x8240
    wait_for(lambda: all(master.count(EMCY[d]) == 1 for d in IDS), "EMCY 0x8240 of all three")
    for device in IDS:
        assert struct.unpack_from("<HB", master.last(EMCY[device])) == (0x8240, 0x11)
    syncs(master, 1, counter=True, overflow=16)             # the next good SYNC: one TPDO each
    assert master.count(TPDO1["encoder"]) == 21 and master.count(TPDO1["pressure"]) == 21
    assert master.sdo("encoder", 0x1003, 1).raw == 0x8240 and master.sdo("encoder", 0x1001).raw == 0x11


def test_sync_start_value_first_at_that_counter_then_every_nth(bench):
    master = bench
    master.sdo("encoder", 0x1800, 1).raw = 0x800001A0       # written only while the PDO is invalid
    master.sdo("encoder", 0x1800, 2).raw = 4
    master.sdo("encoder", 0x1800, 6).raw = 7
    master.sdo("encoder", 0x1800, 1).raw = 0x1A0
    cyclic(master, "pressure")
    for device in ("encoder", "pressure"):
        master.sdo(device, 0x1019).raw = 20
    start(master, "encoder", "pressure")
    sent_at = []
    for k in range(1, 41):
        n = master.count(TPDO1["encoder"])
        syncs(master, 1, counter=True, overflow=20)
        if master.count(TPDO1["encoder"]) > n:
            sent_at.append((k - 1) % 20 + 1)
    assert sent_at == [7, 11, 15, 19, 3, 7, 11, 15, 19]


def test_every_nth_sync_acyclic_and_a_remote_frame(bench):
    master = bench
    cyclic(master, "encoder", n=4)
    cyclic(master, "valve", n=0)                            # acyclic synchronous: at a SYNC, on change
    cyclic(master, "pressure")
    start(master, *IDS)
    syncs(master, 20)
    assert master.count(TPDO1["encoder"]) == 5
    payloads = master.frames[TPDO1["valve"]]
    assert 1 <= len(payloads) <= 20 and all(a != b for a, b in zip(payloads, payloads[1:], strict=False))
    # type 253: on a remote frame only, the current values (CiA 301)
    master.nmt(0x80, IDS["encoder"])
    sdo_barrier(master, "encoder")
    cyclic(master, "encoder", n=253)
    start(master, "encoder")
    syncs(master, 3)
    assert master.count(TPDO1["encoder"]) == 5
    master.net.bus.send(can.Message(arbitration_id=TPDO1["encoder"], is_remote_frame=True, dlc=6,
                                    is_extended_id=False))
    wait_for(lambda: master.count(TPDO1["encoder"]) == 6, "the TPDO answering the remote frame")
    assert struct.unpack("<ih", master.last(TPDO1["encoder"])) == (master.sdo("encoder", 0x6004).raw,
                                                                  master.sdo("encoder", 0x6030, 1).raw)


def test_pdo_mapping_and_cob_id_changed_by_the_cia301_procedure(bench):
    master = bench
    enc = lambda i, s=0: master.sdo("encoder", i, s)  # noqa: E731
    enc(0x1800, 1).raw = 0x800001A0                  # 1. invalid
    enc(0x1A00, 0).raw = 0                           # 2. count 0
    enc(0x1A00, 1).raw = 0x60300110                  # 3. the speed only
    with aborted(0x06040041):
        enc(0x1A00, 2).raw = 0x60420008              # no such object
    enc(0x1A00, 0).raw = 1                           # 4. count 1
    enc(0x1800, 2).raw = 1
    enc(0x1800, 1).raw = 0x2A0                       # 5. valid, on another COB-ID
    master.net.subscribe(0x2A0, master._seen)
    cyclic(master, "pressure")
    start(master, "encoder", "pressure")
    syncs(master, 3)
    assert master.count(0x2A0) == 3 and master.count(TPDO1["encoder"]) == 0
    frame = master.last(0x2A0)
    assert len(frame) == 2 and struct.unpack("<h", frame)[0] == enc(0x6030, 1).raw


# -- NMT, heartbeat, EMCY -------------------------------------------------------------------------

def test_nmt_stopped_and_preoperational_send_no_pdo_and_resets_restore_defaults(bench):
    master = bench
    cyclic(master, "encoder", "pressure")
    start(master, "encoder", "pressure")
    syncs(master, 2)
    master.nmt(0x02, IDS["encoder"])
    sdo_barrier(master, "pressure")                  # taken before this answer
    syncs(master, 3)
    assert master.count(TPDO1["encoder"]) == 2
    master.nmt(0x80, IDS["encoder"])
    sdo_barrier(master, "encoder")                   # PRE-OPERATIONAL: its SDO server answers again
    syncs(master, 3)
    assert master.count(TPDO1["encoder"]) == 2 and master.count(TPDO1["pressure"]) == 8
    master.sdo("valve", 0x1017).raw = 7
    master.sdo("valve", 0x6300, 1).raw = 1000        # an application object
    for command, setpoint in ((0x82, 1000), (0x81, 0)):   # reset communication, then reset node
        master.sdo("valve", 0x1017).raw = 7
        master.clear()
        master.nmt(command, IDS["valve"])
        wait_for(lambda: b"\x00" in master.frames[HB["valve"]], "the valve's boot-up")
        assert master.sdo("valve", 0x1017).raw == 0              # a communication object: its default
        assert master.sdo("valve", 0x6300, 1).raw == setpoint    # an application object: kept by 0x82


def test_heartbeat_producer_consumer_emcy_history_and_error_behaviour(bench):
    master = bench
    cyclic(master, "valve", "pressure")
    master.sdo("valve", 0x1016, 1).raw = (5 << 16) | 20     # watch node 5 for 20 ms
    master.sdo("valve", 0x1029, 1).raw = 2                  # on a communication error: STOPPED
    master.sdo("valve", 0x1017).raw = 10                    # 10 ms = 10 SYNCs (lockstep)
    start(master, "valve", "pressure")
    syncs(master, 1)
    master.net.send_message(0x705, b"\x05")                 # node 5's one heartbeat arms the consumer
    syncs(master, 40)
    wait_for(lambda: master.count(EMCY["valve"]) >= 1, "EMCY 0x8130 of the valve")
    assert struct.unpack_from("<H", master.frames[EMCY["valve"]][0])[0] == 0x8130
    syncs(master, 12)                                        # a heartbeat after the stop
    beats = master.frames[HB["valve"]]
    assert b"\x05" in beats and beats[-1] == b"\x04", beats  # OPERATIONAL, then STOPPED (0x1029:01 = 2)
    assert 4 <= len(beats) <= 6, beats
    master.nmt(0x80, IDS["valve"])
    sdo_barrier(master, "valve")
    assert master.sdo("valve", 0x1003, 0).raw == 1 and master.sdo("valve", 0x1003, 1).raw == 0x8130
    assert master.sdo("valve", 0x6041).raw & 0xF == Cia408State.FAULT_DISABLED


def test_canopens_own_sync_producer_alone_then_nmt_stopped_silences_the_tpdos(bench):
    """``network.sync.start(0.001)`` (on SocketCAN the kernel's broadcast manager sends it) and
    ``network.nmt.state = 'STOPPED'``: the heartbeats say STOPPED, then no TPDO for 20 more."""
    master = bench
    cyclic(master, *IDS)
    for device in IDS:
        master.sdo(device, 0x1017).raw = 5
    master.net.nmt.state = "OPERATIONAL"
    sdo_barrier(master, *IDS)
    master.net.sync.start(0.001)
    try:
        wait_for(lambda: all(master.count(TPDO1[d]) >= 10 for d in IDS), "TPDOs of all three")
        master.net.nmt.state = "STOPPED"
        # a heartbeat STOPPED is sent by the PDO thread after the stop: every TPDO before it is in
        wait_for(lambda: all(master.frames[HB[d]] and master.frames[HB[d]][-1] == b"\x04" for d in IDS),
                 "heartbeats STOPPED")
        counts = {d: master.count(TPDO1[d]) for d in IDS}
        beats = {d: len(master.frames[HB[d]]) for d in IDS}
        wait_for(lambda: all(len(master.frames[HB[d]]) >= beats[d] + 4 for d in IDS), "20 more SYNCs served")
        assert {d: master.count(TPDO1[d]) - counts[d] for d in IDS} == {d: 0 for d in IDS}
    finally:
        master.net.sync.stop()
