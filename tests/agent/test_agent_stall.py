"""An agent process frozen (SIGSTOP) until its autopilot's setpoint timeout trips, then run
again (SIGCONT): the agent reports the stall of its control loop, takes it for neither a
lost link nor a lost position, and its override detection reports what the autopilot did:
PX4 leaves OFFBOARD for AUTO.LOITER (COM_OF_LOSS_T), ArduCopter brakes and holds in
GUIDED (GUID_TIMEOUT), where the agent's setpoints take it again. A real `swarm agent`
process on the emulator, its status events heard on the test's bus."""

from __future__ import annotations

import asyncio
import math
import os
import re
import signal

import pytest

from sim_vehicle.setpoints import Rejected, Setpoint
from tests.agent.support import Centre, emulated, publish_formation, until_status, watch
from tests.procs import Child, swarm
from vehicle_link.bus.schema import StatusEvent
from vehicle_link.bus.zenoh_io import Bus, BusConfig
from vehicle_link.loopback import zenoh_endpoint
from vehicle_link.mission.loader import load_scenario

pytestmark = pytest.mark.timeout(150)
SCENARIO = load_scenario("paper-1")
MISSION = SCENARIO.name  # `swarm agent --scenario` flies the scenario's mission
#: The emulated autopilots' setpoint timeouts: parameter, s.
TIMEOUT = {"ardupilot": ("GUID_TIMEOUT", 3.0), "px4": ("COM_OF_LOSS_T", 1.0)}
STALLED = re.compile(
    r"agent stalled (\d+\.\d) s \(late control loop\): no setpoints.* after (\w+) "
)


async def _stall(flavour: str, monkeypatch: pytest.MonkeyPatch) -> tuple[float, list[StatusEvent]]:
    """Fly one `swarm agent`, stop its process until the vehicle's setpoint watchdog fires,
    continue it; the time it was stopped (s) and its status events from then until the
    stall's report and what followed (override on PX4; on ArduCopter a second of
    setpoints followed again)."""
    endpoint = zenoh_endpoint()
    async with (
        emulated(flavour, 1, SCENARIO) as (emulator, urls),
        Bus(BusConfig(listen=(endpoint,))) as gcs,
    ):
        vehicle, loop = emulator.vehicles[0], asyncio.get_running_loop()
        streaming, fired, followed = asyncio.Event(), asyncio.Event(), asyncio.Event()
        setpoints: list[float] = []  # loop s of each arrival
        resumed = math.inf
        deadline = vehicle.on_deadline

        def on_deadline(t: float) -> object:
            fired.set()
            return deadline(t)

        def on_setpoint(_t: float, _sp: Setpoint | Rejected) -> None:
            setpoints.append(loop.time())
            streaming.set()
            if fired.is_set() and len(setpoints) >= 20 and setpoints[-20] > resumed:
                followed.set()

        monkeypatch.setattr(vehicle, "on_deadline", on_deadline)
        vehicle.on_setpoint = on_setpoint
        events = watch(gcs, MISSION, 1, "status", StatusEvent)
        argv = swarm(
            "agent", "--mavlink", urls[0], "--scenario", MISSION, "--no-staging",
            "--rate", "20", "--zenoh-connect", endpoint,
        )  # fmt: skip
        child = Child(argv)
        publisher = asyncio.create_task(
            publish_formation(gcs, MISSION, [1], Centre((0.0, 0.0, 10.0)), k_r=0.0)
        )
        try:
            async with asyncio.timeout(90):
                while "launched" not in (await events.get()).detail:
                    pass
                await until_status(events, "flying")
                streaming.clear()
                await streaming.wait()  # in the air, streaming
                fired.clear()
                os.kill(child.popen.pid, signal.SIGSTOP)
                stopped = loop.time()
                await fired.wait()
                resumed = loop.time()
                os.kill(child.popen.pid, signal.SIGCONT)
                seen = [await events.get()]
                while not seen[-1].detail.startswith("agent stalled"):
                    seen.append(await events.get())
                if flavour == "px4":
                    while seen[-1].status != "override":
                        seen.append(await events.get())
                else:
                    await followed.wait()
                    while not events.empty():
                        seen.append(events.get_nowait())
                return resumed - stopped, seen
        finally:
            publisher.cancel()
            os.kill(child.popen.pid, signal.SIGCONT)
            child.stop()
            await asyncio.to_thread(child.reap)


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_a_stalled_agent_reports_the_stall_and_what_the_autopilot_did(
    flavour: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    stopped, seen = asyncio.run(_stall(flavour, monkeypatch))
    name, timeout = TIMEOUT[flavour]
    assert stopped > 0.9 * timeout  # since shortly after its last setpoint
    details = [e.detail for e in seen]
    stalls = [m for d in details if (m := STALLED.match(d))]
    assert len(stalls) == 1, details
    assert float(stalls[0].group(1)) >= 0.9 * timeout and stalls[0].group(2) == name, details
    assert not [d for d in details if "GLOBAL_POSITION_INT" in d], details  # no rate dip
    assert not [e for e in seen if e.status == "link-lost"], details
    assert not [d for d in details if d.startswith("no valid position")], details
    if flavour == "px4":
        assert seen[-1].status == "override" and seen[-1].detail.startswith("AUTO.LOITER")
    else:  # braked in GUIDED, no mode change: it follows the setpoints again
        assert not [e for e in seen if e.status in ("override", "landed")], details
