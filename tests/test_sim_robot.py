"""Simulated UR5e + gripper: tracking, controller-like safety, gripper holding."""
import numpy as np
import pybullet as p
import pytest

from crog_ros.camera import invert_transform
from crog_ros.robot import ur5e
from crog_ros.robot.grasp_pose import top_down_pose
from crog_ros.robot.kinematics import ArmKinematics
from crog_ros.robot.trajectory import plan_segment
from crog_ros.robot.urdf import DEFAULT_GRIPPER
from crog_ros.sim.robot import SimArm, SimArmConfig, SimRobot, stream_segment
from crog_ros.sim.world import TIME_STEP, World

GOAL = np.array([0.8, -1.3, 1.6, -1.9, -1.57, 0.7])


@pytest.fixture
def world():
    w = World()
    yield w
    w.close()


@pytest.fixture(scope="module")
def kin():
    return ArmKinematics(ur5e.urdf_path("left"), "left_")


@pytest.mark.parametrize("rate", [125.0, 500.0])
def test_streamed_trajectory_is_followed_within_1mm(world, kin, rate):
    arm = SimArm(world, "left", config=SimArmConfig(command_period=1 / rate))
    arm.step(20)
    seg = plan_segment(ur5e.HOME, GOAL, dt=1 / rate)
    latency = 1 / rate + TIME_STEP  # the controller replays the stream this much later
    t0, k, errors = arm.time, 0, []
    while arm.time < t0 + seg.times[-1] + 0.1:
        while k < len(seg.times) and arm.time >= t0 + seg.times[k] - 1e-9:
            assert arm.command_positions(seg.positions[k]) == (True, "")
            k += 1
        arm.step(1)
        tau = arm.time - t0 - latency
        q_ref = np.array([np.interp(tau, seg.times, seg.positions[:, j]) for j in range(6)])
        tool_ref = (arm.T_world_base @ kin.fk(q_ref))[:3, 3]
        errors.append(np.linalg.norm(arm.link_pose("tool0")[:3, 3] - tool_ref))
    assert max(errors) < 1e-3
    final = (arm.T_world_base @ kin.fk(GOAL))[:3, 3]
    assert np.linalg.norm(arm.link_pose("tool0")[:3, 3] - final) < 1e-4
    names, q, v = arm.joint_state()
    assert names[:6] == ur5e.joint_names("left_") and names[6:] == ur5e.finger_joint_names("left_")
    np.testing.assert_allclose(q[:6], GOAL, atol=1e-4)


@pytest.mark.parametrize("buffer, underruns", [(1.0, True), (3.0, False)])
def test_a_jittery_stream_is_absorbed_by_a_deep_enough_buffer(world, kin, buffer, underruns):
    """Every 10th setpoint 14 ms late (a sender descheduled on a busy machine): one period of
    buffer runs dry and the arm stops until the point comes; three periods absorb it, and the
    tool follows the stream within 1 mm, three periods late."""
    rate = 125.0
    arm = SimArm(world, "left", config=SimArmConfig(command_period=1 / rate,
                                                    stream_buffer=buffer))
    arm.step(20)
    seg = plan_segment(ur5e.HOME, GOAL, dt=1 / rate)
    sent = seg.times + np.where(np.arange(len(seg.times)) % 10 == 5, 0.014, 0.0)
    latency = buffer / rate + TIME_STEP
    t0, k, errors = arm.time, 0, []
    while arm.time < t0 + seg.times[-1] + 0.1:
        while k < len(seg.times) and arm.time >= t0 + sent[k] - 1e-9:
            assert arm.command_positions(seg.positions[k]) == (True, "")
            k += 1
        arm.step(1)
        tau = arm.time - t0 - latency
        q_ref = np.array([np.interp(tau, seg.times, seg.positions[:, j]) for j in range(6)])
        errors.append(np.linalg.norm(arm.link_pose("tool0")[:3, 3]
                                     - (arm.T_world_base @ kin.fk(q_ref))[:3, 3]))
    assert (arm.stream_underruns > 0) == underruns
    if not underruns:
        assert max(errors) < 1e-3


def test_protective_stop_on_over_limit_jump(world):
    arm = SimArm(world, "right")
    arm.step(10)
    q0 = arm.joint_state()[1][:6]
    ok, reason = arm.command_positions(q0 + np.array([0, 0, 0.5, 0, 0, 0]))
    assert not ok and "protective stop" in reason and "rad/s" in reason
    assert arm.protective_stop and arm.speed_scaling == 0.0
    arm.step(120)
    np.testing.assert_allclose(arm.joint_state()[1][:6], q0, atol=1e-4)  # holds
    ok, reason = arm.command_positions(q0 + 0.001)  # a valid small step is ignored now
    assert not ok and "protective stop active" in reason
    assert arm.follow_trajectory([q0 + 0.1], [1.0])[0] is False
    arm.step(60)
    np.testing.assert_allclose(arm.joint_state()[1][:6], q0, atol=1e-4)
    arm.reset_protective_stop()
    assert not arm.protective_stop
    assert arm.command_positions(q0 + 0.001) == (True, "")
    arm.step(10)
    np.testing.assert_allclose(arm.joint_state()[1][:6], q0 + 0.001, atol=1e-4)


def test_protective_stop_on_position_limit(world):
    arm = SimArm(world, "left", q0=np.array([0, -2.0, 3.13, -1.57, -1.57, 0]))
    ok, reason = arm.command_positions([0, -2.0, 3.15, -1.57, -1.57, 0])
    assert not ok and "elbow_joint" in reason and arm.protective_stop


def test_bad_commands_are_rejected_without_motion(world):
    arm = SimArm(world, "left")
    arm.step(10)
    q0 = arm.joint_state()[1][:6]
    for bad in ([0.0] * 5, [0.0] * 7, [np.nan] * 6, "abc"):
        ok, reason = arm.command_positions(bad)
        assert not ok and reason
    bad_trajectories = [
        ([q0 + 0.1, q0 + 0.2], [0.5, 0.5]),  # non-increasing times
        ([q0 + 0.1], [0.5, 1.0]),  # times do not match points
        ([list(q0[:5])], [1.0]),  # wrong width
        ([q0 + 2.0], [0.1]),  # too fast
        ([np.array([0, 0, 3.5, 0, 0, 0])], [10.0]),  # outside limits
    ]
    for pts, ts in bad_trajectories:
        ok, reason = arm.follow_trajectory(pts, ts)
        assert not ok and reason
    assert not arm.protective_stop
    arm.step(60)
    np.testing.assert_allclose(arm.joint_state()[1][:6], q0, atol=1e-5)


def test_holds_last_setpoint_when_the_stream_stops(world):
    arm = SimArm(world, "left")
    seg = plan_segment(ur5e.HOME, GOAL, dt=1 / 125)
    half = len(seg.times) // 2
    t0 = arm.time
    for t, q in zip(seg.times[:half], seg.positions[:half], strict=True):
        while arm.time < t0 + t - 1e-9:
            arm.step(1)
        assert arm.command_positions(q)[0]
    arm.step(240)
    np.testing.assert_allclose(arm.joint_state()[1][:6], seg.positions[half - 1], atol=1e-4)
    assert np.abs(arm.joint_state()[2][:6]).max() < 1e-3


def test_follow_trajectory_interpolates(world):
    arm = SimArm(world, "left")
    mid = (ur5e.HOME + GOAL) / 2
    assert arm.follow_trajectory([mid, GOAL], [1.0, 2.0]) == (True, "")
    arm.step(int(1.0 / TIME_STEP))
    np.testing.assert_allclose(arm.joint_state()[1][:6], mid, atol=1e-3)
    assert arm.trajectory_active
    arm.step(int(1.1 / TIME_STEP))
    np.testing.assert_allclose(arm.joint_state()[1][:6], GOAL, atol=1e-4)
    assert not arm.trajectory_active


def _box(world, xyz, half=0.025, mass=0.2):
    cid = world.client
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=[half] * 3, physicsClientId=cid)
    body = p.createMultiBody(mass, col, col, basePosition=xyz, physicsClientId=cid)
    p.changeDynamics(body, -1, lateralFriction=0.8, physicsClientId=cid)
    return body


def _move(robot, kin, arm, T_world_tcp, scaling=1.0):
    """IK for the tcp (tcp_offset beyond tool0) and stream a segment there."""
    a = robot.arms[arm]
    T_tool0 = invert_transform(a.T_world_base) @ T_world_tcp
    T_tool0[:3, 3] -= DEFAULT_GRIPPER.tcp_offset * T_tool0[:3, 2]
    q0 = a.joint_state()[1][:6]
    r = kin.ik(T_tool0, q0)
    assert r.converged, r.reason
    assert stream_segment(robot, arm, plan_segment(q0, r.q, dt=1 / 125, speed_scaling=scaling))[0]


def test_gripper_lifts_and_shakes_a_box_without_slip(world, kin):
    robot = SimRobot.create(world, ("left",))
    arm = robot.arms["left"]
    box = _box(world, [-0.15, 0.0, 0.025])
    robot.step(60)
    _move(robot, kin, "left", top_down_pose([-0.15, 0.0, 0.12], 0.0))
    _move(robot, kin, "left", top_down_pose([-0.15, 0.0, 0.02], 0.0), scaling=0.3)
    arm.command_gripper(0.0)
    robot.step(int(0.8 / TIME_STEP))
    assert arm.gripper_holding()
    assert arm.finger_opening() == pytest.approx(0.05, abs=2e-3)
    _move(robot, kin, "left", top_down_pose([-0.15, 0.0, 0.22], 0.0), scaling=0.5)
    robot.step(60)

    def box_in_tcp():
        pos = p.getBasePositionAndOrientation(box, physicsClientId=world.client)[0]
        return (invert_transform(arm.link_pose("tcp")) @ np.array([*pos, 1.0]))[:3]

    start = box_in_tcp()
    assert p.getBasePositionAndOrientation(box, physicsClientId=world.client)[0][2] > 0.22
    for _ in range(3):  # full-speed shake, +-10 cm sideways
        for dy in (0.1, -0.1):
            _move(robot, kin, "left", top_down_pose([-0.15, dy, 0.22], 0.0))
    _move(robot, kin, "left", top_down_pose([-0.15, 0.0, 0.22], 0.0))
    robot.step(120)
    assert np.linalg.norm(box_in_tcp() - start) < 5e-3
    assert arm.gripper_holding()


def test_closing_on_nothing_is_detected(world):
    robot = SimRobot.create(world)
    arm = robot.arms["right"]
    arm.command_gripper(0.0)
    robot.step(int(1.0 / TIME_STEP))
    assert arm.finger_opening() < 1e-3
    assert not arm.gripper_holding()
    arm.command_gripper(0.085)
    robot.step(int(1.0 / TIME_STEP))
    assert arm.finger_opening() == pytest.approx(0.085, abs=1e-3)
    names, q, v = robot.joint_state()
    assert len(names) == 16 and names[0] == "left_shoulder_pan_joint"
    assert names[8] == "right_shoulder_pan_joint"


def test_base_pose_comes_from_world_yaml(world, kin):
    robot = SimRobot.create(world)
    for arm_name, T_wb in ur5e.load_base_poses().items():
        arm = robot.arms[arm_name]
        np.testing.assert_allclose(arm.T_world_base, T_wb, atol=1e-12)
        tool = (T_wb @ kin.fk(ur5e.HOME))[:3, 3]
        np.testing.assert_allclose(arm.link_pose("tool0")[:3, 3], tool, atol=1e-6)
