"""Executor stream over DDS at 125 Hz and 500 Hz: ground-truth picks (tests/gt_pick.py) per
rate, their outcomes, and the stream's send-side timing as the executor measured it (its
"stream timing" log line: lateness behind the schedule on the node clock = sim time, and the
wall-clock interval between setpoints), plus the arm node's /joint_states rate.

Receipt times in this process are not used for jitter: it only takes messages while the pick
helper spins, so they arrive batched and say nothing about the sender."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from common import emit, machine  # noqa: E402 (bench/ is sys.path[0])
from gt_pick import ground_truth_pick  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from ros_harness import RosClient, RosProcesses  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from crog_msgs.msg import TaskStatus  # noqa: E402


def stream_timing(log: str) -> dict | None:
    """The last "stream timing {...}" JSON the executor logged."""
    lines = [ln for ln in log.splitlines() if "stream timing {" in ln]
    return json.loads(lines[-1].split("stream timing ", 1)[1]) if lines else None


def run(rate: float, trial: int) -> dict:
    procs = RosProcesses()
    rate_arg = f"control_rate:={rate}"
    procs.start([f"{sys.prefix}/bin/arm", "--ros-args", "-p", "real_time_factor:=1.0",
                 "-p", "initial_scene_seed:=-1", "-p", rate_arg])
    executor = procs.start([f"{sys.prefix}/bin/grasp_executor", "--ros-args", "-p",
                            "use_sim_time:=true", "-p", rate_arg])
    c = RosClient(procs.domain_id, "bench_stream")
    try:
        js = []
        c.node.create_subscription(JointState, "/joint_states",
                                   lambda m: js.append(m.header.stamp.sec
                                                       + m.header.stamp.nanosec * 1e-9),
                                   qos_profile_sensor_data)
        final, _, _, _ = ground_truth_pick(c, 5, "food_box", f"bench-{rate:.0f}-{trial}")
        span = (js[-1] - js[0]) if len(js) > 1 else float("nan")
        return {"control_rate_hz": rate, "trial": trial,
                "pick": "succeeded" if final.phase == TaskStatus.SUCCEEDED
                else f"failed: {final.reason}",
                "stream": stream_timing(procs.log(executor)),
                "joint_states_hz_sim": round((len(js) - 1) / span, 1)}
    finally:
        c.close()
        procs.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trials", type=int, default=3, help="picks per rate")
    args = ap.parse_args()
    runs = [run(rate, k) for rate in (125.0, 500.0) for k in range(args.trials)]
    ok = {f"{r:.0f}": sum(x["pick"] == "succeeded" for x in runs if x["control_rate_hz"] == r)
          for r in (125.0, 500.0)}
    emit("executor_stream", {"runs": runs, "succeeded_per_rate": ok, "trials": args.trials,
                             "machine": machine()})
    return 0


if __name__ == "__main__":
    sys.exit(main())
