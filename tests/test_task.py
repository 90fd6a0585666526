"""plan_task: ranked image grasps -> one executable plan, or a categorised reason (no motion)."""
import numpy as np
import pytest
from depth_scenes import T_WORLD_CAM, box_at, scene_depth

from crog_ros.robot import ur5e
from crog_ros.robot.kinematics import ArmKinematics
from crog_ros.robot.pick_place import PickPlaceConfig
from crog_ros.robot.task import TaskError, plan_task
from crog_ros.sim.world import load_world_config


@pytest.fixture(scope="module")
def setup():
    from crog_ros.camera import PinholeCamera

    cam = PinholeCamera.from_yaml_dict(load_world_config()["camera"])
    kins = {a: ArmKinematics(ur5e.urdf_path(a), ur5e.arm_prefix(a)) for a in ur5e.ARMS}
    q = {a: ur5e.HOME.copy() for a in ur5e.ARMS}
    return cam, kins, q, PickPlaceConfig()


def table_depth(cam, z_top=0.05):
    """A box top at z_top under each grasp the tests use (the table around it)."""
    return scene_depth(cam, [box_at(x, y, z_top=z_top)
                             for x, y in ((-0.15, 0.0), (0.0, 0.0), (0.1, 0.05), (0.3, 0.2))])[0]


def grasp_at(cam, xyz, width_px=40.0, angle=0.0):
    p_cam = np.linalg.inv(T_WORLD_CAM) @ np.r_[xyz, 1.0]
    u, v = cam.project(p_cam[:3])
    return np.array([[u, v, width_px, 20.0, angle, 0.9]])


def test_reachable_grasp_gives_a_plan(setup):
    cam, kins, q, cfg = setup
    task = plan_task(grasp_at(cam, [-0.15, 0.0, 0.05]), table_depth(cam), None, cam, T_WORLD_CAM,
                     kins, q, cfg)
    assert task.rank == 0 and task.plan.arm in ("left", "right")
    assert np.linalg.norm(task.grasp.position[:2] - [-0.15, 0.0]) < 0.01


def test_second_grasp_is_used_when_the_first_cannot_be_done(setup):
    cam, kins, q, cfg = setup
    depth = table_depth(cam)
    first = grasp_at(cam, [0.0, 0.0, 0.05])
    first[0, 0] = 900.0  # outside the image
    grasps = np.vstack([first, grasp_at(cam, [0.1, 0.05, 0.05])])
    task = plan_task(grasps, depth, None, cam, T_WORLD_CAM, kins, q, cfg)
    np.testing.assert_array_equal(task.row, grasps[1])
    assert task.source == "network"


def test_failures_are_categorised(setup):
    cam, kins, q, cfg = setup
    depth = table_depth(cam)
    with pytest.raises(TaskError, match="^grasp: no grasp candidates"):
        plan_task(np.zeros((0, 6)), depth, None, cam, T_WORLD_CAM, kins, q, cfg)
    holes = np.zeros_like(depth)
    with pytest.raises(TaskError, match="^depth: .*no valid depth"):
        plan_task(grasp_at(cam, [0.0, 0.0, 0.05]), holes, None, cam, T_WORLD_CAM, kins, q, cfg)
    wide_box, wide_masks = scene_depth(cam, [box_at(0.0, 0.0, size=(0.12, 0.10))])
    with pytest.raises(TaskError, match=r"^grasp: the target is wider than the stroke in every "
                       r"direction tried: .*target is 1\d\d mm across the jaws"):
        plan_task(grasp_at(cam, [0.0, 0.0, 0.05], width_px=400.0), wide_box, wide_masks[0],
                  cam, T_WORLD_CAM, kins, q, cfg)
    # 0.94 m from the left arm's base: beyond a UR5e's reach
    with pytest.raises(TaskError, match="^ik: "):
        plan_task(grasp_at(cam, [0.3, 0.2, 0.05]), depth, None, cam, T_WORLD_CAM, kins, q, cfg,
                  arm_choice="left")
    with pytest.raises(TaskError, match="^arm: unknown arm choice"):
        plan_task(grasp_at(cam, [0.0, 0.0, 0.05]), depth, None, cam, T_WORLD_CAM, kins, q, cfg,
                  arm_choice="middle")


def test_pregrasp_opening_is_full_by_default_and_width_based_on_request():
    from crog_ros.robot.grasp_pose import GripperGeometry

    g = GripperGeometry()
    assert g.pregrasp_opening(0.03) == pytest.approx(g.stroke)  # weak widths: open fully
    tight = GripperGeometry(min_pregrasp_opening=0.0)
    assert tight.pregrasp_opening(0.03) == pytest.approx(0.05)  # width + 2 cm
    assert tight.pregrasp_opening(0.2) == pytest.approx(tight.stroke)  # never past the stroke


def test_untried_grasps_drops_neighbours_of_failed_grasps_with_the_same_axis():
    from crog_ros.robot.task import untried_grasps

    g = np.array([[100, 100, 40, 20, 0.0, 0.9],    # failed
                  [104, 103, 40, 20, 0.1, 0.8],    # 5 px away, 6 deg: the same grasp
                  [104, 103, 40, 20, 1.2, 0.7],    # same place, turned 69 deg: different
                  [100, 100, 40, 20, 3.1, 0.6],    # pi - 0.04 rad: the same axis
                  [130, 100, 40, 20, 0.0, 0.5]])   # 30 px away: different
    left = untried_grasps(g, [g[0]])
    np.testing.assert_array_equal(left[:, 5], [0.7, 0.5])
    assert len(untried_grasps(g, [g[0], g[2], g[4]])) == 0
    np.testing.assert_array_equal(untried_grasps(g, []), g)


def test_a_rectangle_slightly_wider_than_the_stroke_is_planned_within_the_tolerance(setup):
    """Without the 3D check the rectangle's width is the opening; the tolerance lets a
    rectangle a little wider than the stroke through."""
    import dataclasses

    from crog_ros.robot.grasp_check import GraspCheckConfig
    from crog_ros.robot.grasp_pose import GripperGeometry

    cam, kins, q, cfg = setup
    cfg = dataclasses.replace(cfg, check=GraspCheckConfig(enabled=False))
    depth = scene_depth(cam, table_z=0.05)[0]  # all at one height: the rectangle alone counts
    probe = plan_task(grasp_at(cam, [-0.15, 0.0, 0.05]), depth, None, cam, T_WORLD_CAM, kins, q,
                      cfg)
    px_per_m = 40.0 / probe.grasp.opening_m
    wide = grasp_at(cam, [-0.15, 0.0, 0.05], width_px=0.093 * px_per_m)  # 93 mm rectangle
    task = plan_task(wide, depth, None, cam, T_WORLD_CAM, kins, q, cfg)
    assert task.grasp.opening_m == pytest.approx(0.093, abs=0.002)
    assert cfg.gripper.pregrasp_opening(task.grasp.opening_m) == pytest.approx(0.085)
    strict = dataclasses.replace(cfg, gripper=GripperGeometry(width_tolerance=0.0))
    with pytest.raises(TaskError, match="93 mm wider than the 85 mm stroke"):
        plan_task(wide, depth, None, cam, T_WORLD_CAM, kins, q, strict)
    # with the check, the opening is the box's measured width, whatever the rectangle says
    checked = plan_task(wide, table_depth(cam), None, cam, T_WORLD_CAM, kins, q, setup[3])
    assert checked.grasp.opening_m == pytest.approx(0.04, abs=0.006)


def test_without_network_grasps_the_mask_gives_geometric_ones(setup):
    cam, kins, q, cfg = setup
    depth, masks = scene_depth(cam, [box_at(-0.15, 0.0, size=(0.04, 0.10))])
    task = plan_task(np.zeros((0, 6)), depth, masks[0], cam, T_WORLD_CAM, kins, q, cfg)
    assert task.source == "geometric"
    # across the 40 mm side (a few degrees off square: the pads meet the corners first)
    assert 0.038 <= task.grasp.opening_m <= 0.05
    # each failed grasp is left out next time, so a retry always has a different one
    again = plan_task(np.zeros((0, 6)), depth, masks[0], cam, T_WORLD_CAM, kins, q, cfg,
                      tried=[task.row])
    assert np.hypot(*(again.row[:2] - task.row[:2])) >= 10 or \
        abs(np.sin(again.row[4] - task.row[4])) >= np.sin(np.radians(20))


def test_bad_masks_fail_before_planning(setup):
    cam, kins, q, cfg = setup
    depth, masks = scene_depth(cam, [box_at(-0.15, 0.0)])
    border = masks[0].copy()
    border[0, 100:110] = True
    with pytest.raises(TaskError, match="^mask: the target mask touches the image border"):
        plan_task(grasp_at(cam, [-0.15, 0.0, 0.05]), depth, border, cam, T_WORLD_CAM, kins, q,
                  cfg)
    with pytest.raises(TaskError, match="^mask: the target mask is empty"):
        plan_task(grasp_at(cam, [-0.15, 0.0, 0.05]), depth, np.zeros_like(border), cam,
                  T_WORLD_CAM, kins, q, cfg)
    holes = np.where(masks[0], np.nan, depth).astype(np.float32)  # no depth on the target
    with pytest.raises(TaskError, match="^(depth|grasp): "):
        plan_task(grasp_at(cam, [-0.15, 0.0, 0.05]), holes, masks[0], cam, T_WORLD_CAM, kins,
                  q, cfg)


def test_the_lift_clears_the_tallest_neighbour_before_moving_sideways(setup):
    cam, kins, q, cfg = setup
    depth, masks = scene_depth(cam, [box_at(-0.15, 0.0), box_at(-0.05, 0.08, size=(0.05, 0.05),
                                                                   z_top=0.30)])
    task = plan_task(grasp_at(cam, [-0.15, 0.0, 0.05]), depth, masks[0], cam, T_WORLD_CAM,
                     kins, q, cfg, arm_choice="left")
    g = task.grasp.position
    hang = g[2] - cfg.table_z  # the held box's bottom is this far below the tcp
    lift = task.plan.poses["lift"][:3, 3]
    np.testing.assert_allclose(lift[:2], g[:2], atol=1e-9)  # straight up first
    assert lift[2] - hang >= 0.30 + cfg.scene_clearance - 0.005
    low = plan_task(grasp_at(cam, [-0.15, 0.0, 0.05]), table_depth(cam), None, cam,
                    T_WORLD_CAM, kins, q, cfg, arm_choice="left")
    assert low.plan.poses["lift"][2, 3] == pytest.approx(low.grasp.position[2] + cfg.lift_height)


def test_the_gripper_comes_down_from_above_a_tall_neighbour(setup):
    """A 22 cm bottle beside the target, clear of the fingers but within the gripper's sweep:
    the pre-grasp goes up above it (the approach never passes low over it) and the descent
    from there is straight; a retreat after a miss goes back up as high."""
    cam, kins, q, cfg = setup
    depth, masks = scene_depth(cam, [box_at(-0.15, 0.0), box_at(-0.15, -0.065, size=(0.04, 0.04),
                                                                   z_top=0.22)])
    task = plan_task(grasp_at(cam, [-0.15, 0.0, 0.05]), depth, masks[0], cam, T_WORLD_CAM,
                     kins, q, cfg, arm_choice="left")
    pre, grasp = task.plan.poses["pregrasp"][:3, 3], task.plan.poses["grasp"][:3, 3]
    np.testing.assert_allclose(pre[:2], grasp[:2], atol=1e-9)
    assert pre[2] >= 0.22 + cfg.scene_clearance
    assert task.plan.approach_height == pytest.approx(pre[2] - grasp[2])
    low = plan_task(grasp_at(cam, [-0.15, 0.0, 0.05]), table_depth(cam), None, cam, T_WORLD_CAM,
                    kins, q, cfg, arm_choice="left")
    assert low.plan.approach_height == cfg.approach_height


def test_the_approach_goes_over_tall_clutter_between_home_and_the_target(setup):
    """A 25 cm box between the left arm's home and the target: the direct move would sweep the
    gripper past it low, so the approach goes straight up first, across at the lift height and
    straight down above the target."""
    cam, kins, q, cfg = setup
    depth, masks = scene_depth(cam, [box_at(0.0, 0.0), box_at(-0.10, 0.05, size=(0.05, 0.05),
                                                                  z_top=0.25)])
    task = plan_task(grasp_at(cam, [0.0, 0.0, 0.05]), depth, masks[0], cam, T_WORLD_CAM,
                     kins, q, cfg, arm_choice="left")
    approach = [s for s in task.plan.steps if s.name == "approach"]
    assert len(approach) >= 3  # up, over, then straight down
    lift = task.plan.waypoints["lift"]
    over = next(a for a in approach if np.allclose(a.segment.positions[-1], lift, atol=1e-9))
    T_wb = cfg.base_poses["left"]
    T = T_wb @ kins["left"].fk(over.segment.positions[0])  # where it starts across
    assert T[2, 3] + cfg.gripper.tcp_offset * T[2, 2] >= 0.25 + cfg.scene_clearance
    np.testing.assert_allclose(approach[-1].segment.positions[-1], task.plan.waypoints["pregrasp"],
                               atol=1e-9)


def test_an_arm_is_not_planned_into_the_other_one(setup):
    from crog_ros.robot.pick_place import PlanningError, choose_arm

    cam, kins, q, cfg = setup
    task = plan_task(grasp_at(cam, [-0.15, 0.0, 0.05]), table_depth(cam), None, cam,
                     T_WORLD_CAM, kins, q, cfg, arm_choice="left")
    # park the right arm's tool where the left arm's pre-grasp is
    T_rb = np.linalg.inv(cfg.base_poses["right"]) @ task.plan.poses["pregrasp"]
    T_rb[:3, 3] += T_rb[:3, :3] @ np.array([0.0, 0.0, -0.2])  # tool0 above the tcp
    r = kins["right"].ik(T_rb, ur5e.HOME)
    assert r.converged, r.reason
    in_the_way = dict(q, right=r.q)
    with pytest.raises(PlanningError, match="of the other arm"):
        choose_arm(kins, in_the_way, task.grasp, cfg, arms=["left"])


def test_a_plan_depends_on_the_request_only(setup):
    """IK restarts are seeded by the question, so a rerun plans the same motion whatever was
    solved before it (no run-history in the demo's trials)."""
    cam, kins, q, cfg = setup
    depth, masks = scene_depth(cam, [box_at(-0.15, 0.0)])
    args = (grasp_at(cam, [-0.15, 0.0, 0.05]), depth, masks[0], cam, T_WORLD_CAM, kins, q, cfg)
    first = plan_task(*args)
    for kin in kins.values():  # unrelated solves in between, some needing restarts
        kin.ik(kin.fk(ur5e.HOME + 0.3), ur5e.HOME - 0.5)
    second = plan_task(*args)
    assert first.plan.arm == second.plan.arm
    for name, qa in first.plan.waypoints.items():
        np.testing.assert_array_equal(qa, second.plan.waypoints[name])
    np.testing.assert_array_equal(first.plan.stream(), second.plan.stream())


def test_bad_input_fails_before_motion_and_the_arm_never_moves(setup):
    """The issue's bad input, through the retry policy onto the simulated arm: each fails in
    planning with its reason, and not one setpoint or gripper command reaches the arm."""
    from crog_ros.robot.execute import execute
    from crog_ros.robot.task import pick_with_retries
    from crog_ros.sim.robot import SimArmIO, SimRobot
    from crog_ros.sim.world import World

    cam, kins, q, cfg = setup
    depth, masks = scene_depth(cam, [box_at(-0.15, 0.0)])
    region = scene_depth(cam, [box_at(-0.15, 0.0, size=(0.26, 0.26), z_top=0.001)])[1][0]
    blind = np.where(region, 0.0, depth).astype(np.float32)  # no depth anywhere near it
    border = masks[0].copy()
    border[100:140, 0] = True
    wide, wide_masks = scene_depth(cam, [box_at(-0.15, 0.0, size=(0.12, 0.10))])
    cases = [(blind, masks[0], r"^depth: .*no valid depth"),
             (depth, border, r"^mask: the target mask touches the image border"),
             (wide, wide_masks[0], r"^grasp: the target is wider than the stroke in every "
                                   r"direction tried")]
    with World() as world:
        robot = SimRobot.create(world)
        io = SimArmIO(robot)
        sent = []
        io.send_setpoint = lambda arm, qq, due: sent.append(qq)  # would move the arm
        io.command_gripper = lambda arm, opening: sent.append(opening)
        before = robot.joint_state()[1].copy()
        for d, mask, reason in cases:
            def plan(tried, q_now, d=d, mask=mask):
                return plan_task(grasp_at(cam, [-0.15, 0.0, 0.05]), d, mask, cam, T_WORLD_CAM,
                                 kins, q_now, cfg, tried=tried)

            def run(task, attempt):
                execute(task.plan, io, cfg, kins[task.plan.arm], cfg.base_poses[task.plan.arm])

            with pytest.raises(TaskError, match=reason):
                pick_with_retries(plan, run, lambda: q, 2)
        assert sent == []
        np.testing.assert_array_equal(robot.joint_state()[1], before)


def _world_xy(cam, depth):
    """World (x, y) of every pixel of a depth image of the cell's camera."""
    v, u = np.mgrid[0 : cam.height, 0 : cam.width]
    p = np.stack([(u - cam.cx) / cam.fx * depth, (v - cam.cy) / cam.fy * depth, depth], -1)
    w = p @ T_WORLD_CAM[:3, :3].T + T_WORLD_CAM[:3, 3]
    return w[..., 0], w[..., 1]


def short_mask_scene(cam):
    """A 50 x 100 mm box (graspable only across its 50 mm side) with a taller neighbour 25 mm
    beside it, and a mask that stops 17 mm short of the box's far side, as a referring mask
    that covers two thirds of its object does."""
    depth, masks = scene_depth(cam, [box_at(-0.1, 0.0, size=(0.05, 0.10)),
                                     box_at(-0.03, 0.0, size=(0.04, 0.06), z_top=0.07)])
    x, _ = _world_xy(cam, depth)
    return depth, masks, masks[0] & (x < -0.092)


def test_a_mask_short_of_its_object_is_completed_from_depth_when_nothing_else_fits(setup):
    from crog_ros.robot.target_mask import MaskCompletionConfig

    cam, kins, q, cfg = setup
    depth, (box, neighbour), short = short_mask_scene(cam)
    # on the short mask every grasp across the box closes on its unmasked side ("a
    # neighbour") and the 100 mm along it does not fit the stroke
    as_given = PickPlaceConfig(mask_completion=MaskCompletionConfig(enabled=False))
    with pytest.raises(TaskError, match="^grasp: "):
        plan_task(np.zeros((0, 6)), depth, short, cam, T_WORLD_CAM, kins, q, as_given)
    task = plan_task(np.zeros((0, 6)), depth, short, cam, T_WORLD_CAM, kins, q, cfg)
    assert task.mask_added_px > 0 and "completed from depth" in task.summary()
    # held across the whole box, at its middle: the completed mask is the box
    assert abs(task.grasp.position[0] + 0.1) < 0.006
    assert 0.045 <= task.grasp.opening_m <= 0.06
    # a mask that fits as given is planned as given
    assert plan_task(np.zeros((0, 6)), depth, box, cam, T_WORLD_CAM, kins, q,
                     cfg).mask_added_px == 0


def test_mask_completion_takes_the_rest_of_the_object_and_leaves_a_grazed_neighbour_out(setup):
    from crog_ros.robot.target_mask import complete_mask

    cam, _, _, _ = setup
    depth, (box, neighbour), short = short_mask_scene(cam)
    # the mask also spills onto a corner of the neighbour (a fifth of it)
    x, y = _world_xy(cam, depth)
    spill = neighbour & (x < -0.042) & (y < -0.005)
    assert 0.05 < spill.sum() / neighbour.sum() < 0.3
    completed, added = complete_mask(short | spill, depth, cam, T_WORLD_CAM)
    assert added == int((completed & ~(short | spill)).sum()) > 0
    rest = box & ~short
    assert (completed & rest).sum() >= 0.95 * rest.sum()  # the box's far side is in
    assert not (completed & neighbour & ~spill).any()  # the neighbour did not grow
    # an image without depth leaves the mask as it is
    same, none = complete_mask(short, np.full_like(depth, np.nan), cam, T_WORLD_CAM)
    assert none == 0 and np.array_equal(same, short)
