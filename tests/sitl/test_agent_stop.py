"""An agent whose real autopilot is gone stops when told: `swarm agent` on one PX4 SIH
instance (UDP) reports `ready`; the instance stops, so the agent reports `link-lost` and
waits for the vehicle to come back; Ctrl-C then ends it within STOPPED s, with status 0.
(It used to wait out its connect timeout first, 30 s, before it looked at the stop.)"""

from __future__ import annotations

import contextlib
import subprocess
import time
from pathlib import Path

import pytest

from tests.procs import swarm
from tests.sitl.support import (
    ON_SITL_WORKER,
    free_px4_offset,
    run_in,
    sitl_binaries,
    sitl_host,
    swarm_sitl,
)

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300), ON_SITL_WORKER]
MISSION = "paper-1"
#: s for the agent to see its vehicle ready (PX4 SIH: a fix about 2.5 s after boot), and
#: to call the link lost once the instance is gone (3 s without a heartbeat).
READY, LOST = 60.0, 15.0
#: s the agent may take to end after Ctrl-C: well under its 30 s connect timeout.
STOPPED = 10.0


def test_an_agent_whose_autopilot_is_gone_stops_on_ctrl_c(tmp_path: Path) -> None:
    sitl_binaries("px4")
    offset = free_px4_offset(1)
    options = ("--count", "1", "--instance-offset", str(offset))
    with sitl_host() as host, contextlib.ExitStack() as stack:
        fleet = stack.enter_context(swarm_sitl(host, MISSION, "px4", tmp_path, *options))
        argv = swarm(
            "agent", "--mission", MISSION, "--id", "1", "--mavlink", fleet.vehicles[0].agent_url,
            "--zenoh-listen", "tcp/127.0.0.1:7447", "--launch", "on-request",
        )  # fmt: skip
        with run_in(host, argv) as (agent,):
            agent.wait_for_match(r"vehicle 1: \S+ -> ready\b", READY, "stderr")
            stack.close()  # the SITL instance stops (and `swarm sitl` said so, status 0)
            agent.wait_for_match(r"vehicle 1: \S+ -> link-lost\b", LOST, "stderr")
            asked = time.monotonic()
            agent.stop()
            try:
                agent.popen.wait(timeout=STOPPED)
            except subprocess.TimeoutExpired:
                pytest.fail(f"the agent was still running {STOPPED:g} s after Ctrl-C")
            took = time.monotonic() - asked
            print({"stopped_after_s": round(took, 2)})
            assert agent.returncode == 0, agent.tail()
            assert "agent stopped" in "\n".join(agent.stderr), agent.tail()
