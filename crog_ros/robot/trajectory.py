"""Jerk-limited joint segments (Ruckig, offline) sampled at the control rate, and stream checks.

Ruckig community edition: no intermediate waypoints (that calls a cloud API) and no position
limits (silently ignored), so every segment is rest-to-rest and limits are checked here.
"""
import math
from dataclasses import dataclass, field

import numpy as np
from ruckig import InputParameter, Result, Ruckig, RuckigError, Synchronization, Trajectory

from crog_ros.robot import ur5e


class TrajectoryError(ValueError):
    """A segment that cannot be planned; the message is the reason."""


def _vec(value, n=6) -> np.ndarray:
    return np.broadcast_to(np.asarray(value, float), (n,)).copy()


@dataclass
class JointLimits:
    """Per-joint limits; defaults are the UR5e values (reference §1.2)."""

    velocity: np.ndarray = field(default_factory=lambda: _vec(ur5e.MAX_VELOCITY))
    acceleration: np.ndarray = field(default_factory=lambda: _vec(ur5e.DEFAULT_ACCELERATION))
    jerk: np.ndarray = field(default_factory=lambda: _vec(ur5e.DEFAULT_JERK))
    position_low: np.ndarray = field(default_factory=lambda: ur5e.POSITION_LOW.copy())
    position_high: np.ndarray = field(default_factory=lambda: ur5e.POSITION_HIGH.copy())

    def __post_init__(self):
        for name in ("velocity", "acceleration", "jerk", "position_low", "position_high"):
            setattr(self, name, _vec(getattr(self, name)))
        if np.any(self.velocity <= 0) or np.any(self.acceleration <= 0) or np.any(self.jerk <= 0):
            raise ValueError("velocity, acceleration and jerk limits must be > 0")

    def scaled(self, s: float) -> "JointLimits":
        """Time scaling by s: the same path s times faster (v*s, a*s^2, j*s^3)."""
        if not 0 < s <= 1:
            raise ValueError(f"speed scaling must be in (0, 1], got {s}")
        return JointLimits(self.velocity * s, self.acceleration * s**2, self.jerk * s**3,
                           self.position_low, self.position_high)


@dataclass
class Segment:
    times: np.ndarray  # (N,) s from the segment start, k * dt
    positions: np.ndarray  # (N, 6); [0] = start, [-1] = goal exactly
    velocities: np.ndarray
    accelerations: np.ndarray
    duration: float  # Ruckig's duration (<= times[-1])
    dt: float
    name: str = ""

    @property
    def goal(self) -> np.ndarray:
        return self.positions[-1]


def _check_q(q, limits: JointLimits, what: str) -> np.ndarray:
    q = np.asarray(q, float)
    if q.shape != limits.velocity.shape:
        raise TrajectoryError(f"{what} has {q.size} values, expected {limits.velocity.size}")
    if not np.all(np.isfinite(q)):
        raise TrajectoryError(f"{what} contains NaN/inf")
    bad = np.flatnonzero((q < limits.position_low) | (q > limits.position_high))
    if bad.size:
        raise TrajectoryError(f"{what} joint {int(bad[0])} = {q[bad[0]]:.4f} rad is outside its "
                              f"position limits")
    return q


def plan_segment(q_start, q_goal, limits: JointLimits | None = None, dt: float = 1.0 / 125,
                 speed_scaling: float = 1.0, name: str = "", phase_sync: bool = False) -> Segment:
    """Time-synchronised rest-to-rest Ruckig trajectory from q_start to q_goal, sampled at dt.

    `phase_sync` makes the path a straight line in joint space (short Cartesian moves stay
    close to straight, e.g. the vertical descent).
    """
    limits = limits or JointLimits()
    if not (math.isfinite(dt) and dt > 0):
        raise TrajectoryError(f"control period must be > 0, got {dt}")
    q0 = _check_q(q_start, limits, "start")
    q1 = _check_q(q_goal, limits, "goal")
    lim = limits.scaled(speed_scaling)
    n = q0.size
    inp = InputParameter(n)
    inp.current_position, inp.target_position = q0.tolist(), q1.tolist()
    inp.current_velocity = inp.current_acceleration = [0.0] * n
    inp.target_velocity = inp.target_acceleration = [0.0] * n
    inp.max_velocity, inp.max_acceleration = lim.velocity.tolist(), lim.acceleration.tolist()
    inp.max_jerk = lim.jerk.tolist()
    inp.synchronization = Synchronization.Phase if phase_sync else Synchronization.Time
    traj = Trajectory(n)
    try:
        result = Ruckig(n).calculate(inp, traj)
    except RuckigError as err:
        raise TrajectoryError(f"ruckig failed: {err}") from err
    if result not in (Result.Working, Result.Finished):
        raise TrajectoryError(f"ruckig failed: {result.name}")
    duration = float(traj.duration)
    lo, hi = zip(*[(e.min, e.max) for e in traj.position_extrema], strict=True)
    if np.any(np.array(lo) < limits.position_low - 1e-9) or np.any(
            np.array(hi) > limits.position_high + 1e-9):
        raise TrajectoryError("segment leaves the joint position limits")
    steps = max(1, math.ceil(duration / dt - 1e-9))
    times = np.arange(steps + 1) * dt
    pos, vel, acc = (np.empty((steps + 1, n)) for _ in range(3))
    for k, t in enumerate(times):
        p, v, a = traj.at_time(min(t, duration))
        pos[k], vel[k], acc[k] = p, v, a
    pos[0], pos[-1] = q0, q1
    vel[-1] = acc[-1] = 0.0
    return Segment(times, pos, vel, acc, duration, dt, name)


@dataclass
class Violation:
    kind: str  # position | velocity | acceleration | shape
    index: int  # sample index
    joint: int
    value: float
    limit: float

    def __str__(self) -> str:
        return (f"{self.kind} limit exceeded at sample {self.index}, joint {self.joint}: "
                f"{self.value:.4f} > {self.limit:.4f}")


def check_stream(positions, dt: float, limits: JointLimits | None = None,
                 rel_tol: float = 1e-3, start=None) -> list[Violation]:
    """Limit violations of a setpoint stream, by finite differences of the positions.

    `start` (the robot's current joints) is prepended, so the first step is checked too. The
    relative tolerance absorbs sampling round-off, not real excess.
    """
    limits = limits or JointLimits()
    p = np.asarray(positions, float)
    if start is not None:
        p = np.vstack([np.asarray(start, float)[None], p])
    if p.ndim != 2 or p.shape[1] != limits.velocity.size or not np.all(np.isfinite(p)):
        return [Violation("shape", 0, -1, math.nan, math.nan)]
    out = []
    for kind, values, lo, hi in (
        ("position", p, limits.position_low, limits.position_high),
        ("velocity", np.diff(p, axis=0) / dt, -limits.velocity, limits.velocity),
        ("acceleration", np.diff(p, 2, axis=0) / dt**2, -limits.acceleration, limits.acceleration),
    ):
        tol = rel_tol * np.maximum(np.abs(lo), np.abs(hi)) + 1e-9
        excess = np.maximum(values - (hi + tol), (lo - tol) - values)
        for k, j in zip(*np.nonzero(excess > 0), strict=True):
            bound = hi[j] if values[k, j] > 0 else lo[j]
            out.append(Violation(kind, int(k), int(j), abs(float(values[k, j])), abs(float(bound))))
    return out


class StreamTiming:
    """Send-side timing of a setpoint stream: for every setpoint, when it was due (segment start
    + its sample time) and when it was published, on the node clock (sim time in the demo) and
    on the wall clock. Lateness on the node clock is how far the stream trails its schedule;
    wall-clock intervals (within a segment, not across the gripper's pauses between segments)
    show the rhythm the arm actually receives."""

    def __init__(self, rate_hz: float):
        self.rate_hz = float(rate_hz)
        self.late: list[float] = []  # s, node clock
        self.intervals: list[float] = []  # s, wall clock, between setpoints of one segment
        self._last_wall: float | None = None

    def start_segment(self) -> None:
        self._last_wall = None

    def record(self, due: float, sent: float, wall: float) -> None:
        self.late.append(sent - due)
        if self._last_wall is not None:
            self.intervals.append(wall - self._last_wall)
        self._last_wall = wall

    def summary(self) -> dict:
        """Counts and percentiles in ms (empty dict before the first setpoint)."""
        if not self.late:
            return {}
        out = {"setpoints": len(self.late), "rate_hz": self.rate_hz,
               "late_ms": _percentiles(np.asarray(self.late) * 1e3)}
        if self.intervals:
            out["wall_interval_ms"] = _percentiles(np.asarray(self.intervals) * 1e3)
        return out


def _percentiles(x: np.ndarray) -> dict:
    return {"p50": round(float(np.percentile(x, 50)), 3),
            "p99": round(float(np.percentile(x, 99)), 3),
            "max": round(float(np.max(x)), 3), "mean": round(float(np.mean(x)), 3)}
