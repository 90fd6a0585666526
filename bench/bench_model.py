"""Model benchmarks: batch-1 inference latency (median/p90) per preset and, for the checkpoint,
per inference backend side by side; peak RSS, training throughput (samples/s) of the CPU
preset. Prints one JSON object, writes bench/results/model.json.

    .venv/bin/python bench/bench_model.py [--threads 2] [--presets crog-cpu crog-r50]
        [--iters 20] [--train-steps 6] [--checkpoint models/crog_cpu_default.pt]
        [--backends torch onnxruntime openvino] [--baseline OLD.pt]

Latency = the full ``Predictor.predict`` path on a 640x480 image (letterbox, tokenize, forward,
warp back, grasp decoding) and the network forward alone. crog-r50 runs with random weights
(the architecture cost is what is measured) and fewer iterations. ``backends`` (crog-cpu with
the checkpoint): the same predict and forward with each backend (model/backends.py), in this
process one after the other, and each one's predict median over torch's. ``predict_new_sentence``:
predict with an instruction never seen before at every call (a network with a language prior
encodes each new sentence once; a repeated one is cached). ``predict_relation``: predict with
a relation instruction (``RELATION_TEXT``), which a selector with ``decode.phrase_candidates``
reads twice: the whole sentence and its target phrase alone. ``--baseline``: another checkpoint
(the previously shipped model) measured against ``--checkpoint`` on the default backend in
alternating rounds, so both see the same host speed; ``over_baseline`` is the ratio of the
predict medians.
"""
from __future__ import annotations

import argparse
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common import emit, machine  # noqa: E402 (bench/ is sys.path[0])

from crog_ros.model.backends import DEFAULT_BACKEND, available_backends  # noqa: E402
from crog_ros.model.crog import CROG, count_parameters  # noqa: E402
from crog_ros.model.fake import fake_samples  # noqa: E402
from crog_ros.model.language_prior import prior_for  # noqa: E402
from crog_ros.model.loss import crog_loss  # noqa: E402
from crog_ros.model.predictor import Predictor  # noqa: E402
from crog_ros.model.presets import get_preset  # noqa: E402
from crog_ros.model.selector import select_object  # noqa: E402
from crog_ros.model.transforms import (  # noqa: E402
    CROGTrainDataset,
    color_jitter,
    dequantize_targets,
    normalize_batch,
)


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def stats(ts: list[float]) -> dict:
    a = np.asarray(ts) * 1000.0
    return {"median_ms": round(float(np.median(a)), 2),
            "p90_ms": round(float(np.percentile(a, 90)), 2),
            "min_ms": round(float(a.min()), 2), "n": len(ts)}


def bench_latency(name: str, iters: int, checkpoint: str | None,
                  backend: str = "torch") -> dict:
    if checkpoint and name == "crog-cpu" and Path(checkpoint).is_file():
        pred = Predictor.load(checkpoint, backend=backend, num_threads=torch.get_num_threads())
        src = "checkpoint"
    else:
        torch.manual_seed(0)
        cfg = get_preset(name)
        pred = Predictor(CROG(cfg), cfg)
        src = "random weights"
    s = fake_samples(1, (480, 640), seed=1)[0]
    rgb, text = s["img"], "pick the red box on the left"
    for _ in range(2):
        pred.predict(rgb, text)
    full, fwd = [], []
    img = torch.randn(1, 3, pred.cfg.model.input_size, pred.cfg.model.input_size)
    toks, _ = pred.tokens(text)
    prior = prior_for(pred.model, [text], vectors=pred.sentence_vectors)
    for _ in range(iters):
        t = time.perf_counter()
        pred.predict(rgb, text)
        full.append(time.perf_counter() - t)
        t = time.perf_counter()
        pred.network(img, toks, prior)
        fwd.append(time.perf_counter() - t)
    out = {"weights": src, "backend": pred.network.name, "input_size": pred.cfg.model.input_size,
           "params_m": round(count_parameters(pred.model) / 1e6, 2),
           "predict": stats(full), "forward": stats(fwd),
           "predict_new_sentence": stats(predict_times(pred, rgb, new_sentences(iters))),
           # a relation: with decode.phrase_candidates the target phrase is run as well
           "predict_relation": stats(predict_times(pred, rgb, [RELATION_TEXT] * iters)),
           "phrase_candidates": pred.cfg.decode.phrase_candidates}
    if pred.selector is not None:
        out["object_selector"] = bench_selector(pred, rgb, text, iters)
    return out


RELATION_TEXT = "pick the red box to the left of the bowl"


def new_sentences(n: int, start: int = 0) -> list[str]:
    """``n`` distinct instructions in a person's words (none cached yet in a new process)."""
    asks = ["could you pick", "please grab", "hand me", "I'd like", "get me", "pick up"]
    things = ["the red box", "the mug", "the apple on the left", "the bowl behind the cup",
              "the green bottle", "the stapler"]
    tails = ["", " please", " thanks", " now", " for me", " quickly", " if you can"]
    every = [f"{a} {t}{e}" for e in tails for a in asks for t in things]
    # past the 252 combinations, a round number keeps each one new
    return [every[i % len(every)] + (f" ({i // len(every)})" if i >= len(every) else "")
            for i in range(start, start + n)]


def predict_times(pred: Predictor, rgb, texts: list[str]) -> list[float]:
    ts = []
    for text in texts:
        t = time.perf_counter()
        pred.predict(rgb, text)
        ts.append(time.perf_counter() - t)
    return ts


def bench_baseline(checkpoint: str, baseline: str, iters: int, rounds: int = 5) -> dict:
    """The predict median of ``checkpoint`` and ``baseline`` on the default backend, measured
    in ``rounds`` alternating blocks (repeated and new instructions)."""
    preds = {"checkpoint": Predictor.load(checkpoint, backend=DEFAULT_BACKEND,
                                          num_threads=torch.get_num_threads()),
             "baseline": Predictor.load(baseline, backend=DEFAULT_BACKEND,
                                        num_threads=torch.get_num_threads())}
    rgb, text = fake_samples(1, (480, 640), seed=1)[0]["img"], "pick the red box on the left"
    same = {k: [] for k in preds}
    new = {k: [] for k in preds}
    per = max(iters // rounds, 1)
    for pred in preds.values():
        pred.predict(rgb, text)
    for r in range(rounds):
        for key, pred in preds.items():
            same[key] += predict_times(pred, rgb, [text] * per)
            new[key] += predict_times(pred, rgb, new_sentences(per, r * per))
    out = {"backend": DEFAULT_BACKEND, "baseline_path": str(baseline)}
    for key in preds:
        out[key] = {"predict": stats(same[key]), "predict_new_sentence": stats(new[key])}
    for kind in ("predict", "predict_new_sentence"):
        out[f"{kind}_over_baseline"] = round(out["checkpoint"][kind]["median_ms"]
                                             / out["baseline"][kind]["median_ms"], 3)
    return out


def bench_backends(names: list[str], iters: int, checkpoint: str) -> dict:
    """crog-cpu predict / forward per backend, torch first, with each predict median over
    torch's (the issue-18 bar: the fastest <= 0.6)."""
    names = ["torch", *[n for n in names if n != "torch"]]
    out = {}
    for name in names:
        r = bench_latency("crog-cpu", iters, checkpoint, backend=name)
        out[name] = {"predict": r["predict"], "forward": r["forward"],
                     "predict_relation": r["predict_relation"]}
    torch_median = out["torch"]["predict"]["median_ms"]
    for row in out.values():
        row["predict_over_torch"] = round(row["predict"]["median_ms"] / torch_median, 3)
    return out


def bench_selector(pred: Predictor, rgb, text: str, iters: int) -> dict:
    """The selector's share of ``predict`` with three candidate parts in the mask (the fake
    image's own mask may have one, where the selector does nothing)."""
    act, _ = pred.raw_maps(rgb, text)
    grid = act["mask"].shape[0]
    yy, xx = np.mgrid[:grid, :grid]
    act["mask"] = np.zeros_like(act["mask"])
    for cx in (0.2, 0.5, 0.8):
        act["mask"][(xx - cx * grid) ** 2 + (yy - grid / 2) ** 2 <= 16] = 0.6
    ts = []
    for _ in range(iters):
        t = time.perf_counter()
        select_object(act, pred.selector, act["selector_input"], pred.cfg.decode)
        ts.append(time.perf_counter() - t)
    return {"candidates": 3, **stats(ts)}


def bench_train(name: str, batch: int, steps: int) -> dict:
    cfg = get_preset(name)
    torch.manual_seed(0)
    model = CROG(cfg).train()
    rc = cfg.recipe
    opt = torch.optim.Adam(model.param_groups(rc.lr, rc.backbone_lr_mult), lr=rc.lr)
    per_image = cfg.recipe.per_image
    ds = CROGTrainDataset(fake_samples(batch, (480, 640), seed=2, per_scene=per_image),
                          cfg.model.input_size, cfg.model.word_len)
    b = CROGTrainDataset.collate([ds[i] for i in range(batch)])  # batch/per_image images
    gen = torch.Generator().manual_seed(0)
    ts = []
    for i in range(steps + 2):
        t = time.perf_counter()
        img = normalize_batch(color_jitter(b["image"], gen))
        out = model(img, b["tokens"], b["image_index"], prior_for(model, b["sentence"]))
        loss, _ = crog_loss(out, dequantize_targets(b["targets"]), cfg)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if i >= 2:
            ts.append(time.perf_counter() - t)
    med = float(np.median(ts))
    return {"batch_size": batch, "expressions_per_image": per_image, "steps": steps,
            "step_median_s": round(med, 3),
            "samples_per_s": round(batch / med, 2),
            "samples_per_s_best": round(batch / min(ts), 2)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--presets", nargs="*", default=["crog-cpu", "crog-r50"])
    ap.add_argument("--iters", type=int, default=20)
    ap.add_argument("--r50-iters", type=int, default=3)
    ap.add_argument("--train-steps", type=int, default=6)
    ap.add_argument("--train-batch", type=int, default=None)
    ap.add_argument("--checkpoint", default=str(ROOT / "models" / "crog_cpu_default.pt"))
    ap.add_argument("--backends", nargs="*", default=None,
                    help="backends compared on the checkpoint (default: every installed one)")
    ap.add_argument("--baseline", default=None,
                    help="a previous checkpoint to time against --checkpoint (default backend)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    res = {"machine": machine(threads=args.threads, torch=torch.__version__),
           "latency": {}, "train": {}}
    for name in args.presets:
        iters = args.r50_iters if name == "crog-r50" else args.iters
        res["latency"][name] = bench_latency(name, iters, args.checkpoint)
        res["latency"][name]["peak_rss_mb_after"] = round(peak_rss_mb(), 1)
    if "crog-cpu" in args.presets and Path(args.checkpoint).is_file():
        res["backends"] = bench_backends(args.backends or available_backends(), args.iters,
                                         args.checkpoint)
    if args.baseline:
        res["baseline"] = bench_baseline(args.checkpoint, args.baseline, args.iters * 2)
    cpu = get_preset("crog-cpu")
    res["train"]["crog-cpu"] = bench_train("crog-cpu", args.train_batch or cpu.recipe.batch_size,
                                           args.train_steps)
    res["peak_rss_mb"] = round(peak_rss_mb(), 1)
    res["machine"]["load_avg_end"] = round(os.getloadavg()[0], 2)
    emit("model", res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
