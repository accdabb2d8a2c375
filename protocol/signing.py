"""MAVLink 2 signing keys: parsing (hex or passphrase), loading (file, environment), timestamps.

A passphrase is hashed to 32 bytes with SHA-256, as MAVProxy's ``signing setup`` does; 64 hex digits
are taken as the key itself. Keys come from a file or an environment variable so that they never
appear on the process list; nothing here logs or returns the key in text form.
"""

from __future__ import annotations

import hashlib
import os
import re

from protocol.errors import ConfigError

__all__ = [
    "SIGNING_EPOCH_UNIX_S",
    "key_from_text",
    "load_key",
    "signing_timestamp",
    "key_fingerprint",
]

SIGNING_EPOCH_UNIX_S = 1420070400  # 2015-01-01T00:00:00Z, the MAVLink signing epoch
_HEX64 = re.compile(r"^[0-9a-fA-F]{64}$")


def key_from_text(text: str, *, option: str = "--signing-key") -> bytes:
    """32-byte key from 64 hex digits, or SHA-256 of a passphrase (MAVProxy's rule)."""
    t = text.strip()
    if not t:
        raise ConfigError(option, "the signing key is empty")
    if _HEX64.match(t):
        return bytes.fromhex(t)
    return hashlib.sha256(t.encode("utf-8")).digest()


def load_key(*, file: str | None = None, env: str | None = None, option: str = "--signing-key-file") -> bytes | None:
    """The key from ``file`` (first line) or environment variable ``env``; None if neither is given.

    Raises
    ------
    ConfigError
        The file cannot be read, the variable is unset, or the key is empty.
    """
    if file:
        try:
            with open(file, encoding="utf-8") as f:
                text = f.readline()
        except OSError as exc:
            raise ConfigError(option, f"cannot read key file {file!r}: {exc.strerror}") from None
        return key_from_text(text, option=option)
    if env:
        env_text = os.environ.get(env)
        if env_text is None:
            raise ConfigError("--signing-key-env", f"environment variable {env} is not set")
        return key_from_text(env_text, option="--signing-key-env")
    return None


def signing_timestamp(unix_time_s: float) -> int:
    """MAVLink signing timestamp for a wall-clock time: 10 us units since 2015-01-01."""
    return int(max(0.0, unix_time_s - SIGNING_EPOCH_UNIX_S) * 100_000)


def key_fingerprint(key: bytes) -> str:
    """A short, non-reversible name for a key (first 4 bytes of SHA-256 of it), safe to log."""
    return hashlib.sha256(b"rollpilot-key-id:" + key).hexdigest()[:8]
