"""`ros2 run crog_ros perception`: RGB-D + instruction -> mask, ranked 4-DoF grasps, overlay.

Thin adapter around crog_ros.perception.Perception and the CROG predictor. Image callbacks only
store frames; a worker thread runs inference, so camera streams are never blocked. Every
instruction gets exactly one terminal outcome from this node: PERCEIVED or FAILED.
"""
from __future__ import annotations

import itertools
import queue
import threading

import numpy as np
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String

from crog_msgs.msg import Grasp, ReferringGrasp, TaskStatus
from crog_ros.nodes.common import (
    EVENT_QOS,
    RELIABLE_QOS,
    SENSOR_QOS,
    DroppedInputs,
    StartupError,
    run_node,
    status_msg,
)
from crog_ros.nodes.convert import (
    ImageError,
    camera_from_info,
    color_from_msg,
    depth_from_msg,
    image_msg,
    stamp_to_sec,
)
from crog_ros.perception import Perception, PerceptionError, clean_instruction
from crog_ros.sync import ApproxTimeSync, NoFrameError

PARAMETERS = {
    # name: (default, description) — the README's parameter table mirrors this.
    "checkpoint": ("", "CROG checkpoint path; empty = the shipped default model"),
    "device": ("cpu", "torch device for inference (cpu, cuda, cuda:1)"),
    "num_threads": (2, "torch CPU threads"),
    "top_k": (5, "number of ranked grasps published"),
    "min_grounding_score": (0.3, "below this the referred object counts as not found"),
    "single_object": (True, "keep only the mask's most probable connected part (one object); "
                            "false = the paper's decoding"),
    "object_selector": (True, "let the checkpoint's object selector pick which object of the "
                              "named category is meant (with single_object)"),
    "max_frame_age": (2.0, "seconds; an older colour/depth pair is stale"),
    "sync_tolerance": (0.02, "seconds between colour and depth stamps of one pair"),
    "publish_overlay": (True, "publish /crog/overlay (rgb8)"),
    "queue_size": (4, "instructions waiting while one is processed; 0 = refuse when busy"),
}


class PerceptionNode(Node):
    def __init__(self):
        super().__init__("perception")
        for name, (default, _desc) in PARAMETERS.items():
            self.declare_parameter(name, default)
        p = {name: self.get_parameter(name).value for name in PARAMETERS}
        self.params = p
        self.perception = Perception(self._load_predictor(p), top_k=p["top_k"],
                                     min_grounding_score=p["min_grounding_score"])
        self.sync = ApproxTimeSync(tolerance=float(p["sync_tolerance"]))
        self.camera = None
        self.inputs = DroppedInputs(self.get_logger())
        self._ids = itertools.count(1)
        self._jobs: queue.Queue = queue.Queue(maxsize=max(1, int(p["queue_size"]) + 1))
        self._busy = threading.Lock()
        self._stop = threading.Event()

        frames = MutuallyExclusiveCallbackGroup()
        self.create_subscription(Image, "/camera/color/image_raw", self._on_color, SENSOR_QOS,
                                 callback_group=frames)
        self.create_subscription(Image, "/camera/depth/image_raw", self._on_depth, SENSOR_QOS,
                                 callback_group=frames)
        self.create_subscription(CameraInfo, "/camera/color/camera_info", self._on_info, SENSOR_QOS,
                                 callback_group=frames)
        self.create_subscription(String, "/instruction", self._on_instruction, RELIABLE_QOS,
                                 callback_group=ReentrantCallbackGroup())
        self.mask_pub = self.create_publisher(Image, "/crog/mask", RELIABLE_QOS)
        self.overlay_pub = self.create_publisher(Image, "/crog/overlay", RELIABLE_QOS)
        self.grasp_pub = self.create_publisher(ReferringGrasp, "/crog/grasps", EVENT_QOS)
        self.status_pub = self.create_publisher(TaskStatus, "/crog/status", EVENT_QOS)
        self._worker = threading.Thread(target=self._work, name="crog-inference", daemon=True)
        self._worker.start()
        self.get_logger().info("perception ready: waiting for frames on /camera/* and text on "
                               "/instruction")

    def _load_predictor(self, p):
        import torch

        from crog_ros.model.predictor import Predictor

        torch.set_num_threads(int(p["num_threads"]))
        try:
            return Predictor.load(p["checkpoint"] or None, device=p["device"],
                                  single_object=bool(p["single_object"]),
                                  use_selector=bool(p["object_selector"]))
        except Exception as err:  # noqa: BLE001 - any load failure is a startup failure
            raise StartupError(f"checkpoint '{p['checkpoint'] or 'default'}' does not load: "
                               f"{err}") from err

    # -- frames -------------------------------------------------------------------------------
    def _on_color(self, msg: Image):
        try:
            self.sync.add_color(stamp_to_sec(msg.header.stamp), (msg.header, color_from_msg(msg)))
            self.inputs.ok("colour frame")
        except ImageError as err:
            self.inputs.dropped("colour frame", err)

    def _on_depth(self, msg: Image):
        try:
            self.sync.add_depth(stamp_to_sec(msg.header.stamp), depth_from_msg(msg))
            self.inputs.ok("depth frame")
        except ImageError as err:
            self.inputs.dropped("depth frame", err)

    def _on_info(self, msg: CameraInfo):
        try:
            self.camera = camera_from_info(msg)
            self.inputs.ok("camera_info")
        except ValueError as err:
            self.inputs.dropped("camera_info", err)

    # -- instructions -------------------------------------------------------------------------
    def _status(self, rid, text, phase, reason=""):
        self.status_pub.publish(status_msg(self, rid, text, phase, reason))
        if phase == TaskStatus.FAILED:
            self.get_logger().warn(f"{rid} '{text}': {reason}")

    def _on_instruction(self, msg: String):
        rid = f"req-{next(self._ids)}"
        self._status(rid, msg.data, TaskStatus.RECEIVED)
        try:
            clean_instruction(msg.data)
        except PerceptionError as err:
            self._status(rid, msg.data, TaskStatus.FAILED, str(err))
            return
        busy = self._busy.locked() or not self._jobs.empty()
        if busy and int(self.params["queue_size"]) == 0:
            self._status(rid, msg.data, TaskStatus.FAILED, "busy with another instruction")
            return
        try:
            self._jobs.put_nowait((rid, msg.data))
        except queue.Full:
            self._status(rid, msg.data, TaskStatus.FAILED,
                         f"instruction queue full ({self.params['queue_size']} waiting)")

    def _work(self):
        while not self._stop.is_set():
            try:
                rid, text = self._jobs.get(timeout=0.2)
            except queue.Empty:
                continue
            with self._busy:
                try:
                    self._answer(rid, text)
                except PerceptionError as err:
                    self._status(rid, text, TaskStatus.FAILED, str(err))
                except Exception as err:  # noqa: BLE001 - never leave an instruction unanswered
                    self._status(rid, text, TaskStatus.FAILED, f"internal error: {err!r}")

    def _answer(self, rid: str, text: str):
        dropped = self.inputs.summary()
        if self.camera is None:
            raise PerceptionError("no camera_info received yet on /camera/color/camera_info"
                                  + dropped)
        now = self.get_clock().now().nanoseconds * 1e-9
        try:
            color, depth = self.sync.latest_pair(now, float(self.params["max_frame_age"]))
        except NoFrameError as err:
            raise PerceptionError(str(err) + dropped) from err
        header, rgb = color.data
        if (self.camera.width, self.camera.height) != (rgb.shape[1], rgb.shape[0]):
            cam = self.camera
            raise PerceptionError(f"camera_info is {cam.width}x{cam.height} but the colour "
                                  f"image is {rgb.shape[1]}x{rgb.shape[0]}")
        result = self.perception.run(rgb, depth.data, text)
        for warning in result.warnings:
            self.get_logger().warn(f"{rid}: {warning}")
        self.mask_pub.publish(image_msg(result.mask.astype(np.uint8) * 255, "mono8", header))
        out = ReferringGrasp(header=header, request_id=rid, instruction=result.instruction,
                             grounding_score=result.score, mask_area=int(result.mask.sum()))
        out.grasps = [Grasp(x=float(g[0]), y=float(g[1]), width=float(g[2]), height=float(g[3]),
                            angle=float(g[4]), quality=float(g[5])) for g in result.grasps]
        self.grasp_pub.publish(out)
        if self.params["publish_overlay"]:
            from crog_ros.model.overlay import draw_overlay

            overlay = draw_overlay(rgb, result.mask, result.grasps, result.instruction)
            self.overlay_pub.publish(image_msg(overlay, "rgb8", header))
        self._status(rid, text, TaskStatus.PERCEIVED,
                     f"score {result.score:.2f}, {len(result.grasps)} grasps")

    def close(self):
        self._stop.set()
        self._worker.join(timeout=2.0)


def main(args=None):
    return run_node(PerceptionNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
