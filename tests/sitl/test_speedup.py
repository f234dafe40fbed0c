"""`swarm up --speedup 2` on real ArduCopter SITL (the tier's paper-1 flight,
tests/sitl/conftest.py): the SITL instances run their own clock at x2 (ArduPilot's
--speedup), the agents, the ground station and the cameras keep time on the run's one clock
at the same rate, and the formation forms on it.

Measured on this machine kind, paper-1 for 40 s with a whole test suite running beside it:
the autopilots' boot clocks ran 2.0005-2.0016 times the wall clock; the formation formed
(Thomson ratio 1.24 over the last window), and under that load the run said it fell behind
(its control loops at 10.7-12.8 Hz of 50, a 0.51 s hold), which is what `degraded` is for.
Alone, 90 s: Thomson ratio 1.003, as at real time (test_flights holds it to issue 12's
targets).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from gcs.recording import TLOG_DIR
from tests.e2e.test_speedup import state_lags
from tests.sitl.conftest import SPEEDUP, SitlFlight
from tests.sitl.support import ON_SITL_WORKER

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600), ON_SITL_WORKER]


def _autopilot_rate(tlog: Path) -> float:
    """The autopilot's clock (GLOBAL_POSITION_INT time_boot_ms) per wall second (the tlog's
    own stamps, written as each message arrived), over the whole log."""
    log = mavutil.mavlink_connection(str(tlog))
    stamps = []
    while (msg := log.recv_match(type="GLOBAL_POSITION_INT")) is not None:
        stamps.append((msg.time_boot_ms * 1e-3, msg._timestamp))
    (boot0, wall0), (boot1, wall1) = stamps[0], stamps[-1]
    return (boot1 - boot0) / (wall1 - wall0)


def test_a_sped_up_run_on_ardupilot_sitl_keeps_one_clock(sitl_flight: SitlFlight) -> None:
    folder, metrics = sitl_flight("ardupilot", "paper-1")
    speedup = SPEEDUP["ardupilot"]
    assert speedup != 1.0, "the tier flies ArduCopter sped up"
    rates = [_autopilot_rate(t) for t in sorted((folder / TLOG_DIR).glob("*.tlog"))]
    print({"autopilot_clock_per_wall_s": rates, "degraded": metrics["degraded"]})
    assert len(rates) == 4 and all(r == pytest.approx(speedup, rel=0.05) for r in rates), rates
    # the agents' states reach the station's recorder within a fraction of a second of their
    # stamps once it has started: one clock (clocks apart would drift by a second every wall
    # second)
    _, flying = state_lags(folder)
    assert len(flying) > 1000 and np.max(np.abs(flying)) < 0.5, np.max(np.abs(flying))
    # the formation formed on the sped-up autopilots (how well it keeps up with 2 x 50 Hz
    # setpoints per agent is the machine's: the run says so in `degraded`, and says why)
    assert metrics["formation_start_utc"] is not None
    assert metrics["last_thomson_energy_ratio_mean"] < 1.5
