"""Perception as domain code: one instruction + one RGB-D frame -> a referring grasp answer.

The perception node only converts messages and calls `Perception.run`; every check a user can
trip over (empty text, size mismatch, nothing found) lives here and is tested without DDS.
"""
from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field

import numpy as np

log = logging.getLogger(__name__)

MAX_INSTRUCTION_CHARS = 256


class PerceptionError(ValueError):
    """The instruction cannot be answered; the message says why."""


def clean_instruction(text: str, max_chars: int = MAX_INSTRUCTION_CHARS) -> tuple[str, bool]:
    """Collapsed whitespace, at most max_chars; (text, truncated). Empty -> PerceptionError."""
    text = re.sub(r"\s+", " ", text or "").strip()
    if not text:
        raise PerceptionError("empty instruction")
    if len(text) > max_chars:
        return text[:max_chars].rsplit(" ", 1)[0] or text[:max_chars], True
    return text, False


@dataclass
class PerceptionResult:
    instruction: str
    mask: np.ndarray            # bool (H, W)
    grasps: np.ndarray          # (N, 6) [cx, cy, width, height, angle, quality], best first
    score: float                # grounding score in [0, 1]
    truncated: bool
    warnings: list[str] = field(default_factory=list)


class Perception:
    def __init__(self, predictor, top_k: int = 5, min_grounding_score: float = 0.3,
                 max_chars: int = MAX_INSTRUCTION_CHARS):
        self.predictor = predictor
        self.top_k = int(top_k)
        self.min_grounding_score = float(min_grounding_score)
        self.max_chars = int(max_chars)

    def run(self, rgb: np.ndarray, depth: np.ndarray | None, text: str) -> PerceptionResult:
        instruction, cut = clean_instruction(text, self.max_chars)
        warnings = []
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise PerceptionError(
                f"colour image must be uint8 (H, W, 3), got {rgb.dtype} {rgb.shape}")
        if depth is not None and depth.shape != rgb.shape[:2]:
            raise PerceptionError(f"depth {depth.shape[1]}x{depth.shape[0]} does not match colour "
                                  f"{rgb.shape[1]}x{rgb.shape[0]}: register depth to colour")
        pred = self.predictor.predict(rgb, instruction, top_k=self.top_k)
        truncated = cut or bool(pred.truncated)
        if truncated:
            warnings.append("instruction truncated to what the model reads")
        if not pred.mask.any():
            raise PerceptionError(f"referred object not found (empty mask, grounding score "
                                  f"{pred.score:.2f})")
        if pred.score < self.min_grounding_score:
            raise PerceptionError(f"referred object not found (grounding score {pred.score:.2f} "
                                  f"< min_grounding_score {self.min_grounding_score:.2f})")
        if len(pred.grasps) == 0:
            raise PerceptionError("no grasp above the quality threshold on the referred object")
        return PerceptionResult(instruction=instruction, mask=pred.mask,
                                grasps=np.asarray(pred.grasps)[: self.top_k],
                                score=float(pred.score), truncated=truncated, warnings=warnings)
