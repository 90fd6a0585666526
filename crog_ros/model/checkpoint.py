"""CROG checkpoint files: one ``torch.save`` dict, loadable with ``weights_only=True``.

Layout::

    {"magic": "crog_ros.checkpoint", "format_version": 1,
     "preset": "crog-cpu", "config": {...full CROGConfig...},
     "tokenizer": TOKENIZER_ID, "state_dict": {...}, "state_dtype": "float32" | "float16",
     "data_recipe": {...}, "metrics": {...}, "epoch": int, "created": iso time,
     "optimizer": {...} (optional, training checkpoints only), "train_state": {...} (optional)}

Shipped / best checkpoints store floating weights as float16 (like OpenAI's CLIP release) and are
cast back to float32 on load; resumable training checkpoints keep float32 + optimizer state.
"""
from __future__ import annotations

import datetime as _dt
import os
import zipfile
from pathlib import Path

import torch

from .crog import CROG
from .presets import CROGConfig
from .tokenizer import TOKENIZER_ID

MAGIC = "crog_ros.checkpoint"
FORMAT_VERSION = 1


class CheckpointError(ValueError):
    """The file is not a usable CROG checkpoint (the message says why)."""


def save_checkpoint(path, model: torch.nn.Module, cfg: CROGConfig, *, data_recipe=None,
                    metrics=None, epoch: int | None = None, optimizer=None, train_state=None,
                    half: bool = False) -> Path:
    """Write atomically (tmp file + rename). ``half`` stores floating tensors as float16."""
    model = getattr(model, "module", model)
    state = {}
    for k, v in model.state_dict().items():
        v = v.detach().cpu()
        if half and v.is_floating_point():
            v = v.half()
        state[k] = v.clone()
    ckpt = {
        "magic": MAGIC,
        "format_version": FORMAT_VERSION,
        "preset": cfg.name,
        "config": cfg.to_dict(),
        "tokenizer": TOKENIZER_ID,
        "state_dict": state,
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
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    torch.save(ckpt, tmp)
    os.replace(tmp, path)
    return path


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
    try:
        ckpt["config_obj"] = CROGConfig.from_dict(ckpt["config"])
    except (TypeError, ValueError) as err:
        raise CheckpointError(f"{path}: invalid preset config: {err}") from err
    return ckpt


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
