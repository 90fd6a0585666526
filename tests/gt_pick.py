"""A ground-truth pick over DDS, shared by the end-to-end test and the stream benchmark.

The caller runs `arm` and `grasp_executor`; this plays perception: it resets a scene, takes a
fresh camera frame, computes the target's ground-truth grasp rectangles with the dataset's
annotator (through the camera pose the arm node reports on /sim/camera_pose) and publishes them
as a ReferringGrasp with the target mask.
"""
from __future__ import annotations

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Image

from crog_msgs.msg import Grasp, ReferringGrasp, TaskStatus
from crog_msgs.srv import GetObjectPoses, ResetScene
from crog_ros.data.grasp_annotation import annotate
from crog_ros.nodes.common import EVENT_QOS, LATCHED_QOS, RELIABLE_QOS
from crog_ros.nodes.convert import depth_from_msg, image_msg
from crog_ros.sim.scene import SceneObject
from crog_ros.sim.world import World
from crog_ros.transforms import pose7_to_matrix


def scene_object(msg) -> SceneObject:
    """The simulator's ground truth as the dataset annotator's SceneObject."""
    p, o = msg.pose.position, msg.pose.orientation
    return SceneObject(uid=msg.uid, body_id=-1, label=msg.label, category=msg.category,
                       instance=msg.instance, color=msg.color, attribute=msg.attribute,
                       pose=(p.x, p.y, p.z, o.x, o.y, o.z, o.w), size=tuple(msg.size),
                       shape=msg.shape, aabb=(tuple(msg.aabb_min), tuple(msg.aabb_max)))


def pose_matrix(msg: PoseStamped) -> np.ndarray:
    p, o = msg.pose.position, msg.pose.orientation
    return pose7_to_matrix([p.x, p.y, p.z, o.x, o.y, o.z, o.w])


def camera_pose(c) -> np.ndarray:
    """The arm node's true camera pose (world <- optical frame), latched on /sim/camera_pose."""
    msgs = c.collect(PoseStamped, "/sim/camera_pose", LATCHED_QOS)
    c.spin_until(lambda: msgs, 30, "/sim/camera_pose")
    return pose_matrix(msgs[-1])


def in_container(obj_msg, arm: str, cell: dict) -> bool:
    cx, cy, cz = cell["arms"][arm]["container_xyz"]
    ix, iy, h = cell["container"]["inner_size"]
    p = obj_msg.pose.position
    return abs(p.x - cx) < ix / 2 and abs(p.y - cy) < iy / 2 and cz < p.z < cz + h


def decoy_grasp(seg, centre, radius_px: int = 30, step_px: int = 80) -> list:
    """A grasp on bare table next to the target (no object pixel within radius_px): closing
    there holds nothing."""
    h, w = seg.shape
    yy, xx = np.mgrid[0:h, 0:w]
    for ang in np.linspace(0, 2 * np.pi, 16, endpoint=False):
        x, y = centre[0] + step_px * np.cos(ang), centre[1] + step_px * np.sin(ang)
        if not (radius_px <= x < w - radius_px and radius_px <= y < h - radius_px):
            continue
        disk = (xx - x) ** 2 + (yy - y) ** 2 <= radius_px ** 2
        if not np.any(seg[disk] > 0):
            return [x, y, 40.0, 20.0, 0.0, 1.0]
    raise AssertionError("no bare table next to the target for a decoy grasp")


def _ask(c, obj, seg, category, request_id, depth_msgs, status, mask_pub, grasp_pub, timeout,
         decoy=False, T_world_cam=None):
    depth_msgs.clear()
    c.spin_until(lambda: depth_msgs, 30, "a fresh depth frame")
    frame = depth_msgs[-1]
    with World() as projector:  # the same camera model, used only to project the geometry
        projector.set_camera_pose(T_world_cam)
        rects = annotate(obj, projector, depth_from_msg(frame), seg)
        centre = projector.project(obj.position)
    assert len(rects) > 0, "the annotator found no grasp on the target"
    rects = rects[np.argsort(np.linalg.norm(rects[:, :2] - centre, axis=1))]  # middle first
    mask_pub.publish(image_msg((seg == obj.uid).astype(np.uint8) * 255, "mono8", frame.header))
    c.spin_for(0.2)
    req = ReferringGrasp(header=frame.header, request_id=request_id,
                         instruction=f"pick the {category}", mask_area=int((seg == obj.uid).sum()))
    rows = [[*r[:5], 1.0] for r in rects[:5]]
    if decoy:  # best-ranked: a grasp that misses, so the executor must retry with the next
        rows.insert(0, decoy_grasp(seg, centre))
    req.grasps = [Grasp(x=r[0], y=r[1], width=r[2], height=r[3], angle=r[4], quality=r[5])
                  for r in rows]
    grasp_pub.publish(req)

    def terminal():
        return next((s for s in status if s.request_id == request_id
                     and s.phase in (TaskStatus.SUCCEEDED, TaskStatus.FAILED)), None)
    return c.spin_until(terminal, timeout, "the pick-and-place to finish")


def ground_truth_pick(c, seed: int, category: str, request_id: str, timeout: float = 240,
                      decoy: bool = False):
    """Run one pick; returns (terminal status, all statuses of it, target uid, objects after).
    ``decoy``: rank a grasp on bare table first (the executor's retry must recover)."""
    reset = c.call(ResetScene, "/sim/reset_scene",
                   ResetScene.Request(seed=seed, num_objects=5, mode="isolated",
                                      categories=[category]))
    assert reset.success, reset.message
    target = next(o for o in reset.objects if o.category == category)
    depth_msgs = c.collect(Image, "/camera/depth/image_raw", qos_profile_sensor_data)
    status = c.collect(TaskStatus, "/crog/status", EVENT_QOS)
    mask_pub = c.node.create_publisher(Image, "/crog/mask", RELIABLE_QOS)
    grasp_pub = c.node.create_publisher(ReferringGrasp, "/crog/grasps", EVENT_QOS)
    c.spin_until(lambda: grasp_pub.get_subscription_count() > 0
                 and mask_pub.get_subscription_count() > 0
                 and c.node.count_subscribers("/camera/depth/image_raw") >= 2, 60,
                 "executor subscriptions")
    c.spin_for(1.5)  # discovery is not symmetric: let the camera's writer match the executor
    gt = c.call(GetObjectPoses, "/sim/get_object_poses",
                GetObjectPoses.Request(with_segmentation=True))
    seg = np.frombuffer(bytes(gt.segmentation.data), np.int32).reshape(
        gt.segmentation.height, gt.segmentation.width)
    obj = scene_object(next(o for o in gt.objects if o.uid == target.uid))
    T_world_cam = camera_pose(c)
    # A node that is slow to start may not have buffered the first frame we pick; that failure
    # moves nothing, so ask again with a newer frame (at most three times).
    for attempt in range(3):
        rid = request_id if attempt == 0 else f"{request_id}-retry{attempt}"
        final = _ask(c, obj, seg, category, rid, depth_msgs, status, mask_pub, grasp_pub, timeout,
                     decoy, T_world_cam)
        if not final.reason.startswith("depth: no depth frame"):
            break
    request_id = rid
    c.spin_for(1.0)  # let the object drop and settle
    after = c.call(GetObjectPoses, "/sim/get_object_poses", GetObjectPoses.Request())
    mine = [s for s in status if s.request_id == request_id]
    return final, mine, target.uid, after.objects

