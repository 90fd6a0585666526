"""Tiny synthetic loader-style samples (coloured boxes on a grey table) for tests and benchmarks.

Each sample is a dict shaped like ``OCIDVLGDataset`` items (``img, depth, mask, sentence, family,
scene_id, grasp_rects (M,6) [cx, cy, w, h, angle_deg, target_idx], grasp_masks``); the target is
named by its colour, so even a tiny model can learn it.
"""
from __future__ import annotations

import numpy as np

from crog_ros import grasp as G

COLORS = {"red": (220, 30, 30), "green": (30, 180, 40), "blue": (30, 60, 220),
          "yellow": (230, 210, 30)}


def fake_samples(n: int = 8, shape=(96, 128), seed: int = 0, with_maps: bool = True,
                 per_scene: int = 2) -> list[dict]:
    rng = np.random.default_rng(seed)
    h, w = shape
    out = []
    names = list(COLORS)
    scene = None
    for i in range(n):
        if i % per_scene == 0:
            img = np.full((h, w, 3), 120, np.uint8)
            inst = np.zeros((h, w), np.uint8)
            boxes = []
            k = len(names)
            cols = rng.permutation(k)
            for j in range(3):
                bw, bh = int(rng.integers(w // 8, w // 4)), int(rng.integers(h // 8, h // 4))
                x0 = int(j * w / 3 + rng.integers(2, max(3, w // 3 - bw - 2)))
                y0 = int(rng.integers(2, h - bh - 2))
                img[y0 : y0 + bh, x0 : x0 + bw] = COLORS[names[cols[j]]]
                inst[y0 : y0 + bh, x0 : x0 + bw] = j + 1
                boxes.append((x0, y0, bw, bh, names[cols[j]]))
            scene = (img, inst, boxes, f"scene_{i // per_scene:04d}")
        img, inst, boxes, sid = scene
        t = int(rng.integers(0, len(boxes)))
        x0, y0, bw, bh, color = boxes[t]
        mask = inst == t + 1
        cx, cy = x0 + bw / 2, y0 + bh / 2
        rects = np.array([[cx, cy, bw * 1.2, max(bh / 3, 3), 0.0],
                          [cx, cy, bh * 1.2, max(bw / 3, 3), np.pi / 2]])
        rows = G.rects_to_ocid_rows(rects, t + 1)
        sample = {
            "img": img, "depth": np.ones((h, w), np.float32), "mask": mask,
            "sentence": f"pick the {color} box", "target": f"box_{t + 1}", "target_idx": t + 1,
            "objID": t + 1, "bbox": np.array([x0, y0, x0 + bw, y0 + bh], np.int16),
            "sent_id": i, "scene_id": sid, "family": ["name", "attribute"][i % 2],
            "grasps": G.rects_to_corners(rects), "grasp_rects": rows,
        }
        if with_maps:
            m = G.draw_grasp_maps(rects, (h, w))
            sample["grasp_masks"] = {k: m[k] for k in ("pos", "qua", "ang", "wid")}
        out.append(sample)
    return out


def write_fake_ocid(root, counts=None, shape=(96, 128), seed: int = 0, version: str = "multiple"):
    """Write fake samples as an OCID-VLG-format folder (for tests of the CLIs and DDP)."""
    from pathlib import Path

    from crog_ros.data import ocid

    root = Path(root)
    counts = counts or {"train": 8, "val": 4, "test": 4}
    qid = 0
    for k, (split, n) in enumerate(counts.items()):
        items = []
        for s in fake_samples(n, shape, seed=seed + 17 * k):
            seq, im = f"fake/{split}/{s['scene_id']}", "img.png"
            inst = np.zeros(shape, np.uint8)
            inst[s["mask"]] = s["objID"]
            ocid.write_images(root, seq, im, s["img"], s["depth"], inst)
            x0, y0, x1, y1 = (int(v) for v in s["bbox"])
            items.append({"image_filename": f"{seq},{im}", "question": s["sentence"],
                          "question_index": qid, "answer": int(s["objID"]),
                          "target": s["target"], "box": [x0, y0, x1 - x0, y1 - y0],
                          "grasps": s["grasps"].round(2).tolist(), "program": [],
                          "family": s["family"]})
            qid += 1
        ocid.write_expressions(root, version, split, items)
    subnames = {"background": 0, "box_1": 1, "box_2": 2, "box_3": 3, "unknown": 4}
    (root / "OCID_sub_class_dict.py").write_text(
        f"cnames = {{'background': '0', 'box': '1', 'unknown': '2'}}\n"
        f"subnames = {subnames!r}\ninstance_to_class = {{0: 0, 1: 1, 2: 1, 3: 1, 4: 2}}\n")
    return root
