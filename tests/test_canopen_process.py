"""The emulated CANopen devices as their own process (``hydrarc-emulator``) against the
``canopen`` package as the master, over python-can's ``udp_multicast`` inside a private network
namespace with only ``lo`` (``unshare -n``: no frame leaves this machine). The master side is
tests/canopen_netns_master.py; it reports what it saw as one JSON line.

CANopen's ``network.sync.start(0.001)`` alone (SYNC without counter) makes all three devices send
their TPDOs; ``network.nmt.state = 'STOPPED'`` stops them (their heartbeats say so); the TPDOs'
values are what an SDO upload of the mapped objects reads."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("canopen")

SCRIPT = Path(__file__).resolve().parent / "canopen_netns_master.py"


def _netns_available() -> str | None:
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return "unshare or ip not installed"
    probe = subprocess.run(["unshare", "-n", "true"], capture_output=True, text=True)
    return None if probe.returncode == 0 else f"unshare -n not permitted: {probe.stderr.strip()}"


def test_the_emulator_process_serves_a_canopen_master_sync_without_counter_and_nmt_stop():
    if os.environ.get("HYDRARC_VCAN_IN_VM"):
        pytest.skip("inside the vcan VM: tests/vcan covers the emulator process there")
    reason = _netns_available()
    if reason:
        pytest.skip(reason)
    proc = subprocess.run(["unshare", "-n", sys.executable, str(SCRIPT)], capture_output=True, text=True,
                          timeout=600, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["bootups"] == {"valve": ["00"], "encoder": ["00"], "pressure": ["00"]}
    assert all(n >= 20 for n in out["tpdos_running"].values()), out
    assert out["heartbeat_after_stop"] == {"valve": "STOPPED", "encoder": "STOPPED", "pressure": "STOPPED"}
    assert out["tpdos_after_stop"] == {"valve": 0, "encoder": 0, "pressure": 0}, out
    assert [e[:4] for e in out["barrier_emcy"]] == ["4082"], out   # EMCY 0x8240: the barrier came through
    a, b = out["encoder_tpdo_vs_sdo"]
    assert a == b, out
    a, b = out["supply_tpdo_vs_sdo"]
    assert a == b and a > 1000, out                      # the supply pressure [kPa], not the EDS default
    assert out["emulator_alive"] and out["emulator_rc"] == 0, out
