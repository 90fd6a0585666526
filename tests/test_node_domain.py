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
    # 3 600 physics steps of 1/240 s sum to just under 15 s: the stamp is 15 s, not 14 s
    # (a fraction rounding up to 1e9 ns once wrapped to 0 and put frames 1 s in the past)
    t = sum([1.0 / 240.0] * 3600)
    assert t < 15.0
    stamp = sec_to_stamp(t)
    assert (stamp.sec, stamp.nanosec) == (15, 0)
    rng = np.random.default_rng(0)
    for t in np.r_[rng.uniform(0, 1e5, 200), np.arange(1, 50) - 1e-12]:
        stamp = sec_to_stamp(t)
        assert 0 <= stamp.nanosec < 1_000_000_000
        assert abs(stamp_to_sec(stamp) - t) < 1e-8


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
    with pytest.raises(PerceptionError, match="too long: 1299 characters"):
        clean_instruction("pick the mug " * 100, max_chars=40)


class _Predictor:
    """A stand-in predictor returning a fixed answer, to drive the domain's decisions."""

    def __init__(self, matches=1, score=0.9, cut=False, mask_px=10, grasps=1, support=None):
        from crog_ros.model.presets import get_preset

        self.cfg = get_preset("crog-tiny")
        self.object_words = {"mug", "apple", "cup"}
        self.answer = dict(matches=matches, score=score, cut=cut, mask_px=mask_px,
                           grasps=grasps, support=support)
        self.calls = 0

    def name_readings(self, text):
        from crog_ros.model.names import Reading

        return [Reading(text, [])]

    def predict_best(self, rgb, readings, top_k=5):
        return self.predict(rgb, readings[0], top_k), 0

    def predict(self, rgb, text, top_k=5):
        from crog_ros.model.predictor import Prediction

        self.calls += 1
        mask = np.zeros(rgb.shape[:2], bool)
        a = self.answer
        mask[10:10 + a["mask_px"], 10:10 + a["mask_px"] // 2] = True
        other = np.zeros_like(mask)
        other[30:40, 30:40] = True
        return Prediction(mask=mask, mask_prob=mask.astype(np.float32), score=a["score"],
                          grasps=np.array([[15, 15, 10, 5, 0, 0.9]] * a["grasps"]).reshape(-1, 6),
                          truncated=a["cut"],
                          text=text, matches=[mask, other][: a["matches"]] if
                          a["matches"] > 1 else [], category_support=a["support"])


def test_perception_refuses_what_it_cannot_answer_and_says_why():
    from crog_ros.perception import Perception

    rgb = np.zeros((48, 64, 3), np.uint8)
    pred = _Predictor()
    ok = Perception(pred).run(rgb, None, "could you hand me the mug, thanks")
    assert ok.mask.any() and len(ok.grasps) == 1
    with pytest.raises(PerceptionError, match='ambiguous: 2 objects match "the cups"') as err:
        Perception(_Predictor(matches=2)).run(rgb, None, "the cups")
    assert len(err.value.matches) == 2  # for the overlay
    for text, reason in (("hello there robot", "no known object word"),
                         ("x" * 300, "too long: 300 characters"), ("  ", "empty")):
        calls = pred.calls
        with pytest.raises(PerceptionError, match=reason):
            Perception(pred).run(rgb, None, text)
        assert pred.calls == calls  # refused before the network runs
    with pytest.raises(PerceptionError, match="too long for the model"):
        Perception(_Predictor(cut=True)).run(rgb, None, "the mug")
    # depth as an image or as its (H, W) shape (the node does not convert it): registered?
    assert Perception(pred).run(rgb, (48, 64), "the mug").mask.any()
    for depth in (np.zeros((24, 32), np.float32), (24, 32)):
        with pytest.raises(PerceptionError, match="depth 32x24 does not match colour 64x48"):
            Perception(pred).run(rgb, depth, "the mug")


def test_an_object_the_category_head_does_not_call_the_named_one_is_not_found():
    """The mask always lights what fits best; where the category head's support inside it is
    under min_category_support and the mask is not a sure one (grounding score under
    category_check_below), the answer is "not found", even over "ambiguous"."""
    from crog_ros.perception import Perception

    rgb = np.zeros((48, 64, 3), np.uint8)
    for matches in (1, 2):
        with pytest.raises(PerceptionError, match=r"not found .*category support 0\.04 < "
                           r"min_category_support 0\.20, grounding score 0\.60 < "
                           r"category_check_below 0\.70"):
            Perception(_Predictor(support=0.04, score=0.6, matches=matches)).run(
                rgb, None, "the apple")
    assert Perception(_Predictor(support=0.25, score=0.6)).run(rgb, None, "the apple").mask.any()
    # a sure mask is kept: the category head misses some small objects
    assert Perception(_Predictor(support=0.04, score=0.75)).run(rgb, None,
                                                                "the apple").mask.any()
    with pytest.raises(PerceptionError, match="category support"):
        Perception(_Predictor(support=0.04, score=0.75), category_check_below=1.0).run(
            rgb, None, "the apple")
    assert Perception(_Predictor(support=0.04, score=0.6), min_category_support=0.0).run(
        rgb, None, "the apple").mask.any()
    # a network without the category head reports no support: nothing to judge by
    assert Perception(_Predictor(support=None, score=0.6)).run(rgb, None,
                                                               "the apple").mask.any()


def test_a_frame_buffer_gives_the_newest_of_frames_with_the_same_stamp():
    """A scene reset in a paused (lockstep) simulation sends a new frame with the old stamp."""
    from crog_ros.sync import FrameBuffer

    buf = FrameBuffer("depth frame", 4)
    buf.add(0.0, "before the reset")
    buf.add(0.0, "after the reset")
    assert buf.nearest(0.0, 0.01).data == "after the reset"
    buf.add(0.2, "later")
    assert buf.nearest(0.01, 0.05).data == "after the reset"


def test_a_found_object_without_a_network_grasp_is_grasped_across_its_outline():
    from crog_ros.perception import Perception

    rgb = np.zeros((120, 160, 3), np.uint8)
    upright = _Predictor(mask_px=40, grasps=0)  # a 20 x 40 px object, no quality peak on it
    res = Perception(upright, top_k=3).run(rgb, None, "the mug")
    assert 1 <= len(res.grasps) <= 3 and "outline" in res.warnings[0]
    cx, cy, width, _, angle, quality = res.grasps[0]
    assert 10 <= cx < 30 and 10 <= cy < 50 and 0 < quality <= 1
    assert width < 35 and abs(abs(angle) - 0) < 0.2  # closes across the short side
    with pytest.raises(PerceptionError, match="no grasp above the quality threshold"):
        Perception(upright, outline_grasps=False).run(rgb, None, "the mug")
    with pytest.raises(PerceptionError, match="none across its outline"):
        Perception(_Predictor(mask_px=4, grasps=0)).run(rgb, None, "the mug")  # too small
    assert len(Perception(_Predictor()).run(rgb, None, "the mug").warnings) == 0


def test_a_frame_of_another_clock_is_named_as_such_not_only_as_old():
    from crog_ros.sync import ApproxTimeSync, NoFrameError

    sync = ApproxTimeSync(tolerance=0.02)
    sync.add_color(12.5, "rgb")  # simulation time, as the arm node stamps
    sync.add_depth(12.5, "depth")
    with pytest.raises(NoFrameError, match="use_sim_time:=true") as err:
        sync.latest_pair(now=1.8e9, max_age=2.0)  # a node left on wall time
    assert "s old (max_frame_age 2.00 s)" in str(err.value)
    with pytest.raises(NoFrameError) as late:
        sync.latest_pair(now=20.0, max_age=2.0)  # merely late: no clock advice
    assert "use_sim_time" not in str(late.value)
    assert sync.latest_pair(now=13.0, max_age=2.0)[0].data == "rgb"


def test_no_pair_names_lost_frames_and_the_profile_only_when_none_is_set(monkeypatch):
    from crog_ros.dds import PROFILE_VARS, fastdds_profile
    from crog_ros.sync import ApproxTimeSync, NoFrameError

    sync = ApproxTimeSync(tolerance=0.02)
    sync.add_color(1.0, "rgb")
    sync.add_depth(1.4, "depth")
    for var in PROFILE_VARS:
        monkeypatch.delenv(var, raising=False)
    with pytest.raises(NoFrameError, match="closest stamps differ by 400 ms") as bare:
        sync.latest_pair()
    assert "being lost" in str(bare.value) and fastdds_profile() in str(bare.value)
    monkeypatch.setenv(PROFILE_VARS[0], "/etc/my_profile.xml")
    with pytest.raises(NoFrameError) as own:
        sync.latest_pair()
    assert "being lost" in str(own.value) and "FASTRTPS_DEFAULT" not in str(own.value)
