"""Own-words check of session 20: both checkpoints on rendered scenes of the less tidy world
(seeds 300-309, look "full"), every referable object whose category is unique in its scene,
five phrasings of mine, through the name resolver as the perception node does; found = mask
IoU >= 0.5. From the repository root:

    .venv/bin/python docs/language_prior_s20/own_words.py PRIOR_CHECKPOINT
"""
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests"))
from scenes import render_scenes  # noqa: E402

from crog_ros.model.predictor import Predictor  # noqa: E402

PHRASES = ["hand me the {c}", "could you grab the {c} for me?", "Robot, I need the {c}, thanks.",
           "where's the {c}? pick it up", "the {col} {c} please"]


def found_counts(pred: Predictor, scenes) -> dict[str, str]:
    found = {p: [0, 0] for p in PHRASES}
    for rgb, _depth, _camera, _instances, graph in scenes:
        cats = [n.category for n in graph.referable]
        for node in graph.referable:
            if cats.count(node.category) != 1:
                continue
            gt = graph.mask(node.uid)
            for p in PHRASES:
                text, _ = pred.resolve_names(p.format(c=node.category, col=node.color))
                mask = pred.predict(rgb, text).mask
                union = np.logical_or(mask, gt).sum()
                found[p][0] += bool(union) and np.logical_and(mask, gt).sum() / union >= 0.5
                found[p][1] += 1
    return {p: f"{a}/{b}" for p, (a, b) in found.items()}


def main() -> None:
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    prior = sys.argv[1]  # session 20 ran it on /work/runs_s20/crog_cpu_default.pt
    scenes = render_scenes(range(300, 310), look="full")
    models = {"shipped": "models/crog_cpu_default.pt", "prior_s20": prior}
    print(json.dumps({name: found_counts(Predictor.load(path, backend="openvino"), scenes)
                      for name, path in models.items()}, indent=1))


if __name__ == "__main__":
    main()
