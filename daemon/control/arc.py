"""The ARC law of Yao, Bu & Chiu (2001): ARC(d), ARC(s) and DRC share this one implementation.

Spec: ``../shared/design/arc-controller.md`` §6-§9; equation numbers are the paper's.

The law works in the scaled state ``x1 = xL`` [m], ``x2 = xL'`` [m/s], ``x3 = PL/Sc3``,
``x4 = xv/Sc4`` and returns the valve current ``u`` [A]. Three backstepping steps:

* step 1 (virtual control ``x3``): ``z2 = e1' + kp e1``, ``alpha2 = alpha2a - K2 z2`` (eqs. 13-21);
* step 2 (virtual control the scaled load flow ``QL = g3(x3, x4) x4``): ``z3 = x3 - alpha2``,
  ``alpha3 = alpha3a - K3 z3`` (eqs. 24-34);
* step 3 (the current): ``z4 = QL - alpha3``,
  ``u = tau_v/(g3 Kv_bar) (-alpha4e - K4 z4)`` (eqs. 36-45);

and the adaptation ``theta_hat' = Proj(Gamma tau)``, ``tau = w2 z2 phi2 + w3 z3 phi3 + w4 z4 phi4``
(eqs. 9, 10, 46), discretised as ``theta_hat[k+1] = clip(theta_hat[k] + T Gamma tau[k])`` so that
``theta_hat`` is inside ``[theta_min, theta_max]`` after every update (the discrete form of (9)).

Variants (one law, three adaptation modes):

* ``"discontinuous"`` -- ARC(d), the paper's controller;
* ``"smooth"`` -- ARC(s): a raw estimate ``theta_bar`` integrates ``Gamma tau`` without projection and
  the law uses ``theta_hat = pi(theta_bar)``, the C^2 smooth projection onto the box enlarged by
  ``eps0`` (spec §9, Yao & Tomizuka 1997);
* ``"off"`` -- DRC: ``theta_hat == theta_hat(0)``; every gain formula unchanged (Remark 2).

Partial derivatives: those of ``alpha2`` in closed form (spec §7.1); those of ``alpha3`` with
respect to ``x1, x2, x3, theta_hat1..3`` and ``t`` by complex-step differentiation of the
closed-form ``alpha3`` (spec §7.5): ``d alpha3/dq = Im alpha3(q + i h)/h`` with ``h = 1e-30``,
exact to rounding. Actuation delay (``step(..., horizon_s=d)``, d > 0: one period with
synchronous actuation, or ``design.delay_compensation_s``; :mod:`hydrarc.daemon.control.delay`):
the law is evaluated at the measured state predicted ``d`` ahead under the current the valve
applies meanwhile, against the reference shifted to ``t + d``.
Saturated gains (caps ``K2 <= k2_cap`` ...) are held constant: the cap
decision is taken on the real part and the capped value carries no imaginary part, so its
derivative is zero in the partials (spec §10.3).

The rig's set (``parameter_set: rig``; docs/robustness.md, "The rig's design") is the same law
with four changes for the sampled, delayed loop, each an option of :class:`ArcDesign`:

* the delay predictor carries the state ahead with the *nominal* theta (``predictor_theta``),
  not with ``theta_hat``: the estimate stays in the law and the adaptation as the paper has
  them, but its jumps across the box no longer move the predicted state the law differentiates;
* caps on the loop gains the law assigns, ``theta_hat1 K2``, ``theta_hat3 K3`` and ``K4``
  (``loop_k2_cap`` ...): the current feeds the spool back with ``Sigma - 1/tau_v``, ``Sigma =
  kp + theta_hat1 K2 + theta_hat3 K3 + K4`` (the sum of the closed-loop poles the law assigns),
  and caps on ``K2``, ``K3`` alone let ``Sigma`` grow fourfold with ``theta_hat1``; the caps are
  sized by the discrete-time margin of :mod:`hydrarc.sim.margin_study`. The ``theta_hat1 K2``
  cap is taken at ``max(theta_hat1, loop_cap_theta1_floor)``: a mass estimate drifting to the
  heavy end of the box must not raise the true velocity-loop gain of a light load fourfold;
* a rate-limited projection (``theta_rate_max``): the estimate moves at most that fast, so the
  adaptation cannot itself oscillate at the sampling rate;
* a physical ``g3`` guard: ``g3 >= g3_min`` with 5 % of the supply across the metering edge,
  and the guarded ``g3`` a constant (``d g3/dx3 = 0``), so no term of the current grows without
  bound near ``|PL| = Ps``.
"""

from __future__ import annotations

import cmath
import math
from typing import Literal, NamedTuple
from collections.abc import Callable, Sequence

from .delay import DelayPredictor, shift_reference
from .params import ArcDesign
from .residual import MotionResidualEstimator

__all__ = ["ArcController", "LawTerms", "ArcTelemetry", "smooth_projection", "AdaptationMode"]

AdaptationMode = Literal["discontinuous", "smooth", "off"]

_H = 1e-30  # complex step


class LawTerms(NamedTuple):
    """Every intermediate of one evaluation of the law (scaled units; see module docstring)."""

    z2: float
    z3: float
    z4: float
    alpha2: float
    alpha3: float
    k2: float
    k3: float
    k4: float
    phi2: tuple[float, float, float]
    phi3: tuple[float, float, float]
    phi4: tuple[float, float, float]
    dalpha2_dx2: float
    dalpha2_dtheta: tuple[float, float, float]
    dalpha3_dx: tuple[float, float, float]  # d/dx1, d/dx2, d/dx3
    dalpha3_dtheta: tuple[float, float, float]
    dalpha3_dt: float
    u_a: float  # unsaturated current [A]
    tau: tuple[float, float, float]


class ArcTelemetry(NamedTuple):
    """What the controller exposes after a step (for logs and the TELEM_* frames)."""

    e1_m: float
    z2: float
    z3: float
    z4: float
    k2_per_s: float
    k3_per_s: float
    k4_per_s: float
    u_unsaturated_a: float
    saturated: bool
    theta_hat: tuple[float, float, float]
    theta_raw: tuple[float, float, float]  # ARC(s): the unprojected estimate; otherwise = theta_hat
    valid: bool  # False when the last step got non-finite inputs (returned NaN, estimate untouched)


def smooth_projection(s: float, lo: float, hi: float, eps0: float) -> float:
    """The C^2 smooth projection of ARC(s) (spec §9), component-wise::

        pi(s) = s                                  lo <= s <= hi
              = hi + eps0 tanh((s - hi)/eps0)      s > hi
              = lo - eps0 tanh((lo - s)/eps0)      s < lo

    ``pi(s)`` lies in ``(lo - eps0, hi + eps0)`` and ``0 < pi'(s) <= 1``.
    """
    if s > hi:
        return hi + eps0 * math.tanh((s - hi) / eps0)
    if s < lo:
        return lo - eps0 * math.tanh((lo - s) / eps0)
    return s


def _make_alpha3(d: ArcDesign) -> Callable[..., tuple]:
    """Build the closed-form ``alpha3(x1, x2, x3, th1, th2, th3, r0..r3)`` for design ``d``.

    Written with complex-safe operations only (sums of squares, no abs/max/conj) so that it can
    be evaluated at complex arguments for complex-step derivatives; branch decisions (caps) are
    taken on real parts. Returns ``(alpha3, z2, z3, alpha2, K2, K3, phi21, phi3_1, phi3_2,
    phi3_3, dalpha2_dx2, dalpha2_dth1, dalpha2_dth2, y, x2hat_dot)`` with
    ``y = x3 - b_bar x2 - Ffc_bar(x2)``.
    """
    kp = d.kp
    b_bar, a_bar, ctm_bar = d.b_bar, d.a_bar, d.ctm_bar
    fc_bar, vc = d.fc_bar, d.vc
    w23 = d.w2 / d.w3
    th1min, th3min = d.theta_min[0], d.theta_min[2]
    g1, g2, g3 = d.gamma
    rd = d.robust_div
    thm2 = d.theta_m_sq
    dd2 = d.delta_d * d.delta_d
    # step 1: K2 = a2 + b2 phi21^2  (||phi2||^2 = phi21^2 + 1, eqs. 17, 20, 21)
    c21, c22, _ = d.c_phi2
    a2 = (d.k2 + (c22 * g2) ** 2) / th1min + (thm2 + dd2) / (rd * d.eps2 * th1min)
    b2 = (c21 * g1) ** 2 / th1min + thm2 / (rd * d.eps2 * th1min)
    k2_cap, k3_cap = d.k2_cap, d.k3_cap
    loop2, loop3 = d.loop_k2_cap, d.loop_k3_cap
    loop_caps = loop2 != math.inf or loop3 != math.inf
    floor1 = d.loop_cap_theta1_floor
    # step 2 weights: ||C_phi3 Gamma phi3||^2 and ||C_theta3 dalpha2/dtheta||^2 (eq. 31)
    q31, q32, q33 = (d.c_phi3[0] * g1) ** 2, (d.c_phi3[1] * g2) ** 2, (d.c_phi3[2] * g3) ** 2
    t31, t32 = d.c_theta3[0] ** 2, d.c_theta3[1] ** 2  # dalpha2/dth3 = 0
    k3 = d.k3
    r3den = rd * d.eps3 * th3min
    tanh = cmath.tanh

    def alpha3(x1, x2, x3, th1, th2, th3, r0, r1, r2, r3):  # noqa: ANN001, ANN202 (hot path)
        if fc_bar != 0.0:  # smooth Coulomb friction, Remark 3
            tnh = tanh(x2 / vc)
            ffc = fc_bar * tnh
            dffc = fc_bar / vc * (1.0 - tnh * tnh)
        else:
            ffc = 0.0
            dffc = 0.0
        # step 1, eqs. (13)-(21)
        e1 = x1 - r0
        z2 = x2 - r1 + kp * e1
        x2eq_dot = r2 - kp * (x2 - r1)                       # (14)
        phi21 = (x2eq_dot - th2) / th1                        # (16)
        k2g = a2 + b2 * phi21 * phi21
        if loop_caps:  # the loop gains the law assigns, theta_hat1 K2 and theta_hat3 K3, capped
            q1 = th1.real if th1.real > floor1 else floor1  # the rig's floor: module docstring
            c2 = min(k2_cap, loop2 / q1)
            c3 = min(k3_cap, loop3 / th3.real)
        else:
            c2, c3 = k2_cap, k3_cap
        if k2g.real > c2:                                     # capped: constant, zero derivative
            k2g = c2
            s = 1.0
        else:
            s = 1.0 - 2.0 * b2 * phi21 * z2
        alpha2 = b_bar * x2 + ffc + phi21 - k2g * z2          # (15), (17), (21)
        da2dx1 = -k2g * kp
        da2dx2 = b_bar + dffc - s * kp / th1 - k2g
        da2dt = s * (r3 + kp * r2) / th1 + k2g * (r2 + kp * r1)
        da2dth1 = -s * phi21 / th1
        da2dth2 = -s / th1
        # step 2, eqs. (24)-(34)
        y = x3 - b_bar * x2 - ffc
        x2hat_dot = th1 * y + th2                             # (12)
        alpha2c_dot = da2dx1 * x2 + da2dx2 * x2hat_dot + da2dt  # (25)
        z3 = x3 - alpha2
        lin = a_bar * x2 + ctm_bar * x3
        alpha3a = lin + (alpha2c_dot - w23 * th1 * z2) / th3
        phi31 = w23 * z2 - da2dx2 * y
        phi32 = -da2dx2
        phi33 = alpha3a - lin
        h3 = thm2 * (phi31 * phi31 + phi32 * phi32 + phi33 * phi33) + da2dx2 * da2dx2 * dd2  # (34)
        k3g = ((k3 + q31 * phi31 * phi31 + q32 * phi32 * phi32 + q33 * phi33 * phi33
                + t31 * da2dth1 * da2dth1 + t32 * da2dth2 * da2dth2) / th3min + h3 / r3den)
        if k3g.real > c3:
            k3g = c3
        return (alpha3a - k3g * z3, z2, z3, alpha2, k2g, k3g, phi21, phi31, phi32, phi33,
                da2dx2, da2dth1, da2dth2, y, x2hat_dot)

    return alpha3


class ArcController:
    """ARC(d) / ARC(s) / DRC on one implementation of the law (see module docstring).

    Parameters
    ----------
    design : ArcDesign
        Resolved constants (:func:`hydrarc.daemon.control.params.resolve_design`).
    adaptation : {"discontinuous", "smooth", "off"}
        ARC(d), ARC(s) or DRC.
    name : str
        Reported in telemetry / summaries.

    Notes
    -----
    Non-finite inputs (position, velocity, pressure, spool, reference or period): :meth:`step`
    returns ``nan`` and leaves ``theta_hat`` untouched (the supervisor must catch the NaN and
    command the fail-safe). The same happens if the law itself overflows.
    """

    def __init__(self, design: ArcDesign, adaptation: AdaptationMode = "discontinuous", name: str = "arcd") -> None:
        if adaptation not in ("discontinuous", "smooth", "off"):
            raise ValueError(f"adaptation: unknown mode {adaptation!r}")
        self.design = design
        self.adaptation: AdaptationMode = adaptation
        self.name = name
        self._alpha3 = _make_alpha3(design)
        self._terms: LawTerms | None = None
        self._e1 = 0.0
        self._u_sat = 0.0
        self._valid = True
        self._predictor = DelayPredictor(design)
        #: the theta the predictor carries the state ahead with (None: the present estimate)
        mid = tuple(0.5 * (lo + hi) for lo, hi in zip(design.theta_min, design.theta_max, strict=True))
        self._theta_predict = {"estimate": None, "nominal": design.theta_true, "midpoint": mid}[design.predictor_theta]
        #: rig-residual (ARC(d) only): theta2 from the motion equation's one-step residual
        arcd = adaptation == "discontinuous"
        self._start_id_s = design.start_identification_s if arcd else 0.0
        self._residual = (MotionResidualEstimator((design.theta_min[0], design.theta_min[1]),
                                                  (design.theta_max[0], design.theta_max[1]))
                          if arcd and (design.motion_residual or self._start_id_s > 0.0) else None)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self, theta_hat0: Sequence[float] | None = None) -> None:
        """Back to the initial estimate (``design.theta_hat0`` or the one given)."""
        th0 = tuple(float(v) for v in (theta_hat0 if theta_hat0 is not None else self.design.theta_hat0))
        if len(th0) != 3 or not all(math.isfinite(v) for v in th0):
            raise ValueError("theta_hat0: expected 3 finite numbers")
        lo, hi = self.design.theta_min, self.design.theta_max
        if self.adaptation == "smooth":
            self._raw = [th0[0], th0[1], th0[2]]
            self._th = [smooth_projection(th0[i], lo[i], hi[i], self.design.eps0) for i in range(3)]
        else:
            self._th = [min(max(th0[i], lo[i]), hi[i]) for i in range(3)]
            self._raw = self._th
        self._terms = None
        self._valid = True
        self._u_sat = 0.0  # the valve holds no command after a reset
        self._delta2 = 0.0  # rig-residual: the gradient's offset on the residual's theta2
        if self._residual is not None:
            self._residual.reset(self._th[0], self._th[1])
        # the start-up window follows a start from theta_hat0 only: an estimate given (kept across
        # a re-enable, or loaded by iarc) is not re-identified
        self._since_reset_s = 0.0 if theta_hat0 is None else math.inf


    @property
    def theta_hat(self) -> tuple[float, float, float]:
        """The estimate the law uses, ``[theta1, theta2 (m/s^2), theta3]``."""
        th = self._th
        return (th[0], th[1], th[2])

    @property
    def theta_raw(self) -> tuple[float, float, float]:
        """ARC(s): the unprojected estimate ``theta_bar``; otherwise the same as :attr:`theta_hat`."""
        r = self._raw
        return (r[0], r[1], r[2])

    @property
    def last_terms(self) -> LawTerms | None:
        """All intermediates of the last successful step (None before the first)."""
        return self._terms

    @property
    def telemetry(self) -> ArcTelemetry:
        """z2..z4, K2..K4, the unsaturated current, the estimates (built on demand, not per cycle)."""
        t = self._terms
        nan = math.nan
        if t is None:
            return ArcTelemetry(nan, nan, nan, nan, nan, nan, nan, nan, False, self.theta_hat,
                                self.theta_raw, self._valid)
        return ArcTelemetry(self._e1, t.z2, t.z3, t.z4, t.k2, t.k3, t.k4, t.u_a,
                            abs(t.u_a) > self.design.current_limit_a, self.theta_hat, self.theta_raw,
                            self._valid)

    # ------------------------------------------------------------------ the law
    def evaluate(self, x1: float, x2: float, x3: float, x4: float,
                 theta_hat: Sequence[float], ref: Sequence[float]) -> LawTerms:
        """One evaluation of the law in scaled units (pure; no state change).

        ``x = [x1 m, x2 m/s, x3 = PL/Sc3, x4 = xv/Sc4]``, ``ref = (x1d, x1d', x1d'', x1d''', x1d'''')``.
        Returns every intermediate; ``u_a`` is the unsaturated current [A].
        """
        d = self.design
        th1, th2, th3 = theta_hat
        r0, r1, r2, r3, r4 = ref
        f = self._alpha3
        ih = 1j * _H
        # complex-step partials of alpha3 (spec §7.5): 6 state/parameter directions + time
        a = f(x1 + ih, x2, x3, th1, th2, th3, r0, r1, r2, r3)
        da3dx1 = a[0].imag / _H
        da3dx2 = f(x1, x2 + ih, x3, th1, th2, th3, r0, r1, r2, r3)[0].imag / _H
        da3dx3 = f(x1, x2, x3 + ih, th1, th2, th3, r0, r1, r2, r3)[0].imag / _H
        da3dth1 = f(x1, x2, x3, th1 + ih, th2, th3, r0, r1, r2, r3)[0].imag / _H
        da3dth2 = f(x1, x2, x3, th1, th2 + ih, th3, r0, r1, r2, r3)[0].imag / _H
        da3dth3 = f(x1, x2, x3, th1, th2, th3 + ih, r0, r1, r2, r3)[0].imag / _H
        da3dt = f(x1, x2, x3, th1, th2, th3, r0 + ih * r1, r1 + ih * r2, r2 + ih * r3, r3 + ih * r4)[0].imag / _H
        # real parts of the first evaluation = the real evaluation (error O(h^2))
        alpha3 = a[0].real
        z2 = a[1].real
        z3 = a[2].real
        alpha2 = a[3].real
        k2g = a[4].real
        k3g = a[5].real
        phi21 = a[6].real
        phi31, phi32, phi33 = a[7].real, a[8].real, a[9].real
        da2dx2, da2dth1, da2dth2 = a[10].real, a[11].real, a[12].real
        y = a[13].real
        x2hat_dot = a[14].real

        # step 3, eqs. (36)-(45); sgn(0) := +1, g3 guarded at g3_min
        sg = 1.0 if x4 >= 0.0 else -1.0
        arg = d.ps_bar - sg * x3
        if arg > d.g3_min * d.g3_min:
            g3 = math.sqrt(arg)
            dg3 = -sg / (2.0 * g3)                               # (37)
        else:  # the guard: g3 held at g3_min, a constant (rig) -- or the reference's -sg/(2 g3_min)
            g3 = d.g3_min
            dg3 = 0.0 if d.g3_guard_constant else -sg / (2.0 * g3)
        ql = g3 * x4
        fl = -d.a_bar * x2 - d.ctm_bar * x3 + ql
        x3hat_dot = th3 * fl                                     # (12)
        alpha3c_dot = da3dx1 * x2 + da3dx2 * x2hat_dot + da3dx3 * x3hat_dot + da3dt  # (38)
        z4 = ql - alpha3
        w34 = d.w3 / d.w4
        alpha4e = w34 * th3 * z3 + dg3 * x4 * x3hat_dot - g3 * x4 / d.tau_v - alpha3c_dot  # (41)
        phi41 = -da3dx2 * y
        phi42 = -da3dx2
        phi43 = w34 * z3 + (dg3 * x4 - da3dx3) * fl
        g1, g2, g3a = d.gamma
        c41, c42, c43 = d.c_phi4
        t41, t42, t43 = d.c_theta4
        h4 = (d.theta_m_sq * (phi41 * phi41 + phi42 * phi42 + phi43 * phi43)
              + da3dx2 * da3dx2 * d.delta_d * d.delta_d)         # (45)
        k4g = (d.k4 + (c41 * g1 * phi41) ** 2 + (c42 * g2 * phi42) ** 2 + (c43 * g3a * phi43) ** 2
               + (t41 * da3dth1) ** 2 + (t42 * da3dth2) ** 2 + (t43 * da3dth3) ** 2
               + h4 / (d.robust_div * d.eps4))                   # (42), (44)
        if k4g > d.k4_cap:
            k4g = d.k4_cap
        u_a = d.tau_v / (g3 * d.kv_bar) * (-alpha4e - k4g * z4)  # (42)-(44)
        w2, w3, w4 = d.w2, d.w3, d.w4
        tau = (w2 * z2 * phi21 + w3 * z3 * phi31 + w4 * z4 * phi41,   # (46)
               w2 * z2 + w3 * z3 * phi32 + w4 * z4 * phi42,
               w3 * z3 * phi33 + w4 * z4 * phi43)
        return LawTerms(z2, z3, z4, alpha2, alpha3, k2g, k3g, k4g,
                        (phi21, 1.0, 0.0), (phi31, phi32, phi33), (phi41, phi42, phi43),
                        da2dx2, (da2dth1, da2dth2, 0.0), (da3dx1, da3dx2, da3dx3),
                        (da3dth1, da3dth2, da3dth3), da3dt, u_a, tau)

    def step(self, position_m: float, velocity_mps: float, load_pressure_pa: float, spool_m: float,
             ref: Sequence[float], period_s: float, horizon_s: float | None = None) -> float:
        """One control period: the current to apply [A], saturated to ``current_limit_a``.

        ``ref = (x1d [m], x1d' [m/s], x1d'' [m/s^2], x1d''' [m/s^3], x1d'''' [m/s^4])`` at this sample.
        ``u[k]`` and ``tau[k]`` use ``theta_hat[k]``; then ``theta_hat[k+1]`` is computed with
        ``period_s`` (discrete projection: clipped into the box after every update).
        ``horizon_s = d`` [s]: from the sample to the instant the command takes effect -- one
        period with synchronous actuation (the valve applies it at the next SYNC), the measured
        transport delay with a valve that applies on receipt; ``None``: the configured
        ``design.delay_compensation_s``. With ``d > 0`` the law (and ``tau[k]``) is evaluated at
        the state predicted ``d`` ahead under the current the valve applies meanwhile
        (:meth:`note_applied_current`, else the previously returned one) and at the reference
        shifted to ``t + d`` (telemetry ``e1`` stays the measured one, ``z2..z4`` are predicted);
        ``d = 0`` is the paper's law at the sample, bit for bit.
        """
        d = self.design
        x3 = load_pressure_pa / d.sc3
        x4 = spool_m / d.sc4
        r0, r1, r2, r3, r4 = ref
        h = d.delay_compensation_s if horizon_s is None else horizon_s
        finite = math.isfinite
        if not (finite(position_m) and finite(velocity_mps) and finite(x3) and finite(x4) and finite(r0)
                and finite(r1) and finite(r2) and finite(r3) and finite(r4) and finite(period_s)
                and period_s > 0.0 and finite(h) and h >= 0.0):
            self._valid = False
            return math.nan
        th = self._th
        residual = self._residual
        starting = self._since_reset_s < self._start_id_s
        if starting:  # the start-up window: theta1, theta2 from the residual filter
            th2_before = self._load_start_identification(velocity_mps, x3, period_s)
        elif residual is not None and self.design.motion_residual:
            th2_before = self._load_residual(velocity_mps, x3, period_s)
        else:
            residual = None
        if h == 0.0:
            terms = self.evaluate(position_m, velocity_mps, x3, x4, th, ref)
        else:  # compute the current for the instant it reaches the valve
            p1, p2, p3, p4 = self._predictor.predict(position_m, velocity_mps, x3, x4,
                                                     self._theta_predict if self._theta_predict is not None else th,
                                                     self._u_sat, h)
            terms = self.evaluate(p1, p2, p3, p4, th, shift_reference(ref, h))
        u_a = terms.u_a
        tau = terms.tau
        if not (finite(u_a) and finite(tau[0]) and finite(tau[1]) and finite(tau[2])):
            self._valid = False
            return math.nan
        self._terms = terms
        self._e1 = position_m - r0
        self._valid = True
        mode = self.adaptation
        if mode != "off":
            g = d.gamma
            lo, hi = d.theta_min, d.theta_max
            rate = d.theta_rate_max  # rate-limited projection: |theta_hat'| <= rate (math.inf: none)
            if mode == "discontinuous":
                # eq. (9) in discrete time, clipped after every update; in the start-up window theta1
                # and theta2 are the residual filter's, theta3 the gradient's
                for i in ((2,) if starting else (0, 1, 2)):
                    step = period_s * g[i] * tau[i]
                    lim = period_s * rate[i]
                    step = lim if step > lim else (-lim if step < -lim else step)
                    v = th[i] + step
                    th[i] = lo[i] if v < lo[i] else (hi[i] if v > hi[i] else v)
                if residual is not None and not starting:  # the gradient's move of theta2: the offset
                    span = hi[1] - lo[1]
                    o = self._delta2 + th[1] - th2_before
                    self._delta2 = span if o > span else (-span if o < -span else o)
            else:
                raw = self._raw
                eps0 = d.eps0
                for i in range(3):
                    step = period_s * g[i] * tau[i]
                    lim = period_s * rate[i]
                    raw[i] += lim if step > lim else (-lim if step < -lim else step)
                    th[i] = smooth_projection(raw[i], lo[i], hi[i], eps0)
        lim = d.current_limit_a
        u_sat = lim if u_a > lim else (-lim if u_a < -lim else u_a)
        self._u_sat = u_sat
        self._since_reset_s += period_s
        return u_sat

    def _load_start_identification(self, velocity_mps: float, x3: float, period_s: float) -> float:
        """The start-up window (``start_identification_s`` after a reset to theta_hat0, ARC(d)):
        load theta1 and theta2 from the motion residual filter, the gradient's offset on theta2 at 0.

        The paper's theta_hat(0) is 25 % off in the mass and 0.5 m/s^2 in the disturbance; the
        gradient adaptation moves it at the rate the sampled loop's margin allows, while the
        one-step residual identifies it within a few samples of motion (closing no loop through
        the valve). theta3 stays the gradient's (from the pressure equation's residual it follows
        every flow-equation mismatch -- supply, leakage -- to its bound: docs/robustness.md). The
        gains and caps are unchanged; after the window the gradient adaptation (with
        rig-residual's offset on the filter's theta2) continues from the loaded values. Returns
        the loaded theta2."""
        d = self.design
        est = self._residual
        ffc = d.fc_bar * math.tanh(velocity_mps / d.vc) if d.fc_bar != 0.0 else 0.0
        est.update(velocity_mps, x3 - d.b_bar * velocity_mps - ffc, period_s)  # type: ignore[union-attr]
        th = self._th
        th[0], th[1] = est.theta1, est.theta2  # type: ignore[union-attr]
        self._delta2 = 0.0
        return th[1]

    def _load_residual(self, velocity_mps: float, x3: float, period_s: float) -> float:
        """rig-residual: update the motion-residual estimator on this sample and load its theta2,
        plus the gradient's offset, into the law (:mod:`.residual`). theta1 stays the gradient's:
        the residual's own mass estimate, loaded too, locked 11 of 100 two-chamber plants with
        realistic sensors up at rest (docs/robustness.md). Returns the loaded theta2 (the
        gradient's step is measured from it)."""
        d = self.design
        est = self._residual
        ffc = d.fc_bar * math.tanh(velocity_mps / d.vc) if d.fc_bar != 0.0 else 0.0
        est.update(velocity_mps, x3 - d.b_bar * velocity_mps - ffc, period_s)  # type: ignore[union-attr]
        th, lo, hi = self._th, d.theta_min, d.theta_max
        t2 = est.theta2 + self._delta2  # type: ignore[union-attr]
        th[1] = lo[1] if t2 < lo[1] else (hi[1] if t2 > hi[1] else t2)
        return th[1]

    def note_applied_current(self, current_a: float) -> None:
        """The current [A] really sent to the valve this cycle, when it differs from what
        :meth:`step` returned (a held cycle, 0 A before Enable or in fail-safe, the shell's clamp).

        The delay predictor integrates the valve lag under the current that acts from the next
        sample until that sample's command lands (``u[k-1]`` of the module docstring), so it must
        be the applied one, not the law's last output. A non-finite value counts as 0 A (the
        fail-safe). Without delay compensation the law does not use it (no effect at all).
        """
        self._u_sat = current_a if math.isfinite(current_a) else 0.0

    # ------------------------------------------------------------------ Lemma 1
    def lemma1_initial_derivs(self, position_m: float, velocity_mps: float, load_pressure_pa: float,
                              spool_m: float) -> tuple[float, float, float, float]:
        """Initial conditions of the trajectory filter, eq. (49), with the current estimate::

            x1d(0)    = x1(0)
            x1d'(0)   = x2(0)
            x1d''(0)  = th1 (x3 - b_bar x2 - Ffc_bar(x2)) + th2                    ( = x2hat'(0) )
            x1d'''(0) = th1 [ th3 (g3 x4 - A_bar x2 - Ctm_bar x3) - (b_bar + Ffc_bar'(x2)) x1d''(0) ]

        which make ``e1(0) = z2(0) = z3(0) = z4(0) = 0`` (Lemma 1). Units m, m/s, m/s^2, m/s^3.
        """
        d = self.design
        x1, x2 = position_m, velocity_mps
        x3 = load_pressure_pa / d.sc3
        x4 = spool_m / d.sc4
        th1, th2, th3 = self._th
        if d.fc_bar != 0.0:
            tnh = math.tanh(x2 / d.vc)
            ffc = d.fc_bar * tnh
            dffc = d.fc_bar / d.vc * (1.0 - tnh * tnh)
        else:
            ffc = dffc = 0.0
        sg = 1.0 if x4 >= 0.0 else -1.0
        arg = d.ps_bar - sg * x3
        g3 = math.sqrt(arg) if arg > d.g3_min * d.g3_min else d.g3_min
        r2 = th1 * (x3 - d.b_bar * x2 - ffc) + th2
        r3 = th1 * (th3 * (g3 * x4 - d.a_bar * x2 - d.ctm_bar * x3) - (d.b_bar + dffc) * r2)
        return (x1, x2, r2, r3)
