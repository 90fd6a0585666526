"""Inference API used by the perception node, `crog predict` and `crog evaluate`.

``Predictor.load(path=None)`` (None = the shipped ``models/crog_cpu_default.pt``) ->
``predict(rgb, text, top_k=5) -> Prediction`` in ORIGINAL image pixels.

Post-processing (:func:`postprocess`), shared with evaluation:
1. mask probability = sigmoid(mask logits) on the stride-4 grid, warped straight back to the
   original image with one affine (INTER_LINEAR); mask = prob > ``decode.mask_threshold`` (0.35).
2. grasp maps (qua, wid activated as trained: clamp(raw, 0, 1), or sigmoid for presets with
   ``model.grasp_sigmoid``; sin, cos raw) are warped back only inside the bounding box
   of the mask dilated by ``gate_px``; quality outside the dilated mask is zeroed, so grasps land on
   the referred object (when the mask is empty the whole image is decoded).
3. ``grasp.decode_grasps`` (peak_local_max, min_distance 2, threshold ``decode.grasp_threshold``
   (0.4; crog-cpu 0.2), width = 100 * wid, height 20, both times ``grasp.map_pixel_scale``
   (max(H, W) / 640: the maps are in training-image pixels) -> rows
   ``[cx, cy, w, h, angle, quality]`` in this image's pixels, best first.
4. grounding score = mean mask probability inside the predicted mask (max probability if empty).
5. category support (networks with the category head): the mean of its match map, P(pixel is
   of the named category), inside the predicted mask. The perception layer answers "not found"
   below ``min_category_support`` when the grounding score is under ``category_check_below``:
   asked for "the apple" with no apple in view, the mask still lights whatever fits best, but
   the category head does not call it an apple.

With an object selector in the checkpoint (``decode.object_selector``), step 1 starts from the
stride-4 probability gated to the object the selector picks (model/selector.py), which is also
what the grounding score reads. Where its decoding asks for it (``decode.phrase_candidates``),
an instruction that relates its object to another ("the mug left of the bowl") is also run
through the network as its target phrase alone ("the mug", model/relations.py), and that
mask's objects join the selector's candidates: one more forward pass for such instructions.

Ambiguity (``decode.detect_ambiguity``, switched on by a selector fit with ambiguous
examples): the candidates whose weight (the selector's softmax over the candidate objects, or
without a selector the network's mean probability of each part over the mask threshold) is at
least ``decode.ambiguity_ratio`` (0.5) times the best one's all "match"; more than one match
makes the answer ambiguous (``Prediction.matches``), and the perception layer refuses it
instead of guessing.

Words outside the checkpoint's training vocabulary are mapped to the unknown token before the
network and the selector read the text (model/vocab.py). Before that, callers that take a
person's words (the perception layer, `crog predict`, `crog evaluate`) pass them through
``name_readings``: a name the network never learned ("teacup") becomes the closest name of its
training catalog ("coffee cup"), judged by a pretrained sentence encoder (model/names.py), and
a name that could be one of several ("citrus") gives several readings. ``predict_best`` runs
the network on each and keeps the first unless another fits the image better by
``READING_MARGIN`` (fit = grounding score x category support: how sure the mask is, and
whether the category head calls it the named kind of object).
A network with a language prior (``model.language_prior``) also reads that encoder's vector of
the (resolved) instruction; vectors are cached per predictor, so a repeated instruction costs
nothing more.

The forward pass runs on the backend chosen at load (``backend``: torch, onnxruntime, openvino;
model/backends.py); everything else is this module's code for all of them. ``predict(...,
timer=StageTimer())`` charges its time to the stages preprocess (letterbox, normalise,
tokens, sentence vector), forward, selector and decode (crog_ros/timing.py).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch

from crog_ros import grasp as G
from crog_ros.timing import StageTimer, stage

from .backends import Network, TorchNetwork, set_torch_threads
from .config import CROGConfig
from .language_prior import prior_for
from .names import DEFAULT_THRESHOLD, NameResolver, Reading, Substitution
from .selector import (
    PHRASE_MAP,
    ObjectSelector,
    SelectorInput,
    select_object,
    target_phrases,
    upsample,
)
from .sentence_encoder import SentenceVectors, shared_encoder
from .tokenizer import TruncationWarning, tokenize_with_flags
from .transforms import (
    CLIP_MEAN,
    CLIP_STD,
    letterbox_affine,
    letterbox_image,
    output_affine,
    unwarp_map,
)
from .vocab import Vocabulary

DEFAULT_CHECKPOINT = "crog_cpu_default.pt"
GATE_PX = 6
# how much better (grounding score x category support) another reading of a person's names
# must fit the image than the resolver's own first reading (set on the val split's held-out
# phrasing: models/README.md, "Names judged by the image")
READING_MARGIN = 0.2
# instructions whose language-prior vectors a predictor keeps (1.5 kB each)
SENTENCE_CACHE = 4096


@dataclass
class Prediction:
    mask: np.ndarray  # bool (H, W)
    mask_prob: np.ndarray  # float32 (H, W)
    grasps: np.ndarray  # (N, 6) [cx, cy, width, height, angle(rad), quality], best first
    score: float  # grounding score in [0, 1]
    truncated: bool
    text: str = ""
    # when several visible objects fit the text about equally: their masks (H, W), best first
    matches: list = field(default_factory=list)
    # mean category match inside the mask; None for a network without the category head
    category_support: float | None = None

    @property
    def ambiguous(self) -> bool:
        return len(self.matches) > 1


def training_names(ckpt: dict, object_words) -> list[str]:
    """The names the name resolver maps onto: the category and everyday names of the catalog a
    checkpoint was trained on (instance names are left out: "corn flakes" means one box, a
    person's "cornflakes" may mean any cereal box). Recorded in the checkpoint, else the
    built-in catalog's when its words are the recorded ones (checkpoints before names were
    recorded), else the recorded words themselves."""
    if ckpt.get("object_names"):
        return list(ckpt["object_names"])
    from crog_ros.sim.catalog import Catalog

    from .datasets import catalog_object_names, catalog_object_words

    builtin = Catalog.load()
    if set(catalog_object_words(builtin)) == set(object_words or ()):
        return catalog_object_names(builtin, instances=False)
    return sorted(object_words or ())


def default_checkpoint_path() -> Path:
    from crog_ros import models_dir

    return models_dir() / DEFAULT_CHECKPOINT


def keep_best_component(mask: np.ndarray, prob: np.ndarray) -> np.ndarray:
    """The connected part of ``mask`` with the highest mean probability: a referring expression
    names one object, and a mask split over two objects of the named category is neither.
    (Mean rather than total mass, which favours the larger object; the comparison is in the
    model card.)"""
    n, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    if n <= 2:
        return mask
    lab = labels.ravel()
    mean = np.bincount(lab, weights=prob.ravel(), minlength=n) / np.maximum(
        np.bincount(lab, minlength=n), 1)
    mean[0] = -1.0
    return labels == int(np.argmax(mean))


@dataclass
class Decoded:
    mask: np.ndarray  # bool (H, W)
    prob: np.ndarray  # float32 (H, W)
    grasps: np.ndarray  # (N, 6) best first
    score: float
    # candidate objects that fit the text about as well as the chosen one (chosen included),
    # stride-4 bool masks; more than one = ambiguous (``DecodeConfig.ambiguity_ratio``)
    matches: list = field(default_factory=list)
    category_support: float | None = None  # see Prediction


def postprocess(act: dict[str, np.ndarray], out_aff: np.ndarray, shape: tuple[int, int],
                cfg: CROGConfig, top_k: int | None = 5, gate_px: int = GATE_PX,
                single_object: bool = True, selector: ObjectSelector | None = None,
                selector_input: SelectorInput | None = None,
                timer: StageTimer | None = None) -> Decoded:
    """Activated stride-4 maps (each (h, w) float32) -> the decoded answer.

    ``single_object`` (default) keeps only the mask's most probable connected part, and grasps
    are decoded on it alone; False gives the paper's decoding (every pixel over the threshold).
    ``selector`` + ``selector_input`` (with ``single_object``; ``selector.read`` of the
    instruction): the object selector picks the part first, and the mask probability is gated
    to it (model/selector.py); ``act`` holds the target phrase's mask where the selector's
    decoding reads one (``selector.target_phrases``). ``timer``: the
    selector's time goes to stage "selector", the rest to "decode".
    """
    with stage(timer, "decode"):
        return _postprocess(act, out_aff, shape, cfg, top_k, gate_px, single_object, selector,
                            selector_input, timer)


def _postprocess(act, out_aff, shape, cfg, top_k, gate_px, single_object, selector,
                 selector_input, timer) -> Decoded:
    dc = cfg.decode
    h, w = shape
    stride4 = act["mask"]
    matches: list[np.ndarray] = []
    if single_object:
        if selector is not None and selector_input is not None:
            with stage(timer, "selector"):
                sel = select_object(act, selector, selector_input, dc)
            stride4 = sel.prob
            if dc.detect_ambiguity:
                matches = close_matches(sel.parts, sel.weights, dc.ambiguity_ratio)
        elif dc.detect_ambiguity:
            matches = network_matches(stride4, dc.mask_threshold, dc.ambiguity_ratio)
    prob = unwarp_map(stride4, out_aff, shape, cv2.INTER_LINEAR)
    np.clip(prob, 0.0, 1.0, out=prob)
    mask = prob > dc.mask_threshold
    if single_object and mask.any():
        mask = keep_best_component(mask, prob)
    score = float(prob[mask].mean()) if mask.any() else float(prob.max(initial=0.0))
    grasps = np.zeros((0, 6), np.float64)
    if "qua" in act:
        grasps = decode_grasps_on_mask(act, out_aff, shape, cfg, mask, top_k, gate_px)
    return Decoded(mask, prob, grasps, score, matches,
                   category_support(act, out_aff, shape, mask))


def category_support(act: dict[str, np.ndarray], out_aff: np.ndarray, shape: tuple[int, int],
                     mask: np.ndarray) -> float | None:
    """Mean of the stride-8 category match map inside the (H, W) ``mask``, 0 for an empty
    mask; None when the network has no category head."""
    category = act.get("category")
    if category is None:
        return None
    if not mask.any():
        return 0.0
    ys, xs = np.nonzero(mask)
    y0, x0 = ys.min(), xs.min()
    # only the mask's box is warped: a shifted affine maps the crop's pixels
    crop_aff = out_aff.copy()
    crop_aff[:, 2] += crop_aff[:, 0] * x0 + crop_aff[:, 1] * y0
    box = (ys.max() + 1 - y0, xs.max() + 1 - x0)
    full = unwarp_map(upsample(category, act["mask"].shape), crop_aff, box, cv2.INTER_LINEAR)
    return float(full[ys - y0, xs - x0].mean())


def reading_fit(answer) -> float:
    """How well a decoded answer (a Prediction or a Decoded) fits its reading of the
    instruction: grounding score x category support (the score alone without the category
    head); 0 for an empty mask."""
    if not answer.mask.any():
        return 0.0
    support = answer.category_support
    return float(answer.score) * (1.0 if support is None else float(support))


def best_reading(answers: list) -> int:
    """Index of the answer to keep among those of an instruction's readings: the first, unless
    another fits better by more than ``READING_MARGIN``."""
    fits = [reading_fit(a) for a in answers]
    best = int(np.argmax(fits))
    return best if fits[best] > fits[0] + READING_MARGIN else 0


def close_matches(parts: list[np.ndarray], weights: np.ndarray, ratio: float) -> list:
    """The parts whose weight is at least ``ratio`` x the best one's, best first."""
    if len(parts) < 2:
        return list(parts[:1])
    order = np.argsort(-weights, kind="stable")
    best = float(weights[order[0]])
    return [parts[i] for i in order if float(weights[i]) >= ratio * best]


def network_matches(prob: np.ndarray, threshold: float, ratio: float) -> list:
    """Without a selector: the connected parts over the mask threshold, weighted by their
    mean probability (the network's own preference among them)."""
    n, labels = cv2.connectedComponents((prob > threshold).astype(np.uint8), connectivity=8)
    if n <= 2:
        return [labels == 1] if n == 2 else []
    parts = [labels == k for k in range(1, n)]
    return close_matches(parts, np.array([prob[p].mean() for p in parts]), ratio)


def decode_grasps_on_mask(act: dict[str, np.ndarray], out_aff: np.ndarray,
                          shape: tuple[int, int], cfg: CROGConfig, mask: np.ndarray,
                          top_k: int | None = 5, gate_px: int = GATE_PX) -> np.ndarray:
    """Grasps from the stride-4 grasp maps, decoded only inside ``mask`` dilated by
    ``gate_px`` (the whole image when the mask is empty), in original-image pixels."""
    h, w = shape
    if mask.any():
        k = 2 * gate_px + 1
        gate = cv2.dilate(mask.astype(np.uint8), cv2.getStructuringElement(
            cv2.MORPH_ELLIPSE, (k, k)))
        ys, xs = np.nonzero(gate)
        margin = 3
        x0, x1 = max(int(xs.min()) - margin, 0), min(int(xs.max()) + margin + 1, w)
        y0, y1 = max(int(ys.min()) - margin, 0), min(int(ys.max()) + margin + 1, h)
        gate = gate[y0:y1, x0:x1]
    else:
        x0, y0, x1, y1, gate = 0, 0, w, h, None
    crop_aff = out_aff.copy()
    crop_aff[:, 2] += out_aff[:, :2] @ np.array([x0, y0], np.float64)
    cs = (y1 - y0, x1 - x0)
    qua = unwarp_map(act["qua"], crop_aff, cs)
    if gate is not None:
        qua *= gate
    sin = unwarp_map(act["sin"], crop_aff, cs)
    cos = unwarp_map(act["cos"], crop_aff, cs, border=1.0)
    wid = unwarp_map(act["wid"], crop_aff, cs)
    grasps = G.decode_grasps(qua, sin, cos, wid, num_peaks=top_k,
                             min_distance=cfg.decode.grasp_min_distance,
                             threshold=cfg.decode.grasp_threshold,
                             pixel_scale=G.map_pixel_scale(shape))
    grasps[:, 0] += x0
    grasps[:, 1] += y0
    return grasps


class Predictor:
    def __init__(self, model, cfg: CROGConfig, checkpoint: dict | None = None, device="cpu",
                 num_threads: int | None = None, single_object: bool = True,
                 use_selector: bool = True, selector: ObjectSelector | None = None,
                 vocabulary: Vocabulary | None = None, network: Network | None = None,
                 resolver: NameResolver | None = None):
        if num_threads:
            torch.set_num_threads(int(num_threads))
        self.device = torch.device(device)
        self.model = model.to(self.device).eval()
        # the forward pass (model/backends.py); the eager module unless another was loaded
        self.network = network or TorchNetwork(self.model)
        self.cfg = cfg
        self.single_object = single_object
        # the checkpoint's object selector (None when it has none, or when switched off)
        use = use_selector and cfg.decode.object_selector
        self.selector = selector.eval() if (selector is not None and use) else None
        self.vocabulary = vocabulary
        self.resolver = resolver
        # the language prior's vectors of instructions already seen (bounded: a node runs for
        # days); the encoder loads here, so a missing one fails at start, not at a request
        self.sentence_vectors = None
        if getattr(self.model, "prior", None) is not None:
            self.sentence_vectors = SentenceVectors(shared_encoder(), max_entries=SENTENCE_CACHE,
                                                    batch_size=None)
        self.object_words = set((checkpoint or {}).get("object_words") or ()) or None
        self.checkpoint_meta = {k: v for k, v in (checkpoint or {}).items()
                                if k not in ("state_dict", "selector_state", "optimizer",
                                             "config_obj")}
        s = cfg.model.input_size
        # per-request buffers, reused: the letterboxed uint8 image and the network input
        self._letterboxed = np.empty((s, s, 3), np.uint8)
        self._img = torch.empty((1, 3, s, s), dtype=torch.float32, device=self.device)
        self._mean = torch.tensor(CLIP_MEAN, device=self.device).view(3, 1, 1) * 255.0
        self._std = torch.tensor(CLIP_STD, device=self.device).view(3, 1, 1) * 255.0
        self._affines: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}

    @classmethod
    def load(cls, path=None, device="cpu", num_threads: int | None = None,
             single_object: bool = True, use_selector: bool = True,
             backend: str = "torch", exported=None,
             interop_threads: int | None = None, name_prior: str | None = "auto",
             name_threshold: float = DEFAULT_THRESHOLD) -> Predictor:
        """``backend`` runs the forward pass (model/backends.py). This API defaults to eager
        torch (any checkpoint, nothing exported); the node, `crog predict` and `crog evaluate`
        default to ``DEFAULT_BACKEND``. ``exported``: its ONNX file
        for onnxruntime / openvino (None = the export cache, exported on first use).
        ``num_threads`` / ``interop_threads``: torch's intra-/inter-op threads, and the
        backend's own (ONNX Runtime intra/inter, OpenVINO inference threads).
        ``name_prior`` / ``name_threshold``: the name resolver's sentence encoder ("auto",
        "off" or a directory) and similarity threshold (model/names.py: build_resolver)."""
        from crog_ros.sim.catalog import Catalog

        from .backends import load_network
        from .checkpoint import (
            model_from_checkpoint,
            selector_from_checkpoint,
            vocabulary_from_checkpoint,
        )
        from .datasets import catalog_object_words
        from .names import build_resolver

        path = default_checkpoint_path() if path is None else Path(path)
        if not Path(path).is_file():
            raise FileNotFoundError(
                f"checkpoint not found: {path}" + (" (the shipped default is created by "
                                                   "`crog train`, see models/README.md)"
                                                   if path.name == DEFAULT_CHECKPOINT else ""))
        set_torch_threads(num_threads, interop_threads)
        model, cfg, ckpt = model_from_checkpoint(path, map_location="cpu")
        network = load_network(backend, model, ckpt, exported=exported, device=device,
                               num_threads=num_threads, interop_threads=interop_threads,
                               source=str(path))
        pred = cls(model, cfg, ckpt, device=device, num_threads=num_threads,
                   single_object=single_object, use_selector=use_selector,
                   selector=selector_from_checkpoint(ckpt),
                   vocabulary=vocabulary_from_checkpoint(ckpt), network=network)
        if pred.object_words is None:  # format 1: the built-in catalog it was trained on
            pred.object_words = set(catalog_object_words(Catalog.load()))
        pred.resolver = build_resolver(pred.vocabulary,
                                       lambda: training_names(ckpt, pred.object_words),
                                       name_prior, name_threshold)
        pred.path = Path(path)
        return pred

    def resolve_names(self, text: str) -> tuple[str, list[Substitution]]:
        """``text`` with the names the network never learned replaced by its training
        catalog's closest names, and what was replaced (model/names.py); unchanged without a
        resolver."""
        return (text, []) if self.resolver is None else self.resolver.resolve(text)

    def name_readings(self, text: str) -> list[Reading]:
        """The readings of ``text`` to try, the resolver's own first (model/names.py); just
        ``text`` without a resolver."""
        return [Reading(text, [])] if self.resolver is None else self.resolver.readings(text)

    def predict_best(self, rgb: np.ndarray, readings: list[str], top_k: int = 5,
                     timer: StageTimer | None = None) -> tuple[Prediction, int]:
        """``predict`` on each reading of one instruction (``name_readings``); returns the
        answer :func:`best_reading` keeps and its index."""
        if not readings:
            raise ValueError("predict_best needs at least one reading")
        answers = [self.predict(rgb, text, top_k, timer) for text in readings]
        k = best_reading(answers)
        return answers[k], k

    def _affine(self, h: int, w: int):
        key = (h, w)
        if key not in self._affines:
            fwd, _ = letterbox_affine(h, w, self.cfg.model.input_size)
            self._affines[key] = (fwd, output_affine(fwd, self.cfg.model.out_stride))
        return self._affines[key]

    @staticmethod
    def check_inputs(rgb, text) -> str:
        if not isinstance(text, str) or not text.strip():
            raise ValueError("text must be a non-empty referring expression")
        if not isinstance(rgb, np.ndarray) or rgb.dtype != np.uint8 or rgb.ndim != 3 \
                or rgb.shape[2] != 3:
            desc = (f"{rgb.dtype} {rgb.shape}" if isinstance(rgb, np.ndarray)
                    else type(rgb).__name__)
            raise ValueError(f"rgb must be a uint8 array of shape (H, W, 3), got {desc}")
        if rgb.shape[0] < 8 or rgb.shape[1] < 8:
            raise ValueError(f"image too small: {rgb.shape}")
        return text.strip()

    def tokens(self, text: str) -> tuple[torch.Tensor, bool]:
        """Model tokens of ``text`` (words outside the training vocabulary -> the unknown
        token) and whether it was cut to the model's length."""
        toks, flags = tokenize_with_flags([text], self.cfg.model.word_len, warn=False)
        if flags[0]:
            warnings.warn(f"instruction longer than {self.cfg.model.word_len} tokens was "
                          f"truncated: {text!r}", TruncationWarning, stacklevel=3)
        if self.vocabulary is not None:
            toks = self.vocabulary.map(toks)
        return toks.to(self.device), flags[0]

    @torch.inference_mode()
    def raw_maps(self, rgb: np.ndarray, text: str, timer: StageTimer | None = None,
                 ) -> tuple[dict[str, np.ndarray], bool]:
        """Activated stride-4 maps for one image and text (letterbox + forward); with a
        selector also its reading of the text as ``selector_input`` and, where its decoding
        asks for it, the target phrase's mask (``PHRASE_MAP``)."""
        with stage(timer, "preprocess"):
            fwd, _ = self._affine(*rgb.shape[:2])
            # cv2 reads a strided view (a camera message's rows) as it is: no copy first
            lb = letterbox_image(rgb, fwd, self.cfg.model.input_size, out=self._letterboxed)
            x = torch.from_numpy(lb).to(self.device).permute(2, 0, 1)
            self._img[0].copy_(x).sub_(self._mean).div_(self._std)
            toks, cut = self.tokens(text)
            prior = prior_for(self.model, [text], self.device, self.sentence_vectors)
        with stage(timer, "forward"):
            maps = {k: v[0, 0] for k, v in self.network(self._img, toks, prior).items()}
        if self.selector is None:
            return maps, cut
        with stage(timer, "selector"):
            maps["selector_input"] = self.selector.read(toks.cpu(), [text])[0]
        for _, phrase in target_phrases([maps["selector_input"].relation], self.cfg.decode):
            with stage(timer, "forward"):
                phrase_toks, _ = self.tokens(phrase)
                phrase_prior = prior_for(self.model, [phrase], self.device,
                                         self.sentence_vectors)
                maps[PHRASE_MAP] = self.network(self._img, phrase_toks, phrase_prior)["mask"][0, 0]
        return maps, cut

    def predict(self, rgb: np.ndarray, text: str, top_k: int = 5,
                timer: StageTimer | None = None) -> Prediction:
        text = self.check_inputs(rgb, text)
        act, cut = self.raw_maps(rgb, text, timer)
        _, out_aff = self._affine(*rgb.shape[:2])
        dec = postprocess(act, out_aff, rgb.shape[:2], self.cfg, top_k,
                          single_object=self.single_object, selector=self.selector,
                          selector_input=act.get("selector_input"), timer=timer)
        matches = [unwarp_map(m.astype(np.float32), out_aff, rgb.shape[:2]) > 0.5
                   for m in dec.matches] if len(dec.matches) > 1 else []
        return Prediction(mask=dec.mask, mask_prob=dec.prob, grasps=dec.grasps,
                          score=dec.score, truncated=cut, text=text, matches=matches,
                          category_support=dec.category_support)

    def grasps_on_mask(self, rgb: np.ndarray, text: str, mask: np.ndarray,
                       top_k: int | None = 5) -> np.ndarray:
        """The network's grasps for ``text`` decoded inside a given (H, W) ``mask`` instead
        of its own (``table_cleaning --oracle-mask``; ``crog evaluate --mask-source gt`` does
        the same per batch): rows as ``Prediction.grasps``, in the pixels of ``rgb``."""
        text = self.check_inputs(rgb, text)
        mask = np.asarray(mask, bool)
        if mask.shape != rgb.shape[:2]:
            raise ValueError(f"mask {mask.shape} and image {rgb.shape[:2]} differ in size")
        if not mask.any():  # nothing to decode on: no forward pass either
            return np.zeros((0, 6), np.float32)
        act, _ = self.raw_maps(rgb, text)
        if "qua" not in act:
            return np.zeros((0, 6), np.float32)
        _, out_aff = self._affine(*rgb.shape[:2])
        return decode_grasps_on_mask(act, out_aff, rgb.shape[:2], self.cfg, mask, top_k=top_k)
