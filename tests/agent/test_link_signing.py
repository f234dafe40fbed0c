"""MAVLink 2 signing on the agent's link: replayed frames are dropped, and a forged frame
with a far-future timestamp is dropped without locking out the genuine sender (a signed
test vehicle on a real loopback UDP socket, talking to `MavlinkLink` over `udpin`)."""

from __future__ import annotations

import asyncio
import socket
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from tests.netutil import free_port
from vehicle_link import signing
from vehicle_link.mavlink_io import LinkConfig, MavlinkLink, Message

pytestmark = pytest.mark.timeout(60)
KEY, WRONG_KEY = bytes(range(32)), bytes(range(1, 33))
WAIT = 10.0  # s
FAR_FUTURE = 100_000 * 86_400 * 365  # 10 µs units: a year


def _signer(key: bytes, stamp: int) -> mavlink.MAVLink:
    """An encoder for system 1, component 1 (an autopilot), signing on link id 0."""
    mav = mavlink.MAVLink(None, 1, mavlink.MAV_COMP_ID_AUTOPILOT1)
    mav.signing.secret_key, mav.signing.sign_outgoing = key, True
    mav.signing.timestamp, mav.signing.link_id = stamp, 0
    return mav


def _heartbeat() -> Message:
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4, 3, 3
    )


def _ack(command: int) -> Message:
    return mavlink.MAVLink_command_ack_message(command, mavlink.MAV_RESULT_ACCEPTED, 0, 0, 250, 0)


class Vehicle:
    """A signed vehicle on a UDP socket: `frame` packs (each frame newer than the last),
    `send` puts bytes on the wire, `deliver` sends a COMMAND_ACK and waits for the link to
    pass it on."""

    def __init__(self, link: MavlinkLink, port: int) -> None:
        self.link, self.mav = link, _signer(KEY, signing.timestamp())
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect(("127.0.0.1", port))
        self.acks: list[int] = []
        link.subscribe("COMMAND_ACK", lambda m: self.acks.append(m.command))

    def frame(self, msg: Message) -> bytes:
        return bytes(msg.pack(self.mav))

    def send(self, data: bytes) -> None:
        self.sock.send(data)

    async def deliver(self, command: int) -> None:
        waiter = self.link.expect("COMMAND_ACK", lambda m: m.command == command)
        self.send(self.frame(_ack(command)))
        assert await self.link.wait_expected(waiter, WAIT) is not None, f"ACK {command} lost"


@asynccontextmanager
async def signed_link() -> AsyncIterator[tuple[MavlinkLink, Vehicle]]:
    port = free_port(socket.SOCK_DGRAM)
    async with MavlinkLink(LinkConfig(f"udpin:127.0.0.1:{port}", signing_key=KEY)) as link:
        vehicle = Vehicle(link, port)
        try:
            vehicle.send(vehicle.frame(_heartbeat()))
            assert await link.wait_autopilot(WAIT) is not None
            yield link, vehicle
        finally:
            vehicle.sock.close()


async def _replays_are_dropped() -> None:
    async with signed_link() as (link, vehicle):
        ack = vehicle.frame(_ack(1))
        heartbeat = vehicle.frame(_heartbeat())
        for data in (ack, heartbeat, ack, heartbeat):  # each one genuine once, then replayed
            vehicle.send(data)
        await vehicle.deliver(2)  # sent after the replays: they were handled before it
        assert vehicle.acks == [1, 2]
        assert link.received["HEARTBEAT"] == 2
        assert link.received["bad-signature"] == 2


def test_a_replayed_ack_or_heartbeat_is_dropped() -> None:
    asyncio.run(_replays_are_dropped())


async def _forgery_is_dropped() -> None:
    """(pymavlink's own check fails this: it keeps the forged timestamp, and ACK 2 is lost.)"""
    async with signed_link() as (link, vehicle):
        await vehicle.deliver(1)
        forger = _signer(WRONG_KEY, vehicle.mav.signing.timestamp + FAR_FUTURE)
        vehicle.send(bytes(_ack(66).pack(forger)))  # same stream, wrong key, a year ahead
        genuine = bytearray(vehicle.frame(_ack(67)))
        genuine[-12:-6] = (vehicle.mav.signing.timestamp + FAR_FUTURE).to_bytes(6, "little")
        vehicle.send(bytes(genuine))  # a genuine frame's timestamp moved: signature broken
        await vehicle.deliver(2)  # the genuine vehicle is still heard
        vehicle.send(vehicle.frame(_heartbeat()))
        assert await link.wait_message("HEARTBEAT", WAIT) is not None
        assert vehicle.acks == [1, 2]
        assert link.received["bad-signature"] == 2


def test_a_forged_frame_is_dropped_and_does_not_lock_out_the_vehicle() -> None:
    asyncio.run(_forgery_is_dropped())


def test_signature_check() -> None:
    """`SignatureCheck` alone: HMAC first, then the stream's timestamp."""
    now = signing.timestamp()
    check = signing.SignatureCheck(KEY)
    frame = bytes(_heartbeat().pack(_signer(KEY, now)))
    assert check.accept(frame, now)
    assert not check.accept(frame, now)  # replayed
    forged = bytes(_heartbeat().pack(_signer(WRONG_KEY, now + FAR_FUTURE)))
    assert not check.accept(forged, now)
    assert check.stamps == {(0, 1, 1): now}  # the forgery moved nothing
    assert check.accept(bytes(_heartbeat().pack(_signer(KEY, now + 1))), now)
    stale = bytes(_heartbeat().pack(_signer(KEY, now - signing.NEW_STREAM_SLACK - 1)))
    assert not signing.SignatureCheck(KEY).accept(stale, now)  # a new stream, over 60 s old
    unsigned = bytes(_heartbeat().pack(mavlink.MAVLink(None, 1, 1)))
    assert not check.accept(unsigned, now)
    assert signing.timestamp(signing.EPOCH + 1.5) == 150_000
