"""E2E protection: CRC-8 J1850, alive counter, the receiver's frame check."""

import random

import pytest

from hydrarc.dbc import ACCEPTED, crc8_j1850, frame_crc, next_counter, FrameChecker, Reject
from hydrarc.profiles.native import load_contract


@pytest.fixture(scope="module")
def contract():
    return load_contract()


def test_crc8_j1850_check_values():
    assert crc8_j1850(b"123456789") == 0x4B  # the catalogue check value
    # AUTOSAR CRC library specification, SAE J1850 examples
    for hex_data, crc in [("00000000", 0x59), ("F20183", 0x37), ("0FAA0055", 0x79), ("00FF5511", 0xB8),
                          ("332255AABBCCDDEEFF", 0xCB), ("926B55", 0x8C), ("FFFFFFFF", 0x74)]:
        assert crc8_j1850(bytes.fromhex(hex_data)) == crc, hex_data


def test_crc8_matches_independent_implementation():
    crccheck = pytest.importorskip("crccheck.crc")
    rng = random.Random(3)
    for _ in range(200):
        data = bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 12)))
        assert crc8_j1850(data) == crccheck.Crc8SaeJ1850.calc(data)


def test_frame_crc_covers_data_id_low_byte_first(contract):
    enc = contract.message("ENCODER")
    data = enc.encode([0, 0, 1, 0, 0.01, 0.1], 4)
    assert data[0] == crc8_j1850(bytes([0x81, 0x01]) + data[1:]) == frame_crc(0x181, data)


def test_counter_wraps_at_15():
    seq = [0]
    for _ in range(16):
        seq.append(next_counter(seq[-1]))
    assert seq == list(range(15)) + [0, 1]


def _frames(codec, counters, values=None):
    values = values or [0] * len(codec.signal_names)
    return [codec.encode(values, c) for c in counters]


def test_consecutive_frames_accepted_and_values_kept(contract):
    enc = contract.message("ENCODER")
    chk = FrameChecker(enc, max_counter_jump=1)
    assert chk.values == () and chk.last_accepted_ns is None
    for k in range(40):
        data = enc.encode([0, 0, 1, 0, k * 1e-6, 0.0], k % 15)
        assert chk.check(data, 8, 1000 * k) == ACCEPTED
    assert chk.accepted == 40 and chk.lost == 0 and chk.rejected_total == 0
    assert chk.last_accepted_ns == 39_000
    assert chk.values[enc.index("ENCODER_Position")] == pytest.approx(39e-6)


def test_lost_frames_within_jump_are_counted(contract):
    sync = contract.message("SYNC")
    chk = FrameChecker(sync, max_counter_jump=3)
    for data in _frames(sync, [13, 14, 1, 4, 5]):   # 14 -> 1 skips 0; 1 -> 4 skips 2, 3
        assert chk.check(data, 2, 0) == ACCEPTED
    assert chk.lost == 3


def test_repeat_and_jump_rejected_then_resync(contract):
    sync = contract.message("SYNC")
    chk = FrameChecker(sync, max_counter_jump=2)
    f = _frames(sync, range(15))
    assert chk.check(f[0], 2, 0) == ACCEPTED
    assert chk.check(f[0], 2, 1) == Reject.COUNTER_REPEAT
    assert chk.check(f[1], 2, 2) == ACCEPTED
    assert chk.check(f[5], 2, 3) == Reject.COUNTER_JUMP    # 1 -> 5: 3 lost > 2 - 1
    assert chk.check(f[6], 2, 4) == ACCEPTED               # re-synchronised on 5
    assert chk.last_accepted_ns == 4
    assert chk.rejected_by_reason() == {"COUNTER_REPEAT": 1, "COUNTER_JUMP": 1}
    chk.reset()
    assert chk.check(f[12], 2, 5) == ACCEPTED


def test_counter_15_always_rejected(contract):
    sync = contract.message("SYNC")
    raw = bytearray(sync.encode([0, 0], 14))
    raw[1] = (raw[1] & 0xF0) | 0x0F
    raw[0] = sync.crc(raw)
    for check_sequence in (True, False):
        chk = FrameChecker(sync, check_sequence=check_sequence)
        assert chk.check(bytes(raw), 2, 0) == Reject.COUNTER_INVALID


def test_event_message_without_sequence_check(contract):
    cmd = contract.message("OPERATOR_CMD")
    chk = FrameChecker(cmd, check_sequence=False)
    f = _frames(cmd, [0, 0, 9, 3])
    assert [chk.check(d, 8, 0) for d in f] == [ACCEPTED] * 4


def test_dlc_mismatch_rejected(contract):
    enc = contract.message("ENCODER")
    data = enc.encode([0] * 6, 0)
    chk = FrameChecker(enc)
    assert chk.check(data[:7], 7, 0) == Reject.DLC
    assert chk.check(data + b"\x00", 9, 0) == Reject.DLC
    assert chk.check(data, 7, 0) == Reject.DLC          # DLC field disagrees with the DBC
    assert chk.check(data, 8, 0) == ACCEPTED


def test_every_single_bit_error_caught_by_crc(contract):
    for name in ("ENCODER", "VALVE_CMD", "SYNC"):
        codec = contract.message(name)
        data = codec.encode([0] * len(codec.signal_names), 6)
        for bit in range(8 * codec.dlc):
            chk = FrameChecker(codec)
            bad = bytearray(data)
            bad[bit // 8] ^= 1 << (bit % 8)
            assert chk.check(bytes(bad), codec.dlc, 0) == Reject.CRC, (name, bit)


def test_masquerade_on_another_id_fails_crc(contract):
    """An ENCODER payload arriving on PRESSURE's identifier (same DLC) does not pass."""
    enc, prs = contract.message("ENCODER"), contract.message("PRESSURE")
    chk = FrameChecker(prs)
    bad = 0
    for k in range(15):
        if chk.check(enc.encode([0, 0, 1, 0, k * 1e-3, 0.0], k), 8, k) == Reject.CRC:
            bad += 1
    assert bad == 15


def test_raw_value_outside_dbc_range_rejected(contract):
    st = contract.message("VALVE_STATUS")
    raw = bytearray(st.encode([0, 0, 2, 0.0, 0.0, 0], 0))
    raw[1] = (raw[1] & 0x0F) | (7 << 4)        # VALVE_STATUS_State = 7, table ends at 4
    raw[0] = st.crc(raw)
    chk = FrameChecker(st)
    assert chk.check(bytes(raw), 8, 0) == Reject.RANGE
    assert chk.values == ()
    raw2 = bytearray(st.encode([0, 0, 2, 0.0, 0.0, 0], 1))
    raw2[7] = 0x01                              # FaultBits bit 8: reserved
    raw2[0] = st.crc(raw2)
    assert chk.check(bytes(raw2), 8, 1) == Reject.RANGE
    assert chk.rejected[Reject.RANGE] == 2


def test_never_raises_on_garbage(contract):
    rng = random.Random(4)
    junk = [None, "text", 12, [300, -1], object(), b"", bytearray(3), [1, 2, 3, 4, 5, 6, 7, 8]]
    for codec in contract.messages:
        chk = FrameChecker(codec)
        for item in junk:
            assert chk.check(item, codec.dlc, 0) in set(Reject) | {ACCEPTED}
        for _ in range(300):
            n = rng.randint(0, 9)
            data = bytes(rng.getrandbits(8) for _ in range(n))
            result = chk.check(data, rng.choice([n, codec.dlc, 15, -1]), rng.randint(-5, 5))
            assert result == ACCEPTED or result in set(Reject)
        assert chk.accepted + chk.rejected_total == len(junk) + 300


def test_a_sensor_silent_through_syncs_resyncs_on_the_syncs_counter_a_true_jump_is_rejected(contract):
    """A sensor whose alive counter is the SYNC's (``sync_counter`` set by the receiver): its first
    answer after a silence of more SYNCs than max_counter_jump allows carries the counter of a
    SYNC sent since -- a resync (accepted, counted, not lost); a counter ahead of the newest SYNC
    sent is a true jump (rejected); repeats and short gaps as ever (issue 19)."""
    enc = contract.message("ENCODER")
    chk = FrameChecker(enc, max_counter_jump=2)
    f = _frames(enc, range(15))
    chk.sync_counter = 3
    assert chk.check(f[3], 8, 0) == ACCEPTED
    chk.sync_counter = 12                                  # SYNCs 4..12 went out, unanswered
    assert chk.check(f[12], 8, 1) == ACCEPTED              # 3 -> 12: the answer to SYNC 12
    assert (chk.resyncs, chk.lost, chk.rejected_total) == (1, 0, 0)
    chk.sync_counter = 13
    assert chk.check(f[12], 8, 2) == Reject.COUNTER_REPEAT
    chk.sync_counter = 6                                   # 13, 14, 0 .. 6 sent (wraps at 15)
    assert chk.check(f[5], 8, 3) == ACCEPTED               # 12 -> 5: the answer to SYNC 5, late
    assert chk.resyncs == 2
    assert chk.check(f[7], 8, 4) == ACCEPTED               # 5 -> 7: one lost, within the jump
    assert chk.lost == 1 and chk.resyncs == 2
    chk.sync_counter = 8
    assert chk.check(f[12], 8, 5) == Reject.COUNTER_JUMP   # 7 -> 12, ahead of SYNC 8: a true jump
    assert chk.check(f[13], 8, 6) == ACCEPTED              # the reference moved to 12, as before
    assert chk.rejected_by_reason() == {"COUNTER_REPEAT": 1, "COUNTER_JUMP": 1}
    plain = FrameChecker(enc, max_counter_jump=2)          # no sync_counter: every jump rejected
    assert plain.check(f[3], 8, 0) == ACCEPTED and plain.check(f[12], 8, 1) == Reject.COUNTER_JUMP


def test_random_payload_acceptance_matches_residual_probability(contract):
    """P(random payload accepted after a valid frame) = 2**-8 * max_counter_jump / 16."""
    enc = contract.message("ENCODER")                 # all raw values in range: no RANGE rejects
    chk = FrameChecker(enc, max_counter_jump=2)
    rng = random.Random(5)
    n, accepted = 60_000, 0
    for _ in range(n):
        chk._last_counter = 7                           # same reference for every trial
        if chk.check(rng.randbytes(8), 8, 0) == ACCEPTED:
            accepted += 1
    p = 2 ** -8 * 2 / 16
    expected = n * p                                    # 29.3, binomial sd 5.4
    assert expected - 4 * 5.5 <= accepted <= expected + 4 * 5.5
    assert chk.rejected[Reject.CRC] == pytest.approx(n * 255 / 256, rel=0.01)


def test_bad_max_counter_jump(contract):
    with pytest.raises(ValueError):
        FrameChecker(contract.message("SYNC"), max_counter_jump=15)
    with pytest.raises(ValueError):
        FrameChecker(contract.message("SYNC"), max_counter_jump=0)


# -- found by mutation testing (make mutation): contracts no test pinned down -------------------
def test_the_result_codes_are_the_documented_distinct_values(contract):
    """``check`` returns 0 for an accepted frame and Reject 1..7 (counted by these values; the
    names go into the summary JSON): a renumbered reason aliased another and nothing noticed."""
    assert ACCEPTED == 0
    assert [(r.name, r.value) for r in Reject] == [
        ("DLC", 1), ("CRC", 2), ("COUNTER_INVALID", 3), ("COUNTER_REPEAT", 4), ("COUNTER_JUMP", 5),
        ("RANGE", 6), ("MALFORMED", 7)]
    enc = contract.message("ENCODER")
    result = FrameChecker(enc).check(enc.encode([0.0] * len(enc.signal_names), 0), enc.dlc, 0)
    assert result == 0 and type(result) is int


def test_the_default_counter_jump_is_2_and_the_bounds_are_1_to_14(contract):
    enc = contract.message("ENCODER")
    chk = FrameChecker(enc)
    assert chk.max_counter_jump == 2
    frames = [enc.encode([0.0] * len(enc.signal_names), c) for c in (0, 3)]
    assert chk.check(frames[0], 8, 0) == ACCEPTED
    assert chk.check(frames[1], 8, 1) == Reject.COUNTER_JUMP   # a step of 3 > the default 2
    assert FrameChecker(enc, max_counter_jump=14).max_counter_jump == 14
    assert FrameChecker(enc, max_counter_jump=1).max_counter_jump == 1
    with pytest.raises(ValueError, match=r"^max_counter_jump must be 1\.\.14, got 15$"):
        FrameChecker(enc, max_counter_jump=15)
