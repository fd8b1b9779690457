"""Motion profiles and Cartesian paths: plain numpy, no simulator.

Every motion of the hand is timed by a trapezoidal speed profile on the distance it travels:
constant acceleration up to the speed cap, cruise, constant deceleration to rest (a triangle when
the path is too short to reach the cap).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]  # x, y, z, w (pybullet's order)


def profile_duration(distance: float, v_max: float, a_max: float) -> float:
    """Seconds a trapezoidal profile takes to cover `distance` from rest to rest."""
    if distance <= 0.0:
        return 0.0
    if distance >= v_max * v_max / a_max:
        return distance / v_max + v_max / a_max
    return 2.0 * math.sqrt(distance / a_max)


def profile_peak(distance: float, v_max: float, a_max: float) -> float:
    """The highest speed the profile reaches: the cap, or less on a short line."""
    return min(v_max, math.sqrt(max(distance, 0.0) * a_max))


def trapezoid(distance: float, v_max: float, a_max: float, dt: float) -> NDArray[np.float64]:
    """Distance along the line after each step of `dt`, ending exactly at `distance`.

    The last sample is the first step at or after the profile's end, so the motion takes a
    whole number of steps.
    """
    if v_max <= 0.0 or a_max <= 0.0:
        raise ValueError("speed and acceleration caps must be positive")
    total = profile_duration(distance, v_max, a_max)
    steps = max(1, math.ceil(total / dt - 1e-9))
    t = np.arange(1, steps + 1, dtype=np.float64) * dt
    peak = profile_peak(distance, v_max, a_max)
    t_acc = peak / a_max
    t_dec = total - t_acc
    s = np.where(
        t < t_acc,
        0.5 * a_max * t * t,
        np.where(
            t < t_dec,
            0.5 * a_max * t_acc * t_acc + peak * (t - t_acc),
            distance - 0.5 * a_max * np.square(np.maximum(total - t, 0.0)),
        ),
    )
    s[-1] = distance
    return np.clip(s, 0.0, distance)


def slerp(q0: Quat, q1: Quat, u: float) -> Quat:
    """Spherical interpolation between unit quaternions, u in [0, 1]."""
    a = np.asarray(q0, dtype=np.float64)
    b = np.asarray(q1, dtype=np.float64)
    dot = float(a @ b)
    if dot < 0.0:
        b, dot = -b, -dot
    if dot > 0.9995:
        out = a + u * (b - a)
    else:
        theta = math.acos(dot)
        out = (math.sin((1 - u) * theta) * a + math.sin(u * theta) * b) / math.sin(theta)
    out /= np.linalg.norm(out)
    return (float(out[0]), float(out[1]), float(out[2]), float(out[3]))


def slerp_many(q0: Quat, q1: Quat, u: NDArray[np.float64]) -> NDArray[np.float64]:
    """`slerp` at every fraction in `u`: shape (len(u), 4)."""
    a = np.asarray(q0, dtype=np.float64)
    b = np.asarray(q1, dtype=np.float64)
    dot = float(a @ b)
    if dot < 0.0:
        b, dot = -b, -dot
    u = np.asarray(u, dtype=np.float64)[:, None]
    if dot > 0.9995:
        out = a[None, :] + u * (b - a)[None, :]
    else:
        theta = math.acos(dot)
        out = (np.sin((1 - u) * theta) * a[None, :] + np.sin(u * theta) * b[None, :]) / math.sin(
            theta
        )
    result: NDArray[np.float64] = out / np.linalg.norm(out, axis=1, keepdims=True)
    return result


def line_waypoints(
    start: Vec3, end: Vec3, spacing: float
) -> tuple[NDArray[np.float64], list[Vec3]]:
    """Waypoints at most `spacing` metres apart (at least the two ends) on the straight line.

    Returns each waypoint's distance from the start, and its position.
    """
    a = np.asarray(start, dtype=np.float64)
    b = np.asarray(end, dtype=np.float64)
    length = float(np.linalg.norm(b - a))
    n = max(1, math.ceil(length / spacing))
    u = np.linspace(0.0, 1.0, n + 1)
    points: list[Vec3] = []
    for ui in u:
        x, y, z = a + ui * (b - a)
        points.append((float(x), float(y), float(z)))
    return u * length, points


def timed(
    s: NDArray[np.float64],
    q: NDArray[np.float64],
    v_max: float,
    a_max: float,
    dt: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-step joint targets and joint velocities for a path `q(s)` timed by a trapezoid.

    `s` is the hand's travelled distance at each sample of `q` (shape (n, joints)); joints are
    interpolated linearly in `s` between samples. The velocities are the targets' finite
    differences, which the position controller uses as feed-forward.
    """
    st = trapezoid(float(s[-1]), v_max, a_max, dt)
    targets = np.empty((st.size, q.shape[1]), dtype=np.float64)
    for j in range(q.shape[1]):
        targets[:, j] = np.interp(st, s, q[:, j])
    previous = np.vstack([q[:1], targets[:-1]])
    return targets, (targets - previous) / dt
