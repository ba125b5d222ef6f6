"""hydrarc: adaptive robust control of an electro-hydraulic servo axis over CAN.

Subpackages (each is a top-level folder of the repository):

- ``hydrarc.dbc`` (``dbc/``): the bus contract ``hydrarc.dbc``, frame codec, E2E checks, bus load.
- ``hydrarc.emulator`` (``emulator/``): plant model, sensors, valve driver, emulator process.
- ``hydrarc.daemon`` (``daemon/``): control laws, trajectories, estimators, supervisor, hydrarcd.
- ``hydrarc.sim`` (``sim/``): offline closed loop (hydrarc-sim), the paper's reproduction.
- ``hydrarc.tools`` (``tools/``): hydrarc-plot and log utilities.
"""

__version__ = "0.1.0"
