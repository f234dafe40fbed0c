"""The search pattern flown by the formation centre while the target is lost.

An expanding circle around the last estimate (the anchor, fixed): the desired orbit radius
grows from its value at the loss at `growth` m/s up to `max_radius`, and the centre follows
it with the Lyapunov field of the guidance law, so the pattern inherits the field's
properties: horizontal speed k_a·v0 (saturated at max_speed), a continuous path from
wherever the centre is, and the acceleration feed-forward of `centre_step`. The path is an
outward spiral that settles on the circle of radius max_radius. Mission frame (ENU, m, s).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from vehicle_link.laws.guidance import Array, CentreStep, GuidanceGains, centre_step
from vehicle_link.mission.schema import TargetLostConfig


def search_start_radius(centre: Array, anchor: Array, gains: GuidanceGains) -> float:
    """Radius (m) the search starts from: the centre's horizontal distance to the anchor,
    at least r_d (the orbit it was flying)."""
    rel = np.asarray(centre, dtype=float)[:2] - np.asarray(anchor, dtype=float)[:2]
    return max(float(np.hypot(*rel)), gains.r_d)


def search_radius(elapsed: float, r_start: float, pattern: TargetLostConfig) -> float:
    """Desired radius (m) `elapsed` s into the search: r_start + growth·elapsed, capped at
    max_radius (a search starting outside max_radius keeps r_start)."""
    grown = r_start + pattern.growth * max(elapsed, 0.0)
    return max(r_start, min(grown, pattern.max_radius))


def search_step(
    centre: Array,
    anchor: Array,
    elapsed: float,
    r_start: float,
    gains: GuidanceGains,
    pattern: TargetLostConfig,
    dt: float,
) -> CentreStep:
    """The centre command `elapsed` s into the search (v_c, a_c) and the virtual centre dt s
    later: the guidance step around the fixed anchor (2,) with r_d = `search_radius`."""
    radius = search_radius(elapsed, r_start, pattern)
    searching = dataclasses.replace(gains, r_d=radius)
    return centre_step(centre, np.asarray(anchor, dtype=float)[:2], np.zeros(2), searching, dt)
