"""The demo's ROS side: one rclpy node that talks to the arm, perception and executor nodes.

It only gathers messages (statuses, masks, overlays, camera frames) under a lock and makes
service calls with bounded waits; everything it hands back is plain numpy / Python, scored by
crog_ros.demo.scoring. Spun by a MultiThreadedExecutor in a background thread.

The client runs on wall time: it needs no /clock (240 Hz) and uses the camera stamps (sim time)
where it must reason about the simulation, e.g. "a frame rendered after the reset".
"""
from __future__ import annotations

import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field

import cv2
import numpy as np
import rclpy
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String

from crog_msgs.msg import ReferringGrasp, TaskStatus
from crog_msgs.srv import GetObjectPoses, ResetScene
from crog_ros.demo.instructions import TruthObject
from crog_ros.nodes.common import EVENT_QOS, PHASE_NAMES, RELIABLE_QOS, SENSOR_QOS
from crog_ros.nodes.convert import (
    ImageError,
    color_from_msg,
    int32_from_msg,
    mask_from_msg,
    pose7_from_msg,
    stamp_to_sec,
)

EXECUTOR = "grasp_executor"
PERCEPTION = "perception"


class ServiceTimeout(RuntimeError):
    pass


@dataclass
class Status:
    request_id: str
    instruction: str
    phase: str
    node: str
    arm: str
    reason: str
    wall: float


@dataclass
class Outcome:
    """What the nodes said about one instruction."""

    request_id: str = ""
    statuses: list[Status] = field(default_factory=list)
    terminal: Status | None = None
    timed_out: bool = False
    crash: str = ""

    @property
    def phases(self) -> list[str]:
        """``node:phase`` in causal order: perception's statuses, then the executor's (it acts
        on perception's answer), each node's in the order it sent them. Arrival order across
        the two topics is a race (the executor's "planning" often overtakes "perceived")."""
        ordered = sorted(self.statuses, key=lambda s: s.node != PERCEPTION)  # stable
        return [f"{s.node}:{s.phase}" for s in ordered]

    @property
    def arm(self) -> str:
        arms = [s.arm for s in self.statuses if s.arm]
        return arms[-1] if arms else ""

    @property
    def last_phase(self) -> str:
        return self.statuses[-1].phase if self.statuses else ""

    def by(self, node: str) -> list[Status]:
        return [s for s in self.statuses if s.node == node]


def _key(stamp) -> tuple[int, int]:
    return int(stamp.sec), int(stamp.nanosec)


def truth_objects(msgs) -> list[TruthObject]:
    out = []
    for m in msgs:
        pose = pose7_from_msg(m.pose)
        out.append(TruthObject(uid=int(m.uid), label=m.label, category=m.category,
                               position=pose[:3], orientation=pose[3:],
                               size=tuple(float(v) for v in m.size)))
    return out


class FrameRecorder:
    """Colour frames of one trial, downscaled, thinned so at most `max_frames` stay evenly
    spaced in time (every second frame is dropped and the stride doubled when full)."""

    def __init__(self, max_frames: int = 60, scale: float = 0.5):
        self.max_frames, self.scale = max_frames, scale
        self.frames: list[np.ndarray] = []
        self.stride, self._n = 1, 0

    def add(self, rgb: np.ndarray) -> None:
        self._n += 1
        if (self._n - 1) % self.stride:
            return
        small = cv2.resize(rgb, None, fx=self.scale, fy=self.scale,
                           interpolation=cv2.INTER_AREA)
        self.frames.append(small)
        if len(self.frames) >= 2 * self.max_frames:
            self.frames = self.frames[::2]
            self.stride *= 2


class DemoClient(Node):
    def __init__(self, name: str = "table_cleaning", context=None):
        super().__init__(name, context=context)
        self._lock = threading.Condition()
        self._statuses: list[Status] = []
        self._grasps: dict[str, tuple[int, int]] = {}  # request id -> colour frame stamp
        self._masks: OrderedDict = OrderedDict()  # stamp -> mask msg
        self._overlays: OrderedDict = OrderedDict()  # stamp -> overlay msg
        self._info: list[tuple[float, float]] = []  # (wall, stamp) of recent camera_info
        self._last_color: Image | None = None
        self.recorder: FrameRecorder | None = None
        # events in arrival order (a reentrant group may reorder a request's statuses); the
        # service clients wait for answers, so they stay reentrant
        events, group = MutuallyExclusiveCallbackGroup(), ReentrantCallbackGroup()
        self.create_subscription(TaskStatus, "/crog/status", self._on_status, EVENT_QOS,
                                 callback_group=events)
        self.create_subscription(ReferringGrasp, "/crog/grasps", self._on_grasps, EVENT_QOS,
                                 callback_group=events)
        self.create_subscription(Image, "/crog/mask", self._on_mask, RELIABLE_QOS,
                                 callback_group=events)
        self.create_subscription(Image, "/crog/overlay", self._on_overlay, RELIABLE_QOS,
                                 callback_group=events)
        self.create_subscription(CameraInfo, "/camera/color/camera_info", self._on_info,
                                 SENSOR_QOS, callback_group=events)
        # One colour callback at a time: the frame recorder is not locked.
        self.create_subscription(Image, "/camera/color/image_raw", self._on_color, SENSOR_QOS,
                                 callback_group=MutuallyExclusiveCallbackGroup())
        self.instruction_pub = self.create_publisher(String, "/instruction", RELIABLE_QOS)
        self.reset_cli = self.create_client(ResetScene, "/sim/reset_scene", callback_group=group)
        self.poses_cli = self.create_client(GetObjectPoses, "/sim/get_object_poses",
                                            callback_group=group)

    # -- callbacks ------------------------------------------------------------------------
    def _on_status(self, msg: TaskStatus):
        s = Status(msg.request_id, msg.instruction, PHASE_NAMES.get(msg.phase, str(msg.phase)),
                   msg.node, msg.arm, msg.reason, time.monotonic())
        with self._lock:
            self._statuses.append(s)
            if len(self._statuses) > 2000:
                del self._statuses[:1000]
            self._lock.notify_all()

    def _on_grasps(self, msg: ReferringGrasp):
        with self._lock:
            self._grasps[msg.request_id] = _key(msg.header.stamp)
            if len(self._grasps) > 64:
                self._grasps.pop(next(iter(self._grasps)))

    @staticmethod
    def _keep(store: OrderedDict, msg, n: int = 8):
        store[_key(msg.header.stamp)] = msg
        store.move_to_end(_key(msg.header.stamp))
        while len(store) > n:
            store.popitem(last=False)

    def _on_mask(self, msg: Image):
        with self._lock:
            self._keep(self._masks, msg)

    def _on_overlay(self, msg: Image):
        with self._lock:
            self._keep(self._overlays, msg)

    def _on_info(self, msg: CameraInfo):
        with self._lock:
            self._info.append((time.monotonic(), stamp_to_sec(msg.header.stamp)))
            del self._info[:-32]
            self._lock.notify_all()

    def _on_color(self, msg: Image):
        self._last_color = msg
        rec = self.recorder
        if rec is not None:
            try:
                rec.add(color_from_msg(msg))
            except ImageError:
                pass

    # -- state queries --------------------------------------------------------------------
    def sim_time(self) -> float | None:
        """Stamp of the newest camera frame (simulated seconds), None before the first."""
        with self._lock:
            return self._info[-1][1] if self._info else None

    def frames_seen(self) -> int:
        with self._lock:
            return len(self._info)

    def wait_frames_after(self, stamp: float | None, count: int, timeout: float) -> bool:
        """Wait until `count` camera frames with distinct stamps later than `stamp` arrived."""
        deadline = time.monotonic() + timeout
        with self._lock:
            while True:
                stamps = {s for _, s in self._info if stamp is None or s > stamp + 1e-9}
                if len(stamps) >= count:
                    return True
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._lock.wait(min(left, 0.2))

    def last_color_msg(self) -> Image | None:
        """The newest colour frame as received (header included)."""
        return self._last_color

    def last_color(self) -> np.ndarray | None:
        msg = self._last_color
        if msg is None:
            return None
        try:
            return color_from_msg(msg)
        except ImageError:
            return None

    def subscriber_gids(self, topic: str, node: str) -> set[bytes]:
        """Endpoint ids of `node`'s subscriptions to `topic` (a restarted node has new ones;
        a killed node's stay in the graph until its DDS lease runs out)."""
        try:
            infos = self.get_subscriptions_info_by_topic(topic)
        except Exception:  # noqa: BLE001 - graph not ready yet
            return set()
        return {bytes(i.endpoint_gid) for i in infos if i.node_name == node}

    def frames_since(self, wall: float) -> int:
        with self._lock:
            return sum(1 for w, _ in self._info if w > wall)

    def services_ready(self) -> bool:
        return self.reset_cli.service_is_ready() and self.poses_cli.service_is_ready()

    # -- services -------------------------------------------------------------------------
    def _call(self, client, request, timeout: float):
        deadline = time.monotonic() + timeout
        while not client.service_is_ready():
            if time.monotonic() > deadline:
                raise ServiceTimeout(f"service {client.srv_name} not available")
            time.sleep(0.05)
        fut = client.call_async(request)
        while not fut.done():
            if time.monotonic() > deadline:
                client.remove_pending_request(fut)
                raise ServiceTimeout(f"service {client.srv_name} did not answer in {timeout:.0f} s")
            time.sleep(0.01)
        return fut.result()

    def reset_scene(self, seed: int, num_objects: int, mode: str, categories, distractors: int,
                    target_room: float = 0.0, timeout: float = 60.0):
        req = ResetScene.Request(seed=int(seed), num_objects=int(num_objects), mode=mode,
                                 categories=list(categories), distractors=int(distractors),
                                 target_room=float(target_room))
        res = self._call(self.reset_cli, req, timeout)
        return bool(res.success), res.message, truth_objects(res.objects)

    def object_poses(self, with_segmentation: bool, timeout: float = 30.0):
        req = GetObjectPoses.Request(with_segmentation=with_segmentation)
        res = self._call(self.poses_cli, req, timeout)
        seg = int32_from_msg(res.segmentation) if with_segmentation else None
        return truth_objects(res.objects), seg

    # -- instructions ---------------------------------------------------------------------
    def perception_listening(self) -> bool:
        return self.instruction_pub.get_subscription_count() > 0

    def send(self, text: str) -> float:
        """Publish an instruction; returns the wall time it was sent."""
        t = time.monotonic()
        self.instruction_pub.publish(String(data=text))
        return t

    def _collect(self, text: str, sent: float, rid: str) -> tuple[str, list[Status]]:
        if not rid:
            for s in self._statuses:
                if (s.wall >= sent and s.node == PERCEPTION and s.phase == "received"
                        and s.instruction == text):
                    rid = s.request_id
                    break
        if not rid:
            return "", []
        return rid, [s for s in self._statuses
                     if s.wall >= sent and s.request_id == rid and s.instruction == text]

    @staticmethod
    def _terminal(statuses: list[Status]) -> Status | None:
        for s in statuses:
            if s.node == PERCEPTION and s.phase == "failed":
                return s
            if s.node == EXECUTOR and s.phase in ("succeeded", "failed"):
                return s
        return None

    def wait_outcome(self, text: str, sent: float, timeout: float, check=None,
                     on_status=None, request_id: str = "") -> Outcome:
        """Statuses of the instruction `text` sent at `sent` until its terminal one.

        `check()` is polled (about 5 Hz) and may return a crash description to stop waiting;
        `on_status(status)` sees every new status (interactive mode prints them);
        `request_id`: a request sent straight to the executor (no perception status names it).
        """
        deadline = sent + timeout
        out, seen = Outcome(request_id=request_id), 0
        while True:
            with self._lock:
                out.request_id, out.statuses = self._collect(text, sent, out.request_id)
                out.terminal = self._terminal(out.statuses)
                if out.terminal is None and time.monotonic() < deadline:
                    self._lock.wait(0.2)
                    out.request_id, out.statuses = self._collect(text, sent, out.request_id)
                    out.terminal = self._terminal(out.statuses)
            if on_status:
                for s in out.statuses[seen:]:
                    on_status(s)
                seen = len(out.statuses)
            if out.terminal is not None:
                return out
            if check is not None:
                crash = check()
                if crash:
                    out.crash = crash
                    return out
            if time.monotonic() >= deadline:
                out.timed_out = True
                return out

    def wait_late_terminal(self, text: str, sent: float, rid: str, timeout: float
                           ) -> Status | None:
        deadline = time.monotonic() + timeout
        with self._lock:
            while True:
                _, statuses = self._collect(text, sent, rid)
                term = self._terminal(statuses)
                if term is not None or time.monotonic() >= deadline:
                    return term
                self._lock.wait(0.2)

    def answer_images(self, rid: str) -> tuple[np.ndarray | None, np.ndarray | None]:
        """(mask bool, overlay rgb) the perception node published for request `rid`."""
        with self._lock:
            key = self._grasps.get(rid)
            mask_msg = self._masks.get(key) if key else None
            overlay_msg = self._overlays.get(key) if key else None
        mask = overlay = None
        try:
            mask = mask_from_msg(mask_msg) if mask_msg is not None else None
        except ImageError:
            mask = None
        try:
            overlay = color_from_msg(overlay_msg) if overlay_msg is not None else None
        except ImageError:
            overlay = None
        return mask, overlay


class ClientRunner:
    """rclpy context + DemoClient + executor thread; `close()` leaves no DDS participant."""

    def __init__(self, domain_id: int):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(domain_id),
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = DemoClient(context=self.context)
        self.executor = MultiThreadedExecutor(num_threads=3, context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name="demo-spin", daemon=True)
        self._thread.start()

    def _spin(self):
        try:
            self.executor.spin()
        except Exception:  # noqa: BLE001 - shutdown while spinning
            pass

    def close(self):
        try:
            self.executor.shutdown(timeout_sec=2.0)
        except Exception:  # noqa: BLE001
            pass
        try:
            self.node.destroy_node()
        except Exception:  # noqa: BLE001
            pass
        try:
            rclpy.shutdown(context=self.context)
        except Exception:  # noqa: BLE001
            pass
        self._thread.join(timeout=3.0)

