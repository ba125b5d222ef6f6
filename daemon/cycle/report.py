"""What the core reports: the run summary and the one-line status (pure).

The summary's keys are those of docs/interfaces.md (``max_abs_error_m``, ``rms_error_m``,
``final_max_abs_error_m``, ``theta_hat_final``, ``deadline_misses``, ``cycles``, ``state``,
``fault``, ``rejected``, ``max_abs_current_a``), the diagnostics of each collaborator, the
device profile's part (its edge's :meth:`~.edge.FrameEdge.summary`) and the condition monitor's
``estimates``, ``baseline`` and ``warnings`` (:meth:`.condition.ConditionMonitoring.report`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .planner import TRAJECTORY_NAMES

if TYPE_CHECKING:
    from .core import ControlCycle

__all__ = ["summary", "status_text"]


def status_text(core: ControlCycle) -> str:
    """State, fault, law, trajectory (and an internal error) in one line."""
    sup = core.supervisor
    text = (f"state {sup.state.name}, fault {sup.fault.name}, controller {core.law}, "
            f"trajectory {TRAJECTORY_NAMES[sup.trajectory]}")
    if core.internal_error:
        text += f", internal error: {core.internal_error}"
    return text


def summary(core: ControlCycle) -> dict:
    """The run summary; state and fault are those of the last control cycle (before the shutdown)."""
    sup, st, w, intake, op = core.supervisor, core.stats, core.window, core.intake, core.operator
    state, fault = core.final if core.final is not None else (sup.state, sup.fault)
    max_e, rms_e = st.errors()
    final_e, final_window_s = st.final_window()
    theta = core.controller.theta_hat
    return {
        "max_abs_error_m": max_e, "rms_error_m": rms_e, "final_max_abs_error_m": final_e,
        "theta_hat_final": list(theta) if theta is not None else None,
        "deadline_misses": st.deadline_misses, "cycles": st.cycles, "state": state.name, "fault": fault.name,
        "rejected": intake.rejected_by_message(), "max_abs_current_a": st.max_abs_current_a,
        "controller": core.law, "trajectory": TRAJECTORY_NAMES[sup.trajectory],
        "tracking_cycles": st.tracking_cycles, "period_s": core.period_s, "final_window_s": final_window_s,
        "lost_frames": intake.lost_frames(), "resynced_frames": intake.resynced_frames(), "held_cycles": st.held_cycles,
        "withheld_commands": core.ledger.withheld_commands, "late_frames": w.late_frames,
        "stale_frames": w.stale_frames, "status_after_compute": w.status_after_compute,
        "surplus_frames": w.surplus_frames, "duplicate_samples": w.duplicate_samples,
        "pressure_over_range_samples": w.pressure_over_range,
        "chattering_episodes": core.chattering.episodes, "ignored_frames": intake.ignored_frames,
        "foreign_frames": intake.foreign_frames, "commands_accepted": sup.commands_accepted,
        "commands_refused": sup.commands_refused, "commands_dropped": op.commands_dropped,
        "operator_can": op.report(), "internal_error": core.internal_error or None,
        **core.edge.summary(),
        # the physical-parameter estimator (estimation:): estimates, baseline, warnings (None: off)
        **(core.condition.report() if core.condition is not None else
           {"estimates": None, "baseline": None, "warnings": None}),
    }
