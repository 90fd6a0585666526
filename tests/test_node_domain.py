"""Domain pieces of the nodes: message conversions, stamp pairing, instruction checks."""
import numpy as np
import pytest
from sensor_msgs.msg import CameraInfo, Image

from crog_ros.nodes.convert import (
    ImageError,
    camera_from_info,
    camera_info_msg,
    color_from_msg,
    depth_from_msg,
    image_msg,
    sec_to_stamp,
    stamp_to_sec,
)
from crog_ros.perception import PerceptionError, clean_instruction
from crog_ros.sync import ApproxTimeSync, NoFrameError


def test_rgb8_and_bgr8_decode_to_the_same_rgb():
    rgb = np.random.default_rng(0).integers(0, 255, (4, 5, 3), dtype=np.uint8)
    assert np.array_equal(color_from_msg(image_msg(rgb, "rgb8")), rgb)
    assert np.array_equal(color_from_msg(image_msg(rgb[..., ::-1], "bgr8")), rgb)


def test_padded_rows_are_respected():
    rgb = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    msg = image_msg(rgb, "rgb8")
    msg.step = 12  # 9 bytes of pixels + 3 bytes of padding per row
    msg.data = b"".join(rgb[r].tobytes() + b"\xff\xff\xff" for r in range(2))
    assert np.array_equal(color_from_msg(msg), rgb)


def test_depth_encodings_give_metres_with_zero_invalid():
    mm = np.array([[0, 1000], [2500, 65535]], dtype=np.uint16)
    assert np.allclose(depth_from_msg(image_msg(mm, "16UC1")), [[0, 1.0], [2.5, 65.535]])
    m = np.array([[np.nan, 1.0], [np.inf, -1.0]], dtype=np.float32)
    assert np.allclose(depth_from_msg(image_msg(m, "32FC1")), [[0, 1.0], [0, 0]])


@pytest.mark.parametrize("encoding", ["mono8", "rgba8", "bayer_rggb8"])
def test_unsupported_colour_encoding_is_named(encoding):
    msg = image_msg(np.zeros((2, 2, 3), np.uint8), "rgb8")
    msg.encoding = encoding
    with pytest.raises(ImageError, match=encoding):
        color_from_msg(msg)


def test_truncated_buffer_and_bad_step_are_rejected():
    msg = image_msg(np.zeros((4, 4, 3), np.uint8), "rgb8")
    msg.data = msg.data[:-1]
    with pytest.raises(ImageError, match="bytes"):
        color_from_msg(msg)
    msg = image_msg(np.zeros((4, 4, 3), np.uint8), "rgb8")
    msg.step = 5
    with pytest.raises(ImageError, match="step"):
        color_from_msg(msg)
    with pytest.raises(ImageError, match="empty"):
        color_from_msg(Image(encoding="rgb8"))


def test_camera_info_round_trip_and_uncalibrated():
    info = CameraInfo(width=640, height=480)
    info.k = [525.0, 0, 319.5, 0, 525.0, 239.5, 0, 0, 1]
    cam = camera_from_info(info)
    assert (cam.fx, cam.cy, cam.width) == (525.0, 239.5, 640)
    assert list(camera_info_msg(cam).k) == list(info.k)
    with pytest.raises(ValueError, match="uncalibrated"):
        camera_from_info(CameraInfo(width=640, height=480))


def test_stamps_round_trip():
    assert stamp_to_sec(sec_to_stamp(12.25)) == pytest.approx(12.25)
    assert sec_to_stamp(3.9999999999).nanosec < 1_000_000_000


def test_sync_pairs_newest_within_tolerance():
    sync = ApproxTimeSync(tolerance=0.01)
    with pytest.raises(NoFrameError, match="colour"):
        sync.latest_pair()
    for t in (1.0, 1.1, 1.2):
        sync.add_color(t, f"c{t}")
    with pytest.raises(NoFrameError, match="depth"):
        sync.latest_pair()
    sync.add_depth(1.005, "d1")
    sync.add_depth(1.104, "d2")
    color, depth = sync.latest_pair()
    assert (color.data, depth.data) == ("c1.1", "d2")  # 1.2 has no depth partner
    with pytest.raises(NoFrameError, match="old"):
        sync.latest_pair(now=5.0, max_age=1.0)


def test_sync_reports_the_gap_when_nothing_matches():
    sync = ApproxTimeSync(tolerance=0.005)
    sync.add_color(1.0, "c")
    sync.add_depth(1.5, "d")
    with pytest.raises(NoFrameError, match="500 ms"):
        sync.latest_pair()


def test_instruction_cleaning():
    assert clean_instruction("  pick   the\tred mug ") == ("pick the red mug", False)
    with pytest.raises(PerceptionError, match="empty"):
        clean_instruction(" \n\t ")
    text, cut = clean_instruction("pick the mug " * 100, max_chars=40)
    assert cut and len(text) <= 40 and text.startswith("pick the mug")
