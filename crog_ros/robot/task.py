"""From a ranked list of image grasps to one executable pick-and-place plan (no rclpy).

The executor node calls `plan_task`; it tries the ranked grasps best first and, per grasp, the
arms allowed by the arm choice, so a good-but-unreachable first grasp does not fail a task that a
second grasp or the other arm could do. Failures carry a category prefix the demo can count.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crog_ros.camera import PinholeCamera
from crog_ros.robot.grasp_pose import GraspPose3D, GraspProjectionError, grasp_to_world
from crog_ros.robot.pick_place import (
    PickPlaceConfig,
    PickPlacePlan,
    PlanningError,
    choose_arm,
)

ARM_CHOICES = ("auto", "left", "right")


class TaskError(RuntimeError):
    """A task that must not move the robot. `reason` starts with a category word."""

    def __init__(self, category: str, detail: str):
        super().__init__(f"{category}: {detail}")
        self.category = category
        self.detail = detail


@dataclass
class TaskPlan:
    plan: PickPlacePlan
    grasp: GraspPose3D
    rank: int  # which of the ranked image grasps was used (0 = best)


def plan_task(grasps: np.ndarray, depth: np.ndarray, mask: np.ndarray | None,
              camera: PinholeCamera, T_world_cam: np.ndarray, kins: dict, q_currents: dict,
              config: PickPlaceConfig, arm_choice: str = "auto",
              max_grasps: int = 5) -> TaskPlan:
    """Plan the first ranked grasp that projects to 3D and that an allowed arm can execute."""
    if arm_choice not in ARM_CHOICES:
        raise TaskError("arm", f"unknown arm choice '{arm_choice}' (use {', '.join(ARM_CHOICES)})")
    arms = list(kins) if arm_choice == "auto" else [arm_choice]
    if any(a not in kins for a in arms):
        raise TaskError("arm", f"arm '{arm_choice}' is not configured")
    grasps = np.asarray(grasps, float).reshape(-1, 6)
    if len(grasps) == 0:
        raise TaskError("grasp", "no grasp candidates in the request")
    depth_errors, width_errors, plan_errors = [], [], []
    for rank, g in enumerate(grasps[:max_grasps]):
        try:
            pose = grasp_to_world(g, depth, mask, camera, T_world_cam, config.gripper,
                                  table_z=config.table_z)
        except GraspProjectionError as err:
            depth_errors.append(f"#{rank}: {err}")
            continue
        if not config.gripper.fits(pose.opening_m):
            grip = config.gripper
            width_errors.append(f"#{rank}: grasp {pose.opening_m * 1e3:.0f} mm wider than the "
                               f"{grip.stroke * 1e3:.0f} mm stroke (+ "
                               f"{grip.width_tolerance * 1e3:.0f} mm tolerance)")
            continue
        try:
            plan = choose_arm(kins, q_currents, pose, config, arms)
        except PlanningError as err:
            plan_errors.append(f"#{rank}: {err}")
            continue
        return TaskPlan(plan, pose, rank)
    # the category names the furthest stage any candidate reached
    if plan_errors:
        raise TaskError("ik", "; ".join(plan_errors + width_errors + depth_errors))
    if width_errors:
        raise TaskError("grasp", "; ".join(width_errors + depth_errors))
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

