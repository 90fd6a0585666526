"""Simulator benchmarks: physics real-time factor with both arms moving and 12 objects on the
table, camera frame render time. Prints one JSON object, writes bench/results/bench_robot.json.

    .venv/bin/python bench/bench_robot.py [--seconds 5] [--renders 10]

The arms stream Ruckig segments between home and a pose over the table at 125 Hz of simulated
time while the objects lie in a cluttered scene (contacts active), as in a pick. Process CPU
time is reported next to wall time: on the shared 2-core machine wall time includes waiting.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import pybullet as p

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common import emit, machine  # noqa: E402 (bench/ is sys.path[0])

from crog_ros.robot import ur5e  # noqa: E402
from crog_ros.robot.trajectory import plan_segment  # noqa: E402
from crog_ros.sim.robot import SimRobot  # noqa: E402
from crog_ros.sim.scene import SceneBuilder, SceneRequest  # noqa: E402
from crog_ros.sim.world import TIME_STEP, World  # noqa: E402

AWAY = np.array([0.4, -1.6, 1.9, -1.871, -1.571, 0.4])  # tool over the table, clear of objects


def bench_physics(seconds: float) -> dict:
    world = World()
    robot = SimRobot.create(world)
    t = time.perf_counter()
    scene = SceneBuilder(world).build(SceneRequest(seed=0, num_objects=12, mode="cluttered"))
    build = time.perf_counter() - t
    segs = [plan_segment(ur5e.HOME, AWAY), plan_segment(AWAY, ur5e.HOME)]
    steps = int(seconds / TIME_STEP)
    k, which, t0 = 0, 0, robot.time
    wall, cpu = time.perf_counter(), time.process_time()
    for _ in range(steps):
        seg = segs[which]
        while k < len(seg.times) and robot.time >= t0 + seg.times[k] - 1e-9:
            for arm in robot.arms.values():
                arm.command_positions(seg.positions[k])
            k += 1
        if k == len(seg.times):
            k, which, t0 = 0, 1 - which, robot.time
        robot.step(1)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    n_bodies = p.getNumBodies(physicsClientId=world.client)
    world.close()
    return {"objects": len(scene.objects), "bodies": n_bodies, "arms": 2,
            "physics_hz": round(1 / TIME_STEP, 1), "sim_s": round(steps * TIME_STEP, 3),
            "wall_s": round(wall, 3), "real_time_factor": round(steps * TIME_STEP / wall, 1),
            "step_us": round(wall / steps * 1e6, 1),
            "real_time_factor_cpu": round(steps * TIME_STEP / cpu, 1),
            "step_cpu_us": round(cpu / steps * 1e6, 1), "scene_build_s": round(build, 3)}


def bench_render(n: int) -> dict:
    world = World()
    SimRobot.create(world)
    SceneBuilder(world).build(SceneRequest(seed=0, num_objects=12, mode="cluttered"))
    world.render()
    ts, cpu = [], []
    for _ in range(n):
        t, c = time.perf_counter(), time.process_time()
        world.render()
        ts.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    world.close()
    a = np.asarray(ts) * 1000
    cam = world.camera
    return {"renderer": "TinyRenderer (p.DIRECT)", "size": [cam.width, cam.height],
            "median_ms": round(float(np.median(a)), 1), "max_ms": round(float(a.max()), 1),
            "cpu_median_ms": round(float(np.median(cpu)) * 1000, 1),
            "n": n, "note": "rgb + depth + segmentation, both arms and 12 objects in view"}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--renders", type=int, default=10)
    args = ap.parse_args()
    result = {
        "benchmark": "bench_robot",
        "physics": bench_physics(args.seconds),
        "camera_render": bench_render(args.renders),
        "machine": machine(pybullet_api=p.getAPIVersion()),
    }
    emit("bench_robot", result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
