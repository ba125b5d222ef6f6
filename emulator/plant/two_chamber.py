"""The full two-chamber model of the double-rod axis.

State ``(x [m], v [m/s], P1 [Pa], P2 [Pa], xv [m])``. Equations (the paper's (1)-(4) with the
chambers kept separate):

    m v'            = A (P1 - P2) - b v - Ff(v) + F_stop(x, v) + f              (1)
    (V1/beta_e) P1' =  Q1 - A v - Ctm (P1 - P2),   V1 = V01 + A x               (2, chamber 1)
    (V2/beta_e) P2' =  Q2 + A v + Ctm (P1 - P2),   V2 = V02 - A x               (2, chamber 2)
    Q1, Q2          = four-land orifice flows (physics.valve_flows)              (3)
    tau_v xv'       = -xv + Kv sat(i),   |xv| <= spool_max                       (4)

Chamber pressures are floored at ``vapour_pa``. With ``V01 = V02`` at ``x = 0`` and
``P1 + P2 = Ps`` the load pressure ``PL = P1 - P2`` obeys exactly the paper's (2) with
``4 beta_e / Vt``, ``Vt = V01 + V02`` (``tests/test_plant.py`` shows it in the scaled form (5)-(7)).
"""

from __future__ import annotations

import math

from .base import PlantBase, State
from .params import PlantOutputs, PlantParams
from .physics import end_stop_force, friction_force, orifice_flow_shape_slope, spool_rate, valve_flows

__all__ = ["TwoChamberPlant"]


class TwoChamberPlant(PlantBase):
    """Two chamber pressures, four orifice lands, end stops, spool dynamics; see module doc."""

    def __init__(self, params: PlantParams | None = None) -> None:
        super().__init__(params)
        p = self.params
        m, a, b = p.mass_kg, p.area_m2, p.viscous_n_per_mps
        fc, fs, vs, vc = p.coulomb_n, p.stribeck_n, p.stribeck_velocity_mps, p.friction_smoothing_mps
        x_lo, x_hi, k_stop, c_stop = p.position_min_m, p.position_max_m, p.stop_stiffness_n_per_m, p.stop_damping_n_per_mps
        beta, v01, v02, ctm = p.bulk_modulus_pa, p.volume_1_mid_m3, p.volume_2_mid_m3, p.leakage_m5_per_ns
        kq, p_t, ps, pt, pv = p.orifice_coeff, p.orifice_transition_pa, p.supply_pa, p.tank_pa, p.vapour_pa
        kv, tau, xv_max = p.valve_gain_m_per_a, p.valve_time_constant_s, p.spool_max_m
        inv_m = 1.0 / m
        # never divide by an empty chamber, even deep in an end stop (the post-init check keeps
        # the chambers non-empty at the stops; this floor only guards absurd penetrations)
        v_floor = 1e-3 * min(v01, v02)
        beta_a2_over_m = beta * a * a / m
        friction_rate = (b + (fc + fs) / vc) / m
        stop_rate = math.sqrt(k_stop / m) + c_stop / m
        spool_rate_bound = 1.0 / tau
        smooth_only = not (fc or fs)  # viscous friction only: skip the friction call (hot path)

        def deriv(s: State, current_a: float, force_n: float) -> State:
            x, v, p1, p2, xv = s
            q1, q2 = valve_flows(xv, p1, p2, ps, pt, kq, p_t)
            q_leak = ctm * (p1 - p2)
            v1 = v01 + a * x
            v2 = v02 - a * x
            dp1 = beta / (v1 if v1 > v_floor else v_floor) * (q1 - a * v - q_leak)
            dp2 = beta / (v2 if v2 > v_floor else v_floor) * (q2 + a * v + q_leak)
            # cavitation: a chamber at the vapour floor does not depressurise further
            if p1 <= pv and dp1 < 0.0:
                dp1 = 0.0
            if p2 <= pv and dp2 < 0.0:
                dp2 = 0.0
            force = a * (p1 - p2) + force_n - (b * v if smooth_only else friction_force(v, b, fc, fs, vs, vc))
            if x < x_lo or x > x_hi:
                force += end_stop_force(x, v, x_lo, x_hi, k_stop, c_stop)
            return (v, force * inv_m, dp1, dp2, spool_rate(xv, current_a, kv, tau, xv_max))

        def rate_bound(s: State) -> tuple[float, float]:
            """(mechanical + spool, chamber-pressure self-relaxation) rate bounds [1/s]."""
            x, _v, p1, p2, xv = s
            v1 = max(v01 + a * x, v_floor)
            v2 = max(v02 - a * x, v_floor)
            lam = math.sqrt(beta_a2_over_m * (1.0 / v1 + 1.0 / v2)) + friction_rate + spool_rate_bound
            if x < x_lo or x > x_hi:
                lam += stop_rate
            kx = kq * abs(xv)
            if xv >= 0.0:
                g1 = orifice_flow_shape_slope(ps - p1, p_t)
                g2 = orifice_flow_shape_slope(p2 - pt, p_t)
            else:
                g1 = orifice_flow_shape_slope(p1 - pt, p_t)
                g2 = orifice_flow_shape_slope(ps - p2, p_t)
            return lam, beta * max((kx * g1 + ctm) / v1, (kx * g2 + ctm) / v2)

        def limit(s: State) -> State:
            x, v, p1, p2, xv = s
            if p1 < pv or p2 < pv or xv > xv_max or xv < -xv_max:
                return (x, v, pv if p1 < pv else p1, pv if p2 < pv else p2,
                        xv_max if xv > xv_max else -xv_max if xv < -xv_max else xv)
            return s

        self._deriv, self._rate_bound, self._limit = deriv, rate_bound, limit
        self._scale = (1e-3, 1e-3, 1e5, 1e5, 1e-5)  # m, m/s, Pa..., m: finite-difference scales

    def initial_state(self, position_m: float = 0.0) -> State:
        """At rest at ``position_m`` [m], spool at null, ``P1 = P2 = Ps/2`` (``PL = 0``)."""
        self._check_position(position_m)
        p_half = 0.5 * (self.params.supply_pa + self.params.tank_pa)
        return (float(position_m), 0.0, p_half, p_half, 0.0)

    def outputs(self, state: State) -> PlantOutputs:
        x, v, p1, p2, xv = state
        return PlantOutputs(x, v, p1, p2, self.params.supply_pa, xv, p1 - p2)
