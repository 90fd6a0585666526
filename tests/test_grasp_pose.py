"""Pixel grasp -> 3D top-down grasp, on a rendered World scene with a known box."""
import math

import numpy as np
import pybullet as p
import pytest

from crog_ros.camera import PinholeCamera, look_at
from crog_ros.grasp import Grasp2D, fold_angle
from crog_ros.robot.grasp_pose import (
    GraspProjectionError,
    GripperGeometry,
    fold_yaw,
    grasp_to_world,
    robust_grasp_depth,
    top_down_pose,
)
from crog_ros.sim.world import World

BOX_HALF = (0.03, 0.02, 0.025)  # 6 x 4 x 5 cm


@pytest.fixture(scope="module")
def scene():
    """World with one yawed box; rendered once for every test of the module."""
    w = World()
    centre, yaw = np.array([0.06, 0.04, BOX_HALF[2]]), 0.4
    cid = w.client
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=BOX_HALF, physicsClientId=cid)
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=BOX_HALF, rgbaColor=[0.8, 0.2, 0.2, 1],
                              physicsClientId=cid)
    body = p.createMultiBody(0.1, col, vis, basePosition=centre,
                             baseOrientation=p.getQuaternionFromEuler([0, 0, yaw]),
                             physicsClientId=cid)
    rgb, depth, seg = w.render()
    yield w, depth, seg == body, centre, yaw
    w.close()


def _gt_grasp(world, centre, yaw, opening):
    """Rectangle across the box's short side (its local y), from the projected top face."""
    top = centre + [0, 0, BOX_HALF[2]]
    axis = np.array([-math.sin(yaw), math.cos(yaw), 0.0])  # box local y in the world
    c, a, b = world.project(np.array([top, top - axis * opening / 2, top + axis * opening / 2]))
    du, dv = b - a
    return Grasp2D(c[0], c[1], math.hypot(du, dv), 20.0, fold_angle(-math.atan2(dv, du)))


def test_rendered_box_grasp_is_within_1cm(scene):
    world, depth, mask, centre, yaw = scene
    opening = 2 * BOX_HALF[1]
    g = _gt_grasp(world, centre, yaw, opening)
    gripper = GripperGeometry()
    pose = grasp_to_world(g, depth, mask, world.camera, world.T_world_cam, gripper)
    assert np.linalg.norm(pose.position[:2] - centre[:2]) < 0.01
    assert pose.top_z == pytest.approx(2 * BOX_HALF[2], abs=0.005)
    assert pose.position[2] == pytest.approx(2 * BOX_HALF[2] - gripper.finger_depth, abs=0.005)
    assert pose.opening_m == pytest.approx(opening, abs=0.004)
    finger_axis_yaw = yaw + math.pi / 2
    assert abs(fold_angle(pose.yaw - finger_axis_yaw)) < math.radians(2)
    assert -math.pi / 2 < pose.yaw <= math.pi / 2
    # The pose matrix points the tool down with the fingers along the yaw.
    T = pose.matrix()
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1])
    np.testing.assert_allclose(T[:3, 0], [math.cos(pose.yaw), math.sin(pose.yaw), 0], atol=1e-12)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)


def test_grasp_height_never_below_the_table(scene):
    world, depth, mask, centre, yaw = scene
    g = _gt_grasp(world, centre, yaw, 0.04)
    deep = GripperGeometry(finger_depth=0.2, table_clearance=0.015)
    pose = grasp_to_world(g, depth, mask, world.camera, world.T_world_cam, deep)
    assert pose.position[2] == pytest.approx(0.015)


def test_robust_depth_uses_the_mask_and_ignores_invalid_pixels(scene):
    world, depth, mask, centre, yaw = scene
    g = _gt_grasp(world, centre, yaw, 0.04)
    clean = robust_grasp_depth(depth, mask, g)
    noisy = depth.copy()
    rows, cols = np.nonzero(mask)
    noisy[rows[::3], cols[::3]] = 0.0  # holes
    noisy[rows[1::7], cols[1::7]] = np.nan
    noisy[rows[2::11], cols[2::11]] = 9.0  # beyond max_depth
    assert robust_grasp_depth(noisy, mask, g) == pytest.approx(clean, abs=0.003)
    # The mask has nothing under the rectangle: fall back to the rectangle itself.
    assert robust_grasp_depth(depth, np.zeros_like(mask), g) > 0
    with pytest.raises(GraspProjectionError, match="no valid depth"):
        robust_grasp_depth(np.zeros_like(depth), mask, g)
    with pytest.raises(GraspProjectionError, match="no valid depth"):
        robust_grasp_depth(np.full_like(depth, np.nan), None, g)


def test_bad_grasps_raise_with_a_reason():
    cam = PinholeCamera(640, 480, 525.0, 525.0, 319.5, 239.5)
    T = look_at([0, -0.34, 0.86], [0, 0.02, 0], [0, 1, 0])
    depth = np.full((480, 480 * 4 // 3), 0.8, np.float32)
    mask = np.ones(depth.shape, bool)
    with pytest.raises(GraspProjectionError, match="outside"):
        grasp_to_world([700, 100, 30, 20, 0.0], depth, mask, cam, T)
    with pytest.raises(GraspProjectionError, match="outside"):
        grasp_to_world([-5, 100, 30, 20, 0.0], depth, mask, cam, T)
    with pytest.raises(GraspProjectionError, match="depth image"):
        grasp_to_world([100, 100, 30, 20, 0.0], depth[:100], mask, cam, T)
    with pytest.raises(GraspProjectionError, match="mask"):
        grasp_to_world([100, 100, 30, 20, 0.0], depth, mask[:100], cam, T)
    with pytest.raises(ValueError):
        grasp_to_world([100, 100, 30, 20, math.nan], depth, mask, cam, T)
    # a flat plane 0.8 m away gives a valid grasp; opening scales with depth
    pose = grasp_to_world([320, 240, 52.5, 20, 0.0, 0.9], depth, mask, cam, T)
    assert pose.opening_m == pytest.approx(0.08, rel=0.1)


def test_fold_yaw_and_top_down_pose():
    assert fold_yaw(math.pi) == pytest.approx(0.0)
    assert fold_yaw(-math.pi / 2) == pytest.approx(math.pi / 2)
    assert fold_yaw(0.1, reference=math.pi) == pytest.approx(0.1 + math.pi)
    for ref in (-2.0, 0.0, 1.0, 3.0):
        y = fold_yaw(1.3, reference=ref)
        assert abs(y - ref) <= math.pi / 2 + 1e-9
        assert abs(math.sin(y - 1.3)) < 1e-9
    T = top_down_pose([0.1, 0.2, 0.3], 0.5)
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12)
