"""CLIP byte-level BPE tokenizer (ids identical to OpenAI's ``clip/simple_tokenizer.py``).

Written from the published facts of the algorithm (reference §8), not copied:
- text cleaning: ``ftfy.fix_text`` -> ``html.unescape`` twice -> strip -> collapse whitespace
  -> lower;
- pre-tokenisation with the CLIP regex (needs the ``regex`` module for ``\\p{L}``/``\\p{N}``);
- each pre-token is UTF-8 encoded and mapped byte -> printable unicode (``bytes_to_unicode``), its
  last symbol gets the ``</w>`` end-of-word marker, and BPE merges are applied by rank;
- vocabulary = 256 byte symbols + the same with ``</w>`` + 48,894 merges + SOT + EOT = 49,408.

The merges file ``bpe_simple_vocab_16e6.txt.gz`` is taken from the ``openai-clip`` PyPI
distribution, located through importlib metadata *without importing* the ``clip`` package (whose
``__init__`` imports torchvision).
"""
from __future__ import annotations

import gzip
import html
import importlib.metadata
import importlib.util
import warnings
from functools import lru_cache
from pathlib import Path

import ftfy
import regex
import torch

SOT_TOKEN = "<|startoftext|>"
EOT_TOKEN = "<|endoftext|>"
SOT_ID = 49406
EOT_ID = 49407
VOCAB_SIZE = 49408
# Identifier stored in checkpoints: the tokenizer family + the SHA-256 of the merges file.
TOKENIZER_ID = "clip-bpe-16e6:924691ac288e54409236115652ad4aa250f48203de50a9e4722a6ecd48d6804a"
VOCAB_FILE = "bpe_simple_vocab_16e6.txt.gz"

_PATTERN = (
    r"""<\|startoftext\|>|<\|endoftext\|>|'s|'t|'re|'ve|'m|'ll|'d|[\p{L}]+|[\p{N}]|"""
    r"""[^\s\p{L}\p{N}]+"""
)


class TruncationWarning(UserWarning):
    """A text did not fit the context length and was cut (EOT kept as the last token)."""


def find_vocab_file() -> Path:
    """Path of ``bpe_simple_vocab_16e6.txt.gz`` shipped by the openai-clip distribution."""
    candidates: list[Path] = []
    try:
        spec = importlib.util.find_spec("clip")  # finds the package, does not execute it
    except (ImportError, ValueError):
        spec = None
    if spec is not None and spec.submodule_search_locations:
        candidates += [Path(p) / VOCAB_FILE for p in spec.submodule_search_locations]
    for dist in ("openai-clip", "clip-openai", "clip-anytorch"):
        try:
            files = importlib.metadata.files(dist) or []
        except importlib.metadata.PackageNotFoundError:
            continue
        candidates += [Path(f.locate()) for f in files if f.name == VOCAB_FILE]
    for path in candidates:
        if path.is_file():
            return path
    raise FileNotFoundError(
        f"{VOCAB_FILE} not found: install the 'openai-clip' package (it ships the CLIP BPE merges)"
    )


@lru_cache
def bytes_to_unicode() -> dict[int, str]:
    """Reversible map byte -> printable unicode char (printable Latin-1 bytes map to themselves)."""
    printable = (
        list(range(ord("!"), ord("~") + 1))
        + list(range(ord("¡"), ord("¬") + 1))
        + list(range(ord("®"), ord("ÿ") + 1))
    )
    byte_list = list(printable)
    codes = list(printable)
    extra = 0
    for b in range(256):
        if b not in printable:
            byte_list.append(b)
            codes.append(256 + extra)
            extra += 1
    return {b: chr(c) for b, c in zip(byte_list, codes, strict=True)}


def clean_text(text: str) -> str:
    text = ftfy.fix_text(text)
    text = html.unescape(html.unescape(text)).strip()
    text = regex.sub(r"\s+", " ", text).strip()
    return text.lower()


class ClipTokenizer:
    """Byte-level BPE with CLIP's merges. ``encode`` gives ids without SOT/EOT."""

    def __init__(self, vocab_path: str | Path | None = None):
        path = Path(vocab_path) if vocab_path is not None else find_vocab_file()
        with gzip.open(path, "rt", encoding="utf-8") as fh:
            lines = fh.read().split("\n")
        merges = [tuple(line.split()) for line in lines[1 : 49152 - 256 - 2 + 1]]
        byte_syms = list(bytes_to_unicode().values())
        vocab = byte_syms + [s + "</w>" for s in byte_syms] + ["".join(m) for m in merges]
        vocab += [SOT_TOKEN, EOT_TOKEN]
        if len(vocab) != VOCAB_SIZE:
            raise ValueError(f"{path}: unexpected vocabulary size {len(vocab)}")
        self.encoder = {tok: i for i, tok in enumerate(vocab)}
        self.decoder = {i: tok for tok, i in self.encoder.items()}
        self.ranks = {m: i for i, m in enumerate(merges)}
        self.byte_encoder = bytes_to_unicode()
        self.byte_decoder = {v: k for k, v in self.byte_encoder.items()}
        self.pattern = regex.compile(_PATTERN, regex.IGNORECASE)
        self._cache: dict[str, tuple[str, ...]] = {SOT_TOKEN: (SOT_TOKEN,), EOT_TOKEN: (EOT_TOKEN,)}
        self.sot_id = self.encoder[SOT_TOKEN]
        self.eot_id = self.encoder[EOT_TOKEN]

    def bpe(self, token: str) -> tuple[str, ...]:
        cached = self._cache.get(token)
        if cached is not None:
            return cached
        word = list(token[:-1]) + [token[-1] + "</w>"]
        while len(word) > 1:
            best_rank, best = None, None
            for pair in zip(word[:-1], word[1:], strict=True):
                rank = self.ranks.get(pair)
                if rank is not None and (best_rank is None or rank < best_rank):
                    best_rank, best = rank, pair
            if best is None:
                break
            first, second = best
            merged: list[str] = []
            i = 0
            while i < len(word):
                if i < len(word) - 1 and word[i] == first and word[i + 1] == second:
                    merged.append(first + second)
                    i += 2
                else:
                    merged.append(word[i])
                    i += 1
            word = merged
        out = tuple(word)
        if len(self._cache) < 100_000:
            self._cache[token] = out
        return out

    def encode(self, text: str) -> list[int]:
        ids: list[int] = []
        for piece in self.pattern.findall(clean_text(text)):
            mapped = "".join(self.byte_encoder[b] for b in piece.encode("utf-8"))
            ids.extend(self.encoder[t] for t in self.bpe(mapped))
        return ids

    def decode(self, ids) -> str:
        text = "".join(self.decoder[int(i)] for i in ids)
        raw = bytearray(self.byte_decoder[c] for c in text)
        return raw.decode("utf-8", errors="replace").replace("</w>", " ")


@lru_cache(maxsize=1)
def get_tokenizer() -> ClipTokenizer:
    return ClipTokenizer()


def tokenize_with_flags(
    texts: str | list[str], context_length: int = 77, truncate: bool = True, warn: bool = True
) -> tuple[torch.Tensor, list[bool]]:
    """Like :func:`tokenize`, also returning one ``truncated`` flag per text."""
    if isinstance(texts, str):
        texts = [texts]
    if context_length < 2:
        raise ValueError("context_length must be >= 2 (SOT + EOT)")
    tok = get_tokenizer()
    out = torch.zeros(len(texts), context_length, dtype=torch.long)
    flags: list[bool] = []
    for row, text in enumerate(texts):
        ids = [tok.sot_id, *tok.encode(text), tok.eot_id]
        cut = len(ids) > context_length
        if cut:
            if not truncate:
                raise RuntimeError(
                    f"input {text!r} is too long for context length {context_length}"
                )
            ids = ids[:context_length]
            ids[-1] = tok.eot_id
            if warn:
                warnings.warn(
                    f"text truncated to {context_length} tokens (EOT kept): {text!r}",
                    TruncationWarning,
                    stacklevel=3,
                )
        out[row, : len(ids)] = torch.tensor(ids, dtype=torch.long)
        flags.append(cut)
    return out, flags


def tokenize(
    texts: str | list[str], context_length: int = 77, truncate: bool = True
) -> torch.Tensor:
    """[SOT] + BPE(text) + [EOT], zero-padded to ``context_length`` -> LongTensor (N, L).

    Over-long texts are cut with EOT kept as the last token and a :class:`TruncationWarning`
    (``truncate=False`` raises RuntimeError instead, like OpenAI's ``clip.tokenize``).
    """
    return tokenize_with_flags(texts, context_length, truncate)[0]
