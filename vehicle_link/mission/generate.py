"""Missions for large swarms, scaled from a scenario: N vehicles on a grid of start
positions, on a sphere whose radius keeps the base's Thomson spacing between neighbours.

What is kept from the base and what changes (mission frame, ENU metres):

- the spacing d of neighbours on the sphere: the base's Thomson spacing t(N_b)·r_a (paper-1:
  1.633 · 2 m = 3.27 m) unless given; the sphere radius becomes r_a' = d / t(N)
  (`thomson_spacing`; N the sphere's members, a leader at the centre not counted: 100
  vehicles at 3.27 m need r_a' = 9.27 m);
- the radial stiffness K = 2·k_s·r_a² of the sphere law (the sampled loop's K·T, which
  `swarm check` bounds): k_s' = k_s (r_a / r_a')²; the repulsion gain k_r stays, and with it
  the force between neighbours at the spacing;
- the setpoint rate, unless given (`rate`, Hz: what the machine hosting the agents keeps up
  with, e.g. 20 Hz for 100 agents on one core). A rate below the base's keeps the sampled
  loop's K·T: K' = K · rate / base rate (paper-1 at 20 Hz: K = 40 -> 16 1/s, K·T = 0.8), so
  the formation settles more slowly in seconds but as well damped; a higher rate keeps K;
- the formation altitude: at least r_a' + 1 m above the altitude floor, the ceiling at
  least r_a' + 1 m above it, the geofence grown by the radius and the grid;
- the starts: a square grid, `start_spacing` apart (default twice the envelope's
  separation, 1 m without one), centred where the base's starts are, at the formation
  altitude with a stagger of ±ALTITUDE_STAGGER m so that no two start level in a plane; a
  leader (leader mode) keeps its index and is one of the grid's points.

Everything else (targets, obstacles, cameras, envelope speeds, metrics bands) is the
base's. The result is a scenario file like any other: `swarm check` judges it.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vehicle_link.mission.derive import derive_scenario
from vehicle_link.mission.loader import load_scenario
from vehicle_link.mission.preflight import thomson_spacing
from vehicle_link.mission.schema import Scenario

Array = NDArray[np.float64]

#: m: the start grid's altitude stagger (rows of three: -, 0, +).
ALTITUDE_STAGGER = 0.3
#: m: room kept between the sphere and the altitude floor and ceiling.
BAND_MARGIN = 1.0


def rate_factor(base_rate: float, rate: float | None) -> float:
    """What the radial stiffness K is multiplied by at `rate` Hz (None: the base's) for the
    sampled loop's K·T to stay at most the base's: rate / base_rate below it, 1 above."""
    return 1.0 if rate is None else min(1.0, rate / base_rate)


def sphere_radius(n: int, spacing: float) -> float:
    """r_a (m) at which n drones in the Thomson arrangement are `spacing` m apart."""
    return spacing / thomson_spacing(n)


def grid_starts(n: int, centre_xy: Array, altitude: float, spacing: float) -> Array:
    """(n, 3) start positions (m): a square grid of ceil(√n) columns, `spacing` m apart,
    centred on centre_xy (2,), at `altitude` m staggered by ±ALTITUDE_STAGGER m."""
    columns = math.ceil(math.sqrt(n))
    rows = math.ceil(n / columns)
    k = np.arange(n)
    x = (k % columns - (columns - 1) / 2.0) * spacing
    y = (k // columns - (rows - 1) / 2.0) * spacing
    z = altitude + ALTITUDE_STAGGER * ((k % 3) - 1.0)
    return np.column_stack([x + centre_xy[0], y + centre_xy[1], z])


def scale_tables(
    data: dict[str, Any],
    base: Scenario,
    n: int,
    spacing: float | None = None,
    start_spacing: float | None = None,
    rate: float | None = None,
) -> None:
    """Scale the parsed tables of scenario `base` (in place) to n vehicles, as the module
    says. ValueError ("count: …", "spacing: …", "start-spacing: …", "rate: …") for too few
    vehicles, a spacing that is not a number > 0 m or a rate that is not one > 0 Hz."""
    if n < 2 or (base.formation.mode == "leader" and n <= base.formation.leader + 1):
        raise ValueError(f"count: too few vehicles for {base.name}'s formation, got {n}")
    for name, value in (("spacing", spacing), ("start-spacing", start_spacing)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name}: must be a finite number > 0 m, got {value!r}")
    if rate is not None and not (math.isfinite(rate) and rate > 0):
        raise ValueError(f"rate: must be a finite number > 0 Hz, got {rate!r}")
    leader = base.formation.mode == "leader"
    r_a = base.laws.r_a
    on_sphere = int(base.sphere_members().sum())
    d = spacing if spacing is not None else thomson_spacing(on_sphere) * r_a
    r_new = sphere_radius(n - 1 if leader else n, d)
    env = base.envelope
    altitude = max(base.guidance.altitude, env.altitude_floor + r_new + BAND_MARGIN)
    starts = base.start_positions()
    gap = start_spacing or 2.0 * env.min_separation or 1.0
    grid = grid_starts(n, starts[:, :2].mean(axis=0), altitude, gap)

    laws, guidance, formation = data["laws"], data["guidance"], data["formation"]
    laws["r_a"] = r_new
    base_rate = base.formation.setpoint_rate
    laws["k_s"] = base.laws.k_s * (r_a / r_new) ** 2 * rate_factor(base_rate, rate)
    if rate is not None:
        formation["setpoint_rate"] = rate
    guidance["altitude"] = altitude
    if leader:
        formation["centre_start"] = [float(c) for c in grid[base.formation.leader]]
    elif "centre_start" in formation:
        cx, cy = formation["centre_start"][:2]
        formation["centre_start"] = [cx, cy, altitude]
    envelope = data["envelope"]
    envelope["altitude_ceiling"] = max(env.altitude_ceiling, altitude + r_new + BAND_MARGIN)
    if env.fence_radius is not None:
        reach = float(np.linalg.norm(grid[:, :2] - np.asarray(env.fence_centre), axis=1).max())
        envelope["fence_radius"] = max(env.fence_radius + r_new - r_a, reach + r_new)
    named = {i: v.name for i, v in enumerate(base.vehicles) if v.name}
    data["vehicles"] = [
        {"position": [float(c) for c in p], **({"name": named[i]} if i in named else {})}
        for i, p in enumerate(grid)
    ]
    data["description"] = (
        f"{base.name} scaled to {n} vehicles: r_a {r_new:.2f} m "
        f"({d:.2f} m apart), k_s {laws['k_s']:.4g}, {rate or base_rate:g} Hz"
    )


def scaled_scenario(
    base: str | Path,
    n: int,
    folder: Path,
    name: str | None = None,
    spacing: float | None = None,
    start_spacing: float | None = None,
    rate: float | None = None,
) -> tuple[Path, Scenario]:
    """FOLDER/NAME.toml (default "BASE-N"): scenario `base` scaled to n vehicles at `rate`
    Hz (`scale_tables`; None: the base's), and the Scenario loaded from it."""
    scenario = load_scenario(base)
    return derive_scenario(
        folder,
        name or f"{scenario.name}-{n}",
        lambda data: scale_tables(data, scenario, n, spacing, start_spacing, rate),
        base,
    )
