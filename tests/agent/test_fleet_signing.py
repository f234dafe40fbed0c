"""MAVLink 2 signing with the keys of `swarm keys init`: the vehicle's key on both sides
(the emulated vehicle and the agent's link), against the real emulator over loopback TCP;
with per-vehicle keys each vehicle accepts only its own (`swarm emulate --keys`, and
`swarm doctor --keys` checking every link signed with its vehicle's key)."""

from __future__ import annotations

import asyncio
import json
import socket
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh
from pymavlink.dialects.v20 import ardupilotmega as dialect

from gcs.cli import build_parser, main
from sim_vehicle.emulate_command import config_from_args
from sim_vehicle.emulator import EmulatorConfig
from tests.agent.support import emulated
from tests.emulator.support import running
from vehicle_link.autopilot import Autopilot
from vehicle_link.bus.tls import bus_security
from vehicle_link.bus.zenoh_io import BusConfig
from vehicle_link.fleet_secrets import read_manifest
from vehicle_link.loopback import free_port, free_port_block
from vehicle_link.mavlink_io import RESULT_TIMEOUT, LinkConfig, MavlinkLink
from vehicle_link.signing import read_key_file

pytestmark = pytest.mark.timeout(90)
MAV_RESULT_ACCEPTED = 0
#: MAVLink signing timestamps: 10 µs units since 2015-01-01 00:00 UTC.
EPOCH_2015 = 1420070400


@pytest.fixture(scope="module")
def keys_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("fleet") / "keys"
    assert main(["keys", "init", str(folder), "--mission", "paper-1"]) == 0
    return folder


@pytest.fixture(scope="module")
def fleet_keys(keys_folder: Path) -> dict[int, bytes]:
    """Each vehicle's signing key, read back as the agent and the emulator read key files."""
    return {v: read_key_file(p) for v, p in read_manifest(keys_folder).signing_keys.items()}


def _sender(key: bytes | None, timestamp: int | None = None) -> Any:
    mav = dialect.MAVLink(None, 255, 190)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = timestamp or int((time.time() - EPOCH_2015) * 100_000)
    return mav


def _frame(mav: Any, command: int, target: int = 1) -> bytes:
    """A COMMAND_LONG to system `target`."""
    return bytes(mav.command_long_encode(target, 1, command, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav))


def _acked(sock: socket.socket, key: bytes, until_command: int) -> list[int]:
    """The commands acknowledged up to and including until_command."""
    parser = dialect.MAVLink(None)
    parser.signing.secret_key = key  # the vehicle signs its answers with its own key
    parser.signing.allow_unsigned_callback = lambda _mav, _id: False
    acked: list[int] = []
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        for msg in parser.parse_buffer(sock.recv(65536)) or []:
            if msg.get_type() == "COMMAND_ACK":
                acked.append(msg.command)
                if msg.command == until_command:
                    return acked
    pytest.fail("no COMMAND_ACK for the last command")


def test_vehicle_rejects_unsigned_other_keys_and_replayed_commands(
    fleet_keys: dict[int, bytes],
) -> None:
    key = fleet_keys[1]
    config = EmulatorConfig(count=1, base_port=0, signing_key=key)
    with running(config) as em, socket.create_connection(em.endpoints[0].address, 5) as sock:
        sock.settimeout(5)
        good = _sender(key)
        genuine = _frame(good, 31003)
        old = _sender(key, good.signing.timestamp - 1000)  # same stream, 10 ms earlier
        frames = [
            _frame(_sender(None), 31001),  # unsigned
            _frame(_sender(fleet_keys[2]), 31002),  # signed with another vehicle's key
            genuine,
            genuine,  # replayed as is
            _frame(old, 31005),  # freshly signed, but with a timestamp already used
        ]
        for data in frames:
            sock.sendall(data)
        sock.sendall(_frame(good, 31004))
        assert _acked(sock, key, 31004) == [31003, 31004]  # TCP keeps the order
        assert em.vehicles[0].counters.unsigned == 4


def test_each_vehicle_accepts_only_its_own_key(fleet_keys: dict[int, bytes]) -> None:
    """Vehicle 2 of an emulator holding one key per vehicle: a command signed with vehicle
    1's key gets no ACK and is counted as rejected; one signed with its own is answered,
    signed with its own key (the reader accepts nothing else)."""
    config = EmulatorConfig(count=2, base_port=0, signing_keys=(fleet_keys[1], fleet_keys[2]))
    with running(config) as em, socket.create_connection(em.endpoints[1].address, 5) as sock:
        sock.settimeout(5)
        sock.sendall(_frame(_sender(fleet_keys[1]), 31001, target=2))
        sock.sendall(_frame(_sender(fleet_keys[2]), 31002, target=2))
        assert _acked(sock, fleet_keys[2], 31002) == [31002]
        assert [v.counters.unsigned for v in em.vehicles] == [0, 1]


def test_emulate_and_doctor_with_the_keys_folder(
    keys_folder: Path, fleet_keys: dict[int, bytes], capsys: pytest.CaptureFixture[str]
) -> None:
    """`swarm emulate --keys` gives each vehicle its own key; `swarm doctor --keys` finds
    every link's replies signed with its vehicle's key and its signed commands answered,
    and opens its bus session over TLS with vehicle 1's certificate."""
    base, endpoint = free_port_block(4, 10), f"tls/127.0.0.1:{free_port()}"
    argv = ["--scenario", "paper-1", "--base-port", str(base), "--keys", str(keys_folder)]
    config = config_from_args(build_parser().parse_args(["emulate", *argv]))
    assert config.signing_keys == tuple(fleet_keys[v] for v in (1, 2, 3, 4))
    hub = BusConfig(mode="peer", listen=(endpoint,), security=bus_security(keys_folder, "gcs"))
    session = zenoh.open(hub.to_zenoh())
    try:
        with running(config):
            main(
                ["doctor", "--mission", "paper-1", "--base-port", str(base), "--json",
                 "--keys", str(keys_folder), "--zenoh-connect", endpoint]
            )  # fmt: skip
    finally:
        session.close()  # type: ignore[no-untyped-call]
    checks = json.loads(capsys.readouterr().out)["checks"]
    signing = {c["vehicle"]: c["status"] for c in checks if c["check"] == "signing"}
    assert signing == dict.fromkeys([1, 2, 3, 4], "pass")
    bus = {c["check"]: c for c in checks if c["vehicle"] == "bus"}
    assert bus["session"]["status"] == "pass", bus["session"]


async def _arm(key: bytes) -> int:
    async with (
        emulated("ardupilot", signing_key=key) as (_, urls),
        MavlinkLink(LinkConfig(urls[0], signing_key=key)) as link,
    ):
        heartbeat = await link.wait_autopilot(20.0)
        assert heartbeat is not None  # the vehicle's own signed heartbeats verify
        return await Autopilot.for_heartbeat(heartbeat)(link).arm_when_ready(15.0)


async def _other_key(vehicle_key: bytes, link_key: bytes) -> tuple[object, int]:
    """What a link signing with another key hears, and how many of its frames (its 1 Hz
    heartbeats, its command) the vehicle rejected."""
    async with (
        emulated("ardupilot", signing_key=vehicle_key) as (emulator, urls),
        MavlinkLink(LinkConfig(urls[0], signing_key=link_key)) as link,
    ):
        heard = await link.wait_autopilot(3.0)
        result = await link.command(400, 1.0, retries=1, timeout=1.0)
        assert result == RESULT_TIMEOUT
        return heard, emulator.vehicles[0].counters.unsigned


def test_agent_link_with_the_vehicles_key_commands_it(fleet_keys: dict[int, bytes]) -> None:
    assert asyncio.run(_arm(fleet_keys[1])) == MAV_RESULT_ACCEPTED
    heard, rejected = asyncio.run(_other_key(fleet_keys[1], fleet_keys[2]))
    assert heard is None  # neither side accepts the other's signatures
    assert rejected >= 2


def test_key_files_are_hex_text_owner_only(tmp_path: Path) -> None:
    folder = tmp_path / "keys"
    assert main(["keys", "init", str(folder), "--mission", "paper-1"]) == 0
    path = read_manifest(folder).signing_keys[1]
    assert len(bytes.fromhex(path.read_text().strip())) == 32
    path.chmod(0o644)
    with pytest.raises(ValueError, match="readable by others"):
        read_key_file(path)
