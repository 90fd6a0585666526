"""The one table of CROG presets (model / loss / decode / recipe values; types in config.py).

``crog-r50`` is the paper's configuration (reference §4, §7.1). ``crog-cpu`` is the same network
scaled down so that it trains from random initialisation on a 2-core CPU in under two hours, by
one command, and runs batch-1 inference in well under 150 ms. ``crog-tiny`` exists only for
tests.

Ablation switches (any preset, ``crog train --set``): ``model.use_decoder`` (False = "w/o
contrastive": no vision-language decoder), ``model.use_grasp`` (False = mask-only projector,
BCE only), ``model.use_pretrained_clip`` (False = random init, "w/o CLIP"), and one switch per
add-on: ``model.category_prior``, ``model.instance_prior``, ``model.spatial_prior``,
``recipe.selector_epochs=0`` (no object selector). In no preset (models/README.md says why):
``model.language_prior`` (a frozen sentence encoder's vector of the instruction added to the
sentence state, model/language_prior.py; every backend runs it).
"""
from __future__ import annotations

from .config import CROGConfig, apply_overrides, dotted_name

PRESETS: dict[str, dict] = {
    # The paper (CROG, CoRL 2023): CLIP RN50 + 12-layer text transformer, 416 px, 3 decoder layers.
    "crog-r50": {},
    # CPU preset: trained from random init (no CLIP weights offline). See models/README.md.
    "crog-cpu": {
        "model": dict(
            input_size=256, vision_layers=(1, 2, 2, 1), vision_width=24, embed_dim=256,
            clip_resolution=256, text_width=128, text_layers=2, text_heads=4, text_context=24,
            word_len=24, fpn_out=(64, 128, 256), dec_layers=2, dec_heads=4, dec_ffn=512,
            dec_dropout=0.0, proj_dims=(64, 32), proj_skip=(32, 16), use_pretrained_clip=False,
            kernel_init_std=0.01, category_prior=True, spatial_prior=True, instance_prior=True,
            use_decoder=False),
        "loss": dict(
            loss_weights={"qua": 2.0, "sin": 1.0, "cos": 1.0, "wid": 1.0}, mask_dice_weight=1.0,
            grasp_fg_weight=10.0, grasp_region_loss=True, aux_weight=0.5),
        # category_candidates / phrase_candidates: the selector also chooses among the named
        # category's objects that the mask left out, and among those the network finds for a
        # relation's target phrase alone (selector.object_candidates; models/README.md, "The
        # selector's candidates", "Relations: the target phrase and the direction")
        "decode": dict(grasp_threshold=0.2, category_candidates=0.3, phrase_candidates=True),
        "recipe": dict(
            epochs=36, milestones=(30,), lr=1e-3, backbone_lr_mult=1.0, batch_size=8,
            per_image=4, grad_clip=5.0, warmup_steps=200, time_budget_min=92.0,
            word_dropout=0.1, word_insert=0.2, selector_epochs=60,
            selector_confidence_shuffle=0.3, cpu_bf16=True),
    },
    # tests only
    "crog-tiny": {
        "model": dict(
            input_size=64, vision_layers=(1, 1, 1, 1), vision_width=8, embed_dim=32,
            clip_resolution=64, text_width=32, text_layers=1, text_heads=2, text_context=17,
            word_len=17, fpn_out=(16, 32, 32), dec_layers=1, dec_heads=2, dec_ffn=64,
            dec_dropout=0.0, proj_dims=(16, 8), use_pretrained_clip=False),
        "recipe": dict(epochs=1, milestones=(1,), lr=1e-3, backbone_lr_mult=1.0, batch_size=2,
                       val_samples=0),
    },
}

DEFAULT_PRESET = "crog-cpu"


def preset_names() -> list[str]:
    return list(PRESETS)


def get_preset(name: str, overrides=None, **fields) -> CROGConfig:
    """The preset ``name``, with optional dotted ``overrides`` (see config.apply_overrides)
    and, for Python callers, keyword ``fields`` by their plain name (``aux_weight=0.5``; every
    field name is unique across the four sections)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose from {preset_names()}")
    cfg = CROGConfig.from_dict({"name": name, **PRESETS[name]})
    changes = dict(overrides or {}) if isinstance(overrides, dict) else {}
    changes.update({dotted_name(k): v for k, v in fields.items()})
    if overrides and not isinstance(overrides, dict):
        cfg = apply_overrides(cfg, overrides)
    return apply_overrides(cfg, changes) if changes else cfg
