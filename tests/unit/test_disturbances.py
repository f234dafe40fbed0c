"""Wind gusts and position noise of the shared vehicle model (emulator and `swarm sim`)."""

from __future__ import annotations

import dataclasses

import numpy as np

from gcs.simulate import SimOptions, simulate
from sim_vehicle.dynamics import gust_step
from sim_vehicle.emulator import Emulator, EmulatorConfig
from vehicle_link.frames import geodetic_to_enu
from vehicle_link.laws.formation import thomson_ratio
from vehicle_link.mission.loader import load_scenario
from vehicle_link.mission.schema import VehicleModel

WINDY = VehicleModel(wind_sigma=0.4, wind_tau=2.0)


def test_gusts_have_the_configured_spread_and_correlation_time() -> None:
    rng = np.random.default_rng(0)
    dt, n = 0.02, 200
    gust = np.zeros((n, 3))
    samples = []
    for k in range(3000):
        gust = gust_step(gust, WINDY, dt, rng)
        if k >= 500:
            samples.append(gust.copy())
    g = np.array(samples)  # (T, n, 3)
    assert abs(g.std() / WINDY.wind_sigma - 1.0) < 0.1
    lag = round(WINDY.wind_tau / dt)
    corr = np.mean(g[lag:] * g[:-lag]) / np.mean(g * g)
    assert abs(corr - np.exp(-1.0)) < 0.1
    assert np.all(gust_step(gust, VehicleModel(), dt, rng) == 0.0)


def test_headless_run_in_wind_is_seeded_and_still_forms() -> None:
    base = load_scenario("paper-1")
    windy = dataclasses.replace(base, vehicle=dataclasses.replace(base.vehicle, wind_sigma=0.3))
    a, b, c = (simulate(windy, SimOptions(duration=30.0, seed=s)) for s in (1, 1, 2))
    np.testing.assert_array_equal(a.p, b.p)
    assert not np.allclose(a.p, c.p)
    calm = simulate(base, SimOptions(duration=30.0))
    assert not np.allclose(a.p, calm.p)
    # the gusts shake the formation (the sphere law is stiff radially only) but it holds:
    last = slice(-250, None)  # the last 5 s
    ratio = thomson_ratio(a.p[last], a.p_c[last])
    assert ratio is not None and float(np.mean(ratio)) < 1.1
    radius = np.linalg.norm(a.p[last] - a.p_c[last, None, :], axis=-1)
    assert float(np.mean(np.abs(radius - base.laws.r_a))) < 0.2


def test_emulator_reports_noisy_positions_and_wind_moves_a_flying_vehicle() -> None:
    scenario = load_scenario("paper-1")
    noisy = dataclasses.replace(
        scenario, vehicle=dataclasses.replace(scenario.vehicle, position_noise=0.5, wind_sigma=0.5)
    )
    em = Emulator(EmulatorConfig(count=2, base_port=0, scenario=noisy, seed=3))
    fleet, geo = em.fleet, em.geo
    fleet.armed[1] = True  # vehicle 1 "flies": hold its position; vehicle 0 rests disarmed
    fleet.p[1, 2] += 10.0
    fleet.hold(1)
    reported = []
    for _ in range(1500):
        fleet.step()
        reported.append(geodetic_to_enu(*geo.at(0), em.origin))
    error = np.array(reported) - fleet.p[0]
    assert np.all(np.abs(error.std(axis=0) / 0.5 - 1.0) < 0.1)
    assert np.allclose(fleet.p[0], fleet.home[0])  # the wind does not move a landed vehicle
    assert np.linalg.norm(fleet.p[1, :2] - fleet.home[1, :2]) > 0.05  # but it pushes a flyer
