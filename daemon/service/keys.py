"""The operator-command key and the freshness value store (start-up I/O, docs/security.md).

:func:`load_operator_key` reads the AES-128 key of authenticated CAN operator commands from
``operator_can.key_file`` or from the systemd credential ``operator_can.key_credential``
(``LoadCredential=NAME:/etc/hydrarc/operator-cmac.key`` in the unit; systemd puts it in
``$CREDENTIALS_DIRECTORY/NAME``, readable by the service only). The file holds 16 raw bytes, or
32 hex digits (whitespace around them ignored). A key that is missing, unreadable, readable by
other users or of the wrong size is a :class:`hydrarc.config.ConfigError` with one line: the
daemon exits 2 before it opens the bus.

:class:`FreshnessStore` keeps the last accepted freshness value in ``operator_can.freshness_file``
across restarts (else every recorded frame pair would replay after a restart): one line of
decimal digits, rewritten in place with one ``pwrite`` (a few microseconds, page cache, no
fsync in the loop), fsync'ed on close. A power loss can lose the writes of the last seconds
before it (the kernel writes dirty pages back within ~30 s): the frames accepted in that time
could be replayed once after the power comes back -- see docs/security.md.
"""

from __future__ import annotations

import os
import stat
import string
from pathlib import Path
from collections.abc import Mapping

from hydrarc.config import ConfigError
from hydrarc.dbc.secoc import FRESHNESS_MAX, KEY_BYTES

__all__ = ["load_operator_key", "parse_key", "FreshnessStore", "resolve_relative"]

_RECORD = 21  # 20 decimal digits (2**64 - 1 has 20) and a newline


def resolve_relative(value: str, config_path: str | Path | None) -> Path:
    """A path from the config: relative ones are relative to the config file's folder."""
    p = Path(value)
    if not p.is_absolute() and config_path is not None:
        p = Path(config_path).parent / p
    return p


def parse_key(data: bytes, where: str) -> bytes:
    """16 raw bytes, or 32 hex digits with optional surrounding whitespace -> the key."""
    text = data.strip()
    if len(text) == 2 * KEY_BYTES and all(chr(b) in string.hexdigits for b in text):
        return bytes.fromhex(text.decode("ascii"))
    if len(data) == KEY_BYTES:
        return bytes(data)
    raise ConfigError(f"{where}: expected an AES-128 key (16 bytes, or 32 hex digits), got {len(data)} bytes")


def load_operator_key(key_file: str | None, key_credential: str | None, config_path: str | Path | None,
                      environ: Mapping[str, str] | None = None, label: str | None = None) -> bytes:
    """The key named by the ``operator_can`` section; :class:`ConfigError` (one line) otherwise.
    ``label`` names the option in messages (default ``operator_can.key_file`` / ``..._credential``)."""
    env = os.environ if environ is None else environ
    if key_credential is not None:
        key = label or "operator_can.key_credential"
        directory = env.get("CREDENTIALS_DIRECTORY")
        if not directory:
            raise ConfigError(f"{key}: $CREDENTIALS_DIRECTORY is not set (LoadCredential={key_credential}:<file> "
                              f"in the unit, docs/security.md)")
        path = Path(directory) / key_credential
        check_others = False  # systemd's credential directory is the service's alone
    elif key_file is not None:
        key = label or "operator_can.key_file"
        path = resolve_relative(key_file, config_path)
        check_others = True
    else:
        raise ConfigError("operator_can: mode authenticated needs key_file or key_credential")
    where = f"{key}: {path}"
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read the key: {exc.strerror}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ConfigError(f"{where}: not a regular file")
        if check_others and st.st_mode & 0o007:
            raise ConfigError(f"{where}: readable by other users (mode {stat.S_IMODE(st.st_mode):04o}); "
                              f"chmod 0600 or 0640 it")
        data = os.read(fd, 4 * KEY_BYTES + 16)
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read the key: {exc.strerror}") from None
    finally:
        os.close(fd)
    return parse_key(data, where)


class FreshnessStore:
    """The persisted last accepted freshness value (see the module docstring)."""

    def __init__(self, path: Path, fd: int, value: int, created: bool) -> None:
        self.path = path
        self._fd = fd
        self.value = value       #: the value on disk (the last written)
        self.created = created   #: the file did not exist: a new key, starting at 0
        self.write_errors = 0

    @classmethod
    def open(cls, value: str, config_path: str | Path | None, label: str = "operator_can.freshness_file"
             ) -> FreshnessStore:
        """Open (or create, with value 0) the file; :class:`ConfigError` (one line) if it cannot
        be read, written, or does not hold a freshness value."""
        path = resolve_relative(value, config_path)
        where = f"{label}: {path}"
        created = False
        try:
            try:
                fd = os.open(path, os.O_RDWR | os.O_NOFOLLOW | os.O_CLOEXEC)
            except FileNotFoundError:
                fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
                created = True
                os.write(fd, b"0".rjust(_RECORD - 1, b"0") + b"\n")
                os.fsync(fd)
            text = os.pread(fd, 64, 0)
        except OSError as exc:
            raise ConfigError(f"{where}: {exc.strerror}") from None
        digits = text.strip()
        if not digits.isdigit() or int(digits) > FRESHNESS_MAX:
            os.close(fd)
            raise ConfigError(f"{where}: does not hold a freshness value (decimal digits), got {text[:24]!r}")
        return cls(path, fd, int(digits), created)

    def write(self, value: int) -> bool:
        """Record ``value`` (one pwrite, no fsync); False (counted) if the write failed."""
        try:
            os.pwrite(self._fd, b"%020d\n" % value, 0)
        except OSError:
            self.write_errors += 1
            return False
        self.value = value
        return True

    def close(self) -> None:
        """fsync and close (at shutdown)."""
        if self._fd < 0:
            return
        try:
            os.fsync(self._fd)
        except OSError:
            self.write_errors += 1
        os.close(self._fd)
        self._fd = -1
