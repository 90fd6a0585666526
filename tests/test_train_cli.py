"""train -> evaluate -> predict through the `crog` CLI on a tiny fake OCID-VLG folder."""
import json

import cv2
import numpy as np
import pytest
import torch

from crog_ros.cli import main
from crog_ros.model.checkpoint import load_checkpoint
from crog_ros.model.fake import write_fake_ocid
from crog_ros.model.train import lr_factor


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cli")
    data = write_fake_ocid(tmp / "data", {"train": 8, "val": 4, "test": 4})
    out = tmp / "run"
    rc = main(["train", "--data", str(data), "--preset", "crog-tiny", "--epochs", "2",
               "--batch-size", "4", "--out", str(out), "--val-samples", "4", "--no-progress",
               "--device", "cpu", "--export", str(tmp / "exported.pt")])
    assert rc == 0
    return tmp, data, out


def test_train_outputs(trained):
    tmp, _, out = trained
    for name in ("model.pt", "best.pt", "last.pt", "log.csv", "curves.png", "summary.json",
                 "config.json"):
        assert (out / name).is_file(), name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stage"] == "done" and summary["model"] == str(out / "model.pt")
    assert (tmp / "exported.pt").is_file()
    rows = (out / "log.csv").read_text().strip().splitlines()
    assert len(rows) == 3 and rows[0].startswith("epoch,")


def test_resume_continues(trained):
    tmp, data, out = trained
    rc = main(["train", "--data", str(data), "--preset", "crog-tiny", "--epochs", "3",
               "--batch-size", "4", "--out", str(out), "--val-samples", "4", "--no-progress",
               "--device", "cpu", "--resume"])
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["epochs_done"] == 3
    assert len((out / "log.csv").read_text().strip().splitlines()) == 4


def test_warm_start_adds_auxiliary_heads_sized_from_the_data(trained, capsys):
    tmp, data, out = trained
    run = tmp / "warm"
    capsys.readouterr()
    rc = main(["train", "--data", str(data), "--preset", "crog-tiny", "--epochs", "1",
               "--batch-size", "4", "--out", str(run), "--val-samples", "4", "--no-progress",
               "--device", "cpu", "--init", str(out / "best.pt"), "--aux-weight", "0.5"])
    assert rc == 0
    assert "new tensors (add-on heads)" in capsys.readouterr().err
    ck = load_checkpoint(run / "last.pt")
    # background, box, unknown in the fake dictionary
    assert ck["config"]["model"]["category_classes"] == 3
    assert ck["state_dict"]["context.category.txt.weight"].shape[0] == 3
    start = load_checkpoint(out / "best.pt")["state_dict"]
    assert all(k in ck["state_dict"] for k in start)
    assert load_checkpoint(run / "last.pt")["metrics"]["epoch"] == 1


def test_evaluate_json_and_markdown(trained, capsys):
    tmp, data, out = trained
    res_path = tmp / "results.json"
    rc = main(["evaluate", "--checkpoint", str(out / "best.pt"), "--data", str(data),
               "--split", "test", "--out", str(res_path), "--show", "2", "--backend", "torch"])
    assert rc == 0
    res = json.loads(res_path.read_text())
    for key in ("miou", "precision", "j_at_1", "j_at_any", "per_family", "samples"):
        assert key in res
    assert set(res["precision"]) == {"0.5", "0.6", "0.7", "0.8", "0.9"}
    assert res["samples"] == 4 and set(res["per_family"]) == {"name", "attribute"}
    assert res_path.with_suffix(".md").read_text().count("|") > 20
    assert len(list((tmp / "results").glob("*.png"))) == 2
    # --update-checkpoint adds the figures and keeps everything else the checkpoint records
    import shutil

    shutil.copyfile(tmp / "exported.pt", tmp / "updated.pt")
    assert main(["evaluate", "--checkpoint", str(tmp / "updated.pt"), "--data", str(data),
                 "--split", "test", "--update-checkpoint", "--backend", "torch"]) == 0
    before, after = load_checkpoint(tmp / "exported.pt"), load_checkpoint(tmp / "updated.pt")
    assert after["metrics"]["test"]["samples"] == 4
    assert before["vocabulary"] and before["data_recipe"]
    for key in ("train_state", "vocabulary", "object_words", "data_recipe", "epoch"):
        assert after.get(key) == before.get(key), key


def test_predict_cli(trained, capsys):
    tmp, data, out = trained
    rgb = np.full((96, 128, 3), 120, np.uint8)
    rgb[20:40, 30:60] = (220, 30, 30)
    cv2.imwrite(str(tmp / "a.png"), rgb[:, :, ::-1])
    capsys.readouterr()
    rc = main(["predict", "--rgb", str(tmp / "a.png"), "--text", "pick the red box",
               "--checkpoint", str(out / "best.pt"), "--out", str(tmp / "ov.png")])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    assert set(res) >= {"mask_area", "grounding_score", "grasps"}
    assert 0.0 <= res["grounding_score"] <= 1.0
    assert cv2.imread(str(tmp / "ov.png")).shape == (96, 128, 3)
    assert main(["predict", "--rgb", str(tmp / "a.png"), "--text", "  ",
                 "--checkpoint", str(out / "best.pt")]) == 2
    assert main(["predict", "--rgb", str(tmp / "missing.png"), "--text", "x",
                 "--checkpoint", str(out / "best.pt")]) == 2


def test_evaluate_rejects_non_checkpoint(trained):
    tmp, data, _ = trained
    (tmp / "x.txt").write_text("not a model")
    assert main(["evaluate", "--checkpoint", str(tmp / "x.txt"), "--data", str(data)]) == 2


def test_lr_schedule():
    # MultiStepLR closed form with warm-up
    assert lr_factor(0, 0, 10, [3], 0.1, 0) == 1.0
    assert lr_factor(3, 0, 10, [3], 0.1, 0) == pytest.approx(0.1)
    assert lr_factor(0, 4, 10, [3], 0.1, 10) == pytest.approx(0.5)
    assert lr_factor(5, 0, 10, [3, 5], 0.1, 10) == pytest.approx(0.01)


def test_fit_context_classes_sizes_the_category_and_instance_heads(trained):
    from crog_ros.data.ocid import load_class_dict
    from crog_ros.model.datasets import fit_context_classes, open_split
    from crog_ros.model.presets import get_preset

    _, data, _ = trained
    cfg = get_preset("crog-cpu")
    ds = open_split(data, "train", "multiple", cfg, progress=False)
    classes = load_class_dict(data)
    fitted = fit_context_classes(cfg, data, ds)
    assert fitted.model.category_classes == len(classes.cnames)
    assert fitted.model.instance_classes == len(classes.subnames)
    assert set(np.unique(ds.instances)) - {255} <= set(range(len(classes.subnames)))
    with pytest.raises(ValueError, match="instance id"):
        fit_context_classes(get_preset("crog-cpu", instance_classes=1), data, ds)


def test_fit_selector_explains_what_it_cannot_fit(trained, capsys):
    from crog_ros.model.checkpoint import save_checkpoint
    from crog_ros.model.crog import CROG
    from crog_ros.model.presets import get_preset

    tmp, data, out = trained
    capsys.readouterr()
    args = ["fit-selector", "--data", str(data), "--out", str(tmp / "sel.pt")]
    # the plain tiny network has no category / anchor maps to read
    assert main(args + ["--checkpoint", str(out / "best.pt")]) == 2
    assert "category_prior" in capsys.readouterr().err
    # an untrained network with the maps: its mask is one blur, no choice to learn from
    torch.manual_seed(0)
    cfg = get_preset("crog-tiny", aux_weight=0.5, category_classes=3, proj_skip=(8, 4),
                     category_prior=True, spatial_prior=True)
    save_checkpoint(tmp / "prior.pt", CROG(cfg), cfg)
    assert main(args + ["--checkpoint", str(tmp / "prior.pt")]) == 2
    assert "nothing to fit the selector on" in capsys.readouterr().err
    assert not (tmp / "sel.pt").exists()


def test_calibrate_only_sets_the_ambiguity_ratio_and_keeps_the_rest(trained, capsys):
    from crog_ros.model.checkpoint import save_checkpoint
    from crog_ros.model.crog import CROG
    from crog_ros.model.presets import get_preset
    from crog_ros.model.selector import ObjectSelector

    tmp, data, _ = trained
    torch.manual_seed(0)
    cfg = get_preset("crog-tiny", aux_weight=0.5, category_classes=3, proj_skip=(8, 4),
                     category_prior=True, spatial_prior=True)
    m = cfg.model
    selector = ObjectSelector(m.vocab_size, m.selector_embed, m.selector_hidden)
    args = ["fit-selector", "--data", str(data), "--calibrate-only", "--false-alarm-pct", "3"]
    # a selector fitted without ambiguous examples: nothing to calibrate, nothing written
    save_checkpoint(tmp / "plain.pt", CROG(cfg), cfg, selector=selector)
    capsys.readouterr()
    assert main(args + ["--checkpoint", str(tmp / "plain.pt"), "--out",
                        str(tmp / "cal0.pt")]) == 2
    assert "nothing to calibrate" in capsys.readouterr().err and not (tmp / "cal0.pt").exists()
    amb = cfg.replace(decode__detect_ambiguity=True, decode__ambiguity_ratio=0.5)
    save_checkpoint(tmp / "amb.pt", CROG(amb), amb, selector=selector, vocabulary=[320, 1125],
                    object_words=["box"], metrics={"val": {"miou": 1.0}})
    assert main(args + ["--checkpoint", str(tmp / "amb.pt"), "--out", str(tmp / "cal.pt")]) == 0
    before, after = load_checkpoint(tmp / "amb.pt"), load_checkpoint(tmp / "cal.pt")
    assert after["config_obj"].recipe.ambiguity_false_alarm_pct == 3
    assert "sweep" in after["metrics"]["selector_val"]["ambiguity"]
    assert after["metrics"]["val"] == {"miou": 1.0}
    assert after["vocabulary"] == [320, 1125] and after["object_words"] == ["box"]
    for key in before["state_dict"]:
        assert torch.equal(before["state_dict"][key], after["state_dict"][key]), key
    for key in before["selector_state"]:
        assert torch.equal(before["selector_state"][key], after["selector_state"][key]), key


def test_train_names_the_sections_of_a_bad_override(trained, capsys):
    tmp, data, _ = trained
    capsys.readouterr()
    rc = main(["train", "--data", str(data), "--preset", "crog-tiny", "--out",
               str(tmp / "bad_run"), "--no-progress", "--set", "object_selector=true"])
    assert rc == 2
    assert "did you mean decode.object_selector" in capsys.readouterr().err
    assert not (tmp / "bad_run").exists()


def _short_run(data, out, *extra):
    assert main(["train", "--data", str(data), "--preset", "crog-tiny", "--batch-size", "4",
                 "--out", str(out), "--val-samples", "0", "--no-progress", "--device", "cpu",
                 "--threads", "1", "--max-steps", "3", "--seed", "5", *extra]) == 0
    return load_checkpoint(out / "last.pt")


def test_training_is_bit_identical_for_a_seed(trained):
    tmp, data, _ = trained
    text = ["--set", "recipe.word_dropout=0.2", "--set", "recipe.word_insert=0.5"]
    a = _short_run(data, tmp / "det_a", *text)
    b = _short_run(data, tmp / "det_b", *text)
    assert a["state_dict"].keys() == b["state_dict"].keys()
    for k, v in a["state_dict"].items():
        assert torch.equal(v, b["state_dict"][k]), k
    c = _short_run(data, tmp / "det_c", *text, "--seed", "6")
    assert any(not torch.equal(v, c["state_dict"][k]) for k, v in a["state_dict"].items()
               if v.is_floating_point())


def test_checkpoint_records_the_training_vocabulary(trained):
    from crog_ros.model.checkpoint import vocabulary_from_checkpoint
    from crog_ros.model.tokenizer import tokenize
    from crog_ros.model.vocab import UNK_ID

    tmp, data, out = trained
    ck = load_checkpoint(out / "model.pt")
    vocab = vocabulary_from_checkpoint(ck)
    assert vocab is not None and UNK_ID in vocab.ids
    seen = tokenize(["pick the red box"], 17)  # the fake set's words
    assert vocab.unknown_words(seen) == 0
    odd = tokenize(["could you pick the red box please robot"], 17)
    assert vocab.unknown_words(odd) >= 2
    assert int((vocab.map(odd) == UNK_ID).sum()) >= 1
    assert vocab.words and (tuple(seen[0, 2:3].tolist()) in vocab.words)  # "pick", whole
    assert ck["object_words"] and "apple" in ck["object_words"]


def test_a_refitted_selector_keeps_what_the_network_s_checkpoint_records(tmp_path):
    """`crog fit-selector` writes the network with a new selector: the name resolver's catalog
    names, the vocabulary and the recipe's record must come along (a refit that dropped them
    left `crog evaluate` failing with "no catalog names")."""
    from crog_ros.model.checkpoint import (
        model_from_checkpoint,
        save_checkpoint,
        vocabulary_from_checkpoint,
    )
    from crog_ros.model.crog import CROG
    from crog_ros.model.fit_selector import write_refit
    from crog_ros.model.predictor import training_names
    from crog_ros.model.presets import get_preset
    from crog_ros.model.selector import ObjectSelector

    cfg = get_preset("crog-tiny", aux_weight=0.5, category_classes=3, proj_skip=(8, 4),
                     category_prior=True)
    torch.manual_seed(0)
    save_checkpoint(tmp_path / "net.pt", CROG(cfg), cfg, vocabulary=[320, 1125],
                    object_words=["box", "mug"], object_names=["box", "mug", "cup"],
                    train_state={"stage": "done"}, metrics={"val": {"miou": 1.0}, "test": 2})
    net, cfg, raw = model_from_checkpoint(tmp_path / "net.pt")
    m = cfg.model
    info = {"train_ambiguous": 3, "ambiguity_ratio": 0.4, "val": {"all": {}}, "history": []}
    write_refit(tmp_path / "refit.pt", tmp_path / "net.pt",
                raw, net, cfg.replace(decode__category_candidates=0.3,
                                      decode__anchor_threshold=0.3),
                ObjectSelector(m.vocab_size, m.selector_embed, m.selector_hidden), info)
    new = load_checkpoint(tmp_path / "refit.pt")
    assert training_names(new, new["object_words"]) == ["box", "mug", "cup"]
    assert {320, 1125} <= set(new["vocabulary"])
    assert vocabulary_from_checkpoint(new).to_list() == vocabulary_from_checkpoint(raw).to_list()
    assert new["train_state"] == {"stage": "done"}
    assert new["metrics"]["val"] == {"miou": 1.0} and "test" not in new["metrics"]
    dec = new["config_obj"].decode
    assert dec.object_selector and dec.detect_ambiguity and dec.ambiguity_ratio == 0.4
    assert dec.category_candidates == 0.3 and dec.anchor_threshold == 0.3
