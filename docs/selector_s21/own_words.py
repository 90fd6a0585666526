"""Own-words check of session 21: two selectors on one network, on rendered cluttered scenes of
the less tidy world (seeds 400-499, look "full", one distractor of a chosen category, so at
least one category has two objects), for the objects that share their category with another.
Phrasings of mine, never in training or tuning, read through the name resolver as the
perception node does; found = mask IoU >= 0.5. A phrase is asked only where the scene graph
makes it true of this object and of no other of its category (strictly). From the repository
root:

    .venv/bin/python docs/selector_s21/own_words.py OLD_CHECKPOINT [NEW_CHECKPOINT]

Counts per family and per phrasing (session 24 added the phrasing keys).
"""
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests"))
from scenes import render_scenes  # noqa: E402

from crog_ros.model.predictor import Predictor  # noqa: E402

LOCATION = {"leftmost": "grab the {c} on the far left", "rightmost": "I want the {c} furthest "
            "to the right, please"}
RELATION = {"left": "could you pick up the {c} just left of the {a}?",
            "right": "the {c} on the right-hand side of the {a}, thanks",
            "behind": "hand me the {c} behind the {a}",
            "front": "get me the {c} in front of the {a}"}


def questions(graph) -> list[tuple[str, str, int, str]]:
    """(kind, instruction, target uid, phrasing) that hold of the target alone among its
    category."""
    nodes = graph.referable
    out = []
    for t in nodes:
        same = [n for n in nodes if n.category == t.category]
        if len(same) < 2:
            continue
        for loc, phrase in LOCATION.items():
            if graph.locate(loc, same, loose=True) == [t]:
                out.append(("location", phrase.format(c=t.category), t.uid, loc))
        for a in nodes:
            if a.category == t.category or sum(n.category == a.category for n in nodes) != 1:
                continue
            for rel, phrase in RELATION.items():
                if graph.holds(rel, t, a, loose=False) and not any(
                        graph.holds(rel, o, a, loose=True) for o in same if o is not t):
                    out.append(("relation", phrase.format(c=t.category, a=a.category), t.uid,
                                rel))
    return out


def found_counts(pred: Predictor, scenes) -> dict:
    found: dict[str, list[int]] = {}
    for rgb, _depth, _camera, _instances, graph in scenes:
        for kind, q, uid, phrasing in questions(graph):
            text, _ = pred.resolve_names(q)
            mask = pred.predict(rgb, text).mask
            gt = graph.mask(uid)
            union = np.logical_or(mask, gt).sum()
            hit = bool(union) and np.logical_and(mask, gt).sum() / union >= 0.5
            for key in (kind, "all", f"{kind}: {phrasing}"):
                found.setdefault(key, [0, 0])
                found[key][0] += hit
                found[key][1] += 1
    return {k: f"{a}/{b}" for k, (a, b) in found.items()}


def main() -> None:
    if len(sys.argv) not in (2, 3):
        raise SystemExit(__doc__)
    scenes = render_scenes(range(400, 500), distractors=1, mode="cluttered", look="full")
    models = {"old": sys.argv[1],
              "new": sys.argv[2] if len(sys.argv) == 3 else "models/crog_cpu_default.pt"}
    print(json.dumps({name: found_counts(Predictor.load(path, backend="openvino"), scenes)
                      for name, path in models.items()}, indent=1))


if __name__ == "__main__":
    main()
