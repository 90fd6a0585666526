"""One pick trial in one process, without DDS: the executor's domain code on the simulated cell.

A seeded scene and look, the sensor's depth, the target's ground-truth mask and geometric grasps
from it (no network), then what the executor node does per request: `plan_task` (3D checks,
planning), `pick_with_retries` and the plan executor `execute` (settle, holding, place check) on
`SimArmIO`. The record holds every decision and the final object pose, unrounded, so two runs of
the same trial can be compared exactly (tests/test_determinism.py), and execution failures can be
studied without starting the nodes.
"""
from __future__ import annotations

import numpy as np
import pybullet as p

from crog_ros.grasp_candidates import geometric_grasps
from crog_ros.robot import ur5e
from crog_ros.robot.errors import TaskError
from crog_ros.robot.execute import ExecutionRecord, execute
from crog_ros.robot.pick_place import PickPlaceConfig
from crog_ros.robot.task import pick_with_retries, plan_task
from crog_ros.sim.robot import SimArmIO, SimRobot
from crog_ros.sim.scene import SceneBuilder, SceneRequest
from crog_ros.sim.world import (
    LOOK_STREAM,
    PLACE_STREAM,
    World,
    mounted_camera_pose,
    still_frame_noise,
)


def pick_trial(seed: int, mode: str = "cluttered", num_objects: int = 6, target: int | str = 0,
               kins: dict | None = None, config: PickPlaceConfig | None = None,
               attempts: int = 2, clean: bool = False, request: SceneRequest | None = None,
               grasp_source=None, camera_pose_seed: int | None = None) -> dict:
    """Build scene `seed` (or `request`, whose seed is used), pick its `target` with the
    executor's domain code; returns the trial's record (plain Python).

    camera_pose_seed: None jitters the camera per scene, as the dataset does; an int sees the
    scene as the lockstep arm node does with that `camera_pose_seed` (the demo passes its
    --seed): the camera on that mount, the scene's light and table, its still-frame noise.

    target: the index of a visible object (by uid), or a category (its first visible object).
    grasp_source(rgb, depth, mask, obj) -> ranked rows ``[cx, cy, w, h, angle, quality]``; the
    default is the mask's geometric grasps, as the executor's top-up makes them."""
    from crog_ros.robot.kinematics import ArmKinematics

    kins = kins or {a: ArmKinematics(ur5e.urdf_path(a), ur5e.arm_prefix(a)) for a in ur5e.ARMS}
    cfg = config or PickPlaceConfig()
    request = request or SceneRequest(seed=seed, num_objects=num_objects, mode=mode)
    seed, mode = request.seed, request.mode
    as_node = camera_pose_seed is not None and not clean
    with World(clean=clean) as world:
        if as_node:
            world.set_camera_pose(mounted_camera_pose(world.config, int(camera_pose_seed)))
        robot = SimRobot.create(world)
        scene = SceneBuilder(world).build(request)
        look = np.random.default_rng(np.random.SeedSequence([seed, LOOK_STREAM]))
        world.vary(look, keep_camera=as_node)
        rgb, ideal, seg = world.render()
        rgb, depth = world.sense(rgb, ideal, still_frame_noise(seed) if as_node else look)
        visible = [o for o in sorted(scene.objects, key=lambda o: o.uid)
                   if (seg == o.body_id).sum() >= 200]
        if isinstance(target, str):
            visible = [o for o in visible if o.category == target]
            if not visible:
                raise ValueError(f"no visible {target} in scene {seed}")
            target = 0
        obj = visible[target % len(visible)]
        mask = seg == obj.body_id
        if grasp_source is None:
            rows = geometric_grasps(mask, depth, world.camera.K, max_grasps=5)
        else:
            rows = np.asarray(grasp_source(rgb, depth, mask, obj), float).reshape(-1, 6)
        io = SimArmIO(robot, np.random.default_rng(np.random.SeedSequence([seed, PLACE_STREAM])))
        record = {"seed": seed, "mode": mode, "target": obj.label, "attempts": [],
                  "outcome": "succeeded", "reason": ""}
        executed = ExecutionRecord()

        def plan(tried, q_now):
            return plan_task(rows, depth, mask, world.camera, world.T_world_cam, kins, q_now,
                             cfg, tried=tried)

        def run(task, attempt):
            nonlocal executed
            record["attempts"].append({"arm": task.plan.arm, "source": task.source,
                                       "rank": task.rank, "row": task.row.tolist(),
                                       "rejected": list(task.rejected),
                                       "grasp": task.grasp.position.tolist()})
            executed = ExecutionRecord()
            arm = task.plan.arm
            execute(task.plan, io, cfg, kins[arm], cfg.base_poses[arm], record=executed)

        try:
            pick_with_retries(plan, run, lambda: {a: io.joint_positions(a) for a in kins},
                              attempts)
        except TaskError as err:
            record["outcome"], record["reason"] = "failed", str(err)
        record["placed"] = executed.placed
        record["setpoints"] = executed.setpoints
        record["sim_time"] = robot.time
        record["final_position"] = list(p.getBasePositionAndOrientation(
            obj.body_id, physicsClientId=world.client)[0])
        record["joints"] = robot.joint_state()[1].tolist()
        return record
