"""The agent's pure decisions about operator actions and reconnection."""

from __future__ import annotations

import pytest

from tests.agent.support import agent_config
from vehicle_link.action_decisions import MAX_AGE, Step, remember, respond, screen
from vehicle_link.autopilot import result_name
from vehicle_link.bus.schema import ActionRequest
from vehicle_link.failsafe import Action, FailsafeParams, Phase, Resume, after_reconnect, decide
from vehicle_link.mavlink_io import RESULT_TIMEOUT
from vehicle_link.mission.loader import load_scenario

FS = FailsafeParams(t_cmd=1.0, t_lost=10.0, heartbeat_timeout=3.0, lost_action="land")


def _request(action: str = "hold", t: float = 100.0, seq: int = 1, *ids: int) -> ActionRequest:
    return ActionRequest(t=t, seq=seq, action=action, vehicles=ids)


def test_a_request_is_acted_on_once_while_fresh_and_only_by_its_vehicles() -> None:
    mine, others = _request("land", 100.0, 7, 1, 2), _request("land", 100.0, 8, 3)
    assert screen(mine, 1, 100.5, frozenset()) is None
    assert screen(_request("land", 100.0, 9), 3, 100.5, frozenset()) is None  # empty: all
    assert screen(others, 1, 100.5, frozenset()) == "for other vehicles"
    seen = remember(frozenset(), mine, 100.5)
    assert screen(mine, 1, 100.6, seen) == "already acted on"
    assert screen(_request("land", 100.0, 8, 1), 1, 100.6, seen) is None  # another seq
    assert screen(_request("land", 101.0, 7, 1), 1, 101.1, seen) is None  # another t
    assert screen(mine, 2, 100.0 + MAX_AGE + 0.1, frozenset()) == f"{MAX_AGE + 0.1:.1f} s old"


def test_remembered_requests_are_forgotten_once_too_old_to_act_on() -> None:
    seen = remember(frozenset(), _request(t=100.0, seq=1), 100.0)
    seen = remember(seen, _request(t=103.0, seq=2), 103.0)
    assert seen == {(100.0, 1), (103.0, 2)}
    assert remember(seen, _request(t=106.0, seq=3), 106.0) == {(103.0, 2), (106.0, 3)}


@pytest.mark.parametrize(
    ("action", "phase", "step"),
    [
        ("arm-takeoff", Phase.GROUND, Step.LAUNCH),
        ("arm-takeoff", Phase.FLYING, Step.REFUSE),
        ("arm-takeoff", Phase.LANDING, Step.REFUSE),
        ("start", Phase.FLYING, Step.FLY),
        ("start", Phase.LAUNCHING, Step.FLY),
        ("start", Phase.GROUND, Step.REFUSE),
        ("start", Phase.LANDING, Step.REFUSE),
        ("hold", Phase.FLYING, Step.HOLD),
        ("hold", Phase.GROUND, Step.REFUSE),
        ("land", Phase.FLYING, Step.LAND),
        ("rtl", Phase.FLYING, Step.RTL),
        ("rtl", Phase.LANDING, Step.RTL),
        ("land", Phase.GROUND, Step.REFUSE),
    ],
)
def test_what_each_action_does_in_each_phase(action: str, phase: Phase, step: Step) -> None:
    response = respond(action, phase)
    assert response.step is step
    assert bool(response.reason) == (step is Step.REFUSE)


def test_an_operator_hold_holds_a_fresh_formation_but_not_past_the_failsafe() -> None:
    assert decide(100.0, 99.9, 99.9, FS, held=True).reason == "operator hold"
    assert decide(100.0, 95.0, 99.9, FS, held=True).action is Action.HOLD
    assert decide(100.0, 80.0, 99.9, FS, held=True).action is Action.LAND
    assert decide(100.0, 99.9, 95.0, FS, held=True).action is Action.LINK_LOST


def test_the_lost_command_failsafe_counts_from_the_launch_when_later() -> None:
    fresh_launch = decide(100.0, None, 99.9, FS, launched=95.0)
    assert fresh_launch.action is Action.HOLD and fresh_launch.reason == "no formation command yet"
    assert decide(100.0, 50.0, 99.9, FS, launched=95.0).action is Action.HOLD
    assert decide(100.0, None, 99.9, FS, launched=85.0).action is Action.LAND


def test_a_stale_own_position_holds_but_not_past_the_failsafe() -> None:
    fresh = decide(100.0, 99.9, 99.9, FS, last_position=99.5)
    assert fresh.action is Action.FORMATION
    stale = decide(100.0, 99.9, 99.9, FS, last_position=100.0 - FS.t_position - 0.1)
    assert stale.action is Action.HOLD and stale.reason == "no valid position for 1.1 s"
    assert decide(100.0, 80.0, 99.9, FS, last_position=50.0).action is Action.LAND
    assert decide(100.0, 99.9, 95.0, FS, last_position=50.0).action is Action.LINK_LOST


@pytest.mark.parametrize(
    ("phase", "armed", "airborne", "plan"),
    [
        (Phase.FLYING, False, False, Resume.LAUNCH),  # a restarted vehicle
        (Phase.FLYING, True, False, Resume.LAUNCH),  # armed on the ground
        (Phase.FLYING, True, True, Resume.RESUME),  # the link came back in flight
        (Phase.LAUNCHING, True, True, Resume.RESUME),
        (Phase.LAUNCHING, False, False, Resume.LAUNCH),
        (Phase.GROUND, False, False, Resume.WAIT),
        (Phase.LANDING, True, True, Resume.LEAVE),
        (Phase.LANDING, False, False, Resume.LEAVE),
    ],
)
def test_how_a_vehicle_is_taken_over_after_a_reconnect(
    phase: Phase, armed: bool, airborne: bool, plan: Resume
) -> None:
    assert after_reconnect(phase, armed, airborne) is plan


def test_results_are_reported_by_name() -> None:
    assert result_name(0) == "MAV_RESULT_ACCEPTED"
    assert result_name(4) == "MAV_RESULT_FAILED"
    assert result_name(RESULT_TIMEOUT) == "no COMMAND_ACK"
    assert result_name(77) == "MAV_RESULT 77"


def test_an_unknown_launch_mode_is_refused() -> None:
    with pytest.raises(ValueError, match="launch: one of auto, on-request, got 'later'"):
        agent_config(1, "tcp:127.0.0.1:5760", "m", load_scenario("paper-1"), launch="later")
