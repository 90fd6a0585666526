"""Pixel grasp + registered depth + target mask + camera -> top-down 4-DoF grasp in the world."""
import math
from dataclasses import dataclass

import numpy as np

from crog_ros.camera import PinholeCamera, transform_points
from crog_ros.grasp import Grasp2D, fold_angle, rasterise_rect
from crog_ros.robot.urdf import DEFAULT_GRIPPER


class GraspProjectionError(ValueError):
    """The grasp cannot be placed in 3D; the message is the reason."""


@dataclass
class GripperGeometry:
    """What the executor assumes about the gripper (ROS parameters on a real cell)."""

    stroke: float = DEFAULT_GRIPPER.stroke  # max opening [m]
    finger_depth: float = 0.03  # how far the fingertips go below the object's top [m]
    tcp_offset: float = DEFAULT_GRIPPER.tcp_offset  # tool0 -> fingertip centre along tool0 z [m]
    # Fingertips never lower than table + this [m]. Below the equator of the thinnest object
    # (markers, 18-22 mm): at 12 mm the pads squeezed 3 of 8 ground-truth marker grasps out.
    table_clearance: float = 0.004
    opening_margin: float = 0.02  # pre-grasp opening = object width + this (<= stroke) [m]
    # Never open less than this before descending [m]. Default: the whole stroke, because the
    # shipped model under-predicts grasp widths (median 29 vs 63 px on val) and fingers opened
    # to a too-small width land on the object's top. Lower it for a model whose widths you
    # trust, in clutter where a fully open gripper would touch the neighbours.
    min_pregrasp_opening: float = DEFAULT_GRIPPER.stroke
    min_holding_opening: float = 0.004  # fingers closed closer than this = nothing held [m]
    # A rectangle's width is a gripper opening (annotated: object + 5 mm per side), and a
    # model's widths scatter around it: one up to this much wider than the stroke still fits
    # its object (the gripper opens fully); 0 = reject anything wider than the stroke [m].
    width_tolerance: float = 0.015

    def fits(self, opening_m: float) -> bool:
        return opening_m <= self.stroke + self.width_tolerance

    def pregrasp_opening(self, width_m: float) -> float:
        wanted = max(width_m + self.opening_margin, self.min_pregrasp_opening)
        return float(np.clip(wanted, 0.0, self.stroke))


@dataclass
class GraspPose3D:
    position: np.ndarray  # (3,) world position of the fingertip centre (tcp) at the grasp
    yaw: float  # world yaw of the finger-opening axis, folded to (-pi/2, pi/2]
    opening_m: float  # object width across the fingers, from the rectangle width [m]
    depth_m: float  # robust camera depth at the grasp [m]
    top_z: float  # object's top surface under the grasp centre (world z) [m]
    pixel: tuple = (math.nan, math.nan)  # (u, v) of the image grasp
    pregrasp_opening: float = math.nan  # opening to descend with [m]; NaN: the gripper's rule

    def matrix(self, yaw: float | None = None) -> np.ndarray:
        """World pose of the tcp: z straight down, x along the opening axis."""
        return top_down_pose(self.position, self.yaw if yaw is None else yaw)


def top_down_pose(position, yaw: float) -> np.ndarray:
    """Tool z = world -z, tool x = (cos yaw, sin yaw, 0): fingers close along x."""
    c, s = math.cos(yaw), math.sin(yaw)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = (c, s, 0.0), (s, -c, 0.0), (0.0, 0.0, -1.0)
    T[:3, 3] = position
    return T


def fold_yaw(yaw: float, reference: float = 0.0) -> float:
    """The equivalent yaw (mod pi, the gripper is symmetric) within pi/2 of `reference`."""
    return float(reference + fold_angle(yaw - reference))


def _as_grasp(grasp) -> Grasp2D:
    return grasp if isinstance(grasp, Grasp2D) else Grasp2D.from_row(np.asarray(grasp, float)[:6])


def robust_grasp_depth(depth, mask, grasp_rect, min_depth: float = 0.1, max_depth: float = 3.0
                       ) -> float:
    """Median valid depth over the grasp rectangle inside the target mask.

    Falls back to the whole rectangle when the mask has no valid depth there; 0, NaN and values
    outside [min_depth, max_depth] are invalid.
    """
    depth = np.asarray(depth)
    g = _as_grasp(grasp_rect)
    rows, cols = rasterise_rect(g.as_rect(), depth.shape)
    if rows.size == 0:
        raise GraspProjectionError("grasp rectangle covers no pixel of the image")
    d = depth[rows, cols].astype(np.float64)  # the rectangle's pixels, not the whole image
    valid = np.isfinite(d) & (d >= min_depth) & (d <= max_depth)
    if mask is not None:
        in_mask = np.asarray(mask, bool)[rows, cols] & valid
        if in_mask.any():
            return float(np.median(d[in_mask]))
    if not valid.any():
        raise GraspProjectionError(
            f"no valid depth in the grasp rectangle ({rows.size} px, all 0/NaN or outside "
            f"[{min_depth}, {max_depth}] m)")
    return float(np.median(d[valid]))


def _ray_to_height(camera: PinholeCamera, T_world_cam, u, v, z_world: float, fallback_depth):
    """World point where the pixel ray meets the horizontal plane z = z_world."""
    d_cam = camera.back_project(u, v, 1.0)
    origin = T_world_cam[:3, 3]
    d_world = T_world_cam[:3, :3] @ d_cam
    if abs(d_world[2]) < 1e-6:  # ray parallel to the table: keep the equal-depth point
        return transform_points(T_world_cam, camera.back_project(u, v, fallback_depth))
    return origin + d_world * (z_world - origin[2]) / d_world[2]


def grasp_to_world(grasp, depth, mask, camera: PinholeCamera, T_world_cam,
                   gripper: GripperGeometry | None = None, table_z: float = 0.0,
                   min_depth: float = 0.1, max_depth: float = 3.0) -> GraspPose3D:
    """Top-down grasp in the world for an image grasp (Grasp2D or [cx, cy, w, h, angle, ...]).

    The centre is back-projected at the robust depth; the finger points (centre +- width/2 along
    the image opening axis) are intersected with the horizontal plane through it, because a
    top-down gripper closes horizontally: that gives the world yaw and the opening in metres.
    """
    gripper = gripper or GripperGeometry()
    g = _as_grasp(grasp)
    depth = np.asarray(depth)
    T = np.asarray(T_world_cam, float)
    if depth.shape != (camera.height, camera.width):
        raise GraspProjectionError(f"depth image is {depth.shape}, camera is "
                                   f"{(camera.height, camera.width)}")
    if mask is not None and np.shape(mask) != depth.shape:
        raise GraspProjectionError(f"mask {np.shape(mask)} does not match depth {depth.shape}")
    if not (0 <= g.cx <= camera.width - 1 and 0 <= g.cy <= camera.height - 1):
        raise GraspProjectionError(f"grasp centre ({g.cx:.1f}, {g.cy:.1f}) is outside the "
                                   f"{camera.width}x{camera.height} image")
    if g.width <= 0:
        raise GraspProjectionError(f"grasp width must be > 0 px, got {g.width}")
    z = robust_grasp_depth(depth, mask, g, min_depth, max_depth)
    centre = transform_points(T, camera.back_project(g.cx, g.cy, z))
    axis = np.array([math.cos(g.angle), -math.sin(g.angle)]) * g.width / 2
    p1, p2 = (_ray_to_height(camera, T, g.cx + s * axis[0], g.cy + s * axis[1], centre[2], z)
              for s in (-1.0, 1.0))
    d = p2 - p1
    top_z = float(centre[2])
    position = centre.copy()
    position[2] = max(top_z - gripper.finger_depth, table_z + gripper.table_clearance)
    return GraspPose3D(position, fold_yaw(math.atan2(d[1], d[0])), float(np.hypot(d[0], d[1])),
                       z, top_z, (g.cx, g.cy))
