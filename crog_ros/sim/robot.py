"""UR5e arms with parallel grippers in a `World`, behaving like the UR controller.

The arm joints are stiff position-controlled motors (UR effort limits, pi rad/s) that land on
their setpoint every physics step, so the tool tracks within a millimetre and still pushes
objects with real contact forces. Streamed setpoints go through a jitter buffer: they arrive on
the 240 Hz physics grid but are replayed on the stream's own 125/500 Hz grid, one period late,
linearly interpolated (the real controller interpolates its servo targets too), so the motion
is as smooth as the stream. Safety mirrors the controller: a setpoint beyond the position limits
or implying more than the joint velocity limit triggers a protective stop (the arm holds, later
commands are refused until `reset_protective_stop()`); malformed commands are rejected without
motion; when the stream stops the arm holds its last setpoint.

Gripper: two prismatic fingers (positive = closing) under force-limited position control,
geared together (JOINT_GEAR, ratio -1 for same-sign closing joints, as measured in
ros_ur_reference.md §5), box pads with mu = 1 and friction anchors.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pybullet as p

from crog_ros.robot import ur5e
from crog_ros.robot.errors import TaskError
from crog_ros.robot.urdf import DEFAULT_GRIPPER
from crog_ros.sim.world import TIME_STEP, World


@dataclass
class SimArmConfig:
    max_velocity: float = ur5e.MAX_VELOCITY  # rad/s, motor speed limit and safety limit
    effort: tuple = ur5e.MAX_EFFORT  # N m per joint
    position_gain: float = 1.0  # PyBullet motor gains (1 = correct the whole error in a step)
    velocity_gain: float = 1.0
    command_period: float = 1.0 / ur5e.CONTROL_RATE_HZ  # s; a streamed step may move at most
    velocity_tolerance: float = 0.2  # ... max_velocity * command_period * (1 + this)
    # The arm replays the stream this many command periods (+ one physics step) late: a point
    # that arrives later than that finds the buffer run dry, and the arm stops until it comes.
    stream_buffer: float = 1.0
    finger_force: float = 60.0  # N per finger (the 2F-85 grips with 20-235 N)
    finger_speed: float = 0.1  # m/s
    finger_friction: float = 1.0
    gear_force: float = 100.0  # N, keeps the two fingers symmetric
    holding_min_opening: float = 0.004  # m; fingers closer than this hold nothing
    settle_velocity: float = 0.005  # m/s; fingers slower than this have stopped


@dataclass
class _Target:
    """Arm setpoint as a function of time: piecewise-linear through (times, points)."""

    times: np.ndarray
    points: np.ndarray

    def at(self, t: float) -> np.ndarray:
        ts, qs = self.times, self.points
        if t <= ts[0]:
            return qs[0].copy()
        if t >= ts[-1]:
            return qs[-1].copy()
        k = int(np.searchsorted(ts, t, side="right")) - 1
        return qs[k] + (t - ts[k]) / (ts[k + 1] - ts[k]) * (qs[k + 1] - qs[k])

    @property
    def end(self) -> float:
        return float(self.times[-1])


class SimArm:
    """One UR5e + gripper loaded into `world` at its world.yaml base pose."""

    def __init__(self, world: World, arm: str, q0=None, config: SimArmConfig | None = None,
                 urdf_path=None):
        self.world, self.arm, self.cfg = world, arm, config or SimArmConfig()
        self.prefix = ur5e.arm_prefix(arm)
        cid = self.cid = world.client
        base = world.config["arms"][arm]
        self.T_world_base = ur5e.load_base_poses(world.config)[arm]
        orn = p.getQuaternionFromEuler((0.0, 0.0, float(base["base_yaw"])))
        self.body = p.loadURDF(str(urdf_path or ur5e.urdf_path(arm)), base["base_xyz"], orn,
                               useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE,
                               physicsClientId=cid)
        joints = {p.getJointInfo(self.body, j, physicsClientId=cid)[1].decode(): j
                  for j in range(p.getNumJoints(self.body, physicsClientId=cid))}
        self.links = {p.getJointInfo(self.body, j, physicsClientId=cid)[12].decode(): j
                      for j in joints.values()}
        self.joint_names = ur5e.joint_names(self.prefix)
        self.finger_names = ur5e.finger_joint_names(self.prefix)
        self.arm_idx = [joints[n] for n in self.joint_names]
        self.finger_idx = [joints[n] for n in self.finger_names]
        self.low, self.high = ur5e.POSITION_LOW.copy(), ur5e.POSITION_HIGH.copy()
        self.stroke = DEFAULT_GRIPPER.stroke
        self.time = 0.0
        self.protective_stop = False
        self.stop_reason = ""
        self.stream_underruns = 0  # streamed points that came after the buffer ran dry
        self._setup_gripper()
        self.reset_joints(ur5e.HOME if q0 is None else q0)

    # ------------------------------------------------------------------ setup
    def _setup_gripper(self) -> None:
        cid, c = self.cid, self.cfg
        for link in self.finger_idx:
            p.changeDynamics(self.body, link, lateralFriction=c.finger_friction,
                             spinningFriction=0.01, frictionAnchor=True, physicsClientId=cid)
        gear = p.createConstraint(self.body, self.finger_idx[0], self.body, self.finger_idx[1],
                                  p.JOINT_GEAR, (1, 0, 0), (0, 0, 0), (0, 0, 0),
                                  physicsClientId=cid)
        p.changeConstraint(gear, gearRatio=-1, maxForce=c.gear_force, erp=0.2,
                           physicsClientId=cid)

    def reset_joints(self, q, opening: float | None = None) -> None:
        """Teleport the arm (scene resets, tests) and hold there; clears any motion."""
        q = np.asarray(q, float)
        for j, v in zip(self.arm_idx, q, strict=True):
            p.resetJointState(self.body, j, v, 0.0, physicsClientId=self.cid)
        finger = (self.stroke - (self.stroke if opening is None else opening)) / 2
        for j in self.finger_idx:
            p.resetJointState(self.body, j, finger, 0.0, physicsClientId=self.cid)
        self._hold(q)
        self.command_gripper(self.stroke if opening is None else opening)
        self._apply_arm(q)

    # ------------------------------------------------------------------ commands
    def _check_vector(self, q) -> tuple[np.ndarray | None, str]:
        try:
            q = np.asarray(q, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            return None, "setpoint is not numeric"
        if q.size != 6:
            return None, f"expected 6 joint values, got {q.size}"
        if not np.all(np.isfinite(q)):
            return None, "setpoint contains NaN/inf"
        return q, ""

    def _limit_breach(self, q: np.ndarray) -> str:
        bad = np.flatnonzero((q < self.low) | (q > self.high))
        if bad.size:
            j = int(bad[0])
            return (f"{self.joint_names[j]} setpoint {q[j]:.4f} rad is outside "
                    f"[{self.low[j]:.4f}, {self.high[j]:.4f}]")
        return ""

    def command_positions(self, q) -> tuple[bool, str]:
        """One streamed setpoint (forward_position_controller). Returns (accepted, reason)."""
        q, reason = self._check_vector(q)
        if q is None:
            return False, reason
        if self.protective_stop:
            return False, f"protective stop active ({self.stop_reason})"
        breach = self._limit_breach(q)
        step = np.abs(q - self._setpoint)
        c = self.cfg
        max_step = c.max_velocity * c.command_period * (1 + c.velocity_tolerance)
        if not breach and step.max() > max_step:
            j = int(np.argmax(step))
            breach = (f"{self.joint_names[j]} setpoint jumps {step[j]:.4f} rad in one command "
                      f"period ({step[j] / self.cfg.command_period:.2f} rad/s > "
                      f"{self.cfg.max_velocity:.2f} rad/s)")
        if breach:
            self._trigger_stop(breach)
            return False, "protective stop: " + breach
        self._queue_stream_point(q)
        self._setpoint = q
        return True, ""

    def _queue_stream_point(self, q: np.ndarray) -> None:
        """Jitter buffer: streamed point k is reached at t0 + latency + k * command_period, so
        the arm replays the stream exactly, `stream_buffer` periods (+ one physics step) late,
        although the commands arrive on the physics grid (240 Hz) and not on the stream's
        (125/500 Hz), and late by the sender's jitter."""
        period, t, tgt = self.cfg.command_period, self.time, self._target
        latency = self.cfg.stream_buffer * period + TIME_STEP
        due = tgt.end + period
        # Late (stream paused) or far ahead (stream faster than command_period): re-anchor.
        if not (self._streaming and t < due <= t + 2 * latency):
            if self._streaming and due <= t and np.abs(q - tgt.points[-1]).max() > 1e-9:
                # the arm had stopped, waiting for this point (a new segment starts where the
                # last one ended, so a pause between segments is not counted)
                self.stream_underruns += 1
            q_now = tgt.at(t)  # (re)start the stream from where the setpoint is now
            tgt, due = _Target(np.array([t]), q_now[None]), t + latency
        k0 = max(0, int(np.searchsorted(tgt.times, t, side="right")) - 1)  # drop the played past
        self._target = _Target(np.append(tgt.times[k0:], due), np.vstack([tgt.points[k0:], q]))
        self._streaming = True

    def follow_trajectory(self, points, times, speed_scaling: float = 1.0) -> tuple[bool, str]:
        """JointTrajectory: points (K,6) reached at `times` (K,) s from now, interpolated
        linearly from where the setpoint is now; replaces any stream or trajectory in progress.
        Returns (accepted, reason)."""
        if self.protective_stop:
            return False, f"protective stop active ({self.stop_reason})"
        try:
            pts = np.asarray(points, float).reshape(len(points), -1)
            ts = np.asarray(times, float).reshape(-1)
        except (TypeError, ValueError):
            return False, "trajectory is not numeric"
        if pts.shape[0] == 0 or pts.shape[1] != 6 or ts.size != pts.shape[0]:
            return False, f"trajectory needs K points of 6 values and K times, got {pts.shape} " \
                          f"and {ts.size} times"
        if not (np.all(np.isfinite(pts)) and np.all(np.isfinite(ts))):
            return False, "trajectory contains NaN/inf"
        if ts[0] < 0 or np.any(np.diff(ts) <= 0) or ts[-1] <= 0:
            return False, "trajectory times must be >= 0, strictly increasing and end after 0"
        if not 0 < speed_scaling <= 1:
            return False, f"speed scaling must be in (0, 1], got {speed_scaling}"
        breach = next((b for b in map(self._limit_breach, pts) if b), "")
        if breach:
            return False, "trajectory leaves the joint limits: " + breach
        full_t = np.concatenate([[0.0], ts]) / speed_scaling
        full_q = np.vstack([self._target.at(self.time), pts])
        dt = np.diff(full_t)
        keep = dt > 0
        vel = np.abs(np.diff(full_q, axis=0)[keep]) / dt[keep, None]
        if vel.size and vel.max() > self.cfg.max_velocity * (1 + self.cfg.velocity_tolerance):
            return False, f"trajectory needs {vel.max():.2f} rad/s > {self.cfg.max_velocity:.2f}"
        if not keep.all() and np.abs(full_q[1] - full_q[0]).max() > 1e-3:
            return False, "first point at time 0 is not the current position"
        self._target = _Target(full_t[np.r_[True, keep]] + self.time, full_q[np.r_[True, keep]])
        self._setpoint = pts[-1].copy()
        self._streaming = False
        return True, ""

    def _hold(self, q: np.ndarray) -> None:
        self._setpoint = np.array(q, float)
        self._target = _Target(np.array([self.time]), self._setpoint[None].copy())
        self._streaming = False

    def _trigger_stop(self, reason: str) -> None:
        self.protective_stop, self.stop_reason = True, reason
        self._hold(self._measured()[0])

    def reset_protective_stop(self) -> None:
        """Unlock after a protective stop; the arm holds where it stopped."""
        self.protective_stop, self.stop_reason = False, ""
        self._hold(self._measured()[0])

    def command_gripper(self, opening_m: float, force: float | None = None) -> tuple[bool, str]:
        """Opening between the pads [m]; 0 closes until the force limit stops the fingers."""
        try:
            opening = float(opening_m)
        except (TypeError, ValueError):
            return False, "gripper opening is not a number"
        if not math.isfinite(opening):
            return False, "gripper opening is NaN/inf"
        opening = min(max(opening, 0.0), self.stroke)
        target = (self.stroke - opening) / 2
        f = self.cfg.finger_force if force is None else float(force)
        for j in self.finger_idx:
            p.setJointMotorControl2(self.body, j, p.POSITION_CONTROL, targetPosition=target,
                                    force=f, maxVelocity=self.cfg.finger_speed,
                                    physicsClientId=self.cid)
        self.gripper_target = opening
        return True, ""

    # ------------------------------------------------------------------ control loop
    @property
    def speed_scaling(self) -> float:
        """As the driver reports it: 0 while in protective stop."""
        return 0.0 if self.protective_stop else 1.0

    @property
    def trajectory_active(self) -> bool:
        return self.time < self._target.end

    def _apply_arm(self, q) -> None:
        for i, j in enumerate(self.arm_idx):
            p.setJointMotorControl2(
                self.body, j, p.POSITION_CONTROL, targetPosition=q[i], targetVelocity=0.0,
                positionGain=self.cfg.position_gain, velocityGain=self.cfg.velocity_gain,
                force=self.cfg.effort[i], maxVelocity=self.cfg.max_velocity,
                physicsClientId=self.cid)

    def pre_step(self, dt: float = TIME_STEP) -> None:
        """Motors for the step ending at time + dt. PyBullet's motor asks for the joint velocity
        kp (q_target - q) / dt + v + kd (v_target - v); with kp = kd = 1 and v_target = 0 the
        joint lands on q_target at the end of the step (a stiff servo, effort-limited)."""
        self._apply_arm(self._target.at(self.time + dt))

    def post_step(self, dt: float = TIME_STEP) -> None:
        self.time += dt

    def step(self, n: int = 1) -> None:
        """Controller + physics for a world holding only this arm (else use SimRobot.step)."""
        for _ in range(n):
            self.pre_step(TIME_STEP)
            self.world.step(1)
            self.post_step(TIME_STEP)

    # ------------------------------------------------------------------ state
    def _measured(self) -> tuple[np.ndarray, np.ndarray]:
        st = p.getJointStates(self.body, self.arm_idx, physicsClientId=self.cid)
        return np.array([s[0] for s in st]), np.array([s[1] for s in st])

    def joint_state(self) -> tuple[list[str], np.ndarray, np.ndarray]:
        """Prefixed names, positions and velocities of the 6 arm and 2 finger joints."""
        st = p.getJointStates(self.body, self.arm_idx + self.finger_idx, physicsClientId=self.cid)
        return (self.joint_names + self.finger_names, np.array([s[0] for s in st]),
                np.array([s[1] for s in st]))

    def finger_opening(self) -> float:
        """Distance between the pads [m]."""
        st = p.getJointStates(self.body, self.finger_idx, physicsClientId=self.cid)
        return float(self.stroke - st[0][0] - st[1][0])

    def fingers_moving(self) -> bool:
        st = p.getJointStates(self.body, self.finger_idx, physicsClientId=self.cid)
        return max(abs(s[1]) for s in st) > self.cfg.settle_velocity

    def gripper_holding(self) -> bool:
        """Closed on something: commanded closed past the pads yet they stopped apart."""
        return (self.finger_opening() > self.cfg.holding_min_opening
                and self.finger_opening() > self.gripper_target + 1e-3
                and not self.fingers_moving())

    def link_pose(self, link: str = "tool0") -> np.ndarray:
        """World pose (4x4) of a link frame, e.g. `tool0` or `tcp` (unprefixed)."""
        st = p.getLinkState(self.body, self.links[self.prefix + link],
                            computeForwardKinematics=True, physicsClientId=self.cid)
        T = np.eye(4)
        T[:3, :3] = np.reshape(p.getMatrixFromQuaternion(st[5]), (3, 3))
        T[:3, 3] = st[4]
        return T


@dataclass
class SimRobot:
    """Both arms in one World; `step` runs the controllers and the physics together."""

    world: World
    arms: dict = field(default_factory=dict)

    @classmethod
    def create(cls, world: World, arm_names=ur5e.ARMS, config: SimArmConfig | None = None
               ) -> SimRobot:
        return cls(world, {a: SimArm(world, a, config=config) for a in arm_names})

    @property
    def time(self) -> float:
        return next(iter(self.arms.values())).time if self.arms else 0.0

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            for arm in self.arms.values():
                arm.pre_step(TIME_STEP)
            self.world.step(1)
            for arm in self.arms.values():
                arm.post_step(TIME_STEP)

    def joint_state(self) -> tuple[list[str], np.ndarray, np.ndarray]:
        names, pos, vel = [], [], []
        for arm in self.arms.values():
            n, q, v = arm.joint_state()
            names += n
            pos.append(q)
            vel.append(v)
        return names, np.concatenate(pos), np.concatenate(vel)


def stream_segment(robot: SimRobot, arm: str, segment) -> tuple[bool, str]:
    """Send a segment's setpoints at its control period on the simulated clock, like the
    executor does over DDS; stops at the first refused setpoint."""
    a = robot.arms[arm]
    t0 = a.time
    for t, q in zip(segment.times[1:], segment.positions[1:], strict=True):
        ok, reason = a.command_positions(q)
        if not ok:
            return False, reason
        while a.time < t0 + t - 1e-9:
            robot.step(1)
    return True, ""


class SimArmIO:
    """`robot.execute.ArmIO` over a SimRobot in this process: the executor's clock is the
    simulation's, and waiting steps the physics (both arms). The pure-sim tests and benches run
    plans through `robot.execute.execute` on it, the same code the executor node runs over DDS."""

    def __init__(self, robot: SimRobot, place_noise: np.random.Generator | None = None):
        """``place_noise``: draws the sensor noise of the container views (None: ideal)."""
        self.robot = robot
        self.cancel_requested = False
        self.place_noise = place_noise

    def now(self) -> float:
        return self.robot.time

    def wait(self, seconds: float) -> None:
        self.robot.step(max(1, round(seconds / TIME_STEP)))

    def start_segment(self, arm: str) -> None:
        pass

    def send_setpoint(self, arm: str, q, due: float) -> None:
        ok, reason = self.robot.arms[arm].command_positions(q)
        if not ok:
            raise TaskError("arm", f"{arm} arm refused a setpoint: {reason}")

    def command_gripper(self, arm: str, opening: float) -> None:
        ok, reason = self.robot.arms[arm].command_gripper(opening)
        if not ok:
            raise TaskError("arm", f"{arm} gripper refused the command: {reason}")

    def joint_positions(self, arm: str) -> np.ndarray:
        return self.robot.arms[arm].joint_state()[1][:6]

    def finger_opening(self, arm: str) -> float:
        return self.robot.arms[arm].finger_opening()

    def stopped(self, arm: str) -> bool:
        return self.robot.arms[arm].protective_stop

    def halted(self) -> bool:
        return False

    def canceled(self) -> bool:
        """Set ``cancel_requested`` (e.g. from a test's callback) to cancel the running plan."""
        return self.cancel_requested

    def container_view(self, arm: str, since: float | None, timeout: float):
        """Rendered now from the world's place camera (None without one)."""
        from crog_ros.robot.place_check import ContainerView

        world = self.robot.world
        if world.place_camera is None:
            return None
        return ContainerView(world.render_place(self.place_noise), world.place_camera,
                             world.T_world_place, self.now())
