"""CPU of reading PX4's onboard link in one process of agents' links (issue #12: the agents
beside PX4 SIH), with PX4's own rates and with the ones `PX4.quieted` leaves.

Run: `.venv/bin/python -m bench.mavlink_reader [--links 4] [--window 20]`.

A sender process streams, to each of LINKS `MavlinkLink`s of this process (UDP loopback,
one per vehicle as `swarm agent --all` has them), the messages PX4's "onboard" link mode
sends at its rates (measured on PX4 SIH: 440 a second), then the same with the agent's
rates: PX4.quieted's and GLOBAL_POSITION_INT at 50 Hz. Meanwhile a 50 Hz timer on the
links' event loop measures how late it fires. Prints the machine, messages parsed per
second, this process's CPU (% of one core, all threads) and the timer's lateness for both,
and their CPU ratio.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import resource
import socket
import subprocess
import sys
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from bench.common import machine_line, percentiles
from vehicle_link.autopilot import PX4
from vehicle_link.loopback import free_port_block
from vehicle_link.mavlink_io import LinkConfig, MavlinkLink

#: PX4 onboard mode's streams on PX4 SIH (Hz), measured from an agent's tlog; the others
#: (TIMESYNC, ALTITUDE, VFR_HUD, ... at 10 Hz and below) are in OTHERS, some of them quieted
#: too.
ONBOARD = {
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 100.0,
    mavlink.MAVLINK_MSG_ID_HIGHRES_IMU: 50.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    mavlink.MAVLINK_MSG_ID_ODOMETRY: 30.0,
}
OTHERS = {
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 10.0,
    mavlink.MAVLINK_MSG_ID_ALTITUDE: 10.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: 10.0,
    mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 10.0,
    mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 10.0,
    mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR: 10.0,
    mavlink.MAVLINK_MSG_ID_TIMESYNC: 10.0,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 8.0,
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
}
RATE = 50.0  # Hz, the control rate of the built-in missions


def quieted() -> dict[int, float]:
    """The streams after an agent's take-over: PX4.quieted, the position at RATE."""
    rates = {
        **ONBOARD, **OTHERS, **PX4.quieted, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: RATE
    }  # fmt: skip
    return {msg_id: hz for msg_id, hz in rates.items() if hz > 0}


def _frame(mav: mavlink.MAVLink, msg_id: int) -> bytes:
    """One encoded message of the id, every field zero (the reader's cost does not depend
    on the values); array lengths are given in wire order (`ordered_fieldnames`)."""
    cls = mavlink.mavlink_map[msg_id]
    length = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    msg = cls(*[[0] * length[name] if length[name] else 0 for name in cls.fieldnames])
    return bytes(msg.pack(mav))


def send(ports: list[int], rates: dict[int, float], seconds: float) -> None:
    """The sender process: every message at its rate to every port, for `seconds`."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frames = {msg_id: _frame(mav, msg_id) for msg_id in rates}
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    start = time.monotonic()
    due = dict.fromkeys(rates, start)
    while (now := time.monotonic()) - start < seconds:
        for msg_id, hz in rates.items():
            while due[msg_id] <= now:
                for port in ports:
                    sock.sendto(frames[msg_id], ("127.0.0.1", port))
                due[msg_id] += 1.0 / hz
        time.sleep(0.002)


async def measure(
    links: int, rates: dict[int, float], window: float
) -> tuple[float, float, list[float]]:
    """(messages parsed per second, CPU % of one core, timer lateness s) over the window."""
    base = free_port_block(links, 1, socket.SOCK_DGRAM)
    ports = list(range(base, base + links))
    opened = [MavlinkLink(LinkConfig(f"udpin:127.0.0.1:{p}")) for p in ports]
    for link in opened:
        await link.open()
    sender = subprocess.Popen(
        [sys.executable, "-m", "bench.mavlink_reader", "--send", ",".join(map(str, ports)),
         ",".join(f"{k}:{v}" for k, v in rates.items()), str(window + 2.0)],
    )  # fmt: skip
    try:
        await asyncio.sleep(1.0)  # the sender's start, not measured
        loop = asyncio.get_running_loop()
        before = sum(sum(link.received.values()) for link in opened)
        cpu0, wall0 = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
        late: list[float] = []
        due = loop.time()
        while time.monotonic() - wall0 < window:
            due += 1.0 / RATE
            await asyncio.sleep(max(0.0, due - loop.time()))
            late.append(max(0.0, loop.time() - due))
        cpu1, wall1 = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
        parsed = sum(sum(link.received.values()) for link in opened) - before
    finally:
        sender.wait(timeout=window + 30)
        for link in opened:
            await link.close()
    used = cpu1.ru_utime - cpu0.ru_utime + cpu1.ru_stime - cpu0.ru_stime
    return parsed / (wall1 - wall0), 100.0 * used / (wall1 - wall0), late


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--links", type=int, default=4)
    p.add_argument("--window", type=float, default=20.0)
    p.add_argument("--send", nargs=3, metavar=("PORTS", "RATES", "SECONDS"), help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.send:
        ports, rates, seconds = args.send
        send(
            [int(x) for x in ports.split(",")],
            {int(k): float(v) for k, v in (kv.split(":") for kv in rates.split(","))},
            float(seconds),
        )
        return
    print(machine_line())
    print(f"{args.links} links, {args.window:g} s each; timer lateness p50 p95 p99 in ms")
    cpu = {}
    for name, rates in (("PX4 onboard rates", {**ONBOARD, **OTHERS}),
                        ("agent's rates", quieted())):  # fmt: skip
        per_s, cpu[name], late = asyncio.run(measure(args.links, rates, args.window))
        sent = sum(rates.values()) * args.links
        print(
            f"{name:>18}: {per_s:7.0f} msg/s parsed ({sent:.0f} sent), CPU {cpu[name]:5.1f} %"
            f" of a core, late {percentiles(late)}"
        )
    ratio = cpu["agent's rates"] / cpu["PX4 onboard rates"]
    print(f"CPU with the agent's rates / with PX4's: {ratio:.2f}" if math.isfinite(ratio) else "")


if __name__ == "__main__":
    main()
