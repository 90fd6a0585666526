"""The training vocabulary and the unknown-word token.

A network trained from random initialisation has trained embedding rows only for the tokens its
training expressions contain; every other row of the 49,408-token table is still random, and one
such token ("could you ...") can erase an answer. So the checkpoint records the token ids seen in
training (:class:`Vocabulary`), every other token is mapped to one reserved token, ``UNK_ID``,
before the network and the object selector read a text, and training teaches that token with
word dropout (known words replaced by it) and insertion (it appears where fillers would):
:func:`augment_tokens`. A run of unknown tokens (one unseen word is often several BPE pieces)
becomes a single ``UNK_ID``.

Known means known *as a word*: the vocabulary also records every whole word (its run of BPE
pieces up to the word-final ``</w>`` piece) seen in training, and a word never seen whole is
unknown even when each of its pieces was seen inside another word. Otherwise a filler can carry
a meaning: "um" is the BPE piece that ends "capsicum", and inserted into an instruction it sent
the network looking for a bell pepper (test-split mIoU 62.8 -> 35.1 with "um" as the only
filler; model card).
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
import torch

from .tokenizer import EOT_ID, SOT_ID, get_tokenizer

UNK_ID = 49405
"""Reserved for "a word outside the training vocabulary": the last BPE merge ("jekyll</w>"),
a token the generator never writes."""
SPECIAL = (0, SOT_ID, EOT_ID)


class Vocabulary:
    """Token ids and whole words (tuples of ids) seen in training. ``words=None`` (a checkpoint
    that recorded only ids) judges each token on its own."""

    def __init__(self, ids, words=None):
        known = {int(i) for i in ids} | {SOT_ID, EOT_ID, UNK_ID}
        known.discard(0)
        self.ids = np.array(sorted(known), np.int64)
        self._lookup = torch.zeros(max(self.ids.max() + 1, UNK_ID + 1), dtype=torch.bool)
        self._lookup[torch.from_numpy(self.ids)] = True
        self.words = None if words is None else {tuple(int(i) for i in w) for w in words}

    @classmethod
    def from_tokens(cls, tokens) -> Vocabulary:
        """All non-padding ids, and all whole words, in an (N, L) token array."""
        arr = np.asarray(tokens)
        words = {w for row in arr.tolist() for w in split_words(row) if w[0] not in SPECIAL}
        return cls(np.unique(arr[arr != 0]), words)

    def to_list(self) -> list[int]:
        return [int(i) for i in self.ids]

    def words_list(self) -> list[list[int]] | None:
        return None if self.words is None else [list(w) for w in sorted(self.words)]

    def __len__(self) -> int:
        return len(self.ids)

    def known(self, tokens: torch.Tensor) -> torch.Tensor:
        """Per token: known as a token (padding counts as known)."""
        inside = tokens < len(self._lookup)
        return (tokens == 0) | (inside & self._lookup[tokens.clamp(0, len(self._lookup) - 1)])

    def known_words(self, tokens: torch.Tensor) -> torch.Tensor:
        """Per token: part of a word known as a whole (without recorded words: ``known``).
        Rows are packed, padding only at the end, as tokenize and collapse_unknown write them."""
        if self.words is None:
            return self.known(tokens)
        out = torch.ones(tokens.shape, dtype=torch.bool)
        for r, row in enumerate(tokens.tolist()):
            i = 0
            for word in split_words(row):
                if word[0] not in SPECIAL and word not in self.words:
                    out[r, i : i + len(word)] = False
                i += len(word)
        return out

    def map(self, tokens: torch.Tensor) -> torch.Tensor:
        """(N, L) ids -> the same with every unknown word replaced by UNK_ID, runs collapsed."""
        mapped = torch.where(self.known_words(tokens), tokens, torch.full_like(tokens, UNK_ID))
        return collapse_unknown(mapped)

    def knows(self, text: str) -> bool:
        """Every word of ``text`` is known, as ``map`` judges words."""
        ids = get_tokenizer().encode(text)
        if not ids:
            return True
        return bool(self.known_words(torch.tensor([ids])).all())

    def unknown_words(self, tokens: torch.Tensor) -> int:
        """How many unknown runs ``map`` will replace (for logs and tests)."""
        unk = ~self.known_words(tokens)
        starts = unk & ~torch.nn.functional.pad(unk, (1, 0))[:, :-1]
        return int(starts.sum())


@lru_cache(maxsize=1)
def _word_final() -> np.ndarray:
    """(vocab,) bool: the BPE piece ends a word (``</w>``; SOT / EOT count as their own word)."""
    tok = get_tokenizer()
    out = np.zeros(len(tok.decoder), bool)
    for i, piece in tok.decoder.items():
        out[i] = piece.endswith("</w>")
    out[[SOT_ID, EOT_ID]] = True
    return out


def split_words(row: list[int]) -> list[tuple[int, ...]]:
    """A row of token ids (padding 0 dropped) as words: runs of pieces up to a word-final one;
    a special id is a word of its own, and pieces cut off by truncation end a word too."""
    final = _word_final()
    words, cur = [], []
    for t in row:
        if t == 0:
            continue
        if t in SPECIAL or t == UNK_ID:
            if cur:
                words.append(tuple(cur))
                cur = []
            words.append((t,))
            continue
        cur.append(t)
        if t >= len(final) or final[t]:
            words.append(tuple(cur))
            cur = []
    if cur:
        words.append(tuple(cur))
    return words


def collapse_unknown(tokens: torch.Tensor) -> torch.Tensor:
    """Merge runs of UNK_ID into one and re-pack each row (padding 0 at the end)."""
    if not bool((tokens == UNK_ID).any()):
        return tokens
    out = torch.zeros_like(tokens)
    for r, row in enumerate(tokens.tolist()):
        kept = [t for i, t in enumerate(row) if t != 0 and not (
            t == UNK_ID and i > 0 and row[i - 1] == UNK_ID)]
        out[r, : len(kept)] = torch.tensor(kept, dtype=tokens.dtype)
    return out


def augment_tokens(tokens: torch.Tensor, gen: torch.Generator, dropout: float,
                   insert: float) -> torch.Tensor:
    """Training-time text augmentation (seeded by ``gen``): each word token becomes UNK_ID with
    probability ``dropout``; with probability ``insert`` per expression one UNK_ID is inserted at
    a random position after SOT (where the row has room). Runs are collapsed as at inference."""
    if dropout <= 0 and insert <= 0:
        return tokens
    n, length = tokens.shape
    word = ~torch.isin(tokens, torch.tensor(SPECIAL, dtype=tokens.dtype))
    drop = (torch.rand(tokens.shape, generator=gen) < dropout) & word
    out = torch.where(drop, torch.full_like(tokens, UNK_ID), tokens)
    do_insert = torch.rand(n, generator=gen) < insert
    where = torch.rand(n, generator=gen)
    if bool(do_insert.any()):
        rows = out.tolist()
        for r in torch.nonzero(do_insert).flatten().tolist():
            row = [t for t in rows[r] if t != 0]
            if len(row) >= length or len(row) < 2:
                continue
            pos = 1 + int(where[r] * (len(row) - 1))  # between SOT and EOT, EOT excluded
            row.insert(pos, UNK_ID)
            rows[r] = row + [0] * (length - len(row))
        out = torch.tensor(rows, dtype=tokens.dtype)
    return collapse_unknown(out)
