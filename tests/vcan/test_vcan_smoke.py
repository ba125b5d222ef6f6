"""Smoke test of the stage itself: python-can's socketcan interface between two OS processes
on vcan0, a kernel receive filter, and candump recording the traffic.

Proves the plumbing every other test in this folder relies on, with nothing of hydrarc but
:func:`hydrarc.canbus.open_bus`.
"""

from __future__ import annotations

import sys

import pytest

import vcan_harness as h

pytestmark = [pytest.mark.vcan, h.requires_vcan]

FRAMES = 200
ID_WANTED, ID_OTHER = 0x7E0, 0x7E1  # outside the bus contract

SENDER = """
import sys, can
from hydrarc.canbus import BusConfig, open_bus
bus = open_bus(BusConfig(interface="socketcan", channel=sys.argv[1]))
n = int(sys.argv[2])
for i in range(n):
    for fid in (0x7E0, 0x7E1):
        bus.send(can.Message(arbitration_id=fid, is_extended_id=False, data=[i & 0xFF, i >> 8, fid & 0xFF]))
bus.shutdown()
"""


def test_socketcan_between_processes_with_kernel_filter_and_candump(workdir):
    import can

    from hydrarc.canbus import BusConfig, open_bus

    dump = h.Candump(workdir, workdir / "smoke.log").start()
    rx = open_bus(BusConfig(interface="socketcan", channel=h.CHANNEL),
                  can_filters=[{"can_id": ID_WANTED, "can_mask": 0x7FF, "extended": False}])
    try:
        sender = h.Proc("sender", [sys.executable, "-c", SENDER, h.CHANNEL, FRAMES], workdir).start()
        received = []
        while len(received) < FRAMES:
            msg = rx.recv(timeout=h.wall(h.PROCESS_START_S))
            assert msg is not None, f"received {len(received)} of {FRAMES}; sender: {sender.stderr_tail()}"
            received.append(msg)
        assert sender.wait(h.wall(30.0)) == 0, sender.stderr_tail()
        late = rx.recv(timeout=0.2)
    finally:
        rx.shutdown()
        dump.stop()

    # the kernel filter let only ID_WANTED through, every frame in order
    assert late is None or late.arbitration_id == ID_WANTED
    assert {m.arbitration_id for m in received} == {ID_WANTED}
    assert [m.data[0] | m.data[1] << 8 for m in received] == list(range(FRAMES))
    assert all(m.channel == h.CHANNEL for m in received)

    # candump saw both IDs, in the sender's order; python-can's reader parses its log
    logged = [m for m in can.CanutilsLogReader(str(dump.path)) if m.arbitration_id in (ID_WANTED, ID_OTHER)]
    assert len(logged) == 2 * FRAMES
    assert [(m.arbitration_id, m.data[0] | m.data[1] << 8) for m in logged] == [
        (fid, i) for i in range(FRAMES) for fid in (ID_WANTED, ID_OTHER)]
    stamps = [m.timestamp for m in logged]
    assert stamps == sorted(stamps)
    assert dump.proc.returncode == 0, dump.proc.stderr_tail()
