"""The MAVLink 2 signing key of a swarm, read the way both sides of the link read it.

MAVLink 2 message signing (https://mavlink.io/en/guide/message_signing.html) appends to each
frame a 48-bit SHA-256 signature made with a 32-byte secret key shared by the vehicle and the
ground station. A swarm has one key, in a file named by ``mavlink: {signing_key_file: PATH}``
(relative to the swarm file) or ``--mavlink-signing-key PATH`` on ``sim`` and ``fly``. The
file holds either 64 hexadecimal digits (the key itself) or a passphrase, whose SHA-256 digest
is the key, as MAVProxy's ``signing setup PASSPHRASE`` makes it, so that a key set up with
MAVProxy or QGroundControl from a passphrase is the same key here. Surrounding white space
(a trailing newline) is ignored. Pure Python (hashlib).
"""

from __future__ import annotations

import hashlib
import os
import re

from transformars.errors import SwarmFileError

__all__ = ["KEY_BYTES", "MAX_KEY_FILE_BYTES", "key_from_text", "read_signing_key"]

KEY_BYTES = 32
"""Length of a MAVLink 2 signing key, bytes."""

MAX_KEY_FILE_BYTES = 4096
"""Largest key file read, bytes (a passphrase is a line)."""

_HEX_KEY = re.compile(r"[0-9A-Fa-f]{64}")


def key_from_text(text: str) -> bytes:
    """The 32-byte key of a key file's text: 64 hex digits, else the SHA-256 of the
    passphrase (UTF-8). Raises ValueError for an empty text."""
    s = text.strip()
    if not s:
        raise ValueError("empty: write 64 hex digits or a passphrase")
    if _HEX_KEY.fullmatch(s):
        return bytes.fromhex(s)
    return hashlib.sha256(s.encode("utf-8")).digest()


def read_signing_key(path: str | os.PathLike) -> bytes:
    """Read a signing key file (see the module docstring).

    Raises
    ------
    transformars.errors.SwarmFileError
        For a file that cannot be read, is too large, is not UTF-8 or is empty (field
        ``mavlink.signing_key_file``).
    """
    p = os.fspath(path)
    field = "mavlink.signing_key_file"
    try:
        with open(p, "rb") as f:
            raw = f.read(MAX_KEY_FILE_BYTES + 1)
    except OSError as exc:
        raise SwarmFileError(p, None, field, f"cannot read the signing key: "
                                             f"{exc.strerror or exc}") from None
    if len(raw) > MAX_KEY_FILE_BYTES:
        raise SwarmFileError(p, None, field, f"a signing key file is at most "
                                             f"{MAX_KEY_FILE_BYTES} bytes")
    try:
        return key_from_text(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise SwarmFileError(p, None, field, "not UTF-8 text (64 hex digits or a "
                                             "passphrase)") from None
    except ValueError as exc:
        raise SwarmFileError(p, None, field, str(exc)) from None
