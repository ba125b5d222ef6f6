"""The native profile's frame edge: ``hydrarc.dbc``'s E2E-protected frames <-> the core (pure).

* SYNC carries the alive counter ``0 .. 14``; the valve driver's VALVE_STATUS answers every
  :func:`status_every_n_sync`-th (SYNC counter 0, 5, 10), ENCODER and PRESSURE every SYNC;
* a sensor node's alive counter *is* the counter of the SYNC it latched the sample at
  (docs/dbc.md), so the answer to an earlier SYNC that arrives in this cycle's window (delayed
  past this SYNC) is stale, not this cycle's sample; and the first answer after the node left
  SYNCs unanswered (stalled) carries the counter of a SYNC sent since: a resync of its
  checker (:class:`~hydrarc.dbc.checker.FrameChecker`), not a COUNTER_JUMP (the silence is the
  sensor timeout's to judge, in cycles);
* every frame is checked by its :class:`~hydrarc.dbc.checker.FrameChecker` (DLC, CRC-8, alive
  counter, ranges): a rejection is an E2E error, never a sample;
* VALVE_CMD carries Enable, FailSafe and the current [A] with its own alive counter, which a
  withheld command gives back (the next one carries it: no gap at the valve driver);
* HB_HYDRARCD's NodeState follows the daemon's state; the devices' heartbeats are recorded.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from hydrarc.daemon.cycle.edge import FrameEdge, WarmUpDevices
from hydrarc.dbc.checker import FrameChecker
from hydrarc.dbc.e2e import next_counter
from hydrarc.dbc.enums import DaemonState, ValveState

from .enums import NodeState

if TYPE_CHECKING:
    from hydrarc.daemon.config import DaemonConfig
    from hydrarc.daemon.cycle import ControlCycle, SampleWindow
    from hydrarc.daemon.cycle.intake import FrameIntake
    from hydrarc.dbc.contract import Contract

__all__ = ["NativeEdge", "status_every_n_sync"]

_NODE_STATE = {
    DaemonState.INIT: NodeState.INIT, DaemonState.WAIT_SENSORS: NodeState.INIT,
    DaemonState.READY: NodeState.RUNNING, DaemonState.TRACKING: NodeState.RUNNING,
    DaemonState.SAFE: NodeState.FAULT, DaemonState.JOG: NodeState.RUNNING,
}
_HEARTBEATS = ("HB_ENCODER", "HB_PRESSURE_NODE", "HB_VALVE_DRIVER")


def status_every_n_sync(contract: Contract) -> int:
    """VALVE_STATUS answers every n-th SYNC: its cycle time over SYNC's, in the DBC (5 ms / 1 ms)."""
    status, sync = contract.message("VALVE_STATUS").cycle_time_s, contract.message("SYNC").cycle_time_s
    if not (status and sync):
        raise ValueError(f"{contract.path}: VALVE_STATUS and SYNC need a cycle time (GenMsgCycleTime)")
    return max(1, round(status / sync))


class NativeEdge(FrameEdge):
    """The native devices' frames (see the module docstring)."""

    heartbeat_signal = "HB_HYDRARCD_NodeState"
    heartbeat_stopping = int(NodeState.STOPPING)

    def __init__(self, cfg: DaemonConfig, contract: Contract) -> None:
        self.cfg = cfg
        self.contract = contract
        self._jump = cfg.sensors.max_counter_jump
        m = contract.message
        sync, cmd = m("SYNC"), m("VALVE_CMD")
        enc, pres, vs = m("ENCODER"), m("PRESSURE"), m("VALVE_STATUS")
        # A pressure limit at or above what the transducer frame can carry could never trip.
        p_full_scale = min(sig.maximum for sig in pres.signals
                           if sig.name in ("PRESSURE_P1", "PRESSURE_P2", "PRESSURE_PS"))
        if not cfg.supervisor.pressure_max_pa < p_full_scale:
            raise ValueError(f"supervisor.pressure_max_pa: must be < the PRESSURE frame's full scale "
                             f"{p_full_scale:g} Pa, got {cfg.supervisor.pressure_max_pa:g}")
        self.sync_codec, self.command_codec = sync, cmd
        self.sync_frame_id, self.sync_dlc = sync.frame_id, sync.dlc
        self.command_frame_id, self.command_dlc = cmd.frame_id, cmd.dlc
        self._status_every = status_every_n_sync(contract)
        self._sync_row = [0] * len(sync.signal_names)
        self._sync_counter = 0
        self._cmd_row = [0.0] * len(cmd.signal_names)
        self._cmd_counter = 0
        self._cmd_counter_mark = 0
        self._i_cmd = (cmd.index("VALVE_CMD_Enable"), cmd.index("VALVE_CMD_FailSafe"), cmd.index("VALVE_CMD_Current"))
        self._i_enc = (enc.index("ENCODER_Counter"), enc.index("ENCODER_Position"), enc.index("ENCODER_Velocity"),
                       enc.index("ENCODER_VelocityValid"), enc.index("ENCODER_Fault"))
        self._i_pres = (pres.index("PRESSURE_Counter"), pres.index("PRESSURE_P1"), pres.index("PRESSURE_P2"),
                        pres.index("PRESSURE_PS"), pres.index("PRESSURE_Fault"), pres.index("PRESSURE_OverRange"))
        self._i_vs = (vs.index("VALVE_STATUS_State"), vs.index("VALVE_STATUS_Spool"))
        self.encoder_checker = FrameChecker(enc, self._jump)
        self.pressure_checker = FrameChecker(pres, self._jump)
        self.status_checker = FrameChecker(vs, self._jump)
        self.node_states: dict[str, int] = {}  #: the devices' heartbeats: message name -> NodeState

    def bind_devices(self, intake: FrameIntake) -> None:
        for name in _HEARTBEATS:
            codec = self.contract.message(name)
            ck = FrameChecker(codec, self._jump)
            intake.bind(codec.frame_id, self._heartbeat_handler(ck, codec.index(f"{name}_NodeState")), ck)

    # -- frames in ------------------------------------------------------------------------------
    def on_encoder(self, data: bytes | bytearray, dlc: int, now_ns: int) -> None:
        v = self.in_window(self.encoder_checker, data, dlc, now_ns)
        if v is None:
            return
        i_counter, i_pos, i_vel, i_valid, i_fault = self._i_enc
        if v[i_counter] != self.window.sync_counter:
            self.window.stale()  # the answer to an earlier SYNC
            return
        self.window.encoder(v[i_pos], v[i_vel], v[i_valid] == 1, v[i_fault])

    def on_pressure(self, data: bytes | bytearray, dlc: int, now_ns: int) -> None:
        v = self.in_window(self.pressure_checker, data, dlc, now_ns)
        if v is None:
            return
        i_counter, i_p1, i_p2, i_ps, i_fault, i_over = self._i_pres
        if v[i_counter] != self.window.sync_counter:
            self.window.stale()
            return
        self.window.pressure(v[i_p1], v[i_p2], v[i_ps], v[i_fault], v[i_over])

    def on_valve_status(self, data: bytes | bytearray, dlc: int, now_ns: int) -> None:
        ck = self.status_checker
        lost_before = ck.lost
        if not self.intake.accept(ck, data, dlc, now_ns):
            self.window.status_rejected()
            return
        v = ck.values
        self.window.valve_status(v[self._i_vs[0]], v[self._i_vs[1]], ck.lost != lost_before)

    def _heartbeat_handler(self, ck: FrameChecker, i_state: int):
        name = ck.codec.name
        accept = self.intake.accept

        def on_heartbeat(data: bytes | bytearray, dlc: int, now_ns: int) -> None:
            if accept(ck, data, dlc, now_ns):
                self.node_states[name] = ck.values[i_state]  # existing key after the first: no growth

        return on_heartbeat

    # -- frames out -----------------------------------------------------------------------------
    def sync_payload(self, window: SampleWindow) -> bytes:
        counter = self._sync_counter
        window.expect(counter, counter % self._status_every == 0)  # the valve driver answers SYNC 0, 5 and 10
        # the sensors' alive counter is the SYNC's: their first answer after a silence of their
        # own (a stalled node) carries the counter of a SYNC sent since -- a resync, not an E2E error
        self.encoder_checker.sync_counter = self.pressure_checker.sync_counter = counter
        self._sync_counter = next_counter(counter)
        return self.sync_codec.encode(self._sync_row, counter)

    def encode_command(self, enable: int, failsafe: int, current_a: float) -> bytes:
        row = self._cmd_row
        i_en, i_fs, i_cur = self._i_cmd
        row[i_en] = enable
        row[i_fs] = failsafe
        row[i_cur] = current_a
        counter = self._cmd_counter
        self._cmd_counter = next_counter(counter)
        return self.command_codec.encode(row, counter)

    def command_mark(self) -> None:
        self._cmd_counter_mark = self._cmd_counter

    def command_rewind(self) -> None:
        self._cmd_counter = self._cmd_counter_mark

    @property
    def command_counter(self) -> int:
        """The alive counter the next VALVE_CMD carries."""
        return self._cmd_counter

    def heartbeat_state(self, state: DaemonState) -> int:
        return _NODE_STATE[state]

    # -- the warm-up ----------------------------------------------------------------------------
    def replica(self, cfg: DaemonConfig) -> NativeEdge:
        return NativeEdge(cfg, self.contract)

    def warm_up_devices(self, ghost: ControlCycle) -> WarmUpDevices:
        cfg = self.cfg
        codecs = [self.contract.message(n) for n in ("ENCODER", "PRESSURE", "VALVE_STATUS")]
        counters = [0, 0, 0]
        enc, pres, vs = codecs
        mid_pa = 0.5 * cfg.supervisor.supply_min_pa + 0.5 * cfg.supervisor.pressure_max_pa
        valve_state = [int(ValveState.DISABLED)]
        window = ghost.window

        def feed() -> list[tuple[int, bytes, int]]:
            frames = [(enc, {"ENCODER_Position": 0.0, "ENCODER_Velocity": 0.0, "ENCODER_VelocityValid": 1}),
                      (pres, {"PRESSURE_P1": mid_pa, "PRESSURE_P2": mid_pa, "PRESSURE_PS": mid_pa})]
            if window.status_expected:
                frames.append((vs, {"VALVE_STATUS_State": valve_state[0], "VALVE_STATUS_Spool": ghost.spool_m}))
            out = []
            for codec, values in frames:
                i = codecs.index(codec)
                out.append((codec.frame_id, codec.encode_mapping(values, counters[i]), codec.dlc))
                counters[i] = next_counter(counters[i])
            return out

        def after_compute() -> None:
            sup = ghost.supervisor
            # the valve driver: FAILSAFE on FailSafe, ENABLED on Enable (after the low commands)
            if sup.command_failsafe:
                valve_state[0] = int(ValveState.FAILSAFE)
            elif sup.valve_enable:
                valve_state[0] = int(ValveState.ENABLED)
            else:
                valve_state[0] = int(ValveState.DISABLED)

        return feed, after_compute
