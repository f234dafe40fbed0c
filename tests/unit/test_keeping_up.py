"""gcs.keeping_up on synthetic runs: a run that kept up is not degraded, and each way of
falling behind is named with its vehicle and its number."""

from __future__ import annotations

from dataclasses import replace

import pytest

from gcs.keeping_up import COMMAND_GAP, MISSED_LIMIT, timing_metrics, vehicle_timing
from vehicle_link.bus.schema import FormationCommand, VehicleState

RATE = 50.0  # Hz
SPAN = 20.0  # s


def _states(vid: int, rate: float = RATE, missed_per_s: float = 0.0, lose: int = 0) -> list:
    """A vehicle's states at `rate` steps a second over SPAN s, missing missed_per_s
    deadlines a second; with `lose`, one in `lose` never reached the bus."""
    count = int(SPAN * rate) + 1
    return [
        VehicleState(
            id=vid,
            t=k / rate,
            seq=k,
            p=(0.0, 0.0, 10.0),
            v=(0.0, 0.0, 0.0),
            autopilot="px4",
            mode="OFFBOARD",
            armed=True,
            status="flying",
            missed=int(missed_per_s * k / rate),
        )
        for k in range(count)
        if not lose or k % lose or k in (0, count - 1)
    ]


def _commands(period: float = 0.1, pause: tuple[float, float] | None = None) -> list:
    times = [k * period for k in range(int(SPAN / period) + 1)]
    if pause is not None:
        times = [t for t in times if not pause[0] < t < pause[1]]
    return [
        FormationCommand(
            t=t,
            seq=k,
            centre=(0.0, 0.0, 10.0),
            v_c=(0.0, 0.0, 0.0),
            a_c=(0.0, 0.0, 0.0),
            r_a=3.0,
            k_s=1.0,
            k_r=1.0,
            saturation=2.0,
            members=(1, 2),
        )
        for k, t in enumerate(times)
    ]


def _timing(states: dict, commands: list, start: float = 0.0, end: float = SPAN) -> dict:
    published = {vid: [(st.t, st.seq) for st in trail] for vid, trail in states.items()}
    return timing_metrics(states, published, commands, start, end, RATE)


def test_a_run_that_kept_up_is_not_degraded() -> None:
    out = _timing({1: _states(1), 2: _states(2)}, _commands())
    assert out["degraded"] == []
    assert out["steps_per_s_min"] == pytest.approx(RATE)
    assert out["missed_fraction_max"] == 0.0 and out["lost_fraction_max"] == 0.0
    assert out["command_gap_max"] == pytest.approx(0.1)
    assert set(out["per_vehicle"]) == {"1", "2"}


def test_missed_deadlines_name_the_vehicle_and_the_fraction() -> None:
    late = _states(2, missed_per_s=RATE * 2 * MISSED_LIMIT)  # twice the limit
    out = _timing({1: _states(1), 2: late}, _commands())
    assert out["missed_fraction_max"] == pytest.approx(2 * MISSED_LIMIT, rel=0.01)
    (reason,) = out["degraded"]
    assert reason.startswith("vehicle 2's agent missed 10.0% of its control deadlines")


def test_a_slow_loop_and_lost_states_are_told_apart() -> None:
    slow = _timing({3: _states(3, rate=20.0)}, _commands())
    assert slow["degraded"] == ["vehicle 3's control loop stepped at 20.0 Hz, under 90% of 50 Hz"]
    lossy = _states(1, lose=10)  # one state in ten lost on the bus
    lost = _timing({1: lossy}, _commands())
    assert lost["steps_per_s_min"] == pytest.approx(0.9 * RATE, abs=0.1)  # those received
    assert lost["lost_fraction_max"] == pytest.approx(0.1, abs=0.002)
    assert lost["degraded"] == [
        f"{lost['lost_fraction_max']:.1%} of vehicle 1's messages were lost on the bus"
    ]
    # one sequence for all it publishes: its observations fill the gaps between states
    states = {1: _states(1)[::2]}
    others = {1: [(st.t, st.seq + 1) for st in states[1]] + [(st.t, st.seq) for st in states[1]]}
    both = timing_metrics(states, others, _commands(), 0.0, SPAN, RATE)
    assert both["lost_fraction_max"] == 0.0


def test_a_pause_of_the_commands_degrades_the_run() -> None:
    paused = _commands(pause=(5.0, 5.0 + 2 * COMMAND_GAP))
    out = _timing({1: _states(1)}, paused)
    assert out["command_gap_max"] == pytest.approx(2 * COMMAND_GAP, abs=0.1)
    assert out["degraded"] == [f"no formation command for {out['command_gap_max']:.2f} s"]
    assert _timing({1: _states(1)}, [])["command_gap_max"] == SPAN


def test_only_the_window_counts() -> None:
    late = _states(1, missed_per_s=10.0)
    sent = [(st.t, st.seq) for st in late]
    timing = vehicle_timing(late, sent, 0.0, SPAN, RATE)
    assert timing is not None and timing["missed_fraction"] == pytest.approx(0.2, rel=0.02)
    assert vehicle_timing(late, sent, SPAN + 1.0, SPAN + 2.0, RATE) is None  # no state in it


def test_a_restarted_agent_counts_its_misses_again_from_zero() -> None:
    before, after = _states(1, missed_per_s=10.0), _states(1, missed_per_s=10.0)
    shift = SPAN + 1.0 / RATE
    restarted = [*before, *(replace(st, t=st.t + shift) for st in after)]
    timing = vehicle_timing(restarted, [(st.t, st.seq) for st in before], 0.0, 2 * SPAN, RATE)
    assert timing is not None and timing["missed_fraction"] == pytest.approx(0.2, rel=0.02)


def test_a_restarted_agent_counts_its_losses_per_life() -> None:
    """Its seq starts again from 1: the second life's messages must not fill the first
    one's gaps (one in ten of the first life's lost, none of the second's: 5 %)."""
    before, after = _states(1, lose=10), _states(1)
    shift = SPAN + 1.0 / RATE
    restarted = [*before, *(replace(st, t=st.t + shift) for st in after)]
    sent = [(st.t, st.seq) for st in restarted]
    timing = vehicle_timing(restarted, sent, 0.0, 2 * SPAN + 1.0, RATE)
    assert timing is not None and timing["lost_fraction"] == pytest.approx(0.05, abs=0.002)


def test_a_hold_of_the_process_is_told_from_a_loss_on_the_bus() -> None:
    """0.6 s between two states: a hold when the agent's missed deadlines advanced across it
    (its loop did not run), a bus loss when they did not."""
    trail = _states(1)
    gap = [st for st in trail if not 10.0 < st.t < 10.6]
    held = [replace(st, missed=30) if st.t >= 10.6 else st for st in gap]
    timing = _timing({1: held}, _commands())
    assert timing["hold_max"] == pytest.approx(0.6)
    assert timing["degraded"] == [
        "vehicle 1's agent held its setpoints for 0.60 s (its process did not run in time)"
    ]
    sent = [(st.t, st.seq) for st in trail]  # published, not received
    lost = timing_metrics({1: gap}, {1: sent}, _commands(), 0.0, SPAN, RATE)
    assert lost["hold_max"] == 0.0


def test_mavlink_losses_on_an_agents_link_degrade_the_run() -> None:
    """Its states count the link's sequence gaps: 10 % lost over the window, across a
    reconnection (the counts start again from 0)."""
    trail = _states(1)
    half = len(trail) // 2
    counted = [
        replace(st, mavlink_lost=(k % half) // 9, mavlink_received=k % half)
        for k, st in enumerate(trail)
    ]
    timing = _timing({1: counted}, _commands())
    assert timing["mavlink_lost_fraction_max"] == pytest.approx(0.1, abs=0.01)
    assert timing["degraded"] == [
        f"{timing['mavlink_lost_fraction_max']:.1%} of the MAVLink messages to vehicle 1's "
        "agent were lost on its link"
    ]
    clean = _timing({1: _states(1)}, _commands())
    assert clean["mavlink_lost_fraction_max"] == 0.0 and not clean["degraded"]
