"""Ground-truth trajectories: the Gerono eight a wheeled robot is asked to drive, any planar
body twist integrated exactly, and a body tumbling in 3-D.

The eight
=========
A lemniscate of Gerono with lobe length ``a`` and lobe width ``b``, in its own frame::

    G(phi) = (a sin(phi), b sin(phi) cos(phi)),   phi = 2 pi (t - t0) / period

It passes through its crossing point at phi = 0, pi, 2pi, ...; the right lobe (x_G > 0) is
driven clockwise, the left one counter-clockwise, and at phi = 0 its tangent points at
psi0 = atan2(b, a). In the world the eight is centred at ``c``, turned by ``theta(t) =
orientation + precession (t - t0)`` (a precessing eight sweeps every direction)::

    P(t) = c + Rz(theta(t)) G(phi(t))

With ``orientation = -psi0``, no centre and no precession the robot starts at the origin
heading +x. The commanded body twist is the curve's speed and turn rate (rotation-invariant, so
computed in the turning frame, with k = precession / phi_dot and J the 90-degree turn)::

    w1 = G' + k J G,   w2 = G'' + 2 k J G' - k^2 G     (derivatives with respect to phi)
    v  = phi_dot |w1|,  w_z = phi_dot (w1 x w2) / |w1|^2

|w1| never vanishes for |k| sqrt(a^2 + b^2/4) < min |G'|, so v > 0 everywhere.

Planar twists, tumbling
=======================
:class:`PlanarTwistScenario` holds a given body twist ``(v_x, v_y, w_z)(t)`` at its value at
each tick interval's midpoint and integrates it exactly (:func:`roamfree.sim.maths.
integrate_planar`); motion is planar (z = 0, roll = pitch = 0) from ``[0, 0, 0, 1, 0, 0, 0]``.
:class:`TumblingScenario` turns a body about all three axes (see its docstring).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Callable, ClassVar

import numpy as np

from . import checks
from .maths import advance_planar, canonical_quat, integrate_planar, planar_to_pose, twist_step
from .readings import GroundTruth, Readings
from .scenario import Scenario

Twist = Callable[[np.ndarray], tuple]


@dataclasses.dataclass(frozen=True)
class GeronoEight:
    """The eight P(t) of the module docstring. ``orientation`` None: -atan2(b, a), i.e. the
    robot leaves the crossing point heading +x; ``precession`` in rad/s."""

    period: float
    lobe_length: float
    lobe_width: float
    centre: tuple[float, float] = (0.0, 0.0)
    orientation: float | None = None
    precession: float = 0.0
    t0: float = 0.0

    @property
    def base_orientation(self) -> float:
        return -math.atan2(self.lobe_width, self.lobe_length) if self.orientation is None else self.orientation

    def _curve(self, t):
        """Phase rate, and G, G', G'' (derivatives w.r.t. phi) at times t."""
        a, b = self.lobe_length, self.lobe_width
        phi_dot = 2.0 * np.pi / self.period
        phi = phi_dot * (np.asarray(t, dtype=float) - self.t0)
        s, c = np.sin(phi), np.cos(phi)
        s2, c2 = np.sin(2 * phi), np.cos(2 * phi)
        g = (a * s, 0.5 * b * s2)
        dg = (a * c, b * c2)
        ddg = (-a * s, -2.0 * b * s2)
        return phi_dot, g, dg, ddg

    def position(self, t) -> np.ndarray:
        """Path position(s) [x, y] at time(s) t."""
        _, (gx, gy), _, _ = self._curve(t)
        theta = self.base_orientation
        if self.precession:
            theta = theta + self.precession * (np.asarray(t, dtype=float) - self.t0)
        c, s = np.cos(theta), np.sin(theta)
        return np.stack([c * gx - s * gy + self.centre[0], s * gx + c * gy + self.centre[1]], axis=-1)

    def commanded_twist(self, t):
        """Forward speed v [m/s] and yaw rate w_z [rad/s] along the path at time(s) t."""
        phi_dot, (gx, gy), (dx, dy), (ddx, ddy) = self._curve(t)
        if self.precession:
            k = self.precession / phi_dot
            dx, dy, ddx, ddy = dx - k * gy, dy + k * gx, ddx - 2 * k * dy - k * k * gx, ddy + 2 * k * dx - k * k * gy
        speed2 = dx * dx + dy * dy
        v = phi_dot * np.sqrt(speed2)
        w = phi_dot * (dx * ddy - dy * ddx) / speed2
        return v, w

    @property
    def start_state(self) -> tuple[float, float, float]:
        """[x, y, heading] at t0: the crossing point, along the tangent (G(0) = 0, so the
        precession does not turn it)."""
        return (self.centre[0], self.centre[1], self.base_orientation + math.atan2(self.lobe_width, self.lobe_length))


@dataclasses.dataclass(frozen=True)
class PlanarTwistScenario(Scenario):
    """A planar robot driven by the body twist ``twist(t) -> (v_x, v_y, omega_z)`` (arrays in,
    arrays out; m/s, rad/s), integrated exactly at constant twist over each reading interval.

    duration : simulated time after t0 [s], truncated to whole intervals
    rate     : kinematic reading rate [Hz] (the interval grid)
    seed     : non-negative int, root of the noise sub-streams
    t0       : start time [s]; the pose at t0 is [0, 0, 0, 1, 0, 0, 0]
    """

    twist: Twist | None = None
    duration: float = 30.0
    rate: float = 50.0
    seed: int = 0
    t0: float = 0.0

    positive_fields: ClassVar[tuple[str, ...]] = ("duration", "rate")

    def body_twist(self, t):
        """(v_x, v_y, omega_z) at time(s) t, before holding it per interval (vehicles override)."""
        if self.twist is None:
            raise ValueError("PlanarTwistScenario needs twist=callable(t) -> (v_x, v_y, omega_z)")
        vx, vy, w = self.twist(np.asarray(t, dtype=float))
        shape = np.shape(t)
        return tuple(np.broadcast_to(np.asarray(c, dtype=float), shape).copy() for c in (vx, vy, w))

    @functools.cached_property
    def interval_twist(self) -> np.ndarray:
        """(K, 3) [v_x, v_y, omega_z] held over intervals 1..K (the twist at their midpoints)."""
        mid = self.t0 + (np.arange(1, self.n_intervals + 1) - 0.5) / self.rate
        return np.stack(self.body_twist(mid), axis=-1)

    @functools.cached_property
    def _tick_states(self) -> np.ndarray:
        return integrate_planar(self.interval_twist, self.dt)

    def pose_at(self, t) -> np.ndarray:
        """Exact true pose(s) [x, y, z, qw, qx, qy, qz] at time(s) t in [t0, t_end]."""
        t = np.asarray(t, dtype=float)
        k = self.interval_index(t)
        tau = t - self.tick_times[k - 1]
        return planar_to_pose(advance_planar(self._tick_states[k - 1], self.interval_twist[k - 1], tau))

    def twist_at(self, t) -> np.ndarray:
        """True held twist(s) [v_x, v_y, omega_z] of the interval holding t."""
        return self.interval_twist[self.interval_index(t) - 1]

    def body_twist_at(self, t):
        """(v_O, w_O), each (..., 3), of the interval holding t."""
        vx, vy, w = np.moveaxis(self.twist_at(t), -1, 0)
        zeros = np.zeros_like(vx)
        return np.stack([vx, vy, zeros], axis=-1), np.stack([zeros, zeros, w], axis=-1)

    def ground_truth(self) -> GroundTruth:
        """True poses at t_0 .. t_K."""
        return GroundTruth(self.tick_times.copy(), planar_to_pose(self._tick_states))

    def gps(self, rate=5.0, displacement=(0.3, 0.0, 0.0), std=0.02, name: str = "gps") -> Readings:
        """As :meth:`Scenario.gps`, at 5 Hz by default."""
        return super().gps(rate, displacement, std, name)


@dataclasses.dataclass(frozen=True)
class TumblingScenario(Scenario):
    """A body tumbling about all three axes while it drifts, like a hand waving a sensor head
    through a figure-eight: the calibration motion a planar robot cannot make (a magnetometer's
    soft and hard iron need the field seen from many directions).

    Over interval ``(t_{k-1}, t_k]`` the robot-frame twist is constant, the smooth commanded
    twist at the interval midpoint tau (s from t0)::

        w_O = spin  [sin(2 pi tau / 7), sin(2 pi tau / 11 + 1), cos(2 pi tau / 13)]          (rad/s)
        v_O = speed [1 + 0.3 sin(2 pi tau / 5), 0.3 cos(2 pi tau / 9), 0.2 sin(2 pi tau / 6)]  (m/s)

    integrated exactly (:func:`roamfree.sim.maths.twist_step`) from the identity pose. Its master
    sensor is a GENERIC_ODOMETER read at every tick (:meth:`odometer`), e.g. a visual-inertial
    front end.

    duration : simulated time after t0 [s], truncated to whole ticks
    rate     : tick rate [Hz] of the motion intervals and of the master odometer
    spin     : amplitude of each angular-rate component [rad/s]
    speed    : mean forward speed [m/s]
    seed     : root of the noise sub-streams; t0 : start time [s]
    """

    duration: float = 30.0
    rate: float = 50.0
    spin: float = 1.5
    speed: float = 0.3
    seed: int = 0
    t0: float = 0.0

    positive_fields: ClassVar[tuple[str, ...]] = ("duration", "rate")

    def __post_init__(self):
        object.__setattr__(self, "spin", checks.finite("spin", self.spin))
        object.__setattr__(self, "speed", checks.finite("speed", self.speed))
        super().__post_init__()

    @property
    def encoder_rate(self) -> float:
        """The tick rate, under the name the wheeled scenarios use."""
        return self.rate

    def commanded_twist(self, t):
        """The smooth twist (v_O, w_O), each (..., 3), at time(s) t."""
        tau = np.asarray(t, dtype=float) - self.t0
        two_pi = 2.0 * np.pi
        w = self.spin * np.stack(
            [np.sin(two_pi * tau / 7.0), np.sin(two_pi * tau / 11.0 + 1.0), np.cos(two_pi * tau / 13.0)], axis=-1
        )
        v = self.speed * np.stack(
            [
                1.0 + 0.3 * np.sin(two_pi * tau / 5.0),
                0.3 * np.cos(two_pi * tau / 9.0),
                0.2 * np.sin(two_pi * tau / 6.0),
            ],
            axis=-1,
        )
        return v, w

    @functools.cached_property
    def _interval_twists(self):
        """(v, w), each (K, 3): the constant twist of intervals 1..K."""
        return self.commanded_twist(self.tick_times[1:] - 0.5 * self.dt)

    @functools.cached_property
    def _tick_poses(self):
        """(K+1, 3) positions and (K+1, 4) orientations at the ticks."""
        v, w = self._interval_twists
        p, q = [np.zeros(3)], [np.array([1.0, 0.0, 0.0, 0.0])]
        for k in range(self.n_intervals):
            pk, qk = twist_step(p[-1], q[-1], v[k], w[k], self.dt)
            p.append(pk)
            q.append(qk)
        return np.array(p), np.array(q)

    def pose_at(self, t) -> np.ndarray:
        """Exact true pose(s) (N, 7) at time(s) t in [t0, t_end]."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        k = self.interval_index(t)
        p0, q0 = self._tick_poses[0][k - 1], self._tick_poses[1][k - 1]
        v, w = self._interval_twists[0][k - 1], self._interval_twists[1][k - 1]
        p, q = twist_step(p0, q0, v, w, t - self.tick_times[k - 1])
        return np.concatenate([p, canonical_quat(q)], axis=-1)

    def body_twist_at(self, t):
        """True robot-frame twist (v_O, w_O), each (N, 3), of the interval containing t."""
        k = self.interval_index(np.atleast_1d(np.asarray(t, dtype=float)))
        return self._interval_twists[0][k - 1], self._interval_twists[1][k - 1]

    def default_feature_positions(self) -> np.ndarray:
        """(6, 3) points around the start, 1.5 m away along each axis."""
        return 1.5 * np.vstack([np.eye(3), -np.eye(3)])

    def odometer(
        self,
        displacement=(0.0, 0.0, 0.0),
        misalignment=(1.0, 0.0, 0.0, 0.0),
        std_v=0.02,
        std_w=0.01,
        name: str = "odometer",
    ) -> Readings:
        """GENERIC_ODOMETER at every tick t_1..t_K: z = [v_S, w_S] (6,) of the interval ending
        there, plus noise. cov = diag(std_v^2 I_3, std_w^2 I_3)."""
        return super().odometer(self.rate, displacement, misalignment, std_v, std_w, name)
