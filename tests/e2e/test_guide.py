"""The user guide, run: each session of `tests.guide.SESSIONS` takes its commands from
the guide's ```sh blocks and runs them end to end on loopback (the real emulator, Zenoh and
processes), in the guide's order, and checks that they do what the guide says.

Each command runs as written except for what a shared machine needs (`Loopback.argv`):
FOLDER -> a temporary flight folder, DEVICE -> a pseudo-terminal relayed to an emulated
vehicle's TCP port, HOST and 0.0.0.0 -> 127.0.0.1, the bus port 7447 -> a free port, the
layouts' vehicle ports (5760 + 10 i, 14540 + i) -> a free block, and `--base-port` (that
block's port of the command's first vehicle) appended to an emulator, `agent --all` or
doctor that uses its layout's default ports. `swarm action` without --yes gets a terminal
and the answer y. The commands run in a temporary working folder.

What the tests add, where the guide runs something it does not show: the emulator for the
sessions whose page starts none (logs, across machines: the quick start's, every vehicle on
this one machine), one emulated vehicle behind each link of the autopilots page (its keys
made by `swarm keys init`, for the signed one), and `--duration 10` on `swarm up paper-2`,
whose 60 s formation flight is what `make demo` flies in full. The keys session (to do)
also adds agents for the vehicles its block leaves to other hosts, before its action.

The SITL sessions (autopilots.md's `### SITL`: real ArduCopter and PX4 SIH, from
ARDUPILOT_SITL and PX4_SITL_DIR) run every command inside a network namespace the test
creates, where the autopilots' fixed ports are free: there the guide's ports stay as written
(`Loopback.as_written`). The test adds `--duration 10` to `swarm up --vehicles ...`, the
flight folder whose `scenario.toml` the by-hand sessions fly (FOLDER: made as `swarm up`
makes it) and a bus watcher inside the namespace.
"""

from __future__ import annotations

import asyncio
import json
import math
import re
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from pymavlink import mavutil

from gcs import cli
from gcs.up import UpOptions, flight_folder
from sim_vehicle.sitl import px4_instance_free
from tests.e2e.bus_watch import Watch
from tests.guide import (
    COMMANDS,
    LOGS,
    ROOT,
    SERVING,
    Command,
    Loopback,
    Session,
    agent_ids,
    python_block,
    session_commands,
)
from tests.netutil import free_port
from tests.procs import Child, Group, processes
from tests.pty_relay import PtyRelay
from tests.sitl.support import missing, px4_on_sitl_worker, sitl_binaries, sitl_host
from vehicle_link.bus import keys
from vehicle_link.bus.schema import FormationCommand
from vehicle_link.bus.zenoh_io import Bus, BusConfig
from vehicle_link.layouts import SITL_AUTOPILOT

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]
MISSION = "paper-1"
ALL = (1, 2, 3, 4)
#: s to take off, fly to the start positions and join (shared cores: generous).
FLY = 90.0
#: s of formation commands with every vehicle a member before a recording stops.
RECORDED = 8.0
#: s on SITL from the agents' start to a formation of every vehicle (a cold ArduCopter's
#: EKF takes GPS 20-40 s after boot, then arming, take-off and staging), and for a
#: `swarm up` of 10 s flown to end (measured 112 s on ArduCopter, 72 s on PX4, 2 cores).
SITL_FLY, SITL_UP = 150.0, 200.0
#: s a bus watcher gets to open its session.
READY_WATCH = 30.0
#: PX4 holds a POSIX lock on this file + I while instance I runs, machine-wide.


@pytest.fixture
def workdir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.fixture
def group() -> Iterator[Group]:
    """The session's children; each must have stopped cleanly on Ctrl-C."""
    with processes() as started:
        yield started
    for child in started:
        assert child.returncode == 0, f"exit {child.returncode}\n{child.tail()}"


# --- what the guide says happens -----------------------------------------------------------
def status(agent: Child, ids: tuple[int, ...] | list[int], new: str, timeout: float = FLY) -> None:
    """Each vehicle of `ids` has reported `new` in the agent's log."""
    for vid in ids:
        agent.wait_for_match(rf"vehicle {vid}: \S+ -> {new}\b", timeout, "stderr")


async def _formation(endpoint: str, members: tuple[int, ...], span: float) -> FormationCommand:
    commands: list[FormationCommand] = []
    done = asyncio.Event()

    def on_command(_key: str, command: FormationCommand) -> None:
        if command.members == members:
            commands.append(command)
            if command.t - commands[0].t >= span:
                done.set()

    async with Bus(BusConfig(mode="client", connect=(endpoint,))) as bus:
        bus.subscribe(keys.formation_command(MISSION), FormationCommand, on_command)
        async with asyncio.timeout(FLY):
            await done.wait()
    return commands[-1]


def formation(where: Loopback, members: tuple[int, ...] = ALL, span: float = 1.0) -> None:
    """The ground station publishes formation commands with these members for span s."""
    command = asyncio.run(_formation(where.endpoint, members, span))
    assert command.members == members


#: What the tests add to the guide's `swarm up`: a short flight, judged by its metrics
#: (a run that fell behind is tested in tests/e2e/test_up.py).
UP_EXTRA = ("--duration", "10", "--allow-degraded")


def answered(done: subprocess.CompletedProcess[str], ids: tuple[int, ...]) -> None:
    """`swarm action` printed an answer of every vehicle (its exit status says all came)."""
    action = done.args[done.args.index("action") + 1]
    assert f"sent {action} to" in done.stdout
    for vid in ids:
        assert re.search(rf"^vehicle {vid}: \S+ \({action}\b", done.stdout, re.M), done.stdout


def doctor_table(done: subprocess.CompletedProcess[str], ids: tuple[int, ...] = ()) -> str:
    """The doctor's table: every vehicle's heartbeat, nothing failed."""
    table = done.stdout
    tally = re.search(r"^(\d+) pass, (\d+) warn, (\d+) fail$", table, re.M)
    assert tally and int(tally[1]) > 0 and tally[3] == "0", table
    for vid in ids:
        assert re.search(rf"heartbeat\W+pass\W+\S+: sysid {vid},", table), table
    return table


def stop(*children: Child) -> None:
    """Ctrl-C; each stops cleanly."""
    for child in children:
        child.stop()
    for child in children:
        child.reap()
        assert child.returncode == 0, child.tail()


def fly_one(s: Session, command: Command) -> None:
    """One agent: connects, is launched by the formation command and climbs off to its start
    position; then Ctrl-C stops it (its vehicle stays in the air: the next agent gets its
    own)."""
    agent = s.start(command)
    status(agent, (1,), "staging")
    stop(agent)


def tlog_types(path: Path) -> set[str]:
    """The message types of a tlog (both directions)."""
    tlog = mavutil.mavlink_connection(str(path))
    kinds = set()
    while (msg := tlog.recv_match()) is not None:
        kinds.add(msg.get_type())
    return kinds


@contextmanager
def relayed(s: Session, port: int) -> Iterator[PtyRelay]:
    """DEVICE: a pseudo-terminal relayed to the vehicle on TCP `port`, while it lasts."""
    relay = PtyRelay(port)
    s.where.device = relay.device
    try:
        yield relay
    finally:
        relay.close()


# --- the sessions --------------------------------------------------------------------------
def test_quick_start_by_hand_with_doctor_and_actions(workdir: Path, group: Group) -> None:
    """quick-start.md's three terminals and its doctor and land (troubleshooting.md's and
    safety.md's doctor is the same command), troubleshooting.md's start."""
    emulate, gcs, doctor, agent, start, land = session_commands("quick-start")
    s = Session(group)
    s.start_all(emulate, gcs)
    table = doctor_table(s.run(doctor), ALL)
    assert re.search(r"gcs presence\W+pass", table), table
    agents = s.start(agent)
    status(agents, ALL, "flying")
    formation(s.where)
    for action in (start, land):
        answered(s.run(action), ALL)
    status(agents, ALL, "landing")


def test_px4_layout(workdir: Path, group: Group) -> None:
    """quick-start.md's PX4 block with the quick start's ground station."""
    emulate, gcs, agent = session_commands("px4")
    s = Session(group)
    s.start_all(emulate, gcs)
    status(s.start(agent), ALL, "flying")
    formation(s.where)


def test_arm_takeoff_launches_agents_that_wait(workdir: Path, group: Group) -> None:
    """troubleshooting.md's arm-takeoff, for agents started with `--launch on-request` (the
    test's own: the guide shows no such agent command) on the quick start's system."""
    emulate, gcs, arm_takeoff = session_commands("launch-on-request")
    s = Session(group)
    s.start_all(emulate, gcs)
    agents = s.start(
        [
            "swarm",
            "agent",
            "--all",
            "--mission",
            MISSION,
            "--launch",
            "on-request",
            "--zenoh-connect",
            s.where.endpoint,
            "--base-port",
            str(s.where.ardupilot),
        ]
    )
    answered(s.run(arm_takeoff), ALL)
    status(agents, ALL, "flying")
    formation(s.where)


def test_logs_record_replay_plot_and_tlogs(workdir: Path, group: Group) -> None:
    """logs.md: a recorded flight, then its replay, plots, tlog dumps and Python blocks."""
    emulate, gcs, agent, replay, plot, plot_again, dump, dump_csv = session_commands("logs")
    folder = workdir / "flight"
    s = Session(group, Loopback(folder=folder))
    _, recorder = s.start_all(emulate, gcs)
    agents = s.start(agent)
    status(agents, ALL, "flying")
    formation(s.where, span=RECORDED)
    stop(agents, recorder)
    assert {p.name for p in (folder / "tlogs").iterdir()} == {f"vehicle-{i}.tlog" for i in ALL}

    metrics = json.loads(s.run(replay).stdout)
    # no ground truth in a recorded flight: the metrics are around the estimate
    assert metrics["n_vehicles"] == 4 and metrics["target_source"] == "estimate", metrics
    assert math.isfinite(metrics["orbit_radius_error_mean"]), metrics
    assert metrics["estimate_replay_identical_fraction"] > 0.8, metrics
    for command, figure in ((plot, "figure.png"), (plot_again, "figure-again.png")):
        assert s.run(command).stdout.strip() == str(folder / figure)
        assert (folder / figure).stat().st_size > 10_000

    dumped = s.run(dump).stdout
    assert "GLOBAL_POSITION_INT" in dumped and "SET_POSITION_TARGET_LOCAL_NED" in dumped
    rows = s.run(dump_csv).stdout.splitlines()
    assert len(rows) > 100 and rows[0].startswith("timestamp") and "lat" in rows[0]

    # its Python blocks, on the real bus.jsonl
    printed = [
        python_block(c, folder) for c in COMMANDS if c.page == LOGS and c.language == "python"
    ]
    assert printed and all(printed), printed
    assert all(f"vehicle {vid}: " in printed[0] for vid in ALL), printed[0]


def test_across_machines_router_plain_tcp(workdir: Path, group: Group) -> None:
    """across-machines.md's router block: two hosts' agents, the ground station and an
    action, every one a client of the router."""
    emulate, router, gcs, first_half, second_half, hold = session_commands("across-machines")
    s = Session(group)
    # every host's terminal at once: the clients wait for the router
    _, _, _, *agents = s.start_all(emulate, router, gcs, first_half, second_half)
    ids = [agent_ids(s.words(half)) for half in (first_half, second_half)]
    assert sorted(ids[0] + ids[1]) == list(ALL)  # one host's share each
    for child, share in zip(agents, ids, strict=True):
        status(child, share, "flying")
    formation(s.where)
    answered(s.run(hold), ALL)
    for child, share in zip(agents, ids, strict=True):
        status(child, share, "holding")


def test_autopilots_one_agent_per_link(workdir: Path, group: Group) -> None:
    """autopilots.md's single agents, each on its own emulated vehicle: TCP, udpin (PX4),
    serial at 921600 with a tlog and at 57600 (radio), and the signed serial link after its
    doctor."""
    gcs, tcp, udpin, serial_agent, radio_agent, doctor, signed = session_commands(
        "autopilots-links"
    )
    s = Session(group)
    assert cli.main(["keys", "init", "fleet-keys", "--mission", MISSION]) == 0
    vehicle = ("swarm", "emulate", "--count", "1", "--scenario", MISSION)
    # behind each serial line an emulated vehicle (the signed one with its key)
    serial, radio, signing = (free_port() for _ in range(3))
    s.start_all(
        gcs,
        [*vehicle, "--base-port", str(s.where.ardupilot)],
        [*vehicle, "--flavour", "px4", "--base-port", str(s.where.px4)],
        *([*vehicle, *extra, "--base-port", str(port)]
          for port, extra in ((serial, ()), (radio, ()), (signing, ("--keys", "fleet-keys")))),
    )  # fmt: skip

    fly_one(s, tcp)
    fly_one(s, udpin)
    for command, port in ((serial_agent, serial), (radio_agent, radio)):
        with relayed(s, port):
            fly_one(s, command)
    assert {"HEARTBEAT", "GLOBAL_POSITION_INT", "COMMAND_ACK", "SET_POSITION_TARGET_LOCAL_NED",
            "COMMAND_LONG"} <= tlog_types(workdir / "tlogs" / "vehicle-1.tlog")  # fmt: skip
    with relayed(s, signing):
        table = doctor_table(s.run(doctor), (1,))
    assert re.search(r"signing\W+pass", table), table
    with relayed(s, signing):
        fly_one(s, signed)


def test_quick_start_whole_system(workdir: Path) -> None:
    """quick-start.md's 60 s headless run of paper-2 and `swarm up` (10 s flown, see the
    module's docstring)."""
    sim, up = session_commands("whole-system")
    s = Session(Group())
    s.run(sim)
    metrics = json.loads((workdir / "runs" / "paper-2" / "metrics.json").read_text())
    assert metrics["scenario"] == "paper-2" and metrics["duration"] >= 60
    flown = json.loads(s.run(up, extra=UP_EXTRA, timeout=240).stdout)
    (folder,) = (workdir / "runs" / "demo").iterdir()
    assert folder.name.startswith("paper-2-")
    assert json.loads((folder / "metrics.json").read_text()) == flown
    assert flown["n_vehicles"] == 4 and flown["target_rmse"] < 1.0
    assert len(list((folder / "tlogs").glob("vehicle-*.tlog"))) == 4


@pytest.mark.timeout(420)
def test_across_machines_with_keys(workdir: Path, group: Group) -> None:
    """across-machines.md's keys block (TLS, access control, signing), safety.md's doctor
    with keys and the secured `swarm up`, in the guide's order. The test adds an emulator
    signing with the fleet's keys."""
    s = Session(group)
    emulator = ["swarm", "emulate", "--scenario", MISSION, "--keys", "fleet-keys",
                "--base-port", str(s.where.ardupilot)]  # fmt: skip
    flown: list[int] = []

    def fly(words: Command | list[str]) -> None:
        ids = agent_ids(s.words(words))
        status(s.start(words), ids, "(staging|flying)")
        flown.extend(ids)

    for command in session_commands("across-machines-keys"):
        sub = command.words[1]
        if sub in ("agent", "doctor") and emulator:
            s.start(emulator)
            emulator = []
        if sub == "agent":
            fly(command)
        elif sub in SERVING:
            s.start(command)
        elif sub == "up":
            assert json.loads(s.run(command, extra=UP_EXTRA, timeout=240).stdout)
        elif sub == "action":
            answered(s.run(command), tuple(flown))
        elif sub == "doctor":
            assert re.search(r"signing\W+pass", doctor_table(s.run(command)))
        else:
            s.run(command)


# --- real autopilots (SITL), inside a network namespace ----------------------------------------
def sitl_ready(vehicles: str) -> None:
    """The SITL build of `vehicles` and, for PX4, the guide's instance numbers free (fails on
    CI without them, else skips)."""
    sitl_binaries(SITL_AUTOPILOT[vehicles])
    if SITL_AUTOPILOT[vehicles] == "px4" and not all(map(px4_instance_free, range(len(ALL)))):
        missing(f"PX4 SITL instances 0..{len(ALL) - 1} are not all free on this machine")


@contextmanager
def in_namespace(folder: Path | None = None) -> Iterator[Session]:
    """A session inside a network namespace of its own, on the guide's own ports; its
    serving commands must each stop cleanly on Ctrl-C before the namespace goes."""
    with sitl_host() as host:
        with processes() as group:
            yield Session(group, Loopback.as_written(folder), host)
        for child in group:
            assert child.returncode == 0, f"exit {child.returncode}\n{child.tail()}"


def watch(s: Session) -> Watch:
    """A bus watcher (tests/e2e/bus_watch.py) on the session's bus, inside its host."""
    assert s.host is not None
    argv = ["env", f"PYTHONPATH={ROOT}", sys.executable, "-m", "tests.e2e.bus_watch",
            MISSION, s.where.endpoint]  # fmt: skip
    watcher = s.group.start(s.host.exec(argv))
    watcher.wait_for_match("^watching", READY_WATCH)
    return Watch(watcher)


@pytest.mark.parametrize("vehicles", px4_on_sitl_worker(SITL_AUTOPILOT))
def test_sitl_swarm_up(vehicles: str, workdir: Path) -> None:
    """autopilots.md's `swarm up paper-1 --vehicles ...-sitl` (10 s flown): exit status 0,
    its metrics in metrics.json, the SITL's working folders in the flight folder."""
    sitl_ready(vehicles)
    (up,) = session_commands(f"sitl-{SITL_AUTOPILOT[vehicles]}-up")
    with in_namespace() as s:
        flown = json.loads(s.run(up, extra=UP_EXTRA, timeout=SITL_UP).stdout)
    (folder,) = (workdir / "runs").iterdir()
    assert folder.name.startswith(f"{MISSION}-")
    assert json.loads((folder / "metrics.json").read_text()) == flown
    assert flown["vehicles"] == vehicles and flown["n_vehicles"] == len(ALL), flown
    assert flown["last_min_separation"] > 0.5, flown  # the envelope's min_separation
    assert (folder / "sitl" / "vehicle-1").is_dir()
    assert (folder / "figure.png").stat().st_size > 10_000


@pytest.mark.timeout(360)  # the waits' own timeouts first: READY, SITL_FLY
@pytest.mark.parametrize("vehicles", px4_on_sitl_worker(SITL_AUTOPILOT))
def test_sitl_by_hand(vehicles: str, workdir: Path) -> None:
    """autopilots.md's four terminals on SITL (autopilots, ground station, agents, cameras)
    on the mission copy of a flight folder: every agent reports `ready`, then a formation
    command with every vehicle a member comes."""
    sitl_ready(vehicles)
    folder = flight_folder(UpOptions(MISSION, out=workdir / "runs", vehicles=vehicles))
    sitl, gcs, agent, camera = session_commands(f"sitl-{SITL_AUTOPILOT[vehicles]}")
    with in_namespace(folder) as s:
        s.start_all(sitl, gcs)
        watcher = watch(s)
        s.start_all(agent, camera)  # each agent: ready
        watcher.window(ALL, settle=0.0, length=1.0, timeout=SITL_FLY)
    assert (workdir / "runs" / "sitl" / "vehicle-1" / "sitl.log").stat().st_size > 0
