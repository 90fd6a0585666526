"""Tests of crog_ros.camera, including a real PyBullet (TinyRenderer, DIRECT) render."""
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from crog_ros.camera import (
    TINY_RENDERER_SHIFT,
    PinholeCamera,
    depth_to_metres,
    invert_transform,
    look_at,
    metres_to_depth,
    opengl_depth_to_metres,
    pybullet_projection_matrix,
    pybullet_view_matrix,
    transform_points,
)

WORLD_YAML = Path(__file__).resolve().parents[1] / "sim" / "world.yaml"
KINECT = PinholeCamera(640, 480, 525.0, 525.0, 319.5, 239.5)


def world_camera():
    return yaml.safe_load(WORLD_YAML.read_text())["camera"]


# ------------------------------------------------------------------------ intrinsics
def test_intrinsics_and_constructors():
    d = world_camera()
    cam = PinholeCamera.from_yaml_dict(d)
    assert cam == KINECT
    np.testing.assert_array_equal(cam.K, [[525, 0, 319.5], [0, 525, 239.5], [0, 0, 1]])
    assert cam.fovy_deg == pytest.approx(49.134, abs=1e-3)
    assert cam.fovx_deg == pytest.approx(math.degrees(2 * math.atan(320 / 525)))
    assert PinholeCamera.from_k(cam.K, 640, 480) == cam
    info = SimpleNamespace(k=cam.K.reshape(-1).tolist(), width=640, height=480)
    assert PinholeCamera.from_camera_info(info) == cam
    fields = cam.camera_info_fields()
    assert fields["k"][0] == 525.0 and fields["p"][2] == 319.5 and fields["p"][3] == 0.0
    with pytest.raises(ValueError, match="missing"):
        PinholeCamera.from_yaml_dict({"width": 640})
    with pytest.raises(ValueError, match="fx"):
        PinholeCamera(640, 480, 0.0, 525, 320, 240)
    with pytest.raises(ValueError, match="width"):
        PinholeCamera(0, 480, 525, 525, 320, 240)
    with pytest.raises(ValueError, match="skew"):
        PinholeCamera.from_k([[525, 1, 320], [0, 525, 240], [0, 0, 1]], 640, 480)
    with pytest.raises(ValueError, match="3x3"):
        PinholeCamera.from_k([1, 2, 3], 640, 480)


def test_project_back_project():
    uv = KINECT.project([[0.1, -0.05, 1.0], [0.0, 0.0, 2.0]])
    np.testing.assert_allclose(uv, [[372.0, 213.25], [319.5, 239.5]])
    assert KINECT.project([0.2, 0.1, 0.5]).shape == (2,)
    assert np.all(np.isnan(KINECT.project([[0.1, 0.1, 0.0], [0.1, 0.1, -1.0]])))
    pts = KINECT.back_project(np.array([372.0, 0.0]), np.array([213.25, 479.0]), 1.0)
    np.testing.assert_allclose(pts[0], [0.1, -0.05, 1.0])
    assert pts.shape == (2, 3)
    grid_u, grid_v = np.meshgrid(np.arange(0, 640, 37.0), np.arange(0, 480, 41.0))
    z = np.full(grid_u.shape, 0.8)
    back = KINECT.back_project(grid_u, grid_v, z)
    assert back.shape == grid_u.shape + (3,)
    np.testing.assert_allclose(KINECT.project(back), np.stack([grid_u, grid_v], -1), atol=1e-9)
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        KINECT.project([[1.0, 2.0]])


# ------------------------------------------------------------------------ extrinsics
def test_look_at_world_camera():
    d = world_camera()
    T = look_at(d["eye"], d["target"], d["up"])
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(T[:3, 3], d["eye"])
    fwd = np.subtract(d["target"], d["eye"])
    np.testing.assert_allclose(R[:, 2], fwd / np.linalg.norm(fwd), atol=1e-12)
    np.testing.assert_allclose(R[:, 0], [1.0, 0.0, 0.0], atol=1e-12)  # image right = world +x
    Tc = invert_transform(T)
    # the target projects to the principal point; +x to the right; far (+y) side is image up
    uv = KINECT.project(transform_points(Tc, np.array([d["target"], [0.1, 0.02, 0.0],
                                                       [0.0, 0.15, 0.0]])))
    np.testing.assert_allclose(uv[0], [319.5, 239.5], atol=1e-9)
    assert uv[1, 0] > 319.5 + 10 and abs(uv[1, 1] - 239.5) < 1e-9
    assert uv[2, 1] < 239.5 - 10
    # straight down from above with up = +y: x_cam = +x, y_cam = -y
    T2 = look_at([0, 0, 1], [0, 0, 0], [0, 1, 0])
    np.testing.assert_allclose(T2[:3, :3], [[1, 0, 0], [0, -1, 0], [0, 0, -1]], atol=1e-12)
    with pytest.raises(ValueError, match="parallel"):
        look_at([0, 0, 1], [0, 0, 0], [0, 0, 1])
    with pytest.raises(ValueError, match="coincide"):
        look_at([0, 0, 1], [0, 0, 1], [0, 1, 0])


def test_transforms():
    T = look_at([0.3, -0.2, 0.9], [0.0, 0.1, 0.0], [0, 1, 0])
    pts = np.random.default_rng(0).normal(size=(10, 3))
    np.testing.assert_allclose(transform_points(invert_transform(T), transform_points(T, pts)),
                               pts, atol=1e-12)
    np.testing.assert_allclose(invert_transform(T) @ T, np.eye(4), atol=1e-12)
    with pytest.raises(ValueError, match="4x4"):
        transform_points(np.eye(3), pts)


# ------------------------------------------------------------------------ depth
def test_depth_conversions():
    assert opengl_depth_to_metres(0.0, 0.1, 3.0) == pytest.approx(0.1)
    assert opengl_depth_to_metres(1.0, 0.1, 3.0) == pytest.approx(3.0)
    f = np.array([[1.25, np.nan, np.inf], [-1.0, 0.0, 0.5]], np.float32)
    out = depth_to_metres(f, "32FC1")
    assert out.dtype == np.float32
    np.testing.assert_array_equal(out, [[1.25, 0, 0], [0, 0, 0.5]])
    assert np.isnan(f[0, 1])  # input untouched
    mm = np.array([0, 1000, 65535, 523], np.uint16)
    np.testing.assert_allclose(depth_to_metres(mm, "16UC1"), [0, 1.0, 65.535, 0.523], rtol=1e-6)
    np.testing.assert_array_equal(metres_to_depth([0.5234, np.nan, -1, 70.0], "16UC1"),
                                  [523, 0, 0, 65535])
    np.testing.assert_array_equal(metres_to_depth([0.5, np.inf], "32FC1"), [0.5, 0.0])
    with pytest.raises(ValueError, match="unsupported depth encoding"):
        depth_to_metres(mm, "rgb8")
    with pytest.raises(ValueError, match="unsupported depth encoding"):
        metres_to_depth(f, "8UC1")
    with pytest.raises(ValueError, match="integer"):
        depth_to_metres(f, "16UC1")
    with pytest.raises(ValueError, match="float"):
        depth_to_metres(mm, "32FC1")
    with pytest.raises(ValueError, match="near"):
        opengl_depth_to_metres(0.5, 1.0, 0.5)


# ------------------------------------------------------------------------ pybullet
def test_matrices_match_pybullet_helpers():
    p = pytest.importorskip("pybullet")
    d = world_camera()
    T = look_at(d["eye"], d["target"], d["up"])
    np.testing.assert_allclose(pybullet_view_matrix(T),
                               p.computeViewMatrix(d["eye"], d["target"], d["up"]), atol=1e-6)
    np.testing.assert_allclose(pybullet_projection_matrix(KINECT, 0.1, 3.0),
                               p.computeProjectionMatrixFOV(KINECT.fovy_deg, 640 / 480, 0.1, 3.0),
                               atol=1e-6)
    assert len(pybullet_view_matrix(T)) == 16
    with pytest.raises(ValueError, match="near"):
        pybullet_projection_matrix(KINECT, 0.0, 3.0)


@pytest.fixture(scope="module")
def pb():
    p = pytest.importorskip("pybullet")
    cid = p.connect(p.DIRECT)
    yield p, cid
    p.disconnect(cid)


def _render(pb, cam, T, near, far, shift):
    p, cid = pb
    _, _, _, depth, seg = p.getCameraImage(
        cam.width, cam.height, pybullet_view_matrix(T),
        pybullet_projection_matrix(cam, near, far, shift),
        renderer=p.ER_TINY_RENDERER, physicsClientId=cid,
    )
    h, w = cam.height, cam.width
    return (opengl_depth_to_metres(np.asarray(depth).reshape(h, w), near, far),
            np.asarray(seg).reshape(h, w))


@pytest.mark.parametrize(
    "cam",
    [KINECT, PinholeCamera(640, 480, 600.0, 500.0, 300.0, 262.0)],  # fx != fy, off-centre
    ids=["kinect", "offcentre"],
)
def test_pybullet_render_matches_projection(pb, cam):
    p, cid = pb
    d = world_camera()
    near, far = d["near"], d["far"]
    T = look_at(d["eye"], d["target"], d["up"])
    Tc = invert_transform(T)
    radius = 0.02
    points = np.array([[0.0, 0.02, 0.03], [0.18, 0.12, 0.05], [-0.2, -0.1, 0.02]])
    vs = p.createVisualShape(p.GEOM_SPHERE, radius=radius, physicsClientId=cid)
    spheres = [p.createMultiBody(0, -1, vs, basePosition=pt.tolist(), physicsClientId=cid)
               for pt in points]
    ground_vs = p.createVisualShape(p.GEOM_BOX, halfExtents=[1.0, 1.0, 0.01], physicsClientId=cid)
    ground = p.createMultiBody(0, -1, ground_vs, basePosition=[0, 0, -0.01], physicsClientId=cid)
    try:
        for shift, tol in (((0.0, 0.0), 1.0), (TINY_RENDERER_SHIFT, 0.3)):
            depth, seg = _render(pb, cam, T, near, far, shift)
            for body, pt in zip(spheres, points, strict=True):
                pc = transform_points(Tc, pt)
                rows, cols = np.nonzero(seg == body)
                assert rows.size > 300
                centroid = np.array([cols.mean(), rows.mean()])
                np.testing.assert_allclose(centroid, cam.project(pc), atol=tol)
                # the nearest sphere point lies at optical-axis z = z_centre - r
                assert abs(depth[seg == body].min() - (pc[2] - radius)) < 0.002
            # the table plane z = 0: rendered depth equals the ray/plane optical-axis z
            vv, uu = np.meshgrid(np.arange(20, 480, 60), np.arange(20, 640, 60), indexing="ij")
            on_plane = seg[vv, uu] == ground
            assert on_plane.mean() > 0.9
            rays_w = transform_points(T, cam.back_project(uu, vv, 1.0)) - T[:3, 3]
            z_expected = -T[2, 3] / rays_w[..., 2]  # ray parameter = z in the optical frame
            err = np.abs(depth[vv, uu] - z_expected)[on_plane]
            # within 2 mm as rendered; to 0.1 mm once TinyRenderer's half-pixel shift is undone
            assert err.max() < (0.002 if shift == (0.0, 0.0) else 0.0001)
    finally:
        for b in spheres + [ground]:
            p.removeBody(b, physicsClientId=cid)
