"""§5 reference trajectories: speed profiles, the stadium and circle paths, the TCP carried on the platform."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mobmanip_ros.core.trajectories import (
    CirclePath,
    SpeedProfile,
    StadiumPath,
    WholeBodyTrajectory,
    circle_offset,
    fixed_offset,
)


def derivative(f, t: float, h: float = 1e-5):
    return (np.asarray(f(t + h)) - np.asarray(f(t - h))) / (2 * h)


def test_speed_profile_starts_and_ends_at_rest_and_cruises_at_speed() -> None:
    p = SpeedProfile(0.3, 20.0, ramp=4.0)
    assert derivative(p.distance, 1e-4) == pytest.approx(0.0, abs=1e-3)
    assert derivative(p.distance, 20.0 - 1e-4) == pytest.approx(0.0, abs=1e-3)
    assert derivative(p.distance, 10.0) == pytest.approx(0.3)
    # A raised-cosine ramp covers half the distance a constant speed would: total = v (T - ramp).
    assert p.distance(20.0) == pytest.approx(0.3 * 16.0)
    t = np.linspace(0, 20, 2001)
    assert np.all(np.diff([p.distance(x) for x in t]) >= 0)
    with pytest.raises(ValueError):
        SpeedProfile(0.3, 5.0, ramp=4.0)


@pytest.mark.parametrize("path", [StadiumPath(2.0, 0.6), StadiumPath(2.0, 0.6, transition=0.5), CirclePath(1.2)])
def test_paths_are_continuous_closed_and_heading_along_the_tangent(path) -> None:
    s = np.linspace(0.0, path.perimeter, 4001)
    poses = np.array([path.pose(x) for x in s])
    steps = np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1)
    assert steps.max() < 1.01 * (s[1] - s[0])                       # no jumps at the segment joints
    np.testing.assert_allclose(path.pose(path.perimeter)[:2], path.pose(0.0)[:2], atol=1e-9)
    for x in np.linspace(0.013, path.perimeter - 0.017, 37):     # off the segment joints
        dxy = derivative(lambda u: path.pose(u)[:2], x)
        assert np.linalg.norm(dxy) == pytest.approx(1.0, abs=1e-6)   # parametrised by arc length
        heading = path.pose(x)[2]
        np.testing.assert_allclose(dxy, [math.cos(heading), math.sin(heading)], atol=1e-5)
        dheading = derivative(lambda u: path.pose(u)[2], x)
        assert dheading == pytest.approx(path.curvature(x), abs=1e-6)
    # The path closes in position and heading (one full turn); the heading carries on over laps.
    assert path.pose(path.perimeter)[2] == pytest.approx(2 * math.pi)
    assert path.pose(1.5 * path.perimeter)[2] == pytest.approx(path.pose(0.5 * path.perimeter)[2] + 2 * math.pi)


def test_clothoid_transitions_remove_the_curvature_step() -> None:
    sharp, smooth = StadiumPath(2.0, 0.5), StadiumPath(2.0, 0.5, transition=0.5)
    s = np.linspace(0.0, sharp.perimeter, 20001)
    assert np.max(np.abs(np.diff([sharp.curvature(x) for x in s]))) == pytest.approx(2.0)
    assert np.max(np.abs(np.diff([smooth.curvature(x) for x in np.linspace(0, smooth.perimeter, 20001)]))) < 0.01
    # Each turn still turns by pi: the far straight starts after transition + (pi R - transition) + transition.
    assert smooth.pose(2.0 + math.pi * 0.5 + 0.5)[2] == pytest.approx(math.pi, abs=1e-9)
    with pytest.raises(ValueError):
        StadiumPath(2.0, 0.5, transition=2.0)


def test_trajectory_velocities_match_speed_times_tangent_and_curvature() -> None:
    profile = SpeedProfile(0.2, 40.0)
    traj = WholeBodyTrajectory(StadiumPath(2.0, 0.6), profile, fixed_offset([0.8, 0.1, 0.8]), np.eye(3),
                               start_pose=np.array([1.0, -2.0, 0.5]))
    for t in (5.0, 14.0, 20.0, 30.0):
        sample = traj.sample(t)
        v = derivative(profile.distance, t)
        heading = sample.base_pose[2]
        np.testing.assert_allclose(sample.base_velocity[:2], v * np.array([math.cos(heading), math.sin(heading)]),
                                   atol=1e-6)
        assert sample.base_velocity[2] == pytest.approx(v * traj.curvature(t), abs=1e-6)
        # The TCP rides on the platform: its offset in the platform frame is fixed.
        c, s = math.cos(heading), math.sin(heading)
        local = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]]) @ (sample.tcp_position - [*sample.base_pose[:2], 0])
        np.testing.assert_allclose(local, [0.8, 0.1, 0.8], atol=1e-12)
        # TCP velocity of a rigid offset: v_base + omega x r.
        r = sample.tcp_position - np.array([*sample.base_pose[:2], 0.0])
        expected = np.array([*sample.base_velocity[:2], 0.0]) + np.cross([0, 0, sample.base_velocity[2]], r)
        np.testing.assert_allclose(sample.tcp_velocity, expected, atol=1e-6)
        np.testing.assert_allclose(sample.tcp_rotation[:2, 0], [c, s], atol=1e-12)


def test_circle_offset_draws_a_circle_from_its_lowest_point() -> None:
    centre, r = np.array([0.7, 0.1, 0.9]), 0.15
    offset = circle_offset(centre, r, period=20.0, duration=60.0)
    np.testing.assert_allclose(offset(0.0), centre - [0, 0, r], atol=1e-12)
    for t in np.linspace(0, 60, 97):
        assert np.linalg.norm(offset(t) - centre) == pytest.approx(r)
        assert offset(t)[1] == pytest.approx(centre[1])
    assert np.linalg.norm(derivative(offset, 30.0)) == pytest.approx(2 * math.pi * r / 20.0)
    assert np.linalg.norm(derivative(offset, 60.0 - 1e-4)) == pytest.approx(0.0, abs=1e-3)


def test_spline_evaluated_as_scipy_evaluates_it() -> None:
    """The stadium's splines are evaluated from their coefficients: the same floats as scipy's own call, at the
    knots, between them and beyond both ends."""
    from scipy.interpolate import CubicSpline

    from mobmanip_ros.core.trajectories import _cubic

    rng = np.random.default_rng(5)
    knots = np.cumsum(rng.uniform(0.004, 0.006, 300))
    spline = CubicSpline(knots, np.sin(3 * knots) + rng.normal(0, 0.01, knots.size))
    points = np.concatenate([knots, rng.uniform(knots[0] - 0.01, knots[-1] + 0.01, 5000)])
    ours = [_cubic(knots.tolist(), spline.c.T.tolist(), s) for s in points.tolist()]
    assert ours == spline(points).tolist()
