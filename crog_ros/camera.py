"""Pinhole camera math in one place (sim renderer, grasp executor, perception node).

Frames: the camera frame is the ROS optical frame (REP 103/105 "_optical_frame"): z forward
along the optical axis, x right and y down in the image. Pixel coordinates: u = column,
v = row, pixel centres at integer coordinates, origin top-left. ``T_a_b`` maps points in frame b
to frame a (4x4 homogeneous).

PyBullet: matrices are column-major flat lists of 16 floats. The projection matrix places the
principal point at (cx, cy) with the textbook pixel-centre convention, which the EGL/OpenGL
renderer follows. TinyRenderer (the DIRECT-mode fallback) draws everything shifted by
(+0.5, -0.5) px (ros_ur_reference.md §5); pass ``pixel_shift=TINY_RENDERER_SHIFT`` to
:func:`pybullet_projection_matrix` to cancel it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "PinholeCamera",
    "TINY_RENDERER_SHIFT",
    "look_at",
    "transform_points",
    "invert_transform",
    "pybullet_view_matrix",
    "pybullet_projection_matrix",
    "opengl_depth_to_metres",
    "depth_to_metres",
    "metres_to_depth",
]

TINY_RENDERER_SHIFT = (-0.5, 0.5)
"""(du, dv) to pass as ``pixel_shift`` so TinyRenderer images match the intrinsics exactly."""

_OPTICAL_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])


@dataclass(frozen=True)
class PinholeCamera:
    """Ideal pinhole camera (no distortion). ``width``/``height`` in pixels, fx..cy in pixels."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        for f in ("width", "height"):
            v = getattr(self, f)
            if int(v) != v or int(v) <= 0:
                raise ValueError(f"PinholeCamera.{f} must be a positive integer, got {v!r}")
            object.__setattr__(self, f, int(v))
        for f in ("fx", "fy", "cx", "cy"):
            v = float(getattr(self, f))
            if not math.isfinite(v):
                raise ValueError(f"PinholeCamera.{f} must be finite, got {v}")
            if f in ("fx", "fy") and v <= 0:
                raise ValueError(f"PinholeCamera.{f} must be > 0, got {v}")
            object.__setattr__(self, f, v)

    # ---------------------------------------------------------------- constructors
    @classmethod
    def from_k(cls, K, width: int, height: int) -> PinholeCamera:
        """From a 3x3 intrinsic matrix (or its 9 row-major entries, as in CameraInfo.k)."""
        k = np.asarray(K, dtype=np.float64).reshape(-1)
        if k.shape[0] != 9:
            raise ValueError(f"K must be 3x3 (9 values), got {np.shape(K)}")
        k = k.reshape(3, 3)
        if abs(k[0, 1]) > 1e-9 or abs(k[2, 2] - 1.0) > 1e-9 or np.any(np.abs(k[2, :2]) > 1e-9):
            raise ValueError(f"K must be [[fx,0,cx],[0,fy,cy],[0,0,1]] (no skew), got {k.tolist()}")
        return cls(width, height, k[0, 0], k[1, 1], k[0, 2], k[1, 2])

    @classmethod
    def from_yaml_dict(cls, d: dict) -> PinholeCamera:
        """From a mapping with keys width, height, fx, fy, cx, cy (sim/world.yaml ``camera:``)."""
        missing = [k for k in ("width", "height", "fx", "fy", "cx", "cy") if k not in d]
        if missing:
            raise ValueError(f"camera dict is missing key(s) {missing}")
        return cls(d["width"], d["height"], d["fx"], d["fy"], d["cx"], d["cy"])

    @classmethod
    def from_camera_info(cls, info) -> PinholeCamera:
        """From a sensor_msgs/CameraInfo-like object (attributes ``k``, ``width``, ``height``)."""
        return cls.from_k(list(info.k), int(info.width), int(info.height))

    # ---------------------------------------------------------------- properties
    @property
    def K(self) -> np.ndarray:
        return np.array(
            [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]], dtype=np.float64
        )

    @property
    def fovy_deg(self) -> float:
        """Vertical field of view 2 atan(H / (2 fy)) in degrees."""
        return math.degrees(2.0 * math.atan(self.height / (2.0 * self.fy)))

    @property
    def fovx_deg(self) -> float:
        return math.degrees(2.0 * math.atan(self.width / (2.0 * self.fx)))

    def camera_info_fields(self) -> dict:
        """Fields of a sensor_msgs/CameraInfo for this camera (plumb_bob, zero distortion)."""
        return {
            "width": self.width,
            "height": self.height,
            "distortion_model": "plumb_bob",
            "d": [0.0] * 5,
            "k": self.K.reshape(-1).tolist(),
            "r": np.eye(3).reshape(-1).tolist(),
            "p": [self.fx, 0.0, self.cx, 0.0, 0.0, self.fy, self.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        }

    # ---------------------------------------------------------------- projection
    def project(self, points_cam) -> np.ndarray:
        """(..., 3) points in the optical frame -> (..., 2) pixels (u, v).

        Points with z <= 0 (behind the camera) give NaN.
        """
        p = np.asarray(points_cam, dtype=np.float64)
        if p.ndim == 0 or p.shape[-1] != 3:
            raise ValueError(f"points_cam must have shape (..., 3), got {p.shape}")
        z = p[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            zs = np.where(z > 0, z, np.nan)
            u = self.fx * p[..., 0] / zs + self.cx
            v = self.fy * p[..., 1] / zs + self.cy
        return np.stack([u, v], axis=-1)

    def back_project(self, u, v, z) -> np.ndarray:
        """Pixels (u, v) with optical-axis depth z (metres) -> (..., 3) points (broadcasts)."""
        u, v, z = np.broadcast_arrays(
            np.asarray(u, dtype=np.float64),
            np.asarray(v, dtype=np.float64),
            np.asarray(z, dtype=np.float64),
        )
        x = (u - self.cx) / self.fx * z
        y = (v - self.cy) / self.fy * z
        return np.stack([x, y, z], axis=-1)


# -------------------------------------------------------------------- rigid transforms
def touches_border(mask) -> bool:
    """Whether a boolean image mask reaches the image's outermost rows or columns: the object
    may go on beyond the view, so its size is unknown."""
    m = np.asarray(mask, bool)
    return bool(m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any())


def _check_T(T) -> np.ndarray:
    t = np.asarray(T, dtype=np.float64)
    if t.shape != (4, 4):
        raise ValueError(f"transform must be 4x4, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("transform contains NaN or inf")
    return t


def transform_points(T, pts) -> np.ndarray:
    """Apply a 4x4 transform to (..., 3) points."""
    t = _check_T(T)
    p = np.asarray(pts, dtype=np.float64)
    if p.ndim == 0 or p.shape[-1] != 3:
        raise ValueError(f"points must have shape (..., 3), got {p.shape}")
    return p @ t[:3, :3].T + t[:3, 3]


def invert_transform(T) -> np.ndarray:
    """Inverse of a rigid 4x4 transform."""
    t = _check_T(T)
    out = np.eye(4)
    out[:3, :3] = t[:3, :3].T
    out[:3, 3] = -t[:3, :3].T @ t[:3, 3]
    return out


def look_at(eye, target, up) -> np.ndarray:
    """T_world_cam (4x4) of an optical-frame camera at ``eye`` looking at ``target``.

    z = unit(target - eye); image "up" (-y) is ``up`` projected orthogonal to z; x = y cross z.
    """
    e = np.asarray(eye, dtype=np.float64).reshape(-1)
    t = np.asarray(target, dtype=np.float64).reshape(-1)
    u = np.asarray(up, dtype=np.float64).reshape(-1)
    if e.shape != (3,) or t.shape != (3,) or u.shape != (3,):
        raise ValueError("eye, target and up must be 3-vectors")
    if not (np.all(np.isfinite(e)) and np.all(np.isfinite(t)) and np.all(np.isfinite(u))):
        raise ValueError("eye, target and up must be finite")
    z = t - e
    nz = np.linalg.norm(z)
    if nz < 1e-12:
        raise ValueError("look_at: eye and target coincide")
    z /= nz
    up_perp = u - np.dot(u, z) * z
    n_up = np.linalg.norm(up_perp)
    if n_up < 1e-9 * max(1.0, np.linalg.norm(u)):
        raise ValueError("look_at: up is zero or parallel to the viewing direction")
    y = -up_perp / n_up
    x = np.cross(y, z)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, e
    return T


# -------------------------------------------------------------------- pybullet / OpenGL
def pybullet_view_matrix(T_world_cam) -> list[float]:
    """PyBullet view matrix: inverse(T_world_cam . diag(1, -1, -1, 1)), column-major list."""
    t = _check_T(T_world_cam)
    view = invert_transform(t @ _OPTICAL_TO_GL)
    return [float(x) for x in view.reshape(-1, order="F")]


def pybullet_projection_matrix(
    cam: PinholeCamera,
    near: float,
    far: float,
    pixel_shift: tuple[float, float] = (0.0, 0.0),
) -> list[float]:
    """OpenGL projection matrix (column-major list of 16) reproducing the intrinsics of ``cam``.

    Pixel u covers NDC x in [2u/W - 1, 2(u+1)/W - 1] (pixel centres at integers), so a symmetric
    frustum has its principal point at ((W-1)/2, (H-1)/2) and equals
    ``computeProjectionMatrixFOV(cam.fovy_deg, W/H, near, far)`` when fx = fy.
    ``pixel_shift`` (du, dv) moves the principal point used in the matrix by (du, dv) px, e.g.
    :data:`TINY_RENDERER_SHIFT`.
    """
    near, far = float(near), float(far)
    if not (0.0 < near < far) or not math.isfinite(far):
        raise ValueError(f"need 0 < near < far, got near={near}, far={far}")
    W, H = float(cam.width), float(cam.height)
    cx = cam.cx + float(pixel_shift[0])
    cy = cam.cy + float(pixel_shift[1])
    P = np.zeros((4, 4))
    P[0, 0] = 2.0 * cam.fx / W
    P[0, 2] = 1.0 - 2.0 * (cx + 0.5) / W
    P[1, 1] = 2.0 * cam.fy / H
    P[1, 2] = 2.0 * (cy + 0.5) / H - 1.0
    P[2, 2] = -(far + near) / (far - near)
    P[2, 3] = -2.0 * far * near / (far - near)
    P[3, 2] = -1.0
    return [float(x) for x in P.reshape(-1, order="F")]


def opengl_depth_to_metres(d, near: float, far: float) -> np.ndarray:
    """OpenGL depth buffer in [0, 1] -> optical-axis z in metres: far*near/(far-(far-near)*d)."""
    d = np.asarray(d, dtype=np.float64)
    near, far = float(near), float(far)
    if not (0.0 < near < far):
        raise ValueError(f"need 0 < near < far, got near={near}, far={far}")
    return far * near / (far - (far - near) * d)


# -------------------------------------------------------------------- ROS depth encodings
def depth_to_metres(array, encoding: str) -> np.ndarray:
    """Depth image -> float32 metres with 0 = invalid.

    ``"32FC1"``: metres; NaN, inf and values <= 0 become 0. ``"16UC1"`` (or ``"mono16"``):
    millimetres as integers, 0 = invalid. Other encodings raise ValueError.
    """
    a = np.asarray(array)
    if encoding == "32FC1":
        if not np.issubdtype(a.dtype, np.floating):
            raise ValueError(f"32FC1 depth must be a float array, got dtype {a.dtype}")
        out = a.astype(np.float32, copy=True)
        out[~np.isfinite(out) | (out <= 0)] = 0.0
        return out
    if encoding in ("16UC1", "mono16"):
        if not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"{encoding} depth must be an integer (mm) array, got dtype {a.dtype}")
        out = a.astype(np.float32) * np.float32(0.001)
        out[a <= 0] = 0.0
        return out
    raise ValueError(f"unsupported depth encoding {encoding!r} (expected '32FC1' or '16UC1')")


def metres_to_depth(depth_m, encoding: str) -> np.ndarray:
    """float metres (0/NaN/inf = invalid) -> a "32FC1" float32 or "16UC1" uint16 (mm) image.

    Invalid pixels become 0 (32FC1 keeps the REP 118 option of NaN out of it: 0 = invalid).
    16UC1 rounds to the nearest millimetre and saturates at 65.535 m.
    """
    d = np.asarray(depth_m, dtype=np.float64)
    valid = np.isfinite(d) & (d > 0)
    if encoding == "32FC1":
        return np.where(valid, d, 0.0).astype(np.float32)
    if encoding in ("16UC1", "mono16"):
        mm = np.where(valid, np.rint(d * 1000.0), 0.0)
        return np.clip(mm, 0, 65535).astype(np.uint16)
    raise ValueError(f"unsupported depth encoding {encoding!r} (expected '32FC1' or '16UC1')")
