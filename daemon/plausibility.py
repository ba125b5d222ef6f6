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

__all__ = ["FrozenEncoderParams", "FrozenEncoderCheck", "FrozenPressureParams", "FrozenPressureCheck",
           "ChatteringParams", "ChatteringMonitor", "OverloadParams", "OverloadCheck"]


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


# -- a stuck pressure transducer ---------------------------------------------------------------

@dataclass(frozen=True)
class FrozenPressureParams:
    """``sensors.frozen_pressure:`` of the daemon config."""

    cycles: int = spec(20, ge=0, le=1000,
                       doc="fresh PRESSURE samples in a row with P1 and P2 unchanged while the spool swung "
                           "-> PRESSURE_FROZEN; 0: off [cycles]")
    spool_swing_fraction: float = spec(0.02, gt=0.0, le=2.0,
                                       doc="'swung': the spool's range over those samples >= this fraction of "
                                           "its stroke at the current limit (Kv * current_limit_a)")


class FrozenPressureCheck:
    """P1 and P2 bit-for-bit the same over ``cycles`` fresh samples while the spool travelled at
    least ``spool_swing_m``: not physical, so a stuck transducer (PRESSURE_FROZEN).

    Why it can be told: the load pressure obeys ``(Vt / 4 beta_e) dPL/dt = QL - A x2 - Ct PL``
    (the paper's eq. 2); with PL constant the flow ``QL ~ Kq xv sqrt(Ps - sgn(xv) PL)`` must be
    matched by the piston's velocity alone, and the unchanged pressure (hence unchanged force,
    ``m dx2/dt = A PL - b x2 - F``) cannot change that velocity. How small a swing is proof: 2 %
    of the stroke (65 um of 3.24 mm) changes QL by 5.1e-6 m3/s at PL = 0 (Kq 3.42e-5, sqrt(Ps/2));
    for the piston to absorb it (dv = QL / A = 15 mm/s) within the 20 samples the mass (100 kg)
    needs 76 N more, a load-pressure change of 0.23 MPa -- 900 times the transducer's 250 Pa step;
    not absorbed, the oil's compression changes PL faster still. The earlier 20 % missed a stuck
    transducer on the fast sine with the rig's set (issue 17), whose spool swings 2.6 % of its
    stroke in 20 samples (median) and never 20 % after the first second; the standing axis's
    jitter stays below 0.4 % (hold, both sets), so 2 % keeps a 5x margin over a rest. Where it
    cannot be told: a transducer stuck while the valve holds still (a standing axis, a steady
    load, a steady slow motion) reads what a healthy one would; the supply pressure PS,
    regulated and constant, never. Those are documented (docs/reliability.md), not detected.
    """

    __slots__ = ("cycles", "spool_swing_m", "count", "_p1", "_p2", "_spool", "_pos")

    def __init__(self, cycles: int, spool_swing_m: float) -> None:
        self.cycles = cycles
        self.spool_swing_m = spool_swing_m
        self._spool = [0.0] * max(cycles, 1)
        self.reset()

    def reset(self) -> None:
        """Forget the history (the law disengaged)."""
        self.count = 0
        self._p1 = self._p2 = float("nan")
        self._pos = 0

    def update(self, p1_pa: float, p2_pa: float, spool_m: float) -> bool:
        """One fresh sample [Pa] and the spool [m] at it; True when the pressures stood still over
        the last ``cycles`` samples while the spool's range over them reached ``spool_swing_m``."""
        ring, pos = self._spool, self._pos
        ring[pos] = spool_m
        self._pos = pos + 1 if pos + 1 < len(ring) else 0
        if p1_pa == self._p1 and p2_pa == self._p2:
            self.count += 1
        else:
            self.count = 0
        self._p1, self._p2 = p1_pa, p2_pa
        n = self.cycles
        if n <= 0 or self.count < n:
            return False
        return max(ring) - min(ring) >= self.spool_swing_m


# -- a load beyond the stall force ---------------------------------------------------------------

@dataclass(frozen=True)
class OverloadParams:
    """``sensors.overload:`` of the daemon config (measured in docs/reliability.md, issue 22)."""

    cycles: int = spec(50, ge=0, le=10000,
                       doc="fresh PRESSURE samples in a row with |P1 - P2| >= supply_fraction x PS -> OVERLOAD; "
                           "0: off [cycles]")
    supply_fraction: float = spec(1.0, gt=0.0, le=2.0,
                                  doc="'at the stall force': the load pressure |P1 - P2| at or above this "
                                      "fraction of the supply pressure PS")


class OverloadCheck:
    """The load pressure at the actuator's stall force for ``cycles`` fresh samples in a row: a load
    the axis cannot hold (OVERLOAD).

    Why this is the test: the largest force a valve-controlled cylinder makes is ``A Ps`` (one
    chamber at supply, the other at tank; the paper's axis 3.35e-4 m2 x 10.34 MPa = 3.47 kN). A
    load beyond it drives the piston back against the supply: the loaded chamber is compressed
    above PS (its flow reverses through the valve into the supply line), so ``|P1 - P2| >= PS``
    lasts for as long as the load does -- until PRESSURE_LIMIT (13.5 MPa) or the soft limit, far
    from where it started. A load the axis can hold reaches the stall force only in the step's
    transient, while the law builds up the pressure: measured (lockstep, sine, 12 noise seeds and
    step instants each), 12 samples at 3 kN with the rig's set, 43 with the paper's (r1k), 19 at
    3.3 kN (rig), 0 at 1.5 kN; a 6 kN step stays there until PRESSURE_LIMIT at 104, a 4 kN step
    until POSITION_LIMIT at 311. 50 samples catches both with a tracking error of 33 mm (6 kN)
    and 10 mm (4 kN) instead of 115 mm and the soft limit. The edge, by design: a load at 95 % of
    the stall force with the paper's set (r1k, 3.3 kN) rides the stall force for 85-107 samples of
    its step and trips -- a load that leaves the axis no margin to follow a trajectory.
    """

    __slots__ = ("cycles", "supply_fraction", "count")

    def __init__(self, cycles: int, supply_fraction: float) -> None:
        self.cycles = cycles
        self.supply_fraction = supply_fraction
        self.count = 0

    def reset(self) -> None:
        """Forget the run (the law disengaged)."""
        self.count = 0

    def update(self, p1_pa: float, p2_pa: float, supply_pa: float) -> bool:
        """One fresh pressure sample [Pa]; True once ``cycles`` of them in a row had the load
        pressure at or beyond ``supply_fraction`` x PS."""
        load_pa = p1_pa - p2_pa
        limit_pa = self.supply_fraction * supply_pa
        if load_pa >= limit_pa or -load_pa >= limit_pa:
            self.count += 1
        else:
            self.count = 0
        return 0 < self.cycles <= self.count


# -- the law's chattering ------------------------------------------------------------------------

@dataclass(frozen=True)
class ChatteringParams:
    """``sensors.chattering:`` of the daemon config."""

    window_cycles: int = spec(100, ge=0, le=10000,
                              doc="the monitor's window of commands; 0: off [cycles]")
    full_scale_fraction: float = spec(0.9, gt=0.0, le=1.0,
                                      doc="'full scale': |command| >= this fraction of "
                                          "controller.params.current_limit_a")
    share: float = spec(0.8, gt=0.0, le=1.0,
                        doc="warning when this share of the window's cycles flipped a full-scale command's sign")
    safe: bool = False  #: also trip SAFE (CHATTERING) while the warning holds


class ChatteringMonitor:
    """The share of cycles, over the last ``window_cycles``, whose command flipped sign between two
    full-scale values (|u| >= ``full_scale_a`` both) -- the law's limit cycle at the Nyquist rate
    the soak found after mass changes (+-0.1 A alternating every cycle). It does not move the axis
    (the spool averages it away) but wears a real valve's torque motor and spool.

    :attr:`warning` is on while the share is at least ``share`` (it turns off below half of it:
    hysteresis, so one episode is one warning); :attr:`episodes` counts the warnings.
    """

    __slots__ = ("window_cycles", "full_scale_a", "on_flips", "off_flips", "warning", "episodes", "flips",
                 "_ring", "_pos", "_last_a")

    def __init__(self, window_cycles: int, full_scale_a: float, share: float) -> None:
        self.window_cycles = window_cycles
        self.full_scale_a = full_scale_a
        n = max(window_cycles, 1)
        self.on_flips = max(1, int(round(share * n)))
        self.off_flips = self.on_flips // 2
        self._ring = [0] * n
        self.episodes = 0
        self.reset()

    def reset(self) -> None:
        """Forget the window (the valve no longer driven); a warning ends."""
        for i in range(len(self._ring)):
            self._ring[i] = 0
        self._pos = 0
        self.flips = 0
        self._last_a = 0.0
        self.warning = False

    def update(self, current_a: float) -> bool:
        """One cycle's command [A]; returns True when the warning just turned on."""
        if self.window_cycles <= 0:
            return False
        fs, last = self.full_scale_a, self._last_a
        flip = 1 if ((current_a >= fs and last <= -fs) or (current_a <= -fs and last >= fs)) else 0
        self._last_a = current_a
        ring, pos = self._ring, self._pos
        self.flips += flip - ring[pos]
        ring[pos] = flip
        self._pos = pos + 1 if pos + 1 < len(ring) else 0
        if not self.warning and self.flips >= self.on_flips:
            self.warning = True
            self.episodes += 1
            return True
        if self.warning and self.flips <= self.off_flips:
            self.warning = False
        return False
