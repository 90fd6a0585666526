"""The parts of a relation instruction, read from its words: what to pick and how it lies.

"could you hand me the mug that's left of the bowl, thanks" ->
``Relation(target="could you hand me the mug", kind="left")``.

The object selector (model/selector.py) uses both halves. The target phrase alone ("... the
mug") is a name instruction, the family the network reads best: its mask lights every mug,
including the one the whole sentence missed, so its parts join the selector's candidates. The
relation's kind gives the direction in which the target must lie from the anchor the network's
anchor head found, which the selector gets as explicit features instead of having to learn the
link between the word "left" and a sign of a coordinate.

The split is made at the first relation phrase (the generator's own, ``RELATION_PHRASES``, and
a few more people use) or relative clause ("that is", "which is") that has a word of an object
name before it, in the noun phrase after the last article, and an article and a word of an
object name after it. So "the box on the left" (no object after "on"), "the mug that is red"
(no article after it) and "put the apple in the basket" (no relation word) are not relations,
and "can you get the rightmost pear" does not read "can" as an object. The words are
not checked against the image: a wrong split only offers the selector one more candidate.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

from crog_ros.data.expressions import RELATION_PHRASES

# more of what people say: "near" has no direction (the selector gets no direction features)
PEOPLE_S_PHRASES = {
    "on the right-hand side of": "right", "to the right-hand side of": "right",
    "on the left-hand side of": "left", "to the left-hand side of": "left",
    "next to": "near", "beside": "near", "near": "near", "close to": "near",
}
RELATIVE_CLAUSES = ("that is", "that's", "which is", "that sits")
_KIND_OF = {**{p: kind for kind, ps in RELATION_PHRASES.items() for p in ps},
            **PEOPLE_S_PHRASES}
# longest first, so that "to the left of" is found before "left of" and "on" is a last resort
_RELATION_WORDS = sorted((tuple(p.split()) for p in _KIND_OF), key=len, reverse=True)
_SPLIT_WORDS = sorted(_RELATION_WORDS + [tuple(p.split()) for p in RELATIVE_CLAUSES],
                      key=len, reverse=True)
_ARTICLES = frozenset(("the", "a", "an", "this", "that", "my"))
# the words a relation is read from; the others ("um", "just", a name for the robot) are passed
# over, so that "the mug left, um, of the bowl" still reads as "left of"
_GRAMMAR = _ARTICLES | {w for p in _SPLIT_WORDS for w in p}
# words of catalog names that name nothing on their own ("salt and pepper", "box of tissues")
_NOT_NAMES = frozenset(("and", "of", "s"))
_WORD = re.compile(r"[a-z0-9'-]+")


@dataclass(frozen=True)
class Relation:
    target: str  # the words before the relation: the object to pick, as a name instruction
    kind: str | None  # a RELATION_PHRASES key ("left", "rear right", "on", ...), "near", or None


def _match(words: list[str], i: int, phrases) -> tuple[str, ...] | None:
    for p in phrases:
        if tuple(words[i : i + len(p)]) == p:
            return p
    return None


def _names_an_anchor(words: list[str], named: list[bool], start: int) -> bool:
    """An article, then a word of an object name, from ``start`` on: "... the bowl", not the
    colour of "the mug that is red" (colour words are words of instance names too)."""
    article = next((j for j in range(start, len(words)) if words[j] in _ARTICLES), None)
    return article is not None and any(named[article + 1:])


def parse_relation(text: str, object_words) -> Relation | None:
    """The target phrase and relation kind of ``text``; None when it states no relation to
    another object. ``object_words``: the words of the catalog's names (a
    checkpoint's ``object_words``)."""
    said = _WORD.findall(text.lower())
    kept = [j for j, w in enumerate(said) if w in object_words or w in _GRAMMAR]
    words = [said[j] for j in kept]
    named = [w in object_words and w not in _NOT_NAMES for w in words]
    noun_start = 0
    for i, w in enumerate(words):
        split = _match(words, i, _SPLIT_WORDS) if any(named[noun_start:i]) else None
        if split is None or not _names_an_anchor(words, named, i + len(split)):
            if w in _ARTICLES:
                noun_start = i + 1
            continue
        kind = None
        for j in range(i, len(words)):
            phrase = _match(words, j, _RELATION_WORDS)
            if phrase is not None:
                kind = _KIND_OF[" ".join(phrase)]
                break
        return Relation(" ".join(said[:kept[i]]), kind)
    return None
