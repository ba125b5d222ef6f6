"""hydrarcd in realtime timing against the emulator, as two processes, for >= 60 s (prints figures).

Issue 4 §7. Not a test: it never passes or fails, it prints what it measured.

    .venv/bin/python benchmarks/daemon_realtime.py [--duration 60] [--placement same-cpu|split|free]
                                                   [--profile native|canopen] [--no-rt] [--no-recover]
                                                   [--stall-ms 3,6,9 --stall-every-s 5
                                                    --stall-target both|daemon|emulator]
                                                   [--no-probe] [--gc-disable] [--out DIR]

Issue 19 (benchmarks/README.md): runs of any length (records preallocated from --duration),
stalls injected on purpose (SIGSTOP/SIGCONT), a host probe (host_probe.c, SCHED_FIFO 99 on the
daemon's CPU) that attributes every gap of the daemon to the host, RT throttling or the project,
SAFE episodes recovered through the control socket and listed one by one, time in TRACKING.

What runs
    ``hydrarc-emulator`` and ``hydrarcd`` (their real command lines, through
    ``benchmarks/instrumented.py``, which only switches on the daemon loop's per-cycle timing
    records and saves the emulator's receive counters), both ``--timing realtime`` at 1 kHz,
    the paper's sine with ARC(d), ``supervisor.auto_enable``. Separate interpreters: the
    emulator's physics never holds the daemon's GIL.

Bus
    ``socketcan``/``vcan0`` where this host has it. Otherwise python-can's ``udp_multicast``
    (239.74.163.2) inside a private network namespace that this script creates (``unshare -n``,
    root) and checks to contain nothing but ``lo`` before anything starts (``netns.py``): no
    datagram can leave the machine. udp_multicast drops frames in bursts and every socket also
    receives its own frames (multicast loop); both are counted, not hidden.

Placement (``--placement``, with SCHED_FIFO unless ``--no-rt``)
    ``same-cpu``: both on the last CPU, the daemon FIFO 80 (from its own ``realtime:``
    config: priority, affinity, mlockall, gc freeze, CPU latency 0 us unless
    ``--no-cpu-latency``), the emulator ``chrt -f 70`` -- shorter wake-ups (a wake-up across vCPUs costs
    ~0.1-0.3 ms on this VM) but daemon + emulator approach the kernel's RT limit of 95 % of a
    CPU (``sched_rt_runtime_us``), and RT throttling then stalls both for tens of ms.
    ``split`` (default): daemon on the last CPU, emulator on CPU 0 -- the emulator stands for
    independent nodes, and on the merged main of 2026-12-21 ``same-cpu`` took 111 % of a CPU over
    1 s (daemon spin + compute p50 152 us + emulator): RT throttling, 198 own WATCHDOG episodes in
    600 s, while ``split`` ran 120 s with none (benchmarks/README.md, issue 19's table).
    ``free``: no pinning.

Watcher (``--watch``; off by default on udp_multicast, where every listening socket adds a
delivery and a cross-CPU wake-up to each of the daemon's sends)
    A bus node in this process: a bus timeline from kernel receive timestamps (SYNC -> ENCODER,
    PRESSURE, VALVE_STATUS, VALVE_CMD) and an operator that sends OPERATOR_CMD RESET (the
    ``hydrarcctl reset`` frame) every 0.2 s while the daemon is in SAFE (``--no-recover``: not).
    SAFE episodes and their fault codes are always reported, from the daemon's own trace.

Figures (per control cycle; ``law`` = cycles in which ARC(d) ran, TRACKING with samples)
    compute   samples in -> VALVE_CMD sent (the daemon's ``DaemonLoop`` clock points)
    cycle     SYNC sent -> VALVE_CMD sent (includes the emulator's answer over the bus)
    start     SYNC sent - absolute deadline (t0 + k * period; never drifts)
    period    |SYNC-to-SYNC interval - period|
    deadline misses (VALVE_CMD after the next deadline, skipped slots), loop watchdog misses,
    frames lost on each side (alive-counter gaps, samples missing or late in a cycle), SAFE
    episodes, tracking error; then ``benchmarks/controller_step.py`` (the law alone).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))

from netns import MARK_ENV, default_group, enter_private_netns, interfaces, vcan0_available  # noqa: E402

PERIOD_S = 0.001
DAEMON_FIFO, EMULATOR_FIFO = 80, 70


# --------------------------------------------------------------------------------------------- setup
def choose_bus() -> tuple[str, str]:
    """``(interface, channel)``: vcan0 when present, else udp_multicast in a private netns."""
    if os.environ.get(MARK_ENV) != "1" and vcan0_available():
        return "socketcan", "vcan0"
    enter_private_netns()  # re-executes under unshare -n; returns only inside, lo alone
    return "udp_multicast", default_group()


def cpus_for(placement: str) -> tuple[int | None, int | None, int | None]:
    """CPU of (daemon, emulator, this process) for a placement."""
    cpus = sorted(os.sched_getaffinity(0))
    last, first = cpus[-1], cpus[0]
    if placement == "same-cpu":
        return last, last, first if first != last else None
    if placement == "split":
        return last, first, first
    return None, None, None


def write_configs(out: Path, interface: str, channel: str, args, daemon_cpu: int | None) -> tuple[Path, Path]:
    """daemon.yaml / emulator.yaml for the run: the repository's files plus the benchmark's keys."""
    import yaml

    from hydrarc.config import load_yaml

    canopen = args.profile == "canopen"
    d = load_yaml(REPO / "config" / ("daemon-canopen.yaml" if canopen else "daemon.yaml")) or {}
    d["bus"] = dict(d.get("bus") or {}, interface=interface, channel=channel)
    d.setdefault("loop", {})["timing"] = "realtime"
    d.setdefault("supervisor", {})["auto_enable"] = True
    # --recover: RESET and ENABLE through the control socket (hydrarcctl's), no group needed
    d["control"] = dict(d.get("control") or {}, socket_path=str(out / "control.sock"), group=None)
    if not canopen:  # the watcher's OPERATOR_CMD frames (the rig's file ignores them)
        d["operator_can"] = dict(d.get("operator_can") or {}, mode="plain")
    d.setdefault("sensors", {})["velocity_source"] = args.velocity_source
    d.setdefault("controller", {})["law"] = args.controller
    if args.parameter_set is not None:  # the law's named set (config/daemon.yaml's default: rig)
        d["controller"].setdefault("params", {})["parameter_set"] = args.parameter_set
    d.setdefault("trajectory", {})["name"] = args.trajectory
    # on-sync (default): the valve applies each command at the next SYNC and the law predicts to
    # it; on-receipt: the command acts on arrival, 0.35-0.9 ms after its SYNC here (compute + the
    # IPC hop, varying), and --delay-compensation-s sets the fixed prediction
    d.setdefault("loop", {})["actuation"] = args.actuation
    d.setdefault("controller", {}).setdefault("params", {})["delay_compensation_s"] = (
        args.delay_compensation_s if args.actuation == "on-receipt" else 0.0)
    d["dbc"] = None  # the profile's packaged DBC
    if args.watchdog_s is not None:
        d["loop"]["watchdog_s"] = args.watchdog_s
    if args.sample_window_s is not None:
        d["loop"]["sample_window_s"] = args.sample_window_s
    if not args.no_rt:
        d["realtime"] = {"sched_fifo_priority": DAEMON_FIFO, "cpu_affinity": [] if daemon_cpu is None else [daemon_cpu],
                         "mlockall": True, "gc_freeze": True, "gc_disable": args.gc_disable,
                         "cpu_latency_us": None if args.no_cpu_latency else 0}
    else:
        d["realtime"] = {}
    e = load_yaml(REPO / "config" / ("emulator-canopen.yaml" if canopen else "emulator.yaml")) or {}
    e["bus"] = dict(e.get("bus") or {}, interface=interface, channel=channel)
    e.setdefault("timing", {})["mode"] = args.emulator_timing
    if not canopen:
        e.setdefault("valve_driver", {})["apply_mode"] = args.actuation
        if args.valve_timeout_s is not None:
            e["valve_driver"]["command_timeout_s"] = args.valve_timeout_s
    e["dbc"] = None
    dpath, epath = out / "daemon.yaml", out / "emulator.yaml"
    dpath.write_text(yaml.safe_dump(d, sort_keys=False))
    epath.write_text(yaml.safe_dump(e, sort_keys=False))
    return dpath, epath


def _prefix(rt: bool, cpu: int | None, prio: int | None) -> list[str]:
    cmd: list[str] = []
    if rt and prio is not None:
        cmd += ["chrt", "-f", str(prio)]
    if cpu is not None:
        cmd += ["taskset", "-c", str(cpu)]
    return cmd


class Reader(threading.Thread):
    """Copies a child's stderr to a file and remembers whether a marker line was seen."""

    def __init__(self, pipe, path: Path, marker: str) -> None:
        super().__init__(daemon=True)
        self.pipe, self.path, self.marker = pipe, path, marker
        self.seen = threading.Event()

    def run(self) -> None:
        with open(self.path, "w", encoding="utf-8") as f:
            for line in iter(self.pipe.readline, ""):
                f.write(line)
                f.flush()
                if self.marker in line:
                    self.seen.set()


class Watcher(threading.Thread):
    """The benchmark's own bus node (in this process, on another CPU than the daemon).

    * Bus timeline: kernel receive timestamps (SO_TIMESTAMPNS, taken when the frame is delivered,
      i.e. in the sender's context on loopback/vcan) of every SYNC, ENCODER, PRESSURE,
      VALVE_STATUS and VALVE_CMD, so each cycle splits into emulator answer and daemon compute as
      seen on the bus, independent of this thread's own scheduling. Frames this socket itself
      dropped show as alive-counter gaps and are counted separately.
    * Operator: on TELEM_STATUS State SAFE it sends OPERATOR_CMD RESET (the ``hydrarcctl reset``
      frame) every ``retry_s`` until the state leaves SAFE (``recover``).
    """

    TIMELINE = ("SYNC", "ENCODER", "PRESSURE", "VALVE_STATUS", "VALVE_CMD")

    def __init__(self, interface: str, channel: str, recover: bool, max_frames: int, retry_s: float = 0.2) -> None:
        super().__init__(daemon=True)
        import numpy as np

        from hydrarc.canbus import BusConfig, open_bus
        from hydrarc.profiles.native import load_contract

        self.contract = load_contract()
        status = self.contract.message("TELEM_STATUS")
        self.status_codec = status
        self.i_state = status.index("TELEM_STATUS_State")
        self.i_fault = status.index("TELEM_STATUS_FaultCode")
        self.ids = {self.contract.message(name).frame_id: i for i, name in enumerate(self.TIMELINE)}
        self.bus = open_bus(BusConfig(interface=interface, channel=channel))
        sock = getattr(getattr(self.bus, "_multicast", None), "_socket", None) or getattr(self.bus, "socket", None)
        if sock is not None:  # room for bursts while this thread is not scheduled
            import contextlib
            import socket as _socket
            with contextlib.suppress(OSError):
                sock.setsockopt(_socket.SOL_SOCKET, _socket.SO_RCVBUF, 8 << 20)
        self.recover, self.retry_s = recover, retry_s
        self.stop = threading.Event()
        self.episodes: list[dict] = []  # {"t_s", "fault", "resets_sent", "left_s"}
        self.resets_sent = 0
        self.status_frames = 0
        self.t_s = np.zeros(max_frames)          # kernel timestamp [s]
        self.kind = np.zeros(max_frames, np.int8)  # index into TIMELINE
        self.counter = np.zeros(max_frames, np.int8)
        self.n = 0

    def run(self) -> None:
        import can

        from hydrarc.dbc.enums import DaemonState, FaultCode
        from hydrarc.tools.ctl import build_operator_frame

        t0 = time.monotonic()
        last_reset = -1e9
        counter = 0
        in_safe = False
        ids, status_id = self.ids, self.status_codec.frame_id
        cap = len(self.t_s)
        while not self.stop.is_set():
            msg = self.bus.recv(0.1)
            if msg is None:
                continue
            fid = msg.arbitration_id
            kind = ids.get(fid)
            if kind is not None:
                if self.n < cap:
                    self.t_s[self.n] = msg.timestamp
                    self.kind[self.n] = kind
                    self.counter[self.n] = msg.data[1] & 0x0F if len(msg.data) > 1 else 0
                    self.n += 1
                continue
            if fid != status_id:
                continue
            values = self.status_codec.decode_checked(bytes(msg.data))
            if values is None:
                continue
            self.status_frames += 1
            now = time.monotonic() - t0
            state = values[self.i_state]
            if state == DaemonState.SAFE:
                fault = values[self.i_fault]
                if not in_safe:
                    in_safe = True
                    self.episodes.append({"t_s": round(now, 3), "fault": FaultCode(fault).name,
                                          "resets_sent": 0, "left_s": None})
                if fault == FaultCode.SHUTDOWN or not self.recover or now - last_reset < self.retry_s:
                    continue
                fid, payload, _ = build_operator_frame(self.contract, "reset", counter=counter)
                counter = (counter + 1) % 15
                try:
                    self.bus.send(can.Message(arbitration_id=fid, data=payload, is_extended_id=False))
                    self.resets_sent += 1
                    self.episodes[-1]["resets_sent"] += 1
                except can.CanError:
                    pass
                last_reset = now
            elif in_safe:
                in_safe = False
                self.episodes[-1]["left_s"] = round(now, 3)

    def close(self) -> None:
        self.stop.set()
        self.join(timeout=2)
        self.bus.shutdown()

    def timeline(self) -> dict:
        """Per SYNC seen: delay to the first ENCODER, PRESSURE, VALVE_STATUS, VALVE_CMD after it
        (before the next SYNC) [us]; NaN where the frame is missing. Plus this socket's losses."""
        import numpy as np

        n = self.n
        t, kind, ctr = self.t_s[:n], self.kind[:n], self.counter[:n]
        lost = {}
        for i, name in enumerate(self.TIMELINE):
            c = ctr[kind == i].astype(np.int64)
            lost[name] = int(np.sum((np.diff(c) % 15) - 1)) if len(c) > 1 else 0
        syncs = np.flatnonzero(kind == 0)
        out = {name: np.full(len(syncs), np.nan) for name in self.TIMELINE[1:]}
        bounds = np.append(syncs, n)
        for j in range(len(syncs)):
            a, b = bounds[j], bounds[j + 1]
            for idx in range(a + 1, b):
                name = self.TIMELINE[kind[idx]]
                col = out[name]
                if np.isnan(col[j]):
                    col[j] = (t[idx] - t[a]) * 1e6
        return {"delays_us": out, "watcher_lost": lost, "frames": n}


class HostProbe:
    """``host_probe.c`` (built here with ``cc``), SCHED_FIFO 99 on the daemon's CPU for the whole
    run: its wake-up lateness with timestamps (CLOCK_MONOTONIC, the daemon's clock), so that a
    gap of the daemon is attributed to the host (the probe was late too) or to the project."""

    def __init__(self, out: Path, cpu: int | None, threshold_us: float, name: str = "probe") -> None:
        self.out, self.cpu, self.threshold_us, self.name = out, cpu, threshold_us, name
        self.path = out / f"{name}.txt"
        self.proc: subprocess.Popen | None = None
        self.note = ""

    def start(self) -> None:
        exe = self.out / "host_probe"
        cc = shutil.which("cc") or shutil.which("gcc")
        if cc is None:
            self.note = "no C compiler: no host probe"
            return
        r = subprocess.run([cc, "-O2", "-o", str(exe), str(HERE / "host_probe.c")], capture_output=True, text=True)
        if r.returncode != 0:
            self.note = f"host_probe.c did not build: {r.stderr.strip()[:200]}"
            return
        cmd = [str(exe), str(self.path), "1000", str(int(self.threshold_us)), "99"]
        if self.cpu is not None:
            cmd = ["taskset", "-c", str(self.cpu)] + cmd
        with open(self.out / f"{self.name}.log", "w") as log:  # the child keeps its own descriptor
            self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=log)

    def close(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()

    def read(self) -> dict | None:
        """``{"wakeups", "max_ns", "over_1ms", "policy", "t_ns", "late_ns"}`` or None."""
        import numpy as np

        if not self.path.exists():
            return {"note": self.note or "the probe wrote nothing"}
        lines = self.path.read_text().splitlines()
        head = lines[0].lstrip("# ").split()
        info = {head[i]: head[i + 1] for i in range(0, len(head) - 1, 2)}
        rows = np.array([[int(x) for x in ln.split()] for ln in lines[1:]], dtype=np.int64).reshape(-1, 2)
        return {"wakeups": int(info["wakeups"]), "max_ns": int(info["max_ns"]), "over_1ms": int(info["over_1ms"]),
                "policy": info["policy"], "t_ns": rows[:, 0], "late_ns": rows[:, 1], "note": self.note,
                "log": (self.out / f"{self.name}.log").read_text().strip()}


class StallInjector(threading.Thread):
    """SIGSTOP / SIGCONT of ``pids`` for ``ms`` in turn, every ``every_s`` from ``first`` (monotonic
    [s]) until ``until``; SCHED_FIFO 90 where permitted, so the stall's length is what was asked.
    ``done``: ``(t_stop_ns, t_cont_ns, ms, target)`` on CLOCK_MONOTONIC."""

    def __init__(self, pids: list[int], target: str, ms: list[float], every_s: float, first: float,
                 until: float) -> None:
        super().__init__(daemon=True)
        self.pids, self.target, self.ms, self.every_s = pids, target, ms, every_s
        self.first, self.until = first, until
        self.done: list[tuple[int, int, float, str]] = []
        self._stop_event = threading.Event()

    def run(self) -> None:
        import contextlib

        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(90))
        t = self.first
        i = 0
        while not self._stop_event.wait(max(0.0, t - time.monotonic())):
            if t > self.until - 1.0:
                return
            ms = self.ms[i % len(self.ms)]
            end = None
            try:
                for pid in self.pids:
                    os.kill(pid, signal.SIGSTOP)
                t_stop = time.monotonic_ns()
                end = t_stop + int(ms * 1e6)
                while time.monotonic_ns() < end - 300_000:
                    time.sleep(0.0002)
                while time.monotonic_ns() < end:
                    pass
            except ProcessLookupError:
                return
            finally:
                for pid in self.pids:
                    with contextlib.suppress(ProcessLookupError):
                        os.kill(pid, signal.SIGCONT)
            self.done.append((t_stop, time.monotonic_ns(), ms, self.target))
            i += 1
            t += self.every_s

    def close(self) -> None:
        self._stop_event.set()
        self.join(timeout=5)


class RtShare(threading.Thread):
    """The CPU time of the realtime tasks on the daemon's CPU (daemon, probe, and the emulator
    when it shares the CPU), from ``/proc/PID/task/*/schedstat`` every 0.1 s: the kernel throttles
    SCHED_FIFO tasks that used ``sched_rt_runtime_us`` (950 ms) of a ``sched_rt_period_us`` (1 s),
    stopping all of them -- the probe too -- for the rest of the period. Such a gap is the
    project's own (its RT load), though the probe sees it. ``samples``: ``(t_ns, run_ns)``."""

    def __init__(self, pids_fn, every_s: float = 0.1) -> None:
        super().__init__(daemon=True)
        self.pids_fn, self.every_s = pids_fn, every_s
        self.samples: list[tuple[int, int]] = []
        self._stop_event = threading.Event()

    @staticmethod
    def _run_ns(pid: int) -> int:
        total = 0
        try:
            for tid in os.listdir(f"/proc/{pid}/task"):
                try:
                    with open(f"/proc/{pid}/task/{tid}/schedstat") as f:
                        total += int(f.read().split()[0])
                except (OSError, ValueError, IndexError):
                    pass
        except OSError:
            pass
        return total

    def run(self) -> None:
        while not self._stop_event.wait(self.every_s):
            self.samples.append((time.monotonic_ns(), sum(self._run_ns(p) for p in self.pids_fn())))

    def close(self) -> None:
        self._stop_event.set()
        self.join(timeout=5)

    def share_before(self, t_ns: int, window_ns: int = 1_000_000_000) -> float | None:
        """The RT tasks' CPU share over the ``window_ns`` before ``t_ns`` (None: no samples)."""
        s = self.samples
        after = [x for x in s if x[0] <= t_ns]
        before = [x for x in s if x[0] <= t_ns - window_ns]
        if not after or not before:
            return None
        (t1, r1), (t0, r0) = after[-1], before[-1]
        return (r1 - r0) / max(1, t1 - t0)


def _rt_throttling_lines() -> int:
    """How many "RT throttling activated" lines the kernel log holds (it says so once per boot)."""
    try:
        r = subprocess.run(["dmesg"], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return -1
    return r.stdout.count("RT throttling activated") if r.returncode == 0 else -1


class Recovery(threading.Thread):
    """``--recover``: asks the daemon's control socket for its state every 0.1 s; in SAFE (not
    SHUTDOWN) it sends RESET, and ENABLE once READY -- what an operator does with ``hydrarcctl
    reset`` / ``enable``. ``actions``: ``(t_monotonic_ns, request, result, state, fault)``."""

    def __init__(self, path: Path, every_s: float = 0.1) -> None:
        super().__init__(daemon=True)
        self.path, self.every_s = str(path), every_s
        self.actions: list[tuple[int, str, str, str, str]] = []
        self._stop_event = threading.Event()

    def ask(self, command: str) -> dict | None:
        import socket

        from hydrarc.daemon.operator import OperatorRequest, encode_request

        sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET | socket.SOCK_CLOEXEC)
        sock.settimeout(1.0)
        try:
            sock.connect(self.path)
            sock.send(encode_request(OperatorRequest(command)))
            data = sock.recv(1 << 16)
            return json.loads(data.decode("utf-8")) if data else None
        except (OSError, ValueError):
            return None
        finally:
            sock.close()

    def run(self) -> None:
        while not self._stop_event.wait(self.every_s):
            st = self.ask("status")
            if not st:
                continue
            state, fault = st.get("state"), st.get("fault")
            command = "reset" if state == "SAFE" and fault != "SHUTDOWN" else "enable" if (
                state == "READY" and self.actions and self.actions[-1][1] == "reset") else None
            if command is None:
                continue
            r = self.ask(command) or {}
            self.actions.append((time.monotonic_ns(), command, str(r.get("result")), str(state), str(fault)))

    def close(self) -> None:
        self._stop_event.set()
        self.join(timeout=5)


def _stop(proc: subprocess.Popen, grace_s: float = 5.0) -> None:
    if proc.poll() is not None:
        return
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=grace_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=5)


def run(args, interface: str, channel: str, out: Path) -> dict:
    daemon_cpu, emulator_cpu, own_cpu = cpus_for(args.placement)
    if own_cpu is not None:
        os.sched_setaffinity(0, {own_cpu})
    dcfg, ecfg = write_configs(out, interface, channel, args, daemon_cpu)
    py = sys.executable
    inst = str(HERE / "instrumented.py")
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.pop("NOTIFY_SOCKET", None)
    emu_cmd = _prefix(not args.no_rt, emulator_cpu, EMULATOR_FIFO) + [
        py, inst, "hydrarc-emulator", str(out / "emulator-stats.json"), "--", "--config", str(ecfg)]
    # the daemon sets its own priority and affinity from its config (realtime: section); without
    # RT the placement is still applied with taskset
    daemon_prefix = [] if not args.no_rt else _prefix(False, daemon_cpu, None)
    daemon_cmd = daemon_prefix + [py, inst, "hydrarcd", str(out / "daemon-timing.npz"), "--",
                                  "--config", str(dcfg), "--duration", f"{args.duration:g}",
                                  "--summary-json", str(out / "summary.json"),
                                  "--timing-json", str(out / "timing.json")]
    # records and trace preallocated for the whole run (instrumented.py): nothing grows in the loop
    env["HYDRARC_BENCH_CYCLES"] = str(int((args.duration + 5.0) / PERIOD_S) + 1000)
    (out / "commands.txt").write_text(" ".join(emu_cmd) + "\n" + " ".join(daemon_cmd) + "\n")
    watcher = None if not args.watch else Watcher(interface, channel, recover=False,
                                                 max_frames=int((args.duration + 30) / PERIOD_S * 4.5))
    probe = None if args.no_probe else HostProbe(out, daemon_cpu, args.probe_threshold_us)
    if probe is not None:
        probe.start()
    # the same probe on the emulator's own CPU (split placement): a silence of the emulated
    # sensors (ENCODER_TIMEOUT, E2E_BUDGET after counter jumps) while the host stopped that CPU is
    # the stand-in rig's, not the daemon's (real nodes do not share the daemon's host)
    emu_probe = None
    if probe is not None and emulator_cpu is not None and emulator_cpu != daemon_cpu:
        emu_probe = HostProbe(out, emulator_cpu, args.probe_threshold_us, name="probe-emulator")
        emu_probe.start()
    t_emu0 = time.monotonic()
    emu = subprocess.Popen(emu_cmd, cwd=REPO, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                           stderr=subprocess.PIPE, text=True)
    emu_reader = Reader(emu.stderr, out / "emulator.log", "timing, period")
    emu_reader.start()
    result: dict = {"interface": interface, "channel": channel,
                    "emulator_on_daemon_cpu": emulator_cpu is not None and emulator_cpu == daemon_cpu}
    injector = recovery = rt_share = None
    result["rt_throttling_lines_before"] = _rt_throttling_lines()
    try:
        if not emu_reader.seen.wait(60):
            raise RuntimeError(f"the emulator did not start (see {out / 'emulator.log'})")
        time.sleep(0.5)
        if watcher is not None:
            watcher.start()
        t_start = time.monotonic()
        daemon = subprocess.Popen(daemon_cmd, cwd=REPO, env=env, stdin=subprocess.DEVNULL,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        d_reader = Reader(daemon.stderr, out / "daemon.log", "stopped (")
        d_reader.start()
        if not args.no_recover:
            recovery = Recovery(out / "control.sock")
            recovery.start()
        rt_pids = [daemon.pid] + ([emu.pid] if emulator_cpu is not None and emulator_cpu == daemon_cpu else []) + (
            [probe.proc.pid] if probe is not None and probe.proc is not None else [])
        rt_share = RtShare(lambda: rt_pids)
        rt_share.start()
        if args.stall_ms:
            pids = {"daemon": [daemon.pid], "emulator": [emu.pid], "both": [daemon.pid, emu.pid]}[args.stall_target]
            injector = StallInjector(pids, args.stall_target, args.stall_ms, args.stall_every_s,
                                     t_start + args.stall_first_s, t_start + args.duration)
            injector.start()
        try:
            _, status, rusage = os.wait4(_wait_with_timeout(daemon, args.duration + 60), 0)
            daemon.returncode = os.waitstatus_to_exitcode(status)
        finally:
            if injector is not None:
                injector.close()
            if recovery is not None:
                recovery.close()
            rt_share.close()
            _stop(daemon)
        result["daemon_exit"] = daemon.returncode
        result["daemon_wall_s"] = time.monotonic() - t_start
        result["daemon_cpu_s"] = rusage.ru_utime + rusage.ru_stime
        result["daemon_involuntary_switches"] = rusage.ru_nivcsw
        d_reader.join(timeout=5)
    finally:
        if watcher is not None:
            watcher.close()
        t_emu = time.monotonic() - t_emu0
        emu_rusage = None
        if emu.poll() is None:
            emu.send_signal(signal.SIGTERM)
            try:
                _, status, emu_rusage = os.wait4(_wait_with_timeout(emu, 10), 0)
                emu.returncode = os.waitstatus_to_exitcode(status)
            except ChildProcessError:
                pass
        _stop(emu)
        emu_reader.join(timeout=5)
        if probe is not None:
            probe.close()
        if emu_probe is not None:
            emu_probe.close()
    result["emulator_exit"] = emu.returncode
    result["stalls"] = injector.done if injector is not None else []
    result["recovery"] = recovery.actions if recovery is not None else []
    result["probe"] = probe.read() if probe is not None else None
    result["probe_emulator"] = emu_probe.read() if emu_probe is not None else None
    result["rt_share"] = rt_share
    result["rt_throttling_lines_after"] = _rt_throttling_lines()
    if emu_rusage is not None:
        result["emulator_cpu_share"] = (emu_rusage.ru_utime + emu_rusage.ru_stime) / max(1e-9, t_emu)
    if watcher is not None:
        result["operator"] = {"episodes": watcher.episodes, "resets_sent": watcher.resets_sent,
                              "status_frames": watcher.status_frames}
        result["timeline"] = watcher.timeline()
    else:
        result["operator"] = {"episodes": None, "resets_sent": 0, "status_frames": 0}
        result["timeline"] = None
    return result


def _wait_with_timeout(proc: subprocess.Popen, timeout_s: float) -> int:
    """Block until ``proc`` has exited (without reaping it, so wait4 gets its rusage)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            info = os.waitid(os.P_PID, proc.pid, os.WEXITED | os.WNOWAIT | os.WNOHANG)
        except ChildProcessError:
            return proc.pid
        if info is not None and info.si_pid == proc.pid:
            return proc.pid
        if time.monotonic() > deadline:
            proc.kill()
        time.sleep(0.05)


# --------------------------------------------------------------------------------------------- figures
def _p(a, scale: float = 1e-3) -> str:
    import numpy as np

    if len(a) == 0:
        return "     n/a"
    p50, p99, p999 = np.percentile(a, [50, 99, 99.9])
    return (f"{p50 * scale:8.1f} {p99 * scale:8.1f} {p999 * scale:8.1f} {np.max(a) * scale:8.1f}")


#: a daemon gap: a SYNC-to-SYNC interval longer than the period by more than this [ns]
GAP_NS = 1_000_000
#: a probe wake-up this late counts as a host stall [ns]
HOST_LATE_NS = 500_000
#: how far before a SAFE entry the probe and the gaps are looked at [ns]
EPISODE_LOOKBACK_NS = 20_000_000
#: SAFE faults of a silence of the emulated sensors: with the probe on the emulator's CPU late in
#: the look-back, such an episode is ``host-emulator`` (the stand-in rig stalled), not ``own``
EMULATOR_SILENCE_FAULTS = frozenset({"ENCODER_TIMEOUT", "PRESSURE_TIMEOUT", "VALVE_STATUS_TIMEOUT", "E2E_BUDGET"})


def _overlaps(a0: int, a1: int, intervals) -> list:
    return [iv for iv in intervals if iv[0] < a1 and iv[1] > a0]


#: the RT tasks' share of the daemon's CPU over the second before a gap above which the gap is
#: taken for RT throttling (sched_rt_runtime_us / sched_rt_period_us = 0.95), not the host
RT_THROTTLE_SHARE = 0.9


def attribute_gaps(t_sync, cycle_index, period_ns: int, probe: dict | None, stalls, rt_share=None) -> list[dict]:
    """Every daemon gap (a SYNC-to-SYNC interval more than :data:`GAP_NS` over its slots' periods
    ... i.e. more than a period late in all) with its cause: ``injected`` (a --stall-ms SIGSTOP
    overlaps it), ``host`` (the probe, on the same CPU at FIFO 99, woke more than
    :data:`HOST_LATE_NS` late inside it), else ``own`` (GC, the emulator, a lock: the project's)."""
    import numpy as np

    if len(t_sync) < 2:
        return []
    dt = np.diff(t_sync)
    idx = np.flatnonzero(dt > period_ns + GAP_NS)
    host = []
    if probe and "t_ns" in probe:
        host = [(int(t - late), int(t), int(late)) for t, late in zip(probe["t_ns"], probe["late_ns"], strict=True)
                if late > HOST_LATE_NS]
    injected = [(a, b, ms) for a, b, ms, _ in stalls]
    gaps = []
    for i in idx:
        a, b = int(t_sync[i]), int(t_sync[i + 1])
        h = _overlaps(a, b, host)
        inj = _overlaps(a, b, injected)
        cause = "injected" if inj else "host" if h else "own"
        share = rt_share.share_before(b) if rt_share is not None and cause == "host" else None
        if share is not None and share >= RT_THROTTLE_SHARE:
            cause = "own"  # RT throttling: the project's RT load stopped the probe too
        gaps.append({"t_ns": a, "gap_ms": round((b - a - period_ns) / 1e6, 3), "rt_share": share,
                     "slots": int(cycle_index[i + 1] - cycle_index[i]), "cause": cause,
                     "probe_late_ms": round(max((x[2] for x in h), default=0) / 1e6, 3)})
    return gaps


def args_placement(result: dict) -> bool:
    """The emulator shared the daemon's CPU."""
    return bool(result.get("emulator_on_daemon_cpu"))


def analyse(out: Path, result: dict) -> dict:
    """Read the run's records and print the figures; returns them (also saved as result.json)."""
    import numpy as np

    from hydrarc.dbc.enums import DaemonState, FaultCode

    d = np.load(out / "daemon-timing.npz")
    summary = json.loads((out / "summary.json").read_text())
    emu = json.loads((out / "emulator-stats.json").read_text())
    # records (the loop's) and trace (the core's) are written by the same cycles; a run longer than
    # their capacity is cut to the common length rather than broadcast (the old crash)
    n = min(len(d["compute_ns"]), len(d["state"]))
    compute, cycle, start = d["compute_ns"][:n], d["cycle_ns"][:n], d["jitter_ns"][:n]
    cycle_index = d["cycle_index"][:n]
    state, fresh, law = d["state"][:n], d["fresh"][:n], d["law"][:n].astype(bool)
    fault_col = d["fault"][:n]
    period_ns = int(d["period_ns"])
    t_origin = int(d["t_origin_ns"]) if "t_origin_ns" in d else 0
    t_sync = t_origin + cycle_index.astype(np.int64) * period_ns + start.astype(np.int64)  # CLOCK_MONOTONIC
    t_rel_s = (t_sync - t_origin) / 1e9
    dropped = int(d["records_dropped"]) + (int(d["trace_dropped"]) if "trace_dropped" in d else 0)
    # SYNC-to-SYNC interval deviation; cycles whose index jumped (skipped slots) are left out
    consecutive = np.diff(cycle_index) == 1
    interval_dev = np.abs(np.diff(start.astype(np.int64)))[consecutive]
    # the valve's status answers every 5th SYNC sent (the SYNC counter counts SYNCs, not slots)
    status_cycle = (np.arange(n) % 5) == 0
    missing_enc = int(np.sum((fresh & 1) == 0))
    missing_prs = int(np.sum((fresh & 2) == 0))
    missing_vs = int(np.sum(((fresh & 4) == 0) & status_cycle))
    tracking = state == DaemonState.TRACKING
    # time in TRACKING: each cycle stands for its slots up to the next cycle (skipped ones included)
    slots = np.append(np.diff(cycle_index), 1)
    slots_total = int(slots.sum())
    slots_tracking = int(slots[tracking].sum())
    misses = int(d["deadline_misses"])
    over_budget = int(np.sum(compute > 150_000))
    # compute-time drift: p50/p99 of the law's compute per 10 000-cycle block
    blocks = []
    for b0 in range(0, n, 10_000):
        c = compute[b0:b0 + 10_000][law[b0:b0 + 10_000]]
        if len(c) > 100:
            p50, p99 = np.percentile(c, [50, 99])
            blocks.append((round(b0 / 1000.0), round(p50 / 1e3, 1), round(p99 / 1e3, 1)))
    figures = {
        "cycles": n, "records_dropped": dropped, "law_cycles": int(law.sum()), "tracking_cycles": int(tracking.sum()),
        "slots": slots_total, "tracking_slots": slots_tracking,
        "compute_us_all": _q(compute), "compute_us_law": _q(compute[law]),
        "core_compute_us_law": _q(d["core_ns"][:n][law]), "send_us_law": _q((compute - d["core_ns"][:n])[law]),
        "cycle_us_law": _q(cycle[law]), "start_late_us": _q(start), "period_dev_us": _q(interval_dev),
        "compute_law_per_10s_block_us": blocks,
        "deadline_misses": misses, "skipped_cycles": int(d["skipped_cycles"]),
        "watchdog_misses": int(d["watchdog_misses"]), "compute_over_150us": over_budget,
        "filter_resyncs": int(d["resyncs"]) if "resyncs" in d else None,
        "gc_collections_by_generation": d["gc_collections"].tolist() if "gc_collections" in d else None,
        "daemon_side": {"lost_frames": summary.get("lost_frames"), "rejected": summary.get("rejected"),
                        "late_frames": summary.get("late_frames"), "stale_frames": summary.get("stale_frames"),
                        "surplus_frames": summary.get("surplus_frames"),
                        "foreign_frames": summary.get("foreign_frames"),
                        "cycles_without_ENCODER": missing_enc, "cycles_without_PRESSURE": missing_prs,
                        "status_cycles_without_VALVE_STATUS": missing_vs,
                        "held_cycles": summary.get("held_cycles"),
                        "status_after_compute": summary.get("status_after_compute")},
        "emulator_side": {"SYNC": emu["SYNC"], "VALVE_CMD": emu["VALVE_CMD"], "cycles": emu["cycles"],
                          "valve_state_at_end": emu["valve_state"], "send_errors": emu["send_errors"],
                          "syncs_superseded": emu.get("syncs_superseded"),
                          "syncs_read_late": emu.get("syncs_read_late"),
                          "tpdos_window_passed": emu.get("tpdos_window_passed")},
        "max_abs_error_m": summary.get("max_abs_error_m"), "rms_error_m": summary.get("rms_error_m"),
        "final_state": summary.get("state"), "final_fault": summary.get("fault"),
        "daemon_cpu_share": result["daemon_cpu_s"] / max(1e-9, result["daemon_wall_s"]),
        "daemon_involuntary_switches": result["daemon_involuntary_switches"],
    }
    hdr = f"{'':34s} {'p50':>8s} {'p99':>8s} {'p99.9':>8s} {'max':>8s}   [us]"
    print(hdr)
    print(f"{'compute, law cycles':34s} {_p(compute[law])}   ({law.sum()} cycles)")
    core = d["core_ns"][:n]
    print(f"{'  of which ControlCycle.compute':34s} {_p(core[law])}")
    print(f"{'  of which VALVE_CMD send':34s} {_p((compute - core)[law])}")
    print(f"{'compute, all cycles':34s} {_p(compute)}   ({n} cycles)")
    print(f"{'cycle SYNC->VALVE_CMD, law cycles':34s} {_p(cycle[law])}")
    print(f"{'start lateness vs deadline':34s} {_p(start)}")
    print(f"{'period jitter |dT - 1 ms|':34s} {_p(interval_dev)}")
    if blocks:
        p50s = [b[1] for b in blocks]
        print(f"compute (law) p50 per 10 s block: min {min(p50s):.1f} max {max(p50s):.1f} us; "
              f"p99 min {min(b[2] for b in blocks):.1f} max {max(b[2] for b in blocks):.1f} us "
              f"({len(blocks)} blocks; all in result.json)")
    tl = result["timeline"]
    if tl is not None:
        for name, col in tl["delays_us"].items():
            seen = col[~np.isnan(col)]
            print(f"{'bus: SYNC -> ' + name:34s} {_p(seen, 1.0)}   ({len(seen)} of {len(col)} SYNCs)")
        figures["bus_timeline_us"] = {name: _q(col[~np.isnan(col)] * 1e3) for name, col in tl["delays_us"].items()}
        figures["watcher_lost"] = tl["watcher_lost"]
    print(f"deadline misses {misses} of {n} cycles ({int(d['skipped_cycles'])} skipped slots), "
          f"loop watchdog misses {int(d['watchdog_misses'])}; compute > 150 us in {over_budget} cycles "
          f"({100 * over_budget / max(1, n):.2f} %); filter restarts after a gap {figures['filter_resyncs']}"
          + (f"; {dropped} cycles beyond the records' capacity" if dropped else ""))
    ds = figures["daemon_side"]
    lost_d = sum((ds["lost_frames"] or {}).values())
    print(f"frames lost, daemon side: counter gaps {ds['lost_frames'] or {}}, rejected {ds['rejected'] or {}}, "
          f"late (after the sample window) {ds['late_frames']}, stale {ds['stale_frames']}; cycles without "
          f"ENCODER {missing_enc}, without PRESSURE {missing_prs}, status cycles without VALVE_STATUS in the window "
          f"{missing_vs} (accounted after the compute: {ds['status_after_compute']}); "
          f"held (law skipped) {ds['held_cycles']}")
    es = figures["emulator_side"]
    unanswered = n - es["cycles"]
    figures["syncs_unanswered"] = unanswered
    print(f"frames lost, emulator side: SYNC lost {es['SYNC']['lost']} rejected {es['SYNC']['rejected'] or {}}, "
          f"VALVE_CMD lost {es['VALVE_CMD']['lost']} rejected {es['VALVE_CMD']['rejected'] or {}} (alive-counter "
          f"gaps: an outage of a multiple of 15 frames is invisible to them); SYNCs never answered "
          f"{unanswered} of {n}; after a stall, older SYNCs left unanswered {es['syncs_superseded']}, "
          f"read too late to answer {es['syncs_read_late']}"
          + (f"; TPDOs past the synchronous window (0x1007), not sent {es['tpdos_window_passed']}"
             if es.get("tpdos_window_passed") is not None else ""))

    # -- the host probe, the gaps and their causes ------------------------------------------------
    probe = result.get("probe")
    stalls = result.get("stalls") or []
    gaps = attribute_gaps(t_sync, cycle_index, period_ns, probe, stalls, result.get("rt_share"))
    rts = result.get("rt_share")
    if rts is not None and len(rts.samples) > 11:
        shares = [rts.share_before(t) for t, _ in rts.samples[10:]]
        shares = [x for x in shares if x is not None]
        figures["rt_share_max"] = round(max(shares), 3) if shares else None
        print(f"RT tasks on the daemon's CPU (daemon{', emulator' if args_placement(result) else ''}, probe): "
              f"max {100 * (figures['rt_share_max'] or 0):.1f} % of a CPU over any 1 s (throttling at "
              f"95 %); kernel 'RT throttling activated' lines before/after the run "
              f"{result.get('rt_throttling_lines_before')}/{result.get('rt_throttling_lines_after')}")
    figures["gaps"] = gaps
    if probe and "t_ns" in probe:
        late = probe["late_ns"]
        figures["probe"] = {"wakeups": probe["wakeups"], "max_ms": round(probe["max_ns"] / 1e6, 3),
                            "over_1ms": probe["over_1ms"], "over_5ms": int(np.sum(late > 5_000_000)),
                            "over_10ms": int(np.sum(late > 10_000_000)), "policy": probe["policy"]}
        pr = figures["probe"]
        print(f"host probe ({pr['policy']} 99 on the daemon's CPU, 1 kHz): {pr['wakeups']} wake-ups, max "
              f"{pr['max_ms']:.2f} ms late, > 1 ms {pr['over_1ms']}, > 5 ms {pr['over_5ms']}, > 10 ms {pr['over_10ms']}"
              + (f" ({probe['log']})" if probe.get("log") else ""))
    elif probe:
        print(f"host probe: none ({probe.get('note')})")
    by_cause = {c: [g for g in gaps if g["cause"] == c] for c in ("host", "own", "injected")}
    print(f"daemon gaps > {GAP_NS / 1e6:g} ms over the period: {len(gaps)} -- host {len(by_cause['host'])}, "
          f"own {len(by_cause['own'])}, injected {len(by_cause['injected'])}")
    for cause in ("own", "host"):
        lst = sorted(by_cause[cause], key=lambda g: -g["gap_ms"])[:10]
        if lst:
            print(f"  {cause}, largest: " + ", ".join(
                f"{g['gap_ms']:.2f} ms at {(g['t_ns'] - t_origin) / 1e9:.3f} s"
                + (f" (probe {g['probe_late_ms']:.2f})" if cause == "host" else "") for g in lst))
    if stalls:
        lens = {}
        for a, b, ms, _target in stalls:
            lens.setdefault(ms, []).append((b - a) / 1e6)
        figures["stalls_injected"] = {str(ms): len(v) for ms, v in lens.items()}
        print(f"stalls injected ({stalls[0][3]}): " + ", ".join(
            f"{len(v)} x {ms:g} ms (held {min(v):.2f}-{max(v):.2f})" for ms, v in sorted(lens.items())))

    # -- SAFE episodes, from the daemon's own per-cycle trace ---------------------------------------
    safe = state == DaemonState.SAFE
    entries = np.flatnonzero(safe & ~np.concatenate(([False], safe[:-1])))
    host_iv = []
    if probe and "t_ns" in probe:
        host_iv = list(zip((probe["t_ns"] - probe["late_ns"]).tolist(), probe["t_ns"].tolist(),
                           probe["late_ns"].tolist(), strict=True))
    emu_probe = result.get("probe_emulator")
    emu_iv = []
    if emu_probe and "t_ns" in emu_probe:
        emu_iv = list(zip((emu_probe["t_ns"] - emu_probe["late_ns"]).tolist(), emu_probe["t_ns"].tolist(),
                          emu_probe["late_ns"].tolist(), strict=True))
        el = emu_probe["late_ns"]
        figures["probe_emulator"] = {"wakeups": emu_probe["wakeups"], "max_ms": round(emu_probe["max_ns"] / 1e6, 3),
                                     "over_1ms": emu_probe["over_1ms"], "over_5ms": int(np.sum(el > 5_000_000)),
                                     "over_10ms": int(np.sum(el > 10_000_000))}
        pe = figures["probe_emulator"]
        print(f"host probe on the emulator's CPU: {pe['wakeups']} wake-ups, max {pe['max_ms']:.2f} ms late, "
              f"> 1 ms {pe['over_1ms']}, > 5 ms {pe['over_5ms']}, > 10 ms {pe['over_10ms']}")
    episodes = []
    for i in entries:
        rest = tracking[i:]
        j = i + int(np.argmax(rest)) if rest.any() else n
        t_in = int(t_sync[i])
        window = (t_in - EPISODE_LOOKBACK_NS, t_in)
        probe_late = max((iv[2] for iv in _overlaps(*window, host_iv)), default=0)
        near = [g for g in gaps if window[0] <= g["t_ns"] <= t_in]
        inj = _overlaps(window[0], t_in, [(a, b, ms) for a, b, ms, _ in stalls])
        cause = "injected" if inj else "host" if probe_late > HOST_LATE_NS else "own"
        share = rts.share_before(t_in) if rts is not None and cause == "host" else None
        if share is not None and share >= RT_THROTTLE_SHARE:
            cause = "own"  # RT throttling
        emu_late = max((iv[2] for iv in _overlaps(*window, emu_iv)), default=0)
        if cause == "own" and emu_late > HOST_LATE_NS and FaultCode(int(fault_col[i])).name in EMULATOR_SILENCE_FAULTS:
            cause = "host-emulator"  # the host stopped the emulator's CPU: the stand-in sensors fell silent
        ep = {"rt_share": share, "probe_emulator_late_ms": round(emu_late / 1e6, 3),
              "t_s": round(float(t_rel_s[i]), 3), "fault": FaultCode(int(fault_col[i])).name,
              "cycles_to_tracking": int(j - i) if j < n else None,
              "s_to_tracking": round(float(t_rel_s[j] - t_rel_s[i]), 3) if j < n else None,
              "probe_late_ms": round(probe_late / 1e6, 3), "cause": cause,
              "gap_before_ms": max((g["gap_ms"] for g in near), default=0.0)}
        episodes.append(ep)
    figures["safe_episodes"] = episodes
    print(f"SAFE episodes {len(episodes)} (host {sum(e['cause'] == 'host' for e in episodes)}, host-emulator "
          f"{sum(e['cause'] == 'host-emulator' for e in episodes)}, own "
          f"{sum(e['cause'] == 'own' for e in episodes)}, injected {sum(e['cause'] == 'injected' for e in episodes)})"
          + (f"; control-socket actions {len(result.get('recovery') or [])}"
             if result.get("recovery") is not None else ""))
    for e in episodes[:20]:
        print(f"  {e['t_s']:9.3f} s {e['fault']:18s} gap before {e['gap_before_ms']:.2f} ms, probe late "
              f"{e['probe_late_ms']:.2f} ms (emulator's CPU {e['probe_emulator_late_ms']:.2f} ms) -> {e['cause']}; "
              "TRACKING again after "
              + (f"{e['cycles_to_tracking']} cycles ({e['s_to_tracking']:.3f} s)" if e["cycles_to_tracking"] is not None
                 else "never (to the end)"))
    if len(episodes) > 20:
        print(f"  ... {len(episodes) - 20} more in result.json")
    # the valve's own fail-safe (native emulator): each command timeout after the last command
    ev = emu.get("timeout_events_ns") or []
    if ev:
        tmo = emu.get("valve_timeout_s")
        delays = [(t - last) / 1e6 for t, last in ev]
        figures["valve_timeouts_ms_after_last_command"] = delays
        print(f"valve driver fail-safe (COMMAND_TIMEOUT {tmo * 1e3:g} ms): {len(ev)} times, "
              f"{min(delays):.2f}-{max(delays):.2f} ms after the daemon's last command (emulator log)")
    timing_json = out / "timing.json"  # the daemon's own percentiles (hydrarcd --timing-json)
    if timing_json.exists():
        own = json.loads(timing_json.read_text())
        figures["daemon_timing_json"] = own
        print(f"daemon's own --timing-json: compute law p50/p99/max {own['compute_law_us']['p50_us']} / "
              f"{own['compute_law_us']['p99_us']} / {own['compute_law_us']['max_us']} us, deadline misses "
              f"{own['deadline_misses']} ({own['skipped_cycles']} skipped slots)")
        wl = own.get("wake_late_us")
        if wl and wl.get("n"):
            print(f"idle wait's wake-up after the spin's start (deadline - spin_s): p50/p99/p99.9/max "
                  f"{wl['p50_us']} / {wl['p99_us']} / {wl['p999_us']} / {wl['max_us']:.1f} us (the spin covers it "
                  f"when p99.9 < spin_s)")
    print(f"time in TRACKING: {100 * slots_tracking / max(1, slots_total):.3f} % of {slots_total} slots "
          f"({slots_tracking * period_ns / 1e9:.3f} of {slots_total * period_ns / 1e9:.3f} s)")
    print(f"tracking (TRACKING {tracking.sum()} of {n} cycles): max |e| {_um(summary.get('max_abs_error_m'))}, "
          f"rms {_um(summary.get('rms_error_m'))}; final state {summary.get('state')} ({summary.get('fault')})")
    emu_share = result.get("emulator_cpu_share")
    print(f"emulator CPU {100 * emu_share:.0f} % of wall time" if emu_share is not None else "emulator CPU n/a")
    print(f"daemon CPU {100 * figures['daemon_cpu_share']:.0f} % of wall time (includes the pre-deadline spin), "
          f"{result['daemon_involuntary_switches']} involuntary context switches; lost frames total "
          f"daemon side {lost_d}, emulator side {es['SYNC']['lost'] + es['VALVE_CMD']['lost']}"
          + ("" if tl is None else f", the benchmark's own socket {sum(tl['watcher_lost'].values())} (timeline only)"))
    return figures


def _q(a) -> dict:
    import numpy as np

    if len(a) == 0:
        return {}
    p50, p99, p999 = np.percentile(a, [50, 99, 99.9])
    return {"p50": round(p50 / 1e3, 1), "p99": round(p99 / 1e3, 1), "p99.9": round(p999 / 1e3, 1),
            "max": round(float(np.max(a)) / 1e3, 1), "n": int(len(a))}


def _um(v) -> str:
    return "n/a" if v is None else f"{v * 1e6:.1f} um"


def controller_step() -> str:
    """``benchmarks/controller_step.py`` (the control engineer's), run after the realtime part."""
    r = subprocess.run([sys.executable, str(HERE / "controller_step.py"), "--steps", "3000", "--repeat", "5"],
                       cwd=REPO, capture_output=True, text=True, timeout=600)
    return (r.stdout.strip() or r.stderr.strip())


# --------------------------------------------------------------------------------------------- main
def _ms_list(text: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated milliseconds, got {text!r}") from None
    if not values or any(not (0 < v < 10_000) for v in values):
        raise argparse.ArgumentTypeError(f"stall lengths must be in (0, 10000) ms, got {text!r}")
    return values


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=60.0, help="control time of the daemon run [s] (>= 60 for §7)")
    ap.add_argument("--placement", choices=("same-cpu", "split", "free"), default="split")
    ap.add_argument("--no-rt", action="store_true", help="SCHED_OTHER for both (the service without realtime:)")
    ap.add_argument("--profile", choices=("native", "canopen"), default="native",
                    help="device profile: config/daemon.yaml + emulator.yaml, or the -canopen ones")
    ap.add_argument("--no-recover", action="store_true",
                    help="leave SAFE alone (default: RESET, then ENABLE, through the control socket)")
    ap.add_argument("--stall-ms", type=_ms_list, default=[],
                    help="inject stalls of these lengths in turn, e.g. 3,6,9 [ms] (SIGSTOP/SIGCONT)")
    ap.add_argument("--stall-every-s", type=float, default=5.0, help="one injected stall every this long [s]")
    ap.add_argument("--stall-first-s", type=float, default=5.0, help="the first injected stall after this long [s]")
    ap.add_argument("--stall-target", choices=("both", "daemon", "emulator"), default="both")
    ap.add_argument("--gc-disable", action="store_true",
                    help="the daemon's realtime.gc_disable (after gc.freeze): no collection in the loop at all")
    ap.add_argument("--no-probe", action="store_true", help="without the host probe (benchmarks/host_probe.c)")
    ap.add_argument("--probe-threshold-us", type=float, default=200.0,
                    help="the probe keeps wake-ups later than this, with their timestamps [us]")
    ap.add_argument("--watch", action="store_true",
                    help="a bus node of the benchmark's own: bus timeline and operator RESET in SAFE; on "
                         "udp_multicast every listener adds a delivery and a wake-up to each send of the daemon")
    ap.add_argument("--watchdog-s", type=float, default=None,
                    help="override the daemon's loop.watchdog_s (default: config/daemon.yaml's, 10 ms)")
    ap.add_argument("--valve-timeout-s", type=float, default=None,
                    help="override the emulated valve's valve_driver.command_timeout_s "
                         "(default: config/emulator.yaml's, 12 ms)")
    ap.add_argument("--no-cpu-latency", action="store_true",
                    help="without the daemon's realtime.cpu_latency_us 0 (idle CPUs may halt: slower wake-ups)")
    ap.add_argument("--controller", choices=("arcd", "arcs", "drc", "baseline"), default="arcd")
    ap.add_argument("--parameter-set", choices=("rig", "r1k", "paper", "rig-residual"), default=None,
                    help="controller.params.parameter_set (default: config/daemon.yaml's, rig; r1k: the set of "
                         "issue 8's 2.78e-5 m criterion)")
    ap.add_argument("--trajectory", choices=("sine", "fast-sine", "point-to-point", "hold"), default="sine")
    ap.add_argument("--velocity-source", choices=("encoder", "estimator"), default="encoder")
    ap.add_argument("--emulator-timing", choices=("realtime", "lockstep"), default="realtime",
                    help="lockstep: the plant advances one period per SYNC and applies VALVE_CMD before the "
                         "next one, so transport latency cannot destabilise the loop (the daemon stays realtime)")
    ap.add_argument("--sample-window-s", type=float, default=None, help="override loop.sample_window_s")
    ap.add_argument("--actuation", choices=("on-sync", "on-receipt"), default="on-sync",
                    help="daemon loop.actuation and emulator valve_driver.apply_mode (default on-sync)")
    ap.add_argument("--delay-compensation-s", type=float, default=0.4e-3,
                    help="on-receipt: controller.params.delay_compensation_s for the run [s] (default 0.4e-3)")
    ap.add_argument("--skip-controller-step", action="store_true")
    ap.add_argument("--out", help="folder for configs, logs, records (default: a new temp folder)")
    args = ap.parse_args()
    if not (args.duration > 0):
        ap.error("--duration must be positive")
    if args.stall_ms and not args.stall_every_s > 0:
        ap.error("--stall-every-s must be positive")
    if args.watch and args.profile != "native":
        ap.error("--watch: the bus timeline knows the native frames only")
    interface, channel = choose_bus()
    for tool in ("chrt", "taskset"):
        if shutil.which(tool) is None and (args.placement != "free" or not args.no_rt):
            print(f"daemon_realtime: {tool} not found (util-linux)", file=sys.stderr)
            return 1
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="hydrarc-bench-"))
    out.mkdir(parents=True, exist_ok=True)
    load0 = os.getloadavg()
    where = (f"udp_multicast {channel} in a private netns (interfaces: {', '.join(interfaces())})"
             if interface == "udp_multicast" else f"{interface}/{channel}")
    print(f"# {time.strftime('%Y-%m-%d %H:%M')} {platform.node()}, {os.cpu_count()} CPUs, kernel "
          f"{platform.release()}, Python {platform.python_version()}; load {load0[0]:.2f} {load0[1]:.2f}")
    print(f"# bus {where}; profile {args.profile}; {args.controller} ({args.parameter_set or 'rig'}), "
          f"{args.trajectory}, "
          f"velocity from {args.velocity_source}; "
          f"{args.duration:g} s at 1 kHz, emulator {args.emulator_timing}; placement {args.placement}, "
          f"{'SCHED_OTHER' if args.no_rt else f'SCHED_FIFO daemon {DAEMON_FIFO} / emulator {EMULATOR_FIFO}'}; "
          f"watcher {'off' if not args.watch else 'on, operator reset ' + ('off' if args.no_recover else 'on')}; "
          f"CPU latency {'not requested' if args.no_cpu_latency or args.no_rt else '0 us'}"
          + (f"; loop watchdog {args.watchdog_s * 1e3:g} ms" if args.watchdog_s is not None else "")
          + (f"; valve timeout {args.valve_timeout_s * 1e3:g} ms" if args.valve_timeout_s is not None else "")
          + (f"; stalls {','.join(f'{v:g}' for v in args.stall_ms)} ms of the {args.stall_target} every "
             f"{args.stall_every_s:g} s from {args.stall_first_s:g} s" if args.stall_ms else "")
          + f"; recover {'off' if args.no_recover else 'on (control socket)'}"
          + f"; probe {'off' if args.no_probe else 'on'}"
          + f"; records in {out}", flush=True)
    try:
        result = run(args, interface, channel, out)
    except (RuntimeError, OSError, subprocess.SubprocessError) as exc:
        print(f"daemon_realtime: {exc}", file=sys.stderr)
        return 1
    if result.get("daemon_exit") != 0 or not (out / "summary.json").exists():
        print(f"daemon_realtime: hydrarcd exited {result.get('daemon_exit')}; see {out / 'daemon.log'}",
              file=sys.stderr)
        return 1
    load1 = os.getloadavg()
    figures = analyse(out, result)
    figures.update(load_before=load0, load_after=load1, interface=interface, channel=channel, profile=args.profile,
                   stall_ms=args.stall_ms, stall_every_s=args.stall_every_s, stall_target=args.stall_target,
                   recovery_actions=result.get("recovery"),
                   placement=args.placement, rt=not args.no_rt, duration_s=args.duration,
                   emulator_timing=args.emulator_timing, emulator_cpu_share=result.get("emulator_cpu_share"))
    print(f"# load after {load1[0]:.2f} {load1[1]:.2f} (other jobs share these 2 CPUs)")
    if not args.skip_controller_step:
        print("controller step alone (benchmarks/controller_step.py):")
        text = controller_step()
        print("  " + text.replace("\n", "\n  "))
        figures["controller_step"] = text
    (out / "result.json").write_text(json.dumps(figures, indent=2, default=str) + "\n")
    if result.get("rt_share") is not None:
        (out / "rt_share.json").write_text(json.dumps(result["rt_share"].samples) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
