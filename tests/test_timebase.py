"""The cycle's time base (daemon/cycle/timebase.py): the realtime horizon is never <= 0 (issue 19)."""

from __future__ import annotations

import pytest

from hydrarc.daemon.cycle.timebase import TimeBase

MS = 1_000_000


@pytest.mark.parametrize(("late_ns", "expected_ns"), [
    (0, 1 * MS), (2_000, 1 * MS), (999_999, 1 * MS),    # in its slot: the next deadline
    (1 * MS, 2 * MS), (1_435_000, 2 * MS),             # a period late: the one after it
    (4_918_000, 5 * MS), (5 * MS, 6 * MS),
])
def test_the_command_acts_at_the_first_deadline_after_the_sync(late_ns, expected_ns):
    tb = TimeBase(1e-3, on_sync=True, delay_s=0.0)
    deadline = 7 * MS
    assert tb.next_deadline_ns(deadline, deadline + late_ns) == deadline + expected_ns


@pytest.mark.parametrize("late_ns", [0, 500_000, 999_999, 1 * MS, 1_912_000, 4_918_000, 9_500_000])
def test_the_realtime_horizon_is_positive_and_at_most_a_period(late_ns):
    """A SYNC sent more than a period after its deadline (a preemption after the loop's lateness
    check) was given the nominal next deadline, already past: a negative horizon, the law's NaN,
    SAFE (NONFINITE_OUTPUT). Given that same stale deadline, the time base moves it on."""
    tb = TimeBase(1e-3, on_sync=True, delay_s=0.0)
    deadline, t0 = 20 * MS, 3 * MS
    t = tb.realtime(17, deadline + late_ns, t0, deadline + MS, deadline + late_ns + 10_000)
    assert 0.0 < t.horizon_s <= 1e-3
    assert t.t_s == pytest.approx((deadline + late_ns - t0) * 1e-9)
    assert t.horizon_s == pytest.approx((tb.next_deadline_ns(deadline, deadline + late_ns) - deadline - late_ns) * 1e-9)
