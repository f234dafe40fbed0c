"""The ground station gathers a camera round into one step: the batch rule (`gcs.gathering`)
on its own, then the station over real Zenoh peers, where a round of N observations makes
one estimate and one command that fused all N, soon after the last of them once the station
knows who reports; a lone observation too; and observations never step it faster than
max_rate."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import math
from collections.abc import AsyncIterator, Callable

import numpy as np
import pytest

from estimator import TrackerConfig
from gcs.cli import main
from gcs.gathering import Gathering, expected_observers
from gcs.station import GroundStation, StationConfig
from tests.netutil import zenoh_endpoint
from vehicle_link.bus import keys
from vehicle_link.bus.schema import FormationCommand, Observation, TargetEstimate, bus_clock
from vehicle_link.bus.zenoh_io import Bus, BusConfig
from vehicle_link.mission.loader import load_scenario

pytestmark = pytest.mark.timeout(60)
SCENARIO = load_scenario("paper-2")
MISSION = SCENARIO.name
TARGET = np.array([5.0, 5.0])
WINDOW = 0.25  # s, the gather window of the bus tests
ROUND = 0.5  # s between two camera rounds
SPREAD = 0.01  # s between two observations of a round, as they reach the station
RATE = 1.0  # Hz, the command rate without observations: a period far longer than WINDOW


def test_a_first_round_waits_the_window_a_known_one_only_for_its_observers() -> None:
    gathering = Gathering(0.01)
    assert gathering.due() == math.inf  # no batch open
    for t0 in (0.0, 0.1):  # nobody has an interval yet: the whole window
        for i in (1, 2, 3):
            gathering.arrived(i, t0 + 0.001 * i)
        assert gathering.due() == pytest.approx(t0 + 0.011)
        gathering.close()
    gathering.arrived(1, 0.2)
    gathering.arrived(2, 0.2005)
    assert gathering.due() == pytest.approx(0.21)  # 3 is expected and not yet heard
    gathering.arrived(3, 0.202)
    assert gathering.due() == pytest.approx(0.2)  # complete: due at once
    gathering.close()
    assert gathering.due() == math.inf


def test_other_rates_and_silent_observers_are_not_waited_for() -> None:
    last = {1: 1.0, 2: 1.0, 3: 0.5}
    interval = {1: 0.1, 2: 0.2, 3: 0.1}  # 2: a 5 Hz camera; 3: silent for 0.6 s
    assert expected_observers(last, interval, 1.1, 0.01) == {1}
    assert expected_observers(last, interval, 1.2, 0.01) == {2}
    assert expected_observers({**last, 4: 1.0}, interval, 1.1, 0.01) == {1}  # 4: first report


def _observation(observer: int, seq: int, rng: np.random.Generator) -> Observation:
    p = TARGET + rng.normal(0.0, 0.3, 2)
    return Observation(
        observer=observer, t=bus_clock(), seq=seq, p=(float(p[0]), float(p[1])), h_acc=0.5
    )


@contextlib.asynccontextmanager
async def _station(config: StationConfig, listen: Callable[[Bus], None]) -> AsyncIterator[Bus]:
    """A ground station with `config` on the bus while the block runs; the block gets the
    fleet's session, subscribed by `listen` and matched to the station's observations."""
    endpoint = zenoh_endpoint()
    stop = asyncio.Event()
    async with (
        Bus(BusConfig(listen=(endpoint,))) as gcs_bus,
        Bus(BusConfig(connect=(endpoint,))) as fleet,
        asyncio.TaskGroup() as tasks,
    ):
        listen(fleet)
        tasks.create_task(GroundStation(config, gcs_bus).run(stop))
        try:
            assert await fleet.wait_matching(keys.vehicle(MISSION, 1, "observation"), 10.0)
            yield fleet
        finally:
            stop.set()


async def _rounds(n: int, rounds: int) -> list[tuple[float, list[TargetEstimate]]]:
    """`rounds` camera rounds of n observers, ROUND s apart (each one's observations SPREAD s
    apart); for each, the time from sending its first observation to the arrival of the
    estimate that fused its last, and every estimate that arrived meanwhile."""
    tracker = TrackerConfig(confirm_count=1)  # every estimate usable, so published
    config = StationConfig(scenario=SCENARIO, rate=RATE, gather=WINDOW, tracker=tracker)
    estimates: asyncio.Queue[TargetEstimate] = asyncio.Queue()
    rng = np.random.default_rng(n)
    out = []

    def listen(fleet: Bus) -> None:
        fleet.subscribe(
            keys.target_estimate(MISSION), TargetEstimate, lambda _k, e: estimates.put_nowait(e)
        )

    async with _station(config, listen) as fleet:
        start = asyncio.get_running_loop().time()
        for r in range(rounds):
            await asyncio.sleep(start + r * ROUND - asyncio.get_running_loop().time())
            sent = bus_clock()
            for i in range(1, n + 1):  # the camera round, spread over a few ms
                obs = _observation(i, r * n + i, rng)
                fleet.publish(keys.vehicle(MISSION, i, "observation"), obs)
                await asyncio.sleep(SPREAD)  # their arrival times, not a synchronisation
            last = (n, r * n + n)
            seen = []
            async with asyncio.timeout(5):
                while (estimate := await estimates.get()).fused_up_to != last:
                    seen.append(estimate)
            out.append((bus_clock() - sent, [*seen, estimate]))
    return out


@pytest.mark.parametrize("n", [1, 6], ids=["lone", "round-of-6"])
def test_a_camera_round_makes_one_step_that_fused_all_of_it(n: int) -> None:
    rounds = asyncio.run(_rounds(n, 5))
    for r, (latency, estimates) in enumerate(rounds):
        fused = {e.fused_up_to for e in estimates} - {(n, r * n)}  # the previous round's
        assert fused == {(n, r * n + n)}, f"round {r}: steps in the middle of it: {fused}"
        assert latency < 1.0 / RATE  # event-driven: the command period is not waited for
        if r < 2:  # who reports is not known yet (an interval takes two rounds)
            assert latency >= 0.9 * WINDOW
        else:  # every observer expected has reported: the step does not wait the window
            assert latency < WINDOW, f"round {r}: {latency:.3f} s"


async def _capped(max_rate: float, seconds: float) -> list[FormationCommand]:
    """A lone observer reporting at 20 Hz for `seconds`: the commands."""
    config = StationConfig(scenario=SCENARIO, rate=RATE, gather=0.01, max_rate=max_rate)
    commands: list[FormationCommand] = []
    rng = np.random.default_rng(1)

    def listen(fleet: Bus) -> None:
        fleet.subscribe(
            keys.formation_command(MISSION), FormationCommand, lambda _k, c: commands.append(c)
        )

    async with _station(config, listen) as fleet:
        for seq in range(1, int(seconds * 20) + 1):
            fleet.publish(keys.vehicle(MISSION, 1, "observation"), _observation(1, seq, rng))
            await asyncio.sleep(0.05)  # the camera's rate
    return commands


def test_observations_step_the_station_no_faster_than_max_rate() -> None:
    commands = asyncio.run(_capped(max_rate=4.0, seconds=2.0))
    gaps = np.diff([c.t for c in commands[1:]])  # after the start-up step, of the rate's
    assert len(commands) >= 5  # the observations step it, faster than RATE
    assert gaps.min() >= 1.0 / 4.0 - 0.01


def test_gathering_settings_are_validated() -> None:
    config = StationConfig(scenario=SCENARIO)
    with pytest.raises(ValueError, match=r"^gather: must be .* 1/rate = 0.1 s, got 0.2"):
        dataclasses.replace(config, gather=0.2)
    with pytest.raises(ValueError, match=r"^gather: must be"):
        dataclasses.replace(config, gather=-0.001)
    with pytest.raises(ValueError, match=r"^max_rate: must be a finite number >= rate"):
        dataclasses.replace(config, max_rate=5.0)
    assert config.gather == 0.0 and config.min_gap() == 0.0  # off by default: no cap either
    gathering = dataclasses.replace(config, gather=0.005)
    assert gathering.min_gap() == 1.0 / SCENARIO.formation.setpoint_rate


@pytest.mark.parametrize("where", ["option", "environment"])
def test_a_bad_gather_window_is_one_line(
    where: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["gcs", "--mission", MISSION, "--headless"]
    if where == "option":
        argv += ["--gather", "0.5"]
    else:
        monkeypatch.setenv("SWARM_GCS_GATHER", "0.5")
    assert main(argv) == 2
    assert capsys.readouterr().err == (
        "swarm: error: --gather: must be a number of seconds >= 0 and shorter than the "
        "command period 1/rate = 0.1 s, got 0.5\n"
    )
