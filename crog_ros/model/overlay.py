"""One overlay renderer for `crog predict`, `crog evaluate --show` and the perception node."""
from __future__ import annotations

import cv2
import numpy as np

from crog_ros import grasp as G

MASK_COLOR = (0, 200, 255)  # RGB
GT_MASK_COLOR = (255, 0, 200)
BEST_COLOR = (255, 40, 40)
OTHER_COLOR = (255, 200, 0)
GT_GRASP_COLOR = (40, 220, 40)


def _draw_rect(img: np.ndarray, rect, color, thickness: int) -> None:
    corners = G.rects_to_corners(np.asarray(rect, np.float64)[None, :5])[0]
    pts = np.round(corners).astype(np.int32).reshape(-1, 1, 2)
    cv2.polylines(img, [pts], True, color, thickness, cv2.LINE_AA)
    # jaw edges (p1-p2, p3-p4) thicker: where the fingers close
    for a, b in ((0, 1), (2, 3)):
        cv2.line(img, tuple(int(v) for v in pts[a, 0]), tuple(int(v) for v in pts[b, 0]), color,
                 thickness + 1, cv2.LINE_AA)


def _text(img: np.ndarray, text: str, org, scale: float = 0.5) -> None:
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA)


def draw_overlay(rgb: np.ndarray, mask: np.ndarray | None = None, grasps=None, text: str = "",
                 score: float | None = None, top_k: int = 3, gt_mask: np.ndarray | None = None,
                 gt_grasps=None, alpha: float = 0.45) -> np.ndarray:
    """RGB uint8 (H, W, 3) copy with the predicted mask tinted, the top-k grasps drawn (best in
    red, thicker; jaws drawn bold), optional ground truth (mask outline magenta, grasps green)
    and the expression / score as text. ``grasps`` rows ``[cx, cy, w, h, angle(rad), q]``."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"rgb must be (H, W, 3), got {rgb.shape}")
    out = rgb.astype(np.uint8).copy()
    if mask is not None and np.any(mask):
        m = np.asarray(mask, bool)
        tint = np.array(MASK_COLOR, np.float32)
        out[m] = (out[m].astype(np.float32) * (1 - alpha) + tint * alpha).astype(np.uint8)
        cnts, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(out, cnts, -1, MASK_COLOR, 1, cv2.LINE_AA)
    if gt_mask is not None and np.any(gt_mask):
        cnts, _ = cv2.findContours(np.asarray(gt_mask, np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(out, cnts, -1, GT_MASK_COLOR, 1, cv2.LINE_AA)
    if gt_grasps is not None:
        gt = np.asarray(gt_grasps, np.float64)
        for r in (gt.reshape(-1, gt.shape[-1]) if gt.size else []):
            if r[2] > 0 and r[3] > 0:
                _draw_rect(out, r, GT_GRASP_COLOR, 1)
    if grasps is not None and len(grasps):
        g = np.asarray(grasps, np.float64)[:top_k]
        for i in range(len(g) - 1, -1, -1):
            if g[i, 2] > 0 and g[i, 3] > 0:
                _draw_rect(out, g[i], BEST_COLOR if i == 0 else OTHER_COLOR, 2 if i == 0 else 1)
    label = text if len(text) <= 70 else text[:67] + "..."
    if score is not None:
        label = f"{label}  [{score:.2f}]"
    if label:
        _text(out, label, (6, 18))
    return out
