"""Plausibility of the sensor values against what the valve is doing (pure).

A sensor that freezes -- a stuck encoder head, a frozen interface that keeps sending its last
value with a good CRC and a running counter -- passes every frame check. The law then sees a
position that does not move while it drives the valve ever harder, and the axis runs away: the
fault matrix measured 154 mm of excursion before the pressures tripped (docs/reliability.md).

:class:`FrozenEncoderCheck`: a position that is bit-for-bit the same over ``cycles`` fresh
samples while the command that acted over those intervals averaged at least ``current_fraction``
of the current limit is not physical -- with a tenth of the rated current the paper's axis moves
~0.1 m/s, 1000 encoder counts (0.1 um) per millisecond -- and trips ENCODER_FROZEN. A real axis
that is blocked (end stop, obstacle) with that current trips it too, which is right for a
position servo. Near standstill (the turning points of a motion, holding a load) the current is
small and the check is idle. The *average* is what counts because a command that alternates
between +limit and -limit every cycle (the law chattering, seen in the soak after mass changes)
moves the slow valve spool (6.4 ms) by nothing on average, and the axis then rightly stands
still; hence also an even default window (6), over which a perfect alternation averages to 0.
"""

from __future__ import annotations

from dataclasses import dataclass

from hydrarc.config import spec

__all__ = ["FrozenEncoderParams", "FrozenEncoderCheck"]


@dataclass(frozen=True)
class FrozenEncoderParams:
    """``sensors.frozen_encoder:`` of the daemon config."""

    cycles: int = spec(6, ge=0, le=1000,
                       doc="fresh ENCODER samples in a row with the same position while the valve is driven "
                           "-> ENCODER_FROZEN; 0: off [cycles]")
    current_fraction: float = spec(0.1, gt=0.0, le=1.0,
                                   doc="'driven': |the commands of those intervals, averaged| >= this fraction "
                                       "of controller.params.current_limit_a")


class FrozenEncoderCheck:
    """Counts fresh encoder samples with an unchanged position; trips when there are ``cycles``
    of them in a row and the commands of those intervals average a driving current.

    Parameters
    ----------
    cycles : int
        Samples in a row that make the fault (0: never).
    current_min_a : float
        The smallest |average current| [A] that counts as driving the valve.
    """

    __slots__ = ("cycles", "current_min_a", "count", "_last_position_m", "_currents", "_pos", "_sum_a")

    def __init__(self, cycles: int, current_min_a: float) -> None:
        self.cycles = cycles
        self.current_min_a = current_min_a
        self._currents = [0.0] * max(cycles, 1)  # the last ``cycles`` acting currents, a ring
        self.reset()

    def reset(self) -> None:
        """Forget the history (the law disengaged: the next sample starts a new run)."""
        self.count = 0
        self._last_position_m = float("nan")
        for i in range(len(self._currents)):
            self._currents[i] = 0.0
        self._pos = 0
        self._sum_a = 0.0

    def update(self, position_m: float, acting_current_a: float) -> bool:
        """One fresh sample [m] and the command [A] that acted over the interval it ends.
        True when the position has been frozen over the last ``cycles`` intervals and their
        commands average at least ``current_min_a`` in magnitude."""
        ring, pos = self._currents, self._pos
        self._sum_a += acting_current_a - ring[pos]
        ring[pos] = acting_current_a
        self._pos = pos + 1 if pos + 1 < len(ring) else 0
        if position_m == self._last_position_m:
            self.count += 1
        else:
            self.count = 0
        self._last_position_m = position_m
        n = self.cycles
        if n <= 0 or self.count < n:
            return False
        mean_a = self._sum_a / n
        return mean_a >= self.current_min_a or mean_a <= -self.current_min_a
