"""Held-out phrasing benchmark: the same targets, said in words that training never sees.

`sim/heldout_phrasing.yaml` holds carriers (sentence frames), decorations and everyday names
that dataset generation for training never reads (crog_ros.data.phrasing has the training ones;
tests/test_phrasing.py proves the two never overlap and that generation never opens the file).
`rephrase` rewrites one expression record of a generated split: it keeps the target and the
program, rebuilds the noun phrase from the program with the training vocabulary, puts it into a
held-out carrier, and swaps a category or everyday name for a held-out everyday name where one
exists for that object's category and covers exactly the objects the original name covered in
that scene (so the expression still means only its target). `crog evaluate --phrasing heldout`
evaluates a split rewritten this way. `--phrasing filler` instead keeps each sentence and inserts
one or two of the file's filler words (hesitations, a name for the robot: words that add no
meaning) at random word boundaries: the mask must not move. Each record draws from
SeedSequence([seed, question_index]): the rewrite depends only on the seed and the record.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import yaml

from crog_ros import sim_dir
from crog_ros.data import phrasing
from crog_ros.data.expressions import NAME_FILTERS, evaluate, noun_phrase, structure_of
from crog_ros.data.scene_graph import SceneGraph, node_from_instance

HELDOUT_FILE = "heldout_phrasing.yaml"


@dataclass(frozen=True)
class HeldoutPhrasing:
    phrasing: phrasing.Phrasing
    everyday_names: dict[str, tuple[str, ...]]  # category -> held-out names
    fillers: tuple[str, ...] = ()  # words that add no meaning
    path: str = ""

    def categories_called(self, name: str) -> set[str]:
        """Every category a held-out name can mean."""
        return {c for c, names in self.everyday_names.items() if name in names}


def load_heldout(path: str | Path | None = None) -> HeldoutPhrasing:
    path = Path(path) if path else sim_dir() / HELDOUT_FILE
    try:
        raw = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"held-out phrasing file not found: {path}") from None
    try:
        moods = {m: tuple(str(c) for c in cs) for m, cs in raw["carriers"].items()}
        for m, cs in moods.items():
            bad = [c for c in cs if c.count("{np}") != 1 or "{verb}" in c]
            if bad:
                raise ValueError(f"carriers.{m}: each carrier needs exactly one {{np}} and no "
                                 f"{{verb}}: {bad}")
        weights = {m: float(raw["mood_weights"][m]) for m in moods}
        marks = {m: tuple(raw["end_marks"][m]) for m in moods}
        spoken = phrasing.Phrasing(moods, weights, verbs=(), addresses=tuple(raw["addresses"]),
                                   polite_start=tuple(raw["polite_start"]),
                                   polite_end=tuple(raw["polite_end"]), end_marks=marks)
        names = {c: tuple(str(n) for n in ns) for c, ns in raw["everyday_names"].items()}
        fillers = tuple(str(w) for w in raw["fillers"])
        if not fillers or any(len(w.split()) != 1 for w in fillers):
            raise ValueError(f"fillers: one or more single words needed, got {list(fillers)}")
    except (KeyError, TypeError, AttributeError) as err:
        raise ValueError(f"{path}: malformed held-out phrasing ({type(err).__name__}: {err})"
                         ) from err
    return HeldoutPhrasing(spoken, names, fillers, str(path))


def scene_graph_of(scene: dict, catalog) -> SceneGraph:
    """Scene graph of a scenes.json record: names, colours, visibility and centres (enough for
    names, colours and locations; relations are not re-evaluated, the program is kept)."""
    nodes = []
    for o in scene["objects"]:
        c = np.asarray(o["position"], float)
        nodes.append(node_from_instance(catalog.instance(o["label"]), catalog, int(o["uid"]), c,
                                        c, c, int(o["pixels"])))
    return SceneGraph(nodes)


def rephrase(item: dict, graph: SceneGraph, heldout: HeldoutPhrasing, seed: int = 0,
             swap_names: bool = True) -> dict:
    """The record with its question in held-out phrasing (module docstring); the rest,
    program included, unchanged, plus ``"phrasing": "heldout"``. ``swap_names`` False keeps
    the training names (held-out carriers only)."""
    program = item["program"]
    s = structure_of(program, graph, int(item["answer"]))
    rng = np.random.default_rng(np.random.SeedSequence([seed, int(item["question_index"])]))
    names = [step for step in program if step.get("function") in NAME_FILTERS]
    said = {"target": names[-1], "anchor": names[0]}  # build_program: anchor chain first
    for role in ("target", "anchor"):
        ref = getattr(s, role)
        if ref is None or ref.kind == "instance" or not swap_names:
            continue
        meant = evaluate([program[0], {**said[role], "inputs": [0]}], graph)
        options = [h for h in heldout.everyday_names.get(graph.node(ref.uid).category, ())
                   if {n.uid for n in graph.present
                       if n.category in heldout.categories_called(h)} == meant]
        if options:
            s = replace(s, **{role: replace(ref, kind="everyday",
                                            name=options[int(rng.integers(len(options)))])})
    np_text, _ = noun_phrase(s, graph, item["family"], rng)
    text, _ = phrasing.sentence(np_text, rng, heldout.phrasing)
    return {**item, "question": text, "phrasing": "heldout"}


def with_fillers(text: str, rng: np.random.Generator, fillers: tuple[str, ...]) -> str:
    """``text`` with one or two filler words at random word boundaries (either end included)."""
    words = text.split()
    for _ in range(int(rng.integers(1, 3))):
        words.insert(int(rng.integers(len(words) + 1)), fillers[int(rng.integers(len(fillers)))])
    return " ".join(words)


def filler_questions(dataset, seed: int = 0, heldout: HeldoutPhrasing | None = None
                     ) -> list[str]:
    """Every item's own question of an OCIDVLGDataset with fillers inserted, in item order."""
    fillers = (heldout or load_heldout()).fillers
    return [with_fillers(item["question"], np.random.default_rng(np.random.SeedSequence(
        [seed, int(item["question_index"])])), fillers) for item in dataset.items]


def heldout_questions(dataset, seed: int = 0, heldout: HeldoutPhrasing | None = None,
                      catalog=None, swap_names: bool = True) -> list[str]:
    """Held-out questions for every item of an OCIDVLGDataset of a generated root (its
    scenes.json gives each scene's objects), in item order."""
    from crog_ros.sim.catalog import Catalog

    heldout = heldout or load_heldout()
    catalog = catalog or Catalog.load()
    path = Path(dataset.root) / "scenes.json"
    if not path.is_file():
        raise ValueError(f"held-out phrasing needs a generated dataset (crog data generate): "
                         f"{path} is missing")
    scenes = {f"{sc['seq']},{sc['image']}": sc for sc in json.loads(path.read_text())}
    graphs: dict[str, SceneGraph] = {}
    out = []
    for item in dataset.items:
        key = item["image_filename"]
        if key not in graphs:
            if key not in scenes:
                raise ValueError(f"{path}: no scene {key!r} (question {item['question_index']})")
            graphs[key] = scene_graph_of(scenes[key], catalog)
        try:
            out.append(rephrase(item, graphs[key], heldout, seed, swap_names)["question"])
        except (KeyError, TypeError, ValueError) as err:
            raise ValueError(f"question {item.get('question_index')} ({item.get('question')!r})"
                             f": cannot rephrase: {err}") from err
    return out
