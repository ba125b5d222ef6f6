"""The daemon loop's timing figures: histograms, per-cycle records, the run's figures (pure data).

:class:`LoopTiming` is what ``--timing-json`` and the summary's ``timing`` report; it owns the
loop's histograms and records, and counts each cycle's deadline miss into the core's
:class:`~hydrarc.daemon.cycle.stats.RunStatistics` (the one count TELEM_STATUS and the summary read).
Preallocated: nothing here allocates per cycle.
"""

from __future__ import annotations

import math
from array import array
from dataclasses import dataclass, field

from hydrarc.daemon.cycle.stats import RunStatistics

__all__ = ["TimingHistogram", "TimingRecords", "LoopTiming", "RunResult"]


class TimingHistogram:
    """Fixed-size histogram of durations [ns]: 1 us bins up to ``max_us`` (10 ms, the loop
    watchdog), one overflow bin, the exact maximum. Preallocated; :meth:`add` is one division, one index, no allocation.

    Quantiles are read at 1 us resolution (the bin's upper edge); a quantile in the overflow bin
    is reported as the exact maximum.
    """

    __slots__ = ("counts", "n", "max_ns", "_last")

    def __init__(self, max_us: int = 10_000) -> None:
        self.counts = array("q", bytes(8 * (max_us + 1)))
        self._last = max_us
        self.n = 0
        self.max_ns = 0

    def add(self, ns: int) -> None:
        i = ns // 1000 if ns > 0 else 0
        self.counts[i if i < self._last else self._last] += 1
        self.n += 1
        if ns > self.max_ns:
            self.max_ns = ns

    def quantile_us(self, q: float) -> float | None:
        """The ``q``-quantile [us] (upper edge of its 1 us bin), None when empty."""
        if self.n == 0:
            return None
        rank = max(1, math.ceil(q * self.n))
        seen = 0
        for i, c in enumerate(self.counts):
            seen += c
            if seen >= rank:
                return self.max_ns / 1e3 if i == self._last else min(i + 1.0, self.max_ns / 1e3)
        return self.max_ns / 1e3

    def report(self) -> dict:
        """``{"n", "p50_us", "p99_us", "p999_us", "max_us"}``."""
        return {"n": self.n, "p50_us": self.quantile_us(0.5), "p99_us": self.quantile_us(0.99),
                "p999_us": self.quantile_us(0.999), "max_us": self.max_ns / 1e3 if self.n else None}


class TimingRecords:
    """Per-cycle records of a run (``DaemonLoop(record_timing=True)``): preallocated int64
    arrays of ``capacity`` cycles, filled in order; cycles beyond the capacity are not recorded
    (``dropped``). Columns: ``cycle_index``, ``compute_ns`` (samples in -> VALVE_CMD sent),
    ``core_ns`` (:meth:`ControlCycle.compute` alone), ``cycle_ns`` (SYNC sent -> VALVE_CMD sent),
    ``jitter_ns`` (SYNC sent - deadline; 0 in lockstep)."""

    COLUMNS = ("cycle_index", "compute_ns", "core_ns", "cycle_ns", "jitter_ns")

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.n = 0
        self.dropped = 0
        self.cycle_index, self.compute_ns, self.core_ns, self.cycle_ns, self.jitter_ns = (
            array("q", bytes(8 * capacity)) for _ in self.COLUMNS)

    def columns(self) -> dict[str, memoryview]:
        """Column name -> the ``n`` filled entries (``numpy.asarray`` takes them without a copy)."""
        return {name: memoryview(getattr(self, name))[: self.n] for name in self.COLUMNS}


@dataclass
class LoopTiming:
    """Timing figures of a run (realtime mode; lockstep fills what applies).

    ``compute`` = samples complete (or window closed) -> VALVE_CMD sent; ``core`` = the
    :meth:`ControlCycle.compute` call alone; ``cycle`` = SYNC sent -> VALVE_CMD sent;
    ``start late`` = SYNC sent - deadline ``t0 + k T``; ``period jitter`` = |change of the start
    lateness between consecutive cycles| = |SYNC-to-SYNC interval - the periods between them|.
    The histograms are always kept (fixed size, no allocation per cycle); ``law`` histograms
    only over the cycles in which the control law ran. ``records`` (per cycle) only when
    ``DaemonLoop(record_timing=True)``.
    """

    #: the core's run statistics, which own the deadline misses (:attr:`deadline_misses`)
    stats: RunStatistics = field(default_factory=lambda: RunStatistics(1e-3))
    skipped_cycles: int = 0
    watchdog_misses: int = 0
    max_cycle_ns: int = 0
    max_compute_ns: int = 0
    max_jitter_ns: int = 0
    compute: TimingHistogram = field(default_factory=TimingHistogram)
    compute_law: TimingHistogram = field(default_factory=TimingHistogram)
    core_law: TimingHistogram = field(default_factory=TimingHistogram)
    cycle: TimingHistogram = field(default_factory=TimingHistogram)
    start_late: TimingHistogram = field(default_factory=TimingHistogram)
    period_jitter: TimingHistogram = field(default_factory=TimingHistogram)
    #: realtime: when the idle wait (``bus.recv``) returned, after the spin's start ``deadline -
    #: spin_s`` -- the wake-up latency the spin has to cover (its p99.9 well under ``spin_s``: the
    #: spin is long enough; the spin is the loop's largest CPU cost, issue 19)
    wake_late: TimingHistogram = field(default_factory=TimingHistogram)
    records: TimingRecords | None = None
    _last_late_ns: int | None = field(default=None, init=False, repr=False)  # the previous start lateness

    @property
    def deadline_misses(self) -> int:
        """Cycles whose VALVE_CMD left after the next deadline, and dropped slots (counted in the
        core's :class:`RunStatistics`: TELEM_STATUS and the summary read the same count)."""
        return self.stats.deadline_misses

    def report(self, mode: str, period_s: float) -> dict:
        """The figures as JSON-ready dict (``--timing-json``, ``summary.timing``)."""
        return {
            "mode": mode, "period_s": period_s, "cycles": self.cycle.n,
            "deadline_misses": self.deadline_misses, "skipped_cycles": self.skipped_cycles,
            "watchdog_misses": self.watchdog_misses,
            "max_cycle_s": self.max_cycle_ns * 1e-9, "max_compute_s": self.max_compute_ns * 1e-9,
            "max_jitter_s": self.max_jitter_ns * 1e-9,
            "compute_us": self.compute.report(), "compute_law_us": self.compute_law.report(),
            "core_compute_law_us": self.core_law.report(), "cycle_us": self.cycle.report(),
            "start_late_us": self.start_late.report() if mode == "realtime" else None,
            "period_jitter_us": self.period_jitter.report() if mode == "realtime" else None,
            "wake_late_us": self.wake_late.report() if mode == "realtime" else None,
            "histogram_resolution_us": 1.0,
        }

    def account(self, k: int, t_sync: int, t_in: int, t_core: int, t_out: int, deadline_ns: int | None,
                period_ns: int, law_ran: bool) -> int:
        """One cycle's times [ns on the loop's clock] into the figures: SYNC sent at ``t_sync``,
        compute from ``t_in`` to ``t_core``, command sent at ``t_out``; realtime ``deadline_ns``
        the cycle's deadline (a command after the next one is a deadline miss). Returns the
        cycle time (SYNC sent -> command sent)."""
        cycle_ns = t_out - t_sync
        compute_ns = t_out - t_in
        if cycle_ns > self.max_cycle_ns:
            self.max_cycle_ns = cycle_ns
        if compute_ns > self.max_compute_ns:
            self.max_compute_ns = compute_ns
        self.compute.add(compute_ns)
        self.cycle.add(cycle_ns)
        if law_ran:
            self.compute_law.add(compute_ns)
            self.core_law.add(t_core - t_in)
        jitter_ns = 0
        if deadline_ns is not None:
            jitter_ns = t_sync - deadline_ns
            if jitter_ns > self.max_jitter_ns:
                self.max_jitter_ns = jitter_ns
            self.start_late.add(jitter_ns)
            last = self._last_late_ns
            if last is not None:
                d = jitter_ns - last
                self.period_jitter.add(d if d >= 0 else -d)
            self._last_late_ns = jitter_ns
            if t_out > deadline_ns + period_ns:
                self.stats.deadline_misses += 1
        rec = self.records
        if rec is not None:
            i = rec.n
            if i < rec.capacity:
                rec.cycle_index[i] = k
                rec.compute_ns[i] = compute_ns
                rec.core_ns[i] = t_core - t_in
                rec.cycle_ns[i] = cycle_ns
                rec.jitter_ns[i] = jitter_ns
                rec.n = i + 1
            else:
                rec.dropped += 1
        return cycle_ns


@dataclass
class RunResult:
    """How a run ended: ``reason`` is ``"duration"``, ``"signal"`` or ``"error"``."""

    reason: str
    cycles: int
    timing: LoopTiming
