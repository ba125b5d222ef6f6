"""Config fuzzing (issue 10, item 2): random mutations of the shipped YAML files -- wrong types,
unknown keys, NaN/inf, huge numbers, wrong nesting, removed keys, empty, truncated and binary
files -- through the real entry points of hydrarcd and hydrarc-emulator: one line on stderr and
exit 2, never a traceback, never a bus opened; or a valid config (the program goes on to open
the bus). The generator is tests/fuzz_config.py; `make fuzz` runs it at campaign scale.
"""

from __future__ import annotations

import random

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fuzz_config import SHIPPED, mutate_text, run_program

FUZZ = settings(max_examples=60, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@pytest.mark.parametrize("program", sorted(SHIPPED))
@FUZZ
@given(seed=st.integers(0, 2**32 - 1))
def test_a_mutated_shipped_config_is_one_line_exit_2_or_valid(tmp_path, program, seed):
    path = tmp_path / "mutated.yaml"
    path.write_bytes(mutate_text(random.Random(seed), SHIPPED[program].read_text()))
    outcome = run_program(program, path)
    assert outcome.problem() is None, (outcome.problem(), path.read_bytes()[:400])


@pytest.mark.parametrize("program", sorted(SHIPPED))
def test_the_shipped_config_is_valid_and_reaches_the_bus(tmp_path, program):
    """The harness itself: the unmutated file loads and the program tries to open the bus."""
    outcome = run_program(program, SHIPPED[program])
    assert outcome.bus_opened and outcome.problem() is None
