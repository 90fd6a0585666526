"""Opening OCID-VLG splits for training, evaluation and selector fitting (npz-cached), and what
a checkpoint records about its data: sizes of the add-on heads, the training vocabulary, the
object words, the dataset card. ``train`` and ``evaluate`` both use this module; neither
imports the other.
"""
from __future__ import annotations

import dataclasses
import json
import logging
import re
from pathlib import Path

import numpy as np

from .config import CROGConfig
from .transforms import CROGTrainDataset

log = logging.getLogger(__name__)


def _split_file(root: Path, version: str, split: str) -> Path:
    return root / "refer" / version / f"{split}_expressions.json"


def open_split(data, split: str, version: str, cfg: CROGConfig, keep_eval: bool = False,
               max_samples: int | None = None, cache_dir=None, progress: bool = True,
               return_base: bool = False, build: bool = True):
    """OCIDVLGDataset(data, split, version) -> CROGTrainDataset for ``cfg`` (npz-cached)."""
    from crog_ros.data.ocid import OCIDVLGDataset

    root = Path(data).resolve()
    base = OCIDVLGDataset(str(root), split, version, with_depth=False, with_semantic=True)
    n = len(base)
    indices = None
    if max_samples is not None and max_samples < n:
        indices = np.unique(np.linspace(0, n - 1, max_samples).round().astype(np.int64))
    sf = _split_file(root, version, split)
    stamp = f"{sf.stat().st_size}:{sf.stat().st_mtime_ns}" if sf.is_file() else str(n)
    cache_key = f"{root}|{version}|{split}|{n}|{stamp}"
    cache_file = None
    cdir = Path(cache_dir) if cache_dir else root / ".crog_cache"
    m = cfg.model
    try:
        cdir.mkdir(parents=True, exist_ok=True)
        tag = "eval" if keep_eval else "train"
        sub = "all" if indices is None else f"sub{len(indices)}"
        cache_file = cdir / f"{version}_{split}_{m.input_size}_{m.word_len}_{tag}_{sub}.npz"
    except OSError:
        log.warning("cache folder %s not writable; preprocessing in memory only", cdir)
    if not build and cache_file is not None and not cache_file.is_file():
        raise FileNotFoundError(cache_file)
    ds = CROGTrainDataset(base, m.input_size, m.word_len, keep_eval=keep_eval,
                          cache_file=cache_file, cache_key=cache_key, indices=indices,
                          progress=progress)
    return (ds, base) if return_base else ds


def fit_context_classes(cfg: CROGConfig, data, train_ds: CROGTrainDataset) -> CROGConfig:
    """Size the add-on heads from the dataset's class dictionary (class counts 0), or check that
    fixed sizes hold every category / instance id of the training data."""
    if cfg.loss.aux_weight <= 0:
        return cfg
    from crog_ros.data.ocid import IGNORE_CLASS, load_class_dict

    classes = load_class_dict(data)
    m = cfg.model
    sizes = {"category_classes": (m.category_classes or len(classes.cnames), "category",
                                  (train_ds.semantic, train_ds.target_class,
                                   train_ds.anchor_class))}
    if m.instance_prior:
        sizes["instance_classes"] = (m.instance_classes or len(classes.subnames), "instance",
                                     (train_ds.instances, train_ds.target_instance))
    for field_name, (n, kind, arrays) in sizes.items():
        ids = np.concatenate([a.reshape(-1) for a in arrays])
        ids = ids[ids != IGNORE_CLASS]
        if ids.size == 0:
            log.warning("loss.aux_weight > 0 but the training data has no object %s ids: the "
                        "add-on losses add nothing for them", kind)
        elif int(ids.max()) >= n:
            raise ValueError(f"{kind} id {int(ids.max())} in the training data does not fit "
                             f"model.{field_name}={n}")
    model = dataclasses.replace(m, **{k: int(v[0]) for k, v in sizes.items()})
    return dataclasses.replace(cfg, model=model).validate()


def data_recipe(data) -> dict:
    """What the checkpoint records about its training data."""
    root = Path(data).resolve()
    rec = {"root": str(root)}
    for name in ("dataset_card.json", "recipe.json", "meta.json"):
        f = root / name
        if f.is_file():
            try:
                rec[name] = json.loads(f.read_text())
            except (OSError, ValueError):
                pass
    return rec


def words_of(text: str) -> list[str]:
    return re.findall(r"[a-z]+", text.lower())


def catalog_object_names(catalog, instances: bool = True) -> list[str]:
    """Every name of an object of ``catalog`` (a ``crog_ros.sim.catalog.Catalog``): category
    names and their paraphrases / everyday names, and (``instances``) instance names."""
    names: set[str] = set()
    for cat in catalog.categories.values():
        names.update((cat.name.replace("_", " "), *cat.names, *cat.everyday_names))
    for inst in catalog.instances.values() if instances else ():
        names.update(inst.names)
    return sorted(names)


def catalog_object_words(catalog) -> list[str]:
    """Every word of :func:`catalog_object_names`."""
    return sorted({w for name in catalog_object_names(catalog) for w in words_of(name)})


def catalog_for(data=None):
    """The catalog a dataset was generated with (its card names it), or the built-in one."""
    from crog_ros.sim.catalog import Catalog

    path = None
    card = Path(data) / "dataset_card.json" if data else None
    if card is not None and card.is_file():
        try:
            path = (json.loads(card.read_text()).get("catalog") or {}).get("path") or None
        except (OSError, ValueError):
            path = None
    try:
        catalog = Catalog.load(path) if path and Path(path).is_file() else Catalog.load()
    except (OSError, ValueError) as err:
        log.warning("training catalog: %s; using the built-in catalog", err)
        catalog = Catalog.load()
    return catalog
