"""Stage timing of one request (perception: conversion, sync, names, preprocess, forward, selector,
decode, message build, publish), shared by the node, the predictor and the benchmarks.

Stages may nest (the decode step runs the selector): each stage is charged its own time only,
without the stages inside it, so the stages of one request add up to its total.
"""
from __future__ import annotations

import contextlib
import time


class StageTimer:
    """Wall-clock milliseconds per named stage of one request (``time.perf_counter``)."""

    def __init__(self):
        self.ms: dict[str, float] = {}
        self._children: list[float] = []  # per open stage: seconds spent in nested stages

    @contextlib.contextmanager
    def stage(self, name: str):
        t0 = time.perf_counter()
        self._children.append(0.0)
        try:
            yield
        finally:
            dt = time.perf_counter() - t0
            inner = self._children.pop()
            self.ms[name] = self.ms.get(name, 0.0) + (dt - inner) * 1e3
            if self._children:
                self._children[-1] += dt

    def add(self, name: str, ms: float) -> None:
        """Charge ``ms`` measured elsewhere (e.g. a queue wait) to ``name``."""
        self.ms[name] = self.ms.get(name, 0.0) + float(ms)

    @property
    def total_ms(self) -> float:
        return sum(self.ms.values())


def stage(timer: StageTimer | None, name: str):
    """``timer.stage(name)``, or a no-op context when there is no timer."""
    return contextlib.nullcontext() if timer is None else timer.stage(name)
