"""Perception node latency: instruction published -> /crog/grasps received, over real DDS.

Starts `perception` (default model) as its own process, plays a 640x480 RGB-D camera from
generated scenes in this process, sends N instructions from the expression engine one at a time,
and reports median/p90 latency and the node's peak RSS (VmHWM).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from common import emit, machine  # noqa: E402 (bench/ is sys.path[0])
from ros_harness import RosClient, RosProcesses  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from test_perception_node import Camera, render_scenes  # noqa: E402

from crog_msgs.msg import ReferringGrasp, TaskStatus  # noqa: E402
from crog_ros.data.expressions import generate_expression  # noqa: E402
from crog_ros.nodes.common import EVENT_QOS, RELIABLE_QOS  # noqa: E402


def peak_rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--instructions", type=int, default=24)
    args = ap.parse_args()
    procs = RosProcesses()
    node = procs.start([f"{sys.prefix}/bin/perception"])
    c = RosClient(procs.domain_id, "bench_perception")
    try:
        answers = c.collect(ReferringGrasp, "/crog/grasps", EVENT_QOS)
        status = c.collect(TaskStatus, "/crog/status", EVENT_QOS)
        pub = c.node.create_publisher(String, "/instruction", RELIABLE_QOS)
        cam = Camera(c)
        c.spin_until(lambda: pub.get_subscription_count() > 0, 120, "perception up")
        scenes = render_scenes([200 + i for i in range(4)])
        rng = np.random.default_rng(0)
        latencies, failed = [], 0
        for k in range(args.instructions + 2):  # 2 warm-up instructions
            rgb, depth, camera, _, graph = scenes[k % len(scenes)]
            cam.publish(rgb=rgb, depth=depth, camera=camera, repeat=2)
            text = generate_expression(graph, rng=rng).text
            n_ans, n_st = len(answers), len(status)
            t0 = time.perf_counter()
            pub.publish(String(data=text))

            def done(n_ans=n_ans, n_st=n_st, text=text):
                return len(answers) > n_ans or any(
                    s.phase == TaskStatus.FAILED and s.instruction == text
                    for s in status[n_st:])
            c.spin_until(done, 60, "an answer")
            if len(answers) > n_ans:
                if k >= 2:
                    latencies.append(time.perf_counter() - t0)
            else:
                failed += 1
        ms = np.array(latencies) * 1e3
        emit("perception_latency", {
            "instructions": len(latencies), "failed_not_found": failed,
            "image": "640x480 rgb8 + 32FC1",
            "latency_ms": {"median": round(float(np.median(ms)), 1),
                           "p90": round(float(np.percentile(ms, 90)), 1),
                           "max": round(float(ms.max()), 1)},
            "target_median_ms": 250,
            "node_peak_rss_mb": round(peak_rss_mb(node.pid), 1),
            "machine": machine(),
        })
    finally:
        c.close()
        procs.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
