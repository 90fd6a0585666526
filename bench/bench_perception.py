"""Perception latency: instruction published -> /crog/grasps received, over real DDS, next to
the same backend's in-process predict, stage by stage.

For every configuration (backend x torch threads x inter-op threads) this process:
1. times ``Predictor.predict`` in this process on the frames and texts the node will get
   (median / p90), with that backend and thread count;
2. starts `perception` with the same parameters as its own process, plays a 640x480 RGB-D
   camera from generated scenes, sends N instructions from the expression engine one at a
   time, and times each from publish to the /crog/grasps callback here. Just before each
   instruction this process times one predict of its own on the same frame and text
   ("paired"): this host's speed drifts by 10-30 % between runs a minute apart, so only
   figures taken in the same moments give the node's overhead; the ratio bar uses them;
3. reads the node's per-answer stage timings (/crog/perception_timing: queue, sync, conversion,
   preprocess, forward, selector, decode, message_build, publish, and what follows the answer)
   and the DDS legs on both sides (CLOCK_MONOTONIC is one clock for every process of the
   machine): instruction -> node, answer out -> this process.

It writes bench/results/perception_latency.json: one row per configuration (predict and
perception median / p90, their ratio, the stage medians) and the issue-18 bars. Absolute
times are only comparable within one run on one machine (README, Benchmarks).

    .venv/bin/python bench/bench_perception.py [--backends torch onnxruntime openvino]
        [--threads 1 2] [--interop 0 1 2] [--instructions 48] [--predict-iters 20]
        [--inference-thread auto main worker]
"""
from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from common import emit, machine  # noqa: E402 (bench/ is sys.path[0])
from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402
from ros_harness import RosClient, RosProcesses  # noqa: E402
from scenes import render_scenes  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from test_perception_node import Camera  # noqa: E402

from crog_msgs.msg import ReferringGrasp, TaskStatus  # noqa: E402
from crog_ros.data.expressions import generate_expression  # noqa: E402
from crog_ros.data.phrasing import IMPERATIVE  # noqa: E402
from crog_ros.model.backends import (  # noqa: E402
    DEFAULT_BACKEND,
    available_backends,
    backend_missing,
)
from crog_ros.nodes.common import EVENT_QOS, RELIABLE_QOS  # noqa: E402

STAGES = ("queue", "sync", "conversion", "names", "preprocess", "forward", "selector", "decode",
          "message_build", "publish")
WARMUP = 2
PAIR_GAP = 0.3  # s before each paired predict: the node's work after its last answer is done
BARS = {"perception_over_torch_predict": 1.25, "fastest_predict_over_torch": 0.6,
        "grasps_median_ms": 50.0}


def peak_rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def stats(ms) -> dict:
    a = np.asarray(ms, float)
    if not len(a):
        return {"median": None, "p90": None, "max": None, "n": 0}
    return {"median": round(float(np.median(a)), 2), "p90": round(float(np.percentile(a, 90)), 2),
            "max": round(float(a.max()), 2), "n": len(a)}


def workload(n: int, seed: int = 0):
    """[(rgb, depth, camera, text)]: 4 rendered scenes, ``n`` + warm-up instructions."""
    scenes = render_scenes([200 + i for i in range(4)])
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n + WARMUP):
        rgb, depth, camera, _, graph = scenes[k % len(scenes)]
        out.append((rgb, depth, camera, generate_expression(graph, rng=rng,
                                                            carriers=IMPERATIVE).text))
    return out


def load_predictor(backend: str, threads: int, interop: int, checkpoint: str | None):
    from crog_ros.model.predictor import Predictor

    return Predictor.load(checkpoint, backend=backend, num_threads=threads,
                          interop_threads=interop or None)


class PredictTimes:
    """In-process predict times, total and per stage."""

    def __init__(self, pred):
        self.pred, self.total, self.stages = pred, [], {}

    def measure(self, rgb, text) -> None:
        from crog_ros.timing import StageTimer

        timer = StageTimer()
        t0 = time.perf_counter()
        self.pred.predict(rgb, text, timer=timer)
        self.total.append((time.perf_counter() - t0) * 1e3)
        for name, ms in timer.ms.items():
            self.stages.setdefault(name, []).append(ms)

    def summary(self, skip: int = 0) -> dict:
        return {**stats(self.total[skip:]),
                "stages_ms": {k: stats(v[skip:])["median"] for k, v in self.stages.items()}}


def bench_predict(pred, work, iters: int) -> dict:
    """Back to back, ``iters`` times (the first WARMUP samples of ``work`` warm up)."""
    for rgb, _, _, text in work[:WARMUP]:
        pred.predict(rgb, text)
    times = PredictTimes(pred)
    for k in range(iters):
        rgb, _, _, text = work[WARMUP + k % (len(work) - WARMUP)]
        times.measure(rgb, text)
    return times.summary()


def bench_node(backend: str, threads: int, interop: int, work, checkpoint: str | None,
               inference_thread: str = "auto", pred=None) -> dict:
    """The node's answers; with ``pred`` (this process's predictor of the same backend) also
    one paired predict just before each instruction."""
    args = [f"{sys.prefix}/bin/perception", "--ros-args", "-p", f"backend:={backend}",
            "-p", f"num_threads:={threads}", "-p", f"interop_threads:={interop}",
            "-p", f"inference_thread:={inference_thread}"]
    if checkpoint:
        args += ["-p", f"checkpoint:={checkpoint}"]
    procs = RosProcesses()
    node = procs.start(args)
    c = RosClient(procs.domain_id, "bench_perception")
    try:
        answers: list = []  # (monotonic receipt here, ReferringGrasp)
        c.node.create_subscription(ReferringGrasp, "/crog/grasps",
                                   lambda m: answers.append((time.monotonic(), m)), EVENT_QOS)
        timing = c.collect(DiagnosticStatus, "/crog/perception_timing", EVENT_QOS)
        status = c.collect(TaskStatus, "/crog/status", EVENT_QOS)
        pub = c.node.create_publisher(String, "/instruction", RELIABLE_QOS)
        cam = Camera(c)
        c.spin_until(lambda: pub.get_subscription_count() > 0, 180, "perception up")
        sent = []  # (monotonic publish, answer or None)
        failed = 0
        paired = PredictTimes(pred) if pred is not None else None
        for rgb, depth, camera, text in work:
            if paired is not None:
                time.sleep(PAIR_GAP)
                paired.measure(rgb, text)
            cam.publish(rgb=rgb, depth=depth, camera=camera, repeat=2)
            n_ans, n_st = len(answers), len(status)
            t0 = time.monotonic()
            pub.publish(String(data=text))

            def done(n_ans=n_ans, n_st=n_st, text=text):
                return len(answers) > n_ans or any(
                    s.phase == TaskStatus.FAILED and s.instruction == text
                    for s in status[n_st:])
            c.spin_until(done, 60, "an answer")
            if len(answers) > n_ans:
                sent.append((t0, answers[n_ans]))
            else:
                failed += 1
                sent.append((t0, None))
        ids = {a[1].request_id for _, a in sent[WARMUP:] if a is not None}
        c.spin_until(lambda: ids <= {t.message for t in timing}, 10, "the stage timings")
        by_id = {t.message: {kv.key: kv.value for kv in t.values} for t in timing}
        latency, legs_in, legs_out, node_total, unaccounted = [], [], [], [], []
        stages: dict[str, list] = {}
        after: dict[str, list] = {}
        for t0, ans in sent[WARMUP:]:
            if ans is None:
                continue
            t_recv, msg = ans
            latency.append((t_recv - t0) * 1e3)
            v = by_id[msg.request_id]
            legs_in.append((float(v["received_monotonic"]) - t0) * 1e3)
            legs_out.append((t_recv - float(v["answered_monotonic"])) * 1e3)
            node_total.append(float(v["total_ms"]))
            for name in STAGES:
                stages.setdefault(name, []).append(float(v.get(f"{name}_ms", 0.0)))
            unaccounted.append(node_total[-1] - sum(stages[name][-1] for name in STAGES))
            for key, value in v.items():
                if key.startswith("after_"):
                    after.setdefault(key[len("after_"):-len("_ms")], []).append(float(value))
        out = {"instructions": len(latency), "failed_not_found": failed,
               "latency_ms": stats(latency),
               "node_total_ms": stats(node_total),
               "stages_ms": {k: stats(v)["median"] for k, v in stages.items()},
               # node total minus its stages: what no stage timer covers (input checks,
               # the GIL and scheduler between the executor and the inference thread)
               "outside_stages_ms": stats(unaccounted)["median"],
                "dds_ms": {"instruction_to_node": stats(legs_in)["median"],
                           "grasps_to_client": stats(legs_out)["median"]},
               "after_answer_ms": {k: stats(v)["median"] for k, v in after.items()},
               "node_peak_rss_mb": round(peak_rss_mb(node.pid), 1)}
        if paired is not None:
            out["paired_predict_ms"] = paired.summary(skip=WARMUP)
        return out
    finally:
        c.close()
        procs.close()


def bars(rows: list[dict]) -> dict:
    """Issue 18's bars from the rows (None where a row they need was not run)."""
    torch_rows = [r for r in rows if r["backend"] == "torch"]
    out = {"targets": BARS}
    if torch_rows:
        best_torch = min(torch_rows, key=lambda r: r["predict_ms"]["median"])
        perception = best_torch["perception"]["latency_ms"]["median"]
        out["perception_over_torch_predict"] = round(
            perception / best_torch["perception"]["paired_predict_ms"]["median"], 3)
        # the same against the back-to-back loop of minutes before: moves with the host
        out["perception_over_torch_predict_loop"] = round(
            perception / best_torch["predict_ms"]["median"], 3)
        fastest = min(rows, key=lambda r: r["predict_ms"]["median"])
        out["fastest_predict"] = {k: fastest[k] for k in ("backend", "num_threads",
                                                          "interop_threads")}
        same = [r for r in torch_rows if r["num_threads"] == fastest["num_threads"]]
        ref = (same or torch_rows)[0]
        out["fastest_predict_over_torch"] = round(
            fastest["predict_ms"]["median"] / ref["predict_ms"]["median"], 3)
    quickest = min(rows, key=lambda r: r["perception"]["latency_ms"]["median"])
    out["grasps_median_ms"] = quickest["perception"]["latency_ms"]["median"]
    out["grasps_fastest_config"] = {k: quickest[k] for k in ("backend", "num_threads",
                                                              "interop_threads")}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--instructions", type=int, default=48)
    ap.add_argument("--predict-iters", type=int, default=20)
    ap.add_argument("--backends", nargs="*", default=None,
                    help="default: every installed one (torch first)")
    ap.add_argument("--threads", nargs="*", type=int, default=[2])
    ap.add_argument("--interop", nargs="*", type=int, default=[0],
                    help="torch inter-op threads of the node (0 = torch's default); this "
                         "process can size its own pool once only: its predict uses the first")
    ap.add_argument("--checkpoint", default=None, help="default: the shipped model")
    ap.add_argument("--inference-thread", nargs="*", choices=("auto", "main", "worker"),
                    default=["auto"], help="the node's inference_thread parameter, each in "
                    "turn; the bars use the first")
    args = ap.parse_args(argv)
    names = args.backends or available_backends()
    for name in names:
        if backend_missing(name):
            ap.error(backend_missing(name))
    work = workload(args.instructions)
    rows = []
    for backend, threads, interop in itertools.product(names, args.threads, args.interop):
        print(f"== {backend}, num_threads {threads}, interop_threads {interop}",
              file=sys.stderr, flush=True)
        pred = load_predictor(backend, threads, args.interop[0], args.checkpoint)
        predict = bench_predict(pred, work, args.predict_iters)
        for where in args.inference_thread:
            row = {"backend": backend, "num_threads": threads, "interop_threads": interop,
                   "inference_thread": where, "predict_ms": predict}
            row["perception"] = bench_node(backend, threads, interop, work, args.checkpoint,
                                           where, pred)
            perception = row["perception"]["latency_ms"]["median"]
            row["perception_over_paired_predict"] = round(
                perception / row["perception"]["paired_predict_ms"]["median"], 3)
            row["perception_over_predict"] = round(perception / predict["median"], 3)
            rows.append(row)
        del pred
    bar_rows = [r for r in rows if r["inference_thread"] == args.inference_thread[0]]
    default = next((r for r in bar_rows if r["backend"] == DEFAULT_BACKEND), bar_rows[0])
    emit("perception_latency", {
        "image": "640x480 rgb8 + 32FC1", "default_backend": DEFAULT_BACKEND,
        # the default configuration's figures where earlier runs had them
        "instructions": default["perception"]["instructions"],
        "failed_not_found": default["perception"]["failed_not_found"],
        "latency_ms": default["perception"]["latency_ms"],
        "target_median_ms": 250,
        "node_peak_rss_mb": default["perception"]["node_peak_rss_mb"],
        "bars": bars(bar_rows), "configs": rows,
        "machine": machine(predict_interop_threads=args.interop[0]),
    })
    return 0


if __name__ == "__main__":
    sys.exit(main())
