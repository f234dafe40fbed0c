"""The settle rule (gcs.metrics) on synthetic flights: running means over SETTLE_WINDOW,
inside the bands to the end, for at least SETTLED_PART of the run."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.metrics import (
    SETTLE_WINDOW,
    SETTLED_PART,
    ErrorTraces,
    compute_metrics,
    settle_index,
)
from gcs.trajectories import Trajectory
from vehicle_link.mission.schema import MetricsConfig

TOL = MetricsConfig(orbit_tol=0.1, sphere_tol=0.1, ratio_tol=1.01)
R_D, R_A = 3.0, 2.0


def _traces(orbit: np.ndarray) -> ErrorTraces:
    """Orbit errors as given, a formation exactly on its sphere at the Thomson minimum."""
    return ErrorTraces(orbit=orbit, sphere=np.zeros((orbit.size, 2)), ratio=np.ones(orbit.size))


def _times(duration: float = 60.0, period: float = 0.05) -> np.ndarray:
    return np.arange(round(duration / period) + 1) * period


def _decaying(t: np.ndarray, settle: float) -> np.ndarray:
    """An orbit error that falls linearly from 1 m to 0.3 m at `settle`, then holds 0.02 m."""
    return np.where(t < settle, 1.0 - 0.7 * t / settle, 0.02)


def _settle_time(t: np.ndarray, orbit: np.ndarray) -> float | None:
    idx = settle_index(t, _traces(orbit), TOL)
    return None if idx is None else float(t[idx])


def test_inside_the_bands_only_at_the_last_samples_is_not_settled() -> None:
    t = _times()
    orbit = np.full(t.size, 0.3)
    orbit[-2:] = 0.0  # the old rule called this "settled at 59.95 s"
    assert _settle_time(t, orbit) is None


def test_the_settled_part_must_span_a_share_of_the_run() -> None:
    t = _times()
    latest = t[-1] * (1 - SETTLED_PART)  # 48 s of 60
    early = _settle_time(t, _decaying(t, latest - 2.0))
    assert early is not None and latest - 2.0 - SETTLE_WINDOW < early < latest
    assert _settle_time(t, _decaying(t, latest + 2.0)) is None


def test_single_sample_spikes_do_not_unsettle_a_run_but_show_in_its_maximum() -> None:
    """A noisy estimate puts single samples 0.3 m out; the running mean absorbs them, and
    the settled part's maximum still reports them."""
    t = _times()
    orbit = _decaying(t, 10.0)
    spikes = (t > 15.0) & (np.round(t / 0.05) % 100 == 0)  # one sample every 5 s
    orbit[spikes] = 0.3
    settle = _settle_time(t, orbit)
    assert settle is not None and 9.0 < settle < 11.0
    idx = int(np.searchsorted(t, settle))
    assert float(np.max(orbit[idx:])) == pytest.approx(0.3)


def test_a_sustained_excursion_moves_the_settle_time_past_it() -> None:
    t = _times()
    orbit = _decaying(t, 10.0)
    orbit[(t >= 30.0) & (t < 33.0)] = 0.25  # three seconds out of the band
    settle = _settle_time(t, orbit)
    assert settle is not None and 33.0 <= settle < 33.0 + SETTLE_WINDOW


@pytest.mark.parametrize("period", [0.02, 0.05, 0.1])
def test_the_settle_time_does_not_depend_on_the_sampling(period: float) -> None:
    t = _times(period=period)
    settle = _settle_time(t, _decaying(t, 20.0))
    assert settle is not None and abs(settle - 20.0) < SETTLE_WINDOW


def _orbiting(t: np.ndarray, orbit: np.ndarray) -> Trajectory:
    """A centre circling a fixed target at R_D + orbit(t), two drones at the poles of its
    sphere (the Thomson minimum of N = 2)."""
    n = t.size
    phase = 0.2 * t
    radius = R_D + orbit
    p_t = np.zeros((n, 3))
    p_c = np.stack([radius * np.cos(phase), radius * np.sin(phase), np.full(n, 10.0)], -1)
    p = p_c[:, None, :] + np.array([[0.0, 0.0, R_A], [0.0, 0.0, -R_A]])[None]
    zeros = np.zeros_like(p)
    return Trajectory(
        t=t, p=p, v=zeros, v_cmd=zeros, p_c=p_c, p_t=p_t, v_t=np.zeros((n, 3)),
        sphere=np.ones(2, dtype=bool), clips=np.zeros((n, 2), dtype=np.int64),
        obstacle_centres=np.zeros((0, 3)), obstacle_half_extents=np.zeros((0, 3)),
        r_a=R_A, r_d=R_D, margin=0.5, scenario="synthetic",
    )  # fmt: skip


def test_the_metrics_cover_the_part_they_say() -> None:
    """Settled: the orbit numbers are over the samples from the settle time on; not settled:
    over the last SETTLED_PART. Recomputed here by hand from the trajectory."""
    t = _times()
    orbit = _decaying(t, 12.0)
    m = compute_metrics(_orbiting(t, orbit), TOL)
    assert m["settled"] is True and m["settled_part_start"] == m["settle_time"]
    part = t >= m["settle_time"]
    assert m["orbit_radius_error_mean"] == pytest.approx(float(np.mean(orbit[part])), abs=1e-9)
    assert m["orbit_radius_error_max"] == pytest.approx(float(np.max(orbit[part])), abs=1e-9)

    late = compute_metrics(_orbiting(t, _decaying(t, 55.0)), TOL)
    assert late["settled"] is False and late["settle_time"] is None
    tail = t >= t[-1] * (1 - SETTLED_PART)
    assert late["settled_part_start"] == pytest.approx(float(t[tail][0]))
    expected = float(np.mean(_decaying(t, 55.0)[tail]))
    assert late["orbit_radius_error_mean"] == pytest.approx(expected, abs=1e-9)
