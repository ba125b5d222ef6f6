"""hydrarc-emulator command line: bad configs are one line and exit 2 before anything starts;
SIGTERM stops cleanly with exit 0."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "hydrarc.emulator.cli"]


def run_cli(args, timeout=30):
    return subprocess.run(CLI + args, capture_output=True, text=True, timeout=timeout, cwd=REPO)


@pytest.mark.parametrize("yaml_text,expected", [
    ("plant:\n  mas_kg: 1\n", "plant.mas_kg: unknown key"),
    ("timing:\n  period_s: fast\n", "timing.period_s: expected a number"),
    ("plant:\n  mass_kg: -1\n", "plant.mass_kg: must be > 0"),
    ("dbc: no-such.dbc\n", "dbc: file not found"),
    ("scenario:\n  sensor_faults:\n    - {sensor: encoder, kind: melt, start_s: 1}\n",
     "scenario.sensor_faults[0].kind: must be one of"),
    ("initial_position_m: 0.5\n", "initial_position_m"),
])
def test_bad_config_is_one_line_and_exit_2(tmp_path, yaml_text, expected):
    cfg = tmp_path / "emulator.yaml"
    cfg.write_text("bus: {interface: virtual, channel: hydrarc-cli-test}\n" + yaml_text)
    r = run_cli(["--config", str(cfg), "--timing", "lockstep"])
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert expected in lines[0] and str(cfg) in lines[0]
    assert "plant on" not in r.stderr and r.stdout == ""  # nothing started


@pytest.mark.parametrize("args,expected", [
    (["--config", "config/emulator.yaml", "--timing", "sometimes"], "--timing"),
    (["--config", "no-such.yaml"], "no-such.yaml: config file not found"),
    ([], "--config"),
])
def test_bad_command_line_is_one_line_and_exit_2(args, expected):
    r = run_cli(args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0], r.stderr


def test_the_shipped_config_runs_and_sigterm_stops_cleanly():
    proc = subprocess.Popen(CLI + ["--config", "config/emulator.yaml", "--interface", "virtual",
                                   "--channel", "hydrarc-cli-sigterm", "--timing", "lockstep"],
                            cwd=REPO, stderr=subprocess.PIPE, text=True)
    try:
        first = proc.stderr.readline()  # printed once the bus is open and the node built
        assert "two-chamber plant on virtual/hydrarc-cli-sigterm, lockstep timing" in first
        time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        rest = proc.stderr.read()
        assert proc.wait(timeout=10) == 0
        assert "stopped after 0 cycles" in rest and "valve INIT" in rest
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
