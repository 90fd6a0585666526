"""Evaluation metrics of referring grasp synthesis (CROG / OCID-VLG, reference §2).

* Segmentation: per-sample mask IoU, mIoU (mean over samples) and Pr@X (IoU strictly > X).
* Grasping: Jacquard-index success J@1 / J@Any: a prediction matches a GT rectangle when the
  angle gate passes and the rasterised rectangle IoU is strictly > 0.25.

Differences from CROG's official ``utils/grasp_eval.py`` (deliberate, documented):

* Angle gate: CROG rejects a pair when ``|a - b| > 30 deg and |a + b| > 30 deg``; that is NOT
  the modulo-180 test (50 vs -40 deg passes although the axes are 90 deg apart). The default
  here, ``angle_gate="wrap"``, uses the true axis difference (GR-ConvNet's test);
  ``angle_gate="crog"`` reproduces the official one.
* Rasterisation: the official code truncates the corners to int and passes x as skimage's row
  coordinate (so x is clipped at 480). Here the exact float corners are rasterised with
  ``skimage.draw.polygon`` (rows = y, cols = x), clipped to the (H, W) canvas. Only pixels
  inside the image count.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np
from skimage.draw import polygon as _sk_polygon

from crog_ros.grasp import (
    EVAL_GRASP_HEIGHT_PX,
    MIN_SIDE_PX,
    WIDTH_NORM_PX,
    _check_image_shape,
    _check_rects,
    _corners_unchecked,
)

__all__ = [
    "PR_THRESHOLDS",
    "ANGLE_TOL",
    "IOU_THRESH",
    "mask_iou",
    "precision_at",
    "angle_difference",
    "rect_iou",
    "grasp_match",
    "jacquard_success",
    "GroundingGraspMeter",
]

PR_THRESHOLDS = (0.5, 0.6, 0.7, 0.8, 0.9)
ANGLE_TOL = math.pi / 6.0  # 30 degrees
IOU_THRESH = 0.25
_GATES = ("wrap", "crog")


# --------------------------------------------------------------------------------------------
# segmentation
# --------------------------------------------------------------------------------------------
def mask_iou(pred, gt) -> float:
    """|pred & gt| / (|pred | gt| + 1e-6) on boolean masks (non-zero = True)."""
    p = np.asarray(pred).astype(bool)
    g = np.asarray(gt).astype(bool)
    if p.shape != g.shape:
        raise ValueError(f"mask shape mismatch: pred {p.shape} vs gt {g.shape}")
    inter = np.count_nonzero(p & g)
    union = np.count_nonzero(p | g)
    return float(inter / (union + 1e-6))


def _threshold_key(t: float) -> str:
    return f"{t:g}"


def precision_at(ious, thresholds: Sequence[float] = PR_THRESHOLDS) -> dict[str, float]:
    """Fraction (0..1) of IoUs STRICTLY greater than each threshold; keys "0.5" ... "0.9"."""
    arr = np.asarray(ious, dtype=np.float64).reshape(-1)
    if arr.size == 0:
        raise ValueError("precision_at needs at least one IoU value")
    if not np.all(np.isfinite(arr)):
        raise ValueError("ious contain NaN or inf values")
    return {_threshold_key(float(t)): float(np.mean(arr > float(t))) for t in thresholds}


# --------------------------------------------------------------------------------------------
# grasp rectangles
# --------------------------------------------------------------------------------------------
def angle_difference(a, b):
    """Absolute difference of two grasp-axis angles (rad) modulo pi, in [0, pi/2].

    89 deg vs -89 deg -> 2 deg. Float for scalars, array otherwise.
    """
    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    out = np.abs(np.mod(d + math.pi / 2.0, math.pi) - math.pi / 2.0)
    if out.ndim == 0:
        return float(out)
    return out


def _angle_gate_ok(pa, ga, angle_tol: float, angle_gate: str):
    """True where the pair passes the gate (broadcasts)."""
    if angle_gate == "wrap":
        return angle_difference(pa, ga) <= angle_tol
    if angle_gate == "crog":
        pa = np.asarray(pa, dtype=np.float64)
        ga = np.asarray(ga, dtype=np.float64)
        return ~((np.abs(pa - ga) > angle_tol) & (np.abs(pa + ga) > angle_tol))
    raise ValueError(f"angle_gate must be one of {_GATES}, got {angle_gate!r}")


class _Raster:
    """Pixels of one rectangle as a bool crop at (r0, c0) of the canvas."""

    __slots__ = ("r0", "c0", "r1", "c1", "mask", "count")

    def __init__(self, rect5: np.ndarray, shape: tuple[int, int]):
        if rect5[2] <= MIN_SIDE_PX or rect5[3] <= MIN_SIDE_PX:
            rr = cc = np.zeros(0, dtype=np.intp)  # zero-area: no pixel, not its outline
        else:
            corners = _corners_unchecked(rect5[None])[0]
            rr, cc = _sk_polygon(corners[:, 1], corners[:, 0], shape=shape)
        self.count = int(rr.size)
        if self.count == 0:
            self.r0 = self.c0 = self.r1 = self.c1 = 0
            self.mask = None
            return
        self.r0, self.c0 = int(rr.min()), int(cc.min())
        self.r1, self.c1 = int(rr.max()) + 1, int(cc.max()) + 1
        self.mask = np.zeros((self.r1 - self.r0, self.c1 - self.c0), dtype=bool)
        self.mask[rr - self.r0, cc - self.c0] = True

    def intersection(self, other: _Raster) -> int:
        if self.mask is None or other.mask is None:
            return 0
        r0, c0 = max(self.r0, other.r0), max(self.c0, other.c0)
        r1, c1 = min(self.r1, other.r1), min(self.c1, other.c1)
        if r0 >= r1 or c0 >= c1:
            return 0
        a = self.mask[r0 - self.r0 : r1 - self.r0, c0 - self.c0 : c1 - self.c0]
        b = other.mask[r0 - other.r0 : r1 - other.r0, c0 - other.c0 : c1 - other.c0]
        return int(np.count_nonzero(a & b))

    def iou(self, other: _Raster) -> float:
        inter = self.intersection(other)
        union = self.count + other.count - inter
        return inter / union if union > 0 else 0.0


def _one_rect(x, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 1 or arr.shape[0] < 5:
        raise ValueError(f"{name} must have shape (5,) [cx, cy, w, h, angle], got {arr.shape}")
    return _check_rects(arr[None], name, strict=False)[0]


def rect_iou(a, b, shape=(480, 640)) -> float:
    """IoU of two rotated rectangles (5,) rasterised on an (H, W) canvas; 0 if the union is 0.

    Equal to filling both polygons on the full canvas; only the bounding boxes are allocated.
    Zero-area rectangles (width or height <= MIN_SIDE_PX) are allowed and cover no pixel.
    """
    hw = _check_image_shape(shape)
    return _Raster(_one_rect(a, "a"), hw).iou(_Raster(_one_rect(b, "b"), hw))


def grasp_match(
    pred,
    gt,
    angle_tol: float = ANGLE_TOL,
    iou_thresh: float = IOU_THRESH,
    shape=(480, 640),
    angle_gate: str = "wrap",
) -> bool:
    """Jacquard match of two rectangles (5,): angle gate, then rect IoU STRICTLY > iou_thresh.

    ``angle_gate="wrap"`` (default): axis difference modulo pi <= angle_tol.
    ``angle_gate="crog"``: CROG's official (non-wrap) test, rejecting when
    ``|a - b| > tol and |a + b| > tol``.
    """
    p = _one_rect(pred, "pred")
    g = _one_rect(gt, "gt")
    if not bool(_angle_gate_ok(p[4], g[4], float(angle_tol), angle_gate)):
        return False
    return rect_iou(p, g, shape) > float(iou_thresh)


def jacquard_success(
    pred_rects,
    gt_rects,
    top_n: int | None = 1,
    crog_conventions: bool = True,
    shape=(480, 640),
    angle_gate: str = "wrap",
    angle_tol: float = ANGLE_TOL,
    iou_thresh: float = IOU_THRESH,
) -> bool:
    """Per-sample grasp success: does any of the top-n predictions match any GT rectangle?

    ``pred_rects``: (N, >=5) rows ``[cx, cy, w, h, angle, ...]`` sorted best first (as from
    :func:`crog_ros.grasp.decode_grasps`). ``gt_rects``: (M, 5) rects in RADIANS (convert the
    loader's degree rows with :func:`crog_ros.grasp.ocid_rows_to_rects`).
    ``top_n=1`` is J@1, ``top_n=None`` is J@Any (all given predictions).
    ``crog_conventions``: predicted and GT heights := EVAL_GRASP_HEIGHT_PX (20) and GT widths
    clipped to [0, WIDTH_NORM_PX] (100), as CROG's evaluator does.
    Empty predictions or empty GT -> False.
    """
    if angle_gate not in _GATES:
        raise ValueError(f"angle_gate must be one of {_GATES}, got {angle_gate!r}")
    hw = _check_image_shape(shape)
    p = np.asarray(pred_rects, dtype=np.float64)
    if p.size == 0 and p.ndim in (1, 2):
        p = np.zeros((0, 5))
    if p.ndim != 2 or p.shape[1] < 5:
        raise ValueError(
            f"pred_rects must have shape (N, >=5) [cx, cy, w, h, angle, ...], got {p.shape}"
        )
    preds = _check_rects(p, "pred_rects", strict=False)
    g = np.asarray(gt_rects, dtype=np.float64)
    if g.size == 0 and g.ndim in (1, 2):
        g = np.zeros((0, 5))
    if g.ndim != 2 or g.shape[1] != 5:
        raise ValueError(
            f"gt_rects must have shape (M, 5) [cx, cy, w, h, angle(rad)], got {g.shape} "
            "(convert OCID (M, 6) degree rows with grasp.ocid_rows_to_rects)"
        )
    gts = _check_rects(g, "gt_rects", strict=False)
    if top_n is not None:
        if int(top_n) != top_n or top_n < 1:
            raise ValueError(f"top_n must be None or a positive integer, got {top_n}")
        preds = preds[: int(top_n)]
    if preds.shape[0] == 0 or gts.shape[0] == 0:
        return False
    if crog_conventions:
        preds[:, 3] = EVAL_GRASP_HEIGHT_PX
        gts[:, 3] = EVAL_GRASP_HEIGHT_PX
        gts[:, 2] = np.clip(gts[:, 2], 0.0, WIDTH_NORM_PX)
    gate = _angle_gate_ok(preds[:, 4:5], gts[None, :, 4], float(angle_tol), angle_gate)
    if not gate.any():
        return False
    gt_rasters: dict[int, _Raster] = {}
    for i in range(preds.shape[0]):
        cols = np.flatnonzero(gate[i])
        if cols.size == 0:
            continue
        pr = _Raster(preds[i], hw)
        if pr.count == 0:
            continue
        for j in cols.tolist():
            gr = gt_rasters.get(j)
            if gr is None:
                gr = gt_rasters[j] = _Raster(gts[j], hw)
            if pr.iou(gr) > float(iou_thresh):
                return True
    return False


# --------------------------------------------------------------------------------------------
# accumulator
# --------------------------------------------------------------------------------------------
class GroundingGraspMeter:
    """Collects per-sample IoU, J@1 and J@Any (optionally per group, e.g. expression family).

    ``summary()`` returns percentages::

        {"miou": 63.1, "precision": {"0.5": ..., ..., "0.9": ...}, "j_at_1": ..., "j_at_any": ...,
         "samples": n, "grasp_samples": k, "per_group": {key: {same fields, no per_group}}}

    ``j_at_1`` / ``j_at_any`` average only over samples that reported them (``None`` if none);
    every value is ``None`` for an empty meter.
    """

    def __init__(self, thresholds: Sequence[float] = PR_THRESHOLDS):
        self.thresholds = tuple(float(t) for t in thresholds)
        self._records: list[tuple[float, float | None, float | None, str | None]] = []

    def __len__(self) -> int:
        return len(self._records)

    def add(
        self,
        iou: float,
        j_at_1: bool | None = None,
        j_at_any: bool | None = None,
        group: str | None = None,
    ) -> None:
        """Add one sample's already computed values."""
        iou = float(iou)
        if not math.isfinite(iou) or iou < 0.0 or iou > 1.0 + 1e-9:
            raise ValueError(f"iou must be a finite value in [0, 1], got {iou}")
        j1 = None if j_at_1 is None else float(bool(j_at_1))
        ja = None if j_at_any is None else float(bool(j_at_any))
        self._records.append((iou, j1, ja, None if group is None else str(group)))

    def add_sample(
        self,
        pred_mask,
        gt_mask,
        pred_grasps=None,
        gt_rects=None,
        group: str | None = None,
        **jacquard_kwargs,
    ) -> dict:
        """Compute mask IoU and (if both grasp arrays are given) J@1 / J@Any, then add them.

        ``jacquard_kwargs`` go to :func:`jacquard_success` (``crog_conventions``, ``shape``,
        ``angle_gate`` ...). Returns the per-sample dict ``{iou, j_at_1, j_at_any, group}``.
        """
        if "top_n" in jacquard_kwargs:
            raise ValueError("top_n is fixed by the meter (1 and None); do not pass it")
        iou = mask_iou(pred_mask, gt_mask)
        j1 = ja = None
        if pred_grasps is not None and gt_rects is not None:
            j1 = jacquard_success(pred_grasps, gt_rects, top_n=1, **jacquard_kwargs)
            ja = jacquard_success(pred_grasps, gt_rects, top_n=None, **jacquard_kwargs)
        self.add(iou, j1, ja, group)
        return {"iou": iou, "j_at_1": j1, "j_at_any": ja, "group": group}

    def _summarise(self, records: Iterable[tuple]) -> dict:
        records = list(records)
        keys = [_threshold_key(t) for t in self.thresholds]
        if not records:
            return {
                "miou": None,
                "precision": {k: None for k in keys},
                "j_at_1": None,
                "j_at_any": None,
                "samples": 0,
                "grasp_samples": 0,
            }
        ious = np.array([r[0] for r in records], dtype=np.float64)
        j1 = [r[1] for r in records if r[1] is not None]
        ja = [r[2] for r in records if r[2] is not None]
        prec = precision_at(ious, self.thresholds)
        return {
            "miou": 100.0 * float(ious.mean()),
            "precision": {k: 100.0 * v for k, v in prec.items()},
            "j_at_1": 100.0 * float(np.mean(j1)) if j1 else None,
            "j_at_any": 100.0 * float(np.mean(ja)) if ja else None,
            "samples": len(records),
            "grasp_samples": max(len(j1), len(ja)),
        }

    def summary(self) -> dict:
        out = self._summarise(self._records)
        groups = sorted({r[3] for r in self._records if r[3] is not None})
        out["per_group"] = {
            g: self._summarise(r for r in self._records if r[3] == g) for g in groups
        }
        return out
