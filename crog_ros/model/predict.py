"""`crog predict`: one image + one referring expression -> mask, ranked grasps (JSON) + overlay."""
from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from pathlib import Path


def add_parser(subparsers) -> argparse.ArgumentParser:
    from .backends import add_backend_arguments

    p = subparsers.add_parser("predict", help="predict mask and grasps for one image and text",
                              description=__doc__)
    p.add_argument("--rgb", required=True, help="colour image (PNG/JPEG)")
    p.add_argument("--depth", default=None, help="depth image (accepted for the RGB-D interface; "
                   "CROG is RGB-only, only its size is checked)")
    p.add_argument("--text", required=True, help="referring expression")
    p.add_argument("--checkpoint", default=None, help="default: models/crog_cpu_default.pt")
    p.add_argument("--out", default=None, help="overlay PNG to write")
    p.add_argument("--top-k", type=int, default=5)
    p.add_argument("--threads", type=int, default=None, help="torch (and the backend's) CPU "
                   "threads")
    p.add_argument("--interop-threads", type=int, default=None, help="torch inter-op threads")
    p.add_argument("--device", default="cpu")
    add_backend_arguments(p)
    p.add_argument("--no-selector", action="store_true",
                   help="decode without the checkpoint's object selector (the network alone)")
    p.add_argument("--name-prior", default="auto", metavar="auto|off|DIR",
                   help="sentence encoder that reads names the model never learned as its "
                        "catalog's (model/names.py)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    import cv2
    import numpy as np

    from .overlay import draw_overlay
    from .predictor import Predictor

    bgr = cv2.imread(args.rgb, cv2.IMREAD_COLOR)
    if bgr is None:
        raise FileNotFoundError(f"cannot read image {args.rgb}")
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    if args.depth:
        depth = cv2.imread(args.depth, cv2.IMREAD_UNCHANGED)
        if depth is None:
            raise FileNotFoundError(f"cannot read depth image {args.depth}")
        if depth.shape[:2] != rgb.shape[:2]:
            raise ValueError(f"depth {depth.shape[1]}x{depth.shape[0]} does not match colour "
                             f"{rgb.shape[1]}x{rgb.shape[0]}")
    pred = Predictor.load(args.checkpoint, device=args.device, num_threads=args.threads,
                          use_selector=not args.no_selector, backend=args.backend,
                          exported=args.exported, interop_threads=args.interop_threads,
                          name_prior=args.name_prior)
    readings = pred.name_readings(args.text)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res, k = pred.predict_best(rgb, [r.text for r in readings], top_k=args.top_k)
    substitutions = readings[k].substitutions
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    out = {
        "text": args.text,
        "read_as": [s.describe() for s in substitutions],
        "readings_tried": [r.text for r in readings],
        "backend": args.backend,
        "mask_area": int(res.mask.sum()),
        "grounding_score": round(float(res.score), 4),
        "category_support": (None if res.category_support is None
                             else round(float(res.category_support), 4)),
        "truncated": bool(res.truncated),
        "grasps": [
            {"cx": round(float(g[0]), 2), "cy": round(float(g[1]), 2),
             "width": round(float(g[2]), 2), "height": round(float(g[3]), 2),
             "angle": round(float(g[4]), 4), "angle_deg": round(math.degrees(float(g[4])), 2),
             "quality": round(float(g[5]), 4)}
            for g in np.asarray(res.grasps)
        ],
    }
    if args.out:
        img = draw_overlay(rgb, res.mask, res.grasps, text=res.text, score=res.score,
                           top_k=args.top_k)
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(args.out), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        out["overlay"] = str(args.out)
    print(json.dumps(out, indent=2))
    return 0
