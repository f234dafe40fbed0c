"""MAVProxy (a test extra: pip install MAVProxy), scripted over its stdin, against the emulator."""

from __future__ import annotations

import queue
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from sim_vehicle.emulator import Emulator, EmulatorConfig
from sim_vehicle.vehicle import VehicleOptions
from tests.emulator.support import running

pytest.importorskip("MAVProxy")
MAVPROXY = Path(sys.executable).parent / "mavproxy.py"


class Console:
    """MAVProxy's console: commands in, output lines out (read by a thread into a queue)."""

    def __init__(self, url: str, cwd: Path) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, str(MAVPROXY), f"--master={url}", "--no-state", "--nowait"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, cwd=cwd,
        )  # fmt: skip
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line)

    def send(self, command: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, text: str, timeout: float) -> str | None:
        """The first output line containing text within timeout (wall s), else None."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self.lines.get(timeout=left)
            except queue.Empty:
                break
            self.seen.append(line)
            if text in line:
                return line
        return None

    def close(self) -> None:
        if self.proc.poll() is None:
            self.send("exit")
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)


@pytest.mark.timeout(150)
def test_mavproxy_reports_heartbeat_mode_and_position(tmp_path: Path) -> None:
    config = EmulatorConfig(count=1, base_port=0, vehicle=VehicleOptions(ready_delay=1.0))
    with running(config) as em:
        host, port = em.endpoints[0].address
        console = Console(f"tcp:{host}:{port}", tmp_path)
        try:
            assert console.expect("Detected vehicle 1:1", 30)
            assert console.expect("Mode STABILIZE", 30)
            assert console.expect("Received", 30)  # parameters (after its MAVFTP try is NAKed)
            console.send("set streamrate 5")
            for _ in range(20):
                console.send("status GLOBAL_POSITION_INT")
                line = console.expect("GLOBAL_POSITION_INT {", 1.0)
                if line:
                    break
            assert line is not None and "lat : 4739" in line
            console.send("mode GUIDED")
            assert console.expect("Mode GUIDED", 30)
            console.send("wp list")  # ArduPilot's mission: home is item 0
            assert console.expect("Requesting 1 waypoints", 10), console.seen[-5:]
            console.send("arm throttle")
            assert console.expect("ARMED", 30)
            console.send("takeoff 5")
            assert _until(em, lambda: em.fleet.p[0, 2] - em.fleet.home[0, 2] > 4.5, 30)
            geo = em.vehicles[0].geo
            lat = float(geo.home_lat[0]) + 15.0 / 111_320.0  # 15 m north
            console.send(f"guided {lat:.7f} {float(geo.home_lon[0]):.7f} 8")
            north = 15.0 + em.fleet.home[0, 1]
            assert _until(em, lambda: abs(em.fleet.p[0, 1] - north) < 0.5, 40)
            assert abs(em.fleet.p[0, 2] - em.fleet.home[0, 2] - 8.0) < 0.5
        finally:
            console.close()
        output = "".join(console.seen)
        assert "fence breach" not in output.lower()
        assert em.vehicles[0].mode_name == "GUIDED"


def _until(em: Emulator, cond: Callable[[], bool], timeout: float) -> bool:
    """Whether cond() (of the fleet's state) holds within timeout wall s, looked at after
    each of the emulator's physics steps."""
    changed = threading.Condition()

    def stepped(_t: float) -> None:
        with changed:
            changed.notify_all()

    em.on_tick = stepped
    try:
        with changed:
            return changed.wait_for(cond, timeout)
    finally:
        em.on_tick = None
