"""dbc/hydrarc.dbc against docs/interfaces.md, cantools (strict) and canmatrix (no warnings)."""

import logging
import re

import cantools
import pytest

from hydrarc.dbc import DEFAULT_DBC_PATH, ContractError, load_contract
from hydrarc.dbc.contract import ENUM_SIGNALS, ValveFaultBit

DBC = DEFAULT_DBC_PATH

# docs/interfaces.md, "The bus contract": ID, name, DLC, sender, cycle [ms] (0 = event)
EXPECTED = [
    (0x080, "SYNC", 2, "HYDRARCD", 1),
    (0x100, "VALVE_CMD", 4, "HYDRARCD", 1),
    (0x181, "ENCODER", 8, "ENCODER", 1),
    (0x182, "PRESSURE", 8, "PRESSURE_NODE", 1),
    (0x183, "VALVE_STATUS", 8, "VALVE_DRIVER", 5),
    (0x300, "OPERATOR_CMD", 8, "OPERATOR", 0),
    (0x301, "OPERATOR_AUTH", 8, "OPERATOR", 0),
    (0x400, "TELEM_TRACKING", 8, "HYDRARCD", 10),
    (0x401, "TELEM_THETA", 8, "HYDRARCD", 50),
    (0x402, "TELEM_STATUS", 8, "HYDRARCD", 50),
    (0x701, "HB_HYDRARCD", 2, "HYDRARCD", 100),
    (0x702, "HB_ENCODER", 2, "ENCODER", 100),
    (0x703, "HB_PRESSURE_NODE", 2, "PRESSURE_NODE", 100),
    (0x704, "HB_VALVE_DRIVER", 2, "VALVE_DRIVER", 100),
]

# signal -> (scale, bits, signed, unit) as fixed in the task brief / interfaces.md
RESOLUTIONS = {
    "ENCODER_Position": (1e-9, 32, True, "m"),
    "ENCODER_Velocity": (2e-5, 16, True, "m/s"),
    "PRESSURE_P1": (250, 16, False, "Pa"),
    "PRESSURE_P2": (250, 16, False, "Pa"),
    "PRESSURE_PS": (250, 16, False, "Pa"),
    "VALVE_STATUS_Spool": (2e-7, 16, True, "m"),
    "VALVE_STATUS_Current": (1e-5, 16, True, "A"),
    "VALVE_CMD_Current": (1e-5, 16, True, "A"),
    "TELEM_TRACKING_Desired": (1e-7, 24, True, "m"),
    "TELEM_TRACKING_Error": (1e-9, 24, True, "m"),
    "TELEM_THETA_Theta1": (1e-4, 16, False, ""),
    "TELEM_THETA_Theta2": (1e-4, 16, True, ""),
    "TELEM_THETA_Theta3": (1e-4, 16, False, ""),
    "OPERATOR_CMD_Target": (1e-9, 32, True, "m"),
}


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(str(DBC), strict=True)


def test_packaged_path_is_the_repository_file():
    assert DBC.is_file() and DBC.name == "hydrarc.dbc"


def test_message_list_matches_interfaces(db):
    got = [(m.frame_id, m.name, m.length, tuple(m.senders), m.cycle_time or 0) for m in db.messages]
    assert got == [(i, n, d, (s,), c) for i, n, d, s, c in EXPECTED]
    assert {n.name for n in db.nodes} == {"HYDRARCD", "ENCODER", "PRESSURE_NODE", "VALVE_DRIVER", "OPERATOR"}
    for m in db.messages:
        assert not m.is_extended_frame and m.frame_id <= 0x7FF


def test_every_message_has_crc_counter_comment_and_attributes(db):
    for m in db.messages:
        crc = m.get_signal_by_name(f"{m.name}_CRC")
        ctr = m.get_signal_by_name(f"{m.name}_Counter")
        assert (crc.start, crc.length, ctr.start, ctr.length) == (0, 8, 8, 4)
        assert ctr.maximum == 14  # 15 reserved (E2E profile 1)
        assert m.comment
        attrs = m.dbc.attributes
        assert "GenMsgCycleTime" in attrs and "GenMsgSendType" in attrs
        assert (attrs["GenMsgSendType"].value == 1) == m.name.startswith("OPERATOR_")  # 1 = Event


def test_every_signal_little_endian_with_range_comment_and_prefix(db):
    for m in db.messages:
        for s in m.signals:
            assert s.name.startswith(m.name + "_")
            assert s.byte_order == "little_endian"
            assert s.minimum is not None and s.maximum is not None and s.minimum < s.maximum
            assert s.comment, s.name
            # physical quantities carry an SI unit; identity-scaled ones (CRC, counter, states,
            # flags, counts) and the scaled-model estimates theta_hat are dimensionless
            if s.scale != 1 and m.name != "TELEM_THETA":
                assert s.unit in ("m", "m/s", "Pa", "A", "s"), s.name
            assert s.receivers


def _signal(db, name):
    return next(s for m in db.messages for s in m.signals if s.name == name)


def test_resolutions(db):
    for name, (scale, bits, signed, unit) in RESOLUTIONS.items():
        s = _signal(db, name)
        assert float(s.scale) == pytest.approx(scale, rel=1e-12), name
        assert (s.length, s.is_signed, s.unit or "") == (bits, signed, unit), name
    p1 = db.get_message_by_name("PRESSURE").get_signal_by_name("PRESSURE_P1")
    assert p1.maximum == pytest.approx(16.38375e6)


def test_value_tables_match_python_enums(db):
    in_file = {s.name for m in db.messages for s in m.signals}
    native = {n: e for n, e in ENUM_SIGNALS.items() if n in in_file}  # the rest are canopen-rig.dbc's
    assert len(native) == 11
    for sig_name, enum_cls in native.items():
        msg = next(m for m in db.messages if any(s.name == sig_name for s in m.signals))
        sig = msg.get_signal_by_name(sig_name)
        assert {int(k): str(v) for k, v in sig.choices.items()} == {int(e): e.name for e in enum_cls}
        assert sig.maximum == max(enum_cls)


def test_fault_bits_documented_in_comment(db):
    comment = db.get_message_by_name("VALVE_STATUS").get_signal_by_name("VALVE_STATUS_FaultBits").comment
    for bit, words in [(0, "command timeout"), (1, "command CRC"), (2, "command counter"),
                       (3, "fail-safe requested"), (4, "over-current"), (5, "spool deviation"),
                       (6, "command DLC"), (7, "internal")]:
        assert re.search(rf"bit{bit} [^,;]*{words}", comment), (bit, words)
    assert len(ValveFaultBit) == 8


def test_bus_comment_justifies_timing_and_e2e(db):
    text = db.buses[0].comment if db.buses else ""
    for needle in ("SYNC", "every 5th SYNC", "50 percent", "on receipt", "CRC-8 SAE J1850", "0x1D", "profile 1"):
        assert needle in text, needle


def test_canmatrix_parses_without_warnings(caplog):
    canmatrix_formats = pytest.importorskip("canmatrix.formats")
    with caplog.at_level(logging.INFO):
        matrix = canmatrix_formats.loadp_flat(str(DBC))
    bad = [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert not bad, [r.getMessage() for r in bad]
    assert not matrix.load_errors
    frames = {f.name: f for f in matrix.frames}
    assert [(f.arbitration_id.id, f.size) for f in frames.values()] == [(i, d) for i, _, d, _, _ in EXPECTED]
    for _, name, _, _, cycle in EXPECTED:
        assert frames[name].cycle_time == cycle
        assert len(frames[name].signals) == len(cantools.database.load_file(str(DBC)).get_message_by_name(name).signals)


def test_missing_and_invalid_files_are_one_line_contract_errors(tmp_path):
    with pytest.raises(ContractError) as exc:
        load_contract(tmp_path / "nope.dbc")
    assert "nope.dbc" in str(exc.value) and "not found" in str(exc.value) and "\n" not in str(exc.value)
    bad = tmp_path / "bad.dbc"
    bad.write_text(DBC.read_text().replace("BO_ 385 ENCODER: 8", "BO_ 385 ENCODER: 8x"))
    with pytest.raises(ContractError) as exc:
        load_contract(bad)
    assert str(bad) in str(exc.value) and "\n" not in str(exc.value)


def test_contract_rejects_dbc_that_breaks_the_codec_rules(tmp_path):
    text = DBC.read_text()
    cases = {
        "crc": text.replace("SG_ SYNC_CRC : 0|8@1+", "SG_ SYNC_CRC : 0|7@1+"),
        "enum": text.replace('4 "FAULT" ;', '4 "BROKEN" ;', 1),
        "big endian": text.replace("SG_ PRESSURE_P1 : 16|16@1+", "SG_ PRESSURE_P1 : 23|16@0+"),
    }
    for label, modified in cases.items():
        assert modified != text, label
        path = tmp_path / f"{label.replace(' ', '_')}.dbc"
        path.write_text(modified)
        with pytest.raises(ContractError) as exc:
            load_contract(path)
        assert str(path) in str(exc.value), label
