"""MAVLink 2 signing over a real TCP socket: unsigned or wrongly signed input is rejected."""

from __future__ import annotations

import hashlib
import socket
import time
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as dialect

from sim_vehicle.emulator import EmulatorConfig
from tests.emulator.support import running
from vehicle_link.signing import read_key

KEY = hashlib.sha256(b"swarm test key").digest()


def _client(key: bytes | None) -> Any:
    mav = dialect.MAVLink(None, 255, 190)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = int((time.time() - 1420070400) * 100_000)
    return mav


def _acks(sock: socket.socket, parser: Any, until_command: int) -> list[Any]:
    """Every COMMAND_ACK received up to and including the one for until_command."""
    acks: list[Any] = []
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        for msg in parser.parse_buffer(sock.recv(65536)) or []:
            if msg.get_type() == "COMMAND_ACK":
                acks.append(msg)
                if msg.command == until_command:
                    return acks
    pytest.fail("no ACK")


@pytest.mark.timeout(30)
def test_signed_link_rejects_unsigned_forged_and_replayed_frames() -> None:
    config = EmulatorConfig(count=1, base_port=0, signing_key=KEY)
    with running(config) as em, socket.create_connection(em.endpoints[0].address, 5) as sock:
        sock.settimeout(5)
        parser = dialect.MAVLink(None)
        parser.signing.secret_key = KEY  # verifies the vehicle's signatures
        parser.signing.allow_unsigned_callback = lambda _mav, _id: False
        unsigned, forged, good = _client(None), _client(b"\x01" * 32), _client(KEY)
        forged.signing.timestamp = good.signing.timestamp + 10**9  # far in the future

        def frame(mav: Any, command: int) -> bytes:
            return bytes(mav.command_long_encode(1, 1, command, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav))

        genuine = frame(good, 31003)
        for data in (frame(unsigned, 31001), frame(forged, 31002), genuine, genuine):
            sock.sendall(data)  # the last one is a replay
        sock.sendall(frame(good, 31004))
        acks = _acks(sock, parser, 31004)  # TCP keeps the order: all before it are handled
        assert [a.command for a in acks] == [31003, 31004]
        assert parser.signing.goodsig_count >= 2  # the vehicle signs what it sends
        assert em.vehicles[0].counters.unsigned == 3  # unsigned, forged, replayed


def test_key_file_formats() -> None:
    assert read_key(KEY) == KEY
    assert read_key(KEY.hex().encode() + b"\n") == KEY
    assert read_key(b"swarm test key\n") == KEY
