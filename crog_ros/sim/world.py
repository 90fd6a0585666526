"""The simulated cell: table, one open container per arm and the RGB-D camera of sim/world.yaml.

One `World` owns one PyBullet client (never the global default), so several worlds (dataset
workers, tests, the arm node) can live in one process. The dataset generator, the arm node and
the robot code all build on this class, so images rendered for training and at run time come
from the same table, containers, lighting and camera.

A World starts tidy: nominal camera pose, fixed light, ideal images. `vary(rng)` gives it the
look of one scene (camera pose jitter, light, table colour: world.yaml `variation:`) and
`sense(rgb, depth, rng)` turns ideal images into sensor images (world.yaml `sensor:`,
crog_ros.sim.sensor). A World made with `clean=True` ignores both.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pybullet as p
import yaml

from crog_ros import sim_dir
from crog_ros.camera import (
    TINY_RENDERER_SHIFT,
    PinholeCamera,
    invert_transform,
    look_at,
    opengl_depth_to_metres,
    pybullet_projection_matrix,
    pybullet_view_matrix,
    transform_points,
)
from crog_ros.sim.sensor import SensorModel
from crog_ros.transforms import matrix_to_pose7

TIME_STEP = 1.0 / 240.0
# Last SeedSequence key of the stream that draws a scene's look and its sensor noise, so that
# they never shift the draws of the scene itself (objects, expressions).
LOOK_STREAM = 1
CAMERA_MOUNT_STREAM = 7  # SeedSequence([seed, this]) draws a mounted camera pose
PLACE_STREAM = 3  # last key of the stream that draws the place camera's sensor noise


def load_world_config(path: str | Path | None = None) -> dict:
    path = Path(path) if path else sim_dir() / "world.yaml"
    try:
        cfg = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"world config not found: {path}") from None
    for key in ("table", "workspace", "camera", "arms", "container", "variation", "sensor"):
        if not isinstance(cfg, dict) or key not in cfg:
            raise ValueError(f"{path}: missing section {key!r}")
    return cfg


@dataclass(frozen=True, eq=False)  # eq would compare the pose arrays elementwise
class Look:
    """How one scene looks apart from its objects: the true camera pose, light and table."""

    T_world_cam: np.ndarray = field(repr=False)
    light_direction: tuple[float, float, float]  # towards the light (world frame)
    ambient: float
    diffuse: float
    specular: float
    shadow: bool
    table_rgba: tuple[float, float, float, float]

    def record(self) -> dict:
        """JSON-ready: camera_pose is world <- optical frame [x y z qx qy qz qw]."""
        return {"camera_pose": [round(v, 6) for v in matrix_to_pose7(self.T_world_cam)],
                "light_direction": [round(v, 4) for v in self.light_direction],
                "ambient": round(self.ambient, 4), "diffuse": round(self.diffuse, 4),
                "specular": round(self.specular, 4), "shadow": self.shadow,
                "table_rgba": [round(v, 4) for v in self.table_rgba]}


def check_variation(config: dict) -> None:
    """ValueError naming the first bad entry of world.yaml `variation:`."""
    try:
        var = config["variation"]
        cam, light, table = var["camera"], var["light"], var["table"]
        nominal = light["nominal"]
        checks = [("camera.max_shift", float(cam["max_shift"]) >= 0),
                  ("camera.max_tilt_deg", 0 <= float(cam["max_tilt_deg"]) <= 45),
                  ("light.nominal.direction", len(nominal["direction"]) == 3),
                  ("light.shadow_probability", 0 <= float(light["shadow_probability"]) <= 1),
                  ("table.colors", len(table["colors"]) > 0
                   and all(len(c) >= 3 for c in table["colors"])),
                  ("table.jitter", float(table["jitter"]) >= 0)]
        for key in ("elevation_deg", "ambient", "diffuse", "specular"):
            lo, hi = map(float, light[key])
            checks.append((f"light.{key}", lo <= hi))
        for key in ("ambient", "diffuse", "specular"):
            float(nominal[key])
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(f"world.yaml variation: missing or malformed entry ({err!r})") from None
    bad = [name for name, ok in checks if not ok]
    if bad:
        raise ValueError(f"world.yaml variation: bad value of {', '.join(bad)}")


def nominal_camera_pose(config: dict) -> np.ndarray:
    """T_world_cam of world.yaml's camera (eye, target, up)."""
    cam = config["camera"]
    return look_at(cam["eye"], cam["target"], cam["up"])


def jitter_camera_pose(config: dict, rng: np.random.Generator) -> np.ndarray:
    """The nominal camera pose moved by up to +-max_shift along each world axis and turned
    by up to +-max_tilt_deg about each of its optical axes (variation.camera)."""
    v = config["variation"]["camera"]
    shift = rng.uniform(-1.0, 1.0, 3) * float(v["max_shift"])
    tilt = np.radians(rng.uniform(-1.0, 1.0, 3) * float(v["max_tilt_deg"]))
    T = nominal_camera_pose(config)
    R = T[:3, :3]
    for axis, angle in enumerate(tilt):  # intrinsic rotations about x, y, z of the camera
        R = R @ _axis_rotation(axis, angle)
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = R, T[:3, 3] + shift
    return out


def mounted_camera_pose(config: dict, seed: int) -> np.ndarray:
    """Where the arm node's camera is mounted for `seed` (< 0: the nominal pose). The demo
    passes the same pose to the executor as its camera_extrinsics (the calibration)."""
    if int(seed) < 0:
        return nominal_camera_pose(config)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), CAMERA_MOUNT_STREAM]))
    return jitter_camera_pose(config, rng)


def still_frame_noise(scene_seed: int, stream: int = LOOK_STREAM) -> np.random.Generator:
    """Sensor-noise draws for a frame of a still scene in lockstep: the same for every frame
    of scene `scene_seed` (`stream`: LOOK_STREAM for the scene camera, PLACE_STREAM for the
    place camera), so which frame a node answers on cannot matter."""
    return np.random.default_rng(np.random.SeedSequence([int(scene_seed), int(stream), 1]))


def place_camera_pose(config: dict) -> np.ndarray:
    """T_world_cam of world.yaml's place_camera (eye, target, up)."""
    cam = config["place_camera"]
    return look_at(cam["eye"], cam["target"], cam["up"])


def _axis_rotation(axis: int, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def _unit_direction(elevation: float, azimuth: float) -> tuple[float, float, float]:
    ce = math.cos(elevation)
    return (ce * math.cos(azimuth), ce * math.sin(azimuth), math.sin(elevation))


def nominal_look(config: dict) -> Look:
    light = config["variation"]["light"]["nominal"]
    return Look(nominal_camera_pose(config), tuple(map(float, light["direction"])),
                float(light["ambient"]), float(light["diffuse"]), float(light["specular"]),
                bool(light["shadow"]), tuple(map(float, config["table"]["color"])))


def draw_look(config: dict, rng: np.random.Generator, T_world_cam=None) -> Look:
    """A random look within world.yaml `variation:`; `T_world_cam` keeps that camera pose
    (the arm node's mounted camera) instead of drawing one."""
    var = config["variation"]
    light, table = var["light"], var["table"]
    T = jitter_camera_pose(config, rng)
    if T_world_cam is not None:
        T = np.asarray(T_world_cam, float)
    el = math.radians(rng.uniform(*light["elevation_deg"]))
    az = rng.uniform(-math.pi, math.pi)
    ambient, diffuse, specular = (float(rng.uniform(*light[k]))
                                  for k in ("ambient", "diffuse", "specular"))
    shadow = bool(rng.random() < float(light["shadow_probability"]))
    colors = table["colors"]
    base = np.asarray(colors[int(rng.integers(len(colors)))], float)[:3]
    rgb = np.clip(base + rng.uniform(-1.0, 1.0, 3) * float(table["jitter"]), 0.0, 1.0)
    return Look(T, _unit_direction(el, az), ambient, diffuse, specular, shadow,
                (*map(float, rgb), 1.0))


class World:
    """PyBullet cell with table (top at z = 0), containers and camera.

    `renderer` defaults to TinyRenderer, which is deterministic and needs no GPU; the projection
    matrix compensates its half-pixel shift so `camera` (the world.yaml intrinsics) is exactly
    the camera model of the rendered images (tests/test_scene.py checks this).
    """

    def __init__(self, config: str | Path | dict | None = None, gui: bool = False,
                 renderer: int = p.ER_TINY_RENDERER, clean: bool = False):
        self.config = config if isinstance(config, dict) else load_world_config(config)
        self.clean = bool(clean)
        check_variation(self.config)
        self.sensor = SensorModel.from_config(self.config["sensor"])
        self.client = p.connect(p.GUI if gui else p.DIRECT)
        self.renderer = renderer
        p.setGravity(0, 0, -9.81, physicsClientId=self.client)
        p.setTimeStep(TIME_STEP, physicsClientId=self.client)
        p.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=self.client)
        cam = self.config["camera"]
        self.camera = PinholeCamera.from_yaml_dict(cam)
        self.near, self.far = float(cam["near"]), float(cam["far"])
        self.frame_id = cam.get("frame_id", "camera_color_optical_frame")
        shift = TINY_RENDERER_SHIFT if renderer == p.ER_TINY_RENDERER else (0.0, 0.0)
        self._proj = pybullet_projection_matrix(self.camera, self.near, self.far, shift)
        self.table_id = self._add_table()
        self.container_ids = {arm: self._add_container(a["container_xyz"])
                               for arm, a in self.config["arms"].items()}
        self.look = nominal_look(self.config)
        self.set_look(self.look)
        # the place camera (world.yaml `place_camera`, optional): fixed over the containers
        self.place_camera = self.T_world_place = None
        if self.config.get("place_camera"):
            pc = self.config["place_camera"]
            self.place_camera = PinholeCamera.from_yaml_dict(pc)
            self.T_world_place = place_camera_pose(self.config)
            self._place_proj = pybullet_projection_matrix(self.place_camera, float(pc["near"]),
                                                          float(pc["far"]), shift)
            self._place_view = pybullet_view_matrix(self.T_world_place)
            self._place_range = float(pc["near"]), float(pc["far"])

    # ------------------------------------------------------------------ building
    def add_static_boxes(self, boxes, rgba) -> int:
        """One static body made of boxes [(half_extents, position), ...] (world frame)."""
        half = [list(h) for h, _ in boxes]
        pos = [list(c) for _, c in boxes]
        col = p.createCollisionShapeArray([p.GEOM_BOX] * len(boxes), halfExtents=half,
                                          collisionFramePositions=pos, physicsClientId=self.client)
        vis = p.createVisualShapeArray([p.GEOM_BOX] * len(boxes), halfExtents=half,
                                       visualFramePositions=pos,
                                       rgbaColors=[list(rgba)] * len(boxes),
                                       physicsClientId=self.client)
        return p.createMultiBody(0, col, vis, physicsClientId=self.client)

    def _add_table(self) -> int:
        t = self.config["table"]
        sx, sy, th = t["size"]
        body = self.add_static_boxes([((sx / 2, sy / 2, th / 2), (0, 0, -th / 2))], t["color"])
        p.changeDynamics(body, -1, lateralFriction=0.9, physicsClientId=self.client)
        return body

    def _add_container(self, xyz) -> int:
        c = self.config["container"]
        ix, iy, h = c["inner_size"]
        w = c["wall"]
        x, y, z = xyz
        ox, oy = ix / 2 + w / 2, iy / 2 + w / 2  # wall centre offsets
        boxes = [
            ((ix / 2 + w, iy / 2 + w, w / 2), (x, y, z + w / 2)),  # floor
            ((w / 2, iy / 2 + w, h / 2), (x - ox, y, z + h / 2)),
            ((w / 2, iy / 2 + w, h / 2), (x + ox, y, z + h / 2)),
            ((ix / 2, w / 2, h / 2), (x, y - oy, z + h / 2)),
            ((ix / 2, w / 2, h / 2), (x, y + oy, z + h / 2)),
        ]
        return self.add_static_boxes(boxes, c["color"])

    # ------------------------------------------------------------------ looks
    def set_camera_pose(self, T_world_cam) -> None:
        """Move the camera (world <- optical frame); `project` and renders follow it."""
        self.T_world_cam = np.array(T_world_cam, dtype=np.float64)
        self.T_cam_world = invert_transform(self.T_world_cam)
        self._view = pybullet_view_matrix(self.T_world_cam)

    def set_look(self, look: Look) -> None:
        self.look = look
        self.set_camera_pose(look.T_world_cam)
        p.changeVisualShape(self.table_id, -1, rgbaColor=list(look.table_rgba),
                            physicsClientId=self.client)

    def vary(self, rng: np.random.Generator, keep_camera: bool = False) -> Look:
        """Give the world a random look (see `draw_look`) and return it; `keep_camera` leaves
        the camera where it is. A clean world stays as it is (its look is returned)."""
        if not self.clean:
            self.set_look(draw_look(self.config, rng,
                                    self.T_world_cam if keep_camera else None))
        return self.look

    def sense(self, rgb: np.ndarray, depth: np.ndarray, rng: np.random.Generator
              ) -> tuple[np.ndarray, np.ndarray]:
        """What the RGB-D sensor reports for the ideal images of `render` (copies when
        clean): noisy colour, noisy millimetre depth with invalid (0) pixels."""
        if self.clean:
            return rgb.copy(), depth.copy()
        return self.sensor.apply(rgb, depth, self.camera.fx, rng)

    # ------------------------------------------------------------------ running
    def step(self, n: int = 1) -> None:
        for _ in range(n):
            p.stepSimulation(physicsClientId=self.client)

    def render(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Ideal images under the current look: rgb (H,W,3) uint8, depth (H,W) float32 planar
        z in metres (0 = nothing hit), seg (H,W) int32 body ids, -1 = background."""
        w, h = self.camera.width, self.camera.height
        lk = self.look
        _, _, rgba, buf, seg = p.getCameraImage(
            w, h, self._view, self._proj, renderer=self.renderer,
            lightDirection=list(lk.light_direction), shadow=int(lk.shadow),
            lightAmbientCoeff=lk.ambient, lightDiffuseCoeff=lk.diffuse,
            lightSpecularCoeff=lk.specular, physicsClientId=self.client)
        rgb = np.reshape(np.asarray(rgba, dtype=np.uint8), (h, w, 4))[:, :, :3].copy()
        buf = np.reshape(np.asarray(buf, dtype=np.float64), (h, w))
        depth = opengl_depth_to_metres(buf, self.near, self.far).astype(np.float32)
        depth[depth >= 0.999 * self.far] = 0.0  # background: nothing within range
        seg = np.reshape(np.asarray(seg, dtype=np.int32), (h, w))
        return rgb, depth, seg

    def render_place(self, rng: np.random.Generator | None = None) -> np.ndarray:
        """Depth (H,W) float32 metres of the place camera (0 = invalid), under the current
        light; with `rng` (and not clean) the sensor model's depth noise and dropout."""
        if self.place_camera is None:
            raise ValueError("world config has no place_camera")
        cam, lk = self.place_camera, self.look
        near, far = self._place_range
        _, _, rgba, buf, _ = p.getCameraImage(
            cam.width, cam.height, self._place_view, self._place_proj, renderer=self.renderer,
            lightDirection=list(lk.light_direction), shadow=0, lightAmbientCoeff=lk.ambient,
            lightDiffuseCoeff=lk.diffuse, lightSpecularCoeff=lk.specular,
            flags=p.ER_NO_SEGMENTATION_MASK, physicsClientId=self.client)
        buf = np.reshape(np.asarray(buf, dtype=np.float64), (cam.height, cam.width))
        depth = opengl_depth_to_metres(buf, near, far).astype(np.float32)
        depth[depth >= 0.999 * far] = 0.0
        if rng is None or self.clean:
            return depth
        rgb = np.reshape(np.asarray(rgba, dtype=np.uint8), (cam.height, cam.width, 4))[..., :3]
        return self.sensor.apply(rgb.copy(), depth, cam.fx, rng)[1]

    def world_to_camera(self, points) -> np.ndarray:
        """(..., 3) world points -> optical-frame points."""
        return transform_points(self.T_cam_world, points)

    def project(self, points) -> np.ndarray:
        """(..., 3) world points -> (..., 2) pixels (u, v)."""
        return self.camera.project(self.world_to_camera(points))

    def close(self) -> None:
        if self.client is not None and p.isConnected(self.client):
            p.disconnect(self.client)
        self.client = None

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass
