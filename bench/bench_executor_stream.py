"""Executor stream over DDS at 125 Hz and 500 Hz: a ground-truth pick (tests/gt_pick.py) per
rate, its outcome, the setpoints sent, and the arm node's /joint_states rate.

Stream jitter is not reported: this process only takes messages while the pick helper spins, so
its receipt times are batched and say nothing about the sender's timing (a send-side measurement
inside the executor is still to be written)."""
from __future__ import annotations

import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from common import emit, machine  # noqa: E402 (bench/ is sys.path[0])
from gt_pick import ground_truth_pick  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from ros_harness import RosClient, RosProcesses  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from crog_msgs.msg import TaskStatus  # noqa: E402
from crog_ros.nodes.common import COMMAND_QOS  # noqa: E402


def run(rate: float) -> dict:
    procs = RosProcesses()
    rate_arg = f"control_rate:={rate}"
    procs.start([f"{sys.prefix}/bin/arm", "--ros-args", "-p", "real_time_factor:=1.0",
                 "-p", "initial_scene_seed:=-1", "-p", rate_arg])
    procs.start([f"{sys.prefix}/bin/grasp_executor", "--ros-args", "-p", "use_sim_time:=true",
                 "-p", rate_arg])
    c = RosClient(procs.domain_id, "bench_stream")
    try:
        arrivals = []
        for arm in ("left", "right"):
            c.node.create_subscription(Float64MultiArray,
                                       f"/{arm}/forward_position_controller/commands",
                                       lambda _m: arrivals.append(time.perf_counter()),
                                       COMMAND_QOS)
        js = []
        c.node.create_subscription(JointState, "/joint_states",
                                   lambda m: js.append(m.header.stamp.sec
                                                       + m.header.stamp.nanosec * 1e-9),
                                   qos_profile_sensor_data)
        final, _, _, _ = ground_truth_pick(c, 5, "food_box", f"bench-{rate:.0f}")
        span = (js[-1] - js[0]) if len(js) > 1 else float("nan")
        return {"control_rate_hz": rate, "pick": "succeeded" if final.phase ==
                TaskStatus.SUCCEEDED else f"failed: {final.reason}",
                "setpoints": len(arrivals),
                "joint_states_hz_sim": round((len(js) - 1) / span, 1)}
    finally:
        c.close()
        procs.close()


def main() -> int:
    emit("executor_stream", {"runs": [run(125.0), run(500.0)], "machine": machine()})
    return 0


if __name__ == "__main__":
    sys.exit(main())
