"""CROG configuration in four parts, validated in one place.

- :class:`ModelConfig`: the network's shape (what a checkpoint's weights need to load), including
  which add-on modules exist (category / instance / spatial context) and the object selector's
  size;
- :class:`LossConfig`: the training loss;
- :class:`DecodeConfig`: maps -> mask, grasps and the answer (thresholds, object selector use,
  ambiguity);
- :class:`RecipeConfig`: the training recipe that ``crog train`` runs from random init (schedule,
  batches, text augmentation, the selector stage).

Overrides are dotted, ``section.field=value`` (``crog train --set loss.aux_weight=0``), parsed
against the field's type by :func:`apply_overrides`, the only place that turns text into config.
The presets (the only table of values) are in ``presets.py``.
"""
from __future__ import annotations

import copy
import dataclasses
import typing
from dataclasses import asdict, dataclass, field, fields

CLIP_VOCAB_SIZE = 49408


@dataclass
class ModelConfig:
    # input / image encoder (CLIP ModifiedResNet)
    input_size: int = 416
    vision_layers: tuple[int, ...] = (3, 4, 6, 3)
    vision_width: int = 64
    vision_heads: int | None = None  # None: width*32/64 as in CLIP
    embed_dim: int = 1024  # attnpool output = sentence feature size ("word_dim")
    clip_resolution: int = 224  # sets attnpool.positional_embedding = (res/32)^2+1 rows
    # text encoder (CLIP transformer)
    text_width: int = 512
    text_layers: int = 12
    text_heads: int = 8
    text_context: int = 77  # rows of positional_embedding (CLIP: 77)
    word_len: int = 17  # tokens fed to the model (the paper: 17)
    vocab_size: int = CLIP_VOCAB_SIZE
    # neck / decoder / projector
    fpn_out: tuple[int, ...] = (256, 512, 1024)
    dec_layers: int = 3
    dec_heads: int = 8
    dec_ffn: int = 2048
    dec_dropout: float = 0.1
    proj_dims: tuple[int, ...] = (512, 256)  # the projector's two upsampling convs (CRIS)
    # 1x1-projected stride-8 / stride-4 backbone features joining the projector's upsampling
    # steps (the small objects of the synthetic scenes); (0, 0) = the paper's projector
    proj_skip: tuple[int, ...] = (0, 0)
    use_decoder: bool = True  # False = "w/o contrastive" ablation
    use_grasp: bool = True  # False = mask-only projector (CRIS)
    use_pretrained_clip: bool = True  # False = random init ("w/o CLIP")
    # add-on modules (crog_ros.model.context); class counts 0 = not sized from data yet
    category_classes: int = 0  # category heads exist when >= 2 (background included)
    category_prior: bool = False  # P(pixel category = named category) into the projector
    instance_classes: int = 0
    instance_prior: bool = False  # the same at instance level (needs category_prior)
    spatial_prior: bool = False  # anchor head + where pixels lie in the target/anchor mass
    # a frozen pretrained sentence encoder's vector of the instruction added to the sentence
    # state (crog_ros.model.language_prior)
    language_prior: bool = False
    # text -> kernel initial weight std (None = PyTorch default, as CRIS); small = maps start ~0
    kernel_init_std: float | None = None
    # qua/wid decoded through a sigmoid (and trained through one); False = clamp(raw, 0, 1),
    # reading exactly the raw regression the official loss trains (reference §3.3)
    grasp_sigmoid: bool = False
    # object selector (crog_ros.model.selector), a module of the predictor, not of the network
    selector_embed: int = 64
    selector_hidden: int = 128

    @property
    def fpn_in(self) -> tuple[int, int, int]:
        w = self.vision_width
        return (w * 8, w * 16, self.embed_dim)

    @property
    def vis_dim(self) -> int:
        return self.fpn_out[1]

    @property
    def out_stride(self) -> int:
        return 4

    @property
    def out_size(self) -> int:
        return self.input_size // self.out_stride

    @property
    def has_category(self) -> bool:
        return self.category_classes >= 2

    @property
    def has_instance(self) -> bool:
        return self.instance_prior and self.has_category and self.category_prior \
            and self.instance_classes >= 2

    @property
    def has_spatial(self) -> bool:
        return self.spatial_prior and self.has_category and self.category_prior


@dataclass
class LossConfig:
    # BCE(mask, weight 1 + mask_fg_weight * mask) + w_k * smoothL1 on qua/sin/cos/wid
    mask_fg_weight: float = 0.5
    loss_weights: dict = field(
        default_factory=lambda: {"qua": 1.0, "sin": 1.0, "cos": 1.0, "wid": 1.0})
    # soft-Dice on the mask and x(1 + grasp_fg_weight) on grasp-region pixels: both counter the
    # tiny foreground (objects cover 0.3-1 % of a synthetic image) from random init
    mask_dice_weight: float = 0.0
    grasp_fg_weight: float = 0.0
    # sin/cos/wid regressed only inside the drawn grasp regions (the background's sin 0 / cos 1 /
    # wid 0 otherwise pull the grasp centres towards angle 0 and half width)
    grasp_region_loss: bool = False
    # weight of the add-on heads' cross-entropies (category / instance / anchor labels of every
    # object of the scene: the stand-in for CLIP's pretraining); 0 = no add-on heads trained
    aux_weight: float = 0.0


@dataclass
class DecodeConfig:
    mask_threshold: float = 0.35
    grasp_threshold: float = 0.4
    grasp_min_distance: int = 2
    # use the checkpoint's object selector to pick which candidate object the text means
    object_selector: bool = True
    # "ambiguous": the second candidate's share of the selector's (or, without it, of the
    # network's mean-probability) weight is at least this fraction of the best one's. Only a
    # selector fitted with ambiguous examples (fit_selector.add_ambiguous) stays undecided when
    # it should; the fit switches ``detect_ambiguity`` on, and a selector fitted without them
    # (checkpoint format 1) would flag unique expressions too
    detect_ambiguity: bool = False
    # set by the selector fit from val (recipe.ambiguity_false_alarm_pct)
    ambiguity_ratio: float = 0.5
    # > 0: the selector's candidates also include the objects of the named category whose
    # category match exceeds this but that the mask left out (selector.object_candidates);
    # 0 = mask parts only. A selector is fitted on the candidates it will see, so this is set
    # before the fit and recorded with it
    category_candidates: float = 0.0
    # the selector's relation features are measured from the anchor map's most massive part
    # over this (selector.candidate_features); like category_candidates it shapes what a
    # selector is fitted on, so it is fixed before the fit. 0.5 is what selectors fitted
    # before the field existed saw
    anchor_threshold: float = 0.5
    # a relation instruction's target phrase ("... the mug" of "... the mug left of the bowl",
    # model/relations.py) is also run through the network alone, and the parts of its mask
    # join the selector's candidates (selector.object_candidates); fixed before the fit, like
    # category_candidates. Costs one more forward pass for such instructions
    phrase_candidates: bool = False


@dataclass
class RecipeConfig:
    epochs: int = 50
    milestones: tuple[int, ...] = (35,)
    lr: float = 1e-4
    lr_decay: float = 0.1
    backbone_lr_mult: float = 0.1  # paper: protects pretrained CLIP features
    weight_decay: float = 0.0
    batch_size: int = 24
    grad_clip: float = 0.0
    per_image: int = 1  # expressions of the same image per batch (1 = random batches)
    warmup_steps: int = -1  # -1: 0 with CLIP weights, 200 from random init
    val_samples: int = 300  # evenly spaced validation subset per epoch (0 = none)
    time_budget_min: float = 0.0  # 0 = no budget; else epochs shrink to fit (milestones too)
    augment: bool = True  # brightness / contrast jitter
    # CPU training: convolutions and matmuls autocast to bfloat16 (weights, optimizer and loss
    # stay float32); used only where the CPU computes bf16 natively (AVX-512 BF16 / AMX),
    # elsewhere emulated bf16 would be slower than float32, so the run warns and stays float32
    cpu_bf16: bool = False
    # text augmentation so that words outside the training vocabulary have a trained path:
    # each word token is replaced by the unknown token with this probability, and an unknown
    # token is inserted at a random position with probability ``word_insert`` per expression
    word_dropout: float = 0.0
    word_insert: float = 0.0
    # last stage: fit the object selector on the frozen network (0 epochs = no selector)
    selector_epochs: int = 0
    selector_lr: float = 2e-3
    # share of the selector's fitting expressions whose network-confidence features are
    # shuffled among their candidates (fit_selector.fit): the network is surer on its own
    # training split than on new scenes
    selector_confidence_shuffle: float = 0.0
    # the selector fit sets decode.ambiguity_ratio to the most sensitive ratio that calls at
    # most this % of the val split's unique expressions ambiguous (0 = keep the configured one)
    ambiguity_false_alarm_pct: float = 5.0


SECTIONS = {"model": ModelConfig, "loss": LossConfig, "decode": DecodeConfig,
            "recipe": RecipeConfig}


@dataclass
class CROGConfig:
    name: str
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    decode: DecodeConfig = field(default_factory=DecodeConfig)
    recipe: RecipeConfig = field(default_factory=RecipeConfig)

    def validate(self) -> CROGConfig:
        m = self.model
        if m.input_size % 32:
            raise ValueError(f"model.input_size must be a multiple of 32, got {m.input_size}")
        if m.word_len > m.text_context:
            raise ValueError("model.word_len must not exceed model.text_context")
        if m.text_width % m.text_heads or m.vis_dim % m.dec_heads:
            raise ValueError("model widths must be divisible by their head counts")
        if m.vocab_size != CLIP_VOCAB_SIZE:
            raise ValueError(f"model.vocab_size must be CLIP's {CLIP_VOCAB_SIZE} (the tokenizer "
                             "is shared)")
        if m.category_prior and m.has_category and not all(m.proj_skip):
            raise ValueError("model.category_prior needs the stride-8 skip (model.proj_skip)")
        if (m.instance_prior or m.spatial_prior) and not m.category_prior:
            raise ValueError("model.instance_prior / spatial_prior need model.category_prior")
        for name in ("word_dropout", "word_insert"):
            if not 0.0 <= getattr(self.recipe, name) < 1.0:
                raise ValueError(f"recipe.{name} must be in [0, 1)")
        if not 0.0 <= self.recipe.ambiguity_false_alarm_pct < 100.0:
            raise ValueError("recipe.ambiguity_false_alarm_pct must be in [0, 100)")
        if not 0.0 < self.decode.ambiguity_ratio <= 1.0:
            raise ValueError("decode.ambiguity_ratio must be in (0, 1]")
        if not 0.0 <= self.decode.category_candidates < 1.0:
            raise ValueError("decode.category_candidates must be in [0, 1) (0 = off)")
        if not 0.0 < self.decode.anchor_threshold < 1.0:
            raise ValueError("decode.anchor_threshold must be in (0, 1)")
        if not 0.0 <= self.recipe.selector_confidence_shuffle <= 1.0:
            raise ValueError("recipe.selector_confidence_shuffle must be in [0, 1]")
        if self.recipe.batch_size < 2:
            raise ValueError("recipe.batch_size must be at least 2 (BatchNorm)")
        return self

    def replace(self, **dotted) -> CROGConfig:
        """A copy with ``section__field=value`` or ``{"section.field": value}`` changes."""
        return apply_overrides(self, {k.replace("__", "."): v for k, v in dotted.items()})

    def to_dict(self) -> dict:
        def plain(v):
            return list(v) if isinstance(v, tuple) else v

        d = {"name": self.name}
        for sec in SECTIONS:
            d[sec] = {k: plain(v) for k, v in asdict(getattr(self, sec)).items()}
        return d

    @classmethod
    def from_dict(cls, d: dict) -> CROGConfig:
        """From :meth:`to_dict` output. Unknown sections or fields are errors."""
        d = dict(d)
        unknown = set(d) - {"name", *SECTIONS}
        if unknown:
            raise ValueError(f"unknown config sections: {sorted(unknown)}")
        kw = {"name": d.get("name", "custom")}
        for sec, klass in SECTIONS.items():
            values = dict(d.get(sec) or {})
            names = {f.name for f in fields(klass)}
            bad = set(values) - names
            if bad:
                raise ValueError(f"unknown {sec} fields: {sorted(bad)}")
            kw[sec] = klass(**{k: _coerce(klass, k, copy.deepcopy(v)) for k, v in values.items()})
        return cls(**kw).validate()


# Where the fields of the flat configuration of checkpoint format 1 went; a format-1 config
# is converted by :func:`from_flat_v1`.
_V1_RENAMES = {"aux_classes": ("model", "category_classes"),
               "aux_instances": ("model", "instance_classes"),
               "object_selector": ("decode", "object_selector"),
               "epochs": ("recipe", "epochs"), "milestones": ("recipe", "milestones"),
               "lr": ("recipe", "lr"), "lr_decay": ("recipe", "lr_decay"),
               "backbone_lr_mult": ("recipe", "backbone_lr_mult"),
               "weight_decay": ("recipe", "weight_decay"),
               "batch_size": ("recipe", "batch_size"), "grad_clip": ("recipe", "grad_clip"),
               "per_image": ("recipe", "per_image")}


def from_flat_v1(flat: dict) -> CROGConfig:
    """The flat ``CROGConfig`` dict of checkpoint format 1 -> the four-part config."""
    out: dict = {"name": flat.get("name", "custom"), **{s: {} for s in SECTIONS}}
    where = {f.name: sec for sec, klass in SECTIONS.items() for f in fields(klass)}
    for key, value in flat.items():
        if key == "name":
            continue
        if key in _V1_RENAMES:
            sec, new = _V1_RENAMES[key]
        elif key in where:
            sec, new = where[key], key
        else:
            raise ValueError(f"unknown format-1 config field {key!r}")
        out[sec][new] = value
    # format 1 built the category heads only when their loss was on
    if float(flat.get("aux_weight", 0.0)) <= 0:
        out["model"]["category_classes"] = out["model"]["instance_classes"] = 0
    out["decode"].setdefault("object_selector", False)
    return CROGConfig.from_dict(out)


def _field_type(klass, name: str):
    hints = typing.get_type_hints(klass)
    return hints[name]


def _coerce(klass, name: str, value):
    """Lists from JSON back to the tuple fields."""
    kind = _field_type(klass, name)
    if typing.get_origin(kind) is tuple and isinstance(value, list):
        return tuple(value)
    return value


def parse_value(klass, name: str, text: str):
    """Text -> a value of the type of ``klass.name`` (bool, int, float, str, tuple of ints,
    optional of those)."""
    kind = _field_type(klass, name)
    args = typing.get_args(kind)
    if type(None) in args:
        if text.strip().lower() in ("none", "null", ""):
            return None
        kind = next(a for a in args if a is not type(None))
    text = text.strip()
    if kind is bool:
        if text.lower() not in ("true", "false", "1", "0"):
            raise ValueError("use true or false")
        return text.lower() in ("true", "1")
    if kind in (int, float, str):
        return kind(text)
    if typing.get_origin(kind) is tuple:
        parts = [p for p in text.replace("(", "").replace(")", "").replace(",", " ").split()]
        return tuple(int(p) for p in parts)
    if kind is dict:
        out = {}
        for item in text.split(","):
            key, sep, val = item.partition(":")
            if not sep:
                raise ValueError("use key:value,key:value")
            out[key.strip()] = float(val)
        return out
    raise ValueError(f"fields of type {kind} cannot be set from text")


def apply_overrides(cfg: CROGConfig, overrides) -> CROGConfig:
    """``overrides``: ``["section.field=value", ...]`` (text, parsed by the field's type) or a
    mapping ``{"section.field": value}`` (values used as they are). Returns a validated copy;
    an unknown section or field is an error that names the valid ones."""
    items = overrides.items() if isinstance(overrides, dict) else (
        _split_setting(s) for s in overrides)
    parts = {sec: {} for sec in SECTIONS}
    for key, value in items:
        sec, dot, name = key.partition(".")
        if not dot or sec not in SECTIONS:
            raise ValueError(f"override {key!r}: use SECTION.FIELD with SECTION one of "
                             f"{list(SECTIONS)}{_guess(key)}")
        klass = SECTIONS[sec]
        names = [f.name for f in fields(klass)]
        if name not in names:
            raise ValueError(f"override {key!r}: {sec} has no field {name!r}; its fields: "
                             f"{', '.join(names)}")
        if isinstance(value, str) and _field_type(klass, name) is not str:
            try:
                value = parse_value(klass, name, value)
            except ValueError as err:
                raise ValueError(f"override {key}: {value!r} is not a "
                                 f"{_field_type(klass, name)} ({err})") from err
        parts[sec][name] = value
    new = copy.deepcopy(cfg)
    for sec, changes in parts.items():
        if changes:
            setattr(new, sec, dataclasses.replace(getattr(new, sec), **changes))
    return new.validate()


def dotted_name(field_name: str) -> str:
    """``"aux_weight"`` -> ``"loss.aux_weight"`` (field names are unique across sections)."""
    hits = [f"{sec}.{field_name}" for sec, klass in SECTIONS.items()
            if field_name in {f.name for f in fields(klass)}]
    if len(hits) != 1:
        raise ValueError(f"no config field named {field_name!r}" if not hits else
                         f"{field_name!r} is ambiguous: {hits}")
    return hits[0]


def _split_setting(item: str) -> tuple[str, str]:
    key, sep, text = item.partition("=")
    if not sep:
        raise ValueError(f"--set wants SECTION.FIELD=VALUE, got {item!r}")
    return key.strip(), text


def _guess(key: str) -> str:
    name = key.rpartition(".")[2]
    hits = [f"{sec}.{name}" for sec, klass in SECTIONS.items()
            if name in {f.name for f in fields(klass)}]
    return f" (did you mean {hits[0]}?)" if hits else ""
