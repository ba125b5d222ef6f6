"""The integration scheme shared by both plant variants.

Classical RK4 with the input (valve current, external force) held over ``dt_s`` (zero-order
hold, as the valve driver applies one command per period). The sub-step is
``h = min(max_substep_s, stiffness_step_factor / lambda_local)``, re-evaluated from the state
at the start of each sub-step and rounded so that the sub-steps tile the remaining interval
evenly. ``lambda_local`` bounds the fastest local rate (hydraulic resonance, orifice/leakage
pressure relaxation, friction, end-stop contact, spool). In normal motion ``max_substep_s``
(0.25 ms, 4 sub-steps per 1 ms) governs; a chamber pressure relaxing through a wide-open land
into a nearly empty chamber (a stalled piston at an end stop with the valve open) takes more,
shorter steps. The scheme is a deterministic function of the state and inputs: lock-step runs
are reproducible bit for bit.
"""

from __future__ import annotations

import math
from typing import Callable

from .params import PlantOutputs, PlantParams

__all__ = ["PlantBase", "MAX_SUBSTEPS_PER_STEP"]

#: Safety cap on sub-steps per call (never reached with physical parameters: 1 ms at the
#: default stiffest state needs about 130).
MAX_SUBSTEPS_PER_STEP = 100_000

State = tuple[float, ...]
Derivative = Callable[[State, float, float], State]


class PlantBase:
    """Common interface: ``initial_state``, ``step``, ``outputs``; subclasses supply the model.

    Subclasses set ``self._deriv(state, current_a, force_n) -> state rates``,
    ``self._rate_bound(state) -> lambda [1/s]`` and ``self._limit(state) -> state`` (floors,
    spool stroke) in ``__init__``, as closures over the parameters (fast local look-ups).
    """

    params: PlantParams
    _deriv: Derivative
    _rate_bound: Callable[[State], float]
    _limit: Callable[[State], State]

    def __init__(self, params: PlantParams | None = None) -> None:
        self.params = params if params is not None else PlantParams()

    def replace_params(self, **changes: float) -> "PlantBase":
        """A new plant of the same kind with some parameters changed (e.g. ``mass_kg=150``).

        The state tuple of the old plant is valid for the new one.
        """
        import dataclasses

        return type(self)(dataclasses.replace(self.params, **changes))

    def step(self, state: State, current_a: float, force_n: float, dt_s: float) -> State:
        """Advance ``state`` by ``dt_s`` [s] with valve current ``current_a`` [A] (saturated at
        ``current_max_a``) and external force ``force_n`` [N, +x] held constant."""
        p = self.params
        i_max = p.current_max_a
        current_a = i_max if current_a > i_max else -i_max if current_a < -i_max else current_a
        deriv, rate_bound, limit = self._deriv, self._rate_bound, self._limit
        h_max, factor = p.max_substep_s, p.stiffness_step_factor
        left_s = dt_s
        for _ in range(MAX_SUBSTEPS_PER_STEP):
            if left_s <= 0.0:
                break
            h_lim = factor / rate_bound(state)
            if h_lim > h_max:
                h_lim = h_max
            n = math.ceil(left_s / h_lim * (1.0 - 1e-12))
            h = left_s / n if n > 1 else left_s
            left_s = left_s - h if n > 1 else 0.0
            # classical RK4 (explicit tuples: faster than numpy for 4-5 scalars)
            k1 = deriv(state, current_a, force_n)
            hh = 0.5 * h
            k2 = deriv(tuple([s + hh * k for s, k in zip(state, k1)]), current_a, force_n)
            k3 = deriv(tuple([s + hh * k for s, k in zip(state, k2)]), current_a, force_n)
            k4 = deriv(tuple([s + h * k for s, k in zip(state, k3)]), current_a, force_n)
            h6 = h / 6.0
            state = limit(tuple([s + h6 * (a + 2.0 * (b + c) + d)
                                 for s, a, b, c, d in zip(state, k1, k2, k3, k4)]))
        return state

    def rates(self, state: State, current_a: float, force_n: float) -> State:
        """Time derivative of ``state`` (the model's right-hand side; ``current_a`` unsaturated)."""
        return self._deriv(tuple(state), current_a, force_n)

    def substeps_for(self, state: State, dt_s: float) -> int:
        """How many sub-steps the next ``step`` would start with (diagnostics, benchmark)."""
        h_lim = min(self.params.max_substep_s, self.params.stiffness_step_factor / self._rate_bound(state))
        return max(1, math.ceil(dt_s / h_lim * (1.0 - 1e-12)))

    def outputs(self, state: State) -> PlantOutputs:  # pragma: no cover - abstract
        raise NotImplementedError

    def initial_state(self, position_m: float = 0.0) -> State:  # pragma: no cover - abstract
        raise NotImplementedError

    def _check_position(self, position_m: float) -> None:
        p = self.params
        if not p.position_min_m <= position_m <= p.position_max_m:
            raise ValueError(f"position_m {position_m!r} outside the stroke "
                             f"[{p.position_min_m}, {p.position_max_m}] m")
