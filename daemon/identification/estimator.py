"""Physical parameters of the axis from its own dynamics while it tracks (pure; time is data).

Indirect adaptation after Mohanty & Yao (IEEE TCST 19(3), 2011): the parameters are estimated
from the *physical plant equations* -- the motion equation with the measured load pressure and
each chamber's pressure equation with the valve flow of the spool model -- by least squares with
projection (:class:`~.rls.ProjectedRls`), not from the tracking error as ARC(d)'s gradient law
does. So they converge where the motion excites them, whatever the law, and can be compared with
a commissioning baseline (:mod:`.monitor`).

Plant (the emulator's two-chamber model, :mod:`hydrarc.emulator.plant.two_chamber`; SI)::

    m x''                    = A PL - b x' - Fc tanh(x'/vc) + f_d                     (1)
    (V1/beta_e) P1'          = Q1(xv, P1, P2, Ps) - A x' - Ctm PL,   V1 = V01 + A x    (2, chamber 1)
    (V2/beta_e) P2'          = Q2(xv, P1, P2, Ps) + A x' + Ctm PL,   V2 = V02 - A x    (2, chamber 2)

with the unknowns ``m``, ``b``, ``Fc``, ``f_d`` (a constant force: external load, unmodelled
friction) and ``beta_e``, ``Ctm``, plus a flow offset ``q0`` (valve null bias: ``+q0`` into
chamber 1, ``-q0`` into chamber 2). ``Q1, Q2`` are the four-land orifice flows with null leakage
(:func:`hydrarc.hydraulics.valve_flows`: the one valve model of the project).

Linear regressions. Accelerations and pressure rates are not measured.

*Motion*: both sides filtered by ``H(s) = wf^2/(s + wf)^2`` (a state-variable filter,
Tustin-discretised, which gives ``H[u]``, ``s H[u]`` and ``s^2 H[u]`` of a sampled signal)::

    A H[PL] = m s^2H[x] + b sH[x] + Fc H[tanh(v/vc)] - f_d

*Pressures*: integrated over each sample interval ``[t_k, t_k+1]`` (``V P' = d(V P)/dt - V' P``
keeps the time-varying volume out of the derivative), then low-passed by ``L(z)`` (two
first-order sections, ``exp(-wf T)``, unit DC gain; any linear filter keeps an exact identity
exact)::

    L[int Q1 - A dx]  = (1/beta_e) L[d(V1 P1~) - A int v P1~] + Ctm L[int PL] - q0 L[T]      chamber 1
    L[int Q2 + A dx]  = (1/beta_e) L[d(V2 P2~) + A int v P2~] - Ctm L[int PL] + q0 L[T]      chamber 2

(``Pi~ = Pi - c``, ``c`` the mean chamber pressure at the filter start, keeps the big ``A v P``
terms small.) Why increments and not ``s H[P]``: the pressure rate is a small difference of large
flows (``Q1 ~ A v``, the compressibility flow is ~1e-3 of it on a 1 Hz sine), so it follows the
spool's path *within* each sample interval -- a first-order lag under the held current, which
bends the rate by several per cent between two samples. A discrete derivative of the sampled
pressure assumes a smooth path and left that error in the regression (measured: 2 % of the
pressure rate, the leakage estimate a third of the truth). The increment form integrates the
valve flow along the spool's own exponential path (Simpson's rule, the mid-interval spool from
the exponential through the two samples with ``tau_v``), and ``int A v = A dx`` exactly, so the
identity holds to the interpolation of the smooth terms. ``v`` (the velocity input, in
``int v P~``) must be lag-free: the daemon's observer, not a differenced encoder.

Cost: three SVF channels and six low-pass channels, two valve-flow evaluations per sample, and
one 4- or 3-parameter RLS update every ``update_every`` samples, plain floats
(``benchmarks/estimator_step.py``).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

from hydrarc.daemon.estimation import SpoolEstimator
from hydrarc.hydraulics import valve_flows

from .config import PARAMETER_NAMES, EstimatorParams
from .monitor import MonitoredValues
from .rls import ProjectedRls

__all__ = ["AxisEstimator", "Estimates", "filter_coefficients"]

#: Scales of the scaled parameters (RLS units): mass 100 kg, viscous 100 N s/m, forces 100 N,
#: flows 1e-6 m^3/s, leakage 1e-13 m^5/(N s).
_MASS_S = 100.0
_VISC_S = 100.0
_FORCE_S = 100.0
_FLOW_S = 1e-6
_LEAK_S = 1e-13
#: SVF channels (motion): position, load pressure, tanh(v/vc)
_N_SVF = 3
_X, _PL, _TANH = range(_N_SVF)
#: low-pass channels (pressure increments, as rates): int Q1 - A dx, int Q2 + A dx,
#: d(V1 P1~) - A int v P1~, d(V2 P2~) + A int v P2~, int PL, dt
_N_LP = 6
_Y1, _Y2, _C1, _C2, _IPL, _DT = range(_N_LP)


def filter_coefficients(bandwidth_rad_s: float, dt_s: float) -> tuple[float, float, float, float, float, float]:
    """Tustin discretisation of ``H(s) = w^2/(s + w)^2`` as states ``(f, g) = (H u, s H u)``::

        [f, g]_{k+1} = Ad [f, g]_k + Bd (u_k + u_{k+1})

    Returns ``(a11, a12, a21, a22, b1, b2)``. DC gain 1 (``f = u, g = 0`` is a steady state).
    """
    w = bandwidth_rad_s
    h = 0.5 * dt_s
    det = (1.0 + w * h) ** 2
    return ((1.0 + 2.0 * w * h - w * w * h * h) / det, 2.0 * h / det,
            -2.0 * w * w * h / det, (1.0 - 2.0 * w * h - w * w * h * h) / det,
            h * h * w * w / det, h * w * w / det)


class Estimates(NamedTuple):
    """One snapshot of the estimator (built on demand, not per cycle). SI units; every tuple in
    :data:`~.config.PARAMETER_NAMES` order."""

    values: tuple[float, ...]
    valid: tuple[bool, ...]
    std: tuple[float, ...]          # standard error in the parameter's unit
    excitation: tuple[float, ...]   # excitation / its validity threshold (>= 1: enough)
    motion_updates: int
    pressure_updates: int
    motion_residual_n: float        # RMS a priori residual of the motion equation [N]
    pressure_residual_m3_per_s: float  # ... of the chamber equations [m^3/s]

    def as_dict(self) -> dict:
        """``{name: {value, valid, std, excitation}}`` plus the counters (for summaries / JSON)."""
        out: dict = {name: {"value": self.values[i], "valid": self.valid[i], "std": self.std[i],
                            "excitation": self.excitation[i]} for i, name in enumerate(PARAMETER_NAMES)}
        out["motion_updates"] = self.motion_updates
        out["pressure_updates"] = self.pressure_updates
        out["motion_residual_n"] = self.motion_residual_n
        out["pressure_residual_m3_per_s"] = self.pressure_residual_m3_per_s
        return out


class AxisEstimator:
    """Mass, friction, disturbance, bulk modulus and leakage from the measured signals.

    ::

        est = AxisEstimator(EstimatorParams())
        est.update(now_ns, position_m, velocity_mps, p1_pa, p2_pa, supply_pa, current_a, spool_m)
        est.mass_kg, est.bulk_modulus_pa, ...      # the latest estimates (plain floats)
        est.estimates()                            # Estimates: values, valid, std, excitation

    ``update`` takes the sample instant ``now_ns`` [ns] (time is data), the signals sampled then
    (position, velocity from the daemon's observer, the chamber and supply pressures), the valve
    current that acted over the interval ending now [A] and the spool feedback if a frame brought
    one this cycle (``nan`` otherwise). With ``spool_source: model`` the estimator runs its own
    spool model on the current (:class:`~hydrarc.daemon.estimation.SpoolEstimator`, low gain);
    with ``input`` ``spool_m`` is the spool at the sample. A sample with a non-finite
    position, velocity or pressure is skipped; a gap longer than ``max_gap_s`` restarts the
    filters, and the RLS waits until they have settled again.
    """

    def __init__(self, params: EstimatorParams | None = None) -> None:
        self.params = p = params if params is not None else EstimatorParams()
        k = p.plant
        self._area = k.ram_area_m2
        self._area_v = k.ram_area_m2 if k.volumes == "position" else 0.0  # dV1/dx (0: the paper's constant volumes)
        self._v01, self._v02 = k.volume_1_mid_m3, k.volume_2_mid_m3
        self._kq, self._pt_pa, self._delta = k.cd_w_over_sqrt_rho, k.orifice_transition_pa, k.null_underlap_m
        self._tank = k.tank_pa
        self._inv_vc = 1.0 / k.coulomb_vc_mps
        self._load_mode = p.pressure_source == "load"
        self._w = p.filter_bandwidth_rad_s
        self._wp = p.pressure_filter_rad_s
        self._every = p.update_every
        self._max_gap_ns = int(round(p.max_gap_s * 1e9))
        self._min_p, self._max_ratio = p.min_pressure_pa, p.max_pressure_ratio
        self._i_sat = p.saturated_current_a
        #: samples to wait after a (re)start or an invalid pressure sample: 8 filter time constants
        self._settle = max(1, int(math.ceil(8.0 / (min(self._w, self._wp) * p.period_s))))
        b = p.bounds
        init = b.initial
        dt_update = p.period_s * p.update_every
        prior = p.prior_std
        sm = p.motion_noise_n / _FORCE_S  # the assumed residual in scaled units
        p0m = [(prior[0] / _MASS_S / sm) ** 2, (prior[1] / _VISC_S / sm) ** 2,
               (prior[2] / _FORCE_S / sm) ** 2, (prior[3] / _FORCE_S / sm) ** 2]
        self._motion = ProjectedRls(
            (init[0] / _MASS_S, init[1] / _VISC_S, init[2] / _FORCE_S, init[3] / _FORCE_S),
            (b.mass_kg[0] / _MASS_S, b.viscous_n_s_per_m[0] / _VISC_S, b.coulomb_n[0] / _FORCE_S,
             b.disturbance_n[0] / _FORCE_S),
            (b.mass_kg[1] / _MASS_S, b.viscous_n_s_per_m[1] / _VISC_S, b.coulomb_n[1] / _FORCE_S,
             b.disturbance_n[1] / _FORCE_S),
            p0m, p.motion_memory_s / dt_update, sum(p0m), detect_ratio=p.change_ratio,
            detect_updates=max(1, round(p.change_window_s / dt_update)), detect_floor=p.motion_floor_n / _FORCE_S)
        # pressure group: kappa = beta_e0/beta_e (beta_e0 = the initial value), Ctm, q0
        self._beta0 = init[4]
        sp = p.flow_noise_m3_per_s / _FLOW_S
        p0p = [(prior[4] / sp) ** 2, (prior[5] / _LEAK_S / sp) ** 2, (prior[6] / _FLOW_S / sp) ** 2]
        self._pressure = ProjectedRls(
            (1.0, init[5] / _LEAK_S, init[6] / _FLOW_S),
            (self._beta0 / b.bulk_modulus_pa[1], b.leakage_m5_per_n_s[0] / _LEAK_S,
             b.flow_offset_m3_per_s[0] / _FLOW_S),
            (self._beta0 / b.bulk_modulus_pa[0], b.leakage_m5_per_n_s[1] / _LEAK_S,
             b.flow_offset_m3_per_s[1] / _FLOW_S),
            p0p, p.pressure_memory_s / dt_update, sum(p0p), detect_ratio=p.change_ratio,
            detect_updates=max(1, round(p.change_window_s / dt_update)), detect_floor=p.flow_floor_m3_per_s / _FLOW_S)
        # residuals of filtered signals updated every few samples are correlated over about
        # 2/omega: the least-squares standard errors are inflated by sqrt(that many updates)
        self._corr_m = math.sqrt(max(1.0, 2.0 / (self._w * dt_update)))
        self._corr_p = math.sqrt(max(1.0, 2.0 / (self._wp * dt_update)))
        self._phi_m = [0.0, 0.0, 0.0, -1.0]
        self._phi_p = [0.0, 0.0, 0.0]
        self._coef_dt = math.nan
        self._coef = filter_coefficients(self._w, p.period_s)
        self._lp_a = math.nan
        self._tau_v = p.spool.valve_tau_s
        self._spool_model = (SpoolEstimator(dataclasses.replace(p.spool, period_s=p.period_s))
                             if p.spool_source == "model" else None)
        self._spool_t_ns: int | None = None
        self.spool_m = 0.0      #: the spool the regressions used at the last sample [m]
        #: validity of the seven parameters (PARAMETER_NAMES order), refreshed at each RLS update
        self.valid = [False] * 7
        self._decay = self._decay_half = self._decay_dt = math.nan
        self._inv_period = 1.0 / p.period_s
        self._f = [0.0] * _N_SVF
        self._g = [0.0] * _N_SVF
        self._u = [0.0] * _N_SVF
        self._lp1 = [0.0] * _N_LP  # first section
        self._lp2 = [0.0] * _N_LP  # second section: the filtered increments
        self._prev: tuple[float, ...] = ()
        self._c_pa = 0.0
        self._last_ns: int | None = None
        self._k = 0
        self._wait = 0          # samples until the motion RLS may update (filter settling)
        self._wait_p = 0        # ... the pressure RLS
        self.samples = 0        #: samples accepted
        self.skipped = 0        #: samples skipped (non-finite input)
        self.restarts = 0       #: filter restarts (first sample, gaps)
        self._publish()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Back to the initial estimates and covariances; the filters restart at the next sample."""
        self.__init__(self.params)  # type: ignore[misc]

    def reset_covariance(self) -> None:
        """Covariance resetting of both groups (e.g. when commissioning starts); estimates kept."""
        self._motion.reset_covariance()
        self._pressure.reset_covariance()

    def _publish(self) -> None:
        m, pr = self._motion.theta, self._pressure.theta
        self.mass_kg = m[0] * _MASS_S
        self.viscous_n_s_per_m = m[1] * _VISC_S
        self.coulomb_n = m[2] * _FORCE_S
        self.disturbance_n = m[3] * _FORCE_S
        self.bulk_modulus_pa = self._beta0 / pr[0]
        self.leakage_m5_per_n_s = pr[1] * _LEAK_S
        self.flow_offset_m3_per_s = pr[2] * _FLOW_S

    # ------------------------------------------------------------------ the sample
    def update(self, now_ns: int, position_m: float, velocity_mps: float, p1_pa: float, p2_pa: float,
               supply_pa: float, current_a: float, spool_m: float = math.nan) -> None:
        """One sample (see class docstring). Returns nothing; read the attributes."""
        fin = math.isfinite
        if self._spool_model is not None:
            if self._spool_t_ns is None or now_ns > self._spool_t_ns:
                self._spool_t_ns = now_ns
                spool_m = self._spool_model.update(now_ns * 1e-9, current_a if fin(current_a) else 0.0,
                                                   spool_m if fin(spool_m) else None)
            else:
                spool_m = self._spool_model.spool_m
        if not (fin(position_m) and fin(velocity_mps) and fin(p1_pa) and fin(p2_pa) and fin(supply_pa)
                and fin(spool_m)):
            self.skipped += 1
            return
        self.spool_m = spool_m
        if self._load_mode:
            pl = p1_pa - p2_pa
            p1_pa = 0.5 * (supply_pa + self._tank + pl)
            p2_pa = p1_pa - pl
        area = self._area
        x, v = position_m, velocity_mps
        pl = p1_pa - p2_pa
        kq, pt_pa, delta, tank = self._kq, self._pt_pa, self._delta, self._tank
        q1, q2 = valve_flows(spool_m, p1_pa, p2_pa, supply_pa, tank, kq, pt_pa, delta)
        tnh = math.tanh(v * self._inv_vc)
        u, f, g = self._u, self._f, self._g
        last = self._last_ns
        if last is None or now_ns - last > self._max_gap_ns or now_ns <= last:
            # (re)start: every SVF channel at its steady state (f = u, g = 0), the low-pass at 0
            u[_X] = f[_X] = x
            u[_PL] = f[_PL] = pl
            u[_TANH] = f[_TANH] = tnh
            for i in range(_N_SVF):
                g[i] = 0.0
            lp1, lp2 = self._lp1, self._lp2
            for i in range(_N_LP):
                lp1[i] = lp2[i] = 0.0
            self._c_pa = c = 0.5 * (supply_pa + tank)
            p1t, p2t = p1_pa - c, p2_pa - c
            av = self._area_v
            self._prev = (x, v, p1_pa, p2_pa, supply_pa, spool_m, q1, q2, (self._v01 + av * x) * p1t,
                          (self._v02 - av * x) * p2t, v * p1t, v * p2t, pl)
            self._last_ns = now_ns
            self._wait = self._wait_p = self._settle
            self.restarts += 1
            self.samples += 1
            return
        dt = (now_ns - last) * 1e-9
        self._last_ns = now_ns
        if not abs(dt - self._coef_dt) <= 1e-3 * dt:
            # the filters are the same linear map on both sides of each regression: a realtime
            # period that jitters by a few us may keep them (the identity stays exact) ...
            self._coef = filter_coefficients(self._w, dt)
            self._lp_a = math.exp(-self._wp * dt)
            self._coef_dt = dt
        if dt != self._decay_dt:
            # ... but the spool's path between the samples must be the interval's own: its lag
            # factor enters the flow integral, which is compared with the pressure change
            self._decay = math.exp(-dt / self._tau_v)
            self._decay_half = math.exp(-0.5 * dt / self._tau_v)
            self._decay_dt = dt
        # ---- motion: the state-variable filters
        a11, a12, a21, a22, b1, b2 = self._coef
        for i, ui in ((_X, x), (_PL, pl), (_TANH, tnh)):
            sm = ui + u[i]
            fi, gi = f[i], g[i]
            f[i] = a11 * fi + a12 * gi + b1 * sm
            g[i] = a21 * fi + a22 * gi + b2 * sm
            u[i] = ui
        # ---- pressures: the increments of the interval, as rates (divided by the nominal period)
        (x0, v0, p10, p20, ps0, xv0, q10, q20, c10, c20, vp10, vp20, pl0) = self._prev
        c = self._c_pa
        p1t, p2t = p1_pa - c, p2_pa - c
        av = self._area_v
        c1n = (self._v01 + av * x) * p1t
        c2n = (self._v02 - av * x) * p2t
        vp1n, vp2n = v * p1t, v * p2t
        # the spool between the samples: the first-order lag through both (tau_v), at mid-interval
        a = self._decay
        xv_inf = (spool_m - a * xv0) / (1.0 - a)
        xv_mid = xv_inf + (xv0 - xv_inf) * self._decay_half
        q1m, q2m = valve_flows(xv_mid, 0.5 * (p1_pa + p10), 0.5 * (p2_pa + p20), 0.5 * (supply_pa + ps0), tank,
                               kq, pt_pa, delta)
        w6 = dt / 6.0 * self._inv_period
        w2 = 0.5 * dt * self._inv_period
        dx = (x - x0) * self._inv_period
        incr = (w6 * (q10 + 4.0 * q1m + q1) - area * dx,          # int Q1 - A dx
                w6 * (q20 + 4.0 * q2m + q2) + area * dx,          # int Q2 + A dx
                (c1n - c10) * self._inv_period - av * w2 * (vp1n + vp10),
                (c2n - c20) * self._inv_period + av * w2 * (vp2n + vp20),
                w2 * (pl + pl0),
                dt * self._inv_period)
        self._prev = (x, v, p1_pa, p2_pa, supply_pa, spool_m, q1, q2, c1n, c2n, vp1n, vp2n, pl)
        al = self._lp_a
        bl = 1.0 - al
        lp1, lp2 = self._lp1, self._lp2
        for i in range(_N_LP):
            y1 = al * lp1[i] + bl * incr[i]
            lp1[i] = y1
            lp2[i] = al * lp2[i] + bl * y1
        self.samples += 1
        if self._i_sat and abs(current_a) >= self._i_sat:
            # a saturated valve: the loop out of its regime, a full-scale limit cycle at the
            # sampling rate. It bends the pressures within each interval beyond what the
            # increments' interpolation assumes (+20 % on the leakage), and the motion equation's
            # Tustin filters of a load pressure alternating at half the sampling rate (friction
            # 20-42 N, mass 4-10 % off in the sweep's current lock-ups): both equations wait
            self._wait = self._wait_p = self._settle
        elif p1_pa < self._min_p or p2_pa < self._min_p or p1_pa > self._max_ratio * supply_pa \
                or p2_pa > self._max_ratio * supply_pa:
            # cavitation / relief: outside the pressure equations' model
            self._wait_p = self._settle
        k = self._k
        self._k = k + 1
        if self._wait:
            self._wait -= 1
        if self._wait_p:
            self._wait_p -= 1
        phase = k % self._every
        if phase == 0 and not self._wait:  # motion and pressure groups on alternate samples
            w = self._w
            vf = g[_X]
            af = w * w * (x - f[_X]) - 2.0 * w * vf      # s^2 H[x]
            phi = self._phi_m
            phi[0] = af * (_MASS_S / _FORCE_S)
            phi[1] = vf * (_VISC_S / _FORCE_S)
            phi[2] = f[_TANH]
            self._motion.update(phi, area * f[_PL] / _FORCE_S)
            self._publish()
            self._refresh_valid(0)
        if phase == (1 % self._every) and not self._wait_p and not self._wait:
            phi = self._phi_p
            c_beta = 1.0 / (self._beta0 * _FLOW_S)
            c_leak = lp2[_IPL] * (_LEAK_S / _FLOW_S)
            t_f = lp2[_DT]
            phi[0] = lp2[_C1] * c_beta
            phi[1] = c_leak
            phi[2] = -t_f
            rls = self._pressure
            rls.update(phi, lp2[_Y1] / _FLOW_S, True)
            phi[0] = lp2[_C2] * c_beta
            phi[1] = -c_leak
            phi[2] = t_f
            rls.update(phi, lp2[_Y2] / _FLOW_S, False)
            self._publish()
            self._refresh_valid(4)

    # ------------------------------------------------------------------ figures
    def estimates(self) -> Estimates:
        """Values, validity, standard errors and excitation ratios of the seven parameters.

        The standard errors are the least-squares ones inflated for the correlation of the
        filtered residuals (``sqrt(2/(omega T_update))``); the excitation ratio is the
        excitation over its threshold (``>= 1``: enough). Valid: updated at least once, the
        ratio ``>= 1`` and the standard error ``<= valid_std``.
        """
        m, pr = self._motion, self._pressure
        values = (self.mass_kg, self.viscous_n_s_per_m, self.coulomb_n, self.disturbance_n, self.bulk_modulus_pa,
                  self.leakage_m5_per_n_s, self.flow_offset_m3_per_s)
        figures = [self._std_exc(i) for i in range(7)]
        return Estimates(values, self.valid_flags(), tuple(f[0] for f in figures), tuple(f[1] for f in figures),
                         m.updates, pr.updates, math.sqrt(m.sigma2) * _FORCE_S, math.sqrt(pr.sigma2) * _FLOW_S)

    def _std_exc(self, i: int) -> tuple[float, float]:
        """Standard error (physical units; bulk modulus relative) and excitation ratio of parameter i."""
        if i < 4:
            rls, j, scale, corr = self._motion, i, (_MASS_S, _VISC_S, _FORCE_S, _FORCE_S)[i], self._corr_m
        else:
            rls, j, corr = self._pressure, i - 4, self._corr_p
            scale = (1.0 / rls.theta[0], _LEAK_S, _FLOW_S)[j]
        thr = self.params.valid_excitation[i]
        exc = rls.excitation(j)
        return rls.std(j) * scale * corr, (exc / thr if thr > 0.0 else math.inf)

    def _refresh_valid(self, first: int) -> None:
        """Validity of one group (0: motion, 4: pressure) after its update."""
        lim = self.params.valid_std
        for i in range(first, first + (4 if first == 0 else 3)):
            sd, ratio = self._std_exc(i)
            self.valid[i] = ratio >= 1.0 and sd <= lim[i]

    def valid_flags(self) -> tuple[bool, ...]:
        """The validity of the seven parameters as of the last update (PARAMETER_NAMES order; cheap)."""
        v = self.valid
        return (v[0], v[1], v[2], v[3], v[4], v[5], v[6])

    def friction_force(self, speed_mps: float) -> tuple[float, float]:
        """``(b v + Fc tanh(v/vc), its standard error)`` [N] at ``speed_mps``: the friction at a
        reference speed, better determined than ``b`` and ``Fc`` apart (on a sine ``v`` and
        ``tanh(v/vc)`` are 0.9 correlated)."""
        t = math.tanh(speed_mps * self._inv_vc)
        m = self._motion
        n = m.n
        pm = m.p
        cv, ct = speed_mps * _VISC_S, t * _FORCE_S  # d F / d theta_scaled
        var = cv * cv * pm[1 * n + 1] + ct * ct * pm[2 * n + 2] + 2.0 * cv * ct * pm[1 * n + 2]
        value = self.viscous_n_s_per_m * speed_mps + self.coulomb_n * t
        return value, math.sqrt(max(var, 0.0) * m.sigma2) * self._corr_m

    def monitored(self, friction_reference_mps: float) -> MonitoredValues:
        """The four quantities of the condition monitor, and their validity (the friction force:
        valid while its standard error is below ``valid_std`` of ``coulomb_n``)."""
        return self.monitored_with(self.estimates(), friction_reference_mps)

    def monitored_with(self, e: Estimates, friction_reference_mps: float) -> MonitoredValues:
        """:meth:`monitored` from a snapshot ``e`` of :meth:`estimates` just taken (one snapshot
        for the monitor and the telemetry)."""
        friction, friction_std = self.friction_force(friction_reference_mps)
        friction_valid = self._motion.updates > 0 and friction_std <= self.params.valid_std[2]
        return MonitoredValues(e.values[4], e.values[5], e.values[0], friction,
                               (e.valid[4], e.valid[5], e.valid[0], bool(friction_valid)))
