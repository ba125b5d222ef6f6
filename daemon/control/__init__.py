"""Controllers with one interface: ARC(d), ARC(s), DRC (one law), the rig-engineer baseline and
``iarc`` (the ARC law with theta from the physical-parameter estimator, :mod:`.iarc`).

::

    ctrl = make_controller("arcd" | "arcs" | "drc" | "baseline" | "iarc", params)   # params: ControllerParams
    ctrl.reset(theta_hat0=None)
    i_a  = ctrl.step(position_m, velocity_mps, load_pressure_pa, spool_m, ref, period_s)
    ctrl.note_applied_current(current_a)   # what was really sent, if not i_a (delay predictor)
    ctrl.theta_hat, ctrl.theta_raw, ctrl.telemetry
    ctrl.lemma1_initial_derivs(position_m, velocity_mps, load_pressure_pa, spool_m)

``ref = (x1d, x1d', x1d'', x1d''', x1d'''')`` [m, m/s, m/s^2, m/s^3, m/s^4]. ``step`` returns the
current [A] saturated to ``params.current_limit_a``; non-finite inputs give ``nan`` and leave the
estimates untouched.
"""

from __future__ import annotations

from typing import Literal

from .arc import ArcController, ArcTelemetry, LawTerms, smooth_projection
from .baseline import BaselineController, BaselineTelemetry
from .params import (ArcDesign, BaselineParams, ControllerParams, LawPlantConstants, law_set_conflict,
                     resolve_design)

__all__ = [
    "make_controller",
    "CONTROLLER_NAMES",
    "COMPARISON_NAMES",
    "Controller",
    "ArcController",
    "BaselineController",
    "ArcTelemetry",
    "BaselineTelemetry",
    "LawTerms",
    "ControllerParams",
    "BaselineParams",
    "LawPlantConstants",
    "ArcDesign",
    "resolve_design",
    "law_set_conflict",
    "smooth_projection",
]

ControllerName = Literal["arcd", "arcs", "drc", "baseline", "iarc"]
CONTROLLER_NAMES: tuple[str, ...] = ("arcd", "arcs", "drc", "baseline", "iarc")
#: the paper's comparison and the baseline (``hydrarc-sim --controller all``, a sweep's default)
COMPARISON_NAMES: tuple[str, ...] = ("arcd", "arcs", "drc", "baseline")
Controller = ArcController | BaselineController

_ADAPTATION = {"arcd": "discontinuous", "arcs": "smooth", "drc": "off"}


def make_controller(name: str, params: ControllerParams | None = None) -> Controller:
    """Build a controller by name from the ``controller:`` configuration (defaults if None)."""
    params = params if params is not None else ControllerParams()
    if name == "baseline":
        return BaselineController(params.baseline, params.plant, params.current_limit_a)
    if name == "iarc":  # its estimator is fed by its user: the daemon's cycle, the simulation's observe()
        from .iarc import make_iarc

        conflict = law_set_conflict(name, params)
        if conflict is not None:
            raise ValueError(f"controller iarc and {conflict[0]} do not combine ({conflict[1]})")

        return make_iarc(params)  # type: ignore[return-value]
    try:
        mode = _ADAPTATION[name]
    except KeyError:
        raise ValueError(f"unknown controller {name!r} (known: {', '.join(CONTROLLER_NAMES)})") from None
    return ArcController(resolve_design(params), mode, name)  # type: ignore[arg-type]
