"""The value tables of the daemon's own frames and of the normalised samples, as Python enumerations.

OPERATOR_CMD and TELEM_STATUS are the daemon's frames, the same in every device profile's DBC;
:class:`ValveState` is the valve's state as the supervisor knows it (a profile's frame edge maps
its device's states to it); :class:`ValveFaultBit` the valve's fault causes. A device profile's
own tables (heartbeat states, CiA 408 states, ...) are in its folder (``profiles/<name>/enums.py``).
:func:`hydrarc.dbc.contract.load_contract` refuses a DBC whose value tables differ from the
enumerations it is given (:data:`CORE_ENUM_SIGNALS` and the profile's).
"""

from __future__ import annotations

from enum import IntEnum, IntFlag

__all__ = ["ValveState", "DaemonState", "OperatorCommand", "TrajectoryId", "ControllerId", "FaultCode",
           "ValveFaultBit", "CORE_ENUM_SIGNALS"]


class ValveState(IntEnum):
    """The valve's state as the supervisor knows it, whatever the device reports (VALVE_STATUS_State of
    the native profile; a CANopen valve's CiA 408 state is mapped to it: docs/interfaces.md)."""

    INIT = 0
    DISABLED = 1
    ENABLED = 2
    FAILSAFE = 3
    FAULT = 4


class DaemonState(IntEnum):
    """TELEM_STATUS_State: the supervisor state of hydrarcd."""

    INIT = 0
    WAIT_SENSORS = 1
    READY = 2
    TRACKING = 3
    SAFE = 4
    JOG = 5            #: the operator's supervised recovery move back inside the soft limits


class OperatorCommand(IntEnum):
    """OPERATOR_CMD_Command."""

    NONE = 0
    ENABLE = 1
    DISABLE = 2
    RESET = 3
    TRAJECTORY = 4
    TARGET = 5
    JOG = 6          #: from SAFE, only a position limit active: a slow move to OPERATOR_CMD_Target


class TrajectoryId(IntEnum):
    """OPERATOR_CMD_Trajectory and TELEM_STATUS_Trajectory."""

    HOLD = 0
    SINE = 1
    FAST_SINE = 2
    POINT_TO_POINT = 3


class ControllerId(IntEnum):
    """TELEM_STATUS_Controller."""

    ARCD = 0
    ARCS = 1
    DRC = 2
    BASELINE = 3
    IARC = 4


class FaultCode(IntEnum):
    """TELEM_STATUS_FaultCode: the first fault the supervisor latched."""

    NONE = 0
    ENCODER_TIMEOUT = 1        #: no valid ENCODER frame within the sensor timeout
    PRESSURE_TIMEOUT = 2       #: no valid PRESSURE frame within the sensor timeout
    VALVE_STATUS_TIMEOUT = 3   #: no valid VALVE_STATUS frame within its timeout
    E2E_BUDGET = 4             #: more E2E rejections in the sliding window than the budget
    VALVE_FAULT = 5            #: the valve driver reports FAULT
    VALVE_FAILSAFE = 6         #: the valve driver fell to FAILSAFE on its own
    POSITION_LIMIT = 7         #: position outside the soft limits
    PRESSURE_LIMIT = 8         #: a pressure outside its limits
    NONFINITE_OUTPUT = 9       #: the controller produced NaN or infinity
    WATCHDOG = 10              #: the control loop missed its watchdog
    OPERATOR_DISABLE = 11      #: the operator commanded DISABLE
    SENSOR_FAULT = 12          #: a sensor node set its Fault flag
    SHUTDOWN = 13              #: the daemon is stopping (end of --duration, SIGTERM)
    INTERNAL_ERROR = 14        #: an unexpected error in the daemon
    # a device profile's own supervision of its devices (the CANopen profile's, docs/canopen.md),
    # reported by its frame edge
    DEVICE_HEARTBEAT_LOSS = 15  #: a CANopen device's heartbeat stopped
    DEVICE_BOOTUP = 16          #: a CANopen device sent a boot-up message (restarted, configuration lost)
    DEVICE_NMT_STATE = 17       #: a CANopen device's heartbeat reports a state other than OPERATIONAL
    DEVICE_EMCY = 18            #: a CANopen device sent an emergency message
    DEVICE_STATUS_FAULT = 19    #: the CiA 408 valve's status word reports a fault state
    ENCODER_FROZEN = 20         #: the encoder position stood still while the valve was driven (a stuck sensor)
    CHATTERING = 21             #: the command chattered at full scale (sensors.chattering.safe)
    PRESSURE_FROZEN = 22        #: P1 and P2 stood still while the spool swung (a stuck transducer)
    JOG_TIMEOUT = 23            #: a jog did not reach its target in the time its distance allows
    OVERLOAD = 24               #: |P1 - P2| >= PS for N samples: a load beyond the stall force


class ValveFaultBit(IntFlag):
    """The valve's fault causes: the bits of the native VALVE_STATUS_FaultBits (its DBC comment); the
    scenario injects them, the native driver reports them, the CANopen valve faults on any."""

    COMMAND_TIMEOUT = 1 << 0
    COMMAND_CRC = 1 << 1
    COMMAND_COUNTER = 1 << 2
    FAILSAFE_REQUESTED = 1 << 3
    OVER_CURRENT = 1 << 4
    SPOOL_DEVIATION = 1 << 5
    COMMAND_DLC = 1 << 6
    DRIVER_INTERNAL = 1 << 7


#: The daemon's own signals whose DBC value table must equal an enumeration (every profile's DBC).
CORE_ENUM_SIGNALS: dict[str, type[IntEnum]] = {
    "OPERATOR_CMD_Command": OperatorCommand,
    "OPERATOR_CMD_Trajectory": TrajectoryId,
    "TELEM_STATUS_State": DaemonState,
    "TELEM_STATUS_Controller": ControllerId,
    "TELEM_STATUS_Trajectory": TrajectoryId,
    "TELEM_STATUS_FaultCode": FaultCode,
}
