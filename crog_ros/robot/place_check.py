"""Was the object put in the container? Judged from a depth view into it after the release.

SUCCEEDED means the object is seen in the container, not only that the fingers held it until
they opened. The executor asks its arm interface for a depth frame of the container taken after
the arm has retreated (`ArmIO.container_view`): in this cell a fixed depth camera looks down into
both containers (sim/world.yaml `place_camera`, the scene camera does not see them), as a
bin-picking cell mounts one over its place area. The container's inner footprint, a wall margin
left out, is cut into `cell` x `cell` columns, each the median world height of the pixels in it;
an object is seen where enough of the floor has risen: above the container floor, or above the
same column of a reference view taken before the pick (objects already in the container then do
not count).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crog_ros.camera import PinholeCamera


@dataclass
class PlaceCheckConfig:
    enabled: bool = True
    cell: float = 0.01  # m, columns of the container footprint
    # A column counts as material this far above the floor (or the reference) [m]: well above
    # the sensor's noise on the median of a column (~3 mm std at 1.2 m).
    min_rise: float = 0.01
    min_area: float = 0.0004  # m^2 of risen columns: an object seen (2 x 2 cm)
    wall_margin: float = 0.01  # m inside the inner walls left out (wall tops, mixed pixels)
    min_seen: float = 0.5  # share of the columns with valid depth; less: the view cannot tell
    settle_time: float = 0.3  # s (interface clock) after the retreat before the view is taken
    timeout: float = 2.0  # s (interface clock) to wait for that view


@dataclass
class ContainerView:
    """One depth frame of the container camera and where it was."""

    depth: np.ndarray  # (H, W) metres, 0 / NaN invalid
    camera: PinholeCamera
    T_world_cam: np.ndarray
    stamp: float = 0.0


@dataclass
class PlaceResult:
    seen: bool
    reason: str  # what was seen, or why not
    area: float = 0.0  # m^2 of risen columns
    top: float = float("nan")  # m above the floor, highest risen column
    seen_share: float = 0.0


def _columns(view: ContainerView, lo: np.ndarray, hi: np.ndarray, cell: float) -> np.ndarray:
    """Median world z per column of the box [lo, hi] (x, y); NaN where no pixel fell."""
    d = np.asarray(view.depth, np.float64)
    H, W = d.shape
    if (H, W) != (view.camera.height, view.camera.width):
        raise ValueError(f"container depth is {W}x{H}, its camera_info {view.camera.width}x"
                         f"{view.camera.height}")
    v, u = np.mgrid[0:H, 0:W]
    ok = np.isfinite(d) & (d > 0)
    z, c = d[ok], view.camera
    cam = np.stack([(u[ok] - c.cx) / c.fx * z, (v[ok] - c.cy) / c.fy * z, z], axis=1)
    T = np.asarray(view.T_world_cam, float)
    pts = cam @ T[:3, :3].T + T[:3, 3]
    n = np.maximum(np.ceil((hi - lo) / cell - 1e-9).astype(int), 1)
    ij = np.floor((pts[:, :2] - lo) / cell).astype(int)
    inside = np.all((ij >= 0) & (ij < n), axis=1)
    flat = ij[inside, 0] * n[1] + ij[inside, 1]
    zs = pts[inside, 2]
    out = np.full(n[0] * n[1], np.nan)
    if flat.size:
        order = np.lexsort((zs, flat))
        flat, zs = flat[order], zs[order]
        keys, start, count = np.unique(flat, return_index=True, return_counts=True)
        out[keys] = zs[start + (count - 1) // 2]  # the (lower) median of each column
    return out.reshape(n)


def seen_in_container(view: ContainerView, container_xyz, inner_size, floor_z: float,
                      reference: ContainerView | None = None,
                      config: PlaceCheckConfig | None = None) -> PlaceResult:
    """Is something (more) in the container than before? ``container_xyz``: bottom centre,
    ``inner_size``: (x, y) inner footprint [m], ``floor_z``: world height of its inner floor;
    ``reference``: the same camera's view before the pick."""
    cfg = config or PlaceCheckConfig()
    centre = np.asarray(container_xyz, float)[:2]
    half = np.asarray(inner_size, float)[:2] / 2 - cfg.wall_margin
    lo, hi = centre - half, centre + half
    after = _columns(view, lo, hi, cfg.cell)
    share = float(np.isfinite(after).mean())
    if share < cfg.min_seen:
        return PlaceResult(False, f"the view shows only {share:.0%} of the container floor",
                           seen_share=share)
    base = np.full_like(after, float(floor_z))
    if reference is not None:
        before = _columns(reference, lo, hi, cfg.cell)
        base = np.where(np.isfinite(before), np.maximum(before, floor_z), floor_z)
    rise = np.where(np.isfinite(after), after - base, -np.inf)
    risen = rise > cfg.min_rise
    area = float(risen.sum()) * cfg.cell ** 2
    top = float(np.max(after[risen]) - floor_z) if risen.any() else float("nan")
    if area < cfg.min_area:
        return PlaceResult(False, f"{area * 1e4:.0f} cm^2 of the floor raised by "
                           f"{cfg.min_rise * 1e3:.0f} mm or more (an object: "
                           f"{cfg.min_area * 1e4:.0f})", area, top, share)
    return PlaceResult(True, f"{area * 1e4:.0f} cm^2 up to {top * 1e3:.0f} mm high", area, top,
                       share)
