"""The 3D check of grasp candidates (robot/grasp_check.py) and the geometric candidates from a
mask (grasp_candidates.py), on exact synthetic depth images of boxes on the table."""
import math

import numpy as np
import pytest
from depth_scenes import CAMERA, T_WORLD_CAM, box_at, scene_depth

from crog_ros.grasp_candidates import geometric_grasps
from crog_ros.robot.grasp_check import GraspCheckConfig, HeightMap, check_grasp
from crog_ros.robot.grasp_pose import GraspPose3D, GripperGeometry

GRIP = GripperGeometry()


def pose(x, y, yaw=0.0, opening=0.04):
    return GraspPose3D(np.array([x, y, 0.02]), yaw, opening, 0.5, 0.05)


def check(boxes, target, x, y, yaw=0.0, **kw):
    depth, masks = scene_depth(CAMERA, boxes)
    hmap = HeightMap(depth, masks[target], CAMERA, T_WORLD_CAM)
    return check_grasp(pose(x, y, yaw), hmap, GRIP, **kw)


def test_an_isolated_box_is_grasped_across_its_width_at_a_depth_from_its_height():
    r = check([box_at(-0.1, 0.0, size=(0.05, 0.10), z_top=0.06)], 0, -0.1, 0.0)
    assert r.ok, r.reason
    assert r.span == pytest.approx(0.05, abs=0.004)
    assert r.grasp.top_z == pytest.approx(0.06, abs=0.002)
    # fingertips finger_depth (30 mm) below the top of a 60 mm box; a 20 mm box: 3/4 of it
    assert r.grasp.position[2] == pytest.approx(0.03, abs=0.003)
    low = check([box_at(-0.1, 0.0, size=(0.05, 0.10), z_top=0.02)], 0, -0.1, 0.0)
    assert low.ok and low.grasp.position[2] == pytest.approx(0.005, abs=0.003)
    assert r.pregrasp_opening == pytest.approx(GRIP.stroke)
    assert 0.5 < r.score <= 1.0


def test_an_off_centre_grasp_is_recentred_on_its_contacts():
    r = check([box_at(-0.1, 0.0, size=(0.05, 0.10))], 0, -0.112, 0.0)
    assert r.ok and r.grasp.position[0] == pytest.approx(-0.1, abs=0.003)


def test_a_grasp_beside_the_box_is_rejected():
    r = check([box_at(-0.1, 0.0, size=(0.04, 0.06))], 0, -0.1, 0.06)  # 3 cm past its end
    assert not r.ok and "misses the target" in r.reason


def test_a_pad_past_the_end_of_a_box_is_rejected_and_a_grasp_near_it_slides_inwards():
    box = [box_at(-0.1, 0.0, size=(0.05, 0.10), z_top=0.04)]
    # the pads centred on the box's end (the one towards the camera: the table beyond it is
    # seen): half of each pad would press on the box's edge and wedge it out
    end = check(box, 0, -0.1, -0.05)
    assert not end.ok and "pad would hold the target over only" in end.reason, end.reason
    off = GraspCheckConfig(pad_coverage=0.0)
    assert check(box, 0, -0.1, -0.05, config=off).ok  # the rule turned off
    middle = check(box, 0, -0.1, 0.0)
    assert middle.ok, middle.reason
    near = check(box, 0, -0.1, -0.045)  # 5 mm inside the end: slid onto the middle part
    assert near.ok and near.grasp.position[1] > -0.03, near.reason


def test_a_closing_line_across_a_hollow_is_rejected():
    # a square cup 70 mm across, 6 mm walls, its floor 5 mm above the table
    x0, y0, a, w = 0.0, 0.0, 0.035, 0.006
    cup = [(x0 - a, x0 - a + w, y0 - a, y0 + a, 0.08), (x0 + a - w, x0 + a, y0 - a, y0 + a, 0.08),
           (x0 - a, x0 + a, y0 - a, y0 - a + w, 0.08), (x0 - a, x0 + a, y0 + a - w, y0 + a, 0.08),
           (x0 - a + w, x0 + a - w, y0 - a + w, y0 + a - w, 0.005)]
    depth, masks = scene_depth(CAMERA, cup)
    cup_mask = np.any(masks, axis=0)
    r = check_grasp(pose(0.0, 0.0), HeightMap(depth, cup_mask, CAMERA, T_WORLD_CAM), GRIP)
    assert not r.ok and "hollow" in r.reason, r.reason


def test_a_neighbour_under_a_finger_narrows_the_opening_or_rejects():
    target = box_at(-0.1, 0.0, size=(0.04, 0.06))
    near = box_at(-0.1 + 0.04, 0.0, size=(0.02, 0.06), z_top=0.08)  # 10 mm gap, taller
    r = check([target, near], 0, -0.1, 0.0)
    assert not r.ok and "right finger lands on something" in r.reason, r.reason
    roomy = box_at(-0.1 + 0.058, 0.0, size=(0.02, 0.06), z_top=0.08)  # 28 mm gap
    r = check([target, roomy], 0, -0.1, 0.0)
    assert r.ok, r.reason
    assert r.pregrasp_opening < GRIP.stroke and r.pregrasp_opening >= r.span + 0.005
    # across the other axis the neighbour is out of the way: the full opening
    r = check([target, near], 0, -0.1, 0.0, yaw=math.pi / 2)
    assert r.ok and r.pregrasp_opening == pytest.approx(GRIP.stroke)


def test_a_box_wider_than_the_stroke_is_rejected_with_its_width():
    r = check([box_at(0.0, 0.0, size=(0.12, 0.05))], 0, 0.0, 0.0)
    assert not r.ok and r.too_wide and "target is 12" in r.reason, r.reason


def test_geometric_grasps_close_across_the_narrow_side_first():
    depth, masks = scene_depth(CAMERA, [box_at(-0.1, 0.0, size=(0.04, 0.10))])
    rows = geometric_grasps(masks[0], depth, CAMERA.K)
    assert len(rows) >= 3
    hmap = HeightMap(depth, masks[0], CAMERA, T_WORLD_CAM)
    from crog_ros.robot.grasp_pose import grasp_to_world

    best = grasp_to_world(rows[0], depth, masks[0], CAMERA, T_WORLD_CAM)
    assert abs(math.cos(best.yaw)) > 0.95  # closing along world x, the 40 mm side
    assert best.opening_m == pytest.approx(0.04 + 0.01, abs=0.006)  # + 5 mm per side
    assert check_grasp(best, hmap, GRIP).ok
    # rows are distinct: no two within 10 px and 20 degrees of each other
    for i in range(len(rows)):
        for j in range(i):
            near = np.hypot(*(rows[i, :2] - rows[j, :2])) < 10
            turn = abs((rows[i, 4] - rows[j, 4] + np.pi / 2) % np.pi - np.pi / 2)
            assert not (near and turn < np.radians(20))
    assert np.all(np.diff(rows[:, 5]) <= 0)


def test_geometric_grasps_scale_with_the_image():
    m = np.zeros((480, 640), bool)
    m[200:230, 300:360] = True
    small = geometric_grasps(m)
    big = geometric_grasps(np.kron(m, np.ones((2, 2), bool)))
    assert big[0, 2] == pytest.approx(2 * small[0, 2], rel=0.05)
    assert big[0, 3] == pytest.approx(2 * small[0, 3], rel=0.05)
    assert len(geometric_grasps(np.zeros((48, 64), bool))) == 0
    with pytest.raises(ValueError, match="2-D"):
        geometric_grasps(np.zeros(10, bool))


def test_pads_off_the_middle_of_the_target_slide_along_their_width_onto_it():
    """A can held by a chord near its rim turns in the pads and slides out on the way; the
    check moves the grasp onto the middle of the target's stretch along the pads' width."""
    box = [box_at(-0.1, 0.0, size=(0.05, 0.06))]
    r = check(box, 0, -0.1, 0.02)  # closing along x, 20 mm off the middle along y
    assert r.ok and r.grasp.position[1] == pytest.approx(0.0, abs=0.003), r.grasp.position
    cfg = GraspCheckConfig(max_side_recentre=0.0)
    assert check(box, 0, -0.1, 0.02, config=cfg).grasp.position[1] == pytest.approx(0.02,
                                                                                     abs=0.002)
    # a long box: towards its middle, by at most max_side_recentre (30 mm)
    long = check([box_at(-0.1, 0.0, size=(0.05, 0.20))], 0, -0.1, 0.09)
    assert long.ok and long.grasp.position[1] == pytest.approx(0.06, abs=0.003)
    # where the slid line is blocked by a neighbour, the line as given is kept
    boxes = [box_at(-0.1, 0.0, size=(0.05, 0.06)),
             box_at(-0.06, -0.01, size=(0.02, 0.02), z_top=0.09)]
    kept = check(boxes, 0, -0.1, 0.02)
    assert kept.ok and kept.grasp.position[1] == pytest.approx(0.02, abs=0.003)


def test_target_pixels_without_depth_count_as_target_on_its_top():
    """A 70 mm box whose right half returned no depth (a taller neighbour's stereo shadow, a
    dark print): its mask still covers it, so the fingers open around the whole box instead of
    around the seen half, where the right finger would come down on the box."""
    depth, masks = scene_depth(CAMERA, [box_at(-0.1, 0.0, size=(0.07, 0.06))])
    u = np.arange(CAMERA.width)[None, :].repeat(CAMERA.height, 0)
    centre_u = CAMERA.project(np.linalg.inv(T_WORLD_CAM)[:3] @ [-0.1, 0.0, 0.05, 1.0])[0]
    depth = np.where(masks[0] & (u > centre_u), np.nan, depth)
    whole = check_grasp(pose(-0.1, 0.0), HeightMap(depth, masks[0], CAMERA, T_WORLD_CAM), GRIP)
    assert whole.ok and whole.span == pytest.approx(0.07, abs=0.005), whole.reason
    assert whole.grasp.position[0] == pytest.approx(-0.1, abs=0.004)
    off = GraspCheckConfig(fill_target_gaps=False)
    half = check_grasp(pose(-0.1, 0.0), HeightMap(depth, masks[0], CAMERA, T_WORLD_CAM, config=off),
                       GRIP, off)
    # without the fill the seen half is all there is: the right finger's inner face would be
    # inside the box's true extent (x up to -0.065)
    assert half.ok and half.span < 0.045
    assert half.grasp.position[0] + GRIP.stroke / 2 < -0.065


def test_a_finger_is_not_sent_into_space_a_neighbour_hides_from_the_camera():
    """The camera looks towards +y. A 120 mm box in front of the target hides the table
    between them: the near finger would go down there blind (the target's own hidden part
    could be there). Space hidden by the target itself (behind it) is the target's own side."""
    target = box_at(0.0, 0.03, size=(0.06, 0.05), z_top=0.05)
    front = (-0.05, 0.05, -0.07, -0.045, 0.12)
    depth, masks = scene_depth(CAMERA, [target, front])
    hmap = HeightMap(depth, masks[0], CAMERA, T_WORLD_CAM)
    r = check_grasp(pose(0.0, 0.03, yaw=math.pi / 2), hmap, GRIP)
    assert not r.ok and "neighbour hides the view" in r.reason, r.reason
    off = GraspCheckConfig(occlusion_margin=0.0)
    assert check_grasp(pose(0.0, 0.03, yaw=math.pi / 2),
                       HeightMap(depth, masks[0], CAMERA, T_WORLD_CAM, config=off), GRIP, off).ok
    # closing along x the fingers stay in view, beside the target
    assert check_grasp(pose(0.0, 0.03), hmap, GRIP).ok
    # the same target alone and 150 mm tall hides the table behind itself: no objection
    tall, tall_masks = scene_depth(CAMERA, [box_at(0.0, 0.03, size=(0.06, 0.05), z_top=0.15)])
    alone = check_grasp(pose(0.0, 0.03, yaw=math.pi / 2),
                        HeightMap(tall, tall_masks[0], CAMERA, T_WORLD_CAM), GRIP)
    assert alone.ok, alone.reason


def tilted_box_depth(x0, x1, y0, y1, z0, slope_deg):
    """Depth and mask of the table with one box whose top rises along +y from z0 at y0."""
    v, u = np.mgrid[0 : CAMERA.height, 0 : CAMERA.width]
    rays = np.stack([(u - CAMERA.cx) / CAMERA.fx, (v - CAMERA.cy) / CAMERA.fy,
                     np.ones_like(u, float)], -1)
    R, t = T_WORLD_CAM[:3, :3], T_WORLD_CAM[:3, 3]
    w = rays @ R.T
    depth = -t[2] / w[..., 2]
    b = math.tan(math.radians(slope_deg))
    lam = (z0 + b * (t[1] - y0) - t[2]) / (w[..., 2] - b * w[..., 1])
    p = t + w * lam[..., None]
    hit = (p[..., 0] >= x0) & (p[..., 0] <= x1) & (p[..., 1] >= y0) & (p[..., 1] <= y1)
    hit &= (lam > 0) & (lam < depth)
    return np.where(hit, lam, depth).astype(np.float32), hit


def test_a_tilted_top_is_not_squeezed_along_its_slope():
    depth, mask = tilted_box_depth(-0.13, -0.07, -0.03, 0.03, 0.04, 25.0)
    hmap = HeightMap(depth, mask, CAMERA, T_WORLD_CAM)
    along = check_grasp(pose(-0.1, 0.0, yaw=math.pi / 2), hmap, GRIP)
    assert not along.ok and "slopes 2" in along.reason, along.reason
    across = check_grasp(pose(-0.1, 0.0), hmap, GRIP)  # along the hinge: upright faces
    assert across.ok, across.reason
    flat_depth, flat_mask = tilted_box_depth(-0.13, -0.07, -0.03, 0.03, 0.05, 0.0)
    assert check_grasp(pose(-0.1, 0.0, yaw=math.pi / 2),
                       HeightMap(flat_depth, flat_mask, CAMERA, T_WORLD_CAM), GRIP).ok


def test_the_palm_never_comes_down_on_a_neighbour_beside_the_fingers():
    """A tall box beside the closing line, clear of the pads but under the palm: a thin target
    cannot be held higher, so the grasp is refused; a taller one is held higher up."""
    tall = box_at(-0.1, 0.028, size=(0.03, 0.022), z_top=0.095)  # y 17..39 mm: the palm's side
    thin = box_at(-0.1, 0.0, size=(0.03, 0.02), z_top=0.02)
    r = check([thin, tall], 0, -0.1, 0.0)
    assert not r.ok and "palm would hit something" in r.reason, r.reason
    assert check([thin, tall], 0, -0.1, 0.0, config=GraspCheckConfig(palm_margin=-1.0)).ok
    high = box_at(-0.1, 0.0, size=(0.03, 0.02), z_top=0.06)
    r = check([high, tall], 0, -0.1, 0.0)
    assert r.ok, r.reason
    # fingertips 30 mm below the top would put the palm (60 mm above them) 5 mm into the box
    # beside: they stop 10 mm higher, palm_margin clear of it
    assert r.grasp.position[2] == pytest.approx(0.095 + 0.005 - GRIP_FINGER, abs=0.003)
    alone = check([high], 0, -0.1, 0.0)
    assert alone.ok and alone.grasp.position[2] == pytest.approx(0.03, abs=0.003)


GRIP_FINGER = GraspCheckConfig().finger_length


def test_height_map_lookups_inside_and_outside_the_mapped_region():
    """On the box: its top and the target's; beyond the map in every direction:
    the table, nothing seen, no target, not covered."""
    depth, masks = scene_depth(CAMERA, [box_at(-0.1, 0.0, size=(0.05, 0.10), z_top=0.06)])
    hmap = HeightMap(depth, masks[0], CAMERA, T_WORLD_CAM, table_z=0.0)
    on_box = np.array([[-0.1, 0.0], [-0.09, 0.03]])
    np.testing.assert_allclose(hmap.height_at(on_box), 0.06, atol=0.002)
    np.testing.assert_allclose(hmap.target_at(on_box), 0.06, atol=0.002)
    assert hmap.covers(on_box).all()
    beside = np.array([[-0.02, 0.0]])  # seen table, off the target
    assert abs(hmap.height_at(beside)[0]) < 0.002 and hmap.target_at(beside)[0] == -np.inf
    far = np.array([[5.0, 0.0], [-5.0, 0.0], [0.0, 5.0], [0.0, -5.0]])
    assert not hmap.covers(far).any()
    assert (hmap.height_at(far) == 0.0).all()
    assert (hmap.height_at(far, seen_only=True) == -np.inf).all()
    assert (hmap.target_at(far) == -np.inf).all()
    # one lookup serves all three maps
    cells = hmap.cells(np.vstack([on_box, far]))
    np.testing.assert_array_equal(hmap.height_at(None, cells=cells),
                                  hmap.height_at(np.vstack([on_box, far])))
    assert hmap.obstacle_top() < 0.01  # only the target stands on this table
