"""Approximate-time pairing of colour and depth frames (message_filters is not installable here).

Frames are kept per stream in short stamp-ordered buffers; a pair is the newest colour frame with
a depth frame within `tolerance` seconds of it.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Frame:
    stamp: float  # seconds
    data: Any


class NoFrameError(LookupError):
    """No usable colour/depth pair: why, in words a user can act on."""


class ApproxTimeSync:
    def __init__(self, tolerance: float = 0.02, history: int = 8):
        if tolerance < 0:
            raise ValueError("sync tolerance must be >= 0")
        self.tolerance = tolerance
        self._color: deque[Frame] = deque(maxlen=history)
        self._depth: deque[Frame] = deque(maxlen=history)

    def add_color(self, stamp: float, data: Any) -> None:
        self._color.append(Frame(stamp, data))

    def add_depth(self, stamp: float, data: Any) -> None:
        self._depth.append(Frame(stamp, data))

    def latest_pair(self, now: float | None = None,
                    max_age: float | None = None) -> tuple[Frame, Frame]:
        """Newest (colour, depth) pair within tolerance, not older than max_age (if given)."""
        if not self._color:
            raise NoFrameError("no colour frame received yet")
        if not self._depth:
            raise NoFrameError("no depth frame received yet")
        for color in sorted(self._color, key=lambda f: f.stamp, reverse=True):
            depth = min(self._depth, key=lambda f: abs(f.stamp - color.stamp))
            if abs(depth.stamp - color.stamp) <= self.tolerance:
                if now is not None and max_age is not None and now - color.stamp > max_age:
                    raise NoFrameError(
                        f"newest colour/depth pair is {now - color.stamp:.2f} s old "
                        f"(max_frame_age {max_age:.2f} s)")
                return color, depth
        gap = min(abs(c.stamp - d.stamp) for c in self._color for d in self._depth)
        raise NoFrameError(f"no colour/depth pair within {self.tolerance * 1e3:.0f} ms "
                           f"(closest stamps differ by {gap * 1e3:.0f} ms)")
