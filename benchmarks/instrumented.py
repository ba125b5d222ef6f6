"""Run the real ``hydrarcd`` / ``hydrarc-emulator`` CLI with the benchmark's per-cycle records.

::

    python benchmarks/instrumented.py hydrarcd OUT.npz -- --config ... --timing realtime ...
    python benchmarks/instrumented.py hydrarc-emulator OUT.json -- --config ... --timing realtime

``hydrarcd``: the unchanged :func:`hydrarc.daemon.cli.main`, with the loop's own per-cycle
timing records switched on (``DaemonLoop(record_timing=True)``, preallocated arrays) and its
``on_cycle`` observer recording the core's public snapshot after each cycle (outside the timed
interval), written to ``OUT.npz`` after the run: ``compute_ns`` (samples in -> VALVE_CMD sent),
``core_ns`` (the ``ControlCycle.compute`` call alone, so ``compute_ns - core_ns`` is the VALVE_CMD
send), ``cycle_ns`` (SYNC sent -> VALVE_CMD sent), ``jitter_ns`` (SYNC sent - deadline),
``cycle_index``, one entry per cycle, plus the loop's counters; and the trace: supervisor
``state`` and ``fault``, ``fresh`` (bit 0 ENCODER, bit 1 PRESSURE, bit 2 VALVE_STATUS of that
cycle), ``law`` (the law ran this cycle), ``current_a``, ``position_m``, ``error_m``, ``p1_pa``,
``p2_pa``, ``ps_pa``, ``sensor_flags`` (bit 0 ENCODER_Fault, bit 1 PRESSURE_Fault). The
percentiles alone need no patching: ``hydrarcd --timing-json PATH``.

``hydrarc-emulator``: the unchanged :func:`hydrarc.emulator.cli.main`; after the node stops, the
emulator's receive counters are written to ``OUT.json``: SYNC and VALVE_CMD accepted, lost (alive
counter gaps), rejected by reason, the valve driver's final state and fault bits, frames sent and
send errors. The frames the emulator lost are the other half of "frames lost".

Nothing in the control or emulation path is replaced: the loop's constructor gets the two
benchmark keywords, and the end of a run is observed.
"""

from __future__ import annotations

import json
import sys


#: cycles the records and the trace hold: ``HYDRARC_BENCH_CYCLES`` (the benchmark sizes it from
#: ``--duration``), preallocated and touched before the loop starts, so that nothing grows in the
#: run (a numpy concatenation of 11 columns every 65 536 cycles, under mlockall, was one of the
#: daemon's own stalls)
DEFAULT_CYCLES = 200_000


def _capacity() -> int:
    import os

    try:
        return max(1000, int(os.environ.get("HYDRARC_BENCH_CYCLES", DEFAULT_CYCLES)))
    except ValueError:
        return DEFAULT_CYCLES


class _Trace:
    """Per-cycle values of the core's public snapshot, preallocated for the whole run (cycles
    beyond the capacity are counted in ``dropped``, never recorded by growing)."""

    _FIELDS = (("state", "i1"), ("fault", "i1"), ("fresh", "i1"), ("law", "i1"), ("sensor_flags", "i1"),
               ("current_a", "f8"), ("position_m", "f8"), ("error_m", "f8"), ("p1_pa", "f8"), ("p2_pa", "f8"),
               ("ps_pa", "f8"))

    def __init__(self, capacity: int) -> None:
        import numpy as np

        self.n = 0
        self.dropped = 0
        self.capacity = capacity
        self.cols = {name: np.ones(capacity, dtype) for name, dtype in self._FIELDS}  # ones: pages touched
        for col in self.cols.values():
            col[:] = 0

    def record(self, core) -> None:
        i = self.n
        if i >= self.capacity:
            self.dropped += 1
            return
        cols = self.cols
        cols["state"][i] = int(core.supervisor.state)
        cols["fault"][i] = int(core.supervisor.fault)
        cols["fresh"][i] = core.fresh_bits
        cols["law"][i] = 1 if core.law_ran else 0
        cols["sensor_flags"][i] = (1 if core.encoder_fault else 0) | (2 if core.pressure_fault else 0)
        cols["current_a"][i] = core.current_a
        cols["position_m"][i] = core.position_m
        cols["error_m"][i] = core.error_m
        cols["p1_pa"][i] = core.p1_pa
        cols["p2_pa"][i] = core.p2_pa
        cols["ps_pa"][i] = core.supply_pa
        self.n = i + 1

    def arrays(self) -> dict:
        return {name: col[:self.n] for name, col in self.cols.items()}


def _run_daemon(out_path: str, argv: list[str]) -> int:
    import gc

    import numpy as np

    from hydrarc.daemon import cli, loop

    original_init = loop.DaemonLoop.__init__
    original_run = loop.DaemonLoop.run
    capacity = _capacity()
    trace = _Trace(capacity)

    def init(self, *args, **kwargs):
        kwargs["record_timing"] = True
        kwargs["record_capacity"] = capacity
        kwargs["on_cycle"] = trace.record
        original_init(self, *args, **kwargs)

    def run(self, max_cycles=None):
        try:
            return original_run(self, max_cycles)
        finally:
            tm = self.timing
            cols = {name: np.asarray(col, dtype=np.int64) for name, col in tm.records.columns().items()}
            np.savez(out_path, **cols,
                     deadline_misses=tm.deadline_misses, skipped_cycles=tm.skipped_cycles,
                     watchdog_misses=tm.watchdog_misses, send_errors=self.send_errors,
                     records_dropped=tm.records.dropped, trace_dropped=trace.dropped, period_ns=self.period_ns,
                     t_origin_ns=self._t_origin_ns, gc_counts=np.asarray(gc.get_count()),
                     gc_collections=np.asarray([st["collections"] for st in gc.get_stats()]),
                     resyncs=self.core.planner.resyncs, **trace.arrays())

    loop.DaemonLoop.__init__ = init
    loop.DaemonLoop.run = run
    return cli.main(argv)


def _emulator_stats(self) -> dict:
    """The receive counters and the valve's end state of either profile's node."""
    stats: dict = {"syncs_superseded": getattr(self, "syncs_superseded", None),
                   "syncs_read_late": getattr(self, "syncs_read_late", None),
                   "tpdos_window_passed": getattr(self, "tpdos_window_passed", None),
                   "send_errors": self.send_errors}
    if hasattr(self, "sync_checker"):  # native EmulatorNode
        for name, ck in (("SYNC", self.sync_checker), ("VALVE_CMD", self.cmd_checker)):
            stats[name] = {"accepted": ck.accepted, "lost": ck.lost, "rejected": ck.rejected_by_reason()}
        stats["cycles"] = self.cycles
        stats["emulator_time_s"] = self.t_s
        stats["sent"] = self.sent
        stats["valve_state"] = self.driver.state.name
        stats["valve_fault_bits"] = int(self.driver.fault_bits)
        stats["valve_timeout_s"] = self.driver.config.command_timeout_s
        # emulator time 0 on the monotonic clock: the fail-safe events in the daemon's time
        stats["t0_monotonic_ns"] = self._started_wall_ns
        stats["timeout_events_ns"] = self.timeout_events
    else:  # CanopenEmulatorNode
        # issue 18's OD-driven node counts the SYNCs it served and the ones that were no SYNC
        # (CiA 301: DLC 0, or 1 with a counter 1..240); it checks no counter sequence
        stats["SYNC"] = {"accepted": self.syncs_served, "lost": 0,
                         "rejected": {"NOT_A_SYNC": self.bad_syncs} if self.bad_syncs else {}}
        stats["VALVE_CMD"] = {"accepted": None, "lost": 0, "rejected": {}}
        rig = self.rig
        stats["cycles"] = rig.cycles if rig is not None else 0
        stats["emulator_time_s"] = rig.t_ns * 1e-9 if rig is not None else 0.0
        stats["valve_state"] = rig.valve_state.name if rig is not None else None
        stats["timeout_events_ns"] = []
    return stats


def _run_emulator(out_path: str, argv: list[str]) -> int:
    from hydrarc.emulator import cli
    from hydrarc.profiles.canopen import node as canopen_node
    from hydrarc.profiles.native import node

    for cls in (node.EmulatorNode, canopen_node.CanopenEmulatorNode):
        original_run = cls.run

        def run(self, should_stop, _original=original_run):
            try:
                return _original(self, should_stop)
            finally:
                with open(out_path, "w", encoding="utf-8") as f:
                    json.dump(_emulator_stats(self), f, indent=2, default=str)

        cls.run = run
    return cli.main(argv)


def main() -> int:
    if len(sys.argv) < 4 or sys.argv[3] != "--" or sys.argv[1] not in ("hydrarcd", "hydrarc-emulator"):
        print(__doc__.split("\n\n")[1], file=sys.stderr)
        return 2
    which, out_path, argv = sys.argv[1], sys.argv[2], sys.argv[4:]
    if which == "hydrarcd":
        return _run_daemon(out_path, argv)
    return _run_emulator(out_path, argv)


if __name__ == "__main__":
    sys.exit(main())
