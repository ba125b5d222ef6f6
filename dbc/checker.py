"""The receiver's check of one message: one :class:`FrameChecker`, with pluggable integrity.

Every received frame goes through the same steps, in this order:

1. the DLC and the data length: exactly the DBC's (cantools would trim a long frame and pad a
   short one);
2. the message's own protection -- its :class:`Integrity`: the CRC-8 and alive counter of the
   native contract (:class:`hydrarc.dbc.e2e.E2eProtection`), the CANopen SYNC counter
   (:class:`hydrarc.dbc.pdo.SyncCounter`), or none (a PDO: the CAN controller's CRC-15 covers the
   wire);
3. the sequence of the counter the integrity read, when it has one: a repeat is stale, a jump of
   more than ``max_counter_jump`` is rejected (the frame becomes the reference, so a sender that
   restarted is accepted again from its next frame), the gaps within it are counted as lost --
   except a *resync*: a sensor node whose alive counter is the counter of the SYNC it answers
   (``sync_counter`` set by the receiver as it sends each SYNC) and that was silent through
   more SYNCs than ``max_counter_jump`` allows answers again with the counter of a SYNC the
   receiver did send since its last accepted frame. Its jump says only that SYNCs went
   unanswered (the node was stalled; the receiver's sample ages and sensor timeout supervise
   that, in time), not that frames were lost or that the sequence is broken: accepted, counted
   in :attr:`resyncs`, neither rejected nor lost. A counter ahead of the newest SYNC sent is a
   true jump and rejected as before;
4. every raw signal value within its DBC minimum and maximum (cantools does not range-check).

The check is pure (the receive time is an argument) and never raises: :meth:`FrameChecker.check`
returns :data:`ACCEPTED` or a :class:`Reject` reason and counts every rejection by reason.
:func:`make_checker` picks the integrity a codec has.
"""

from __future__ import annotations

from enum import IntEnum
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # only for annotations: contract.py imports e2e.py, which imports this module
    from hydrarc.dbc.contract import MessageCodec

__all__ = ["ACCEPTED", "Reject", "Integrity", "UNPROTECTED", "FrameChecker", "make_checker"]

ACCEPTED = 0  #: :meth:`FrameChecker.check` result for an accepted frame


class Reject(IntEnum):
    """Why a frame was rejected (the value is what :meth:`FrameChecker.check` returns)."""

    DLC = 1             #: DLC or data length differs from the DBC's (cantools would trim or pad)
    CRC = 2             #: byte 0 is not the CRC-8 over data ID and payload
    COUNTER_INVALID = 3  #: the counter is a value the sender never sends (the alive counter's 15)
    COUNTER_REPEAT = 4  #: same counter as the last frame: stale or stuck sender
    COUNTER_JUMP = 5    #: counter advanced by more than ``max_counter_jump``: too many frames lost
    RANGE = 6           #: a raw signal value outside its DBC minimum/maximum
    MALFORMED = 7       #: not a byte string at all (never raised, counted)


class Integrity:
    """A message's own protection, read from its raw payload (step 2 of the module docstring).

    :meth:`check` returns :data:`ACCEPTED` or a :class:`Reject` reason and leaves the frame's
    counter in :attr:`counter`; ``modulus`` is the counter's sequence length (0: no counter, no
    sequence check). This base class is no protection at all.
    """

    __slots__ = ("counter",)
    modulus = 0
    #: the largest ``max_counter_jump`` that means anything (the modulus minus one)
    max_jump = 0

    def __init__(self) -> None:
        self.counter = -1

    def check(self, data: bytes | bytearray) -> int:  # noqa: ARG002 -- nothing to check
        return ACCEPTED


#: no protection but the DLC and the ranges (a CANopen PDO, EMCY, heartbeat)
UNPROTECTED = Integrity()


class FrameChecker:
    """Receiver-side check of one message (see the module docstring).

    Parameters
    ----------
    codec : MessageCodec
        The message's precompiled codec.
    max_counter_jump : int
        Largest accepted counter increment (1 accepts only consecutive frames; ``n`` tolerates
        ``n - 1`` lost frames in a row, counted in :attr:`lost`), ``1 .. integrity.max_jump``.
    check_sequence : bool
        False for event messages whose sender cannot keep a counter across sends (OPERATOR_CMD
        from one-shot ``hydrarcctl`` processes): an invalid counter is still rejected, repeats
        and jumps are not.
    integrity : Integrity or None
        The message's protection; None: the CRC-8 and alive counter of an E2E-protected codec
        (:class:`~hydrarc.dbc.e2e.E2eProtection`), else none.

    Attributes
    ----------
    values : tuple
        Physical values of the last accepted frame, in ``codec.signal_names`` order (empty before the first).
    last_accepted_ns : int | None
        ``now_ns`` of the last accepted frame.
    accepted, lost : int
        Frames accepted; frames missing in counter gaps of accepted frames.
    sync_counter : int | None
        For a sender whose alive counter is the SYNC's: the counter of the newest SYNC sent (the
        receiver sets it); None: no resync (see the module docstring).
    resyncs : int
        Frames accepted as a resync after the sender left more than ``max_counter_jump - 1``
        SYNCs unanswered.
    rejected : list[int]
        Rejections counted by reason, indexed by :class:`Reject` value (index 0 unused).
    """

    __slots__ = ("codec", "integrity", "max_counter_jump", "check_sequence", "values", "last_accepted_ns",
                 "accepted", "lost", "rejected", "sync_counter", "resyncs", "_last_counter", "_dlc",
                 "_integrity_check", "_modulus")

    def __init__(self, codec: MessageCodec, max_counter_jump: int = 2, check_sequence: bool = True,
                 integrity: Integrity | None = None) -> None:
        if integrity is None:
            from hydrarc.dbc.e2e import E2eProtection

            integrity = E2eProtection(codec) if codec.protected else UNPROTECTED
        if integrity.modulus and not 1 <= max_counter_jump <= integrity.max_jump:
            raise ValueError(f"max_counter_jump must be 1..{integrity.max_jump}, got {max_counter_jump}")
        self.codec = codec
        self.integrity = integrity
        self.max_counter_jump = max_counter_jump
        self.check_sequence = check_sequence and integrity.modulus > 0
        self._integrity_check = integrity.check
        self._modulus = integrity.modulus
        self._dlc = codec.dlc
        self.values: tuple = ()  # the last accepted frame's decoded values (() before the first)
        self.last_accepted_ns: int | None = None
        self.accepted = 0
        self.lost = 0
        self.rejected = [0] * (max(Reject) + 1)
        self.sync_counter: int | None = None
        self.resyncs = 0
        self._last_counter: int | None = None

    def reset(self, counter: int | None = None) -> None:
        """Forget the counter reference: the next valid frame is accepted with any counter; or, with
        ``counter``, as if the last accepted frame had carried it (a campaign placing the check
        right after a valid frame)."""
        self._last_counter = counter

    def check(self, data: bytes | bytearray, dlc: int, now_ns: int) -> int:
        """Check one received frame; returns :data:`ACCEPTED` (0) or a :class:`Reject` value.

        ``dlc`` is the frame's DLC as received, ``data`` its payload. Never raises.
        """
        try:
            reason = self._check(data, dlc, now_ns)
        except Exception:  # a frame check never raises: anything unforeseen is a counted reject
            reason = Reject.MALFORMED
        if reason:
            self.rejected[reason] += 1
        return reason

    def _check(self, data: bytes | bytearray, dlc: int, now_ns: int) -> int:
        n = self._dlc
        if dlc != n or len(data) != n:
            return Reject.DLC
        reason = self._integrity_check(data)
        if reason:
            return reason
        if self.check_sequence:
            counter = self.integrity.counter
            last = self._last_counter
            if last is not None:
                delta = (counter - last) % self._modulus
                if delta == 0:
                    return Reject.COUNTER_REPEAT
                self._last_counter = counter  # a jump re-synchronises on this frame
                if delta > self.max_counter_jump:
                    sync = self.sync_counter
                    # the answer to a SYNC sent since the last accepted frame: SYNCs went
                    # unanswered (a stalled node), not frames lost -- a resync
                    if sync is None or delta > (sync - last) % self._modulus:
                        return Reject.COUNTER_JUMP
                    self.resyncs += 1
                else:
                    self.lost += delta - 1
            else:
                self._last_counter = counter
        values = self.codec.decode_checked(data)
        if values is None:
            return Reject.RANGE
        self.values = values
        self.last_accepted_ns = now_ns
        self.accepted += 1
        return ACCEPTED

    @property
    def rejected_total(self) -> int:
        """All rejections of this message."""
        return sum(self.rejected)

    def rejected_by_reason(self) -> dict[str, int]:
        """Non-zero rejection counts by reason name (for the daemon's summary JSON)."""
        return {r.name: self.rejected[r] for r in Reject if self.rejected[r]}


def make_checker(codec: MessageCodec, *, max_counter_jump: int = 2, check_sequence: bool = True,
                 sync_counter_overflow: int | None = None) -> FrameChecker:
    """The checker with the integrity ``codec`` has: CRC-8 and alive counter for an E2E-protected
    codec, the CANopen SYNC counter for the SYNC of a producer with ``sync_counter_overflow``
    (0x1019), else none. ``check_sequence`` False turns the counter sequence off (and leaves the
    SYNC counter unchecked)."""
    if codec.protected:
        return FrameChecker(codec, max_counter_jump=max_counter_jump, check_sequence=check_sequence)
    if sync_counter_overflow is not None and check_sequence:
        from hydrarc.dbc.pdo import SyncCounter

        return FrameChecker(codec, max_counter_jump, integrity=SyncCounter(codec, sync_counter_overflow))
    return FrameChecker(codec, max_counter_jump, check_sequence=False, integrity=UNPROTECTED)
