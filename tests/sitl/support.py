"""Test support for real SITL autopilots: the builds from the environment (ARDUPILOT_SITL,
PX4_SITL_DIR; `pytest.fail` on CI without them, else `pytest.skip`), a network namespace of
the test's own, `swarm sitl` run inside it until the test is done, and the vehicles it
prints.

    with sitl_host() as host, swarm_sitl(host, "paper-1", "px4", tmp_path, count=2) as fleet:
        fleet.vehicles[0].agent_url ...
        run_in(host, [sys.executable, "-m", "tests.sitl.probe", ...])
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn, TypeVar

import pytest

from sim_vehicle.sitl import SitlBinaries, find_binaries, free_offset
from tests.netns import Host, Network, unavailable
from tests.procs import Child, processes, swarm
from vehicle_link.layouts import SITL_AUTOPILOT

T = TypeVar("T")

#: Seconds `swarm sitl` gets to start its instances and print the vehicles.
START_TIMEOUT = 60.0
#: Seconds `swarm up` may take beyond its flight: boot, arming (ArduCopter's EKF takes GPS
#: some 20-40 s after boot), take-off, staging, the stop.
UP_OVERHEAD = 240.0


#: The `xdist_group` (tests/conftest.py) of every test that starts PX4 SITL or reads the
#: session's SITL flights (tests/sitl/conftest.py): one worker runs them, one after another.
#: PX4 locks its instance numbers machine-wide, so two workers could both find the same
#: ones free and start them; the flights are flown once, by the worker that holds them.
SITL_GROUP = "sitl"
ON_SITL_WORKER = pytest.mark.xdist_group(SITL_GROUP)


def px4_on_sitl_worker(names: Iterable[str]) -> list[Any]:
    """Test parameters naming autopilots (or vehicles), those of PX4 on the SITL worker."""
    return [pytest.param(name, marks=ON_SITL_WORKER) if "px4" in name else name for name in names]


#: `parametrize("autopilot", AUTOPILOTS)`: both autopilots, PX4 on the SITL worker.
AUTOPILOTS = px4_on_sitl_worker(["ardupilot", "px4"])


def missing(reason: str) -> NoReturn:
    """Something a SITL test needs is not here: fails on CI, else skips the test."""
    if os.environ.get("CI") == "true":
        pytest.fail(f"{reason} (required on CI)")
    pytest.skip(reason)


def sitl_binaries(autopilot: str) -> SitlBinaries:
    """The autopilot's SITL build named by the environment; fails on CI without it, else
    skips the test."""
    try:
        return find_binaries(autopilot)
    except ValueError as exc:
        missing(str(exc))


@contextlib.contextmanager
def sitl_host(name: str = "sitl") -> Iterator[Host]:
    """A network namespace with only its loopback up, removed (its processes killed) on exit;
    two at once need two names."""
    reason = unavailable()
    if reason:
        missing(reason)
    with Network() as net:
        yield net.host(name)


@contextlib.contextmanager
def alongside(work: Callable[[], T]) -> Iterator[Future[T]]:
    """`work` run on a thread while the block runs (its SITL flight and an emulated one at
    once, each in a namespace of its own); waited for when the block ends."""
    with ThreadPoolExecutor(max_workers=1) as pool:
        yield pool.submit(work)


@dataclass(frozen=True)
class Vehicle:
    """One line of `swarm sitl`'s table: home is lat, lon (deg), alt (m AMSL)."""

    vehicle_id: int
    autopilot: str
    sysid: int
    agent_url: str
    camera_url: str
    home: tuple[float, float, float]


@dataclass(frozen=True)
class Fleet:
    child: Child
    vehicles: list[Vehicle]


def _vehicle(line: str) -> Vehicle:
    vid, autopilot, sysid, agent, camera, home = line.split()
    lat, lon, alt = (float(v) for v in home.split(","))
    return Vehicle(int(vid), autopilot, int(sysid), agent, camera, (lat, lon, alt))


def free_px4_offset(count: int) -> int:
    """The first PX4 instance number from which `count` instances are not running on this
    machine (other tests and users share PX4's instance locks); `missing` if there is none."""
    try:
        return free_offset("px4", count)
    except ValueError as exc:
        missing(str(exc))


def run_in(host: Host, argv: list[str]) -> contextlib.AbstractContextManager[list[Child]]:
    """argv run inside host until the block ends (then Ctrl-C, killed if it hangs)."""
    return processes(host.exec(argv))


@contextlib.contextmanager
def swarm_sitl(
    host: Host, mission: str, autopilot: str, workdir: Path, *options: str
) -> Iterator[Fleet]:
    """`swarm sitl` inside host with options (e.g. "--count", "2"), once its instances
    listen; stopped (Ctrl-C) on exit, its exit status checked."""
    argv = swarm(
        "sitl", "--mission", mission, "--autopilot", autopilot, "--workdir", str(workdir),
        *options,
    )  # fmt: skip
    with run_in(host, argv) as (child,):
        child.wait_for_match(r"^\s*vehicle\s+autopilot", START_TIMEOUT)
        child.wait_for_match(r"^running", START_TIMEOUT)
        header = child.stdout.index(next(s for s in child.stdout if "autopilot" in s))
        end = child.stdout.index(next(s for s in child.stdout if s.startswith("running")))
        yield Fleet(child, [_vehicle(line) for line in child.stdout[header + 1 : end]])
        assert child.alive(), child.tail()
        child.stop()
        child.reap()
        assert child.returncode == 0, child.tail()
        assert "stopped" in child.stdout, child.stdout


def fly_up(
    mission: str | Path,
    vehicles: str,
    out: Path,
    duration: float,
    flavour: str | None = None,
    *extra: str,
) -> tuple[Path, dict[str, Any]]:
    """`swarm up MISSION --vehicles VEHICLES` (the emulator: `--flavour`; `extra` options
    after) in a network namespace of its own (the SITL ports are fixed); its flight folder
    and metrics."""
    if vehicles in SITL_AUTOPILOT:
        sitl_binaries(SITL_AUTOPILOT[vehicles])
    argv = swarm(
        "up", str(mission), "--vehicles", vehicles, "--out", str(out),
        "--duration", str(duration), *(("--flavour", flavour) if flavour else ()),
        "--allow-degraded", *extra,
    )  # fmt: skip
    with sitl_host() as host:
        done = subprocess.run(
            host.exec(argv), capture_output=True, text=True, check=False,
            timeout=duration + UP_OVERHEAD,
        )  # fmt: skip
    assert done.returncode == 0, f"{done.stdout[-2000:]}\n{done.stderr[-4000:]}"
    (folder,) = out.iterdir()
    return folder, json.loads((folder / "metrics.json").read_text())
