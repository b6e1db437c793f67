"""Matching a spoken/written object query to the objects' labels (the offline ``labels`` mode).

Robust lexical matching, no model needed: both sides are normalised (case, punctuation,
articles and filler words, simple plurals), then scored by how much of the query the
label covers times how much of the label the query covers (so "shoe" prefers "shoe" to
"shoe rack" and "a shoe rack" prefers "shoe rack" to "shoe"), with near-miss spellings
accepted per token and a whole-string similarity for split or joined words ("jig saw").
"""

from __future__ import annotations

import difflib
import re
from dataclasses import dataclass

STOPWORDS = {
    "a",
    "an",
    "the",
    "this",
    "that",
    "my",
    "please",
    "pick",
    "up",
    "grab",
    "get",
    "of",
    "to",
    "on",
    "in",
    "into",
    "onto",
    "me",
    "object",
    "thing",
    "some",
}


def _singular(w: str) -> str:
    if len(w) <= 3:
        return w
    if w.endswith("ves"):
        return w[:-3] + "f"  # shelves -> shelf
    if w.endswith("ies"):
        return w[:-3] + "y"
    if w.endswith(("ches", "shes", "xes", "sses")):
        return w[:-2]
    if w.endswith("s") and not w.endswith("ss"):
        return w[:-1]
    return w


def normalise(text: str) -> list[str]:
    """Lower-case words without punctuation, filler words or plural endings."""
    return [_singular(w) for w in re.findall(r"[a-z0-9]+", text.lower()) if w not in STOPWORDS]


def _token_match(a: str, b: str) -> float:
    if a == b:
        return 1.0
    r = difflib.SequenceMatcher(None, a, b).ratio()
    return r if r >= 0.8 else 0.0


@dataclass(frozen=True)
class Match:
    label: str
    score: float


def score(query: str, label: str) -> float:
    q, lab = normalise(query), normalise(label)
    if not q or not lab:
        return 0.0
    covered_q = sum(max(_token_match(t, u) for u in lab) for t in q) / len(q)
    covered_l = sum(max(_token_match(u, t) for t in q) for u in lab) / len(lab)
    token_score = covered_q * covered_l
    joined = difflib.SequenceMatcher(None, "".join(q), "".join(lab)).ratio()
    return max(token_score, 0.95 * joined if joined >= 0.9 else 0.0)


def match(query: str, labels: list[str], threshold: float = 0.3) -> list[Match]:
    """All labels scoring at or above the threshold, best first."""
    scored = sorted((Match(lab, score(query, lab)) for lab in set(labels)), key=lambda m: -m.score)
    return [m for m in scored if m.score >= threshold]


class NoMatch(LookupError):
    pass


def resolve(query: str, labels: list[str], threshold: float = 0.3) -> Match:
    """The best label for the query; NoMatch naming the known objects when none is close."""
    found = match(query, labels, threshold)
    if not found:
        raise NoMatch(
            f"no object matches '{query}'; known objects: {', '.join(sorted(set(labels)))}"
        )
    return found[0]
