"""The ground station's alarms from its snapshots (`gcs.alarms`): each condition raises its
alarm with its numbers, clears when it goes, and every change is logged once; the live view
shows the active ones, at 80 columns too."""

from __future__ import annotations

import io
import logging

import pytest
from rich.console import Console

from gcs.alarms import AlarmLog, alarms_in
from gcs.live_view import render
from gcs.operator_actions import KeyPrompt
from gcs.station import StationSnapshot
from tests.gcs.test_live_view import T, _snapshot, _state
from vehicle_link.bus.schema import StatusEvent
from vehicle_link.mission.schema import AlarmConfig

CONFIG = AlarmConfig(battery=0.25, link_timeout=2.0, rate_floor=0.8)


def _keys(**kw: object) -> list[str]:
    return [a.key for a in alarms_in(_snapshot(**kw), CONFIG)]


def test_a_calm_snapshot_has_no_alarm() -> None:
    assert _keys() == []  # vehicle 3 landed 7.5 s ago: silent, but on the ground


def test_each_condition_raises_its_alarm() -> None:
    states = (
        _state(1, (12.5, 0.0, 10.0), 0.2, battery=0.18),
        _state(2, (10.0, 2.0, 10.0), 3.5, status="staging"),
        _state(4, (10.0, 4.0, 10.0), 0.1, status="link-lost"),
        _state(5, (10.0, 6.0, 10.0), 0.1, status="holding", mode="OFFBOARD"),
        _state(6, (10.0, 8.0, 10.0), 0.1, status="override", mode="AUTO.RTL"),
        _state(7, (10.0, 9.0, 0.0), 0.1, status="landed", armed=False),
    )
    disarmed = StatusEvent(
        id=7, t=T - 1, seq=3, status="landed", detail="LAND, disarmed by the autopilot in flight"
    )
    snap = _snapshot(states=states, events=(disarmed,), command_rate=7.0)
    alarms = {a.key: a.text for a in alarms_in(snap, CONFIG)}
    assert alarms == {
        "battery/1": "vehicle 1 battery 18%, under 25%",
        "link/2": "vehicle 2 silent for 3.5 s (staging)",
        "autopilot/4": "vehicle 4's agent lost its autopilot link",
        "held/5": "vehicle 5 held in place (OFFBOARD)",
        "failsafe/6": "vehicle 6 flown by its autopilot or a pilot in AUTO.RTL",
        "failsafe/7": "vehicle 7 disarmed by its autopilot",
        "rate": "commands at 7.0 Hz, under 80% of 10 Hz",
    }
    assert list(alarms) == sorted(alarms)


def test_the_rate_is_judged_once_its_window_is_full() -> None:
    assert _keys(command_rate=2.0, commands_sent=3) == []
    assert _keys(command_rate=2.0, commands_sent=30) == ["rate"]


def _at(k: int, **kw: object) -> StationSnapshot:
    """The snapshot k half-seconds after T, vehicle 1's state 0.1 s old."""
    state = _state(1, (12.5, 0.0, 10.0), 0.1 - 0.5 * k, **kw)
    return _snapshot(t=T + 0.5 * k, states=(state,))


def test_the_log_raises_and_clears_each_alarm_once(caplog: pytest.LogCaptureFixture) -> None:
    """Over snapshots every 0.5 s: the battery alarm while the charge is low; the agent's
    missed deadlines judged over BEHIND_WINDOW s at 50 Hz (a few late steps are not yet an
    alarm, over MISSED_LIMIT of them are, until the window has passed them)."""
    log = AlarmLog(CONFIG, 50.0)
    missed = [0] * 6 + [3] * 6 + [40] * 16  # 3 late steps in 5 s: 1.2 %; then 37 more: 16 %
    keys = []
    with caplog.at_level(logging.INFO, logger="gcs.alarms"):
        for k, count in enumerate(missed):
            battery = 0.1 if 4 <= k < 8 else 0.8
            keys.append([a.key for a in log.update(_at(k, battery=battery, missed=count))])
    assert keys[:4] == [[]] * 4 and keys[4:8] == [["battery/1"]] * 4
    assert keys[8:12] == [[]] * 4  # the 3 missed steps are under MISSED_LIMIT
    assert keys[12:22] == [["behind/1"]] * 10 and keys[22:] == [[]] * 6
    lines = [r.getMessage() for r in caplog.records]
    assert lines == [
        "alarm: vehicle 1 battery 10%, under 25%",
        "alarm cleared: vehicle 1 battery 10%, under 25%",
        "alarm: vehicle 1's agent missed 16% of its control deadlines over 5 s "
        "(its process did not run in time)",
        "alarm cleared: vehicle 1's agent missed 15% of its control deadlines over 5 s "
        "(its process did not run in time)",
    ]
    assert log.raised == 2


def test_a_newer_status_event_is_the_vehicle_s_status() -> None:
    """An agent that lost its autopilot says so in a status event, after its last state."""
    lost = StatusEvent(id=1, t=T - 0.1, seq=9, status="link-lost", detail="no heartbeat")
    old = StatusEvent(id=1, t=T - 5, seq=2, status="link-lost", detail="no heartbeat")
    states = (_state(1, (12.5, 0.0, 10.0), 1.0),)
    assert _keys(states=states, events=(lost,)) == ["autopilot/1"]
    assert _keys(states=states, events=(old,)) == []  # the state is newer


@pytest.mark.parametrize("width", [80, 160])
def test_the_view_shows_the_active_alarms(width: int) -> None:
    states = (_state(1, (12.5, 0.0, 10.0), 0.2, battery=0.1),)
    snap = _snapshot(states=states)
    snap = _snapshot(states=states, alarms=alarms_in(snap, CONFIG))
    console = Console(file=io.StringIO(), width=width, record=True, color_system=None)
    console.print(render(snap, KeyPrompt(), height=24))
    lines = console.export_text().splitlines()
    assert lines[1].startswith("ALARM (1): vehicle 1 battery 10%"), lines[:3]
    assert len(lines) <= 24 and lines[-2].startswith("keys: t arm-takeoff")
