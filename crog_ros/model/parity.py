"""Do two backends give the same answers? Masks and grasps of each backend against torch's on
the same images and texts (tests/test_backends.py on generated scenes, tools/backend_parity.py
on a dataset split).

Tolerances (issue 18): mask IoU >= ``MIN_MASK_IOU`` and the best grasp's centre within
``MAX_CENTRE_PX`` pixels, on every sample; a sample where one side has a grasp or a mask and the
other has none fails too.
"""
from __future__ import annotations

import numpy as np

from crog_ros.metrics import mask_iou

MIN_MASK_IOU = 0.99
MAX_CENTRE_PX = 2.0


def compare(reference, other) -> dict:
    """One sample: two ``Prediction``s -> mask IoU, best-grasp centre distance (px), score
    difference. Two empty masks count as IoU 1, and two empty grasp lists as distance 0."""
    if not reference.mask.any() and not other.mask.any():
        iou = 1.0
    else:
        iou = float(mask_iou(other.mask, reference.mask))
    a, b = np.asarray(reference.grasps), np.asarray(other.grasps)
    if len(a) == 0 and len(b) == 0:
        dist = 0.0
    elif len(a) == 0 or len(b) == 0:
        dist = float("inf")
    else:
        dist = float(np.hypot(*(a[0, :2] - b[0, :2])))
    return {"iou": iou, "centre_px": dist, "score_diff": abs(reference.score - other.score)}


def parity(predictors: dict, samples, top_k: int = 5, reference: str = "torch") -> dict:
    """``predictors``: {backend: Predictor}, ``reference`` among them; ``samples``: (rgb, text)
    pairs. Per other backend: the worst IoU, the largest centre distance, how many samples
    miss a tolerance (with the first few indices), and ``ok``."""
    ref = predictors[reference]
    rows = {name: [] for name in predictors if name != reference}
    n = with_mask = with_grasp = 0
    for rgb, text in samples:
        r = ref.predict(rgb, text, top_k=top_k)
        with_mask += bool(r.mask.any())
        with_grasp += len(r.grasps) > 0
        for name in rows:
            rows[name].append(compare(r, predictors[name].predict(rgb, text, top_k=top_k)))
        n += 1
    out = {"samples": n, "reference": reference, "reference_with_mask": with_mask,
           "reference_with_grasp": with_grasp,
           "tolerance": {"min_mask_iou": MIN_MASK_IOU, "max_centre_px": MAX_CENTRE_PX},
           "backends": {}}
    for name, res in rows.items():
        bad = [i for i, c in enumerate(res)
               if c["iou"] < MIN_MASK_IOU or c["centre_px"] > MAX_CENTRE_PX]
        ious = [c["iou"] for c in res]
        dists = [c["centre_px"] for c in res]
        out["backends"][name] = {
            "min_mask_iou": round(min(ious), 5) if res else None,
            "mean_mask_iou": round(float(np.mean(ious)), 5) if res else None,
            "max_centre_px": round(max(dists), 3) if res else None,
            "max_score_diff": round(max(c["score_diff"] for c in res), 6) if res else None,
            "failed": len(bad), "failed_samples": bad[:10], "ok": n > 0 and not bad}
    return out
