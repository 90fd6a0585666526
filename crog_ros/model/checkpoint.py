"""CROG checkpoint files: one ``torch.save`` dict, loadable with ``weights_only=True``.

Layout (format 2)::

    {"magic": "crog_ros.checkpoint", "format_version": 2,
     "preset": "crog-cpu", "config": {"name", "model", "loss", "decode", "recipe"},
     "tokenizer": TOKENIZER_ID, "state_dict": {...network...},
     "selector_state": {...} | None (the object selector, a module of the predictor),
     "selector_features": [the selector's features] | None (optional: without it, those of
                          selectors fitted before the field, selector.FEATURES_V1),
     "vocabulary": [token ids seen in training] | None,
     "vocabulary_words": [[token ids of one whole word seen in training], ...] | None
                         (optional: without it each token is judged on its own),
     "object_words": [words naming the training catalog's objects] | None,
     "object_names": [the training catalog's category and everyday names] | None (optional),
     "state_dtype": "float32" | "float16",
     "data_recipe": {...}, "metrics": {...}, "epoch": int, "created": iso time,
     "optimizer": {...} (optional, training checkpoints only), "train_state": {...} (optional)}

Format 1 (one flat config, the selector's weights inside the network's state dict under
``selector.``, the add-on heads under ``aux.``, no vocabulary) still loads: it is converted on
load, with a message saying so and what it lacks.

Shipped / best checkpoints store floating weights as float16 (like OpenAI's CLIP release) and are
cast back to float32 on load; resumable training checkpoints keep float32 + optimizer state.
"""
from __future__ import annotations

import datetime as _dt
import logging
import os
import zipfile
from pathlib import Path

import torch

from .config import CROGConfig, from_flat_v1
from .crog import CROG
from .tokenizer import TOKENIZER_ID

MAGIC = "crog_ros.checkpoint"
FORMAT_VERSION = 2
# format-1 state-dict prefixes -> format 2 (the add-on heads became modules of SceneContext)
_V1_KEYS = (("aux.sem8.", "context.category.pix8."), ("aux.sem16.", "context.category.pix16."),
            ("aux.txt_inst.", "context.instance.txt."), ("aux.txt.", "context.category.txt."),
            ("aux.inst8.", "context.instance.pix8."), ("aux.inst16.", "context.instance.pix16."),
            ("aux.anchor.", "context.spatial.anchor."))
log = logging.getLogger(__name__)


class CheckpointError(ValueError):
    """The file is not a usable CROG checkpoint (the message says why)."""


def _state(module: torch.nn.Module, half: bool) -> dict:
    out = {}
    for k, v in module.state_dict().items():
        v = v.detach().cpu()
        if half and v.is_floating_point():
            v = v.half()
        out[k] = v.clone()
    return out


def save_checkpoint(path, model: torch.nn.Module, cfg: CROGConfig, *, data_recipe=None,
                    metrics=None, epoch: int | None = None, optimizer=None, train_state=None,
                    half: bool = False, selector: torch.nn.Module | None = None,
                    vocabulary=None, object_words=None, object_names=None) -> Path:
    """Write atomically (tmp file + rename). ``half`` stores floating tensors as float16.
    ``vocabulary``: a ``Vocabulary`` or a list of token ids (None = not recorded);
    ``object_words``: the words of the training catalog's object names (instances included);
    ``object_names``: its category and everyday names, which model/names.py maps a person's
    own names onto."""
    model = getattr(model, "module", model)
    words = None
    if vocabulary is not None and not isinstance(vocabulary, list):
        vocabulary, words = vocabulary.to_list(), vocabulary.words_list()
    ckpt = {
        "magic": MAGIC,
        "format_version": FORMAT_VERSION,
        "preset": cfg.name,
        "config": cfg.to_dict(),
        "tokenizer": TOKENIZER_ID,
        "state_dict": _state(model, half),
        "selector_state": _state(selector, half) if selector is not None else None,
        "selector_features": list(selector.features) if selector is not None else None,
        "vocabulary": vocabulary,
        "vocabulary_words": words,
        "object_words": list(object_words) if object_words is not None else None,
        "object_names": list(object_names) if object_names is not None else None,
        "state_dtype": "float16" if half else "float32",
        "data_recipe": data_recipe or {},
        "metrics": metrics or {},
        "epoch": epoch,
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
    }
    if optimizer is not None:
        ckpt["optimizer"] = optimizer.state_dict()
    if train_state is not None:
        ckpt["train_state"] = train_state
    return _save_atomically(ckpt, path)


def _save_atomically(ckpt: dict, path) -> Path:
    """torch.save to a tmp file next to ``path``, then rename: a reader never sees half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    torch.save(ckpt, tmp)
    os.replace(tmp, path)
    return path


def update_checkpoint(path, *, metrics: dict | None = None, cfg: CROGConfig | None = None,
                      train_state: dict | None = None, vocabulary_words=None) -> Path:
    """Rewrite the checkpoint at ``path`` with new ``metrics``, ``cfg``, ``train_state`` and/or
    ``vocabulary_words`` (lists of token ids), keeping everything else it records (weights,
    optimizer, selector, vocabulary, object words, data recipe) as it is; atomic like
    save_checkpoint."""
    ckpt = {k: v for k, v in load_checkpoint(path).items() if k != "config_obj"}
    if vocabulary_words is not None:
        ckpt["vocabulary_words"] = [list(map(int, w)) for w in vocabulary_words]
    if metrics is not None:
        ckpt["metrics"] = metrics
    if cfg is not None:
        ckpt["config"] = cfg.validate().to_dict()
    if train_state is not None:
        ckpt["train_state"] = train_state
    return _save_atomically(ckpt, path)


def _sniff(path: Path) -> str:
    with open(path, "rb") as fh:
        head = fh.read(16)
    if head.startswith(b"\x89PNG"):
        return "a PNG image"
    if head[:3] == b"\xff\xd8\xff":
        return "a JPEG image"
    if not head:
        return "an empty file"
    try:
        head.decode("utf-8")
        if not zipfile.is_zipfile(path):
            return "a text file"
    except UnicodeDecodeError:
        pass
    return "not a torch archive"


def load_checkpoint(path, map_location="cpu", expect_preset: str | None = None) -> dict:
    """Read and validate a checkpoint dict (weights not yet put into a model)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    if not zipfile.is_zipfile(path):
        raise CheckpointError(f"{path} is not a CROG checkpoint ({_sniff(path)})")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as err:  # noqa: BLE001 - any reader failure means "not a checkpoint"
        raise CheckpointError(f"{path} is not a CROG checkpoint (torch.load failed: "
                              f"{str(err).splitlines()[0][:200]})") from err
    if not isinstance(ckpt, dict) or ckpt.get("magic") != MAGIC:
        kind = type(ckpt).__name__
        keys = list(ckpt)[:6] if isinstance(ckpt, dict) else None
        raise CheckpointError(f"{path} is a torch file but not a CROG checkpoint (a {kind}"
                              f"{' with keys ' + str(keys) if keys else ''}, no magic "
                              f"{MAGIC!r})")
    ver = ckpt.get("format_version")
    if not isinstance(ver, int) or ver > FORMAT_VERSION:
        raise CheckpointError(f"{path}: checkpoint format {ver!r} is newer than this code "
                              f"supports ({FORMAT_VERSION})")
    for key in ("preset", "config", "state_dict", "tokenizer"):
        if key not in ckpt:
            raise CheckpointError(f"{path}: checkpoint lacks {key!r}")
    if ckpt["tokenizer"] != TOKENIZER_ID:
        raise CheckpointError(f"{path}: trained with tokenizer {ckpt['tokenizer']!r}, this code "
                              f"uses {TOKENIZER_ID!r}")
    if expect_preset is not None and ckpt["preset"] != expect_preset:
        raise CheckpointError(f"{path}: checkpoint is preset {ckpt['preset']!r}, expected "
                              f"{expect_preset!r}")
    if ver == 1:
        _upgrade_v1(ckpt, path)
    try:
        ckpt["config_obj"] = CROGConfig.from_dict(ckpt["config"])
    except (TypeError, ValueError) as err:
        raise CheckpointError(f"{path}: invalid preset config: {err}") from err
    return ckpt


def _upgrade_v1(ckpt: dict, path: Path) -> None:
    """Format 1 -> 2 in place (config in four parts, add-on keys renamed, selector apart)."""
    try:
        cfg = from_flat_v1(ckpt["config"])
    except (TypeError, ValueError) as err:
        raise CheckpointError(f"{path}: invalid format-1 config: {err}") from err
    state, selector = {}, {}
    for key, value in ckpt["state_dict"].items():
        if key.startswith("selector."):
            selector[key[len("selector."):]] = value
            continue
        for old, new in _V1_KEYS:
            if key.startswith(old):
                key = new + key[len(old):]
                break
        state[key] = value
    ckpt.update(config=cfg.to_dict(), state_dict=state, selector_state=selector or None,
                vocabulary=None, object_words=None, format_version=2, converted_from=1)
    log.warning("%s: checkpoint format 1, converted on load; it records no training "
                "vocabulary, so words it never saw are not mapped to the unknown token "
                "(retrain with this version to get that)", path)


def model_from_checkpoint(ckpt_or_path, map_location="cpu", expect_preset: str | None = None,
                          ) -> tuple[CROG, CROGConfig, dict]:
    """Build the network of the stored preset config and load its weights (strict, fp32)."""
    ckpt = ckpt_or_path
    if not isinstance(ckpt, dict):
        ckpt = load_checkpoint(ckpt_or_path, map_location, expect_preset)
    cfg = ckpt["config_obj"]
    model = CROG(cfg)
    load_weights_strict(model, ckpt["state_dict"], source=f"preset {cfg.name!r} checkpoint")
    return model.eval(), cfg, ckpt


def selector_from_checkpoint(ckpt: dict):
    """The checkpoint's object selector (eval mode), or None when it has none."""
    from .selector import FEATURES_V1, ObjectSelector

    state = ckpt.get("selector_state")
    if not state:
        return None
    m = ckpt["config_obj"].model
    selector = ObjectSelector(m.vocab_size, m.selector_embed, m.selector_hidden,
                              features=tuple(ckpt.get("selector_features") or FEATURES_V1),
                              object_words=ckpt.get("object_words"))
    load_weights_strict(selector, state, source="object selector")
    return selector.eval()


def vocabulary_from_checkpoint(ckpt: dict):
    """The recorded training ``Vocabulary``, or None (format 1)."""
    from .vocab import Vocabulary

    ids = ckpt.get("vocabulary")
    return Vocabulary(ids, ckpt.get("vocabulary_words")) if ids else None


def load_weights_strict(model: torch.nn.Module, state: dict, source: str = "checkpoint",
                        new_ok: tuple[str, ...] = ()) -> list[str]:
    """Load every weight, shapes exact. Model keys starting with a prefix in ``new_ok`` may be
    absent from the file (a warm start into a network with new heads): they keep their
    initialisation and are returned."""
    own = model.state_dict()
    new = [k for k in own if k not in state and k.startswith(new_ok or ("\0",))]
    missing = [k for k in own if k not in state and k not in new]
    unexpected = [k for k in state if k not in own]
    mismatched = [f"{k}: file {list(state[k].shape)} vs model {list(own[k].shape)}"
                  for k in own if k in state and tuple(state[k].shape) != tuple(own[k].shape)]
    if missing or unexpected or mismatched:
        parts = []
        if mismatched:
            parts.append(f"{len(mismatched)} shape mismatches (e.g. {mismatched[:3]})")
        if missing:
            parts.append(f"{len(missing)} missing keys (e.g. {missing[:3]})")
        if unexpected:
            parts.append(f"{len(unexpected)} unexpected keys (e.g. {unexpected[:3]})")
        raise CheckpointError(f"{source} does not match the network: " + "; ".join(parts))
    cast = {k: (v.to(own[k].dtype) if v.is_floating_point() else v) for k, v in state.items()}
    cast.update({k: own[k] for k in new})
    model.load_state_dict(cast, strict=True)
    return new
