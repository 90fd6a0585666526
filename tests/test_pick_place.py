"""Pick-and-place planning (IK up front, Ruckig streams, straight descent) and the pure-sim
end-to-end run: rendered scene -> ground-truth grasp -> plan -> SimArm -> box in container."""
import math

import numpy as np
import pybullet as p
import pytest

from crog_ros.data.grasp_annotation import annotate
from crog_ros.robot import ur5e
from crog_ros.robot.errors import TaskError
from crog_ros.robot.execute import execute
from crog_ros.robot.grasp_pose import GraspPose3D, grasp_to_world
from crog_ros.robot.kinematics import ArmKinematics
from crog_ros.robot.pick_place import PickPlaceConfig, PlanningError, choose_arm, plan_pick_place
from crog_ros.robot.trajectory import check_stream
from crog_ros.sim.robot import SimArmIO, SimRobot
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
        record = execute(plan, SimArmIO(robot, np.random.default_rng(seed)), cfg,
                         kins[plan.arm], cfg.base_poses[plan.arm])
        assert record.setpoints == sum(len(s.times) for s in plan.segments)
        assert record.placed.endswith("mm high"), record.placed  # seen in the container
        robot.step(72)  # let the object drop and settle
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
        cfg = PickPlaceConfig()
        plan = choose_arm(kins, {a: ur5e.HOME for a in ur5e.ARMS}, _grasp(-0.1, 0.0), cfg)
        with pytest.raises(TaskError, match="^slip: fingers closed on nothing") as err:
            execute(plan, SimArmIO(robot), cfg, kins[plan.arm], cfg.base_poses[plan.arm])
        assert err.value.category == "slip"
        arm = robot.arms[plan.arm]  # retreated: gripper open, back home
        np.testing.assert_allclose(arm.joint_state()[1][:6], ur5e.HOME, atol=1e-3)
        assert arm.finger_opening() > 0.08
    finally:
        world.close()


@pytest.fixture
def box_scene():
    """An isolated food box in a fresh world: (world, robot, obj, depth, mask, ranked GT rows)."""
    world = World()
    try:
        robot = SimRobot.create(world)
        scene = SceneBuilder(world).build(
            SceneRequest(seed=6, num_objects=1, mode="isolated", categories=["food_box"]))
        obj = scene.objects[0]
        _, depth, seg = world.render()
        mask = seg == obj.body_id
        rects = annotate(obj, world, depth, np.where(mask, obj.uid, 0))
        centre = world.project(obj.position)
        rects = rects[np.argsort(np.linalg.norm(rects[:, :2] - centre, axis=1))]
        rows = np.array([[*r[:5], 1.0] for r in rects[:5]])
        yield world, robot, obj, depth, mask, rows, np.where(mask, obj.uid, 0), centre
    finally:
        world.close()


def _task_args(world, robot):
    q_now = {a: robot.arms[a].joint_state()[1][:6] for a in ur5e.ARMS}
    return world.camera, world.T_world_cam, q_now


def _in_container(world, obj, arm, cfg) -> bool:
    pos = np.array(p.getBasePositionAndOrientation(obj.body_id, physicsClientId=world.client)[0])
    inner = np.array(world.config["container"]["inner_size"])
    c = cfg.containers[arm]
    return bool(np.all(np.abs(pos[:2] - c[:2]) < inner[:2] / 2) and pos[2] < c[2] + inner[2])


def test_retry_policy_after_a_grasp_that_missed(kins, box_scene):
    """Without the 3D check a decoy on bare table is planned first and closes on nothing; the
    retry policy retreats, leaves it (and its neighbours) out and picks with the next grasp."""
    import dataclasses

    from gt_pick import decoy_grasp

    from crog_ros.robot.grasp_check import GraspCheckConfig
    from crog_ros.robot.task import pick_with_retries, plan_task

    world, robot, obj, depth, mask, rows, seg, centre = box_scene
    cfg = dataclasses.replace(PickPlaceConfig(), check=GraspCheckConfig(enabled=False))
    ranked = np.vstack([decoy_grasp(seg, centre), rows])
    cam, T_wc, _ = _task_args(world, robot)
    io = SimArmIO(robot)
    attempts = []

    def plan(tried, q_now):
        return plan_task(ranked, depth, mask, cam, T_wc, kins, q_now, cfg, tried=tried)

    def run(task, attempt):
        attempts.append(task.row)
        execute(task.plan, io, cfg, kins[task.plan.arm], cfg.base_poses[task.plan.arm])

    def joints():
        return {a: io.joint_positions(a) for a in ur5e.ARMS}

    errors = []
    task, attempt = pick_with_retries(plan, run, joints, 2,
                                      on_retry=lambda n, err: errors.append(str(err)))
    assert attempt == 2 and len(errors) == 1 and errors[0].startswith("slip: fingers closed")
    np.testing.assert_array_equal(attempts[0], ranked[0])
    assert not np.array_equal(attempts[1], ranked[0])
    robot.step(72)
    assert _in_container(world, obj, task.plan.arm, cfg)
    # one attempt only: the miss is the failure, named with its attempt
    robot.arms[task.plan.arm].reset_joints(ur5e.HOME)
    with pytest.raises(TaskError, match=r"^slip: fingers closed on nothing"):
        pick_with_retries(lambda tried, q: plan_task(ranked[:1], depth, mask, cam, T_wc, kins, q,
                                                     cfg, tried=tried), run, joints, 1)


class _TakenMidway(SimArmIO):
    """The real simulated cell, with one fault: after a given number of setpoints the object is
    taken out of the fingers and put back on the table (as a person would), so the
    force-limited fingers close on nothing."""

    def __init__(self, robot, body: int, after_setpoints: int):
        super().__init__(robot)
        self.body, self.count, self.after = body, 0, after_setpoints

    def send_setpoint(self, arm, q, due):
        super().send_setpoint(arm, q, due)
        self.count += 1
        if self.count == self.after:
            p.resetBasePositionAndOrientation(self.body, (0.0, -0.1, 0.05), (0, 0, 0, 1),
                                              physicsClientId=self.robot.world.client)


def test_an_object_lost_in_transport_is_dropped_with_the_place(kins, box_scene):
    from crog_ros.robot.execute import ExecutionRecord
    from crog_ros.robot.task import plan_task

    world, robot, obj, depth, mask, rows, *_ = box_scene
    cfg = PickPlaceConfig()
    cam, T_wc, q_now = _task_args(world, robot)
    task = plan_task(rows, depth, mask, cam, T_wc, kins, q_now, cfg)
    steps = task.plan.steps
    transfer = next(i for i, s in enumerate(steps) if s.name == "transfer")
    before = _setpoints_before(steps, transfer)
    io = _TakenMidway(robot, obj.body_id,
                      after_setpoints=before + len(steps[transfer].segment.times) // 3)
    record = ExecutionRecord()
    arm = task.plan.arm
    with pytest.raises(TaskError, match=r"^dropped: object lost during 'transfer' at "
                       r"\([-+]\d\.\d{3}, [-+]\d\.\d{3}, \d\.\d{3}\) m") as err:
        execute(task.plan, io, cfg, kins[arm], cfg.base_poses[arm], record=record)
    assert record.step == "transfer" and record.recovery == "", (err.value, record.recovery)
    np.testing.assert_allclose(robot.arms[arm].joint_state()[1][:6], ur5e.HOME, atol=1e-3)
    assert not _in_container(world, obj, arm, cfg)


class _CanceledAt(SimArmIO):
    """The real simulated cell; the request is canceled once the named step has sent a third of
    its setpoints (as a user's cancel would arrive mid-motion)."""

    def __init__(self, robot, steps, name: str):
        super().__init__(robot)
        i = next(k for k, s in enumerate(steps) if s.name == name)
        self.after = sum(len(s.segment.times) for s in steps[:i] if s.segment is not None) + \
            len(steps[i].segment.times) // 3
        self.count = 0

    def send_setpoint(self, arm, q, due):
        super().send_setpoint(arm, q, due)
        self.count += 1
        self.cancel_requested = self.cancel_requested or self.count >= self.after


@pytest.mark.parametrize("step, held", [("approach", False), ("transfer", True)])
def test_a_cancel_stops_holds_what_was_lifted_and_retreats_home(kins, box_scene, step, held):
    from crog_ros.robot.execute import ExecutionRecord
    from crog_ros.robot.task import plan_task

    world, robot, obj, depth, mask, rows, *_ = box_scene
    cfg = PickPlaceConfig()
    cam, T_wc, q_now = _task_args(world, robot)
    task = plan_task(rows, depth, mask, cam, T_wc, kins, q_now, cfg)
    arm = task.plan.arm
    record = ExecutionRecord()
    with pytest.raises(TaskError, match=rf"^canceled: stopped during '{step}'"):
        execute(task.plan, _CanceledAt(robot, task.plan.steps, step), cfg, kins[arm],
                cfg.base_poses[arm], record=record)
    assert record.recovery == "" and not robot.arms[arm].protective_stop
    np.testing.assert_allclose(robot.arms[arm].joint_state()[1][:6], ur5e.HOME, atol=1e-3)
    # lifted: the gripper stayed closed on the object instead of dropping it over the table
    assert (robot.arms[arm].finger_opening() < cfg.gripper.stroke - 0.01) == held
    assert not _in_container(world, obj, arm, cfg)


def test_an_object_that_leaves_the_container_after_the_release_is_not_a_success(kins, box_scene):
    """The fingers held it to the release; then it is taken out again (as if it bounced out):
    the container view after the retreat does not see it, so the pick is `place:`, not
    SUCCEEDED."""
    from crog_ros.robot.task import plan_task

    world, robot, obj, depth, mask, rows, *_ = box_scene
    cfg = PickPlaceConfig()
    cam, T_wc, q_now = _task_args(world, robot)
    task = plan_task(rows, depth, mask, cam, T_wc, kins, q_now, cfg)
    steps = task.plan.steps
    retreat = max(i for i, s in enumerate(steps) if s.name == "retreat")
    before = _setpoints_before(steps, retreat)
    io = _TakenMidway(robot, obj.body_id, after_setpoints=before + 20)
    arm = task.plan.arm
    with pytest.raises(TaskError, match=rf"^place: object not seen in the {arm} container after "
                       r"the release \(0 cm\^2"):
        execute(task.plan, io, cfg, kins[arm], cfg.base_poses[arm])
    assert not _in_container(world, obj, arm, cfg)


def _setpoints_before(steps, index: int) -> int:
    """Setpoints the plan streams before its step ``index`` starts."""
    return sum(len(s.segment.times) for s in steps[:index] if s.segment is not None)


# Scene 1020 (cluttered, less tidy world): the mask's best antipodal rectangle on a standing
# coke can lies off its axis; held by that chord the can turned in the pads and was lost on
# the transfer (fingers at 2 mm). The 3D check slides the grasp onto the axis.
def test_a_can_grasped_off_its_axis_is_held_through_it_and_reaches_the_container(kins):
    from crog_ros.demo.sim_trial import pick_trial

    record = pick_trial(1020, "cluttered", 6, target=20, kins=kins)
    assert record["target"] == "soda_can_1"
    assert record["outcome"] == "succeeded", record["reason"]
    assert len(record["attempts"]) == 1 and record["placed"].endswith("mm high")
