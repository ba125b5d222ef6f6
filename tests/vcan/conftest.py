"""The SocketCAN stage (docs/vcan-tests.md): every test here needs a real vcan0.

On a kernel without CAN the modules skip themselves (``vcan_harness.requires_vcan``) and
``tests/test_vcan_stage.py`` runs them inside the virtme-ng VM instead; on a host with vcan0
(or inside the VM) they run here. Every test is marked ``vcan`` (``make vcan-test``).
"""

from __future__ import annotations

import pytest

import vcan_harness as h


def pytest_report_header(config):
    where = "inside the vcan VM" if h.IN_VM else "native"
    state = "available" if h.UNAVAILABLE is None else f"unavailable: {h.UNAVAILABLE}"
    return f"vcan stage: {h.CHANNEL} {state}; {where}; wall-clock timeout scale {h.TIME_SCALE:g}"


@pytest.fixture
def workdir(tmp_path):
    """The test's folder: configs, candump log, process outputs, summaries, figures."""
    return tmp_path
