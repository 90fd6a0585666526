"""Grasp rectangles from an object's mask alone (pure numpy): the geometric candidates.

Used by the executor when the network gives too few feasible grasps, and by evaluation as the
"ground-truth mask -> geometric grasps" baseline. For a set of closing directions (the mask's
principal axes first, then evenly spaced ones) the mask is cut into jaw-wide slices across that
direction; each slice's chord is a candidate whose contacts are antipodal when the contour at
both ends runs square to the closing line (its normal within the friction cone). Rectangles
follow grasp.py's conventions, in the pixels of the mask given.
"""
from __future__ import annotations

import math

import numpy as np

from crog_ros.grasp import EVAL_GRASP_HEIGHT_PX, fold_angle

REFERENCE_WIDTH_PX = 640  # the image width the pixel defaults below are chosen for


def lsq_slope(x: np.ndarray, y: np.ndarray) -> float:
    """Least-squares slope of y over x (what polyfit(x, y, 1)[0] gives)."""
    n = len(x)
    xc = x - x.sum() / n  # x.mean() without its per-call overhead (called per slice)
    return float(xc @ (y - y.sum() / n) / (xc @ xc))


def _median(x: np.ndarray) -> float:
    """np.median of a short 1-D array, without its per-call overhead (a slice has ~20 rows)."""
    x = np.sort(x)
    k = len(x) // 2
    return float(x[k]) if len(x) % 2 else 0.5 * float(x[k - 1] + x[k])


def _distinct(rows: np.ndarray, min_distance_px: float, min_angle: float) -> np.ndarray:
    keep: list[int] = []
    for i in range(len(rows)):
        same = False
        for k in keep:
            near = math.hypot(rows[i, 0] - rows[k, 0], rows[i, 1] - rows[k, 1]) < min_distance_px
            turn = abs(fold_angle(rows[i, 4] - rows[k, 4]))
            if near and turn < min_angle:
                same = True
                break
        if not same:
            keep.append(i)
    return rows[keep]


def geometric_grasps(mask, depth=None, K=None, max_grasps: int = 12, directions: int = 12,
                     jaw_px: float | None = None, margin_m: float = 0.005,
                     stroke_m: float | None = 0.085, friction_deg: float = 20.0,
                     min_pixels: int = 30, min_distance_px: float | None = None,
                     min_angle: float = math.radians(20.0)) -> np.ndarray:
    """Antipodal grasp rectangles on the mask, best first: (N, 6) rows
    ``[cx, cy, width_px, height_px, angle, quality]`` (grasp.decode_grasps's form).

    ``depth`` (metres, registered to the mask) and ``K`` (3x3 intrinsics) turn the metric
    defaults into pixels at the object's depth: ``margin_m`` added to the chord on each side,
    the jaw height (the pad width, 22 mm) and the ``stroke_m`` limit on the chord; without them
    the pixel defaults are scaled from a 640-px-wide image. ``quality`` in (0, 1] rates how
    antipodal the contacts are and how central the slice is. Empty (0, 6) when the mask has
    fewer than ``min_pixels`` pixels.
    """
    m = np.asarray(mask, bool)
    if m.ndim != 2:
        raise ValueError(f"mask must be 2-D (H, W), got shape {m.shape}")
    ys, xs = np.nonzero(m)
    if len(xs) < min_pixels:
        return np.zeros((0, 6))
    px_per_m = None
    if depth is not None and K is not None:
        d = np.asarray(depth, float)
        if d.shape != m.shape:
            raise ValueError(f"depth {d.shape} does not match the mask {m.shape}")
        dz = d[ys, xs]
        dz = dz[np.isfinite(dz) & (dz > 0)]
        if dz.size:
            Km = np.asarray(K, float).reshape(3, 3)
            px_per_m = 0.5 * (Km[0, 0] + Km[1, 1]) / float(np.median(dz))
    scale = m.shape[1] / REFERENCE_WIDTH_PX
    if px_per_m is not None:
        jaw = jaw_px or 0.022 * px_per_m
        margin = margin_m * px_per_m
        max_chord = (stroke_m - 2 * margin_m) * px_per_m if stroke_m else math.inf
    else:
        jaw = jaw_px or EVAL_GRASP_HEIGHT_PX * scale
        margin = 5.0 * scale
        max_chord = math.inf
    min_distance_px = min_distance_px if min_distance_px is not None else 10.0 * scale
    cx0, cy0 = xs.mean(), ys.mean()
    X, Y = xs - cx0, ys - cy0
    cov = np.cov(np.stack([X, Y]))
    evals, evecs = np.linalg.eigh(cov)
    minor = evecs[:, 0]  # the narrow direction: the first axis to close along
    # image angle a of an opening axis u = (cos a, -sin a)
    a_minor = math.atan2(-minor[1], minor[0])
    angles = [a_minor, a_minor + math.pi / 2]
    angles += [a_minor + k * math.pi / directions for k in range(1, directions)]
    tan_cone = math.tan(math.radians(friction_deg))
    rows = []
    for n_dir, a in enumerate(angles):
        u = np.array([math.cos(a), -math.sin(a)])
        v = np.array([math.sin(a), math.cos(a)])
        # pixels sorted across the closing line: a slice is a contiguous run, and within it
        # the rows (pv rounded) are runs too
        across = X * v[0] + Y * v[1]
        order = np.argsort(across, kind="stable")
        pv, pu = across[order], (X * u[0] + Y * u[1])[order]
        row = np.round(pv)
        lo, hi = pv[0], pv[-1]
        extent = max(hi - lo, 1e-6)
        for o in np.arange(lo + jaw / 2, hi - jaw / 2 + 1e-6, max(jaw / 2, 1.0)):
            i0 = np.searchsorted(pv, o - jaw / 2, side="left")
            i1 = np.searchsorted(pv, o + jaw / 2, side="right")
            if i1 - i0 < 4:
                continue
            su, sv = pu[i0:i1], row[i0:i1]
            starts = np.concatenate(([0], np.flatnonzero(sv[1:] != sv[:-1]) + 1))
            if len(starts) < 3:
                continue
            bins = sv[starts]
            lefts = np.minimum.reduceat(su, starts)
            rights = np.maximum.reduceat(su, starts)
            chord = _median(rights - lefts)
            if chord > max_chord or chord < 2:
                continue
            # contour slope at each contact: normal within the friction cone of the closing line
            slope_l, slope_r = abs(lsq_slope(bins, lefts)), abs(lsq_slope(bins, rights))
            if max(slope_l, slope_r) > tan_cone:
                continue
            antipodal = 1.0 - 0.5 * (slope_l + slope_r) / tan_cone
            central = 1.0 - abs(o - 0.5 * (lo + hi)) / (extent / 2)
            axis_bonus = 1.0 if n_dir == 0 else 0.9 if n_dir == 1 else 0.8
            mid_u = 0.5 * (_median(lefts) + _median(rights))
            c = np.array([cx0, cy0]) + mid_u * u + o * v
            if not m[int(round(np.clip(c[1], 0, m.shape[0] - 1))),
                     int(round(np.clip(c[0], 0, m.shape[1] - 1)))]:
                continue  # the chord's middle is off the object (a concave mask)
            quality = max(1e-3, antipodal * (0.5 + 0.5 * central) * axis_bonus)
            rows.append([c[0], c[1], chord + 2 * margin, jaw, float(fold_angle(a)), quality])
    if not rows:
        return np.zeros((0, 6))
    out = np.array(rows, float)
    out = out[np.argsort(-out[:, 5], kind="stable")]
    return _distinct(out, min_distance_px, min_angle)[:max_grasps]
