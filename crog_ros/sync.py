"""Time-stamped frame buffers and approximate-time pairing of colour and depth frames
(message_filters is not installable here).

``FrameBuffer`` keeps the last few frames of one stream and finds the one nearest a stamp;
``ApproxTimeSync`` pairs the newest colour frame with a depth frame within ``tolerance`` s.
"""
from __future__ import annotations

import os
from collections import deque
from dataclasses import dataclass
from typing import Any

# frames this far from the node's clock were stamped by another clock (simulation time from
# 0 against wall time since 1970), not delayed
OTHER_CLOCK_S = 1e5


def lost_frames_hint() -> str:
    """Why no colour/depth pair may be found: frames lost in transport or streams not stamped
    together. Without a Fast DDS profile set, most best-effort camera-sized messages are dropped
    on one host; the project's profile (crog_ros.dds) is named then."""
    from crog_ros.dds import PROFILE_VARS, fastdds_profile

    hint = ". Frames are being lost, or colour and depth are not stamped together"
    if not any(os.environ.get(v) for v in PROFILE_VARS):
        hint += (f". No Fast DDS profile is set, and without one most best-effort camera-sized "
                 f"messages are dropped on one host: export FASTRTPS_DEFAULT_PROFILES_FILE="
                 f"{fastdds_profile()} for every node (README, \"Running the nodes yourself\")")
    return hint


def clock_hint(now: float, stamp: float) -> str:
    """What to do when a frame's ``stamp`` is ``OTHER_CLOCK_S`` or more from ``now``; ""
    otherwise."""
    if abs(now - stamp) < OTHER_CLOCK_S:
        return ""
    return (f": its stamp (t = {stamp:.2f} s) and this node's clock (t = {now:.2f} s) are not "
            "the same clock. With the simulated arm node, which stamps in simulation time and "
            "publishes /clock, run this node with use_sim_time:=true; with a real camera, "
            "leave use_sim_time false")


@dataclass(frozen=True)
class Frame:
    stamp: float  # seconds
    data: Any


class NoFrameError(LookupError):
    """No usable frame (or colour/depth pair): why, in words a user can act on."""


class FrameBuffer:
    """The last ``history`` frames of one stream."""

    def __init__(self, what: str, history: int = 8):
        if history < 1:
            raise ValueError("frame history must be >= 1")
        self.what = what
        self._frames: deque[Frame] = deque(maxlen=history)

    def add(self, stamp: float, data: Any) -> None:
        self._frames.append(Frame(stamp, data))

    def __len__(self) -> int:
        return len(self._frames)

    def frames(self) -> list[Frame]:
        return list(self._frames)  # a copy: callbacks may append meanwhile

    def nearest(self, stamp: float, tolerance: float) -> Frame:
        """The frame nearest ``stamp`` (the newest of equally near ones: a scene reset in a
        paused simulation sends a new frame with the old stamp); NoFrameError if none is
        within ``tolerance`` s."""
        frames = self.frames()
        if not frames:
            raise NoFrameError(f"no {self.what} received yet")
        best = min(reversed(frames), key=lambda f: abs(f.stamp - stamp))
        if abs(best.stamp - stamp) > tolerance:
            raise NoFrameError(f"no {self.what} within {tolerance:.2f} s of t={stamp:.3f} "
                               f"(nearest of {len(frames)} is {best.stamp:.3f})")
        return best


class ApproxTimeSync:
    def __init__(self, tolerance: float = 0.02, history: int = 8):
        if tolerance < 0:
            raise ValueError("sync tolerance must be >= 0")
        self.tolerance = tolerance
        self.color = FrameBuffer("colour frame", history)
        self.depth = FrameBuffer("depth frame", history)

    def add_color(self, stamp: float, data: Any) -> None:
        self.color.add(stamp, data)

    def add_depth(self, stamp: float, data: Any) -> None:
        self.depth.add(stamp, data)

    def latest_pair(self, now: float | None = None,
                    max_age: float | None = None) -> tuple[Frame, Frame]:
        """Newest (colour, depth) pair within tolerance, not older than max_age (if given)."""
        colors, depths = self.color.frames(), self.depth.frames()
        if not colors:
            raise NoFrameError("no colour frame received yet")
        if not depths:
            raise NoFrameError("no depth frame received yet")
        for color in sorted(colors, key=lambda f: f.stamp, reverse=True):
            depth = min(depths, key=lambda f: abs(f.stamp - color.stamp))
            if abs(depth.stamp - color.stamp) <= self.tolerance:
                if now is not None and max_age is not None and now - color.stamp > max_age:
                    raise NoFrameError(
                        f"newest colour/depth pair is {now - color.stamp:.2f} s old "
                        f"(max_frame_age {max_age:.2f} s){clock_hint(now, color.stamp)}")
                return color, depth
        gap = min(abs(c.stamp - d.stamp) for c in colors for d in depths)
        raise NoFrameError(f"no colour/depth pair within {self.tolerance * 1e3:.0f} ms "
                           f"(closest stamps differ by {gap * 1e3:.0f} ms){lost_frames_hint()}")
