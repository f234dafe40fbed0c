"""Across hosts: network namespaces as machines (`tests/e2e/hosts.py`): the ground station
on one, `swarm router` on one, two companion computers with two vehicles each. The
formation tracks the target through the router; then one companion computer's cable is
pulled: its agents, cut off from the bus, hold their vehicles (the failsafe, seen in their
log and in the emulator's ground truth), and the ground station drops them from the
formation while the other two keep orbiting."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from tests.e2e.hosts import MISSION, SHARES, across_hosts
from tests.netns import unavailable
from vehicle_link.flight_log import read_jsonl
from vehicle_link.mission.loader import load_scenario

pytestmark = [pytest.mark.timeout(240), pytest.mark.slow]
R_D = load_scenario(MISSION).guidance.r_d
SETTLE, WINDOW = 20.0, 5.0  # s on the bus clock
#: The two left re-form for N = 2 (from the tetrahedron) before their orbit is measured.
RESETTLE = 10.0
#: The cut-off agents hold from t_cmd (1 s) after the cut until t_lost (10 s) after it.
HOLD_FROM, HOLD_TO = 2.5, 9.0


def _hold_speed(truth: Path, t_cut: float) -> float:
    """Largest horizontal ground speed (m/s) of the host's vehicles while they should hold."""
    frames = [
        f for f in read_jsonl(truth)[0] if "utc" in f and HOLD_FROM <= f["utc"] - t_cut <= HOLD_TO
    ]
    assert len(frames) > 10, "no ground truth over the hold window"
    t = np.array([f["utc"] for f in frames])
    p = np.array([f["vehicles"] for f in frames])[:, :, :2]
    speed = np.linalg.norm(np.diff(p, axis=0), axis=2) / np.diff(t)[:, None]
    return float(speed.max())


def test_formation_across_hosts_and_a_cut_cable(tmp_path: Path) -> None:
    reason = unavailable()
    if reason:
        pytest.skip(reason)
    everyone = tuple(range(1, sum(n for _, n in SHARES) + 1))
    first, cut_count = SHARES[-1]
    cut_ids = tuple(range(first + 1, first + cut_count + 1))
    kept = tuple(i for i in everyone if i not in cut_ids)
    with across_hosts(tmp_path) as swarm:
        before = swarm.watch.window(everyone, SETTLE, WINDOW, timeout=150)
        swarm.links["cc2"].cut(swarm.hosts["cc2"])
        t_cut = time.time()
        agent = swarm.agents["cc2"]
        for vid in cut_ids:
            agent.wait_for_match(rf"vehicle {vid}: flying -> holding", 10, stream="stderr")
        after = swarm.watch.window(kept, RESETTLE, WINDOW, timeout=40)
        dropped = next(s.t for s in swarm.watch.samples() if s.t > t_cut and s.members == kept)
        assert all(c.alive() for c in swarm.children), "a process died"
    failed = [  # a signal's death shows as its negative number (-9: killed after STOP_TIMEOUT)
        f"{child.tail()}\nexit status {child.returncode}"
        for child in swarm.children
        if child.returncode != 0
    ]
    assert not failed, "\n".join(failed)
    errors = {
        name: np.abs(np.array([s.r_formation for s in window]) - R_D)
        for name, window in (("before", before), ("after", after))
    }
    for name, e in errors.items():
        print(f"orbit error {name} the cut: mean {e.mean():.3f} m, max {e.max():.3f} m")
        assert e.max() < 0.5, name
    print(f"cut-off vehicles left the formation {dropped - t_cut:.2f} s after the cut")
    assert dropped - t_cut < 5.0, "the ground station kept the cut-off vehicles"
    hold = _hold_speed(tmp_path / "cc2-truth.jsonl", t_cut)
    print(f"cut-off vehicles' speed while holding: max {hold:.3f} m/s")
    assert hold < 0.2
