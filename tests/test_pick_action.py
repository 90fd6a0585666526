"""The PickObject action (/crog/pick) over DDS, as a ROS user drives it.

arm (PyBullet) and grasp_executor run as processes on simulated time. The test process is the
action client and plays perception's /crog/ground service with the dataset annotator's
ground-truth grasps (tests/gt_pick.py), so the test checks the action, not the model. Every
setpoint and gripper command is recorded: a goal that fails before planning must move nothing.
"""
import os
import signal
import sys
import time

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from gt_pick import in_container, scene_object
from rclpy.action import ActionClient
from rclpy.qos import qos_profile_sensor_data
from ros_harness import REPO, RosClient, RosProcesses
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Bool, Float64, Float64MultiArray

from crog_msgs.action import PickObject
from crog_msgs.msg import ReferringGrasp, TaskStatus
from crog_msgs.srv import GetObjectPoses, Ground, ResetScene
from crog_ros.data.grasp_annotation import annotate
from crog_ros.nodes.common import LATCHED_QOS
from crog_ros.nodes.convert import depth_from_msg, grasp_msgs, mask_msg
from crog_ros.robot import ur5e
from crog_ros.sim.world import World, load_world_config


class GroundTruthGrounder:
    """/crog/ground from the test process: ground-truth grasps on the target of the latest
    depth frame, or a failure text when `failure` is set."""

    def __init__(self, client):
        self.c = client
        self.depth = client.collect(Image, "/camera/depth/image_raw", qos_profile_sensor_data)
        self.target = None  # (SceneObject, segmentation)
        self.failure = ""
        self.calls = 0
        self.service = client.node.create_service(Ground, "/crog/ground", self._on_ground)

    def _on_ground(self, request, response):
        self.calls += 1
        if self.failure or self.target is None:
            response.success, response.reason = False, self.failure or "no target set"
            return response
        obj, seg = self.target
        frame = self.depth[-1]
        with World() as projector:
            rects = annotate(obj, projector, depth_from_msg(frame), seg)
            centre = projector.project(obj.position)
        rects = rects[np.argsort(np.linalg.norm(rects[:, :2] - centre, axis=1))]
        response.success = True
        response.grasp = ReferringGrasp(header=frame.header, request_id="gt",
                                        instruction=request.instruction, grounding_score=1.0,
                                        grasps=grasp_msgs([[*r[:5], 1.0] for r in rects[:5]]))
        response.mask = mask_msg(seg == obj.uid, frame.header)
        response.grasp.mask_area = int((seg == obj.uid).sum())
        return response


@pytest.fixture(scope="module")
def system():
    procs = RosProcesses()
    procs.start([f"{sys.prefix}/bin/arm", "--ros-args", "-p", "real_time_factor:=2.0",
                 "-p", "initial_scene_seed:=-1"])
    executor = procs.start([f"{sys.prefix}/bin/grasp_executor", "--ros-args",
                            "-p", "use_sim_time:=true"])
    c = RosClient(procs.domain_id)
    c.procs, c.executor_proc = procs, executor
    c.logs = lambda: "\n".join(procs.log(p)[-3000:] for p in procs.procs)
    c.commands = {a: c.collect(Float64MultiArray, f"/{a}/forward_position_controller/commands")
                  for a in ur5e.ARMS}
    c.gripper = {a: c.collect(Float64, f"/{a}/gripper/command") for a in ur5e.ARMS}
    c.stops = {a: c.collect(Bool, f"/{a}/protective_stop", LATCHED_QOS) for a in ur5e.ARMS}
    c.joints = c.collect(JointState, "/joint_states", 10)
    c.status = c.collect(TaskStatus, "/crog/status", 50)
    c.action = ActionClient(c.node, PickObject, "/crog/pick")
    c.spin_until(lambda: c.action.server_is_ready() and c.joints, 90,
                 "the /crog/pick server and joint states")
    try:
        yield c
    finally:
        c.action.destroy()
        c.close()
        procs.close()


class Goal:
    """One goal: its feedback as it arrives, then its result."""

    def __init__(self, c, timeout=60.0, **fields):
        self.c, self.feedback = c, []
        sent = c.action.send_goal_async(PickObject.Goal(**fields), feedback_callback=lambda m:
                                        self.feedback.append((time.monotonic(), m.feedback)))
        self.handle = c.spin_until(lambda: sent.result() if sent.done() else None, timeout,
                                   "the goal response")
        assert self.handle.accepted
        self._result = self.handle.get_result_async()

    def phases(self):
        return [f.phase for _, f in self.feedback]

    def result(self, timeout=240.0):
        self.c.spin_until(self._result.done, timeout, "the goal's result")
        return self._result.result().status, self._result.result().result

    def cancel(self):
        done = self.handle.cancel_goal_async()
        self.c.spin_until(done.done, 30, "the cancel response")
        return done.result()


def motion(c) -> int:
    return sum(len(m) for m in [*c.commands.values(), *c.gripper.values()])


def new_scene(c, seed):
    reset = c.call(ResetScene, "/sim/reset_scene", ResetScene.Request(
        seed=seed, num_objects=5, mode="isolated", categories=["food_box"]))
    assert reset.success, reset.message
    target = next(o for o in reset.objects if o.category == "food_box")
    gt = c.call(GetObjectPoses, "/sim/get_object_poses",
                GetObjectPoses.Request(with_segmentation=True))
    seg = np.frombuffer(bytes(gt.segmentation.data), np.int32).reshape(
        gt.segmentation.height, gt.segmentation.width)
    c.grounder.depth.clear()
    c.spin_until(lambda: c.grounder.depth, 30, "a depth frame of the new scene")
    c.spin_for(0.5)
    c.grounder.target = (scene_object(next(o for o in gt.objects if o.uid == target.uid)), seg)
    return target.uid


def objects(c):
    return {o.uid: o for o in c.call(GetObjectPoses, "/sim/get_object_poses",
                                     GetObjectPoses.Request()).objects}


def test_bad_goals_end_aborted_with_a_reason_and_never_move(system):
    c = system
    before = motion(c)
    cases = [({"instruction": "   "}, "goal: empty instruction"),
             ({"instruction": "pick the apple", "arm": "middle"}, "goal: unknown arm 'middle'"),
             ({"instruction": "pick the apple", "place": "kitchen"}, "goal: unknown place"),
             ({"instruction": "pick the apple", "arm": "right", "place": "left_container"},
              "out of the right arm's reach"),
             # nothing serves /crog/ground yet: the perception node is not up
             ({"instruction": "pick the apple"}, "perception: grounding service /crog/ground "
                                                 "is not available")]
    for fields, reason in cases:
        status, result = Goal(c, **fields).result(30)
        assert status == GoalStatus.STATUS_ABORTED and not result.success, fields
        assert reason in result.reason, (fields, result.reason)
    c.spin_for(0.3)
    assert motion(c) == before


def test_the_example_client_prints_the_result_and_its_exit_code_says_it(system):
    script = str(REPO / "examples" / "pick_client.py")
    proc = system.procs.python(script, "pick the apple", "--arm", "middle", "--timeout", "60")
    rc, out, err = system.procs.wait(proc, timeout=90)
    assert rc == 1, out + err
    assert "ABORTED: goal: unknown arm 'middle'" in out, out + err


def test_not_found_is_aborted_with_perceptions_reason(system):
    c = system
    c.grounder = GroundTruthGrounder(c)
    c.spin_until(lambda: c.node.count_publishers("/camera/depth/image_raw") > 0, 10, "camera")
    c.spin_for(1.0)  # the executor's client discovers the new service
    c.grounder.failure = "referred object not found (grounding score 0.05 < 0.30)"
    before = motion(c)
    status, result = Goal(c, instruction="pick the purple elephant").result(30)
    assert status == GoalStatus.STATUS_ABORTED
    assert result.reason.startswith("perception: referred object not found"), result.reason
    assert c.grounder.calls == 1
    c.spin_for(0.3)
    assert motion(c) == before
    c.grounder.failure = ""
    # a watcher of /crog/status sees the goal begin and end, though the worker never had it
    told = [m for m in c.status if m.instruction == "pick the purple elephant"]
    assert [m.phase for m in told] == [TaskStatus.RECEIVED, TaskStatus.FAILED], told
    assert told[-1].reason == result.reason and told[0].request_id.startswith("goal-")
    assert told[0].request_id == told[-1].request_id and told[-1].node == "grasp_executor"


def test_a_goal_succeeds_while_a_second_one_waits_and_is_canceled_unmoved(system):
    c = system
    uid = new_scene(c, 5)
    first = Goal(c, instruction="pick the food box")
    c.spin_until(lambda: TaskStatus.EXECUTING in first.phases(), 60, "the first goal executing")
    second = Goal(c, instruction="pick the food box", arm="left")  # busy: queued
    c.spin_until(lambda: TaskStatus.PERCEIVED in second.phases(), 30, "the second one grounded")
    c.spin_for(1.0)
    assert TaskStatus.PLANNING not in second.phases()  # it waits: one goal at a time
    assert second.cancel().return_code == 0
    status, result = second.result(30)
    assert status == GoalStatus.STATUS_CANCELED, result.reason
    assert result.reason == "canceled: before it started"

    status, result = first.result()
    assert status == GoalStatus.STATUS_SUCCEEDED, f"{result.reason}\n{c.logs()}"
    assert result.success and result.reason.startswith(
        "object held to the container, released and seen there (")
    assert result.grasp_pose.header.frame_id == "world" and result.grasp_pose.pose.position.z > 0
    assert result.grounding.instruction == "pick the food box" and result.grounding.grasps
    first_id = next(m.request_id for m in c.status if m.instruction == "pick the food box")
    told = [m.phase for m in c.status if m.request_id == first_id]
    assert told[:3] == [TaskStatus.RECEIVED, TaskStatus.PERCEIVED, TaskStatus.PLANNING], told
    assert told[-1] == TaskStatus.SUCCEEDED and told.count(TaskStatus.SUCCEEDED) == 1
    phases = first.phases()
    assert phases[0] == TaskStatus.RECEIVED
    for phase in (TaskStatus.PERCEIVED, TaskStatus.PLANNING, TaskStatus.EXECUTING):
        assert phase in phases
    executing = [t for t, f in first.feedback if f.phase == TaskStatus.EXECUTING]
    rate = (len(executing) - 1) / (executing[-1] - executing[0])
    assert rate >= 2.0, rate  # feedback at >= 2 Hz while executing (feedback_rate 4 Hz)
    c.spin_for(1.0)  # let the box drop and settle
    cell = load_world_config()
    assert any(in_container(objects(c)[uid], a, cell) for a in ur5e.ARMS)


def test_cancel_mid_execution_opens_retreats_home_and_reports_canceled(system):
    c = system
    new_scene(c, 8)
    goal = Goal(c, instruction="pick the food box")
    c.spin_until(lambda: TaskStatus.EXECUTING in goal.phases(), 60, "executing")
    c.spin_for(1.0)  # mid-approach: nothing lifted
    for msgs in c.gripper.values():
        msgs.clear()
    assert goal.cancel().return_code == 0
    status, result = goal.result(60)
    assert status == GoalStatus.STATUS_CANCELED, f"{result.reason}\n{c.logs()}"
    assert result.reason.startswith("canceled: stopped "), result.reason  # during or before a step
    assert not result.success
    c.spin_for(1.0)
    assert all(not m or not m[-1].data for m in c.stops.values()), "protective stop"
    opened = [m[-1].data for m in c.gripper.values() if m]
    assert opened and opened[0] > 0.05  # it opened: nothing was lifted
    js = c.joints[-1]
    for a in ur5e.ARMS:
        q = np.array([js.position[list(js.name).index(n)]
                      for n in ur5e.joint_names(ur5e.arm_prefix(a))])
        assert np.max(np.abs(q - np.asarray(ur5e.HOME))) < 0.05, (a, q)  # retreated home


def test_an_executor_stopped_mid_goal_aborts_the_goal_with_a_reason(system):
    c = system
    new_scene(c, 9)
    goal = Goal(c, instruction="pick the food box")
    c.spin_until(lambda: TaskStatus.EXECUTING in goal.phases(), 60, "executing")
    os.killpg(c.executor_proc.pid, signal.SIGINT)
    os.killpg(c.executor_proc.pid, signal.SIGINT)  # a second Ctrl-C while it cleans up
    status, result = goal.result(10)
    assert status == GoalStatus.STATUS_ABORTED, result.reason
    assert result.reason == "arm: executor shutting down"
    assert c.executor_proc.wait(timeout=10) == 0
    assert "Traceback" not in c.procs.log(c.executor_proc)
