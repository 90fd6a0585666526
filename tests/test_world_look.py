"""The less tidy world: seeded looks (camera pose, light, table), sensor images through World,
the dataset's and the demo's use of them, and the executor's projection and perception
still working on them."""
import json
import math

import cv2
import numpy as np
import pybullet as p
import pytest

from crog_ros.camera import transform_points
from crog_ros.cli import main
from crog_ros.data.grasp_annotation import annotate
from crog_ros.demo.params import node_parameters
from crog_ros.robot import ur5e
from crog_ros.robot.execute import execute
from crog_ros.robot.grasp_pose import grasp_to_world
from crog_ros.robot.kinematics import ArmKinematics
from crog_ros.robot.pick_place import PickPlaceConfig, choose_arm
from crog_ros.sim.robot import SimArmIO, SimRobot
from crog_ros.sim.scene import SceneBuilder, SceneRequest
from crog_ros.sim.world import (
    World,
    draw_look,
    load_world_config,
    mounted_camera_pose,
    nominal_camera_pose,
)
from crog_ros.transforms import pose7_to_matrix

CELL = load_world_config()


def pose_offset(T, T_nominal):
    """(world shift xyz, tilt about the camera's x, y, z in degrees) of T from T_nominal."""
    M = T_nominal[:3, :3].T @ T[:3, :3]  # = Rx(a) Ry(b) Rz(c)
    a = math.atan2(-M[1, 2], M[2, 2])
    b = math.asin(np.clip(M[0, 2], -1, 1))
    c = math.atan2(-M[0, 1], M[0, 0])
    return T[:3, 3] - T_nominal[:3, 3], np.degrees([a, b, c])


@pytest.fixture(scope="module")
def world():
    w = World()
    SceneBuilder(w).build(SceneRequest(seed=2, num_objects=7, mode="isolated"))
    yield w
    w.close()


def test_looks_stay_within_the_configured_limits():
    nominal = nominal_camera_pose(CELL)
    light = CELL["variation"]["light"]
    shifts, tilts, shadows, tables = [], [], set(), set()
    for seed in range(60):
        look = draw_look(CELL, np.random.default_rng(seed))
        shift, tilt = pose_offset(look.T_world_cam, nominal)
        shifts.append(shift)
        tilts.append(tilt)
        for key in ("ambient", "diffuse", "specular"):
            lo, hi = light[key]
            assert lo <= getattr(look, key) <= hi
        el = math.degrees(math.asin(look.light_direction[2]))
        assert light["elevation_deg"][0] - 1e-9 <= el <= light["elevation_deg"][1] + 1e-9
        shadows.add(look.shadow)
        tables.add(look.table_rgba)
    shifts, tilts = np.abs(shifts), np.abs(tilts)
    assert shifts.max() <= 0.02 and tilts.max() <= 3.0 + 1e-9  # +-2 cm, +-3 deg
    assert shifts.max(axis=0).min() > 0.015 and tilts.max(axis=0).min() > 2.5  # and used
    assert shadows == {True, False} and len(tables) == 60


def test_a_seeded_look_renders_the_same_sensor_images(world):
    frames = []
    for seed in (5, 5, 6):
        rng = np.random.default_rng(seed)
        look = world.vary(rng)
        rgb, depth, seg = world.render()
        frames.append((look.record(), *world.sense(rgb, depth, rng), seg))
    (la, ra, da, sa), (lb, rb, db, sb), (lc, rc, dc, _) = frames
    assert la == lb and np.array_equal(ra, rb) and np.array_equal(da, db)
    assert np.array_equal(sa, sb)
    assert la != lc and not np.array_equal(ra, rc) and not np.array_equal(da, dc)
    # sensor depth: millimetres, with holes
    valid = da > 0
    np.testing.assert_allclose(da[valid] * 1000, np.rint(da[valid] * 1000), atol=2e-3)
    assert 0.002 < (~valid).mean() < 0.2


def test_the_camera_model_follows_the_jittered_pose(world):
    world.vary(np.random.default_rng(11))
    assert np.abs(world.T_world_cam[:3, 3] - nominal_camera_pose(CELL)[:3, 3]).max() > 0.005
    _, depth, seg = world.render()
    v, u = np.nonzero(seg == world.table_id)
    pick = np.linspace(0, len(u) - 1, 300).astype(int)
    pts = transform_points(world.T_world_cam,
                           world.camera.back_project(u[pick], v[pick], depth[v[pick], u[pick]]))
    assert np.abs(pts[:, 2]).max() < 2e-3  # the table plane, through the true pose


def test_a_clean_world_stays_tidy():
    with World(clean=True) as clean, World() as tidy:
        look = clean.vary(np.random.default_rng(3))
        assert look is clean.look and np.array_equal(look.T_world_cam, tidy.T_world_cam)
        rgb, depth, seg = clean.render()
        r2, d2, s2 = tidy.render()
        assert np.array_equal(rgb, r2) and np.array_equal(depth, d2)
        rn, dn = clean.sense(rgb, depth, np.random.default_rng(3))
        assert np.array_equal(rn, rgb) and np.array_equal(dn, depth)


def test_bad_variation_is_named():
    cfg = json.loads(json.dumps(CELL))
    cfg["variation"]["light"]["ambient"] = [0.9, 0.1]
    with pytest.raises(ValueError, match="light.ambient"):
        World(cfg)
    del cfg["variation"]["camera"]
    with pytest.raises(ValueError, match="variation: missing"):
        World(cfg)


def test_the_demo_gives_the_executor_the_mounted_camera_pose():
    nominal = nominal_camera_pose(CELL)
    np.testing.assert_array_equal(mounted_camera_pose(CELL, -1), nominal)
    mounted = mounted_camera_pose(CELL, 3)
    np.testing.assert_array_equal(mounted, mounted_camera_pose(CELL, 3))
    shift, tilt = pose_offset(mounted, nominal)
    assert 0 < np.abs(shift).max() <= 0.02 and np.abs(tilt).max() <= 3.0
    params = node_parameters(camera_pose_seed=3)
    assert params["arm"]["camera_pose_seed"] == 3 and params["arm"]["clean"] is False
    np.testing.assert_allclose(pose7_to_matrix(params["grasp_executor"]["camera_extrinsics"]),
                               mounted, atol=1e-12)
    clean = node_parameters(clean=True, camera_pose_seed=3)
    assert clean["arm"]["clean"] is True and "camera_extrinsics" not in clean["grasp_executor"]
    assert "camera_extrinsics" not in node_parameters()["grasp_executor"]  # launch file: nominal


@pytest.fixture(scope="module")
def kins():
    return {a: ArmKinematics(ur5e.urdf_path(a), ur5e.arm_prefix(a)) for a in ur5e.ARMS}


# coffee_mug_2 is the black mug: a fifth of its pixels have no depth
@pytest.mark.parametrize("label,seed", [("coffee_mug_2", 1), ("food_box_1", 3)])
def test_ground_truth_pick_on_sensor_depth_through_the_true_camera_pose(kins, label, seed):
    """The executor's projection (grasp_to_world) on noisy depth, with the jittered camera's
    true pose as its extrinsics, places the grasp as on ideal depth, and the pick succeeds."""
    world = World()
    try:
        robot = SimRobot.create(world)
        obj = SceneBuilder(world).build(SceneRequest(seed=seed, num_objects=1, mode="isolated",
                                                     instances=[label])).objects[0]
        rng = np.random.default_rng(seed)
        world.vary(rng)
        rgb, ideal, seg = world.render()
        _, depth = world.sense(rgb, ideal, rng)
        mask = seg == obj.body_id
        assert 0.03 < (depth[mask] == 0).mean() < 0.5  # holes on the target itself
        rects = annotate(obj, world, ideal, np.where(mask, obj.uid, 0))
        rect = rects[len(rects) // 2]
        ideal_grasp = grasp_to_world(rect, ideal, mask, world.camera, world.T_world_cam)
        grasp = grasp_to_world(rect, depth, mask, world.camera, world.T_world_cam)
        assert np.linalg.norm(grasp.position - ideal_grasp.position) < 0.003
        assert abs(grasp.opening_m - ideal_grasp.opening_m) < 0.003
        # the same pixels through the nominal pose would miss by more than the noise
        off = grasp_to_world(rect, depth, mask, world.camera, nominal_camera_pose(CELL))
        assert np.linalg.norm(off.position - grasp.position) > 0.01
        q_now = {a: robot.arms[a].joint_state()[1][:6] for a in ur5e.ARMS}
        cfg = PickPlaceConfig()
        plan = choose_arm(kins, q_now, grasp, cfg)
        execute(plan, SimArmIO(robot), cfg, kins[plan.arm], cfg.base_poses[plan.arm])
        robot.step(72)  # the object settles in the container
        pos = np.array(p.getBasePositionAndOrientation(obj.body_id,
                                                       physicsClientId=world.client)[0])
        inner = np.array(CELL["container"]["inner_size"])
        assert np.all(np.abs(pos[:2] - cfg.containers[plan.arm][:2]) < inner[:2] / 2)
    finally:
        world.close()


def test_dataset_clean_and_noisy_share_scenes_and_record_the_true_pose(tmp_path):
    roots = {}
    for name, flags in (("noisy", []), ("clean", ["--clean"])):
        roots[name] = tmp_path / name
        assert main(["data", "generate", "--out", str(roots[name]), "--scenes", "1", "--seed",
                     "5", "--workers", "1", *flags]) == 0
    scenes = {k: json.loads((r / "scenes.json").read_text()) for k, r in roots.items()}
    cards = {k: json.loads((r / "dataset_card.json").read_text()) for k, r in roots.items()}
    assert cards["clean"]["world"] == {"clean": True}
    assert cards["noisy"]["world"]["sensor"] == CELL["sensor"]
    nominal = nominal_camera_pose(CELL)
    for noisy, clean in zip(scenes["noisy"], scenes["clean"], strict=True):
        assert noisy["request"] == clean["request"]  # same objects, same drop poses
        np.testing.assert_allclose(pose7_to_matrix(clean["look"]["camera_pose"]), nominal,
                                   atol=1e-5)
        shift, tilt = pose_offset(pose7_to_matrix(noisy["look"]["camera_pose"]), nominal)
        assert 0 < np.abs(shift).max() <= 0.02 and np.abs(tilt).max() <= 3.0 + 1e-4
        im = f"{noisy['seq']}/depth/{noisy['image']}"
        d_noisy = cv2.imread(str(roots["noisy"] / im), cv2.IMREAD_UNCHANGED)
        d_clean = cv2.imread(str(roots["clean"] / im), cv2.IMREAD_UNCHANGED)
        assert (d_noisy == 0).mean() > 0.002 and (d_clean == 0).mean() < (d_noisy == 0).mean()


def _name_instruction_masks(predictor, look: str, fillers=()) -> list[tuple]:
    """(predicted mask, ground-truth mask) of the shipped model for a name instruction per
    referable object, with ``fillers`` (meaningless words) inserted if given; the same
    instructions for every look and filler set (one rng per scene)."""
    from scenes import render_scenes

    from crog_ros.data.expressions import generate_expression
    from crog_ros.data.phrasing import TRAINING  # as the shipped model was trained
    from crog_ros.data.phrasing_heldout import with_fillers

    seeds = range(NAME_SCENES)
    out = []
    for seed, (rgb, _, _, seg, graph) in zip(seeds, render_scenes(seeds, look=look),
                                             strict=True):
        rng, filler_rng = np.random.default_rng(seed), np.random.default_rng(1000 + seed)
        for node in graph.referable:
            expr = generate_expression(graph, node.uid, "name", rng, TRAINING)
            if expr is not None:
                text = with_fillers(expr.text, filler_rng, fillers) if fillers else expr.text
                out.append((predictor.predict(rgb, text).mask, seg == expr.target_uid))
    assert len(out) >= 10
    return out


def _mean_iou(pairs) -> float:
    from crog_ros.metrics import mask_iou

    return float(np.mean([mask_iou(pred, gt) for pred, gt in pairs]))


@pytest.fixture(scope="module")
def shipped():
    from crog_ros.model.predictor import Predictor

    return Predictor.load(num_threads=2)


@pytest.fixture(scope="module")
def clean_masks(shipped):
    return _name_instruction_masks(shipped, "clean")


def test_shipped_model_masks_on_sensor_images_stay_close_to_clean(shipped, clean_masks):
    """Sensor noise (depth and colour) and the jittered camera pose cost the shipped model
    almost nothing on the same scenes."""
    clean = _mean_iou(clean_masks)
    noisy = _mean_iou(_name_instruction_masks(shipped, "sensor"))
    assert clean > CLEAN_NAME_IOU and noisy >= clean - 0.05, (clean, noisy)


@pytest.mark.xfail(strict=True, reason="the session-13 model (20 epochs, test mIoU 55) still "
                   "fails it, as session 10's did; session 7's (test mIoU 43) was thrown by "
                   "light and table colour on these scenes: mean IoU 0.856 clean -> 0.262 under "
                   "the varied look; a better-trained model must pass this (then drop the marker)")
def test_masks_under_varied_light_and_table_stay_close_to_clean(shipped, clean_masks):
    """Varied light direction, ambient / specular strength and table colour (the less tidy
    world the shipped model was trained on) cost at most 0.1 mean IoU."""
    clean = _mean_iou(clean_masks)
    varied = _mean_iou(_name_instruction_masks(shipped, "full"))
    assert varied >= clean - 0.1, (clean, varied)


def test_meaningless_words_do_not_move_the_mask(shipped, clean_masks):
    """Held-out fillers ("um", "basically", a name for the robot) go through the trained
    unknown token: the mask stays where it was (mask IoU >= 0.9 between the two answers) for
    nearly every instruction. The test split's figure is in the model card (`crog evaluate
    --phrasing filler`)."""
    from crog_ros.data.phrasing_heldout import load_heldout
    from crog_ros.metrics import mask_iou

    filled = _name_instruction_masks(shipped, "clean", load_heldout().fillers)
    same = [mask_iou(a, b) >= 0.9 or not (a.any() or b.any())
            for (a, _), (b, _) in zip(clean_masks, filled, strict=True)]
    assert np.mean(same) >= 0.85, (np.mean(same), _mean_iou(clean_masks), _mean_iou(filled))


NAME_SCENES = 3
CLEAN_NAME_IOU = 0.8  # the shipped model's floor on clean rendered scenes, name instructions
