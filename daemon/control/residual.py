"""theta2 from the motion equation's one-step residual (the ``rig-residual`` set).

The law's motion equation in scaled units (paper eq. 5) is linear in theta1, theta2::

    x2' = theta1 y + theta2,     y = x3 - b_bar x2 - Ffc_bar(x2)

Between two samples ``k-1, k`` (period ``T``) the measured velocity and load pressure give one
equation ``a[k] = phi[k]^T (theta1, theta2)`` with ``a[k] = (x2[k] - x2[k-1]) / T`` and
``phi[k] = ((y[k] + y[k-1]) / 2, 1)``. :class:`MotionResidualEstimator` is a Kalman filter on
it with ``(theta1, theta2)`` a random walk::

    g = P phi / (r + phi^T P phi),  theta += g (a - phi^T theta),  P <- P - g phi^T P + Q

``Q = diag(q1, q2)``: theta2 (the lumped disturbance, which steps with the load force and the
friction) walks fast, theta1 (the mass) slowly -- a change of ``a`` that ``y`` does not explain
is attributed to theta2, and theta1 only moves where ``y`` varies (its gain ``~ P11 y``): no
covariance wind-up at rest (P grows by Q, bounded by ``P0``), no forgetting to tune. Each
estimate is projected into the law's box after every update.

Why it exists (docs/robustness.md, "Issue 17, session 3"): the rig's gradient adaptation moves
theta2 through the valve loop at the rate the sampled loop's margin allows, so a step of the
load force is 0.8x the baseline; this estimate closes no loop through the valve. The law
(:class:`~.arc.ArcController`) loads theta2 from here and keeps its gradient adaptation on theta2
as an *offset* on top of it: the gradient also absorbs what the motion equation cannot see (a
flow-equation mismatch: leakage, supply) -- without it a low-supply, leaky plant lagged 250 um
at constant velocity. The filter's theta1 only forms the residual: the law keeps its own
gradient estimate of theta1 -- loaded from here as well, the one-step mass estimate from a noisy
velocity locked 11 of 100 two-chamber plants with realistic sensors up at rest.

Pure and allocation-free (2x2 algebra by hand): one call per control period.
"""

from __future__ import annotations

import math

__all__ = ["MotionResidualEstimator", "RESIDUAL_Q", "RESIDUAL_R", "RESIDUAL_P0_STD"]

#: random-walk variances per update of theta1 [-] and theta2 [(m/s^2)^2] (measured: study 1's
#: hard plants and the four scenarios, docs/robustness.md)
RESIDUAL_Q = (1e-3, 1.0)
#: variance of the one-step acceleration residual [(m/s^2)^2]
RESIDUAL_R = 1.0
#: prior standard deviations of theta1 and theta2, and the covariance's bounds
RESIDUAL_P0_STD = (1.0, 4.0)


class MotionResidualEstimator:
    """Kalman filter of ``(theta1, theta2)`` on ``x2' = theta1 y + theta2`` (module docstring).

    Parameters
    ----------
    lo, hi : the box of ``(theta1, theta2)`` (the law's ``theta_min``, ``theta_max``).
    """

    def __init__(self, lo: tuple[float, float], hi: tuple[float, float],
                 q: tuple[float, float] = RESIDUAL_Q, r: float = RESIDUAL_R,
                 p0_std: tuple[float, float] = RESIDUAL_P0_STD) -> None:
        self._lo, self._hi = lo, hi
        self._q1, self._q2 = q
        self._r = r
        self._p0 = (p0_std[0] * p0_std[0], p0_std[1] * p0_std[1])
        self.reset(0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]))

    def reset(self, theta1: float, theta2: float) -> None:
        """Start again from ``(theta1, theta2)`` with the prior covariance; forget the last sample."""
        self.theta1, self.theta2 = theta1, theta2
        self._p11, self._p12, self._p22 = self._p0[0], 0.0, self._p0[1]
        self._v_prev = math.nan
        self._y_prev = math.nan

    def update(self, velocity_mps: float, y: float, period_s: float) -> bool:
        """One sample (velocity [m/s], ``y`` scaled, the period since the last sample [s]).

        Returns True when the estimate was updated: not for the first sample after a reset, a
        non-finite input, or a sample identical to the last (no new measurement: a held frame).
        """
        if not (math.isfinite(velocity_mps) and math.isfinite(y) and period_s > 0.0):
            self._v_prev = math.nan
            return False
        v0, y0 = self._v_prev, self._y_prev
        if velocity_mps == v0 and y == y0:
            return False
        self._v_prev, self._y_prev = velocity_mps, y
        if v0 != v0:  # the first sample (NaN != NaN)
            return False
        a = (velocity_mps - v0) / period_s
        f1 = 0.5 * (y + y0)
        p11, p12, p22 = self._p11, self._p12, self._p22
        pf1 = p11 * f1 + p12  # P phi
        pf2 = p12 * f1 + p22
        s = self._r + f1 * pf1 + pf2
        g1, g2 = pf1 / s, pf2 / s
        e = a - (self.theta1 * f1 + self.theta2)
        lo, hi = self._lo, self._hi
        t1 = self.theta1 + g1 * e
        t2 = self.theta2 + g2 * e
        self.theta1 = lo[0] if t1 < lo[0] else (hi[0] if t1 > hi[0] else t1)
        self.theta2 = lo[1] if t2 < lo[1] else (hi[1] if t2 > hi[1] else t2)
        p11 = p11 - g1 * pf1 + self._q1
        p12 = p12 - g1 * pf2
        p22 = p22 - g2 * pf2 + self._q2
        # bounded by the prior (no growth beyond it while unexcited); keep P positive definite
        p11 = min(p11, self._p0[0])
        p22 = min(p22, self._p0[1])
        lim = math.sqrt(p11 * p22) * 0.999
        p12 = lim if p12 > lim else (-lim if p12 < -lim else p12)
        self._p11, self._p12, self._p22 = p11, p12, p22
        return True
