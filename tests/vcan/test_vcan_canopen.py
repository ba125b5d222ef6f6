"""The CANopen device profile on real SocketCAN: ``hydrarc-emulator`` (config/emulator-canopen.yaml:
a CiA 408 valve, CiA 406 encoder and CiA 404 pressure transducer as CANopen slaves) and
``hydrarcd`` (config/daemon-canopen.yaml) as two OS processes on vcan0, lockstep, ``candump -L``
recording the whole bus.

Asserted: the daemon configures every device by SDO with read-back and starts them by NMT, then
tracks the paper's sine within the in-process bound; the candump log decodes with
``python -m cantools decode profiles/canopen/canopen-rig.dbc``, every frame of the DBC with cantools, and
nothing else is on the bus but the start-up's SDO traffic; every PDO has the count its SYNCs
imply. Then the valve's own fault reaction: ``kill -9`` of the daemon while it drives the valve,
and the valve's heartbeat consumer sends its EMCY 0x8130 and falls to FAULT_DISABLED.
"""

from __future__ import annotations

import collections
import signal
import subprocess
import sys
import time

import pytest

import vcan_harness as h

pytestmark = [pytest.mark.vcan, h.requires_vcan]

DURATION_S = 1.0
CANOPEN_DBC = h.REPO / "profiles" / "canopen" / "canopen-rig.dbc"
VALVE, ENCODER, PRESSURE = 16, 32, 48
SDO_WRITES = 42                       # hydrarc.profiles.canopen.config.startup_plan() of the default config
CONSUMER_MS = 250                     # devices.canopen.valve_heartbeat_consumer_ms (config default)
EMCY_HEARTBEAT = 0x8130               # CiA 301: life guard / heartbeat error
IDEAL_SENSORS = {"sensors": {"pressure": {"noise_pa": 0.0}, "spool": {"noise_m": 0.0}}}
OFFLINE_FACTOR = 2.0                  # as tests/vcan/test_vcan_closed_loop.py


def db():
    return h.dbc(CANOPEN_DBC)


def start_canopen_rig(workdir):
    """candump, then the CANopen emulator; returns (candump, emulator, tail, daemon.yaml)."""
    workdir.mkdir(parents=True, exist_ok=True)
    daemon_yaml = h.daemon_config(workdir, {
        "devices": {"canopen": {"sdo_timeout_s": min(10.0, h.wall(0.5)),
                                "operational_timeout_s": min(60.0, h.wall(2.0))}},
    }, base="daemon-canopen.yaml")
    emulator_yaml = h.emulator_config(workdir, IDEAL_SENSORS, base="emulator-canopen.yaml")
    log_path = workdir / "run.log"
    dump = h.Candump(workdir, log_path).start()
    emulator = h.Proc("hydrarc-emulator", h.loop_argv([h.BIN / "hydrarc-emulator", "--config", emulator_yaml]),
                      workdir).start()
    tail = h.LogTail(log_path)
    try:
        # the three slaves' boot-up messages (heartbeat with state 0): the SDO servers are up
        booted: set[int] = set()
        ids = {0x700 + VALVE, 0x700 + ENCODER, 0x700 + PRESSURE}
        deadline = time.monotonic() + h.wall(h.PROCESS_START_S)
        while booted != ids:
            booted |= {f.can_id for f in tail.new_frames(ids) if f.data == b"\x00"}
            if not emulator.running:
                raise AssertionError(f"emulator exited {emulator.returncode}: {emulator.stderr_tail()}")
            if time.monotonic() > deadline:
                raise AssertionError(f"CANopen boot-up messages of {sorted(map(hex, ids - booted))} missing")
            time.sleep(0.05)
    except BaseException:
        emulator.stop(signal.SIGTERM, timeout_s=h.wall(10.0))
        dump.stop()
        raise
    return dump, emulator, tail, daemon_yaml


def decoded(frames, name: str):
    msg = db().get_message_by_name(name)
    for fr in frames:
        if fr.can_id == msg.frame_id and not fr.extended:
            yield fr, msg.decode(fr.data, decode_choices=False)


@pytest.fixture(scope="module")
def canopen_run(tmp_path_factory):
    workdir = tmp_path_factory.mktemp("canopen")
    dump, emulator, _tail, daemon_yaml = start_canopen_rig(workdir)
    summary_path = workdir / "summary.json"
    daemon = h.Proc("hydrarcd", h.loop_argv([h.BIN / "hydrarcd", "--config", daemon_yaml, "--duration",
                                             f"{DURATION_S:g}", "--summary-json", summary_path]), workdir).start()
    try:
        from hydrarc.sim.runner import SimConfig, simulate, summarize

        offline = summarize(simulate("sine", "arcd", SimConfig(), plant_kind="two-chamber", sensors="ideal",
                                     duration_s=DURATION_S))
        daemon_rc = daemon.wait(h.run_timeout_s(DURATION_S))
    finally:
        daemon.stop(signal.SIGTERM, timeout_s=h.wall(10.0))
        emulator_rc = emulator.stop(signal.SIGTERM, timeout_s=h.wall(10.0))
        dump.stop()
    import json

    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    return {"workdir": workdir, "daemon": daemon, "daemon_rc": daemon_rc, "emulator": emulator,
            "emulator_rc": emulator_rc, "summary": summary, "offline": offline, "frames": dump.frames(),
            "log": workdir / "run.log"}


def test_start_up_by_sdo_then_the_sine_tracks_over_the_pdos(canopen_run):
    r = canopen_run
    s, off = r["summary"], r["offline"]
    err = r["daemon"].stderr_text()
    assert r["daemon_rc"] == 0, r["daemon"].stderr_tail()
    assert f"CANopen devices configured ({SDO_WRITES} SDO writes, each read back) and OPERATIONAL" in err
    print(f"\nvcan0 CANopen: max |e| {s['max_abs_error_m']:.3e} m, rms {s['rms_error_m']:.3e} m; offline max "
          f"{off['max_abs_error_m']:.3e} m")
    assert s["stop_reason"] == "duration" and s["cycles"] == round(DURATION_S / s["period_s"])
    assert s["state"] == "TRACKING" and s["fault"] == "NONE" and s["device_faults"] == {}
    assert s["max_abs_error_m"] <= OFFLINE_FACTOR * off["max_abs_error_m"]
    assert s["rms_error_m"] <= OFFLINE_FACTOR * off["rms_error_m"]
    assert s["rejected"] == {} and s["late_frames"] == 0 and s["send_errors"] == 0
    # the emulator: every SYNC served (the run's and the shutdown's), the valve DISABLED by the
    # shutdown's RPDO, exit 0 on SIGTERM
    assert r["emulator_rc"] == 0, r["emulator"].stderr_tail()
    assert f"stopped after {s['cycles'] + 1} SYNCs" in r["emulator"].stderr_text()
    assert "valve DISABLED" in r["emulator"].stderr_text()


def test_the_start_up_is_on_the_bus_every_sdo_write_read_back_then_nmt_start(canopen_run):
    frames = canopen_run["frames"]
    first_sync = next(i for i, f in enumerate(frames) if f.can_id == 0x080)
    before = frames[:first_sync]
    per_node = collections.Counter()
    for f in before:
        if 0x600 < f.can_id < 0x680:                        # SDO requests of the daemon
            ccs = f.data[0] >> 5
            per_node[(f.can_id - 0x600, "download" if ccs == 1 else "upload" if ccs == 2 else ccs)] += 1
    writes = sum(n for (_, kind), n in per_node.items() if kind == "download")
    reads = sum(n for (_, kind), n in per_node.items() if kind == "upload")
    assert writes == reads == SDO_WRITES, per_node          # each write read back
    assert {node for node, _ in per_node} == {VALVE, ENCODER, PRESSURE}
    refused = [f for f in before if 0x580 < f.can_id < 0x600 and f.data[0] == 0x80]
    assert refused == []                                    # no SDO abort
    nmt = [f.data for f in before if f.can_id == 0x000]
    assert nmt == [b"\x80\x00", b"\x01\x00"]                # all to pre-operational, then all started


def test_the_candump_log_decodes_with_canopen_rig_dbc_and_every_pdo_has_its_count(canopen_run):
    frames, s = canopen_run["frames"], canopen_run["summary"]
    with open(canopen_run["log"], "rb") as log:
        r = subprocess.run([sys.executable, "-m", "cantools", "decode", str(CANOPEN_DBC)],
                           stdin=log, capture_output=True, timeout=h.wall(120.0))
    assert r.returncode == 0, r.stderr[-500:]
    out = r.stdout.decode()
    for name in ("SYNC", "VALVE_RPDO1", "VALVE_TPDO1", "ENCODER_TPDO1", "PRESSURE_TPDO1", "TELEM_TRACKING",
                 "HB_HYDRARCD"):
        assert f"{name}(" in out, name
    ids = {m.frame_id: m for m in db().messages}
    n = collections.Counter()
    for fr in frames:
        msg = ids.get(fr.can_id)
        if msg is None:
            assert (0x580 < fr.can_id < 0x600 or 0x600 < fr.can_id < 0x680 or fr.can_id == h.PROBE_ID), hex(fr.can_id)
            continue
        assert len(fr.data) == msg.length, (msg.name, fr)
        msg.decode(fr.data)                                  # raises on anything the DBC does not describe
        n[msg.name] += 1
    syncs = s["cycles"] + 1                                  # + the shutdown's SYNC after the DISABLED RPDO
    assert n["SYNC"] == syncs
    assert n["VALVE_RPDO1"] == syncs                         # one per cycle + the shutdown's
    assert n["ENCODER_TPDO1"] == n["PRESSURE_TPDO1"] == syncs   # transmission type 1: every SYNC
    assert n["VALVE_TPDO1"] == syncs // 5                    # transmission type 5
    assert n["EMCY_VALVE"] == n["EMCY_ENCODER"] == n["EMCY_PRESSURE"] == 0
    counters = [v["SYNC_SyncCounter"] for _, v in decoded(frames, "SYNC")]
    assert counters == [1 + k % 240 for k in range(len(counters))]   # 1..240, no gap, no repeat
    # and hydrarc-plot draws its figures from the same log (PDOs and the daemon's telemetry)
    out_dir = canopen_run["workdir"] / "figures"
    plot = h.run_tool(h.aux_argv([h.BIN / "hydrarc-plot", canopen_run["log"], "--dbc", CANOPEN_DBC, "-o", out_dir,
                                  "--dpi", 40]), timeout_s=120.0)
    assert "wrote 7 figures" in plot.stdout, plot.stdout
    assert {p.stem for p in out_dir.glob("*.png")} == {"tracking_error", "position", "theta", "current",
                                                       "pressures", "estimates", "overview"}


def test_kill_9_of_the_daemon_the_valves_heartbeat_consumer_trips_its_fault_reaction(tmp_path):
    dump, emulator, tail, daemon_yaml = start_canopen_rig(tmp_path / "kill")
    daemon = h.Proc("hydrarcd", h.loop_argv([h.BIN / "hydrarcd", "--config", daemon_yaml]), tmp_path).start()
    try:
        status = db().get_message_by_name("TELEM_STATUS")
        tracking = 3
        tail.wait_for({status.frame_id},
                      lambda f: status.decode(f.data, decode_choices=False)["TELEM_STATUS_State"] == tracking,
                      h.wall(h.PROCESS_START_S) + h.wall(10.0), "TELEM_STATUS TRACKING",
                      alive=lambda: None if daemon.running else f"hydrarcd exited {daemon.returncode}: "
                                                                f"{daemon.stderr_tail()}")
        valve_tpdo = db().get_message_by_name("VALVE_TPDO1")
        tail.wait_for({valve_tpdo.frame_id},
                      lambda f: valve_tpdo.decode(f.data, decode_choices=False)["VALVE_TPDO1_State"] == 15,
                      h.wall(10.0), "VALVE_TPDO1 ACTIVE")
        daemon.send_signal(signal.SIGKILL)
        daemon.wait(h.wall(10.0))
        killed_s = time.monotonic()
        emcy = db().get_message_by_name("EMCY_VALVE")
        # the claim is a timeout: the bus-silence time, then the consumer time since the last heartbeat
        bound_s = h.wall(h.EMULATOR_BUS_SILENCE_S) + h.wall(CONSUMER_MS * 1e-3) + h.wall(1.0)

        def heartbeat_emcy(f) -> bool:
            return emcy.decode(f.data, decode_choices=False)["EMCY_VALVE_ErrorCode"] == EMCY_HEARTBEAT

        fr = tail.wait_for({emcy.frame_id}, heartbeat_emcy,
                           bound_s, "EMCY_VALVE 0x8130 (heartbeat consumer)",
                           alive=lambda: None if emulator.running else "emulator exited")
        print(f"\nkill -9 -> valve EMCY 0x8130 after {time.monotonic() - killed_s:.2f} s (bound {bound_s:.2f} s)")
        # and the devices keep sending heartbeats on the silent bus (every 0x1017 of wall time)
        tail.wait_for({0x700 + VALVE}, lambda f: True, h.wall(2.0), "HB_VALVE on the silent bus")
        assert fr.data[2] & 0x01                               # error register: generic error
    finally:
        daemon.stop(signal.SIGKILL, timeout_s=h.wall(5.0))
        rc = emulator.stop(signal.SIGTERM, timeout_s=h.wall(10.0))
        dump.stop()
    assert rc == 0, emulator.stderr_tail()
    assert "valve FAULT_DISABLED" in emulator.stderr_text(), emulator.stderr_tail()
