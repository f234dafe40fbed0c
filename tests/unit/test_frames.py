"""Frame conversions: geodetic <-> mission ENU against pymap3d's own transform, and the
NED/ENU swaps."""

from __future__ import annotations

import numpy as np
import pymap3d
from hypothesis import given
from hypothesis import strategies as st

from vehicle_link.frames import enu_to_geodetic, enu_to_ned, geodetic_to_enu, ned_to_enu
from vehicle_link.mission.schema import Origin

ORIGINS = (Origin(47.397742, 8.545594, 488.0), Origin(-35.363262, 149.165237, 584.0))
offsets = st.floats(-2000.0, 2000.0, allow_nan=False)


@given(st.sampled_from(ORIGINS), offsets, offsets, st.floats(-100.0, 500.0))
def test_geodetic_to_enu_is_pymap3d_and_inverts_enu_to_geodetic(
    origin: Origin, east: float, north: float, up: float
) -> None:
    lat, lon, alt = enu_to_geodetic(np.array([[east, north, up]]), origin)
    p = geodetic_to_enu(float(lat[0]), float(lon[0]), float(alt[0]), origin)
    np.testing.assert_allclose(p, (east, north, up), atol=1e-6)
    direct = pymap3d.geodetic2enu(lat[0], lon[0], alt[0], origin.lat, origin.lon, origin.alt)
    # 1e-8 m: both differences of ECEF positions near 6.4e6 m, whose last bit is 1e-9 m
    np.testing.assert_allclose(p, np.asarray(direct, dtype=float), atol=1e-8)


@given(
    st.floats(-89.9, 89.9),
    st.floats(-180.0, 180.0),
    st.floats(-400.0, 5000.0),
    st.lists(st.tuples(offsets, offsets, st.floats(-500.0, 10000.0)), min_size=1, max_size=5),
)
def test_enu_to_geodetic_is_pymap3d(
    lat: float, lon: float, alt: float, points: list[tuple[float, float, float]]
) -> None:
    """The closed form back to geodetic equals pymap3d's iterative solution, at any origin
    (the poles' neighbourhood included) and from 500 m below it to 10 km above."""
    origin, enu = Origin(lat, lon, alt), np.array(points)
    ours = enu_to_geodetic(enu, origin)
    theirs = pymap3d.enu2geodetic(enu[:, 0], enu[:, 1], enu[:, 2], lat, lon, alt)
    for mine, reference, atol in zip(ours, theirs, (1e-11, 1e-11, 1e-6), strict=True):
        np.testing.assert_allclose(mine, np.asarray(reference, dtype=float), rtol=0, atol=atol)


def test_each_origin_is_its_own() -> None:
    """Two origins in turn: each point is converted against its own (the cached ECEF of
    one is never used for the other)."""
    a, b = ORIGINS
    np.testing.assert_allclose(geodetic_to_enu(a.lat, a.lon, a.alt, a), 0.0, atol=1e-6)
    far = geodetic_to_enu(a.lat, a.lon, a.alt, b)
    assert np.linalg.norm(far) > 1e6
    np.testing.assert_allclose(geodetic_to_enu(b.lat, b.lon, b.alt, b), 0.0, atol=1e-6)


def test_ned_enu_swap_is_an_involution() -> None:
    v = np.array([[1.0, 2.0, 3.0], [-4.0, 5.0, -6.0]])
    np.testing.assert_array_equal(ned_to_enu(v), [[2.0, 1.0, -3.0], [5.0, -4.0, 6.0]])
    np.testing.assert_array_equal(enu_to_ned(ned_to_enu(v)), v)
    np.testing.assert_array_equal(ned_to_enu(v[0]), [2.0, 1.0, -3.0])
