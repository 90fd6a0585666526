"""Tests of crog_ros.grasp (rectangle conventions, maps, decoding)."""
import math

import cv2
import numpy as np
import pytest

from crog_ros import grasp as G
from crog_ros.grasp import (
    EVAL_GRASP_HEIGHT_PX,
    MAP_SIGMA,
    WIDTH_NORM_PX,
    Grasp2D,
    corners_to_rect,
    corners_to_rects,
    decode_grasps,
    draw_grasp_maps,
    fold_angle,
    ocid_rows_to_rects,
    rect_to_corners,
    rects_to_corners,
    rects_to_ocid_rows,
)


def random_rects(n, seed=0):
    rng = np.random.default_rng(seed)
    return np.column_stack(
        [
            rng.uniform(0, 640, n),
            rng.uniform(0, 480, n),
            rng.uniform(1, 150, n),
            rng.uniform(1, 60, n),
            rng.uniform(-math.pi / 2, math.pi / 2, n),
        ]
    )


def ocid_reference_angle_deg(c):
    """The OCID-VLG loader's literal formula (reference §3.1)."""
    p1, p4 = c[0], c[3]
    t = math.degrees(math.atan2(p4[0] - p1[0], p4[1] - p1[1]))
    return t - 90 if t > 0 else t + 90


def test_constants():
    assert WIDTH_NORM_PX == 100.0
    assert EVAL_GRASP_HEIGHT_PX == 20.0
    assert MAP_SIGMA == 3.0


def test_axis_aligned_rect():
    # opening along +x: p1 -> p4 horizontal (width 40), p1 -> p2 vertical (jaw 10)
    c = np.array([[80.0, 105.0], [80.0, 95.0], [120.0, 95.0], [120.0, 105.0]])
    r = corners_to_rect(c)
    np.testing.assert_allclose(r, [100.0, 100.0, 40.0, 10.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(rect_to_corners(r), c, atol=1e-12)


def test_vertical_rect_angle_is_plus_half_pi():
    # opening along the image y axis, either direction -> +pi/2 (never -pi/2)
    down = np.array([[55.0, 40.0], [45.0, 40.0], [45.0, 60.0], [55.0, 60.0]])
    up = down[[2, 3, 0, 1]]
    for c in (down, up):
        r = corners_to_rect(c)
        np.testing.assert_allclose(r[:4], [50.0, 50.0, 20.0, 10.0], atol=1e-12)
        assert r[4] == pytest.approx(math.pi / 2, abs=1e-12)


def test_rotated_45_deg_counter_clockwise_on_screen():
    # opening axis points up-right on screen (dx > 0, dy < 0 with y down) -> +45 deg
    c = np.array([[95.0, 115.0], [85.0, 105.0], [105.0, 85.0], [115.0, 95.0]])
    r = corners_to_rect(c)
    np.testing.assert_allclose(
        r, [100.0, 100.0, 20 * math.sqrt(2), 10 * math.sqrt(2), math.pi / 4], atol=1e-12
    )
    assert math.degrees(r[4]) == pytest.approx(ocid_reference_angle_deg(c))
    np.testing.assert_allclose(rect_to_corners(r), c, atol=1e-12)
    # mirrored (opening down-right) -> -45 deg
    m = c.copy()
    m[:, 1] = 200.0 - m[:, 1]
    assert corners_to_rect(m)[4] == pytest.approx(-math.pi / 4, abs=1e-12)


def test_matches_ocid_formula_and_cv2_boxpoints():
    rects = random_rects(300, seed=1)
    corners = rects_to_corners(rects)
    for r, c in zip(rects, corners, strict=True):
        assert math.degrees(corners_to_rect(c)[4]) == pytest.approx(
            ocid_reference_angle_deg(c), abs=1e-7
        )
        box = cv2.boxPoints(((r[0], r[1]), (r[2], r[3]), -math.degrees(r[4])))
        np.testing.assert_allclose(box, c, atol=1e-3)


def test_round_trip_random_1000():
    rects = random_rects(1000, seed=2)
    back = corners_to_rects(rects_to_corners(rects))
    np.testing.assert_allclose(back, rects, atol=1e-6)
    assert back.shape == (1000, 5)
    # single-rect forms agree with the vectorised ones
    np.testing.assert_allclose(corners_to_rect(rect_to_corners(rects[7])), rects[7], atol=1e-6)


def test_round_trip_wrap_boundary():
    base = [320.3, 240.7, 61.0, 17.0]
    r = corners_to_rect(rect_to_corners(base + [math.pi / 2]))
    assert r[4] == pytest.approx(math.pi / 2, abs=1e-9)
    # -pi/2 is the same grasp axis and folds to +pi/2; corners describe the same rectangle
    r2 = corners_to_rect(rect_to_corners(base + [-math.pi / 2]))
    np.testing.assert_allclose(r2, base + [math.pi / 2], atol=1e-6)
    # an angle outside the range folds (pi/4 + pi -> pi/4)
    r3 = corners_to_rect(rect_to_corners(base + [math.pi / 4 + math.pi]))
    assert r3[4] == pytest.approx(math.pi / 4, abs=1e-9)


def test_fold_angle():
    assert fold_angle(-math.pi / 2) == pytest.approx(math.pi / 2)
    assert fold_angle(math.pi) == pytest.approx(0.0, abs=1e-12)
    assert fold_angle(-math.pi / 2 + 1e-12) == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(fold_angle([0.1, 0.1 + math.pi, -0.1 - math.pi]), [0.1, 0.1, -0.1])


def test_empty_batches():
    assert corners_to_rects(np.zeros((0, 4, 2))).shape == (0, 5)
    assert rects_to_corners(np.zeros((0, 5))).shape == (0, 4, 2)
    assert rects_to_ocid_rows(np.zeros((0, 5)), 3).shape == (0, 6)


def test_ocid_rows():
    rects = np.array([[10.0, 20.0, 30.0, 8.0, math.pi / 6], [1.0, 2.0, 3.0, 4.0, -math.pi / 4]])
    rows = rects_to_ocid_rows(rects, 5)
    np.testing.assert_allclose(rows, [[10, 20, 30, 8, 30, 5], [1, 2, 3, 4, -45, 5]], atol=1e-9)
    rows2 = rects_to_ocid_rows(rects, [1, 2])
    np.testing.assert_array_equal(rows2[:, 5], [1, 2])
    np.testing.assert_allclose(ocid_rows_to_rects(rows), rects, atol=1e-12)
    with pytest.raises(ValueError, match="target_idx"):
        rects_to_ocid_rows(rects, [1, 2, 3])


def test_draw_maps_single_rect():
    rect = np.array([[100.0, 80.0, 60.0, 20.0, 0.3]])
    m = draw_grasp_maps(rect, (160, 200))
    assert set(m) == {"pos", "qua", "ang", "sin", "cos", "wid"}
    for v in m.values():
        assert v.dtype == np.float32 and v.shape == (160, 200)
    pos = m["pos"]
    # half the opening width (30) times the full jaw height (20) ~ 600 px
    assert 560 <= pos.sum() <= 640
    assert pos[80, 100] == 1.0
    # a point on the opening axis at 20 px from the centre is outside (half width 15)
    u = np.array([math.cos(0.3), -math.sin(0.3)])
    x, y = np.rint(np.array([100.0, 80.0]) + 20 * u).astype(int)
    assert pos[y, x] == 0.0
    x, y = np.rint(np.array([100.0, 80.0]) + 10 * u).astype(int)
    assert pos[y, x] == 1.0
    # quality peaks at the centre
    peak = np.unravel_index(np.argmax(m["qua"]), m["qua"].shape)
    assert abs(peak[0] - 80) <= 1 and abs(peak[1] - 100) <= 1
    assert m["qua"].max() > 0.9
    # angle encoding inside / outside
    assert m["ang"][80, 100] == pytest.approx(0.3)
    assert m["sin"][80, 100] == pytest.approx(math.sin(0.6), abs=1e-6)
    assert m["cos"][80, 100] == pytest.approx(math.cos(0.6), abs=1e-6)
    assert m["ang"][0, 0] == 0.0 and m["sin"][0, 0] == 0.0 and m["cos"][0, 0] == 1.0
    assert m["wid"][80, 100] == pytest.approx(0.6, abs=0.01)
    assert m["wid"][0, 0] == 0.0


def test_draw_maps_width_clip_overwrite_and_clipping():
    rects = np.array(
        [
            [50.0, 50.0, 80.0, 30.0, 0.0],  # earlier
            [50.0, 50.0, 250.0, 10.0, math.pi / 2],  # later: overwrites, width clipped to 100
            [0.0, 0.0, 40.0, 40.0, 0.0],  # partly outside the image: clipped, no error
        ]
    )
    m = draw_grasp_maps(rects, (100, 120), sigma=0)
    assert m["ang"][50, 50] == pytest.approx(math.pi / 2)
    assert m["wid"][50, 50] == pytest.approx(1.0)
    assert m["wid"][50, 40] == pytest.approx(0.8)  # only the first rect covers this pixel
    assert m["pos"][0, 0] == 1.0 and m["pos"][0:21, 0:11].all()
    assert np.array_equal(m["qua"], m["pos"])  # sigma 0 = no blur
    # width_norm is honoured
    m150 = draw_grasp_maps(rects[:1], (100, 120), width_norm=150.0, sigma=0)
    assert m150["wid"][50, 50] == pytest.approx(80 / 150)


def test_draw_maps_equal_the_full_frame_filter_and_trig_at_any_place():
    """The maps are filtered over the rectangles' neighbourhood only: the result must be the
    full-frame skimage gaussian bit for bit, also for rectangles cut by the image border."""
    from skimage.filters import gaussian

    rng = np.random.default_rng(7)
    for _ in range(40):
        n = int(rng.integers(1, 5))
        rects = np.column_stack([rng.uniform(-30, 350, n), rng.uniform(-30, 270, n),
                                 rng.uniform(5, 120, n), rng.uniform(5, 30, n),
                                 rng.uniform(-1.6, 1.6, n)])
        m, raw = draw_grasp_maps(rects, (240, 320)), draw_grasp_maps(rects, (240, 320), sigma=0)
        for key, src in (("qua", raw["pos"]), ("wid", raw["wid"])):
            full = gaussian(src.astype(np.float64), sigma=3.0, mode="nearest",
                            preserve_range=True).astype(np.float32)
            assert np.array_equal(m[key], full), key
        ang = m["ang"].astype(np.float64)
        assert np.array_equal(m["sin"], np.sin(2 * ang).astype(np.float32))
        assert np.array_equal(m["cos"], np.cos(2 * ang).astype(np.float32))


def test_draw_maps_empty():
    m = draw_grasp_maps(np.zeros((0, 5)), (10, 12))
    assert m["pos"].sum() == 0 and m["qua"].sum() == 0 and np.all(m["cos"] == 1.0)


@pytest.mark.parametrize("angle", [0.0, 0.5, -1.2, math.pi / 2])
def test_decode_recovers_own_maps(angle):
    # the drawn region (20 x 20 px) is small enough that qua has a strict peak at the centre
    rect = np.array([[150.0, 110.0, 40.0, 20.0, angle]])
    m = draw_grasp_maps(rect, (240, 320))
    out = decode_grasps(m["qua"], m["sin"], m["cos"], m["wid"], num_peaks=1)
    assert out.shape == (1, 6)
    cx, cy, w, h, a, q = out[0]
    assert abs(cx - 150) <= 1 and abs(cy - 110) <= 1
    assert w == pytest.approx(40.0, abs=1.0)
    assert h == EVAL_GRASP_HEIGHT_PX
    assert math.degrees(abs(fold_angle(a - angle))) < 0.01
    assert q == pytest.approx(m["qua"].max())


def test_decode_large_rect_lands_on_plateau():
    # a big region blurs to a flat top of exactly 1.0 (kernel radius 4 sigma = 12 px): the peak
    # is some plateau pixel (CROG behaviour), still inside the region with the right angle/width
    rect = np.array([[150.0, 110.0, 90.0, 40.0, 0.4]])
    m = draw_grasp_maps(rect, (240, 320))
    cx, cy, w, h, a, q = decode_grasps(m["qua"], m["sin"], m["cos"], m["wid"], num_peaks=1)[0]
    assert m["pos"][int(cy), int(cx)] == 1.0
    assert q == pytest.approx(1.0, abs=1e-6)
    assert a == pytest.approx(0.4, abs=1e-6)
    assert w == pytest.approx(90.0, abs=0.5)


def test_decode_two_grasps_sorted_and_all_peaks():
    qua = np.zeros((100, 100), np.float32)
    qua[30, 30] = 0.6
    qua[70, 60] = 0.9
    qua[50, 50] = 0.3  # below threshold
    sin = np.zeros_like(qua)
    cos = np.ones_like(qua)
    wid = np.full_like(qua, 0.5)
    out = decode_grasps(qua, sin, cos, wid)
    np.testing.assert_allclose(out[:, :2], [[60, 70], [30, 30]])
    np.testing.assert_allclose(out[:, 5], [0.9, 0.6], rtol=1e-6)
    np.testing.assert_allclose(out[:, 2], 50.0)
    assert decode_grasps(qua, sin, cos, wid, num_peaks=1).shape == (1, 6)
    assert decode_grasps(qua, sin, cos, wid, num_peaks=0).shape == (0, 6)
    assert decode_grasps(qua, sin, cos, wid, width_norm=150.0)[0, 2] == pytest.approx(75.0)
    empty = decode_grasps(np.zeros((50, 50)), sin[:50, :50], cos[:50, :50], wid[:50, :50])
    assert empty.shape == (0, 6)


def test_grasp2d():
    g = Grasp2D(10, 20, 30, 8, 0.25, 0.7)
    np.testing.assert_allclose(g.as_row(), [10, 20, 30, 8, 0.25, 0.7])
    assert Grasp2D.from_row(g.as_row()) == g
    assert Grasp2D.from_row([1, 2, 3, 4, 0.1]).quality == 1.0
    np.testing.assert_allclose(g.corners(), rect_to_corners([10, 20, 30, 8, 0.25]))
    assert g.angle_deg == pytest.approx(math.degrees(0.25))
    with pytest.raises(AttributeError):
        g.cx = 3.0
    with pytest.raises(ValueError, match="finite"):
        Grasp2D(float("nan"), 0, 1, 1, 0)
    with pytest.raises(ValueError, match="shape"):
        Grasp2D.from_row([1, 2, 3])
    with pytest.raises(ValueError, match="zero-area"):
        Grasp2D(1, 2, 0.0, 4, 0).corners()


# ------------------------------------------------------------------------ bad input
def test_corners_errors():
    good = np.array([[80.0, 105.0], [80.0, 95.0], [120.0, 95.0], [120.0, 105.0]])
    with pytest.raises(ValueError, match=r"shape \(4, 2\)"):
        corners_to_rect(good[:3])
    with pytest.raises(ValueError, match=r"shape \(M, 4, 2\)"):
        corners_to_rects(good)
    bad = good.copy()
    bad[1, 0] = np.nan
    with pytest.raises(ValueError, match="NaN or inf"):
        corners_to_rect(bad)
    bad[1, 0] = np.inf
    with pytest.raises(ValueError, match="NaN or inf"):
        corners_to_rects(bad[None])
    flat = good.copy()
    flat[1] = flat[0]  # height 0
    with pytest.raises(ValueError, match="zero-area"):
        corners_to_rect(flat)
    thin = good.copy()
    thin[3] = thin[0]  # width 0
    with pytest.raises(ValueError, match="zero-area"):
        corners_to_rects(np.stack([good, thin]))
    with pytest.raises(ValueError, match="numeric"):
        corners_to_rect([["a", "b"]] * 4)


def test_rect_errors():
    with pytest.raises(ValueError, match=r"shape \(5,\)"):
        rect_to_corners([1, 2, 3, 4])
    with pytest.raises(ValueError, match=r"shape \(M, 5\)"):
        rects_to_corners(np.zeros((3, 4)))
    with pytest.raises(ValueError, match=r"shape \(M, 5\)"):
        rects_to_corners(np.zeros(5))
    with pytest.raises(ValueError, match="zero-area"):
        rect_to_corners([1, 2, 0.0, 4, 0])
    with pytest.raises(ValueError, match="zero-area"):
        rects_to_corners([[1, 2, 3, 4, 0], [1, 2, 3, -1e-9, 0]])
    with pytest.raises(ValueError, match="NaN or inf"):
        rect_to_corners([1, 2, 3, 4, np.nan])
    with pytest.raises(ValueError, match="zero-area"):
        draw_grasp_maps([[10, 10, 5, 0, 0]], (20, 20))
    with pytest.raises(ValueError, match="shape must be"):
        draw_grasp_maps([[10, 10, 5, 5, 0]], (20,))
    with pytest.raises(ValueError, match="positive"):
        draw_grasp_maps([[10, 10, 5, 5, 0]], (0, 20))
    with pytest.raises(ValueError, match="width_norm"):
        draw_grasp_maps([[10, 10, 5, 5, 0]], (20, 20), width_norm=0)
    with pytest.raises(ValueError, match="sigma"):
        draw_grasp_maps([[10, 10, 5, 5, 0]], (20, 20), sigma=-1)


def test_decode_errors():
    z = np.zeros((20, 20))
    with pytest.raises(ValueError, match="mismatched map shapes"):
        decode_grasps(z, z, z, np.zeros((20, 21)))
    with pytest.raises(ValueError, match="2-D"):
        decode_grasps(z[None], z, z, z)
    nan = z.copy()
    nan[3, 3] = np.nan
    with pytest.raises(ValueError, match="qua map values contain NaN"):
        decode_grasps(nan, z, z, z)
    with pytest.raises(ValueError, match="num_peaks"):
        decode_grasps(z, z, z, z, num_peaks=-1)
    with pytest.raises(ValueError, match="min_distance"):
        decode_grasps(z, z, z, z, min_distance=0)


def test_rasterise_rect_matches_draw():
    r = [33.2, 41.7, 20.0, 9.0, 0.7]
    rr, cc = G.rasterise_rect(r, (80, 90))
    half = list(r)
    half[2] = 40.0  # draw_grasp_maps halves the width
    m = draw_grasp_maps([half], (80, 90), sigma=0)
    assert set(zip(rr.tolist(), cc.tolist(), strict=True)) == set(
        zip(*np.nonzero(m["pos"]), strict=True)
    )
