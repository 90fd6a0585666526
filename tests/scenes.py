"""Rendered scenes in the arm node's world, for tests that run the model on the simulator's
own camera images."""
import numpy as np

from crog_ros.data.scene_graph import build_scene_graph
from crog_ros.sim.robot import SimRobot
from crog_ros.sim.scene import SceneBuilder, SceneRequest
from crog_ros.sim.world import World


def render_scenes(seeds, distractors: int = 0, mode: str = "isolated"):
    """[(rgb, depth, camera, uid segmentation, scene graph)] of 7-object scenes, arms
    parked at home; ``distractors`` objects share the category of one chosen before them."""
    out = []
    with World() as world:
        SimRobot.create(world)
        builder = SceneBuilder(world)
        for seed in seeds:
            scene = builder.build(SceneRequest(seed=seed, num_objects=7, mode=mode,
                                               distractors=distractors))
            rgb, depth, seg = world.render()
            graph = build_scene_graph(scene, seg, builder.catalog)  # reads body ids
            out.append((rgb, depth, world.camera, graph.instance_map.astype(np.int32), graph))
    return out
