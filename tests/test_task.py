"""plan_task: ranked image grasps -> one executable plan, or a categorised reason (no motion)."""
import numpy as np
import pytest

from crog_ros.camera import look_at
from crog_ros.robot import ur5e
from crog_ros.robot.kinematics import ArmKinematics
from crog_ros.robot.pick_place import PickPlaceConfig
from crog_ros.robot.task import TaskError, plan_task
from crog_ros.sim.world import load_world_config

CELL = load_world_config()
T_WORLD_CAM = look_at(CELL["camera"]["eye"], CELL["camera"]["target"], CELL["camera"]["up"])


@pytest.fixture(scope="module")
def setup():
    from crog_ros.camera import PinholeCamera

    cam = PinholeCamera.from_yaml_dict(CELL["camera"])
    kins = {a: ArmKinematics(ur5e.urdf_path(a), ur5e.arm_prefix(a)) for a in ur5e.ARMS}
    q = {a: ur5e.HOME.copy() for a in ur5e.ARMS}
    return cam, kins, q, PickPlaceConfig()


def table_depth(cam, z_top=0.05):
    """Depth image of a flat surface at height z_top under the camera (planar z per pixel)."""
    v, u = np.mgrid[0 : cam.height, 0 : cam.width]
    rays = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones_like(u, float)], -1)
    R, t = T_WORLD_CAM[:3, :3], T_WORLD_CAM[:3, 3]
    dz = rays @ R.T[:, 2]  # world z change per unit optical depth
    return ((z_top - t[2]) / dz).astype(np.float32)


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
    assert task.rank == 1


def test_failures_are_categorised(setup):
    cam, kins, q, cfg = setup
    depth = table_depth(cam)
    with pytest.raises(TaskError, match="^grasp: no grasp candidates"):
        plan_task(np.zeros((0, 6)), depth, None, cam, T_WORLD_CAM, kins, q, cfg)
    holes = np.zeros_like(depth)
    with pytest.raises(TaskError, match="^depth: .*no valid depth"):
        plan_task(grasp_at(cam, [0.0, 0.0, 0.05]), holes, None, cam, T_WORLD_CAM, kins, q, cfg)
    with pytest.raises(TaskError,
                       match=r"^grasp: .*wider than the 85 mm stroke \(\+ 15 mm tolerance\)"):
        plan_task(grasp_at(cam, [0.0, 0.0, 0.05], width_px=400.0), depth, None, cam,
                  T_WORLD_CAM, kins, q, cfg)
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
    import dataclasses

    from crog_ros.robot.grasp_pose import GripperGeometry

    cam, kins, q, cfg = setup
    depth = table_depth(cam)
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
