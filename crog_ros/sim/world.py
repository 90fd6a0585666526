"""The simulated cell: table, one open container per arm and the RGB-D camera of sim/world.yaml.

One `World` owns one PyBullet client (never the global default), so several worlds (dataset
workers, tests, the arm node) can live in one process. The dataset generator, the arm node and
the robot code all build on this class, so images rendered for training and at run time come
from the same table, containers, lighting and camera.
"""
from __future__ import annotations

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

TIME_STEP = 1.0 / 240.0
LIGHT_DIRECTION = (0.4, -0.6, 1.0)  # from above, slightly behind the camera


def load_world_config(path: str | Path | None = None) -> dict:
    path = Path(path) if path else sim_dir() / "world.yaml"
    try:
        cfg = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"world config not found: {path}") from None
    for key in ("table", "workspace", "camera", "arms", "container"):
        if not isinstance(cfg, dict) or key not in cfg:
            raise ValueError(f"{path}: missing section {key!r}")
    return cfg


class World:
    """PyBullet cell with table (top at z = 0), containers and camera.

    `renderer` defaults to TinyRenderer, which is deterministic and needs no GPU; the projection
    matrix compensates its half-pixel shift so `camera` (the world.yaml intrinsics) is exactly
    the camera model of the rendered images (tests/test_scene.py checks this).
    """

    def __init__(self, config: str | Path | dict | None = None, gui: bool = False,
                 renderer: int = p.ER_TINY_RENDERER):
        self.config = config if isinstance(config, dict) else load_world_config(config)
        self.client = p.connect(p.GUI if gui else p.DIRECT)
        self.renderer = renderer
        p.setGravity(0, 0, -9.81, physicsClientId=self.client)
        p.setTimeStep(TIME_STEP, physicsClientId=self.client)
        p.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=self.client)
        cam = self.config["camera"]
        self.camera = PinholeCamera.from_yaml_dict(cam)
        self.near, self.far = float(cam["near"]), float(cam["far"])
        self.T_world_cam = look_at(cam["eye"], cam["target"], cam["up"])
        self.T_cam_world = invert_transform(self.T_world_cam)
        self.frame_id = cam.get("frame_id", "camera_color_optical_frame")
        shift = TINY_RENDERER_SHIFT if renderer == p.ER_TINY_RENDERER else (0.0, 0.0)
        self._view = pybullet_view_matrix(self.T_world_cam)
        self._proj = pybullet_projection_matrix(self.camera, self.near, self.far, shift)
        self.table_id = self._add_table()
        self.container_ids = {arm: self._add_container(a["container_xyz"])
                               for arm, a in self.config["arms"].items()}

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

    # ------------------------------------------------------------------ running
    def step(self, n: int = 1) -> None:
        for _ in range(n):
            p.stepSimulation(physicsClientId=self.client)

    def render(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """rgb (H,W,3) uint8, depth (H,W) float32 planar z in metres (0 = nothing hit),
        seg (H,W) int32 body ids, -1 = background."""
        w, h = self.camera.width, self.camera.height
        _, _, rgba, buf, seg = p.getCameraImage(
            w, h, self._view, self._proj, renderer=self.renderer,
            lightDirection=LIGHT_DIRECTION, shadow=0, physicsClientId=self.client)
        rgb = np.reshape(np.asarray(rgba, dtype=np.uint8), (h, w, 4))[:, :, :3].copy()
        buf = np.reshape(np.asarray(buf, dtype=np.float64), (h, w))
        depth = opengl_depth_to_metres(buf, self.near, self.far).astype(np.float32)
        depth[depth >= 0.999 * self.far] = 0.0  # background: nothing within range
        seg = np.reshape(np.asarray(seg, dtype=np.int32), (h, w))
        return rgb, depth, seg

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
