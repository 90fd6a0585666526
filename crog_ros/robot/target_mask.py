"""Completing a target mask that covers only part of its object, from the depth image (no rclpy).

A referring mask is often right but short: it covers two thirds of a lemon and stops, so the
3D check sees the lemon's uncovered side as a neighbour and turns every grasp down ("the
fingers would close on a neighbour before the target"). The depth image knows where the lemon
ends. It is cut into surfaces: pixels above the table, split wherever neighbouring depths jump
(an object's silhouette against what lies behind it). Every surface the mask already covers
for the most part is taken into the mask, within ``reach`` of it; surfaces the mask only grazes
(a neighbour) stay out.

Objects of one height that touch have no depth jump between them and form one surface, so a
whole mask can grow into its neighbour: the planner uses the completed mask only when the mask
as given yields no feasible grasp (robot/task.py).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from crog_ros.camera import PinholeCamera, transform_points


@dataclass
class MaskCompletionConfig:
    enabled: bool = True
    min_height: float = 0.006  # a surface pixel stands this far above the table [m]
    depth_jump: float = 0.008  # between neighbouring pixels: an object's edge [m]
    min_coverage: float = 0.6  # share of a surface the mask must cover to take all of it
    reach: float = 0.03  # the mask grows at most this far [m, at the target's depth]
    margin: float = 0.05  # the surfaces are cut in the mask's box grown by reach + this [m]


def surfaces(depth, camera: PinholeCamera, T_world_cam, table_z: float,
             cfg: MaskCompletionConfig, origin=(0, 0)) -> np.ndarray:
    """Labels (int, 0 = table, edge or invalid) of the connected surfaces of ``depth``, a cut-out
    of the camera's image whose top-left pixel is ``origin`` (u, v)."""
    d = np.asarray(depth, np.float64)
    valid = np.isfinite(d) & (d > 0.1) & (d < 3.0)
    z = np.where(valid, d, 0.0)
    v, u = np.mgrid[0:d.shape[0], 0:d.shape[1]]
    height = transform_points(T_world_cam,
                              camera.back_project(u + origin[0], v + origin[1], z))[..., 2]
    above = valid & (height > table_z + cfg.min_height)
    # a 3x3 median first: sensor noise must not cut a surface into crumbs
    smooth = ndimage.median_filter(z, size=3)
    jump = np.zeros_like(above)
    jump[:, 1:] |= np.abs(np.diff(smooth, axis=1)) > cfg.depth_jump
    jump[1:, :] |= np.abs(np.diff(smooth, axis=0)) > cfg.depth_jump
    labels, _ = ndimage.label(above & ~jump)
    return labels


def complete_mask(mask, depth, camera: PinholeCamera, T_world_cam, table_z: float = 0.0,
                  config: MaskCompletionConfig | None = None) -> tuple[np.ndarray, int]:
    """(the mask with the rest of the surfaces it mostly covers, pixels added); the mask
    itself and 0 when nothing is added (see the module docstring)."""
    cfg = config or MaskCompletionConfig()
    mask = np.asarray(mask, bool)
    if not cfg.enabled or not mask.any():
        return mask, 0
    d = np.asarray(depth, float)[mask]
    d = d[np.isfinite(d) & (d > 0.1)]
    if d.size == 0:
        return mask, 0
    px_per_m = max(camera.fx, camera.fy) / float(np.median(d))
    reach = max(1, int(round(cfg.reach * px_per_m)))
    grow = reach + int(round(cfg.margin * px_per_m))
    vs, us = np.nonzero(mask)
    H, W = mask.shape
    v0, v1 = max(0, vs.min() - grow), min(H, vs.max() + grow + 1)
    u0, u1 = max(0, us.min() - grow), min(W, us.max() + grow + 1)
    box = (slice(v0, v1), slice(u0, u1))
    labels = surfaces(np.asarray(depth)[box], camera, T_world_cam, table_z, cfg, (u0, v0))
    m = mask[box]
    size = np.bincount(labels.ravel())
    covered = np.bincount(labels[m].ravel(), minlength=len(size))
    size[0] = covered[0] = 0
    taken = np.flatnonzero((covered > 0) & (covered >= cfg.min_coverage * size))
    if taken.size == 0:
        return mask, 0
    near = ndimage.binary_dilation(m, structure=np.ones((3, 3), bool), iterations=reach)
    added = np.isin(labels, taken) & near & ~m
    if not added.any():
        return mask, 0
    out = mask.copy()
    out[box] |= added
    return out, int(added.sum())
