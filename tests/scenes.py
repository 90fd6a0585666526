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
            uid_seg = np.zeros(seg.shape, np.int32)
            for o in scene.objects:
                uid_seg[seg == o.body_id] = o.uid
            graph = build_scene_graph(scene, uid_seg, builder.catalog)
            out.append((rgb, depth, world.camera, uid_seg, graph))
    return out
