"""CLIP-style encoders with OpenAI's state-dict key layout (CRIS/CROG variant).

- :class:`ModifiedResNet`: 3-conv stem + avgpool, Bottleneck stages with anti-aliased (avgpool)
  striding, and the CRIS attention pool that keeps the spatial map (all H*W tokens are queries, the
  positional embedding is resized bicubically to the current grid, plus a ``connect`` residual
  1x1 conv + BN branch). ``forward`` returns the stride 8 / 16 / 32 features (v3, v4, v5).
- :class:`TextTransformer` parts live directly on :class:`CLIP` (``token_embedding``,
  ``positional_embedding``, ``transformer.resblocks.N``, ``ln_final``, ``text_projection``) so
  that ``CLIP.state_dict()`` keys equal those of ``torch.jit.load("RN50.pt").state_dict()`` (plus
  the CRIS ``visual.attnpool.connect.*`` keys that the release does not have).
- :func:`load_clip_weights` loads a local RN50.pt (TorchScript archive or plain state dict) and
  returns a :class:`LoadReport`; nothing is dropped silently.
"""
from __future__ import annotations

import math
import warnings
import zipfile
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

SCALAR_KEYS = ("input_resolution", "context_length", "vocab_size")


# --------------------------------------------------------------------------------------------
# image encoder
class Bottleneck(nn.Module):
    expansion = 4

    def __init__(self, inplanes: int, planes: int, stride: int = 1):
        super().__init__()
        out = planes * self.expansion
        self.conv1 = nn.Conv2d(inplanes, planes, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.avgpool = nn.AvgPool2d(stride) if stride > 1 else nn.Identity()
        self.conv3 = nn.Conv2d(planes, out, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(out)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = None
        if stride > 1 or inplanes != out:
            self.downsample = nn.Sequential(
                OrderedDict(
                    [
                        ("-1", nn.AvgPool2d(stride)),
                        ("0", nn.Conv2d(inplanes, out, 1, bias=False)),
                        ("1", nn.BatchNorm2d(out)),
                    ]
                )
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.relu(self.bn1(self.conv1(x)))
        y = self.relu(self.bn2(self.conv2(y)))
        y = self.bn3(self.conv3(self.avgpool(y)))
        identity = x if self.downsample is None else self.downsample(x)
        return self.relu(y + identity)


class AttentionPool2d(nn.Module):
    """CRIS spatial attention pool: full self-attention over the H*W grid + ``connect`` branch."""

    def __init__(self, spacial_dim: int, embed_dim: int, num_heads: int, output_dim: int):
        super().__init__()
        self.spacial_dim = spacial_dim
        self.positional_embedding = nn.Parameter(
            torch.randn(spacial_dim**2 + 1, embed_dim) / embed_dim**0.5
        )
        self.k_proj = nn.Linear(embed_dim, embed_dim)
        self.q_proj = nn.Linear(embed_dim, embed_dim)
        self.v_proj = nn.Linear(embed_dim, embed_dim)
        self.c_proj = nn.Linear(embed_dim, output_dim)
        self.num_heads = num_heads
        self.connect = nn.Sequential(
            nn.Conv2d(embed_dim, output_dim, 1, bias=False), nn.BatchNorm2d(output_dim)
        )
        self._pos_cache: tuple[tuple, torch.Tensor] | None = None

    def grid_pos_embed(self, h: int, w: int) -> torch.Tensor:
        """Spatial-token positional embedding (cls row dropped) resized to (h, w): (HW, C)."""
        pe = self.positional_embedding
        cacheable = not self.training and not torch.is_grad_enabled()
        key = (h, w, pe._version, pe.device, pe.dtype)
        if cacheable and self._pos_cache is not None and self._pos_cache[0] == key:
            return self._pos_cache[1]
        s = self.spacial_dim
        grid = pe[1:].reshape(1, s, s, -1).permute(0, 3, 1, 2)
        if (h, w) != (s, s):
            grid = F.interpolate(grid, size=(h, w), mode="bicubic", align_corners=False)
        out = grid.flatten(2).transpose(1, 2)[0]
        if cacheable:
            self._pos_cache = (key, out)
        return out

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, c, h, w = x.shape
        res = self.connect(x)
        tokens = x.flatten(2).transpose(1, 2) + self.grid_pos_embed(h, w).to(x.dtype)  # B,HW,C
        heads = self.num_heads
        q = self.q_proj(tokens).view(b, h * w, heads, -1).transpose(1, 2)
        k = self.k_proj(tokens).view(b, h * w, heads, -1).transpose(1, 2)
        v = self.v_proj(tokens).view(b, h * w, heads, -1).transpose(1, 2)
        att = F.scaled_dot_product_attention(q, k, v)  # B,heads,HW,d
        att = self.c_proj(att.transpose(1, 2).reshape(b, h * w, c))
        out = att.transpose(1, 2).reshape(b, -1, h, w)
        return F.relu(out + res, inplace=True)


class ModifiedResNet(nn.Module):
    def __init__(
        self,
        layers: tuple[int, int, int, int],
        output_dim: int,
        heads: int,
        input_resolution: int = 224,
        width: int = 64,
    ):
        super().__init__()
        self.output_dim = output_dim
        self.input_resolution = input_resolution
        self.conv1 = nn.Conv2d(3, width // 2, 3, stride=2, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(width // 2)
        self.conv2 = nn.Conv2d(width // 2, width // 2, 3, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(width // 2)
        self.conv3 = nn.Conv2d(width // 2, width, 3, padding=1, bias=False)
        self.bn3 = nn.BatchNorm2d(width)
        self.avgpool = nn.AvgPool2d(2)
        self.relu = nn.ReLU(inplace=True)
        self._inplanes = width
        self.layer1 = self._make_layer(width, layers[0])
        self.layer2 = self._make_layer(width * 2, layers[1], stride=2)
        self.layer3 = self._make_layer(width * 4, layers[2], stride=2)
        self.layer4 = self._make_layer(width * 8, layers[3], stride=2)
        self.attnpool = AttentionPool2d(input_resolution // 32, width * 32, heads, output_dim)
        self.out_channels = (width * 8, width * 16, output_dim)

    def _make_layer(self, planes: int, blocks: int, stride: int = 1) -> nn.Sequential:
        mods = [Bottleneck(self._inplanes, planes, stride)]
        self._inplanes = planes * Bottleneck.expansion
        mods += [Bottleneck(self._inplanes, planes) for _ in range(1, blocks)]
        return nn.Sequential(*mods)

    def forward(self, x: torch.Tensor, return_stride4: bool = False):
        """-> (v3, v4, v5) at strides 8/16/32 (plus the stride-4 layer1 map if asked)."""
        x = x.to(self.conv1.weight.dtype)
        x = self.relu(self.bn1(self.conv1(x)))
        x = self.relu(self.bn2(self.conv2(x)))
        x = self.relu(self.bn3(self.conv3(x)))
        x = self.avgpool(x)
        s4 = self.layer1(x)
        v3 = self.layer2(s4)
        v4 = self.layer3(v3)
        v5 = self.attnpool(self.layer4(v4))
        if return_stride4:
            return v3, v4, v5, s4
        return v3, v4, v5


# --------------------------------------------------------------------------------------------
# text encoder
class LayerNorm(nn.LayerNorm):
    """LayerNorm computed in fp32 (as CLIP), returned in the input dtype."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return super().forward(x.float()).to(x.dtype)


class QuickGELU(nn.Module):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * torch.sigmoid(1.702 * x)


class ResidualAttentionBlock(nn.Module):
    def __init__(self, d_model: int, n_head: int):
        super().__init__()
        self.attn = nn.MultiheadAttention(d_model, n_head, batch_first=True)
        self.ln_1 = LayerNorm(d_model)
        self.mlp = nn.Sequential(
            OrderedDict(
                [
                    ("c_fc", nn.Linear(d_model, d_model * 4)),
                    ("gelu", QuickGELU()),
                    ("c_proj", nn.Linear(d_model * 4, d_model)),
                ]
            )
        )
        self.ln_2 = LayerNorm(d_model)

    def forward(self, x: torch.Tensor, attn_mask: torch.Tensor | None) -> torch.Tensor:
        y = self.ln_1(x)
        x = x + self.attn(y, y, y, need_weights=False, attn_mask=attn_mask)[0]
        return x + self.mlp(self.ln_2(x))


class Transformer(nn.Module):
    def __init__(self, width: int, layers: int, heads: int):
        super().__init__()
        self.width = width
        self.layers = layers
        self.resblocks = nn.ModuleList(
            [ResidualAttentionBlock(width, heads) for _ in range(layers)]
        )

    def forward(self, x: torch.Tensor, attn_mask: torch.Tensor | None = None) -> torch.Tensor:
        for block in self.resblocks:
            x = block(x, attn_mask)
        return x


def causal_mask(n: int, device=None, dtype=torch.float32) -> torch.Tensor:
    mask = torch.full((n, n), float("-inf"), device=device, dtype=dtype)
    return mask.triu_(1)


# --------------------------------------------------------------------------------------------
class CLIP(nn.Module):
    """CLIP ResNet variant; ``encode_image`` -> (v3, v4, v5), ``encode_text`` -> (words, state)."""

    def __init__(
        self,
        embed_dim: int = 1024,
        image_resolution: int = 224,
        vision_layers: tuple[int, int, int, int] = (3, 4, 6, 3),
        vision_width: int = 64,
        vision_heads: int | None = None,
        context_length: int = 77,
        vocab_size: int = 49408,
        transformer_width: int = 512,
        transformer_heads: int = 8,
        transformer_layers: int = 12,
        txt_length: int = 17,
    ):
        super().__init__()
        self.context_length = context_length
        self.txt_length = txt_length
        if txt_length > context_length:
            raise ValueError("txt_length must not exceed the positional embedding length")
        heads = vision_heads or vision_width * 32 // 64
        self.visual = ModifiedResNet(
            tuple(vision_layers), embed_dim, heads, image_resolution, vision_width
        )
        self.transformer = Transformer(transformer_width, transformer_layers, transformer_heads)
        self.vocab_size = vocab_size
        self.token_embedding = nn.Embedding(vocab_size, transformer_width)
        self.positional_embedding = nn.Parameter(torch.empty(context_length, transformer_width))
        self.ln_final = LayerNorm(transformer_width)
        self.text_projection = nn.Parameter(torch.empty(transformer_width, embed_dim))
        self.logit_scale = nn.Parameter(torch.ones([]) * math.log(1 / 0.07))
        self.register_buffer("attn_mask", causal_mask(txt_length), persistent=False)
        self.initialize_parameters()

    def initialize_parameters(self) -> None:
        """CLIP's initialisation (used for the random-init / w/o-CLIP setting)."""
        nn.init.normal_(self.token_embedding.weight, std=0.02)
        nn.init.normal_(self.positional_embedding, std=0.01)
        ap = self.visual.attnpool
        std = ap.c_proj.in_features**-0.5
        for lin in (ap.q_proj, ap.k_proj, ap.v_proj, ap.c_proj):
            nn.init.normal_(lin.weight, std=std)
        v = self.visual
        for stage in (v.layer1, v.layer2, v.layer3, v.layer4):
            for name, p in stage.named_parameters():
                if name.endswith("bn3.weight"):
                    nn.init.zeros_(p)
        w = self.transformer.width
        proj_std = w**-0.5 * (2 * self.transformer.layers) ** -0.5
        attn_std = w**-0.5
        fc_std = (2 * w) ** -0.5
        for block in self.transformer.resblocks:
            nn.init.normal_(block.attn.in_proj_weight, std=attn_std)
            nn.init.normal_(block.attn.out_proj.weight, std=proj_std)
            nn.init.normal_(block.mlp.c_fc.weight, std=fc_std)
            nn.init.normal_(block.mlp.c_proj.weight, std=proj_std)
        nn.init.normal_(self.text_projection, std=w**-0.5)

    def encode_image(self, image: torch.Tensor, return_stride4: bool = False):
        return self.visual(image, return_stride4)

    def encode_text(self, text: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """text (B, L) long -> word features (B, L, width) after ln_final, sentence (B, embed)."""
        n = text.shape[1]
        if n > self.context_length:
            raise ValueError(f"text length {n} exceeds context length {self.context_length}")
        x = self.token_embedding(text)
        x = x + self.positional_embedding[:n].to(x.dtype)
        mask = self.attn_mask if n == self.attn_mask.shape[0] else causal_mask(n, x.device)
        x = self.transformer(x, mask.to(x.dtype))
        x = self.ln_final(x)
        eot = text.argmax(dim=-1)
        state = x[torch.arange(x.shape[0], device=x.device), eot] @ self.text_projection
        return x, state


# --------------------------------------------------------------------------------------------
# loading OpenAI weights
@dataclass
class LoadReport:
    path: str
    loaded: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)  # in the model, not in the file
    unexpected: list[str] = field(default_factory=list)  # in the file, not in the model
    mismatched: list[tuple[str, tuple, tuple]] = field(default_factory=list)  # (key, file, model)
    resized: list[tuple[str, tuple, tuple]] = field(default_factory=list)
    scalars: dict = field(default_factory=dict)
    cast_from: list[str] = field(default_factory=list)  # dtypes converted to fp32

    @property
    def ok(self) -> bool:
        """True when every weight of the file was used (``missing`` may hold new CRIS keys)."""
        return not self.unexpected and not self.mismatched

    def summary(self) -> str:
        lines = [
            f"CLIP weights {self.path}: {len(self.loaded)} loaded, {len(self.missing)} missing, "
            f"{len(self.unexpected)} unexpected, {len(self.mismatched)} shape-mismatched, "
            f"{len(self.resized)} resized"
        ]
        if self.cast_from:
            lines.append(f"  cast to float32 from {sorted(set(self.cast_from))}")
        for key in self.missing:
            lines.append(f"  missing (kept initialised): {key}")
        for key in self.unexpected:
            lines.append(f"  unexpected (not loaded): {key}")
        for key, a, b in self.mismatched:
            lines.append(f"  shape mismatch (not loaded): {key} file {list(a)} model {list(b)}")
        for key, a, b in self.resized:
            lines.append(f"  resized: {key} {list(a)} -> {list(b)}")
        return "\n".join(lines)


def read_clip_state_dict(path: str | Path) -> dict[str, torch.Tensor]:
    """State dict from a TorchScript archive (``torch.jit.load``) or a plain ``torch.save`` file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"CLIP weights not found: {path}")
    err_jit = None
    if zipfile.is_zipfile(path):
        with zipfile.ZipFile(path) as zf:
            is_jit = any(n.endswith("constants.pkl") or "/code/" in n for n in zf.namelist())
        if is_jit:
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", DeprecationWarning)
                    return dict(torch.jit.load(str(path), map_location="cpu").state_dict())
            except Exception as err:  # noqa: BLE001 - fall back to a plain load below
                err_jit = err
    try:
        obj = torch.load(str(path), map_location="cpu", weights_only=True)
    except Exception as err:
        msg = f"{path} is neither a TorchScript archive nor a torch state dict: {err}"
        if err_jit is not None:
            msg += f" (torch.jit.load: {err_jit})"
        raise ValueError(msg) from err
    if isinstance(obj, dict) and "state_dict" in obj and isinstance(obj["state_dict"], dict):
        obj = obj["state_dict"]
    if not isinstance(obj, dict) or not all(isinstance(k, str) for k in obj):
        raise ValueError(f"{path} does not hold a state dict")
    return dict(obj)


def _resize_pos(tensor: torch.Tensor, target: torch.Size, key: str) -> torch.Tensor:
    if key.endswith("attnpool.positional_embedding"):
        s_src = int(round(math.sqrt(tensor.shape[0] - 1)))
        s_dst = int(round(math.sqrt(target[0] - 1)))
        grid = tensor[1:].reshape(1, s_src, s_src, -1).permute(0, 3, 1, 2)
        grid = F.interpolate(grid, size=(s_dst, s_dst), mode="bicubic", align_corners=False)
        return torch.cat([tensor[:1], grid.flatten(2).transpose(1, 2)[0]], 0)
    # text positional embedding (L, W): slice or linearly interpolate along L
    if target[0] <= tensor.shape[0]:
        return tensor[: target[0]].clone()
    src = tensor.t()[None]
    return F.interpolate(src, size=target[0], mode="linear", align_corners=True)[0].t()


def load_clip_weights(model: nn.Module, path: str | Path, prefix: str = "") -> LoadReport:
    """Copy OpenAI CLIP weights from ``path`` into ``model`` (a :class:`CLIP` or a module holding
    one under ``prefix``, e.g. ``"backbone."``). fp16 tensors are cast to the model's dtype; the
    scalar entries ``input_resolution/context_length/vocab_size`` go to ``report.scalars``;
    positional embeddings of a different length / grid are resized; every other difference is
    reported, never dropped silently.
    """
    sd = read_clip_state_dict(path)
    report = LoadReport(path=str(path))
    for key in SCALAR_KEYS:
        if key in sd:
            val = sd.pop(key)
            report.scalars[key] = val.item() if torch.is_tensor(val) else val
    own = model.state_dict()
    new_state: dict[str, torch.Tensor] = {}
    used = set()
    for key, value in sd.items():
        target_key = prefix + key
        if not torch.is_tensor(value):
            report.unexpected.append(key)
            continue
        if target_key not in own:
            report.unexpected.append(key)
            continue
        dst = own[target_key]
        if value.dtype != dst.dtype and value.is_floating_point():
            report.cast_from.append(str(value.dtype))
        if value.is_floating_point():
            value = value.to(dst.dtype)
        if value.shape != dst.shape:
            if key.endswith("positional_embedding") and value.dim() == 2 and dst.dim() == 2 \
                    and value.shape[1] == dst.shape[1]:
                value = _resize_pos(value, dst.shape, key)
                report.resized.append((key, tuple(sd[key].shape), tuple(dst.shape)))
            else:
                report.mismatched.append((key, tuple(value.shape), tuple(dst.shape)))
                continue
        new_state[target_key] = value
        used.add(target_key)
        report.loaded.append(key)
    scope = [k for k in own if k.startswith(prefix)]
    report.missing = [k[len(prefix):] for k in scope if k not in used]
    with torch.no_grad():
        model.load_state_dict(new_state, strict=False)
    return report


def expected_rn50_keys(path: str | Path) -> dict[str, tuple[int, ...]]:
    """Parse ``clip_rn50_state_dict_keys.txt`` (``key<TAB>[shape]`` lines, '#' comments)."""
    out: dict[str, tuple[int, ...]] = {}
    for line in Path(path).read_text().splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        key, shape = line.split("\t")
        dims = shape.strip().strip("[]").strip()
        out[key] = tuple(int(d) for d in dims.split(",")) if dims else ()
    return out
