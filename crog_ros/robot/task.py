"""From a ranked list of image grasps to one executable pick-and-place plan (no rclpy).

`plan_task` checks every ranked grasp in 3D (grasp_check.py), tops the list up with geometric
grasps from the mask when too few pass (grasp_candidates.py), re-ranks, and plans the candidates
best first, per candidate on the arms allowed by the arm choice, so a good-but-unreachable
first grasp does not fail a task that a second grasp or the other arm could do.
`pick_with_retries` is the retry policy around planning and execution. Failures carry a
category prefix the demo can count.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from crog_ros.camera import PinholeCamera, touches_border
from crog_ros.grasp_candidates import geometric_grasps
from crog_ros.robot.errors import TaskError
from crog_ros.robot.grasp_check import GraspCheck, HeightMap, check_grasp
from crog_ros.robot.grasp_pose import GraspPose3D, GraspProjectionError, grasp_to_world
from crog_ros.robot.pick_place import (
    PickPlaceConfig,
    PickPlacePlan,
    PlanningError,
    arm_body_points,
    choose_arm,
)
from crog_ros.robot.target_mask import complete_mask

ARM_CHOICES = ("auto", "left", "right")
__all__ = ["ARM_CHOICES", "TaskError", "TaskPlan", "pick_with_retries", "plan_task",
           "untried_grasps"]


@dataclass
class TaskPlan:
    plan: PickPlacePlan
    grasp: GraspPose3D  # as planned: re-centred on its contacts, at its grasp depth
    rank: int  # place of the planned grasp in the checked, re-ranked candidates (0 = best)
    row: np.ndarray = field(default_factory=lambda: np.zeros(6))  # its image grasp
    source: str = "network"  # or "geometric" (generated from the mask and depth)
    rejected: list = field(default_factory=list)  # "source #i: reason" of each rejected one
    check_time: float = 0.0  # s spent on the height map and the 3D checks
    mask_added_px: int = 0  # the mask was completed from depth by this many pixels first

    def summary(self) -> str:
        """Which grasp, and how many candidates the checks turned down (status text)."""
        text = f"{self.source} grasp #{self.rank}"
        if self.mask_added_px:
            text += f" on the mask completed from depth (+{self.mask_added_px} px)"
        if self.rejected:
            text += f", {len(self.rejected)} candidate(s) rejected ({self.rejected[0]}"
            text += ", ...)" if len(self.rejected) > 1 else ")"
        return text


@dataclass
class _Candidate:
    row: np.ndarray
    source: str
    index: int
    pose: GraspPose3D
    check: GraspCheck | None

    @property
    def rank_score(self) -> float:
        return self.check.score if self.check else 0.0


def _check_mask(mask) -> np.ndarray | None:
    if mask is None:
        return None
    m = np.asarray(mask, bool)
    if not m.any():
        raise TaskError("mask", "the target mask is empty")
    if touches_border(m):
        raise TaskError("mask", "the target mask touches the image border: the object may "
                        "reach beyond the view, its size and grasp are unknown")
    return m


def _roi(depth, mask, grasps, camera: PinholeCamera, margin_m: float):
    """Pixel box (u0, v0, u1, v1) around the target (its mask, else the grasp centres) and
    ``margin_m`` beyond it at the target's depth: where the fingers can go."""
    if mask is not None:
        vs, us = np.nonzero(mask)
    elif len(grasps):
        us, vs = grasps[:, 0], grasps[:, 1]
    else:
        return None
    u0, u1, v0, v1 = us.min(), us.max() + 1, vs.min(), vs.max() + 1
    d = np.asarray(depth, float)[int(v0):int(v1) + 1, int(u0):int(u1) + 1]
    d = d[np.isfinite(d) & (d > 0)]
    if d.size == 0:
        return None
    m = margin_m * max(camera.fx, camera.fy) / float(np.median(d))
    return int(u0 - m), int(v0 - m), int(math.ceil(u1 + m)), int(math.ceil(v1 + m))


def plan_task(grasps: np.ndarray, depth: np.ndarray, mask: np.ndarray | None,
              camera: PinholeCamera, T_world_cam: np.ndarray, kins: dict, q_currents: dict,
              config: PickPlaceConfig, arm_choice: str = "auto",
              max_grasps: int = 5, tried=()) -> TaskPlan:
    """Check every ranked grasp in 3D (grasp_check.py), add geometric ones from the mask when
    fewer than ``config.check.min_candidates`` pass, re-rank, and plan the best that an allowed
    arm can execute. When no candidate passes the checks on the mask as given, the mask is
    completed from the depth image (robot/target_mask.py) and the candidates are checked again
    on it. ``tried``: image grasps that already failed (their neighbours are left out). Raises
    TaskError, whose category names the furthest stage any candidate reached."""
    if arm_choice not in ARM_CHOICES:
        raise TaskError("arm", f"unknown arm choice '{arm_choice}' (use {', '.join(ARM_CHOICES)})")
    arms = list(kins) if arm_choice == "auto" else [arm_choice]
    if any(a not in kins for a in arms):
        raise TaskError("arm", f"arm '{arm_choice}' is not configured")
    t0 = time.perf_counter()
    grasps = untried_grasps(np.asarray(grasps, float).reshape(-1, 6), list(tried))
    mask = _check_mask(mask)
    args = (grasps, depth, camera, T_world_cam, kins, q_currents, config, arms, max_grasps,
            tried, t0)
    try:
        return _plan_on_mask(mask, *args)
    except TaskError as err:
        if err.category != "grasp" or mask is None or not config.check.enabled:
            raise
        completed, added = complete_mask(mask, depth, camera, T_world_cam, config.table_z,
                                         config.mask_completion)
        if not added:
            raise
        try:
            task = _plan_on_mask(completed, *args)
        except TaskError as again:
            raise TaskError(again.category, f"{err.detail}; on the mask completed from depth "
                            f"(+{added} px): {again.detail}") from again
    task.mask_added_px = added
    return task


def _plan_on_mask(mask, grasps, depth, camera, T_world_cam, kins, q_currents, config, arms,
                  max_grasps, tried, t0) -> TaskPlan:
    """plan_task on one (checked) mask."""
    ccfg = config.check
    if len(grasps) == 0 and (mask is None or not ccfg.enabled):
        raise TaskError("grasp", "no grasp candidates in the request"
                        + (" (all were tried)" if len(tried) else ""))
    usable = ccfg.enabled and np.shape(depth) == (camera.height, camera.width)
    hmap = scene = None
    if usable:
        robot = np.vstack([arm_body_points(kins[a], q_currents[a], config.base_poses[a],
                                           config.gripper.tcp_offset)
                           for a in kins if a in q_currents and a in config.base_poses]
                          or [np.zeros((0, 3))])
        hmap = HeightMap(depth, mask, camera, T_world_cam, config.table_z, ccfg,
                         roi=_roi(depth, mask, grasps, camera, ccfg.roi_margin), robot=robot)
        # the whole view, coarse: what approach, lift and transport must clear
        scene = HeightMap(depth, mask, camera, T_world_cam, config.table_z, ccfg,
                          cell=ccfg.scene_cell, stride=ccfg.scene_stride, robot=robot)
    depth_errors, rejected = [], []

    def checked(rows, source) -> list[_Candidate]:
        out = []
        for i, g in enumerate(rows):
            try:
                pose = grasp_to_world(g, depth, mask, camera, T_world_cam, config.gripper,
                                      table_z=config.table_z)
            except GraspProjectionError as err:
                depth_errors.append(f"{source} #{i}: {err}")
                continue
            if hmap is None:
                out.append(_Candidate(g, source, i, pose, None))
                continue
            start = config.gripper.pregrasp_opening(pose.opening_m)
            chk = check_grasp(pose, hmap, config.gripper, ccfg, config.table_z, start)
            if chk.ok:
                out.append(_Candidate(g, source, i, chk.grasp, chk))
            else:
                rejected.append(f"{source} #{i}: {chk.reason}")
        return out

    feasible = checked(grasps[: ccfg.max_network_candidates], "network")
    if hmap is not None and mask is not None and len(feasible) < ccfg.min_candidates:
        extra = untried_grasps(geometric_grasps(mask, depth, camera.K,
                                                max_grasps=ccfg.max_geometric_candidates,
                                                stroke_m=None), list(tried) + list(grasps))
        feasible += checked(extra, "geometric")
    check_time = time.perf_counter() - t0
    if hmap is not None:
        w = ccfg.quality_weight
        feasible.sort(key=lambda c: -(w * float(c.row[5]) + (1 - w) * c.rank_score))
    width_errors, plan_errors = [], []
    for rank, cand in enumerate(feasible[:max_grasps]):
        pose = cand.pose
        if not config.gripper.fits(pose.opening_m):
            grip = config.gripper
            width_errors.append(f"#{rank}: grasp {pose.opening_m * 1e3:.0f} mm wider than the "
                                f"{grip.stroke * 1e3:.0f} mm stroke (+ "
                                f"{grip.width_tolerance * 1e3:.0f} mm tolerance)")
            continue
        try:
            plan = choose_arm(kins, q_currents, pose, config, arms, scene=scene)
        except PlanningError as err:
            plan_errors.append(f"#{rank}: {err}")
            continue
        return TaskPlan(plan, pose, rank, np.asarray(cand.row, float), cand.source, rejected,
                        check_time)
    # the category names the furthest stage any candidate reached
    if plan_errors:
        raise TaskError("ik", "; ".join(plan_errors + width_errors + rejected + depth_errors))
    if rejected and not width_errors and all("wider than the" in r for r in rejected):
        raise TaskError("grasp", "the target is wider than the stroke in every direction "
                        "tried: " + "; ".join(rejected[:3]))
    if width_errors or rejected:
        raise TaskError("grasp", "; ".join(width_errors + rejected + depth_errors))
    raise TaskError("depth", "; ".join(depth_errors))


def untried_grasps(grasps: np.ndarray, failed: list, min_distance_px: float = 10.0,
                   min_angle: float = np.radians(20.0)) -> np.ndarray:
    """The ranked grasps (rows ``[cx, cy, w, h, angle, quality]``) that differ from every failed
    one: centre at least ``min_distance_px`` away, or opening axis turned by ``min_angle``
    (mod pi). A neighbouring peak of a grasp whose descent was blocked would be blocked too."""
    grasps = np.asarray(grasps, float).reshape(-1, 6)
    keep = np.ones(len(grasps), bool)
    for f in failed:
        f = np.asarray(f, float)
        near = np.hypot(grasps[:, 0] - f[0], grasps[:, 1] - f[1]) < min_distance_px
        turn = np.abs((grasps[:, 4] - f[4] + np.pi / 2) % np.pi - np.pi / 2)
        keep &= ~(near & (turn < min_angle))
    return grasps[keep]



RETRY_CATEGORIES = ("grasp", "slip")  # a grasp that missed: the object is still where it was


def pick_with_retries(plan: Callable[[list, dict], TaskPlan],
                      execute: Callable[[TaskPlan, int], None],
                      joints_now: Callable[[], dict], attempts: int,
                      may_retry: Callable[[TaskPlan], bool] = lambda task: True,
                      on_retry: Callable[[int, TaskError], None] | None = None
                      ) -> tuple[TaskPlan, int]:
    """The retry policy: plan (``plan(tried, q_now)``, e.g. plan_task with ``tried``), execute
    (``execute(task, attempt)``, which raises TaskError after retreating), and after a grasp that
    missed (category grasp or slip) plan again from the arm's joints after the retreat, leaving
    out every grasp that already failed and its neighbours. Returns (the executed task, attempt);
    raises the last TaskError, its detail naming the attempt."""
    tried: list = []
    miss: TaskError | None = None
    q_now = joints_now()
    for attempt in range(1, max(1, int(attempts)) + 1):
        try:
            task = plan(list(tried), q_now)
        except TaskError as err:
            if miss is None:
                raise
            raise TaskError(miss.category, f"{miss.detail} (attempt {attempt - 1}; no other "
                            f"grasp to try: {err})") from err
        try:
            execute(task, attempt)
            return task, attempt
        except TaskError as err:
            retry = err.category in RETRY_CATEGORIES and attempt < attempts and may_retry(task)
            if not retry and attempt == 1:
                raise
            if not retry:
                raise TaskError(err.category, f"{err.detail} (attempt {attempt})") from err
            tried.append(task.row)
            miss = err
            if on_retry is not None:
                on_retry(attempt, err)
            q_now = joints_now()
    raise AssertionError("unreachable")  # the loop returns or raises
