"""`ros2 run crog_ros arm`: PyBullet stand-in for the UR driver of both arms, grippers and camera.

Interfaces mirror the Universal Robots ROS 2 driver / ros2_control as far as the installable
message packages allow (see README). One simulation thread owns PyBullet: it applies queued
commands, steps physics at 240 Hz, and publishes /clock, /joint_states and the camera. ROS
callbacks only validate and queue work for it, so no PyBullet call ever races another.
A second, fixed depth camera looks into the containers (/place_camera/depth/*, world.yaml
`place_camera`): the executor checks there that a released object landed in its container.
/joint_states and the camera go out reliable keep-last like the real drivers (DRIVER_QOS);
/robot_description (latched) carries the URDF of both arms and grippers as loaded here.
"""
from __future__ import annotations

import queue
import threading
import time
import xml.etree.ElementTree as ET
from concurrent.futures import Future

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Bool, Float64, Float64MultiArray, Header, String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from crog_msgs.msg import SceneObject as SceneObjectMsg
from crog_msgs.srv import GetObjectPoses, ResetScene
from crog_ros.nodes.common import (
    COMMAND_QOS,
    DRIVER_QOS,
    LATCHED_QOS,
    RELIABLE_QOS,
    Diagnostics,
    Param,
    declare_parameters,
    run_node,
)
from crog_ros.nodes.convert import camera_info_msg, image_msg, pose7_msg, sec_to_stamp
from crog_ros.nodes.lockstep import DONE_TOPIC, HEARTBEAT, STEP_TOPIC, StepRequest, done_msg
from crog_ros.robot import ur5e
from crog_ros.sim.catalog import Catalog
from crog_ros.sim.robot import SimArmConfig, SimRobot
from crog_ros.sim.scene import SceneBuilder, SceneRequest
from crog_ros.sim.world import (
    LOOK_STREAM,
    PLACE_STREAM,
    TIME_STEP,
    World,
    mounted_camera_pose,
    still_frame_noise,
)
from crog_ros.transforms import matrix_to_pose7

PARAMETERS = {
    # the README's parameter table and config/crog.yaml mirror this (tests/test_parameters.py)
    "real_time_factor": Param(1.0, "sim seconds per wall second; 0 = as fast as possible",
                              0.0, 100.0),
    "max_catch_up": Param(0.02, "s behind real time the simulation may fall (a camera render, "
                          "a reset) before it drops the debt instead of stepping faster than "
                          "real time: a burst of fast steps outruns the streamed setpoints",
                          0.0, 10.0),
    "camera_rate": Param(5.0, "Hz (sim time) of colour + depth + camera_info", 0.1, 240.0),
    "joint_state_rate": Param(240.0, "Hz (sim time) of /joint_states, at most the physics rate",
                              1.0, 240.0),
    "publish_clock": Param(True, "publish /clock so other nodes can run with use_sim_time"),
    "control_rate": Param(125.0, "Hz of the streamed setpoints (the executor's control_rate): "
                          "each is interpolated over one period and checked against the "
                          "velocity limit", 1.0, 1000.0),
    "stream_buffer": Param(3.0, "command periods (+ one physics step) the arm replays the "
                           "streamed setpoints late: a point later than that finds the jitter "
                           "buffer dry and the arm stops until it comes (counted in "
                           "/diagnostics as <arm>_stream_underruns)", 0.0, 100.0),
    "world_config": Param("", "cell description; empty = the shipped sim/world.yaml"),
    "initial_scene_seed": Param(0, "scene built at start-up; -1 = empty table", -1, 2**31 - 1),
    "initial_scene_objects": Param(8, "objects of the start-up scene", 1, 15),
    "catalog": Param("", "user object catalog (YAML) merged on top of the shipped "
                     "sim/catalog.yaml; empty = the shipped one only (docs/your_objects.md)"),
    "clean": Param(False, "a tidy world: nominal camera and light, ideal colour and depth "
                   "(no sim/world.yaml variation or sensor noise)"),
    "lockstep": Param(False, "step the simulation only on /sim/step requests (nodes/lockstep.py): "
                      "the executor and the demo advance it, a rerun of a seed is the same run; "
                      "sensor noise is then frozen per scene"),
    "camera_pose_seed": Param(-1, "camera mount: -1 = the nominal pose of sim/world.yaml, else a "
                              "pose jittered within variation.camera by this seed (published "
                              "on /sim/camera_pose; give it to the executor as "
                              "camera_extrinsics); clean keeps the nominal pose", -1,
                              2**31 - 1),
}
ROBOT_NAME = "crog_dual_ur5e"


def robot_description(world_config: dict, urdf_paths: dict) -> str:
    """One URDF of every arm + gripper as the sim loads them: each arm's URDF (prefixed links
    and joints) under a common `world` link, fixed at its world.yaml base pose. Materials of the
    same name are kept once (URDF parsers refuse duplicates)."""
    robot = ET.Element("robot", name=ROBOT_NAME)
    ET.SubElement(robot, "link", name="world")
    materials = set()
    for arm, path in urdf_paths.items():
        source = ET.parse(path).getroot()
        base = world_config["arms"][arm]
        root = ur5e.arm_prefix(arm) + "base_link"
        joint = ET.SubElement(robot, "joint", name=f"world-{root}", type="fixed")
        ET.SubElement(joint, "parent", link="world")
        ET.SubElement(joint, "child", link=root)
        ET.SubElement(joint, "origin", xyz=" ".join(str(float(v)) for v in base["base_xyz"]),
                      rpy=f"0 0 {float(base['base_yaw'])}")
        for element in source:
            if element.tag == "material":
                if element.get("name") in materials:
                    continue
                materials.add(element.get("name"))
            robot.append(element)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode")


def _scene_object_msg(obj, pose=None, aabb=None) -> SceneObjectMsg:
    """Ground truth of one object; pose/aabb default to those recorded when the scene settled."""
    lo, hi = aabb if aabb is not None else obj.aabb
    m = SceneObjectMsg(uid=int(obj.uid), label=obj.label, category=obj.category,
                       instance=obj.instance, color=obj.color, attribute=obj.attribute,
                       shape=obj.shape, size=[float(s) for s in obj.size],
                       aabb_min=[float(v) for v in lo], aabb_max=[float(v) for v in hi])
    m.pose = pose7_msg(pose if pose is not None else obj.pose)
    return m


class ArmNode(Node):
    def __init__(self):
        super().__init__("arm", parameter_overrides=[Parameter("use_sim_time", value=False)])
        p = self.params = declare_parameters(self, PARAMETERS)
        self.world = World(p["world_config"] or None, clean=bool(p["clean"]))
        if not self.world.clean:
            self.world.set_camera_pose(mounted_camera_pose(self.world.config,
                                                           int(p["camera_pose_seed"])))
        self.lockstep = bool(p["lockstep"])
        self._look_seed = 0
        self._last_frame = -1.0  # stamp of the newest camera frame
        self._camera_msgs: tuple = ()
        self._noise = self._new_look(0)
        self.robot = SimRobot.create(
            self.world, config=SimArmConfig(command_period=1.0 / float(p["control_rate"]),
                                            stream_buffer=float(p["stream_buffer"])))
        self.builder = SceneBuilder(self.world, Catalog.load(user=p["catalog"] or None))
        self.scene = None
        if int(p["initial_scene_seed"]) >= 0:
            self.scene = self.builder.build(SceneRequest(seed=int(p["initial_scene_seed"]),
                                                         num_objects=int(p["initial_scene_objects"])))
            self._noise = self._new_look(int(p["initial_scene_seed"]))
        self._work: queue.Queue = queue.Queue()
        self._steps: queue.Queue = queue.Queue()  # lockstep requests, in arrival order
        self._received = {(a, k): 0 for a in ur5e.ARMS for k in ("setpoints", "gripper")}
        self._stop = threading.Event()
        self._stopped_published = {}
        self._stop_count = {arm: 0 for arm in self.robot.arms}
        self._underruns_logged: dict[str, int] = {}
        self._rtf = (time.monotonic(), self.robot.time, None)  # wall, sim, last measured factor

        # Commands must reach the sim thread in arrival order: under a multi-threaded executor
        # (run_node spins single-threaded; a component container may not) a reentrant group
        # could reorder a burst of setpoints, which looks like a jump and trips the protective
        # stop. Services block on the sim thread, so they get their own group.
        commands, group = MutuallyExclusiveCallbackGroup(), ReentrantCallbackGroup()
        self.clock_pub = self.create_publisher(Clock, "/clock", 10)
        self.js_pub = self.create_publisher(JointState, "/joint_states", DRIVER_QOS)
        self.rgb_pub = self.create_publisher(Image, "/camera/color/image_raw", DRIVER_QOS)
        self.depth_pub = self.create_publisher(Image, "/camera/depth/image_raw", DRIVER_QOS)
        self.info_pub = self.create_publisher(CameraInfo, "/camera/color/camera_info", DRIVER_QOS)
        # the fixed depth camera over the containers (world.yaml place_camera), same rate
        self.place_pubs = None
        if self.world.place_camera is not None:
            self.place_pubs = (
                self.create_publisher(Image, "/place_camera/depth/image_raw", DRIVER_QOS),
                self.create_publisher(CameraInfo, "/place_camera/depth/camera_info", DRIVER_QOS))
        self.description_pub = self.create_publisher(String, "/robot_description", LATCHED_QOS)
        self.description_pub.publish(String(data=robot_description(
            self.world.config, {arm: ur5e.urdf_path(arm) for arm in self.robot.arms})))
        self.stop_pubs, self.scale_pubs = {}, {}
        for arm in self.robot.arms:
            self.create_subscription(Float64MultiArray,
                                     f"/{arm}/forward_position_controller/commands",
                                     lambda m, a=arm: self._on_command(a, m), COMMAND_QOS,
                                     callback_group=commands)
            self.create_subscription(JointTrajectory,
                                     f"/{arm}/scaled_joint_trajectory_controller/joint_trajectory",
                                     lambda m, a=arm: self._on_trajectory(a, m), RELIABLE_QOS,
                                     callback_group=commands)
            self.create_subscription(Float64, f"/{arm}/gripper/command",
                                     lambda m, a=arm: self._on_gripper(a, m), RELIABLE_QOS,
                                     callback_group=commands)
            self.create_service(Trigger, f"/{arm}/dashboard_client/unlock_protective_stop",
                                lambda req, res, a=arm: self._on_unlock(a, res),
                                callback_group=group)
            self.stop_pubs[arm] = self.create_publisher(Bool, f"/{arm}/protective_stop",
                                                        LATCHED_QOS)
            self.scale_pubs[arm] = self.create_publisher(
                Float64, f"/{arm}/speed_scaling_state_broadcaster/speed_scaling", 10)
        self.camera_pose_pub = self.create_publisher(PoseStamped, "/sim/camera_pose",
                                                     LATCHED_QOS)
        if self.lockstep:
            self.create_subscription(Float64MultiArray, STEP_TOPIC, self._on_step, COMMAND_QOS,
                                     callback_group=commands)
            self.done_pub = self.create_publisher(JointState, DONE_TOPIC, COMMAND_QOS)
        self._publish_camera_pose()
        self.create_service(ResetScene, "/sim/reset_scene", self._on_reset, callback_group=group)
        self.create_service(GetObjectPoses, "/sim/get_object_poses", self._on_poses,
                            callback_group=group)
        self._thread = threading.Thread(target=self._loop, name="sim", daemon=True)
        self._thread.start()
        self.diagnostics = Diagnostics(self, self._diagnose)
        n = len(self.scene.objects) if self.scene else 0
        self.get_logger().info(f"arm node ready: arms {list(self.robot.arms)}, {n} objects, "
                               f"real-time factor {p['real_time_factor']}")

    # -- callbacks: validate, then queue for the sim thread ---------------------------------
    def _call(self, fn, timeout: float = 60.0):
        """Run fn in the sim thread and wait for its result."""
        fut: Future = Future()
        self._work.put((fn, fut))
        return fut.result(timeout=timeout)

    def _reject(self, arm, what, reason):
        self.get_logger().warn(f"{arm}: {what} rejected: {reason}", throttle_duration_sec=1.0)

    def _on_step(self, msg):
        try:
            self._steps.put(StepRequest.from_msg(msg))
        except ValueError as err:
            self.get_logger().warn(f"step request refused: {err}")

    def _on_command(self, arm, msg):
        self._received[(arm, "setpoints")] = self._received.get((arm, "setpoints"), 0) + 1

        def apply():
            ok, reason = self.robot.arms[arm].command_positions(list(msg.data))
            if not ok:
                self._reject(arm, "position command", reason)
        self._work.put((apply, None))

    def _on_trajectory(self, arm, msg: JointTrajectory):
        names = list(self.robot.arms[arm].joint_names)
        if sorted(msg.joint_names) != sorted(names):
            unknown = sorted(set(msg.joint_names) - set(names))
            missing = sorted(set(names) - set(msg.joint_names))
            self._reject(arm, "trajectory", f"joints must be exactly {names} "
                         f"(unknown {unknown}, missing {missing})")
            return
        order = [list(msg.joint_names).index(n) for n in names]
        try:
            points = [[pt.positions[i] for i in order] for pt in msg.points]
        except IndexError:
            self._reject(arm, "trajectory", "a point has fewer positions than joints")
            return
        times = [pt.time_from_start.sec + pt.time_from_start.nanosec * 1e-9 for pt in msg.points]

        def apply():
            ok, reason = self.robot.arms[arm].follow_trajectory(points, times)
            if not ok:
                self._reject(arm, "trajectory", reason)
        self._work.put((apply, None))

    def _on_gripper(self, arm, msg):
        self._received[(arm, "gripper")] = self._received.get((arm, "gripper"), 0) + 1

        def apply():
            ok, reason = self.robot.arms[arm].command_gripper(msg.data)
            if not ok:
                self._reject(arm, "gripper command", reason)
        self._work.put((apply, None))

    def _on_unlock(self, arm, res):
        def apply():
            was = self.robot.arms[arm].protective_stop
            self.robot.arms[arm].reset_protective_stop()
            return was
        was = self._call(apply)
        res.success = True
        res.message = "protective stop released" if was else "no protective stop was active"
        return res

    def _on_reset(self, req, res):
        request = SceneRequest(seed=int(req.seed), num_objects=int(req.num_objects),
                               mode=req.mode or "cluttered", categories=list(req.categories),
                               distractors=int(req.distractors),
                               target_room=float(req.target_room))

        def apply():
            for arm in self.robot.arms.values():
                arm.reset_protective_stop()
                arm.reset_joints(ur5e.HOME)
                arm.command_gripper(arm.stroke)
            self.scene = self.builder.build(request)
            self._noise = self._new_look(request.seed)
            self._publish_camera()
            return self.scene
        try:
            scene = self._call(apply)
        except ValueError as err:
            res.success, res.message = False, str(err)
            self.get_logger().warn(f"scene request refused: {err}")
            return res
        res.success = True
        res.message = f"{len(scene.objects)} objects" + (
            f", {len(scene.removed)} fell off: {scene.removed}" if scene.removed else "")
        res.objects = [_scene_object_msg(o) for o in scene.objects]
        return res

    def _on_poses(self, req, res):
        import pybullet as pb

        def apply():
            if self.scene is None:
                return [], None
            poses = []
            for o in self.scene.objects:
                cid = self.world.client
                pos, orn = pb.getBasePositionAndOrientation(o.body_id, physicsClientId=cid)
                poses.append((o, (*pos, *orn), pb.getAABB(o.body_id, physicsClientId=cid)))
            seg = None
            if req.with_segmentation:
                _, _, raw = self.world.render()
                seg = np.zeros(raw.shape, np.int32)
                for o in self.scene.objects:
                    seg[raw == o.body_id] = o.uid
            return poses, seg
        poses, seg = self._call(apply)
        res.objects = [_scene_object_msg(o, pose, aabb) for o, pose, aabb in poses]
        if seg is not None:
            res.segmentation = image_msg(seg, "32SC1", self._header())
        return res

    # -- the simulation thread ----------------------------------------------------------------
    def _header(self) -> Header:
        return Header(stamp=sec_to_stamp(self.robot.time), frame_id=self.world.frame_id)

    def _new_look(self, seed: int) -> np.random.Generator:
        """Light and table of the scene `seed` (the camera stays on its mount); returns the
        stream its frames draw sensor noise from, so a scene's k-th frame is reproducible."""
        rng = np.random.default_rng(np.random.SeedSequence([seed, LOOK_STREAM]))
        self.world.vary(rng, keep_camera=True)
        self._place_noise = np.random.default_rng(np.random.SeedSequence([seed, PLACE_STREAM]))
        self._look_seed = int(seed)
        return rng

    def _frame_noise(self) -> tuple[np.random.Generator, np.random.Generator]:
        """(scene camera, place camera) noise of the next frame: the scene's streams, or in
        lockstep the same draws for every frame of a scene (a still scene gives identical
        frames, so which one a node answers on cannot matter)."""
        if not self.lockstep:
            return self._noise, self._place_noise
        return tuple(still_frame_noise(self._look_seed, s) for s in (LOOK_STREAM, PLACE_STREAM))

    def _publish_camera_pose(self):
        """The true camera pose (world <- optical frame): what the executor's
        camera_extrinsics must be."""
        x, y, z, qx, qy, qz, qw = matrix_to_pose7(self.world.T_world_cam)
        msg = PoseStamped()
        msg.header = Header(stamp=sec_to_stamp(self.robot.time), frame_id="world")
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = x, y, z
        o = msg.pose.orientation
        o.x, o.y, o.z, o.w = qx, qy, qz, qw
        self.camera_pose_pub.publish(msg)

    def _publish_camera(self):
        noise, place_noise = self._frame_noise()
        rgb, depth, _ = self.world.render()
        rgb, depth = self.world.sense(rgb, depth, noise)
        header = self._header()
        msgs = [(self.rgb_pub, image_msg(rgb, "rgb8", header)),
                (self.depth_pub, image_msg(depth.astype(np.float32), "32FC1", header)),
                (self.info_pub, camera_info_msg(self.world.camera, header))]
        if self.place_pubs is not None:
            place = self.world.render_place(place_noise)
            header = Header(stamp=header.stamp,
                            frame_id=self.world.config["place_camera"].get("frame_id", ""))
            msgs += [(self.place_pubs[0], image_msg(place, "32FC1", header)),
                     (self.place_pubs[1], camera_info_msg(self.world.place_camera, header))]
        for pub, msg in msgs:
            pub.publish(msg)
        self._camera_msgs, self._last_frame = tuple(msgs), self.robot.time

    def _publish_state(self):
        names, q, v = self.robot.joint_state()
        js = JointState(header=Header(stamp=sec_to_stamp(self.robot.time)), name=names,
                        position=q.tolist(), velocity=v.tolist())
        self.js_pub.publish(js)

    def _publish_safety(self):
        for name, arm in self.robot.arms.items():
            if self._stopped_published.get(name) != arm.protective_stop:
                self._stopped_published[name] = arm.protective_stop
                self.stop_pubs[name].publish(Bool(data=arm.protective_stop))
                if arm.protective_stop:
                    self._stop_count[name] += 1
                    self.get_logger().error(f"{name}: PROTECTIVE STOP: {arm.stop_reason}")
            self.scale_pubs[name].publish(Float64(data=arm.speed_scaling))

    def _drain(self):
        while True:
            try:
                fn, fut = self._work.get_nowait()
            except queue.Empty:
                return
            try:
                result = fn()
                if fut is not None:
                    fut.set_result(result)
            except Exception as err:  # noqa: BLE001 - report to the caller, keep simulating
                if fut is not None:
                    fut.set_exception(err)
                else:
                    self.get_logger().error(f"sim command failed: {err!r}")

    def _loop(self):
        try:
            self._simulate()
        except Exception as err:  # noqa: BLE001 - a shutdown mid-publish ends the loop quietly
            if self.context.ok():
                self.get_logger().fatal(f"simulation thread died: {err!r}")
                raise

    def _simulate(self):
        p = self.params
        rtf = float(p["real_time_factor"])
        self._every = (max(1, round(1.0 / (TIME_STEP * float(p["joint_state_rate"])))),
                       max(1, round(0.04 / TIME_STEP)),
                       max(1, round(1.0 / (TIME_STEP * float(p["camera_rate"])))))
        if self.lockstep:
            self._lockstep()
            return
        max_lag = float(p["max_catch_up"])
        wall0, sim0, k = time.monotonic(), self.robot.time, 0
        while not self._stop.is_set():
            self._drain()
            k = self._step(k)
            if rtf > 0:
                ahead = (self.robot.time - sim0) / rtf - (time.monotonic() - wall0)
                if ahead > 0:
                    time.sleep(ahead)
                elif ahead < -max_lag:
                    # behind (a render, a reset): no burst of fast steps to catch up. The
                    # executor streams on this clock, polling in wall time; in a burst the
                    # clock runs past its setpoints, the jitter buffer runs dry and the arm
                    # stops and jumps, which shook held objects loose during the transfer.
                    wall0, sim0 = time.monotonic(), self.robot.time

    def _step(self, k: int) -> int:
        """One physics step and what is published on its count `k` (returns k + 1)."""
        js_every, safety_every, cam_every = self._every
        self.robot.step(1)
        k += 1
        if self.params["publish_clock"]:
            self.clock_pub.publish(Clock(clock=sec_to_stamp(self.robot.time)))
        if k % js_every == 0:
            self._publish_state()
        if k % safety_every == 0:
            self._publish_safety()
        if k % cam_every == 0:
            self._publish_camera()
        return k

    def _lockstep(self, heartbeat: float = HEARTBEAT, command_wait: float = 5.0):
        """Step only on requests. While paused, the clock, the joint states and the newest
        frame are published again every `heartbeat` s (wall) for late subscribers."""
        k, beat = 0, 0.0
        self._publish_camera()
        while not self._stop.is_set():
            self._drain()
            try:
                req = self._steps.get(timeout=0.001)
            except queue.Empty:
                if time.monotonic() - beat > heartbeat:
                    beat = time.monotonic()
                    self.clock_pub.publish(Clock(clock=sec_to_stamp(self.robot.time)))
                    self._publish_state()
                    self._publish_safety()
                    for pub, msg in self._camera_msgs:
                        pub.publish(msg)
                continue
            # the requester's commands first: DDS may deliver them after the request
            deadline = time.monotonic() + command_wait
            while any(self._received.get(key, 0) < n for key, n in req.counts.items()):
                if time.monotonic() > deadline or self._stop.is_set():
                    self.get_logger().error(f"step request {req.requester}:{req.seq}: commands "
                                            f"missing after {command_wait:.0f} s; stepping")
                    break
                self._drain()
                time.sleep(0.0002)
            self._drain()
            for _ in range(req.steps):
                k = self._step(k)
            names, q, _ = self.robot.joint_state()
            self.done_pub.publish(done_msg(req, sec_to_stamp(self.robot.time), self._last_frame,
                                           names, q))

    def _diagnose(self):
        wall0, sim0, _ = self._rtf
        wall, sim = time.monotonic(), self.robot.time
        factor = (sim - sim0) / (wall - wall0) if wall > wall0 else 0.0
        self._rtf = (wall, sim, factor)
        values = {"real_time_factor": f"{factor:.2f}",
                  "target_real_time_factor": self.params["real_time_factor"],
                  "sim_time": f"{sim:.2f}"}
        for name, arm in self.robot.arms.items():
            values[f"{name}_protective_stop"] = arm.protective_stop
            values[f"{name}_protective_stops"] = self._stop_count[name]
            values[f"{name}_stream_underruns"] = arm.stream_underruns
            new = arm.stream_underruns - self._underruns_logged.get(name, 0)
            if new > 0:
                self._underruns_logged[name] = arm.stream_underruns
                buffer = self.params["stream_buffer"]
                self.get_logger().warn(
                    f"{name}: {new} streamed setpoint(s) came after the {buffer:g}-period "
                    f"jitter buffer ran dry (the arm stopped until each came; "
                    f"{arm.stream_underruns} in all)")
        if not self._thread.is_alive():
            return DiagnosticStatus.ERROR, "simulation thread stopped", values
        if any(arm.protective_stop for arm in self.robot.arms.values()):
            return DiagnosticStatus.WARN, "protective stop", values
        return DiagnosticStatus.OK, "simulating", values

    def close(self):
        """Stop the simulation thread (the arms hold where they are) and free PyBullet."""
        self._stop.set()
        self._thread.join(timeout=1.0)
        if not self._thread.is_alive():
            self.world.close()


def main(args=None):
    return run_node(ArmNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
