"""The CROG network (CRIS + multi-task grasp projector), reference §4 and §6.

``CROG(cfg)(image, tokens)`` -> dict of stride-4 logit maps ``mask, qua, sin, cos, wid``
(each (B, 1, S/4, S/4); only ``mask`` when ``model.use_grasp`` is False). ``loss.crog_loss``
gives the training loss; ``CROG.activate`` turns raw outputs into probability / grasp maps. The
scene-context add-ons are modules of their own (``context.py``), composed by ``SceneContext``.

Decision on the sigmoid issue of reference §3.3 (``model.grasp_sigmoid``, default False): ``qua``
and ``wid`` are trained with smooth-L1 on the raw outputs (the official loss) and decoded as
``clamp(raw, 0, 1)`` (width = 100 * that), so decoding reads the quantity that was trained; the
official evaluator's sigmoid would map raw 0..1 to 0.5..0.73. ``grasp_sigmoid=True`` puts the
sigmoid into the loss instead (consistent as well, but it saturates: see presets.py).
``sin``/``cos`` stay linear (decoding only uses their ratio through atan2).
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from .clip import CLIP
from .config import CROGConfig
from .context import MATCH_MAPS, SceneContext
from .language_prior import LanguagePrior

MAP_NAMES = ("mask", "qua", "sin", "cos", "wid")


def conv_layer(cin: int, cout: int, k: int = 3) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, k, padding=k // 2, bias=False), nn.BatchNorm2d(cout), nn.ReLU(True)
    )


def linear_layer(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(cin, cout, bias=False), nn.BatchNorm1d(cout), nn.ReLU(True))


class CoordConv(nn.Module):
    """Concatenate normalised x, y coordinate channels (linspace -1..1), then conv_layer."""

    def __init__(self, cin: int, cout: int, k: int = 3):
        super().__init__()
        self.conv = conv_layer(cin + 2, cout, k)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, _, h, w = x.shape
        xs = torch.linspace(-1, 1, w, device=x.device, dtype=x.dtype).view(1, 1, 1, w)
        ys = torch.linspace(-1, 1, h, device=x.device, dtype=x.dtype).view(1, 1, h, 1)
        coord = torch.cat([xs.expand(b, 1, h, w), ys.expand(b, 1, h, w)], 1)
        return self.conv(torch.cat([x, coord], 1))


class FPN(nn.Module):
    """Text-conditioned FPN neck (CRIS): sentence-multiplied stride-32 map, fused at stride 16."""

    def __init__(self, in_channels, out_channels, state_dim: int):
        super().__init__()
        c3, c4, c5 = in_channels
        o0, o1, o2 = out_channels
        self.txt_proj = linear_layer(state_dim, o2)
        self.f1_v_proj = conv_layer(c5, o2, 1)
        self.norm_layer = nn.Sequential(nn.BatchNorm2d(o2), nn.ReLU(True))
        self.f2_v_proj = conv_layer(c4, o1, 3)
        self.f2_cat = conv_layer(o2 + o1, o1, 1)
        self.f3_v_proj = conv_layer(c3, o0, 3)
        self.f3_cat = conv_layer(o0 + o1, o1, 1)
        self.f4_proj5 = conv_layer(o2, o1, 3)
        self.f4_proj4 = conv_layer(o1, o1, 3)
        self.f4_proj3 = conv_layer(o1, o1, 3)
        self.aggr = conv_layer(3 * o1, o1, 1)
        self.coordconv = nn.Sequential(CoordConv(o1, o1, 3), conv_layer(o1, o1, 3))

    def forward(self, feats, state: torch.Tensor) -> torch.Tensor:
        v3, v4, v5 = feats
        state = self.txt_proj(state)[:, :, None, None]
        f5 = self.norm_layer(self.f1_v_proj(v5) * state)
        f4 = self.f2_v_proj(v4)
        f5_up = F.interpolate(f5, size=f4.shape[-2:], mode="bilinear", align_corners=False)
        f4 = self.f2_cat(torch.cat([f4, f5_up], 1))
        f3 = F.avg_pool2d(self.f3_v_proj(v3), 2, 2)
        f3 = self.f3_cat(torch.cat([f3, f4], 1))
        fq5 = F.interpolate(self.f4_proj5(f5), size=f4.shape[-2:], mode="bilinear",
                            align_corners=False)
        fq = self.aggr(torch.cat([self.f4_proj3(f3), self.f4_proj4(f4), fq5], 1))
        return self.coordconv(fq)


def pos1d(d_model: int, length: int) -> torch.Tensor:
    """Standard 1-D sinusoid, (length, d_model)."""
    pe = torch.zeros(length, d_model)
    position = torch.arange(length, dtype=torch.float32).unsqueeze(1)
    div = torch.exp(
        torch.arange(0, d_model, 2, dtype=torch.float32) * -(math.log(10000.0) / d_model)
    )
    pe[:, 0::2] = torch.sin(position * div)
    pe[:, 1::2] = torch.cos(position * div)
    return pe


def pos2d(d_model: int, height: int, width: int) -> torch.Tensor:
    """CRIS 2-D sinusoid: first half of the channels encodes the column, second half the row.

    Returns (H*W, C)."""
    if d_model % 4:
        raise ValueError("d_model must be divisible by 4 for the 2-D position encoding")
    pe = torch.zeros(d_model, height, width)
    half = d_model // 2
    div = torch.exp(torch.arange(0.0, half, 2) * -(math.log(10000.0) / half))
    pos_w = torch.arange(0.0, width).unsqueeze(1)
    pos_h = torch.arange(0.0, height).unsqueeze(1)
    pe[0:half:2] = torch.sin(pos_w * div).t().unsqueeze(1).expand(-1, height, -1)
    pe[1:half:2] = torch.cos(pos_w * div).t().unsqueeze(1).expand(-1, height, -1)
    pe[half::2] = torch.sin(pos_h * div).t().unsqueeze(2).expand(-1, -1, width)
    pe[half + 1 :: 2] = torch.cos(pos_h * div).t().unsqueeze(2).expand(-1, -1, width)
    return pe.reshape(d_model, height * width).t()


class TransformerDecoderLayer(nn.Module):
    """Pre-norm: self-attention, cross-attention to words (key_padding_mask), FFN."""

    def __init__(self, d_model: int, nhead: int, dim_ffn: int, dropout: float, kdim: int):
        super().__init__()
        self.self_attn_norm = nn.LayerNorm(d_model)
        self.cross_attn_norm = nn.LayerNorm(d_model)
        self.self_attn = nn.MultiheadAttention(d_model, nhead, dropout=dropout, batch_first=True)
        self.multihead_attn = nn.MultiheadAttention(
            d_model, nhead, dropout=dropout, kdim=kdim, vdim=kdim, batch_first=True
        )
        self.ffn = nn.Sequential(
            nn.Linear(d_model, dim_ffn),
            nn.ReLU(True),
            nn.Dropout(dropout),
            nn.LayerNorm(dim_ffn),
            nn.Linear(dim_ffn, d_model),
        )
        self.norm1 = nn.LayerNorm(d_model)
        self.norm2 = nn.LayerNorm(d_model)
        self.norm3 = nn.LayerNorm(d_model)
        self.dropout1 = nn.Dropout(dropout)
        self.dropout2 = nn.Dropout(dropout)
        self.dropout3 = nn.Dropout(dropout)

    def forward(self, vis, txt, vis_pos, txt_pos, pad_mask):
        v = self.norm1(vis)
        q = k = v + vis_pos
        out = self.self_attn(q, k, v, need_weights=False)[0]
        vis = vis + self.dropout1(self.self_attn_norm(out))
        v = self.norm2(vis)
        out = self.multihead_attn(
            v + vis_pos, txt + txt_pos, txt, key_padding_mask=pad_mask, need_weights=False
        )[0]
        vis = vis + self.dropout2(self.cross_attn_norm(out))
        vis = vis + self.dropout3(self.ffn(self.norm3(vis)))
        return vis


class TransformerDecoder(nn.Module):
    def __init__(self, num_layers, d_model, nhead, dim_ffn, dropout, kdim):
        super().__init__()
        self.layers = nn.ModuleList(
            [TransformerDecoderLayer(d_model, nhead, dim_ffn, dropout, kdim)
             for _ in range(num_layers)]
        )
        self.norm = nn.LayerNorm(d_model)
        self._pos: dict = {}

    def _positions(self, c, h, w, d, length, device, dtype):
        key = (c, h, w, d, length, device, dtype)
        if key not in self._pos:
            self._pos = {key: (pos2d(c, h, w).to(device, dtype)[None],
                               pos1d(d, length).to(device, dtype)[None])}
        return self._pos[key]

    def forward(self, vis: torch.Tensor, txt: torch.Tensor, pad_mask: torch.Tensor) -> torch.Tensor:
        b, c, h, w = vis.shape
        vis_pos, txt_pos = self._positions(c, h, w, txt.shape[-1], txt.shape[1], vis.device,
                                           vis.dtype)
        out = vis.flatten(2).transpose(1, 2)  # B, HW, C
        for layer in self.layers:
            out = layer(out, txt, vis_pos, txt_pos, pad_mask)
        return self.norm(out).transpose(1, 2).reshape(b, c, h, w)


class MultiTaskProjector(nn.Module):
    """Stride 16 -> 4 visual branch; the sentence generates one 3x3 kernel + bias that is applied to
    each of ``n_maps`` feature groups (CROG: mask, qua, sin, cos, wid; CRIS: mask only).

    ``skip = (k8, k4, c8, c4)`` (crog-cpu only) concatenates 1x1-projected backbone features of
    stride 8 (c8 -> k8 channels) and stride 4 (c4 -> k4) before the two upsampling convs.
    """

    def __init__(self, word_dim: int, vis_dim: int, dims: tuple[int, int], n_maps: int = 5,
                 kernel_size: int = 3, skip: tuple[int, int, int, int] | None = None,
                 prior: bool = False, context_channels: int = 0):
        super().__init__()
        d1, d2 = dims
        self.in_dim = d2
        self.n_maps = n_maps
        self.kernel_size = kernel_size
        self.use_skip = bool(skip and skip[0] and skip[1])
        if self.use_skip:
            k8, k4, c8, c4 = skip
            self.skip8 = conv_layer(c8, k8, 1)
            self.skip4 = conv_layer(c4, k4, 1)
            self.up1 = conv_layer(vis_dim + k8, d1, 3)
            self.up2 = conv_layer(d1 + k4, d2, 3)
            self.out = nn.Conv2d(d2, d2 * n_maps, 1)
        else:
            self.vis = nn.Sequential(
                nn.Upsample(scale_factor=2, mode="bilinear", align_corners=False),
                conv_layer(vis_dim, d1, 3),
                nn.Upsample(scale_factor=2, mode="bilinear", align_corners=False),
                conv_layer(d1, d2, 3),
                nn.Conv2d(d2, d2 * n_maps, 1),
            )
        self.prior = None
        if prior:
            if not self.use_skip:
                raise ValueError("category_prior needs the stride-8 skip (proj_skip)")
            # the category-match map joins at stride 8; zero start = the projector without it
            self.prior = nn.Conv2d(1, d1, 1)
            nn.init.zeros_(self.prior.weight)
            nn.init.zeros_(self.prior.bias)
        self.context = None
        if context_channels:
            if self.prior is None:
                raise ValueError("spatial_prior / instance_prior need category_prior")
            # instance-match map and spatial features, zero start as well
            self.context = nn.Conv2d(context_channels, d1, 1)
            nn.init.zeros_(self.context.weight)
            nn.init.zeros_(self.context.bias)
        self.txt = nn.Linear(word_dim, d2 * kernel_size * kernel_size + 1)

    def project_skips(self, s8: torch.Tensor, s4: torch.Tensor):
        """1x1 projections of the backbone skips: run per image, before expressions share it."""
        return self.skip8(s8), self.skip4(s4)

    def visual(self, x: torch.Tensor, skips=None, prior=None) -> torch.Tensor:
        """``skips``: the output of :meth:`project_skips` (one row per expression); ``prior``:
        (B, 1, h8, w8) category-match map (``model.category_prior``), followed by the
        context channels: the instance-match map (``instance_prior``) and the
        spatial channels of ``context.spatial_features`` (``spatial_prior``)."""
        if not self.use_skip:
            return self.vis(x)
        p8, p4 = skips
        x = F.interpolate(x, size=p8.shape[-2:], mode="bilinear", align_corners=False)
        x = self.up1(torch.cat([x, p8], 1))
        if self.prior is not None and prior is not None:
            x = x + self.prior(prior[:, :1])
            if self.context is not None:
                x = x + self.context(prior[:, 1:])
        x = F.interpolate(x, size=p4.shape[-2:], mode="bilinear", align_corners=False)
        x = self.up2(torch.cat([x, p4], 1))
        return self.out(x)

    def forward(self, x: torch.Tensor, state: torch.Tensor, skips=None,
                prior=None) -> torch.Tensor:
        x = self.visual(x, skips, prior)  # B, n*C, H, W
        b, _, h, w = x.shape
        c, n, k = self.in_dim, self.n_maps, self.kernel_size
        params = self.txt(state)
        weight = params[:, :-1].reshape(b, 1, c, k, k)
        bias = params[:, -1:]
        # one 1-output 3x3 kernel per expression, shared by its n feature groups. As a
        # convolution this is one small conv per sample (and a full-size zero-filled gradient
        # per slice in backward); instead contract the channels for all k*k taps in one batched
        # matmul, then add the k*k shifted tap maps: the same sum, ~5x cheaper on CPU
        taps = weight.reshape(b, 1, c, k * k).transpose(2, 3)  # b, 1, k*k, c
        z = torch.matmul(taps, x.reshape(b, n, c, h * w)).reshape(b * n, k * k, h, w)
        z = F.pad(z, (k // 2,) * 4)
        out = sum(z[:, i * k + j, i:i + h, j:j + w] for i in range(k) for j in range(k))
        return out.reshape(b, n, h, w) + bias.reshape(b, 1, 1, 1)


class CROG(nn.Module):
    """CRIS-style referring network with CROG's five-map projector and the scene-context
    add-ons (context.py) the config enables."""

    def __init__(self, cfg: CROGConfig):
        super().__init__()
        cfg.validate()
        self.cfg = cfg
        m = cfg.model
        self.backbone = CLIP(
            embed_dim=m.embed_dim, image_resolution=m.clip_resolution,
            vision_layers=m.vision_layers, vision_width=m.vision_width,
            vision_heads=m.vision_heads, context_length=m.text_context,
            vocab_size=m.vocab_size, transformer_width=m.text_width,
            transformer_heads=m.text_heads, transformer_layers=m.text_layers,
            txt_length=m.word_len,
        )
        # CLIP's contrastive temperature is not used by CROG: frozen, so DDP sees no unused grads
        self.backbone.logit_scale.requires_grad_(False)
        self.neck = FPN(m.fpn_in, m.fpn_out, m.embed_dim)
        self.decoder = (
            TransformerDecoder(m.dec_layers, m.vis_dim, m.dec_heads, m.dec_ffn, m.dec_dropout,
                               m.text_width)
            if m.use_decoder else None
        )
        self.map_names = MAP_NAMES if m.use_grasp else MAP_NAMES[:1]
        skip = (m.proj_skip[0], m.proj_skip[1], m.fpn_in[0], m.vision_width * 4) \
            if all(m.proj_skip) else None
        self.context = SceneContext(m)
        self.proj = MultiTaskProjector(m.embed_dim, m.vis_dim, m.proj_dims, len(self.map_names),
                                       skip=skip, prior=self.context.feeds_projector,
                                       context_channels=self.context.extra_channels)
        if m.kernel_init_std is not None:
            nn.init.normal_(self.proj.txt.weight, std=m.kernel_init_std)
            nn.init.zeros_(self.proj.txt.bias)
        # last, and drawing no random numbers: the other modules start as without it
        self.prior = LanguagePrior(m.embed_dim) if m.language_prior else None

    def forward(self, image: torch.Tensor, tokens: torch.Tensor,
                image_index: torch.Tensor | None = None,
                prior: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """image (Bi, 3, S, S), tokens (B, L); ``image_index`` (B,) picks each expression's image
        row (default: row b for expression b), so a shared image is encoded once; ``prior``
        (B, 384): the instructions' sentence vectors, for a network with a language prior.

        Returns the stride-4 maps (``MAP_NAMES``); in eval mode also the add-ons' stride-8
        match maps (``MATCH_MAPS``), in training mode their logits for the loss
        (``<name>_pixels`` per image, ``<name>_text`` per expression)."""
        feats = self.backbone.encode_image(image, return_stride4=self.proj.use_skip)
        skips = self.proj.project_skips(feats[0], feats[3]) if self.proj.use_skip else None
        pixels = self.context.pixels(feats)  # per image
        per_image = [feats[:3], skips or (), tuple(pixels.values())]
        if image_index is not None:
            per_image = [tuple(f.index_select(0, image_index) for f in group)
                         for group in per_image]
        feats, skips = per_image[0], per_image[1] or None
        words, state = self.backbone.encode_text(tokens)
        if self.prior is not None:
            state = self.prior(state, prior)
        context = self.context(dict(zip(pixels, per_image[2], strict=True)), state)
        fq = self.neck(feats, state)
        if self.decoder is not None:
            fq = self.decoder(fq, words, tokens == 0)
        out = self.proj(fq, state, skips, context.projector)
        outputs = {name: out[:, i : i + 1] for i, name in enumerate(self.map_names)}
        if self.training:
            outputs.update({f"{k}_pixels": v for k, v in pixels.items()})
            outputs.update({f"{k}_text": v for k, v in context.logits.items()})
        else:
            outputs.update(context.maps)
        return outputs

    def activate(self, outputs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Raw outputs -> mask probability, qua/wid in [0,1] (clamp, or sigmoid with
        ``model.grasp_sigmoid``), sin/cos as is; match maps passed through."""
        act = {"mask": torch.sigmoid(outputs["mask"])}
        if "qua" in outputs:
            squash = torch.sigmoid if self.cfg.model.grasp_sigmoid else (
                lambda t: t.clamp(0, 1))
            act["qua"] = squash(outputs["qua"])
            act["wid"] = squash(outputs["wid"])
            act["sin"] = outputs["sin"]
            act["cos"] = outputs["cos"]
        for name in MATCH_MAPS:
            if name in outputs:
                act[name] = outputs[name]
        return act

    def param_groups(self, lr: float, backbone_mult: float) -> list[dict]:
        """Paper's grouping: backbone.* except positional embeddings at lr*mult, the rest at lr."""
        back, head = [], []
        for name, p in self.named_parameters():
            if not p.requires_grad:
                continue
            if name.startswith("backbone") and "positional_embedding" not in name:
                back.append(p)
            else:
                head.append(p)
        return [
            {"params": back, "lr": lr * backbone_mult, "name": "backbone"},
            {"params": head, "lr": lr, "name": "head"},
        ]


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
