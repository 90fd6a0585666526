"""A pretrained language prior for the network's sentence vector (``model.language_prior``).

The network's own text encoder starts from random weights and knows only the words of its
training sentences. This add-on gives it, beside them, what a frozen general-purpose sentence
encoder (all-MiniLM-L6-v2, model/sentence_encoder.py) makes of the whole instruction: a
384-wide unit vector, projected to the network's sentence width and added to its sentence
state. The projection starts at zero, so training begins from the network without the prior.
The encoder itself is never trained; a sentence's vector is computed once per process and
cached (sentence_encoder.SentenceVectors, which the name resolver uses too).
"""
from __future__ import annotations

from functools import lru_cache

import torch
from torch import nn

from .sentence_encoder import SentenceVectors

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


@lru_cache(maxsize=1)
def shared_vectors() -> SentenceVectors:
    """One cache per process (training, its validation and ``crog evaluate`` share it)."""
    return SentenceVectors()


def prior_for(model, sentences, device="cpu", vectors: SentenceVectors | None = None,
              ) -> torch.Tensor | None:
    """The (B, 384) sentence vectors a network needs, on ``device`` (None for a network
    without the prior). ``vectors``: the cache to read (default: the process's shared one)."""
    model = getattr(model, "module", model)
    if getattr(model, "prior", None) is None:
        return None
    vectors = shared_vectors() if vectors is None else vectors
    return torch.from_numpy(vectors(sentences)).to(device)
