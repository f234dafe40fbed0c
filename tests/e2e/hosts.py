"""The swarm spread over hosts, for end-to-end tests: network namespaces stand for the
ground-station machine, the router machine and two companion computers, each wired to the
router by its own veth link. Each companion computer runs its own `swarm emulate` for its
two vehicles of paper-1 on its own loopback (MAVLink never leaves the host) and `swarm agent
--all` for them; the agents, the ground station and a bus watcher are Zenoh clients of
`swarm router`."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tests.e2e.bus_watch import Watch
from tests.netns import Host, Link, Network, unavailable
from tests.procs import Child, Group, processes, swarm
from vehicle_link.flight_log import read_jsonl

MISSION = "paper-1"
PORT = 7447
#: (first vehicle index, count) on each companion computer.
SHARES = ((0, 2), (2, 2))


@dataclass(frozen=True)
class Swarm:
    net: Network
    hosts: dict[str, Host]
    links: dict[str, Link]  # companion/gcs host name -> its link to the router
    children: Group
    agents: dict[str, Child]  # host name -> its agent process
    watch: Watch
    impairment: str  # how the bus links are impaired: "none", "tc netem" or "lossy wire"


def router_endpoint(link: Link) -> str:
    return f"tcp/{link.ip(link.a)}:{PORT}"


@contextmanager
def across_hosts(
    folder: Path, impair: tuple[float, float] | None = None, zenoh_config: Path | None = None
) -> Iterator[Swarm]:
    """Start the whole swarm; `impair` (loss 0..1, delay s) degrades what each host sends
    towards the router, so that every bus message crosses one impaired hop (host -> router
    -> host: the second hop is clean), with `tc netem` where the kernel has it, else through
    a `LossyWire`; the router, agents and ground station read `zenoh_config` if given.
    Companion computer NAME writes its vehicles' ground truth to folder/NAME-truth.jsonl.
    Every process, namespace and link is gone when the block exits, even on failure."""
    how = "none" if impair is None else "tc netem" if unavailable("netem") is None else "lossy wire"
    with Network() as net, processes() as children:
        router = net.host("router")
        names = ("gcs", *(f"cc{i + 1}" for i in range(len(SHARES))))
        hosts = {"router": router, **{name: net.host(name) for name in names}}
        links = {}
        for name in names:
            if impair is not None and how == "lossy wire":
                links[name] = net.lossy_link(router, hosts[name], *impair, hosts[name])
            else:
                links[name] = net.link(router, hosts[name])
                if impair is not None:
                    links[name].netem(*impair, hosts[name])
        config = ("--zenoh-config", str(zenoh_config)) if zenoh_config else ()
        children.start(router.exec(swarm("router", "--listen", f"tcp/0.0.0.0:{PORT}", *config)))
        children[-1].wait_for_match("routing", timeout=30)
        client = ("--zenoh-mode", "client", *config)
        agents = {}
        for name, (first, count) in zip(names[1:], SHARES, strict=True):
            host, share = hosts[name], ("--first", str(first), "--count", str(count))
            children.start(host.exec(swarm(
                "emulate", "--scenario", MISSION, *share, "--seed", str(first),
                "--truth-log", str(folder / f"{name}-truth.jsonl"),
            )))  # fmt: skip
            agents[name] = children.start(host.exec(swarm(
                "agent", "--all", "--mission", MISSION, *share,
                *client, "--zenoh-connect", router_endpoint(links[name]),
            )))  # fmt: skip
        gcs, endpoint = hosts["gcs"], router_endpoint(links["gcs"])
        children.start(gcs.exec(swarm(
            "gcs", "--mission", MISSION, "--headless", *client, "--zenoh-connect", endpoint,
        )))  # fmt: skip
        watcher = children.start(
            gcs.exec([sys.executable, "-m", "tests.e2e.bus_watch", MISSION, endpoint])
        )
        watcher.wait_for_match("watching", timeout=30)
        yield Swarm(net, hosts, links, children, agents, Watch(watcher), how)


def _at(frames: list[dict[str, Any]], t: np.ndarray) -> np.ndarray:
    """Vehicle positions (len(t), n, 2) in the mission frame, interpolated at times t."""
    times = np.array([f["utc"] for f in frames])
    p = np.array([f["vehicles"] for f in frames])[:, :, :2]
    columns = [[np.interp(t, times, p[:, i, k]) for k in (0, 1)] for i in range(p.shape[1])]
    return np.array(columns).transpose(2, 0, 1)


def true_orbit(folder: Path, t0: float, t1: float) -> np.ndarray:
    """Horizontal distance (m) from the true centroid of every vehicle of every companion
    computer to the true target, from their emulators' ground truth, at the first host's
    frames with bus-clock time in [t0, t1] (the other hosts' positions interpolated)."""
    logs = [
        [f for f in read_jsonl(folder / f"cc{i + 1}-truth.jsonl")[0] if "utc" in f]
        for i in range(len(SHARES))
    ]
    frames = [f for f in logs[0] if t0 <= f["utc"] <= t1]
    t = np.array([f["utc"] for f in frames])
    centroid = np.concatenate([_at(log, t) for log in logs], axis=1).mean(axis=1)
    target = np.array([f["targets"][0][:2] for f in frames])
    return np.asarray(np.hypot(*(centroid - target).T))
