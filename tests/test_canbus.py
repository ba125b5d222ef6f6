"""hydrarc.canbus: every can.Bus argument explicit; CAN_* variables and ~/.canrc ignored."""

from __future__ import annotations

import can
import pytest

from hydrarc.canbus import BusConfig, BusOpenError, open_bus


def test_environment_cannot_redirect_the_bus(monkeypatch, tmp_path):
    monkeypatch.setenv("CAN_INTERFACE", "socketcan")
    monkeypatch.setenv("CAN_CHANNEL", "can9")
    monkeypatch.setenv("HOME", str(tmp_path))
    (tmp_path / ".canrc").write_text("[default]\ninterface = socketcan\nchannel = can7\n")
    bus = open_bus(BusConfig(interface="virtual", channel="hydrarc-test-env"))
    try:
        assert isinstance(bus, can.interfaces.virtual.VirtualBus)
        assert bus.channel_info == "Virtual bus channel hydrarc-test-env"
    finally:
        bus.shutdown()


def test_filters_are_applied():
    cfg = BusConfig(interface="virtual", channel="hydrarc-test-filter", receive_own_messages=False)
    rx = open_bus(cfg, can_filters=[{"can_id": 0x181, "can_mask": 0x7FF, "extended": False}])
    tx = open_bus(cfg)
    try:
        tx.send(can.Message(arbitration_id=0x123, data=b"\x00", is_extended_id=False))
        tx.send(can.Message(arbitration_id=0x181, data=b"\x01", is_extended_id=False))
        msg = rx.recv(timeout=1.0)
        assert msg is not None and msg.arbitration_id == 0x181
    finally:
        rx.shutdown()
        tx.shutdown()


def test_unopenable_bus_is_one_line_error():
    with pytest.raises(BusOpenError) as exc:
        open_bus(BusConfig(interface="no-such-interface", channel="x"))
    assert "no-such-interface/x" in str(exc.value) and "\n" not in str(exc.value)


def test_frames_queued_before_the_filter_are_drained():
    """What the socket received before its filter was set is discarded at open."""
    from hydrarc import canbus

    class FakeBus:
        def __init__(self, queued):
            self.queued = list(queued)

        def recv(self, timeout=None):
            return self.queued.pop(0) if self.queued else None

    bus = FakeBus([can.Message(arbitration_id=i) for i in range(5)])
    assert canbus._drain(bus) == 5 and bus.queued == []
    endless = FakeBus([])
    endless.recv = lambda timeout=None: can.Message(arbitration_id=0x123)
    assert canbus._drain(endless) == canbus.DRAIN_LIMIT
