"""The fault table (issue 6): one fault each, injected into the real system running as
separate processes on loopback (`swarm emulate`, `swarm gcs --headless --record`, `swarm
agent`), with the swarm (from a watcher on the bus), the processes (exit codes, nothing left
running) and the logs (flight folders, truth logs) checked afterwards. Each test prints the
times it measured as one "fault NAME: ..." line, for the fault table."""

from __future__ import annotations

import math
import signal
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from estimator import TrackerConfig
from sim_vehicle.flavours import ARDUPILOT
from tests.e2e.faults_support import (
    FORM_TIMEOUT,
    HOLD,
    RATIO_BROKEN,
    Run,
    Sample,
    check_flight,
    derived_scenario,
    five_vehicles,
    flood,
    log_time,
    report,
    still_from,
    swarm_run,
    targets_start,
)
from vehicle_link.bus.schema import bus_clock
from vehicle_link.failsafe import FailsafeParams

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]
FAILSAFE = FailsafeParams()
GUID_TIMEOUT = ARDUPILOT.params["GUID_TIMEOUT"].value
TRACKER = TrackerConfig()


def _paper_1(folder: Path) -> tuple[Path, tuple[int, ...]]:
    path, scenario = derived_scenario(folder, "paper-1", lambda _d: None)
    return path, tuple(range(1, scenario.n_vehicles + 1))


def _formed_first(run: Run, ids: tuple[int, ...]) -> float:
    return run.formed(ids, 0.0, FORM_TIMEOUT, f"vehicles {ids} formed")


def _arc(samples: list[Sample]) -> float:
    """Angle (rad) the commanded centre swept around the estimate over the samples."""
    bearings = [
        math.atan2(s.command.centre[1] - s.target[1], s.command.centre[0] - s.target[0])
        for s in samples
        if s.target is not None
    ]
    unwrapped = np.unwrap(bearings)
    return float(abs(unwrapped[-1] - unwrapped[0]))


def test_ground_station_killed_and_restarted(tmp_path: Path) -> None:
    """SIGKILL the ground station: every agent holds within T_cmd + 0.5 s; a new ground
    station on the same endpoint before T_lost: the formation resumes around the target."""
    path, ids = _paper_1(tmp_path)
    with swarm_run(tmp_path, path) as run:
        gcs = run.gcs()
        run.emulator()
        run.agents()
        _formed_first(run, ids)
        t_kill = run.kill(gcs)
        holds = run.each(ids, "holding", t_kill, 10)
        t_last = max(s.rx for s in run.watcher.since(0.0) if s.rx <= t_kill)
        t_restart = bus_clock()
        run.gcs()
        flying = run.each(ids, "flying", t_restart, 30)
        t_orbit = run.orbiting(ids, t_restart, 60)
        assert not run.watcher.events_since(t_kill, "landing"), "an agent landed"
    hold = max(e.t for e in holds) - t_kill
    report(
        "ground station killed",
        hold_latency_max=hold,
        hold_latency_min=min(e.t for e in holds) - t_kill,
        hold_after_last_command=max(e.t for e in holds) - t_last,
        restarted_after=t_restart - t_kill,
        flying_after_restart=max(e.t for e in flying) - t_restart,
        orbit_after_restart=t_orbit - t_restart,
    )
    assert hold <= FAILSAFE.t_cmd + 0.5
    assert t_restart - t_kill < FAILSAFE.t_lost
    first = check_flight(run.flights[0], run.scenario)
    assert max(c.t for c in first.commands) <= t_kill
    check_flight(run.flights[1], run.scenario)


def test_one_agent_killed_in_five(tmp_path: Path) -> None:
    """SIGKILL one agent of five: the ground station raises its alarm for the silent
    vehicle, which brakes on the autopilot's setpoint timeout; the other four re-form the
    tetrahedron within 15 s and keep orbiting."""
    path, _ = five_vehicles(tmp_path)
    five, four = (1, 2, 3, 4, 5), (1, 2, 3, 4)
    with swarm_run(tmp_path, path) as run:
        gcs = run.gcs()
        run.emulator()
        run.agents(4)
        fifth = run.agent(5)
        _formed_first(run, five)
        t_kill = run.kill(fifth)
        alarm = gcs.wait_for_match(r"alarm: vehicle 5 silent for", 30, stream="stderr")
        t_formed = run.formed(four, t_kill, 40, "the four re-formed")
        t_orbit = run.orbiting(four, t_formed, 30)
        arc = _arc([s for s in run.watcher.since(t_orbit) if s.t <= t_orbit + HOLD])
        truth = run.truths[0]
        t_still = run.wait(lambda: still_from(truth, 4, t_kill, 2.0), 30, "vehicle 5 holds")
    report(
        "one agent killed",
        reformed_after=t_formed - t_kill,
        vehicle_still_after=t_still - t_kill,
        orbit_arc_rad=arc,
    )
    assert t_formed - t_kill <= 15.0
    assert t_still - t_kill <= GUID_TIMEOUT + 3.0
    # the ground station's alarm: after link_timeout, within its next check (0.5 s)
    silent = log_time(alarm) - t_kill
    assert (
        run.scenario.alarms.link_timeout <= silent + 0.1 <= run.scenario.alarms.link_timeout + 2.0
    )
    assert arc > 1.0, "the centre does not orbit"
    check_flight(run.flights[0], run.scenario)


def test_vehicle_added_mid_run(tmp_path: Path) -> None:
    """Four agents fly; the fifth vehicle's agent starts: the formation grows to five and
    re-settles as the double tetrahedron."""
    path, _ = five_vehicles(tmp_path)
    five, four = (1, 2, 3, 4, 5), (1, 2, 3, 4)
    with swarm_run(tmp_path, path) as run:
        run.gcs()
        run.emulator()
        run.agents(4)
        _formed_first(run, four)
        t_add = bus_clock()
        run.agent(5)
        joined = run.wait(
            lambda: next((s.t for s in run.watcher.since(t_add) if s.members == five), 0.0),
            60,
            "vehicle 5 a member",
        )
        t_formed = run.formed(five, joined, 60, "the five formed")
        t_orbit = run.orbiting(five, t_formed, 30)
    report(
        "vehicle added",
        member_after=joined - t_add,
        resettled_after=t_formed - t_add,
        orbit_after=t_orbit - t_add,
    )
    check_flight(run.flights[0], run.scenario)


def test_emulator_killed_and_restarted(tmp_path: Path) -> None:
    """SIGKILL the emulator: every agent reports link-lost within 3.5 s, and the ground
    station raises an alarm for each; the emulator again on the same ports: the agents
    reconnect, fly again and re-form."""
    path, ids = _paper_1(tmp_path)
    with swarm_run(tmp_path, path) as run:
        gcs = run.gcs()
        emulator = run.emulator()
        run.agents()
        _formed_first(run, ids)
        t_kill = run.kill(emulator)
        lost = run.each(ids, "link-lost", t_kill, 15)
        for vid in ids:  # each agent's word raises the ground station's alarm
            gcs.wait_for_match(f"alarm: vehicle {vid}'s agent lost its autopilot", 5, "stderr")
        t_restart = bus_clock()
        run.emulator()
        flying = run.each(ids, "flying", t_restart, 60)
        t_orbit = run.orbiting(ids, t_restart, 90)
    latency = max(e.t for e in lost) - t_kill
    report(
        "emulator killed",
        link_lost_latency_max=latency,
        link_lost_latency_min=min(e.t for e in lost) - t_kill,
        flying_after_restart=max(e.t for e in flying) - t_restart,
        orbit_after_restart=t_orbit - t_restart,
    )
    assert latency <= 3.5
    check_flight(run.flights[0], run.scenario)


def _lost_target(data: dict[str, Any]) -> None:
    """The target comes from far away at 8 m/s (the formation forms meanwhile), passes under
    the waiting formation, outruns it (the centre may fly 2 m/s), goes far out and back to a
    point on the formation's way, and stops there."""
    target = {"position": [-90.0, 0.0], "waypoints": [[70.0, 0.0], [30.0, 0.0]], "speed": 8.0}
    data["targets"] = [target]
    data["guidance"]["max_speed"] = 2.0


def test_target_leaves_every_view(tmp_path: Path) -> None:
    """The target outruns the formation: the track coasts, is lost, the formation holds over
    the last estimate (no target feed-forward) with every member; the target comes back
    into view: re-acquired, and the centre orbits it again."""
    path, scenario = derived_scenario(tmp_path, "faults-lost-target", _lost_target)
    ids = tuple(range(1, scenario.n_vehicles + 1))
    with swarm_run(tmp_path, path) as run:
        gcs = run.gcs()
        emulator = run.emulator("--targets-wait-signal")
        run.agents()
        _formed_first(run, ids)
        emulator.popen.send_signal(signal.SIGUSR1)  # the target starts with the formation
        truth = run.truths[0]
        t_start = run.wait(lambda: targets_start(truth), FORM_TIMEOUT, "the target started")
        estimates = run.watcher.estimates_since
        t_coast = run.wait(
            lambda: next((rx for rx, e in estimates(t_start) if e.status == "coasting"), 0.0),
            30,
            "coasting",
        )
        line = gcs.wait_for_match(r"guidance: holding", 30, stream="stderr")
        t_lost = log_time(line)
        t_back = run.wait(
            lambda: next((rx for rx, e in estimates(t_lost) if e.status == "confirmed"), 0.0),
            60,
            "re-acquired",
        )
        t_orbit = run.orbiting(ids, t_back, 60)
        # the commands computed while lost, told by their own stamps (never by when the
        # watcher heard them: a loaded machine delivers late, and not in order across keys):
        # from the switch to holding (its log line's time is cut to the millisecond, the
        # command is stamped just before it) to the step that re-acquired, whose estimate and
        # command share one stamp
        t_found = next(e.t for rx, e in estimates(t_lost) if e.status == "confirmed")
        lost = [s for s in run.watcher.since(t_lost - 1.0) if t_lost - 0.005 <= s.t < t_found]
        published = [e.status for rx, e in estimates(t_lost) if rx < t_back]
        t_seen = next(rx for rx, e in estimates(t_start) if e.status == "confirmed")
        final = estimates(t_orbit)[-1][1].x[:2]
    speed = max(float(np.hypot(*s.command.v_c[:2])) for s in lost)
    field = scenario.guidance.k_a * scenario.guidance.v0
    report(
        "target lost",
        coasting_after_confirmed=t_coast - t_seen,
        lost_after_coasting=t_lost - t_coast,
        lost_for=t_back - t_lost,
        orbit_after_reacquired=t_orbit - t_back,
        centre_speed_max_while_lost=speed,
        ratio_max_while_lost=max(s.ratio or math.inf for s in lost),
    )
    print(f"estimate statuses published while lost: {sorted(set(published)) or 'none'}")
    assert all(s.members == ids for s in lost), "a member left while the target was lost"
    assert max(s.ratio or math.inf for s in lost) <= RATIO_BROKEN, "the formation broke up"
    assert speed <= field * 1.05, "the centre followed the target while it was lost"
    assert set(published) <= {"lost"}
    assert np.hypot(*np.subtract(final, scenario.targets[0].waypoints[-1])) < 1.0
    assert t_lost - t_coast >= TRACKER.lost_after - TRACKER.coast_after - 0.5
    check_flight(run.flights[0], run.scenario)


def test_flood_of_malformed_input(tmp_path: Path) -> None:
    """Garbage on every bus key the agents and the ground station read, and corrupted
    MAVLink on every vehicle's port from a second client: nothing crashes, the formation
    keeps flying, the ground station's log counts the dropped payloads."""
    path, ids = _paper_1(tmp_path)
    with swarm_run(tmp_path, path) as run:
        run.gcs()
        run.emulator()
        run.agents()
        _formed_first(run, ids)
        t_flood = bus_clock()
        sent = flood(run, ids, seconds=8.0)
        during = run.watcher.since(t_flood)
        t_formed = run.formed(ids, t_flood, 30, "formed after the flood")
    ratio = max(s.ratio or math.inf for s in during)
    drops = check_flight(run.flights[0], run.scenario).drops
    dropped = sum(n for reason, n in drops.items() if reason != "log: cut line")
    report(
        "malformed flood",
        bus_payloads=sent.bus,
        bus_dropped_logged=dropped,
        mavlink_bytes=sent.mavlink_bytes,
        ratio_max_during=ratio,
        formed_after_flood_start=t_formed - t_flood,
    )
    print(f"dropped by reason: {dict(drops)}")
    print(f"SYS_STATUS.errors_comm heard on the flooding links: {sent.errors_comm}")
    assert all(s.members == ids for s in during), "a member left during the flood"
    assert dropped >= 0.5 * sent.bus
    assert sent.errors_comm, "the emulator reports its bad input in SYS_STATUS.errors_comm"
