"""The agents of one process stepped together (`fleet_setpoints`, what the stepper of
`swarm agent --all` computes each tick): every hosted agent's row of one whole-swarm law
step equals the setpoint it computes alone (`formation_setpoint`) from the same states,
for members, the leader's followers, a drone outside the formation, a staging one and one
avoiding an obstacle; stale neighbours count for neither."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tests.agent.test_control import PARAMS, _command, _state
from vehicle_link.control import (
    FleetRow,
    OwnState,
    fleet_setpoints,
    formation_setpoint,
    row_centre,
)

NOW = 10.2


def _fleet(command_changes: dict[str, object], staging: dict[int, np.ndarray]) -> None:
    rng = np.random.default_rng(7)
    command = _command(**command_changes)
    hosted = (1, 2, 3, 4, 7)
    owns = {}
    for vid in hosted:
        p, v = np.add(rng.uniform(-3, 3, 3), (0, 0, 10)), rng.normal(0, 1, 3)
        owns[vid] = OwnState(vid, NOW, (p[0], p[1], p[2]), (v[0], v[1], v[2]))
    states = {vid: _state(vid, NOW, own.p, own.v) for vid, own in owns.items()}
    states[5] = _state(5, NOW - 0.1, (1.0, -1.0, 10.5), (0.3, 0.0, 0.0))  # another process's
    states[6] = _state(6, NOW - 5.0, (0.1, 0.1, 10.0))  # stale: left out by both
    params = {vid: replace(PARAMS, station=(float(vid), 0.0, 10.0)) for vid in hosted}
    turn = np.zeros((1, len(command.obstacles)), dtype=np.int8)
    rows = [
        FleetRow(own, row_centre(own, command, states, params[vid], staging.get(vid)), turn)
        for vid, own in owns.items()
    ]
    out, p, _ = fleet_setpoints(rows, command, states, PARAMS)
    assert p.shape == (len(hosted) + 1, 3)  # the hosted drones, then vehicle 5
    np.testing.assert_array_equal(p[: len(hosted)], [own.p for own in owns.values()])
    for n, (vid, own) in enumerate(owns.items()):
        alone = formation_setpoint(own, command, states, params[vid], turn, staging.get(vid))
        for name in ("v", "a", "v_formation"):
            mine, its = getattr(out, name)[n], getattr(alone, name)[0]
            np.testing.assert_allclose(mine, its, rtol=1e-12, atol=1e-12, err_msg=f"{name}, {vid}")
        for name in ("turn", "clipped", "steered"):
            np.testing.assert_array_equal(getattr(out, name)[n], getattr(alone, name)[0])


@pytest.mark.parametrize(
    ("changes", "staging"),
    [
        ({}, {}),  # members 1-4, vehicle 7 outside the formation
        ({"leader": 2}, {}),  # a leader flies the centre, the others follow its state
        ({}, {3: np.array([[0.4, -0.2, 0.0]])}),  # vehicle 3 still staging
        ({"obstacles": ((1.0, 0.0, 10.0, 0.5, 0.5, 5.0),)}, {}),  # an obstacle in the middle
        ({"members": (1, 2, 3, 4, 5, 7), "v_c": (3.0, 0.0, 0.0)}, {}),  # fast, all members
    ],
)
def test_one_whole_swarm_step_gives_each_agent_its_own_setpoint(
    changes: dict[str, object], staging: dict[int, np.ndarray]
) -> None:
    _fleet(changes, staging)


def test_one_agent_alone_is_its_row_over_its_fresh_neighbours_extrapolated() -> None:
    own = OwnState(1, NOW, (0.0, 0.0, 10.0), (0.0, 0.0, 0.0))
    states = {2: _state(2, NOW - 0.2, (0.9, 0.0, 10.0), (-2.0, 0.0, 0.0))}
    command = _command()
    row = FleetRow(own, row_centre(own, command, states, PARAMS), np.zeros((1, 0), np.int8))
    out, p, u = fleet_setpoints([row], command, states, PARAMS)
    assert out.v.shape == (1, 3)
    np.testing.assert_allclose(p, [[0.0, 0.0, 10.0], [0.5, 0.0, 10.0]])  # 2 extrapolated
    np.testing.assert_allclose(u[1], (-2.0, 0.0, 0.0))
