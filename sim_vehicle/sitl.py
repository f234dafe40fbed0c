"""Real SITL autopilots for a mission: ArduCopter SITL or PX4 SIH, one instance per vehicle.

`find_binaries` locates the builds from environment variables, `plan` turns a scenario and
`SitlOptions` into one `SitlInstance` per vehicle (pure: argv, environment, files, ports,
home), and `SitlFleet` starts them all at once, reports an instance that exits on its own and
stops them (SIGINT, then SIGKILL after a timeout).

Each instance sits on the port layout of `swarm agent --all --layout A` (vehicle_link.agent_command
LAYOUTS) and has its home at its vehicle's start position (the emulator's parking spots:
mission ENU (x, y) of `[[vehicles]]`, on the terrain, converted from the mission `[origin]`),
so a formation starts spread out as in the emulator. Timeouts the autopilot applies to the
agent's streams (setpoints, GCS heartbeat) are set in the autopilot's simulated seconds:
wall seconds x speedup, so they keep their meaning against the agent's wall clock; agents on
the same sped-up clock (`swarm up --speedup`) need them unscaled.

ArduPilot SITL starts its clock only when the first client connects on SERIAL0 (the agent's
port): until then it waits, listening, and its camera port (SERIAL1) is not open yet.
"""

from __future__ import annotations

import asyncio
import contextlib
import fcntl
import math
import os
import signal
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import NamedTuple, Self

from sim_vehicle.emulator import EmulatorConfig, parking
from vehicle_link.frames import enu_to_geodetic
from vehicle_link.layouts import LAYOUTS
from vehicle_link.mavlink_io import LinkConfig
from vehicle_link.mission.profiles import FITTED
from vehicle_link.mission.schema import Scenario
from vehicle_link.processes import Child, ChildFailedError, die_with_parent

AUTOPILOTS = ("ardupilot", "px4")
#: The staging tolerance (m) a vehicle hovering at its start position on each SITL meets
#: (docs/autopilots.md). PX4 SIH's simulated GPS wanders, and PX4's own position loop holds
#: its estimate 0.31-0.35 m (mean) / 0.65-0.80 m (p95) off the start, four vehicles over
#: 224 s; it states a horizontal accuracy of 0.29 m (ESTIMATOR_STATUS), and 0.6 m is twice
#: that: all four within it 76 % of the time, never more than 13 s all at once outside.
#: ArduCopter SITL's GPS has no noise: it held its start within 0.01 m.
STAGE_TOLERANCE = {"ardupilot": 0.3, "px4": 0.6}
#: What a mission flown on each SITL (with the parameters set here) states unless it does
#: itself: the vehicle response profile fitted to that SITL (`vehicle_link.mission.profiles`:
#: its response delay, which the gains are fitted to, and tracking lag), and the staging
#: tolerance a hovering vehicle meets there.
SITL_MISSION: dict[str, dict[str, dict[str, object]]] = {
    f"{autopilot}-sitl": {
        "vehicle": {"profile": profile},
        "formation": {"stage_tolerance": STAGE_TOLERANCE[autopilot]},
    }
    for autopilot, profile in FITTED.items()
}
#: Environment variables naming the builds.
ARDUPILOT_ENV = "ARDUPILOT_SITL"
ARDUPILOT_DEFAULTS_ENV = "ARDUPILOT_SITL_DEFAULTS"
PX4_ENV = "PX4_SITL_DIR"
#: ArduPilot's default SITL copter parameters, next to the binary unless overridden.
ARDUPILOT_DEFAULTS = "copter.parm"
#: The mission's own ArduPilot parameters, in the instance's folder, loaded after the defaults.
ARDUPILOT_EXTRA = "extra.parm"
#: ArduPilot SITL instance I serves SERIALn on TCP 5760 + 10·I + n (n = 0, 2, 3): SERIAL1,
#: the second MAVLink port, carries a camera component (ArduPilot routes it to SERIAL0).
ARDUPILOT_SERIAL1 = 2
#: PX4 SITL instance I's onboard-payload MAVLink link listens on UDP 14280 + I and forwards
#: what it hears to the other forwarding links, the offboard one (the agent's) among them
#: (etc/init.d-posix/px4-rc.mavlink).
PX4_PAYLOAD_PORT = 14280
#: PX4 locks instance I machine-wide (not per network namespace) with this file + I.
PX4_LOCK = "/tmp/px4_lock-"
#: PX4 gives instances from 10 on one shared offboard port (14549): at most 10 per machine.
PX4_MAX_INSTANCES = 10
#: PX4 SIH quadrotor x airframe, and the simulator it runs.
PX4_AIRFRAME = {
    "PX4_SYS_AUTOSTART": "10040",
    "PX4_SIMULATOR": "sihsim",
    "PX4_SIM_MODEL": "sihsim_quadx",
}
#: PX4 files of an earlier run that would override this run's parameters and missions.
PX4_STALE = ("parameters.bson", "parameters_backup.bson", "dataman")
#: A log line that says the instance listens: ArduPilot waits on SERIAL0, PX4 finished rcS.
READY_MARKER = {
    "ardupilot": "Waiting for connection",
    "px4": "Startup script returned successfully",
}
#: The agent's MAVLink system id: the ground station ArduPilot's GCS failsafe watches.
AGENT_SYSID = LinkConfig.source_system
#: Wall seconds the agent's streams may stop before the autopilot acts (x speedup in the
#: autopilot's simulated seconds): setpoints (GUID_TIMEOUT, COM_OF_LOSS_T), heartbeat.
SETPOINT_TIMEOUT = 1.0
GCS_TIMEOUT = 5.0
#: Seconds an instance gets to exit after SIGINT before it is killed.
STOP_TIMEOUT = 10.0
#: Seconds every instance gets to show its READY_MARKER.
READY_TIMEOUT = 30.0


@dataclass(frozen=True)
class SitlBinaries:
    """One autopilot's SITL build: program (arducopter, px4/bin/px4); ArduPilot's defaults
    file; PX4's etc/ folder and the px4-* command names its start-up scripts call."""

    autopilot: str
    program: Path
    defaults: Path | None = None
    rootfs: Path | None = None
    commands: tuple[str, ...] = ()


def _existing(environ: Mapping[str, str], name: str, what: str) -> Path:
    value = environ.get(name)
    if not value:
        raise ValueError(f"{name}: not set; set it to {what}")
    path = Path(value).expanduser().absolute()
    if not path.exists():
        raise ValueError(f"{name}: {path} does not exist; set it to {what}")
    return path


def find_binaries(autopilot: str, environ: Mapping[str, str] = os.environ) -> SitlBinaries:
    """The build named by ARDUPILOT_SITL (+ ARDUPILOT_SITL_DEFAULTS) or PX4_SITL_DIR;
    ValueError naming the variable and what is wrong."""
    if autopilot == "ardupilot":
        program = _existing(environ, ARDUPILOT_ENV, "the path of your arducopter SITL build")
        if ARDUPILOT_DEFAULTS_ENV in environ:
            defaults = _existing(
                environ, ARDUPILOT_DEFAULTS_ENV, "ArduPilot's SITL copter parameters file"
            )
        else:
            defaults = program.parent / ARDUPILOT_DEFAULTS
            if not defaults.is_file():
                raise ValueError(
                    f"{ARDUPILOT_ENV}: no {ARDUPILOT_DEFAULTS} next to {program}; "
                    f"set {ARDUPILOT_DEFAULTS_ENV} to ArduPilot's SITL copter parameters file"
                )
        if "," in str(defaults):
            raise ValueError(f"{ARDUPILOT_DEFAULTS_ENV}: {defaults}: a path without commas")
        return SitlBinaries(autopilot, program, defaults=defaults)
    if autopilot == "px4":
        folder = _existing(environ, PX4_ENV, "your PX4 SITL folder (bin/px4 and etc/)")
        program, rootfs = folder / "bin" / "px4", folder / "etc"
        for need in (program, rootfs / "init.d-posix" / "rcS"):
            if not need.is_file():
                raise ValueError(f"{PX4_ENV}: {folder} has no {need.relative_to(folder)}")
        commands = tuple(sorted(p.name for p in program.parent.glob("px4-*")))
        return SitlBinaries(autopilot, program, rootfs=rootfs, commands=commands)
    raise ValueError(f"autopilot: one of {', '.join(AUTOPILOTS)}, got {autopilot!r}")


@dataclass(frozen=True)
class SitlOptions:
    """count: vehicles (None: the rest of the mission from `first`, a 0-based scenario
    index); speedup: simulated clock rate; workdir: parent of the instances' folders;
    offset: SITL instance number of the first vehicle (its ports: the layout's + offset);
    shared_clock: the agents keep time on the same sped-up clock (`swarm up --speedup`), so
    the timeouts the autopilot applies to their streams are not scaled by speedup."""

    autopilot: str
    count: int | None = None
    first: int = 0
    speedup: float = 1.0
    workdir: Path = Path("runs/sitl")
    offset: int = 0
    shared_clock: bool = False

    def __post_init__(self) -> None:
        if self.autopilot not in AUTOPILOTS:
            raise ValueError(f"autopilot: one of {', '.join(AUTOPILOTS)}, got {self.autopilot!r}")
        if self.count is not None and self.count < 1:
            raise ValueError(f"count: must be >= 1, got {self.count}")
        if self.first < 0:
            raise ValueError(f"first: must be >= 0, got {self.first}")
        if not (math.isfinite(self.speedup) and self.speedup > 0):
            raise ValueError(f"speedup: must be > 0, got {self.speedup}")
        if self.offset < 0:
            raise ValueError(f"instance-offset: must be >= 0, got {self.offset}")


@dataclass(frozen=True)
class SitlInstance:
    """One SITL process. vehicle_id: bus id (scenario index + 1), also its MAVLink system id;
    instance: SITL instance number (ports); home: lat, lon (deg), alt (m AMSL) on the ground
    at the vehicle's start position; agent_url / camera_url: connection strings of the agent
    and of a camera component; params: what the mission sets (values in the autopilot's
    units); files: (name, text) written into cwd; links: (name, target) symbolic links made
    in cwd; stale: files of an earlier run removed from cwd; env: the whole environment."""

    name: str
    autopilot: str
    vehicle_id: int
    instance: int
    argv: tuple[str, ...]
    env: Mapping[str, str]
    cwd: Path
    log: Path
    agent_url: str
    camera_url: str
    home: tuple[float, float, float]
    params: Mapping[str, float]
    files: tuple[tuple[str, str], ...] = ()
    links: tuple[tuple[str, str], ...] = ()
    stale: tuple[str, ...] = ()

    @property
    def sysid(self) -> int:
        return self.vehicle_id


def free_offset(autopilot: str, count: int) -> int:
    """The first instance number from which `count` instances of the autopilot can start
    here: PX4 locks each instance I machine-wide (PX4_LOCK + I, across network namespaces
    too), so the first run of `count` unlocked ones; ArduPilot shares nothing but its ports
    (free in a namespace of its own): 0. ValueError if PX4 has no `count` free."""
    if autopilot != "px4":
        return 0
    for offset in range(PX4_MAX_INSTANCES - count + 1):
        if all(px4_instance_free(i) for i in range(offset, offset + count)):
            return offset
    raise ValueError(f"no {count} free PX4 SITL instances here (at most {PX4_MAX_INSTANCES})")


def px4_instance_free(instance: int) -> bool:
    """Whether no PX4 holds instance `instance`'s lock: a POSIX record lock (lockf), probed
    by taking a shared one for a moment (it conflicts with PX4's exclusive one)."""
    try:
        fd = os.open(f"{PX4_LOCK}{instance}", os.O_RDONLY)
    except FileNotFoundError:
        return True
    try:
        fcntl.lockf(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:  # EAGAIN or EACCES: held
        return False
    finally:
        os.close(fd)  # closing releases the probe's own lock
    return True


def mission_params(autopilot: str, speedup: float) -> dict[str, float]:
    """The parameters every instance gets (docs/autopilots.md says why each); speedup: the
    autopilot's simulated seconds per second of the agents' clock."""
    if autopilot == "ardupilot":
        return {
            "GUID_TIMEOUT": SETPOINT_TIMEOUT * speedup,
            "FS_GCS_ENABLE": 5,  # land
            "FS_GCS_TIMEOUT": GCS_TIMEOUT * speedup,
            "MAV_GCS_SYSID": AGENT_SYSID,  # the firmware knows one of the two names
            "SYSID_MYGCS": AGENT_SYSID,
        }
    return {
        "COM_OF_LOSS_T": SETPOINT_TIMEOUT * speedup,
        "COM_OBL_RC_ACT": 5,  # hold
        "COM_RC_IN_MODE": 4,  # stick input disabled
        "NAV_DLL_ACT": 3,  # land
        "MPC_XY_VEL_P_ACC": 3.0,
        "MPC_XY_VEL_I_ACC": 2.0,
    }


def _number(value: float) -> str:
    return f"{value:.10g}"


def instance_urls(autopilot: str, instance: int) -> tuple[str, str]:
    """The connection strings of SITL instance `instance` of an autopilot: the agent's, and
    a camera component's (ArduPilot's SERIAL1, PX4's payload link)."""
    layout = LAYOUTS[autopilot]
    port = layout.port(instance)
    if autopilot == "ardupilot":
        return layout.url.format(port=port), layout.url.format(port=port + ARDUPILOT_SERIAL1)
    return layout.url.format(port=port), f"udpout:127.0.0.1:{PX4_PAYLOAD_PORT + instance}"


def plan(
    scenario: Scenario,
    options: SitlOptions,
    binaries: SitlBinaries,
    environ: Mapping[str, str] = os.environ,
) -> list[SitlInstance]:
    """One instance per vehicle `first` .. `first + count - 1` of the scenario; `environ` is
    the environment they inherit. ValueError naming the option when they do not fit."""
    if binaries.autopilot != options.autopilot:
        raise ValueError(f"autopilot: {options.autopilot} options with {binaries.autopilot} builds")
    count = scenario.n_vehicles - options.first if options.count is None else options.count
    if not (count >= 1 and options.first + count <= scenario.n_vehicles):
        raise ValueError(
            f"first/count: vehicles {options.first}..{options.first + count - 1} are not within "
            f"the scenario's 0..{scenario.n_vehicles - 1}"
        )
    if options.first + count >= AGENT_SYSID:
        raise ValueError(f"first/count: system ids must stay below the agent's, {AGENT_SYSID}")
    if options.autopilot == "ardupilot" and "," in str(options.workdir.absolute()):
        raise ValueError(f"workdir: {options.workdir}: ArduPilot needs a path without commas")
    _, base, stride = LAYOUTS[options.autopilot]
    last = options.offset + count - 1
    if options.autopilot == "px4" and last >= PX4_MAX_INSTANCES:
        raise ValueError(f"instance-offset/count: PX4 runs instances 0..{PX4_MAX_INSTANCES - 1}")
    if base + stride * last + ARDUPILOT_SERIAL1 > 65535:
        raise ValueError(f"instance-offset/count: no ports left for instance {last}")
    origin, homes, _, _ = parking(EmulatorConfig(count, options.first, scenario=scenario))
    lat, lon, alt = enu_to_geodetic(homes, origin)
    params = mission_params(options.autopilot, 1.0 if options.shared_clock else options.speedup)
    make = _ardupilot if options.autopilot == "ardupilot" else _px4
    instances = []
    for k in range(count):
        vid, number = options.first + k + 1, options.offset + k
        name = f"vehicle-{vid}"
        cwd = (options.workdir / name).absolute()
        home = (float(lat[k]), float(lon[k]), float(alt[k]))
        run = make(binaries, options, _Place(number, vid, cwd, home), params, environ)
        agent_url, camera_url = instance_urls(options.autopilot, number)
        instances.append(
            SitlInstance(
                name=name,
                autopilot=options.autopilot,
                vehicle_id=vid,
                instance=number,
                argv=run.argv,
                env=run.env,
                cwd=cwd,
                log=cwd / "sitl.log",
                agent_url=agent_url,
                camera_url=camera_url,
                home=home,
                params=params,
                files=run.files,
                links=run.links,
                stale=run.stale,
            )
        )
    return instances


class _Place(NamedTuple):
    instance: int
    sysid: int
    cwd: Path
    home: tuple[float, float, float]


class _Run(NamedTuple):
    argv: tuple[str, ...]
    env: dict[str, str]
    files: tuple[tuple[str, str], ...] = ()
    links: tuple[tuple[str, str], ...] = ()
    stale: tuple[str, ...] = ()


def _ardupilot(
    binaries: SitlBinaries,
    options: SitlOptions,
    place: _Place,
    params: Mapping[str, float],
    environ: Mapping[str, str],
) -> _Run:
    lat, lon, alt = place.home
    argv = (
        str(binaries.program), "-w", "-I", str(place.instance), "--model", "+",
        "--speedup", _number(options.speedup), "--sysid", str(place.sysid),
        "--home", f"{lat:.9f},{lon:.9f},{alt:.3f},0",
        "--defaults", f"{binaries.defaults},{place.cwd / ARDUPILOT_EXTRA}",
    )  # fmt: skip
    text = "".join(f"{name} {_number(value)}\n" for name, value in params.items())
    return _Run(argv, dict(environ), files=((ARDUPILOT_EXTRA, text),))


def _px4(
    binaries: SitlBinaries,
    options: SitlOptions,
    place: _Place,
    params: Mapping[str, float],
    environ: Mapping[str, str],
) -> _Run:
    lat, lon, alt = place.home
    bin_dir = place.cwd / "bin"
    # The px4-* commands must be links to px4 (PX4 picks the module by the name it is called
    # by); made in the instance's bin/, first on PATH, they work from any copy of the build.
    links = (
        ("bin/px4", str(binaries.program)),
        *(
            (f"bin/{n}", str(binaries.program.parent / n) if n.endswith(".sh") else "px4")
            for n in binaries.commands
        ),
    )
    env = {
        **environ,
        **PX4_AIRFRAME,
        "PATH": os.pathsep.join((str(bin_dir), environ.get("PATH", os.defpath))),
        "PX4_HOME_LAT": f"{lat:.9f}",
        "PX4_HOME_LON": f"{lon:.9f}",
        "PX4_HOME_ALT": f"{alt:.3f}",
        "PX4_SIM_SPEED_FACTOR": _number(options.speedup),
        **{f"PX4_PARAM_{name}": _number(value) for name, value in params.items()},
        "PX4_PARAM_MAV_SYS_ID": str(place.sysid),  # else instance + 1
    }
    argv = (str(bin_dir / "px4"), "-i", str(place.instance), "-d", str(binaries.rootfs))
    return _Run(argv, env, links=links, stale=PX4_STALE)


def prepare(instance: SitlInstance) -> None:
    """Make the instance's folder: its files and links written, an earlier run's state gone."""
    instance.cwd.mkdir(parents=True, exist_ok=True)
    for name in instance.stale:
        (instance.cwd / name).unlink(missing_ok=True)
    for name, text in instance.files:
        (instance.cwd / name).write_text(text, encoding="utf-8")
    for name, target in instance.links:
        link = instance.cwd / name
        link.parent.mkdir(parents=True, exist_ok=True)
        link.unlink(missing_ok=True)
        link.symlink_to(target)


class SitlFleet:
    """The instances as child processes (`async with SitlFleet(plan(...)) as fleet`): started
    together, each one's output in its log; `failed` is set, with `failure` saying which and
    its last log lines, when one exits on its own; stopped with SIGINT, then SIGKILL after
    `stop_timeout` s. Children get SIGTERM if this process dies."""

    def __init__(self, instances: Sequence[SitlInstance], stop_timeout: float = STOP_TIMEOUT):
        self.instances = tuple(instances)
        self.stop_timeout = stop_timeout
        self.children: list[Child] = []
        self.failed = asyncio.Event()
        self.failure: ChildFailedError | None = None
        self._ready = {i.name: asyncio.Event() for i in self.instances}
        self._stopping = False
        self._tasks: set[asyncio.Task[None]] = set()

    async def __aenter__(self) -> Self:
        await self.start()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.stop()

    async def start(self) -> None:
        """Start every instance at once (ArduPilot then waits for its agent, see the module)."""
        for instance in self.instances:
            prepare(instance)
        started = await asyncio.gather(*map(self._spawn, self.instances), return_exceptions=True)
        self.children = [c for c in started if not isinstance(c, BaseException)]
        for error in started:
            if isinstance(error, BaseException):
                await self.stop()
                raise error

    async def _spawn(self, instance: SitlInstance) -> Child:
        proc = await asyncio.create_subprocess_exec(
            *instance.argv, cwd=instance.cwd, env=dict(instance.env),
            stdin=asyncio.subprocess.DEVNULL, stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.STDOUT, preexec_fn=die_with_parent,
        )  # fmt: skip
        child = Child(f"{instance.name} ({instance.autopilot} SITL)", proc, instance.log)
        task = asyncio.get_running_loop().create_task(self._follow(instance, child))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return child

    async def _follow(self, instance: SitlInstance, child: Child) -> None:
        """Copy the output to the log, note the ready marker, report an exit on its own."""

        assert child.proc.stdout is not None
        marker = READY_MARKER[instance.autopilot].encode()
        with instance.log.open("wb") as log:
            async for line in child.proc.stdout:
                log.write(line)
                log.flush()
                if marker in line:
                    self._ready[instance.name].set()
        code = await child.proc.wait()
        if not self._stopping and self.failure is None:
            self.failure = child.failed(code)
            self.failed.set()

    async def wait_ready(self, timeout: float = READY_TIMEOUT) -> None:
        """Until every instance listens (no client needed); ChildFailedError if one exits
        first, TimeoutError after `timeout` s."""

        async def all_ready() -> None:
            for event in self._ready.values():
                await event.wait()

        ready = asyncio.ensure_future(all_ready())
        failed = asyncio.ensure_future(self.failed.wait())
        try:
            await asyncio.wait((ready, failed), timeout=timeout, return_when="FIRST_COMPLETED")
        finally:
            ready.cancel()
            failed.cancel()
        if self.failure is not None:
            raise self.failure
        late = [name for name, event in self._ready.items() if not event.is_set()]
        if late:
            raise TimeoutError(f"{', '.join(late)}: not listening within {timeout:g} s")

    async def stop(self) -> None:
        """SIGINT to every instance, SIGKILL to those left after stop_timeout s; all reaped."""
        self._stopping = True
        for child in self.children:
            if child.proc.returncode is None:
                with contextlib.suppress(ProcessLookupError):
                    child.proc.send_signal(signal.SIGINT)

        async def reap(child: Child) -> None:
            try:
                await asyncio.wait_for(child.proc.wait(), self.stop_timeout)
            except TimeoutError:
                with contextlib.suppress(ProcessLookupError):
                    child.proc.kill()
                await child.proc.wait()

        await asyncio.gather(*map(reap, self.children))
        await asyncio.gather(*self._tasks, return_exceptions=True)
