"""Frames in: the dispatch by frame ID and the counts of what came (pure).

Every received frame reaches :meth:`FrameIntake.on_frame`, which hands it to the handler its
frame ID was bound to at start-up (a dict built once: no lookup by name in the loop) -- the
device profile's frame edge binds its devices' frames, the operator slot the daemon's own
OPERATOR_CMD and OPERATOR_AUTH. A frame on another ID is counted: as *foreign* when it is one of
the daemon's own identifiers (another node sending on them, or an echo), else as *ignored*.

:meth:`FrameIntake.accept` is the one gate of a checked frame: it runs the message's
:class:`~hydrarc.dbc.checker.FrameChecker` and counts the E2E errors -- every rejection and every
frame lost in a counter gap -- that the supervisor's budget watches. A frame check never raises.
"""

from __future__ import annotations

from collections.abc import Callable

from hydrarc.dbc.checker import FrameChecker

__all__ = ["FrameIntake", "Handler"]

#: a bound receiver: ``handler(data, dlc, now_ns)``
Handler = Callable[[bytes | bytearray, int, int], None]


class FrameIntake:
    """The dispatch table, the checkers of every bound message and the counts of frames in.

    Attributes
    ----------
    checkers : dict[int, FrameChecker]
        Frame ID -> the checker of each message received (the shell's receive filter, the
        summary's rejections).
    e2e_errors : int
        Rejected frames and frames lost in counter gaps, of every checked message (monotonic).
    ignored_frames, foreign_frames : int
        Frames on no bound ID; on one of the daemon's own IDs (or error, remote, extended frames).
    """

    def __init__(self) -> None:
        self.checkers: dict[int, FrameChecker] = {}
        self._dispatch: dict[int, Handler] = {}
        self.own_ids: frozenset[int] = frozenset()
        self.e2e_errors = 0
        self.ignored_frames = 0
        self.foreign_frames = 0

    def bind(self, frame_id: int, handler: Handler, checker: FrameChecker | None = None) -> None:
        """Frames of ``frame_id`` go to ``handler``; ``checker`` is listed with the others."""
        self._dispatch[frame_id] = handler
        if checker is not None:
            self.checkers[frame_id] = checker

    def on_frame(self, arbitration_id: int, data: bytes | bytearray, dlc: int, now_ns: int) -> None:
        handler = self._dispatch.get(arbitration_id)
        if handler is not None:
            handler(data, dlc, now_ns)
        elif arbitration_id in self.own_ids:
            self.foreign_frames += 1  # another node sending on our identifiers (or our own echo)
        else:
            self.ignored_frames += 1

    def accept(self, ck: FrameChecker, data: bytes | bytearray, dlc: int, now_ns: int) -> bool:
        """Check one frame with ``ck``; False (an E2E error) when rejected. Counts the frames
        lost in a counter gap of an accepted one as E2E errors too."""
        lost = ck.lost
        if ck.check(data, dlc, now_ns):
            self.e2e_errors += 1
            return False
        self.e2e_errors += ck.lost - lost
        return True

    def rejected_by_message(self) -> dict[str, dict[str, int]]:
        """Rejected frames: message name -> reason name -> count (non-zero only)."""
        out: dict[str, dict[str, int]] = {}
        for ck in self.checkers.values():
            reasons = ck.rejected_by_reason()
            if reasons:
                out[ck.codec.name] = reasons
        return out

    def resynced_frames(self) -> dict[str, int]:
        """Frames accepted as a resync after their sender left SYNCs unanswered, by message
        (non-zero only; :class:`~hydrarc.dbc.checker.FrameChecker`)."""
        return {ck.codec.name: ck.resyncs for ck in self.checkers.values() if ck.resyncs}

    def lost_frames(self) -> dict[str, int]:
        """Frames lost in counter gaps, by message (non-zero only)."""
        return {ck.codec.name: ck.lost for ck in self.checkers.values() if ck.lost}
