"""One time base for a control cycle: :class:`CycleTime`, made by :class:`TimeBase` (pure).

The shell knows when a cycle's SYNC went out and when its command must act; the core computes
with those instants and never reads a clock. Both timing modes make the value in one place:

* lockstep (the tests, the VM stage, the campaigns): control time ``k T``; the command acts one
  period later (on-sync) or ``delay_compensation_s`` later (on-receipt) -- the nominal horizon;
* realtime: control time is the instant SYNC ``k`` was sent, on the loop's clock since its first
  deadline; on-sync the command acts at the next deadline, so the horizon is measured per cycle.

``control_ns`` is the cycle's slot on the control grid, ``k T`` in ns: what a device profile's
supervision (heartbeat timeouts) runs on, so a lockstep run slower or faster than real time
judges the devices' heartbeats on the time the devices live in. ``now_ns`` is the receive clock
at the compute -- the clock of ``on_frame``'s ``now_ns`` -- for the operator frames' timeouts and
the supervisor's time stamps.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["CycleTime", "TimeBase"]


@dataclass(frozen=True, slots=True)
class CycleTime:
    """The times of one cycle's compute."""

    t_s: float        #: control time of the cycle's samples (its SYNC) [s]
    horizon_s: float  #: from ``t_s`` to the instant the cycle's command acts [s]
    control_ns: int   #: the cycle's slot on the control grid, ``k T`` [ns]
    now_ns: int       #: the receive clock at the compute [ns]


class TimeBase:
    """The cycle times of a loop with ``period_s``; ``on_sync``: the valve applies each command at
    the next SYNC (else on receipt, ``delay_s`` after its samples)."""

    __slots__ = ("period_s", "period_ns", "on_sync", "nominal_horizon_s")

    def __init__(self, period_s: float, on_sync: bool, delay_s: float) -> None:
        self.period_s = period_s
        self.period_ns = int(round(period_s * 1e9))
        self.on_sync = on_sync
        self.nominal_horizon_s = period_s if on_sync else delay_s

    def control_ns(self, k: int) -> int:
        """Slot ``k`` on the control grid [ns] (0 before the first cycle)."""
        return k * self.period_ns if k > 0 else 0

    def lockstep(self, k: int, now_ns: int) -> CycleTime:
        """Cycle ``k`` of a lockstep run: control time ``k T``, the nominal horizon."""
        return CycleTime(k * self.period_s, self.nominal_horizon_s, self.control_ns(k), now_ns)

    def next_deadline_ns(self, deadline_ns: int, t_sync_ns: int) -> int:
        """The first deadline on the grid of ``deadline_ns`` after the SYNC sent at ``t_sync_ns``:
        where the command of that SYNC can act (on-sync). Normally the next one; after a
        preemption between the loop's lateness check and the SYNC's send (a host stall of
        1-5 ms there) a later one -- the loop drops the slots that passed meanwhile -- never
        one at or before the SYNC (a horizon <= 0 is no prediction: the law refuses it with a
        NaN, and the supervisor went SAFE, NONFINITE_OUTPUT, issue 19)."""
        nxt = deadline_ns + self.period_ns
        if nxt <= t_sync_ns:
            nxt += ((t_sync_ns - nxt) // self.period_ns + 1) * self.period_ns
        return nxt

    def realtime(self, k: int, t_sync_ns: int, t_origin_ns: int, next_deadline_ns: int, now_ns: int) -> CycleTime:
        """Cycle ``k`` of the realtime loop: SYNC sent at ``t_sync_ns`` on the clock whose control
        time 0 is ``t_origin_ns``; on-sync its command acts at ``next_deadline_ns`` (moved to the
        first deadline after the SYNC, :meth:`next_deadline_ns`, when it is not after it)."""
        if next_deadline_ns <= t_sync_ns:
            next_deadline_ns = self.next_deadline_ns(next_deadline_ns - self.period_ns, t_sync_ns)
        horizon_s = (next_deadline_ns - t_sync_ns) * 1e-9 if self.on_sync else self.nominal_horizon_s
        return CycleTime((t_sync_ns - t_origin_ns) * 1e-9, horizon_s, self.control_ns(k), now_ns)
