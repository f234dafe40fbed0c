"""SITL port layouts, the `swarm emulate` command, its endpoint table, Ctrl-C and --speedup."""

from __future__ import annotations

import os
import socket

os.environ.setdefault("MAVLINK20", "1")

import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink import mavutil

from sim_vehicle.emulator import EmulatorConfig
from tests.emulator.support import running
from tests.netutil import free_port_block

pytestmark = pytest.mark.timeout(60)


def _recv(conn: Any, kind: str, timeout: float = 10.0) -> Any:
    msg = conn.recv_match(type=kind, blocking=True, timeout=timeout)
    assert msg is not None, f"no {kind}"
    return msg


def test_px4_layout_sends_to_base_plus_i_and_streams_by_default() -> None:
    base = free_port_block(2, 1, kind=socket.SOCK_DGRAM)
    conns = [
        mavutil.mavlink_connection(f"udpin:127.0.0.1:{base + i}", source_system=255)
        for i in range(2)
    ]
    try:
        config = EmulatorConfig(count=2, flavour="px4", base_port=base, px4_local_base=0)
        with running(config):
            for i, conn in enumerate(conns):
                hb = conn.wait_heartbeat(timeout=10)
                assert hb is not None and hb.get_srcSystem() == i + 1
                assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4
                _recv(conn, "GLOBAL_POSITION_INT")  # PX4 streams without being asked
                conn.mav.command_long_send(i + 1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
                assert _recv(conn, "AUTOPILOT_VERSION").get_srcSystem() == i + 1
                assert _recv(conn, "COMMAND_ACK").result == 0
    finally:
        for conn in conns:
            conn.close()


def test_cli_emulate_table_layout_speedup_and_ctrl_c(tmp_path: Path) -> None:
    base = free_port_block(2, 10)
    record = tmp_path / "truth.npz"
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", "emulate", "--count", "2", "--base-port", str(base),
         "--speedup", "4", "--ready-delay", "0.5", "--scenario", "paper-1",
         "--record", str(record)],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert proc.stdout is not None
        lines = []
        while not lines or "Ctrl-C" not in lines[-1]:
            line = proc.stdout.readline()
            assert line, f"emulator exited early: {lines}"
            lines.append(line)
        ports = [int(p) for p in re.findall(r"tcp://127\.0\.0\.1:(\d+)", "".join(lines))]
        assert ports == [base, base + 10]
        conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{base + 10}", source_system=255)
        try:
            hb = conn.wait_heartbeat(timeout=10)
            assert hb is not None and hb.get_srcSystem() == 2
            conn.mav.request_data_stream_send(2, 1, 6, 10, 1)  # POSITION at 10 Hz
            first = _recv(conn, "GLOBAL_POSITION_INT")
            wall0 = time.monotonic()
            while (last := _recv(conn, "GLOBAL_POSITION_INT")) and time.monotonic() - wall0 < 1.0:
                pass
            rate = (last.time_boot_ms - first.time_boot_ms) / 1000 / (time.monotonic() - wall0)
            assert 2.0 < rate < 5.0  # simulated seconds per wall second, nominally 4
        finally:
            conn.close()
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=10)
        assert proc.returncode == 0 and "stopped" in out
        with np.load(record) as data:
            assert data["t"].size > 10 and data["targets"].shape[1:] == (1, 3)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)


def test_bench_measures_both_flavours() -> None:
    from sim_vehicle.bench import measure

    for flavour in ("px4", "ardupilot"):
        row = measure(3, flavour, seconds=0.5)
        assert row.tick_ms > 0 and row.tx_bytes_per_vehicle_s > 100
