"""Ruckig segments: limits respected by the sampled stream (finite differences), exact goal."""
import math

import numpy as np
import pytest

from crog_ros.robot import ur5e
from crog_ros.robot.trajectory import (
    JointLimits,
    StreamTiming,
    TrajectoryError,
    check_stream,
    plan_segment,
)


@pytest.mark.parametrize("rate", [125.0, 500.0])
def test_random_segments_respect_limits(rate):
    rng = np.random.default_rng(int(rate))
    limits = JointLimits()
    dt = 1.0 / rate
    for _ in range(100):
        a = rng.uniform(-3, 3, 6)
        b = np.clip(a + rng.uniform(-2.5, 2.5, 6), -3.1, 3.1)
        scale = float(rng.choice([1.0, 0.5, 0.2]))
        seg = plan_segment(a, b, limits, dt, scale)
        np.testing.assert_array_equal(seg.positions[0], a)
        np.testing.assert_array_equal(seg.positions[-1], b)  # exactly the goal
        np.testing.assert_allclose(np.diff(seg.times), dt)
        assert seg.times[-1] >= seg.duration > seg.times[-1] - dt - 1e-12
        assert check_stream(seg.positions, dt, limits.scaled(scale), rel_tol=1e-6) == []
        assert check_stream(seg.positions, dt, limits, rel_tol=0.0) == []


def test_speed_scaling_stretches_time():
    a, b = ur5e.HOME, ur5e.HOME + 0.5
    fast = plan_segment(a, b, speed_scaling=1.0)
    slow = plan_segment(a, b, speed_scaling=0.5)
    assert slow.duration == pytest.approx(2 * fast.duration, rel=1e-6)


def test_phase_sync_is_a_straight_joint_line():
    a, b = np.zeros(6), np.array([1.0, -0.5, 0.2, 0.0, 0.3, -1.0])
    seg = plan_segment(a, b, dt=1 / 500, phase_sync=True)
    s = (seg.positions - a) @ (b - a) / ((b - a) @ (b - a))
    np.testing.assert_allclose(seg.positions, a + s[:, None] * (b - a), atol=1e-9)


def test_check_stream_finds_violations():
    limits = JointLimits()
    dt = 1 / 125
    q = np.zeros((10, 6))
    q[5:, 2] = 0.1  # 0.1 rad in one 8 ms step = 12.5 rad/s
    kinds = {v.kind for v in check_stream(q, dt, limits)}
    assert {"velocity", "acceleration"} <= kinds
    q = np.zeros((3, 6))
    q[:, 2] = 3.5  # elbow beyond pi
    assert [v.kind for v in check_stream(q, dt, limits)] == ["position"] * 3
    # the jump from the robot's current joints to the first setpoint counts too
    assert check_stream(np.zeros((3, 6)), dt, limits, start=np.full(6, 0.2))
    assert check_stream(np.full((3, 6), np.nan), dt, limits)[0].kind == "shape"


def test_invalid_segments_raise_with_a_reason():
    with pytest.raises(TrajectoryError, match="outside"):
        plan_segment(np.zeros(6), np.array([0, 0, 4.0, 0, 0, 0]))
    with pytest.raises(TrajectoryError, match="NaN"):
        plan_segment(np.zeros(6), np.array([0, 0, math.nan, 0, 0, 0]))
    with pytest.raises(TrajectoryError, match="values"):
        plan_segment(np.zeros(5), np.zeros(6))
    with pytest.raises(TrajectoryError, match="period"):
        plan_segment(np.zeros(6), np.ones(6), dt=0.0)
    with pytest.raises(ValueError, match="scaling"):
        plan_segment(np.zeros(6), np.ones(6), speed_scaling=0.0)


def test_zero_length_segment():
    seg = plan_segment(ur5e.HOME, ur5e.HOME)
    assert len(seg.times) == 2 and seg.duration == 0.0
    np.testing.assert_array_equal(seg.positions, [ur5e.HOME, ur5e.HOME])


def test_stream_timing_reports_lateness_and_wall_intervals():
    timing = StreamTiming(500.0)
    assert timing.summary() == {}
    # five setpoints due every 2 ms; the fourth leaves 3 ms late, the others on time
    for k, extra in enumerate([0.0, 0.0, 0.0, 0.003, 0.0]):
        due = 10.0 + 0.002 * k
        timing.record(due, due + extra, 100.0 + 0.002 * k + extra)
    s = timing.summary()
    assert s["setpoints"] == 5 and s["rate_hz"] == 500.0
    assert s["late_ms"]["max"] == pytest.approx(3.0) and s["late_ms"]["p50"] == pytest.approx(0.0)
    assert s["late_ms"]["mean"] == pytest.approx(0.6)
    assert s["wall_interval_ms"]["max"] == pytest.approx(5.0)  # 2 ms + the 3 ms delay
    assert s["wall_interval_ms"]["p50"] == pytest.approx(2.0)
    timing.start_segment()  # the pause before the next segment is not an interval
    timing.record(20.0, 20.0, 200.0)
    assert timing.summary()["wall_interval_ms"]["max"] == pytest.approx(5.0)
    assert timing.summary()["setpoints"] == 6
