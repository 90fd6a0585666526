"""Pre-processing shared by training, evaluation and the predictor (reference §5.1, §3.3).

Letterbox: scale = min(S/H, S/W), content centred, padding filled with the CLIP mean; the 2x3
forward affine (original -> letterboxed) and its inverse are kept.

Targets (decided, documented in models/README.md):
- ``sin``/``cos`` of 2*angle are computed at the ORIGINAL resolution (``grasp.draw_grasp_maps``)
  and warped afterwards, so there is no 0/180-degree wrap blending (CROG warps integer degrees).
  Outside grasp regions sin = 0, cos = 1 (also the warp border value for cos).
- every float map (mask as 0/1 float, qua, sin, cos, wid) is warped with INTER_LINEAR to S x S, then
  reduced to the stride-4 output grid with INTER_AREA (box average, instead of CROG's nearest
  down-sampling inside the model), so an output cell (u, v) covers letterboxed pixels
  [4u, 4u+4) and its centre is at 4u + 1.5.
- the image is warped with INTER_CUBIC (as CROG) and stored as uint8; normalisation happens on the
  batch tensor (:func:`normalize_batch`).
- the optional category map of a scene (auxiliary loss, ``CROGConfig.aux_weight``) is warped with
  INTER_NEAREST straight to the stride-8 grid; letterbox padding is ``IGNORE_CLASS``.

``CROGTrainDataset`` turns ``OCIDVLGDataset`` samples into compact uint8 arrays held in memory
(optionally an ``.npz`` cache on disk), so the data loader costs next to nothing on 2 cores.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
from pathlib import Path

import cv2
import numpy as np
import torch

from crog_ros import grasp as G
from crog_ros.data.ocid import IGNORE_CLASS

from .tokenizer import TOKENIZER_ID, tokenize_with_flags

log = logging.getLogger(__name__)

CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)
CLIP_STD = (0.26862954, 0.26130258, 0.27577711)
TARGET_NAMES = ("mask", "qua", "sin", "cos", "wid")
CACHE_VERSION = 4
SEMANTIC_STRIDE = 8  # the auxiliary category head reads the stride-8 backbone stage


# --------------------------------------------------------------------------------------------
# geometry
def letterbox_affine(height: int, width: int, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Forward (original -> letterboxed S x S) and inverse 2x3 affines."""
    scale = min(size / height, size / width)
    new_w, new_h = width * scale, height * scale
    bx, by = (size - new_w) / 2.0, (size - new_h) / 2.0
    src = np.float32([[0, 0], [width, 0], [0, height]])
    dst = np.float32([[bx, by], [new_w + bx, by], [bx, new_h + by]])
    fwd = cv2.getAffineTransform(src, dst).astype(np.float64)
    inv = cv2.invertAffineTransform(fwd).astype(np.float64)
    return fwd, inv


def output_affine(fwd: np.ndarray, stride: int = 4) -> np.ndarray:
    """Affine original pixel -> stride-``stride`` output cell coordinates (cell centres)."""
    off = (stride - 1) / 2.0
    m = fwd.copy()
    m[:, :] /= stride
    m[:, 2] -= off / stride
    return m


def letterbox_image(rgb: np.ndarray, fwd: np.ndarray, size: int,
                    out: np.ndarray | None = None) -> np.ndarray:
    """``rgb`` warped by ``fwd`` into a size x size uint8 image (into ``out`` when given, a
    reusable (size, size, 3) uint8 buffer)."""
    border = tuple(float(m * 255) for m in CLIP_MEAN)
    return cv2.warpAffine(rgb, fwd, (size, size), dst=out, flags=cv2.INTER_CUBIC,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=border)


def warp_map(m: np.ndarray, fwd: np.ndarray, size: int, out_size: int, border: float = 0.0,
             ) -> np.ndarray:
    """Float map (H, W) -> letterboxed (INTER_LINEAR) -> stride-4 grid (INTER_AREA), float32."""
    w = cv2.warpAffine(m.astype(np.float32), fwd, (size, size), flags=cv2.INTER_LINEAR,
                       borderMode=cv2.BORDER_CONSTANT, borderValue=float(border))
    if out_size != size:
        w = cv2.resize(w, (out_size, out_size), interpolation=cv2.INTER_AREA)
    return w


def unwarp_map(m: np.ndarray, out_aff: np.ndarray, shape: tuple[int, int],
               interp: int = cv2.INTER_LINEAR, border: float = 0.0) -> np.ndarray:
    """Output-grid map (h, w) -> original (H, W) pixels, given ``output_affine(fwd)``."""
    h, w = shape
    return cv2.warpAffine(np.asarray(m, np.float32), out_aff, (w, h),
                          flags=interp | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=float(border))


def normalize_batch(img_u8: torch.Tensor) -> torch.Tensor:
    """(B, S, S, 3) uint8 -> (B, 3, S, S) float, CLIP-normalised."""
    x = img_u8.permute(0, 3, 1, 2).float().div_(255.0)
    mean = torch.tensor(CLIP_MEAN, dtype=x.dtype, device=x.device).view(1, 3, 1, 1)
    std = torch.tensor(CLIP_STD, dtype=x.dtype, device=x.device).view(1, 3, 1, 1)
    return x.sub_(mean).div_(std)


def color_jitter(img_u8: torch.Tensor, generator: torch.Generator | None = None,
                 strength: float = 0.15) -> torch.Tensor:
    """Mild per-sample brightness / contrast jitter on (B, S, S, 3) uint8 (no hue shift, no flips:
    colour words and left/right relations must stay true). Returns float in [0, 255]."""
    x = img_u8.float()
    b = x.shape[0]
    g = generator
    bright = 1.0 + (torch.rand(b, 1, 1, 1, generator=g) * 2 - 1) * strength
    contrast = 1.0 + (torch.rand(b, 1, 1, 1, generator=g) * 2 - 1) * strength
    mean = x.mean(dim=(1, 2, 3), keepdim=True)
    x = (x - mean) * contrast + mean * bright
    return x.clamp_(0, 255)


# --------------------------------------------------------------------------------------------
# sample -> arrays
def grasp_target_maps(sample: dict) -> dict[str, np.ndarray]:
    """Original-resolution float maps qua/sin/cos/wid of a loader sample."""
    shape = sample["img"].shape[:2]
    rows = np.asarray(sample.get("grasp_rects", np.zeros((0, 6))), dtype=np.float64)
    if rows.size == 0:
        z = np.zeros(shape, np.float32)
        return {"qua": z, "sin": z, "cos": np.ones(shape, np.float32), "wid": z}
    gm = sample.get("grasp_masks") or {}
    if all(k in gm for k in ("qua", "sin", "cos", "wid")):
        return {k: np.asarray(gm[k], np.float32) for k in ("qua", "sin", "cos", "wid")}
    if all(k in gm for k in ("qua", "ang", "wid")):
        ang = np.asarray(gm["ang"], dtype=np.float64)
        if np.abs(ang).max() > np.pi / 2 + 1e-3:  # degrees (CROG stores int degrees)
            ang = np.radians(ang)
        return {"qua": np.asarray(gm["qua"], np.float32),
                "sin": np.sin(2 * ang).astype(np.float32),
                "cos": np.cos(2 * ang).astype(np.float32),
                "wid": np.asarray(gm["wid"], np.float32)}
    maps = G.draw_grasp_maps(G.ocid_rows_to_rects(rows), shape)
    return {k: maps[k] for k in ("qua", "sin", "cos", "wid")}


def preprocess_sample(sample: dict, size: int, stride: int = 4) -> dict:
    """One loader sample -> letterboxed uint8 image + uint8-quantised stride-4 targets."""
    img = np.asarray(sample["img"])
    h, w = img.shape[:2]
    fwd, inv = letterbox_affine(h, w, size)
    out = size // stride
    maps = {"mask": np.asarray(sample["mask"]).astype(np.float32)}
    maps.update(grasp_target_maps(sample))
    tgt = np.empty((len(TARGET_NAMES), out, out), np.uint8)
    for i, name in enumerate(TARGET_NAMES):
        border = 1.0 if name == "cos" else 0.0
        m = warp_map(maps[name], fwd, size, out, border)
        if name in ("sin", "cos"):
            m = (m + 1.0) * 0.5
        tgt[i] = np.clip(np.rint(m * 255.0), 0, 255).astype(np.uint8)
    return {"image": letterbox_image(img, fwd, size), "targets": tgt, "fwd": fwd, "inv": inv}


def semantic_grid(semantic: np.ndarray, fwd: np.ndarray, size: int,
                  stride: int = SEMANTIC_STRIDE) -> np.ndarray:
    """Category-id map (H, W) -> (S/stride, S/stride) uint8 sampled at the cell centres."""
    out = size // stride
    return cv2.warpAffine(np.ascontiguousarray(semantic, np.uint8), output_affine(fwd, stride),
                          (out, out),
                          flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                          borderValue=IGNORE_CLASS)


def dequantize_targets(t: torch.Tensor) -> dict[str, torch.Tensor]:
    """(B, 5, h, w) uint8 -> dict of (B, 1, h, w) float targets."""
    x = t.float().div_(255.0)
    out = {name: x[:, i : i + 1] for i, name in enumerate(TARGET_NAMES)}
    out["sin"] = out["sin"] * 2 - 1
    out["cos"] = out["cos"] * 2 - 1
    return out


# --------------------------------------------------------------------------------------------
class CROGTrainDataset(torch.utils.data.Dataset):
    """Pre-processed, in-memory view of an OCID-VLG-style dataset for one preset.

    ``base`` is any sequence of loader sample dicts (``OCIDVLGDataset`` or a list). Arrays:
    ``images`` (N_img, S, S, 3) uint8 shared by the expressions of a scene, ``targets``
    (N, 5, S/4, S/4) uint8, ``tokens`` (N, L) int64. With ``keep_eval=True`` the original-size
    mask (bit-packed), GT rectangles (radians), sentence, family and the affines are kept for
    evaluation. Items are dicts of tensors; ``collate`` stacks them.
    """

    def __init__(self, base, size: int, word_len: int, keep_eval: bool = False,
                 cache_file: str | Path | None = None, cache_key: str = "",
                 indices=None, progress: bool = False, stride: int = 4):
        self.size = int(size)
        self.word_len = int(word_len)
        self.stride = stride
        self.keep_eval = keep_eval
        self.cache_file = Path(cache_file) if cache_file else None
        key = json.dumps([CACHE_VERSION, cache_key, size, word_len, keep_eval, TOKENIZER_ID,
                          None if indices is None else list(map(int, indices))])
        self.key = hashlib.sha1(key.encode()).hexdigest()[:16]
        if self.cache_file is not None and self._load_cache():
            return
        self._build(base, indices, progress)
        if self.cache_file is not None:
            self._save_cache()

    # build / cache -------------------------------------------------------------------------
    def _build(self, base, indices, progress):
        idx = list(range(len(base))) if indices is None else [int(i) for i in indices]
        it = idx
        if progress:
            from tqdm import tqdm

            it = tqdm(idx, desc=f"preprocess {len(idx)} samples", unit="sample", leave=False)
        images, image_of, targets, sentences, families, scenes = [], [], [], [], [], []
        semantic, target_class, anchor_class, instances, target_instance = [], [], [], [], []
        scene_to_img: dict = {}
        masks, shapes, rects, affines = [], [], [], []
        for i in it:
            s = base[i]
            scene = str(s.get("scene_id", i))
            pre = preprocess_sample(s, self.size, self.stride)
            if scene not in scene_to_img:
                scene_to_img[scene] = len(images)
                images.append(pre["image"])
                semantic.append(semantic_grid(s["semantic"], pre["fwd"], self.size)
                                if "semantic" in s else None)
                instances.append(semantic_grid(s["instances"], pre["fwd"], self.size)
                                 if "instances" in s else None)
            image_of.append(scene_to_img[scene])
            target_class.append(int(s.get("target_class", IGNORE_CLASS)))
            anchor_class.append(int(s.get("anchor_class", IGNORE_CLASS)))
            target_instance.append(int(s.get("target_instance", IGNORE_CLASS)))
            targets.append(pre["targets"])
            sentences.append(str(s["sentence"]))
            families.append(str(s.get("family", "") or ""))
            scenes.append(scene)
            if self.keep_eval:
                m = np.asarray(s["mask"]).astype(bool)
                shapes.append(m.shape)
                masks.append(np.packbits(m.reshape(-1)))
                rows = np.asarray(s.get("grasp_rects", np.zeros((0, 6))), np.float64)
                rects.append(G.ocid_rows_to_rects(rows) if rows.size else np.zeros((0, 5)))
                affines.append(np.stack([pre["fwd"], pre["inv"]]))
        self.source_index = np.asarray(idx, np.int64)
        s_ = self.size
        self.images = np.stack(images) if images else np.zeros((0, s_, s_, 3), np.uint8)
        o = s_ // self.stride
        self.targets = np.stack(targets) if targets else np.zeros((0, 5, o, o), np.uint8)
        self.image_of = np.asarray(image_of, np.int64)
        g = s_ // SEMANTIC_STRIDE

        def grids(maps):
            return np.stack([m if m is not None else np.full((g, g), IGNORE_CLASS, np.uint8)
                             for m in maps]) if maps else np.zeros((0, g, g), np.uint8)

        self.semantic, self.instances = grids(semantic), grids(instances)
        self.target_class = np.asarray(target_class, np.int64)
        self.anchor_class = np.asarray(anchor_class, np.int64)
        self.target_instance = np.asarray(target_instance, np.int64)
        self.sentences, self.families, self.scenes = sentences, families, scenes
        toks, flags = tokenize_with_flags(sentences or [""], self.word_len, warn=False)
        self.tokens = toks.numpy()[: len(sentences)]
        self.truncated = np.asarray(flags[: len(sentences)], bool)
        if self.truncated.any():
            log.warning("%d of %d expressions longer than %d tokens were truncated",
                        int(self.truncated.sum()), len(sentences), self.word_len)
        if self.keep_eval:
            self.masks_packed, self.mask_shapes = masks, shapes
            self.gt_rects, self.affines = rects, affines

    def _save_cache(self):
        path = self.cache_file
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = dict(key=np.array(self.key), images=self.images, targets=self.targets,
                      image_of=self.image_of, tokens=self.tokens, truncated=self.truncated,
                      semantic=self.semantic, target_class=self.target_class,
                      anchor_class=self.anchor_class, instances=self.instances,
                      target_instance=self.target_instance,
                      source_index=self.source_index,
                      meta=np.array(json.dumps({"sentences": self.sentences,
                                                "families": self.families,
                                                "scenes": self.scenes})))
        if self.keep_eval:
            arrays["mask_shapes"] = np.asarray(self.mask_shapes, np.int64).reshape(-1, 2)
            arrays["mask_lens"] = np.asarray([len(m) for m in self.masks_packed], np.int64)
            arrays["masks_packed"] = (np.concatenate(self.masks_packed) if self.masks_packed
                                      else np.zeros(0, np.uint8))
            arrays["rect_lens"] = np.asarray([len(r) for r in self.gt_rects], np.int64)
            arrays["rects"] = (np.concatenate(self.gt_rects) if self.gt_rects
                               else np.zeros((0, 5)))
            arrays["affines"] = np.asarray(self.affines).reshape(-1, 2, 2, 3)
        tmp = path.with_name(path.name + f".{os.getpid()}.tmp.npz")
        np.savez(tmp, **arrays)
        os.replace(tmp, path)

    def _load_cache(self) -> bool:
        path = self.cache_file
        if not path.is_file():
            return False
        try:
            z = np.load(path, allow_pickle=False)
            if str(z["key"]) != self.key:
                return False
            self.images, self.targets = z["images"], z["targets"]
            self.image_of, self.tokens, self.truncated = z["image_of"], z["tokens"], z["truncated"]
            self.semantic, self.target_class = z["semantic"], z["target_class"]
            self.anchor_class = z["anchor_class"]
            self.instances, self.target_instance = z["instances"], z["target_instance"]
            self.source_index = z["source_index"]
            meta = json.loads(str(z["meta"]))
            self.sentences, self.families = meta["sentences"], meta["families"]
            self.scenes = meta["scenes"]
            if self.keep_eval:
                self.mask_shapes = [tuple(s) for s in z["mask_shapes"]]
                cuts = np.cumsum(z["mask_lens"])[:-1]
                self.masks_packed = np.split(z["masks_packed"], cuts)
                cuts = np.cumsum(z["rect_lens"])[:-1]
                self.gt_rects = np.split(z["rects"], cuts)
                self.affines = list(z["affines"])
        except (OSError, KeyError, ValueError) as err:
            log.warning("ignoring unreadable cache %s: %s", path, err)
            return False
        return True

    # access --------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.targets)

    def __getitem__(self, i: int) -> dict:
        return {
            "index": i,
            "image_id": int(self.image_of[i]),
            "image": torch.from_numpy(self.images[self.image_of[i]]),
            "tokens": torch.from_numpy(self.tokens[i]),
            "targets": torch.from_numpy(self.targets[i]),
            "semantic": torch.from_numpy(self.semantic[self.image_of[i]]),
            "target_class": int(self.target_class[i]),
            "anchor_class": int(self.anchor_class[i]),
            "instances": torch.from_numpy(self.instances[self.image_of[i]]),
            "target_instance": int(self.target_instance[i]),
            "sentence": self.sentences[i],
        }

    def gt_mask(self, i: int) -> np.ndarray:
        h, w = self.mask_shapes[i]
        return np.unpackbits(self.masks_packed[i], count=h * w).reshape(h, w).astype(bool)

    @staticmethod
    def collate(items: list[dict]) -> dict:
        """Stack items; an image shared by several expressions is stacked once and
        ``image_index`` (B,) maps each expression to its row of ``image``."""
        order: dict[int, int] = {}
        rows, semantic, instances = [], [], []
        for it in items:
            key = it.get("image_id", -1 - len(order))
            if key not in order:
                order[key] = len(rows)
                rows.append(it["image"])
                semantic.append(it["semantic"])
                instances.append(it["instances"])
            it_row = order[key]
            it["_row"] = it_row
        return {
            "index": torch.tensor([it["index"] for it in items], dtype=torch.long),
            "image": torch.stack(rows),
            "image_index": torch.tensor([it.pop("_row") for it in items], dtype=torch.long),
            "tokens": torch.stack([it["tokens"] for it in items]),
            "targets": torch.stack([it["targets"] for it in items]),
            "semantic": torch.stack(semantic),
            "target_class": torch.tensor([it["target_class"] for it in items], dtype=torch.long),
            "anchor_class": torch.tensor([it["anchor_class"] for it in items], dtype=torch.long),
            "instances": torch.stack(instances),
            "target_instance": torch.tensor([it["target_instance"] for it in items],
                                            dtype=torch.long),
            "sentence": [it.get("sentence", "") for it in items],
        }


class SceneBatchSampler(torch.utils.data.Sampler):
    """Batches of ``per_image`` expressions of the same image (``batch_size / per_image`` images
    per batch): the image encoder runs once per image, and each batch holds expressions that differ
    only in their text, so the loss can only drop through language grounding. Deterministic per
    (seed, epoch); sharded over ``world`` processes (equal batch counts)."""

    def __init__(self, image_of, batch_size: int, per_image: int = 2, seed: int = 0,
                 rank: int = 0, world: int = 1):
        if per_image < 1 or batch_size % per_image:
            raise ValueError("batch_size must be a multiple of per_image")
        self.image_of = np.asarray(image_of)
        self.batch_size, self.per_image = int(batch_size), int(per_image)
        self.seed, self.rank, self.world = int(seed), int(rank), int(world)
        self.epoch = 0
        self.groups = [np.flatnonzero(self.image_of == g) for g in np.unique(self.image_of)]
        n_chunks = sum(len(g) // per_image for g in self.groups)
        self._len = (n_chunks // (batch_size // per_image)) // world

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return self._len

    def __iter__(self):
        rng = np.random.default_rng([self.seed, self.epoch])
        chunks = []
        for g in self.groups:
            g = rng.permutation(g)
            k = len(g) // self.per_image
            chunks += [g[i * self.per_image : (i + 1) * self.per_image] for i in range(k)]
        chunks = [chunks[i] for i in rng.permutation(len(chunks))]
        per_batch = self.batch_size // self.per_image
        batches = [np.concatenate(chunks[i : i + per_batch]).tolist()
                   for i in range(0, len(chunks) - per_batch + 1, per_batch)]
        mine = batches[self.rank :: self.world][: self._len]
        return iter(mine)
