"""The emulator's MAVLink boundary: framing, parsing, signing (pymavlink ardupilotmega v2).

`Encoder` packs messages as one vehicle (srcSystem = sysid, component 1) with its own
sequence numbers; `Parser` turns a connection's bytes into decoded messages and counts what
it drops. Message objects are the dialect's own classes; `MAV` builds them.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Any

from fastcrc import crc16
from pymavlink.dialects.v20 import ardupilotmega as dialect

from vehicle_link import signing

Message = Any  # a pymavlink MAVLink_message (the dialect is untyped for mypy here)

#: A message factory: MAV.heartbeat_encode(...) etc. build messages without sending them.
MAV = dialect.MAVLink(None, 0, 0)

COMPONENT_ID = 1
_HEADER = struct.Struct("<BBBBBBBHB")
#: Messages without array fields: decoded by the fast path (everything else by pymavlink).
_SIMPLE = {
    msg_id: cls
    for msg_id, cls in dialect.mavlink_map.items()
    if all(n == 0 for n in cls.array_lengths)
}


class Encoder:
    """Packs messages for one vehicle; optionally signs them."""

    def __init__(self, sysid: int, key: bytes | None = None) -> None:
        self._mav = dialect.MAVLink(None, sysid, COMPONENT_ID)
        self._signed = key is not None
        if key is not None:
            self._mav.signing.secret_key = key
            self._mav.signing.sign_outgoing = True
            self._mav.signing.timestamp = signing.timestamp()
        self.sent = 0
        self.pack_errors = 0

    def pack(self, msg: Message) -> bytes:
        cls = type(msg)
        if self._signed or cls.id not in _SIMPLE:
            data: bytes = msg.pack(self._mav)
        else:  # the lean path: same bytes as pymavlink, a third of the time
            payload = cls.unpacker.pack(*[getattr(msg, f) for f in cls.ordered_fieldnames])
            n = len(payload)
            while n > 1 and payload[n - 1] == 0:  # MAVLink 2 trims trailing zeros
                n -= 1
            mav, msg_id = self._mav, cls.id
            head = _HEADER.pack(
                0xFD, n, 0, 0, mav.seq, mav.srcSystem, 1, msg_id & 0xFFFF, msg_id >> 16
            )
            body = head + payload[:n]
            crc = crc16.mcrf4xx(body[1:] + bytes((cls.crc_extra,)), 0xFFFF)
            data = body + bytes((crc & 0xFF, crc >> 8))
        self._mav.seq = (self._mav.seq + 1) & 0xFF
        self.sent += 1
        return data

    def pack_all(self, msgs: list[Message]) -> bytes:
        """The messages framed back to back; one with an unpackable field is left out and
        counted (a bug to fix, never a reason to drop the link)."""
        out = []
        for msg in msgs:
            try:
                out.append(self.pack(msg))
            except (struct.error, ValueError, OverflowError, TypeError):
                self.pack_errors += 1
        return b"".join(out)


@dataclass
class Counters:
    """Per-vehicle input accounting (all since start)."""

    received: int = 0  # messages decoded
    bad: int = 0  # bad prefix, CRC, truncation, bad signature
    unknown: int = 0  # unknown message ids
    unsigned: int = 0  # rejected: unsigned, wrongly signed or replayed (signing required)
    foreign: int = 0  # addressed to another system
    unsupported: int = 0  # commands answered MAV_RESULT_UNSUPPORTED
    reasons: dict[str, int] = field(default_factory=dict)


def _fast_frames(data: bytes, out: list[Message]) -> int:
    """Decode the leading run of plain (unsigned, array-free, intact) MAVLink 2 frames of
    data into out; return the offset of the first byte left for the full parser."""
    pos, end = 0, len(data)
    while end - pos >= 12 and data[pos] == 0xFD and data[pos + 2] == 0:
        _, mlen, _, compat, seq, sysid, compid, low, high = _HEADER.unpack_from(data, pos)
        msg_id = low | high << 16
        cls = _SIMPLE.get(msg_id)
        stop = pos + 10 + mlen + 2
        if cls is None or stop > end:
            break
        frame = data[pos:stop]
        crc = crc16.mcrf4xx(frame[1:-2] + bytes((cls.crc_extra,)), 0xFFFF)
        if crc != frame[-2] | frame[-1] << 8:
            break
        payload = frame[10:-2].ljust(cls.unpacker.size, b"\0")[: cls.unpacker.size]
        wire = cls.unpacker.unpack(payload)
        msg = cls(*[wire[i] for i in cls.orders])
        msg._signed, msg._msgbuf, msg._payload, msg._crc = (
            False,
            bytearray(frame),
            frame[10:-2],
            crc,
        )
        msg._header = dialect.MAVLink_header(msg_id, 0, compat, mlen, seq, sysid, compid)
        out.append(msg)
        pos = stop
    return pos


class Parser:
    """Decodes one connection's byte stream; never raises on bad input."""

    def __init__(self, counters: Counters, key: bytes | None = None) -> None:
        self._mav = dialect.MAVLink(None, 0, 0)
        self._mav.robust_parsing = True
        self._counters = counters
        self._key = key
        self._signatures = None if key is None else signing.SignatureCheck(key)

    def parse(self, data: bytes) -> list[Message]:
        """Messages decoded from data (plus whatever was buffered before)."""
        out: list[Message] = []
        if self._key is None and self._mav.buf_len() == 0:
            start = _fast_frames(data, out)
            self._counters.received += len(out)
            if start == len(data):
                return out
            data = data[start:]
        try:
            msgs = self._mav.parse_buffer(data) or []
        except Exception as exc:  # pymavlink can raise on pathological input
            self._drop(type(exc).__name__)
            self._mav.buf, self._mav.buf_index = bytearray(), 0
            return out
        for msg in msgs:
            if isinstance(msg, dialect.MAVLink_bad_data):
                self._drop(str(msg.reason).split(" ", maxsplit=1)[0])
            elif isinstance(msg, dialect.MAVLink_unknown):
                self._counters.unknown += 1
            elif self._signatures is not None and not self._signatures.accept(
                bytes(msg.get_msgbuf()), signing.timestamp()
            ):
                self._counters.unsigned += 1
            else:
                self._counters.received += 1
                out.append(msg)
        return out

    def parse_datagram(self, data: bytes) -> list[Message]:
        """Messages of one UDP datagram; a frame cut short at its end is dropped (truncated)."""
        out = self.parse(data)
        if self._mav.buf_len() > 0:
            self._drop("Truncated")
            self._mav.buf, self._mav.buf_index = bytearray(), 0
            self._mav.expected_length = dialect.HEADER_LEN_V1 + 2
        return out

    def _drop(self, reason: str) -> None:
        self._counters.bad += 1
        self._counters.reasons[reason] = self._counters.reasons.get(reason, 0) + 1
