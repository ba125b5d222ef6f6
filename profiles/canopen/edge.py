"""The CANopen profile's frame edge: the devices' PDOs, SYNC and heartbeats <-> the core (pure).

``canopen-rig.dbc``, docs/canopen.md:

* SYNC (0x080) with the CiA 301 SYNC counter ``1 .. devices.sync_counter_overflow``; the valve's
  TPDO1 is expected on every ``devices.valve_status_every_n_sync``-th counter value;
* ENCODER_TPDO1 and PRESSURE_TPDO1 received in the window after SYNC k are the samples latched at
  SYNC k (a PDO has no counter: its freshness is when it arrives); checked for DLC and ranges, a
  rejection counts as an E2E error, and so does a second TPDO of one sensor in one window (one of
  the two answers another SYNC: the window discards both); a TPDO received before this window's
  SYNC went out is *stale*, never this SYNC's sample (the realtime shell times a frame by the
  bus's receive timestamp, :class:`~hydrarc.daemon.loop.DaemonLoop`). What keeps a TPDO delayed
  past the next SYNC out of that SYNC's window is the devices' synchronous window length 0x1007
  (``devices.canopen.sync_window_us``, < the SYNC period less the bus latency): a device sends no
  synchronous PDO later than that after its SYNC (CiA 301), it discards it; a pressure reading
  at an end of the transducer's measuring range (``pressure_range_min_pa`` / ``_max_pa``) is
  counted over-range, as the native PRESSURE_OverRange bit (CiA 404 clamps there);
* VALVE_TPDO1: the CiA 408 state bits of the status word, mapped to the supervisor's
  :class:`ValveState` (ACTIVE -> ENABLED, DISABLED/HOLD -> DISABLED, NOT_READY/INIT -> INIT, the
  fault states -> FAULT), and the actual spool (16384 = 100 % of the rated stroke) in metres for
  the spool estimator, as VALVE_STATUS is used natively;
* VALVE_RPDO1 is the valve command: the control word of
  :class:`~hydrarc.profiles.canopen.master.ControlWordSequencer` (ACTIVE while the supervisor
  drives, DISABLED on its fail-safe request, HOLD otherwise) and the spool setpoint of the sent
  current through the valve model, ``xv = Kv u``, over the rated stroke (:class:`SpoolScaling`);
* HB_HYDRARCD (0x701) is the daemon's CANopen heartbeat: NMT state OPERATIONAL while the loop
  runs, STOPPED in the last one on shutdown.

Run-time supervision: the devices' heartbeats and EMCY frames, and the valve's status-word state,
go to a :class:`~hydrarc.profiles.canopen.monitor.CanopenMonitor` (started at the first cycle,
i.e. after the start-up's NMT start), on the control grid's time; the first new event of a cycle
trips the supervisor with its :data:`DEVICE_FAULT_CODES` code before that cycle's update, so the
command of the same cycle is the fail-safe (control word DISABLED, setpoint 0). The first event
is in the summary.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from hydrarc.daemon.cycle.edge import FrameEdge, WarmUpDevices
from hydrarc.dbc.checker import FrameChecker
from hydrarc.dbc.enums import DaemonState, FaultCode, OperatorCommand, ValveState
from hydrarc.dbc.pdo import next_sync_counter

from .config import DEVICES, CanopenDevicesConfig
from .enums import CIA408_FAULT_STATES, Cia408State, NmtState
from .master import ControlWordSequencer
from .monitor import CanopenMonitor, DeviceFault
from .spool import SpoolScaling

if TYPE_CHECKING:
    from hydrarc.daemon.config import DaemonConfig
    from hydrarc.daemon.cycle import ControlCycle, SampleWindow
    from hydrarc.daemon.cycle.intake import FrameIntake
    from hydrarc.daemon.telemetry import TelemetryFrames
    from hydrarc.dbc.contract import Contract

__all__ = ["CanopenEdge", "valve_state_of", "DEVICE_FAULT_CODES"]

#: the supervisor's fault code for each kind of device fault the monitor reports
DEVICE_FAULT_CODES: dict[DeviceFault, FaultCode] = {
    DeviceFault.HEARTBEAT_LOSS: FaultCode.DEVICE_HEARTBEAT_LOSS,
    DeviceFault.BOOTUP: FaultCode.DEVICE_BOOTUP,
    DeviceFault.NMT_STATE: FaultCode.DEVICE_NMT_STATE,
    DeviceFault.EMCY: FaultCode.DEVICE_EMCY,
    DeviceFault.STATUS_FAULT: FaultCode.DEVICE_STATUS_FAULT,
}


def valve_state_of(cia408_state: int) -> int:
    """The supervisor's :class:`ValveState` for the CiA 408 state bits of a status word."""
    if cia408_state == Cia408State.ACTIVE:
        return int(ValveState.ENABLED)
    if cia408_state in (Cia408State.DISABLED, Cia408State.HOLD):
        return int(ValveState.DISABLED)
    if cia408_state in CIA408_FAULT_STATES:
        return int(ValveState.FAULT)
    return int(ValveState.INIT)


class CanopenEdge(FrameEdge):
    """The CANopen devices' frames (see the module docstring).

    Parameters
    ----------
    cfg : DaemonConfig
    contract : Contract
        :func:`hydrarc.profiles.canopen.load_contract`.
    devices : CanopenDevicesConfig or None
        Node IDs, SYNC counter overflow, valve TPDO1 transmission type, rated spool stroke
        (None: ``cfg.devices.canopen``).
    """

    heartbeat_signal = "HB_HYDRARCD_State"
    heartbeat_stopping = int(NmtState.STOPPED)

    def __init__(self, cfg: DaemonConfig, contract: Contract, devices: CanopenDevicesConfig | None = None) -> None:
        self.cfg = cfg
        self.contract = contract
        self.devices = dev = devices if devices is not None else cfg.devices.canopen
        self.scaling = SpoolScaling(rated_stroke_m=dev.valve_rated_stroke_m,
                                    valve_gain_m_per_a=cfg.controller.params.plant.valve_gain_m_per_a)
        self.sequencer = ControlWordSequencer()
        self.valve_cia408_state = int(Cia408State.NOT_READY)  #: state bits of the last valve TPDO1
        self.monitor = CanopenMonitor(contract, dev)
        self._monitor_started = False
        m = contract.message
        sync, cmd = m("SYNC"), m("VALVE_RPDO1")
        enc, pres, vs = m("ENCODER_TPDO1"), m("PRESSURE_TPDO1"), m("VALVE_TPDO1")
        p_full_scale = min(sig.maximum for sig in pres.signals)
        if not cfg.supervisor.pressure_max_pa < p_full_scale:
            raise ValueError(f"supervisor.pressure_max_pa: must be < the PRESSURE_TPDO1 full scale "
                             f"{p_full_scale:g} Pa, got {cfg.supervisor.pressure_max_pa:g}")
        period_us = cfg.loop.period_s * 1e6
        if not dev.sync_window_us < period_us:
            raise ValueError(f"devices.canopen.sync_window_us: must be below the SYNC period "
                             f"({period_us:g} us, loop.period_s), got {dev.sync_window_us}")
        self.sync_codec, self.command_codec = sync, cmd
        self.sync_frame_id, self.sync_dlc = sync.frame_id, sync.dlc
        self.command_frame_id, self.command_dlc = cmd.frame_id, cmd.dlc
        self._sync_row = [0] * len(sync.signal_names)
        self._i_sync_counter = sync.index("SYNC_SyncCounter")
        self._sync_overflow = dev.sync_counter_overflow
        self._sync_counter = 1
        self._status_every = dev.valve_status_every_n_sync
        self._cmd_row = [0.0] * len(cmd.signal_names)
        self._i_rp_bits = tuple(cmd.index(f"VALVE_RPDO1_{n}") for n in ("Disabled", "Hold", "Active", "ResetFault"))
        self._i_rp_setpoint = cmd.index("VALVE_RPDO1_SpoolSetpoint")
        self._setpoint_max_pct = 100.0  # the rated stroke: the valve limits there
        self._i_enc = (enc.index("ENCODER_TPDO1_Position"), enc.index("ENCODER_TPDO1_Speed"))
        self._i_pres = (pres.index("PRESSURE_TPDO1_P1"), pres.index("PRESSURE_TPDO1_P2"),
                        pres.index("PRESSURE_TPDO1_PS"))
        self._p_range = (dev.pressure_range_min_pa, dev.pressure_range_max_pa)
        self._i_vs = (vs.index("VALVE_TPDO1_State"), vs.index("VALVE_TPDO1_SpoolActual"))
        self.encoder_checker, self.pressure_checker = FrameChecker(enc), FrameChecker(pres)
        self.status_checker = FrameChecker(vs)

    def bind_devices(self, intake: FrameIntake) -> None:
        # device heartbeats and EMCYs: to the monitor (its checkers are listed with the others,
        # for the shell's receive filter and the summary's rejections)
        for device in DEVICES:
            for kind in ("HB", "EMCY"):
                fid = self.contract.message(f"{kind}_{device.upper()}").frame_id
                intake.bind(fid, self._monitored(fid), self.monitor.checker(fid))

    def check_telemetry(self, telemetry: TelemetryFrames, period_s: float) -> None:
        """The valve's heartbeat consumer (0x1016:01, written at start-up) is what protects the
        axis when the daemon dies; it starts watching with the first heartbeat (CiA 301). A
        daemon that sends none leaves the valve unwatched (killed: the last setpoint stays in
        effect), one slower than the consumer time trips the valve while running."""
        every = telemetry.heartbeat.every_cycles
        consumer_ms = self.devices.valve_heartbeat_consumer_ms
        period_ms = every * period_s * 1e3
        if every == 0 or not period_ms < consumer_ms:
            got = "0 (no heartbeat)" if every == 0 else f"{period_ms:g} ms"
            raise ValueError(f"telemetry.heartbeat_period_s: the valve watches the daemon's heartbeat "
                             f"(devices.canopen.valve_heartbeat_consumer_ms: {consumer_ms} ms), it must come "
                             f"more often than that, got {got}")

    # -- frames in ------------------------------------------------------------------------------
    def _monitored(self, frame_id: int):
        on_frame = self.monitor.on_frame

        def handler(data: bytes | bytearray, dlc: int, now_ns: int) -> None:  # noqa: ARG001 -- control time
            on_frame(frame_id, data, dlc, self.window.control_ns)

        return handler

    def on_encoder(self, data: bytes | bytearray, dlc: int, now_ns: int) -> None:
        v = self.in_window(self.encoder_checker, data, dlc, now_ns)
        if v is None:
            return
        if self._stale(now_ns):
            return
        # a second TPDO in one window: one of the two answers another SYNC (a PDO has no counter
        # to tell which): the window discards both and counts an E2E error
        # CiA 406 reports no validity of the speed: it is the device's; a sensor fault comes as EMCY
        self.window.encoder(v[self._i_enc[0]], v[self._i_enc[1]], True, 0)

    def on_pressure(self, data: bytes | bytearray, dlc: int, now_ns: int) -> None:
        v = self.in_window(self.pressure_checker, data, dlc, now_ns)
        if v is None:
            return
        if self._stale(now_ns):
            return
        i_p1, i_p2, i_ps = self._i_pres
        p1, p2, ps = v[i_p1], v[i_p2], v[i_ps]
        lo, hi = self._p_range
        # over-range (a status, CiA 404): the transducer clamps at its range's end, and the TPDO
        # carries no status bit -- a reading at the end is counted (one within half a kPa of it,
        # the TPDO's step, is counted too: the frame cannot tell them apart)
        over = p1 <= lo or p1 >= hi or p2 <= lo or p2 >= hi or ps <= lo or ps >= hi
        self.window.pressure(p1, p2, ps, 0, 1 if over else 0)

    def _stale(self, now_ns: int) -> bool:
        """A sensor TPDO received before this window's SYNC went out: not this SYNC's sample
        (counted as stale)."""
        if now_ns < self.window.sync_ns:
            self.window.stale()
            return True
        return False

    def on_valve_status(self, data: bytes | bytearray, dlc: int, now_ns: int) -> None:
        ck = self.status_checker
        if not self.intake.accept(ck, data, dlc, now_ns):
            self.window.status_rejected()
            return
        v = ck.values
        state = v[self._i_vs[0]]
        self.valve_cia408_state = state
        self.monitor.on_valve_state(state, self.window.control_ns)
        # synchronous only (transmission type n): every accepted one is the answer to a SYNC
        self.window.valve_status(valve_state_of(state), self.scaling.spool_m_from_percent(v[self._i_vs[1]]), False)

    def on_operator_command(self, previous: int, command: int) -> None:
        """An operator RESET while the valve is in a CiA 408 fault state also makes the control
        word's fault-reset edge (R, bit 3). The supervisor judges that RESET on its own: it
        refuses it while the valve still reports the fault, so the operator's next RESET, once
        the valve reports DISABLED, clears SAFE."""
        if command == OperatorCommand.RESET and previous != OperatorCommand.RESET \
                and self.valve_cia408_state in CIA408_FAULT_STATES:
            self.sequencer.request_reset()

    # -- the cycle ------------------------------------------------------------------------------
    def sync_payload(self, window: SampleWindow) -> bytes:
        counter = self._sync_counter
        window.expect(counter, counter % self._status_every == 0)
        self._sync_counter = next_sync_counter(counter, self._sync_overflow)
        row = self._sync_row
        row[self._i_sync_counter] = counter
        return self.sync_codec.encode(row)

    def encode_command(self, enable: int, failsafe: int, current_a: float) -> bytes:
        if enable:
            target = Cia408State.ACTIVE
        elif failsafe:
            target = Cia408State.DISABLED
        else:
            target = Cia408State.HOLD
        word = self.sequencer.control_word(target, self.valve_cia408_state)
        row = self._cmd_row
        d, h, m, r = self._i_rp_bits
        row[d] = word & 1
        row[h] = word >> 1 & 1
        row[m] = word >> 2 & 1
        row[r] = word >> 3 & 1
        pct = self.scaling.percent_from_current_a(current_a)
        lim = self._setpoint_max_pct
        row[self._i_rp_setpoint] = lim if pct > lim else (-lim if pct < -lim else pct)
        return self.command_codec.encode(row)

    def heartbeat_state(self, state: DaemonState) -> int:  # noqa: ARG002 -- the NMT state, whatever the daemon's
        return int(NmtState.OPERATIONAL)

    def supervise(self, control_ns: int) -> FaultCode | None:
        mon = self.monitor
        if not self._monitor_started:
            self._monitor_started = True
            mon.start(control_ns)
        mon.check(control_ns)
        event = mon.take_new()  # the first of this cycle's events: a boot-up, not the heartbeat after it
        return DEVICE_FAULT_CODES[event.kind] if event is not None else None

    # -- the end --------------------------------------------------------------------------------
    def shutdown_frames(self, outbox: list[tuple[int, bytes]], window: SampleWindow) -> None:
        """A last SYNC right after the DISABLED RPDO: a synchronous RPDO takes effect only at the
        next SYNC (CiA 301), so without it the valve would keep its last ACTIVE setpoint until
        its heartbeat consumer trips."""
        outbox.append((self.sync_frame_id, self.sync_payload(window)))

    def summary(self) -> dict:
        mon = self.monitor
        return {"device_fault": mon.first.text() if mon.first is not None else None,
                "device_faults": {k.name: n for k, n in mon.counts.items() if n},
                "rejected_device_frames": mon.rejected}

    # -- the warm-up ----------------------------------------------------------------------------
    def replica(self, cfg: DaemonConfig) -> CanopenEdge:
        return CanopenEdge(cfg, self.contract, self.devices)

    def warm_up_devices(self, ghost: ControlCycle) -> WarmUpDevices:
        cfg = self.cfg
        m = self.contract.message
        enc, pres, vs = m("ENCODER_TPDO1"), m("PRESSURE_TPDO1"), m("VALVE_TPDO1")
        mid_pa = 0.5 * cfg.supervisor.supply_min_pa + 0.5 * cfg.supervisor.pressure_max_pa
        edge = ghost.edge
        assert isinstance(edge, CanopenEdge)
        valve = [int(Cia408State.DISABLED)]
        window = ghost.window

        def feed() -> list[tuple[int, bytes, int]]:
            out = [(enc.frame_id, enc.encode((0.0, 0.0)), enc.dlc),
                   (pres.frame_id, pres.encode((mid_pa, mid_pa, mid_pa)), pres.dlc)]
            if window.status_expected:
                row = [0.0] * len(vs.signal_names)
                row[vs.index("VALVE_TPDO1_State")] = valve[0]
                row[vs.index("VALVE_TPDO1_SpoolActual")] = edge.scaling.percent_from_spool_m(ghost.spool_m)
                out.append((vs.frame_id, vs.encode(row), vs.dlc))
            return out

        def after_compute() -> None:
            valve[0] = int(Cia408State.ACTIVE if ghost.supervisor.valve_enable else Cia408State.DISABLED)

        return feed, after_compute
