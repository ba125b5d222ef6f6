"""Authenticated operator commands on CAN, in the manner of AUTOSAR SecOC (pure).

An authenticated operator command is two classic frames (``dbc/hydrarc.dbc``, docs/security.md):
the unchanged OPERATOR_CMD (0x300, with its E2E CRC and counter) and, right after it,
OPERATOR_AUTH (0x301) carrying

* ``OPERATOR_AUTH_Freshness``: the :data:`FRESHNESS_BITS` least significant bits of the sender's
  64-bit freshness value ``FV`` (a counter, +1 per command, never reused);
* ``OPERATOR_AUTH_Mac``: the :data:`MAC_BITS` most significant bits of the AES-128-CMAC
  (NIST SP 800-38B, RFC 4493) over the SecOC *data to authenticator*::

      DataId (0x0300, 2 bytes big-endian) || OPERATOR_CMD payload (8 bytes) || FV (8 bytes big-endian)

The receiver reconstructs the full freshness value from the last one it accepted (AUTOSAR's
freshness value management with a truncated counter): with ``last`` the last accepted value and
``t`` the received bits, the candidate is ``upper(last) || t`` if ``t`` > the low bits of
``last``, else ``(upper(last) + 1) || t`` -- always greater than ``last``. The candidate is
accepted only when the MAC verifies; then it becomes ``last``. A frame pair replayed off the bus
therefore fails: its MAC was made with a freshness value <= ``last``. To tell a replay from a
forgery (both are rejected), a failed frame is checked a second time against ``upper(last) || t``
(<= ``last``): a genuine old frame verifies there and is counted as a replay.

AES and CMAC are the ``cryptography`` package's (OpenSSL); nothing here is home-made crypto.
Pure: no clock, no I/O; receive times are arguments.
"""

from __future__ import annotations

import hmac
from array import array
from enum import IntEnum

from cryptography.hazmat.primitives import cmac
from cryptography.hazmat.primitives.ciphers import algorithms

__all__ = [
    "KEY_BYTES", "FRESHNESS_BITS", "MAC_BITS", "FRESHNESS_MAX", "AuthVerdict", "OperatorAuthenticator",
    "AuthAlarmConfig", "OperatorAuthReceiver", "data_to_authenticator",
]

KEY_BYTES = 16            #: AES-128
FRESHNESS_BITS = 12       #: truncated freshness value in OPERATOR_AUTH
MAC_BITS = 40             #: truncated MAC in OPERATOR_AUTH
FRESHNESS_MAX = (1 << 64) - 1
_LOW_MASK = (1 << FRESHNESS_BITS) - 1
_MAC_BYTES = MAC_BITS // 8
_MAC_MASK = (1 << MAC_BITS) - 1


class AuthVerdict(IntEnum):
    """Outcome of :meth:`OperatorAuthReceiver.verify`."""

    ACCEPTED = 0
    BAD_MAC = 1     #: the MAC does not verify (forgery, wrong key, or a sender out of the window)
    REPLAY = 2      #: a genuine frame pair whose freshness value was already used (or is older)
    EXHAUSTED = 3   #: the freshness counter would pass 2**64 - 1 (a new key is needed)


def data_to_authenticator(data_id: int, payload: bytes | bytearray, freshness: int) -> bytes:
    """The bytes the MAC covers: data ID (2 bytes BE), the payload, the full freshness (8 bytes BE)."""
    return data_id.to_bytes(2, "big") + bytes(payload) + freshness.to_bytes(8, "big")


class OperatorAuthenticator:
    """Truncated AES-128-CMAC of one data ID (the OPERATOR_CMD frame ID)."""

    __slots__ = ("_algorithm", "data_id")

    def __init__(self, key: bytes, data_id: int) -> None:
        if len(key) != KEY_BYTES:
            raise ValueError(f"AES-128 key must be {KEY_BYTES} bytes, got {len(key)}")
        self._algorithm = algorithms.AES(bytes(key))
        self.data_id = data_id

    def mac(self, payload: bytes | bytearray, freshness: int) -> int:
        """The :data:`MAC_BITS` most significant bits of the CMAC, as an unsigned integer."""
        c = cmac.CMAC(self._algorithm)
        c.update(data_to_authenticator(self.data_id, payload, freshness))
        return int.from_bytes(c.finalize()[:_MAC_BYTES], "big")

    def authenticator(self, payload: bytes | bytearray, freshness: int) -> tuple[int, int]:
        """``(OPERATOR_AUTH_Freshness, OPERATOR_AUTH_Mac)`` for a sender (hydrarcctl)."""
        if not 0 <= freshness <= FRESHNESS_MAX:
            raise ValueError(f"freshness value must be 0..2**64-1, got {freshness}")
        return freshness & _LOW_MASK, self.mac(payload, freshness)


class AuthAlarmConfig:
    """When authentication failures raise the alarm: ``burst`` failures within ``window_ns``;
    it clears after ``clear_ns`` without a failure."""

    __slots__ = ("burst", "window_ns", "clear_ns")

    def __init__(self, burst: int, window_ns: int, clear_ns: int) -> None:
        if burst < 1 or window_ns <= 0 or clear_ns <= 0:
            raise ValueError("alarm burst, window and clear time must be positive")
        self.burst = burst
        self.window_ns = window_ns
        self.clear_ns = clear_ns


class OperatorAuthReceiver:
    """The daemon's side: reconstruct, verify, remember the freshness value; count and alarm.

    Parameters
    ----------
    authenticator : OperatorAuthenticator
    last_freshness : int
        The last freshness value accepted (from the persisted store; 0 on a new key: the first
        command must carry 1 or more).
    alarm : AuthAlarmConfig

    Attributes
    ----------
    last_freshness : int
        Changes only on an accepted command (the shell persists it).
    accepted, bad_mac, replayed, exhausted : int
        Counted verdicts.
    alarm_active : bool
        Updated by :meth:`verify` and :meth:`update_alarm`.
    alarms : int
        Times the alarm was raised.
    """

    __slots__ = ("_auth", "last_freshness", "accepted", "bad_mac", "replayed", "exhausted",
                 "alarm_active", "alarms", "_cfg", "_fail_ns", "_fail_pos", "_last_fail_ns")

    def __init__(self, authenticator: OperatorAuthenticator, last_freshness: int, alarm: AuthAlarmConfig) -> None:
        if not 0 <= last_freshness <= FRESHNESS_MAX:
            raise ValueError(f"freshness value must be 0..2**64-1, got {last_freshness}")
        self._auth = authenticator
        self.last_freshness = last_freshness
        self.accepted = self.bad_mac = self.replayed = self.exhausted = 0
        self.alarm_active = False
        self.alarms = 0
        self._cfg = alarm
        # receive times of the last ``burst`` failures (ring buffer, preallocated)
        self._fail_ns = array("q", [0] * alarm.burst)
        self._fail_pos = 0
        self._last_fail_ns: int | None = None

    @property
    def failures(self) -> int:
        """Authentication failures of every kind."""
        return self.bad_mac + self.replayed + self.exhausted

    def reconstruct(self, freshness_low: int) -> int:
        """The full freshness value a received low part stands for (always > :attr:`last_freshness`)."""
        last = self.last_freshness
        upper = last & ~_LOW_MASK
        if freshness_low > (last & _LOW_MASK):
            return upper | freshness_low
        return (upper + (1 << FRESHNESS_BITS)) | freshness_low

    def verify(self, payload: bytes | bytearray, freshness_low: int, mac: int, now_ns: int) -> AuthVerdict:
        """Check one OPERATOR_CMD payload and its OPERATOR_AUTH values; never raises."""
        candidate = self.reconstruct(freshness_low & _LOW_MASK)
        if candidate > FRESHNESS_MAX:
            self.exhausted += 1
            self._failed(now_ns)
            return AuthVerdict.EXHAUSTED
        received = (mac & _MAC_MASK).to_bytes(_MAC_BYTES, "big")
        if hmac.compare_digest(self._auth.mac(payload, candidate).to_bytes(_MAC_BYTES, "big"), received):
            self.last_freshness = candidate
            self.accepted += 1
            return AuthVerdict.ACCEPTED
        old = candidate - (1 << FRESHNESS_BITS)  # the same low bits, one window back: <= last
        if old >= 0 and hmac.compare_digest(self._auth.mac(payload, old).to_bytes(_MAC_BYTES, "big"), received):
            self.replayed += 1
            verdict = AuthVerdict.REPLAY
        else:
            self.bad_mac += 1
            verdict = AuthVerdict.BAD_MAC
        self._failed(now_ns)
        return verdict

    def _failed(self, now_ns: int) -> None:
        cfg = self._cfg
        ring = self._fail_ns
        ring[self._fail_pos] = now_ns
        self._fail_pos = (self._fail_pos + 1) % cfg.burst
        self._last_fail_ns = now_ns
        # the oldest of the last ``burst`` failures is where the ring will write next
        if self.failures >= cfg.burst and now_ns - ring[self._fail_pos] <= cfg.window_ns:
            if not self.alarm_active:
                self.alarms += 1
            self.alarm_active = True

    def update_alarm(self, now_ns: int) -> bool:
        """Clear the alarm after ``clear_ns`` without a failure; returns :attr:`alarm_active`."""
        if self.alarm_active and self._last_fail_ns is not None \
                and now_ns - self._last_fail_ns > self._cfg.clear_ns:
            self.alarm_active = False
        return self.alarm_active
