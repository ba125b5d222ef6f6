"""hydrarc.config: YAML into frozen dataclasses, with the offending key named on error."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import pytest

from hydrarc.config import ConfigError, from_mapping, load_config, resolve_config_file, spec


@dataclass(frozen=True)
class Inner:
    tau_s: float = spec(0.00636, gt=0.0)
    count: int = spec(3, ge=1, le=10)


@dataclass(frozen=True)
class Outer:
    name: str
    mode: Literal["realtime", "lockstep"] = "lockstep"
    inner: Inner = Inner()
    gains: tuple[float, float, float] = (1.0, 2.0, 3.0)
    limit: float | None = None
    enabled: bool = True
    items: tuple[Inner, ...] = ()


def test_defaults_and_nested_values():
    cfg = from_mapping(Outer, {"name": "x", "inner": {"tau_s": 1}, "gains": [4, 5, 6], "items": [{"count": 2}]})
    assert cfg.inner.tau_s == 1.0 and isinstance(cfg.inner.tau_s, float)
    assert cfg.gains == (4.0, 5.0, 6.0)
    assert cfg.items == (Inner(count=2),)
    assert cfg.mode == "lockstep"
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.name = "y"  # type: ignore[misc]


@pytest.mark.parametrize(
    "data, message",
    [
        ({"name": "x", "inner": {"tau": 1}}, "inner.tau: unknown key"),
        ({}, "name: required key is missing"),
        ({"name": 3}, "name: expected a string"),
        ({"name": "x", "mode": "fast"}, "mode: must be one of 'realtime', 'lockstep'"),
        ({"name": "x", "inner": {"tau_s": 0}}, "inner.tau_s: must be > 0"),
        ({"name": "x", "inner": {"count": 11}}, "inner.count: must be <= 10"),
        ({"name": "x", "inner": {"count": 2.5}}, "inner.count: expected an integer"),
        ({"name": "x", "enabled": 1}, "enabled: expected true or false"),
        ({"name": "x", "gains": [1, 2]}, "gains: expected a list of 3 items"),
        ({"name": "x", "gains": [1, "a", 3]}, "gains[1]: expected a number"),
        ({"name": "x", "limit": float("nan")}, "limit: must be a finite number"),
        ({"name": "x", "items": [{"count": 0}]}, "items[0].count: must be >= 1"),
        ({"name": "x", "inner": [1]}, "inner: expected a mapping"),
    ],
)
def test_bad_values_name_the_key(data, message):
    with pytest.raises(ConfigError) as exc:
        from_mapping(Outer, data)
    assert message in str(exc.value)
    assert "\n" not in str(exc.value)


def test_load_config_names_file_and_line(tmp_path):
    good = tmp_path / "good.yaml"
    good.write_text("name: rig\ninner:\n  count: 4\n")
    assert load_config(Outer, good).inner.count == 4
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: rig\ninner: [\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: invalid YAML at line \d+"):
        load_config(Outer, bad)
    with pytest.raises(ConfigError, match="missing.yaml: config file not found"):
        load_config(Outer, tmp_path / "missing.yaml")
    unknown = tmp_path / "unknown.yaml"
    unknown.write_text("name: rig\nspeed: 3\n")
    with pytest.raises(ConfigError, match=r"unknown.yaml: speed: unknown key"):
        load_config(Outer, unknown)


def test_an_integer_too_large_for_a_float_is_a_config_error():
    """Found by config fuzzing (tests/test_fuzz_config.py): ``float(10**400)`` raised
    OverflowError, which no caller catches -- a traceback instead of one line."""
    with pytest.raises(ConfigError) as exc:
        from_mapping(Outer, {"name": "x", "inner": {"tau_s": 10**400}})
    assert str(exc.value) == "inner.tau_s: must be a finite number, got an integer of about 401 digits"
    with pytest.raises(ConfigError, match=r"gains\[1\]: must be a finite number"):
        from_mapping(Outer, {"name": "x", "gains": [1.0, -(10**400), 3.0]})


def test_a_file_that_is_not_utf8_text_is_a_config_error(tmp_path):
    """Found by config fuzzing: binary garbage raised UnicodeDecodeError from load_yaml
    (hydrarc-emulator printed a traceback)."""
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"name: rig\n\xff\xfe\x00garbage")
    with pytest.raises(ConfigError, match=r"binary.yaml: not a UTF-8 text file \(byte 0xff at offset 10\)"):
        load_config(Outer, binary)


def test_a_config_error_quoting_a_newline_stays_one_line(tmp_path):
    """Found by config fuzzing: ``dbc: "\\n"`` printed ``dbc: file not found: <folder>/`` and an
    empty second line (the path quoted verbatim); an unknown key with a newline did the same."""
    assert str(ConfigError("a\nb\tc\x00")) == "a\\nb\\tc\\x00"
    with pytest.raises(ConfigError) as exc:
        resolve_config_file("\n", tmp_path / "daemon.yaml", "dbc")
    assert "\n" not in str(exc.value) and str(exc.value).startswith("dbc: file not found: ")
    with pytest.raises(ConfigError) as exc:
        from_mapping(Outer, {"name": "x", "bad\nkey": 1})
    assert str(exc.value).startswith("bad\\nkey: unknown key")


def test_an_integer_of_more_than_4300_digits_is_a_config_error(tmp_path):
    """Found in review of the fuzzing fixes: PyYAML's int() raises ValueError (Python's limit
    on integer string conversion), which escaped load_yaml (a traceback from hydrarc-emulator)."""
    big = tmp_path / "big.yaml"
    big.write_text("name: rig\ninner:\n  tau_s: " + "1" * 5000 + "\n")
    with pytest.raises(ConfigError) as exc:
        load_config(Outer, big)
    assert str(exc.value).startswith(f"{big}: invalid YAML: Exceeds the limit (4300 digits)")
    with pytest.raises(ConfigError, match=r"tau_s: must be a finite number, got an integer of about 4000 digits"):
        from_mapping(Outer, {"name": "x", "inner": {"tau_s": 10**3999}})


# -- found by mutation testing (make mutation): the exact messages and the bounds ----------------
@dataclass(frozen=True)
class Bounded:
    below_one: float = spec(0.0, lt=1.0)
    at_most_one: float = spec(0.0, le=1.0)


@dataclass(frozen=True)
class Pair:
    lo: float = 0.0
    hi: float = 1.0

    def __post_init__(self) -> None:
        if not self.lo < self.hi:
            raise ValueError("lo must be below hi")


@dataclass(frozen=True)
class HasPair:
    pair: Pair = Pair()


@pytest.mark.parametrize("cls, data, message", [
    (Outer, {"name": "x", "inner": {"tau_s": 0}}, "inner.tau_s: must be > 0, got 0.0"),
    (Outer, {"name": "x", "inner": {"count": 0}}, "inner.count: must be >= 1, got 0"),
    (Outer, {"name": "x", "inner": {"count": 11}}, "inner.count: must be <= 10, got 11"),
    (Bounded, {"below_one": 1.0}, "below_one: must be < 1, got 1.0"),
    (Bounded, {"at_most_one": 1.5}, "at_most_one: must be <= 1, got 1.5"),
    (Outer, {"name": "x", "mode": "fast"}, "mode: must be one of 'realtime', 'lockstep', got 'fast'"),
    (Outer, {"name": "x", "gains": 3}, "gains: expected a list, got int 3"),
    (Outer, {"name": "x", "gains": [1, 2]}, "gains: expected a list of 3 items, got 2"),
    (Outer, {"name": "x", "enabled": 1}, "enabled: expected true or false, got 1"),
    (Outer, {"name": "x", "inner": {"count": "3"}}, "inner.count: expected an integer, got '3'"),
    (Outer, {"name": "x", "inner": {"tau_s": "1"}}, "inner.tau_s: expected a number, got '1'"),
    (Outer, {"name": "x", "inner": {"tau_s": math.nan}}, "inner.tau_s: must be a finite number, got nan"),
    (Outer, {"name": 3}, "name: expected a string, got 3"),
    (Outer, [1], "top level: expected a mapping, got list [1]"),
    (Outer, {"name": "x", "inner": [1]}, "inner: expected a mapping, got list [1]"),
    (Inner, {"speed": 1}, "speed: unknown key (known keys: count, tau_s)"),
    (Outer, {}, "name: required key is missing"),
    (Pair, {"lo": 2.0}, "top level: lo must be below hi"),
    (HasPair, {"pair": {"lo": 2.0}}, "pair: lo must be below hi"),
])
def test_each_error_message_exactly(cls, data, message):
    with pytest.raises(ConfigError) as exc:
        from_mapping(cls, data)
    assert str(exc.value) == message


def test_the_bounds_themselves_and_an_empty_section_are_accepted(tmp_path):
    assert from_mapping(Bounded, {"below_one": 0.999, "at_most_one": 1.0}) == Bounded(0.999, 1.0)
    assert from_mapping(Outer, {"name": "x", "inner": {"count": 10}}).inner.count == 10
    assert from_mapping(Inner, None) == Inner()
    assert from_mapping(Outer, {"name": "x", "items": [{"count": 2}, {}]}).items == (Inner(count=2), Inner())


def test_file_errors_exactly(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: rig\n  x: [1\n")
    with pytest.raises(ConfigError) as exc:
        load_config(Outer, bad)
    assert str(exc.value) == f"{bad}: invalid YAML at line 2, column 4: mapping values are not allowed here"
    with pytest.raises(ConfigError) as exc:
        load_config(Outer, tmp_path / "missing.yaml")
    assert str(exc.value) == f"{tmp_path / 'missing.yaml'}: config file not found"
    unknown = tmp_path / "unknown.yaml"
    unknown.write_text("name: rig\nspeed: 3\n")
    with pytest.raises(ConfigError) as exc:
        load_config(Outer, unknown)
    assert str(exc.value).startswith(f"{unknown}: speed: unknown key (known keys: ")


def test_a_file_named_in_a_config_is_relative_to_the_config_file(tmp_path, monkeypatch):
    (tmp_path / "rig.dbc").write_text("")
    assert resolve_config_file("rig.dbc", tmp_path / "daemon.yaml", "dbc") == tmp_path / "rig.dbc"
    assert resolve_config_file(str(tmp_path / "rig.dbc"), "/elsewhere/daemon.yaml", "dbc") == tmp_path / "rig.dbc"
    monkeypatch.chdir(tmp_path)
    assert resolve_config_file("rig.dbc", None, "dbc") == Path("rig.dbc")
    assert resolve_config_file(None, tmp_path / "daemon.yaml", "dbc") is None


@dataclass(frozen=True)
class Picky:
    pair: tuple[float, float] = (0.0, 1.0)

    def __post_init__(self) -> None:
        if self.pair[0] == 9.0:
            raise ConfigError("pair[0]: 9 is reserved")


@dataclass(frozen=True)
class HasPicky:
    picky: Picky = Picky()


def test_a_fixed_pair_wants_two_items_and_a_nested_config_error_gets_its_path(tmp_path):
    with pytest.raises(ConfigError) as exc:
        from_mapping(Picky, {"pair": [1.0, 2.0, 3.0]})
    assert str(exc.value) == "pair: expected a list of 2 items, got 3"
    assert from_mapping(Picky, {"pair": [1.0, 2.0]}).pair == (1.0, 2.0)
    with pytest.raises(ConfigError) as exc:
        from_mapping(HasPicky, {"picky": {"pair": [9.0, 1.0]}})
    assert str(exc.value) == "picky: pair[0]: 9 is reserved"
    with pytest.raises(ConfigError) as exc:
        from_mapping(Picky, {"pair": [9.0, 1.0]})
    assert str(exc.value) == "pair[0]: 9 is reserved"
    with pytest.raises(ConfigError) as exc:
        load_config(Outer, tmp_path)  # a folder
    assert str(exc.value) == f"{tmp_path}: cannot read config file: Is a directory"


def test_a_yaml_error_gives_its_problem_not_its_context(tmp_path):
    """Found by mutation testing: PyYAML's message starts with the context ("while parsing a flow
    node"); the one line names the problem and where it is."""
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: rig\ninner: [\n")
    with pytest.raises(ConfigError) as exc:
        load_config(Outer, bad)
    assert str(exc.value) == (f"{bad}: invalid YAML at line 3, column 1: "
                              "expected the node content, but found '<stream end>'")


def test_a_control_character_in_the_yaml_is_one_line_without_a_position(tmp_path):
    """Found by mutation testing: PyYAML's ReaderError (a control character) has neither a
    ``problem`` nor a ``problem_mark`` -- the fallback that docs/reliability.md had called
    unreachable; the message is the first line of PyYAML's text."""
    bad = tmp_path / "bell.yaml"
    bad.write_text("name: \x07\n")
    with pytest.raises(ConfigError) as exc:
        load_config(Outer, bad)
    assert str(exc.value) == f"{bad}: invalid YAML: unacceptable character #x0007: special characters are not allowed"


@dataclass(frozen=True)
class Mixed:
    level: Literal[1, "high"] = 1


def test_a_literal_of_several_types_accepts_each_choice_with_its_own_type():
    """Found by mutation testing: the type was compared with the first choice's only, so
    ``Literal[1, "high"]`` refused "high" (no shipped config has such a Literal yet)."""
    assert from_mapping(Mixed, {"level": "high"}).level == "high"
    assert from_mapping(Mixed, {"level": 1}).level == 1
    for bad in (True, 1.0, "1"):
        with pytest.raises(ConfigError) as exc:
            from_mapping(Mixed, {"level": bad})
        assert str(exc.value) == f"level: must be one of 1, 'high', got {bad!r}"


@dataclass(frozen=True)
class EitherOr:
    value: int | str = 0


@dataclass(frozen=True)
class Untyped:
    table: dict = dataclasses.field(default_factory=dict)


def test_a_field_type_the_loader_does_not_support_is_a_programming_error():
    """Found by mutation testing: a TypeError (a bug in the config class, not in the file) naming
    the field and the type."""
    with pytest.raises(TypeError) as exc:
        from_mapping(EitherOr, {"value": 1})
    assert str(exc.value) == "unsupported union type at value: int | str"
    with pytest.raises(TypeError) as exc:
        from_mapping(Untyped, {"table": {}})
    assert str(exc.value) == "unsupported config field type at table: <class 'dict'>"
