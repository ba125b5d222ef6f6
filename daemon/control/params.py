"""Controller parameters: the YAML ``controller:`` section and the resolved ARC design.

Two layers:

* :class:`ControllerParams` -- the configuration (frozen dataclass, loadable with
  :func:`hydrarc.config.from_mapping`). ``parameter_set`` picks one of the named sets; the
  fields that differ between the sets (:data:`NAMED_SETS`: ``c_scale``, ``gamma``, the caps,
  the predictor's theta, ``g3_min``, ``kp_per_s``, the box, the rate limit) are ``None`` =
  "take them from the named set", any other value overrides the set.
* :class:`ArcDesign` -- every number the law uses, resolved and derived once (the scaled
  constants of the paper's section 2 table, ``theta_M``, the effective ``C_phi``/``C_theta``
  after ``c_scale``, the gain caps). Built by :func:`resolve_design`; never per cycle.

Named sets (``../shared/design/arc-controller.md`` §10; docs/robustness.md):

``rig`` (default) -- the paper's law for the rig's sampled loop with one period of actuation
delay (issue 17): r1k's constants with the delay predictor on the nominal theta, caps on the
loop gains the law assigns -- ``max(theta_hat1, 1.5) K2 <= 300``, ``theta_hat3 K3 <= 220``,
``K4 <= 200`` 1/s with ``kp = 300``, so that ``Sigma = kp + theta_hat1 K2 + theta_hat3 K3 + K4``
(the sum of the assigned closed-loop poles, the spool-loop gain) stays <= 1020 1/s, the
discrete-time margin for a valve 15 % stronger / 30 % faster and a delay of 0.5-1.5 periods --,
the disturbance box ``theta2 in [-3, 3]`` m/s^2 with ``Gamma2 = 3e-7``, a rate-limited
projection (theta1 40/s, theta3 20/s) and a physical ``g3`` guard.

``r1k`` -- the paper's ARC(d) for a 1 kHz zero-order-hold loop (§10.3): the printed gains with
``C_phi x 10``, ``C_theta / 10`` (products unchanged, so the Theorem-1 condition of §7.4 still
holds), ``Gamma = diag(1.5e-8, 1e-7, 1e-8)`` and caps ``K2 <= 400``, ``K3 <= 550``,
``K4 <= 600`` 1/s on the three total nonlinear gains. The paper's reproduction uses it.

``paper`` -- the values as printed (§10.1): ``c_scale = 1``,
``Gamma = diag(5e-8, 3.5e-7, 1e-7)`` (exponents reconstructed), no caps. Unstable with a 1 ms
zero-order hold (§10.2); usable only at a sampling period of about 0.1 ms.

Units: the law works in the paper's scaled state ``x = [x1 m, x2 m/s, x3 = PL/Sc3, x4 = xv/Sc4]``
with input ``u = i`` [A]; ``theta = [A Sc3/m, d_n (m/s^2), (4 beta_e/Vt)(Cd w/sqrt(rho)) Sc4/sqrt(Sc3)]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

from hydrarc.config import spec

__all__ = [
    "LawPlantConstants",
    "BaselineParams",
    "ControllerParams",
    "ArcDesign",
    "resolve_design",
    "NAMED_SETS",
    "PRINTED_C_PHI",
    "PRINTED_C_THETA3",
    "PRINTED_C_THETA4",
    "law_set_conflict",
]

ParameterSetName = Literal["r1k", "paper", "rig", "rig-residual"]
PredictorTheta = Literal["estimate", "nominal", "midpoint"]

#: the printed design matrices (§10.1); the same C_phi for steps 2, 3 and 4
PRINTED_C_PHI = (166.0, 22.4, 86.6)
PRINTED_C_THETA3 = (1.732e-2, 5.477e-2, 1.732e-2)
PRINTED_C_THETA4 = (5.477e-3, 5.477e-2, 1.225e-2)

#: what differs between the named sets: the values of the ControllerParams fields that default to
#: None ("from the set"). ``None`` here: no caps / no rate limit.
NAMED_SETS: dict[str, dict[str, object]] = {
    "r1k": {"c_scale": 10.0, "gamma": (1.5e-8, 1e-7, 1e-8), "gain_caps_per_s": (400.0, 550.0, 600.0),
            "loop_gain_caps_per_s": None, "predictor_theta": "estimate", "g3_min": 1e-3, "kp_per_s": 220.0,
            "theta_min": (1.0, -1.0, 0.442), "theta_max": (4.0, 1.0, 1.549), "theta_rate_max": None},
    "paper": {"c_scale": 1.0, "gamma": (5e-8, 3.5e-7, 1e-7), "gain_caps_per_s": None,
              "loop_gain_caps_per_s": None, "predictor_theta": "estimate", "g3_min": 1e-3, "kp_per_s": 220.0,
              "theta_min": (1.0, -1.0, 0.442), "theta_max": (4.0, 1.0, 1.549), "theta_rate_max": None},
    "rig": {"c_scale": 10.0, "gamma": (1.5e-8, 3e-7, 1e-8), "gain_caps_per_s": None,
            "loop_gain_caps_per_s": (300.0, 220.0, 200.0), "predictor_theta": "nominal", "g3_min": 0.93,
            "kp_per_s": 300.0, "theta_min": (1.0, -3.0, 0.442), "theta_max": (4.0, 3.0, 1.549),
            "theta_rate_max": (40.0, math.inf, 20.0)},
}
#: rig-residual: the rig's set with theta2 from the motion equation's one-step residual
#: (hydrarc.daemon.control.residual; docs/robustness.md, "Issue 17, session 3")
NAMED_SETS["rig-residual"] = dict(NAMED_SETS["rig"])

#: the sets whose g3 guard is a constant (its derivative 0 where it holds); r1k and paper keep the
#: reference implementation's derivative of the unguarded root there, bit for bit
_G3_GUARD_CONSTANT = {"rig": True, "rig-residual": True, "r1k": False, "paper": False}
#: rig: the cap on theta_hat1 K2 is taken at max(theta_hat1, 1.5) -- theta_hat(0)'s, a 133 kg load --
#: so that a light load whose mass estimate drifts to the heavy end of the box (theta_hat1 -> 1,
#: seen on 7 of study 1's 1000 fast-sine plants, 50-57 kg, soft oil, low supply) keeps its true
#: velocity-loop gain within 4/1.5 = 2.7x the cap instead of 4x (docs/robustness.md)
_LOOP_CAP_THETA1_FLOOR = {"rig": 1.5, "rig-residual": 1.5, "r1k": 0.0, "paper": 0.0}
#: the sets whose ARC(d) takes theta1, theta2 from the motion equation's residual
_MOTION_RESIDUAL = {"rig-residual"}


def law_set_conflict(law: str, params: ControllerParams) -> tuple[str, str] | None:
    """Why ``law`` cannot run with ``params`` (None: it can): ``("key: value", reason)`` naming
    the ``controller.params`` key, for a one-line error.

    ``iarc`` loads its estimator's theta into the ARC law before every step, which (through
    :func:`hydrarc.daemon.control.iarc.load_theta`) resets the law -- and with it the motion
    residual filter of ``rig-residual`` -- every step: the filter would never hold more than one
    sample, so the combination would silently be neither design. Likewise the start-up window
    of ``start_identification_s`` (it follows a start from theta_hat0, which iarc never makes).
    """
    if law != "iarc":
        return None
    if params.parameter_set in _MOTION_RESIDUAL:
        return (f"parameter_set: {params.parameter_set}",
                f"iarc reloads the law's theta every step, which resets the residual filter of "
                f"{params.parameter_set}; use arcd with {params.parameter_set}, or iarc with rig")
    if params.start_identification_s > 0.0:
        return (f"start_identification_s: {params.start_identification_s:g}",
                "iarc reloads the law's theta every step, so the start-up window would never act; "
                "use arcd with it, or iarc without it")
    return None


@dataclass(frozen=True)
class LawPlantConstants:
    """The plant constants the control law knows (SI; paper §4 values).

    ``mass_kg`` and ``four_beta_e_over_vt_pa_per_m3`` enter the law only through the *nominal*
    ``theta`` (the law itself estimates ``theta1`` and ``theta3``); everything else is taken as
    known. Coulomb friction ``F_fc(v) = coulomb_n * tanh(v / coulomb_vc_mps)`` is the smooth
    model of Remark 3 (the paper uses none: ``coulomb_n = 0``).
    """

    mass_kg: float = spec(100.0, gt=0.0, doc="moving mass [kg] (nominal; theta1 = A Sc3/m)")
    ram_area_m2: float = spec(3.35e-4, gt=0.0, doc="ram area A [m^2]")
    viscous_n_s_per_m: float = spec(20.0, ge=0.0, doc="viscous friction b [N s/m]")
    supply_pa: float = spec(10_342_500.0, gt=0.0, doc="supply pressure Ps [Pa]")
    valve_gain_m_per_a: float = spec(0.0324, gt=0.0, doc="spool gain Kv [m/A]")
    valve_tau_s: float = spec(0.00636, gt=0.0, doc="spool time constant tau_v [s]")
    four_beta_e_over_vt_pa_per_m3: float = spec(4.52e13, gt=0.0, doc="4 beta_e/Vt [N/m^5] (nominal)")
    leakage_m5_per_n_s: float = spec(2.21e-14, ge=0.0, doc="internal leakage Ctm [m^5/(N s)]")
    cd_w_over_sqrt_rho: float = spec(3.42e-5, gt=0.0, doc="Cd w/sqrt(rho) [m^2/sqrt(kg/m^3)]")
    sc3_pa: float = spec(5.97e5, gt=0.0, doc="pressure scaling Sc3 [Pa]")
    sc4_m: float = spec(4.99e-7, gt=0.0, doc="spool scaling Sc4 [m]")
    coulomb_n: float = spec(0.0, ge=0.0, doc="modelled Coulomb friction Fc [N]")
    coulomb_vc_mps: float = spec(0.005, gt=0.0, doc="tanh velocity scale vc [m/s] (Remark 3)")
    total_volume_m3: float = spec(
        1.3274e-4, ge=0.0,
        doc="Vt = V01 + V02, chambers + hoses at mid-stroke [m^3]: the actuation-delay predictor's "
            "position-dependent stiffness 4 beta_e/Vt / (1 - (2 A x/Vt)^2) (0: constant, the paper's "
            "reduced model; the law itself always uses the constant)")


@dataclass(frozen=True)
class BaselineParams:
    """The rig engineer's baseline: P(I) position loop, flow-linearised velocity feed-forward,
    load-pressure feedback (see :mod:`hydrarc.daemon.control.baseline` for the law and the
    tuning method; the defaults are the result of that method on the paper's plant with the
    rig's on-sync actuation, one period of delay -- the ideal-loop tuning was Kx = 300,
    Kp = 6e-8, T = 1 s, unstable with that delay).
    """

    position_gain_per_s: float = spec(70.0, ge=0.0, doc="K_x: commanded velocity per m of error [1/s]")
    integral_gain_per_s2: float = spec(0.0, ge=0.0, doc="K_i: integral action [1/s^2]")
    pressure_feedback_m_per_s_per_pa: float = spec(
        1.4e-8, ge=0.0, doc="K_p: velocity command removed per Pa of dynamic load pressure [m/(s Pa)]")
    pressure_highpass_s: float = spec(
        0.05, gt=0.0, doc="time constant of the high-pass on the pressure feedback [s] (dynamic pressure feedback)")
    acceleration_feedforward: bool = spec(True, doc="add the load pressure m xd''/A of the assumed mass")
    integral_limit_mps: float = spec(0.05, ge=0.0, doc="clamp of the integral term [m/s] (anti-windup)")


#: The same method's result for the paper's ideal loop (each command acting at its sample
#: instant, ``actuation: on-receipt`` with no delay): the matched baseline for that loop. With one
#: period of actuation delay it is unstable at rest (gain margin 0), hence the defaults above.
IDEAL_LOOP_BASELINE = BaselineParams(position_gain_per_s=300.0, pressure_feedback_m_per_s_per_pa=6e-8,
                                     pressure_highpass_s=1.0)


@dataclass(frozen=True)
class ControllerParams:
    """The daemon's ``controller:`` section (ARC(d)/ARC(s)/DRC design constants + baseline).

    ``k2..k4``, weights, ``C``'s and robust constants are the paper's (§10.1), identical in every
    named set; ``parameter_set`` selects the fields that default to ``None``
    (:data:`NAMED_SETS`) unless they are given.
    """

    parameter_set: ParameterSetName = "rig"
    c_scale: float | None = spec(None, gt=0.0, doc="C_phi x c_scale, C_theta / c_scale (None: from the set)")
    gamma: tuple[float, float, float] | None = spec(None, ge=0.0,
                                                    doc="adaptation rates diag(Gamma) (None: from the set)")
    gain_caps_per_s: tuple[float, float, float] | None = spec(
        None, gt=0.0, doc="caps on K2, K3, K4 [1/s] (None: from the set; the paper set has no caps)")
    loop_gain_caps_per_s: tuple[float, float, float] | None = spec(
        None, gt=0.0, doc="caps on the loop gains theta_hat1 K2, theta_hat3 K3, K4 the law assigns [1/s] "
                          "(None: from the set)")
    predictor_theta: PredictorTheta | None = spec(
        None, doc="the theta the delay predictor carries the state ahead with: estimate (theta_hat), nominal "
                  "(the plant constants') or midpoint (of the box) (None: from the set)")
    theta_rate_max: tuple[float, float, float] | None = spec(
        None, gt=0.0, doc="largest rate of theta_hat [1/s, m/s^3, 1/s] (rate-limited projection; None: from "
                          "the set, none in r1k and paper)")

    start_identification_s: float = spec(
        0.0, ge=0.0, le=10.0,
        doc="ARC(d): for this long after a reset to theta_hat0, theta1 and theta2 are the motion "
            "equation's residual filter's (hydrarc.daemon.control.residual), then the gradient adaptation "
            "continues from there (the start-up transient; docs/robustness.md, 'Issue 17, session 4') "
            "[s] (0: off)")

    kp_per_s: float | None = spec(None, gt=0.0, doc="kp of z2 = e1' + kp e1 [1/s] (None: from the set)")
    k2_per_s: float = spec(220.0, gt=0.0)
    k3_per_s: float = spec(220.0, gt=0.0)
    k4_per_s: float = spec(220.0, gt=0.0)
    weights: tuple[float, float, float] = spec((1.0, 1.0, 1.0), gt=0.0, doc="w2, w3, w4")
    c_phi2: tuple[float, float, float] = spec(PRINTED_C_PHI, gt=0.0)
    c_phi3: tuple[float, float, float] = spec(PRINTED_C_PHI, gt=0.0)
    c_phi4: tuple[float, float, float] = spec(PRINTED_C_PHI, gt=0.0)
    c_theta3: tuple[float, float, float] = spec(PRINTED_C_THETA3, gt=0.0)
    c_theta4: tuple[float, float, float] = spec(PRINTED_C_THETA4, gt=0.0)
    eps2: float = spec(0.1, gt=0.0)
    eps3: float = spec(1e6, gt=0.0)
    eps4: float = spec(1e11, gt=0.0)
    robust_div: float = spec(2.0, gt=0.0, doc="alpha_s2 = -h z/(robust_div eps theta_min) (eq. 21, 33, 44)")

    theta_min: tuple[float, float, float] | None = spec(None, doc="Omega_theta, eq. (8) (None: from the set)")
    theta_max: tuple[float, float, float] | None = spec(None, doc="Omega_theta, eq. (8) (None: from the set)")
    theta_hat0: tuple[float, float, float] = (1.5, 0.5, 0.7)
    delta_d_mps2: float = spec(2.0, ge=0.0, doc="bound on |d_tilde| [m/s^2] (eq. 8)")
    g3_min: float | None = spec(None, gt=0.0,
                                doc="lower guard on g3 = sqrt(Ps_bar - sgn(x4) x3) (None: from the set)")
    eps0: float = spec(1e-3, gt=0.0, doc="smooth-projection margin of ARC(s)")
    current_limit_a: float = spec(0.1, gt=0.0, doc="valve current saturation [A] (the valve's rated current)")
    delay_compensation_s: float = spec(
        0.0, ge=0.0, lt=0.01,
        doc="ARC laws: predict the state this far ahead, = the expected sample -> valve-command delay "
            "(0: off; < the control period) [s] (hydrarc.daemon.control.delay)")

    plant: LawPlantConstants = LawPlantConstants()
    baseline: BaselineParams = BaselineParams()

    def __post_init__(self) -> None:
        theta_min, theta_max = self.resolved("theta_min"), self.resolved("theta_max")
        for i, (lo, hi, th0) in enumerate(zip(theta_min, theta_max, self.theta_hat0, strict=True)):
            if not lo < hi:
                raise ValueError(f"theta_min[{i}]: must be < theta_max[{i}] ({lo:g} >= {hi:g})")
            if not lo <= th0 <= hi:
                raise ValueError(f"theta_hat0[{i}]: {th0:g} is outside [{lo:g}, {hi:g}]")
        if theta_min[0] <= 0.0:
            raise ValueError("theta_min[0]: must be > 0 (the law divides by theta_hat1)")
        if theta_min[2] <= 0.0:
            raise ValueError("theta_min[2]: must be > 0 (the law divides by theta_hat3)")

    def resolved(self, field: str) -> Any:  # noqa: ANN401 (the field's type)
        """The value of a field after the named set: the field's own unless it is None."""
        v = getattr(self, field)
        return v if v is not None else NAMED_SETS[self.parameter_set][field]

    @classmethod
    def named(cls, parameter_set: ParameterSetName = "rig", **overrides: object) -> ControllerParams:
        """One of the named sets, optionally with fields overridden (Python use; YAML uses the fields)."""
        return cls(parameter_set=parameter_set, **overrides)  # type: ignore[arg-type]


@dataclass(frozen=True)
class ArcDesign:
    """Every constant of the ARC law, resolved from :class:`ControllerParams` (plain floats).

    Scaled constants (paper eqs. 5-7, spec §4 table)::

        theta_true = [A Sc3/m, 0, (4 beta_e/Vt)(Cd w/sqrt rho) Sc4/sqrt(Sc3)]
        b_bar   = b/(A Sc3)                         A_bar   = A/((Cd w/sqrt rho) Sc4 sqrt(Sc3))
        Ctm_bar = Ctm sqrt(Sc3)/((Cd w/sqrt rho) Sc4)   Ps_bar = Ps/Sc3     Kv_bar = Kv/Sc4
        Fc_bar  = Fc/(A Sc3)   (Ffc_bar(x2) = Fc_bar tanh(x2/vc))
    """

    parameter_set: str
    kp: float
    k2: float
    k3: float
    k4: float
    w2: float
    w3: float
    w4: float
    c_phi2: tuple[float, float, float]  # effective (after c_scale)
    c_phi3: tuple[float, float, float]
    c_phi4: tuple[float, float, float]
    c_theta3: tuple[float, float, float]
    c_theta4: tuple[float, float, float]
    eps2: float
    eps3: float
    eps4: float
    robust_div: float
    gamma: tuple[float, float, float]
    k2_cap: float  # math.inf = no cap
    k3_cap: float
    k4_cap: float
    theta_min: tuple[float, float, float]
    theta_max: tuple[float, float, float]
    theta_hat0: tuple[float, float, float]
    theta_m_sq: float  # ||theta_max - theta_min||^2
    delta_d: float
    g3_min: float
    eps0: float
    current_limit_a: float
    # scaled plant constants
    theta_true: tuple[float, float, float]
    b_bar: float
    a_bar: float
    ctm_bar: float
    ps_bar: float
    kv_bar: float
    tau_v: float
    fc_bar: float
    vc: float
    sc3: float
    sc4: float
    delay_compensation_s: float = 0.0  # prediction horizon of the delay compensation (0: off)
    two_a_over_vt: float = 0.0  # 2 A / Vt [1/m] of the predictor's stiffness factor (0: constant)
    predictor_theta: str = "estimate"  # the theta of the delay predictor: estimate | nominal | midpoint
    loop_k2_cap: float = math.inf  # cap on theta_hat1 K2 [1/s] (math.inf: none)
    loop_k3_cap: float = math.inf  # cap on theta_hat3 K3 [1/s]
    theta_rate_max: tuple[float, float, float] = (math.inf, math.inf, math.inf)  # |theta_hat'| bounds
    g3_guard_constant: bool = False  # the guarded g3 is constant (d g3/dx3 = 0 where the guard holds)
    loop_cap_theta1_floor: float = 0.0  # the theta_hat1 K2 cap is taken at max(theta_hat1, this)
    motion_residual: bool = False  # ARC(d): theta2 from the motion equation's residual (rig-residual)
    start_identification_s: float = 0.0  # ARC(d): theta from the residual filters this long after a reset

    @property
    def theorem1_condition(self) -> tuple[float, float, float]:
        """Left side of the Theorem-1 cross-term condition (§7.4) for l = 1, 2, 3 (must be <= 1)::

            sum_{k=2..4} sum_{j=3..4} w_j w_k / (4 c_phi_kl^2 c_theta_jl^2)
        """
        ws = {2: self.w2, 3: self.w3, 4: self.w4}
        cphi = {2: self.c_phi2, 3: self.c_phi3, 4: self.c_phi4}
        cth = {3: self.c_theta3, 4: self.c_theta4}
        out = []
        for m in range(3):  # the component of theta
            out.append(sum(ws[j] * ws[k] / (4.0 * cphi[k][m] ** 2 * cth[j][m] ** 2)
                           for k in (2, 3, 4) for j in (3, 4)))
        return (out[0], out[1], out[2])


def resolve_design(params: ControllerParams) -> ArcDesign:
    """Resolve the named set and derive the scaled constants (once, at construction)."""
    pick = params.resolved
    c_scale = pick("c_scale")
    gamma = pick("gamma")
    caps = pick("gain_caps_per_s")
    k2_cap, k3_cap, k4_cap = caps if caps is not None else (math.inf, math.inf, math.inf)
    loop_caps = pick("loop_gain_caps_per_s")
    if loop_caps is not None:  # K4's loop gain is K4 itself: one cap, the smaller
        k4_cap = min(k4_cap, loop_caps[2])
    rate = pick("theta_rate_max")
    theta_min, theta_max = pick("theta_min"), pick("theta_max")

    pc = params.plant
    a_sc3 = pc.ram_area_m2 * pc.sc3_pa
    flow_scale = pc.cd_w_over_sqrt_rho * pc.sc4_m * math.sqrt(pc.sc3_pa)
    theta1 = a_sc3 / pc.mass_kg
    theta3 = pc.four_beta_e_over_vt_pa_per_m3 * pc.cd_w_over_sqrt_rho * pc.sc4_m / math.sqrt(pc.sc3_pa)

    def scaled(c: tuple[float, float, float], f: float) -> tuple[float, float, float]:
        return (c[0] * f, c[1] * f, c[2] * f)

    theta_m_sq = sum((hi - lo) ** 2 for lo, hi in zip(theta_min, theta_max, strict=True))
    w2, w3, w4 = params.weights
    return ArcDesign(
        parameter_set=params.parameter_set,
        kp=pick("kp_per_s"), k2=params.k2_per_s, k3=params.k3_per_s, k4=params.k4_per_s,
        w2=w2, w3=w3, w4=w4,
        c_phi2=scaled(params.c_phi2, c_scale), c_phi3=scaled(params.c_phi3, c_scale),
        c_phi4=scaled(params.c_phi4, c_scale),
        c_theta3=scaled(params.c_theta3, 1.0 / c_scale), c_theta4=scaled(params.c_theta4, 1.0 / c_scale),
        eps2=params.eps2, eps3=params.eps3, eps4=params.eps4, robust_div=params.robust_div,
        gamma=tuple(gamma),
        k2_cap=k2_cap, k3_cap=k3_cap, k4_cap=k4_cap,
        theta_min=tuple(theta_min), theta_max=tuple(theta_max), theta_hat0=params.theta_hat0,
        theta_m_sq=theta_m_sq, delta_d=params.delta_d_mps2, g3_min=pick("g3_min"), eps0=params.eps0,
        current_limit_a=params.current_limit_a,
        theta_true=(theta1, 0.0, theta3),
        b_bar=pc.viscous_n_s_per_m / a_sc3,
        a_bar=pc.ram_area_m2 / flow_scale,
        ctm_bar=pc.leakage_m5_per_n_s * math.sqrt(pc.sc3_pa) / (pc.cd_w_over_sqrt_rho * pc.sc4_m),
        ps_bar=pc.supply_pa / pc.sc3_pa,
        kv_bar=pc.valve_gain_m_per_a / pc.sc4_m,
        tau_v=pc.valve_tau_s,
        fc_bar=pc.coulomb_n / a_sc3,
        vc=pc.coulomb_vc_mps,
        sc3=pc.sc3_pa, sc4=pc.sc4_m,
        delay_compensation_s=params.delay_compensation_s,
        two_a_over_vt=2.0 * pc.ram_area_m2 / pc.total_volume_m3 if pc.total_volume_m3 > 0.0 else 0.0,
        predictor_theta=pick("predictor_theta"),
        loop_k2_cap=loop_caps[0] if loop_caps is not None else math.inf,
        loop_k3_cap=loop_caps[1] if loop_caps is not None else math.inf,
        theta_rate_max=tuple(rate) if rate is not None else (math.inf, math.inf, math.inf),
        g3_guard_constant=_G3_GUARD_CONSTANT[params.parameter_set],
        loop_cap_theta1_floor=_LOOP_CAP_THETA1_FLOOR[params.parameter_set],
        motion_residual=params.parameter_set in _MOTION_RESIDUAL,
        start_identification_s=params.start_identification_s,
    )
