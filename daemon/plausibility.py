"""Plausibility of the sensor values against what the valve is doing (pure).

A sensor that freezes -- a stuck encoder head, a frozen interface that keeps sending its last
value with a good CRC and a running counter -- passes every frame check. The law then sees a
position that does not move while it drives the valve ever harder, and the axis runs away: the
fault matrix measured 154 mm of excursion before the pressures tripped (docs/reliability.md).

:class:`FrozenEncoderCheck`: a position that is bit-for-bit the same over ``cycles`` fresh
samples while the command that acted over each interval was at least ``current_fraction`` of the
current limit is not physical -- with a tenth of the rated current the paper's axis moves
~0.1 m/s, 1000 encoder counts (0.1 um) per millisecond -- and trips ENCODER_FROZEN. A real axis
that is blocked (end stop, obstacle) with that current trips it too, which is right for a
position servo. Near standstill (the turning points of a motion, holding a load) the current is
small and the check is idle.
"""

from __future__ import annotations

from dataclasses import dataclass

from hydrarc.config import spec

__all__ = ["FrozenEncoderParams", "FrozenEncoderCheck"]


@dataclass(frozen=True)
class FrozenEncoderParams:
    """``sensors.frozen_encoder:`` of the daemon config."""

    cycles: int = spec(5, ge=0, le=1000,
                       doc="fresh ENCODER samples in a row with the same position while the valve is driven "
                           "-> ENCODER_FROZEN; 0: off [cycles]")
    current_fraction: float = spec(0.1, gt=0.0, le=1.0,
                                   doc="'driven': |command in effect| >= this fraction of "
                                       "controller.params.current_limit_a")


class FrozenEncoderCheck:
    """Counts fresh encoder samples with an unchanged position under a driving command.

    Parameters
    ----------
    cycles : int
        Samples in a row that make the fault (0: never).
    current_min_a : float
        The smallest |current| [A] that counts as driving the valve.
    """

    __slots__ = ("cycles", "current_min_a", "count", "_last_position_m")

    def __init__(self, cycles: int, current_min_a: float) -> None:
        self.cycles = cycles
        self.current_min_a = current_min_a
        self.count = 0
        self._last_position_m = float("nan")

    def reset(self) -> None:
        """Forget the history (the law disengaged: the next sample starts a new run)."""
        self.count = 0
        self._last_position_m = float("nan")

    def update(self, position_m: float, acting_current_a: float) -> bool:
        """One fresh sample [m] and the command [A] that acted over the interval it ends.
        True when the position has been frozen under a driving command for ``cycles`` samples."""
        driven = acting_current_a >= self.current_min_a or acting_current_a <= -self.current_min_a
        if driven and position_m == self._last_position_m:
            self.count += 1
        else:
            self.count = 0
        self._last_position_m = position_m
        return self.cycles > 0 and self.count >= self.cycles
