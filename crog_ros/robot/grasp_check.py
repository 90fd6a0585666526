"""Every grasp candidate checked in 3D before it is planned (no rclpy).

A top-down `HeightMap` of the scene is built from the registered depth image (every object, the
target marked from its mask; target pixels without depth take the nearest measured one's).
`check_grasp` then asks, for one projected grasp:

* the grasp depth: fingertips below the target's top by a share of its height (never deeper than
  ``finger_depth``, never closer to the table than ``table_clearance``);
* both finger footprints are free from the pre-grasp down to that depth (neighbours and table as
  the depth image shows them, and not hidden from the camera by a neighbour), at the widest
  pre-grasp opening for which they are;
* the closing line crosses the target: moving inwards from each finger, the first material at
  the pads' height is the target; between the two contacts the profile is mostly solid, so a
  line across a mug's hollow or beside a box is rejected;
* the contact span fits the stroke, and the target's top between the contacts does not slope
  steeply along the line (a tilted box is squeezed on slanted faces);
* each pad holds the target over most of its width at its contact: a pad on a box's corner or
  past its end, or a closing line that leaves through an end face, wedges the object out.

Before the line is judged, the grasp slides along the pads' width onto the middle of the target's
stretch there (a can is held through its axis, not by a chord near its rim). An accepted grasp is
re-centred on the middle of its contacts (the fingers close symmetrically) and scored; a rejected
one carries its reason.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.ndimage import distance_transform_edt, maximum_filter
from scipy.spatial import cKDTree

from crog_ros.camera import PinholeCamera, invert_transform, transform_points
from crog_ros.grasp_candidates import lsq_slope
from crog_ros.robot.grasp_pose import GraspPose3D, GripperGeometry
from crog_ros.robot.urdf import DEFAULT_GRIPPER


@dataclass
class GraspCheckConfig:
    cell: float = 0.003  # height-map resolution [m]
    pixel_stride: int = 2  # depth pixels used per row/column (~2 mm apart at 0.6 m)
    # Unseen cells take the highest seen height this near [m] (0: none). Shadows behind tall
    # objects count as table: what hides there is mostly the object's own vertical side, which
    # the fingers pass beside.
    fill_radius: float = 0.0
    # Target pixels without depth (the stereo shadow of a taller neighbour, a dark print) take
    # the depth of the nearest target pixel with one: seen in colour, they are target material,
    # and taken as table a finger would be sent down onto them. (Not the top's height for all:
    # a side face's pixel put there would land in front of the object.)
    fill_target_gaps: bool = True
    # A finger footprint the camera could not see because a neighbour stands in front of it
    # (a nearer depth than this margin at the footprint's pixel, off the target's mask) may
    # hold anything, the hidden part of the target included: no finger goes down there.
    # Space hidden by the target itself (its far side) is not: there the fingers pass beside
    # its own wall. 0 turns the test off [m].
    occlusion_margin: float = 0.01
    min_material: float = 0.004  # above the fingertips: material the pads would touch [m]
    depth_share: float = 0.75  # fingertips this share of the target's height below its top
    footprint_margin: float = 0.003  # finger footprint grown by this on each side [m]
    solid_fraction: float = 0.6  # share of the line between the contacts that must be material
    # share of each pad's width with target under it just inside its contact (0: not checked)
    pad_coverage: float = 0.6
    # The measured span (one cell of quantisation less) + this per side must fit the stroke [m]
    contact_margin: float = 0.002
    # The target's top may rise or fall along the closing line by at most this angle between
    # the contacts (its middle part, fitted): a box tilted on a neighbour is squeezed on slanted
    # faces and pops out of the pads in the lift; closing along the tilt's hinge meets upright
    # faces instead [deg] (0: not checked)
    max_top_slope_deg: float = 20.0
    max_recentre: float = 0.012  # the grasp may move this far along its line onto the target [m]
    # ... and this far along the pads' width, onto the middle of the target's stretch there
    # (0: not at); within side_tolerance of the middle it stays; side_search: how far that
    # stretch is followed each way [m]
    max_side_recentre: float = 0.03
    side_tolerance: float = 0.004
    side_search: float = 0.08
    opening_step: float = 0.005  # narrower pre-grasp openings tried in these steps [m]
    min_opening: float = 0.02  # ... down to this [m]
    quality_weight: float = 0.5  # rank = w * network quality + (1 - w) * geometric score
    pad_thickness: float = DEFAULT_GRIPPER.pad_thickness
    pad_width: float = DEFAULT_GRIPPER.pad_width
    finger_length: float = DEFAULT_GRIPPER.finger_length
    # The gripper's body comes down with the fingers: its palm box (palm_span along the closing
    # axis, palm_depth across, palm_height tall) starts finger_length above the fingertips and
    # the coupling cylinder (mount_radius) above it. Everything under them, neighbours and
    # target, must stay this far below (a neighbour taller than a thin target's height plus
    # the fingers hit the palm and shoved the target away) [m] (< 0: not checked).
    palm_margin: float = 0.005
    # ... when it would, the fingertips stop higher, but at least this far (or half the
    # target's height) below the target's top [m]
    min_hold: float = 0.015
    palm_span: float = DEFAULT_GRIPPER.palm_span
    palm_depth: float = DEFAULT_GRIPPER.palm_depth
    palm_height: float = DEFAULT_GRIPPER.palm_length - DEFAULT_GRIPPER.mount_length
    mount_radius: float = DEFAULT_GRIPPER.mount_radius
    enabled: bool = True  # False: plan the projected grasp as it is (no 3D check)
    min_candidates: int = 3  # fewer feasible network grasps: add geometric ones from the mask
    max_network_candidates: int = 20  # network grasps checked per request
    max_geometric_candidates: int = 12
    roi_margin: float = 0.11  # the fine map covers the target and this much around it [m]
    scene_cell: float = 0.01  # the coarse map of the whole view, for the arm's motion [m]
    scene_stride: int = 4
    robot_radius: float = 0.1  # depth points this near an arm's link chain are the arm [m]


class HeightMap:
    """Highest surface per `cell` x `cell` column over the seen table region (world z)."""

    def __init__(self, depth, mask, camera: PinholeCamera, T_world_cam, table_z: float = 0.0,
                 config: GraspCheckConfig | None = None, roi=None, cell: float | None = None,
                 stride: int | None = None, robot=None, min_depth: float = 0.1,
                 max_depth: float = 3.0):
        """``roi``: (u0, v0, u1, v1) pixel box the map is built from (default: the image);
        ``cell`` and ``stride`` override the config's (a coarse map of the whole view);
        ``robot``: world points along the arms (pick_place.arm_body_points), whose
        surroundings are left out of the map."""
        cfg = self.cfg = config or GraspCheckConfig()
        self.cell = float(cell or cfg.cell)
        self.table_z = float(table_z)
        s = max(1, int(stride or cfg.pixel_stride))
        H, W = np.shape(depth)
        u0, v0, u1, v1 = roi if roi is not None else (0, 0, W, H)
        u0, v0, u1, v1 = max(0, int(u0)), max(0, int(v0)), min(W, int(u1)), min(H, int(v1))
        depth = np.asarray(depth)
        d = depth[v0:v1:s, u0:u1:s].astype(np.float64)
        v, u = np.mgrid[v0:v1:s, u0:u1:s]
        valid = np.isfinite(d) & (d >= min_depth) & (d <= max_depth)
        tgt = (np.asarray(mask, bool)[v0:v1:s, u0:u1:s] if mask is not None
               else np.zeros_like(valid))
        self.has_mask = mask is not None
        T = np.asarray(T_world_cam, float)
        # kept (not copied) for the occlusion test of unseen cells
        self._view = (depth, None if mask is None else np.asarray(mask, bool), camera,
                      invert_transform(T), min_depth, max_depth)
        pts = transform_points(T, camera.back_project(u[valid], v[valid], d[valid]))
        pts = pts.reshape(-1, 3)
        on = tgt[valid]
        if robot is not None and len(robot) and len(pts):
            # the arms are in view too: drop what lies on them (they are not obstacles here,
            # and the planner checks them from their joints)
            robot = np.asarray(robot, float)
            r = cfg.robot_radius
            high = np.flatnonzero((pts[:, 2] > self.table_z + cfg.min_material)
                                  & np.all((pts >= robot.min(axis=0) - r)
                                           & (pts <= robot.max(axis=0) + r), axis=1))
            dist, _ = cKDTree(robot).query(pts[high], distance_upper_bound=r)
            keep = np.ones(len(pts), bool)
            keep[high[np.isfinite(dist)]] = False
            pts, on = pts[keep], on[keep]
        gaps = tgt & ~valid  # target pixels: given the depth of the nearest measured one
        seen_target = tgt & valid
        if cfg.fill_target_gaps and gaps.any() and seen_target.any():
            _, (iv, iu) = distance_transform_edt(~seen_target, return_indices=True)
            extra = transform_points(T, camera.back_project(u[gaps], v[gaps],
                                                            d[iv[gaps], iu[gaps]]))
            pts = np.concatenate([pts, extra.reshape(-1, 3)])
            on = np.concatenate([on, np.ones(len(extra), bool)])
        # per column: a reduction over axis 0 of an (N, 2) view is several times slower
        self.origin = (np.array([pts[:, 0].min(), pts[:, 1].min()]) if len(pts)
                       else np.zeros(2))
        ij = np.floor((pts[:, :2] - self.origin) / self.cell).astype(int)
        self.shape = (int(ij[:, 0].max()) + 1, int(ij[:, 1].max()) + 1) if len(pts) else (1, 1)
        flat = ij[:, 0] * self.shape[1] + ij[:, 1]
        size = self.shape[0] * self.shape[1]
        seen = np.full(size, -np.inf)
        np.maximum.at(seen, flat, pts[:, 2])
        target = np.full(size, -np.inf)
        np.maximum.at(target, flat[on], pts[on, 2])
        seen, target = seen.reshape(self.shape), target.reshape(self.shape)
        k = max(1, 2 * int(math.ceil(cfg.fill_radius / self.cell - 1e-9)) + 1)
        filled = (maximum_filter(seen, size=k, mode="constant", cval=-np.inf) if k > 1
                  else seen)
        heights = np.where(np.isfinite(seen), seen, np.maximum(filled, self.table_z))
        heights[~np.isfinite(heights)] = self.table_z
        self.target_top = float(np.max(target)) if np.isfinite(target).any() else math.nan
        # The maps with a one-cell border that holds what lies outside them (table, nothing
        # seen, no target): a lookup clips its cell into the border instead of masking.
        self._heights = np.pad(heights, 1, constant_values=self.table_z).ravel()
        self._seen_heights = np.pad(seen, 1, constant_values=-np.inf).ravel()  # -inf: unseen
        self._target = np.pad(target, 1, constant_values=-np.inf).ravel()  # -inf: not target
        self._inside = np.pad(np.ones(self.shape, bool), 1, constant_values=False).ravel()
        self._last_cell = np.array(self.shape) + 1

    def cells(self, xy) -> np.ndarray:
        """Flat index of world xy (..., 2) into the bordered maps (one lookup for several)."""
        ij = np.floor((np.asarray(xy, float) - self.origin) / self.cell).astype(int) + 1
        np.minimum(np.maximum(ij, 0, out=ij), self._last_cell, out=ij)  # (np.clip's checks cost)
        return ij[..., 0] * (self.shape[1] + 2) + ij[..., 1]

    def height_at(self, xy, seen_only: bool = False, cells=None) -> np.ndarray:
        """Surface height at world xy (..., 2); the table outside the seen region. Unseen
        cells (shadows) near seen ones take their height, or -inf with ``seen_only``.
        ``cells``: the xy's `cells` when already looked up."""
        k = self.cells(xy) if cells is None else cells
        return (self._seen_heights if seen_only else self._heights)[k]

    def target_at(self, xy, cells=None) -> np.ndarray:
        """Target surface height at xy, -inf where the target was not seen."""
        return self._target[self.cells(xy) if cells is None else cells]

    def box_max(self, centre, axis, half_along: float, half_across: float,
                exclude_target: bool = False) -> float:
        """Highest surface in an oriented box (axis = unit xy of its long side)."""
        a = np.asarray(axis, float)
        n = np.array([-a[1], a[0]])
        step = self.cell / 2
        sa = np.arange(-half_along, half_along + 1e-9, step)
        sn = np.arange(-half_across, half_across + 1e-9, step)
        pts = (np.asarray(centre, float)[None, None] + sa[:, None, None] * a
               + sn[None, :, None] * n)
        h = self.height_at(pts)
        if exclude_target:
            h = np.where(np.isfinite(self.target_at(pts)), self.table_z, h)
        return float(h.max())

    def hidden_by_neighbour(self, xyz, margin: float) -> np.ndarray:
        """True where world points (..., 3) were hidden from the camera by something other
        than the target: their pixel shows a valid depth more than `margin` nearer, off the
        target's mask."""
        depth, mask, camera, T_cam_world, lo, hi = self._view
        pts = transform_points(T_cam_world, xyz)
        uv = np.nan_to_num(np.round(camera.project(pts)), nan=-1.0).astype(int)
        H, W = depth.shape
        inside = ((uv[..., 0] >= 0) & (uv[..., 0] < W) & (uv[..., 1] >= 0) & (uv[..., 1] < H))
        u, v = np.clip(uv[..., 0], 0, W - 1), np.clip(uv[..., 1], 0, H - 1)
        seen = depth[v, u].astype(np.float64)
        hidden = inside & np.isfinite(seen) & (seen >= lo) & (seen <= hi) & (
            seen < pts[..., 2] - margin)
        if mask is not None:
            hidden &= ~mask[v, u]
        return hidden

    def covers(self, xy) -> np.ndarray:
        """True where world xy (..., 2) lies inside the mapped region."""
        return self._inside[self.cells(xy)]

    def region_max(self, centre, radius: float, exclude_target: bool = False) -> float:
        """Highest surface within `radius` of world xy `centre` (the target left out: it is
        the object the gripper holds)."""
        c = np.asarray(centre, float)
        r = np.arange(-radius, radius + 1e-9, self.cell)
        pts = c + np.stack(np.meshgrid(r, r, indexing="ij"), -1).reshape(-1, 2)
        pts = pts[np.linalg.norm(pts - c, axis=1) <= radius]
        h = self.height_at(pts)
        if exclude_target:
            h = np.where(np.isfinite(self.target_at(pts)), self.table_z, h)
        return float(h.max()) if len(pts) else self.table_z

    def obstacle_top(self) -> float:
        """Highest surface anywhere in the map outside the target."""
        h = np.where(np.isfinite(self._target), self.table_z, self._heights)
        return float(h[self._inside].max())


@dataclass
class GraspCheck:
    grasp: GraspPose3D | None  # re-centred grasp with its grasp depth, None when rejected
    score: float  # geometric score in [0, 1] (0 when rejected)
    reason: str  # why it was rejected ("" when accepted)
    pregrasp_opening: float = math.nan  # the widest opening whose footprints are free [m]
    span: float = math.nan  # contact-to-contact width across the target [m]
    palm_short: float = 0.0  # rejected for the palm: how much higher the grasp must be [m]

    @property
    def ok(self) -> bool:
        return self.grasp is not None

    @property
    def too_wide(self) -> bool:
        return self.reason.startswith("target is")


def check_grasp(pose: GraspPose3D, hmap: HeightMap, gripper: GripperGeometry,
                config: GraspCheckConfig | None = None, table_z: float = 0.0,
                opening: float | None = None) -> GraspCheck:
    """The 3D check of one projected grasp; see the module docstring. ``opening``: the widest
    pre-grasp opening to try (default the stroke); narrower ones follow when a finger would
    land on something."""
    cfg = config or hmap.cfg
    axis = np.array([math.cos(pose.yaw), math.sin(pose.yaw)])
    n = np.array([-axis[1], axis[0]])
    c0 = np.asarray(pose.position[:2], float)
    step = hmap.cell / 2
    # out to beyond the open fingers, so a target wider than the stroke is seen whole
    half = gripper.stroke / 2 + cfg.pad_thickness + cfg.footprint_margin + 0.04
    s = np.arange(-half, half + 1e-9, step)
    across = np.arange(-cfg.pad_width / 2, cfg.pad_width / 2 + 1e-9, step)

    def closing_line(c, tip=None):
        """Heights under the jaws along the closing line through c: where fingers land, where
        they touch (seen only), and the target's; with the fingertip height ``tip``, also
        where a neighbour hid the space above it from the camera."""
        pts = c + s[:, None, None] * axis + across[None, :, None] * n  # (S, A, 2)
        cells = hmap.cells(pts)
        seen = hmap.height_at(pts, seen_only=True, cells=cells)
        h_seen = seen.max(axis=1)
        h_tgt = hmap.target_at(pts, cells).max(axis=1)
        if not hmap.has_mask:  # without a mask, whatever stands on the table under the jaws
            h_tgt = np.where(h_seen > table_z + cfg.min_material, h_seen, -np.inf)
        hidden = np.zeros(len(s), bool)
        unseen = ~np.isfinite(seen)
        if tip is not None and cfg.occlusion_margin > 0 and unseen.any():
            at = np.zeros(seen.shape, bool)
            z = np.full(int(unseen.sum()), tip + cfg.min_material)
            at[unseen] = hmap.hidden_by_neighbour(np.column_stack([pts[unseen], z]),
                                                  cfg.occlusion_margin)
            hidden = at.any(axis=1)
        return hmap.height_at(pts, cells=cells).max(axis=1), h_seen, h_tgt, hidden

    h_tgt = closing_line(c0)[2]
    between = np.abs(s) <= gripper.stroke / 2
    tops = h_tgt[between & np.isfinite(h_tgt)]
    if tops.size == 0:
        return GraspCheck(None, 0.0, "closing line misses the target (no target surface "
                          "between the fingers)")
    top = float(np.percentile(tops, 90))
    height = top - table_z
    if height < cfg.min_material:
        return GraspCheck(None, 0.0, f"target only {height * 1e3:.0f} mm above the table")
    tip = max(top - min(gripper.finger_depth, cfg.depth_share * height),
              table_z + gripper.table_clearance)
    shift = _side_offset(hmap, c0, n, tip, cfg)
    # the pads off the target's middle along their width: slide them onto it first, and keep
    # the line as given when the slid one is blocked
    lines = [c0 + shift * n, c0] if shift else [c0]
    # the palm may hit a neighbour at that depth: the fingers then stop higher, if they still
    # reach half-way down the target (a lying cylinder's equator) or min_hold
    highest_tip = top - min(cfg.min_hold, 0.5 * height)
    result = None
    for c in lines:
        r = _check_line(pose, c, axis, s, *closing_line(c, tip), top, tip, hmap, gripper, cfg,
                        opening)
        if r.palm_short > 0 and tip + r.palm_short <= highest_tip:
            raised = tip + r.palm_short
            r = _check_line(pose, c, axis, s, *closing_line(c, raised), top, raised, hmap,
                            gripper, cfg, opening)
        if r.ok:
            return r
        result = result or r
    return result


def _check_line(pose, c0, axis, s, h_all, h_seen, h_tgt, hidden, top, tip, hmap, gripper,
                cfg, opening) -> GraspCheck:
    """check_grasp's verdict on the closing line through ``c0`` (samples ``s`` along
    ``axis``) at fingertip height ``tip``."""
    solid = h_seen > tip + cfg.min_material
    on_target = np.isfinite(h_tgt) & (h_tgt > tip + cfg.min_material)
    run = _central_run(on_target, s, hmap.cell * 3)
    if run is None:
        return GraspCheck(None, 0.0, "closing line misses the target at the grasp depth")
    off = max(float(s[run[0]]), -float(s[run[1]]), 0.0)  # centre to the nearest target stretch
    if off > cfg.max_recentre:
        left, right = on_target & (s < 0), on_target & (s > 0)
        if left.any() and right.any():
            return GraspCheck(None, 0.0, "closing line spans a hollow (no target at the grasp "
                              "centre, target on both sides)")
        return GraspCheck(None, 0.0, f"grasp centre {off * 1e3:.0f} mm off the target")
    width = float(s[run[1]] - s[run[0]])
    if width - hmap.cell + 2 * cfg.contact_margin > gripper.stroke:
        return GraspCheck(None, 0.0, f"target is {width * 1e3:.0f} mm across the jaws, wider "
                          f"than the {gripper.stroke * 1e3:.0f} mm stroke")
    # the fingers close symmetrically: centre them on the target's stretch of the line
    mid = 0.5 * float(s[run[0]] + s[run[1]])
    s = s - mid
    c0 = c0 + mid * axis
    reasons = []
    opening = gripper.stroke if opening is None else min(float(opening), gripper.stroke)
    while True:
        r = _try_opening(s, solid, on_target, h_all, hidden, opening, tip, gripper, cfg,
                         hmap.cell)
        if isinstance(r, tuple):
            break
        if r.startswith("target is"):  # narrower openings cannot help
            return GraspCheck(None, 0.0, r)
        reasons.append(f"at {opening * 1e3:.0f} mm: {r}")
        opening -= cfg.opening_step
        if opening < cfg.min_opening:
            return GraspCheck(None, 0.0, f"{reasons[0]} (no narrower opening down to "
                              f"{cfg.min_opening * 1e3:.0f} mm is free either)")
    c_left, c_right, clearance = r
    for side, contact, inward in (("left", c_left, 1.0), ("right", c_right, -1.0)):
        cover = _pad_coverage(hmap, c0 + (contact + inward * 2 * hmap.cell) * axis, axis, tip,
                              cfg)
        if cover < cfg.pad_coverage:
            return GraspCheck(None, 0.0, f"the {side} pad would hold the target over only "
                              f"{cover * 100:.0f} % of its width (a corner or an end)")
    span = c_right - c_left
    mid = (c_left + c_right) / 2
    if cfg.palm_margin >= 0:
        above = _palm_clearance(hmap, c0 + mid * axis, axis, tip, cfg)
        if above < cfg.palm_margin:
            return GraspCheck(None, 0.0, f"the gripper's palm would hit something "
                              f"{(cfg.palm_margin - above) * 1e3:.0f} mm too high under it",
                              palm_short=cfg.palm_margin - above)
    slope = _top_slope(s, h_tgt, c_left, c_right)
    if cfg.max_top_slope_deg > 0 and slope > cfg.max_top_slope_deg:
        return GraspCheck(None, 0.0, f"the target's top slopes {slope:.0f} deg along the closing "
                          "line (tilted: the pads would meet slanted faces)")
    inner = (s >= c_left) & (s <= c_right)
    solidity = float(solid[inner].mean()) if inner.any() else 0.0
    score = float(np.mean([
        solidity,
        np.clip(clearance / 0.02, 0.0, 1.0),
        np.clip((gripper.stroke - span) / gripper.stroke, 0.0, 1.0),
        1.0 - min(abs(mid) / (opening / 2), 1.0),
    ]))
    position = np.array([*(c0 + mid * axis), tip])
    checked = replace(pose, position=position, opening_m=float(span), top_z=top,
                      pregrasp_opening=float(opening))
    return GraspCheck(checked, score, "", opening, float(span))


def _palm_clearance(hmap: HeightMap, centre, axis, tip: float, cfg: GraspCheckConfig) -> float:
    """How far the gripper body at the grasp (fingertips at ``tip``) stays above everything
    under it [m]: the palm box, then the coupling cylinder above it."""
    palm_bottom = tip + cfg.finger_length
    grow = cfg.footprint_margin
    under_palm = hmap.box_max(centre, axis, cfg.palm_span / 2 + grow, cfg.palm_depth / 2 + grow)
    under_mount = hmap.region_max(centre, cfg.mount_radius + grow)
    return min(palm_bottom - under_palm, palm_bottom + cfg.palm_height - under_mount)


def _top_slope(s, h_tgt, c_left: float, c_right: float) -> float:
    """Angle [deg] of the line fitted to the target's surface over the middle 60 % between the
    contacts (a flat or a round top gives ~0: a round one is symmetric about its middle)."""
    mid, half = 0.5 * (c_left + c_right), 0.3 * (c_right - c_left)
    sel = (np.abs(s - mid) <= half) & np.isfinite(h_tgt)
    if sel.sum() < 4:
        return 0.0
    return math.degrees(math.atan(abs(lsq_slope(s[sel], h_tgt[sel]))))


def _pad_coverage(hmap: HeightMap, point, axis, tip: float, cfg: GraspCheckConfig) -> float:
    """Share of the pad's width, centred on ``point`` (just inside a contact) across the
    closing ``axis``, with target above the fingertips under it, among the cells the camera saw
    (a round object's far side is hidden from it; what is unseen is not counted against it)."""
    n = np.array([-axis[1], axis[0]])
    t = np.arange(-cfg.pad_width / 2, cfg.pad_width / 2 + 1e-9, hmap.cell / 2)
    pts = np.asarray(point) + t[:, None] * n
    seen = np.isfinite(hmap.height_at(pts, seen_only=True))
    if seen.sum() < len(t) / 3:
        return 1.0  # too little seen to judge
    # without a mask, whatever stands there is the target (as on the closing line)
    surface = hmap.target_at(pts) if hmap.has_mask else hmap.height_at(pts, seen_only=True)
    on = surface > tip + cfg.min_material
    return float(on[seen].mean())


def _side_offset(hmap: HeightMap, c0, n, tip: float, cfg: GraspCheckConfig) -> float:
    """How far along the pads' width (``n``) the middle of the target's stretch through ``c0``
    lies at the grasp depth, bounded by ``max_side_recentre``; 0 within ``side_tolerance`` and
    where ``c0`` is not on the target. A can held by a chord near its rim (pads off its axis)
    turns in the pads and slides out while it is carried; through its axis it is held by its
    widest span."""
    if cfg.max_side_recentre <= 0:
        return 0.0
    t = np.arange(-cfg.side_search, cfg.side_search + 1e-9, hmap.cell / 2)
    on = hmap.target_at(c0 + t[:, None] * n) > tip + cfg.min_material
    run = _central_run(on, t, hmap.cell * 3)
    if run is None or not t[run[0]] <= 0 <= t[run[1]]:  # only along the part the pads are on
        return 0.0
    mid = 0.5 * float(t[run[0]] + t[run[1]])
    if abs(mid) <= cfg.side_tolerance:
        return 0.0
    return float(np.clip(mid, -cfg.max_side_recentre, cfg.max_side_recentre))


def _central_run(on: np.ndarray, s: np.ndarray, max_gap: float):
    """(first, last) sample of the stretch of target nearest the grasp centre, short gaps
    (noise) bridged; None when no sample is on the target."""
    idx = np.flatnonzero(on)
    if idx.size == 0:
        return None
    breaks = np.flatnonzero(np.diff(s[idx]) > max_gap)
    starts, ends = np.r_[0, breaks + 1], np.r_[breaks, idx.size - 1]
    dist = [0.0 if s[idx[a]] <= 0 <= s[idx[b]] else min(abs(s[idx[a]]), abs(s[idx[b]]))
            for a, b in zip(starts, ends, strict=True)]
    k = int(np.argmin(dist))
    return idx[starts[k]], idx[ends[k]]


def _try_opening(s, solid, on_target, h_all, hidden, opening, tip, gripper, cfg, cell):
    """(left contact, right contact, footprint clearance) for one pre-grasp opening, or why not."""
    fingers = []
    for sign in (-1.0, 1.0):
        lo, hi = opening / 2, opening / 2 + cfg.pad_thickness + cfg.footprint_margin
        foot = (sign * s >= lo) & (sign * s <= hi)
        top = float(h_all[foot].max()) if foot.any() else -np.inf
        side = "left" if sign < 0 else "right"
        if top > tip:
            return (f"{side} finger lands on something {(top - tip) * 1e3:.0f} mm above the "
                    f"grasp depth")
        if hidden[foot].any():
            return f"{side} finger would go down where a neighbour hides the view"
        fingers.append(tip - top)
    inside = np.abs(s) < opening / 2
    idx = np.flatnonzero(inside & solid)
    if idx.size == 0:
        return "nothing between the fingers at the grasp depth"
    first, last = idx[0], idx[-1]
    if not (on_target[first] and on_target[last]):
        return "the fingers would close on a neighbour before the target"
    c_left, c_right = float(s[first]), float(s[last])
    span = c_right - c_left
    if span - cell + 2 * cfg.contact_margin > gripper.stroke:
        return (f"target is {span * 1e3:.0f} mm across the jaws, wider than the "
                f"{gripper.stroke * 1e3:.0f} mm stroke")
    inner = (s >= c_left) & (s <= c_right)
    frac = float(solid[inner].mean())
    if frac < cfg.solid_fraction:
        return (f"closing line spans a hollow ({frac * 100:.0f} % material between the "
                "contacts)")
    return c_left, c_right, min(fingers)
