"""A vehicle that answers its velocity setpoints late (`[vehicle] response_delay`): the
gains fitted to it, the centre's velocity fed forward, the simulated vehicle's dead time,
the preflight's word on it, and the SITL profile written into a mission's copy."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gcs.metrics import compute_metrics
from gcs.simulate import SimOptions, simulate
from sim_vehicle.dynamics import DelayLine
from vehicle_link.laws.formation import (
    LOOP_DELAY_LIMIT,
    FormationGains,
    coulomb_repulsion,
    delay_limited_gains,
    sphere_attraction,
)
from vehicle_link.laws.guidance import motion_ahead
from vehicle_link.mission.loader import (
    load_scenario,
    parse_scenario,
    scenario_source,
    with_vehicle_defaults,
)
from vehicle_link.mission.preflight import check_vehicle_response

PAPER = FormationGains(r_a=2.0, k_s=5.0, k_r=5.0, saturation=3.0)


def test_gains_are_scaled_to_the_delay_and_left_alone_without_one() -> None:
    assert delay_limited_gains(PAPER, 0.02, 0.0) == PAPER  # K·T = 40 · 0.02 = 0.8 <= 1
    fitted = delay_limited_gains(PAPER, 0.02, 0.5)
    alpha = LOOP_DELAY_LIMIT / (40.0 * (0.02 + 1.0))
    assert fitted.k_s == pytest.approx(5.0 * alpha) and fitted.k_r == pytest.approx(5.0 * alpha)
    assert (fitted.r_a, fitted.saturation) == (PAPER.r_a, PAPER.saturation)
    K = 2.0 * fitted.k_s * fitted.r_a**2
    assert pytest.approx(LOOP_DELAY_LIMIT) == K * (0.02 + 2 * 0.5)


def test_fitted_gains_keep_the_formation() -> None:
    """F_s + F_r scales by the same factor: its zeros (the formation) are the same."""
    rng = np.random.default_rng(3)
    p, p_c = rng.normal(0.0, 2.0, (5, 3)), np.zeros(3)
    fitted = delay_limited_gains(PAPER, 0.02, 0.5)
    force = [
        sphere_attraction(p, p_c, g.r_a, g.k_s) + coulomb_repulsion(p, g.k_r)
        for g in (PAPER, fitted)
    ]
    np.testing.assert_allclose(force[1], force[0] * (fitted.k_s / PAPER.k_s))


def test_the_motion_ahead_and_the_delay_line() -> None:
    """An orbit at 1.5 m/s of radius 1.5 m turns at 1 rad/s: 0.5 s ahead, velocity and
    centripetal acceleration are turned by 0.5 rad; a climb goes on at its acceleration."""
    v, a = np.array([1.5, 0.0, 0.2]), np.array([0.0, 1.5, 0.1])
    v_ahead, a_ahead = motion_ahead(v, a, 0.5)
    np.testing.assert_allclose(v_ahead, [1.5 * np.cos(0.5), 1.5 * np.sin(0.5), 0.25])
    np.testing.assert_allclose(a_ahead, [-1.5 * np.sin(0.5), 1.5 * np.cos(0.5), 0.1])
    np.testing.assert_allclose(motion_ahead(np.zeros(3), a, 0.5)[1], a)  # no turn at rest
    line: DelayLine[int] = DelayLine(2)
    assert [line.push(k) for k in range(5)] == [0, 0, 0, 1, 2]
    assert [DelayLine[int](0).push(k) for k in range(3)] == [0, 1, 2]
    with pytest.raises(ValueError, match="steps"):
        DelayLine[int](-1)


def test_a_mission_states_its_vehicle_response() -> None:
    paper = load_scenario("paper-1")
    assert paper.vehicle.response_delay is None and paper.flown_gains() == paper.laws
    assert check_vehicle_response(paper) == []
    text = with_vehicle_defaults(scenario_source("paper-1")[0], {"response_delay": 0.5})
    sitl = parse_scenario(text, "paper-1 on SITL")
    assert sitl.vehicle.response_delay == 0.5
    assert sitl.flown_gains() == delay_limited_gains(paper.laws, 0.02, 0.5)
    (finding,) = check_vehicle_response(sitl)
    assert finding.key == "vehicle.response_delay" and "0.5 s late" in finding.message
    assert with_vehicle_defaults(text, {"response_delay": 0.9}) == text  # the mission's own
    with pytest.raises(ValueError, match="response_delay"):
        replace(paper.vehicle, response_delay=-0.1)


def test_a_late_vehicle_flies_the_fitted_formation_in_simulation() -> None:
    """paper-1 on a vehicle of 0.5 s dead time: the fitted gains and the lead keep the
    formation on its sphere and apart (the paper's gains on that late vehicle ring: see the SITL tier),
    converging more slowly: the last 60 s of 120 s."""
    late = {"response_delay": 0.5, "tracking_lag": 0.5}  # a pure dead time lags it all
    text = with_vehicle_defaults(scenario_source("paper-1")[0], late)
    scenario = parse_scenario(text, "paper-1 late")
    traj = simulate(scenario, SimOptions(duration=120.0))
    m = compute_metrics(traj, scenario.metrics)
    assert m["last_sphere_radius_error_mean"] < 0.05
    assert m["last_thomson_energy_ratio_mean"] < 1.05
    assert m["min_separation"] > scenario.envelope.min_separation
