"""Predictor API: inputs checked, outputs in original pixels, default checkpoint location."""
import warnings

import numpy as np
import pytest
import torch

from crog_ros import models_dir
from crog_ros.model.checkpoint import CheckpointError, save_checkpoint
from crog_ros.model.crog import CROG
from crog_ros.model.fake import fake_samples
from crog_ros.model.overlay import draw_overlay
from crog_ros.model.predictor import Prediction, Predictor, default_checkpoint_path
from crog_ros.model.presets import get_preset
from crog_ros.model.tokenizer import TruncationWarning


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    torch.manual_seed(0)
    cfg = get_preset("crog-tiny")
    path = tmp_path_factory.mktemp("pred") / "tiny.pt"
    save_checkpoint(path, CROG(cfg), cfg, half=True)
    return path


@pytest.fixture(scope="module")
def predictor(ckpt):
    return Predictor.load(ckpt, num_threads=1)


def test_predict_outputs(predictor):
    s = fake_samples(1, (120, 160))[0]
    p = predictor.predict(s["img"], "pick the red box", top_k=3)
    assert isinstance(p, Prediction)
    assert p.mask.shape == (120, 160) and p.mask.dtype == bool
    assert p.mask_prob.shape == (120, 160) and p.mask_prob.dtype == np.float32
    assert p.grasps.ndim == 2 and p.grasps.shape[1] == 6 and len(p.grasps) <= 3
    if len(p.grasps) > 1:
        assert (np.diff(p.grasps[:, 5]) <= 0).all()
    assert 0.0 <= p.score <= 1.0 and p.truncated is False
    assert torch.get_num_threads() == 1
    # deterministic
    q = predictor.predict(s["img"], "pick the red box", top_k=3)
    assert np.array_equal(p.mask_prob, q.mask_prob)
    img = draw_overlay(s["img"], p.mask, p.grasps, text="pick the red box", score=p.score)
    assert img.shape == s["img"].shape and img.dtype == np.uint8


def test_bad_inputs(predictor):
    rgb = np.zeros((64, 64, 3), np.uint8)
    for text in ("", "   ", None):
        with pytest.raises(ValueError):
            predictor.predict(rgb, text)
    for bad in (np.zeros((64, 64), np.uint8), np.zeros((64, 64, 4), np.uint8),
                np.zeros((64, 64, 3), np.float32), [[1, 2, 3]]):
        with pytest.raises(ValueError):
            predictor.predict(bad, "the red box")


def test_long_text_truncated_with_warning(predictor):
    rgb = np.zeros((64, 80, 3), np.uint8)
    with pytest.warns(TruncationWarning):
        p = predictor.predict(rgb, "pick the red box to the left of the blue box " * 3)
    assert p.truncated is True
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert predictor.predict(rgb, "red box").truncated is False


def test_load_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        Predictor.load(tmp_path / "nope.pt")
    (tmp_path / "x.pt").write_text("nonsense")
    with pytest.raises(CheckpointError):
        Predictor.load(tmp_path / "x.pt")


def test_default_path():
    assert default_checkpoint_path() == models_dir() / "crog_cpu_default.pt"
    if default_checkpoint_path().is_file():
        p = Predictor.load()
        assert p.cfg.name == "crog-cpu"


def test_single_object_decoding_keeps_the_most_confident_part():
    from crog_ros.model.predictor import keep_best_component

    prob = np.zeros((40, 60), np.float32)
    prob[5:25, 5:25] = 0.6  # large, less confident
    prob[10:16, 40:46] = 0.9  # small, most confident: the referred object
    prob[30:32, 50:52] = 0.4
    mask = prob > 0.35
    kept = keep_best_component(mask, prob)
    assert kept.sum() == 36 and kept[12, 42] and not kept[10, 10] and not kept[31, 51]
    one = np.zeros_like(mask)
    one[1:4, 1:4] = True
    assert np.array_equal(keep_best_component(one, prob), one)  # one part: unchanged


@pytest.mark.skipif(not default_checkpoint_path().is_file(), reason="shipped checkpoint not built")
def test_grasps_on_a_given_mask_stay_on_it():
    """`table_cleaning --oracle-mask` decodes the network's grasps on the ground-truth mask:
    every grasp centre lies on that mask (dilated by the decoding gate), an empty mask gives
    none, and a mask of another size is refused."""
    import cv2

    from crog_ros.model.predictor import GATE_PX
    from crog_ros.sim.robot import SimRobot
    from crog_ros.sim.scene import SceneBuilder, SceneRequest
    from crog_ros.sim.world import World

    with World() as world:
        SimRobot.create(world)
        scene = SceneBuilder(world).build(SceneRequest(seed=3, num_objects=3, mode="isolated",
                                                       categories=["food_box"]))
        rgb, _, seg = world.render()
    box = next(o for o in scene.objects if o.category == "food_box")
    mask = seg == box.body_id
    assert mask.sum() > 500
    pred = Predictor.load(None)
    grasps = pred.grasps_on_mask(rgb, "could you hand me the food box", mask, top_k=5)
    assert 1 <= len(grasps) <= 5 and grasps.shape[1] == 6
    k = 2 * GATE_PX + 3
    gate = cv2.dilate(mask.astype(np.uint8), np.ones((k, k), np.uint8)).astype(bool)
    for x, y in grasps[:, :2]:
        assert gate[int(round(y)), int(round(x))], (x, y)
    assert (np.diff(grasps[:, 5]) <= 0).all()
    assert len(pred.grasps_on_mask(rgb, "the food box", np.zeros_like(mask))) == 0
    with pytest.raises(ValueError, match="differ in size"):
        pred.grasps_on_mask(rgb, "the food box", mask[:100])
