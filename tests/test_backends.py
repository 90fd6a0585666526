"""Inference backends (model/backends.py): the exported network answers like torch, and every
way of asking for a backend that cannot run is a clear error, never a silent fall-back.

Parity (issue 18's tolerance, model/parity.py): masks IoU >= 0.99 and best-grasp centres within
2 px of torch's, on 50 samples of generated scenes with the shipped model (a format-1
checkpoint with the scene-context add-ons and a selector). The same check on a dataset's test
split: tools/backend_parity.py.
"""
import numpy as np
import pytest
import torch

from crog_ros.cli import main
from crog_ros.model import backends
from crog_ros.model.backends import BackendError, available_backends, network_fingerprint
from crog_ros.model.checkpoint import load_checkpoint, save_checkpoint
from crog_ros.model.crog import CROG
from crog_ros.model.fake import fake_samples
from crog_ros.model.language_prior import prior_for
from crog_ros.model.predictor import Predictor, default_checkpoint_path
from crog_ros.model.presets import get_preset
from crog_ros.model.selector import ObjectSelector
from crog_ros.model.sentence_encoder import default_encoder_dir

EXPORTED = [b for b in available_backends() if b != "torch"]
needs_export = pytest.mark.skipif(not EXPORTED, reason="no exported backend installed (pip "
                                                       "install -e '.[fast]')")


def tiny_checkpoint(path, seed: int, language_prior: bool = False, **meta):
    """A format-2 crog-tiny checkpoint with every scene-context add-on and a selector; with
    ``language_prior`` also the prior, its projection made non-zero so that it matters."""
    torch.manual_seed(seed)
    cfg = get_preset("crog-tiny", category_classes=5, category_prior=True, instance_classes=7,
                     instance_prior=True, spatial_prior=True, proj_skip=(8, 4),
                     language_prior=language_prior)
    m = cfg.model
    net = CROG(cfg).eval()
    if language_prior:
        torch.nn.init.normal_(net.prior.proj.weight, std=1.0)
    return save_checkpoint(path, net, cfg,
                           selector=ObjectSelector(m.vocab_size, m.selector_embed,
                                                   m.selector_hidden), **meta)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    pytest.importorskip("onnx")
    tmp = tmp_path_factory.mktemp("tiny_backends")
    ckpt = tiny_checkpoint(tmp / "tiny.pt", 0)
    onnx_file = tmp / "tiny.onnx"
    assert main(["export", "--format", "onnx", "--checkpoint", str(ckpt), "--out",
                 str(onnx_file)]) == 0
    return tmp, ckpt, onnx_file



def assert_same_maps(a: dict, b: dict, backend: str) -> None:
    """Two backends' ``raw_maps``: the maps alike to 1e-4, the selector's reading the same."""
    assert set(a) == set(b)
    for k in a:
        if k == "selector_input":
            np.testing.assert_array_equal(b[k].summary, a[k].summary)
            assert b[k].relation == a[k].relation
        else:
            np.testing.assert_allclose(b[k], a[k], atol=1e-4, err_msg=f"{backend} {k}")

@needs_export
def test_a_tiny_export_computes_the_same_maps_in_every_backend(tiny):
    _, ckpt, onnx_file = tiny
    ref = Predictor.load(ckpt)
    rgbs = [s["img"] for s in fake_samples(3, (120, 160), seed=3)]
    for name in EXPORTED:
        pred = Predictor.load(ckpt, backend=name, exported=onnx_file)
        assert pred.network.name == name and pred.selector is not None
        for rgb in rgbs:
            a, _ = ref.raw_maps(rgb, "pick the red box")
            b, _ = pred.raw_maps(rgb, "pick the red box")
            assert set(a) == set(b) >= {"mask", "qua", "sin", "cos", "wid", "category",
                                        "instance", "anchor", "selector_input"}
            assert_same_maps(a, b, name)


@needs_export
def test_a_network_with_a_language_prior_reads_the_sentence_vector_in_every_backend(tmp_path):
    """The exported graph takes the prior's vector as a third input: every backend gives
    torch's maps for the same tokens with two different sentence vectors (which move the
    mask by themselves), and for a whole request through the predictor."""
    pytest.importorskip("onnx")
    if default_encoder_dir() is None:
        pytest.skip("the sentence encoder package is not installed")
    ckpt = tiny_checkpoint(tmp_path / "prior.pt", 0, language_prior=True)
    onnx_file = tmp_path / "prior.onnx"
    assert main(["export", "--format", "onnx", "--checkpoint", str(ckpt), "--out",
                 str(onnx_file)]) == 0
    ref = Predictor.load(ckpt)
    rgb = fake_samples(1, (120, 160), seed=3)[0]["img"]
    image = torch.randn(1, 3, 64, 64, generator=torch.Generator().manual_seed(2))
    toks, _ = ref.tokens("pick the red box")
    vectors = [prior_for(ref.model, [t]) for t in ("pick the red box", "hand me the mug")]
    want = [ref.network(image, toks, v) for v in vectors]
    assert np.abs(want[0]["mask"] - want[1]["mask"]).max() > 1e-3  # the vector alone moves it
    for name in EXPORTED:
        pred = Predictor.load(ckpt, backend=name, exported=onnx_file)
        assert "prior" in pred.network.inputs
        for v, a in zip(vectors, want, strict=True):
            b = pred.network(image, toks, v)
            for k in a:
                np.testing.assert_allclose(b[k], a[k], atol=1e-4, err_msg=f"{name} {k}")
        a, _ = ref.raw_maps(rgb, "could you hand me the mug left of the bowl")
        b, _ = pred.raw_maps(rgb, "could you hand me the mug left of the bowl")
        assert_same_maps(a, b, name)
        with pytest.raises(ValueError, match="language prior"):
            pred.network(image, toks)


@needs_export
def test_an_export_of_another_network_or_no_export_is_refused(tiny):
    tmp, ckpt, onnx_file = tiny
    other = tiny_checkpoint(tmp / "other.pt", 1)
    for name in EXPORTED:
        with pytest.raises(BackendError, match="exported from another network"):
            Predictor.load(other, backend=name, exported=onnx_file)
        with pytest.raises(BackendError, match="not found: write it with `crog export"):
            Predictor.load(ckpt, backend=name, exported=tmp / "missing.onnx")
        with pytest.raises(BackendError, match="runs on the CPU"):
            Predictor.load(ckpt, backend=name, exported=onnx_file, device="meta")
    import onnx

    proto = onnx.load(str(onnx_file))
    del proto.metadata_props[:]
    plain = tmp / "plain.onnx"
    onnx.save(proto, str(plain))
    for name in EXPORTED:
        with pytest.raises(BackendError, match="not a crog_ros export"):
            Predictor.load(ckpt, backend=name, exported=plain)


def test_a_fingerprint_reads_weights_and_model_config_only(tmp_path):
    a = load_checkpoint(tiny_checkpoint(tmp_path / "a.pt", 0))
    b = load_checkpoint(tiny_checkpoint(tmp_path / "b.pt", 0, metrics={"test": {"miou": 9}}))
    half = load_checkpoint(tiny_checkpoint(tmp_path / "h.pt", 0, half=True))
    assert network_fingerprint(a) == network_fingerprint(b)
    assert network_fingerprint(half) != network_fingerprint(a)  # rounded weights differ
    a["state_dict"] = dict(a["state_dict"])
    key = next(k for k, v in a["state_dict"].items() if v.is_floating_point())
    a["state_dict"][key] = a["state_dict"][key] + 1e-3
    assert network_fingerprint(a) != network_fingerprint(b)


def test_unknown_or_uninstalled_backends_are_clear_errors(tmp_path, monkeypatch, capsys):
    ckpt = tiny_checkpoint(tmp_path / "t.pt", 0)
    with pytest.raises(BackendError, match="unknown backend 'tensorrt': choose one of torch, "
                                           "onnxruntime, openvino"):
        Predictor.load(ckpt, backend="tensorrt")
    monkeypatch.setattr(backends, "_PACKAGE", {"onnxruntime": "no_such_package_crog",
                                               "openvino": "no_such_package_crog"})
    assert available_backends() == ["torch"]
    for name in ("onnxruntime", "openvino"):
        with pytest.raises(BackendError, match=f"backend '{name}' needs the Python package "
                                               "'no_such_package_crog', which is not "
                                               "installed: pip install"):
            Predictor.load(ckpt, backend=name)
    import cv2

    cv2.imwrite(str(tmp_path / "x.png"), np.zeros((48, 64, 3), np.uint8))
    assert main(["predict", "--rgb", str(tmp_path / "x.png"), "--text", "the mug",
                 "--backend", "openvino", "--checkpoint", str(ckpt)]) == 2
    assert "'openvino' needs the Python package" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["predict", "--rgb", "x.png", "--text", "t", "--backend", "tensorrt"])


@pytest.fixture(scope="module")
def shipped(tmp_path_factory):
    """torch and every exported backend on the shipped checkpoint (exported once)."""
    if not default_checkpoint_path().is_file():
        pytest.skip("the shipped checkpoint is not in this checkout")
    cache = tmp_path_factory.mktemp("export_cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("CROG_CACHE_DIR", str(cache))
        preds = {name: Predictor.load(backend=name, num_threads=2) for name in
                 ["torch", *EXPORTED]}
    return preds


@needs_export
def test_every_backend_matches_torch_on_fifty_generated_samples(shipped):
    from scenes import render_scenes

    from crog_ros.data.expressions import generate_expression
    from crog_ros.data.phrasing import IMPERATIVE
    from crog_ros.model.parity import parity

    rng = np.random.default_rng(18)
    samples = []
    for rgb, _, _, _, graph in render_scenes(range(1800, 1805)):
        for _ in range(10):
            samples.append((rgb, generate_expression(graph, rng=rng, carriers=IMPERATIVE).text))
    report = parity(shipped, samples)
    assert report["samples"] == 50
    for name, res in report["backends"].items():
        assert res["ok"], (name, res)
        assert res["min_mask_iou"] >= 0.99 and res["max_centre_px"] <= 2.0, (name, res)
    # the samples are not trivial: torch finds an object and a grasp in most
    assert report["reference_with_mask"] >= 35 and report["reference_with_grasp"] >= 35


@needs_export
def test_evaluate_gives_torch_figures_with_every_backend(tiny, capsys):
    import json

    from crog_ros.model.fake import write_fake_ocid

    tmp, ckpt, onnx_file = tiny
    root = write_fake_ocid(tmp / "data", {"test": 4})
    res = {}
    for name in ["torch", *EXPORTED]:
        out = tmp / f"eval_{name}.json"
        assert main(["evaluate", "--data", str(root), "--checkpoint", str(ckpt), "--out",
                     str(out), "--threads", "1", "--backend", name, "--exported",
                     str(onnx_file), "--cache-dir", str(tmp / "cache")]) == 0
        res[name] = json.loads(out.read_text())
        assert res[name]["backend"] == name and res[name]["samples"] == 4
    for name in EXPORTED:
        for key in ("miou", "j_at_1", "j_at_any"):
            assert res[name][key] == pytest.approx(res["torch"][key], abs=1e-6), (name, key)


def test_torch_thread_counts_are_set_and_a_second_interop_size_is_refused():
    """The perception node's num_threads / interop_threads parameters; in a fresh process,
    since the inter-op pool is sized once per process."""
    import subprocess
    import sys

    code = ("import torch; from crog_ros.model.backends import set_torch_threads, BackendError\n"
            "set_torch_threads(1, 1)\n"
            "assert (torch.get_num_threads(), torch.get_num_interop_threads()) == (1, 1)\n"
            "set_torch_threads(None, 1)  # the same size again is fine\n"
            "try:\n    set_torch_threads(None, 2)\nexcept BackendError as e:\n"
            "    print('refused:', e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert "refused: torch inter-op threads are already 1" in out.stdout


@needs_export
def test_crog_evaluate_feeds_a_prior_network_the_same_vectors_in_every_backend(tmp_path):
    """`crog evaluate` batches sentences through the exported graph one row at a time: each
    row must get its own sentence's vector, so the figures are torch's."""
    import json

    from crog_ros.model.fake import write_fake_ocid

    pytest.importorskip("onnx")
    if default_encoder_dir() is None:
        pytest.skip("the sentence encoder package is not installed")
    data = write_fake_ocid(tmp_path / "data", {"test": 6})
    ckpt = tiny_checkpoint(tmp_path / "prior.pt", 0, language_prior=True)
    onnx_file = tmp_path / "prior.onnx"
    assert main(["export", "--format", "onnx", "--checkpoint", str(ckpt), "--out",
                 str(onnx_file)]) == 0
    figures = {}
    for name in ["torch", *EXPORTED]:
        out = tmp_path / f"{name}.json"
        extra = [] if name == "torch" else ["--exported", str(onnx_file)]
        assert main(["evaluate", "--checkpoint", str(ckpt), "--data", str(data), "--split",
                     "test", "--backend", name, "--batch-size", "4", "--name-prior", "off",
                     "--out", str(out), "--cache-dir", str(tmp_path / "cache"), *extra]) == 0
        res = json.loads(out.read_text())
        figures[name] = (res["miou"], res["j_at_1"], res["samples"])
    assert len(set(figures.values())) == 1, figures
    assert figures["torch"][0] > 0  # masks that overlap the targets: a wrong vector shows
