"""Object selector: pick which object of the named category the expression means.

The CROG network finds the named category well but, trained from scratch on a few thousand
scenes, it does not learn to compare objects: for "the bowl left of the cup" or "the
leftmost bowl" its mask lights every bowl, and keeping the most probable part is a guess among
them (the model card has the measurements). The selector makes that comparison explicit:

1. candidates = connected parts of the stride-4 mask probability above ``CANDIDATE_THRESHOLD``
   (low, so an object the network ranked second is still a candidate), largest first, and,
   where the decoding asks for it (``decode.category_candidates``), the parts of the category
   match map that no mask part covers: for "the peach in front of the sponge" the mask often
   lights one peach and leaves the meant one far below any threshold, while the category head
   still sees every peach; then, for a relation instruction where the decoding asks for it
   (``decode.phrase_candidates``), the parts of the network's mask for the target phrase alone
   ("... the peach", model/relations.py) that no other candidate covers: a name instruction is
   what the network reads best, and it lights the peach the whole sentence missed more often
   than the category head does; at most ``MAX_CANDIDATES`` in all;
2. per candidate, :data:`FEATURES` (below): how strongly the network and its category /
   instance heads back it (and the target phrase's mask), where it lies (and where among the
   candidates: extremes for "leftmost", "closest"), where it lies relative to the anchor the
   anchor head found ("left of the cup", "on the box"), and whether that is the direction the
   instruction's relation word names;
3. a small MLP scores each candidate from its features and an attention-pooled summary of the
   expression's tokens; the best-scoring candidate gates the mask probability.

It is trained after the network, on the frozen network's outputs (``crog fit-selector``), by
cross-entropy over the candidates against the one that overlaps the ground-truth mask best.
A selector reads the features it was fitted on (``ObjectSelector.features``, recorded in the
checkpoint); those fitted before the phrase and relation features read ``FEATURES_V1``.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch
from torch import nn

from crog_ros.data.scene_graph import DIRECTIONS

from .config import DecodeConfig
from .context import MATCH_MAPS
from .relations import Relation, parse_relation

CANDIDATE_THRESHOLD = 0.1
MAX_CANDIDATES = 8
# a category-map part that shares more than this fraction of its cells with the mask's parts
# is one of the objects the mask already offers
CATEGORY_PART_OVERLAP = 0.2
# the stride-4 mask probability of the target phrase alone (relation instructions only)
PHRASE_MAP = "phrase_mask"
# image rows shorten distances on the table (the camera looks down at it at a slant): the
# direction from the anchor is judged with the rows stretched by this much
ROW_STRETCH = 1.5
# the generator calls a direction true within 15 degrees of its axis and lets no other object
# of the name lie within 30 (data/scene_graph.py)
DIRECTION_SECTOR_DEG = 30.0
FEATURES_V1 = (
    "mean_prob", "max_prob", "mean_prob_rel", "log_area_rel", "category", "instance",
    "cx", "cy", "bottom", "from_left", "from_right", "from_top", "from_bottom",
    "rank_x", "rank_y", "anchor_found", "anchor_dx", "anchor_dy", "anchor_dist",
    "anchor_cos", "anchor_sin", "bottom_minus_anchor", "x_overlap",
)
FEATURES = FEATURES_V1 + (
    "phrase_found", "phrase_mean", "phrase_max",
    "direction_found", "direction_cos", "direction_in_sector",
)
# the network's own confidence in a candidate: on its training split the network is surer and
# more often right than on new scenes, so the fit shuffles these among candidates at times
# (``fit_selector.fit``) lest the selector lean on them alone
CONFIDENCE_FEATURES = ("mean_prob", "max_prob", "mean_prob_rel")
NUM_FEATURES = len(FEATURES)


def candidates(prob: np.ndarray, threshold: float = CANDIDATE_THRESHOLD,
               max_candidates: int = MAX_CANDIDATES) -> list[np.ndarray]:
    """Connected parts (8-connected) of ``prob > threshold``, largest first."""
    n, labels = cv2.connectedComponents((prob > threshold).astype(np.uint8), connectivity=8)
    if n <= 1:
        return []
    area = np.bincount(labels.ravel(), minlength=n)[1:]
    order = np.argsort(-area, kind="stable")[:max_candidates] + 1
    return [labels == k for k in order]


def object_candidates(maps: dict[str, np.ndarray], category_threshold: float = 0.0,
                      max_candidates: int = MAX_CANDIDATES) -> list[np.ndarray]:
    """The candidate objects of one expression's maps (stride 4): the parts of the mask
    probability (:func:`candidates`), then, with ``category_threshold`` > 0, the parts of the
    category match map above it, then, where ``maps`` holds it, the parts of the target
    phrase's mask (``PHRASE_MAP``) over ``CANDIDATE_THRESHOLD``; each of the later ones only
    where it lies mostly outside every candidate before it (``CATEGORY_PART_OVERLAP``)."""
    prob = maps["mask"]
    parts = candidates(prob, CANDIDATE_THRESHOLD, max_candidates)
    category = maps.get("category") if category_threshold > 0 else None
    sources = [] if category is None else [(upsample(category, prob.shape), category_threshold)]
    if maps.get(PHRASE_MAP) is not None:
        sources.append((maps[PHRASE_MAP], CANDIDATE_THRESHOLD))
    covered = np.zeros(prob.shape, bool)
    for p in parts:
        covered |= p
    for source, threshold in sources:
        for p in candidates(source, threshold, max_candidates):
            if len(parts) < max_candidates and \
                    (p & covered).sum() <= CATEGORY_PART_OVERLAP * p.sum():
                parts.append(p)
                covered |= p
    return parts


def upsample(m: np.ndarray | None, shape) -> np.ndarray | None:
    """A stride-8 match map on the (finer) grid ``shape`` (bilinear); None stays None."""
    if m is None:
        return None
    if m.shape == tuple(shape):
        return m
    return cv2.resize(m, (shape[1], shape[0]), interpolation=cv2.INTER_LINEAR)


def _anchor_box(anchor: np.ndarray | None, threshold: float):
    """(centre x, centre y, top y, left x, right x) of the anchor map's most massive part over
    ``threshold``, as fractions of the grid; None when no pixel reaches it."""
    if anchor is None or anchor.max(initial=0.0) < threshold:
        return None
    parts = candidates(anchor, threshold, MAX_CANDIDATES)
    part = max(parts, key=lambda p: float(anchor[p].sum()))
    h, w = anchor.shape
    ys, xs = np.nonzero(part)
    cx, cy = _centre(xs, ys, anchor[ys, xs], w, h)
    return cx, cy, ys.min() / h, xs.min() / w, (xs.max() + 1) / w


def _centre(xs, ys, weights, w: int, h: int) -> tuple[float, float]:
    """Weighted centre of pixels, as fractions of a (h, w) grid; the plain centre where the
    weights are all zero (a part found by the category map alone can have no mask
    probability in it)."""
    total = float(weights.sum())
    if total <= 1e-12:
        weights, total = np.ones_like(weights), float(len(weights))
    return float((xs * weights).sum() / total) / w, float((ys * weights).sum() / total) / h


def candidate_features(parts: list[np.ndarray], maps: dict[str, np.ndarray],
                       anchor_threshold: float = DecodeConfig.anchor_threshold,
                       relation: Relation | None = None) -> np.ndarray:
    """(K, NUM_FEATURES) float32 (columns :data:`FEATURES`) for the candidate ``parts`` of
    the stride-4 ``maps["mask"]``; ``maps`` may hold the stride-8 "category", "instance" and
    "anchor" match maps and the target phrase's mask (``PHRASE_MAP``); the anchor is the
    anchor map's most massive part over ``anchor_threshold`` (``decode.anchor_threshold``).
    ``relation``: the instruction's relation (model/relations.py); for a direction ("left",
    "rear right", ...) the direction features say how far each candidate lies from it, seen
    from the anchor."""
    prob = maps["mask"]
    h, w = prob.shape
    k = len(parts)
    out = np.zeros((k, NUM_FEATURES), np.float32)
    if not k:
        return out
    extra = {name: upsample(maps.get(name), prob.shape) for name in MATCH_MAPS}
    phrase = maps.get(PHRASE_MAP)
    rows = []
    for p in parts:
        ys, xs = np.nonzero(p)
        v = prob[ys, xs]
        cx, cy = _centre(xs, ys, v, w, h)
        rows.append(dict(
            mean_prob=v.mean(), max_prob=v.max(), area=float(len(v)),
            category=extra["category"][ys, xs].mean() if extra["category"] is not None else 0.0,
            instance=extra["instance"][ys, xs].mean() if extra["instance"] is not None else 0.0,
            cx=cx, cy=cy, bottom=(ys.max() + 1) / h, x0=xs.min() / w, x1=(xs.max() + 1) / w))
    cx = np.array([r["cx"] for r in rows])
    cy = np.array([r["cy"] for r in rows])
    best_mean = max(r["mean_prob"] for r in rows)
    max_area = max(r["area"] for r in rows)
    rank_x = np.argsort(np.argsort(cx)) / max(k - 1, 1)
    rank_y = np.argsort(np.argsort(cy)) / max(k - 1, 1)
    anchor = _anchor_box(extra["anchor"], anchor_threshold)
    direction = DIRECTIONS.get(relation.kind) if relation is not None else None
    for i, r in enumerate(rows):
        f = dict(mean_prob=r["mean_prob"], max_prob=r["max_prob"],
                 mean_prob_rel=r["mean_prob"] / best_mean,
                 log_area_rel=np.log(r["area"] / max_area), category=r["category"],
                 instance=r["instance"], cx=r["cx"], cy=r["cy"], bottom=r["bottom"],
                 from_left=r["cx"] - cx.min(), from_right=cx.max() - r["cx"],
                 from_top=r["cy"] - cy.min(), from_bottom=cy.max() - r["cy"],
                 rank_x=rank_x[i], rank_y=rank_y[i])
        if phrase is not None:
            f.update(phrase_found=1.0, phrase_mean=phrase[parts[i]].mean(),
                     phrase_max=phrase[parts[i]].max())
        if anchor is not None:
            ax, ay, atop, ax0, ax1 = anchor
            dx, dy = r["cx"] - ax, r["cy"] - ay
            dist = float(np.hypot(dx, dy))
            overlap = max(0.0, min(r["x1"], ax1) - max(r["x0"], ax0))
            f.update(anchor_found=1.0, anchor_dx=dx, anchor_dy=dy, anchor_dist=dist,
                     anchor_cos=dx / max(dist, 1e-6), anchor_sin=dy / max(dist, 1e-6),
                     bottom_minus_anchor=r["bottom"] - atop,
                     x_overlap=overlap / max(r["x1"] - r["x0"], 1e-6))
            if direction is not None:
                off = _degrees_off(dx, dy, direction)
                f.update(direction_found=1.0, direction_cos=float(np.cos(np.radians(off))),
                         direction_in_sector=float(off <= DIRECTION_SECTOR_DEG))
        out[i] = [f.get(name, 0.0) for name in FEATURES]
    return out


def _degrees_off(dx: float, dy: float, axis_deg: float) -> float:
    """Angle (degrees, 0-180) between the image offset (dx right, dy down) from the anchor,
    taken onto the table (rows up = away from the camera, stretched by ``ROW_STRETCH``), and a
    relation's axis (data/scene_graph.py: 0 = right, 90 = behind)."""
    angle = np.degrees(np.arctan2(-dy * ROW_STRETCH, dx))
    return float(abs((angle - axis_deg + 180.0) % 360.0 - 180.0))


class ObjectSelector(nn.Module):
    """score(candidate) = MLP([candidate features, expression summary]).

    The expression is read by the selector's own token embedding, not by the network's text
    encoder: trained for masks, the network's word features carry the relation words too
    weakly (model card: "Reading the expression through the network's word features").
    ``heads`` learned attention queries pool the embedded
    tokens, so a relation word and a location word can be read apart. The embedding starts at
    zero, so a token never seen in fitting adds nothing to the summary.

    ``features``: the :data:`FEATURES` it reads (it is given all of them and takes these);
    ``object_words``: the words of the catalog's names, by which :meth:`read` finds an
    instruction's relation (model/relations.py).
    """

    def __init__(self, vocab_size: int, embed_dim: int = 64, hidden: int = 128, heads: int = 4,
                 features: tuple[str, ...] = FEATURES, object_words=()):
        super().__init__()
        unknown = [f for f in features if f not in FEATURES]
        if unknown:
            raise ValueError(f"object selector: unknown features {unknown} (known: {FEATURES})")
        self.features = tuple(features)
        self._columns = [FEATURES.index(f) for f in self.features]
        self.object_words = frozenset(object_words or ())
        self.embed = nn.Embedding(vocab_size, embed_dim, padding_idx=0)
        nn.init.zeros_(self.embed.weight)
        self.attn = nn.Linear(embed_dim, heads)
        self.text = nn.Sequential(nn.Linear(embed_dim * heads, hidden), nn.ReLU(True))
        n = len(self.features)
        self.feat_norm = nn.LayerNorm(n)
        self.score = nn.Sequential(
            nn.Linear(n + hidden, hidden), nn.ReLU(True),
            nn.Linear(hidden, hidden), nn.ReLU(True), nn.Linear(hidden, 1))

    def read(self, tokens: torch.Tensor, sentences: list[str]) -> list[SelectorInput]:
        """What the selector reads of each instruction: tokens (B, L) (mapped to the training
        vocabulary) and the sentences they came from."""
        with torch.no_grad():
            summaries = self.encode_text(tokens).numpy()
        return [SelectorInput(v, parse_relation(t, self.object_words))
                for v, t in zip(summaries, sentences, strict=True)]

    def encode_text(self, tokens: torch.Tensor) -> torch.Tensor:
        """tokens (B, L) CLIP ids, 0 = padding -> (B, hidden)."""
        words = self.embed(tokens)
        logits = self.attn(words).masked_fill((tokens == 0)[:, :, None], float("-inf"))
        weights = logits.softmax(1)  # B, L, heads
        pooled = torch.einsum("blh,bld->bhd", weights, words).flatten(1)
        return self.text(pooled)

    def forward(self, text: torch.Tensor, feats: torch.Tensor,
                valid: torch.Tensor) -> torch.Tensor:
        """text (B, hidden), feats (B, K, NUM_FEATURES), valid (B, K) bool -> logits (B, K)
        (-inf where not valid)."""
        k = feats.shape[1]
        feats = feats[..., self._columns]
        x = torch.cat([self.feat_norm(feats), text[:, None].expand(-1, k, -1)], -1)
        return self.score(x)[..., 0].masked_fill(~valid, float("-inf"))

    @torch.no_grad()
    def weights(self, text: np.ndarray, feats: np.ndarray) -> np.ndarray:
        """Softmax over the (K, NUM_FEATURES) candidates of one expression (``text``: the
        (hidden,) output of :meth:`encode_text`, ``SelectorInput.summary``)."""
        t = torch.as_tensor(np.asarray(text, np.float32)).reshape(1, -1)
        f = torch.as_tensor(feats, dtype=torch.float32)[None]
        valid = torch.ones(f.shape[:2], dtype=torch.bool)
        return self(t, f, valid)[0].softmax(0).numpy()


@dataclass(frozen=True)
class SelectorInput:
    """What the selector reads of one instruction (:meth:`ObjectSelector.read`)."""

    summary: np.ndarray  # (hidden,): encode_text of its tokens
    relation: Relation | None = None  # the relation it states (model/relations.py), if any


def target_phrases(relations: list[Relation | None],
                   decode: DecodeConfig) -> list[tuple[int, str]]:
    """(row, target phrase) of the instructions (their ``relations``) whose target phrase the
    network should also read alone (``decode.phrase_candidates``): its mask probability goes
    into the row's maps as ``PHRASE_MAP`` (:func:`object_candidates`)."""
    if not decode.phrase_candidates:
        return []
    return [(i, r.target) for i, r in enumerate(relations) if r is not None]


@dataclass
class Selection:
    prob: np.ndarray  # the stride-4 mask probability, gated to the chosen part when one was
    parts: list[np.ndarray]  # the candidate parts (stride 4), [] when there was no choice
    weights: np.ndarray  # (K,) how strongly the selector backs each part (sums to 1)


def select_object(maps: dict[str, np.ndarray], selector: ObjectSelector,
                  instruction: SelectorInput, decode: DecodeConfig) -> Selection:
    """The stride-4 mask probability gated to the selector's candidate. Where the mask stays
    under the mask threshold on it, the outline comes from the target phrase's mask if that
    is sure of it, else from the category match map. Unchanged when there are fewer than two
    candidates or no probability reaches ``decode.mask_threshold`` (where the network found
    nothing, the selector must not lift a faint part into an object). ``instruction``:
    ``selector.read`` of it; ``decode``: the checkpoint's decoding, whose
    ``category_candidates`` (:func:`object_candidates`) and ``anchor_threshold``
    (:func:`candidate_features`) the selector was fitted with."""
    prob = maps["mask"]
    min_peak = decode.mask_threshold
    none = Selection(prob, [], np.zeros(0, np.float32))
    if float(prob.max(initial=0.0)) < min_peak:
        return none
    parts = object_candidates(maps, decode.category_candidates)
    if len(parts) < 2:
        return none
    feats = candidate_features(parts, maps, decode.anchor_threshold, instruction.relation)
    weights = selector.weights(instruction.summary, feats)
    part = parts[int(np.argmax(weights))]
    shape_of = prob
    if float(prob[part].max()) < min_peak:
        # the network's mask hardly reaches this object: its outline comes from a map that does
        phrase = maps.get(PHRASE_MAP)
        if phrase is not None and float(phrase[part].max()) >= min_peak:
            shape_of = phrase
        elif maps.get("category") is not None:
            shape_of = upsample(maps["category"], prob.shape)
    return Selection(gate_to(shape_of, part), parts, weights)


def gate_to(prob: np.ndarray, part: np.ndarray) -> np.ndarray:
    """``prob`` inside ``part`` (grown by one cell, for the bilinear warp back), rescaled so the
    part's peak is at least 1: the network may have ranked this object second, with all its
    probability under the mask threshold."""
    grown = cv2.dilate(part.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    out = np.where(grown, prob, 0.0).astype(np.float32)
    peak = float(prob[part].max())
    return np.clip(out / max(peak, 1e-6), 0.0, 1.0) if peak < 1.0 else out
