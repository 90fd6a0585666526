"""Catalog, World (camera model vs renderer) and SceneBuilder."""
import numpy as np
import pybullet as p
import pytest

from crog_ros.camera import transform_points
from crog_ros.sim.catalog import MAX_GRASP_EXTENT, MAX_HEIGHT, Catalog
from crog_ros.sim.scene import SceneBuilder, SceneRequest


@pytest.fixture(scope="module")
def catalog():
    return Catalog.load()


@pytest.fixture(scope="module")
def builder(world, catalog):
    return SceneBuilder(world, catalog)


def test_catalog_size_and_graspability(catalog):
    assert len(catalog.categories) >= 20 and len(catalog.instances) >= 40
    for inst in catalog.instances.values():
        x, y, z = inst.rest_extents
        assert min(x, y) <= MAX_GRASP_EXTENT and z <= MAX_HEIGHT, inst.label
        assert inst.label.startswith(inst.category + "_") and inst.color in catalog.colors
    for cat in catalog.categories.values():  # same-category instances differ in colour or decor
        looks = {(catalog.instances[i].color, catalog.instances[i].decor) for i in cat.instances}
        assert len(looks) == len(cat.instances), cat.name


def test_catalog_errors_name_the_entry(tmp_path, catalog):
    with pytest.raises(ValueError, match="unknown catalog instance 'apple_9'"):
        catalog.instance("apple_9")
    bad = tmp_path / "catalog.yaml"
    text = (catalog_path := __import__("crog_ros").sim_dir() / "catalog.yaml").read_text()
    bad.write_text(text.replace("color: brown}", "color: mauve}", 1))
    with pytest.raises(ValueError, match=r"apple_1\.decor\[0\].*mauve"):
        Catalog.load(bad)
    bad.write_text(text.replace("size: [0.130, 0.050, 0.170]", "size: [0.130, 0.090, 0.170]", 1))
    with pytest.raises(ValueError, match="cereal_box_1.*not graspable"):
        Catalog.load(bad)
    assert catalog_path.is_file()


def test_render_outputs_and_planar_depth(world):
    rgb, depth, seg = world.render()
    assert rgb.shape == (480, 640, 3) and rgb.dtype == np.uint8
    assert depth.shape == (480, 640) and depth.dtype == np.float32
    assert seg.shape == (480, 640) and seg.dtype == np.int32
    table = seg == world.table_id
    assert table.mean() > 0.5
    # table pixels back-project onto the plane z = 0
    v, u = np.nonzero(table)
    pick = np.linspace(0, len(u) - 1, 200).astype(int)
    pts = transform_points(world.T_world_cam,
                           world.camera.back_project(u[pick], v[pick], depth[v[pick], u[pick]]))
    assert np.abs(pts[:, 2]).max() < 2e-3
    for arm, body in world.container_ids.items():
        lo, hi = p.getAABB(body, physicsClientId=world.client)
        centre = (np.array(lo[:2]) + np.array(hi[:2])) / 2
        assert np.allclose(centre, world.config["arms"][arm]["container_xyz"][:2], atol=1e-3)


def test_camera_model_matches_renderer(world):
    """Centroids of small spheres land where World.camera projects their centres (< 0.3 px)."""
    cid = world.client
    vis = p.createVisualShape(p.GEOM_SPHERE, radius=0.012, rgbaColor=[1, 0, 0, 1],
                              physicsClientId=cid)
    points = [(-0.25, -0.15, 0.05), (0.25, 0.15, 0.05), (0.0, 0.0, 0.1), (0.3, -0.2, 0.02),
              (-0.3, 0.25, 0.03)]
    bodies = [p.createMultiBody(0, -1, vis, basePosition=q, physicsClientId=cid) for q in points]
    try:
        _, depth, seg = world.render()
        for q, b in zip(points, bodies, strict=True):
            v, u = np.nonzero(seg == b)
            assert len(u) > 50
            # the centroid of a sphere's image is slightly off its projected centre off-axis;
            # the bias is far below the 0.5 px renderer shift this test guards against
            uv = world.project(np.array(q))
            assert abs(u.mean() - uv[0]) < 0.3 and abs(v.mean() - uv[1]) < 0.3, (q, uv)
    finally:
        for b in bodies:
            p.removeBody(b, physicsClientId=cid)


def test_scene_is_deterministic_and_on_the_table(builder):
    req = SceneRequest(seed=11, num_objects=12, mode="cluttered", distractors=2)
    a = builder.build(req)
    poses_a = np.array([o.pose for o in a.objects])
    builder.build(SceneRequest(seed=5, num_objects=7, mode="isolated"))
    b = builder.build(req)
    assert [o.label for o in a.objects] == [o.label for o in b.objects]
    assert np.array_equal(poses_a, np.array([o.pose for o in b.objects]))
    assert [o.uid for o in b.objects] == list(range(1, len(b.objects) + 1))
    assert len(b.objects) + len(b.removed) == 12
    for o in b.objects:
        assert abs(o.pose[0]) < 0.7 and abs(o.pose[1]) < 0.45 and o.aabb[0][2] > -0.005
        assert abs(np.linalg.norm(o.pose[3:]) - 1) < 1e-6


def test_forced_categories_distractors_and_clear(builder, world):
    scene = builder.build(SceneRequest(seed=2, num_objects=6, mode="isolated",
                                       categories=["apple", "bowl"], distractors=2))
    cats = [o.category for o in scene.objects]
    assert "apple" in cats and "bowl" in cats
    counts = {c: cats.count(c) for c in cats}
    assert sum(n - 1 for n in counts.values()) >= 2  # the distractors share a category
    builder.clear()
    fixed = 1 + len(world.container_ids)  # table and containers stay
    assert p.getNumBodies(physicsClientId=world.client) == fixed


def test_isolated_objects_keep_apart(builder):
    scene = builder.build(SceneRequest(seed=4, num_objects=8, mode="isolated"))
    xy = np.array([o.pose[:2] for o in scene.objects])
    d = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(len(xy))
    assert d.min() > 0.03


def test_impossible_requests(builder):
    with pytest.raises(ValueError, match="unknown catalog category 'unicorn'"):
        builder.build(SceneRequest(categories=["unicorn"]))
    with pytest.raises(ValueError, match="unknown catalog instance 'apple_7'"):
        builder.build(SceneRequest(instances=["apple_7"]))
    with pytest.raises(ValueError, match="isolated workspace"):
        builder.build(SceneRequest(num_objects=20, mode="isolated", instances=["kleenex_1"] * 20))
    with pytest.raises(ValueError, match="num_objects"):
        builder.build(SceneRequest(num_objects=0))
    with pytest.raises(ValueError, match="do not fit"):
        builder.build(SceneRequest(num_objects=2, categories=["apple"], distractors=2))
    with pytest.raises(ValueError, match="mode"):
        builder.build(SceneRequest(mode="messy"))


def test_build_fixed_and_tight_aabb(builder, catalog):
    scene = builder.build_fixed([("lemon_1", 0.0, 0.0, 0.7), ("soda_can_1", 0.2, 0.0, 0.0)])
    lemon, can = scene.objects
    d = catalog.instance("lemon_1").body.size[0]
    assert abs(lemon.aabb[0][2]) < 2e-3 and abs(lemon.aabb[1][2] - d) < 2e-3
    assert abs(can.aabb[1][2] - 0.122) < 2e-3 and np.allclose(can.pose[:2], (0.2, 0.0), atol=5e-3)
    with pytest.raises(ValueError, match="apple_8"):
        builder.build_fixed([("apple_8", 0, 0, 0)])


def test_decor_that_stands_out_of_the_body_collides_and_thin_decor_stays_visual(builder,
                                                                                 catalog):
    """The depth camera sees a pear's neck: the fingers must be able to hold it (a visual-only
    neck was a phantom the pads closed through). Its 5 mm stalk and an apple's stem stay
    visual."""
    pear, apple = catalog.instance("pear_1"), catalog.instance("apple_1")
    assert [d.size for d in pear.colliding_decor] == [(0.044, 0.044, 0.044)]
    assert apple.colliding_decor == ()
    scene = builder.build_fixed([("pear_1", 0.0, 0.0, 0.0), ("apple_1", 0.2, 0.0, 0.0)])
    top = {}
    for o in scene.objects:  # what a probe from above touches first
        x, y = o.pose[:2]
        hit = p.rayTest((x, y, 0.5), (x, y, 0.0), physicsClientId=builder.world.client)[0]
        assert hit[0] == o.body_id
        top[o.label] = hit[3][2]
    assert top["pear_1"] == pytest.approx(0.033 + 0.030 + 0.022, abs=3e-3)  # the neck's top
    assert top["apple_1"] == pytest.approx(0.070, abs=3e-3)  # the body's: no stem


def test_target_room_keeps_the_asked_for_objects_free(builder):
    """With target_room the objects of the forced category stand on the table with the room
    clear around them (physics may nudge a neighbour a little) and nothing on top; without it
    the same request packs them in (the dataset's scenes)."""
    def tightest(scene):
        """(smallest gap from a food box's footprint to another's, lowest box's bottom)"""
        gaps, bottoms = [], []
        for t in scene.objects:
            if t.category != "food_box":
                continue
            (tx0, ty0, tz0), (tx1, ty1, _) = t.aabb
            bottoms.append(tz0)
            for o in scene.objects:
                if o is not t:
                    (x0, y0, _), (x1, y1, _) = o.aabb
                    gaps.append(max(x0 - tx1, tx0 - x1, y0 - ty1, ty0 - y1))
        return min(gaps), max(bottoms)

    req = dict(seed=3, num_objects=9, mode="cluttered", categories=["food_box"], distractors=2)
    roomy = builder.build(SceneRequest(**req, target_room=0.04))
    assert sum(o.category == "food_box" for o in roomy.objects) >= 3
    gap, highest_bottom = tightest(roomy)
    assert gap > 0.03 and highest_bottom < 0.005  # all on the table, none on a pile
    gap, highest_bottom = tightest(builder.build(SceneRequest(**req)))
    assert gap < 0.0 and highest_bottom > 0.02  # packed: one touches, one lies on another
    with pytest.raises(ValueError, match="target_room"):
        builder.build(SceneRequest(**req, target_room=0.5))
