"""End to end over DDS, no network: a ground-truth grasp on a box ends with the box in a container.

arm (PyBullet) and grasp_executor run as separate processes on simulated time; this test plays
perception: it takes a camera frame, computes the box's ground-truth grasp rectangles with the
dataset's annotator, and publishes them as a ReferringGrasp with the target mask.
"""
import sys

import numpy as np
import pytest
from rclpy.qos import qos_profile_sensor_data
from ros_harness import RosClient, RosProcesses
from sensor_msgs.msg import Image

from crog_msgs.msg import Grasp, ReferringGrasp, TaskStatus
from crog_msgs.srv import GetObjectPoses, ResetScene
from crog_ros.data.grasp_annotation import annotate
from crog_ros.nodes.common import EVENT_QOS, RELIABLE_QOS
from crog_ros.nodes.convert import depth_from_msg, image_msg
from crog_ros.sim.scene import SceneObject
from crog_ros.sim.world import World, load_world_config


def scene_object(msg) -> SceneObject:
    """The simulator's ground truth as the dataset annotator's SceneObject."""
    p, o = msg.pose.position, msg.pose.orientation
    return SceneObject(uid=msg.uid, body_id=-1, label=msg.label, category=msg.category,
                       instance=msg.instance, color=msg.color, attribute=msg.attribute,
                       pose=(p.x, p.y, p.z, o.x, o.y, o.z, o.w), size=tuple(msg.size),
                       shape=msg.shape, aabb=(tuple(msg.aabb_min), tuple(msg.aabb_max)))


def in_container(obj_msg, arm: str, cell: dict) -> bool:
    cx, cy, cz = cell["arms"][arm]["container_xyz"]
    ix, iy, h = cell["container"]["inner_size"]
    p = obj_msg.pose.position
    return abs(p.x - cx) < ix / 2 and abs(p.y - cy) < iy / 2 and cz < p.z < cz + h


@pytest.fixture(scope="module")
def system():
    procs = RosProcesses()
    procs.start([f"{sys.prefix}/bin/arm", "--ros-args", "-p", "real_time_factor:=2.0",
                 "-p", "initial_scene_seed:=-1"])
    procs.start([f"{sys.prefix}/bin/grasp_executor", "--ros-args", "-p", "use_sim_time:=true"])
    client = RosClient(procs.domain_id)
    client.logs = lambda: "\n".join(procs.log(p)[-3000:] for p in procs.procs)
    try:
        yield client
    finally:
        client.close()
        procs.close()


def test_ground_truth_grasp_puts_the_box_in_a_container(system):
    c = system
    reset = c.call(ResetScene, "/sim/reset_scene",
                   ResetScene.Request(seed=5, num_objects=5, mode="isolated",
                                      categories=["food_box"]))
    assert reset.success, reset.message
    target = next(o for o in reset.objects if o.category == "food_box")
    depth_msgs = c.collect(Image, "/camera/depth/image_raw", qos_profile_sensor_data)
    c.spin_until(lambda: len(depth_msgs) >= 2, 60, "depth frames after the reset")
    frame = depth_msgs[-1]
    depth = depth_from_msg(frame)
    gt = c.call(GetObjectPoses, "/sim/get_object_poses",
                GetObjectPoses.Request(with_segmentation=True))
    seg = np.frombuffer(bytes(gt.segmentation.data), np.int32).reshape(480, 640)
    obj = scene_object(next(o for o in gt.objects if o.uid == target.uid))
    with World() as projector:  # same camera model, used only to project the geometry
        rects = annotate(obj, projector, depth, seg)
    assert len(rects) > 0, "the annotator found no grasp on the box"
    # best first: the grasp nearest the middle of the box
    centre = rects[:, :2].mean(axis=0)
    rects = rects[np.argsort(np.linalg.norm(rects[:, :2] - centre, axis=1))]

    status = c.collect(TaskStatus, "/crog/status", EVENT_QOS)
    mask_pub = c.node.create_publisher(Image, "/crog/mask", RELIABLE_QOS)
    grasp_pub = c.node.create_publisher(ReferringGrasp, "/crog/grasps", EVENT_QOS)
    c.spin_until(lambda: grasp_pub.get_subscription_count() > 0
                 and mask_pub.get_subscription_count() > 0
                 and c.node.count_subscribers("/camera/depth/image_raw") >= 2, 30,
                 "executor subscriptions")
    c.spin_for(1.5)  # discovery is not symmetric: let the camera's writer match the executor
    depth_msgs.clear()
    c.spin_for(0.5)
    c.spin_until(lambda: depth_msgs, 30, "a fresh depth frame")
    frame = depth_msgs[-1]  # the newest frame: the executor, up by now, buffers it too
    depth = depth_from_msg(frame)
    with World() as projector:
        rects = annotate(obj, projector, depth, seg)
    rects = rects[np.argsort(np.linalg.norm(rects[:, :2] - centre, axis=1))]
    mask_pub.publish(image_msg((seg == obj.uid).astype(np.uint8) * 255, "mono8", frame.header))
    c.spin_for(0.2)
    req = ReferringGrasp(header=frame.header, request_id="gt-1", instruction="pick the food box")
    req.grasps = [Grasp(x=r[0], y=r[1], width=r[2], height=r[3], angle=r[4], quality=1.0)
                  for r in rects[:5]]
    grasp_pub.publish(req)

    def terminal():
        return next((s for s in status if s.request_id == "gt-1"
                     and s.phase in (TaskStatus.SUCCEEDED, TaskStatus.FAILED)), None)
    final = c.spin_until(terminal, 240, "the pick-and-place to finish")
    phases = [s.phase for s in status if s.request_id == "gt-1"]
    assert phases[:2] == [TaskStatus.PLANNING, TaskStatus.EXECUTING], (phases, final.reason)
    assert final.phase == TaskStatus.SUCCEEDED, f"{final.reason}\n{c.logs()}"
    c.spin_for(1.0)  # let the box drop and settle in the container
    after = c.call(GetObjectPoses, "/sim/get_object_poses", GetObjectPoses.Request())
    cell = load_world_config()
    moved = {o.uid: o for o in after.objects}
    assert in_container(moved[target.uid], final.arm, cell), moved[target.uid].pose.position
    others = [o for o in after.objects if o.uid != target.uid]
    assert not any(in_container(o, a, cell) for o in others for a in ("left", "right"))
