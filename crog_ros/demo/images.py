"""Images a person can look at: annotated per-trial overlays and the animated GIF of a pick."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

OK_COLOR = (40, 170, 40)  # RGB
FAIL_COLOR = (200, 40, 40)


def annotate(rgb: np.ndarray, lines: list[str], ok: bool) -> np.ndarray:
    """Copy of `rgb` with a coloured banner of text lines along the bottom edge."""
    img = np.ascontiguousarray(np.asarray(rgb, dtype=np.uint8).copy())
    h, w = img.shape[:2]
    scale = max(0.4, w / 1280)
    step = int(22 * scale / 0.5)
    band = step * len(lines) + 8
    y0 = max(0, h - band)
    color = np.array(OK_COLOR if ok else FAIL_COLOR, dtype=np.float32)
    img[y0:] = (0.35 * img[y0:].astype(np.float32) + 0.65 * color).astype(np.uint8)
    for i, text in enumerate(lines):
        org = (6, y0 + step * (i + 1) - 4)
        cv2.putText(img, text[:110], org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1,
                    cv2.LINE_AA)
    return img


def write_png(path: Path, rgb: np.ndarray) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write {path}")
    return path


def write_gif(path: Path, frames: list[np.ndarray], frame_ms: int = 150,
              hold_last_ms: int = 1500) -> Path:
    """Animated GIF (loops forever) of RGB frames; the last frame is held a little longer."""
    from PIL import Image

    if not frames:
        raise ValueError("no frames for the GIF")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)).convert(
        "P", palette=Image.Palette.ADAPTIVE, colors=128) for f in frames]
    durations = [frame_ms] * len(images)
    durations[-1] = max(frame_ms, hold_last_ms)
    images[0].save(path, save_all=True, append_images=images[1:], duration=durations, loop=0,
                   optimize=True, disposal=1)
    return path
