"""Fuzz over the real socket: 100 000 random and mutated datagrams into a PX4 vehicle port."""

from __future__ import annotations

import random
import socket
import struct
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as dialect

from sim_vehicle.emulator import EmulatorConfig
from tests.emulator.support import running
from tests.netutil import free_port

BATCHES, PER_BATCH = 1000, 100  # 100 000 bad datagrams, a command after every batch


def _random_clean(rng: random.Random) -> bytes:
    """Random bytes without any MAVLink start marker: exactly one 'bad prefix' drop."""
    return bytes(
        rng.choice([b for b in range(256) if b not in (0xFD, 0xFE)])
        for _ in range(rng.randint(1, 40))
    )


def _wait_for(
    sock: socket.socket, parser: dialect.MAVLink, cond: object, timeout: float = 10.0
) -> dialect.MAVLink_message:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        data, _ = sock.recvfrom(65536)
        for msg in parser.parse_buffer(data) or []:
            if cond(msg):
                return msg
    pytest.fail("no reply from the vehicle")


@pytest.mark.timeout(240)
def test_fuzz_datagrams_are_dropped_counted_and_never_stall() -> None:
    port = free_port(socket.SOCK_DGRAM)
    rng = random.Random(20261213)
    gcs = dialect.MAVLink(None, 255, 190)
    base = bytearray(gcs.heartbeat_encode(6, 8, 0, 0, 4).pack(gcs))
    command = gcs.command_long_encode(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0).pack(gcs)
    config = EmulatorConfig(count=1, flavour="px4", base_port=port, px4_local_base=0)
    with running(config) as em, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", port))
        sock.settimeout(5.0)
        parser = dialect.MAVLink(None)
        parser.robust_parsing = True
        vehicle = em.endpoints[0].address
        exact_bad = exact_unknown = chaos = 0
        for batch in range(BATCHES):
            deterministic = batch < BATCHES // 2  # first half: one known drop per datagram
            if batch == BATCHES // 2:
                c = em.vehicles[0].counters  # every datagram so far is processed (ACKed)
                assert (c.bad, c.unknown) == (exact_bad, exact_unknown)
                assert c.received == c.unsupported == batch
            for _ in range(PER_BATCH):
                kind = rng.randrange(4) if deterministic else 4
                frame = bytearray(base)
                if kind == 0:  # wrong CRC
                    frame[-1 - rng.randrange(2)] ^= 1 << rng.randrange(8)
                    exact_bad += 1
                elif kind == 1:  # truncated frame
                    frame = frame[: rng.randrange(1, len(frame) - 1)]
                    exact_bad += 1
                elif kind == 2:  # unknown message id (0xFFxxxx is unassigned)
                    msgid = 0xFF0000 | rng.randrange(1 << 16)
                    frame = bytearray(struct.pack("<BBBBBBB", 0xFD, 2, 0, 0, 0, 255, 190))
                    frame += msgid.to_bytes(3, "little") + bytes([1, 2]) + rng.randbytes(2)
                    exact_unknown += 1
                elif kind == 3:
                    frame = bytearray(_random_clean(rng))
                    exact_bad += 1
                else:  # chaos: random bytes, or a frame with random bytes overwritten
                    chaos += 1
                    if rng.random() < 0.5:
                        frame = bytearray(rng.randbytes(rng.randint(1, 300)))
                    else:
                        for _ in range(rng.randint(1, 4)):
                            frame[rng.randrange(len(frame))] = rng.randrange(256)
                sock.sendto(bytes(frame), vehicle)
            sock.sendto(command, vehicle)  # flow control and liveness: wait for its ACK
            ack = _wait_for(sock, parser, lambda m: m.get_type() == "COMMAND_ACK")
            assert ack.result == 3 and ack.target_system == 255
        _wait_for(sock, parser, lambda m: m.get_type() == "HEARTBEAT")
        c = em.vehicles[0].counters
        assert c.unsupported == BATCHES  # every command answered
        # Chaos datagrams: each is dropped at least once (a chance valid frame aside).
        dropped = c.bad + c.unknown - exact_bad - exact_unknown
        assert dropped + (c.received - BATCHES) >= chaos
