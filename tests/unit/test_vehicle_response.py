"""A vehicle that answers its velocity setpoints late (`[vehicle] response_delay`): the
gains fitted to it, the centre's velocity fed forward, the simulated vehicle's dead time,
the preflight's word on it, and the SITL profile written into a mission's copy."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest

from gcs.metrics import compute_metrics
from gcs.simulate import SimOptions, simulate
from sim_vehicle.dynamics import Array, DelayLine
from sim_vehicle.dynamics import step as vehicle_step
from sim_vehicle.fleet import Fleet
from vehicle_link.errors import FileError
from vehicle_link.laws.formation import (
    LOOP_DELAY_LIMIT,
    FormationGains,
    coulomb_repulsion,
    delay_limited_gains,
    scale_radial,
    sphere_attraction,
)
from vehicle_link.laws.guidance import motion_ahead
from vehicle_link.mission.loader import (
    load_scenario,
    parse_scenario,
    scenario_source,
    with_defaults,
)
from vehicle_link.mission.preflight import check_vehicle_response
from vehicle_link.mission.profiles import PROFILES
from vehicle_link.mission.schema import VehicleModel

PAPER = FormationGains(r_a=2.0, k_s=5.0, k_r=5.0, saturation=3.0)


def test_gains_are_scaled_to_the_delay_and_left_alone_without_one() -> None:
    assert delay_limited_gains(PAPER, 0.02, 0.0) == PAPER  # K·T = 40 · 0.02 = 0.8 <= 1
    fitted = delay_limited_gains(PAPER, 0.02, 0.5)
    alpha = LOOP_DELAY_LIMIT / (40.0 * (0.02 + 1.0))
    assert fitted.radial_scale == pytest.approx(alpha)
    assert replace(fitted, radial_scale=1.0) == PAPER  # nothing else changed
    K = 2.0 * fitted.k_s * fitted.r_a**2 * fitted.radial_scale  # the radial stiffness flown
    assert pytest.approx(LOOP_DELAY_LIMIT) == K * (0.02 + 2 * 0.5)


def test_the_radial_part_is_scaled_and_the_tangential_kept() -> None:
    """F_s + F_r with its radial part scaled: the same zeros (the formation), the radial
    components α times the paper's, the tangential ones the paper's."""
    rng = np.random.default_rng(3)
    p, p_c = rng.normal(0.0, 2.0, (5, 3)), np.array([0.5, -0.2, 0.1])
    force = sphere_attraction(p, p_c, PAPER.r_a, PAPER.k_s) + coulomb_repulsion(p, PAPER.k_r)
    scaled = scale_radial(force, p, p_c, 0.1)
    u = (p - p_c) / np.linalg.norm(p - p_c, axis=1, keepdims=True)
    radial = np.sum(force * u, axis=1)
    np.testing.assert_allclose(np.sum(scaled * u, axis=1), 0.1 * radial)
    tangential = force - radial[:, None] * u
    np.testing.assert_allclose(scaled - np.sum(scaled * u, axis=1)[:, None] * u, tangential)
    assert scale_radial(force, p, p_c, 1.0) is force
    np.testing.assert_array_equal(scale_radial(force[:1], p_c[None], p_c, 0.1), force[:1])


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
    text = with_defaults(scenario_source("paper-1")[0], {"vehicle": {"response_delay": 0.5}})
    sitl = parse_scenario(text, "paper-1 on SITL")
    assert sitl.vehicle.response_delay == 0.5
    assert sitl.flown_gains() == delay_limited_gains(paper.laws, 0.02, 0.5)
    (finding,) = check_vehicle_response(sitl)
    assert finding.key == "vehicle.response_delay" and "0.5 s late" in finding.message
    assert with_defaults(text, {"vehicle": {"response_delay": 0.9}}) == text  # the mission's own
    with pytest.raises(ValueError, match="response_delay"):
        replace(paper.vehicle, response_delay=-0.1)


def test_a_late_vehicle_flies_the_fitted_formation_in_simulation() -> None:
    """paper-1 on a vehicle of 0.5 s dead time: the fitted gains and the lead keep the
    formation on its sphere and apart (the paper's gains ring on such a vehicle: see the
    SITL tier), converging more slowly: the last 60 s of 120 s."""
    late = {"vehicle": {"response_delay": 0.5, "tracking_lag": 0.5}}  # a pure dead time
    text = with_defaults(scenario_source("paper-1")[0], late)
    scenario = parse_scenario(text, "paper-1 late")
    traj = simulate(scenario, SimOptions(duration=120.0))
    m = compute_metrics(traj, scenario.metrics)
    assert m["last_sphere_radius_error_mean"] < 0.05
    assert m["last_thomson_energy_ratio_mean"] < 1.05
    assert m["min_separation"] > scenario.envelope.min_separation


def _step_times(model: VehicleModel, step: float = 3.0, dt: float = 0.02) -> tuple[float, float]:
    """When the emulator's fleet of one, in the air, reaches 10 % and 90 % of a velocity
    step (s after the setpoint), without the model's gusts (a disturbance, not the
    response)."""
    fleet = Fleet(np.array([[0.0, 0.0, 10.0]]), replace(model, wind_sigma=0.0), dt=dt)
    fleet.armed[0] = True
    while fleet.t < 1.0:  # hovering
        fleet.step()
    start = fleet.t
    fleet.set_velocity(0, np.array([step, 0.0, 0.0]))
    reached: dict[float, float] = {}
    while len(reached) < 2 and fleet.t < 10.0:
        fleet.step()
        for share in (0.1, 0.9):
            if share not in reached and fleet.v[0, 0] >= share * step:
                reached[share] = fleet.t - start
    return reached[0.1], reached[0.9]


@pytest.mark.parametrize(
    ("profile", "measured", "within"),
    [("arducopter-sitl", (0.56, 1.38), 0.11), ("px4-sih", (0.22, 0.89), 0.06)],
)
def test_a_profile_answers_a_step_as_the_autopilot_it_models(
    profile: str, measured: tuple[float, float], within: float
) -> None:
    """`[vehicle] profile`: the emulator's vehicle reaches 10 % and 90 % of a 3 m/s step
    when its SITL did (docs/autopilots.md), within `within` s (arducopter-sitl's dead time
    is fitted to its formation, shorter than the step's: vehicle_link.mission.profiles);
    the mission's own keys win."""
    text = with_defaults(scenario_source("paper-1")[0], {"vehicle": {"profile": profile}})
    model = parse_scenario(text, profile).vehicle
    assert model.profile == profile and model.response_delay == PROFILES[profile]["response_delay"]
    np.testing.assert_allclose(_step_times(model), measured, atol=within)
    assert _step_times(VehicleModel()) < (0.1, 0.85)  # the point mass: at once
    own = with_defaults(scenario_source("paper-1")[0], {"vehicle": {"tracking_lag": 0.7}})
    mine = parse_scenario(with_defaults(own, {"vehicle": {"profile": profile}}), "mine")
    assert mine.vehicle.tracking_lag == 0.7 and mine.vehicle.profile == profile


def test_an_unknown_profile_is_named() -> None:
    text = with_defaults(scenario_source("paper-1")[0], {"vehicle": {"profile": "px5"}})
    with pytest.raises(FileError, match=r"^mine.toml: vehicle.profile: unknown .*'px5'"):
        parse_scenario(text, "mine.toml")


def _shaped_step(model: VehicleModel, v_cmd: Callable[[float], Array], seconds: float) -> Array:
    """(t, v_x, a_x) rows of one vehicle in the air flying v_cmd(t) (m/s, x) with its
    acceleration fed forward, stepped as the emulator steps (50 Hz)."""
    dt = 0.02
    p, v, a = np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3))
    rows = []
    for k in range(round(seconds / dt)):
        t = k * dt
        cmd = np.array([[v_cmd(t), 0.0, 0.0]])
        a_ff = np.array([[(v_cmd(t + dt) - v_cmd(t)) / dt, 0.0, 0.0]])
        p, v, a = vehicle_step(p, v, a, cmd, model, dt, ground=-100.0, a_ff=a_ff)
        rows.append((t + dt, v[0, 0], a[0, 0]))
    return np.array(rows)


def test_a_shaped_vehicle_follows_a_step_along_an_s_curve_and_a_smooth_command_at_once() -> None:
    """`max_jerk`: after a 3 m/s step the acceleration never changes faster than the jerk
    limit nor passes its limit, and the velocity arrives without overshoot; a ramp
    commanded with its acceleration is followed within one time constant's worth of lag,
    where the same vehicle unshaped but late by the step's delay trails by that delay."""
    model = VehicleModel(max_jerk=5.0, max_accel_h=3.2, time_constant=0.17)
    rows = _shaped_step(model, lambda t: 3.0, 4.0)
    jerk = np.diff(rows[:, 2]) / 0.02
    assert np.abs(jerk).max() <= 5.0 + 1e-9
    assert np.abs(rows[:, 2]).max() == pytest.approx(3.2)
    assert rows[:, 1].max() <= 3.0 + 1e-9 and rows[-1, 1] == pytest.approx(3.0, abs=1e-3)
    ramp = _shaped_step(model, lambda t: min(0.5 * t, 2.0), 6.0)
    wanted = np.minimum(0.5 * ramp[:, 0], 2.0)
    assert np.abs(ramp[:, 1] - wanted).max() < 0.5 * model.time_constant
    late = DelayLine[float](round(0.2 / 0.02))
    unshaped = _shaped_step(
        VehicleModel(time_constant=0.17), lambda t: late.push(min(0.5 * t, 2.0)), 6.0
    )
    assert np.abs(unshaped[:, 1] - wanted).max() > 0.5 * 0.2
