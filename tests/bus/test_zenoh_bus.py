"""The bus over real Zenoh peers on 127.0.0.1 (multicast scouting off, explicit endpoints)."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

import pytest

from tests.netutil import zenoh_endpoint
from vehicle_link.bus import keys
from vehicle_link.bus.schema import VehicleState, encode
from vehicle_link.bus.zenoh_io import Bus, BusConfig

pytestmark = pytest.mark.timeout(60)
MISSION = "test-mission"


def _state(seq: int) -> VehicleState:
    return VehicleState(
        id=2,
        t=float(seq),
        seq=seq,
        p=(1.0, 2.0, 3.0),
        v=(0.0, 0.0, 0.0),
        autopilot="px4",
        mode="OFFBOARD",
        armed=True,
        status="flying",
    )


@asynccontextmanager
async def two_peers() -> AsyncIterator[tuple[Bus, Bus]]:
    listen = zenoh_endpoint()
    async with Bus(BusConfig(listen=(listen,))) as a, Bus(BusConfig(connect=(listen,))) as b:
        yield a, b


def test_config_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="mode: one of"):
        BusConfig(mode="mesh")
    for endpoint in ("127.0.0.1:7447", "tcp/", "/127.0.0.1:7447"):
        with pytest.raises(ValueError, match="endpoint: expected PROTOCOL/ADDRESS"):
            BusConfig(connect=(endpoint,))


def test_keys() -> None:
    assert keys.vehicle(MISSION, 3, "state") == "swarm/test-mission/vehicle/3/state"
    assert keys.vehicle_id_of(keys.vehicle_presence(MISSION, 12)) == 12
    assert keys.vehicle_id_of(keys.formation_command(MISSION)) is None
    with pytest.raises(ValueError, match="mission: "):
        keys.formation_command("a/b")


async def _publish_state_and_garbage() -> None:
    async with two_peers() as (a, b):
        key = keys.vehicle(MISSION, 2, "state")
        got: asyncio.Queue[VehicleState] = asyncio.Queue()
        b.subscribe(
            keys.vehicle(MISSION, "*", "state"), VehicleState, lambda _key, msg: got.put_nowait(msg)
        )
        assert await a.wait_matching(key, timeout=10.0)
        a.publish(key, _state(1))
        assert (await asyncio.wait_for(got.get(), 10.0)) == _state(1)
        # garbage, truncated and wrong-version payloads are dropped and counted ...
        a.put_raw(key, b"\xc1garbage")
        a.put_raw(key, encode(_state(2))[:-4])
        a.put_raw(key, encode(_state(3)).replace(b"_schema\x01", b"_schema\x02"))
        # ... and the next valid message still arrives, after them (one session, in order)
        a.publish(key, _state(4))
        assert (await asyncio.wait_for(got.get(), 10.0)).seq == 4
        assert b.drops[(key, "not msgpack")] == 2
        assert b.drops[(key, "wrong version")] == 1
        assert b.received[key] == 2


def test_publish_subscribe_and_drop_counting() -> None:
    asyncio.run(_publish_state_and_garbage())


async def _presence() -> None:
    listen = zenoh_endpoint()
    async with Bus(BusConfig(listen=(listen,))) as gcs:
        changes: asyncio.Queue[tuple[str, bool]] = asyncio.Queue()
        gcs.watch_presence(
            keys.vehicle_presence(MISSION, "*"), lambda key, alive: changes.put_nowait((key, alive))
        )
        async with Bus(BusConfig(connect=(listen,))) as agent:
            agent.declare_presence(keys.vehicle_presence(MISSION, 7))
            key, alive = await asyncio.wait_for(changes.get(), 10.0)
            assert (keys.vehicle_id_of(key), alive) == (7, True)
        key, alive = await asyncio.wait_for(changes.get(), 10.0)
        assert (keys.vehicle_id_of(key), alive) == (7, False)


def test_presence_appears_and_disappears_with_the_session() -> None:
    asyncio.run(_presence())


async def _remote_only() -> None:
    async with two_peers() as (a, b):
        key = keys.vehicle(MISSION, 2, "state")
        everything: asyncio.Queue[int] = asyncio.Queue()
        remote: asyncio.Queue[int] = asyncio.Queue()
        for queue, only in ((everything, False), (remote, True)):
            a.subscribe_raw(
                key, lambda _key, raw, q=queue: q.put_nowait(len(raw)), remote_only=only
            )
        assert await b.wait_matching(key, timeout=10.0)
        a.put_raw(key, b"mine")  # a's own sample: to `everything` only
        assert await asyncio.wait_for(everything.get(), 10.0) == 4
        b.put_raw(key, b"theirs")  # the other session's: to both, in order after a's
        assert await asyncio.wait_for(remote.get(), 10.0) == 6
        assert await asyncio.wait_for(everything.get(), 10.0) == 6
        assert remote.empty()


def test_a_remote_only_subscriber_hears_other_sessions_only() -> None:
    asyncio.run(_remote_only())
