"""The hydrarc bus contract: ``hydrarc.dbc``, its precompiled codecs, E2E protection, bus load.

See ``docs/dbc.md``. Start-up code::

    from hydrarc.dbc import load_contract, FrameChecker
    contract = load_contract()
    checker = FrameChecker(contract.message("ENCODER"), max_counter_jump=2)
"""

from hydrarc.dbc.busload import bus_load, worst_case_frame_bits
from hydrarc.dbc.contract import (
    DEFAULT_DBC_PATH, ENUM_SIGNALS, Contract, ContractError, ControllerId, DaemonState, FaultCode,
    MessageCodec, NodeState, OperatorCommand, SignalSpec, TrajectoryId, ValveFaultBit, ValveState,
    load_contract,
)
from hydrarc.dbc.e2e import ACCEPTED, FrameChecker, Reject, crc8_j1850, frame_crc, next_counter

__all__ = [
    "DEFAULT_DBC_PATH", "ENUM_SIGNALS", "Contract", "ContractError", "ControllerId", "DaemonState",
    "FaultCode", "MessageCodec", "NodeState", "OperatorCommand", "SignalSpec", "TrajectoryId",
    "ValveFaultBit", "ValveState", "load_contract",
    "ACCEPTED", "FrameChecker", "Reject", "crc8_j1850", "frame_crc", "next_counter",
    "bus_load", "worst_case_frame_bits",
]
