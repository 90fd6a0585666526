"""Planar grasp rectangles: conversions, dense grasp maps and peak decoding.

Pure numpy / skimage, shared by the dataset generator, the model and the grasp executor.

Conventions (OCID-VLG / CROG, see docs/interfaces.md):

* Pixel coordinates: x = column, y = row, origin top-left, image y points down.
* A rectangle is ``[cx, cy, width, height, angle]``: ``width`` is the gripper opening (|p1 - p4|),
  ``height`` is the jaw size (|p1 - p2|), ``angle`` is in RADIANS, folded to (-pi/2, pi/2];
  0 = opening axis horizontal, positive = counter-clockwise as seen on screen.
* The opening unit vector is ``u = (cos a, -sin a)`` and the jaw unit vector ``v = (sin a, cos a)``.
  Corners (OCID-VLG order, identical to ``cv2.boxPoints(((cx, cy), (w, h), -degrees(a)))``):
  ``p1 = c - w/2 u + h/2 v``, ``p2 = c - w/2 u - h/2 v``, ``p3 = c + w/2 u - h/2 v``,
  ``p4 = c + w/2 u + h/2 v``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from skimage.draw import polygon as _sk_polygon
from skimage.feature import peak_local_max
from skimage.filters import gaussian as _sk_gaussian

__all__ = [
    "WIDTH_NORM_PX",
    "EVAL_GRASP_HEIGHT_PX",
    "MAP_REFERENCE_PX",
    "MAP_SIGMA",
    "MIN_SIDE_PX",
    "Grasp2D",
    "fold_angle",
    "corners_to_rect",
    "corners_to_rects",
    "rect_to_corners",
    "rects_to_corners",
    "rects_to_ocid_rows",
    "ocid_rows_to_rects",
    "rasterise_rect",
    "draw_grasp_maps",
    "decode_grasps",
    "map_pixel_scale",
]

WIDTH_NORM_PX = 100.0
"""CROG's width normalisation: the ``wid`` map holds clip(width_px, 0, 100) / 100."""
EVAL_GRASP_HEIGHT_PX = 20.0
"""Jaw height given to every predicted (and, in the CROG evaluator, every GT) rectangle."""
MAP_REFERENCE_PX = 640.0
"""Longest side of the training images (OCID-VLG and the simulated dataset, 640x480): the
``wid`` map and the jaw height are in their pixels, whatever size the model is given."""
MAP_SIGMA = 3.0
"""Gaussian sigma (px) applied to the pos -> qua and wid maps."""
MIN_SIDE_PX = 1e-6
"""Rectangles with a width or height at or below this (px) are rejected as zero-area."""

_HALF_PI = math.pi / 2.0
_FOLD_EPS = 1e-9  # angles within this of -pi/2 are folded to +pi/2 (float noise at the wrap)


# --------------------------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------------------------
def _as_float_array(x, name: str) -> np.ndarray:
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric, got {type(x).__name__}: {exc}") from exc
    return arr


def _check_finite(arr: np.ndarray, name: str) -> None:
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contain NaN or inf values")


def _check_rects(rects, name: str = "rects", strict: bool = True) -> np.ndarray:
    """Return a (M, 5) float64 copy of ``rects`` (extra columns, e.g. quality, are dropped)."""
    arr = _as_float_array(rects, name)
    if arr.ndim != 2 or arr.shape[1] < 5:
        raise ValueError(
            f"{name} must have shape (M, 5) [cx, cy, width, height, angle] (extra columns "
            f"allowed), got shape {arr.shape}"
        )
    arr = arr[:, :5].copy()
    _check_finite(arr, name)
    if strict and arr.shape[0]:
        bad = np.flatnonzero((arr[:, 2] <= MIN_SIDE_PX) | (arr[:, 3] <= MIN_SIDE_PX))
        if bad.size:
            raise ValueError(
                f"{name}: zero-area (or negative) rectangle: width or height <= {MIN_SIDE_PX} px "
                f"at row(s) {bad[:10].tolist()}"
            )
    return arr


def _check_image_shape(shape) -> tuple[int, int]:
    try:
        h, w = (int(s) for s in shape)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"shape must be (H, W), got {shape!r}") from exc
    if h <= 0 or w <= 0:
        raise ValueError(f"shape must be positive (H, W), got {shape!r}")
    return h, w


# --------------------------------------------------------------------------------------------
# angle folding and corner conversions
# --------------------------------------------------------------------------------------------
def fold_angle(angle):
    """Fold angle(s) in radians to (-pi/2, pi/2] (a grasp is symmetric under a half turn).

    Values within 1e-9 rad of -pi/2 become +pi/2, so float noise cannot flip a vertical grasp.
    Returns a float for scalar input, else an array.
    """
    a = np.asarray(angle, dtype=np.float64)
    out = _HALF_PI - np.mod(_HALF_PI - a, math.pi)  # (-pi/2, pi/2]
    out = np.where(out <= -_HALF_PI + _FOLD_EPS, _HALF_PI, out)
    if out.ndim == 0:
        return float(out)
    return out


def corners_to_rects(corners) -> np.ndarray:
    """(M, 4, 2) corner arrays (OCID-VLG order, (x, y)) -> (M, 5) ``[cx, cy, w, h, angle]``.

    center = midpoint of p1 and p3; width = |p1 - p4|; height = |p1 - p2|;
    angle = -atan2(dy, dx) of p1 -> p4, folded to (-pi/2, pi/2] (equals OCID-VLG's
    ``atan2(dx, dy) -/+ 90 deg`` expressed in radians).
    """
    c = _as_float_array(corners, "corners")
    if c.ndim != 3 or c.shape[1:] != (4, 2):
        raise ValueError(f"corners must have shape (M, 4, 2), got shape {c.shape}")
    _check_finite(c, "corners")
    p1, p2, p3, p4 = c[:, 0], c[:, 1], c[:, 2], c[:, 3]
    center = 0.5 * (p1 + p3)
    d_open = p4 - p1
    d_jaw = p2 - p1
    width = np.hypot(d_open[:, 0], d_open[:, 1])
    height = np.hypot(d_jaw[:, 0], d_jaw[:, 1])
    bad = np.flatnonzero((width <= MIN_SIDE_PX) | (height <= MIN_SIDE_PX))
    if bad.size:
        raise ValueError(
            f"corners: zero-area rectangle (width |p1-p4| or height |p1-p2| <= {MIN_SIDE_PX} px) "
            f"at index(es) {bad[:10].tolist()}"
        )
    angle = fold_angle(-np.arctan2(d_open[:, 1], d_open[:, 0]))
    out = np.empty((c.shape[0], 5), dtype=np.float64)
    out[:, 0:2] = center
    out[:, 2] = width
    out[:, 3] = height
    out[:, 4] = angle
    return out


def corners_to_rect(corners) -> np.ndarray:
    """One (4, 2) corner array -> (5,) ``[cx, cy, w, h, angle]``; see :func:`corners_to_rects`."""
    c = _as_float_array(corners, "corners")
    if c.shape != (4, 2):
        raise ValueError(f"corners must have shape (4, 2), got shape {c.shape}")
    return corners_to_rects(c[None])[0]


def _corners_unchecked(rects: np.ndarray) -> np.ndarray:
    """(M, >=5) float64 rects -> (M, 4, 2) corners, no validation (degenerate rects allowed)."""
    cx, cy, w, h, a = (rects[:, i] for i in range(5))
    ca, sa = np.cos(a), np.sin(a)
    ux, uy = 0.5 * w * ca, -0.5 * w * sa  # w/2 * opening unit vector
    vx, vy = 0.5 * h * sa, 0.5 * h * ca  # h/2 * jaw unit vector
    out = np.empty((rects.shape[0], 4, 2), dtype=np.float64)
    out[:, 0, 0], out[:, 0, 1] = cx - ux + vx, cy - uy + vy
    out[:, 1, 0], out[:, 1, 1] = cx - ux - vx, cy - uy - vy
    out[:, 2, 0], out[:, 2, 1] = cx + ux - vx, cy + uy - vy
    out[:, 3, 0], out[:, 3, 1] = cx + ux + vx, cy + uy + vy
    return out


def rects_to_corners(rects) -> np.ndarray:
    """(M, 5) ``[cx, cy, w, h, angle]`` (extra columns ignored) -> (M, 4, 2) float64 corners.

    Exact float inverse of :func:`corners_to_rects` (no rounding), same corner order.
    """
    return _corners_unchecked(_check_rects(rects, "rects"))


def rect_to_corners(rect) -> np.ndarray:
    """One (5,) rect (extra trailing entries ignored) -> (4, 2) float64 corners."""
    r = _as_float_array(rect, "rect")
    if r.ndim != 1 or r.shape[0] < 5:
        raise ValueError(f"rect must have shape (5,) [cx, cy, w, h, angle], got shape {r.shape}")
    return _corners_unchecked(_check_rects(r[None], "rect"))[0]


def rects_to_ocid_rows(rects, target_idx) -> np.ndarray:
    """(M, 5) rects (radians) -> (M, 6) ``[cx, cy, w, h, angle_deg, target_idx]``.

    This is the OCID-VLG loader's ``grasp_rects`` form. ``target_idx`` is a scalar or (M,).
    Angles are folded to (-90, 90] degrees.
    """
    r = _check_rects(rects, "rects")
    t = _as_float_array(target_idx, "target_idx")
    if t.ndim not in (0, 1) or (t.ndim == 1 and t.shape[0] != r.shape[0]):
        raise ValueError(
            f"target_idx must be a scalar or have shape ({r.shape[0]},), got shape {t.shape}"
        )
    _check_finite(t, "target_idx")
    out = np.empty((r.shape[0], 6), dtype=np.float64)
    out[:, :4] = r[:, :4]
    out[:, 4] = np.degrees(fold_angle(r[:, 4])) if r.shape[0] else 0.0
    out[:, 5] = t
    return out


def ocid_rows_to_rects(rows) -> np.ndarray:
    """(M, >=5) OCID-VLG rows ``[cx, cy, w, h, angle_deg, ...]`` -> (M, 5) rects in radians."""
    r = _as_float_array(rows, "rows")
    if r.ndim != 2 or r.shape[1] < 5:
        raise ValueError(
            f"rows must have shape (M, 6) [cx, cy, w, h, angle_deg, target_idx], got {r.shape}"
        )
    r = _check_rects(r, "rows")
    if r.shape[0]:
        r[:, 4] = fold_angle(np.radians(r[:, 4]))
    return r


# --------------------------------------------------------------------------------------------
# rasterisation and dense maps
# --------------------------------------------------------------------------------------------
def rasterise_rect(rect, shape) -> tuple[np.ndarray, np.ndarray]:
    """Pixel (rows, cols) inside one rectangle, clipped to the image ``shape`` = (H, W).

    Uses ``skimage.draw.polygon`` on the exact float corners (a pixel is inside when its
    centre, at integer coordinates, is inside or on the boundary). Degenerate rectangles give
    empty arrays.
    """
    h, w = _check_image_shape(shape)
    r = _check_rects(np.atleast_2d(_as_float_array(rect, "rect")), "rect", strict=False)
    if r.shape[0] != 1:
        raise ValueError(f"rect must have shape (5,), got {np.shape(rect)}")
    c = _corners_unchecked(r)[0]
    return _sk_polygon(c[:, 1], c[:, 0], shape=(h, w))


GAUSSIAN_TRUNCATE = 4.0  # skimage / scipy default: the kernel reaches int(4 sigma + 0.5) px


def _gaussian(img: np.ndarray, sigma: float) -> np.ndarray:
    """skimage's gaussian (mode "nearest") of a map that is zero outside a few rectangles,
    filtered only over their bounding box plus the kernel radius: beyond that the result is
    exactly zero, and inside it every pixel sees the same neighbourhood (the crop's own edge
    rows are zero, as the image is there). Identical output, a fraction of the full-frame
    cost (the maps are rebuilt for every training sample)."""
    out = np.zeros(img.shape, np.float32)
    if sigma <= 0:
        out[...] = img
        return out
    rows, cols = np.nonzero(np.any(img != 0, axis=1))[0], np.nonzero(np.any(img != 0, axis=0))[0]
    if not rows.size:
        return out
    r = int(GAUSSIAN_TRUNCATE * sigma + 0.5) + 1
    y0, y1 = max(rows[0] - r, 0), min(rows[-1] + r + 1, img.shape[0])
    x0, x1 = max(cols[0] - r, 0), min(cols[-1] + r + 1, img.shape[1])
    out[y0:y1, x0:x1] = _sk_gaussian(img[y0:y1, x0:x1].astype(np.float64), sigma=sigma,
                                     mode="nearest", preserve_range=True,
                                     truncate=GAUSSIAN_TRUNCATE)
    return out


def draw_grasp_maps(
    rects,
    shape,
    width_norm: float = WIDTH_NORM_PX,
    sigma: float = MAP_SIGMA,
) -> dict[str, np.ndarray]:
    """Dense training maps for the GT rectangles of one object (OCID-VLG/CROG, ref. §3.2-3.3).

    Each rectangle is drawn shrunk to HALF its opening width (full jaw height); later rectangles
    overwrite earlier ones. Returns float32 (H, W) maps:
    ``pos`` (1 inside), ``qua`` = gaussian(pos, sigma), ``ang`` (rad, 0 outside),
    ``sin`` = sin(2 ang), ``cos`` = cos(2 ang) (so 0 / 1 outside),
    ``wid`` = gaussian(clip(w, 0, width_norm) / width_norm, sigma). ``sigma`` = 0 disables blur.
    """
    h, w = _check_image_shape(shape)
    r = _check_rects(rects, "rects")
    width_norm = float(width_norm)
    if not math.isfinite(width_norm) or width_norm <= 0:
        raise ValueError(f"width_norm must be a positive number, got {width_norm}")
    sigma = float(sigma)
    if not math.isfinite(sigma) or sigma < 0:
        raise ValueError(f"sigma must be >= 0, got {sigma}")
    pos = np.zeros((h, w), dtype=np.float32)
    ang = np.zeros((h, w), dtype=np.float32)
    wid = np.zeros((h, w), dtype=np.float32)
    if r.shape[0]:
        half = r.copy()
        half[:, 2] *= 0.5
        corners = _corners_unchecked(half)
        angles = fold_angle(r[:, 4])
        widths = np.clip(r[:, 2], 0.0, width_norm) / width_norm
        for i in range(r.shape[0]):
            rr, cc = _sk_polygon(corners[i, :, 1], corners[i, :, 0], shape=(h, w))
            pos[rr, cc] = 1.0
            ang[rr, cc] = angles[i]
            wid[rr, cc] = widths[i]
    # sin / cos only where the angle is not 0 (elsewhere they are 0 and 1): the same maps
    turned = ang != 0
    ang64 = ang[turned].astype(np.float64)
    sin, cos = np.zeros((h, w), np.float32), np.ones((h, w), np.float32)
    sin[turned], cos[turned] = np.sin(2.0 * ang64), np.cos(2.0 * ang64)
    return {"pos": pos, "qua": _gaussian(pos, sigma), "ang": ang, "sin": sin, "cos": cos,
            "wid": _gaussian(wid, sigma)}


def decode_grasps(
    qua,
    sin,
    cos,
    wid,
    num_peaks: int | None = None,
    min_distance: int = 2,
    threshold: float = 0.4,
    width_norm: float = WIDTH_NORM_PX,
    height: float = EVAL_GRASP_HEIGHT_PX,
    pixel_scale: float = 1.0,
) -> np.ndarray:
    """Grasp rectangles from dense maps, CROG's ``detect_grasps``.

    Peaks of ``qua`` via ``skimage.feature.peak_local_max(min_distance, threshold_abs=threshold,
    num_peaks)`` (quality strictly above ``threshold``; ``num_peaks=None`` keeps all; skimage's
    default ``exclude_border=min_distance`` applies). At each peak (row, col):
    angle = atan2(sin, cos) / 2 in (-pi/2, pi/2], width = max(wid, 0) * width_norm * pixel_scale,
    height = height * pixel_scale. ``pixel_scale`` converts the maps' training-image pixels to
    the pixels of the image the maps were warped to (:func:`map_pixel_scale`).

    Returns (N, 6) float64 rows ``[cx, cy, width_px, height_px, angle, quality]`` with
    cx = col, cy = row, sorted best first; (0, 6) when nothing passes.
    """
    maps = {}
    for name, m in (("qua", qua), ("sin", sin), ("cos", cos), ("wid", wid)):
        arr = _as_float_array(m, name)
        if arr.ndim != 2:
            raise ValueError(f"{name} map must be 2-D (H, W), got shape {arr.shape}")
        maps[name] = arr
    shapes = {k: v.shape for k, v in maps.items()}
    if len(set(shapes.values())) != 1:
        raise ValueError(f"mismatched map shapes: {shapes}")
    for name, arr in maps.items():
        _check_finite(arr, f"{name} map values")
    if num_peaks is not None:
        if int(num_peaks) != num_peaks or num_peaks < 0:
            raise ValueError(f"num_peaks must be None or a non-negative integer, got {num_peaks}")
        num_peaks = int(num_peaks)
        if num_peaks == 0:
            return np.zeros((0, 6), dtype=np.float64)
    if int(min_distance) != min_distance or min_distance < 1:
        raise ValueError(f"min_distance must be a positive integer, got {min_distance}")
    if not math.isfinite(float(threshold)):
        raise ValueError(f"threshold must be finite, got {threshold}")
    if not (math.isfinite(float(pixel_scale)) and pixel_scale > 0):
        raise ValueError(f"pixel_scale must be a positive number, got {pixel_scale}")
    q = maps["qua"]
    peaks = peak_local_max(
        q,
        min_distance=int(min_distance),
        threshold_abs=float(threshold),
        num_peaks=np.inf if num_peaks is None else num_peaks,
    )
    if len(peaks) == 0:
        return np.zeros((0, 6), dtype=np.float64)
    rows, cols = peaks[:, 0], peaks[:, 1]
    quality = q[rows, cols]
    order = np.argsort(-quality, kind="stable")
    rows, cols, quality = rows[order], cols[order], quality[order]
    out = np.empty((rows.shape[0], 6), dtype=np.float64)
    out[:, 0] = cols
    out[:, 1] = rows
    out[:, 2] = np.maximum(maps["wid"][rows, cols], 0.0) * float(width_norm) * float(pixel_scale)
    out[:, 3] = float(height) * float(pixel_scale)
    out[:, 4] = np.arctan2(maps["sin"][rows, cols], maps["cos"][rows, cols]) / 2.0
    out[:, 5] = quality
    return out


def map_pixel_scale(shape, reference_px: float = MAP_REFERENCE_PX) -> float:
    """Pixels of an (H, W) image per training-image pixel of the grasp maps.

    The model sees every image letterboxed (scaled by input_size / max(H, W)), so an object
    looks the same to it at any resolution and its widths come out in the pixels of a
    ``reference_px``-long training image; in this image they are max(H, W) / reference_px
    times that (2 at 1280x960 and 1280x720, 0.5 at 320x240)."""
    h, w = _check_image_shape(shape)
    return max(h, w) / float(reference_px)


# --------------------------------------------------------------------------------------------
# value type
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Grasp2D:
    """One planar grasp in image pixels; ``angle`` in radians (see module conventions)."""

    cx: float
    cy: float
    width: float
    height: float
    angle: float
    quality: float = 1.0

    def __post_init__(self) -> None:
        for f in ("cx", "cy", "width", "height", "angle", "quality"):
            v = float(getattr(self, f))
            if not math.isfinite(v):
                raise ValueError(f"Grasp2D.{f} must be finite, got {v}")
            object.__setattr__(self, f, v)

    @property
    def angle_deg(self) -> float:
        return math.degrees(self.angle)

    def as_rect(self) -> np.ndarray:
        """(5,) ``[cx, cy, width, height, angle]``."""
        return np.array([self.cx, self.cy, self.width, self.height, self.angle], dtype=np.float64)

    def as_row(self) -> np.ndarray:
        """(6,) ``[cx, cy, width, height, angle, quality]`` (a :func:`decode_grasps` row)."""
        return np.array(
            [self.cx, self.cy, self.width, self.height, self.angle, self.quality],
            dtype=np.float64,
        )

    @classmethod
    def from_row(cls, row) -> Grasp2D:
        """From a (5,) rect or a (6,) decode row."""
        r = _as_float_array(row, "row")
        if r.ndim != 1 or r.shape[0] not in (5, 6):
            raise ValueError(
                f"row must have shape (5,) or (6,) [cx, cy, w, h, angle(, quality)], got {r.shape}"
            )
        return cls(*r.tolist())

    def corners(self) -> np.ndarray:
        """(4, 2) float64 corners (raises ValueError for a zero-area grasp)."""
        return rect_to_corners(self.as_rect())
