"""Asked for what is not there: how perception answers an instruction whose kind of object is
not in view, against instructions about objects that are.

    .venv/bin/python tools/absent_objects.py --data data/synth --split test \\
        --out docs/absent_objects

Every expression of the split is asked twice: on its own image (present) and, on the same
image, as the text of another expression whose target category is nowhere in that image
(absent). Each answer goes through the checkpoint's decoding and perception's own checks
(`crog_ros.perception.not_found_reason`, then ambiguity) for every ``--support`` threshold
(`min_category_support`) and ``--check-below`` score (`category_check_below`; 1 = every
answer). An answer counts as right when its mask overlaps the target with
IoU >= 0.5. Writes ``<split>.json`` and ``<split>.md`` (a table) to ``--out``.
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from crog_ros.data.ocid import IGNORE_CLASS
from crog_ros.metrics import mask_iou
from crog_ros.model.checkpoint import (
    model_from_checkpoint,
    selector_from_checkpoint,
    vocabulary_from_checkpoint,
)
from crog_ros.model.datasets import open_split
from crog_ros.model.evaluate import expression_maps
from crog_ros.model.predictor import default_checkpoint_path, postprocess
from crog_ros.model.transforms import CROGTrainDataset, normalize_batch, output_affine
from crog_ros.perception import not_found_reason


def absent_partner(ds, rng) -> list[int | None]:
    """Per expression, another expression of the split whose target category is absent from
    the first one's image (None when 200 tries find none)."""
    present = [set(np.unique(sem).tolist()) - {IGNORE_CLASS} for sem in ds.semantic]
    target = np.asarray(ds.target_class)
    out = []
    for i in range(len(ds)):
        seen = present[ds.image_of[i]]
        out.append(next((int(j) for j in rng.permutation(len(ds))[:200]
                         if target[j] not in seen), None))
    return out


def answers(net, cfg, selector, vocabulary, ds, pairs, batch_size=16):
    """[(absent?, decoded answer, IoU with the image's target)] for (image, text) pairs."""
    out = []
    for s in tqdm(range(0, len(pairs), batch_size), desc="absent objects", unit="batch"):
        batch = pairs[s:s + batch_size]
        items = CROGTrainDataset.collate([ds[i] for i, _ in batch])
        texts = [ds[j] for _, j in batch]
        rows = expression_maps(net, normalize_batch(items["image"]),
                               torch.stack([torch.as_tensor(t["tokens"]) for t in texts]),
                               items["image_index"], [t["sentence"] for t in texts],
                               cfg.decode, cfg.model.word_len, selector, vocabulary)
        for maps, (i, j) in zip(rows, batch, strict=True):
            dec = postprocess(maps, output_affine(ds.affines[i][0], cfg.model.out_stride),
                              ds.mask_shapes[i], cfg, top_k=1, selector=selector,
                              selector_input=maps.get("selector_input"))
            out.append((i != j, dec, mask_iou(dec.mask, ds.gt_mask(i))))
    return out


def outcomes(results, min_grounding_score: float, support: float,
             check_below: float = 1.0) -> dict:
    """Shares (%) of the present and absent asks by what perception answers."""
    rows = {"present": [], "absent": []}
    for absent, dec, iou in results:
        if not_found_reason(dec, min_grounding_score, support, check_below):
            kind = "not found"
        elif len(dec.matches) > 1:
            kind = "ambiguous"
        else:
            kind = "wrong" if absent or iou < 0.5 else "right"
        rows["absent" if absent else "present"].append(kind)
    return {side: {kind: round(100.0 * kinds.count(kind) / max(len(kinds), 1), 1)
                   for kind in ("right", "wrong", "ambiguous", "not found")} | {"n": len(kinds)}
            for side, kinds in rows.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=None, help="default: the shipped model")
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--version", default="multiple")
    ap.add_argument("--support", type=float, nargs="+", default=[0.0, 0.05, 0.1, 0.15, 0.2])
    ap.add_argument("--check-below", type=float, nargs="+", default=[1.0, 0.7])
    ap.add_argument("--min-grounding-score", type=float, default=0.3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    torch.set_num_threads(2)
    path = Path(args.checkpoint) if args.checkpoint else default_checkpoint_path()
    net, cfg, raw = model_from_checkpoint(path)
    net.eval()
    ds = open_split(args.data, args.split, args.version, cfg, keep_eval=True, progress=False)
    partners = absent_partner(ds, np.random.default_rng(args.seed))
    pairs = [(i, i) for i in range(len(ds))] + [(i, j) for i, j in enumerate(partners)
                                                 if j is not None]
    results = answers(net, cfg, selector_from_checkpoint(raw), vocabulary_from_checkpoint(raw),
                      ds, pairs)
    table = {(t, c): outcomes(results, args.min_grounding_score, t, c)
             for c in args.check_below for t in args.support}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    record = {"checkpoint": path.name, "split": args.split, "seed": args.seed,
              "min_grounding_score": args.min_grounding_score,
              "by_min_category_support_and_check_below": [
                  {"min_category_support": t, "category_check_below": c, **v}
                  for (t, c), v in table.items()]}
    (out / f"{args.split}.json").write_text(json.dumps(record, indent=2) + "\n")
    first = next(iter(table.values()))
    lines = [f"# Asked for what is not there ({args.split} split, {path.name})", "",
             f"{first['present']['n']} expressions asked on their own image "
             f"(present) and {first['absent']['n']} asked on an image without "
             f"their kind of object (absent); min_grounding_score {args.min_grounding_score}.",
             "", "| min_category_support | category_check_below | present: right | wrong | "
             "ambiguous | not found | absent: not found | ambiguous | answered (wrong) |",
             "|---" * 9 + "|"]
    for (t, c), v in table.items():
        p, a = v["present"], v["absent"]
        lines.append(f"| {t} | {c} | {p['right']} | {p['wrong']} | {p['ambiguous']} | "
                     f"{p['not found']} | {a['not found']} | {a['ambiguous']} | {a['wrong']} |")
    (out / f"{args.split}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
