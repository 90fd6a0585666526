"""Lockstep simulation over DDS: the arm node steps only when asked (its `lockstep` parameter).

A rerun of the same seed then gives the same run: no decision depends on how fast three
processes happen to be. Whoever needs simulated time to pass (the executor while it executes a
plan, the demo while objects settle) publishes a step request on /sim/step and waits for its
answer on /sim/step_done; nobody else advances the clock, so the camera frame a request is
answered on is the newest one there is. Commands and steps travel on different topics, whose
relative order DDS does not promise: a request therefore carries how many setpoints and gripper
commands its sender has published per arm, and the simulation applies that many before it steps.

    /sim/step       std_msgs/Float64MultiArray [requester, seq, steps, then per arm of
                    ur5e.ARMS: setpoints sent, gripper commands sent]
    /sim/step_done  sensor_msgs/JointState: header.stamp = simulated time after the steps,
                    header.frame_id = "<requester>:<seq>:<stamp of the newest camera frame>",
                    every joint as /joint_states has them
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from crog_ros.nodes.common import COMMAND_QOS
from crog_ros.nodes.convert import stamp_to_sec
from crog_ros.robot import ur5e

STEP_TOPIC = "/sim/step"
DONE_TOPIC = "/sim/step_done"
EXECUTOR, DEMO = 1, 2  # requester ids
HEARTBEAT = 0.5  # s (wall) between the paused arm node's repeats of clock, joints, newest frame
# s (wall) without an answer before a step counts as lost: generous, as a timeout here decides
# (a task fails "arm:"), and a starved 2-core machine once took more than 30 s for one answer
STEP_TIMEOUT = 120.0
COMMAND_KINDS = ("setpoints", "gripper")


@dataclass
class StepRequest:
    requester: int
    seq: int
    steps: int
    counts: dict  # (arm, kind) -> commands sent before this request

    @classmethod
    def from_msg(cls, msg: Float64MultiArray) -> StepRequest:
        d = [int(round(v)) for v in msg.data]
        if len(d) < 3 or d[2] < 0:
            raise ValueError(f"step request needs [requester, seq, steps, counts...], got {d}")
        keys = [(a, k) for a in ur5e.ARMS for k in COMMAND_KINDS]
        return cls(d[0], d[1], d[2], dict(zip(keys, d[3:], strict=False)))


@dataclass
class StepResult:
    time: float  # simulated seconds after the steps
    last_frame: float  # stamp of the newest camera frame rendered
    names: list
    positions: np.ndarray

    def joints(self, names) -> np.ndarray:
        index = {n: i for i, n in enumerate(self.names)}
        return self.positions[[index[n] for n in names]]


def done_msg(request: StepRequest, stamp, last_frame: float, names, positions) -> JointState:
    msg = JointState(name=list(names), position=[float(v) for v in positions])
    msg.header.stamp = stamp
    msg.header.frame_id = f"{request.requester}:{request.seq}:{last_frame!r}"
    return msg


class StepClient:
    """Asks the lockstep arm node for steps and waits for the answers (any rclpy node)."""

    def __init__(self, node, requester: int, callback_group=None):
        self.requester, self._seq = int(requester), 0
        self._cond = threading.Condition()
        self._done: dict[int, StepResult] = {}
        self._pub = node.create_publisher(Float64MultiArray, STEP_TOPIC, COMMAND_QOS)
        node.create_subscription(JointState, DONE_TOPIC, self._on_done, COMMAND_QOS,
                                 callback_group=callback_group)
        self.sent = {(a, k): 0 for a in ur5e.ARMS for k in COMMAND_KINDS}

    def _on_done(self, msg: JointState) -> None:
        who, seq, frame = msg.header.frame_id.split(":", 2)
        if int(who) != self.requester:
            return
        with self._cond:
            self._done[int(seq)] = StepResult(stamp_to_sec(msg.header.stamp), float(frame),
                                              list(msg.name), np.asarray(msg.position, float))
            self._cond.notify_all()

    def ready(self) -> bool:
        return self._pub.get_subscription_count() > 0

    def step(self, steps: int, timeout: float = STEP_TIMEOUT, stop=lambda: False) -> StepResult:
        """Advance the simulation by `steps` physics steps (0: just report where it is);
        TimeoutError after `timeout` s of wall time without an answer."""
        self._seq += 1
        seq = self._seq
        counts = [self.sent[(a, k)] for a in ur5e.ARMS for k in COMMAND_KINDS]
        self._pub.publish(Float64MultiArray(data=[float(v) for v in
                                                  (self.requester, seq, int(steps), *counts)]))
        deadline = time.monotonic() + timeout
        with self._cond:
            while seq not in self._done:
                left = deadline - time.monotonic()
                if left <= 0 or stop():
                    raise TimeoutError(f"the lockstep simulation did not answer step request "
                                       f"{seq} within {timeout:.0f} s (is the arm node running "
                                       "with lockstep:=true?)")
                self._cond.wait(min(left, 0.05))
            return self._done.pop(seq)
