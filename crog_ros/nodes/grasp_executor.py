"""`ros2 run crog_ros grasp_executor`: referring grasp -> 3D grasp -> IK -> streamed pick-and-place.

Thin adapter: the 3D grasp checks, planning and retry policy are crog_ros.robot domain code
(robot/task.py), and so is the plan executor (robot/execute.py), which this node runs over its
topics (`_DdsArmIO`). The node keeps the latest depth/mask/camera_info/joint states, plans each
request completely before anything moves, then streams the plan's Ruckig setpoints on the node
clock (sim time in the demo) to `/<arm>/forward_position_controller/commands` and drives the
gripper.

Two ways in share one request worker (nodes/common.py: queue, busy_policy, one terminal status
per request): ReferringGrasp requests on /crog/grasps (the /instruction pipeline) and goals of
the PickObject action on /crog/pick (crog_ros/nodes/pick_action.py), which ground their
instruction through the perception node's /crog/ground service.
"""
from __future__ import annotations

import json
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Bool, Float64, Float64MultiArray
from visualization_msgs.msg import Marker, MarkerArray

from crog_msgs.msg import ReferringGrasp, TaskStatus
from crog_ros.camera import look_at
from crog_ros.nodes.common import (
    COMMAND_QOS,
    EVENT_QOS,
    LATCHED_QOS,
    RELIABLE_QOS,
    SENSOR_QOS,
    Diagnostics,
    DroppedInputs,
    Param,
    RequestWorker,
    declare_parameters,
    run_node,
    status_msg,
)
from crog_ros.nodes.convert import (
    ImageError,
    camera_from_info,
    depth_from_msg,
    grasps_from_msgs,
    mask_from_msg,
    pose_msg,
    pose_stamped_msg,
    stamp_to_sec,
)
from crog_ros.nodes.lockstep import EXECUTOR, StepClient
from crog_ros.nodes.pick_action import PickActionServer
from crog_ros.robot import ur5e
from crog_ros.robot.execute import ExecutionConfig, ExecutionRecord, execute
from crog_ros.robot.grasp_check import GraspCheckConfig
from crog_ros.robot.grasp_pose import GripperGeometry
from crog_ros.robot.kinematics import ArmKinematics
from crog_ros.robot.pick_place import PickPlaceConfig
from crog_ros.robot.place_check import ContainerView, PlaceCheckConfig
from crog_ros.robot.target_mask import MaskCompletionConfig
from crog_ros.robot.task import ARM_CHOICES, TaskError, pick_with_retries, plan_task
from crog_ros.robot.trajectory import JointLimits, StreamTiming
from crog_ros.sim.world import TIME_STEP, load_world_config, place_camera_pose
from crog_ros.sync import FrameBuffer, NoFrameError
from crog_ros.transforms import matrix_to_pose7, pose7_to_matrix


def _defaults() -> dict[str, Param]:
    """Parameters; defaults from sim/world.yaml and the UR5e facts (ur5e.py). The README's
    parameter table and config/crog.yaml mirror this (tests/test_parameters.py)."""
    cell = load_world_config()
    cam = cell["camera"]
    T_cam = look_at(cam["eye"], cam["target"], cam["up"])
    grip = GripperGeometry()
    out = {
        "camera_extrinsics": Param(matrix_to_pose7(T_cam),
                                   "world <- camera optical frame [x y z qx qy qz qw]"),
        "arm": Param("auto", "left, right or auto (the arm with the better feasible plan)"),
        "arms": Param(["left", "right"], "arms this executor drives"),
        "gripper_stroke": Param(grip.stroke, "m, max opening", 0.0, 1.0),
        "finger_depth": Param(grip.finger_depth, "m, fingertips below the object's top at the "
                              "grasp", 0.0, 0.5),
        "table_clearance": Param(grip.table_clearance, "m, fingertips never lower than the "
                                 "table + this at the grasp", 0.0, 0.5),
        "width_tolerance": Param(grip.width_tolerance, "m, a grasp rectangle may be this much "
                                 "wider than the stroke (its object still fits)", 0.0, 0.5),
        "tcp_offset": Param(grip.tcp_offset, "m, tool0 -> fingertip centre along tool0 z",
                            0.0, 1.0),
        "min_pregrasp_opening": Param(grip.min_pregrasp_opening,
                                      "m, the gripper opens at least this much before "
                                      "descending (default: fully; else grasp width + 2 cm)",
                                      0.0, 1.0),
        "approach_height": Param(PickPlaceConfig.approach_height, "m, pre-grasp above the grasp",
                                 0.0, 1.0),
        "lift_height": Param(PickPlaceConfig.lift_height, "m, lift above the grasp", 0.0, 1.0),
        "speed_scaling": Param(1.0, "0..1, scales joint velocity limits", 0.01, 1.0),
        "max_velocity": Param(ur5e.MAX_VELOCITY, "rad/s, every joint", 0.01, ur5e.MAX_VELOCITY),
        "max_acceleration": Param(ur5e.DEFAULT_ACCELERATION, "rad/s^2", 0.01, 1000.0),
        "max_jerk": Param(ur5e.DEFAULT_JERK, "rad/s^3", 0.01, 100000.0),
        "control_rate": Param(ur5e.CONTROL_RATE_HZ, "Hz, setpoint stream rate (125 or 500)",
                              1.0, 1000.0),
        "busy_policy": Param("queue", "queue or refuse requests (topic and action goals) that "
                             "arrive during a task"),
        "queue_size": Param(4, "requests waiting when busy_policy is queue", 1, 1000),
        "joint_state_timeout": Param(0.5, "s; older joint states are stale", 0.0, 60.0),
        "sync_tolerance": Param(0.05, "s between the grasp's frame and the depth frame",
                                0.0, 10.0),
        "max_grasps": Param(5, "ranked grasps tried before giving up", 1, 100),
        "grasp_attempts": Param(2, "picks tried per request: after a blocked descent or an "
                                "empty close the arm retreats and tries the next different "
                                "ranked grasp", 1, 10),
        "frame_buffer": Param(30, "depth frames and masks kept to match a request's frame",
                              1, 1000),
        "input_wait": Param(2.0, "s (wall) a request waits for its camera_info/depth to arrive",
                            0.0, 60.0),
        "goal_tolerance": Param(0.01, "rad; a segment is done when every joint is this close "
                                "to its last setpoint (the gripper acts only then)", 0.0001, 1.0),
        "settle_timeout": Param(3.0, "s (node clock) to reach a segment's goal before failing",
                                0.1, 600.0),
        "ground_service": Param("/crog/ground", "crog_msgs/srv/Ground service that grounds a "
                                "PickObject goal's instruction (the perception node)"),
        "ground_timeout": Param(10.0, "s (wall) a PickObject goal waits for its grounding",
                                0.1, 600.0),
        "feedback_rate": Param(4.0, "Hz (wall) of PickObject feedback while a goal is active",
                               2.0, 100.0),
        "grasp_check": Param(True, "check every grasp in 3D against the depth image and the "
                             "mask before planning (finger footprints, closing line, stroke)"),
        "min_candidates": Param(GraspCheckConfig.min_candidates,
                                "fewer feasible network grasps than this: add geometric grasps "
                                "generated from the mask and depth", 0, 100),
        "quality_weight": Param(GraspCheckConfig.quality_weight, "0..1; candidates ranked by "
                                "this share of network quality plus the rest of the geometric "
                                "score", 0.0, 1.0),
        "grasp_depth_share": Param(GraspCheckConfig.depth_share, "fingertips this share of the "
                                   "target's height below its top (at most finger_depth)",
                                   0.0, 1.0),
        "max_top_slope": Param(GraspCheckConfig.max_top_slope_deg, "deg; a target whose top "
                               "rises more steeply than this along the closing line (tilted on "
                               "a neighbour) is not grasped along it (0: not checked)",
                               0.0, 90.0),
        "occlusion_margin": Param(GraspCheckConfig.occlusion_margin, "m; a finger does not go "
                                  "down where a neighbour nearer the camera by more than this "
                                  "hid the view (0: unseen space counts as table)", 0.0, 0.5),
        "palm_margin": Param(GraspCheckConfig.palm_margin, "m; the gripper's palm and coupling "
                             "stay this far above everything under them at the grasp (the "
                             "fingers stop higher when they still reach half-way down the "
                             "target; < 0: not checked)", -1.0, 0.5),
        "complete_mask": Param(True, "when no grasp passes the 3D check on the mask as given, "
                               "complete it with the depth surfaces it mostly covers and check "
                               "again (a mask short of its object)"),
        "place_check": Param(True, "after the release and the retreat, look into the container "
                             "(/place_camera/depth/image_raw): SUCCEEDED only when the object "
                             "is seen there, else FAILED place:"),
        "place_camera_extrinsics": Param(
            matrix_to_pose7(place_camera_pose(cell)) if cell.get("place_camera")
            else [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
            "world <- place camera optical frame [x y z qx qy qz qw]"),
        "lockstep": Param(False, "the arm node runs with lockstep:=true: execution advances the "
                          "simulation itself, step by step (/sim/step)"),
        "place_timeout": Param(PlaceCheckConfig.timeout, "s (node clock) to wait for a place "
                               "camera frame after the retreat", 0.1, 60.0),
    }
    for arm, a in cell["arms"].items():
        out[f"{arm}_base_pose"] = Param([*a["base_xyz"], float(a["base_yaw"])],
                                        f"world pose of {arm}_base_link [x y z yaw]")
        out[f"{arm}_container"] = Param(list(a["container_xyz"]),
                                        f"{arm} container bottom centre [x y z]")
    return out


class GraspExecutorNode(Node):
    def __init__(self):
        super().__init__("grasp_executor")
        self.defaults = _defaults()
        p = self.params = declare_parameters(self, self.defaults)
        if p["arm"] not in ARM_CHOICES:
            raise ValueError(f"parameter arm must be one of {ARM_CHOICES}, got '{p['arm']}'")
        if p["busy_policy"] not in ("queue", "refuse"):
            raise ValueError("parameter busy_policy must be queue or refuse")
        self.arms = list(p["arms"])
        self.T_world_cam = pose7_to_matrix(p["camera_extrinsics"])
        rate = float(p["control_rate"])
        if rate <= 0:
            raise ValueError("control_rate must be > 0")
        limits = JointLimits(velocity=np.full(6, float(p["max_velocity"])),
                             acceleration=np.full(6, float(p["max_acceleration"])),
                             jerk=np.full(6, float(p["max_jerk"])))
        gripper = GripperGeometry(stroke=float(p["gripper_stroke"]),
                                  finger_depth=float(p["finger_depth"]),
                                  table_clearance=float(p["table_clearance"]),
                                  width_tolerance=float(p["width_tolerance"]),
                                  tcp_offset=float(p["tcp_offset"]),
                                  min_pregrasp_opening=float(p["min_pregrasp_opening"]))
        self.config = PickPlaceConfig(
            approach_height=float(p["approach_height"]), lift_height=float(p["lift_height"]),
            limits=limits, dt=1.0 / rate, speed_scaling=float(p["speed_scaling"]), gripper=gripper,
            base_poses={a: ur5e.pose_to_matrix(p[f"{a}_base_pose"][:3], p[f"{a}_base_pose"][3])
                        for a in self.arms},
            containers={a: np.asarray(p[f"{a}_container"], float) for a in self.arms},
            check=GraspCheckConfig(enabled=bool(p["grasp_check"]),
                                   min_candidates=int(p["min_candidates"]),
                                   quality_weight=float(p["quality_weight"]),
                                   depth_share=float(p["grasp_depth_share"]),
                                   max_top_slope_deg=float(p["max_top_slope"]),
                                   occlusion_margin=float(p["occlusion_margin"]),
                                   palm_margin=float(p["palm_margin"])),
            mask_completion=MaskCompletionConfig(enabled=bool(p["complete_mask"])))
        self.kins = {a: ArmKinematics(ur5e.urdf_path(a), ur5e.arm_prefix(a), tip="tool0")
                     for a in self.arms}

        self._lock = threading.Lock()
        self.camera = None
        self._depth = FrameBuffer("depth frame", int(p["frame_buffer"]))
        self._masks = FrameBuffer("mask", int(p["frame_buffer"]))
        self.inputs = DroppedInputs(self.get_logger())
        self._joints: dict[str, tuple[float, float]] = {}  # name -> (position, sim time)
        self._stopped = {a: False for a in self.arms}
        self.execution = ExecutionConfig(
            goal_tolerance=float(p["goal_tolerance"]), settle_timeout=float(p["settle_timeout"]),
            place=PlaceCheckConfig(enabled=bool(p["place_check"]),
                                   timeout=float(p["place_timeout"])))
        self.T_world_place = pose7_to_matrix(p["place_camera_extrinsics"])
        self.place_camera = None
        self._place = FrameBuffer("place camera frame", 8)
        self.stepper = (StepClient(self, EXECUTOR, MutuallyExclusiveCallbackGroup())
                        if p["lockstep"] else None)
        self._io = _DdsArmIO(self)
        self._cancel = threading.Event()  # the running request's goal was canceled
        self._running: ReferringGrasp | None = None
        # the running request's execution record per arm (its step, for diagnostics)
        self._records: dict[str, ExecutionRecord] = {}
        self._last_failure = ""
        self.worker = RequestWorker("executor", self._run_request, self._fail,
                                    queue_size=int(p["queue_size"]),
                                    refuse_when_busy=p["busy_policy"] == "refuse",
                                    expected=(TaskError,))
        self._halt = self.worker.halt

        io = MutuallyExclusiveCallbackGroup()
        self.create_subscription(Image, "/camera/depth/image_raw", self._on_depth, SENSOR_QOS,
                                 callback_group=io)
        self.create_subscription(CameraInfo, "/camera/color/camera_info", self._on_info,
                                 SENSOR_QOS, callback_group=io)
        self.create_subscription(Image, "/crog/mask", self._on_mask, RELIABLE_QOS,
                                 callback_group=io)
        self.create_subscription(Image, "/place_camera/depth/image_raw", self._on_place,
                                 SENSOR_QOS, callback_group=io)
        self.create_subscription(CameraInfo, "/place_camera/depth/camera_info",
                                 self._on_place_info, SENSOR_QOS, callback_group=io)
        # joint states come at >= 125 Hz: their own group, so they never delay camera frames
        self.create_subscription(JointState, "/joint_states", self._on_joints, SENSOR_QOS,
                                 callback_group=MutuallyExclusiveCallbackGroup())
        # requests in arrival order (queued FIFO): never on a reentrant group
        self.create_subscription(ReferringGrasp, "/crog/grasps", self._on_request, EVENT_QOS,
                                 callback_group=MutuallyExclusiveCallbackGroup())
        for arm in self.arms:
            self.create_subscription(Bool, f"/{arm}/protective_stop",
                                     lambda m, a=arm: self._stopped.__setitem__(a, bool(m.data)),
                                     LATCHED_QOS, callback_group=io)
        self.status_pub = self.create_publisher(TaskStatus, "/crog/status", EVENT_QOS)
        self.pose_pub = self.create_publisher(PoseStamped, "/crog/grasp_pose", RELIABLE_QOS)
        self.marker_pub = self.create_publisher(MarkerArray, "/crog/grasp_markers", RELIABLE_QOS)
        self.cmd_pubs = {a: self.create_publisher(
            Float64MultiArray, f"/{a}/forward_position_controller/commands", COMMAND_QOS)
            for a in self.arms}
        self.grip_pubs = {a: self.create_publisher(Float64, f"/{a}/gripper/command", RELIABLE_QOS)
                          for a in self.arms}
        self._timing = StreamTiming(rate)
        self.pick = PickActionServer(self)
        self.diagnostics = Diagnostics(self, self._diagnose)
        self.get_logger().info(f"grasp_executor ready: arms {self.arms}, arm choice {p['arm']}, "
                               f"{rate:.0f} Hz stream")

    # -- inputs ---------------------------------------------------------------------------
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _store_depth(self, buffer, what: str, msg):
        try:
            buffer.add(stamp_to_sec(msg.header.stamp), depth_from_msg(msg))
            self.inputs.ok(what)
        except ImageError as err:
            self.inputs.dropped(what, err)

    def _on_depth(self, msg):
        self._store_depth(self._depth, "depth frame", msg)

    def _on_place(self, msg):
        self._store_depth(self._place, "place camera frame", msg)

    def _on_place_info(self, msg):
        try:
            self.place_camera = camera_from_info(msg)
        except ValueError as err:
            self.inputs.dropped("place camera_info", err)

    def _on_mask(self, msg):
        try:
            self.add_mask(msg)
        except ImageError as err:
            self.inputs.dropped("mask", err)

    def add_mask(self, msg: Image) -> None:
        """The target mask of a request's frame (from /crog/mask or a grounding response)."""
        self._masks.add(stamp_to_sec(msg.header.stamp), mask_from_msg(msg))
        self.inputs.ok("mask")

    def _on_info(self, msg):
        try:
            self.camera = camera_from_info(msg)
            self.inputs.ok("camera_info")
        except ValueError as err:
            self.inputs.dropped("camera_info", err)

    def _on_joints(self, msg):
        now = self._now()
        with self._lock:
            for name, pos in zip(msg.name, msg.position, strict=False):
                self._joints[name] = (float(pos), now)

    def _status(self, req, phase, reason="", arm=""):
        self.publish_status(req.request_id, req.instruction, phase, reason, arm)
        self.pick.on_status(req.request_id, phase, reason)

    def publish_status(self, request_id: str, instruction: str, phase: int, reason: str = "",
                       arm: str = "") -> None:
        """/crog/status, and a failure remembered for /diagnostics; the worker's requests and
        the action server's goals before the worker has them both come through here."""
        self.status_pub.publish(status_msg(self, request_id, instruction, phase, reason, arm))
        if phase == TaskStatus.FAILED:
            self._last_failure = f"{request_id}: {reason}"
            self.get_logger().warn(f"{request_id} '{instruction}': {reason}")

    def _fail(self, req, reason):
        self._status(req, TaskStatus.FAILED, reason)

    def _on_request(self, req: ReferringGrasp):
        self.worker.submit(req)

    def submit(self, req: ReferringGrasp) -> bool:
        """Queue a request (the action's way in); False when refused (its FAILED is out)."""
        return self.worker.submit(req)

    def cancel(self, request_id: str) -> None:
        """Stop the request: take it out of the queue, or stop the arm safely if it runs."""
        for req in self.worker.remove(lambda r: r.request_id == request_id):
            self._fail(req, "canceled: before it started")
        running = self._running
        if running is not None and running.request_id == request_id:
            self._cancel.set()

    # -- the task -------------------------------------------------------------------------
    def _arm_joints(self, arm, names, max_age) -> np.ndarray:
        now = self._now()
        with self._lock:
            got = [self._joints.get(n) for n in names]
        if any(g is None for g in got):
            raise TaskError("arm", f"no joint states for {arm} yet")
        age = now - min(t for _, t in got)
        if age > max_age:
            raise TaskError("arm", f"{arm} joint states are {age:.2f} s old (stale)")
        return np.array([q for q, _ in got])

    def _frame_for(self, frames: FrameBuffer, stamp, tolerance):
        try:
            return frames.nearest(stamp, tolerance).data
        except NoFrameError as err:
            raise TaskError("depth", f"{err} (the grasp's frame){self.inputs.summary()}") from err

    def _run_request(self, req: ReferringGrasp):
        self._cancel.clear()
        self._running = req
        try:
            if self.pick.canceled(req.request_id):
                raise TaskError("canceled", "before it started")
            self._run(req)
        finally:
            self._running = None
            if self.stepper is not None and self._io.pending:
                try:  # the steps the last wait asked for
                    self._io.flush()
                except TaskError as err:
                    self.get_logger().warn(f"lockstep: {err}")

    def _inputs(self, stamp: float):
        """camera_info and the depth frame of the request, waiting briefly for late ones."""
        tol = float(self.params["sync_tolerance"])
        deadline = time.monotonic() + float(self.params["input_wait"])
        while True:
            try:
                if self.camera is None:
                    raise TaskError("depth", "no camera_info received on "
                                    "/camera/color/camera_info" + self.inputs.summary())
                return self.camera, self._frame_for(self._depth, stamp, tol)
            except TaskError:
                if time.monotonic() > deadline or self._halt.is_set():
                    raise
                time.sleep(0.01)

    def _mask_for(self, req: ReferringGrasp, stamp: float):
        """The request's target mask. Perception publishes it just before the request, on its
        own topic, so it may arrive second: a request that has one (mask_area > 0) waits for it
        as for its depth frame, or planning from the rectangles alone would differ."""
        deadline = time.monotonic() + (float(self.params["input_wait"]) if req.mask_area else 0.0)
        while True:
            try:
                return self._frame_for(self._masks, stamp, 1e-6)
            except TaskError:
                if time.monotonic() >= deadline or self._halt.is_set():
                    if req.mask_area:
                        self.get_logger().warn(f"{req.request_id}: its mask did not arrive; "
                                               "planning from the grasp rectangles alone")
                    return None  # the grasp rectangle alone then gives the depth
                time.sleep(0.01)

    def _run(self, req: ReferringGrasp):
        self._status(req, TaskStatus.PLANNING)
        self._io.reset()
        stamp = stamp_to_sec(req.header.stamp)
        camera, depth = self._inputs(stamp)
        mask = self._mask_for(req, stamp)
        max_age = float(self.params["joint_state_timeout"])
        choice = self.pick.arm_for(req.request_id) or self.params["arm"]
        allowed = [a for a in self.arms if not self._stopped[a]]
        if not allowed or (choice != "auto" and choice not in allowed):
            raise TaskError("arm", f"{choice} arm in protective stop")
        grasps = grasps_from_msgs(req.grasps)
        kins = {a: self.kins[a] for a in allowed}

        def plan(tried, q_now):
            task = plan_task(grasps, depth, mask, camera, self.T_world_cam, kins, q_now,
                             self.config, choice, int(self.params["max_grasps"]),
                             tried=tried)
            for reason in task.rejected:
                self.get_logger().info(f"{req.request_id}: rejected {reason}")
            return task

        def run(task, attempt):
            plan = task.plan
            self._publish_grasp(req, task)
            self.get_logger().info(
                f"{req.request_id}: {plan.arm} arm, {task.summary()}, {plan.duration:.1f} s, "
                f"planned in {plan.planning_time * 1e3:.0f} ms (3D checks "
                f"{task.check_time * 1e3:.0f} ms)")
            self._status(req, TaskStatus.EXECUTING, f"{task.summary()} (attempt {attempt})",
                         plan.arm)
            self._timing = StreamTiming(self._timing.rate_hz)  # a fresh record per task
            record = self._records[plan.arm] = ExecutionRecord()
            try:
                execute(plan, self._io, self.config, self.kins[plan.arm],
                        self.config.base_poses[plan.arm], self.execution, record)
            finally:
                if record.recovery:
                    self.get_logger().warn(f"{plan.arm}: {record.recovery}")
                self._log_timing(req)

        def retrying(attempt, err):
            self.get_logger().warn(f"{req.request_id}: attempt {attempt} failed ({err}); "
                                   f"trying the next different grasp")

        task, _ = pick_with_retries(
            plan, run, lambda: self._joints_now(max_age), int(self.params["grasp_attempts"]),
            may_retry=lambda t: not (self._stopped[t.plan.arm] or self._halt.is_set()
                                     or self._cancel.is_set()),
            on_retry=retrying)
        placed = self._records[task.plan.arm].placed
        self._status(req, TaskStatus.SUCCEEDED, "object held to the container, released and "
                     + (f"seen there ({placed})" if placed else
                        "not looked for (place_check is false)"), task.plan.arm)

    def _joints_now(self, max_age: float) -> dict:
        if self.stepper is not None:  # lockstep: where the simulation is now
            state = self._io.flush()
            return {a: state.joints(ur5e.joint_names(ur5e.arm_prefix(a))) for a in self.arms}
        return {a: self._arm_joints(a, ur5e.joint_names(ur5e.arm_prefix(a)), max_age)
                for a in self.arms}

    def _finger_opening(self, prefix) -> float:
        names = [prefix + n for n in ur5e.FINGER_JOINT_NAMES]
        with self._lock:
            vals = [self._joints.get(n, (0.0, 0.0))[0] for n in names]
        # Finger joints are positive when closing, each from 0 (open) to stroke / 2.
        return float(self.config.gripper.stroke - sum(vals))

    def _log_timing(self, req):
        """One line per task: how the setpoints left (bench_executor_stream reads the JSON)."""
        t = self._timing.summary()
        if t:
            self.get_logger().info(f"{req.request_id}: streamed {t['setpoints']} setpoints at "
                                   f"{t['rate_hz']:g} Hz, late p99 {t['late_ms']['p99']:.1f} ms; "
                                   f"stream timing {json.dumps(t, separators=(',', ':'))}")

    def _publish_grasp(self, req, task):
        pose = pose_stamped_msg(task.plan.poses["grasp"], "world", req.header.stamp)
        self.pose_pub.publish(pose)
        self.pick.on_grasp_pose(req.request_id, pose)
        markers = MarkerArray()
        for i, name in enumerate(("grasp", "pregrasp")):
            m = Marker(ns="crog_grasp", id=i, type=Marker.CUBE, action=Marker.ADD)
            m.header = pose.header
            m.pose = pose_msg(task.plan.poses[name])
            m.scale.x, m.scale.y, m.scale.z = task.grasp.opening_m + 0.02, 0.02, 0.06
            m.color.r, m.color.g, m.color.b, m.color.a = (0.1, 0.8, 0.2, 0.8) if i == 0 else \
                (0.9, 0.7, 0.1, 0.5)
            markers.markers.append(m)
        self.marker_pub.publish(markers)

    def _arm_state(self, arm: str) -> str:
        rec = self._records.get(arm)
        running = self._running is not None and rec is not None
        if not running:
            return "idle"
        return f"recovering after '{rec.step}'" if rec.recovering else rec.step or "planning"

    def _diagnose(self):
        values = {f"{a}_state": "protective stop" if self._stopped[a] else self._arm_state(a)
                  for a in self.arms}
        running = self._running
        values.update(running=running.request_id if running else "", waiting=self.worker.waiting,
                      active_goals=self.pick.active(), last_failure=self._last_failure)
        if not self.worker.alive():
            return DiagnosticStatus.ERROR, "executor worker stopped", values
        if any(self._stopped.values()):
            return DiagnosticStatus.WARN, "an arm is in protective stop", values
        return DiagnosticStatus.OK, "executing" if running else "idle", values

    def close(self):
        """Stop the worker: a running pick stops streaming (the arm holds its last setpoint)
        and ends FAILED "arm: executor shutting down"; queued requests end "shutting down"."""
        self.worker.stop(timeout=1.0)
        self.pick.shutdown()


class _DdsArmIO:
    """`robot.execute.ArmIO` over this node's topics: setpoints and gripper commands are
    published, joint states are the latest received, the clock is the node's (sim time in the
    demo), waiting is a short wall sleep while that clock runs on.

    With `lockstep` the simulation only moves when asked (nodes/lockstep.py): waiting steps it,
    and the clock and the joint states are those of the last step's answer, so every decision
    depends on the simulation alone."""

    def __init__(self, node: GraspExecutorNode):
        self.node = node
        self.reset()

    def reset(self) -> None:
        """A new request: ask the simulation where it is before anything else (lockstep)."""
        self.synced = None  # the last step's answer (StepResult)
        self.pending = 0  # steps waited for but not yet asked for

    def flush(self):
        """Lockstep: take the steps waited for, before anything is read or commanded (the
        simulation's course is the same as stepping at once, with one answer per command)."""
        if self.synced is None or self.pending:
            steps, self.pending = self.pending, 0
            try:
                self.synced = self.node.stepper.step(steps, stop=self.halted)
            except TimeoutError as err:
                raise TaskError("arm", str(err)) from err
        return self.synced

    def now(self) -> float:
        if self.node.stepper is not None:
            state = self.synced if self.synced is not None else self.flush()
            return state.time + self.pending * TIME_STEP
        return self.node._now()

    def wait(self, seconds: float) -> None:
        if self.node.stepper is not None:
            self.pending += max(1, round(seconds / TIME_STEP))
            return
        time.sleep(min(max(seconds, 0.0002), 0.002))

    def start_segment(self, arm: str) -> None:
        self.node._timing.start_segment()

    def send_setpoint(self, arm: str, q, due: float) -> None:
        if self.node.stepper is not None:
            self.flush()
            self.node.stepper.sent[(arm, "setpoints")] += 1
        self.node.cmd_pubs[arm].publish(Float64MultiArray(data=[float(v) for v in q]))
        self.node._timing.record(due, self.now(), time.perf_counter())

    def command_gripper(self, arm: str, opening: float) -> None:
        if self.node.stepper is not None:
            self.flush()
            self.node.stepper.sent[(arm, "gripper")] += 1
        self.node.grip_pubs[arm].publish(Float64(data=float(opening)))

    def joint_positions(self, arm: str) -> np.ndarray:
        names = ur5e.joint_names(ur5e.arm_prefix(arm))
        if self.node.stepper is not None:
            return self.flush().joints(names)
        # a lagging state only delays the settle wait (bounded by its timeout); planning is
        # where stale joints are refused
        return self.node._arm_joints(arm, names, self.node.execution.settle_timeout)

    def finger_opening(self, arm: str) -> float:
        if self.node.stepper is not None:
            prefix = ur5e.arm_prefix(arm)
            fingers = self.flush().joints([prefix + n for n in ur5e.FINGER_JOINT_NAMES])
            return float(self.node.config.gripper.stroke - fingers.sum())
        return self.node._finger_opening(ur5e.arm_prefix(arm))

    def stopped(self, arm: str) -> bool:
        return self.node._stopped[arm]

    def halted(self) -> bool:
        return self.node._halt.is_set()

    def canceled(self) -> bool:
        return self.node._cancel.is_set()

    def container_view(self, arm: str, since: float | None, timeout: float):
        """The first place camera frame stamped after `since` (None: the newest), waiting on
        the node clock (and at most `timeout` + 5 s of wall time, should the clock stop)."""
        node = self.node
        t0, wall_end = self.now(), time.monotonic() + timeout + 5.0
        while True:
            frames = sorted(node._place.frames(), key=lambda f: f.stamp)
            if since is not None:
                frames = [f for f in frames if f.stamp > since]
            cam = node.place_camera
            if frames and cam is not None:
                f = frames[-1] if since is None else frames[0]
                return ContainerView(f.data, cam, node.T_world_place, f.stamp)
            if (self.now() - t0 > timeout or time.monotonic() > wall_end or self.halted()
                    or since is None):
                return None
            if node.stepper is not None and not self.flush().last_frame > since:
                self.wait(0.05)  # no frame rendered since: step on towards the next one
            else:
                time.sleep(0.01)  # rendered (or real time runs on): wait for it to arrive


def main(args=None):
    return run_node(GraspExecutorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
