"""Where a model's masks go wrong: for evenly spaced samples of a split, which object the
predicted mask overlaps best (the target, another object of the target's category, another
category, nothing), overall and per expression family. Prints JSON.

    .venv/bin/python tools/grounding_errors.py --data data/synth --split val --samples 300
"""
import argparse
import collections
import json

import cv2
import numpy as np
from tqdm import tqdm

from crog_ros.data.ocid import MASK_DIR, OCIDVLGDataset, read_image
from crog_ros.metrics import mask_iou
from crog_ros.model.predictor import Predictor


def outcome(mask: np.ndarray, seg: np.ndarray, semantic: np.ndarray, target_uid: int,
            target_class: int) -> str:
    if not mask.any():
        return "empty"
    best, best_iou = None, 0.0
    for uid in np.unique(seg[mask]):
        if uid == 0:
            continue
        iou = mask_iou(mask, seg == uid)
        if iou > best_iou:
            best, best_iou = int(uid), iou
    if best is None:
        return "background"
    if best == target_uid:
        return "target" if best_iou >= 0.5 else "target, IoU < 0.5"
    category = int(np.bincount(semantic[seg == best]).argmax())
    return "same category" if category == target_class else "other category"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default="data/synth")
    ap.add_argument("--split", default="val")
    ap.add_argument("--version", default="multiple")
    ap.add_argument("--samples", type=int, default=300)
    ap.add_argument("--checkpoint", default=None, help="default: the shipped model")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    predictor = Predictor.load(args.checkpoint, num_threads=args.threads)
    ds = OCIDVLGDataset(args.data, args.split, args.version, with_depth=False,
                        with_semantic=True)
    picked = np.unique(np.linspace(0, len(ds) - 1, args.samples).round().astype(int))
    total, per_family = collections.Counter(), collections.defaultdict(collections.Counter)
    for n in tqdm(picked, desc="grounding errors", unit="sample"):
        sample, item = ds[int(n)], ds.items[int(n)]
        seq, im = item["image_filename"].split(",")
        seg = read_image(ds.root / seq / MASK_DIR / im, cv2.IMREAD_UNCHANGED)
        if seg.ndim == 3:
            seg = seg[:, :, 0]
        mask = predictor.predict(sample["img"], sample["sentence"]).mask.astype(bool)
        kind = outcome(mask, seg, sample["semantic"], sample["objID"], sample["target_class"])
        total[kind] += 1
        per_family[sample["family"]][kind] += 1
    print(json.dumps({"samples": len(picked), "all": dict(total),
                      "per_family": {k: dict(v) for k, v in sorted(per_family.items())}},
                     indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
