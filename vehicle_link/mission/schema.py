"""The scenario (mission) schema: one frozen, validated dataclass per TOML table.

Frames and units follow SPEC §2: positions in the mission frame (local ENU, metres) anchored
at `origin`, times in seconds. The law parameter tables reuse the laws' own dataclasses so
that a value in a scenario file reaches the equations unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vehicle_link.laws.avoidance import AvoidanceParams, Obstacles
from vehicle_link.laws.checks import require_finite, require_nonnegative, require_positive
from vehicle_link.laws.command_law import LawSet
from vehicle_link.laws.envelope import Envelope
from vehicle_link.laws.formation import FormationGains, delay_limited_gains
from vehicle_link.laws.guidance import GuidanceGains
from vehicle_link.mission.profiles import PROFILES
from vehicle_link.mission.targets import manoeuvre_offset, path_state

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]

FORMATION_MODES = ("virtual", "leader")
LOST_TARGET_BEHAVIOURS = ("hold", "search")


#: The largest vehicle response delay a mission may state (s).
MAX_RESPONSE_DELAY = 5.0


@dataclass(frozen=True)
class TargetLostConfig:
    """What the centre does while the target is lost (no confirmed or coasting track):
    "hold" orbits the last estimate at r_d; "search" orbits the last estimate on a circle
    whose radius grows from the centre's distance at the loss (at least r_d) by `growth`
    m/s up to `max_radius` m (the Lyapunov field steers the centre along the expanding
    circle, so keep growth well below k_a·v0), until the track is confirmed again."""

    behaviour: str = "hold"
    growth: float = 0.5
    max_radius: float = 30.0

    def __post_init__(self) -> None:
        if self.behaviour not in LOST_TARGET_BEHAVIOURS:
            raise ValueError(
                f"behaviour: must be one of {', '.join(LOST_TARGET_BEHAVIOURS)}, "
                f"got {self.behaviour!r}"
            )
        require_positive(self, "growth", "max_radius")


@dataclass(frozen=True)
class Origin:
    """Geodetic anchor of the mission frame: lat, lon (degrees, WGS-84), alt (m, AMSL)."""

    lat: float
    lon: float
    alt: float = 0.0

    def __post_init__(self) -> None:
        require_finite(self, "lat", "lon", "alt")
        if not -90.0 <= self.lat <= 90.0:
            raise ValueError(f"lat: must be within [-90, 90] degrees, got {self.lat!r}")
        if not -180.0 <= self.lon <= 180.0:
            raise ValueError(f"lon: must be within [-180, 180] degrees, got {self.lon!r}")


@dataclass(frozen=True)
class FormationConfig:
    """mode: "virtual" (centre integrated by the ground station) or "leader" (the centre is
    vehicle `leader`, 0-based); centre_start: initial virtual centre (m, ENU);
    setpoint_rate: rate at which laws run and setpoints are sent (Hz); stage_tolerance: a
    flown run starts once every vehicle is this near its start position (m, and slow);
    stage_timeout: if some never are, it starts this long (s) after the first one was, with
    those that are;
    on_target_lost: the table [formation.on_target_lost] (TargetLostConfig)."""

    mode: str = "virtual"
    leader: int = 0
    centre_start: Vec3 = (0.0, 0.0, 0.0)
    setpoint_rate: float = 20.0
    stage_tolerance: float = 0.1
    stage_timeout: float = 30.0
    on_target_lost: TargetLostConfig = field(default_factory=TargetLostConfig)

    def __post_init__(self) -> None:
        if self.mode not in FORMATION_MODES:
            raise ValueError(
                f"mode: must be one of {', '.join(FORMATION_MODES)}, got {self.mode!r}"
            )
        if self.leader < 0:
            raise ValueError(f"leader: must be a vehicle index >= 0, got {self.leader!r}")
        require_positive(self, "setpoint_rate", "stage_tolerance", "stage_timeout")


@dataclass(frozen=True)
class VehicleModel:
    """Point-mass multirotor model (SPEC §3): first-order velocity tracking with time
    constant `time_constant` (s), acceleration limits (m/s^2) and speed limits (m/s).
    Optional disturbances: wind gusts of standard deviation `wind_sigma` (m/s, per axis,
    correlated over `wind_tau` s) that push the vehicle; `position_noise` (m, 1-σ per axis)
    on the position it reports. `response_delay` (s): the vehicle's dead time from a
    velocity setpoint to the velocity it reports (a real autopilot's input shaping and
    estimator; 0.5 s measured on ArduCopter SITL): when set, the formation's gains are
    fitted to it (`delay_limited_gains`) and the simulated vehicle answers that late; None
    (default): the point mass
    answers at once and the mission's gains are flown as written. `tracking_lag` (s): how
    far the vehicle trails a smooth velocity command (a step is shaped, a smooth command
    with its acceleration much less): the agents feed the centre's motion forward by it.
    `max_jerk` (m/s³): the simulated vehicle's acceleration changes at most this fast (an
    autopilot that shapes its setpoints, as ArduCopter does); None: not limited.
    `dead_time` (s): the simulated vehicle's own dead time where it is not the response
    delay the gains are fitted to (a shaped vehicle is late to a step mostly through its
    shaping); None: `response_delay`.
    `anchor` (m): the velocity setpoints go with the position the vehicle would be at had
    it flown them exactly (`anchored_reference`), so that the autopilot's own position
    loop takes out what its velocity control misses (PX4 SIH's estimator pushes the
    vehicle about 0.3 m/s off its velocity setpoint); the reference is moved back to the
    vehicle wherever it is more than `anchor` m away, or where the setpoint was steered or
    the position would take it out of the envelope; None: velocity setpoints alone. Not
    with `max_jerk`.
    `takeoff_delay` (s): how long the simulated vehicle stays on the ground after a
    take-off command (its motors spooling up; 3.3 s on ArduCopter SITL, 4.5 s on PX4 SIH).
    `land_detect` (s): how long it stays armed on the ground after touching down in a
    landing (the autopilot's land detector and disarm delay: 2.4 s on ArduCopter SITL, 5.1 s
    on PX4 SIH).
    `profile`: the named response (`vehicle_link.mission.profiles`) the other keys were
    filled in from, where the mission set none."""

    profile: str = "point-mass"
    time_constant: float = 0.3
    max_accel_h: float = 5.0
    max_accel_v: float = 3.0
    max_speed_h: float = 12.0
    max_speed_v: float = 4.0
    wind_sigma: float = 0.0
    wind_tau: float = 5.0
    position_noise: float = 0.0
    response_delay: float | None = None
    tracking_lag: float = 0.0
    max_jerk: float | None = None
    dead_time: float | None = None
    anchor: float | None = None
    takeoff_delay: float = 0.0
    land_detect: float = 0.0

    def __post_init__(self) -> None:
        require_positive(
            self,
            "time_constant",
            "max_accel_h",
            "max_accel_v",
            "max_speed_h",
            "max_speed_v",
            "wind_tau",
        )
        require_nonnegative(
            self, "wind_sigma", "position_noise", "tracking_lag", "takeoff_delay", "land_detect"
        )
        if self.profile not in PROFILES:
            raise ValueError(
                f"profile: unknown vehicle profile {self.profile!r} "
                f"(expected one of: {', '.join(PROFILES)})"
            )
        for key in ("max_jerk", "anchor"):
            if getattr(self, key) is not None:
                require_positive(self, key)
        if self.anchor is not None and self.max_jerk is not None:
            raise ValueError(
                "anchor: not with max_jerk (a vehicle that shapes its setpoints falls behind "
                "the position they carry, and its position loop then flies it into its "
                "neighbours)"
            )
        for key in ("response_delay", "dead_time"):
            value = getattr(self, key)
            if value is not None:
                require_nonnegative(self, key)
                if value > MAX_RESPONSE_DELAY:
                    raise ValueError(f"{key}: at most {MAX_RESPONSE_DELAY:g} s, got {value}")

    @property
    def delay(self) -> float:
        """The simulated vehicle's dead time (s): `dead_time`, else `response_delay`, else 0."""
        for value in (self.dead_time, self.response_delay):
            if value is not None:
                return value
        return 0.0


@dataclass(frozen=True)
class VehicleStart:
    """A vehicle: start position (m, ENU) and an optional display name."""

    position: Vec3
    name: str = ""


@dataclass(frozen=True)
class TargetConfig:
    """A ground target on z = terrain height (see `vehicle_link.mission.targets`).

    position: start (x, y) in m; velocity: (vx, vy) in m/s (zero: stationary);
    waypoints: optional path after the start, flown at `speed` m/s (then velocity must be
    zero), stopping at the last point or, with `loop`, going round; manoeuvre: standard
    deviation (m/s^2) of random accelerations added to the constant velocity, drawn from
    `seed`."""

    position: Vec2
    velocity: Vec2 = (0.0, 0.0)
    waypoints: tuple[Vec2, ...] = ()
    speed: float = 0.0
    loop: bool = False
    manoeuvre: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        require_nonnegative(self, "speed", "manoeuvre")
        if self.waypoints:
            if self.speed <= 0:
                raise ValueError("speed: a waypoint path needs a speed > 0 m/s")
            if self.velocity != (0.0, 0.0) or self.manoeuvre > 0:
                raise ValueError("waypoints: a path target has no velocity or manoeuvre")

    def state_at(self, t: float, terrain: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Ground-truth position (3,) and velocity (3,) at time t (s)."""
        if self.waypoints:
            p, v = path_state(np.array([self.position, *self.waypoints]), self.speed, t, self.loop)
        else:
            v = np.array(self.velocity, dtype=float)
            p = np.array(self.position, dtype=float) + v * t
            dp, dv = manoeuvre_offset(self.manoeuvre, self.seed, t)
            p, v = p + dp, v + dv
        return np.array([p[0], p[1], terrain]), np.array([v[0], v[1], 0.0])


@dataclass(frozen=True)
class ObstacleConfig:
    """An axis-aligned box: centre (m, ENU) and half-extents (l1, l2, l3) in m, all > 0."""

    centre: Vec3
    half_extents: Vec3

    def __post_init__(self) -> None:
        if min(self.half_extents) <= 0:
            raise ValueError(
                f"half_extents: every half-extent must be > 0, got {list(self.half_extents)}"
            )


@dataclass(frozen=True)
class MetricsConfig:
    """Settling tolerances: the run is settled from the first time after which the 1 s
    running means of the orbit error (m), of every sphere-radius error (m) and of the
    Thomson ratio stay within them, if they do so over at least the run's last 20 %."""

    orbit_tol: float = 0.1
    sphere_tol: float = 0.1
    ratio_tol: float = 1.01

    def __post_init__(self) -> None:
        require_positive(self, "orbit_tol", "sphere_tol")
        if not self.ratio_tol >= 1.0:
            raise ValueError(f"ratio_tol: must be >= 1, got {self.ratio_tol!r}")


@dataclass(frozen=True)
class AlarmConfig:
    """The ground station's alarms (`gcs.alarms`), shown and logged. battery: raised for a
    vehicle whose remaining charge is below this fraction (0..1); link_timeout: raised for
    an airborne vehicle not heard from for this long (s); rate_floor: raised when the
    formation commands go out at under this fraction of the station's command rate."""

    battery: float = 0.25
    link_timeout: float = 2.0
    rate_floor: float = 0.8

    def __post_init__(self) -> None:
        require_positive(self, "link_timeout")
        for name in ("battery", "rate_floor"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name}: must be a fraction 0..1, got {value!r}")


@dataclass(frozen=True)
class TrackingConfig:
    """cue: where the operator tells the ground station the target is (x, y, m, mission
    frame) before any camera has seen it; the centre flies to orbit the cue until the first
    estimate replaces it. None: wait for the cameras where the formation starts. q: the
    target tracker's process noise (white-acceleration PSD, m²/s³): lower for a steadier
    target, higher for a manoeuvring one."""

    cue: Vec2 | None = None
    q: float = 0.5

    def __post_init__(self) -> None:
        require_positive(self, "q")


@dataclass(frozen=True)
class Scenario:
    """A whole scenario file. `laws` is the table [laws] (FormationGains)."""

    name: str
    origin: Origin
    laws: FormationGains
    guidance: GuidanceGains
    envelope: Envelope
    vehicles: tuple[VehicleStart, ...]
    targets: tuple[TargetConfig, ...]
    description: str = ""
    duration: float = 60.0
    terrain_height: float = 0.0
    formation: FormationConfig = field(default_factory=FormationConfig)
    avoidance: AvoidanceParams = field(default_factory=AvoidanceParams)
    vehicle: VehicleModel = field(default_factory=VehicleModel)
    obstacles: tuple[ObstacleConfig, ...] = ()
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    alarms: AlarmConfig = field(default_factory=AlarmConfig)

    def __post_init__(self) -> None:
        require_positive(self, "duration")
        require_finite(self, "terrain_height")
        if len(self.vehicles) < 1:
            raise ValueError("vehicles: a scenario needs at least one vehicle (N >= 1)")
        if len(self.targets) < 1:
            raise ValueError("targets: a scenario needs at least one target")
        if self.formation.mode == "leader":
            if self.formation.leader >= len(self.vehicles):
                raise ValueError(
                    f"formation: leader: index {self.formation.leader} but only "
                    f"{len(self.vehicles)} vehicles"
                )
            if len(self.vehicles) < 2:
                raise ValueError("vehicles: leader mode needs a leader and at least one follower")

    @property
    def n_vehicles(self) -> int:
        return len(self.vehicles)

    def start_positions(self) -> np.ndarray:
        """(N, 3) start positions, m, ENU."""
        return np.array([v.position for v in self.vehicles], dtype=float)

    def sphere_members(self) -> np.ndarray:
        """(N,) mask of the vehicles that form the sphere (all but a leader)."""
        mask = np.ones(self.n_vehicles, dtype=bool)
        if self.formation.mode == "leader":
            mask[self.formation.leader] = False
        return mask

    def obstacle_set(self) -> Obstacles:
        if not self.obstacles:
            return Obstacles.none()
        return Obstacles(
            np.array([o.centre for o in self.obstacles], dtype=float),
            np.array([o.half_extents for o in self.obstacles], dtype=float),
        )

    def flown_gains(self) -> FormationGains:
        """The formation gains flown: `laws`, fitted to the vehicle's response delay when
        the mission states it (`delay_limited_gains`)."""
        if self.vehicle.response_delay is None:
            return self.laws
        period = 1.0 / self.formation.setpoint_rate
        return delay_limited_gains(self.laws, period, self.vehicle.response_delay)

    def law_set(self) -> LawSet:
        """The parameters of `vehicle_link.laws.command_law.velocity_command` for this scenario."""
        return LawSet(self.flown_gains(), self.avoidance, self.obstacle_set(), self.envelope)
