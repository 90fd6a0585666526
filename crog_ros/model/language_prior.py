"""A pretrained language prior for the network's sentence vector (``model.language_prior``).

The network's own text encoder starts from random weights and knows only the words of its
training sentences. This add-on gives it, beside them, what a frozen general-purpose sentence
encoder (all-MiniLM-L6-v2, model/sentence_encoder.py) makes of the whole instruction: a
384-wide unit vector, projected to the network's sentence width and added to its sentence
state. The projection starts at zero, so training begins from the network without the prior.
The encoder itself is never trained; a sentence's vector is computed once per process and
cached.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
import torch
from torch import nn

PRIOR_DIM = 384  # all-MiniLM-L6-v2's sentence width


class LanguagePrior(nn.Module):
    """state (B, D) + W v (B, 384): zero at init."""

    def __init__(self, state_dim: int, prior_dim: int = PRIOR_DIM):
        super().__init__()
        self.proj = nn.Linear(prior_dim, state_dim)
        nn.init.zeros_(self.proj.weight)
        nn.init.zeros_(self.proj.bias)

    def forward(self, state: torch.Tensor, vectors: torch.Tensor | None) -> torch.Tensor:
        if vectors is None:
            raise ValueError("this network has a language prior (model.language_prior): pass "
                             "the instructions' sentence vectors (language_prior."
                             "prior_for)")
        return state + self.proj(vectors.to(state.dtype))


class SentenceVectors:
    """The frozen encoder's vectors of sentences, each computed once (batched, cached)."""

    def __init__(self, encoder=None, batch_size: int = 64):
        self._encoder = encoder
        self.batch_size = batch_size
        self._cache: dict[str, np.ndarray] = {}

    @property
    def encoder(self):
        if self._encoder is None:
            from .sentence_encoder import shared_encoder

            self._encoder = shared_encoder()
        return self._encoder

    def warm(self, sentences, progress: bool = False) -> None:
        """Encode every sentence not yet cached, in batches of similar length."""
        todo = sorted({s for s in sentences if s not in self._cache}, key=len)
        batches = [todo[i : i + self.batch_size] for i in range(0, len(todo), self.batch_size)]
        if progress and batches:
            from tqdm import tqdm

            batches = tqdm(batches, desc=f"language prior: {len(todo)} sentences",
                           unit="batch", leave=False)
        with torch.inference_mode():
            for chunk in batches:
                for s, v in zip(chunk, self.encoder.encode(chunk), strict=True):
                    self._cache[s] = v.astype(np.float32)

    def __call__(self, sentences) -> torch.Tensor:
        """(B, 384) float32 for a list of sentences."""
        sentences = list(sentences)
        self.warm(sentences)
        return torch.from_numpy(np.stack([self._cache[s] for s in sentences]))


@lru_cache(maxsize=1)
def shared_vectors() -> SentenceVectors:
    """One cache per process (training, its validation and ``crog evaluate`` share it)."""
    return SentenceVectors()


def prior_for(model, sentences) -> torch.Tensor | None:
    """The sentence vectors a network needs (None for a network without the prior)."""
    model = getattr(model, "module", model)
    return shared_vectors()(sentences) if getattr(model, "prior", None) is not None else None
