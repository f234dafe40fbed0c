"""`swarm up --agent-processes K`: the mission's vehicles shared among K `swarm agent --all`
processes, each hosting consecutive vehicles from its first one's port."""

from __future__ import annotations

from pathlib import Path

import pytest

from gcs.up import UpOptions, agent_shares, child_commands
from vehicle_link.layouts import LAYOUTS
from vehicle_link.mission.loader import load_scenario


@pytest.mark.parametrize("n", [1, 2, 4, 7, 100])
def test_the_shares_cover_every_vehicle_once_and_differ_by_at_most_one(n: int) -> None:
    for k in range(1, n + 1):
        shares = agent_shares(n, k)
        assert len(shares) == k
        hosted = [first + i for first, count in shares for i in range(count)]
        assert hosted == list(range(n))
        sizes = [count for _, count in shares]
        assert max(sizes) - min(sizes) <= 1


def test_more_processes_than_vehicles_is_refused() -> None:
    with pytest.raises(ValueError, match=r"^agent-processes: 5 processes for 4 vehicles"):
        agent_shares(4, 5)
    with pytest.raises(ValueError, match=r"^agent-processes: must be >= 1, got 0"):
        UpOptions("paper-1", agent_processes=0)
    with pytest.raises(ValueError, match=r"^agent-processes: 5 processes for 4 vehicles"):
        UpOptions("paper-1", agent_processes=5)  # refused before anything starts
    assert UpOptions("paper-1", count=7, agent_processes=7).agents_for(7) == 7  # the scaled 7


@pytest.mark.parametrize("vehicles", ["emulator", "px4-sitl"])
def test_each_agents_process_hosts_its_share_from_its_first_vehicles_port(
    vehicles: str, tmp_path: Path
) -> None:
    scenario = load_scenario("paper-1")  # four vehicles
    options = UpOptions("paper-1", vehicles=vehicles, flavour="px4", agent_processes=3)
    base = 24540
    commands = child_commands(scenario, tmp_path, options, base, "tcp/127.0.0.1:7447")
    agents = {name: argv for name, argv in commands.items() if name.startswith("agents")}
    assert list(agents) == ["agents-1", "agents-2", "agents-3"]
    stride = LAYOUTS["px4"].stride
    for (name, argv), (first, count) in zip(agents.items(), [(0, 2), (2, 1), (3, 1)], strict=True):
        value = {option: argv[argv.index(option) + 1] for option in ("--first", "--count")}
        assert value == {"--first": str(first), "--count": str(count)}, name
        assert argv.count("--base-port") == 1, name
        assert argv[argv.index("--base-port") + 1] == str(base + stride * first), name


@pytest.mark.parametrize(("vehicles", "names"), [
    ("emulator", ["agents"]),
    ("px4-sitl", ["agents-1", "agents-2", "agents-3", "agents-4"]),
])  # fmt: skip
def test_by_default_one_process_hosts_the_emulated_vehicles_and_one_each_sitl_vehicle(
    vehicles: str, names: list[str], tmp_path: Path
) -> None:
    scenario = load_scenario("paper-1")
    options = UpOptions("paper-1", vehicles=vehicles)
    commands = child_commands(scenario, tmp_path, options, 14540, "tcp/127.0.0.1:7447")
    assert [name for name in commands if name.startswith("agents")] == names
    if names == ["agents"]:
        assert "--first" not in commands["agents"]
