"""Pick-and-place planning (IK up front, Ruckig streams, straight descent) and the pure-sim
end-to-end run: rendered scene -> ground-truth grasp -> plan -> SimArm -> box in container."""
import math

import numpy as np
import pybullet as p
import pytest

from crog_ros.data.grasp_annotation import annotate
from crog_ros.robot import ur5e
from crog_ros.robot.grasp_pose import GraspPose3D, grasp_to_world
from crog_ros.robot.kinematics import ArmKinematics
from crog_ros.robot.pick_place import PickPlaceConfig, PlanningError, choose_arm, plan_pick_place
from crog_ros.robot.trajectory import check_stream
from crog_ros.sim.robot import SimRobot, run_plan
from crog_ros.sim.scene import SceneBuilder, SceneRequest
from crog_ros.sim.world import World


@pytest.fixture(scope="module")
def kins():
    return {a: ArmKinematics(ur5e.urdf_path(a), ur5e.arm_prefix(a)) for a in ur5e.ARMS}


def _grasp(x, y, z=0.02, yaw=0.3, opening=0.05):
    return GraspPose3D(np.array([x, y, z]), yaw, opening, 0.8, z + 0.03)


@pytest.mark.parametrize("rate", [125.0, 500.0])
def test_plan_on_a_reachable_box(kins, rate):
    cfg = PickPlaceConfig(dt=1.0 / rate)
    kin = kins["left"]
    g = _grasp(-0.12, 0.05)
    plan = plan_pick_place(kin, ur5e.HOME, g, cfg.containers["left"], cfg.base_poses["left"],
                           cfg, "left")
    names = [s.name for s in plan.steps]
    order = ["open", "approach", "descend", "close", "lift", "transfer", "release", "retreat"]
    assert [n for i, n in enumerate(names) if i == 0 or n != names[i - 1]] == order
    assert all(s.segment.dt == pytest.approx(1.0 / rate) for s in plan.steps if s.segment)
    assert check_stream(plan.stream(), cfg.dt, cfg.limits, start=ur5e.HOME) == []
    for seg in plan.segments:
        assert check_stream(seg.positions, cfg.dt, cfg.limits) == []
    # waypoints reach their poses (tcp = tool0 + tcp_offset along the tool z)
    T_wb = cfg.base_poses["left"]
    for name in ("pregrasp", "grasp", "lift", "place"):
        T = T_wb @ kin.fk(plan.waypoints[name])
        tcp = T[:3, 3] + cfg.gripper.tcp_offset * T[:3, 2]
        np.testing.assert_allclose(tcp, plan.poses[name][:3, 3], atol=1e-3)
        np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-2)
    np.testing.assert_allclose(plan.poses["grasp"][:3, 3], g.position)
    np.testing.assert_array_equal(plan.segments[-1].goal, ur5e.HOME)
    # the descent is straight down: every streamed tool position stays on the vertical line
    descend = np.vstack([s.segment.positions for s in plan.steps if s.name == "descend"])
    tools = (T_wb @ kin.fk(descend))[:, :3, :]
    tcp = tools[:, :, 3] + cfg.gripper.tcp_offset * tools[:, :, 2]
    assert np.linalg.norm(tcp[:, :2] - g.position[:2], axis=1).max() <= cfg.max_deviation + 1e-4
    # yaw: folded (mod pi) so that wrist_3 turns about a quarter turn at most (beyond the pan)
    assert abs(math.sin(plan.yaw - g.yaw)) < 1e-9
    dq = plan.waypoints["grasp"] - ur5e.HOME
    assert abs(dq[5]) <= math.pi / 2 + abs(dq[0]) + 0.05
    close = next(s for s in plan.steps if s.name == "close")
    assert close.gripper_opening == 0.0 and close.verify_holding
    assert plan.steps[0].gripper_opening == pytest.approx(cfg.gripper.stroke)  # opens fully
    assert plan.planning_time < 0.5  # target 0.1 s; bench/bench_ik.py measures it


def test_unreachable_target_gives_planning_error(kins):
    cfg = PickPlaceConfig()
    with pytest.raises(PlanningError, match="unreachable|no IK"):
        plan_pick_place(kins["left"], ur5e.HOME, _grasp(0.6, 0.3), cfg.containers["left"],
                        cfg.base_poses["left"], cfg)
    with pytest.raises(PlanningError, match="invalid"):
        plan_pick_place(kins["left"], [0.0] * 5, _grasp(-0.1, 0.0), cfg.containers["left"],
                        cfg.base_poses["left"], cfg)
    with pytest.raises(PlanningError, match="limits"):
        plan_pick_place(kins["left"], [0, 0, 4.0, 0, 0, 0], _grasp(-0.1, 0.0),
                        cfg.containers["left"], cfg.base_poses["left"], cfg)


def test_choose_arm(kins):
    cfg = PickPlaceConfig()
    home = {a: ur5e.HOME for a in ur5e.ARMS}
    assert choose_arm(kins, home, _grasp(-0.2, 0.0), cfg).arm == "left"
    assert choose_arm(kins, home, _grasp(0.2, 0.0), cfg).arm == "right"
    assert choose_arm(kins, home, _grasp(0.2, 0.0), cfg, arms=["left"]).arm == "left"
    with pytest.raises(PlanningError, match="left: .*; right: "):
        choose_arm(kins, home, _grasp(0.0, 1.5), cfg)


# marker seed 1: an 18 mm marker lying on the table; with the fingertips 12 mm above the table
# (the old table_clearance) the pads closed above its middle and squeezed it out
@pytest.mark.parametrize("category,seed", [("food_box", 3), ("marker", 1)])
def test_pure_sim_pick_and_place_end_to_end(kins, category, seed):
    """The core the ROS end-to-end test re-runs over DDS."""
    world = World()
    try:
        robot = SimRobot.create(world)
        scene = SceneBuilder(world).build(
            SceneRequest(seed=seed, num_objects=1, mode="isolated", categories=[category]))
        obj = scene.objects[0]
        rgb, depth, seg = world.render()
        mask = seg == obj.body_id
        rects = annotate(obj, world, depth, np.where(mask, obj.uid, 0))
        assert len(rects) > 0
        grasp = grasp_to_world(rects[len(rects) // 2], depth, mask, world.camera,
                               world.T_world_cam)
        assert np.linalg.norm(grasp.position[:2] - obj.position[:2]) < 0.05
        q_now = {a: robot.arms[a].joint_state()[1][:6] for a in ur5e.ARMS}
        cfg = PickPlaceConfig()
        plan = choose_arm(kins, q_now, grasp, cfg)
        ok, reason = run_plan(robot, plan.arm, plan)
        assert ok, reason
        pos = np.array(p.getBasePositionAndOrientation(obj.body_id,
                                                       physicsClientId=world.client)[0])
        inner = np.array(world.config["container"]["inner_size"])
        container = cfg.containers[plan.arm]
        assert np.all(np.abs(pos[:2] - container[:2]) < inner[:2] / 2)
        assert pos[2] < container[2] + inner[2]
        arm = robot.arms[plan.arm]
        np.testing.assert_allclose(arm.joint_state()[1][:6], ur5e.HOME, atol=1e-3)
    finally:
        world.close()


def test_grasp_on_nothing_fails_the_run(kins):
    world = World()
    try:
        robot = SimRobot.create(world)
        plan = choose_arm(kins, {a: ur5e.HOME for a in ur5e.ARMS}, _grasp(-0.1, 0.0))
        ok, reason = run_plan(robot, plan.arm, plan, kins[plan.arm])
        assert not ok and "close" in reason and "nothing" in reason
        arm = robot.arms[plan.arm]  # retreated: gripper open, back home
        np.testing.assert_allclose(arm.joint_state()[1][:6], ur5e.HOME, atol=1e-3)
        assert arm.finger_opening() > 0.08
    finally:
        world.close()
