"""The swarm flown secured, as separate processes on loopback: `swarm keys init` (one signing
key per vehicle), then `swarm up --keys` flies end to end over Zenoh TLS with every link
signed with its own vehicle's key and no key in any log; and an intruder holding an agent's
certificate cannot command the formation of a running gcs and agents."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import math
import subprocess
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import pytest
from pymavlink import mavutil

from gcs.cli import main
from gcs.flight import read_flight
from gcs.recording import BUS_LOG
from tests.procs import processes, swarm
from vehicle_link.bus import keys
from vehicle_link.bus.schema import FormationCommand, VehicleState, bus_clock
from vehicle_link.bus.tls import bus_security
from vehicle_link.bus.zenoh_io import Bus, BusConfig
from vehicle_link.fleet_secrets import Manifest, read_manifest
from vehicle_link.flight_log import read_jsonl
from vehicle_link.loopback import free_port, free_port_block

pytestmark = pytest.mark.timeout(300)
MISSION = "paper-1"
VEHICLES = (1, 2, 3, 4)
#: Seconds allowed for a process to start, and for the vehicles to take off and form.
START_TIMEOUT = 60.0
FORM_TIMEOUT = 150.0
#: The intruder's command: this far (m, east) from the genuine centre, and far in the future
#: with the highest sequence number, so that an agent taking it would ignore every genuine one.
FORGED_OFFSET = 30.0
FORGED_SEQ = 2**62
#: Rounds of forged command + probe the intruder puts, one every PERIOD s (its rate).
ROUNDS, PERIOD = 30, 0.1
#: m beyond the sphere (radius r_a around the commanded centre) of a settled member.
SETTLED = 0.5
#: Seconds allowed to be settled after the intrusion: an agent that took a forged command
#: would fly to the forged centre and ignore the genuine commands for 60 s.
RESETTLE_TIMEOUT = 30.0
#: A key of vehicle 1's own that nothing reads but the test: what vehicle-1 may put.
PROBE = f"{keys.ROOT}/{MISSION}/vehicle/1/probe"


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Manifest:
    folder = tmp_path_factory.mktemp("fleet") / "keys"
    assert main(["keys", "init", str(folder), "--mission", MISSION]) == 0
    manifest = read_manifest(folder)
    assert manifest.signing == "per-vehicle"
    return manifest


def _secrets(manifest: Manifest) -> list[bytes]:
    """Every secret's forms that could land in a log: each signing key raw and as hex (both
    cases), and the base64 lines of every TLS private key."""
    found: list[bytes] = []
    for vid in manifest.vehicles:
        key = manifest.signing_key(vid)
        found += [key, key.hex().encode(), key.hex().upper().encode()]
    for path in (manifest.folder / "tls").glob("*.key"):
        found += [line for line in path.read_bytes().splitlines() if b"-----" not in line]
    return found


def _signed_by(tlog: Path, key: bytes) -> Counter[str]:
    """The tlog's messages read with signing required: "verified" with `key`, or "bad"."""
    log = mavutil.mavlink_connection(str(tlog))
    log.mav.signing.secret_key = key
    log.mav.signing.allow_unsigned_callback = lambda _mav, _msg_id: False
    counts: Counter[str] = Counter()
    while (msg := log.recv_match()) is not None:
        verified = msg.get_type() != "BAD_DATA" and getattr(msg, "_signed", False)
        counts["verified" if verified else "bad"] += 1
    return counts


def test_secured_up_flies_signed_over_tls_and_logs_no_key(fleet: Manifest, tmp_path: Path) -> None:
    argv = [
        "up", MISSION, "--keys", str(fleet.folder), "--duration", "10", "--out", str(tmp_path),
        "--allow-degraded",
    ]  # fmt: skip
    result = subprocess.run(
        swarm(*argv), check=False, capture_output=True, text=True, timeout=280
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    metrics = json.loads(result.stdout)
    assert metrics["n_vehicles"] == 4 and metrics["duration"] == 10.0
    assert metrics["target_rmse"] < 1.0
    assert metrics["orbit_radius_error_mean"] < 0.5
    (folder,) = tmp_path.iterdir()
    assert set(read_flight(folder).states) == set(VEHICLES)

    logs = folder / "logs"
    assert "listening on tls/127.0.0.1:" in (logs / "gcs.log").read_text()
    assert "unsigned" not in (logs / "emulator.log").read_text()  # no frame was refused
    for vid in VEHICLES:  # both directions signed with that vehicle's key, and only with it
        tlog = folder / "tlogs" / f"vehicle-{vid}.tlog"
        own = _signed_by(tlog, fleet.signing_key(vid))
        assert own["verified"] > 100 and own["bad"] == 0, (vid, own)
        other = _signed_by(tlog, fleet.signing_key(vid % 4 + 1))
        assert other["verified"] == 0, (vid, other)

    written = [p for p in folder.rglob("*") if p.is_file() and p.suffix in {".log", ".tlog"}]
    written += [folder / BUS_LOG, folder / "truth.jsonl"]
    assert len(written) == 3 + 4 + 2
    outputs = {"stdout": result.stdout.encode(), "stderr": result.stderr.encode()}
    for name, data in [*((str(p), p.read_bytes()) for p in written), *outputs.items()]:
        assert b"PRIVATE KEY" not in data, name
        leaked = [s for s in _secrets(fleet) if s in data]
        assert not leaked, f"{name} holds {len(leaked)} key(s)"


def _outside(state: VehicleState, command: FormationCommand) -> float:
    """How far (m) a vehicle is outside the commanded sphere."""
    return math.dist(state.p, command.centre) - command.r_a


class Monitor:
    """A session of the fleet on the gcs's hub: each vehicle's latest state, every formation
    command as it arrives, and the intruder's probes."""

    def __init__(self, bus: Bus) -> None:
        self.latest: dict[int, VehicleState] = {}
        self.commands: list[FormationCommand] = []
        self.probes = 0
        self.changed = asyncio.Event()
        bus.subscribe(keys.vehicle(MISSION, "*", "state"), VehicleState, self._on_state)
        bus.subscribe(keys.formation_command(MISSION), FormationCommand, self._on_command)
        bus.subscribe_raw(PROBE, self._on_probe)

    def _on_state(self, _key: str, state: VehicleState) -> None:
        self.latest[state.id] = state

    def settled(self) -> bool:
        """The last command has every vehicle as a member, each flying within SETTLED of its
        sphere."""
        command = self.commands[-1] if self.commands else None
        if command is None or command.members != VEHICLES or set(self.latest) != set(VEHICLES):
            return False
        return all(
            s.status == "flying" and _outside(s, command) < SETTLED for s in self.latest.values()
        )

    def _on_command(self, _key: str, command: FormationCommand) -> None:
        self.commands.append(command)
        self.changed.set()

    def _on_probe(self, _key: str, _payload: bytes) -> None:
        self.probes += 1
        self.changed.set()

    async def until(self, test: Callable[[], bool], timeout: float) -> bool:
        """Whether test() came to hold within timeout s (re-checked on every command and
        probe that arrives)."""

        async def loop() -> None:
            while not test():
                self.changed.clear()
                await self.changed.wait()

        try:
            await asyncio.wait_for(loop(), timeout)
        except TimeoutError:
            return False
        return True


async def _intrude(manifest: Manifest, endpoint: str) -> tuple[Monitor, bool]:
    """A monitor session (as `gcs`) and an intruder (`vehicle-1`'s certificate) on the hub.
    Once the formation has settled, the intruder puts ROUNDS forged formation commands, each
    followed by a probe on its own vehicle's keys (which it may put). Returns the monitor,
    once it heard every probe, and whether the formation was settled on the genuine
    commands again after the last forged one."""

    def client(identity: str) -> Bus:
        security = bus_security(manifest.folder, identity)
        return Bus(BusConfig(mode="client", connect=(endpoint,), security=security))

    async with client("gcs") as monitored, client("vehicle-1") as intruder:
        monitor = Monitor(monitored)
        assert await monitor.until(monitor.settled, 60), "the formation did not settle"
        genuine = monitor.commands[-1]
        centre = (genuine.centre[0] + FORGED_OFFSET, genuine.centre[1], genuine.centre[2])
        assert await intruder.wait_matching(PROBE, 20)
        for _ in range(ROUNDS):
            forged = dataclasses.replace(
                genuine, t=bus_clock() + 60.0, seq=FORGED_SEQ, centre=centre, v_c=(0.0, 0.0, 0.0)
            )
            intruder.publish(keys.formation_command(MISSION), forged)
            intruder.put_raw(PROBE, b"probe")
            await asyncio.sleep(PERIOD)  # the intruder's rate (nothing is waited for)
        assert await monitor.until(lambda: monitor.probes == ROUNDS, 20), "probes lost"
        ended = bus_clock()

        def settled_after() -> bool:
            return monitor.commands[-1].t > ended + 1.0 and monitor.settled()

        return monitor, await monitor.until(settled_after, RESETTLE_TIMEOUT)


def test_an_agents_certificate_cannot_command_the_formation(
    fleet: Manifest, tmp_path: Path
) -> None:
    folder, base = str(fleet.folder), free_port_block(len(VEHICLES), 10)
    endpoint, record = f"tls/127.0.0.1:{free_port()}", tmp_path / "flight"
    with processes() as group:
        emulator = group.start(swarm(
            "emulate", "--scenario", MISSION, "--base-port", str(base), "--keys", folder,
        ))  # fmt: skip
        emulator.wait_for_match(r"^emulating", START_TIMEOUT)
        gcs = group.start(swarm(
            "gcs", "--mission", MISSION, "--headless", "--record", str(record),
            "--zenoh-listen", endpoint, "--zenoh-keys", folder, "--zenoh-identity", "gcs",
        ))  # fmt: skip
        gcs.wait_for_match(r"on the bus, listening on tls/", START_TIMEOUT, stream="stderr")
        group.start(swarm(
            "agent", "--all", "--mission", MISSION, "--base-port", str(base), "--keys", folder,
            "--zenoh-connect", endpoint,
        ))  # fmt: skip
        gcs.wait_for_match(r"formation started", FORM_TIMEOUT, stream="stderr")
        monitor, settled = asyncio.run(_intrude(fleet, endpoint))
    for child in group:
        assert child.returncode == 0, child.tail()

    # refused: nobody heard a forged command, the ground station did not record one ...
    assert all(c.seq < FORGED_SEQ for c in monitor.commands)
    lines, _ = read_jsonl(record / BUS_LOG)
    commands = [line for line in lines if line.get("type") == "formation-command"]
    assert commands and all(line["msg"]["seq"] < FORGED_SEQ for line in commands)
    # ... though it recorded every probe the intruder put after one
    assert sum(line.get("key") == PROBE for line in lines) == ROUNDS

    # ... and the agents kept to the genuine commands: every member flies the sphere around
    # the genuine centre after the intrusion (one that took a forged command could not)
    assert settled, [(s.id, s.status, s.p) for s in monitor.latest.values()]
