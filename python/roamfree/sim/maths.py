"""The simulator's common maths: rotations in (w, x, y, z) order, the exact integration of a
constant body twist (planar and 3-D), and the kinematics of a sensor frame.

Conventions (those of :mod:`roamfree.sim`)
==========================================
* Quaternions are Hamilton, ordered (w, x, y, z); ``R(q) v = q v q*``. Functions broadcast over
  leading axes. A pose quaternion rotates robot-frame vectors into the world frame.
* A sensor S sits at displacement ``S`` (its origin in the robot frame O) with misalignment
  ``q_OS`` (its orientation in O), so ``p_S = p + R S``, ``q_WS = q (x) q_OS`` and, for a
  robot-frame twist (v_O, w_O), ``v_S = R_OS^T (v_O + w_O x S)``, ``w_S = R_OS^T w_O``.

Constant-twist motion
=====================
Every simulated truth holds the body twist constant over each tick interval and integrates it
exactly. In 3-D, over a time s: ``q(s) = q (x) exp(w s)``, ``p(s) = p + R J(w s) v s``, with J
the left Jacobian of SO(3). In the plane, with heading theta and body velocity b = (v_x, v_y)::

    theta(tau) = theta + w tau
    p(tau)     = p + |b| tau sinc(w tau / 2) [cos(theta + beta + w tau/2), sin(...)],  beta = atan2(v_y, v_x)

(a circular arc, a straight line at w = 0). Pure numpy.
"""

from __future__ import annotations

import numpy as np

from ..quaternions import canonical_quat, quat_conj, quat_exp, quat_mul, quat_to_rot, rot_to_quat  # noqa: F401

# --------------------------------------------------------------------------
# Quaternions, all (w, x, y, z)
# --------------------------------------------------------------------------


def wrap_angle(a):
    """Wrap angles to (-pi, pi]."""
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


def yaw_to_quat(yaw):
    """Quaternion of a rotation by ``yaw`` about +z; the yaw is wrapped to
    (-pi, pi] first so that w >= 0. Shape (...,) -> (..., 4)."""
    yaw = np.asarray(yaw, dtype=float)
    half = 0.5 * wrap_angle(yaw)
    zeros = np.zeros_like(half)
    return np.stack([np.cos(half), zeros, zeros, np.sin(half)], axis=-1)


def hat(w):
    """Cross-product matrices (..., 3, 3) of vectors (..., 3)."""
    x, y, z = np.moveaxis(np.asarray(w, dtype=float), -1, 0)
    o = np.zeros_like(x)
    return np.stack([np.stack([o, -z, y], -1), np.stack([z, o, -x], -1), np.stack([-y, x, o], -1)], -2)


def left_jacobian(theta):
    """J(theta) = I + (1 - cos t)/t^2 [theta]x + (t - sin t)/t^3 [theta]x^2, t = |theta|; (..., 3, 3)."""
    theta = np.asarray(theta, dtype=float)
    t2 = np.sum(theta * theta, axis=-1)[..., None, None]
    t = np.sqrt(t2)
    small = t2 < 1e-8
    safe = np.where(small, 1.0, t)
    a = np.where(small, 0.5 - t2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    b = np.where(small, 1.0 / 6.0 - t2 / 120.0, (safe - np.sin(safe)) / safe**3)
    K = hat(theta)
    return np.eye(3) + a * K + b * (K @ K)


# --------------------------------------------------------------------------
# Constant-twist motion
# --------------------------------------------------------------------------


def twist_step(p, q, v, w, s):
    """Pose (p, q) reached from (p, q) by the constant body twist (v, w) in time s (broadcasts)."""
    s = np.asarray(s, dtype=float)[..., None]
    travel = np.einsum("...ij,...j->...i", left_jacobian(w * s), v * s)
    p_next = p + np.einsum("...ij,...j->...i", quat_to_rot(q), travel)
    q_next = quat_mul(q, quat_exp(w * s))
    return p_next, q_next / np.linalg.norm(q_next, axis=-1, keepdims=True)


def arc(v, w, theta, tau):
    """Displacement (dx, dy) after moving for tau at constant speed v and yaw rate w, starting
    along direction theta.

    Chord length is v tau sinc(w tau / 2), along the mean direction theta + w tau/2;
    np.sinc(x) = sin(pi x)/(pi x), hence the division by pi. This is exact for
    arcs and reduces smoothly to a straight line at w = 0.
    """
    half = 0.5 * w * tau
    chord = v * tau * np.sinc(half / np.pi)
    mean_heading = theta + half
    return chord * np.cos(mean_heading), chord * np.sin(mean_heading)


def advance_planar(states, twists, tau):
    """Planar states [x, y, heading] (..., 3) after holding body twists [v_x, v_y, w] (..., 3)
    for tau."""
    states = np.asarray(states, dtype=float)
    vx, vy, w = np.moveaxis(np.asarray(twists, dtype=float), -1, 0)
    dx, dy = arc(np.hypot(vx, vy), w, states[..., 2] + np.arctan2(vy, vx), tau)
    return np.stack([states[..., 0] + dx, states[..., 1] + dy, states[..., 2] + w * tau], axis=-1)


def integrate_planar(twists, dt, start=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(K+1, 3) planar states [x, y, unwrapped heading] at the ticks, from ``start`` through K
    intervals of length dt, each at its constant twist [v_x, v_y, w] (rows of ``twists``)."""
    vx, vy, w = np.asarray(twists, dtype=float).T
    x0, y0, theta0 = (float(c) for c in start)
    # running sums (not a loop of poses): the same additions in the same order, no drift
    theta = np.concatenate([[theta0], theta0 + np.cumsum(w * dt)])
    dx, dy = arc(np.hypot(vx, vy), w, theta[:-1] + np.arctan2(vy, vx), dt)
    x = np.concatenate([[x0], x0 + np.cumsum(dx)])
    y = np.concatenate([[y0], y0 + np.cumsum(dy)])
    return np.stack([x, y, theta], axis=-1)


def planar_to_pose(state) -> np.ndarray:
    """[x, y, heading] (..., 3) -> [x, y, 0, qw, 0, 0, qz] (..., 7)."""
    state = np.asarray(state, dtype=float)
    q = yaw_to_quat(state[..., 2])
    return np.concatenate([state[..., :2], np.zeros(state.shape[:-1] + (1,)), q], axis=-1)


# --------------------------------------------------------------------------
# The sensor frame
# --------------------------------------------------------------------------


def sensor_frame(poses, displacement, misalignment):
    """World position (N, 3), orientation q_WS (N, 4, w >= 0) and R_WS (N, 3, 3) of a sensor
    at ``displacement`` with misalignment q_OS, for robot poses (N, 7)."""
    poses = np.asarray(poses, dtype=float)
    R_wo = quat_to_rot(poses[:, 3:])
    q_ws = canonical_quat(quat_mul(poses[:, 3:], misalignment))
    return poses[:, :3] + R_wo @ np.asarray(displacement, dtype=float), q_ws, quat_to_rot(q_ws)


def sensor_twist(v_o, w_o, displacement, misalignment):
    """Sensor-frame twist (v_S, w_S), each (N, 3), of the robot-frame twist (v_O, w_O)."""
    R_os = quat_to_rot(misalignment)
    # row-vector form: (R^T x)^T = x^T R
    return (v_o + np.cross(w_o, displacement)) @ R_os, w_o @ R_os
