"""`swarm agent` options reach the agents' configurations: --neighbour-max-age, for one agent
and for `--all`, validated on the command line."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.cli import build_parser, main
from vehicle_link.agent import AgentConfig
from vehicle_link.agent_command import agents_of
from vehicle_link.bus.schema import FormationCommand, VehicleState
from vehicle_link.control import ControlParams, OwnState, formation_setpoint
from vehicle_link.mission.loader import load_scenario

SCENARIO = load_scenario("paper-1")
ONE = ("--mission", "paper-1", "--mavlink", "tcp:127.0.0.1:5760")


def _configs(*argv: str) -> list[AgentConfig]:
    return [
        config for config, _ in agents_of(build_parser().parse_args(["agent", *argv]), SCENARIO)
    ]


def test_the_neighbour_max_age_reaches_one_agent_and_every_agent_of_all() -> None:
    assert [c.control.max_age for c in _configs(*ONE)] == [ControlParams.max_age]
    assert [c.control.max_age for c in _configs(*ONE, "--neighbour-max-age", "0.3")] == [0.3]
    fleet = _configs("--all", "--mission", "paper-1", "--neighbour-max-age", "2.5")
    assert len(fleet) == SCENARIO.n_vehicles
    assert {c.control.max_age for c in fleet} == {2.5}


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf"])
def test_a_neighbour_max_age_that_is_not_positive_is_refused_in_one_line(
    value: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["agent", *ONE, "--neighbour-max-age", value]) == 2
    err = capsys.readouterr().err
    assert err.startswith("swarm: error: --neighbour-max-age: must be > 0 s")
    assert err.count("\n") == 1


def test_a_neighbour_older_than_the_configured_age_is_ignored() -> None:
    """A neighbour 0.4 m away (repulsion), its state 0.5 s old: the default age (1 s) takes
    it in, --neighbour-max-age 0.3 ignores it (the setpoint is the one without neighbours)."""
    command = FormationCommand(
        t=100.0, seq=1, centre=(0.0, 0.0, 10.0), v_c=(0.0, 0.0, 0.0), a_c=(0.0, 0.0, 0.0),
        members=(1, 2), r_a=2.0, k_s=1.0, k_r=5.0, saturation=3.0,
    )  # fmt: skip
    own = OwnState(id=1, t=100.0, p=(2.0, 0.0, 10.0), v=(0.0, 0.0, 0.0))
    neighbour = VehicleState(
        id=2, t=99.5, seq=1, p=(2.0, 0.4, 10.0), v=(0.0, 0.0, 0.0),
        autopilot="px4", mode="OFFBOARD", armed=True, status="flying",
    )  # fmt: skip
    turn = np.zeros((1, 0), dtype=np.int8)

    def setpoint(control: ControlParams, neighbours: dict[int, VehicleState]) -> np.ndarray:
        return np.asarray(formation_setpoint(own, command, neighbours, control, turn).v[0])

    default = _configs(*ONE)[0].control
    short = _configs(*ONE, "--neighbour-max-age", "0.3")[0].control
    alone = setpoint(default, {})
    assert np.linalg.norm(setpoint(default, {2: neighbour}) - alone) > 0.1  # repelled
    np.testing.assert_array_equal(setpoint(short, {2: neighbour}), alone)
