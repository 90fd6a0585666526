"""The CROG network (CRIS + multi-task grasp projector), reference §4 and §6.

``CROG(cfg)(image, tokens)`` -> dict of stride-4 logit maps ``mask, qua, sin, cos, wid``
(each (B, 1, S/4, S/4); only ``mask`` when ``cfg.use_grasp`` is False). ``CROG.loss`` gives the
training loss; ``CROG.activate`` turns raw outputs into probability / grasp maps.

Decision on the sigmoid issue of reference §3.3 (``cfg.grasp_sigmoid``, default False): ``qua``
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

from crog_ros.data.ocid import IGNORE_CLASS

from .clip import CLIP
from .presets import CROGConfig
from .selector import MATCH_MAPS, ObjectSelector

MAP_NAMES = ("mask", "qua", "sin", "cos", "wid")
SELECTOR_INPUTS = (*MATCH_MAPS, "selector_text")
"""Eval outputs the object selector reads, passed through ``activate`` as they are: stride-8
probability maps of the auxiliary heads, P(pixel is of the named category / the named instance
/ the relation's anchor category), and the selector's (B, 1, hidden) expression summary."""
GRASP_REGION_QUA = 0.5
"""qua target at and above which a pixel is inside a drawn grasp region (qua = blurred 0/1)."""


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


def mass_before(p: torch.Tensor, dim: int, eps: float = 1.0) -> torch.Tensor:
    """Fraction of the mass of ``p`` (B, 1, H, W) that lies before each column (``dim`` 3) or
    row (``dim`` 2), counting half of the own line; broadcastable to ``p``. ``eps`` (in pixels
    of mass) keeps an empty map at 0 instead of 0/0."""
    line = p.sum(5 - dim, keepdim=True)  # rows -> (B,1,H,1), columns -> (B,1,1,W)
    total = line.sum(dim, keepdim=True)
    return (line.cumsum(dim) - 0.5 * line) / (total + eps)


SPATIAL_CHANNELS = 9


def spatial_features(target: torch.Tensor, anchor: torch.Tensor) -> torch.Tensor:
    """Category-match maps of the referred category and of the anchor (B, 1, H, W) -> (B, 9,
    H, W): the anchor map, and the target map times the fraction of the target's / the
    anchor's mass to its left, right, above and below (image up = further from the camera)."""
    out = [anchor]
    for ref in (target, anchor):
        for dim in (3, 2):
            before = mass_before(ref, dim)
            out += [target * before, target * (1.0 - before)]
    return torch.cat(out, 1)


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
        (B, 1, h8, w8) category-match map (``CROGConfig.category_prior``), followed by the
        context channels: the instance-match map (``instance_prior``) and the
        ``SPATIAL_CHANNELS`` of :func:`spatial_features` (``spatial_prior``)."""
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
        # one kernel per expression applied to its n feature groups: a plain convolution per
        # sample (the n groups as its batch) is ~2x faster on CPU than one grouped convolution
        x = x.reshape(b, n, c, h, w)
        out = [F.conv2d(x[i], weight[i], bias[i], padding=k // 2) for i in range(b)]
        return torch.cat(out, 1).transpose(0, 1)


class CROG(nn.Module):
    def __init__(self, cfg: CROGConfig):
        super().__init__()
        cfg.validate()
        self.cfg = cfg
        self.backbone = CLIP(
            embed_dim=cfg.embed_dim,
            image_resolution=cfg.clip_resolution,
            vision_layers=cfg.vision_layers,
            vision_width=cfg.vision_width,
            vision_heads=cfg.vision_heads,
            context_length=cfg.text_context,
            vocab_size=cfg.vocab_size,
            transformer_width=cfg.text_width,
            transformer_heads=cfg.text_heads,
            transformer_layers=cfg.text_layers,
            txt_length=cfg.word_len,
        )
        # CLIP's contrastive temperature is not used by CROG: frozen, so DDP sees no unused grads
        self.backbone.logit_scale.requires_grad_(False)
        self.neck = FPN(cfg.fpn_in, cfg.fpn_out, cfg.embed_dim)
        self.decoder = (
            TransformerDecoder(cfg.dec_layers, cfg.vis_dim, cfg.dec_heads, cfg.dec_ffn,
                               cfg.dec_dropout, cfg.text_width)
            if cfg.use_decoder else None
        )
        self.map_names = MAP_NAMES if cfg.use_grasp else MAP_NAMES[:1]
        skip = None
        if cfg.proj_skip[0] and cfg.proj_skip[1]:
            skip = (cfg.proj_skip[0], cfg.proj_skip[1], cfg.fpn_in[0], cfg.vision_width * 4)
        self.aux = None
        if cfg.aux_weight > 0 and cfg.aux_classes >= 2:  # aux_classes 0: not sized from data yet
            self.aux = nn.ModuleDict({
                "sem8": nn.Conv2d(cfg.fpn_in[0], cfg.aux_classes, 1),
                "sem16": nn.Conv2d(cfg.fpn_in[1], cfg.aux_classes, 1),
                "txt": nn.Linear(cfg.embed_dim, cfg.aux_classes),
            })
        self.use_prior = cfg.category_prior and self.aux is not None
        self.use_spatial = cfg.spatial_prior and self.use_prior
        if self.use_spatial:
            self.aux["anchor"] = nn.Linear(cfg.embed_dim, cfg.aux_classes)
        self.use_instances = cfg.instance_prior and self.use_prior and cfg.aux_instances >= 2
        if self.use_instances:
            self.aux["inst8"] = nn.Conv2d(cfg.fpn_in[0], cfg.aux_instances, 1)
            self.aux["inst16"] = nn.Conv2d(cfg.fpn_in[1], cfg.aux_instances, 1)
            self.aux["txt_inst"] = nn.Linear(cfg.embed_dim, cfg.aux_instances)
        context = int(self.use_instances) + SPATIAL_CHANNELS * int(self.use_spatial)
        self.proj = MultiTaskProjector(cfg.embed_dim, cfg.vis_dim, cfg.proj_dims,
                                       len(self.map_names), skip=skip, prior=self.use_prior,
                                       context_channels=context)
        self.selector = None
        if cfg.object_selector:
            if not self.use_prior:
                raise ValueError("object_selector needs category_prior (its match maps)")
            self.selector = ObjectSelector(cfg.vocab_size, cfg.selector_embed, cfg.selector_hidden)
        if cfg.kernel_init_std is not None:
            nn.init.normal_(self.proj.txt.weight, std=cfg.kernel_init_std)
            nn.init.zeros_(self.proj.txt.bias)

    def forward(self, image: torch.Tensor, tokens: torch.Tensor,
                image_index: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """image (Bi, 3, S, S), tokens (B, L); ``image_index`` (B,) picks each expression's image
        row (default: row b for expression b), so a shared image is encoded once."""
        pad_mask = tokens == 0
        use_skip = self.proj.use_skip
        feats = self.backbone.encode_image(image, return_stride4=use_skip)
        skips = self.proj.project_skips(feats[0], feats[3]) if use_skip else None
        aux_sem = aux_inst = None
        if self.aux is not None and (self.training or self.use_prior):  # per image
            aux_sem = self._pixel_head(feats, "sem")
            if self.use_instances:
                aux_inst = self._pixel_head(feats, "inst")
        feats = feats[:3]
        sem, inst = aux_sem, aux_inst
        if image_index is not None:
            feats = tuple(f.index_select(0, image_index) for f in feats)
            if skips is not None:
                skips = tuple(f.index_select(0, image_index) for f in skips)
            if sem is not None:
                sem = sem.index_select(0, image_index)
            if inst is not None:
                inst = inst.index_select(0, image_index)
        words, state = self.backbone.encode_text(tokens)
        aux_txt = self.aux["txt"](state) if aux_sem is not None else None
        prior = None
        if self.use_prior:
            # P(pixel's category = the category the sentence names): the aligned space that
            # CLIP's pretraining would give, built from the two auxiliary heads
            sem_p = sem.softmax(1)
            prior = (sem_p * aux_txt.softmax(1)[:, :, None, None]).sum(1, keepdim=True)
        aux_anchor = aux_txt_inst = None
        context = []
        if self.use_instances:
            aux_txt_inst = self.aux["txt_inst"](state)
            context.append((inst.softmax(1) * aux_txt_inst.softmax(1)[:, :, None, None])
                           .sum(1, keepdim=True))
        if self.use_spatial:
            # the anchor's classes without background (= "no relation"), so no anchor -> ~0
            aux_anchor = self.aux["anchor"](state)
            anchor = (sem_p[:, 1:] * aux_anchor.softmax(1)[:, 1:, None, None]).sum(1, keepdim=True)
            context.append(spatial_features(prior, anchor))
        maps = {}  # stride-8 match maps the object selector reads (eval only)
        if self.use_prior and not self.training:
            maps["category"] = prior
            if self.use_instances:
                maps["instance"] = context[0]
            if self.use_spatial:
                maps["anchor"] = anchor
        if context:
            prior = torch.cat([prior, *context], 1)
        fq = self.neck(feats, state)
        if self.decoder is not None:
            fq = self.decoder(fq, words, pad_mask)
        out = self.proj(fq, state, skips, prior)
        outputs = {name: out[:, i : i + 1] for i, name in enumerate(self.map_names)}
        outputs.update(maps)
        if self.selector is not None and not self.training:
            # (B, 1, hidden): one "channel" like the maps, so callers slice all outputs alike
            outputs["selector_text"] = self.selector.encode_text(tokens)[:, None]
        if aux_sem is not None and self.training:
            outputs["aux_sem"] = aux_sem
            outputs["aux_txt"] = aux_txt
            for name, value in (("aux_anchor", aux_anchor), ("aux_inst", aux_inst),
                                ("aux_txt_inst", aux_txt_inst)):
                if value is not None:
                    outputs[name] = value
        return outputs

    def _pixel_head(self, feats, kind: str) -> torch.Tensor:
        """Per-pixel logits at stride 8 from the stride-8 and (upsampled) stride-16 stages."""
        return self.aux[kind + "8"](feats[0]) + F.interpolate(
            self.aux[kind + "16"](feats[1]), size=feats[0].shape[-2:], mode="bilinear",
            align_corners=False)

    # ----------------------------------------------------------------------------------------
    def loss(self, outputs: dict[str, torch.Tensor], targets: dict[str, torch.Tensor]):
        """Total loss and its float parts. Targets (B,1,h,w) are nearest-resized if needed."""
        cfg = self.cfg
        size = outputs["mask"].shape[-2:]

        def tgt(name):
            t = targets[name].to(outputs["mask"].dtype)
            if t.dim() == 3:
                t = t[:, None]
            if t.shape[-2:] != size:
                t = F.interpolate(t, size=size, mode="nearest")
            return t

        mask = tgt("mask").float()
        logits = outputs["mask"].float()
        parts = {
            "mask": F.binary_cross_entropy_with_logits(
                logits, mask, weight=1.0 + cfg.mask_fg_weight * mask
            )
        }
        total = parts["mask"]
        if cfg.mask_dice_weight > 0:
            prob = torch.sigmoid(logits).flatten(1)
            t = mask.flatten(1)
            dice = 1 - (2 * (prob * t).sum(1) + 1) / (prob.sum(1) + t.sum(1) + 1)
            parts["dice"] = dice.mean()
            total = total + cfg.mask_dice_weight * parts["dice"]
        if cfg.use_grasp:
            for name, (pred, target, weight) in self._grasp_terms(outputs, tgt).items():
                if weight is None:
                    parts[name] = F.smooth_l1_loss(pred, target)
                else:
                    err = F.smooth_l1_loss(pred, target, reduction="none")
                    parts[name] = (err * weight).sum() / weight.sum().clamp_min(1.0)
                total = total + float(cfg.loss_weights.get(name, 1.0)) * parts[name]
        if "aux_sem" in outputs and "semantic" in targets:
            parts["aux"] = self.aux_loss(outputs, targets)
            total = total + cfg.aux_weight * parts["aux"]
        return total, {k: float(v.detach()) for k, v in parts.items()}

    def _grasp_terms(self, outputs, tgt) -> dict:
        """(prediction, target, per-pixel weight or None) of each grasp map's smooth-L1."""
        cfg = self.cfg
        qua = tgt("qua").float()
        weight = None
        if cfg.grasp_fg_weight > 0:
            weight = 1.0 + cfg.grasp_fg_weight * (qua > 0.05).float()
        region = (qua >= GRASP_REGION_QUA).float() if cfg.grasp_region_loss else None
        terms = {}
        for name in MAP_NAMES[1:]:
            pred = outputs[name].float()
            if cfg.grasp_sigmoid and name in ("qua", "wid"):
                pred = torch.sigmoid(pred)
            target = tgt(name).float()
            w = weight
            if region is not None and name != "qua":
                w = region
                if name == "wid":  # both maps are the same blur of the same regions
                    target = torch.where(region > 0, target / qua.clamp_min(1e-6), target)
            terms[name] = (pred, target, w)
        return terms

    @staticmethod
    def aux_loss(outputs: dict[str, torch.Tensor], targets: dict[str, torch.Tensor]):
        """Pixel-category CE (per image) + referred-category CE and, with the spatial prior,
        anchor-category CE (per expression), and the pixel / referred instance CEs with the
        instance prior; unknown categories (``IGNORE_CLASS``) are ignored,
        and a batch without any known one adds 0."""
        total = outputs["aux_sem"].new_zeros(())
        pairs = [("aux_sem", "semantic"), ("aux_txt", "target_class"),
                 ("aux_anchor", "anchor_class"), ("aux_inst", "instances"),
                 ("aux_txt_inst", "target_instance")]
        for logits, labels in ((outputs[o].float(), targets[t].long()) for o, t in pairs
                               if o in outputs and t in targets):
            if bool((labels != IGNORE_CLASS).any()):
                total = total + F.cross_entropy(logits, labels, ignore_index=IGNORE_CLASS)
        return total

    def activate(self, outputs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Raw outputs -> mask probability, qua/wid in [0,1] (clamp, or sigmoid with
        ``cfg.grasp_sigmoid``), sin/cos as is."""
        act = {"mask": torch.sigmoid(outputs["mask"])}
        if "qua" in outputs:
            act["qua"] = torch.sigmoid(outputs["qua"]) if self.cfg.grasp_sigmoid else \
                outputs["qua"].clamp(0, 1)
            act["wid"] = torch.sigmoid(outputs["wid"]) if self.cfg.grasp_sigmoid else \
                outputs["wid"].clamp(0, 1)
            act["sin"] = outputs["sin"]
            act["cos"] = outputs["cos"]
        for name in SELECTOR_INPUTS:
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


def build_model(cfg: CROGConfig, clip_weights: str | None = None):
    """Model from a config; loads CLIP weights when given. Returns (model, LoadReport | None)."""
    model = CROG(cfg)
    report = None
    if clip_weights:
        from .clip import load_clip_weights

        report = load_clip_weights(model, clip_weights, prefix="backbone.")
    return model, report


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
