"""candump -L logs of a run: reading with the contract check, cantools decode, hydrarc-plot."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import can
import numpy as np
import pytest

from hydrarc.profiles.native import DBC_PATH as DEFAULT_DBC_PATH, load_contract
from hydrarc.dbc.enums import DaemonState
from hydrarc.tools.candump_log import LogError, counter_sequence, read_candump_log
from hydrarc.tools.plot_log import FIGURE_NAMES, THETA_MAX, THETA_MIN, main, make_figures

T0_S = 1700000000.0
DURATION_S = 0.5
CORRUPT_ERROR_M = 0.008          # a value that must never show up: it is in the corrupted frame


@pytest.fixture(scope="module")
def contract():
    return load_contract()


def run_frames(contract, duration_s: float = DURATION_S):
    """``(timestamp_s, frame_id, payload)`` of a synthetic 1 kHz run, every message at its rate."""
    codecs = {c.name: c for c in contract.messages}
    counters = {name: 0 for name in codecs}

    def frame(t_s, name, values):
        c = codecs[name]
        data = c.encode_mapping(values, counters[name])
        counters[name] = (counters[name] + 1) % 15
        return t_s, c.frame_id, data

    out = []
    for k in range(int(round(duration_s * 1000))):
        t = k * 1e-3
        x_d = 0.05 * math.sin(2 * math.pi * t)
        e = 20e-6 * math.exp(-t / 0.1) * math.cos(40 * t)
        ts = T0_S + t
        out.append(frame(ts, "SYNC", {}))
        out.append(frame(ts + 20e-6, "ENCODER", {"ENCODER_Position": x_d + e, "ENCODER_Velocity": 0.1}))
        out.append(frame(ts + 40e-6, "PRESSURE", {"PRESSURE_P1": 4.0e6 + 1e6 * math.sin(t), "PRESSURE_P2": 3.0e6,
                                                  "PRESSURE_PS": 10.3e6}))
        if k % 5 == 0:
            out.append(frame(ts + 60e-6, "VALVE_STATUS", {"VALVE_STATUS_State": 2, "VALVE_STATUS_Current": 0.01}))
        out.append(frame(ts + 200e-6, "VALVE_CMD", {"VALVE_CMD_Enable": 1, "VALVE_CMD_Current": 0.01 * math.sin(t)}))
        if k % 10 == 0:
            out.append(frame(ts + 210e-6, "TELEM_TRACKING", {"TELEM_TRACKING_Desired": x_d, "TELEM_TRACKING_Error": e}))
        if k % 50 == 0:
            out.append(frame(ts + 220e-6, "TELEM_THETA", {"TELEM_THETA_Theta1": 1.5 + t, "TELEM_THETA_Theta2": 0.5 - t,
                                                          "TELEM_THETA_Theta3": 0.7 + 0.1 * t}))
            state = DaemonState.READY if t < 0.1 else DaemonState.TRACKING
            out.append(frame(ts + 230e-6, "TELEM_STATUS", {"TELEM_STATUS_State": int(state)}))
        if k % 100 == 50:  # the estimator at 100 ms: bulk modulus valid from 0.2 s, AIR_IN_OIL from 0.35 s
            out.append(frame(ts + 240e-6, "TELEM_ESTIMATES_A", {
                "TELEM_ESTIMATES_A_MassValid": 1, "TELEM_ESTIMATES_A_BulkModulusValid": int(t > 0.2),
                "TELEM_ESTIMATES_A_LeakageValid": 1, "TELEM_ESTIMATES_A_FrictionValid": 1,
                "TELEM_ESTIMATES_A_Mass": 100.0 + 10 * t, "TELEM_ESTIMATES_A_BulkModulus": 1.5e9 - 1e9 * t,
                "TELEM_ESTIMATES_A_Leakage": 2.2e-14}))
            out.append(frame(ts + 250e-6, "TELEM_ESTIMATES_B", {
                "TELEM_ESTIMATES_B_Warnings": 1 if t > 0.35 else 0, "TELEM_ESTIMATES_B_Friction": 1.0,
                "TELEM_ESTIMATES_B_Coulomb": 0.0}))
    return out, codecs


def line(t_s: float, frame_id: int, data: bytes, channel: str = "vcan0") -> str:
    return f"({t_s:.6f}) {channel} {frame_id:03X}#{data.hex().upper()}"


@pytest.fixture(scope="module")
def run_log(contract, tmp_path_factory) -> Path:
    """A run log with three damaged telemetry frames: bad CRC, short DLC, counter 15."""
    frames, codecs = run_frames(contract)
    tr = codecs["TELEM_TRACKING"]
    lines = [line(*f) for f in frames]
    bad = bytearray(tr.encode_mapping({"TELEM_TRACKING_Error": CORRUPT_ERROR_M}, 3))
    bad[0] ^= 0x55                                                   # CRC broken
    lines.insert(100, line(T0_S + 0.0995, tr.frame_id, bytes(bad)))
    short = tr.encode_mapping({"TELEM_TRACKING_Error": CORRUPT_ERROR_M}, 4)[:6]
    lines.insert(200, line(T0_S + 0.1995, tr.frame_id, short))      # DLC 6 instead of 8
    c15 = bytearray(tr.encode_mapping({"TELEM_TRACKING_Error": CORRUPT_ERROR_M}, 0))
    c15[1] |= 0x0F                                                   # counter 15 ...
    c15[0] = tr.crc(c15)                                             # ... with a valid CRC
    lines.insert(300, line(T0_S + 0.2995, tr.frame_id, bytes(c15)))
    lines.insert(400, line(T0_S + 0.3995, 0x123, b"\x01\x02"))       # not ours
    lines.append("(1700000000.6")                                    # truncated last line
    path = tmp_path_factory.mktemp("log") / "run.log"
    path.write_text("\n".join(lines))
    return path


# -- reading -----------------------------------------------------------------------------------


def test_read_counts_every_message_and_skips_damaged_frames(contract, run_log):
    log = read_candump_log(run_log, contract)
    n = int(round(DURATION_S * 1000))
    assert log.accepted == {"SYNC": n, "ENCODER": n, "PRESSURE": n, "VALVE_STATUS": n // 5, "VALVE_CMD": n,
                            "TELEM_TRACKING": n // 10, "TELEM_THETA": n // 50, "TELEM_STATUS": n // 50,
                            "TELEM_ESTIMATES_A": n // 100, "TELEM_ESTIMATES_B": n // 100}
    assert log.rejected == {"TELEM_TRACKING": {"CRC": 1, "DLC": 1, "COUNTER_INVALID": 1}}
    assert log.unknown_ids == {0x123: 1}
    assert log.bad_lines == 1 and log.first_bad_line == len(run_log.read_text().splitlines())
    assert CORRUPT_ERROR_M not in log["TELEM_TRACKING_Error"]
    assert np.max(np.abs(log["TELEM_TRACKING_Error"])) <= 20e-6 + 1e-9


def test_values_and_timestamps_are_the_encoded_ones(contract, run_log):
    log = read_candump_log(run_log, contract)
    t = log.t_s("TELEM_TRACKING_Error") - T0_S
    assert t[:3] == pytest.approx([0.00021, 0.01021, 0.02021], abs=1e-7)
    expected = [20e-6 * math.exp(-ti / 0.1) * math.cos(40 * ti) for ti in np.arange(0, DURATION_S, 0.01)]
    assert log["TELEM_TRACKING_Error"] == pytest.approx(expected, abs=0.51e-9)     # 1 nm resolution
    assert log["PRESSURE_PS"][0] == 10.3e6 and log["VALVE_STATUS_State"].dtype == np.int64
    assert log.t_s("TELEM_THETA").size == log["TELEM_THETA_Theta1"].size == 10


def test_control_time_counts_syncs_not_the_wall_clock(contract, tmp_path):
    """In lockstep the log's clock is the machine's speed; the SYNC count is the loop's time."""
    frames, _ = run_frames(contract)
    # Stretch the wall clock irregularly (a slow, jittery machine): control time must not move.
    warped = [(T0_S + (t - T0_S) * (3.0 if i % 7 else 0.2) + i * 1e-4, fid, data)
              for i, (t, fid, data) in enumerate(frames)]
    path = tmp_path / "warped.log"
    path.write_text("\n".join(line(*f) for f in warped))
    log = read_candump_log(path, contract)
    assert log.has_control_time
    ct = log.control_t_s("TELEM_TRACKING_Error")
    assert ct[:3] == pytest.approx([0.0, 0.01, 0.02], abs=1e-12)
    assert np.diff(log.control_t_s("SYNC")) == pytest.approx(np.full(log.accepted["SYNC"] - 1, 1e-3))


def test_counter_sequences_of_a_clean_run(contract, run_log):
    log = read_candump_log(run_log, contract)
    for name, seq in log.sequence.items():
        assert (seq.repeats, seq.gaps, seq.lost) == (0, 0, 0), name
        assert seq.frames == log.accepted[name]
    assert log["SYNC_Counter"][:16].tolist() == list(range(15)) + [0]


def test_counter_sequence_analysis():
    s = counter_sequence(np.array([13, 14, 0, 0, 3, 4, 10]))
    assert (s.frames, s.repeats, s.gaps, s.lost) == (7, 1, 2, 2 + 5)
    assert counter_sequence(np.array([5])).frames == 1


def test_channel_filter(contract, tmp_path):
    c = contract.message("SYNC")
    path = tmp_path / "any.log"
    path.write_text("\n".join([line(T0_S, c.frame_id, c.encode([0, 0], 0), "vcan0"),
                               line(T0_S, c.frame_id, c.encode([0, 0], 0), "can1"),
                               line(T0_S + 0.001, c.frame_id, c.encode([0, 0], 1), "vcan0")]) + "\n")
    log = read_candump_log(path, contract, channel="vcan0")
    assert log.accepted == {"SYNC": 2} and log.other_channels == 1


def test_python_can_writer_output_reads_back(contract, tmp_path):
    """python-can's CanutilsLogWriter writes candump -L format; what it writes we read."""
    path = tmp_path / "written.log"
    codec = contract.message("TELEM_THETA")
    writer = can.CanutilsLogWriter(str(path), channel="vcan0")
    for k in range(5):
        data = codec.encode_mapping({"TELEM_THETA_Theta1": 1.5 + 0.1 * k, "TELEM_THETA_Theta3": 1.0}, k)
        writer.on_message_received(can.Message(timestamp=T0_S + 0.05 * k, arbitration_id=codec.frame_id,
                                               data=data, is_extended_id=False, channel="vcan0"))
    writer.stop()
    log = read_candump_log(path, contract)
    assert log["TELEM_THETA_Theta1"] == pytest.approx([1.5, 1.6, 1.7, 1.8, 1.9], abs=1e-4)


@pytest.mark.parametrize("content, words", [
    (None, "log file not found"),
    ("", "empty log"),
    ("\n\n", "empty log"),
    ("this is not\na candump log\n", "not a candump -L log"),
    (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe", "not a candump -L log"),
])
def test_unusable_logs_are_one_line_errors(contract, tmp_path, content, words):
    path = tmp_path / "bad.log"
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        path.write_text(content)
    with pytest.raises(LogError) as info:
        read_candump_log(path, contract)
    assert words in str(info.value) and "\n" not in str(info.value)


def test_a_directory_is_not_a_log(contract, tmp_path):
    with pytest.raises(LogError, match="is a directory"):
        read_candump_log(tmp_path, contract)


# -- cantools decode on the same log -----------------------------------------------------------


def test_cantools_decode_reads_the_same_log(run_log):
    with open(run_log) as stdin:
        out = subprocess.run([sys.executable, "-m", "cantools", "decode", str(DEFAULT_DBC_PATH)],
                             stdin=stdin, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-500:]
    assert out.stdout.count("TELEM_TRACKING(") >= int(DURATION_S * 100)
    assert "TELEM_STATUS_State: TRACKING" in out.stdout
    assert "PRESSURE_P1:" in out.stdout and "VALVE_CMD_Current:" in out.stdout


# -- the figures --------------------------------------------------------------------------------


def test_figures_show_the_signals_and_never_a_rejected_frame(contract, run_log):
    log = read_candump_log(run_log, contract)
    figs = make_figures(log, contract)
    assert set(figs) == set(FIGURE_NAMES)
    (err_line,) = figs["tracking_error"].axes[0].lines[:1]
    err_um = np.asarray(err_line.get_ydata())
    assert err_um.size == 50 and np.max(np.abs(err_um)) <= 20.001                  # µm, no 8000 µm spike
    t = np.asarray(err_line.get_xdata())
    assert t[:3] == pytest.approx([0.0, 0.01, 0.02], abs=1e-9)   # control time: SYNC count x 1 ms
    theta_axes = figs["theta"].axes
    assert len(theta_axes) == 3
    for i, ax in enumerate(theta_axes):
        bounds = sorted({ln.get_ydata()[0] for ln in ax.lines[1:3]})
        assert bounds == pytest.approx([THETA_MIN[i], THETA_MAX[i]])
    pressure_labels = [ln.get_label() for ln in figs["pressures"].axes[0].lines]
    assert pressure_labels == ["P1", "P2", "PS"]
    assert max(figs["pressures"].axes[0].lines[0].get_ydata()) == pytest.approx(4.0 + math.sin(0.499), abs=1e-3)


def test_figures_leave_out_what_the_log_lacks(contract, tmp_path):
    frames, _ = run_frames(contract, duration_s=0.05)
    keep = {contract.message(n).frame_id for n in ("SYNC", "PRESSURE")}
    path = tmp_path / "sensors.log"
    path.write_text("\n".join(line(*f) for f in frames if f[1] in keep) + "\n")
    figs = make_figures(read_candump_log(path, contract), contract)
    assert set(figs) == {"pressures", "overview"}


def test_hydrarc_plot_writes_pngs(run_log, tmp_path, capsys):
    out_dir = tmp_path / "figs"
    assert main([str(run_log), "-o", str(out_dir)]) == 0
    for name in FIGURE_NAMES:
        png = (out_dir / f"{name}.png").read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    stdout = capsys.readouterr().out
    assert "3 rejected (TELEM_TRACKING COUNTER_INVALID 1, TELEM_TRACKING CRC 1, TELEM_TRACKING DLC 1)" in stdout
    assert "1 unreadable lines" in stdout and f"wrote {len(FIGURE_NAMES)} figures" in stdout


@pytest.mark.parametrize("content, words", [
    (None, "log file not found"),
    ("", "empty log"),
    ("hello\n", "not a candump -L log"),
    ("(1.0) vcan0 123#00\n", "nothing to plot"),            # frames, none of ours
    ("(1.0) vcan0 400#0000000000000000\n", "rejected: TELEM_TRACKING CRC 1"),   # ours, damaged
])
def test_hydrarc_plot_unusable_log_is_one_line_exit_2(tmp_path, capsys, content, words):
    path = tmp_path / "run.log"
    if content is not None:
        path.write_text(content)
    assert main([str(path), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("hydrarc-plot: ") and words in err
    assert not (tmp_path / "out").exists()


def test_hydrarc_plot_bad_command_line_is_one_line_exit_2(run_log, capsys):
    assert main([str(run_log)]) == 2                      # -o missing
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "-o" in err


def test_hydrarc_plot_as_a_process(run_log, tmp_path):
    out = subprocess.run([sys.executable, "-m", "hydrarc.tools.plot_log", str(run_log), "-o", str(tmp_path)],
                         capture_output=True, text=True, timeout=120, env={"PATH": "/usr/bin:/bin",
                                                                           "MPLBACKEND": "TkAgg"})
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "overview.png").stat().st_size > 10_000


def test_theta_outside_its_bounds_stays_in_view(contract, tmp_path):
    """ARC(s) has no projection; its estimates leave the box (paper Fig. 4) and must be visible."""
    codec = contract.message("TELEM_THETA")
    path = tmp_path / "arcs.log"
    path.write_text("\n".join(line(T0_S + 0.05 * k, codec.frame_id, codec.encode_mapping(
        {"TELEM_THETA_Theta1": 1.5 + 0.3 * k, "TELEM_THETA_Theta2": -0.2 * k, "TELEM_THETA_Theta3": 1.0}, k))
        for k in range(15)) + "\n")
    ax1, ax2, _ = make_figures(read_candump_log(path, contract), contract)["theta"].axes
    assert ax1.get_ylim()[1] >= 1.5 + 0.3 * 14 and ax1.get_ylim()[0] < THETA_MIN[0]
    assert ax2.get_ylim()[0] <= -0.2 * 14


def test_estimates_figure_shades_invalid_and_warning_spans_and_draws_the_truth(contract, run_log, tmp_path):
    from hydrarc.emulator.config import load_emulator_config
    from hydrarc.tools.plot_log import ESTIMATE_PANELS, true_parameters

    cfg_path = tmp_path / "emulator.yaml"
    cfg_path.write_text("plant: {mass_kg: 100.0}\nscenario:\n  parameter_changes:\n"
                        "    - {at_s: 0.3, mass_kg: 150.0, bulk_modulus_pa: 9.0e+8}\n")
    truth = true_parameters(load_emulator_config(cfg_path), 0.5)
    assert truth["TELEM_ESTIMATES_A_Mass"] == ([0.0, 0.3, 0.5], [100.0, 150.0, 150.0])
    assert truth["TELEM_ESTIMATES_A_BulkModulus"][1] == [1.5e9, 9.0e8, 9.0e8]
    figs = make_figures(read_candump_log(run_log, contract), contract, load_emulator_config(cfg_path))
    axes = figs["estimates"].axes
    assert [ax.get_ylabel() for ax in axes] == [p[4] for p in ESTIMATE_PANELS]
    est, true = axes[0].lines[:2]
    assert list(est.get_ydata()) == pytest.approx([100.5, 101.5, 102.5, 103.5, 104.5], abs=0.03)
    assert list(true.get_ydata()) == [100.0, 150.0, 150.0] and true.get_label() == "truth (emulator)"
    # bulk modulus: not valid up to 0.25 s (grey), AIR_IN_OIL from the frame at 0.35 s (red) -- control time
    spans = [(round(p.get_x(), 3), round(p.get_x() + p.get_width(), 3), p.get_facecolor()[:3])
             for p in axes[1].patches]
    assert (0.05, 0.25) in [(a, b) for a, b, _ in spans]
    assert any(a == 0.35 and c[0] > 0.5 for a, _, c in spans)
    assert not axes[0].patches[1:] or all(p.get_facecolor()[0] < 0.9 for p in axes[0].patches)
    assert main([str(run_log), "-o", str(tmp_path / "f"), "--truth", str(tmp_path / "missing.yaml")]) == 2


def test_estimates_figure_draws_the_baseline_and_its_warning_bands(contract, run_log, tmp_path, capsys):
    """The baseline is not on the bus: ``--baseline`` reads the daemon's baseline.json or its summary JSON."""
    import json

    from hydrarc.tools.plot_log import baseline_bands, load_baseline

    stored = tmp_path / "baseline.json"
    stored.write_text(json.dumps({"bulk_modulus_pa": 1.5e9, "leakage_m5_per_n_s": 2e-14, "mass_kg": 100.0,
                                  "friction_n": None}))
    summary = tmp_path / "summary.json"
    summary.write_text(json.dumps({"state": "READY", "baseline": {
        "bulk_modulus_pa": 1.5e9, "leakage_m5_per_n_s": 2e-14, "mass_kg": 100.0, "friction_n": None,
        "learning": False, "valid_time_s": None, "needed_s": 15.0}}))
    baseline = load_baseline(stored)
    assert load_baseline(summary) == baseline
    bands = baseline_bands(baseline)
    # the default bands on each warning's side: AIR_IN_OIL down 20 %, LEAKAGE up 100 % (>= 3e-14),
    # LOAD_CHANGED either way 15 %; the friction force not learnt: no band
    assert bands["TELEM_ESTIMATES_A_BulkModulus"] == pytest.approx((1.5e9, 1.2e9, None))
    assert bands["TELEM_ESTIMATES_A_Leakage"][1:] == (None, pytest.approx(5e-14))
    assert bands["TELEM_ESTIMATES_A_Mass"] == pytest.approx((100.0, 85.0, 115.0))
    assert "TELEM_ESTIMATES_B_Friction" not in bands
    axes = make_figures(read_candump_log(run_log, contract), contract, baseline=baseline)["estimates"].axes
    mass_lines = {round(float(ln.get_ydata()[0]), 6) for ln in axes[0].lines if ln.get_color() == "C2"}
    assert mass_lines == {100.0, 85.0, 115.0}
    bulk_lines = {round(float(ln.get_ydata()[0]), 6) for ln in axes[1].lines if ln.get_color() == "C2"}
    assert bulk_lines == {1.5, 1.2}                         # GPa: the baseline and the one threshold below
    assert not [ln for ln in axes[3].lines if ln.get_color() == "C2"]
    assert main([str(run_log), "-o", str(tmp_path / "f"), "--baseline", str(summary)]) == 0
    assert (tmp_path / "f" / "estimates.png").stat().st_size > 10_000
    capsys.readouterr()


@pytest.mark.parametrize("content, words", [
    (None, "file not found"),
    ("{", "cannot be read as JSON"),
    ('{"mass_kg": "heavy"}', "baseline.mass_kg: expected a finite number or null"),
    ('{"state": "READY", "baseline": null}', "'baseline' entry is empty"),
    ('{"masss_kg": 1.0}', "unknown key 'masss_kg'"),
])
def test_hydrarc_plot_bad_baseline_file_is_one_line_exit_2(run_log, tmp_path, capsys, content, words):
    path = tmp_path / "baseline.json"
    if content is not None:
        path.write_text(content)
    assert main([str(run_log), "-o", str(tmp_path / "out"), "--baseline", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("hydrarc-plot: --baseline: ") and words in err
    assert not (tmp_path / "out").exists()
