"""Rendered scenes in the arm node's world, for tests that run the model on the simulator's
own camera images."""
import dataclasses

import numpy as np

from crog_ros.data.scene_graph import build_scene_graph
from crog_ros.sim.robot import SimRobot
from crog_ros.sim.scene import SceneBuilder, SceneRequest
from crog_ros.sim.world import World, nominal_look

LOOKS = ("clean", "sensor", "full")


def render_scenes(seeds, distractors: int = 0, mode: str = "isolated", look: str = "clean",
                  instances=()):
    """[(rgb, depth, camera, uid segmentation, scene graph)] of 7-object scenes, arms
    parked at home; ``distractors`` objects share the category of one chosen before them;
    ``instances``: these instance labels are among the seven.
    ``look``: "clean" (the tidy world), "sensor" (a seeded camera pose jitter and sensor
    images under the nominal light and table) or "full" (also a seeded light and table). The
    segmentation is always the ideal one, under the camera that took the images."""
    if look not in LOOKS:
        raise ValueError(f"look must be one of {LOOKS}, got {look!r}")
    out = []
    with World() as world:
        SimRobot.create(world)
        builder = SceneBuilder(world)
        for seed in seeds:
            scene = builder.build(SceneRequest(seed=seed, num_objects=7, mode=mode,
                                               distractors=distractors,
                                               instances=list(instances)))
            rng = np.random.default_rng(seed)
            if look != "clean":
                drawn = world.vary(rng)
                if look == "sensor":
                    world.set_look(dataclasses.replace(nominal_look(world.config),
                                                       T_world_cam=drawn.T_world_cam))
            rgb, depth, seg = world.render()
            if look != "clean":
                rgb, depth = world.sense(rgb, depth, rng)
            graph = build_scene_graph(scene, seg, builder.catalog)  # reads body ids
            out.append((rgb, depth, world.camera, graph.instance_map.astype(np.int32), graph))
    return out
