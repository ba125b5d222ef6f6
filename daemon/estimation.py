"""State estimators for signals the rig does not measure every cycle (pure; time is an argument).

* :class:`VelocityObserver` -- load velocity from the quantised encoder position alone, for
  encoders that send no velocity (``ENCODER_VelocityValid = 0``).
* :class:`SpoolEstimator` -- spool position between the VALVE_STATUS frames (200 Hz, every 5th
  1 kHz cycle), from the valve model on the applied current.

Both are steady-state Kalman filters: the gains are computed once at construction (numpy,
Riccati iteration); each :meth:`update` is a few plain-float operations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hydrarc.config import spec

__all__ = ["VelocityObserverParams", "VelocityObserver", "SpoolEstimatorParams", "SpoolEstimator",
           "steady_state_kalman_gain"]


def steady_state_kalman_gain(f: np.ndarray, h: np.ndarray, q: np.ndarray, r: float,
                             iterations: int = 20000, tol: float = 1e-13) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state gain ``K`` (posterior form) and prior covariance of the filter
    ``x+ = F x + w, w ~ N(0, Q); y = H x + v, v ~ N(0, r)`` by Riccati iteration."""
    p = q.copy()
    k = np.zeros((f.shape[0], 1))
    for _ in range(iterations):
        s = float((h @ p @ h.T)[0, 0]) + r
        k_new = (p @ h.T) / s
        post = (np.eye(f.shape[0]) - k_new @ h) @ p
        p_new = f @ post @ f.T + q
        if np.max(np.abs(k_new - k)) <= tol * max(1.0, float(np.max(np.abs(k_new)))) and \
                np.max(np.abs(p_new - p)) <= tol * float(np.max(np.abs(p_new))):
            k, p = k_new, p_new
            break
        k, p = k_new, p_new
    return k, p


# --------------------------------------------------------------------------------------------
# velocity


@dataclass(frozen=True)
class VelocityObserverParams:
    """``estimation.velocity`` section. Defaults: see :class:`VelocityObserver`."""

    period_s: float = spec(1e-3, gt=0.0, doc="nominal sample period the gains are computed for [s]")
    encoder_resolution_m: float = spec(1e-7, gt=0.0, doc="position quantum; R = q^2/12")
    acceleration_noise_mps2: float = spec(
        0.03, gt=0.0, doc="white acceleration error of the model input [m/s^2] (pressure noise A/m, ...)")
    bias_rate_mps3: float = spec(
        1.0, gt=0.0, doc="random-walk intensity of the acceleration bias [m/s^3/sqrt(Hz)]")
    use_pressure_model: bool = spec(True, doc="False: plain constant-acceleration filter (no model input)")
    mass_kg: float = spec(100.0, gt=0.0, doc="nominal moving mass [kg]")
    ram_area_m2: float = spec(3.35e-4, gt=0.0)
    viscous_n_s_per_m: float = spec(20.0, ge=0.0)


class VelocityObserver:
    """Kalman observer of ``(x, v, d)`` from the encoder position and the load pressure.

    Model (sampling period ``T``; ``a_m = (A PL - b v)/m`` with the nominal mass, the average
    of the two samples' inputs over the interval; ``d`` an acceleration bias: disturbance force,
    friction and mass error)::

        x[k+1] = x + T v + T^2/2 (a_m + d)       y[k] = x[k] + quantisation,  R = q^2/12
        v[k+1] = v + T (a_m + d)                 (process noise: white acceleration sigma_a on
        d[k+1] = d + w_d                          x, v; random walk sigma_d^2 = bias_rate^2 T on d)

    With ``use_pressure_model=False`` the input is dropped and ``d`` is the whole acceleration
    (a constant-acceleration / alpha-beta-gamma filter).

    Tuning (defaults): ``R = q^2/12`` (quantisation); ``sigma_a = 0.03 m/s^2`` covers the
    pressure noise seen through ``A/m`` (2.8 kPa on PL -> 0.0094 m/s^2) with margin;
    ``bias_rate = 1 m/s^3/sqrt(Hz)`` chosen from a sweep (0.3 ... 30) as the best compromise
    between quantisation noise (lower rate: smoother) and the lag on unmodelled force steps
    (higher rate: faster). Steady-state gains ``K = (0.887, 881 1/s, 3.7e5 1/s^2)``.

    Result (``benchmarks/estimators.py``: paper plant under ARC(d), encoder 0.1 um, pressure
    noise 2 kPa per transducer, 1 kHz; velocity error RMS / max):

    ========================  ===================  ===================  ===================
    scenario                  this observer        same, no pressure    raw differencing
    ========================  ===================  ===================  ===================
    sine (0.25 Hz)            3.1e-5 / 9.2e-5 m/s  3.1e-5 / 9.3e-5      6.6e-5 / 4.1e-4
    fast sine (1 Hz)          3.2e-5 / 9.1e-5      3.5e-5 / 1.8e-4      7.3e-4 / 1.8e-3
    point-to-point            1.6e-5 / 9.5e-5      3.9e-5 / 2.4e-4      6.1e-4 / 3.1e-3
    196 N force step          4.4e-5 / 1.1e-3      5.2e-5 / 1.1e-3      7.3e-5 / 1.1e-3
    ========================  ===================  ===================  ===================

    No systematic lag on the planned motion (mean error < 2e-7 m/s): the acceleration comes from
    the pressure, not from differentiating the position; the price is a transient of about
    1e-3 m/s at an abrupt unmeasured force step. With a 50 % mass error (150 kg true) the figures
    stay within 1.5e-4 m/s max.
    """

    def __init__(self, params: VelocityObserverParams | None = None) -> None:
        self.params = p = params if params is not None else VelocityObserverParams()
        t = p.period_s
        f = np.array([[1.0, t, 0.5 * t * t], [0.0, 1.0, t], [0.0, 0.0, 1.0]])
        g = np.array([[0.5 * t * t], [t], [0.0]])
        q = (p.acceleration_noise_mps2 ** 2) * (g @ g.T)
        q[2, 2] += p.bias_rate_mps3 ** 2 * t
        h = np.array([[1.0, 0.0, 0.0]])
        r = p.encoder_resolution_m ** 2 / 12.0
        k, prior = steady_state_kalman_gain(f, h, q, r)
        self.gain = (float(k[0, 0]), float(k[1, 0]), float(k[2, 0]))
        post = (np.eye(3) - k @ h) @ prior
        #: steady-state posterior standard deviations of (x, v, d) under the model
        self.posterior_std = tuple(float(math.sqrt(post[i, i])) for i in range(3))
        self._a_per_pa = p.ram_area_m2 / p.mass_kg if p.use_pressure_model else 0.0
        self._b_per_m = p.viscous_n_s_per_m / p.mass_kg if p.use_pressure_model else 0.0
        self.reset()

    def reset(self, position_m: float | None = None, velocity_mps: float = 0.0) -> None:
        """Forget the state; the next :meth:`update` starts at its measurement (or ``position_m``)."""
        self._x = position_m if position_m is not None else math.nan
        self._v = velocity_mps
        self._d = 0.0
        self._a_prev = math.nan
        self._t = math.nan

    @property
    def velocity_mps(self) -> float:
        return self._v

    @property
    def acceleration_bias_mps2(self) -> float:
        return self._d

    def update(self, t_s: float, position_m: float, load_pressure_pa: float = 0.0) -> float:
        """Estimate at sample time ``t_s`` from the position and load pressure sampled then.

        Returns the velocity [m/s]. A non-finite measurement is skipped (prediction only, so the
        estimate coasts on the model); the first call initialises at the measured position.
        """
        finite = math.isfinite
        a_m = self._a_per_pa * load_pressure_pa - self._b_per_m * self._v if finite(load_pressure_pa) else math.nan
        if self._x != self._x:  # first sample
            if finite(position_m):
                self._x = position_m
                self._t = t_s
                self._a_prev = a_m if finite(a_m) else 0.0
            return self._v
        dt = t_s - self._t
        self._t = t_s
        if not finite(a_m):
            a_m = self._a_prev
        a_in = 0.5 * (self._a_prev + a_m) + self._d  # pressure is continuous: trapezoid over the interval
        self._a_prev = a_m
        x = self._x + dt * self._v + 0.5 * dt * dt * a_in
        v = self._v + dt * a_in
        d = self._d
        if finite(position_m):
            k0, k1, k2 = self.gain
            innov = position_m - x
            x += k0 * innov
            v += k1 * innov
            d += k2 * innov
        self._x, self._v, self._d = x, v, d
        return v


# --------------------------------------------------------------------------------------------
# spool


@dataclass(frozen=True)
class SpoolEstimatorParams:
    """``estimation.spool`` section. Defaults: see :class:`SpoolEstimator`."""

    period_s: float = spec(1e-3, gt=0.0, doc="control period [s]")
    measurement_every: int = spec(5, ge=1, doc="VALVE_STATUS arrives every n-th cycle")
    valve_gain_m_per_a: float = spec(0.0324, gt=0.0, doc="Kv [m/A]")
    valve_tau_s: float = spec(0.00636, gt=0.0, doc="tau_v [s]")
    measurement_noise_m: float = spec(2.3e-7, gt=0.0, doc="spool feedback noise incl. quantisation [m]")
    model_noise_m: float = spec(2e-7, gt=0.0, doc="spool process noise per period [m] (model error)")
    null_drift_a: float = spec(2e-6, ge=0.0, doc="random walk of the null-offset current per period [A]")


class SpoolEstimator:
    """Spool position from the valve model (eq. 4) on the applied current, corrected by the
    spool feedback when it arrives.

    Model (exact discretisation of ``tau_v xv' = -xv + Kv (i + i0)`` with ``i`` held)::

        xv[k+1] = a xv[k] + (1 - a) Kv (i[k] + i0[k]),   a = exp(-T/tau_v)
        i0[k+1] = i0[k] + w                              (valve null offset, slow random walk)
        y = xv + noise                                   every ``measurement_every``-th sample

    The gain is the steady-state gain of the periodic filter at the measurement phase (Riccati
    iteration over the ``n``-step map); defaults ``K = (0.76, 9.6 A/m)``. With exact
    ``Kv, tau_v`` the model alone is exact; the correction removes a null offset (``i0``) and
    model error. Measured (``benchmarks/estimators.py``, spool feedback noise 0.2 um + 0.2 um
    quantum every 5th cycle): estimate error 1.4e-7 m RMS, 5e-7 m max, i.e. below the noise of
    the feedback itself, at every cycle. ``update(t_s, current_a, measured)`` -> ``xv`` [m].
    """

    def __init__(self, params: SpoolEstimatorParams | None = None) -> None:
        self.params = p = params if params is not None else SpoolEstimatorParams()
        a = math.exp(-p.period_s / p.valve_tau_s)
        b = (1.0 - a) * p.valve_gain_m_per_a
        f1 = np.array([[a, b], [0.0, 1.0]])
        q1 = np.diag([p.model_noise_m ** 2, p.null_drift_a ** 2])
        fn = np.eye(2)
        qn = np.zeros((2, 2))
        for _ in range(p.measurement_every):
            fn = f1 @ fn
            qn = f1 @ qn @ f1.T + q1
        k, _ = steady_state_kalman_gain(fn, np.array([[1.0, 0.0]]), qn, p.measurement_noise_m ** 2)
        self.gain = (float(k[0, 0]), float(k[1, 0]))
        self._tau = p.valve_tau_s
        self._kv = p.valve_gain_m_per_a
        self.reset()

    def reset(self, spool_m: float = 0.0) -> None:
        self._xv = spool_m
        self._i0 = 0.0
        self._t = math.nan
        self._a_cached = math.nan
        self._dt_cached = math.nan

    @property
    def spool_m(self) -> float:
        return self._xv

    @property
    def null_offset_a(self) -> float:
        return self._i0

    def update(self, t_s: float, current_a: float, measured_spool_m: float | None = None) -> float:
        """Spool estimate [m] at sample time ``t_s``.

        ``current_a`` is the current applied since the previous call (held); ``measured_spool_m``
        the spool feedback sampled at ``t_s`` when a VALVE_STATUS frame came this cycle.
        """
        if self._t == self._t:
            dt = t_s - self._t
            if dt != self._dt_cached:
                self._a_cached = math.exp(-dt / self._tau) if dt > 0.0 else 1.0
                self._dt_cached = dt
            a = self._a_cached
            i = current_a if math.isfinite(current_a) else 0.0
            self._xv = a * self._xv + (1.0 - a) * self._kv * (i + self._i0)
        self._t = t_s
        if measured_spool_m is not None and math.isfinite(measured_spool_m):
            innov = measured_spool_m - self._xv
            self._xv += self.gain[0] * innov
            self._i0 += self.gain[1] * innov
        return self._xv
