"""Perception as domain code: one instruction + one RGB-D frame -> a referring grasp answer.

The perception node only converts messages and calls `Perception.run`; every check a user can
trip over (empty text, size mismatch, nothing found) lives here and is tested without DDS.
"""
from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field

import numpy as np

from crog_ros.grasp_candidates import geometric_grasps
from crog_ros.timing import stage

log = logging.getLogger(__name__)

MAX_INSTRUCTION_CHARS = 200


class PerceptionError(ValueError):
    """The instruction cannot be answered; the message says why. ``matches``: for an
    ambiguous instruction, the masks of the objects that fit it (for the overlay)."""

    def __init__(self, message: str, matches: list | None = None):
        super().__init__(message)
        self.matches = matches or []


def clean_instruction(text: str, max_chars: int = MAX_INSTRUCTION_CHARS) -> tuple[str, bool]:
    """Collapsed whitespace; (text, False). Empty, whitespace-only or longer than
    ``max_chars`` -> PerceptionError: an instruction is never cut silently, the part cut off
    may be the part that names the object."""
    text = re.sub(r"\s+", " ", text or "").strip()
    if not text:
        raise PerceptionError("empty instruction")
    if len(text) > max_chars:
        raise PerceptionError(f"instruction too long: {len(text)} characters (at most "
                              f"{max_chars})")
    return text, False


def names_an_object(text: str, object_words) -> bool:
    """Whether a word of ``text`` names an object the model knows (its catalog's category
    names, everyday names and instance names; a plural counts); True without a word list."""
    if not object_words:
        return True
    known = set(object_words)
    return any(w in known or (w.endswith("s") and w[:-1] in known)
               for w in re.findall(r"[a-z]+", text.lower()))


@dataclass
class PerceptionResult:
    instruction: str
    mask: np.ndarray            # bool (H, W)
    grasps: np.ndarray          # (N, 6) [cx, cy, width, height, angle, quality], best first
    score: float                # grounding score in [0, 1]
    truncated: bool
    warnings: list[str] = field(default_factory=list)


def not_found_reason(pred, min_grounding_score: float, min_category_support: float,
                     category_check_below: float = 1.0) -> str:
    """Why a decoded answer (a Prediction, or the Decoded of model/predictor.py) does not
    count as finding the referred object; "" when it does. The category check applies to
    answers whose grounding score is under ``category_check_below``: a mask the network is
    sure of is kept even where the category head sees little of the named kind (it misses
    some small objects: models/README.md, "Asked for what is not there")."""
    if not pred.mask.any():
        return f"referred object not found (empty mask, grounding score {pred.score:.2f})"
    if pred.score < min_grounding_score:
        return (f"referred object not found (grounding score {pred.score:.2f} < "
                f"min_grounding_score {min_grounding_score:.2f})")
    support = pred.category_support
    if support is not None and support < min_category_support and \
            pred.score < category_check_below:
        return (f"referred object not found (what fits best is not read as the named kind of "
                f"object: category support {support:.2f} < min_category_support "
                f"{min_category_support:.2f}, grounding score {pred.score:.2f} < "
                f"category_check_below {category_check_below:.2f})")
    return ""


class Perception:
    def __init__(self, predictor, top_k: int = 5, min_grounding_score: float = 0.3,
                 max_chars: int = MAX_INSTRUCTION_CHARS, outline_grasps: bool = True,
                 min_category_support: float = 0.2, category_check_below: float = 0.7):
        self.predictor = predictor
        self.top_k = int(top_k)
        self.min_grounding_score = float(min_grounding_score)
        # asked for something that is not in view, the mask still lights what fits best; the
        # category head, which was taught every object's category, does not call it the
        # named one (models/README.md, "Asked for what is not there")
        self.min_category_support = float(min_category_support)
        self.category_check_below = float(category_check_below)
        self.max_chars = int(max_chars)
        # a found object whose grasp map has no peak over the quality threshold still has a
        # shape: grasp it across its outline (grasp_candidates.geometric_grasps) rather than
        # give up on an object the grounding is sure of
        self.outline_grasps = bool(outline_grasps)

    def run(self, rgb: np.ndarray, depth, text: str, timer=None) -> PerceptionResult:
        """``depth``: the registered depth image, its (H, W) shape (CROG reads colour only;
        depth is only checked for registration, so a caller need not convert it), or None.
        ``timer``: a crog_ros.timing.StageTimer the predictor charges its stages to."""
        instruction, cut = clean_instruction(text, self.max_chars)
        warnings = []
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise PerceptionError(
                f"colour image must be uint8 (H, W, 3), got {rgb.dtype} {rgb.shape}")
        dshape = None if depth is None else tuple(
            depth if isinstance(depth, tuple) else depth.shape)
        if dshape is not None and dshape != rgb.shape[:2]:
            raise PerceptionError(f"depth {dshape[1]}x{dshape[0]} does not match colour "
                                  f"{rgb.shape[1]}x{rgb.shape[0]}: register depth to colour")
        with stage(timer, "names"):
            readings = self.predictor.name_readings(instruction)
        object_words = getattr(self.predictor, "object_words", None)
        named = [r for r in readings if names_an_object(r.text, object_words)]
        if not named:
            raise PerceptionError(f"no known object word in {readings[0].text!r}: name the "
                                  f"object (e.g. 'the red mug')")
        timed = {} if timer is None else {"timer": timer}
        pred, k = self.predictor.predict_best(rgb, [r.text for r in named], top_k=self.top_k,
                                              **timed)
        warnings.extend(s.describe() for s in named[k].substitutions)
        if len(named) > 1:
            warnings.append(f"{len(named)} readings of the names tried against the image; "
                            f"kept {named[k].text!r}")
        truncated = cut or bool(pred.truncated)
        if truncated:
            raise PerceptionError(f"instruction too long for the model (more than "
                                  f"{self.predictor.cfg.model.word_len} tokens): say it shorter")
        reason = not_found_reason(pred, self.min_grounding_score, self.min_category_support,
                                  self.category_check_below)
        if reason:
            raise PerceptionError(reason)
        if pred.ambiguous:
            raise PerceptionError(f'ambiguous: {len(pred.matches)} objects match '
                                  f'"{instruction}"', matches=pred.matches)
        grasps = np.asarray(pred.grasps)[: self.top_k]
        if len(grasps) == 0 and self.outline_grasps:
            grasps = geometric_grasps(pred.mask, max_grasps=self.top_k)
            if len(grasps):
                warnings.append(f"no network grasp above the quality threshold: {len(grasps)} "
                                "grasps across the mask's outline instead (geometric)")
        if len(grasps) == 0:
            raise PerceptionError("no grasp above the quality threshold on the referred object"
                                  + (", and none across its outline" if self.outline_grasps
                                     else ""))
        return PerceptionResult(instruction=instruction, mask=pred.mask, grasps=grasps,
                                score=float(pred.score), truncated=truncated, warnings=warnings)
