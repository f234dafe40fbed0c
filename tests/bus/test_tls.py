"""The authenticated bus over real Zenoh sessions on 127.0.0.1: mutual TLS keeps out peers
without a fleet certificate, and access control lets only the ground station command the
formation and each agent put only its own vehicle's keys; a router whose configuration
names an exposed private key does not start."""

from __future__ import annotations

import asyncio
import subprocess
from collections import Counter
from collections.abc import AsyncIterator, Callable
from contextlib import AsyncExitStack, asynccontextmanager, suppress
from pathlib import Path

import pytest
import zenoh

from gcs.cli import main
from gcs.keys_command import ROUTER_CONFIG
from tests import procs
from vehicle_link.bus import keys
from vehicle_link.bus.tls import bus_security
from vehicle_link.bus.zenoh_io import Bus, BusConfig
from vehicle_link.fleet_secrets import init_keys
from vehicle_link.loopback import free_port

pytestmark = pytest.mark.timeout(90)
MISSION = "paper-1"  # its 4 vehicles
#: s a test waits for what must arrive.
WAIT = 20.0


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("fleet") / "keys"
    assert main(["keys", "init", str(folder), "--mission", MISSION]) == 0
    return folder


def _endpoint() -> str:
    return f"tls/127.0.0.1:{free_port()}"


def _client(folder: Path, identity: str, endpoint: str) -> Bus:
    security = bus_security(folder, identity)
    return Bus(BusConfig(mode="client", connect=(endpoint,), security=security))


class Heard:
    """The keys a bus received on the mission, and a wake-up when one of them arrives."""

    def __init__(self, bus: Bus) -> None:
        self.keys: Counter[str] = Counter()
        self.payloads: dict[str, set[bytes]] = {}
        self._changed = asyncio.Event()
        bus.subscribe_raw(f"swarm/{MISSION}/**", self._on)

    def _on(self, key: str, payload: bytes) -> None:
        self.keys[key] += 1
        self.payloads.setdefault(key, set()).add(payload)
        self._changed.set()

    async def until(self, key: str, count: int, while_doing: Callable[[], None]) -> None:
        """Call while_doing every 0.1 s (a publishing rate) until key was heard count times."""

        async def loop() -> None:
            while self.keys[key] < count:
                while_doing()
                self._changed.clear()
                with suppress(TimeoutError):
                    await asyncio.wait_for(self._changed.wait(), 0.1)

        await asyncio.wait_for(loop(), WAIT)


@asynccontextmanager
async def swarm(fleet: Path, hub: str) -> AsyncIterator[dict[str, Bus]]:
    """A hub with the ground station and vehicles 1 and 2 connected as clients; yields the
    buses by identity. The hub: "router" (router mode), "router-file" (router mode from the
    router.json5 that `swarm keys init` writes, as `swarm router` reads it) or "gcs" (a
    listening peer, as `swarm up` runs the ground station)."""
    endpoint = _endpoint()
    listen = (endpoint,)
    hubs = {
        "router": BusConfig(mode="router", listen=listen, security=bus_security(fleet, "router")),
        "router-file": BusConfig(mode="router", listen=listen, config_file=fleet / ROUTER_CONFIG),
        "gcs": BusConfig(mode="peer", listen=listen, security=bus_security(fleet, "gcs")),
    }
    async with AsyncExitStack() as stack:
        buses = {hub: await stack.enter_async_context(Bus(hubs[hub]))}
        for name in ("gcs", "vehicle-1", "vehicle-2"):
            if name not in buses:
                buses[name] = await stack.enter_async_context(_client(fleet, name, endpoint))
        yield buses


async def _forged_is_dropped(fleet: Path, hub: str, forged: str) -> None:
    """vehicle-1 puts `forged`, then its own state, round after round: once the ground
    station and vehicle-2 have each had two of its states (so they were subscribed before
    a forged put of that round was routed), none of them has had the forged key."""
    own = keys.vehicle(MISSION, 1, "state")
    async with swarm(fleet, hub) as buses:
        heard = {name: Heard(buses[name]) for name in ("gcs", "vehicle-2")}
        v1 = buses["vehicle-1"]
        assert await v1.wait_matching(own, WAIT)

        def round_() -> None:
            v1.put_raw(forged, b"forged")
            v1.put_raw(own, b"own")

        for h in heard.values():
            await h.until(own, 2, round_)
        for name, h in heard.items():
            assert forged not in h.keys, f"{name} received {forged} from vehicle-1"


@pytest.mark.parametrize("hub", ["router", "router-file", "gcs"])
@pytest.mark.parametrize(
    "forged",
    [
        keys.formation_command(MISSION),
        keys.target_estimate(MISSION),
        keys.action(MISSION),
        keys.vehicle(MISSION, 2, "state"),
    ],
)
def test_an_agent_puts_only_its_own_vehicles_keys(fleet: Path, hub: str, forged: str) -> None:
    asyncio.run(_forged_is_dropped(fleet, hub, forged))


async def _ground_station_commands(fleet: Path) -> None:
    command = keys.formation_command(MISSION)
    async with swarm(fleet, "router") as buses:
        heard = {name: Heard(buses[name]) for name in ("vehicle-1", "vehicle-2")}
        gcs = buses["gcs"]
        assert await gcs.wait_matching(command, WAIT)
        for h in heard.values():
            await h.until(command, 1, lambda: gcs.put_raw(command, b"go"))
            assert h.payloads[command] == {b"go"}


def test_the_ground_station_commands_the_formation(fleet: Path) -> None:
    asyncio.run(_ground_station_commands(fleet))


def _intruder_config(endpoint: str, kind: str, fleet: Path, stranger: Path) -> zenoh.Config:
    """A client's configuration: no TLS settings at all, the fleet CA without a certificate
    of its own, or a certificate that another CA signed."""
    security = bus_security(stranger, "gcs") if kind == "stranger" else None
    config = BusConfig(mode="client", connect=(endpoint,), security=security).to_zenoh()
    if kind == "ca-only":
        config.insert_json5("transport/link/tls/root_ca_certificate", f'"{fleet}/tls/ca.pem"')
    config.insert_json5("connect/timeout_ms", "3000")  # it fails: no need to wait 30 s
    return config


@pytest.mark.parametrize("kind", ["no-tls", "ca-only", "stranger"])
def test_a_peer_without_a_fleet_certificate_cannot_connect(
    fleet: Path, tmp_path: Path, kind: str
) -> None:
    stranger = tmp_path / "stranger"
    init_keys(stranger, MISSION, [1])
    endpoint = _endpoint()
    security = bus_security(fleet, "router")
    hub_config = BusConfig(mode="router", listen=(endpoint,), security=security)
    hub = zenoh.open(hub_config.to_zenoh())
    try:
        with pytest.raises(zenoh.ZError):
            intruder = zenoh.open(_intruder_config(endpoint, kind, fleet, stranger))
            intruder.close()  # type: ignore[no-untyped-call]
        legit = zenoh.open(_client(fleet, "vehicle-1", endpoint).config.to_zenoh())
        assert list(legit.info.routers_zid()) == [hub.info.zid()]  # the listener is up
        legit.close()  # type: ignore[no-untyped-call]
    finally:
        hub.close()  # type: ignore[no-untyped-call]


def test_router_refuses_a_config_naming_an_exposed_private_key(tmp_path: Path) -> None:
    """`swarm router --zenoh-config DIR/router.json5` with the router's key left 0644 exits
    2 before it opens a session, with one line naming the file (and no key material)."""
    folder = tmp_path / "keys"
    assert main(["keys", "init", str(folder), "--mission", MISSION]) == 0
    key = (folder / "tls" / "router.key").resolve()
    key.chmod(0o644)
    argv = ["router", "--zenoh-config", str(folder / ROUTER_CONFIG), "--listen", _endpoint()]
    command = procs.swarm(*argv)
    result = subprocess.run(command, check=False, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert result.stderr.splitlines() == [
        f"swarm: error: --zenoh-config: {key} may be accessed by group or others "
        "(mode 0644); chmod 600 it"
    ]
    assert "PRIVATE KEY" not in result.stdout + result.stderr
