"""A lossy bus: 20 % packet loss and 50 ms delay on the bus between the hosts (network
namespaces, `tests/e2e/hosts.py`): on what every host sends towards the router, so that
each bus message crosses one impaired hop; MAVLink stays local to each companion computer.
The links are impaired with `tc netem` where the kernel has the netem qdisc, else with a
user-space lossy wire (TUN devices, `tests/lossy_wire.py`): either way the kernels see real
packet loss and Zenoh's TCP links retransmit. The formation still tracks the target; the
orbit error |r - r_d| over a settled window is printed, from the ground truth (true centroid
of the vehicles around the true target) and as the bus shows it (centroid of the members'
reported positions, and the commanded centre, around the estimate)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.e2e.hosts import MISSION, SHARES, across_hosts, true_orbit
from tests.netns import unavailable
from vehicle_link.mission.loader import load_scenario

pytestmark = [pytest.mark.timeout(240), pytest.mark.slow]
LOSS, DELAY = 0.2, 0.05  # fraction of the packets dropped, delay of the others (s)
R_D = load_scenario(MISSION).guidance.r_d
SETTLE, WINDOW = 20.0, 20.0  # s on the bus clock
# TCP retransmission stalls leave the neighbour states and commands the agents fly on late
# by up to about a second: the orbit error peaks at 0.2-0.9 m (0.1 m on clean links), and
# at 1.19 m in a run on a loaded machine whose agents held 8 times, while its mean stays
# at 0.09-0.16 m. The peak depends on the machine's load, so the bound on it is the ring
# that excludes the target (|r - r_d| < r_d); the mean carries the tracking quality.


def _errors(r: list[float] | np.ndarray) -> str:
    e = np.abs(np.asarray(r) - R_D)
    return f"mean {e.mean():.3f} max {e.max():.3f} m"


def test_formation_tracks_over_a_lossy_bus(tmp_path: Path) -> None:
    if unavailable("netem") and unavailable("tun"):
        pytest.skip(f"{unavailable('netem')}; {unavailable('tun')}")
    everyone = tuple(range(1, sum(n for _, n in SHARES) + 1))
    with across_hosts(tmp_path, impair=(LOSS, DELAY)) as swarm:
        window = swarm.watch.window(everyone, SETTLE, WINDOW, timeout=180, strict=False)
        assert all(c.alive() for c in swarm.children), "a process died"
        wires = list(swarm.net.wires)  # the network forgets them on exit
        agents = list(swarm.agents.values())
        dropped = sum(w.dropped for w in wires) / max(sum(w.dropped + w.passed for w in wires), 1)
    full = [s for s in window if s.members == everyone and s.r_formation is not None]
    truth = true_orbit(tmp_path, window[0].t, window[-1].t)
    print(
        f"{swarm.impairment}, {LOSS:.0%} loss and {DELAY * 1000:g} ms on every uplink"
        + (f" (dropped {dropped:.1%})" if wires else "")
        + f"; orbit error over {WINDOW:g} s settled: true {_errors(truth)}, "
        f"on the bus {_errors([s.r_formation for s in full])}, commanded centre "
        f"{_errors([s.r for s in window if s.r is not None])}; "
        f"{len(full)} of {len(window)} commands with every member; "
        f"{sum('-> holding' in line for a in agents for line in a.stderr)} holds in the run"
    )
    if wires:
        assert abs(dropped - LOSS) < 0.05
    assert len(full) >= 0.8 * len(window)
    # tracking: the true centroid stays on the orbit, within a ring that excludes the target
    assert np.abs(truth - R_D).mean() < 0.3
    assert np.abs(truth - R_D).max() < R_D
