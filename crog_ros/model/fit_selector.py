"""`crog fit-selector`: fit the object selector (model/selector.py) on a trained network.

The network is frozen; one pass over the train and val splits collects, per expression, the
candidate parts of its mask probability, their features, each one's IoU with the ground-truth
mask (stride 4), and the expression's tokens. The selector is trained by cross-entropy
against the best-overlapping candidate (expressions whose best candidate has IoU below
``MIN_LABEL_IOU`` teach nothing and are left out); the epoch with the best validation
selection accuracy is kept and written, with the network, as a new checkpoint that has
``decode.object_selector`` switched on. ``crog train`` runs the same fit as the last stage of
its recipe (``recipe.selector_epochs``); this command refits the selector of a trained network.

    crog fit-selector --checkpoint runs/crog_cpu/network.pt --data data/synth \\
        --out runs/crog_cpu/refit.pt
    crog fit-selector --calibrate-only --false-alarm-pct 2 --data data/synth \\
        --out models/fewer_false_alarms.pt     # the shipped selector, a stricter ratio
"""
from __future__ import annotations

import argparse
import json
import logging
import shutil
import time
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from crog_ros.data.ocid import IGNORE_CLASS

from .config import DecodeConfig, apply_overrides
from .selector import (
    CONFIDENCE_FEATURES,
    FEATURES,
    MAX_CANDIDATES,
    NUM_FEATURES,
    ObjectSelector,
    candidate_features,
    object_candidates,
)
from .vocab import augment_tokens

MIN_LABEL_IOU = 0.3
log = logging.getLogger(__name__)


@torch.inference_mode()
def collect(model, ds, batch_size: int = 16, progress: bool = True,
            vocabulary=None, decode: DecodeConfig | None = None,
            object_words=()) -> dict[str, np.ndarray]:
    """Candidates of the frozen ``model`` on every expression of the CROGTrainDataset ``ds``:
    ``feats`` (N, K, F), ``valid`` (N, K), ``iou`` (N, K), ``tokens`` (N, L; mapped to the
    training ``vocabulary`` when given, as the predictor does), ``family`` (N,).
    ``decode``: the decoding the selector will run with (its ``category_candidates``,
    ``anchor_threshold`` and ``phrase_candidates`` shape the candidates and their features;
    default: DecodeConfig()); ``object_words``: the catalog's name words, by which a
    relation is found in an expression (model/relations.py)."""
    from .evaluate import expression_maps
    from .transforms import CROGTrainDataset, normalize_batch

    decode = decode or DecodeConfig()
    object_words = frozenset(object_words or ())
    model.eval()
    n, k = len(ds), MAX_CANDIDATES
    tokens = torch.as_tensor(np.asarray(ds.tokens, np.int64))
    if vocabulary is not None:
        tokens = vocabulary.map(tokens)
    out = {"feats": np.zeros((n, k, NUM_FEATURES), np.float32), "valid": np.zeros((n, k), bool),
           "iou": np.zeros((n, k), np.float32), "family": np.asarray(ds.families, dtype=str),
           "tokens": tokens.numpy(), "cand_class": np.full((n, k), IGNORE_CLASS, np.int64),
           "target_class": np.asarray(ds.target_class, np.int64)}
    semantic = getattr(ds, "semantic", None)
    starts = range(0, n, batch_size)
    if progress:
        from tqdm import tqdm

        starts = tqdm(starts, desc="selector candidates", unit="batch", leave=False)
    for s in starts:
        items = CROGTrainDataset.collate([ds[i] for i in range(s, min(s + batch_size, n))])
        rows = expression_maps(model, normalize_batch(items["image"]), items["tokens"],
                               items["image_index"], items["sentence"], decode, ds.word_len,
                               vocabulary=vocabulary, object_words=object_words)
        gt = items["targets"][:, 0].numpy() > 127  # quantised stride-4 mask
        for j, (own, i) in enumerate(zip(rows, items["index"].tolist(), strict=True)):
            parts = object_candidates(own, decode.category_candidates)
            if not parts:
                continue
            m = len(parts)
            out["feats"][i, :m] = candidate_features(parts, own, decode.anchor_threshold,
                                                     own["relation"])
            out["valid"][i, :m] = True
            for c, p in enumerate(parts):
                union = np.logical_or(p, gt[j]).sum()
                out["iou"][i, c] = np.logical_and(p, gt[j]).sum() / union if union else 0.0
                if semantic is not None and len(semantic):
                    out["cand_class"][i, c] = majority_class(p, semantic[ds.image_of[i]])
    return out


def majority_class(part: np.ndarray, semantic: np.ndarray) -> int:
    """The most frequent known category id of the (coarser) semantic grid under ``part``."""
    grid = cv2.resize(part.astype(np.uint8), semantic.shape[::-1],
                      interpolation=cv2.INTER_NEAREST).astype(bool)
    labels = semantic[grid]
    labels = labels[labels != IGNORE_CLASS]
    return int(np.bincount(labels).argmax()) if labels.size else IGNORE_CLASS


def add_ambiguous(data: dict, category_names: dict[int, str], word_len: int,
                  vocabulary=None) -> dict:
    """Expressions that name only a category ("the coffee mug") where the frozen network
    found two or more objects of it: the selector should not prefer either. For every
    expression whose target category has several candidates, one copy reads "the <category>"
    and its target weight is spread evenly over those candidates (``soft`` target). Without
    them the selector, fitted only on unique expressions, picks one of two mugs with
    confidence and an ambiguous instruction becomes a guess."""
    from .tokenizer import tokenize_with_flags

    rows, texts, soft = [], [], []
    for i in range(len(data["iou"])):
        cls = int(data["target_class"][i])
        same = data["valid"][i] & (data["cand_class"][i] == cls)
        if cls not in category_names or same.sum() < 2 or data["iou"][i].max() < MIN_LABEL_IOU:
            continue
        rows.append(i)
        texts.append(f"the {category_names[cls]}")
        soft.append(same / same.sum())
    out = {k: v.copy() for k, v in data.items()}
    k = data["iou"].shape[1]
    base_soft = np.zeros((len(data["iou"]), k), np.float32)
    labelled = _labelled(data)
    base_soft[labelled, data["iou"][labelled].argmax(1)] = 1.0
    if not rows:
        out["soft"] = base_soft
        return out
    toks = tokenize_with_flags(texts, word_len, warn=False)[0]
    if vocabulary is not None:
        toks = vocabulary.map(toks)
    rows = np.asarray(rows)
    for key in ("feats", "valid", "iou", "cand_class", "target_class"):
        out[key] = np.concatenate([data[key], data[key][rows]])
    out["family"] = np.concatenate([data["family"], np.full(len(rows), "ambiguous")])
    out["tokens"] = np.concatenate([data["tokens"], toks.numpy()])
    out["soft"] = np.concatenate([base_soft, np.asarray(soft, np.float32)])
    return out


def _labelled(data: dict) -> np.ndarray:
    """Indices of expressions with >= 2 candidates whose best one overlaps the ground truth."""
    return np.flatnonzero((data["valid"].sum(1) >= 2) & (data["iou"].max(1) >= MIN_LABEL_IOU))


def selection_stats(selector: ObjectSelector, data: dict) -> dict:
    """Selection accuracy (picked = best-overlapping candidate) on labelled expressions and the
    mean IoU of the picked candidate over all expressions with candidates, per family,
    against the network's own choice (the candidate of highest mean probability)."""
    idx = np.flatnonzero(data["valid"].any(1))
    with torch.no_grad():
        logits = _logits(selector, data, idx)
    picked = logits.argmax(1).numpy()
    own = np.where(data["valid"][idx], data["feats"][idx, :, 0], -1.0).argmax(1)
    rows = np.arange(len(idx))
    iou_sel, iou_own = data["iou"][idx][rows, picked], data["iou"][idx][rows, own]
    best = data["iou"][idx].argmax(1)
    lab = np.isin(idx, _labelled(data))
    stats = {}
    fams = np.asarray([str(f) for f in data["family"][idx]], dtype=object)  # JSON-safe keys
    for fam in ["all", *sorted(set(fams))]:
        sel = np.ones(len(idx), bool) if fam == "all" else fams == fam
        both = sel & lab
        stats[fam] = {
            "expressions": int(sel.sum()), "ambiguous": int(both.sum()),
            "accuracy": round(100 * float((picked[both] == best[both]).mean()), 1)
            if both.any() else None,
            "network_accuracy": round(100 * float((own[both] == best[both]).mean()), 1)
            if both.any() else None,
            "candidate_iou": round(100 * float(iou_sel[sel].mean()), 1),
            "network_candidate_iou": round(100 * float(iou_own[sel].mean()), 1)}
    return stats


def _logits(selector, data, idx, tokens: torch.Tensor | None = None,
            feats: np.ndarray | None = None) -> torch.Tensor:
    tokens = torch.from_numpy(data["tokens"][idx]) if tokens is None else tokens
    feats = data["feats"][idx] if feats is None else feats
    text = selector.encode_text(tokens)
    return selector(text, torch.from_numpy(feats), torch.from_numpy(data["valid"][idx]))


def _shuffled_confidence(data: dict, idx: np.ndarray, columns: list[int], share: float,
                         rng: np.random.Generator) -> np.ndarray:
    """The features of expressions ``idx``, with the ``columns`` of a ``share`` of them
    permuted among each one's valid candidates."""
    feats = data["feats"][idx]
    if share <= 0:
        return feats
    feats = feats.copy()
    for r in np.flatnonzero(rng.random(len(idx)) < share):
        valid = np.flatnonzero(data["valid"][idx[r]])
        feats[r][np.ix_(valid, columns)] = feats[r][np.ix_(rng.permutation(valid), columns)]
    return feats


def fit(selector: ObjectSelector, train: dict, val: dict, epochs: int = 60, lr: float = 2e-3,
        batch_size: int = 256, seed: int = 0, progress: bool = True,
        word_insert: float = 0.0, confidence_shuffle: float = 0.0) -> list[dict]:
    """Train in place; keeps the weights of the epoch with the best val accuracy. Returns the
    per-epoch history. ``word_insert``: probability of an unknown token inserted into an
    expression (vocab.augment_tokens), as in the network's training. ``confidence_shuffle``:
    share of each batch's expressions whose network-confidence features
    (``selector.CONFIDENCE_FEATURES``) are shuffled among their candidates: the frozen network
    picked the right candidate of 70 % of the train split's relation expressions but of 48 %
    of val's (model card), and a selector fitted on it alone learns to trust it."""
    torch.manual_seed(seed)
    text_gen = torch.Generator().manual_seed(seed + 500)
    rng = np.random.default_rng(seed)
    idx = _labelled(train)
    if "soft" in train:  # ambiguous copies (add_ambiguous) carry an even target
        idx = np.flatnonzero(train["soft"].sum(1) > 0)
    if not len(idx):
        raise ValueError(f"no training expression has two or more candidate parts with one "
                         f"overlapping the ground truth (IoU >= {MIN_LABEL_IOU}): nothing to fit "
                         "the selector on")
    target = torch.from_numpy(train["soft"]) if "soft" in train else \
        torch.from_numpy(train["iou"].argmax(1))
    opt = torch.optim.Adam(selector.parameters(), lr=lr, weight_decay=1e-4)
    confidence = [FEATURES.index(f) for f in CONFIDENCE_FEATURES]
    history, best, best_state = [], -1.0, None
    epochs_it = range(1, epochs + 1)
    if progress:
        from tqdm import tqdm

        epochs_it = tqdm(epochs_it, desc="fit selector", unit="epoch", leave=False)
    for epoch in epochs_it:
        selector.train()
        total = 0.0
        order = rng.permutation(idx)
        for s in range(0, len(order), batch_size):
            b = order[s : s + batch_size]
            toks = augment_tokens(torch.from_numpy(train["tokens"][b]), text_gen, 0.0,
                                  word_insert)
            feats = _shuffled_confidence(train, b, confidence, confidence_shuffle, rng)
            logits = _logits(selector, train, b, toks, feats).clamp_min(-1e4)  # -inf: none
            loss = F.cross_entropy(logits, target[b])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(b)
        selector.eval()
        acc = selection_stats(selector, val)["all"]["accuracy"] or 0.0
        history.append({"epoch": epoch, "loss": round(total / len(idx), 4), "val_accuracy": acc})
        if acc > best:
            best = acc
            best_state = {k: v.detach().clone() for k, v in selector.state_dict().items()}
    selector.load_state_dict(best_state)
    selector.eval()
    return history


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("fit-selector", help="fit the object selector on a trained "
                              "network (writes a new checkpoint)", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default=None, help="trained network (default: the shipped "
                   "model)")
    p.add_argument("--data", required=True, help="OCID-VLG-format dataset root")
    p.add_argument("--version", default="multiple")
    p.add_argument("--out", required=True, help="checkpoint to write")
    p.add_argument("--epochs", type=int, default=60)
    p.add_argument("--lr", type=float, default=2e-3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-samples", type=int, default=None, help="per split (evenly spaced)")
    p.add_argument("--batch-size", type=int, default=16, help="network forward batch")
    p.add_argument("--threads", type=int, default=None, help="torch.set_num_threads")
    p.add_argument("--cache-dir", default=None)
    p.add_argument("--false-alarm-pct", type=float, default=None,
                   help="recipe.ambiguity_false_alarm_pct: decode.ambiguity_ratio is set so that "
                   "at most this %% of the val split's unique expressions are called ambiguous")
    p.add_argument("--category-candidates", type=float, default=None, metavar="T",
                   help="decode.category_candidates for the new selector: also offer it the "
                   "objects of the named category (category match > T) that the mask left "
                   "out; 0 = mask parts only (default: the checkpoint's value)")
    p.add_argument("--anchor-threshold", type=float, default=None, metavar="T",
                   help="decode.anchor_threshold for the new selector: its relation features "
                   "are measured from the anchor map's part over T (default: the "
                   "checkpoint's value)")
    p.add_argument("--phrase-candidates", choices=("on", "off"), default=None,
                   help="decode.phrase_candidates for the new selector: run a relation "
                   "instruction's target phrase through the network too and offer its objects "
                   "(default: the checkpoint's value)")
    p.add_argument("--confidence-shuffle", type=float, default=None, metavar="P",
                   help="recipe.selector_confidence_shuffle: share of fitting expressions whose "
                   "network-confidence features are shuffled among their candidates (default: "
                   "the checkpoint's value)")
    p.add_argument("--calibrate-only", action="store_true",
                   help="keep the checkpoint's selector; only recalibrate "
                   "decode.ambiguity_ratio on val and write the checkpoint to --out")
    p.set_defaults(func=run)
    return p


def fit_object_selector(net, cfg, data, version: str = "multiple", vocabulary=None,
                        epochs: int = 60, lr: float = 2e-3, seed: int = 0,
                        max_samples: int | None = None, batch_size: int = 16, cache_dir=None,
                        progress: bool = True, object_words=()) -> tuple[ObjectSelector, dict]:
    """Fit a selector on the frozen network ``net`` over the train split, keep the epoch with
    the best val accuracy; returns (selector, info for the checkpoint's recipe / metrics).
    ``object_words``: the words of the training catalog's names (the checkpoint's), by which
    the selector finds an instruction's relation."""
    from .datasets import open_split

    m = cfg.model
    if not (m.has_category and m.category_prior):
        raise ValueError(f"the selector reads the category match map (and the anchor map where "
                         f"there is one); preset {cfg.name!r} has no model.category_prior")
    splits = {}
    for split in ("train", "val"):
        ds = open_split(data, split, version, cfg, keep_eval=split == "val",
                        max_samples=max_samples, cache_dir=cache_dir, progress=progress)
        splits[split] = collect(net, ds, batch_size, progress, vocabulary, cfg.decode,
                                object_words)
    names = category_names(data)
    splits["train"] = add_ambiguous(splits["train"], names, m.word_len, vocabulary)
    val_ambiguous = add_ambiguous(splits["val"], names, m.word_len, vocabulary)
    torch.manual_seed(seed)  # the selector's initial weights
    selector = ObjectSelector(m.vocab_size, m.selector_embed, m.selector_hidden,
                              object_words=object_words)
    history = fit(selector, splits["train"], splits["val"], epochs, lr, seed=seed,
                  progress=progress, word_insert=cfg.recipe.word_insert,
                  confidence_shuffle=cfg.recipe.selector_confidence_shuffle)
    stats = selection_stats(selector, splits["val"])
    ratio, stats["ambiguity"] = ambiguity_fit(selector, val_ambiguous, cfg)
    info = {"epochs": epochs, "lr": lr, "seed": seed, "max_samples": max_samples,
            "confidence_shuffle": cfg.recipe.selector_confidence_shuffle,
            "ambiguity_ratio": ratio,
            "train_labelled": int(len(_labelled(splits["train"]))),
            "train_ambiguous": int((splits["train"]["family"] == "ambiguous").sum()),
            "val": stats, "history": history}
    return selector, info


def category_names(data) -> dict[int, str]:
    """Category id -> its name as a person would say it, from the class dictionary."""
    from crog_ros.data.ocid import load_class_dict

    try:
        cnames = load_class_dict(data).cnames
    except (FileNotFoundError, ValueError):
        return {}
    return {int(i): name.replace("_", " ") for name, i in cnames.items()
            if name not in ("background", "unknown")}


def _second_to_best(selector: ObjectSelector, data: dict) -> dict[str, np.ndarray]:
    """Second-best over best selector weight, for the ambiguous val copies and for the split's
    own unique expressions, each where the network found >= 2 candidates."""
    fam = data["family"]
    multi = data["valid"].sum(1) >= 2
    out = {}
    for name, sel in (("ambiguous", (fam == "ambiguous") & multi),
                      ("unique", (fam != "ambiguous") & multi)):
        idx = np.flatnonzero(sel)
        if not len(idx):
            continue
        with torch.no_grad():
            w = _logits(selector, data, idx).softmax(1).numpy()
        top = np.sort(w, 1)[:, ::-1]
        out[name] = top[:, 1] / np.maximum(top[:, 0], 1e-12)
    return out


def ambiguity_stats(selector: ObjectSelector, data: dict, ratio: float) -> dict:
    """How often the ambiguity rule (second weight >= ratio x best) fires on the ambiguous
    val copies (should: high) and on the split's own unique expressions with >= 2
    candidates (should not: low)."""
    rel = _second_to_best(selector, data)
    return {name: {"expressions": int(len(rel[name])),
                   "flagged_pct": round(100 * float((rel[name] >= ratio).mean()), 1)}
            if name in rel else None for name in ("ambiguous", "unique")}


AMBIGUITY_RATIOS = tuple(round(0.3 + 0.05 * i, 2) for i in range(15))  # 0.3 ... 1.0


def calibrate_ambiguity_ratio(selector: ObjectSelector, data: dict, max_false_alarm_pct: float,
                              default: float) -> tuple[float, list[dict]]:
    """The most sensitive ``decode.ambiguity_ratio`` of ``AMBIGUITY_RATIOS`` that flags at most
    ``max_false_alarm_pct`` % of the val split's unique expressions (a false "ambiguous" stops
    a pick that would have worked); returns (ratio, the sweep). ``default`` when the split has
    no unique expression with two candidates to judge by, and 1.0 (only exact ties) when
    every ratio flags too many."""
    rel = _second_to_best(selector, data)
    if "unique" not in rel:
        return default, []
    sweep = [{"ratio": r, **{name: round(100 * float((v >= r).mean()), 1)
                             for name, v in rel.items()}} for r in AMBIGUITY_RATIOS]
    fits = [row["ratio"] for row in sweep if row["unique"] <= max_false_alarm_pct]
    return (fits[0] if fits else 1.0), sweep


def ambiguity_fit(selector: ObjectSelector, val_ambiguous: dict, cfg) -> tuple[float, dict]:
    """decode.ambiguity_ratio for ``selector`` (calibrated on the val split with its ambiguous
    copies when recipe.ambiguity_false_alarm_pct > 0, else the configured one) and its stats."""
    ratio, sweep = cfg.decode.ambiguity_ratio, []
    if cfg.recipe.ambiguity_false_alarm_pct > 0:
        ratio, sweep = calibrate_ambiguity_ratio(selector, val_ambiguous,
                                                 cfg.recipe.ambiguity_false_alarm_pct, ratio)
    return ratio, {**ambiguity_stats(selector, val_ambiguous, ratio), "ratio": ratio,
                   "sweep": sweep}


def calibrate_only(args, path: Path, net, cfg, raw: dict, vocabulary) -> dict:
    """Keep the checkpoint's selector; set decode.ambiguity_ratio from the val split
    (``--calibrate-only``) and write the checkpoint, otherwise unchanged, to ``args.out``."""
    from .checkpoint import selector_from_checkpoint, update_checkpoint
    from .datasets import open_split

    selector = selector_from_checkpoint(raw)
    if selector is None or not cfg.decode.detect_ambiguity:
        raise ValueError(f"{path}: no object selector fitted with ambiguous examples "
                         "(decode.detect_ambiguity is off): there is nothing to calibrate; "
                         "refit it without --calibrate-only")
    if cfg.recipe.ambiguity_false_alarm_pct <= 0:
        raise ValueError("--calibrate-only needs a false-alarm bound > 0 (--false-alarm-pct)")
    ds = open_split(args.data, "val", args.version, cfg, keep_eval=True,
                    max_samples=args.max_samples, cache_dir=args.cache_dir)
    val = add_ambiguous(collect(net, ds, args.batch_size, True, vocabulary, cfg.decode,
                                selector.object_words),
                        category_names(args.data), cfg.model.word_len, vocabulary)
    ratio, stats = ambiguity_fit(selector, val, cfg)
    metrics = dict(raw.get("metrics") or {})
    metrics["selector_val"] = {**(metrics.get("selector_val") or {}), "ambiguity": stats}
    if Path(args.out).resolve() != path.resolve():
        shutil.copyfile(path, args.out)
    update_checkpoint(args.out, metrics=metrics, cfg=cfg.replace(decode__ambiguity_ratio=ratio))
    return stats


def write_refit(out, path: Path, raw: dict, net, cfg, selector: ObjectSelector,
                info: dict) -> Path:
    """The network of checkpoint ``path`` (loaded as ``raw``) with a newly fitted ``selector``,
    written to ``out``. Everything the network's checkpoint records about its training stays:
    the vocabulary, the catalog's object words and names (the name resolver maps a person's
    names onto them) and the recipe's record; of the metrics, the network's validation figures
    stay and the selector's are the new one's."""
    from .checkpoint import save_checkpoint, vocabulary_from_checkpoint

    cfg = cfg.replace(decode__object_selector=True,
                      decode__detect_ambiguity=info["train_ambiguous"] > 0,
                      decode__ambiguity_ratio=info["ambiguity_ratio"])
    recipe = dict(raw.get("data_recipe") or {})
    recipe["selector"] = {"network": str(path),
                          **{k: v for k, v in info.items() if k not in ("val", "history")}}
    # the network's own training figures stay true; evaluations with the old selector do not
    metrics = {k: v for k, v in (raw.get("metrics") or {}).items() if k in ("val", "epoch")}
    metrics.update(selector_val=info["val"], selector_history=info["history"])
    return save_checkpoint(out, net, cfg, data_recipe=recipe, metrics=metrics,
                           epoch=raw.get("epoch"), half=True, selector=selector,
                           vocabulary=vocabulary_from_checkpoint(raw),
                           object_words=raw.get("object_words"),
                           object_names=raw.get("object_names"),
                           train_state=raw.get("train_state"))


def run(args) -> int:
    from .checkpoint import model_from_checkpoint, vocabulary_from_checkpoint
    from .predictor import default_checkpoint_path

    if args.threads:
        torch.set_num_threads(args.threads)
    t0 = time.time()
    path = Path(args.checkpoint) if args.checkpoint else default_checkpoint_path()
    net, cfg, raw = model_from_checkpoint(path)
    vocabulary = vocabulary_from_checkpoint(raw)
    if args.false_alarm_pct is not None:
        cfg = cfg.replace(recipe__ambiguity_false_alarm_pct=args.false_alarm_pct)
    fitted_on = {name: value for name, value in (
        ("decode.category_candidates", args.category_candidates),
        ("decode.anchor_threshold", args.anchor_threshold),
        ("decode.phrase_candidates", None if args.phrase_candidates is None
         else args.phrase_candidates == "on"),
        ("recipe.selector_confidence_shuffle", args.confidence_shuffle)) if value is not None}
    if fitted_on:
        if args.calibrate_only:
            raise ValueError("--category-candidates / --anchor-threshold / --phrase-candidates "
                             "/ --confidence-shuffle change what the selector chooses from, "
                             "sees or learns: refit it (without --calibrate-only)")
        cfg = apply_overrides(cfg, fitted_on)
    if args.calibrate_only:
        stats = calibrate_only(args, path, net, cfg, raw, vocabulary)
        print(json.dumps({"out": args.out, "ambiguity": stats,
                          "seconds": round(time.time() - t0, 1)}, indent=2))
        return 0
    selector, info = fit_object_selector(
        net, cfg, args.data, args.version, vocabulary, args.epochs, args.lr, args.seed,
        args.max_samples, args.batch_size, args.cache_dir, object_words=raw.get("object_words"))
    write_refit(args.out, path, raw, net, cfg, selector, info)
    print(json.dumps({"out": args.out, "val": info["val"],
                      "seconds": round(time.time() - t0, 1)}, indent=2))
    return 0
