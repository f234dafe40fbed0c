"""The `swarm` command line: scenarios listing, a real `swarm sim` run, bad input -> exit 2."""

from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gcs import cli
from gcs.cli import main
from gcs.trajectories import Trajectory
from vehicle_link.loopback import free_port

CONTRACT = {
    "orbit_radius_error_mean",
    "orbit_radius_error_max",
    "sphere_radius_error_max",
    "thomson_energy_ratio",
    "min_separation",
    "min_obstacle_clearance",
    "setpoint_clips",
    "settle_time",
    "n_vehicles",
    "scenario",
}


def _swarm(*args: str) -> subprocess.CompletedProcess[str]:
    """Run the command line in a child process, as a user would."""
    return subprocess.run(
        [sys.executable, "-m", "gcs.cli", *args],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def test_scenarios_lists_the_builtins(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for name in ("paper-1", "paper-2", "paper-3", "paper-4"):
        assert name in out


def test_sim_writes_metrics_trajectories_and_figure(tmp_path: Path) -> None:
    out = tmp_path / "run"
    result = _swarm("sim", "paper-3", "--duration", "4", "--dt", "0.01", "--out", str(out))
    assert result.returncode == 0, result.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics.keys() >= CONTRACT
    assert metrics == json.loads(result.stdout)
    assert metrics["scenario"] == "paper-3" and metrics["n_vehicles"] == 5
    assert metrics["min_obstacle_clearance"] is not None
    traj = Trajectory.load(out / "trajectories.npz")
    assert traj.p.shape == (traj.t.size, 5, 3)
    assert traj.t[-1] == pytest.approx(4.0)
    assert np.all(np.isfinite(traj.p))
    assert (out / "figure.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_sim_without_obstacles_reports_null_clearance(tmp_path: Path) -> None:
    assert main(["sim", "paper-1", "--duration", "1", "--out", str(tmp_path)]) == 0
    assert json.loads((tmp_path / "metrics.json").read_text())["min_obstacle_clearance"] is None


def test_bad_scenario_is_one_line_and_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    from importlib import resources

    text = resources.files("vehicle_link.mission").joinpath("scenarios", "paper-1.toml")
    bad.write_text(text.read_text().replace("r_a = 2.0", "r_a = -1.0"))
    result = _swarm("sim", str(bad), "--out", str(tmp_path / "out"))
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert str(bad) in lines[0] and "laws.r_a" in lines[0] and "must be" in lines[0]
    assert not (tmp_path / "out").exists()


def test_bad_option_is_exit_2(tmp_path: Path) -> None:
    result = _swarm("sim", "paper-1", "--dt", "-0.1", "--out", str(tmp_path))
    assert result.returncode == 2
    assert "--dt" in result.stderr and "> 0" in result.stderr
    assert _swarm("sim", "no-such-scenario").returncode == 2


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["emulate", "--param", "NO_SUCH=1"], "ardupilot has no parameter 'NO_SUCH'"),
        (["emulate", "--flavour", "px4", "--param", "COM_OF_LOSS_T=x"], "finite number"),
        (["emulate", "--param", "GUID_TIMEOUT=nan"], "finite number"),
        (["response", "--mission", "paper-1", "--mavlink", "tcp:127.0.0.1:1", "--speed", "0"],
         "--speed: must be a finite number > 0"),
        (["response", "--mission", "paper-1", "--mavlink", "tcp:127.0.0.1:1",
          "--altitude", "500"], "--altitude: 500 m is outside paper-1's altitude band"),
        (["response", "--mission", "paper-1", "--mavlink", "nonsense://x"], "--"),
        (["emulate", "--scenario", "paper-1", "--count", "-1"], "--count: must be >= 1, got -1"),
        (["emulate", "--scenario", "paper-1", "--count", "0"], "--count: must be >= 1, got 0"),
        (["emulate", "--scenario", "paper-1", "--count", "9"],
         "--first 0 --count 9: the vehicles must be within paper-1's 4 (0..3)"),
        (["emulate", "--base-port", "70000"], "--base-port: a port is 1..65535, got 70000"),
        (["emulate", "--scenario", "paper-1", "--base-port", "65530"],
         "--base-port: 65530 leaves no room for 4 vehicles (their ports go up to 65560)"),
        (["emulate", "--seed", "-1"], "--seed: must be a finite number >= 0"),
        (["sim", "paper-1", "--seed", "-1"], "--seed: must be a finite number >= 0"),
        (["up", "paper-1", "--seed", "-1"], "--seed: must be a finite number >= 0"),
        (["up", "paper-1", "--speedup", "0"], "--speedup: must be a finite number > 0, got 0"),
        (["up", "paper-1", "--agent-processes", "0"], "--agent-processes: must be >= 1, got 0"),
        (["up", "paper-1", "--agent-processes", "5"],
         "--agent-processes: 5 processes for 4 vehicles (1..4)"),
        (["up", "paper-1", "--speedup", "2", "--vehicles", "px4-sitl"],
         "--speedup: flies emulator or ardupilot-sitl only (PX4 SIH keeps its own pace)"),
        (["gcs", "--mission", "paper-1", "--speedup", "nan"],
         "--speedup: must be a finite number > 0, got nan"),
        (["agent", "--mission", "paper-1", "--mavlink", "tcp:127.0.0.1:1", "--speedup", "2",
          "--clock-epoch", "-5"], "--clock-epoch: must be a UTC time >= 0 s, got -5"),
    ],
)  # fmt: skip
def test_bad_options_of_emulate_response_sim_and_up_are_one_line(
    argv: list[str], says: str
) -> None:
    result = _swarm(*argv)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and says in lines[0], result.stderr


@pytest.mark.parametrize(
    "argv", [["agent", "--mavlink", "tcp:127.0.0.1:5760"], ["agent", "--all"], ["gcs"]]
)
def test_the_agent_and_the_ground_station_never_assume_a_mission(argv: list[str]) -> None:
    """A forgotten --mission must not fly a built-in scenario's geofence on a vehicle."""
    result = _swarm(*argv)
    assert result.returncode == 2
    assert "the following arguments are required: --mission" in result.stderr


def test_a_bus_endpoint_that_does_not_open_is_one_line(tmp_path: Path) -> None:
    def station(endpoint: str) -> subprocess.CompletedProcess[str]:
        return _swarm("gcs", "--mission", "paper-1", "--headless", "--zenoh-listen", endpoint)

    port = free_port()
    with socket.create_server(("127.0.0.1", port)):  # busy
        busy = station(f"tcp/127.0.0.1:{port}")
    invalid = station("tcp/127.0.0.1:99999")
    soon = tmp_path / "zenoh.json5"  # a client that waits 1 s for its endpoint, not 30
    soon.write_text('{"mode": "client", "connect": {"timeout_ms": 1000}}', encoding="utf-8")
    nobody = _swarm(
        "agent", "--mission", "paper-1", "--mavlink", "tcp:127.0.0.1:1",
        "--zenoh-connect", f"tcp/127.0.0.1:{free_port()}", "--zenoh-config", str(soon),
    )  # fmt: skip
    for result, says in (
        (busy, f"--zenoh-listen: tcp/127.0.0.1:{port}: "),
        (invalid, "--zenoh-listen: tcp/127.0.0.1:99999: invalid port value"),
        (nobody, "--zenoh-connect: tcp/127.0.0.1:"),
    ):
        assert result.returncode == 2, result.stderr
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"swarm: error: {says}"), result.stderr
        assert ".rs:" not in lines[0]  # no source location of Zenoh's own
    assert "Address already in use" in busy.stderr
    assert "nothing answered there (is the ground station or router listening on it?)" in (
        nobody.stderr
    )


def test_version() -> None:
    result = _swarm("--version")
    assert result.returncode == 0 and re.fullmatch(r"swarm \d+\.\d+\.\d+\n", result.stdout)


def _imported_by(argv: list[str], names: tuple[str, ...]) -> list[str]:
    """Which of `names` are imported after `main(argv)` (argparse exits after --help)."""
    probe = (
        "import sys\nfrom gcs.cli import main\n"
        f"try:\n    main({argv!r})\nexcept SystemExit:\n    pass\n"
        f"print(','.join(m for m in {names!r} if m in sys.modules), file=sys.stderr)"
    )
    done = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=60, check=False
    )
    assert done.returncode == 0, done.stderr
    return [m for m in done.stderr.strip().split(",") if m]


def test_help_imports_no_subcommand() -> None:
    modules = ("numpy", "pymavlink", "zenoh", "rich", "vehicle_link.mission.loader")
    assert _imported_by(["--help"], modules) == []


@pytest.mark.parametrize("command", sorted(cli.COMMANDS))
def test_no_command_loads_the_heavy_libraries_to_read_its_options(command: str) -> None:
    """A subcommand's options, and so its one-line error for a bad one, come without
    matplotlib, scipy or the tracker (about 1 s of imports): they load to run, not to parse."""
    heavy = ("matplotlib", "scipy", "estimator", "filterpy", "gcs.figures", "gcs.station")
    assert _imported_by([command, "--help"], heavy) == []
