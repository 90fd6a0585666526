"""Small pieces every crog_ros node uses: QoS profiles, status messages, the main() wrapper."""
from __future__ import annotations

import sys
import traceback

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

from crog_msgs.msg import TaskStatus

SENSOR_QOS = qos_profile_sensor_data
RELIABLE_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
# Streamed setpoints: no sample may ever be dropped, or the arm sees a jump and stops. Keep-last
# (even 250 deep) silently overwrites the oldest samples when a loaded subscriber falls behind
# a 500 Hz stream; keep-all delivers them late instead, which the arm's jitter buffer absorbs.
COMMAND_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_ALL,
                         reliability=ReliabilityPolicy.RELIABLE)
# Status and answers are few and must not be missed by a late subscriber within a trial.
EVENT_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)

PHASE_NAMES = {TaskStatus.RECEIVED: "received", TaskStatus.PERCEIVED: "perceived",
               TaskStatus.PLANNING: "planning", TaskStatus.EXECUTING: "executing",
               TaskStatus.SUCCEEDED: "succeeded", TaskStatus.FAILED: "failed"}
TERMINAL_PHASES = (TaskStatus.SUCCEEDED, TaskStatus.FAILED)


class DroppedInputs:
    """Why each input stream's last message was dropped (a malformed image, bad camera_info):
    logged (throttled) when it happens, cleared by the next good message, and appended to the
    reason of a request that then fails for lack of input."""

    def __init__(self, logger):
        self._logger = logger
        self._why: dict[str, str] = {}

    def ok(self, stream: str) -> None:
        self._why.pop(stream, None)

    def dropped(self, stream: str, err: Exception) -> None:
        self._why[stream] = str(err)
        self._logger.warn(f"{stream} dropped: {err}", throttle_duration_sec=5.0)

    def summary(self) -> str:
        return "".join(f"; last {k} dropped: {v}" for k, v in list(self._why.items()))


class StartupError(RuntimeError):
    """A node cannot start (bad parameter, checkpoint that does not load): exit with one line."""


def status_msg(node, request_id: str, instruction: str, phase: int, reason: str = "",
               arm: str = "") -> TaskStatus:
    msg = TaskStatus(request_id=request_id, instruction=instruction, phase=phase,
                     node=node.get_name(), arm=arm, reason=reason)
    msg.stamp = node.get_clock().now().to_msg()
    return msg


def run_node(factory, args=None) -> int:
    """Create the node, spin it on a single-threaded executor, exit cleanly on Ctrl-C.

    Single-threaded on purpose: the nodes' callbacks only convert and queue (their work runs in
    their own threads), and rclpy's MultiThreadedExecutor starved them under load: with it the
    executor node's setpoint stream fell up to 0.8 s behind its schedule (p99, 125 Hz) and a
    plan was once refused for 0.79 s old joint states; single-threaded, the p99 is ~50 ms
    (bench/bench_executor_stream.py, same machine and minute).

    A StartupError (or ValueError/FileNotFoundError during construction) ends the process with a
    one-line message and exit code 1 instead of a traceback wall.
    """
    rclpy.init(args=args)
    node = None
    try:
        try:
            node = factory()
        except (StartupError, ValueError, FileNotFoundError) as err:
            print(f"[crog_ros] cannot start: {err}", file=sys.stderr, flush=True)
            return 1
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # noqa: BLE001 - last resort: log and exit non-zero
        traceback.print_exc()
        return 1
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if close:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
