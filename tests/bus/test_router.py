"""`swarm router` on loopback: two client sessions that only know the router exchange
messages and liveliness through it; Ctrl-C and SIGTERM stop it with status 0, whichever of
its threads the kernel hands the signal to."""

from __future__ import annotations

import asyncio
import os
import signal
from pathlib import Path

import pytest

from tests.netutil import zenoh_endpoint
from tests.procs import Child, processes, swarm
from vehicle_link.bus import keys
from vehicle_link.bus.schema import StatusEvent
from vehicle_link.bus.zenoh_io import Bus, BusConfig

pytestmark = pytest.mark.timeout(60)
MISSION = "router-test"


async def _through_router(endpoint: str) -> None:
    client = BusConfig(mode="client", connect=(endpoint,))
    async with Bus(client) as gcs, Bus(client) as agent:
        got: asyncio.Queue[StatusEvent] = asyncio.Queue()
        presence: asyncio.Queue[tuple[int | None, bool]] = asyncio.Queue()
        gcs.subscribe(
            keys.vehicle(MISSION, "*", "status"), StatusEvent, lambda _k, m: got.put_nowait(m)
        )
        gcs.watch_presence(
            keys.vehicle_presence(MISSION, "*"),
            lambda key, alive: presence.put_nowait((keys.vehicle_id_of(key), alive)),
        )
        key = keys.vehicle(MISSION, 3, "status")
        assert await agent.wait_matching(key, timeout=10.0)
        event = StatusEvent(id=3, t=1.0, seq=1, status="flying", detail="through the router")
        agent.publish(key, event)
        assert await asyncio.wait_for(got.get(), 10.0) == event
        agent.declare_presence(keys.vehicle_presence(MISSION, 3))
        assert await asyncio.wait_for(presence.get(), 10.0) == (3, True)
        assert gcs.session.info.routers_zid() and not gcs.session.info.peers_zid()


@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM])
def test_clients_reach_each_other_through_the_router(stop: signal.Signals) -> None:
    endpoint = zenoh_endpoint()
    with processes(swarm("router", "--listen", endpoint)) as (router,):
        router.wait_for_match("routing", timeout=20)
        assert any(line.strip() == endpoint for line in router.stdout)
        asyncio.run(_through_router(endpoint))
        router.popen.send_signal(stop)
        router.reap()
    assert router.returncode == 0, router.tail()
    assert router.stdout[-1] == "stopped"


@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_taken_by_a_zenoh_thread_stops_the_router(stop: signal.Signals) -> None:
    """kill() on a thread's id sends the process its signal with that thread the first to
    take it: what the kernel does now and then with a Ctrl-C on a loaded machine (a router
    whose main thread waited on a lock then never stopped)."""
    with processes(swarm("router", "--listen", zenoh_endpoint())) as (router,):
        router.wait_for_match("routing", timeout=20)
        pid = router.popen.pid
        threads = sorted(int(t.name) for t in Path(f"/proc/{pid}/task").iterdir())
        others = [t for t in threads if t != pid]
        assert others, "the router has no threads besides its main one"
        os.kill(others[-1], stop)
        router.reap()
    assert router.returncode == 0, router.tail()
    assert router.stdout[-1] == "stopped"


def test_bad_endpoint_and_taken_port_are_one_line_errors() -> None:
    bad = Child(swarm("router", "--listen", "127.0.0.1:7447"))
    bad.reap()
    assert bad.returncode == 2
    assert bad.stderr == ["swarm: error: --listen: expected PROTOCOL/ADDRESS, got '127.0.0.1:7447'"]
    endpoint = zenoh_endpoint()
    with processes(swarm("router", "--listen", endpoint)) as (first,):
        first.wait_for_match("routing", timeout=20)
        second = Child(swarm("router", "--listen", endpoint))
        second.reap()
    assert second.returncode == 1
    assert second.stderr[-1].startswith(f"swarm router: error: cannot listen on {endpoint}")
