"""The one table of CROG model presets (architecture + loss + default training recipe).

``crog-r50`` is the paper's configuration (reference §4, §7.1). ``crog-cpu`` is the same network
scaled down so that it trains from random initialisation on a 2-core CPU within about an hour and
runs batch-1 inference in well under 150 ms. ``crog-tiny`` exists only for unit tests.

Ablation switches (any preset, also as ``crog train`` flags): ``use_decoder`` (False = "w/o
contrastive": no vision-language decoder), ``use_grasp`` (False = "w/o grasps": mask-only projector,
BCE only), ``use_pretrained_clip`` (False = random init, "w/o CLIP").
"""
from __future__ import annotations

import copy
from dataclasses import asdict, dataclass, field, fields


@dataclass
class CROGConfig:
    name: str
    # input / image encoder (CLIP ModifiedResNet)
    input_size: int = 416
    vision_layers: tuple[int, int, int, int] = (3, 4, 6, 3)
    vision_width: int = 64
    vision_heads: int | None = None  # None: width*32/64 as in CLIP
    embed_dim: int = 1024  # attnpool output = sentence feature size ("word_dim")
    clip_resolution: int = 224  # sets attnpool.positional_embedding = (res/32)^2+1 rows (CLIP: 224)
    # text encoder (CLIP transformer)
    text_width: int = 512
    text_layers: int = 12
    text_heads: int = 8
    text_context: int = 77  # rows of positional_embedding (CLIP: 77)
    word_len: int = 17  # tokens fed to the model (the paper: 17)
    vocab_size: int = 49408
    # neck / decoder / projector
    fpn_out: tuple[int, int, int] = (256, 512, 1024)
    dec_layers: int = 3
    dec_heads: int = 8
    dec_ffn: int = 2048
    dec_dropout: float = 0.1
    # channels of the projector's two upsampling convs (CRIS: 2*256, 256)
    proj_dims: tuple[int, int] = (512, 256)
    # crog-cpu adaptation (not in the paper): 1x1-projected stride-8 (layer2) and stride-4
    # (layer1) backbone features concatenated into the projector's two upsampling steps, for the
    # small objects of the synthetic scenes; (0, 0) = the paper's projector.
    proj_skip: tuple[int, int] = (0, 0)
    # ablation switches
    use_decoder: bool = True
    use_grasp: bool = True
    use_pretrained_clip: bool = True
    # loss: BCE(mask, weight 1 + fg*mask) + w_k * smoothL1 on qua/sin/cos/wid
    mask_fg_weight: float = 0.5
    loss_weights: dict = field(
        default_factory=lambda: {"qua": 1.0, "sin": 1.0, "cos": 1.0, "wid": 1.0}
    )
    # crog-cpu additions (0 = the paper): soft-Dice term on the mask probability, and a per-pixel
    # weight 1 + grasp_fg_weight on grasp-region pixels (qua target > 0.05) in the four
    # smooth-L1 terms; both counter the tiny foreground of the synthetic scenes when training
    # from random initialisation.
    mask_dice_weight: float = 0.0
    grasp_fg_weight: float = 0.0
    # crog-cpu addition (False = the paper): sin/cos/wid are regressed only inside the grasp
    # regions (qua target >= GRASP_REGION_QUA), against the un-blurred width wid/qua. Over all
    # pixels the background's sin 0 / cos 1 / wid 0 pull the predictions at the grasp centres
    # towards angle 0 and half width (shipped session-2 model: median width 36 vs 64 px, 40 %
    # of top grasps within 30 deg). qua keeps its all-pixel loss (it must be 0 off the grasps).
    grasp_region_loss: bool = False
    # crog-cpu addition (0 = the paper): auxiliary category supervision standing in for CLIP's
    # pretraining when training from random initialisation. A 1x1 head on the stride-8 and
    # stride-16 image stages predicts every pixel's object category (all objects of the scene,
    # not only the referred one), and a linear head on the sentence feature predicts the referred
    # object's category; both cross-entropies, times aux_weight, join the loss. The heads are
    # used only in training. aux_classes = category ids incl. background; 0 = sized from the
    # dataset's class dictionary by `crog train` (a network built before that has no aux heads).
    aux_weight: float = 0.0
    aux_classes: int = 0
    # crog-cpu addition: the product of the two auxiliary heads' softmaxes, P(pixel category =
    # named category), joins the projector at stride 8 (needs aux heads and proj_skip).
    category_prior: bool = False
    # crog-cpu addition (needs category_prior): a third auxiliary head names the category of a
    # relation's anchor ("left of the *cup*"; background = no relation), and the projector also
    # gets, at stride 8, the anchor-match map and where each pixel lies within the target's and
    # the anchor's category mass (fraction of it to the left / above): the comparisons that
    # relation and location expressions ask for, which the session-2 model got at chance level.
    spatial_prior: bool = False
    # crog-cpu addition (needs category_prior): the category prior once more at instance level
    # (per-pixel instance-label head, sentence -> named instance head; aux_instances = the class
    # dictionary's subnames, sized by `crog train`), for names, colours and types that tell
    # instances of one category apart ("the key lime", "the red marker").
    instance_prior: bool = False
    aux_instances: int = 0
    # crog-cpu addition (False = the paper's decoding): an object selector (model/selector.py)
    # picks which connected part of the mask probability the expression means, from where the
    # parts lie among each other and relative to the anchor; fitted after the network on its
    # frozen outputs (`crog fit-selector`), which switches this on in the checkpoint it writes.
    object_selector: bool = False
    selector_embed: int = 64
    selector_hidden: int = 128
    # std of the text->kernel Linear's initial weights (None = PyTorch default, as CRIS); a small
    # value starts every output map near 0 when training from random initialisation
    kernel_init_std: float | None = None
    # reference §3.3 "sigmoid issue". False (default): qua/wid are trained as raw regressions
    # (smooth-L1 on the raw output, exactly the official loss) and decoded as clamp(raw, 0, 1),
    # so decoding matches training. True: sigmoid inside the loss and at decoding; consistent
    # too, but smooth-L1 through a sigmoid saturates on the background-dominated maps (in a
    # crog-cpu trial the width output stuck at ~0 after one epoch), so it is not the default.
    grasp_sigmoid: bool = False
    # inference
    mask_threshold: float = 0.35
    grasp_threshold: float = 0.4
    grasp_min_distance: int = 2
    # default training recipe
    epochs: int = 50
    milestones: tuple[int, ...] = (35,)
    lr: float = 1e-4
    lr_decay: float = 0.1
    backbone_lr_mult: float = 0.1
    weight_decay: float = 0.0
    batch_size: int = 24
    grad_clip: float = 0.0
    # expressions of the same image per training batch (1 = plain random batches, the paper)
    per_image: int = 1

    # derived -------------------------------------------------------------------------------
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

    def validate(self) -> CROGConfig:
        if self.input_size % 32:
            raise ValueError(f"input_size must be a multiple of 32, got {self.input_size}")
        if self.word_len > self.text_context:
            raise ValueError("word_len must not exceed text_context")
        if self.text_width % self.text_heads or self.vis_dim % self.dec_heads:
            raise ValueError("widths must be divisible by their head counts")
        if self.vocab_size != 49408:
            raise ValueError("vocab_size must be CLIP's 49408 (the tokenizer is shared)")
        return self

    def to_dict(self) -> dict:
        d = asdict(self)
        for k, v in d.items():
            if isinstance(v, tuple):
                d[k] = list(v)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> CROGConfig:
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown preset fields: {sorted(unknown)}")
        kw = {}
        for f in fields(cls):
            if f.name in d:
                v = d[f.name]
                kw[f.name] = tuple(v) if isinstance(v, list) else copy.deepcopy(v)
        return cls(**kw).validate()


PRESETS: dict[str, dict] = {
    # The paper (CROG, CoRL 2023): CLIP RN50 + 12-layer text transformer, 416 px, 3 decoder layers.
    "crog-r50": dict(),
    # CPU preset: trained from random init (no CLIP weights offline). See models/README.md.
    "crog-cpu": dict(
        input_size=320,
        vision_layers=(1, 2, 2, 1),
        vision_width=24,
        embed_dim=256,
        clip_resolution=320,
        text_width=128,
        text_layers=2,
        text_heads=4,
        text_context=24,
        word_len=24,
        fpn_out=(64, 128, 256),
        dec_layers=2,
        dec_heads=4,
        dec_ffn=512,
        dec_dropout=0.0,
        proj_dims=(64, 32),
        proj_skip=(32, 16),
        use_pretrained_clip=False,
        loss_weights={"qua": 2.0, "sin": 1.0, "cos": 1.0, "wid": 1.0},
        mask_dice_weight=1.0,
        grasp_fg_weight=10.0,
        grasp_region_loss=True,
        kernel_init_std=0.01,
        grasp_threshold=0.2,
        epochs=10,
        milestones=(8,),
        lr=1e-3,
        backbone_lr_mult=1.0,
        batch_size=6,
        per_image=3,
        grad_clip=5.0,
        aux_weight=0.5,
        category_prior=True,
        spatial_prior=True,
        instance_prior=True,
    ),
    # unit tests only
    "crog-tiny": dict(
        input_size=64,
        vision_layers=(1, 1, 1, 1),
        vision_width=8,
        embed_dim=32,
        clip_resolution=64,
        text_width=32,
        text_layers=1,
        text_heads=2,
        text_context=17,
        word_len=17,
        fpn_out=(16, 32, 32),
        dec_layers=1,
        dec_heads=2,
        dec_ffn=64,
        dec_dropout=0.0,
        proj_dims=(16, 8),
        use_pretrained_clip=False,
        epochs=1,
        milestones=(1,),
        lr=1e-3,
        backbone_lr_mult=1.0,
        batch_size=2,
    ),
}

DEFAULT_PRESET = "crog-cpu"


def preset_names() -> list[str]:
    return list(PRESETS)


def parse_setting(item: str) -> tuple[str, object]:
    """``"KEY=VALUE"`` for a bool / int / float / str field of CROGConfig -> (key, typed value)."""
    key, sep, text = item.partition("=")
    key = key.strip()
    types = {f.name: str(f.type) for f in fields(CROGConfig)}  # annotations are strings here
    if not sep or key not in types or key == "name":
        raise ValueError(f"--set wants KEY=VALUE with KEY a config field, got {item!r}")
    kind = types[key].replace(" | None", "")
    text = text.strip()
    try:
        if kind == "bool":
            if text.lower() not in ("true", "false", "1", "0"):
                raise ValueError("use true or false")
            return key, text.lower() in ("true", "1")
        if kind == "float":
            return key, float(text)
        if kind == "int":
            return key, int(text)
        if kind == "str":
            return key, text
    except ValueError as err:
        raise ValueError(f"--set {key}: {text!r} is not a {kind} ({err})") from err
    raise ValueError(f"--set {key}: only bool, int, float and str fields can be set ({kind})")


def get_preset(name: str, **overrides) -> CROGConfig:
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose from {preset_names()}")
    kw = dict(PRESETS[name])
    kw.update({k: v for k, v in overrides.items() if v is not None})
    return CROGConfig(name=name, **kw).validate()
