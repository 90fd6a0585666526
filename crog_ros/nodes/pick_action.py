"""The PickObject action (/crog/pick) of the grasp_executor node.

A goal is grounded by the perception node's /crog/ground service (the same predict path as the
/instruction topic), then runs through the executor's request worker like any /crog/grasps
request: the same queue and busy_policy, the same statuses on /crog/status (request id
`goal-<n>`), which become the goal's feedback and result. Every accepted goal ends in a result
with a reason: a goal that cannot run (empty instruction, unknown arm or place, perception
not available) is accepted and aborted at once, because a rejected goal carries no reason in
ROS 2.
"""
from __future__ import annotations

import itertools
import threading
import time
from dataclasses import dataclass, field

from geometry_msgs.msg import PoseStamped
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.task import Future

from crog_msgs.action import PickObject
from crog_msgs.msg import ReferringGrasp, TaskStatus
from crog_msgs.srv import Ground
from crog_ros.nodes.common import TERMINAL_PHASES, resolve
from crog_ros.nodes.convert import ImageError

ACTION = "/crog/pick"


@dataclass
class _Goal:
    rid: str
    handle: object
    instruction: str
    arm: str = ""  # "" = the executor's `arm` parameter
    done: Future = field(default_factory=Future)  # -> (success, reason)
    phase: int = TaskStatus.RECEIVED
    detail: str = ""
    grounding: ReferringGrasp | None = None
    grasp_pose: PoseStamped | None = None
    ground_call: Future | None = None
    ground_deadline: float = 0.0
    submitted: bool = False
    cancel_requested: bool = False


class PickActionServer:
    """`node` is the GraspExecutorNode: its params, arms, add_mask(), submit() and cancel()."""

    def __init__(self, node):
        self.node = node
        self._goals: dict[str, _Goal] = {}
        self._lock = threading.Lock()
        self._ids = itertools.count(1)
        group = ReentrantCallbackGroup()
        self._service = node.params["ground_service"]
        self._ground = node.create_client(Ground, self._service, callback_group=group)
        self._server = ActionServer(node, PickObject, ACTION, execute_callback=self._execute,
                                    goal_callback=lambda _goal: GoalResponse.ACCEPT,
                                    cancel_callback=self._on_cancel, callback_group=group)
        node.create_timer(1.0 / float(node.params["feedback_rate"]), self._tick,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    # -- what the executor asks -----------------------------------------------------------------
    def _goal(self, rid: str) -> _Goal | None:
        with self._lock:
            return self._goals.get(rid)

    def arm_for(self, rid: str) -> str:
        """The arm a goal asked for ("" for a topic request or a goal that left it open)."""
        goal = self._goal(rid)
        return goal.arm if goal else ""

    def canceled(self, rid: str) -> bool:
        goal = self._goal(rid)
        return bool(goal and goal.cancel_requested)

    def active(self) -> int:
        with self._lock:
            return len(self._goals)

    def on_status(self, rid: str, phase: int, reason: str) -> None:
        """Every status the executor publishes: a goal's feedback, its end on a terminal one."""
        goal = self._goal(rid)
        if goal is None:
            return
        if phase in TERMINAL_PHASES:
            self._finish(goal, phase == TaskStatus.SUCCEEDED, reason)
        else:
            self._feedback(goal, phase, reason)

    def on_grasp_pose(self, rid: str, pose: PoseStamped) -> None:
        goal = self._goal(rid)
        if goal is not None:
            goal.grasp_pose = pose

    def shutdown(self) -> None:
        with self._lock:
            goals = list(self._goals.values())
        for goal in goals:
            self._finish(goal, False, "arm: executor shutting down")

    # -- the goal's life --------------------------------------------------------------------------
    def _problem(self, request) -> str:
        """Why a goal cannot run at all ('' when it can); sets nothing."""
        arms = list(self.node.arms)
        places = {f"{a}_container": a for a in arms}
        if not request.instruction.strip():
            return "goal: empty instruction"
        if request.arm not in ("", "auto", *arms):
            return (f"goal: unknown arm '{request.arm}' (this executor drives "
                    f"{', '.join(arms)}; '' = its arm parameter)")
        if request.place and request.place not in places:
            return (f"goal: unknown place '{request.place}' (known: {', '.join(places)}; "
                    "'' = the chosen arm's container)")
        place_arm = places.get(request.place, "")
        if place_arm and request.arm not in ("", "auto", place_arm):
            return (f"goal: place '{request.place}' is out of the {request.arm} arm's reach "
                    f"(each arm drops into its own container)")
        if not self._ground.service_is_ready():
            return (f"perception: grounding service {self._service} is not available (is the "
                    "perception node running?)")
        return ""

    async def _execute(self, handle):
        request = handle.request
        goal = _Goal(rid=f"goal-{next(self._ids)}", handle=handle,
                     instruction=request.instruction.strip())
        place_arm = request.place.removesuffix("_container") if request.place else ""
        goal.arm = request.arm if request.arm not in ("", "auto") else place_arm
        with self._lock:
            self._goals[goal.rid] = goal
        problem = self._problem(request)
        if problem:
            self._finish(goal, False, problem)
        else:
            self._phase(goal, TaskStatus.RECEIVED, f"grounding '{goal.instruction}'")
            goal.ground_deadline = time.monotonic() + float(self.node.params["ground_timeout"])
            goal.ground_call = self._ground.call_async(Ground.Request(
                instruction=goal.instruction))
            goal.ground_call.add_done_callback(lambda f, g=goal: self._on_grounded(g, f))
        success, reason = await goal.done
        with self._lock:
            self._goals.pop(goal.rid, None)
        if success:
            handle.succeed()
        elif reason.startswith("canceled") and handle.is_cancel_requested:
            handle.canceled()
        else:
            handle.abort()
        self.node.get_logger().info(f"{goal.rid} '{goal.instruction}': "
                                    f"{'succeeded' if success else reason}")
        return PickObject.Result(success=success, reason=reason,
                                 grasp_pose=goal.grasp_pose or PoseStamped(),
                                 grounding=goal.grounding or ReferringGrasp())

    def _on_grounded(self, goal: _Goal, call: Future) -> None:
        if goal.done.done():
            return
        try:
            response = call.result()
        except Exception as err:  # noqa: BLE001 - the goal ends with the reason
            self._finish(goal, False, f"perception: grounding failed: {err!r}")
            return
        if response is None or not response.success:
            why = response.reason if response is not None else "no response"
            self._finish(goal, False, f"perception: {why}")
            return
        goal.grounding = response.grasp
        if goal.cancel_requested:
            self._finish(goal, False, "canceled: after grounding, before any motion")
            return
        try:
            self.node.add_mask(response.mask)
        except ImageError as err:  # the grasp rectangles alone then give the depth
            self.node.get_logger().warn(f"{goal.rid}: grounding mask unusable: {err}")
        req = ReferringGrasp(header=response.grasp.header, request_id=goal.rid,
                             instruction=goal.instruction, grasps=response.grasp.grasps,
                             grounding_score=response.grasp.grounding_score,
                             mask_area=response.grasp.mask_area)
        self._phase(goal, TaskStatus.PERCEIVED,
                    f"score {req.grounding_score:.2f}, {len(req.grasps)} grasps")
        goal.submitted = True
        self.node.submit(req)

    def _on_cancel(self, handle):
        with self._lock:
            goal = next((g for g in self._goals.values() if g.handle is handle), None)
        if goal is None or goal.done.done():
            return CancelResponse.REJECT
        goal.cancel_requested = True
        if goal.submitted:
            self.node.cancel(goal.rid)  # dequeued, or the arm stops safely
        else:
            if goal.ground_call is not None:
                self._ground.remove_pending_request(goal.ground_call)
            self._finish(goal, False, "canceled: while grounding, before any motion")
        return CancelResponse.ACCEPT

    def _tick(self) -> None:
        """Feedback at feedback_rate while a goal is active; the grounding timeout."""
        with self._lock:
            goals = list(self._goals.values())
        now = time.monotonic()
        for goal in goals:
            if goal.done.done():
                continue
            if not goal.submitted and goal.ground_call is not None and now > goal.ground_deadline:
                self._ground.remove_pending_request(goal.ground_call)
                self._finish(goal, False, f"perception: no answer from {self._service} within "
                             f"ground_timeout {self.node.params['ground_timeout']:g} s")
                continue
            self._feedback(goal, goal.phase, goal.detail)

    def _phase(self, goal: _Goal, phase: int, detail: str) -> None:
        """A phase the goal reaches before the executor's worker has it (RECEIVED, PERCEIVED,
        or FAILED before it was submitted): feedback and, like the worker's, a status on
        /crog/status, so a goal that ends in grounding is seen there too."""
        self.node.publish_status(goal.rid, goal.instruction, phase, detail, goal.arm)
        if phase not in TERMINAL_PHASES:
            self._feedback(goal, phase, detail)

    def _feedback(self, goal: _Goal, phase: int, detail: str) -> None:
        goal.phase, goal.detail = phase, detail
        if not goal.done.done():
            goal.handle.publish_feedback(PickObject.Feedback(phase=phase, detail=detail))

    def _finish(self, goal: _Goal, success: bool, reason: str) -> None:
        with self._lock:
            if goal.done.done():
                return
            if not goal.submitted:  # the worker never had it: its end is told here
                self._phase(goal, TaskStatus.FAILED, reason)
            resolve(self.node, goal.done, (bool(success), reason))
