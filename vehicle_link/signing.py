"""MAVLink 2 signature check, strict: a frame's HMAC first, then its stream's timestamp.

A signed frame ends with a 13-byte block: link id (1 byte), timestamp (6 bytes, little
endian, 10 µs units since 2015-01-01 00:00 UTC) and signature (the first 6 bytes of
SHA-256(key + the frame up to the signature)). A stream is (link id, system id, component
id); its timestamps must grow, so a replayed frame is refused. Only a frame whose HMAC is
right moves its stream's timestamp: pymavlink records the timestamp before it checks the
HMAC, so a single forged frame with a far-future timestamp would lock the genuine sender out.
Standard library only, so that both the agent and the emulator can use it. Also the
signing key files (`read_key_file`).
"""

from __future__ import annotations

import hashlib
import hmac
import os
import stat
import time
from pathlib import Path

#: Unix time (s) of the signing epoch, 2015-01-01 00:00 UTC.
EPOCH = 1420070400
#: How far (10 µs units: 60 s) a new stream's first timestamp may be behind the receiver's.
NEW_STREAM_SLACK = 6_000_000
_SIGNED_FLAG = 0x01
#: The shortest signed frame, bytes: header 10, empty payload, checksum 2, signature block 13.
_MIN_FRAME = 10 + 2 + 13


def timestamp(unix: float | None = None) -> int:
    """The signing timestamp of Unix time `unix` (s; default now): 10 µs units since EPOCH."""
    return int(((time.time() if unix is None else unix) - EPOCH) * 100_000)


def frame_timestamp(frame: bytes) -> int:
    """The timestamp (10 µs units since EPOCH) of a signed frame."""
    return int.from_bytes(frame[-12:-6], "little")


class SignatureCheck:
    """The signature check of one receiver: the last accepted timestamp of each stream."""

    def __init__(self, key: bytes) -> None:
        self._key = key
        self.stamps: dict[tuple[int, int, int], int] = {}

    def accept(self, frame: bytes, now: int) -> bool:
        """True for a signed MAVLink 2 frame (its bytes as on the wire) whose signature is
        right and whose timestamp is past its stream's last one (for a new stream: at most
        NEW_STREAM_SLACK behind `now`, the receiver's own timestamp); only then does the
        timestamp become its stream's last one."""
        if len(frame) < _MIN_FRAME or frame[0] != 0xFD or not frame[2] & _SIGNED_FLAG:
            return False
        expected = hashlib.sha256(self._key + frame[:-6]).digest()[:6]
        if not hmac.compare_digest(expected, frame[-6:]):
            return False
        stream = (frame[-13], frame[5], frame[6])
        stamp, last = frame_timestamp(frame), self.stamps.get(stream)
        if stamp <= last if last is not None else stamp + NEW_STREAM_SLACK < now:
            return False
        self.stamps[stream] = stamp
        return True


def read_key_file(path: Path, option: str = "--signing-key") -> bytes:
    """The signing key of a key file (see `read_key`). Like ssh, a file that group or others
    may access (mode & 0o077) is refused; errors are one line naming the option, the file and
    the reason, never the key."""
    try:
        with open(path, "rb") as file:
            mode = stat.S_IMODE(os.fstat(file.fileno()).st_mode)
            if os.name == "posix" and mode & 0o077:
                who = "others" if mode & 0o004 else "group" if mode & 0o040 else "group or others"
                how = "readable" if mode & 0o044 else "accessible"
                raise ValueError(
                    f"{option}: {path} is {how} by {who} (mode {mode:04o}); chmod 600 it"
                )
            data = file.read()
    except OSError as exc:
        raise ValueError(f"{option}: cannot read {path}: {exc.strerror or exc}") from None
    return read_key(data)


def read_key(data: bytes) -> bytes:
    """A 32-byte signing key from a key file: raw 32 bytes, 64 hex digits, or a passphrase
    (hashed with SHA-256, as MAVProxy's `signing setup` does)."""
    text = data.strip()
    if len(data) == 32:
        return data
    try:
        raw = bytes.fromhex(text.decode("ascii"))
        if len(raw) == 32:
            return raw
    except (UnicodeDecodeError, ValueError):
        pass
    return hashlib.sha256(text).digest()
