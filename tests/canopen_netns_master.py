"""Run inside a private network namespace with only ``lo`` (tests/test_canopen_process.py):
``hydrarc-emulator`` over CANopen as its own process on python-can's ``udp_multicast`` (loopback
only), the ``canopen`` package as the master in this one. Prints one JSON line of what it saw."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from collections import defaultdict
from pathlib import Path

import canopen

REPO = Path(__file__).resolve().parent.parent
GROUP = "239.74.163.18"
IDS = {"valve": 16, "encoder": 32, "pressure": 48}


def main() -> int:
    subprocess.run(["ip", "link", "set", "lo", "up", "multicast", "on"], check=True)
    subprocess.run(["ip", "route", "add", "224.0.0.0/4", "dev", "lo"], check=True)
    from hydrarc.profiles.canopen.config import DEVICE_EDS

    net = canopen.Network()
    net.connect(interface="udp_multicast", channel=GROUP, receive_own_messages=False)
    frames: dict[int, list[bytes]] = defaultdict(list)
    lock = threading.Lock()

    def seen(can_id, data, ts):  # noqa: ARG001
        with lock:
            frames[can_id].append(bytes(data))

    def count(cob):
        with lock:
            return len(frames[cob])

    for node_id in IDS.values():
        for cob in (0x180 + node_id, 0x80 + node_id, 0x700 + node_id):  # TPDO1, EMCY, heartbeat
            net.subscribe(cob, seen)
    emulator = subprocess.Popen([str(Path(sys.executable).parent / "hydrarc-emulator"), "--config",
                                 str(REPO / "config" / "emulator-canopen.yaml"), "--interface", "udp_multicast",
                                 "--channel", GROUP, "--timing", "lockstep"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    out: dict = {}
    try:
        deadline = time.monotonic() + 60
        while not all(count(0x700 + i) for i in IDS.values()) and time.monotonic() < deadline:
            time.sleep(0.01)
        out["bootups"] = {d: [f.hex() for f in frames[0x700 + i]] for d, i in IDS.items()}
        nodes = {}
        for device, node_id in IDS.items():
            node = canopen.RemoteNode(node_id, canopen.import_od(str(DEVICE_EDS[device]), node_id))
            node.sdo.RESPONSE_TIMEOUT = 10.0
            net.add_node(node)
            nodes[device] = node
            node.sdo[0x1800][2].raw = 1          # every SYNC
            node.sdo[0x1017].raw = 20            # heartbeat every 20 ms (of emulator time)
        out["sdo_6041_before"] = nodes["valve"].sdo[0x6041].raw
        net.nmt.state = "OPERATIONAL"
        net.sync.start(0.001)                    # canopen's own SYNC producer: DLC 0
        deadline = time.monotonic() + 60
        while not all(count(0x180 + i) >= 20 for i in IDS.values()) and time.monotonic() < deadline:
            time.sleep(0.01)
        out["tpdos_running"] = {d: count(0x180 + i) for d, i in IDS.items()}
        # the TPDOs' values against SDO uploads, SYNC paused (the OD changes only at a SYNC) behind
        # a strict barrier: the producer's thread ended (no SYNC after this), then a frame on the
        # SYNC COB-ID of the wrong length -- no SYNC, so the OD stays, but each device answers it
        # with EMCY 0x8240 from the thread and socket that sent every TPDO: once the transducer's
        # (the last device served) is in, so is every TPDO of every SYNC before it
        task = net.sync._task
        net.sync.stop()
        thread = getattr(getattr(task, "_task", None), "thread", None)  # python-can's sender thread
        if thread is not None:
            thread.join(30)
        emcy_before = count(0xB0)
        net.send_message(0x80, b"\x00\x00")
        deadline = time.monotonic() + 60
        while count(0xB0) == emcy_before and time.monotonic() < deadline:
            time.sleep(0.01)
        out["barrier_emcy"] = [f.hex() for f in frames[0xB0][emcy_before:]]
        enc = frames[0x1A0][-1]
        out["encoder_tpdo_vs_sdo"] = [int.from_bytes(enc[:4], "little", signed=True), nodes["encoder"].sdo[0x6004].raw]
        prs = frames[0x1B0][-1]
        out["supply_tpdo_vs_sdo"] = [int.from_bytes(prs[4:6], "little", signed=True),
                                     nodes["pressure"].sdo[0x7130][3].raw]
        net.sync.start(0.001)
        net.nmt.state = "STOPPED"
        stopped = {}
        for device, node in nodes.items():      # the heartbeat says STOPPED
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                try:
                    if node.nmt.wait_for_heartbeat(timeout=5) == "STOPPED":
                        break
                except canopen.nmt.NmtError:
                    pass
            stopped[device] = node.nmt.state
        out["heartbeat_after_stop"] = stopped
        at_stop = {d: count(0x180 + i) for d, i in IDS.items()}
        time.sleep(0.5)                          # ~500 SYNCs more: none answered
        out["tpdos_after_stop"] = {d: count(0x180 + i) - at_stop[d] for d, i in IDS.items()}
        net.sync.stop()
        net.nmt.state = "PRE-OPERATIONAL"
        deadline = time.monotonic() + 30
        while nodes["encoder"].nmt.state != "PRE-OPERATIONAL" and time.monotonic() < deadline:
            time.sleep(0.01)
        out["valve_status_sdo"] = nodes["valve"].sdo[0x6041].raw
        out["emulator_alive"] = emulator.poll() is None
    finally:
        emulator.terminate()
        try:
            _, err = emulator.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            emulator.kill()
            _, err = emulator.communicate()
        out["emulator_rc"] = emulator.returncode
        out["emulator_stderr_tail"] = err.strip().splitlines()[-3:]
        net.disconnect()
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
