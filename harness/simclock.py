"""A simulated clock and bus for the realtime loop (pure: no wall clock, no bus, no threads).

The real daemon shell (:class:`hydrarc.daemon.loop.DaemonLoop` in ``realtime`` timing), a real
core and a real emulator node (:class:`hydrarc.profiles.native.node.EmulatorNode` or
:class:`hydrarc.profiles.canopen.node.CanopenEmulatorNode`, in ``realtime`` mode) run on one
simulated clock: a discrete-event bus (:class:`World`) delivers the node's answer to a SYNC after
a drawn arrival delay, the daemon's clock advances by ``tick_ns`` per read (and by the drawn
compute time where the caller adds it), and now and then the daemon stalls before a SYNC. A run
is a pure function of its seed: benchmarks/timing_robustness.py prints figures from it, and the
tests of the realtime loop over the CANopen profile assert on it.

Distributions (from what benchmarks/README.md measured on the 2-core CI VM over udp_multicast):
sample arrival after SYNC 80 % uniform 0.16-0.45 ms, 20 % uniform 0.45-0.9 ms
(``arrival_scale`` stretches it); compute lognormal, median 90 us, p99 ~250 us, plus 1 %
outliers log-uniform 0.25-3 ms; a stall of 1-3 ms with probability ``stall_rate`` per cycle.

Planned stalls (``World(stalls=...)``, the simulated ``SIGSTOP``/``SIGCONT`` of
benchmarks/daemon_realtime.py ``--stall-ms``): :class:`Stall` ``(at_ns, duration_ns, target)``,
target ``daemon`` (the daemon's next bus call returns only after the stall), ``emulator`` (the
node receives nothing and does no idle work during it; what the daemon sent meanwhile reaches
it together at the stall's end, each frame with its send time as its receive time, as a kernel
socket queue with receive timestamps) or ``both``. Where the daemon is stopped: ``point``
``recv`` (its next bus read, as above) or ``clock`` (its next clock read: a preemption anywhere in
the code, e.g. between the loop's lateness check and the read of the SYNC's send time -- the
``SIGSTOP`` that lands between two instructions).
"""

from __future__ import annotations

import dataclasses
import heapq
import itertools
import math
from typing import Any

import can
import numpy as np

__all__ = ["TimingModel", "World", "SimBus", "Stall", "MS"]

MS = 1_000_000


@dataclasses.dataclass(frozen=True)
class TimingModel:
    """The drawn delays (see the module docstring); all zero: the ideal loop."""

    arrival_scale: float = 1.0
    compute: bool = True
    stall_rate: float = 1e-3
    stall_ms: tuple[float, float] = (1.0, 3.0)  # a stall's length, uniform [ms]
    frame_gap_ns: int = 20_000   # between the frames of one answer (wire time of a frame ~ 0.1 ms at 1 Mbit/s)
    tick_ns: int = 1_000         # every clock read costs this much (the code between two reads)
    #: the devices' synchronous window length 0x1007 [ns] (0: none): a synchronous PDO whose drawn
    #: send time is later than this after its SYNC is discarded by the device (CiA 301)
    sync_window_ns: int = 0
    #: the emulator's catch-up after a stall of its own [ns per SYNC of its backlog]: a resumed
    #: node integrates its plant over every period it missed (one period per queued SYNC, with
    #: that SYNC's command) before it can sample at the newest SYNC, so its answer leaves this
    #: long after it resumed, and what the daemon sends meanwhile queues into a next backlog
    #: (0: the ideal node, which answers at once). Measured (issue 19, session 4): one period of
    #: the two-chamber plant costs ~70 us of Python on this VM, the frames of a cycle ~20-30 us.
    node_catch_up_ns: int = 0


@dataclasses.dataclass(frozen=True)
class Stall:
    """A planned stall: from ``at_ns`` for ``duration_ns``, of the ``daemon``, the ``emulator``
    or ``both``."""

    at_ns: int
    duration_ns: int
    target: str = "both"
    point: str = "recv"  #: the daemon stops at its next ``recv`` (bus read) or its next ``clock`` read

    def __post_init__(self) -> None:
        if self.target not in ("daemon", "emulator", "both"):
            raise ValueError(f"Stall.target: {self.target!r} (daemon, emulator or both)")
        if self.point not in ("recv", "clock"):
            raise ValueError(f"Stall.point: {self.point!r} (recv or clock)")


class World:
    """The simulated clock and the bus between the daemon and the emulator node."""

    def __init__(self, model: TimingModel, seed: int, sync_id: int, node_ids, stalls=(), sync_pdo_ids=()) -> None:
        self.model = model
        self.sync_pdo_ids = frozenset(sync_pdo_ids)  # the node's synchronous PDOs (0x1007 applies to them)
        self.window_discarded = 0  #: synchronous PDOs the devices discarded after their window
        self.sync_id = sync_id
        self.node_ids = frozenset(node_ids)  # the frames of the daemon the node receives (SYNC among them)
        self.rng = np.random.default_rng(seed)
        self.now_ns = 0
        self._queue: list[tuple[int, int, can.Message]] = []  # frames on their way to the daemon
        self._seq = itertools.count()
        self.node: Any = None  # EmulatorNode or CanopenEmulatorNode: handle(msg, now_ns), idle(now_ns)
        self._node_idle_ns = 0
        self._answer_at_ns = 0
        self._answer_frames = 0
        self._sync_ns = 0
        self.stalls = 0
        self.node_busy_ns = 0  #: the node's catch-up time after its stalls, in all [ns]
        # planned stalls, in time order: the daemon's (taken at its next bus call) and the node's
        plan = sorted(stalls, key=lambda st: st.at_ns)
        self._daemon_stalls = [st for st in plan if st.target in ("daemon", "both") and st.point == "recv"]
        self._clock_stalls = [st for st in plan if st.target in ("daemon", "both") and st.point == "clock"]
        self._node_stalls = [(st.at_ns, st.at_ns + st.duration_ns) for st in plan if st.target in ("emulator", "both")]
        self._node_inbox: list[tuple[can.Message, int]] = []  # received by a stalled node, with their times
        self.daemon_stalls_taken: list[tuple[int, int]] = []  #: (start, end) of each planned daemon stall [ns]

    # the clocks
    def daemon_clock(self) -> int:
        self.now_ns += self.model.tick_ns
        if self._clock_stalls and self._clock_stalls[0].at_ns <= self.now_ns:
            self._daemon_stall(self._clock_stalls)  # stopped right before this read returns
        return self.now_ns

    def node_clock(self) -> int:
        return self.now_ns

    def node_stalled(self, t_ns: int) -> bool:
        """The node is stopped at ``t_ns`` (a planned stall)."""
        for a, b in self._node_stalls:
            if a <= t_ns < b:
                return True
            if a > t_ns:
                break
        return False

    def _node_resumes(self, t_ns: int) -> None:
        """A node stall ended at ``t_ns``: it takes what the daemon sent meanwhile, at once, and
        answers after its catch-up (``TimingModel.node_catch_up_ns`` per queued SYNC), busy until
        then: what comes meanwhile is its next backlog."""
        inbox, self._node_inbox = self._node_inbox, []
        busy_ns = self.model.node_catch_up_ns * sum(1 for msg, _ in inbox if msg.arbitration_id == self.sync_id)
        self._answer_at_ns = t_ns + busy_ns
        self._answer_frames = 0
        self.node.serve_backlog(inbox)
        if busy_ns:
            self.node_busy_ns += busy_ns
            self._node_stalls.insert(0, (t_ns, t_ns + busy_ns))

    def _advance(self, t_ns: int, until_frame: bool = False) -> bool:
        """Time passes to ``t_ns``: the node's periodic idle work on the way (none while it is
        stalled; at a stall's end its backlog). ``until_frame``: stop as soon as that work put a
        frame on its way to the daemon that arrives by ``t_ns`` (a daemon waiting in ``recv``
        gets it when it arrives, not at the end of its wait); returns True then."""
        node = self.node
        stalls = self._node_stalls
        while True:
            if until_frame and self._queue and self._queue[0][0] <= t_ns:
                return True
            next_idle = self._node_idle_ns
            next_end = stalls[0][1] if stalls else None
            if next_end is not None and next_end <= t_ns and next_end <= next_idle:
                stalls.pop(0)
                self.now_ns = max(self.now_ns, next_end)
                if self._node_inbox:
                    self._node_resumes(self.now_ns)
                continue
            if next_idle > t_ns:
                break
            self.now_ns = max(self.now_ns, next_idle)
            if not self.node_stalled(self.now_ns):
                node.idle(self.now_ns)
            self._node_idle_ns += MS
        self.now_ns = max(self.now_ns, t_ns)
        return False

    def elapse(self, ns: int) -> None:
        """``ns`` of time pass on the simulated clock (the daemon computing, a silent bus)."""
        self._advance(self.now_ns + ns)

    def spend_compute(self) -> None:
        """The daemon computes for a drawn time (:meth:`compute_ns`)."""
        self._advance(self.now_ns + self.compute_ns())

    # draws
    def arrival_ns(self) -> int:
        m = self.model
        if m.arrival_scale == 0.0:
            return 0
        u = self.rng.random()
        ms = self.rng.uniform(0.16, 0.45) if u < 0.8 else self.rng.uniform(0.45, 0.9)
        return int(ms * m.arrival_scale * MS)

    def compute_ns(self) -> int:
        if not self.model.compute:
            return 0
        if self.rng.random() < 0.01:  # the tail beyond p99, log-uniform up to 3 ms
            return int(0.25 * MS * math.exp(self.rng.uniform(0.0, math.log(12.0))))
        return int(90_000 * math.exp(0.43 * self.rng.standard_normal()))  # p99 ~ 90 e^(2.33 * 0.43) ~ 245 us

    # the emulator node's side of the bus
    def node_sends(self, msg: can.Message) -> None:
        t = self._answer_at_ns + self._answer_frames * self.model.frame_gap_ns
        self._answer_frames += 1
        w = self.model.sync_window_ns
        if w and msg.arbitration_id in self.sync_pdo_ids and t - self._sync_ns > w:
            self.window_discarded += 1
            return
        heapq.heappush(self._queue, (max(t, self.now_ns), next(self._seq), msg))

    # the daemon's side
    def daemon_sends(self, msg: can.Message) -> None:
        fid = msg.arbitration_id
        if fid not in self.node_ids:
            return  # telemetry and the like: nobody listens here
        copy = can.Message(arbitration_id=fid, is_extended_id=False, dlc=msg.dlc, data=bytes(msg.data))
        if self.node_stalled(self.now_ns):  # queued at the node with its receive time
            self._node_inbox.append((copy, self.now_ns))
            return
        if fid == self.sync_id:  # the node answers after the drawn delay
            self._sync_ns = self.now_ns
            self._answer_at_ns = self.now_ns + self.arrival_ns()
            self._answer_frames = 0
        else:
            self._answer_at_ns = self.now_ns
            self._answer_frames = 0
        self.node.handle(copy, self.now_ns)

    def _daemon_stall(self, plan: list[Stall] | None = None) -> None:
        """A planned daemon stall that is due: the daemon's time jumps over it."""
        if plan is None:
            plan = self._daemon_stalls
        while plan and plan[0].at_ns <= self.now_ns:
            st = plan.pop(0)
            end = max(self.now_ns, st.at_ns + st.duration_ns)
            self.daemon_stalls_taken.append((self.now_ns, end))
            self._advance(end)

    def daemon_recv(self, timeout_s: float | None) -> can.Message | None:
        if self._daemon_stalls and self._daemon_stalls[0].at_ns <= self.now_ns:
            self._daemon_stall()
        if self.model.stall_rate and self.rng.random() < self.model.stall_rate / 4:  # ~4 recv calls a cycle
            self.stalls += 1
            self._advance(self.now_ns + int(self.rng.uniform(*self.model.stall_ms) * MS))
        limit = self.now_ns + (int(timeout_s * 1e9) if timeout_s is not None else 10 * MS)
        # (a frame the node sends while the daemon waits -- at its stall's end, from its idle
        # work -- is received when it arrives, within the same wait)
        while not (self._queue and self._queue[0][0] <= limit):
            if not self._advance(limit, until_frame=True):
                return None
        t, _, msg = heapq.heappop(self._queue)
        self._advance(t)
        msg.timestamp = t / 1e9  # its arrival on the simulated clock, as a kernel receive timestamp
        return msg


class SimBus(can.BusABC):
    """The daemon's bus: frames to and from :class:`World`."""

    def __init__(self, world: World, side: str) -> None:  # noqa: D107 (no super().__init__: no config merging)
        self.world = world
        self.side = side
        self._filters = None
        self._periodic_tasks = []
        self.channel_info = f"simulated {side}"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:  # noqa: ARG002
        if self.side == "daemon":
            self.world.daemon_sends(msg)
        else:
            self.world.node_sends(msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self.world.daemon_recv(timeout)

    def _recv_internal(self, timeout):  # pragma: no cover -- recv is overridden
        return None, False

    def shutdown(self) -> None:
        pass
