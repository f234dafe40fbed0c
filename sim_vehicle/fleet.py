"""The whole fleet's physical state as arrays, advanced together by the shared point mass.

Every array has one row per vehicle; positions/velocities are mission-frame ENU (m, m/s),
`heading` is rad clockwise from north (the MAVLink yaw). Each vehicle's low-level controller
is one of the CTL_* kinds; `step` turns them all into velocity commands at once and calls
`sim_vehicle.dynamics.step` for the fleet: there is no per-vehicle loop in the physics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim_vehicle.dynamics import Array, DelayLine, gust_step, step
from vehicle_link.control import AUTOPILOT_POSITION_GAIN
from vehicle_link.mission.schema import VehicleModel

IntArray = NDArray[np.int8]
BoolArray = NDArray[np.bool_]

CTL_IDLE = 0  # on the ground or holding still: v_cmd = 0
CTL_VEL = 1  # track vel_sp (+ acc_sp feed-forward)
CTL_POS = 2  # fly to target (+ vel_sp, acc_sp feed-forward)
CTL_ACC = 3  # follow acc_sp only
CTL_LAND = 4  # hold target (x, y), descend at land_speed

#: Arrival tolerance (m).
ARRIVAL_TOL = 0.2
GROUND_TOL = 0.05  # m: this close to the ground counts as on it
#: Electrical model: current drawn while armed (A), pack voltage full/empty (V).
ARMED_CURRENT = 15.0
VOLTS_FULL, VOLTS_EMPTY = 16.8, 14.0


@dataclass(frozen=True)
class Events:
    """Indices of the vehicles for which something happened during one step."""

    arrived: NDArray[np.intp]  # reached `target` while watched
    touched_down: NDArray[np.intp]  # landed under CTL_LAND
    expired: NDArray[np.intp]  # passed `deadline` (s, simulated)


class Fleet:
    """N vehicles' state; `t` is the simulated clock (s), advanced only by `step`."""

    def __init__(
        self,
        home: Array,
        model: VehicleModel,
        ground: float = 0.0,
        dt: float = 0.02,
        rng: np.random.Generator | None = None,
    ) -> None:
        n = home.shape[0]
        self.n, self.model, self.ground, self.dt = n, model, ground, dt
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.gust = np.zeros((n, 3))  # m/s, the model's wind gusts (zero without wind)
        self.t = 0.0
        self.ticks = 0
        self.home = np.array(home, dtype=float)
        self.p = self.home.copy()
        self.v = np.zeros((n, 3))
        self.a = np.zeros((n, 3))
        self.heading = np.zeros(n)
        self.armed = np.zeros(n, dtype=bool)
        self.ctl: IntArray = np.zeros(n, dtype=np.int8)
        self.target = self.home.copy()
        self.vel_sp = np.zeros((n, 3))
        self.acc_sp = np.zeros((n, 3))
        self.speed_h = np.full(n, model.max_speed_h)
        self.speed_up = np.full(n, model.max_speed_v)
        self.speed_dn = np.full(n, model.max_speed_v)
        self.accel_h = np.full(n, model.max_accel_h)  # m/s², lower while braking to a hold
        self.accel_v = np.full(n, model.max_accel_v)  # m/s², lower while taking off
        self.land_speed = np.full(n, 0.5)
        self.deadline = np.full(n, np.inf)
        self.liftoff = np.full(n, -np.inf)  # s: the vehicle's motors are spooling up until then
        self.landed_at = np.full(n, np.inf)  # s: touched down then, not yet disarmed
        self.watch: BoolArray = np.zeros(n, dtype=bool)
        self.consumed_mah = np.zeros(n)
        self.capacity_mah = np.full(n, 5000.0)
        # the model's response delay: what every vehicle flies now was commanded that late
        self._late: DelayLine[tuple[Array, Array]] = DelayLine(round(model.delay / dt))

    # -- commands (one vehicle at a time, from the protocol layer) ---------------------------

    def hold(self, i: int) -> None:
        """Hold vehicle i where it is (or idle on the ground)."""
        self.set_position(i, self.p[i].copy())
        if self.on_ground(i):
            self.ctl[i] = CTL_IDLE

    def spool_up(self, i: int) -> None:
        """Vehicle i, taking off, stays on the ground for the model's `takeoff_delay` s."""
        if self.on_ground(i):
            self.liftoff[i] = self.t + self.model.takeoff_delay

    def hold_stopping(self, i: int, deceleration: float, jerk: float) -> None:
        """Hold vehicle i at the point where it stops braking at `deceleration` m/s² reached
        at `jerk` m/s³ (s = v²/2a + v·a/2j), the deceleration limiting its horizontal
        acceleration until its next command (an autopilot's own hold entered at speed)."""
        v = self.v[i].copy()
        v[2] = 0.0
        self.hold(i)
        a = min(deceleration, self.model.max_accel_h)
        self.target[i] += v * (float(np.hypot(v[0], v[1])) / (2.0 * a) + a / (2.0 * jerk))
        self.accel_h[i] = a

    def brake(self, i: int) -> None:
        """Stop vehicle i (velocity 0) and keep it there."""
        self.accel_h[i] = self.model.max_accel_h
        self.ctl[i] = CTL_VEL
        self.vel_sp[i] = 0.0
        self.acc_sp[i] = 0.0
        self.deadline[i] = np.inf
        self.watch[i] = False

    def set_position(
        self, i: int, target: Array, vel: Array | None = None, acc: Array | None = None
    ) -> None:
        self.accel_h[i] = self.model.max_accel_h
        self.ctl[i] = CTL_POS
        self.target[i] = target
        self.vel_sp[i] = 0.0 if vel is None else vel
        self.acc_sp[i] = 0.0 if acc is None else acc
        self.watch[i] = False

    def set_velocity(self, i: int, vel: Array, acc: Array | None = None) -> None:
        self.accel_h[i] = self.model.max_accel_h
        self.ctl[i] = CTL_VEL
        self.vel_sp[i] = vel
        self.acc_sp[i] = 0.0 if acc is None else acc
        self.watch[i] = False

    def set_acceleration(self, i: int, acc: Array) -> None:
        self.accel_h[i] = self.model.max_accel_h
        self.ctl[i] = CTL_ACC
        self.acc_sp[i] = acc
        self.watch[i] = False

    def land(self, i: int) -> None:
        self.accel_h[i] = self.model.max_accel_h
        self.ctl[i] = CTL_LAND
        self.target[i] = self.p[i]
        self.vel_sp[i] = 0.0
        self.acc_sp[i] = 0.0
        self.watch[i] = False

    def on_ground(self, i: int) -> bool:
        return bool(self.p[i, 2] <= self.ground + GROUND_TOL)

    def height(self, i: int) -> float:
        """Height above home (m)."""
        return float(self.p[i, 2] - self.home[i, 2])

    # -- physics -----------------------------------------------------------------------------

    def velocity_command(self) -> tuple[Array, Array]:
        """(v_cmd, a_ff), both (N, 3) ENU, for the current controller of every vehicle."""
        ctl = self.ctl
        err = self.target - self.p
        v_pos = self.vel_sp + AUTOPILOT_POSITION_GAIN * err
        h = np.hypot(v_pos[:, 0], v_pos[:, 1])
        scale = np.minimum(1.0, self.speed_h / np.maximum(h, 1e-9))
        v_pos[:, :2] *= scale[:, None]
        v_pos[:, 2] = np.clip(v_pos[:, 2], -self.speed_dn, self.speed_up)
        land = ctl == CTL_LAND
        v_pos[land, 2] = -self.land_speed[land]
        v_cmd = np.where((ctl == CTL_POS)[:, None] | land[:, None], v_pos, self.vel_sp)
        v_cmd = np.where((ctl == CTL_ACC)[:, None], self.v, v_cmd)
        idle = (ctl == CTL_IDLE) | ~self.armed | (self.t < self.liftoff)
        v_cmd[idle] = 0.0
        a_ff = np.where(idle[:, None] | land[:, None], 0.0, self.acc_sp)
        return v_cmd, a_ff

    def step(self) -> Events:
        """Advance every vehicle by dt (simulated s), each flying the command of
        `model.delay` s ago (a disarmed one none); return what happened."""
        v_cmd, a_ff = self._late.push(self.velocity_command())
        v_cmd = np.where(self.armed[:, None], v_cmd, 0.0)
        a_ff = np.where(self.armed[:, None], a_ff, 0.0)
        self.gust = gust_step(self.gust, self.model, self.dt, self.rng)
        self.gust[~self.armed] = 0.0  # no wind moves a vehicle resting on the ground
        self.p, self.v, self.a = step(
            self.p, self.v, self.a, v_cmd, self.model, self.dt, self.ground, a_ff, self.gust,
            self.accel_h, self.accel_v,
        )  # fmt: skip
        self.ticks += 1
        self.t = self.ticks * self.dt
        self.consumed_mah += self.armed * (ARMED_CURRENT * 1000.0 / 3600.0 * self.dt)
        dist = np.linalg.norm(self.target - self.p, axis=1)
        arrived = np.flatnonzero(self.watch & (self.ctl == CTL_POS) & (dist < ARRIVAL_TOL))
        self.watch[arrived] = False
        down = np.flatnonzero(
            (self.ctl == CTL_LAND) & (self.p[:, 2] <= self.ground + 0.01) & self.armed
        )
        self.p[down, 2] = self.ground  # landed: sit on the ground
        self.v[down] = 0.0
        self.a[down] = 0.0
        expired = np.flatnonzero(self.t >= self.deadline)
        self.deadline[expired] = np.inf
        return Events(arrived, down, expired)

    def battery_fraction(self) -> Array:
        """(N,) remaining charge, 0..1."""
        frac: Array = np.clip(1.0 - self.consumed_mah / self.capacity_mah, 0.0, 1.0)
        return frac

    def battery_volts(self) -> Array:
        return VOLTS_EMPTY + (VOLTS_FULL - VOLTS_EMPTY) * self.battery_fraction()

    def current_amps(self) -> Array:
        return self.armed * ARMED_CURRENT
