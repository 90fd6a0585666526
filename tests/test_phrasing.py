"""Training phrasing vs the held-out phrasing benchmark: never overlapping, never read by
training-set generation; the held-out rewrite keeps every target and its uniqueness."""
import json
import re
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from crog_ros.data import ocid, phrasing
from crog_ros.data.expressions import generate_expression
from crog_ros.data.phrasing_heldout import (
    HELDOUT_FILE,
    filler_questions,
    heldout_questions,
    load_heldout,
    rephrase,
    scene_graph_of,
)
from crog_ros.data.scene_graph import SceneGraph, node_from_instance
from crog_ros.sim.catalog import Catalog

# Generates a small set in a fresh interpreter that records every file it opens (audit hook),
# then opens the held-out file on purpose, so the test can tell that the hook sees it.
GENERATE = """
import json, sys
opened = []
sys.addaudithook(lambda ev, args: opened.append(str(args[0])) if ev == "open" else None)
from crog_ros.data.generate import GenerationParams, generate
generate(sys.argv[1], GenerationParams(scenes=3, seed=3, with_arms=False), progress=False)
during = list(opened)
heldout_imported = "crog_ros.data.phrasing_heldout" in sys.modules
from crog_ros.data.phrasing_heldout import load_heldout
load_heldout()
print(json.dumps({"during": during, "after": opened[len(during):],
                  "heldout_imported": heldout_imported}))
"""


@pytest.fixture(scope="module")
def catalog():
    return Catalog.load()


@pytest.fixture(scope="module")
def heldout():
    return load_heldout()


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    root = tmp_path_factory.mktemp("heldout_set")
    out = subprocess.run([sys.executable, "-c", GENERATE, str(root)], capture_output=True,
                         text=True, timeout=300, check=True)
    return root, json.loads(out.stdout.strip().splitlines()[-1])


def _frame(carrier: str) -> tuple[str, str]:
    """(words before, words after) the noun phrase, without punctuation."""
    before, after = carrier.lower().split("{np}")
    clean = lambda s: " ".join(re.sub(r"[,.!?]", " ", s).split())  # noqa: E731
    return clean(before), clean(after)


def test_heldout_carriers_decorations_and_names_are_never_training_ones(catalog, heldout):
    train = {_frame(c) for c in phrasing.TRAINING.carriers()}
    held = [_frame(c) for c in heldout.phrasing.carriers()]
    assert len(held) >= 20 and not set(held) & train
    assert set(heldout.phrasing.moods) == set(phrasing.TRAINING.moods)
    for field in ("addresses", "polite_start", "polite_end"):
        words = {x.strip(" ,") for x in getattr(phrasing.TRAINING, field)}
        assert not words & {x.strip(" ,") for x in getattr(heldout.phrasing, field)}, field
    trained_names = {x for c in catalog.categories.values() for x in c.names + c.everyday_names}
    trained_names |= {x for i in catalog.instances.values() for x in i.names}
    trained_names |= {x for c in catalog.colors.values() for x in c.names}
    held_names = {x for ns in heldout.everyday_names.values() for x in ns}
    assert held_names and not held_names & trained_names
    assert set(heldout.everyday_names) <= set(catalog.categories)
    trained_words = {w for x in trained_names for w in x.split()}
    for c in phrasing.TRAINING.carriers():
        trained_words |= set(re.sub(r"[,.!?{}]", " ", c.lower()).split())
    for field in ("addresses", "polite_start", "polite_end"):
        trained_words |= {w for x in getattr(phrasing.TRAINING, field)
                          for w in re.sub(r"[,.!?]", " ", x.lower()).split()}
    assert len(heldout.fillers) >= 5 and not set(heldout.fillers) & trained_words


def test_fillers_are_inserted_between_words_and_keep_the_sentence(heldout):
    from crog_ros.data.phrasing_heldout import with_fillers

    text = "could you hand me the red apple left of the bowl?"
    for seed in range(20):
        out = with_fillers(text, np.random.default_rng(seed), heldout.fillers)
        added = [w for w in out.split() if w in heldout.fillers]
        assert 1 <= len(added) <= 2
        assert [w for w in out.split() if w not in heldout.fillers] == text.split()


def test_training_generation_never_opens_the_heldout_file(generated):
    root, seen = generated
    assert (root / "dataset_card.json").is_file()
    assert any(p.endswith("catalog.yaml") for p in seen["during"])  # the hook saw the reads
    assert not [p for p in seen["during"] if HELDOUT_FILE in p]
    assert not seen["heldout_imported"]
    assert any(p.endswith(HELDOUT_FILE) for p in seen["after"])  # ... and would see this one


def _items(root):
    return [it for s in ocid.SPLITS for it in ocid.load_expressions(root, "multiple", s)]


def test_rephrase_keeps_target_program_and_uniqueness(generated, catalog, heldout):
    root, _ = generated
    scenes = {f"{s['seq']},{s['image']}": s for s in json.loads((root / "scenes.json").read_text())}
    items = _items(root)
    assert len(items) >= 12
    patterns = [re.compile(re.escape(c.lower()).replace(r"\{np\}", ".+"))
                for c in heldout.phrasing.carriers()]
    swapped, by_seed = 0, {5: [], 6: []}
    for it in items:
        g = scene_graph_of(scenes[it["image_filename"]], catalog)
        new = rephrase(it, g, heldout, seed=5)
        assert new == rephrase(it, g, heldout, seed=5)  # deterministic for a seed
        by_seed[5].append(new["question"])
        by_seed[6].append(rephrase(it, g, heldout, seed=6)["question"])
        keep = ("question", "phrasing")
        assert {k: v for k, v in new.items() if k not in keep} == {
            k: v for k, v in it.items() if k not in keep}
        text = new["question"].lower()
        assert new["phrasing"] == "heldout" and text != it["question"].lower()
        assert any(p.search(text) for p in patterns), text
        # an everyday name in the text covers exactly what the original noun covered
        present = [o for o in scenes[it["image_filename"]]["objects"] if o["pixels"] >= 30]
        cat_of = {o["uid"]: catalog.instance(o["label"]).category for o in present}
        for name in {x for ns in heldout.everyday_names.values() for x in ns}:
            if re.search(rf"\b{re.escape(name)}\b", text):
                swapped += 1
                covers = {u for u, c in cat_of.items() if name in heldout.everyday_names.get(c, ())}
                originals = [s for s in it["program"] if s["function"] in ("filter_category",
                                                                           "filter_name")]
                assert any(covers == _selected(s, cat_of, catalog) for s in originals), (
                    text, it["question"], covers)
                assert int(it["answer"]) in covers or "relate" in str(it["program"])
    assert swapped >= 3
    assert by_seed[5] != by_seed[6]  # another seed, other sentences


def _selected(step, cat_of, catalog):
    v = step["value_inputs"][0]
    if step["function"] == "filter_category":
        return {u for u, c in cat_of.items() if c == v}
    return {u for u, c in cat_of.items()
            if v in catalog.categories[c].names + catalog.categories[c].everyday_names}


def _node(catalog, uid, label, x, y):
    inst = catalog.instance(label)
    c = np.array([x, y, inst.rest_extents[2] / 2])
    return node_from_instance(inst, catalog, uid, c, c - 0.03, c + 0.03, 1000)


def _record(g, uid, family, qid, rng):
    e = generate_expression(g, uid, family, rng)
    return {"question": e.text, "question_index": qid, "answer": uid, "program": e.program,
            "family": e.family}


def _heldout_texts(g, heldout, rng, n=40, swap_names=True):
    """Held-out rewrites of name-family records of object 1 that name its category."""
    records = [_record(g, 1, "name", q, rng) for q in range(n)]
    return [rephrase(r, g, heldout, swap_names=swap_names)["question"].lower() for r in records
            if r["program"][1]["function"] != "filter_instance"]


def test_heldout_name_only_where_it_still_means_the_target_alone(catalog, heldout):
    rng = np.random.default_rng(0)
    lone = SceneGraph([_node(catalog, 1, "cereal_box_1", -0.15, 0.0),
                       _node(catalog, 2, "apple_1", 0.15, 0.0)])
    texts = _heldout_texts(lone, heldout, rng)
    assert texts and all(re.search(r"\b(carton|breakfast cereal)\b", t) for t in texts), texts
    kept = _heldout_texts(lone, heldout, rng, swap_names=False)  # held-out carriers only
    assert kept and not any(re.search(r"\b(carton|breakfast cereal)\b", t) for t in kept)
    both = SceneGraph([_node(catalog, 1, "cereal_box_1", -0.15, 0.0),
                       _node(catalog, 2, "kleenex_1", 0.15, 0.0)])  # "carton" covers both
    texts = _heldout_texts(both, heldout, rng)
    assert all("carton" not in t for t in texts) and any("breakfast cereal" in t for t in texts)


def test_heldout_needs_a_generated_set(tmp_path):
    with pytest.raises(ValueError, match="needs a generated dataset"):
        heldout_questions(SimpleNamespace(root=tmp_path, items=[]))
    bad = tmp_path / "h.yaml"
    bad.write_text(Path(load_heldout().path).read_text().replace("bin the {np}", "bin it"))
    with pytest.raises(ValueError, match=r"exactly one \{np\}"):
        load_heldout(bad)


def test_evaluate_heldout_phrasing(generated, tmp_path, monkeypatch):
    """`crog evaluate --phrasing heldout|heldout-carriers` runs the shipped model on the
    rewritten sentences."""
    from crog_ros.cli import main
    from crog_ros.model import evaluate as ev

    root, _ = generated
    seen = {}
    real = ev.evaluate_dataset

    def recording(model, cfg, ds, *a, **k):
        seen.setdefault("sentences", []).append(list(ds.sentences))
        return real(model, cfg, ds, *a, **k)

    monkeypatch.setattr(ev, "evaluate_dataset", recording)
    base = ocid.OCIDVLGDataset(root, "train", "multiple")
    idx = np.unique(np.linspace(0, len(base) - 1, 3).round().astype(int))
    for ph, swap in (("heldout", True), ("heldout-carriers", False), ("filler", None)):
        out = tmp_path / f"{ph}.json"
        assert main(["evaluate", "--data", str(root), "--split", "train", "--max-samples", "3",
                     "--phrasing", ph, "--out", str(out), "--threads", "2",
                     "--name-prior", "off"]) == 0
        res = json.loads(out.read_text())
        assert res["phrasing"] == ph and res["samples"] == 3
        assert f"{ph} phrasing" in out.with_suffix(".md").read_text()
        questions = (filler_questions(base, 0) if swap is None
                     else heldout_questions(base, 0, swap_names=swap))
        held = seen["sentences"].pop(0)
        assert held == [questions[i] for i in idx]
        assert all(h != base.items[i]["question"] for h, i in zip(held, idx, strict=True))
    # with the name resolver (the default, as in the perception node) the network reads each
    # held-out sentence as the resolver rewrites it
    from crog_ros.model.predictor import Predictor

    resolver = Predictor.load(num_threads=2).resolver
    out = tmp_path / "resolved.json"
    assert main(["evaluate", "--data", str(root), "--split", "train", "--max-samples", "3",
                 "--phrasing", "heldout", "--out", str(out), "--threads", "2"]) == 0
    read = [resolver.resolve(q)[0] for q in heldout_questions(base, 0)]
    assert seen["sentences"].pop(0) == [read[i] for i in idx]
    prior = json.loads(out.read_text())["name_prior"]
    assert prior["threshold"] == 0.55 and prior["sentences"] == 3
    assert prior["sentences_changed"] == sum(read[i] != heldout_questions(base, 0)[i]
                                             for i in idx)
