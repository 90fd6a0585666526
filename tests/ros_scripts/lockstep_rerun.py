"""Two fresh lockstep systems, the same pick: do they do the same thing? (Not run by pytest.)

Starts the arm and grasp_executor nodes with `lockstep:=true` (nodes/lockstep.py) in a private
domain, runs the ground-truth pick of tests/gt_pick.py (with a decoy grasp ranked first), stops
them, does it all again in another domain, and compares the two runs' statuses (phases and
reasons) and every object's final position exactly. Prints one JSON object; exit 0 when they
are identical. A full system start per run makes it too slow for CI; the domain-level rerun test
is tests/test_determinism.py.

    .venv/bin/python tests/ros_scripts/lockstep_rerun.py [--seed 5] [--category food_box]
"""
import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gt_pick import ground_truth_pick  # noqa: E402 (tests/ is on the path now)
from ros_harness import RosClient, RosProcesses  # noqa: E402


def run(seed: int, category: str, timeout: float) -> dict:
    procs = RosProcesses()
    procs.start([f"{sys.prefix}/bin/arm", "--ros-args", "-p", "lockstep:=true",
                 "-p", "initial_scene_seed:=-1"])
    procs.start([f"{sys.prefix}/bin/grasp_executor", "--ros-args", "-p", "use_sim_time:=true",
                 "-p", "lockstep:=true"])
    c = RosClient(procs.domain_id)
    try:
        c.spin_until(lambda: c.node.count_subscribers("/crog/grasps") > 0
                     and c.node.count_publishers("/sim/step_done") > 0, 600, "the nodes")
        t0 = time.monotonic()
        final, statuses, _, objects = ground_truth_pick(c, seed, category, "rerun",
                                                        timeout=timeout, decoy=True)
        return {"statuses": [[int(s.phase), s.reason, s.arm] for s in statuses],
                "final": [int(final.phase), final.reason],
                "objects": {str(o.uid): [o.pose.position.x, o.pose.position.y,
                                         o.pose.position.z] for o in objects},
                "wall_s": round(time.monotonic() - t0, 1)}
    finally:
        c.close()
        procs.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--category", default="food_box")
    ap.add_argument("--timeout", type=float, default=900.0, help="wall s per pick")
    args = ap.parse_args()
    a, b = (run(args.seed, args.category, args.timeout) for _ in range(2))
    walls = [a.pop("wall_s"), b.pop("wall_s")]
    same = a == b
    print(json.dumps({"identical": same, "wall_s": walls, "first": a,
                      **({} if same else {"second": b})}, indent=1))
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
