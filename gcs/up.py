"""`swarm up SCENARIO`: the whole system on loopback as child processes, flown to the end.

Children, each a `swarm` command with its output in FOLDER/logs/NAME.log:

    gcs       `swarm gcs --headless`, the bus hub (it listens), recording bus.jsonl (and
              serving the web console with `web`)
    emulator  `swarm emulate` (the scenario's vehicles, ground truth to truth.jsonl; the
              target waits at its start until SIGUSR1, sent when the formation starts)
    agents    `swarm agent --all`, MAVLink tlogs to tlogs/ (with `agent_processes` K > 1:
              agents-1 .. agents-K, each `--first`/`--count` of an even share)

or, with `vehicles` a SITL kind, instead of the emulator:

    sitl      `swarm sitl`, one real ArduCopter or PX4 SIH instance per vehicle on the SITL
              ports (5760 + 10 i, 14540 + i: run it where they are free, e.g. in a network
              namespace), working folders in sitl/
    camera    `swarm camera`, the tracking camera of every vehicle (a MAVLink camera
              component on the autopilot), targets and ground truth as the emulator's

With `keys` (a `swarm keys init` folder of the scenario) every child gets the folder: the
gcs listens on a tls/ endpoint as `gcs`, each agent joins with its vehicle's certificate,
each emulated vehicle and its agent's link sign with that vehicle's key; the supervisor
joins as `gcs` too. The keys stay where they are: a flight folder, which gets shared,
holds no secret.

The supervisor joins the bus as one more client of the gcs and follows the run from the
formation commands it sees. The run's clock starts at gcs.flight.run_start (formation formed,
target moving) and ends `duration` s later; then every child is interrupted (SIGINT, then
killed after STOP_TIMEOUT), and the metrics of `swarm sim` plus target_rmse are computed
from the flight folder the ground station recorded (the same record `swarm replay` reads;
the supervisor's own copy can miss samples the bus dropped towards it under load), written
to metrics.json with the trajectory and the figure. A child that
exits on its own is a failure reported with its name and last log lines. Children are
also asked by the kernel to stop if the supervisor dies (Linux parent-death signal).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import os
import signal
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gcs.flight import (
    Flight,
    flight_metrics,
    formation_start,
    read_flight,
    read_truth,
    run_start,
)
from gcs.progress import LazyProgress
from gcs.recording import (
    PROCESS_LOG_DIR,
    SCENARIO_FILE,
    SITL_DIR,
    TLOG_DIR,
    TRUTH_LOG,
    start_flight_folder,
)
from gcs.web.address import WEB_KEY_ENV, console_key, parse_web_address
from sim_vehicle.sitl import SITL_MISSION, free_offset
from vehicle_link.bus import keys
from vehicle_link.bus.schema import (
    FormationCommand,
    bus_clock,
)
from vehicle_link.bus.tls import bus_security
from vehicle_link.bus.zenoh_io import Bus, BusConfig
from vehicle_link.clock import Clock, clock, use_clock
from vehicle_link.fleet_secrets import GCS, fleet_keys, vehicle_identity
from vehicle_link.laws.checks import require_nonnegative
from vehicle_link.layouts import LAYOUTS, SITL_AUTOPILOT, VEHICLES
from vehicle_link.loopback import free_port, free_port_block
from vehicle_link.mission.generate import scaled_scenario
from vehicle_link.mission.loader import load_scenario, with_defaults
from vehicle_link.mission.schema import Scenario
from vehicle_link.processes import Child, ChildFailedError, die_with_parent

#: The name of the agents' child, the prefix of each one's when they are several.
AGENTS = "agents"
#: Seconds a child gets to exit after SIGINT before it is killed.
STOP_TIMEOUT = 10.0
#: Seconds the gcs gets to open its bus endpoint.
LISTEN_TIMEOUT = 20.0
#: Seconds between reads of the emulator's truth log while waiting for the targets to start.
TRUTH_POLL = 0.5
#: Default s allowed for every vehicle to take off and join: emulated, SITL (a cold
#: ArduCopter's EKF takes GPS some 40 s after boot, then arming, take-off and staging).
JOIN_TIMEOUT = (90.0, 240.0)
#: What `--speedup` can fly: every process on one sped-up clock, ArduPilot SITL included (its
#: own --speedup); PX4 SIH is left at real time.
SPEEDUP_VEHICLES = ("emulator", "ardupilot-sitl")


@dataclass(frozen=True)
class UpOptions:
    """out: parent folder of the flight folder; join_timeout: s allowed for every vehicle to
    take off and join the formation; keys: the fleet's keys folder (None: no security);
    vehicles: one of VEHICLES (on SITL, `flavour` is the SITL's autopilot); web: the gcs's
    `--web [HOST:]PORT` (None: no page), web_control: the page may command (with a key made
    for the run, handed to the gcs in WEB_KEY_ENV and said in the page's address); count:
    fly the scenario scaled to this many vehicles (`vehicle_link.mission.generate`; None:
    as it is), at `rate` Hz (None: the scenario's); agent_processes: how many `swarm agent
    --all` processes share the vehicles (`agent_shares`; None: `agents_for`)."""

    @property
    def join_within(self) -> float:
        """join_timeout, or JOIN_TIMEOUT for the vehicles."""
        if self.join_timeout is not None:
            return self.join_timeout
        return JOIN_TIMEOUT[self.vehicles != "emulator"]

    @property
    def autopilot(self) -> str:
        """The autopilot (layout) the agents connect to."""
        return SITL_AUTOPILOT.get(self.vehicles, self.flavour)

    scenario: str
    out: Path = Path("runs")
    seed: int = 0
    duration: float | None = None
    flavour: str = "ardupilot"
    join_timeout: float | None = None
    keys: Path | None = None
    vehicles: str = "emulator"
    speedup: float = 1.0
    web: str | None = None
    count: int | None = None
    web_control: bool = False
    rate: float | None = None
    agent_processes: int | None = None

    def agents_for(self, n_vehicles: int) -> int:
        """The agents' processes for n_vehicles: agent_processes, else one per SITL vehicle
        (each stands in for a vehicle with its own companion computer; one process that the
        machine does not run in time would hold every vehicle's setpoints at once), and one
        for all the emulated vehicles (the scale path: one law step per tick for all)."""
        if self.agent_processes is not None:
            return self.agent_processes
        return 1 if self.vehicles == "emulator" else n_vehicles

    def __post_init__(self) -> None:
        if self.agent_processes is not None:
            if self.agent_processes < 1:
                raise ValueError(f"agent-processes: must be >= 1, got {self.agent_processes}")
            n = self.count if self.count is not None else load_scenario(self.scenario).n_vehicles
            agent_shares(n, self.agent_processes)  # at most one process per vehicle
        if self.web_control and self.web is None:
            raise ValueError("web_control: give web [HOST:]PORT too")
        if self.count is not None and self.count < 2:
            raise ValueError(f"count: a swarm needs at least 2 vehicles, got {self.count}")
        if self.rate is not None and self.count is None:
            raise ValueError("rate: sets the rate of a scaled mission; give count too")
        if self.rate is not None and not (math.isfinite(self.rate) and self.rate > 0):
            raise ValueError(f"rate: must be a finite number > 0 Hz, got {self.rate}")
        if self.web is not None and parse_web_address(self.web).port == 0:
            raise ValueError("web: give a port (0 would pick one nobody is told)")
        if self.duration is not None and not self.duration > 0:
            raise ValueError(f"duration: must be > 0 s, got {self.duration}")
        require_nonnegative(self, "seed")
        if self.flavour not in LAYOUTS:
            raise ValueError(f"flavour: one of {', '.join(LAYOUTS)}, got {self.flavour!r}")
        if self.vehicles not in VEHICLES:
            raise ValueError(f"vehicles: one of {', '.join(VEHICLES)}, got {self.vehicles!r}")
        if self.vehicles != "emulator" and self.keys is not None:
            raise ValueError("keys: signing is for emulated vehicles (SITL links are unsigned)")
        if not (math.isfinite(self.speedup) and self.speedup > 0):
            raise ValueError(f"speedup: must be a finite number > 0, got {self.speedup}")
        if self.speedup != 1.0 and self.vehicles not in SPEEDUP_VEHICLES:
            raise ValueError(
                f"speedup: flies {' or '.join(SPEEDUP_VEHICLES)} only (PX4 SIH keeps its own pace)"
            )
        if self.join_timeout is not None and not self.join_timeout > 0:
            raise ValueError(f"join-timeout: must be > 0 s, got {self.join_timeout}")
        if self.keys is not None:  # every key the children will read, before any starts
            scenario = load_scenario(self.scenario)
            vehicle_ids = range(1, scenario.n_vehicles + 1)
            fleet_keys(self.keys, scenario.name, vehicle_ids)
            for identity in (GCS, *map(vehicle_identity, vehicle_ids)):
                try:
                    bus_security(self.keys, identity)
                except ValueError as exc:
                    raise ValueError(f"keys: {exc}") from None


def agent_shares(n_vehicles: int, processes: int) -> list[tuple[int, int]]:
    """(first, count) of each agents process: the vehicles 0..n_vehicles-1 in `processes`
    consecutive shares whose sizes differ by at most one. ValueError for more processes
    than vehicles."""
    if not 1 <= processes <= n_vehicles:
        raise ValueError(
            f"agent-processes: {processes} processes for {n_vehicles} vehicles (1..{n_vehicles})"
        )
    size, extra = divmod(n_vehicles, processes)
    counts = [size + (k < extra) for k in range(processes)]
    return [(sum(counts[:k]), count) for k, count in enumerate(counts)]


def child_commands(
    scenario: Scenario,
    folder: Path,
    options: UpOptions,
    base_port: int,
    endpoint: str,
    offset: int = 0,
) -> dict[str, list[str]]:
    """The `swarm` command line of each child; endpoint: the gcs's bus endpoint (the agents
    connect to it as Zenoh clients, so the gcs routes between them and the supervisor);
    offset: the first SITL instance (its ports: base_port)."""
    mission = str(folder / SCENARIO_FILE)
    keys: list[str] = []
    gcs_keys: list[str] = []
    if options.keys is not None:
        path = str(options.keys.resolve())
        keys, gcs_keys = ["--keys", path], ["--zenoh-keys", path, "--zenoh-identity", GCS]
    autopilot = options.autopilot
    if options.vehicles == "emulator":
        vehicles = {
            "emulator": [
                "emulate",
                "--scenario",
                mission,
                "--count",
                str(scenario.n_vehicles),
                "--flavour",
                autopilot,
                "--base-port",
                str(base_port),
                "--seed",
                str(options.seed),
                "--truth-log",
                str(folder / TRUTH_LOG),
                "--targets-wait-signal",
                *keys,
            ],
        }
    else:  # the SITL's own ports (5760 + 10 i, 14540 + i) from instance `offset` on
        common = ["--mission", mission, "--autopilot", autopilot, "--instance-offset", str(offset)]
        vehicles = {
            "sitl": ["sitl", *common, "--workdir", str(folder / SITL_DIR)],
            "camera": [
                "camera", *common, "--seed", str(options.seed),
                "--truth-log", str(folder / TRUTH_LOG), "--targets-wait-signal",
            ],
        }  # fmt: skip
    web = [] if options.web is None else ["--web", options.web]
    web += ["--web-control"] if options.web_control else []
    timing: list[str] = []
    if options.speedup != 1.0:  # one clock for every process (vehicle_link.clock)
        timing = ["--speedup", repr(options.speedup), "--clock-epoch", repr(clock().epoch)]
        for argv in vehicles.values():
            argv.extend(timing)
    return {
        "gcs": [
            "gcs", "--mission", mission, "--headless",
            "--zenoh-listen", endpoint, "--record", str(folder), *gcs_keys, *web, *timing,
        ],
        **vehicles,
        **_agents(scenario, options, base_port, [
            "agent", "--all", "--mission", mission, "--layout", autopilot,
            "--zenoh-connect", endpoint, "--tlog-dir", str(folder / TLOG_DIR), *keys, *timing,
        ]),
    }  # fmt: skip


def _agents(
    scenario: Scenario, options: UpOptions, base_port: int, argv: list[str]
) -> dict[str, list[str]]:
    """The agents' children: "agents" hosting every vehicle, or agents-1 .. agents-K each
    hosting its share (`agent_shares`) from its first vehicle's port."""
    shares = agent_shares(scenario.n_vehicles, options.agents_for(scenario.n_vehicles))
    stride = LAYOUTS[options.autopilot].stride
    if len(shares) == 1:
        return {AGENTS: [*argv, "--base-port", str(base_port)]}
    return {
        f"{AGENTS}-{k + 1}": [
            *argv, "--first", str(first), "--count", str(count),
            "--base-port", str(base_port + stride * first),
        ]
        for k, (first, count) in enumerate(shares)
    }  # fmt: skip


class Supervisor:
    """Starts, watches and stops the children of one run."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.children: list[Child] = []
        self.stopping = False
        self.failed = asyncio.Event()
        self.failure: ChildFailedError | None = None
        self._watchers: set[asyncio.Task[None]] = set()

    async def start(self, name: str, argv: list[str], env: dict[str, str] | None = None) -> Child:
        """Start `swarm ARGV` as child `name` (its output in the flight folder's process
        logs), with this environment plus `env`."""
        log = self.folder / PROCESS_LOG_DIR / f"{name}.log"
        log.parent.mkdir(parents=True, exist_ok=True)
        with log.open("wb") as out:
            proc = await asyncio.create_subprocess_exec(
                sys.executable, "-m", "gcs.cli", *argv,
                stdin=asyncio.subprocess.DEVNULL, stdout=out, stderr=asyncio.subprocess.STDOUT,
                preexec_fn=die_with_parent, env=None if env is None else {**os.environ, **env},
            )  # fmt: skip
        child = Child(name, proc, log)
        self.children.append(child)
        watcher = asyncio.get_running_loop().create_task(self._watch(child))
        self._watchers.add(watcher)
        watcher.add_done_callback(self._watchers.discard)
        return child

    async def _watch(self, child: Child) -> None:
        code = await child.proc.wait()
        if not self.stopping and self.failure is None:
            self.failure = child.failed(code)
            self.failed.set()

    async def stop(self) -> None:
        """SIGINT to every child (agents first), then kill what is left after STOP_TIMEOUT."""
        self.stopping = True
        for child in reversed(self.children):
            if child.proc.returncode is None:
                with contextlib.suppress(ProcessLookupError):
                    child.proc.send_signal(signal.SIGINT)
        for child in self.children:
            try:
                await asyncio.wait_for(child.proc.wait(), STOP_TIMEOUT)
            except TimeoutError:
                with contextlib.suppress(ProcessLookupError):
                    child.proc.kill()
                await child.proc.wait()

    async def wait_or_fail(self, condition: asyncio.Event, timeout: float, what: str) -> None:
        """Wait for condition; raise ChildFailedError if a child dies first, TimeoutError after
        timeout s."""
        failed = asyncio.ensure_future(self.failed.wait())
        done = asyncio.ensure_future(condition.wait())
        try:
            finished, _ = await asyncio.wait(
                (failed, done), timeout=timeout, return_when=asyncio.FIRST_COMPLETED
            )
        finally:
            failed.cancel()
            done.cancel()
        if self.failure is not None:
            raise self.failure
        if not finished:
            raise TimeoutError(f"{what} within {timeout:g} s; the logs are in {self.folder}")


async def _wait_listening(endpoint: str, supervisor: Supervisor) -> None:
    """Until the gcs accepts TCP connections on its bus endpoint (tcp/ or tls/)."""
    host, port = endpoint.split("/", 1)[1].rsplit(":", 1)
    deadline = time.monotonic() + LISTEN_TIMEOUT
    while time.monotonic() < deadline:
        if supervisor.failure is not None:
            raise supervisor.failure
        try:
            _, writer = await asyncio.open_connection(host, int(port))
        except OSError:
            await asyncio.sleep(0.1)  # the gcs is still starting: poll its port
            continue
        writer.close()
        await writer.wait_closed()
        return
    raise TimeoutError(f"the ground station did not open {endpoint} in {LISTEN_TIMEOUT:g} s")


def _collect(bus: Bus, flight: Flight, on_command: asyncio.Event) -> None:
    """The formation commands into flight, as they come: what the run's progress and its
    start need (the metrics come from the ground station's recording). Not the vehicles'
    states: a hundred vehicles' took a fifth of a core here."""

    def command(_key: str, message: FormationCommand) -> None:
        flight.add(bus_clock(), message)
        on_command.set()

    bus.subscribe(keys.formation_command(flight.scenario.name), FormationCommand, command)


async def fly(options: UpOptions, folder: Path) -> float:
    """Run the scenario with its children, recording into folder; its duration (s)."""
    scenario = load_scenario(folder / SCENARIO_FILE)
    duration = options.duration if options.duration is not None else scenario.duration
    _, sitl_port, stride = LAYOUTS[options.autopilot]
    if options.vehicles == "emulator":
        base_port, offset = free_port_block(scenario.n_vehicles, stride), 0
    else:  # the SITL's own ports, from the first instances free here
        offset = free_offset(options.autopilot, scenario.n_vehicles)
        base_port = sitl_port + stride * offset
    endpoint = f"{'tcp' if options.keys is None else 'tls'}/127.0.0.1:{free_port()}"
    security = None if options.keys is None else bus_security(options.keys, GCS)
    commands = child_commands(scenario, folder, options, base_port, endpoint, offset)
    supervisor = Supervisor(folder)
    flight = Flight(scenario=scenario)
    progress = LazyProgress(duration, f"up {scenario.name}", unit="s flown")
    web_key = console_key({}) if options.web_control else None  # a new one for the run
    try:
        gcs_env = None if web_key is None else {WEB_KEY_ENV: web_key}
        await supervisor.start("gcs", commands["gcs"], gcs_env)  # the vehicles start alongside it,
        agents = [name for name in commands if name.startswith(AGENTS)]
        vehicles = [name for name in commands if name != "gcs" and name not in agents]
        started_vehicles = [await supervisor.start(name, commands[name]) for name in vehicles]
        truth_writer = started_vehicles[-1]  # the emulator, or the SITL's camera
        await _wait_listening(endpoint, supervisor)  # the agents once it listens (their bus
        async with Bus(BusConfig(mode="client", connect=(endpoint,), security=security)) as bus:
            for name in agents:  # client fails without it)
                await supervisor.start(name, commands[name])
            commanded, formed, started, finished = (asyncio.Event() for _ in range(4))

            async def follow() -> None:
                while not finished.is_set():
                    await commanded.wait()
                    commanded.clear()
                    if not formed.is_set() and formation_start(flight) is not None:
                        formed.set()
                        with contextlib.suppress(ProcessLookupError):  # the target starts
                            truth_writer.proc.send_signal(signal.SIGUSR1)  # with the formation
                    t0 = run_start(flight) if started.is_set() else None
                    if t0 is not None:
                        flown = flight.commands[-1].t - t0
                        progress(min(flown, duration))
                        if flown >= duration:
                            finished.set()

            async def watch_truth() -> None:
                await formed.wait()
                while flight.truth is None or flight.truth.targets_start is None:
                    await asyncio.sleep(TRUTH_POLL)  # the emulator's log is a file: poll it
                    flight.truth = read_truth(folder / TRUTH_LOG)
                started.set()

            _collect(bus, flight, commanded)
            followers = [asyncio.ensure_future(follow()), asyncio.ensure_future(watch_truth())]
            try:
                _say(f"flight folder {folder}; waiting for the formation to form")
                if options.web is not None:  # said once it answers
                    address = parse_web_address(options.web)
                    await _wait_listening(f"tcp/{address.host}:{address.port}", supervisor)
                    url = f"http://{address.host}:{address.port}/"
                    if web_key is None:
                        _say(f"web console on {url} (view only)")
                    else:
                        _say(f"web console on {url}#key={web_key} (control: this address can "
                             "command the swarm)")  # fmt: skip
                await supervisor.wait_or_fail(
                    formed, options.join_within, "the vehicles did not all join the formation"
                )
                await supervisor.wait_or_fail(
                    started, options.join_within, f"{truth_writer.name} did not start the target"
                )
                _say(f"formation formed, target moving; flying {duration:g} s")
                await supervisor.wait_or_fail(finished, duration + 30.0, "the run did not end")
            finally:
                for follower in followers:
                    follower.cancel()
    finally:
        progress.close()
        await supervisor.stop()
    return duration


def _say(text: str) -> None:
    print(f"swarm up: {text}", file=sys.stderr, flush=True)


def flight_folder(options: UpOptions) -> Path:
    """A new folder OUT/SCENARIO-YYYYmmdd-HHMMSS (with the scenario file in it: with
    `count`, the scenario scaled to that many vehicles, `scaled_scenario`)."""
    with tempfile.TemporaryDirectory() as scratch:
        source: str | Path = options.scenario
        if options.count is not None:
            source, _ = scaled_scenario(
                options.scenario, options.count, Path(scratch), rate=options.rate
            )
        name = load_scenario(source).name
        folder = options.out / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}"
        suffix = 1
        while folder.exists():
            suffix += 1
            folder = options.out / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}-{suffix}"
        start_flight_folder(folder, source)
    if options.vehicles in SITL_MISSION:
        copy = folder / SCENARIO_FILE
        text = copy.read_text(encoding="utf-8")
        copy.write_text(with_defaults(text, SITL_MISSION[options.vehicles]), "utf-8")
    return folder


def up(options: UpOptions) -> tuple[dict[str, Any], Path]:
    """Fly the scenario; its metrics and the flight folder (metrics.json, figure.png,
    trajectories.npz written there)."""
    if options.speedup != 1.0:
        use_clock(Clock(options.speedup, time.time()))
    folder = flight_folder(options)
    started = time.perf_counter()
    duration = asyncio.run(fly(options, folder))
    metrics, trajectory = flight_metrics(read_flight(folder), duration)
    metrics.update(
        seed=options.seed,
        flavour=options.autopilot,
        vehicles=options.vehicles,
        wall_seconds=time.perf_counter() - started,
    )
    (folder / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n", encoding="utf-8")
    trajectory.save(folder / "trajectories.npz")
    from gcs.figures import render_run_figure  # matplotlib: 0.5 s, for the figure only

    render_run_figure(trajectory, metrics, folder / "figure.png")
    return metrics, folder
