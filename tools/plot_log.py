"""``hydrarc-plot RUN.log -o DIR``: the figures of a recorded run, as PNG.

Reads a ``candump -L`` log (:func:`hydrarc.tools.candump_log.read_candump_log`: frames failing
the DLC/CRC/range check are counted and left out) and draws what the paper's figures show
(Yao, Bu & Chiu 2001, §4, Figs. 2-9):

``tracking_error.png``  tracking error e1 = x1 - x1d [µm] (TELEM_TRACKING_Error)
``position.png``        position (ENCODER_Position) and desired position (TELEM_TRACKING_Desired) [mm]
``theta.png``           θ̂1, θ̂2, θ̂3 (TELEM_THETA) against the bounds of Assumption 1, eq. (8):
                        θmin = [1, -1, 0.442], θmax = [4, 1, 1.549]
``current.png``         valve current command (VALVE_CMD_Current) and the driver's measured
                        current (VALVE_STATUS_Current) [mA]
``pressures.png``       chamber pressures P1, P2 and supply PS (PRESSURE_*) [MPa]
``estimates.png``       the physical-parameter estimator (TELEM_ESTIMATES_A/B): mass [kg], effective
                        bulk modulus [GPa], internal leakage [m^5/(N s)], friction force at the
                        reference speed [N]; spans where an estimate is not valid shaded grey,
                        active condition warnings red; ``--truth EMULATOR.yaml`` adds the
                        emulator's true values, its scenario's ``parameter_changes`` as steps;
                        ``--baseline FILE`` the commissioning baseline (green line) and its
                        warning band (the default ``estimation.condition`` bands: shaded green
                        from the baseline to each threshold on the warning's side, the
                        thresholds dashed). FILE: the daemon's ``baseline.json`` (its
                        StateDirectory, ``hydrarcctl baseline save``) or its summary JSON
                        (``--summary-json``: the ``baseline`` entry); neither is on the bus
``overview.png``        all of the above and the daemon state (TELEM_STATUS_State) on one page

A figure whose signals are not in the log is skipped (said on stdout). Time is seconds from the
first accepted frame. Exit status 0 with at least one figure written; 2 (one line on stderr) for
a missing, empty or unreadable log, a log without any hydrarc frame to plot, or a bad command line.
"""

from __future__ import annotations

import sys
from pathlib import Path
from collections.abc import Sequence

import numpy as np

from hydrarc.cli import CommandLineError, OneLineArgumentParser
from hydrarc.tools.candump_log import CandumpLog, LogError, read_candump_log

__all__ = ["main", "make_figures", "save_figures", "load_baseline", "BaselineFileError", "baseline_bands",
           "THETA_MIN", "THETA_MAX", "THETA_TRUE"]

#: Assumption 1, eq. (8): the bounds of the projection, and the nominal true θ (no disturbance).
THETA_MIN = (1.0, -1.0, 0.442)
THETA_MAX = (4.0, 1.0, 1.549)
THETA_TRUE = (2.0, 0.0, 1.0)

FIGURE_NAMES = ("tracking_error", "position", "theta", "current", "pressures", "estimates", "overview")
#: the estimates figure: (signal, its validity bit, the warning bit of TELEM_ESTIMATES_B_Warnings, scale, label)
ESTIMATE_PANELS = (
    ("TELEM_ESTIMATES_A_Mass", "TELEM_ESTIMATES_A_MassValid", 4, 1.0, "mass [kg]"),
    ("TELEM_ESTIMATES_A_BulkModulus", "TELEM_ESTIMATES_A_BulkModulusValid", 1, 1e-9, "bulk modulus [GPa]"),
    ("TELEM_ESTIMATES_A_Leakage", "TELEM_ESTIMATES_A_LeakageValid", 2, 1e14, "leakage [1e-14 m^5/(N s)]"),
    ("TELEM_ESTIMATES_B_Friction", "TELEM_ESTIMATES_A_FrictionValid", 8, 1.0, "friction [N]"),
)
#: per panel: (the baseline's key, the MonitorParams rule, its direction: -1 down, +1 up, 0 either)
ESTIMATE_BANDS = (("mass_kg", "load_changed", 0), ("bulk_modulus_pa", "air_in_oil", -1),
                  ("leakage_m5_per_n_s", "leakage", 1), ("friction_n", "friction", 1))
#: the friction force's reference speed (estimation.condition.friction_reference_mps default) [m/s]
FRICTION_REFERENCE_MPS = 0.05


class _Series:
    """Signals of one log relative to its start time, in plotting units."""

    def __init__(self, log: CandumpLog) -> None:
        self.log = log
        # Control time (SYNC count x period) where the log has SYNC frames: in lockstep the
        # wall clock of the log says nothing about the loop's time.
        self.control_time = log.has_control_time
        self.t0_s = 0.0 if self.control_time else (log.start_s or 0.0)
        self.time_label = "control time [s] (SYNC count x period)" if self.control_time else "time [s]"

    def has(self, *signals: str) -> bool:
        return all(s in self.log and self.log[s].size for s in signals)

    def get(self, signal: str, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        t = self.log.control_t_s(signal) if self.control_time else self.log.t_s(signal) - self.t0_s
        return t, self.log[signal] * scale


def _draw_tracking_error(ax, s: _Series) -> None:
    t, e_um = s.get("TELEM_TRACKING_Error", 1e6)
    ax.plot(t, e_um, lw=0.8, color="C0", label="e1 = x1 - x1d")
    ax.axhline(0.0, color="0.6", lw=0.5)
    ax.set_ylabel("tracking error [µm]")
    ax.legend(loc="upper right", fontsize="small")


def _draw_position(ax, s: _Series) -> None:
    for signal in ("ENCODER_Position", "ENCODER_TPDO1_Position"):  # native contract, CANopen profile
        if s.has(signal):
            t, x_mm = s.get(signal, 1e3)
            ax.plot(t, x_mm, lw=0.8, color="C0", label="position x1 (encoder)")
    if s.has("TELEM_TRACKING_Desired"):
        t, xd_mm = s.get("TELEM_TRACKING_Desired", 1e3)
        ax.plot(t, xd_mm, lw=0.8, ls="--", color="C1", label="desired x1d")
    ax.set_ylabel("position [mm]")
    ax.legend(loc="upper right", fontsize="small")


def _draw_theta(axes, s: _Series) -> None:
    for i, ax in enumerate(axes):
        t, th = s.get(f"TELEM_THETA_Theta{i + 1}")
        ax.plot(t, th, lw=0.9, color="C0", label=f"θ̂{i + 1}")
        ax.axhline(THETA_MIN[i], color="C3", lw=0.8, ls="--", label="bounds θmin, θmax")
        ax.axhline(THETA_MAX[i], color="C3", lw=0.8, ls="--")
        ax.axhline(THETA_TRUE[i], color="0.5", lw=0.8, ls=":", label="nominal θ")
        # the bounds always in view, and the estimates too when they leave them (ARC(s), no projection)
        lo = min(THETA_MIN[i], float(np.min(th))) if th.size else THETA_MIN[i]
        hi = max(THETA_MAX[i], float(np.max(th))) if th.size else THETA_MAX[i]
        ax.set_ylim(lo - 0.08 * (hi - lo), hi + 0.08 * (hi - lo))
        ax.set_ylabel(f"θ̂{i + 1}")
        if i == 0:
            ax.legend(loc="upper right", fontsize="small", ncol=3)


def _draw_current(ax, s: _Series) -> None:
    if s.has("VALVE_CMD_Current"):
        t, i_ma = s.get("VALVE_CMD_Current", 1e3)
        ax.plot(t, i_ma, lw=0.8, color="C0", label="command (VALVE_CMD)")
    if s.has("VALVE_STATUS_Current"):
        t, i_ma = s.get("VALVE_STATUS_Current", 1e3)
        ax.plot(t, i_ma, lw=0.8, ls="--", color="C2", label="measured (VALVE_STATUS)")
    ax.set_ylabel("valve current [mA]")
    ax.legend(loc="upper right", fontsize="small")


def _draw_spool(ax, s: _Series) -> None:
    """The CANopen profile's valve command: a spool position setpoint (CiA 408), not a current."""
    if s.has("VALVE_RPDO1_SpoolSetpoint"):
        t, pct = s.get("VALVE_RPDO1_SpoolSetpoint")
        ax.plot(t, pct, lw=0.8, color="C0", label="setpoint (VALVE_RPDO1)")
    if s.has("VALVE_TPDO1_SpoolActual"):
        t, pct = s.get("VALVE_TPDO1_SpoolActual")
        ax.plot(t, pct, lw=0.8, ls="--", color="C2", label="actual (VALVE_TPDO1)")
    ax.set_ylabel("spool [% of rated stroke]")
    ax.legend(loc="upper right", fontsize="small")


def _draw_pressures(ax, s: _Series) -> None:
    prefix = "PRESSURE_" if s.has("PRESSURE_P1") else "PRESSURE_TPDO1_"  # native contract, CANopen profile
    for name, style in (("P1", "-"), ("P2", "-"), ("PS", ":")):
        if s.has(prefix + name):
            t, p_mpa = s.get(prefix + name, 1e-6)
            ax.plot(t, p_mpa, lw=0.8, ls=style, label=name)
    ax.set_ylabel("pressure [MPa]")
    ax.legend(loc="upper right", fontsize="small", ncol=3)


def true_parameters(emulator_cfg, t_end_s: float, speed_mps: float = FRICTION_REFERENCE_MPS) -> dict:
    """The emulator's true values as step series ``{signal: (t_s, values)}`` in the units of
    :data:`ESTIMATE_PANELS` (SI): its plant, and each of its scenario's ``parameter_changes``."""
    import math

    from hydrarc.emulator.scenario import Scenario

    sc = Scenario(emulator_cfg.scenario)
    times = [0.0] + sorted(c.at_s for c in emulator_cfg.scenario.parameter_changes if 0.0 < c.at_s < t_end_s)
    out: dict[str, tuple[list[float], list[float]]] = {p[0]: ([], []) for p in ESTIMATE_PANELS}
    for t in times:
        p = sc.plant_params_at(emulator_cfg.plant, t)
        friction = p.viscous_n_s_per_m * speed_mps + p.coulomb_n * math.tanh(speed_mps / p.coulomb_vc_mps)
        for name, v in zip(out, (p.mass_kg, p.bulk_modulus_pa, p.leakage_m5_per_n_s, friction), strict=True):
            out[name][0].append(t)
            out[name][1].append(v)
    for ts, vs in out.values():  # to the end of the log
        ts.append(t_end_s)
        vs.append(vs[-1])
    return out


class BaselineFileError(ValueError):
    """A ``--baseline`` file that is not a baseline (one line)."""


def load_baseline(path: str | Path):
    """The commissioning baseline (:class:`~hydrarc.daemon.identification.Baseline`) in ``path``:
    a ``baseline.json`` of the daemon's StateDirectory, or its summary JSON (its ``baseline``
    entry, whose bookkeeping keys -- ``learning``, ``valid_time_s``, ``needed_s`` -- are left out).
    :class:`BaselineFileError` with a one-line reason for anything else."""
    import json

    from hydrarc.daemon.identification import Baseline
    from hydrarc.daemon.identification.monitor import MONITORED

    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BaselineFileError(f"--baseline: {path}: file not found") from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise BaselineFileError(f"--baseline: {path}: cannot be read as JSON: {exc}".splitlines()[0]) from None
    if isinstance(data, dict) and isinstance(data.get("baseline"), dict):  # a summary JSON
        data = {k: v for k, v in data["baseline"].items() if k in MONITORED}
    elif isinstance(data, dict) and "baseline" in data:
        raise BaselineFileError(f"--baseline: {path}: its 'baseline' entry is empty (the daemon had no estimator)")
    try:
        return Baseline.from_dict(data)
    except ValueError as exc:
        raise BaselineFileError(f"--baseline: {path}: {exc}") from None


def baseline_bands(baseline, monitor=None) -> dict:
    """``{signal: (baseline, low threshold or None, high threshold or None)}`` in SI for the
    panels of :data:`ESTIMATE_PANELS` whose baseline was learnt: the condition monitor's band
    (``max(band_rel |b|, band_abs)``, :class:`~hydrarc.daemon.identification.MonitorParams`,
    default: the daemon's defaults) on the side of each warning."""
    from hydrarc.daemon.identification import ConditionMonitor, MonitorParams

    mp = monitor if monitor is not None else MonitorParams()
    values = baseline.as_dict()
    out = {}
    for (signal, *_), (key, rule_name, direction) in zip(ESTIMATE_PANELS, ESTIMATE_BANDS, strict=True):
        b = values[key]
        if b is None:
            continue
        band = ConditionMonitor.band(getattr(mp, rule_name), b)
        out[signal] = (b, b - band if direction <= 0 else None, b + band if direction >= 0 else None)
    return out


def _spans(t: np.ndarray, on: np.ndarray):
    """``(start, end)`` of each run of ``on`` over the sample times ``t``."""
    edges = np.flatnonzero(np.diff(np.concatenate(([0], on.astype(np.int8), [0]))))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        yield t[a], t[b] if b < len(t) else t[-1]


def _draw_estimates(axes, s: _Series, truth: dict | None, bands: dict | None = None) -> None:
    warn = s.get("TELEM_ESTIMATES_B_Warnings") if s.has("TELEM_ESTIMATES_B_Warnings") else None
    for ax, (signal, valid_signal, bit, scale, label) in zip(axes, ESTIMATE_PANELS, strict=True):
        t, v = s.get(signal, scale)
        ax.plot(t, v, lw=0.9, color="C0", label="estimate")
        if s.has(valid_signal):
            tv, valid = s.get(valid_signal)
            for a, b in _spans(tv, valid < 0.5):
                ax.axvspan(a, b, color="0.85", lw=0, zorder=0)
        if warn is not None:
            for a, b in _spans(warn[0], (warn[1].astype(np.int64) & bit) != 0):
                ax.axvspan(a, b, color="C3", alpha=0.25, lw=0, zorder=0)
        if truth is not None and signal in truth:
            tt, vt = truth[signal]
            ax.step(tt, np.asarray(vt) * scale, where="post", lw=0.9, ls="--", color="0.3", label="truth (emulator)")
        if bands is not None and signal in bands:
            b, lo, hi = bands[signal]
            ax.axhline(b * scale, lw=0.9, color="C2", label="baseline")
            for edge in (lo, hi):
                if edge is not None:
                    ax.axhspan(min(b, edge) * scale, max(b, edge) * scale, color="C2", alpha=0.12, lw=0, zorder=0)
                    ax.axhline(edge * scale, lw=0.8, ls=":", color="C2")
        ax.set_ylabel(label)
    axes[0].legend(loc="upper right", fontsize="small", ncol=3,
                   title="grey: not valid; red: warning" + ("; green: warning band" if bands else ""),
                   title_fontsize="x-small")


def _draw_state(ax, s: _Series, state_names: dict[int, str]) -> None:
    t, state = s.get("TELEM_STATUS_State")
    ax.step(t, state, where="post", lw=0.9, color="C4")
    ticks = sorted(state_names)
    ax.set_yticks(ticks, [state_names[k] for k in ticks], fontsize="small")
    ax.set_ylim(min(ticks) - 0.5, max(ticks) + 0.5)
    ax.set_ylabel("daemon state")


def make_figures(log: CandumpLog, contract=None, truth_config=None, baseline=None) -> dict:
    """The figures (matplotlib ``Figure``, Agg canvas, no pyplot state) for the signals in ``log``.

    Keys are from :data:`FIGURE_NAMES`; a figure whose signals are absent is left out. A log of
    the CANopen profile (``profiles/canopen/canopen-rig.dbc``) gives the same figures from its PDOs;
    ``current`` then shows the valve's command as it is on that bus, the spool position setpoint
    and actual value in % of the rated stroke. ``truth_config``: the emulator's configuration of
    the run (``EmulatorConfig``): its true parameters in the ``estimates`` figure. ``baseline``:
    the commissioning :class:`~hydrarc.daemon.identification.Baseline` (:func:`load_baseline`):
    drawn with its warning bands (:func:`baseline_bands`).
    """
    from matplotlib.figure import Figure

    s = _Series(log)
    state_names = {0: "INIT", 1: "WAIT_SENSORS", 2: "READY", 3: "TRACKING", 4: "SAFE"}
    if contract is not None:
        state_names = contract.choices("TELEM_STATUS_State") or state_names
    title = f"{log.path.name}"
    panels = []  # (name, height, draw(ax_or_axes)) in overview order
    if s.has("TELEM_TRACKING_Error"):
        panels.append(("tracking_error", 1, lambda ax: _draw_tracking_error(ax, s)))
    if s.has("ENCODER_Position") or s.has("ENCODER_TPDO1_Position") or s.has("TELEM_TRACKING_Desired"):
        panels.append(("position", 1, lambda ax: _draw_position(ax, s)))
    if s.has("TELEM_THETA_Theta1", "TELEM_THETA_Theta2", "TELEM_THETA_Theta3"):
        panels.append(("theta", 3, lambda axes: _draw_theta(axes, s)))
    if s.has("VALVE_CMD_Current") or s.has("VALVE_STATUS_Current"):
        panels.append(("current", 1, lambda ax: _draw_current(ax, s)))
    elif s.has("VALVE_RPDO1_SpoolSetpoint") or s.has("VALVE_TPDO1_SpoolActual"):
        panels.append(("current", 1, lambda ax: _draw_spool(ax, s)))
    if s.has("PRESSURE_P1") or s.has("PRESSURE_P2") or s.has("PRESSURE_TPDO1_P1") or s.has("PRESSURE_TPDO1_P2"):
        panels.append(("pressures", 1, lambda ax: _draw_pressures(ax, s)))
    if s.has(*(p[0] for p in ESTIMATE_PANELS)):
        t_end = max(float(s.get(p[0])[0][-1]) for p in ESTIMATE_PANELS)
        truth = true_parameters(truth_config, t_end) if truth_config is not None else None
        bands = baseline_bands(baseline) if baseline is not None else None
        panels.append(("estimates", 4, lambda axes: _draw_estimates(axes, s, truth, bands)))
    figures = {}
    for name, rows, draw in panels:
        fig = Figure(figsize=(8, 2.2 + 1.6 * rows), layout="constrained")
        axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
        draw(axes if rows > 1 else axes[0])
        axes[-1].set_xlabel(s.time_label)
        for ax in axes:
            ax.grid(True, lw=0.3)
        fig.suptitle(f"{title}: {name.replace('_', ' ')}", fontsize="medium")
        figures[name] = fig
    if panels:
        has_state = s.has("TELEM_STATUS_State")
        rows = sum(r for _, r, _ in panels) + (1 if has_state else 0)
        fig = Figure(figsize=(9, 1.6 * rows + 1.0), layout="constrained")
        stack = list(fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0])
        k = 0
        for _, r, draw in panels:
            draw(stack[k:k + r] if r > 1 else stack[k])
            k += r
        if has_state:
            _draw_state(stack[k], s, state_names)
        stack[-1].set_xlabel(s.time_label)
        for ax in stack:
            ax.grid(True, lw=0.3)
        fig.suptitle(title, fontsize="medium")
        figures["overview"] = fig
    return figures


def save_figures(figures: dict, out_dir: str | Path, dpi: int = 120) -> list[Path]:
    """Write each figure as ``<out_dir>/<name>.png`` (the directory is created); returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, fig in figures.items():
        path = out / f"{name}.png"
        fig.savefig(path, dpi=dpi)
        paths.append(path)
    return paths




def _parser() -> OneLineArgumentParser:
    p = OneLineArgumentParser(prog="hydrarc-plot", description="Plot a candump -L log of a hydrarc run as PNG figures.")
    p.add_argument("log", metavar="RUN.log", help="candump -L log (candump -L vcan0 > run.log)")
    p.add_argument("-o", "--output", metavar="DIR", required=True, help="directory for the PNG files")
    p.add_argument("--dbc", default=None, help="bus contract DBC (default: the native profile's hydrarc.dbc; "
                                               "profiles/canopen/canopen-rig.dbc for a run over the CANopen profile)")
    p.add_argument("--channel", default=None, help="only frames of this interface (for candump -L any logs)")
    p.add_argument("--dpi", type=int, default=120, help="PNG resolution (default 120)")
    p.add_argument("--truth", default=None, metavar="EMULATOR.yaml",
                   help="the emulator's config of the run: its true plant parameters in estimates.png")
    p.add_argument("--baseline", default=None, metavar="FILE",
                   help="the commissioning baseline in estimates.png, with the default warning bands: the daemon's "
                        "baseline.json (StateDirectory) or its summary JSON (--summary-json)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``hydrarc-plot``; returns the exit status."""
    import matplotlib

    matplotlib.use("Agg")  # never a display: this runs on rig PCs and in CI
    from hydrarc.config import ConfigError
    from hydrarc.dbc.contract import ContractError
    from hydrarc.profiles import load_any_contract

    try:
        args = _parser().parse_args(argv)
    except CommandLineError as exc:
        print(f"hydrarc-plot: {exc}", file=sys.stderr)
        return 2
    try:
        # a log is read by what the DBC describes: E2E where its messages have it (the native
        # contract, the daemon's own frames), DLC and ranges for CANopen PDOs
        contract = load_any_contract(args.dbc, require_e2e=False)
        log = read_candump_log(args.log, contract, channel=args.channel)
        truth_config = None
        if args.truth is not None:
            from hydrarc.emulator.config import load_emulator_config

            truth_config = load_emulator_config(args.truth)
        baseline = load_baseline(args.baseline) if args.baseline is not None else None
    except (LogError, ContractError, ConfigError, BaselineFileError) as exc:
        print(f"hydrarc-plot: {exc}", file=sys.stderr)
        return 2
    figures = make_figures(log, contract, truth_config, baseline)
    accepted = sum(log.accepted.values())
    if not figures:
        why = (f"{accepted} hydrarc frames, none of them telemetry, valve or sensor frames" if accepted
               else f"no valid hydrarc frame among {log.frames} frames")
        rejected = log.rejected_summary()
        print(f"hydrarc-plot: {args.log}: nothing to plot ({why}{'; rejected: ' + rejected if rejected else ''})",
              file=sys.stderr)
        return 2
    try:
        paths = save_figures(figures, args.output, dpi=args.dpi)
    except OSError as exc:
        print(f"hydrarc-plot: cannot write to {args.output}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    skipped = [n for n in FIGURE_NAMES if n not in figures]
    rejected = log.rejected_summary()
    print(f"read {log.frames} frames from {args.log}: {accepted} accepted, "
          f"{log.rejected_total} rejected{' (' + rejected + ')' if rejected else ''}"
          f"{f', {log.bad_lines} unreadable lines' if log.bad_lines else ''}")
    print(f"wrote {len(paths)} figures to {args.output}: {', '.join(p.name for p in paths)}"
          f"{'; no data for ' + ', '.join(skipped) if skipped else ''}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
