"""End-to-end latency: camera report leaving the emulator -> the setpoints that reflect it
arriving back at the emulator (issue #6 benchmark).

Run: `.venv/bin/python -m bench.latency [N ...] [--rate HZ]` (default N = 5 20 50; --rate:
the agents' control rate, default the mission's 50 Hz).

The system. For each N, three processes on loopback, started as a user starts them:
`swarm emulate` (N vehicles, ArduPilot TCP layout), `swarm gcs --headless` (Zenoh peer,
listening) and `swarm agent --all` (Zenoh peer connecting to it), on a scenario made from
paper-1 with N vehicles parked around the stationary target and the sphere r_a scaled for
N. Each process is `bench.traced`: the same command line and the same product classes, as
subclasses that only note times on the host clock every process shares (`time.time()`); the
path measured is the product's own (real MAVLink over TCP, real Zenoh, real tracker).

What is measured. When every agent reports `flying` and AIRBORNE s more have passed (the
climb to the sphere, where the cameras see the target), a WINDOW s window opens; TAIL s
after it each process is asked (SIGUSR1) for its notes, agents first. For every camera
report the emulator writes in the window (CAMERA_TRACKING_GEO_STATUS of vehicle i, 5 Hz per
camera, all cameras in the same physics tick):

    t0  emulator writes the report to vehicle i's socket
    t1  agent i has parsed it and publishes the Observation (matched on vehicle, lat, lon;
        two reports of a vehicle at the same lat, lon are left out, and counted)
    t2  the ground station has fused it (matched on observer and the Observation's seq)
    t3  the ground station publishes the first formation command computed after that fusion
        (it steps on every observation it receives, so this is usually the next step)
    t4  agent j has accepted that very command (a hop left out if it only got a newer one)
    t5  agent j queues the first setpoint computed from that command or a newer one
    t6  the emulator has parsed that setpoint from vehicle j's socket (matched by its rank
        among the setpoints agent j's outbox accepted: TCP keeps their order; checked by
        their velocity, equal on both sides)

Latency = t6 - t0, for every (report, vehicle j) pair: "any" over all pairs, "own" for
j = i, and "all N" (the last of the N vehicles to have a setpoint reflecting the report).
The hops (median and p95 over the pairs) show where the time goes and where its tail is.
CPU % of one core per process over the window comes from /proc/PID/stat, and each
process's garbage collections in it (how many, their pauses) from its own `gc.callbacks`.
The raw transports are measured in the same run between two fresh processes, one message
every 10 ms: Zenoh publish -> subscriber callback (peer mode, explicit endpoints,
150-byte payload) and a pymavlink MAVLink hop (SYSTEM_TIME, `recv_match` as the agent
reads) over UDP and over TCP. "floor" is the sum of the raw p50 hops the path crosses:
2 MAVLink (TCP) + 2 Zenoh; the ratio is e2e p50 / floor.
"""

from __future__ import annotations

import argparse
import os
import signal
import struct
import sys
import tempfile
import time
import warnings
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
import zenoh
from pymavlink import mavutil

from bench.common import Children, CpuWindow, machine_line, percentiles, write_scenario
from vehicle_link.bus.zenoh_io import BusConfig
from vehicle_link.loopback import free_port, free_port_block, zenoh_endpoint
from vehicle_link.mission.loader import load_scenario

SIZES = (5, 20, 50)
WINDOW = 8.0  # s
AIRBORNE = 5.0  # s after every agent flies
FLYING_TIMEOUT = 30.0  # s; then the window opens with the agents that fly
TAIL = 2.0  # s after the window for its last reports' setpoints, before the notes are read
RAW_COUNT, RAW_PERIOD = 300, 0.01  # messages, s between them
RAW_KEY = "bench/raw"
IDLE = 2.0  # s without a message after the first: the raw receiver is done
PAYLOAD = 150  # bytes, about an Observation


# --------------------------------------------------------------------------- the scenario


def scenario_file(n: int, folder: Path) -> Path:
    """paper-1 with n vehicles on a 2 m grid around the target and r_a = max(2, 0.6 √n) m."""
    target = load_scenario("paper-1").targets[0].position
    side = int(np.ceil(np.sqrt(n)))
    positions = [
        (target[0] + 2.0 * (k % side - side / 2), target[1] + 2.0 * (k // side - side / 2), 10.0)
        for k in range(n)
    ]
    r_a = round(max(2.0, 0.6 * float(np.sqrt(n))), 2)
    return write_scenario(folder, f"bench-latency-{n}", positions, laws={"r_a": r_a})


# --------------------------------------------------------------------------- the system


@dataclass
class SystemResult:
    n: int
    any: np.ndarray  # s, every (report, vehicle) pair
    own: np.ndarray
    all_n: np.ndarray
    hops: dict[str, tuple[float, float]]  # s, median and p95
    reports: int  # camera reports in the window
    matched: int  # of them, followed through to the ground station
    cpu: dict[str, float]
    gc: dict[str, str]  # process -> its garbage collections in the window
    checks: str


def run_system(n: int, folder: Path, rate: float | None) -> SystemResult:
    scenario = scenario_file(n, folder)
    base, endpoint = free_port_block(n, 10), zenoh_endpoint()
    traces = {name: folder / f"{name}-{n}.npz" for name in ("emulate", "gcs", "agent")}
    with Children(grace=5.0) as kids:  # the notes are read before the stop
        emu = kids.start(
            "emulate", "bench.traced", str(traces["emulate"]), "emulate", "--scenario",
            str(scenario), "--base-port", str(base), "--ready-delay", "1",
        )  # fmt: skip
        gcs = kids.start(
            "gcs", "bench.traced", str(traces["gcs"]), "gcs", "--mission", str(scenario),
            "--headless", "--zenoh-listen", endpoint,
        )  # fmt: skip
        if not emu.wait_log("emulating", 30.0):
            kids.check()
        agents = kids.start(
            "agent", "bench.traced", str(traces["agent"]), "agent", "--all", "--mission",
            str(scenario), "--base-port", str(base), "--zenoh-connect", endpoint,
            *(("--rate", str(rate)) if rate else ()),
        )  # fmt: skip
        started = time.monotonic()
        agents.wait_log("-> flying", FLYING_TIMEOUT, times=n)
        kids.check()
        flying = agents.log.read_text(errors="replace").count("-> flying")
        up = time.monotonic() - started
        time.sleep(AIRBORNE)
        kids.check()
        procs = {"emulate": emu, "gcs": gcs, "agents": agents}
        cpu = CpuWindow([c.proc.pid for c in procs.values()])
        cpu.start()
        t_start = time.time()
        time.sleep(WINDOW)
        t_end = time.time()
        percent = cpu.percent()
        kids.check()
        time.sleep(TAIL)
        for child in (agents, gcs, emu):  # the agents first: their setpoints reach the emulator
            notes = traces[child.name]
            notes.unlink(missing_ok=True)
            child.proc.send_signal(signal.SIGUSR1)
            wait_file(notes, 20.0)
        kids.stop()
    loaded = {name: _notes(path) for name, path in traces.items()}
    result = analyse(n, loaded, t_start, t_end)
    result.cpu = {name: percent[c.proc.pid] for name, c in procs.items()}
    result.gc = {
        name: collections(loaded[trace]["gc"], t_start, t_end)
        for name, trace in (("emulate", "emulate"), ("gcs", "gcs"), ("agents", "agent"))
    }
    result.checks = f"{flying}/{n} agents flying {up:.0f} s after start; {result.checks}"
    return result


def collections(rows: np.ndarray, t_start: float, t_end: float) -> str:
    """A process's garbage collections begun in [t_start, t_end) (rows: generation, t,
    pause s): how many (of them full), their total and longest pause (ms)."""
    rows = rows[(rows[:, 1] >= t_start) & (rows[:, 1] < t_end)]
    full = int(np.sum(rows[:, 0] == 2))
    pauses = rows[:, 2] * 1e3
    return f"{len(rows)} ({full} full), {pauses.sum():.1f} / {pauses.max(initial=0):.2f} ms"


def wait_file(path: Path, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists() and time.monotonic() < deadline:
        time.sleep(0.1)  # polling for the notes file


def _by_vehicle(rows: np.ndarray, column: int = 0) -> dict[int, np.ndarray]:
    ids = rows[:, column].astype(int)
    return {int(v): rows[ids == v] for v in np.unique(ids)}


#: Columns of each kind of note (bench.traced).
WIDTH = {"cam_tx": 4, "sp_rx": 4, "obs_tx": 5, "cmd_rx": 3, "sp_tx": 5, "errors": 3,
         "obs_rx": 4, "cmd_tx": 2, "gc": 3}  # fmt: skip


def _notes(path: Path) -> dict[str, np.ndarray]:
    """A process's notes by kind; kinds it never noted are empty (0, width) arrays."""
    loaded = dict(np.load(path)) if path.exists() else {}
    return {kind: loaded.get(kind, np.zeros((0, w))).reshape(-1, w) for kind, w in WIDTH.items()}


def analyse(
    n: int, t: dict[str, dict[str, np.ndarray]], t_start: float, t_end: float
) -> SystemResult:
    """Follow every camera report written in [t_start, t_end) to the setpoints it caused."""
    emu, gcs, agt = t["emulate"], t["gcs"], t["agent"]
    cam = emu["cam_tx"]
    # A report is known by (vehicle, lat, lon): two reports of one vehicle can share them
    # (degE7 steps of about 1 cm, noise of about 0.5 m, a target at rest), and then neither
    # can be told apart on the agent's side: such reports are left out, on both sides.
    key_count = Counter((int(i) + 1, int(lat), int(lon)) for i, lat, lon, _ in cam)
    key_count.update((int(v), int(lat), int(lon)) for v, lat, lon, _, _ in agt["obs_tx"])
    cam = cam[(cam[:, 3] >= t_start) & (cam[:, 3] < t_end)]
    sent = {(int(i) + 1, int(lat), int(lon)): t0 for i, lat, lon, t0 in cam}
    ambiguous = sum(key_count[key] > 2 for key in sent)  # once sent, once received
    agent_seq = {}
    for vid, lat, lon, seq, t1 in agt["obs_tx"]:
        key = (int(vid), int(lat), int(lon))
        if key in sent and key_count[key] == 2:
            agent_seq[(int(vid), int(seq))] = (sent[key], t1)
    fused = {(int(o), int(s)): (t2, int(c)) for o, s, t2, c in gcs["obs_rx"]}
    cmd_time = {int(s): t3 for s, t3 in gcs["cmd_tx"]}
    chain = [
        (vid, t0, t1, fused[key][0], cmd_time[fused[key][1]], fused[key][1])
        for key, (t0, t1) in agent_seq.items()
        if (vid := key[0]) and key in fused and fused[key][1] in cmd_time
    ]
    obs = np.array(chain, dtype=float).reshape(-1, 6)  # vid, t0, t1, t2, t3, command
    sp_tx, sp_rx = _by_vehicle(agt["sp_tx"]), _by_vehicle(emu["sp_rx"])
    cmd_rx: dict[int, dict[int, float]] = {}
    for vid, seq, t4 in agt["cmd_rx"]:
        cmd_rx.setdefault(int(vid), {})[int(seq)] = t4
    back = np.full((len(obs), n), np.nan)  # t6 per report and vehicle
    t4s, t5s = np.full_like(back, np.nan), np.full_like(back, np.nan)
    same_vx, pairs = 0, 0  # matched setpoints whose velocity agrees on both sides
    for j in range(1, n + 1):
        if j not in sp_tx or j - 1 not in sp_rx:
            continue
        tx = sp_tx[j][np.argsort(sp_tx[j][:, 1])]  # id, k, command, vx, t5
        rx = sp_rx[j - 1][np.argsort(sp_rx[j - 1][:, 1])]  # index, k, vx, t6
        reached = np.maximum.accumulate(tx[:, 2])
        idx = np.searchsorted(reached, obs[:, 5], side="left")
        ok = idx < len(tx)
        k = tx[idx[ok], 1].astype(int)
        arrived = k < len(rx)
        rows = np.flatnonzero(ok)[arrived]
        back[rows, j - 1] = rx[k[arrived], 3]
        t5s[rows, j - 1] = tx[idx[ok][arrived], 4]
        vx_tx, vx_rx = tx[idx[ok][arrived], 3].astype(np.float32), rx[k[arrived], 2]
        same_vx += int(np.sum(vx_tx == vx_rx))
        pairs += len(rows)
        table = cmd_rx.get(j, {})
        t4s[rows, j - 1] = [table.get(int(c), np.nan) for c in obs[rows, 5]]
    total = back - obs[:, 1:2]
    own = total[np.arange(len(obs)), obs[:, 0].astype(int) - 1] if len(obs) else np.zeros(0)
    complete = ~np.isnan(total).any(axis=1)
    with warnings.catch_warnings():  # no pairs at all: NaN medians
        warnings.simplefilter("ignore", RuntimeWarning)
        hops = {
            "emu->agent": obs[:, 2] - obs[:, 1],
            "agent->gcs": obs[:, 3] - obs[:, 2],
            "fuse->cmd": obs[:, 4] - obs[:, 3],
            "gcs->agent": t4s - obs[:, 4:5],
            "cmd->setpoint": t5s - t4s,
            "setpoint->emu": back - t5s,
        }
        spread = {k: tuple(np.nanpercentile(v, [50, 95])) for k, v in hops.items()}
    checks = (
        f"reports left out as ambiguous (a vehicle's two reports at one lat, lon) {ambiguous}; "
        f"setpoints matched by rank whose vx agrees on both sides {same_vx}/{pairs}; "
        f"agents' send errors (outbox full) {int(agt['errors'][:, 1].sum())}"
    )
    return SystemResult(
        n, total[~np.isnan(total)], own[~np.isnan(own)], total[complete].max(axis=1, initial=0),
        {k: (float(a), float(b)) for k, (a, b) in spread.items()}, len(cam), len(obs), {}, {},
        checks,
    )  # fmt: skip


# --------------------------------------------------------------------------- raw transports


def receive(kind: str, address: str, out: str) -> None:
    """Child side of a raw hop: note arrival - send time (s) of each message until RAW_COUNT
    have come or none for IDLE s after the first, save them to `out` (.npy) and exit."""
    latencies: list[float] = []
    if kind == "zenoh":
        session = zenoh.open(BusConfig(listen=(address,)).to_zenoh())

        def on_sample(sample: zenoh.Sample) -> None:
            now = time.time()
            latencies.append(now - struct.unpack_from("<d", sample.payload.to_bytes())[0])

        session.declare_subscriber(RAW_KEY, on_sample)
        print("ready", flush=True)
        seen, quiet_since = 0, time.monotonic()
        while len(latencies) < RAW_COUNT and not (seen and time.monotonic() - quiet_since > IDLE):
            time.sleep(0.05)  # the samples arrive on zenoh's threads
            if len(latencies) != seen:
                seen, quiet_since = len(latencies), time.monotonic()
    else:
        conn = mavutil.mavlink_connection(address, source_system=1)
        print("ready", flush=True)
        last = time.monotonic()
        while len(latencies) < RAW_COUNT and not (latencies and time.monotonic() - last > IDLE):
            msg = conn.recv_match(type="SYSTEM_TIME", blocking=True, timeout=0.2)
            if msg is not None:
                latencies.append(time.time() - msg.time_unix_usec * 1e-6)
                last = time.monotonic()
    np.save(f"{out}.partial.npy", np.array(latencies))
    os.replace(f"{out}.partial.npy", out)  # the parent never reads half a file
    sys.stdout.flush()
    os._exit(0)  # without closing the session: a benchmark child has nothing to flush


def raw_hop(kids: Children, kind: str, folder: Path) -> np.ndarray:
    """One raw hop's latencies (s): RAW_COUNT messages from here to a child process."""
    out = folder / f"raw-{kind}.npy"
    if kind == "zenoh":
        address = zenoh_endpoint()
    else:
        address = f"{'udpin' if kind == 'udp' else 'tcpin'}:127.0.0.1:{free_port()}"
    child = kids.start(f"raw-{kind}", "bench.latency", "--receive", kind, address, str(out))
    if not child.wait_log("ready", 30.0):
        kids.check()
    if kind == "zenoh":
        session = zenoh.open(BusConfig(connect=(address,)).to_zenoh())
        publisher = session.declare_publisher(RAW_KEY)
        deadline = time.monotonic() + 10.0
        status: Any = publisher  # the stubs type matching_status as a bool
        while not status.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.05)  # polling zenoh's matching status
        pad = bytes(PAYLOAD - 8)
        for _ in range(RAW_COUNT):
            publisher.put(struct.pack("<d", time.time()) + pad)
            time.sleep(RAW_PERIOD)
        time.sleep(0.3)
        status.undeclare()
        session.close()  # type: ignore[no-untyped-call]
    else:
        url = address.replace("udpin", "udpout").replace("tcpin", "tcp")
        conn = mavutil.mavlink_connection(url, source_system=250)
        for _ in range(RAW_COUNT):
            conn.mav.system_time_send(int(time.time() * 1e6), 0)
            time.sleep(RAW_PERIOD)
        time.sleep(0.3)
        conn.close()
    wait_file(out, 5.0 + IDLE)
    child.interrupt(5.0)
    if not out.exists():
        raise RuntimeError(f"raw {kind} receiver wrote nothing:\n{child.tail()}")
    return np.asarray(np.load(out))


# --------------------------------------------------------------------------- report


def main() -> None:
    if sys.argv[1:2] == ["--receive"]:
        receive(*sys.argv[2:5])
        return
    parser = argparse.ArgumentParser(description="observation -> setpoint latency")
    parser.add_argument("sizes", nargs="*", type=int, default=list(SIZES))
    parser.add_argument("--rate", type=float, help="agents' control rate, Hz")
    args = parser.parse_args()
    print(f"machine: {machine_line()}")
    print(f"agents' control rate: {f'{args.rate:g} Hz' if args.rate else 'the mission (50 Hz)'}")
    with tempfile.TemporaryDirectory(prefix="bench-latency-") as tmp:
        folder = Path(tmp)
        with Children() as kids:
            raw = {kind: raw_hop(kids, kind, folder) for kind in ("zenoh", "udp", "tcp")}
        print(f"raw hops between two processes ({RAW_COUNT} messages each), ms")
        print(f"{'hop':>16} {'p50':>7} {'p95':>7} {'p99':>7}")
        hops = {"zenoh": "Zenoh pub->sub", "udp": "MAVLink UDP", "tcp": "MAVLink TCP"}
        for kind, name in hops.items():
            print(f"{name:>16} {percentiles(raw[kind])}")
        floor = 2 * float(np.median(raw["tcp"])) + 2 * float(np.median(raw["zenoh"]))
        print(f"floor (2 MAVLink TCP + 2 Zenoh p50): {floor * 1e3:.2f} ms")
        results = [run_system(n, folder, args.rate) for n in args.sizes]
    print(
        f"\nreport -> setpoint back at the emulator, ms ({WINDOW:g} s window; any: every "
        "(report, vehicle) pair; own: the observing vehicle; all N: the last vehicle)"
    )
    print(
        f"{'N':>3} {'reports':>7} {'matched':>7} {'any p50':>7} {'p95':>7} {'p99':>7} "
        f"{'own p50':>7} {'p95':>7} {'p99':>7} {'allN p50':>8} {'p95':>7} {'p99':>7} "
        f"{'x floor':>7}"
    )
    for r in results:
        ratio = float(np.median(r.any)) / floor if len(r.any) else float("nan")
        print(
            f"{r.n:>3} {r.reports:>7} {r.matched:>7} {percentiles(r.any)} {percentiles(r.own)}"
            f"  {percentiles(r.all_n)} {ratio:7.1f}"
        )
    print("\nhops (median / p95, ms) and CPU % of one core per process over the window")
    names = list(results[0].hops) if results else []
    print(f"{'N':>3} " + " ".join(f"{h:>13}" for h in names) + "  emulate   gcs agents")
    for r in results:
        medians = " ".join(f"{r.hops[h][0] * 1e3:6.2f}/{r.hops[h][1] * 1e3:<6.2f}" for h in names)
        c = r.cpu
        print(f"{r.n:>3} {medians}  {c['emulate']:7.1f} {c['gcs']:5.1f} {c['agents']:6.1f}")
    print("\ngarbage collections in the window: count (full), total / longest pause")
    for r in results:
        print(f"N={r.n}: " + "; ".join(f"{name} {text}" for name, text in r.gc.items()))
    for r in results:
        print(f"N={r.n}: {r.checks}")


if __name__ == "__main__":
    main()
