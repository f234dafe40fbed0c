"""A Zenoh configuration file (--zenoh-config) holds unless an option overrides it: real
sessions on 127.0.0.1 with multicast scouting off and explicit endpoints."""

from __future__ import annotations

import argparse
import asyncio
import json
from pathlib import Path

import pytest

from gcs.cli import main
from tests.netutil import zenoh_endpoint
from vehicle_link.bus import keys
from vehicle_link.bus.options import add_bus_arguments, bus_config_of
from vehicle_link.bus.schema import StatusEvent
from vehicle_link.bus.tls import bus_security
from vehicle_link.bus.zenoh_io import Bus, BusConfig, ZenohConfigError
from vehicle_link.fleet_secrets import init_keys

pytestmark = pytest.mark.timeout(60)
MISSION = "config-file"
WAIT = 10.0  # s


def _write(folder: Path, text: str) -> Path:
    path = folder / "zenoh.json5"
    path.write_text(text)
    return path


def _client_file(folder: Path, endpoint: str, multicast: bool = False) -> Path:
    """A JSON5 file (comments, unquoted keys) for a client of `endpoint`."""
    return _write(
        folder,
        f"""{{
  // a client of one hub
  mode: "client",
  connect: {{ endpoints: ["{endpoint}"] }},
  scouting: {{ multicast: {{ enabled: {json.dumps(multicast)} }} }},
}}""",
    )


def _settings(config: BusConfig) -> dict[str, object]:
    zenoh_config = config.to_zenoh()
    paths = ("mode", "connect/endpoints", "listen/endpoints", "scouting/multicast/enabled")
    return {path: json.loads(zenoh_config.get_json(path)) for path in paths}


def _options(*argv: str) -> BusConfig:
    parser = argparse.ArgumentParser()
    add_bus_arguments(parser)
    return bus_config_of(parser.parse_args(list(argv)))


async def _hub_to(config: BusConfig, hub_endpoint: str) -> tuple[str, list[str], str]:
    """Open `config` next to a peer listening on hub_endpoint that puts one status event
    (received, or the test fails); the session's mode, its peers' ids and the hub's id."""
    async with Bus(BusConfig(listen=(hub_endpoint,))) as hub, Bus(config) as session:
        got: asyncio.Queue[StatusEvent] = asyncio.Queue()
        key = keys.vehicle(MISSION, 1, "status")
        session.subscribe(key, StatusEvent, lambda _key, m: got.put_nowait(m))
        assert await hub.wait_matching(key, WAIT)
        event = StatusEvent(id=1, t=1.0, seq=1, status="flying", detail="from the file")
        hub.publish(key, event)
        assert await asyncio.wait_for(got.get(), WAIT) == event
        mode = json.loads(session.config.to_zenoh().get_json("mode"))
        peers = [str(zid) for zid in session.session.info.peers_zid()]
        return mode, peers, str(hub.session.info.zid())


def test_a_file_alone_makes_a_client_that_connects_and_receives(tmp_path: Path) -> None:
    endpoint = zenoh_endpoint()
    config = BusConfig(config_file=_client_file(tmp_path, endpoint))
    assert _settings(config) == {
        "mode": "client",
        "connect/endpoints": [endpoint],
        "listen/endpoints": [],  # left to Zenoh by the file: no listening on every interface
        "scouting/multicast/enabled": False,
    }
    mode, peers, hub = asyncio.run(_hub_to(config, endpoint))
    assert mode == "client" and peers == [hub]


def test_what_the_file_sets_survives_and_the_rest_gets_the_defaults(tmp_path: Path) -> None:
    endpoint = zenoh_endpoint()
    with_multicast = _settings(BusConfig(config_file=_client_file(tmp_path, endpoint, True)))
    assert with_multicast["scouting/multicast/enabled"] is True
    assert _settings(BusConfig()) == {
        "mode": "peer",
        "connect/endpoints": [],
        "listen/endpoints": [],
        "scouting/multicast/enabled": False,
    }
    waits = _write(tmp_path, '{ mode: "client", connect: { timeout_ms: 250 } }')
    assert BusConfig(config_file=waits).to_zenoh().get_json("connect/timeout_ms") == "250"
    assert BusConfig(mode="client").to_zenoh().get_json("connect/timeout_ms") == "30000"


def test_options_override_the_file(tmp_path: Path) -> None:
    """The file points at a hub nobody runs; --zenoh-connect points at the live one."""
    dead, live = zenoh_endpoint(), zenoh_endpoint()
    file = str(_client_file(tmp_path, dead))
    config = _options("--zenoh-config", file, "--zenoh-connect", live)
    assert _settings(config)["connect/endpoints"] == [live]
    mode, peers, hub = asyncio.run(_hub_to(config, live))
    assert mode == "client" and peers == [hub]  # the file's mode: no --zenoh-mode given
    listening = _options("--zenoh-config", file, "--zenoh-mode", "peer", "--zenoh-listen", dead)
    assert _settings(listening) == {
        "mode": "peer",
        "connect/endpoints": [dead],
        "listen/endpoints": [dead],
        "scouting/multicast/enabled": False,
    }
    # without a file the mode follows the endpoints, as before
    assert _options("--zenoh-connect", live).mode == "client"
    assert _options("--zenoh-connect", live, "--zenoh-listen", dead).mode == "peer"


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ('{ mode: "client", connect: { endpoints: [ }', "line 1, column 43: expected array"),
        ('{ mode: "mesh" }', "line 1, column 9: unknown variant `mesh`"),
        ('{ listen: { endpoints: ["nonsense"] } }', "Endpoints must be of the form"),
        (None, "No such file or directory"),
    ],
)
def test_a_bad_file_is_a_one_line_error_naming_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str | None, reason: str
) -> None:
    path = _write(tmp_path, text) if text is not None else tmp_path / "missing.json5"
    with pytest.raises(ZenohConfigError) as refused:
        BusConfig(config_file=path)
    assert str(refused.value).startswith(f"zenoh-config: {path}: ")
    assert reason in str(refused.value) and "\n" not in str(refused.value)
    assert " at /" not in str(refused.value)  # no source location of Zenoh's own
    assert main(["gcs", "--mission", "paper-1", "--zenoh-config", str(path)]) == 2
    assert capsys.readouterr().err == f"swarm: error: --{refused.value}\n"


def test_with_keys_the_files_endpoints_must_be_tls(tmp_path: Path) -> None:
    init_keys(tmp_path / "keys", MISSION, [1])
    security = bus_security(tmp_path / "keys", "vehicle-1")
    endpoint = zenoh_endpoint()
    path = _client_file(tmp_path, endpoint)
    with pytest.raises(ZenohConfigError, match=r"with keys, expected tls/HOST:PORT, got 'tcp/"):
        BusConfig(config_file=path, security=security)
    tls = endpoint.replace("tcp/", "tls/")
    assert _settings(BusConfig(config_file=_client_file(tmp_path, tls), security=security))[
        "connect/endpoints"
    ] == [tls]
    # an option that replaces the file's endpoints replaces what is checked
    assert BusConfig(config_file=path, connect=(tls,), security=security).connect == (tls,)
