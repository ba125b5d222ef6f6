"""Pure physics of the electro-hydraulic servo axis (no I/O, no clock).

``TwoChamberPlant`` is the full model (two chambers, four orifice lands, end stops, friction,
spool dynamics); ``PaperReducedPlant`` is the paper's eqs. (1)-(4) with one load pressure.
Both share :mod:`.physics` and the RK4 scheme of :mod:`.base` and have the same interface::

    plant = TwoChamberPlant(PlantParams())
    s = plant.initial_state(position_m=0.0)
    s = plant.step(s, current_a, force_n, dt_s)
    o = plant.outputs(s)          # PlantOutputs(position_m, velocity_mps, p1_pa, ...)
"""

from .base import PlantBase
from .params import PAPER_COMPRESSIBILITY_N_PER_M5, PlantOutputs, PlantParams
from .reduced import PaperReducedPlant
from .two_chamber import TwoChamberPlant

__all__ = ["PlantParams", "PlantOutputs", "PlantBase", "TwoChamberPlant", "PaperReducedPlant",
           "PAPER_COMPRESSIBILITY_N_PER_M5", "make_plant"]


def make_plant(kind: str, params: PlantParams | None = None) -> PlantBase:
    """``"two-chamber"`` -> :class:`TwoChamberPlant`, ``"paper"`` -> :class:`PaperReducedPlant`."""
    if kind == "two-chamber":
        return TwoChamberPlant(params)
    if kind == "paper":
        return PaperReducedPlant(params)
    raise ValueError(f"unknown plant kind {kind!r} (expected 'two-chamber' or 'paper')")
