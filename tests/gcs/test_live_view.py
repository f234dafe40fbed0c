"""The live view as a pure function of a station snapshot (rendered without a terminal),
also fitted to a short and narrow one, and the action and quit keys, question, answer
matching and outcomes behind it."""

from __future__ import annotations

import io
import math
import re
from dataclasses import replace

import numpy as np
from rich.console import Console

from estimator import Estimate, TrackStatus
from gcs.live_view import orbit_error, render
from gcs.operator_actions import (
    ACTION_KEYS,
    QUIT,
    ActionLog,
    KeyPrompt,
    Outcome,
    airborne,
    answers,
    on_key,
    outcome,
    question,
)
from gcs.station import StationSnapshot
from gcs.view_fit import fit_columns, fleet_cells
from tests.gcs.screen_check import shows
from vehicle_link.bus.schema import ACTIONS, ActionRequest, StatusEvent, VehicleState

T = 1_800_000_000.0  # bus clock, s


def _state(vid: int, p: tuple[float, float, float], age: float, **kw: object) -> VehicleState:
    fields: dict[str, object] = {
        "autopilot": "ardupilot",
        "mode": "GUIDED",
        "armed": True,
        "status": "flying",
        "battery": 0.8,
    }
    fields.update(kw)
    return VehicleState(id=vid, t=T - age, seq=1, p=p, v=(0.0, 0.0, 0.0), **fields)  # type: ignore[arg-type]


def _snapshot(**kw: object) -> StationSnapshot:
    cov = np.diag([4.0, 1.0, 0.25, 0.25])  # 1-σ ellipse 2 m x 1 m
    estimate = Estimate(T, np.array([10.0, 0.0, 1.0, -1.0]), cov, TrackStatus.CONFIRMED, T - 0.3)
    fields: dict[str, object] = {
        "t": T,
        "mission": "paper-1",
        "states": (
            _state(1, (12.5, 0.0, 10.0), 0.2),  # 2.5 m from the centre: form. err 0.50 m
            _state(3, (0.0, 0.0, 0.0), 7.5, status="landed", armed=False, battery=None),
        ),
        "present": frozenset({1, 2}),
        "members": (1,),
        "leader": None,
        "centre": (10.0, 0.0, 10.0),  # 0 m from the target: orbit error = r_d
        "r_a": 2.0,
        "r_d": 1.5,
        "estimate": estimate,
        "guidance": "tracking",
        "search_radius": None,
        "commands_sent": 1234,
        "command_rate": 10.04,
        "rate": 10.0,
        "drops": ((("swarm/paper-1/vehicle/9/state", "not msgpack"), 3),),
        "events": tuple(
            StatusEvent(id=1, t=T - 10 + i, seq=i + 1, status="flying", detail=f"event {i}")
            for i in range(10)
        ),
    }
    fields.update(kw)
    return StationSnapshot(**fields)  # type: ignore[arg-type]


def _text(snap: StationSnapshot, prompt: KeyPrompt | None = None) -> str:
    console = Console(file=io.StringIO(), width=160, record=True, color_system=None)
    console.print(render(snap, prompt or KeyPrompt()))
    return console.export_text()


def _row(text: str, vid: int) -> str:
    return next(line for line in text.splitlines() if line.split("│")[1:2] == [f" {vid:<4} "])


def test_view_shows_vehicles_target_formation_and_events() -> None:
    text = _text(_snapshot())
    row = _row(text, 1)
    for cell in ("member", "ardupilot", "GUIDED", "yes", "0.2 s", "12.5", "0.50 m", "80 %"):
        assert cell in row, (cell, row)
    assert "no state" in _row(text, 2)  # present, no state yet
    row3 = _row(text, 3)
    assert "gone" in row3 and "7.5 s" in row3 and "landed" in row3  # left, stale link
    assert "confirmed" in text and "2.00 x 1.00 m" in text  # track and its 1-σ ellipse
    assert "10.0    0.0 m" in text and "1.0   -1.0 m/s" in text
    assert re.search(r"orbit error +1\.50 m", text)
    assert "N = 1 (1)" in text and "10.0 Hz, 1234 sent" in text
    assert re.search(r"bus drops +3 ", text) and "not msgpack" in text
    assert "event 9" in text and "event 2" in text and "event 1 " not in text  # the last 8
    assert "t arm-takeoff" in text and "l land" in text


def test_view_says_when_the_system_falls_behind() -> None:
    """A command rate under 90 % of the configured one, and agents' late control steps."""
    assert "behind" not in _text(_snapshot()) and "late" not in _text(_snapshot())
    late = (
        _state(1, (12.5, 0.0, 10.0), 0.2, missed=40),
        _state(2, (0.0, 2.0, 10.0), 0.1, missed=2),
    )
    text = _text(_snapshot(command_rate=4.4, states=late))
    assert "4.4 Hz, 1234 sent · behind: under 90% of 10 Hz · 42 agent steps" in text


def test_view_without_estimate_and_while_searching() -> None:
    assert orbit_error(_snapshot()) == 1.5
    lost = Estimate(T, np.full(4, math.nan), np.full((4, 4), math.nan), TrackStatus.NONE)
    snap = _snapshot(estimate=lost, guidance="searching", search_radius=7.25, members=())
    text = _text(snap)
    assert orbit_error(snap) is None
    assert "none" in text and "searching (radius 7.2 m)" in text and "N = 0 (none)" in text
    assert "waiting" in _text(_snapshot(estimate=None, guidance="waiting"))


def test_action_keys_ask_then_send_on_y_only() -> None:
    prompt, action = on_key(KeyPrompt(), "l")
    assert (prompt.pending, action) == ("land", None)
    assert "land all 3 vehicles of mission paper-1? [y/N]" in _text(_snapshot(), prompt)
    assert on_key(prompt, "y") == (KeyPrompt(message="sent land"), "land")
    assert on_key(prompt, "n") == (KeyPrompt(message="land cancelled"), None)
    assert on_key(prompt, "t")[1] is None  # another key cancels, never sends
    assert on_key(KeyPrompt(), "x") == (KeyPrompt(), None)
    assert on_key(KeyPrompt(), "y") == (KeyPrompt(), None)  # y alone sends nothing
    assert sorted(ACTION_KEYS.values()) == sorted(ACTIONS)  # a key for every action
    assert [on_key(KeyPrompt(), k)[0].pending for k in "tshr"] == [
        "arm-takeoff",
        "start",
        "hold",
        "rtl",
    ]


def test_question_and_answers() -> None:
    assert question("rtl", (), 1, "m") == "rtl all 1 vehicle of mission m? [y/N]"
    assert question("hold", (3, 2), 4, "m") == "hold vehicles 2, 3 of mission m? [y/N]"
    request = ActionRequest(t=T, seq=1, action="land", vehicles=(2, 3))
    start = ActionRequest(t=T, seq=2, action="start")

    def event(vid: int, detail: str) -> StatusEvent:
        return StatusEvent(id=vid, t=T, seq=1, status="landing", detail=detail)

    assert answers(request, event(2, "land: MAV_RESULT 0"))
    assert answers(request, event(3, "land"))
    assert not answers(request, event(4, "land: MAV_RESULT 0"))  # not addressed
    assert not answers(request, event(2, "landed"))  # another word
    assert not answers(request, event(2, "failsafe: land"))
    assert answers(start, event(9, "start: formation"))
    assert not answers(start, event(9, "starting"))


def test_columns_and_the_fleet_fit_the_terminal() -> None:
    widths = [2, 6, 9, 20, 6]  # each takes 3 more; the table 1 more
    assert fit_columns(widths, 200, [3, 2, 1]) == [0, 1, 2, 3, 4]
    assert fit_columns(widths, 40, [3, 2, 1]) == [0, 1, 2, 4]  # 20 + 3 wide dropped first
    assert fit_columns(widths, 10, [3, 2, 1]) == [0, 4]  # never the others
    cells = [f"{i} flying" for i in range(1, 8)]  # at most 8 wide: columns of 10
    assert fleet_cells(cells, 30, 5) == ["1 flying  2 flying  3 flying", "4 flying  5 flying  "
                                         "6 flying", "7 flying"]  # fmt: skip
    assert fleet_cells(cells, 30, 2) == [
        "1 flying  2 flying  3 flying",
        "4 flying  5 flying  +2 more",
    ]


def _screen(snap: StationSnapshot, prompt: KeyPrompt, width: int = 80, height: int = 24) -> str:
    console = Console(file=io.StringIO(), width=width, record=True, color_system=None)
    console.print(render(snap, prompt, height=height))
    return console.export_text()


def test_a_short_narrow_terminal_keeps_ids_status_events_and_the_key_line() -> None:
    many = tuple(
        _state(vid, (10.0 + vid, 0.0, 10.0), 0.2, status=("flying", "landed")[vid % 2])
        for vid in range(1, 31)
    )
    for states in (_snapshot().states, many):
        snap = _snapshot(states=states, present=frozenset(s.id for s in states))
        text = _screen(snap, KeyPrompt())
        lines = text.splitlines()
        assert len(lines) <= 24 and max(len(line) for line in lines) <= 80
        assert shows(text, {state.id: state.status for state in states}), text
        assert "event 9" in text and lines[-2].startswith("keys: t arm-takeoff")
        assert lines[-1] == "for all vehicles · select: an id, Enter · a all"
        assert "confirmed" in text and "orbit error" in text
    assert "target confirmed · orbit error 1.50 m" in text  # the panels, in a line
    assert "vehicles (id status)" in text and "29 landed" in text and "30 flying" in text
    quit_prompt = _screen(snap, KeyPrompt(pending=QUIT)).splitlines()[-1]
    assert quit_prompt == "quit? 30 vehicles are airborne and get no more commands [y/N]"


def _typed(keys: str, prompt: KeyPrompt | None = None) -> KeyPrompt:
    prompt = prompt or KeyPrompt()
    for key in keys:
        prompt, action = on_key(prompt, key)
        assert action is None
    return prompt


def test_ids_typed_then_enter_select_the_vehicles_an_action_is_for() -> None:
    picked = _typed("2\r12\n")
    assert (picked.selected, picked.typed) == ((2, 12), "")
    assert _typed("2\r", picked).selected == (12,)  # again: unselected
    assert _typed("a", picked).selected == ()  # all again
    assert _typed("7\x1b\r", picked).selected == (2, 12)  # Escape forgets the digits
    assert _typed("0\r").message == "no vehicle 0: ids are 1..65535"
    assert _typed("1234567").typed == "34567"  # at most an id's digits
    asked, action = on_key(picked, "h")
    assert (asked.pending, asked.selected, action) == ("hold", (2, 12), None)
    snap = _snapshot()
    assert _screen(snap, asked).splitlines()[-1] == (
        "hold vehicles 2, 12 of mission paper-1? [y/N]"
    )
    sent, action = on_key(asked, "y")
    assert (action, sent.selected, sent.message) == ("hold", (2, 12), "sent hold")
    lines = _screen(snap, _typed("3", sent)).splitlines()
    assert lines[-2] == "keys: t arm-takeoff · s start · h hold · l land · r rtl · q quit"
    assert lines[-1] == "for vehicles 2, 12 · select: an id, Enter · a all   id 3_   sent hold"


def test_an_action_log_tells_each_addressed_vehicles_outcome() -> None:
    log = ActionLog()
    early = StatusEvent(id=2, t=1.0, seq=1, status="holding", detail="hold from swarm gcs: held")
    log.on_status("k", early)  # before any request: no answer to it
    request = ActionRequest(t=2.0, seq=1, action="hold", vehicles=(2, 3), origin="swarm gcs")
    tracked = log.sent(request, (2, 3))
    assert tracked.summary() == "hold vehicles 2, 3: 0 of 2 told"
    log.on_status("k", early)
    assert tracked.summary() == "hold vehicles 2, 3: 1 of 2 told"
    refusal = "hold from swarm gcs: refused, vehicle is on the ground"
    log.on_status("k", StatusEvent(id=3, t=2.5, seq=2, status="landed", detail=refusal))
    log.on_status("k", StatusEvent(id=4, t=2.5, seq=2, status="landed", detail=refusal))
    assert tracked.summary() == (
        "hold vehicles 2, 3: 1 done, 1 failed (vehicle 3: refused, vehicle is on the ground)"
    )
    record = tracked.record()
    assert record["outcomes"] == {
        "2": {"done": True, "detail": "held"},
        "3": {"done": False, "detail": "refused, vehicle is on the ground"},
    }
    assert (record["addressed"], record["vehicles"], record["seq"]) == ([2, 3], [2, 3], 1)
    every = log.sent(replace(request, seq=2, vehicles=()), (1, 2))
    log.on_status("k", StatusEvent(id=1, t=3.0, seq=3, status="holding", detail="hold: held"))
    log.on_status("k", StatusEvent(id=2, t=3.0, seq=3, status="holding", detail="hold: held"))
    assert every.summary() == "hold all 2 vehicles: 2 done"
    assert log.latest() is every and tracked.summary().startswith("hold vehicles 2, 3: 1 done")


def test_q_asks_while_a_vehicle_is_airborne_else_quits() -> None:
    assert on_key(KeyPrompt(), "q") == (KeyPrompt(), QUIT)
    asked, action = on_key(KeyPrompt(), "q", airborne=True)
    assert (asked, action) == (KeyPrompt(pending=QUIT), None)
    assert on_key(asked, "y") == (KeyPrompt(), QUIT)
    assert on_key(asked, "n") == (KeyPrompt(message="quit cancelled"), None)
    assert on_key(KeyPrompt(pending="land"), "q") == (KeyPrompt(message="land cancelled"), None)
    states = (
        _state(1, (0.0, 0.0, 0.0), 0.0, status="landed", armed=False),
        _state(2, (0.0, 0.0, 0.0), 0.0, status="ready", armed=True),  # armed on the ground
        _state(3, (0.0, 0.0, 5.0), 0.0, status="landing", armed=False),
        _state(4, (0.0, 0.0, 0.0), 0.0, status="link-lost", armed=False),
    )
    assert airborne(states) == (2, 3)


def test_outcomes_of_the_agents_answers() -> None:
    takeoff = ActionRequest(t=T, seq=1, action="arm-takeoff")
    land = ActionRequest(t=T, seq=2, action="land", vehicles=(2,))

    def told(request: ActionRequest, detail: str, vid: int = 2) -> Outcome | None:
        return outcome(request, StatusEvent(id=vid, t=T, seq=1, status="ready", detail=detail))

    assert told(takeoff, "arm-takeoff from swarm action: arming") is None  # under way
    assert told(takeoff, "arm-takeoff from op: launched, MAV_RESULT_ACCEPTED") == Outcome(
        True, "launched, MAV_RESULT_ACCEPTED"
    )
    refused = "arming refused, MAV_RESULT_DENIED; autopilot said: PreArm: GPS"
    assert told(takeoff, f"arm-takeoff from op: {refused}") == Outcome(False, refused)
    assert told(takeoff, "arm-takeoff from op: refused, not on the ground (flying)") == Outcome(
        False, "refused, not on the ground (flying)"
    )
    assert told(land, "land from op: land refused, MAV_RESULT_DENIED") == Outcome(
        False, "land refused, MAV_RESULT_DENIED"
    )
    assert told(land, "land from op: land MAV_RESULT_ACCEPTED") == Outcome(
        True, "land MAV_RESULT_ACCEPTED"
    )
    assert told(land, "land: MAV_RESULT 0") == Outcome(True, "MAV_RESULT 0")
    assert told(land, "land from op: refused, on the ground", vid=3) is None  # not addressed
    assert told(land, "landed") is None
