"""Whole-body reference trajectories for the §5 experiments: a platform path and the TCP carried on it.

A trajectory gives, at time t, the platform's pose (x, y, yaw in odom; yaw along the path's tangent)
and the TCP's pose, which is the platform pose composed with a TCP offset in the platform frame (the
offset may move: the arc experiment draws a circle with it). Velocities are the exact time
derivatives, taken by a central difference of the analytic positions (step ``DIFF_STEP``; the
truncation error is ~1e-9 of the path's speed).

Paths start and end at rest: the speed along the path ramps up and down with a raised cosine over
``ramp`` seconds, so the reference has no velocity jump.
"""
from __future__ import annotations

import bisect
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

DIFF_STEP = 1e-4
"""s, central-difference step for the trajectory's velocities."""


@dataclass(frozen=True)
class TrajectorySample:
    """The desired whole-body state at one instant (odom frame)."""

    tcp_position: NDArray[np.float64]          # m
    tcp_velocity: NDArray[np.float64]          # m/s
    tcp_rotation: NDArray[np.float64]          # 3x3
    tcp_angular_velocity: NDArray[np.float64]  # rad/s
    base_pose: NDArray[np.float64]             # x m, y m, yaw rad
    base_velocity: NDArray[np.float64]         # x_dot, y_dot m/s, yaw_dot rad/s (odom frame)


def _cubic(knots: list[float], coefficients: list[list[float]], s: float) -> float:
    """A cubic spline (scipy's ``CubicSpline``: its knots, its ``c.T``) at ``s``, extrapolated beyond the ends, in
    scipy's own order of operations (the same float), without its per-call overhead."""
    i = min(max(bisect.bisect_right(knots, s) - 1, 0), len(knots) - 2)
    c3, c2, c1, c0 = coefficients[i]
    u = s - knots[i]
    return c0 + c1 * u + c2 * (u * u) + c3 * (u * u * u)


def rotation_z(yaw: float) -> NDArray[np.float64]:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class SpeedProfile:
    """Arc length s(t) at cruise speed ``speed`` (m/s), raised-cosine ramps of ``ramp`` s at both ends."""

    speed: float
    duration: float
    ramp: float = 3.0

    def __post_init__(self) -> None:
        if not (self.speed >= 0 and self.duration > 0 and 0 < self.ramp <= self.duration / 2):
            raise ValueError(f"need speed >= 0, duration > 0 and 0 < ramp <= duration / 2, got {self}")

    def _ramp_distance(self, t: float) -> float:
        """Distance covered t s into a ramp-up (the integral of speed (1 - cos(pi t / ramp)) / 2)."""
        return 0.5 * self.speed * (t - self.ramp / math.pi * math.sin(math.pi * t / self.ramp))

    def distance(self, t: float) -> float:
        t = min(max(t, 0.0), self.duration)
        full_ramp = self._ramp_distance(self.ramp)
        if t <= self.ramp:
            return self._ramp_distance(t)
        cruise_end = self.duration - self.ramp
        if t <= cruise_end:
            return full_ramp + self.speed * (t - self.ramp)
        return full_ramp + self.speed * (cruise_end - self.ramp) + full_ramp - self._ramp_distance(self.duration - t)


class StadiumPath:
    """Two straights of ``length`` joined by half turns of ``radius``, counter-clockwise from the origin,
    heading +x. The turns are the large-curvature part where the platform turns.

    With ``transition`` > 0 each turn enters and leaves through a clothoid of that length (curvature
    linear in arc length), so the curvature, hence the yaw rate, has no step: a platform whose wheels
    have finite acceleration can follow it. Each turn still turns by pi: its arc is pi R - transition
    long. Positions are integrated once on a fine grid and interpolated by cubic splines.
    """

    GRID = 0.005
    """m, arc-length step of the integrated positions."""

    def __init__(self, length: float, radius: float, transition: float = 0.0) -> None:
        if not (length >= 0 and radius > 0 and 0 <= transition < math.pi * radius):
            raise ValueError(f"need length >= 0, radius > 0 and 0 <= transition < pi radius, got {length}, "
                             f"{radius}, {transition}")
        from scipy.interpolate import CubicSpline

        self.length, self.radius, self.transition = float(length), float(radius), float(transition)
        k = 1.0 / radius
        turn = [(transition, 0.0, k), (math.pi * radius - transition, k, k), (transition, k, 0.0)]
        self._segments = [s for s in [(length, 0.0, 0.0), *turn, (length, 0.0, 0.0), *turn] if s[0] > 0]
        self._starts = np.cumsum([0.0] + [s[0] for s in self._segments]).tolist()
        self._heading0 = np.cumsum([0.0] + [ell * (k0 + k1) / 2 for ell, k0, k1 in self._segments]).tolist()
        self.perimeter = float(self._starts[-1])
        # Each segment is smooth (the curvature is only piecewise linear): one spline per segment, so no
        # spline smooths across a joint. Kept as (knots, x coefficients, y coefficients) for ``_cubic``.
        self._splines: list[tuple[list[float], list[list[float]], list[list[float]]]] = []
        x0 = y0 = 0.0
        for i, (ell, _, _) in enumerate(self._segments):
            grid = np.linspace(self._starts[i], self._starts[i] + ell, max(2, int(math.ceil(ell / self.GRID))) + 1)
            heading = np.array([self._heading(x, i) for x in grid])
            mid = np.array([self._heading(x, i) for x in 0.5 * (grid[1:] + grid[:-1])])
            step = np.diff(grid)
            # Simpson's rule per interval: O(step^4) for the segment's smooth heading.
            dx = step / 6 * (np.cos(heading[:-1]) + 4 * np.cos(mid) + np.cos(heading[1:]))
            dy = step / 6 * (np.sin(heading[:-1]) + 4 * np.sin(mid) + np.sin(heading[1:]))
            xs, ys = x0 + np.concatenate([[0.0], np.cumsum(dx)]), y0 + np.concatenate([[0.0], np.cumsum(dy)])
            self._splines.append((grid.tolist(), CubicSpline(grid, xs).c.T.tolist(),
                                  CubicSpline(grid, ys).c.T.tolist()))
            x0, y0 = float(xs[-1]), float(ys[-1])

    def _segment(self, s: float) -> int:
        return min(bisect.bisect_right(self._starts, s) - 1, len(self._segments) - 1)

    def _heading(self, s: float, i: int | None = None) -> float:
        i = self._segment(s) if i is None else i
        ell, k0, k1 = self._segments[i]
        u = s - self._starts[i]
        return float(self._heading0[i] + k0 * u + (k1 - k0) * u * u / (2 * ell))

    def pose(self, s: float) -> NDArray[np.float64]:
        """(x, y, heading) at arc length ``s`` (wraps around; the heading keeps counting turns)."""
        return np.array(self.point(s))

    def point(self, s: float) -> tuple[float, float, float]:
        """``pose`` as floats."""
        laps, s = divmod(s, self.perimeter)
        i = self._segment(s)
        knots, x, y = self._splines[i]
        return _cubic(knots, x, s), _cubic(knots, y, s), self._heading(s, i) + 2 * math.pi * laps

    def curvature(self, s: float) -> float:
        s = s % self.perimeter
        i = self._segment(s)
        ell, k0, k1 = self._segments[i]
        return k0 + (k1 - k0) * (s - self._starts[i]) / ell


class StraightPath:
    """Straight ahead along +x from the origin."""

    perimeter = math.inf

    def pose(self, s: float) -> NDArray[np.float64]:
        return np.array(self.point(s))

    def point(self, s: float) -> tuple[float, float, float]:
        return s, 0.0, 0.0

    def curvature(self, s: float) -> float:
        return 0.0


class CirclePath:
    """A circle of ``radius`` through the origin, counter-clockwise, heading +x at the start."""

    def __init__(self, radius: float) -> None:
        if radius <= 0:
            raise ValueError(f"need radius > 0, got {radius}")
        self.radius = float(radius)
        self.perimeter = 2.0 * math.pi * self.radius

    def pose(self, s: float) -> NDArray[np.float64]:
        return np.array(self.point(s))

    def point(self, s: float) -> tuple[float, float, float]:
        a = s / self.radius
        return self.radius * math.sin(a), self.radius * (1.0 - math.cos(a)), a

    def curvature(self, s: float) -> float:
        return 1.0 / self.radius


class WholeBodyTrajectory:
    """A platform path run at a speed profile, with the TCP at ``tcp_offset(t)`` in the platform frame and the
    tool's orientation ``tool_rotation`` relative to the platform."""

    def __init__(self, path: StadiumPath | CirclePath | StraightPath, profile: SpeedProfile,
                 tcp_offset: Callable[[float], NDArray[np.float64]], tool_rotation: NDArray[np.float64],
                 start_pose: NDArray[np.float64] | None = None) -> None:
        self.path, self.profile, self.tcp_offset = path, profile, tcp_offset
        self.tool_rotation = np.asarray(tool_rotation, float)
        self.start = np.zeros(3) if start_pose is None else np.asarray(start_pose, float)
        self._start = tuple(self.start.tolist())
        self.duration = profile.duration

    def base_pose(self, t: float) -> NDArray[np.float64]:
        return np.array(self._base(t))

    def _base(self, t: float) -> tuple[float, float, float]:
        """``base_pose`` as floats."""
        lx, ly, lyaw = self.path.point(self.profile.distance(t))
        x, y, yaw = self._start
        c, s = math.cos(yaw), math.sin(yaw)
        return x + c * lx - s * ly, y + s * lx + c * ly, yaw + lyaw

    def tcp_position(self, t: float, base: NDArray[np.float64] | tuple[float, float, float] | None = None
                     ) -> NDArray[np.float64]:
        """The TCP at ``t`` (``base``: the platform pose at ``t``, if already known)."""
        x, y, yaw = self._base(t) if base is None else base
        return np.array([x, y, 0.0]) + rotation_z(yaw) @ self.tcp_offset(t)

    def curvature(self, t: float) -> float:
        return self.path.curvature(self.profile.distance(t)) if self.profile.distance(t) > 0 else 0.0

    def sample(self, t: float) -> TrajectorySample:
        h = DIFF_STEP
        base, ahead, behind = self._base(t), self._base(t + h), self._base(t - h)
        base_velocity = [(a - b) / (2 * h) for a, b in zip(ahead, behind, strict=True)]
        tcp_velocity = (self.tcp_position(t + h, ahead) - self.tcp_position(t - h, behind)) / (2 * h)
        return TrajectorySample(self.tcp_position(t, base), tcp_velocity, rotation_z(base[2]) @ self.tool_rotation,
                                np.array([0.0, 0.0, base_velocity[2]]), np.array(base), np.array(base_velocity))


def fixed_offset(offset: NDArray[np.float64]) -> Callable[[float], NDArray[np.float64]]:
    """A TCP held still in the platform frame."""
    offset = np.asarray(offset, float).copy()
    return lambda t: offset


def circle_offset(centre: NDArray[np.float64], radius: float, period: float, duration: float, ramp: float = 3.0
                  ) -> Callable[[float], NDArray[np.float64]]:
    """A TCP that draws a circle of ``radius`` in the platform's vertical x-z plane around ``centre``, one turn
    per ``period`` s at cruise, from rest at the circle's lowest point to rest after ``duration`` s."""
    centre = np.asarray(centre, float).copy()
    profile = SpeedProfile(2 * math.pi * radius / period, duration, ramp)

    def offset(t: float) -> NDArray[np.float64]:
        a = profile.distance(t) / radius
        return centre + radius * np.array([math.sin(a), 0.0, 1.0 - math.cos(a)]) - np.array([0.0, 0.0, radius])
    return offset
